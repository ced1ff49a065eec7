"""The project's default robot, written as MJCF by code: a Centauro-like upper body at a table.

One builder makes both configurations so that they stay in step:

* ``default``: left arm supportive with a Robotiq-3F-like gripper, right arm functional with a
  Schunk-SVH-like five-finger right hand (the paper's robot, its Sec. III);
* ``swapped``: left arm functional with the mirrored (left) five-finger hand, right arm supportive
  with the gripper.

Every arm and hand is designed once, for the right side (y < 0); the left side is its mirror image in
the world's xz plane. Mirroring maps a position ``p`` to ``M p`` (``M = diag(1, -1, 1)``), a rotation
``R`` to ``M R M`` (a quaternion (w, x, y, z) to (w, -x, y, -z)) and a hinge axis ``a`` to ``-M a``, so
that a positive joint angle on the left is the mirror image of the same angle on the right and both
sides share joint limits.

Frames (world = robot base: x forward, y left, z up; the origin on the floor below the torso's axis):

* the table top is at ``TABLE_HEIGHT`` = 0.75 m, its front edge at x = ``TABLE_FRONT_X``; the shoulder
  centres are ``SHOULDER_HEIGHT - TABLE_HEIGHT`` = 0.47 m above it, 0.18 m below the head camera (whose
  pose and intrinsics the perception data fix; the torso, neck and head boxes are shaped around them);
* arm zero pose: hanging down, palm toward the body; joints (shoulder pitch, roll, yaw; elbow; wrist
  yaw, pitch, roll) with positive angles meaning flexion forward, abduction, internal rotation, elbow
  flexion, pronation, wrist flexion and deviation toward the thumb;
* flange frame ``<side>_ee`` (the palm body's frame): z out of the wrist along the hand, x the palm
  normal of the five-finger hand, y = z x x (the thumb side of a right hand);
* grasp frames follow DESIGN.md (origin at the grasp centre, +z approach, +x closing direction).

Sites: frames planning uses (flange, grasp, camera optical frame) are in group 4, fingertips in
group 5; both groups are hidden in MuJoCo's default view.

Run ``python -m regrasp.robot.mjcf_builder`` to rewrite the files under ``assets/``; a test checks that
the committed files are what this module writes.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ASSETS_DIR",
    "CONFIGURATIONS",
    "TABLE_HEIGHT",
    "TABLE_FRONT_X",
    "SHOULDER_HEIGHT",
    "UPPER_ARM_LENGTH",
    "FOREARM_LENGTH",
    "CAMERA_SCALE",
    "build_mjcf",
    "build_description",
    "write_assets",
]

ASSETS_DIR = Path(__file__).resolve().parent / "assets"

#: Configuration name -> (hand on the left arm, hand on the right arm, functional side).
CONFIGURATIONS: dict[str, tuple[str, str, str]] = {
    "default": ("gripper", "svh", "right"),
    "swapped": ("svh", "gripper", "left"),
}

TABLE_HEIGHT = 0.75
TABLE_FRONT_X = 0.28
TABLE_DEPTH = 0.80
TABLE_WIDTH = 1.40
#: Shoulder axes 0.47 m above the table top: a supportive gripper reaches an object lying on the table from
#: above (the paper's top-view grasps) only when the shoulder is well above it; at 0.35 m (1.10) it took
#: a lying object from one side only (issue 5's bench: a third of the scenes feasible).
SHOULDER_HEIGHT = 1.22
SHOULDER_Y = 0.25
#: The torso box ends this far above the shoulder axes; the neck above it is NECK_LENGTH long.
TORSO_ABOVE_SHOULDER = 0.04
NECK_LENGTH = 0.03
_PELVIS_TOP = 0.90
UPPER_ARM_LENGTH = 0.30
FOREARM_LENGTH = 0.28
#: Wrist centre to flange (the palm's origin).
WRIST_TO_FLANGE = 0.04
#: Arm joint angles of the "home" pose, the same on both sides (mirror-symmetric).
HOME_POSE = (0.35, 0.15, 0.0, 1.45, 0.0, 0.0, 0.0)
#: Head camera: position and downward pitch of the optical axis below the horizontal.
CAMERA_POS = (0.09, 0.0, 1.40)
CAMERA_PITCH_DEG = 55.0
#: Kinect v2 colour camera resolution scale (1920x1080 -> 480x270).
CAMERA_SCALE = 0.25
KINECT_FULL = {"width": 1920, "height": 1080, "fx": 1060.0, "fy": 1060.0, "cx": 959.5, "cy": 539.5}

_M = np.diag([1.0, -1.0, 1.0])
_ROBOT_RGBA = "0.82 0.83 0.86 1"
_DARK_RGBA = "0.22 0.23 0.26 1"
_ACCENT_RGBA = "0.95 0.55 0.12 1"
_HAND_RGBA = "0.30 0.32 0.36 1"
_GRIPPER_RGBA = "0.20 0.45 0.75 1"


def _fmt(values: Any) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def _quat_axis_angle(axis: Any, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return np.concatenate([[math.cos(angle / 2.0)], math.sin(angle / 2.0) * a])


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Return the (w, x, y, z) quaternion of rotation ``R`` (MuJoCo's order, used only in MJCF)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


# ---------------------------------------------------------------------------------------------------
# Element helpers. Bodies are written for the right side; ``_mirror`` turns a subtree into the left one.


def _el(parent: ET.Element, tag: str, **attrs: Any) -> ET.Element:
    e = ET.SubElement(parent, tag)
    for k, v in attrs.items():
        if v is None:
            continue
        e.set(k, v if isinstance(v, str) else _fmt(v))
    return e


def _body(parent: ET.Element, name: str, pos: Any = (0, 0, 0), quat: Any = None, gravcomp: bool = True) -> ET.Element:
    # Gravity compensation stands for the robot's own model-based compensation: the position servos
    # below then only correct tracking errors and the weight of what the hand holds.
    return _el(parent, "body", name=name, pos=pos, quat=quat, gravcomp="1" if gravcomp else None)


def _mirror(elem: ET.Element) -> None:
    for e in elem.iter():
        if "pos" in e.attrib:
            p = np.array(e.get("pos", "").split(), dtype=float)
            e.set("pos", _fmt(_M @ p))
        if "fromto" in e.attrib:
            f = np.array(e.get("fromto", "").split(), dtype=float)
            e.set("fromto", _fmt(np.concatenate([_M @ f[:3], _M @ f[3:]])))
        if "quat" in e.attrib:
            w, x, y, z = np.array(e.get("quat", "").split(), dtype=float)
            e.set("quat", _fmt([w, -x, y, -z]))
        if "axis" in e.attrib:
            a = np.array(e.get("axis", "").split(), dtype=float)
            e.set("axis", _fmt(-(_M @ a)))
        for key in ("xyaxes", "zaxis", "euler", "axisangle"):
            if key in e.attrib:  # pragma: no cover - the builder writes none of these
                raise ValueError(f"cannot mirror attribute {key}")


@dataclass(frozen=True)
class _Actuator:
    name: str
    target: str  # a joint, or a tendon when ``tendon``
    kp: float
    kv: float
    ctrlrange: tuple[float, float]
    forcerange: float
    tendon: bool = False


@dataclass
class _Parts:
    """What a hand adds besides bodies: actuators, couplings, tendons, fingertip sites, description."""

    actuators: list[_Actuator]
    couplings: list[tuple[str, str, float]]  # equality: joint1 = coef * joint2
    tendons: list[tuple[str, list[tuple[str, float]]]]  # fixed tendon: name, [(joint, coef)]
    fingertips: list[str]
    hand: dict[str, Any]


def _joint(
    body: ET.Element, name: str, axis: Any, lo: float, hi: float, *, armature: float, damping: float,
    stiffness: float = 0.0,
) -> None:
    _el(body, "joint", name=name, type="hinge", axis=axis, range=(lo, hi), armature=armature, damping=damping,
        stiffness=stiffness if stiffness > 0 else None)


# ---------------------------------------------------------------------------------------------------
# Arm


#: (name, axis in the right arm's link frame, lower, upper, armature, damping, kp, kv) per joint, in
#: chain order. Wrist pitch +-1.7 and roll +-1.5 rad (real 7-DoF arms reach +-2 rad and more there): with
#: +-1.2 / +-0.8 the gripper could not point down at a table object from a hanging forearm; the elbow
#: flexes to 2.5 rad (143 degrees) so that the hand comes close to the body below the shoulder.
#: Gains: stiff position servos (a few mm of sag under a 1 kg load), damped near critical for the link
#: inertia they move.
_ARM_JOINTS = (
    ("shoulder_pitch", (0, -1, 0), -1.0, 3.0, 0.12, 6.0, 1200.0, 60.0),
    ("shoulder_roll", (-1, 0, 0), -0.3, 2.6, 0.12, 6.0, 1200.0, 60.0),
    ("shoulder_yaw", (0, 0, 1), -1.6, 1.6, 0.08, 4.0, 800.0, 30.0),
    ("elbow", (0, -1, 0), 0.0, 2.5, 0.08, 4.0, 800.0, 30.0),
    ("wrist_yaw", (0, 0, 1), -1.8, 1.8, 0.03, 1.5, 300.0, 8.0),
    ("wrist_pitch", (1, 0, 0), -1.7, 1.7, 0.03, 1.5, 300.0, 8.0),
    ("wrist_roll", (0, -1, 0), -1.5, 1.5, 0.03, 1.5, 300.0, 8.0),
)


def _arm(torso: ET.Element, side: str) -> tuple[ET.Element, list[_Actuator]]:
    """Add the 7-DoF arm of ``side`` to ``torso``; return its palm body (flange frame) and actuators."""
    p = f"{side}_"
    sy = -1.0  # designed for the right side
    j = {name: (axis, lo, hi, arm, damp) for name, axis, lo, hi, arm, damp, _, _ in _ARM_JOINTS}

    def jnt(body: ET.Element, name: str) -> None:
        axis, lo, hi, arm, damp = j[name]
        _joint(body, p + name, axis, lo, hi, armature=arm, damping=damp)

    root = _body(torso, p + "shoulder_pitch_link", pos=(0.0, sy * SHOULDER_Y, SHOULDER_HEIGHT))
    jnt(root, "shoulder_pitch")
    # Shoulder housing toward the torso, and the shoulder ball (centred on all three shoulder axes,
    # so it may sit in the first link).
    _el(root, "geom", name=p + "shoulder_housing", type="capsule", fromto=(0, 0.075, 0, 0, 0.01, 0), size=0.055,
        mass=0.9, rgba=_DARK_RGBA)
    _el(root, "geom", name=p + "shoulder_ball", type="sphere", size=0.06, mass=0.5, rgba=_ROBOT_RGBA)
    roll = _body(root, p + "shoulder_roll_link")
    _el(roll, "inertial", pos=(0, 0, -0.03), mass=0.4, diaginertia=(4e-4, 4e-4, 4e-4))
    jnt(roll, "shoulder_roll")
    upper = _body(roll, p + "upper_arm")
    jnt(upper, "shoulder_yaw")
    _el(upper, "geom", name=p + "upper_arm", type="capsule", fromto=(0, 0, -0.115, 0, 0, -0.25), size=0.046,
        mass=1.8, rgba=_ROBOT_RGBA)
    fore = _body(upper, p + "forearm", pos=(0, 0, -UPPER_ARM_LENGTH))
    jnt(fore, "elbow")
    _el(fore, "geom", name=p + "elbow_housing", type="capsule", fromto=(0, -0.035, 0, 0, 0.035, 0), size=0.047,
        mass=0.6, rgba=_DARK_RGBA)
    _el(fore, "geom", name=p + "forearm_upper", type="capsule", fromto=(0, 0, -0.02, 0, 0, -0.085), size=0.042,
        mass=0.5, rgba=_ROBOT_RGBA)
    froll = _body(fore, p + "forearm_roll", pos=(0, 0, -0.10))
    jnt(froll, "wrist_yaw")
    _el(froll, "geom", name=p + "forearm_lower", type="capsule", fromto=(0, 0, -0.015, 0, 0, -0.13), size=0.038,
        mass=0.8, rgba=_ROBOT_RGBA)
    wrist_at = FOREARM_LENGTH - 0.10
    # The wrist ball is centred on both wrist axes, so it can belong to the forearm link; the hand's
    # geometry starts WRIST_TO_FLANGE beyond it and never enters it, whatever the wrist angles.
    _el(froll, "geom", name=p + "wrist_ball", type="sphere", pos=(0, 0, -wrist_at), size=0.036, mass=0.25,
        rgba=_DARK_RGBA)
    wp = _body(froll, p + "wrist_pitch_link", pos=(0, 0, -wrist_at))
    _el(wp, "inertial", pos=(0, 0, 0), mass=0.2, diaginertia=(1e-4, 1e-4, 1e-4))
    jnt(wp, "wrist_pitch")
    wr = _body(wp, p + "wrist_roll_link")
    jnt(wr, "wrist_roll")
    _el(wr, "geom", name=p + "flange", type="cylinder", pos=(0, 0, -WRIST_TO_FLANGE + 0.006), size=(0.034, 0.006),
        mass=0.15, rgba=_ACCENT_RGBA, contype="0", conaffinity="0")
    # Flange frame: z along the arm (down at zero), x toward the body (palm normal of the right hand).
    R_link_flange = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    palm = _body(wr, p + "palm", pos=(0, 0, -WRIST_TO_FLANGE), quat=_quat_from_matrix(R_link_flange))
    _el(palm, "site", name=p + "ee", size=0.006, rgba="1 0 0 0.5", group="4")
    acts = [
        _Actuator(p + name, p + name, kp, kv, (lo, hi), 0.0) for name, _, lo, hi, _, _, kp, kv in _ARM_JOINTS
    ]
    return palm, acts


# ---------------------------------------------------------------------------------------------------
# Underactuated fingers. Each finger (or group of fingers) is driven through a fixed tendon that sums
# its flexion joints: the servo on the tendon applies the same torque to every joint, the proximal
# joint has the weakest return spring, so in free space the finger closes from the base outward and,
# once a phalanx touches the object, the remaining ones keep curling until they touch too (the
# adaptive wrap of the Robotiq 3F's linkage). The servo's force limit sets the grip strength.


def _finger_tendon_range(ranges: list[tuple[float, float]]) -> tuple[float, float]:
    return (sum(lo for lo, _ in ranges), sum(hi for _, hi in ranges))


# ---------------------------------------------------------------------------------------------------
# Three-finger gripper (Robotiq-3F-like), in the flange frame of the right-side design.

GRIPPER_PALM_TOP = 0.085
GRIPPER_PHALANGES = (0.055, 0.040, 0.030)
GRIPPER_FINGER_X = 0.050
GRIPPER_FINGER_Y = 0.037
#: Flexion ranges of the three phalanx joints (negative proximal flexion opens the hand wide). The proximal
#: joints open to -0.75 rad: 0.156 m between the pads in the grasp plane, the Robotiq 3F's 155 mm; at -0.35
#: (before) the hand closed round nothing wider than 0.107 m, and 7 of 10 watering cans' bodies were wider.
GRIPPER_JOINT_RANGES = ((-0.75, 1.25), (0.0, 1.55), (0.0, 1.0))
#: Proximal target of the "open" command (a release, the hand at home): no wider than needed to let go, so
#: that a hand opening at a handover does not sweep into the other hand; wider openings are preshapes.
GRIPPER_OPEN = -0.35
#: Return springs (N m / rad) of the three phalanx joints: proximal weakest, so it moves first.
GRIPPER_SPRINGS = (0.01, 0.4, 0.5)
GRIPPER_SCISSOR_RANGE = (-0.30, 0.30)
GRIPPER_GRASP_Z = GRIPPER_PALM_TOP + 0.045
#: Tendon force limit per finger (N m on each joint): about 30 N at the proximal pad.
GRIPPER_FORCE = 2.0


def _gripper(palm: ET.Element, side: str) -> _Parts:
    p = f"{side}_"
    _el(palm, "geom", name=p + "gripper_palm", type="box", pos=(0, 0, GRIPPER_PALM_TOP / 2 + 0.002),
        size=(0.058, 0.066, GRIPPER_PALM_TOP / 2 - 0.002), mass=1.3, rgba=_GRIPPER_RGBA)
    _el(palm, "site", name=p + "grasp", pos=(0, 0, GRIPPER_GRASP_Z), size=0.008, rgba="0 1 0 0.6", group="4")
    tendons: list[tuple[str, list[tuple[str, float]]]] = []
    tips = []
    fingers = {
        # name: (base position, flexion axis (toward the grasp centre), scissor joint?)
        "c": ((-GRIPPER_FINGER_X, 0.0, GRIPPER_PALM_TOP), (0, 1, 0), False),
        "a": ((GRIPPER_FINGER_X, GRIPPER_FINGER_Y, GRIPPER_PALM_TOP), (0, -1, 0), True),
        "b": ((GRIPPER_FINGER_X, -GRIPPER_FINGER_Y, GRIPPER_PALM_TOP), (0, -1, 0), True),
    }
    for f, (pos, axis, scissor) in fingers.items():
        inward = 1.0 if f == "c" else -1.0  # +x for finger C, -x for A and B
        parent = palm
        if scissor:
            parent = _body(palm, p + f"finger_{f}_base", pos=pos)
            # A rotates by +q, B (coupled) by -q: positive brings their flexion planes together (pinch).
            _joint(parent, p + f"finger_{f}_scissor", (0, 0, 1), *GRIPPER_SCISSOR_RANGE, armature=0.002, damping=0.2)
            _el(parent, "geom", name=p + f"finger_{f}_knuckle", type="cylinder", size=(0.016, 0.006), pos=(0, 0, 0.003),
                mass=0.05, rgba=_DARK_RGBA, contype="0", conaffinity="0")
            pos = (0, 0, 0)
        body_pos: Any = pos
        joints = []
        for k, (length, rng, spring) in enumerate(zip(GRIPPER_PHALANGES, GRIPPER_JOINT_RANGES, GRIPPER_SPRINGS), 1):
            b = _body(parent, p + f"finger_{f}_{k}", pos=body_pos)
            _joint(b, p + f"finger_{f}_{k}", axis, *rng, armature=0.002, damping=0.03, stiffness=spring)
            joints.append(p + f"finger_{f}_{k}")
            # Flat, wide phalanges with the pad on the inner face (two contact lines on a cylinder).
            _el(b, "geom", name=p + f"finger_{f}_{k}", type="box", pos=(0, 0, length / 2),
                size=(0.010, 0.017, length / 2), mass=0.09 if k < 3 else 0.06, rgba=_DARK_RGBA, condim="4",
                friction="1.0 0.01 0.001")
            if k == 3:
                site = p + f"finger_{f}_tip"
                _el(b, "site", name=site, pos=(inward * 0.010, 0, 0.75 * length), size=0.005, rgba="1 1 0 0.6",
                    group="5")
                tips.append(site)
            body_pos = (0, 0, length)
            parent = b
        tendons.append((p + f"finger_{f}", [(j, 1.0) for j in joints]))
    couplings = [(p + "finger_b_scissor", p + "finger_a_scissor", -1.0)]
    trange = _finger_tendon_range(list(GRIPPER_JOINT_RANGES))
    acts = [
        _Actuator(p + f"finger_{f}", p + f"finger_{f}", 10.0, 0.5, trange, GRIPPER_FORCE, tendon=True) for f in "abc"
    ] + [_Actuator(p + "scissor", p + "finger_a_scissor", 8.0, 0.3, GRIPPER_SCISSOR_RANGE, 3.0)]
    names = [p + f"finger_{f}" for f in "abc"]
    lo, hi = trange
    hand = {
        "type": "three_finger_gripper",
        "palm_body": p + "palm",
        "actuators": [a.name for a in acts],
        "open": {**{n: GRIPPER_OPEN for n in names}, p + "scissor": 0.0},
        "preshape": {**{n: 0.0 for n in names}, p + "scissor": 0.0},
        "close": {**{n: hi for n in names}, p + "scissor": 0.0},
        "modes": {"basic": {p + "scissor": 0.0}, "pinch": {p + "scissor": 0.25}, "wide": {p + "scissor": -0.25}},
        "max_opening": 0.15,
    }
    return _Parts(acts, couplings, tendons, tips, hand)


# ---------------------------------------------------------------------------------------------------
# Five-finger hand (Schunk-SVH-like), right hand, in the flange frame.

SVH_PALM_LENGTH = 0.100
SVH_PALM_HALF_THICKNESS = 0.016
SVH_FINGER_RADIUS = 0.0085
#: name: (y of the knuckle, z of the knuckle, phalanx lengths)
SVH_FINGERS = {
    "index": (0.029, SVH_PALM_LENGTH, (0.044, 0.026, 0.022)),
    "middle": (0.007, SVH_PALM_LENGTH + 0.003, (0.048, 0.028, 0.023)),
    "ring": (-0.015, SVH_PALM_LENGTH, (0.044, 0.026, 0.022)),
    "little": (-0.036, SVH_PALM_LENGTH - 0.008, (0.036, 0.021, 0.019)),
}
SVH_JOINT_RANGES = ((0.0, 1.45), (0.0, 1.55), (0.0, 1.3))
SVH_SPRINGS = (0.01, 0.08, 0.10)
SVH_THUMB_OPPOSITION_RANGE = (0.0, 1.6)
SVH_THUMB_RANGES = ((0.0, 1.2), (0.0, 1.3))
SVH_THUMB_SPRINGS = (0.01, 0.08)
SVH_THUMB_ANGLE = math.radians(50.0)  # thumb direction from the palm's long axis toward the thumb side
#: Tendon force limits (N m on each joint of the tendon).
SVH_INDEX_FORCE = 0.8
SVH_FINGERS_FORCE = 0.8
SVH_THUMB_FORCE = 1.2
#: Grasp-frame origin: on the index finger's line, the centre of the circle the curled index finger
#: wraps (checked in tests/robot/test_hands.py with a cylinder of radius 0.02).
SVH_GRASP_POS = (SVH_PALM_HALF_THICKNESS + 0.022, SVH_FINGERS["index"][0], SVH_PALM_LENGTH + 0.012)


def _svh(palm: ET.Element, side: str) -> _Parts:
    p = f"{side}_"
    t = SVH_PALM_HALF_THICKNESS
    _el(palm, "geom", name=p + "svh_wrist", type="cylinder", pos=(0, 0, 0.008), size=(0.033, 0.008), mass=0.15,
        rgba=_DARK_RGBA)
    _el(palm, "geom", name=p + "svh_palm", type="box", pos=(0, 0, 0.016 + (SVH_PALM_LENGTH - 0.016) / 2),
        size=(t, 0.044, (SVH_PALM_LENGTH - 0.016) / 2), mass=0.55, rgba=_HAND_RGBA, condim="4",
        friction="1.0 0.01 0.001")
    # x_g = z_F (toward the fingertips), z_g = x_F (palm normal), y_g = z_g x x_g = -y_F (index -> little).
    R_F_grasp = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    _el(palm, "site", name=p + "grasp", pos=SVH_GRASP_POS, quat=_quat_from_matrix(R_F_grasp), size=0.008,
        rgba="0 1 0 0.6", group="4")
    tips = []
    finger_joints: dict[str, list[str]] = {}
    for f, (y, z, lengths) in SVH_FINGERS.items():
        parent = palm
        pos: Any = (0.0, y, z)
        finger_joints[f] = []
        for k, (length, rng, spring) in enumerate(zip(lengths, SVH_JOINT_RANGES, SVH_SPRINGS), start=1):
            b = _body(parent, p + f"{f}_{k}", pos=pos)
            _joint(b, p + f"{f}_{k}", (0, 1, 0), *rng, armature=0.0005, damping=0.03, stiffness=spring)
            finger_joints[f].append(p + f"{f}_{k}")
            r = SVH_FINGER_RADIUS * (1.0 if k < 3 else 0.92)
            _el(b, "geom", name=p + f"{f}_{k}", type="capsule", fromto=(0, 0, 0.0, 0, 0, length - 0.3 * r), size=r,
                mass=0.03 if k == 1 else 0.02, rgba=_DARK_RGBA if k == 3 else _ROBOT_RGBA, condim="4",
                friction="1.0 0.01 0.001")
            if k == 3:
                site = p + f"{f}_tip"
                _el(b, "site", name=site, pos=(0.5 * r, 0, length - r), size=0.004, rgba="1 1 0 0.6", group="5")
                tips.append(site)
            pos = (0, 0, length)
            parent = b
    # Thumb: opposition about the palm's long axis, then two flexion joints on one tendon.
    base = _body(palm, p + "thumb_opposition", pos=(0.004, 0.036, 0.026))
    _joint(base, p + "thumb_opposition", (0, 0, -1), *SVH_THUMB_OPPOSITION_RANGE, armature=0.001, damping=0.05)
    d0 = np.array([0.0, math.sin(SVH_THUMB_ANGLE), math.cos(SVH_THUMB_ANGLE)])
    meta = 0.032
    _el(base, "geom", name=p + "thumb_metacarpal", type="capsule", fromto=np.concatenate([[0, 0, 0], meta * d0]),
        size=0.0115, mass=0.06, rgba=_ROBOT_RGBA)
    q_thumb = _quat_axis_angle((1, 0, 0), -SVH_THUMB_ANGLE)  # local z along d0
    parent = base
    pos = meta * d0
    quat: Any = q_thumb
    thumb_joints = []
    for k, (length, rng, spring) in enumerate(zip((0.042, 0.032), SVH_THUMB_RANGES, SVH_THUMB_SPRINGS), start=1):
        b = _body(parent, p + f"thumb_{k}", pos=pos, quat=quat)
        _joint(b, p + f"thumb_{k}", (0, 1, 0), *rng, armature=0.0005, damping=0.03, stiffness=spring)
        thumb_joints.append(p + f"thumb_{k}")
        r = 0.0095 if k == 1 else 0.009
        _el(b, "geom", name=p + f"thumb_{k}", type="capsule", fromto=(0, 0, 0.0, 0, 0, length - 0.3 * r), size=r,
            mass=0.03, rgba=_DARK_RGBA if k == 2 else _ROBOT_RGBA, condim="4", friction="1.0 0.01 0.001")
        if k == 2:
            site = p + "thumb_tip"
            _el(b, "site", name=site, pos=(0.5 * r, 0, length - r), size=0.004, rgba="1 1 0 0.6", group="5")
            tips.insert(0, site)
        pos, quat, parent = (0, 0, length), None, b
    tendons = [
        (p + "thumb_flexion", [(j, 1.0) for j in thumb_joints]),
        (p + "index", [(j, 1.0) for j in finger_joints["index"]]),
        # Middle, ring and little finger share one drive, as a differential: each stops where it touches.
        (p + "fingers", [(j, 1.0) for f in ("middle", "ring", "little") for j in finger_joints[f]]),
    ]
    finger_range = _finger_tendon_range(list(SVH_JOINT_RANGES))
    thumb_range = _finger_tendon_range(list(SVH_THUMB_RANGES))
    fingers_range = (3 * finger_range[0], 3 * finger_range[1])
    acts = [
        _Actuator(p + "thumb_opposition", p + "thumb_opposition", 4.0, 0.15, SVH_THUMB_OPPOSITION_RANGE, 2.0),
        _Actuator(p + "thumb_flexion", p + "thumb_flexion", 4.0, 0.1, thumb_range, SVH_THUMB_FORCE, tendon=True),
        _Actuator(p + "index", p + "index", 4.0, 0.1, finger_range, SVH_INDEX_FORCE, tendon=True),
        _Actuator(p + "fingers", p + "fingers", 4.0, 0.2, fingers_range, SVH_FINGERS_FORCE, tendon=True),
    ]
    hand = {
        "type": "five_finger_hand",
        "palm_body": p + "palm",
        "actuators": [a.name for a in acts],
        "open": {p + "thumb_opposition": 0.0, p + "thumb_flexion": 0.0, p + "index": 0.0, p + "fingers": 0.0},
        "preshape": {p + "thumb_opposition": 1.45, p + "thumb_flexion": 0.15, p + "index": 0.25,
                     p + "fingers": 0.75},
        "close": {p + "thumb_opposition": 1.45, p + "thumb_flexion": thumb_range[1], p + "index": finger_range[1],
                  p + "fingers": fingers_range[1]},
        "index_actuator": p + "index",
        "max_opening": 0.09,
    }
    return _Parts(acts, [], tendons, tips, hand)


# ---------------------------------------------------------------------------------------------------
# Whole model


def _camera_xyaxes() -> tuple[np.ndarray, np.ndarray]:
    phi = math.radians(CAMERA_PITCH_DEG)
    x_cam = np.array([0.0, -1.0, 0.0])  # image right = robot's right
    y_cam = np.array([math.sin(phi), 0.0, math.cos(phi)])  # image up, tilted forward
    return x_cam, y_cam


def camera_intrinsics_dict(scale: float = CAMERA_SCALE) -> dict[str, float]:
    """Return the Kinect v2 colour intrinsics resized by ``scale`` (the lead's CameraIntrinsics rule)."""
    k = KINECT_FULL
    return {
        "width": int(round(k["width"] * scale)),
        "height": int(round(k["height"] * scale)),
        "fx": k["fx"] * scale,
        "fy": k["fy"] * scale,
        "cx": (k["cx"] + 0.5) * scale - 0.5,
        "cy": (k["cy"] + 0.5) * scale - 0.5,
    }


def collision_excludes(configuration: str = "default") -> list[tuple[str, str]]:
    """Return the body pairs whose contacts the model ignores (they overlap by construction)."""
    pairs = []
    for side, hand in zip(("left", "right"), CONFIGURATIONS[configuration][:2]):
        pairs.append(("torso", f"{side}_shoulder_pitch_link"))
        if hand == "gripper":
            pairs += [(f"{side}_palm", f"{side}_finger_{f}_1") for f in "ab"]
    return pairs


def _torso_top() -> float:
    return SHOULDER_HEIGHT + TORSO_ABOVE_SHOULDER


def _head_span() -> tuple[float, float]:
    """Return the head box's bottom and top heights: above the neck, a little above the camera."""
    lo, hi = _torso_top() + NECK_LENGTH, CAMERA_POS[2] + 0.03
    if hi - lo < 0.08:
        raise ValueError(f"no room for the head between the torso (top {lo - NECK_LENGTH:.3f} m) and the camera")
    return lo, hi


def build_mjcf(configuration: str = "default") -> str:
    """Return the MJCF text of ``configuration`` ("default" or "swapped")."""
    left_hand, right_hand, functional = CONFIGURATIONS[configuration]
    root = ET.Element("mujoco", model=f"regrasp_{configuration}")
    _el(root, "compiler", angle="radian", autolimits="true")
    # Grasp-holding contact settings (measured in tests/robot/test_hands.py against MuJoCo's defaults):
    # elliptic friction cones with a high impedance ratio make static friction stiff enough that a
    # squeezed object does not creep out of the hand.
    _el(root, "option", timestep="0.002", integrator="implicitfast", cone="elliptic", impratio="10",
        noslip_iterations="5")
    vis = _el(root, "visual")
    _el(vis, "quality", shadowsize="0")
    _el(vis, "global", offwidth="1280", offheight="960", azimuth="150", elevation="-20")
    _el(vis, "headlight", ambient="0.35 0.35 0.35", diffuse="0.6 0.6 0.6", specular="0.1 0.1 0.1")
    _el(vis, "map", znear="0.01")
    asset = _el(root, "asset")
    _el(asset, "texture", name="grid", type="2d", builtin="checker", rgb1="0.92 0.92 0.92", rgb2="0.82 0.82 0.84",
        width="256", height="256")
    _el(asset, "material", name="floor", texture="grid", texrepeat="8 8")
    _el(asset, "texture", name="sky", type="skybox", builtin="gradient", rgb1="0.78 0.84 0.9", rgb2="0.35 0.4 0.48",
        width="64", height="64")
    default = _el(root, "default")
    _el(default, "geom", friction="0.9 0.01 0.0005", solref="0.005 1", solimp="0.95 0.99 0.001")
    world = _el(root, "worldbody")
    _el(world, "light", name="key", pos="1.5 -1.0 3.0", dir="-0.5 0.3 -1", diffuse="0.5 0.5 0.5", castshadow="false")
    _el(world, "geom", name="floor", type="plane", size="3 3 0.05", material="floor")
    # Table (static): top surface at TABLE_HEIGHT.
    tx = TABLE_FRONT_X + TABLE_DEPTH / 2
    _el(world, "geom", name="table_top", type="box", pos=(tx, 0, TABLE_HEIGHT - 0.02),
        size=(TABLE_DEPTH / 2, TABLE_WIDTH / 2, 0.02), rgba="0.62 0.47 0.33 1", friction="0.8 0.01 0.0005")
    for i, (dx, dy) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1))):
        _el(world, "geom", name=f"table_leg{i}", type="box",
            pos=(tx + dx * (TABLE_DEPTH / 2 - 0.05), dy * (TABLE_WIDTH / 2 - 0.05), (TABLE_HEIGHT - 0.04) / 2),
            size=(0.025, 0.025, (TABLE_HEIGHT - 0.04) / 2), rgba="0.45 0.34 0.24 1")
    # Robot: a fixed pedestal, torso and head (Centauro's upper body on a stand).
    torso = _body(world, "torso", gravcomp=False)
    _el(torso, "geom", name="pedestal", type="box", pos=(-0.05, 0, 0.40), size=(0.10, 0.12, 0.40), mass=30.0,
        rgba=_DARK_RGBA)
    _el(torso, "geom", name="pelvis", type="box", pos=(-0.04, 0, 0.85), size=(0.11, 0.14, 0.05), mass=5.0,
        rgba=_DARK_RGBA)
    # The torso box runs from the pelvis to just above the shoulder axes (the shoulder housings sit in
    # its sides); the neck fills the gap up to the head, whose box ends a little above the camera (the
    # camera's pose is fixed by the perception data, the head is shaped around it).
    top, bottom = _torso_top(), _PELVIS_TOP
    _el(torso, "geom", name="torso", type="box", pos=(-0.03, 0, 0.5 * (top + bottom)),
        size=(0.105, 0.16, 0.5 * (top - bottom)), mass=12.0, rgba=_ROBOT_RGBA)
    _el(torso, "geom", name="chest_plate", type="box", pos=(0.076, 0, 0.5 * (top + bottom) + 0.015),
        size=(0.004, 0.11, min(0.09, 0.5 * (top - bottom) - 0.03)), mass=0.5, rgba=_ACCENT_RGBA, contype="0",
        conaffinity="0")
    head_lo, head_hi = _head_span()
    _el(torso, "geom", name="neck", type="cylinder", pos=(-0.02, 0, 0.5 * (top + head_lo)),
        size=(0.035, 0.5 * (head_lo - top)), mass=0.8, rgba=_DARK_RGBA)
    _el(torso, "geom", name="head", type="box", pos=(-0.01, 0, 0.5 * (head_lo + head_hi)),
        size=(0.08, 0.085, 0.5 * (head_hi - head_lo)), mass=2.5, rgba=_ROBOT_RGBA)
    # Kinect v2 body on the head's front, pitched down with the optical axis.
    phi = math.radians(CAMERA_PITCH_DEG)
    q_kinect = _quat_axis_angle((0, 1, 0), phi)
    _el(torso, "geom", name="kinect", type="box", pos=(CAMERA_POS[0] - 0.015, 0, CAMERA_POS[2]), quat=q_kinect,
        size=(0.022, 0.125, 0.018), mass=0.9, rgba="0.08 0.08 0.09 1")
    x_cam, y_cam = _camera_xyaxes()
    intr = camera_intrinsics_dict()
    pixel = 1e-5  # MuJoCo needs a sensor size for explicit intrinsics; it only sets the units
    cam = _el(torso, "camera", name="head_rgbd", mode="fixed", pos=CAMERA_POS, xyaxes=np.concatenate([x_cam, y_cam]),
              resolution=(intr["width"], intr["height"]), sensorsize=(intr["width"] * pixel, intr["height"] * pixel),
              focalpixel=(intr["fx"], intr["fy"]),
              principalpixel=((intr["width"] - 1) / 2 - intr["cx"], (intr["height"] - 1) / 2 - intr["cy"]))
    del cam
    # The optical frame in OpenCV convention (x right, y down, z forward) as a site.
    R_world_cv = np.stack([x_cam, -y_cam, np.cross(x_cam, y_cam) * -1.0], axis=1)
    _el(torso, "site", name="head_rgbd_optical", pos=CAMERA_POS, quat=_quat_from_matrix(R_world_cv), size=0.01,
        rgba="0 0 1 0.5", group="4")

    actuators: list[_Actuator] = []
    couplings: list[tuple[str, str, float]] = []
    tendons: list[tuple[str, list[tuple[str, float]]]] = []
    for side, hand in (("left", left_hand), ("right", right_hand)):
        tmp = ET.Element("tmp")
        palm, arm_acts = _arm(tmp, side)
        parts = _gripper(palm, side) if hand == "gripper" else _svh(palm, side)
        if side == "left":
            _mirror(tmp)
        for child in list(tmp):
            torso.append(child)
        actuators += arm_acts + parts.actuators
        couplings += parts.couplings
        tendons += parts.tendons
    # Bodies welded to the world are not filtered against their children by MuJoCo, and the gripper's
    # proximal phalanges sit on a scissor link: exclude the pairs that touch by construction.
    contact = _el(root, "contact")
    for b1, b2 in collision_excludes(configuration):
        _el(contact, "exclude", body1=b1, body2=b2)
    eq = _el(root, "equality")
    for j1, j2, coef in couplings:
        _el(eq, "joint", name=f"couple_{j1}", joint1=j1, joint2=j2, polycoef=(0, coef, 0, 0, 0))
    tendon_el = _el(root, "tendon")
    for name, members in tendons:
        fixed = _el(tendon_el, "fixed", name=name)
        for joint, coef in members:
            _el(fixed, "joint", joint=joint, coef=coef)
    act = _el(root, "actuator")
    for a in actuators:
        _el(act, "position", name=a.name, joint=None if a.tendon else a.target, tendon=a.target if a.tendon else None,
            kp=a.kp, kv=a.kv, ctrlrange=a.ctrlrange,
            forcerange=(-a.forcerange, a.forcerange) if a.forcerange > 0 else None)
    ET.indent(root, space="  ")
    header = (
        f"<!-- Generated by regrasp.robot.mjcf_builder ({configuration}); do not edit by hand: change the builder\n"
        "     and run `python -m regrasp.robot.mjcf_builder`. -->\n"
    )
    return header + ET.tostring(root, encoding="unicode") + "\n"


