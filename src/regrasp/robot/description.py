"""The robot-agnostic robot description: what planning needs to know about a robot, and nothing more.

Planning code reads a :class:`RobotDescription` (and the MuJoCo model it names) only, so a different
robot is a different JSON file. Frames follow DESIGN.md: world = robot base (x forward, y left, z up),
grasp frames with +z the approach and +x the closing direction, camera frames in OpenCV convention.

JSON fields (all names refer to elements of the MJCF; lengths in metres, angles in radians)::

    name               str    a label
    mjcf               str    path of the MJCF, relative to the JSON file
    supportive_arm     str    key in "arms" of the arm that picks the object up first
    functional_arm     str    key in "arms" of the arm that ends in the functional grasp
    arms               {side: arm}, each arm:
      role             "supportive" | "functional" (must agree with the two fields above)
      joints           [str]  hinge joints of the arm in chain order, base to hand
      actuators        [str]  position actuators driving those joints, same order
      base_body        str    body the arm is mounted on (planning expresses arm poses in the world)
      ee_site          str    end-effector (flange) site; its body is the last body of the chain
      grasp_site       str    grasp frame site (DESIGN.md grasp-frame convention), rigid to ee_site
      pregrasp_offset  float  distance of the pregrasp behind the grasp, along the grasp frame's -z
      home             [float] a collision-free joint configuration above the table
      hand             the hand, see below
      collision_spheres [{body, center: [x, y, z] in the body frame, radius, geom (optional)}]
                       spheres whose union covers the arm's and hand's collision geoms; hand geoms
                       below the palm are covered in the hand's zero configuration and carried by
                       the palm body (hand.palm_body), so they move rigidly with the last arm link
    hand:
      type             "three_finger_gripper" | "five_finger_hand" (informative; behaviour comes
                       from the fields below)
      palm_body        str    body rigid to ee_site carrying the fingers
      actuators        [str]  every actuator of the hand
      open, preshape, close   {actuator: target}  hand commands (targets of position actuators)
      modes            {mode: {actuator: target}} optional grasp modes (the gripper's pinch/wide)
      index_actuator   str    optional: the actuator that moves the index finger alone
      fingertip_sites  [str]  one site per finger tip (thumb first for a five-finger hand)
      max_opening      float  largest object width the hand can close on
      opening          optional {actuators: [str], targets: [float], widths: [float]}: driving
                       those actuators to a target opens the hand to that width in the grasp plane
                       (z_g = 0); widths strictly decreasing with the targets (preshape to a width)
    camera:
      name             str    MJCF camera (its intrinsics: resolution, focalpixel, principalpixel)
      optical_site     str    site whose frame is the camera's OpenCV optical frame
      R_mjcam_opencv   3x3    rotation of the OpenCV frame in MuJoCo's camera frame (x right, y up,
                              looking along -z): diag(1, -1, -1)
    table              {geom, height}   the support surface in front of the robot
    collision_exclude  [[body, body]]   pairs MuJoCo ignores (touching by construction)
    static_geoms       [str]  geoms that never move (torso, head, table): the static world
    static_collision_spheres  [{body, center, radius}]  spheres covering the robot's static geoms

:func:`load_description` parses and checks the file's structure; :meth:`RobotDescription.validate`
checks every name against a compiled MuJoCo model and lists what is missing and what exists.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from regrasp.errors import RobotDescriptionError, UnknownNameError
from regrasp.typing import FloatArray

__all__ = [
    "ROLES",
    "HAND_TYPES",
    "CollisionSphere",
    "HandDescription",
    "HandOpening",
    "ArmDescription",
    "CameraDescription",
    "RobotDescription",
    "load_description",
    "parse_description",
]

ROLES = ("supportive", "functional")
HAND_TYPES = ("three_finger_gripper", "five_finger_hand")


@dataclass(frozen=True)
class CollisionSphere:
    """A sphere of the planning collision model: ``center`` (3,) in the frame of ``body``."""

    body: str
    center: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class HandOpening:
    """Opening width in the grasp plane against the target of ``actuators``: (K,) each, widths decreasing."""

    actuators: tuple[str, ...]
    targets: tuple[float, ...]
    widths: tuple[float, ...]

    def target_for(self, width: float) -> float:
        """Return the actuator target that opens the hand to ``width`` (clipped to the table's range)."""
        # np.interp wants increasing abscissae: the widths decrease with the targets.
        return float(np.interp(width, self.widths[::-1], self.targets[::-1]))


@dataclass(frozen=True)
class HandDescription:
    """A hand: its actuators and the targets that open, preshape and close it."""

    type: str
    palm_body: str
    actuators: tuple[str, ...]
    open: Mapping[str, float]
    preshape: Mapping[str, float]
    close: Mapping[str, float]
    fingertip_sites: tuple[str, ...]
    max_opening: float
    modes: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    index_actuator: str | None = None
    opening: HandOpening | None = None


@dataclass(frozen=True)
class ArmDescription:
    """One arm: its chain, frames, hand and collision spheres."""

    side: str
    role: str
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    base_body: str
    ee_site: str
    grasp_site: str
    pregrasp_offset: float
    home: tuple[float, ...]
    hand: HandDescription
    collision_spheres: tuple[CollisionSphere, ...]

    @property
    def n_joints(self) -> int:
        """Number of arm joints."""
        return len(self.joints)


@dataclass(frozen=True)
class CameraDescription:
    """The head camera: MJCF camera name, its OpenCV optical-frame site and the frame correction."""

    name: str
    optical_site: str
    R_mjcam_opencv: FloatArray


@dataclass(frozen=True)
class RobotDescription:
    """Everything planning knows about the robot (see the module docstring for the JSON fields)."""

    name: str
    mjcf_path: Path
    supportive_arm: str
    functional_arm: str
    arms: Mapping[str, ArmDescription]
    camera: CameraDescription
    table_geom: str
    table_height: float
    collision_exclude: tuple[tuple[str, str], ...]
    static_geoms: tuple[str, ...]
    static_collision_spheres: tuple[CollisionSphere, ...]
    source: Path | None = None

    def arm(self, name: str) -> ArmDescription:
        """Return the arm called ``name``: a side ("left", "right") or a role ("supportive", "functional")."""
        if name in self.arms:
            return self.arms[name]
        if name == "supportive":
            return self.arms[self.supportive_arm]
        if name == "functional":
            return self.arms[self.functional_arm]
        raise UnknownNameError(
            "arm", expected=f"one of {sorted(self.arms)} or a role {list(ROLES)}", got=repr(name)
        )

    @property
    def supportive(self) -> ArmDescription:
        """The supportive arm."""
        return self.arms[self.supportive_arm]

    @property
    def functional(self) -> ArmDescription:
        """The functional arm."""
        return self.arms[self.functional_arm]

    def names_by_kind(self) -> dict[str, list[str]]:
        """Return every MJCF name the description uses, grouped by kind (body, joint, site, ...)."""
        out: dict[str, list[str]] = {"body": [], "joint": [], "site": [], "actuator": [], "camera": [], "geom": []}
        for arm in self.arms.values():
            out["joint"] += arm.joints
            out["actuator"] += arm.actuators + arm.hand.actuators
            out["body"] += [arm.base_body, arm.hand.palm_body] + [s.body for s in arm.collision_spheres]
            out["site"] += [arm.ee_site, arm.grasp_site, *arm.hand.fingertip_sites]
            commands = [arm.hand.open, arm.hand.preshape, arm.hand.close, *arm.hand.modes.values()]
            out["actuator"] += [a for c in commands for a in c]
            if arm.hand.index_actuator is not None:
                out["actuator"].append(arm.hand.index_actuator)
        out["camera"].append(self.camera.name)
        out["site"].append(self.camera.optical_site)
        out["geom"] += [self.table_geom, *self.static_geoms]
        out["body"] += [b for pair in self.collision_exclude for b in pair]
        out["body"] += [s.body for s in self.static_collision_spheres]
        return {k: list(dict.fromkeys(v)) for k, v in out.items()}

    def validate(self, model: Any) -> None:
        """Check every name against the compiled MuJoCo ``model`` and the chain structure.

        Raises:
            RobotDescriptionError: listing the missing names per kind and the names the model has.
        """
        import mujoco

        kinds = {
            "body": mujoco.mjtObj.mjOBJ_BODY,
            "joint": mujoco.mjtObj.mjOBJ_JOINT,
            "site": mujoco.mjtObj.mjOBJ_SITE,
            "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
            "camera": mujoco.mjtObj.mjOBJ_CAMERA,
            "geom": mujoco.mjtObj.mjOBJ_GEOM,
        }
        counts = {
            "body": model.nbody, "joint": model.njnt, "site": model.nsite, "actuator": model.nu,
            "camera": model.ncam, "geom": model.ngeom,
        }
        problems = []
        for kind, names in self.names_by_kind().items():
            missing = [n for n in names if mujoco.mj_name2id(model, kinds[kind], n) < 0]
            if missing:
                have = [mujoco.mj_id2name(model, kinds[kind], i) for i in range(counts[kind])]
                have = [h for h in have if h]
                shown = ", ".join(have[:60]) + (f", ... ({len(have)} in all)" if len(have) > 60 else "")
                problems.append(f"{kind}s missing: {', '.join(missing)} (the model has: {shown})")
        if problems:
            raise RobotDescriptionError(
                f"robot description {self.name!r} names elements {self.mjcf_path.name} lacks",
                expected="names that exist in the MJCF", got="; ".join(problems),
            )
        for arm in self.arms.values():
            _check_chain(model, arm)


def _check_chain(model: Any, arm: ArmDescription) -> None:
    """The arm's joints must be hinges on one path from base_body to the ee site's body, in order."""
    import mujoco

    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in arm.joints]
    for n, j in zip(arm.joints, jids):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise RobotDescriptionError(f"arm {arm.side!r} joint {n!r}", expected="a hinge joint",
                                        got=f"joint type {int(model.jnt_type[j])}")
    ee_body = int(model.site_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, arm.ee_site)])
    grasp_body = int(model.site_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, arm.grasp_site)])
    if grasp_body != ee_body:
        raise RobotDescriptionError(
            f"arm {arm.side!r} grasp site {arm.grasp_site!r}", expected=f"on the body of {arm.ee_site!r}",
            got=f"body {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, grasp_body)!r}",
        )
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, arm.base_body)
    path = []
    b = ee_body
    while b != base:
        if b == 0:
            raise RobotDescriptionError(
                f"arm {arm.side!r}", expected=f"ee site {arm.ee_site!r} below base body {arm.base_body!r}",
                got="a site outside that subtree",
            )
        path.append(b)
        b = int(model.body_parentid[b])
    path.reverse()
    chain_joints = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        for body in path
        for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body])
    ]
    if chain_joints != list(arm.joints):
        raise RobotDescriptionError(
            f"arm {arm.side!r} joints", expected=f"the joints from {arm.base_body!r} to {arm.ee_site!r} in order",
            got=f"{list(arm.joints)} but the tree has {chain_joints}",
        )


