"""The supportive hand's geometry as the grasp sampler sees it: opening range, pads, palm, finger reach.

Read from the robot (:meth:`SupportGripper.from_robot`): the opening range from the description's
opening table (the widths the preshape can open to in the grasp plane), the palm and finger pad sizes
from the MJCF geoms of the hand's palm body and the finger links below it, the palm face's distance
from the grasp frame's origin along the approach axis. Everything in the grasp frame (DESIGN.md):
+z approach, +x closing, y across the finger pads.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from regrasp.errors import ConfigError, RobotDescriptionError
from regrasp.typing import FloatArray

__all__ = ["SupportGripper"]


@dataclass(frozen=True)
class SupportGripper:
    """Geometry of a (parallel-jaw-like) supportive gripper in its grasp frame, metres.

    Attributes:
        min_width: the narrowest object width the closed fingers still hold.
        max_width: the widest object width the hand closes around in its grasp plane.
        full_opening: the fingers' widest opening in the grasp plane (> max_width).
        preshape_margin: extra opening beyond the object width before closing (the ``margin`` of
            ``Hand.preshape_for_width``), up to ``full_opening``; the sampler checks the fingers'
            descent at that opening, so execute the grasp with the same margin.
        pad_width: finger pad size across the closing plane (along the grasp y axis).
        pad_height: finger pad contact length along the approach axis (z).
        finger_thickness: finger size along the closing axis (x), swept down outside the contacts.
        finger_reach: how far the fingers reach beyond the grasp plane along the approach (below the
            contacts for a top-down grasp).
        palm_offset: distance from the grasp origin back to the palm face, along -z.
        palm_size: (x, y) extent of the palm face.
        fingers_minus_x: y positions of the fingers closing from the -x side (the single opposing
            finger of a three-finger gripper, DESIGN.md), in the grasp frame.
        fingers_plus_x: y positions of the fingers closing from the +x side (its two-finger side).
    """

    min_width: float
    max_width: float
    full_opening: float
    preshape_margin: float
    pad_width: float
    pad_height: float
    finger_thickness: float
    finger_reach: float
    palm_offset: float
    palm_size: tuple[float, float]
    fingers_minus_x: tuple[float, ...] = (0.0,)
    fingers_plus_x: tuple[float, ...] = (0.0,)

    def preshape_opening(self, width: FloatArray) -> FloatArray:
        """Return the opening (N,) of the preshape around objects of ``width`` (N,) in the grasp plane."""
        return np.minimum(np.asarray(width, dtype=np.float64) + self.preshape_margin, self.full_opening)

    def __post_init__(self) -> None:
        values = {k: getattr(self, k) for k in ("min_width", "max_width", "pad_width", "pad_height",
                                                "finger_thickness", "palm_offset")}
        for k, v in values.items():
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"gripper {k}", expected="a finite length > 0", got=repr(v))
        for k in ("preshape_margin", "finger_reach"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"gripper {k}", expected="a finite length >= 0", got=repr(v))
        if not self.min_width < self.max_width < self.full_opening:
            raise ConfigError("gripper width range", expected="min_width < max_width < full_opening",
                              got=f"{self.min_width}, {self.max_width}, {self.full_opening}")
        for k in ("fingers_minus_x", "fingers_plus_x"):
            v = getattr(self, k)
            if len(v) == 0 or not all(np.isfinite(y) for y in v):
                raise ConfigError(f"gripper {k}", expected="at least one finite finger position", got=repr(v))
        if len(self.palm_size) != 2 or not all(np.isfinite(s) and s > 0 for s in self.palm_size):
            raise ConfigError("gripper palm_size", expected="two lengths > 0", got=repr(self.palm_size))

    @classmethod
    def from_robot(cls, robot: object, arm: str = "supportive", *, preshape_margin: float = 0.02,
                   width_clearance: float = 0.005) -> SupportGripper:
        """Return the geometry of the hand on ``arm`` of ``robot`` (a :class:`regrasp.robot.RobotModel`).

        ``max_width`` is the full opening in the grasp plane (from the opening table, at most the
        description's ``max_opening``) less ``width_clearance``.

        Raises:
            RobotDescriptionError: the hand has no opening table, or its palm body carries no box geom,
                or no box-shaped finger link hangs below the palm.
        """
        import mujoco

        from regrasp.robot.model import RobotModel

        if not isinstance(robot, RobotModel):
            raise ConfigError("robot", expected="a regrasp.robot.RobotModel", got=type(robot).__name__)
        desc = robot.arm(arm)
        hand = desc.hand
        if hand.opening is None:
            raise RobotDescriptionError(f"hand on arm {arm!r}", expected="an opening table", got="none")
        m = robot.model
        palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, hand.palm_body)
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, desc.grasp_site)
        if m.site_bodyid[site] != palm:
            raise RobotDescriptionError(f"grasp site {desc.grasp_site!r}",
                                        expected=f"on the palm body {hand.palm_body!r}",
                                        got=f"on body {m.body(int(m.site_bodyid[site])).name!r}")
        # Grasp frame in the palm frame: the site's pose (approach = the site's z axis).
        flat = np.zeros(9)
        mujoco.mju_quat2Mat(flat, m.site_quat[site])
        R_palm_grasp = flat.reshape(3, 3)
        p_site = m.site_pos[site]
        boxes = [g for g in np.flatnonzero(m.geom_bodyid == palm) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        if not boxes:
            raise RobotDescriptionError(f"palm body {hand.palm_body!r}", expected="a box geom (the palm)", got="none")
        g = boxes[0]
        half = m.geom_size[g]
        # Palm face: the box face nearest the grasp origin along the approach axis.
        corners = m.geom_pos[g] + half * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        along = (corners - p_site) @ R_palm_grasp[:, 2]
        palm_offset = float(-along.max())
        palm_x = float(np.ptp(corners @ R_palm_grasp[:, 0]))
        palm_y = float(np.ptp(corners @ R_palm_grasp[:, 1]))
        # Finger links: box geoms on bodies below the palm; the pad is the box face toward the object.
        below = [b for b in range(m.nbody) if b != palm and _is_descendant(m, b, palm)]
        box = mujoco.mjtGeom.mjGEOM_BOX
        fingers = [gg for gg in range(m.ngeom) if m.geom_bodyid[gg] in below and m.geom_type[gg] == box]
        if not fingers:
            raise RobotDescriptionError(f"hand on arm {arm!r}", expected="box-shaped finger links below the palm",
                                        got="none")
        sizes = m.geom_size[fingers]
        pad_width = float(2.0 * np.median(sizes[:, 1]))
        finger_thickness = float(2.0 * np.median(sizes[:, 0]))
        # The last link carries the pad that meets the object; its length is the contact length.
        pad_height = float(2.0 * sizes[:, 2].min())
        # Finger roots: the palm's child bodies carrying fingers, in the grasp frame (x splits the sides).
        roots = sorted({_root_below(m, int(m.geom_bodyid[gg]), palm) for gg in fingers})
        p_roots = (m.body_pos[roots] - p_site) @ R_palm_grasp
        minus = tuple(sorted(float(p[1]) for p in p_roots if p[0] < 0.0))
        plus = tuple(sorted(float(p[1]) for p in p_roots if p[0] > 0.0))
        if not minus or not plus:
            raise RobotDescriptionError(f"hand on arm {arm!r}", expected="fingers on both sides of the grasp's x axis",
                                        got=f"{len(minus)} on -x, {len(plus)} on +x")
        widths = np.asarray(hand.opening.widths, dtype=np.float64)
        return cls(
            min_width=float(widths.min()),
            max_width=float(min(widths.max(), hand.max_opening) - width_clearance),
            full_opening=float(min(widths.max(), hand.max_opening)),
            preshape_margin=preshape_margin,
            pad_width=pad_width,
            pad_height=pad_height,
            finger_thickness=finger_thickness,
            # The pad is centred on the contact: half of it reaches beyond the grasp plane.
            finger_reach=0.5 * pad_height,
            palm_offset=palm_offset,
            palm_size=(palm_x, palm_y),
            fingers_minus_x=minus,
            fingers_plus_x=plus,
        )

    @staticmethod
    @functools.cache
    def default() -> SupportGripper:
        """Return the supportive hand of the default robot (read once per process)."""
        from regrasp.robot.model import RobotModel

        return SupportGripper.from_robot(RobotModel.default())


def _is_descendant(m: object, body: int, ancestor: int) -> bool:
    parent = m.body_parentid  # type: ignore[attr-defined]
    b = int(body)
    while b > 0:
        if b == ancestor:
            return True
        b = int(parent[b])
    return False


def _root_below(m: object, body: int, palm: int) -> int:
    """Return the ancestor of ``body`` (or itself) whose parent is ``palm``."""
    parent = m.body_parentid  # type: ignore[attr-defined]
    b = int(body)
    while int(parent[b]) != palm:
        b = int(parent[b])
    return b