def _collision_spheres(
    m: Any, d: Any, geoms: list[int], carrier: dict[int, int], *, fine: bool = True
) -> list[dict[str, Any]]:
    """Return spheres covering ``geoms``, each expressed in the frame of ``carrier[geom]``'s body."""
    import mujoco

    spheres: list[dict[str, Any]] = []
    for g in geoms:
        body = carrier[g]
        R_wb = d.xmat[body].reshape(3, 3)
        R_bg = R_wb.T @ d.geom_xmat[g].reshape(3, 3)
        p_bg = R_wb.T @ (d.geom_xpos[g] - d.xpos[body])
        for c, r in _geom_spheres(int(m.geom_type[g]), m.geom_size[g], fine=fine):
            spheres.append({
                "body": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body),
                "center": [round(float(v), 5) for v in p_bg + R_bg @ c],
                # Rounded up, with room for the centre's rounding, so the cover stays conservative.
                "radius": math.ceil((float(r) + 1e-5) * 1e5) / 1e5,
                "geom": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g),
            })
    return spheres


def _arm_spheres(m: Any, d: Any, side: str, palm_body: str) -> list[dict[str, Any]]:
    """Spheres covering every colliding geom of one arm and its hand.

    Hand geoms below the palm are covered in the hand's zero (open) configuration and carried by the
    palm body, so that planning sees a rigid hand on the arm's last link.
    """
    import mujoco

    palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, palm_body)
    geoms, carrier = [], {}
    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if not name.startswith(side + "_") or not _collides(m, g):
            continue
        b = int(m.geom_bodyid[g])
        geoms.append(g)
        carrier[g] = palm if _is_descendant(m, b, palm) else b
    return _collision_spheres(m, d, geoms, carrier)