# ---------------------------------------------------------------------------------------------------
# Parsing


class _Reader:
    """Typed access to a JSON object that names the field path in its errors."""

    def __init__(self, data: Any, path: str, source: str) -> None:
        if not isinstance(data, dict):
            raise RobotDescriptionError(f"{source}: {path or 'top level'}", expected="a JSON object",
                                        got=type(data).__name__)
        self.data, self.path, self.source = data, path, source

    def _where(self, key: str) -> str:
        return f"{self.source}: {self.path + '.' if self.path else ''}{key}"

    def get(self, key: str, kind: type | tuple[type, ...], *, default: Any = ...) -> Any:
        if key not in self.data:
            if default is not ...:
                return default
            raise RobotDescriptionError(self._where(key), expected="a field", got="nothing",
                                        hint=f"present fields: {sorted(self.data)}")
        value = self.data[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
            name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise RobotDescriptionError(self._where(key), expected=name, got=f"{type(value).__name__} {value!r:.60}")
        if isinstance(value, float) and not np.isfinite(value):
            raise RobotDescriptionError(self._where(key), expected="a finite number", got=repr(value))
        return value

    def names(self, key: str, *, default: Any = ...) -> tuple[str, ...]:
        value = self.get(key, list, default=default)
        if not all(isinstance(v, str) for v in value):
            raise RobotDescriptionError(self._where(key), expected="a list of names", got=repr(value)[:80])
        return tuple(value)

    def floats(self, key: str, n: int | None = None) -> tuple[float, ...]:
        value = self.get(key, list)
        ok = all(isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in value)
        if not ok or (n is not None and len(value) != n):
            raise RobotDescriptionError(self._where(key), expected=f"{n if n else 'a list of'} finite numbers",
                                        got=repr(value)[:80])
        return tuple(float(v) for v in value)

    def targets(self, key: str, *, default: Any = ...) -> dict[str, float]:
        value = self.get(key, dict, default=default)
        out = {}
        for k, v in value.items():
            if not isinstance(v, int | float) or isinstance(v, bool) or not np.isfinite(v):
                raise RobotDescriptionError(self._where(f"{key}.{k}"), expected="a finite number", got=repr(v))
            out[k] = float(v)
        return out

    def child(self, key: str) -> _Reader:
        return _Reader(self.get(key, dict), f"{self.path + '.' if self.path else ''}{key}", self.source)

    def positive(self, key: str) -> float:
        v = self.get(key, float)
        if not (np.isfinite(v) and v > 0):
            raise RobotDescriptionError(self._where(key), expected="a finite number > 0", got=repr(v))
        return float(v)


def _spheres(r: _Reader, key: str) -> tuple[CollisionSphere, ...]:
    out = []
    for i, item in enumerate(r.get(key, list)):
        s = _Reader(item, f"{r.path + '.' if r.path else ''}{key}[{i}]", r.source)
        out.append(CollisionSphere(body=s.get("body", str), center=s.floats("center", 3),  # type: ignore[arg-type]
                                   radius=s.positive("radius")))
    return tuple(out)


def _hand(r: _Reader) -> HandDescription:
    actuators = r.names("actuators")
    hand_type = r.get("type", str)
    if hand_type not in HAND_TYPES:
        raise RobotDescriptionError(f"{r.source}: {r.path}.type", expected=f"one of {list(HAND_TYPES)}",
                                    got=repr(hand_type))
    modes_raw = r.get("modes", dict, default={})
    modes = {name: r.child("modes").targets(name) for name in modes_raw}
    opening = None
    if "opening" in r.data:
        o = r.child("opening")
        targets, widths = o.floats("targets"), o.floats("widths")
        if len(targets) != len(widths) or len(targets) < 2 or not np.all(np.diff(widths) < 0):
            raise RobotDescriptionError(f"{r.source}: {r.path}.opening",
                                        expected="at least two targets and as many strictly decreasing widths",
                                        got=f"{len(targets)} targets, widths {list(widths)[:6]}")
        opening_acts = o.names("actuators")
        stray_acts = [a for a in opening_acts if a not in actuators]
        if stray_acts:
            raise RobotDescriptionError(f"{r.source}: {r.path}.opening.actuators",
                                        expected=f"actuators among {list(actuators)}", got=f"{stray_acts}")
        opening = HandOpening(opening_acts, targets, widths)
    hand = HandDescription(
        type=hand_type,
        palm_body=r.get("palm_body", str),
        actuators=actuators,
        open=r.targets("open"),
        preshape=r.targets("preshape"),
        close=r.targets("close"),
        fingertip_sites=r.names("fingertip_sites"),
        max_opening=r.positive("max_opening"),
        modes=modes,
        index_actuator=r.get("index_actuator", str, default=None),
        opening=opening,
    )
    commands = {"open": hand.open, "preshape": hand.preshape, "close": hand.close,
                **{f"modes.{k}": v for k, v in modes.items()}}
    for cname, command in commands.items():
        stray = [a for a in command if a not in actuators]
        if stray:
            raise RobotDescriptionError(f"{r.source}: {r.path}.{cname}", expected=f"actuators among {list(actuators)}",
                                        got=f"{stray}")
    if hand.index_actuator is not None and hand.index_actuator not in actuators:
        raise RobotDescriptionError(f"{r.source}: {r.path}.index_actuator", expected=f"one of {list(actuators)}",
                                    got=repr(hand.index_actuator))
    return hand


def parse_description(data: Any, *, base_dir: Path, source: str = "description") -> RobotDescription:
    """Return the :class:`RobotDescription` of a parsed JSON object (paths relative to ``base_dir``).

    Raises:
        RobotDescriptionError: a field is missing, of the wrong type, or inconsistent with another.
    """
    top = _Reader(data, "", source)
    arms_reader = top.child("arms")
    arms = {}
    for side in arms_reader.data:
        a = arms_reader.child(side)
        joints = a.names("joints")
        actuators = a.names("actuators")
        home = a.floats("home")
        if len(actuators) != len(joints) or len(home) != len(joints):
            raise RobotDescriptionError(
                f"{source}: arms.{side}", expected="as many actuators and home values as joints",
                got=f"{len(joints)} joints, {len(actuators)} actuators, {len(home)} home values",
            )
        role = a.get("role", str)
        if role not in ROLES:
            raise RobotDescriptionError(f"{source}: arms.{side}.role", expected=f"one of {list(ROLES)}", got=repr(role))
        arms[side] = ArmDescription(
            side=side, role=role, joints=joints, actuators=actuators, base_body=a.get("base_body", str),
            ee_site=a.get("ee_site", str), grasp_site=a.get("grasp_site", str),
            pregrasp_offset=a.positive("pregrasp_offset"), home=home, hand=_hand(a.child("hand")),
            collision_spheres=_spheres(a, "collision_spheres"),
        )
    supportive, functional = top.get("supportive_arm", str), top.get("functional_arm", str)
    for key, side, role in (("supportive_arm", supportive, "supportive"), ("functional_arm", functional, "functional")):
        if side not in arms:
            raise RobotDescriptionError(f"{source}: {key}", expected=f"one of {sorted(arms)}", got=repr(side))
        if arms[side].role != role:
            raise RobotDescriptionError(f"{source}: arms.{side}.role", expected=repr(role),
                                        got=repr(arms[side].role))
    if supportive == functional:
        raise RobotDescriptionError(f"{source}: supportive_arm/functional_arm", expected="two different arms",
                                    got=f"{supportive!r} for both")
    if arms[functional].hand.index_actuator is None:
        raise RobotDescriptionError(f"{source}: arms.{functional}.hand.index_actuator",
                                    expected="the functional hand's index-finger actuator", got="nothing")
    cam = top.child("camera")
    R = np.asarray(cam.get("R_mjcam_opencv", list), dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.isclose(np.linalg.det(R), 1.0):
        raise RobotDescriptionError(f"{source}: camera.R_mjcam_opencv", expected="a 3x3 rotation matrix",
                                    got=repr(R.tolist())[:80])
    table = top.child("table")
    exclude = []
    for i, pair in enumerate(top.get("collision_exclude", list, default=[])):
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
            raise RobotDescriptionError(f"{source}: collision_exclude[{i}]", expected="[body, body]", got=repr(pair))
        exclude.append((pair[0], pair[1]))
    mjcf = (base_dir / top.get("mjcf", str)).resolve()
    if not mjcf.is_file():
        raise RobotDescriptionError(f"{source}: mjcf", expected="an existing MJCF file", got=str(mjcf))
    return RobotDescription(
        name=top.get("name", str),
        mjcf_path=mjcf,
        supportive_arm=supportive,
        functional_arm=functional,
        arms=arms,
        camera=CameraDescription(
            name=cam.get("name", str), optical_site=cam.get("optical_site", str), R_mjcam_opencv=R
        ),
        table_geom=table.get("geom", str),
        table_height=table.get("height", float),
        collision_exclude=tuple(exclude),
        static_geoms=top.names("static_geoms", default=[]),
        static_collision_spheres=_spheres(top, "static_collision_spheres") if "static_collision_spheres" in top.data
        else (),
    )


def load_description(path: str | Path) -> RobotDescription:
    """Return the description stored in the JSON file ``path`` (structure checked, names not yet).

    Raises:
        RobotDescriptionError: unreadable file, invalid JSON, or a malformed field.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise RobotDescriptionError(f"robot description {p}", expected="a readable JSON file", got=str(exc)) from None
    except json.JSONDecodeError as exc:
        raise RobotDescriptionError(f"robot description {p}", expected="valid JSON", got=str(exc)) from None
    desc = parse_description(data, base_dir=p.resolve().parent, source=p.name)
    return RobotDescription(**{**desc.__dict__, "source": p.resolve()})
