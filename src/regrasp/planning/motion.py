"""Collision-checked joint-space motions of both arms between waypoints, with RRT-Connect where needed.

:func:`plan_motion` moves the arms whose start and goal differ (7 or 14 joints) while the others hold
still. It first tries the straight joint-space segment; where that collides it plans with OMPL's
RRT-Connect (``ompl`` package) in the joint space of the moving arms, optionally shortcuts the path, and
re-checks the result. A path is a list of waypoints; the motion between two waypoints is their linear
joint-space interpolation, which every check samples with a largest joint step of ``resolution``.

What a configuration is checked against (valid when the smallest gap is >= ``clearance``):

* both arms with each other and the static world (:meth:`PlanningWorld.arm_clearance`);
* a held object (:class:`HeldObject`, carried rigidly by one hand) against the static world and the arm
  links: never against the hand that holds it (its palm and the wrist links right behind it, as in
  :meth:`PlanningWorld.object_clearance`), and against the other hand unless ``ignore_hand_object``;
* an object lying on the table (``obstacles_obj``) against every arm link, the hands included unless
  ``ignore_hand_object`` (the caller's last approach segment, pregrasp -> grasp, touches it on purpose:
  check it with :func:`check_path`).

Contact that is meant to be (the object lies on the table at the start of a lift, a hand waits at its
pregrasp next to the object, which the conservative sphere covers already overlap) is ``endpoint_contact``:
each object part may then come as near as it is at the start or goal (less a small slack) and no nearer;
the arms' own clearance is never relaxed.

The object checks use the collision model's geom clusters as bounding spheres and go down to the
spheres only where a cluster comes near, so a whole segment is checked in a few batched calls. The
straight segment and the RRT's motion validator scan a segment's samples spread out, in growing batches,
and stop at the first one in collision.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np

from regrasp.config import option
from regrasp.errors import ConfigError, NoPathError, OptionalDependencyError, UnknownNameError
from regrasp.geometry.norms import vector_norms
from regrasp.geometry.transforms import check_pose
from regrasp.planning.feasibility import (
    _FUNCTIONAL_LINKS_NEAR_OBJECT,
    _SUPPORT_LINKS_NEAR_OBJECT,
    ObjectSpheres,
    PlanningWorld,
)
from regrasp.typing import FloatArray, Pose, check_array

__all__ = ["HeldObject", "MotionConfig", "MotionPlan", "PathCheck", "check_path", "interpolate_path",
           "plan_motion"]

#: Joint values this far outside the limits (rad) still count as inside (IK solutions sit on them).
_LIMIT_TOLERANCE = 1e-6
#: Configurations per collision call: bounds the (B, spheres, ...) temporaries.
_BATCH = 256
#: (configuration, cluster) rows refined sphere by sphere at a time.
_REFINE_ROWS = 2048
#: Name of the arms' own part of the check (never relaxed).
_ARMS = "arms with each other and the world"
#: With ``check_path(arms_from_start=True)``: how much nearer than at the start the arms may come (m).
ARMS_START_SLACK = 0.002
#: ... and within how far of the start (rad, the largest joint's displacement) the start's depth below the clearance
#: is allowed: it shrinks linearly to nothing there (the slack stays), so that a path out of a contact must leave
#: it, not slide along in it (a supportive hand going home from a spray-bottle handover at -38 mm was let through
#: at -40 mm the whole way).
ARMS_START_RADIUS = 0.2
#: States in the first batch of a segment scan (then 2x, 4x, ...).
_FIRST_SCAN = 8


@dataclass(frozen=True)
class MotionConfig:
    """Options of the motion planner."""

    resolution: float = option(0.02, "Largest joint step (rad) between checked configurations along a segment.")
    clearance: float = option(0.0, "Smallest gap (m) a path must keep to everything it is checked against.")
    planner_time: float = option(1.0, "RRT-Connect's time limit (s); with planner_iterations, a ceiling ten times "
                                 "this that only a machine many times slower than this one reaches.")
    planner_iterations: int = option(
        60, "RRT-Connect's budget in iterations (0: planner_time alone). Counted, not timed, it gives the same path "
        "for the same seed at any machine load: a 1 s limit let a loaded machine (one iteration 40 ms) fail "
        "problems an idle one solved, so trials gave other outcomes run to run.")
    simplify: bool = option(True, "Shortcut the RRT-Connect path (OMPL's PathSimplifier: vertex shortcuts).")
    partial_shortcuts: bool = option(
        False, "After the vertex shortcuts, also OMPL's shortcuts between points inside edges and a second vertex "
        "pass: on the 11 RRT-Connect paths of 6 spray trials they made the paths 4% shorter in joint space (the "
        "same 3 waypoints) for 36% more planning CPU.")
    contact_slack: float = option(
        0.005, "With endpoint_contact: how much nearer than at its start or goal an object may come (m).")
    planner_range: float = option(
        0.0, "RRT-Connect's extension step (rad, joint-space Euclidean); 0 = OMPL's default (a fifth of the "
        "joint space's extent).")
    reference_checks: bool = option(
        False, "Check every state with the full clearances of the reference collision path (slow; the same "
        "verdicts, hence the same paths: for comparisons).", cli=False)
    exact_clearance: bool = option(
        False, "Report min_clearance exactly: every checked state's gaps in full (about twice the cost of the "
        "verdicts). Off, the states along a path are only decided (the same verdicts, hence the same paths) "
        "and min_clearance is a lower bound of the smallest gap where the path is valid.", cli=False)

    def __post_init__(self) -> None:
        if not (self.resolution > 0 and self.planner_time > 0 and self.planner_range >= 0
                and math.isfinite(self.clearance) and self.contact_slack >= 0 and self.planner_iterations >= 0):
            raise ConfigError("MotionConfig", expected="resolution > 0, planner_time > 0, planner_range >= 0, "
                              "finite clearance, contact_slack >= 0, planner_iterations >= 0",
                              got=f"{self.resolution}, {self.planner_time}, {self.planner_range}, {self.clearance}, "
                              f"{self.contact_slack}")


class HeldObject(NamedTuple):
    """An object carried rigidly by a hand.

    spheres: its sphere cover (object frame), :func:`regrasp.planning.feasibility.object_spheres`.
    T_grasp_obj: (4, 4) the object's pose in the holding arm's grasp frame.
    side: the arm that holds it; None = the supportive arm (``world.support_side``).
    """

    spheres: ObjectSpheres
    T_grasp_obj: Pose
    side: str | None = None


class MotionPlan(NamedTuple):
    """A collision-checked joint-space path.

    path: side -> (K, 7) waypoints of every arm (same K); row 0 is the start, row K-1 the goal; the motion
        between rows is their linear interpolation.
    planner: "straight" (K = 2) or "rrt_connect".
    seconds: compute time of :func:`plan_motion`.
    min_clearance: the smallest gap (m) over every checked configuration of the path (a lower bound where
        nothing is near, and along the path unless ``MotionConfig.exact_clearance``; below the clearance, even
        negative, where ``endpoint_contact`` let an object touch).
    """

    path: dict[str, FloatArray]
    planner: str
    seconds: float
    min_clearance: float


class PathCheck(NamedTuple):
    """Verdict of :func:`check_path`.

    ok: every checked configuration is valid (keeps the clearance, or its relaxed floor).
    min_clearance: the smallest gap (m) over the checked configurations, up to the first invalid one (a lower
        bound of it unless ``MotionConfig.exact_clearance``: the verdicts are exact either way).
    first_bad_index: -1 when ok; else the first row i whose configuration, or the segment from row i-1 to
        it, has a configuration below the clearance (0: the first row itself).
    blocking: "" when ok; else the part of the check that the first invalid configuration violates and its gap
        there, e.g. "held object with the arms at -39 mm" (the part names of the planner's checks: the arms
        with each other and the world, the held object with the world or the arms, the object on the table
        with the arms).
    """

    ok: bool
    min_clearance: float
    first_bad_index: int
    blocking: str = ""


# ------------------------------------------------------------------------------------------ the check


class _Checker:
    """Clearance of configurations of the moving arms, the others held at fixed values."""

    def __init__(self, world: PlanningWorld, fixed: Mapping[str, FloatArray], moving: tuple[str, ...], *,
                 held: HeldObject | None, obstacles_obj: tuple[ObjectSpheres, Pose] | None,
                 ignore_hand_object: bool, threshold: float, reference: bool = False) -> None:
        self.world = world
        self.reference = reference
        self.sides = (world.support_side, world.functional_side)
        self.fixed = {s: np.asarray(fixed[s], dtype=np.float64) for s in self.sides}
        self.moving = moving
        self.threshold = threshold
        self.floors: dict[str, float] = {}  # part name -> smallest valid gap, where not the threshold
        # (x0, the arms' floor there, the floor from ARMS_START_RADIUS on): allow_arms_from
        self._arms_start: tuple[FloatArray, float, float] | None = None
        cm = world.collision
        self._arm_index = {s: cm.arm_names.index(s) for s in self.sides}
        near = {world.support_side: _SUPPORT_LINKS_NEAR_OBJECT, world.functional_side: _FUNCTIONAL_LINKS_NEAR_OBJECT}
        last = {s: len(world.kinematics[s].link_names) - 1 for s in self.sides}

        def clusters(exclude: set[str]) -> np.ndarray:
            """Cluster indices of both arms without the hand links of the sides in ``exclude``."""
            keep = np.ones(len(cm.cluster_arm), dtype=bool)
            for s in exclude:
                keep &= ~((cm.cluster_arm == self._arm_index[s]) & (cm.cluster_link > last[s] - near[s]))
            return np.flatnonzero(keep)

        # The arms that hold still: their link frames (and a held object's grasp pose) once for every check.
        self._still_frames = {s: world.kinematics[s].link_frames(self.fixed[s][None]) for s in self.sides
                              if s not in moving}
        self._still_grasp = {s: world.grasp_poses(s, self.fixed[s][None]) for s in self._still_frames}
        self.held = held
        if held is not None:
            hside = held.side or world.support_side
            if hside not in self.sides:
                raise UnknownNameError("held object's side", expected=f"one of {list(self.sides)}", got=hside)
            self._held_side = hside
            self._T_grasp_obj = check_pose("held.T_grasp_obj", held.T_grasp_obj)
            self._held_clusters = clusters(set(self.sides) if ignore_hand_object else {hside})
        self.obstacle = obstacles_obj
        if obstacles_obj is not None:
            sph, T = obstacles_obj
            T = check_pose("obstacles_obj pose", T)
            T_base_obj = world.T_base_world @ T
            self._obstacle_centers = sph.centers @ T_base_obj[:3, :3].T + T_base_obj[:3, 3]  # (K, 3) base frame
            self._obstacle_clusters = clusters(set(self.sides) if ignore_hand_object else set())

    # q: side -> (B, 7) of both arms
    def full(self, x: FloatArray) -> dict[str, FloatArray]:
        """Return both arms' configurations (B, 7) for moving-arm states x: (B, 7 * len(moving))."""
        B = x.shape[0]
        q: dict[str, FloatArray] = {s: np.repeat(self.fixed[s][None], B, axis=0) for s in self.sides}
        for i, s in enumerate(self.moving):
            q[s] = x[:, 7 * i: 7 * i + 7]
        return q

    def _frames(self, q: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
        """Return side -> (B, L, 4, 4) link frames of configurations from :meth:`full` (still arms: a view)."""
        B = q[self.sides[0]].shape[0]
        out = {}
        for s in self.sides:
            F = self._still_frames.get(s)
            out[s] = (np.broadcast_to(F, (B, *F.shape[1:])) if F is not None
                      else self.world.kinematics[s].link_frames(q[s]))
        return out

    def _grasp(self, side: str, q: FloatArray) -> FloatArray:
        """Return (B, 4, 4) world grasp poses of ``side`` for its configurations q: (B, 7) from :meth:`full`."""
        T = self._still_grasp.get(side)
        if T is not None:
            return np.broadcast_to(T, (q.shape[0], 4, 4))
        return self.world.grasp_poses(side, q)

    def _arms(self, q: Mapping[str, FloatArray], frames: Mapping[str, FloatArray], floor: float | None) -> FloatArray:
        """:meth:`PlanningWorld.arm_clearance` of ``q`` from its link frames (computed once for every part)."""
        return self.world.collision.check(q, floor=floor, link_frames=frames).clearance

    def parts(self, q: Mapping[str, FloatArray], *, verdict: bool = False) -> dict[str, FloatArray]:
        """Return the gaps (B,) of every part of the check, by name.

        verdict: only whether each part's gap is at or above its floor counts (see :meth:`valid`); the
            gaps keep that verdict exactly, and the parts after a configuration's first invalid one are
            left out for it (reported as +inf).
        """
        w = self.world
        q_s, q_f = q[w.support_side], q[w.functional_side]
        if verdict and not self.reference:
            return self._parts_verdict(q)
        if self.reference:
            out = {_ARMS: w.arm_clearance(q_s, q_f, reference=True)}
            frames = {s: w.kinematics[s].link_frames(q[s]) for s in self.sides}  # (B, L, 4, 4) base frame
        else:
            frames = self._frames(q)
            out = {_ARMS: self._arms(q, frames, None)}
        if self.held is None and self.obstacle is None:
            return out
        if self.held is not None:
            T_base_grasp = w.T_base_world @ self._grasp(self._held_side, q[self._held_side])
            T = T_base_grasp @ self._T_grasp_obj  # (B, 4, 4) base frame
            sph = self.held.spheres
            c = np.einsum("bij,kj->bki", T[:, :3, :3], sph.centers) + T[:, None, :3, 3]  # (B, K, 3)
            gap = np.full(c.shape[0], np.inf)
            for fld in w.collision.fields:
                d = fld.distance(c.reshape(-1, 3)).reshape(c.shape[:2]) - sph.radii
                gap = np.minimum(gap, d.min(axis=1))
            out["held object with the world"] = gap
            out["held object with the arms"] = self._object_arm_gap(frames, c, sph.radii, self._held_clusters)
        if self.obstacle is not None:
            B = q_s.shape[0]
            c = np.broadcast_to(self._obstacle_centers, (B, *self._obstacle_centers.shape))
            out["object on the table with the arms"] = self._object_arm_gap(frames, c, self.obstacle[0].radii,
                                                                          self._obstacle_clusters)
        return out

    def _parts_verdict(self, q: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
        """:meth:`parts` for verdicts: each part's check stops at its floor, and only still-valid rows go on."""
        w = self.world
        sides = (w.support_side, w.functional_side)
        B0 = q[sides[0]].shape[0]
        floor = self._arms_floor(np.concatenate([q[s] for s in self.moving], axis=1) if self.moving
                                 else np.zeros((B0, 0)))
        frames = self._frames(q)
        # The check stops at a single floor (only its verdict is exact): rows with floors of their own (near a
        # start in contact) are checked exactly.
        top = float(floor.max()) if len(floor) else self.threshold
        arms = self._arms(q, frames, top if np.all(floor == top) else None)
        out = {_ARMS: arms}
        if self.held is None and self.obstacle is None:
            return out
        B = len(arms)
        live = np.flatnonzero(arms >= floor)
        names = []
        if self.held is not None:
            names += ["held object with the world", "held object with the arms"]
        if self.obstacle is not None:
            names.append("object on the table with the arms")
        for name in names:
            out[name] = np.full(B, np.inf)
        if not len(live):
            return out
        ql = {s: q[s][live] for s in sides}
        if len(live) < B:
            frames = {s: F[:1] if F.strides[0] == 0 else F[live] for s, F in frames.items()}  # still: one row
            frames = {s: np.broadcast_to(F, (len(live), *F.shape[1:])) for s, F in frames.items()}
        if self.held is not None:
            T = w.T_base_world @ self._grasp(self._held_side, ql[self._held_side]) @ self._T_grasp_obj
            sph = self.held.spheres
            c = np.einsum("bij,kj->bki", T[:, :3, :3], sph.centers) + T[:, None, :3, 3]  # (b, K, 3)
            gap = np.full(len(live), np.inf)
            for fld in w.collision.fields:
                d = fld.distance(c.reshape(-1, 3)).reshape(c.shape[:2]) - sph.radii
                gap = np.minimum(gap, d.min(axis=1))
            name = "held object with the world"
            out[name][live] = gap
            keep = gap >= self.floors.get(name, self.threshold)
            live, c = live[keep], c[keep]
            frames = {s: F[keep] for s, F in frames.items()}
            name = "held object with the arms"
            if len(live):
                out[name][live] = self._object_arm_gap(frames, c, sph.radii, self._held_clusters,
                                                       floor=self.floors.get(name, self.threshold))
                keep = out[name][live] >= self.floors.get(name, self.threshold)
                live = live[keep]
                frames = {s: F[keep] for s, F in frames.items()}
        if self.obstacle is not None and len(live):
            name = "object on the table with the arms"
            c = np.broadcast_to(self._obstacle_centers, (len(live), *self._obstacle_centers.shape))
            out[name][live] = self._object_arm_gap(frames, c, self.obstacle[0].radii, self._obstacle_clusters,
                                                   floor=self.floors.get(name, self.threshold))
        return out

    def _object_arm_gap(self, frames: Mapping[str, FloatArray], centers: FloatArray, radii: FloatArray,
                        clusters: np.ndarray, *, floor: float | None = None) -> FloatArray:
        """Return (B,) the smallest gap of object spheres (B, K, 3) to the arm spheres of ``clusters``.

        Clusters whose bounding sphere stays farther than the threshold plus the model's margin count with
        their bounding gap (a lower bound); nearer ones sphere by sphere. With ``floor`` only those whose
        bounding gap is below the floor are refined: the verdict ``gap >= floor`` stays exact.
        """
        cm = self.world.collision
        B = centers.shape[0]
        cpos = np.empty((B, len(clusters), 3))
        for s in self.sides:
            sel = cm.cluster_arm[clusters] == self._arm_index[s]
            if np.any(sel):
                g = clusters[sel]
                T = frames[s][:, cm.cluster_link[g]]  # (B, G, 4, 4)
                cpos[:, sel] = np.einsum("bgij,gj->bgi", T[:, :, :3, :3], cm.cluster_center[g]) + T[:, :, :3, 3]
        d = vector_norms(centers[:, :, None, :] - cpos[:, None, :, :])
        bound = d - radii[None, :, None] - cm.cluster_radius[clusters][None, None, :]  # (B, K, G)
        near_cluster = bound.min(axis=1) < (self.threshold + cm.margin if floor is None else floor)  # (B, G)
        gap = np.where(near_cluster, np.inf, bound.min(axis=1)).min(axis=1, initial=np.inf)
        b_all, g_all = np.nonzero(near_cluster)
        for r0 in range(0, len(b_all), _REFINE_ROWS):  # (config, cluster) rows, in chunks: bounded temporaries
            b_idx, g_idx = b_all[r0: r0 + _REFINE_ROWS], g_all[r0: r0 + _REFINE_ROWS]
            members = cm.cluster_members[clusters[g_idx]]  # (R, Kmax), -1 padded
            valid = members >= 0
            m = np.where(valid, members, 0)
            arm = cm.sphere_arm[m]
            link = cm.sphere_link[m]
            pos = np.zeros(m.shape + (3,))
            for s in self.sides:
                sel = valid & (arm == self._arm_index[s])
                if np.any(sel):
                    rows = np.broadcast_to(b_idx[:, None], m.shape)[sel]
                    T = frames[s][rows, link[sel]]  # (n, 4, 4)
                    pos[sel] = np.einsum("nij,nj->ni", T[:, :3, :3], cm.sphere_center[m[sel]]) + T[:, :3, 3]
            dd = vector_norms(centers[b_idx][:, :, None, :] - pos[:, None, :, :])  # (R, K, Kmax)
            fine = dd - radii[None, :, None] - cm.sphere_radius[m][:, None, :]
            fine = np.where(valid[:, None, :], fine, np.inf).min(axis=(1, 2))
            np.minimum.at(gap, b_idx, fine)
        return gap

    def relax_to_endpoints(self, ends: list[FloatArray], slack: float) -> None:
        """Let every object part go as low as its gap at the given states (less ``slack``), if below the threshold.

        Where the object is meant to touch at the start or goal (it lies on the table, a hand is at its
        pregrasp, which the conservative sphere covers already overlap), the path may not bring it deeper.
        """
        self.relax_to_parts(self.parts(self.full(np.stack(ends))), slack)

    def relax_to_parts(self, parts: Mapping[str, FloatArray], slack: float) -> None:
        """:meth:`relax_to_endpoints` from the exact part gaps (B,) of the end states (:meth:`parts`)."""
        for name, gaps in parts.items():
            low = float(gaps.min())
            if name != _ARMS and low < self.threshold:
                self.floors[name] = low - slack

    def allow_arms_from(self, arms_gap: float, slack: float, x0: FloatArray) -> None:
        """Let the arms' own clearance go as low as ``arms_gap`` (at the start ``x0``, (d,)), less ``slack``, if
        below the threshold plus the slack (``arms_from_start``); the depth below the threshold is allowed only
        near the start, shrinking to nothing at ``ARMS_START_RADIUS`` from it, the slack everywhere
        (:meth:`_arms_floor`)."""
        if arms_gap < self.threshold + slack:  # in contact or within the slack of it
            self._arms_start = (np.asarray(x0, dtype=np.float64).copy(), min(self.threshold, arms_gap) - slack,
                                self.threshold - slack)

    def _arms_floor(self, x: FloatArray) -> FloatArray:
        """Return (B,) the arms' own floor at moving-arm states x: (B, d): the threshold, or after
        :meth:`allow_arms_from` the start's floor rising linearly over ``ARMS_START_RADIUS`` (rad) to the
        threshold less the slack."""
        if self._arms_start is None:
            return np.full(x.shape[0], self.floors.get(_ARMS, self.threshold))
        x0, low, far = self._arms_start
        reach = np.minimum(1.0, np.max(np.abs(x - x0[None]), axis=1) / ARMS_START_RADIUS)
        return low + (far - low) * reach

    def _floor(self, name: str, x: FloatArray) -> FloatArray | float:
        """Return part ``name``'s floor at moving-arm states x: (B, d) ((B,) for the arms' own part)."""
        return self._arms_floor(x) if name == _ARMS else self.floors.get(name, self.threshold)

    def margin_of(self, parts: Mapping[str, FloatArray], row: int, x: FloatArray) -> tuple[float, float, str]:
        """Return (margin, gap, name) of the part nearest to its floor in row ``row`` of exact part gaps, the
        row's state being x: (d,)."""
        floors = {k: float(np.asarray(self._floor(k, x[None])).ravel()[0]) for k in parts}
        name = min(parts, key=lambda k: float(parts[k][row]) - floors[k])
        gap = float(parts[name][row])
        return gap - floors[name], gap, name

    def evaluate(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return (gap, margin) (B,) of moving-arm states x: (B, d), in batches.

        gap: the smallest gap over every part; margin: the smallest part gap less that part's floor (the
        threshold, or lower after :meth:`relax_to_endpoints`); a state is valid when margin >= 0.
        """
        gap, margin = np.empty(x.shape[0]), np.empty(x.shape[0])
        for b0 in range(0, x.shape[0], _BATCH):
            xb = x[b0: b0 + _BATCH]
            parts = self.parts(self.full(xb))
            gap[b0: b0 + _BATCH] = np.min(np.stack(list(parts.values())), axis=0)
            margin[b0: b0 + _BATCH] = np.min(np.stack([v - self._floor(k, xb) for k, v in parts.items()]), axis=0)
        return gap, margin

    def decide(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return (gap, margin) (B,) like :meth:`evaluate`, from the verdict checks (with ``reference``, exact).

        margin >= 0 exactly where :meth:`evaluate`'s is (the verdicts of :meth:`valid`); gap is the smallest
        part gap where a state is valid only as a lower bound (each part's check stops once it is decided).
        """
        if self.reference:
            return self.evaluate(x)
        gap, margin = np.empty(x.shape[0]), np.empty(x.shape[0])
        for b0 in range(0, x.shape[0], _BATCH):
            xb = x[b0: b0 + _BATCH]
            parts = self.parts(self.full(xb), verdict=True)
            gap[b0: b0 + _BATCH] = np.min(np.stack(list(parts.values())), axis=0)
            margin[b0: b0 + _BATCH] = np.min(np.stack([v - self._floor(k, xb) for k, v in parts.items()]), axis=0)
        return gap, margin

    def valid(self, x: FloatArray) -> np.ndarray:
        """Return (B,) whether moving-arm states x: (B, d) are valid (every part at or above its floor).

        The same verdicts as ``evaluate(x)[1] >= 0``, from checks that stop at each part's floor (with
        ``reference``, from :meth:`evaluate` itself).
        """
        if self.reference:
            return self.evaluate(x)[1] >= 0.0
        ok = np.empty(x.shape[0], dtype=bool)
        for b0 in range(0, x.shape[0], _BATCH):
            xb = x[b0: b0 + _BATCH]
            parts = self.parts(self.full(xb), verdict=True)
            ok[b0: b0 + _BATCH] = np.all(np.stack([v >= self._floor(k, xb) for k, v in parts.items()]), axis=0)
        return ok

    def describe(self, x: FloatArray) -> tuple[float, float, str]:
        """Return (margin, gap, name) of the part of one state x: (d,) nearest to its floor."""
        return self.margin_of(self.parts(self.full(x[None])), 0, x)

    def segment_samples(self, a: FloatArray, b: FloatArray, resolution: float) -> FloatArray:
        """Return (n, d) states from a to b (a excluded, b included), largest joint step <= resolution."""
        n = max(1, int(math.ceil(float(np.max(np.abs(b - a))) / resolution - 1e-9)))
        t = np.arange(1, n + 1) / n
        return a[None] + t[:, None] * (b - a)[None]

    def scan(self, x: FloatArray, *, exact: bool = True) -> tuple[float, float]:
        """Return (smallest gap, smallest margin) of states x: (n, d), stopping at the first invalid one found.

        exact: the gaps of :meth:`evaluate`; else those of :meth:`decide` (the same verdicts, gaps of valid
        states as lower bounds).

        The states go in spread-out order (bit-reversed indices: the segment's middle, quarters, eighths,
        ...) in batches that double from a few states: a colliding segment usually shows it in the first
        batch, and configurations deep in collision are the expensive ones to check (every nearby sphere
        pair is refined), so few of them are ever evaluated.
        """
        order = _spread_order(len(x))
        low_gap = low_margin = math.inf
        b0, size = 0, _FIRST_SCAN
        check = self.evaluate if exact else self.decide
        while b0 < len(order):
            gap, margin = check(x[order[b0: b0 + size]])
            low_gap, low_margin = min(low_gap, float(gap.min())), min(low_margin, float(margin.min()))
            if not low_margin >= 0.0:
                break
            b0, size = b0 + size, 2 * size
        return low_gap, low_margin

    def segment_valid(self, a: FloatArray, b: FloatArray, resolution: float) -> bool:
        """Return whether every sample of the segment a -> b (b included) is valid.

        The samples go in the spread-out order of :meth:`scan`, in doubling batches, through :meth:`valid`,
        up to the first invalid one.
        """
        x = self.segment_samples(a, b, resolution)
        order = _spread_order(len(x))
        b0, size = 0, _FIRST_SCAN
        while b0 < len(order):
            if not np.all(self.valid(x[order[b0: b0 + size]])):
                return False
            b0, size = b0 + size, 2 * size
        return True


def _spread_order(n: int) -> np.ndarray:
    """Return 0..n-1 ordered by their bit-reversed value (a van der Corput sequence over the indices)."""
    bits = max(1, (n - 1).bit_length())
    idx = np.arange(n)
    rev = np.zeros(n, dtype=np.int64)
    for b in range(bits):
        rev |= ((idx >> b) & 1) << (bits - 1 - b)
    return idx[np.argsort(rev, kind="stable")]


# ------------------------------------------------------------------------------------------ inputs


def _configurations(world: PlanningWorld, name: str, value: Mapping[str, Any]) -> dict[str, FloatArray]:
    sides = (world.support_side, world.functional_side)
    if not isinstance(value, Mapping) or set(value) != set(sides):
        got = sorted(value) if isinstance(value, Mapping) else type(value).__name__
        raise UnknownNameError(f"{name} configurations", expected=f"a mapping with keys {list(sides)}", got=f"{got}")
    out = {}
    for s in sides:
        q = check_array(f"{name}['{s}']", value[s], (7,))
        lim = world.limits[s]
        bad = np.flatnonzero((q < lim[:, 0] - _LIMIT_TOLERANCE) | (q > lim[:, 1] + _LIMIT_TOLERANCE))
        if len(bad):
            j = int(bad[0])
            raise NoPathError(f"motion {name}", expected=f"arm '{s}' within its joint limits",
                              got=f"joint {j} at {q[j]:.4f} rad outside [{lim[j, 0]:.4f}, {lim[j, 1]:.4f}]")
        out[s] = q.copy()
    return out


def _require_valid(checker: _Checker, name: str, parts: Mapping[str, FloatArray], row: int, x: FloatArray) -> float:
    """Return the smallest gap of row ``row`` (state x: (d,)) of exact part gaps (:meth:`_Checker.parts`); raise
    where invalid."""
    margin, gap, part = checker.margin_of(parts, row, x)
    if not margin >= 0.0:
        hint = ("pass endpoint_contact=True where the object is meant to touch there (lying on the table, a hand "
                "at its pregrasp), ignore_hand_object=True for a hand's own grasp" if part != _ARMS
                else "start and goal must be collision-free")
        raise NoPathError(f"motion {name}", expected=f"clearance >= {gap - margin:.4f} m",
                          got=f"{gap:.4f} m ({part})", hint=hint)
    return float(min(float(v[row]) for v in parts.values()))


# ------------------------------------------------------------------------------------------ public API


def interpolate_path(path: Mapping[str, object], resolution: float) -> dict[str, FloatArray]:
    """Return the path's linear interpolation: side -> (N, 7), largest joint step <= ``resolution``.

    Row 0 is the path's first row; every waypoint is kept. Steps are counted over all arms together.
    """
    sides = list(path)
    rows = {s: check_array(f"path['{s}']", path[s], ("K", 7)) for s in sides}
    K = rows[sides[0]].shape[0]
    for s in sides:
        if rows[s].shape[0] != K:
            raise ConfigError("path", expected=f"{K} rows for every arm", got=f"{rows[s].shape[0]} for '{s}'")
    X = np.concatenate([rows[s] for s in sides], axis=1)
    out = [X[:1]]
    for i in range(1, K):
        n = max(1, int(math.ceil(float(np.max(np.abs(X[i] - X[i - 1]))) / resolution - 1e-9)))
        t = np.arange(1, n + 1) / n
        out.append(X[i - 1][None] + t[:, None] * (X[i] - X[i - 1])[None])
    D = np.concatenate(out)
    return {s: D[:, 7 * i: 7 * i + 7].copy() for i, s in enumerate(sides)}


#: With ``endpoint_contact="start"``: how deep (m) the goal may still lie in an object's conservative sphere
#: covers. A hand released from a can and taken home sat 4-9 mm "inside" its covers without touching it,
#: 60 mm inside with its palm on it.
RELEASED_DEPTH = 0.015


def _released_goal(checker: _Checker, ends: Mapping[str, FloatArray]) -> tuple[str, float]:
    """Return (the object part with the arms deeper than :data:`RELEASED_DEPTH` at the goal, its gap), or ("", 0.0).

    The held object's gap to the world is left out: the moving arm does not change it (a can held a few
    millimetres "inside" the table's field, -9 mm, while the released hand goes home)."""
    floor = min(checker.threshold, -RELEASED_DEPTH)
    for name, gaps in ends.items():
        if name.endswith("with the arms") and float(gaps[-1]) < floor:
            return name, float(gaps[-1])
    return "", 0.0


def _relaxing_ends(ends: Mapping[str, FloatArray],
                   endpoint_contact: bool | Literal["start"]) -> Mapping[str, FloatArray]:
    """The exact part gaps (2,) of start and goal that ``endpoint_contact`` relaxes the floors to: both, or
    with ``"start"`` the start's only (the goal must then keep what the start allows, and lie no deeper than
    :data:`RELEASED_DEPTH` in the object's covers: :func:`_released_goal`)."""
    if endpoint_contact == "start":
        return {name: gaps[:1] for name, gaps in ends.items()}
    return ends


def check_path(world: PlanningWorld, path: Mapping[str, object], *, held: HeldObject | None = None,
               obstacles_obj: tuple[ObjectSpheres, Pose] | None = None, ignore_hand_object: bool = False,
               endpoint_contact: bool | Literal["start"] = False, arms_from_start: bool = False,
               config: MotionConfig | None = None) -> PathCheck:
    """Return whether a path keeps ``config.clearance`` at every configuration checked at ``config.resolution``.

    Args:
        world: the robot's planning world.
        path: side -> (K, 7) waypoints of both arms (K >= 1); segments between rows are linear.
        held, obstacles_obj, ignore_hand_object, endpoint_contact: what else is checked, as in
            :func:`plan_motion` (the first and last rows are the path's ends).
        arms_from_start: the arms' own clearance (with each other and the world) may be as small as at the
            path's first row, less ``ARMS_START_SLACK``, where that is below ``config.clearance`` plus the
            slack (the collision spheres are conservative; a hand closed on an object rests there): a short
            segment out of a contact the robot is already in (fingers closed down to the table after a grasp,
            two hands together on the object at a handover). The depth below the clearance is allowed only near the
            start, shrinking linearly to nothing over ``ARMS_START_RADIUS`` (rad, the largest joint displacement
            from the first row; the slack stays): the path must leave the contact, not move along in it. Without
            it such a path is refused at its start.
        config: resolution and clearance.
    """
    cfg = config or MotionConfig()
    sides = (world.support_side, world.functional_side)
    if not isinstance(path, Mapping) or set(path) != set(sides):
        raise UnknownNameError("path", expected=f"a mapping with keys {list(sides)}",
                               got=f"{sorted(path) if isinstance(path, Mapping) else type(path).__name__}")
    rows = {s: check_array(f"path['{s}']", path[s], ("K", 7)) for s in sides}
    if rows[sides[0]].shape[0] != rows[sides[1]].shape[0] or rows[sides[0]].shape[0] < 1:
        raise ConfigError("path", expected="the same K >= 1 rows for both arms",
                          got=f"{rows[sides[0]].shape[0]}, {rows[sides[1]].shape[0]}")
    checker = _Checker(world, {s: rows[s][0] for s in sides}, sides, held=held, obstacles_obj=obstacles_obj,
                       ignore_hand_object=ignore_hand_object, threshold=cfg.clearance,
                       reference=cfg.reference_checks)
    X = np.concatenate([rows[s] for s in sides], axis=1)
    if endpoint_contact or arms_from_start:
        ends = checker.parts(checker.full(np.stack([X[0], X[-1]])))  # exact gaps, both ends in one call
        if arms_from_start:
            checker.allow_arms_from(float(ends[_ARMS][0]), ARMS_START_SLACK, X[0])
        if endpoint_contact == "start" and len(X) > 1:
            name, gap = _released_goal(checker, ends)
            if name:
                return PathCheck(False, gap, len(X) - 1, f"{name} at {gap * 1000:.0f} mm at the goal")
        if endpoint_contact:
            checker.relax_to_parts(_relaxing_ends(ends, endpoint_contact), cfg.contact_slack)
    samples = [X[:1]]
    row_of = [np.zeros(1, dtype=np.int64)]
    for i in range(1, len(X)):
        seg = checker.segment_samples(X[i - 1], X[i], cfg.resolution)
        samples.append(seg)
        row_of.append(np.full(len(seg), i, dtype=np.int64))
    states = np.concatenate(samples)
    # In path order, a batch at a time, up to the batch with the first invalid state: only that one's index
    # and the part it violates are reported.
    check = checker.evaluate if cfg.exact_clearance else checker.decide
    low = math.inf
    for b0 in range(0, len(states), _BATCH):
        gaps, margins = check(states[b0: b0 + _BATCH])
        low = min(low, float(np.nanmin(gaps)))
        bad = np.flatnonzero(~(margins >= 0.0))
        if len(bad):
            first = b0 + int(bad[0])
            _, gap, name = checker.describe(states[first])
            return PathCheck(False, low, int(np.concatenate(row_of)[first]), f"{name} at {gap * 1000:.0f} mm")
    return PathCheck(True, low, -1)


def plan_motion(world: PlanningWorld, start: Mapping[str, object], goal: Mapping[str, object], *,
                held: HeldObject | None = None, obstacles_obj: tuple[ObjectSpheres, Pose] | None = None,
                ignore_hand_object: bool = False, endpoint_contact: bool | Literal["start"] = False,
                arms_from_start: bool = False, rng: np.random.Generator,
                config: MotionConfig | None = None) -> MotionPlan:
    """Return a collision-checked joint-space path from ``start`` to ``goal`` (see the module docstring).

    Args:
        world: the robot's planning world.
        start, goal: side -> (7,) configurations of both arms; an arm whose start equals its goal holds still.
        held: an object carried rigidly by a hand (default the supportive one), checked along the path.
        obstacles_obj: (sphere cover, (4, 4) T_world_obj) of an object lying on the table (checked against the
            arms; not against a held object).
        ignore_hand_object: do not check the hands against the held object or the obstacle object (a hand's
            own grasp: the last approach segment, pregrasp -> grasp).
        endpoint_contact: the object may be as near (or as deep in the conservative sphere covers) as it is
            at the start or the goal, less ``config.contact_slack``, and no nearer: for a lift off or a
            placing on the table with a held object, and for a hand's move to or from a pregrasp next to
            the object. The arms' own clearance is not relaxed by it. Without it, an object part below the
            clearance at the start or goal makes them invalid. ``"start"``: only the start's contact is meant
            (a hand leaving an object it released): the parts may be as near as there, and at the goal no
            deeper than ``RELEASED_DEPTH`` (with True, a goal deep in the held object let the path go as deep
            everywhere, and the hand stayed there touching the object).
        arms_from_start: the start is where the robot measurably is: the arms' own clearance may be as small as
            there, less ``ARMS_START_SLACK``, where that is below the clearance plus the slack (as in
            :func:`check_path`; the conservative spheres read a hair of overlap, -0.1 mm, at an arm resting
            where a retreat from a contact left it), the depth below the clearance shrinking to nothing over
            ``ARMS_START_RADIUS`` from the start. The goal must keep the clearance that is then allowed there.
        rng: seeds the planner's sampling.
        config: resolution, clearance, time limits.

    Raises:
        NoPathError: start or goal outside the joint limits or below the clearance (the message names which,
            with the gap and what sets it), or no path found within ``config.planner_time``.
        UnknownNameError: start/goal not keyed by both arms' sides.
    """
    cfg = config or MotionConfig()
    t0 = time.perf_counter()
    q0 = _configurations(world, "start", start)
    q1 = _configurations(world, "goal", goal)
    sides = (world.support_side, world.functional_side)
    moving = tuple(s for s in sides if np.any(q0[s] != q1[s]))
    checker = _Checker(world, q0, moving, held=held, obstacles_obj=obstacles_obj,
                       ignore_hand_object=ignore_hand_object, threshold=cfg.clearance,
                       reference=cfg.reference_checks)
    x0 = np.concatenate([q0[s] for s in moving]) if moving else np.zeros(0)
    x1 = np.concatenate([q1[s] for s in moving]) if moving else np.zeros(0)
    ends = checker.parts(checker.full(np.stack([x0, x1])))  # exact gaps of start and goal, in one call
    if arms_from_start and moving:
        checker.allow_arms_from(float(ends[_ARMS][0]), ARMS_START_SLACK, x0)
    if endpoint_contact == "start" and moving:
        name, gap = _released_goal(checker, ends)
        if name:
            raise NoPathError("motion goal", expected=f"the object parts >= {-RELEASED_DEPTH:.3f} m at the goal "
                              "(endpoint_contact='start': only the start touches)", got=f"{gap:.4f} m ({name})",
                              hint="choose a goal away from the object")
    if endpoint_contact:
        checker.relax_to_parts(_relaxing_ends(ends, endpoint_contact), cfg.contact_slack)
    gap0 = _require_valid(checker, "start", ends, 0, x0)
    if not moving:
        path = {s: np.stack([q0[s], q1[s]]) for s in sides}
        return MotionPlan(path, "straight", time.perf_counter() - t0, gap0)
    _require_valid(checker, "goal", ends, 1, x1)
    straight, straight_margin = checker.scan(checker.segment_samples(x0, x1, cfg.resolution),
                                             exact=cfg.exact_clearance)
    if straight_margin >= 0.0:
        path = {s: np.stack([q0[s], q1[s]]) for s in sides}
        return MotionPlan(path, "straight", time.perf_counter() - t0, float(min(gap0, straight)))
    lower = np.concatenate([np.minimum(world.limits[s][:, 0], np.minimum(q0[s], q1[s])) for s in moving])
    upper = np.concatenate([np.maximum(world.limits[s][:, 1], np.maximum(q0[s], q1[s])) for s in moving])
    seed = int(rng.integers(1, 2**31 - 1))
    states, status = _rrt_connect(checker, x0, x1, lower, upper, cfg, seed)
    if states is None:
        budget = (f"{cfg.planner_iterations} iterations" if cfg.planner_iterations > 0 else f"{cfg.planner_time} s")
        raise NoPathError("joint-space path", expected=f"one found by RRT-Connect within {budget}",
                          got=f"{status} (the straight segment reaches {straight:.4f} m)",
                          hint="raise planner_iterations (or planner_time), or check that start and goal lie in "
                          "one free region")
    states[0], states[-1] = x0, x1
    X = np.stack(states)
    path = {s: (X[:, 7 * moving.index(s): 7 * moving.index(s) + 7].copy() if s in moving
                else np.repeat(q0[s][None], len(X), axis=0)) for s in sides}
    verdict = check_path(world, path, held=held, obstacles_obj=obstacles_obj, ignore_hand_object=ignore_hand_object,
                         endpoint_contact=endpoint_contact, arms_from_start=arms_from_start, config=cfg)
    if not verdict.ok:  # the planner checks exactly these segments: this would be a bug, not bad luck
        raise NoPathError("joint-space path", expected="the planned path collision-free when re-checked",
                          got=f"row {verdict.first_bad_index} of {len(X)}: {verdict.blocking} "
                              f"(smallest gap {verdict.min_clearance:.4f} m)")
    return MotionPlan(path, "rrt_connect", time.perf_counter() - t0, verdict.min_clearance)


# ------------------------------------------------------------------------------------------ OMPL


def _ompl() -> tuple[Any, Any, Any]:
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError:
        raise OptionalDependencyError("ompl", expected="OMPL's Python bindings for RRT-Connect",
                                      hint="pip install ompl") from None
    if not getattr(_ompl, "quiet", False):
        ou.setLogLevel(ou.LOG_WARN)  # OMPL informs on stderr about every solve; library code stays quiet
        _ompl.quiet = True  # type: ignore[attr-defined]
    return ob, og, ou


def _rrt_connect(checker: _Checker, x0: FloatArray, x1: FloatArray, lower: FloatArray, upper: FloatArray,
                 cfg: MotionConfig, seed: int) -> tuple[list[FloatArray] | None, str]:
    """Return (waypoints (d,) from x0 to x1 or None, the planner's status) of OMPL's RRT-Connect."""
    ob, og, ou = _ompl()
    d = len(x0)

    def vec(s: Any) -> FloatArray:
        return np.array([s[i] for i in range(d)])

    class BatchMotionValidator(ob.MotionValidator):  # type: ignore[name-defined]
        """Checks a segment's samples in a few batched calls instead of one call per state."""

        def checkMotion(self, s1: Any, s2: Any) -> bool:  # noqa: N802 (OMPL's name)
            return checker.segment_valid(vec(s1), vec(s2), cfg.resolution)

    def state_valid(s: Any) -> bool:
        return bool(checker.valid(vec(s)[None])[0])

    # OMPL derives every sampler's seed from this one; it complains (harmlessly) once sampling has started.
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(seed)
    ou.setLogLevel(level)
    space = ob.RealVectorStateSpace(d)
    bounds = ob.RealVectorBounds(d)
    for i in range(d):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(state_valid)
    validator = BatchMotionValidator(si)
    si.setMotionValidator(validator)
    si.setup()

    def state(x: FloatArray) -> Any:
        s = space.allocState()
        for i in range(d):
            s[i] = float(x[i])
        return s

    setup = og.SimpleSetup(si)
    planner = og.RRTConnect(si)
    if cfg.planner_range > 0:
        planner.setRange(cfg.planner_range)
    setup.setPlanner(planner)
    setup.setStartAndGoalStates(state(x0), state(x1))
    if cfg.planner_iterations > 0:
        # The planner checks the condition once per iteration; the clock is only a ceiling.
        calls, ceiling = [0], ob.timedPlannerTerminationCondition(10.0 * cfg.planner_time)

        def spent() -> bool:
            calls[0] += 1
            return calls[0] > cfg.planner_iterations or bool(ceiling())

        status = setup.solve(ob.PlannerTerminationCondition(spent))
    else:
        status = setup.solve(cfg.planner_time)
    if not setup.haveExactSolutionPath():
        return None, status.asString()
    path = setup.getSolutionPath()
    if cfg.simplify:
        # Vertex shortcuts (then, with partial_shortcuts, shortcuts between points inside edges, a subset of
        # the joints at a time, and vertex shortcuts again): each pass makes as many attempts as the path has
        # states, so the result does not depend on the machine's speed (a time limit would). Not
        # PathSimplifier.simplify: its B-spline pass checks many short motions and overruns its time limit by
        # seconds with a Python motion validator, for paths hardly shorter here.
        ps = og.PathSimplifier(si)
        ps.reduceVertices(path)
        if cfg.partial_shortcuts:
            ps.partialShortcutPath(path)
            ps.reduceVertices(path)
    return [vec(s) for s in path.getStates()], status.asString()