def _collides(m: Any, g: int) -> bool:
    return bool(m.geom_contype[g] != 0 or m.geom_conaffinity[g] != 0)


def _is_descendant(m: Any, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(m.body_parentid[body])
    return False


def _geom_spheres(gtype: int, size: np.ndarray, *, fine: bool = True) -> list[tuple[np.ndarray, float]]:
    """Return (centre in the geom frame, radius) of spheres whose union covers the geom.

    Covers are conservative (never smaller than the geom) and tight to a few millimetres on the
    arm and hand: a capsule of radius r gets spheres at spacing s <= r (thin finger capsules 2r) with
    radius hypot(r, s / 2) (the end spheres too: one of radius r alone would leave the side next to
    the cap uncovered); a box is cut into cells, one layer across its thinnest side, each covered
    by the sphere through its corners. ``fine`` halves the cells along the other sides of boxes at
    least 3 cm thick (palms), where a cube cell's sphere would stand out by a centimetre.
    """
    import mujoco

    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return [(np.zeros(3), float(size[0]))]
    if gtype in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        r, h = float(size[0]), float(size[1])
        if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
            # One sphere per slice of height 2 * half through the slice's rim circles.
            n = max(1, math.ceil(h / r))
            hs = h / n
            return [(np.array([0.0, 0.0, -h + (2 * i + 1) * hs]), math.hypot(r, hs)) for i in range(n)]
        spacing = r if r >= 0.02 else 2.0 * r
        n = max(1, math.ceil(2 * h / spacing))
        s = 2 * h / n
        rad = math.hypot(r, s / 2)
        return [(np.array([0.0, 0.0, -h + i * s]), rad) for i in range(n + 1)]
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        half = np.asarray(size[:3], dtype=float)
        thin = int(np.argmin(half))
        in_plane = 1.0 if fine and half[thin] >= 0.015 else 2.0
        target = [max(in_plane * float(half[thin]), 0.008)] * 3
        target[thin] = 2.0 * float(half[thin])
        counts = [max(1, math.ceil(2 * float(e) / t - 1e-9)) for e, t in zip(half, target)]
        steps = [2 * float(e) / c for e, c in zip(half, counts)]
        rad = 0.5 * math.sqrt(sum(st * st for st in steps))
        out = []
        for i in range(counts[0]):
            for j in range(counts[1]):
                for k in range(counts[2]):
                    c = np.array([-half[0] + (i + 0.5) * steps[0], -half[1] + (j + 0.5) * steps[1],
                                  -half[2] + (k + 0.5) * steps[2]])
                    out.append((c, rad))
        return out
    raise ValueError(f"no sphere cover for geom type {gtype}")


def _gripper_opening_table(xml: str, side: str, n: int = 17) -> dict[str, Any]:
    """Finger-drive targets and the opening they give in the grasp plane (z_g = 0), fingers straight.

    In free space the tendon moves the proximal joints alone (the distal springs hold the rest
    straight), so a target t puts each finger at q1 = t. The opening is the distance along x_g
    between finger C's inner pad face and those of A and B where they cross the grasp plane.
    """
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    p = f"{side}_"
    grasp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, p + "grasp")
    lo = GRIPPER_JOINT_RANGES[0][0]
    targets = np.linspace(lo, 0.6, n)
    widths = []
    for t in targets:
        for f in "abc":
            d.joint(p + f"finger_{f}_1").qpos[0] = t
        mujoco.mj_kinematics(m, d)
        o = d.site_xpos[grasp]
        R = d.site_xmat[grasp].reshape(3, 3)
        x_at_plane = {}
        for f in "abc":
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, p + f"finger_{f}_1")
            Rg = d.geom_xmat[g].reshape(3, 3)
            toward_centre = 1.0 if f == "c" else -1.0
            p0 = d.geom_xpos[g] + toward_centre * m.geom_size[g][0] * Rg[:, 0]
            direction = Rg[:, 2]
            s = float((o - p0) @ R[:, 2]) / float(direction @ R[:, 2])
            x_at_plane[f] = float((p0 + s * direction - o) @ R[:, 0])
        widths.append(max(0.0, min(x_at_plane["a"], x_at_plane["b"]) - x_at_plane["c"]))
    return {
        "actuators": [p + f"finger_{f}" for f in "abc"],
        "targets": [round(float(t), 5) for t in targets],
        "widths": [round(w, 5) for w in widths],
    }


def build_description(configuration: str = "default") -> dict[str, Any]:
    """Return the robot description dictionary of ``configuration`` (see regrasp.robot.description)."""
    import mujoco

    left_hand, right_hand, functional = CONFIGURATIONS[configuration]
    xml = build_mjcf(configuration)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    arms: dict[str, Any] = {}
    for side, hand in (("left", left_hand), ("right", right_hand)):
        p = f"{side}_"
        tmp = ET.Element("tmp")
        palm, arm_acts = _arm(tmp, side)
        parts = _gripper(palm, side) if hand == "gripper" else _svh(palm, side)
        hand_desc = dict(parts.hand)
        hand_desc["fingertip_sites"] = parts.fingertips
        if hand == "gripper":
            hand_desc["opening"] = _gripper_opening_table(xml, side)
        arms[side] = {
            "role": "functional" if side == functional else "supportive",
            "joints": [p + name for name, *_ in _ARM_JOINTS],
            "actuators": [a.name for a in arm_acts],
            "base_body": "torso",
            "ee_site": p + "ee",
            "grasp_site": p + "grasp",
            "pregrasp_offset": 0.10,
            # Elbow bent, forearm forward above the table, hand in front of the chest.
            "home": list(HOME_POSE),
            "hand": hand_desc,
            "collision_spheres": _arm_spheres(m, d, side, p + "palm"),
        }
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    static_geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == torso and _collides(m, g)]
    return {
        "name": f"regrasp_{configuration}",
        "mjcf": f"robot_{configuration}.xml",
        "supportive_arm": "right" if functional == "left" else "left",
        "functional_arm": functional,
        "arms": arms,
        "camera": {
            "name": "head_rgbd",
            "optical_site": "head_rgbd_optical",
            # Columns: the OpenCV optical axes expressed in MuJoCo's camera frame (x right, y up, z back).
            "R_mjcam_opencv": [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        },
        "table": {"geom": "table_top", "height": TABLE_HEIGHT},
        "collision_exclude": [list(pair) for pair in collision_excludes(configuration)],
        "static_geoms": [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in static_geoms]
        + ["table_top"] + [f"table_leg{i}" for i in range(4)],
        "static_collision_spheres": _collision_spheres(
            m, d, static_geoms, {g: torso for g in static_geoms}, fine=False
        ),
    }


def write_assets(directory: Path = ASSETS_DIR) -> list[Path]:
    """Write every configuration's MJCF and description JSON into ``directory``; return the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in CONFIGURATIONS:
        xml_path = directory / f"robot_{name}.xml"
        xml_path.write_text(build_mjcf(name))
        json_path = directory / f"{name}.json"
        json_path.write_text(json.dumps(build_description(name), indent=1) + "\n")
        paths += [xml_path, json_path]
    return paths


if __name__ == "__main__":  # pragma: no cover
    for path in write_assets():
        print(path)
