"""Batched inverse kinematics (position and orientation) within joint limits.

One Levenberg-Marquardt iteration runs for every unsolved target of the batch at once: forward
kinematics and Jacobians of all rows, a (B, 6, 6) damped system ``(J J^T + mu I) y = e``,
``dq = J^T y`` with the error-dependent damping of Sugihara (2011), ``mu = E + bias`` with
``E = e^T e / 2`` (large steps near the solution, gradient-like steps far from it), then projection onto
the joint limits. A step that raises the error is undone and retried with ten times the damping.
A row that converges leaves the batch; a row that stalls (no progress, or the iteration budget of its
seed used up) restarts from its target's next seed: first the caller's seeds (e.g. the current
configuration), then the configurations of a per-arm table whose tip poses are nearest the target,
then uniform random configurations. So the batch shrinks as targets are solved, and
the work per target adapts to its difficulty.

Success means ``pos_err <= pos_tolerance`` (1 mm) and ``rot_err <= rot_tolerance`` (1 degree); a row
stops iterating once it is within ``stop_fraction`` of both tolerances, so solutions are usually far
more precise than the success criterion. Targets that are not finite rigid transforms are flagged
(``success`` False, errors ``inf``) without an exception, like targets out of reach.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from regrasp.config import option
from regrasp.errors import ConfigError, ShapeError
from regrasp.robot.kinematics import ArmKinematics, SoaChain
from regrasp.typing import FloatArray, check_array

__all__ = ["IkConfig", "IkResult", "solve_ik", "rotation_log", "pose_errors"]


@dataclass(frozen=True)
class IkConfig:
    """Tolerances and budgets of :func:`solve_ik`."""

    pos_tolerance: float = option(1e-3, "Success: tip position error at most this (m).")
    rot_tolerance: float = option(math.radians(1.0), "Success: tip orientation error at most this (rad).")
    stop_fraction: float = option(0.05, "A row stops iterating within this fraction of both tolerances.")
    table_size: int = option(16384, "Configurations in the arm's seed table (0: no table).")
    table_seeds: int = option(3, "Seeds per target from its nearest table poses, after the caller's seeds.")
    random_seeds: int = option(15, "Random restarts per target after the table seeds.")
    iterations_per_seed: int = option(20, "Iteration budget of one seed before restarting.")
    rotation_weight: float = option(0.3, "Metres of position error one radian of orientation error weighs.")
    damping_bias: float = option(1e-5, "Constant part of the Levenberg-Marquardt damping (m^2).")
    max_step: float = option(0.5, "Largest joint-space step norm per iteration (rad).")

    def __post_init__(self) -> None:
        for name in ("pos_tolerance", "rot_tolerance", "stop_fraction", "rotation_weight", "damping_bias",
                     "max_step"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"IkConfig.{name}", expected="> 0", got=repr(getattr(self, name)))
        if min(self.random_seeds, self.table_size, self.table_seeds) < 0 or self.iterations_per_seed < 1:
            raise ConfigError(
                "IkConfig", expected="random_seeds, table_size, table_seeds >= 0 and iterations_per_seed >= 1",
                got=f"{self.random_seeds}, {self.table_size}, {self.table_seeds}, {self.iterations_per_seed}",
            )


class IkResult(NamedTuple):
    """Per-target IK outcome.

    q: (B, n) the best configuration found (within limits; for an invalid target, its first seed).
    success: (B,) bool, both errors within the tolerances.
    pos_err: (B,) tip position error of ``q`` (m); ``inf`` for invalid targets.
    rot_err: (B,) tip orientation error of ``q`` (rad); ``inf`` for invalid targets.
    """

    q: FloatArray
    success: np.ndarray
    pos_err: FloatArray
    rot_err: FloatArray


def rotation_log(R: FloatArray) -> FloatArray:
    """Return (B, 3) rotation vectors (axis * angle, angle in [0, pi]) of rotations R: (B, 3, 3)."""
    w = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    sin = np.linalg.norm(w, axis=1)
    cos = np.clip(0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0), -1.0, 1.0)
    angle = np.arctan2(sin, cos)
    # angle / sin(angle) -> 1 at 0; the series avoids 0/0.
    small = sin < 1e-8
    scale = np.where(small, 1.0 + angle**2 / 6.0, angle / np.where(small, 1.0, sin))
    out = w * scale[:, None]
    near_pi = cos < -0.99
    if np.any(near_pi):
        # sin -> 0 at pi makes the skew part useless; take the axis from the symmetric part instead.
        Rp = R[near_pi]
        S = 0.5 * (Rp + Rp.transpose(0, 2, 1))
        diag = np.stack([S[:, 0, 0], S[:, 1, 1], S[:, 2, 2]], axis=1)
        c = cos[near_pi][:, None]
        axis_sq = np.clip((diag - c) / (1.0 - c), 0.0, None)
        k = np.argmax(axis_sq, axis=1)
        rows = np.arange(len(k))
        axis = S[rows, k, :] - c * (np.arange(3)[None, :] == k[:, None])
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        # The sign of the axis follows the skew part where that is still informative.
        sign = np.where(np.sum(axis * w[near_pi], axis=1) < 0.0, -1.0, 1.0)
        out[near_pi] = axis * (sign * angle[near_pi])[:, None]
    return out


def pose_errors(T_target: FloatArray, R: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return (position error (B, 3), rotation-vector error (B, 3)) of poses (R, p) against T_target (B, 4, 4).

    Both are in the base frame: ``p_t - p`` and ``log(R_t R^T)``, the twist that moves the pose onto
    the target to first order.
    """
    e_pos = T_target[:, :3, 3] - p
    e_rot = rotation_log(T_target[:, :3, :3] @ R.transpose(0, 2, 1))
    return e_pos, e_rot


def solve_ik(
    kinematics: ArmKinematics,
    T_base_tip: object,
    *,
    rng: np.random.Generator,
    seeds: object | None = None,
    config: IkConfig | None = None,
) -> IkResult:
    """Return joint configurations that put the tip at each target pose, one row per target.

    Args:
        kinematics: the arm.
        T_base_tip: (B, 4, 4) target poses of the tip site in the arm's base frame. Rows that are not
            finite rigid transforms come back with ``success`` False.
        rng: draws the random restarts.
        seeds: optional caller seeds tried first, (B, n) (one per target, e.g. the current
            configuration) or (B, K, n); clipped into the joint limits. The seed table's and random
            seeds follow.
        config: tolerances and budgets.

    Raises:
        ShapeError: targets not (B, 4, 4) or seeds of the wrong shape.
        NonFiniteError: seeds with NaN or infinite entries.
    """
    cfg = config or IkConfig()
    targets = check_array("T_base_tip", T_base_tip, ("B", 4, 4), finite=False)
    B, n = targets.shape[0], kinematics.n
    caller = np.clip(_check_seeds(seeds, B, n), kinematics.lower, kinematics.upper)
    K = caller.shape[1]
    valid = _valid_targets(targets)
    Tv = np.where(valid[:, None, None], targets, np.eye(4))
    if cfg.table_size and cfg.table_seeds and B:
        table = _seed_table(kinematics, cfg.table_size, cfg.rotation_weight)
        caller = np.concatenate([caller, table.nearest(Tv, min(cfg.table_seeds, cfg.table_size))], axis=1)
    attempts = caller.shape[1] + cfg.random_seeds
    if attempts == 0:
        raise ConfigError("IkConfig.random_seeds", expected=">= 1 when no seeds are given", got="0")
    solver = _Solver(kinematics, cfg, caller, rng)
    u_best, pos_err, rot_err = solver.run(Tv, valid, attempts)
    q = np.clip(solver.centre[:, None] + solver.half[:, None] * np.sin(u_best), kinematics.lower[:, None],
                kinematics.upper[:, None]).T
    if K:  # invalid targets keep their first seed
        q[~valid] = caller[~valid, 0]
    success = valid & (pos_err <= cfg.pos_tolerance) & (rot_err <= cfg.rot_tolerance)
    return IkResult(np.ascontiguousarray(q), success, pos_err, rot_err)


class _SeedTable:
    """Tip poses of many random configurations of one arm, searched for the poses nearest a target.

    Starting from the configuration whose tip pose is nearest the target (a k-d tree over position and
    scaled rotation-matrix entries) cuts the iterations per target several-fold against a random start.
    """

    def __init__(self, kin: ArmKinematics, size: int, rotation_weight: float) -> None:
        # A fixed stream of its own (reproducible, and not the stream of a caller's small integer seed).
        self.q = kin.random_configurations(size, np.random.default_rng([0x7AB1E5EED, size]))
        self.weight = rotation_weight / math.sqrt(2.0)  # two columns: |dx|^2 + |dz|^2 <= 2 angle^2
        self.tree = cKDTree(self._features(kin.forward(self.q)))

    def _features(self, T: FloatArray) -> FloatArray:
        # Position and two rotation columns (they fix the third): a 9-D point per pose.
        return np.concatenate([T[:, :3, 3], self.weight * T[:, :3, 0], self.weight * T[:, :3, 2]], axis=1)

    def nearest(self, T: FloatArray, k: int) -> FloatArray:
        """Return (B, k, n) table configurations whose tip poses are near each target T: (B, 4, 4).

        The search is approximate (within 1.5 times the true k-th distance); a seed only needs to be close.
        """
        _, index = self.tree.query(self._features(T), k=k, eps=0.5, workers=1)  # no thread start-up per IK call
        return self.q[np.asarray(index).reshape(len(T), k)]


_TABLES: weakref.WeakKeyDictionary[ArmKinematics, dict[tuple[int, float], _SeedTable]] = weakref.WeakKeyDictionary()


def _seed_table(kin: ArmKinematics, size: int, rotation_weight: float) -> _SeedTable:
    per_arm = _TABLES.setdefault(kin, {})
    key = (size, rotation_weight)
    if key not in per_arm:
        per_arm[key] = _SeedTable(kin, size, rotation_weight)
    return per_arm[key]


class _Solver:
    """The batched iteration of :func:`solve_ik`, on rows = (target, seed) pairs, batch on the last axis.

    Joints are parametrised as ``q = centre + half * sin(u)``: every ``u`` is inside the limits, so no
    step is ever clipped against a limit (clipping stalls damped least squares at the boundary); the
    chain rule scales the Jacobian's columns by ``half * cos(u)``.
    """

    def __init__(self, kin: ArmKinematics, cfg: IkConfig, caller: FloatArray, rng: np.random.Generator):
        self.kin, self.cfg, self.rng = kin, cfg, rng
        self.centre = 0.5 * (kin.upper + kin.lower)
        self.half = 0.5 * (kin.upper - kin.lower)
        self.caller_u = np.arcsin(np.clip((caller - self.centre) / np.maximum(self.half, 1e-12), -1.0, 1.0))

    def seeds_u(self, targets: np.ndarray, seed_index: np.ndarray) -> FloatArray:
        """Return (n, R) parameters of seed number ``seed_index`` of each target (caller's, then random)."""
        u = np.arcsin(self.rng.uniform(-1.0, 1.0, size=(len(targets), self.kin.n)))
        K = self.caller_u.shape[1]
        own = seed_index < K
        if np.any(own):
            u[own] = self.caller_u[targets[own], seed_index[own]]
        return np.ascontiguousarray(u.T)

    def run(self, T: FloatArray, valid: np.ndarray, attempts: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        kin, cfg = self.kin, self.cfg
        n, B = kin.n, T.shape[0]
        w = cfg.rotation_weight
        stop_pos, stop_rot = cfg.pos_tolerance * cfg.stop_fraction, cfg.rot_tolerance * cfg.stop_fraction
        Tp_all = np.ascontiguousarray(T[:, :3, 3].T)  # (3, B)
        Tr_all = np.ascontiguousarray(T[:, :3, :3].transpose(1, 2, 0))  # (3, 3, B)
        best_u = np.zeros((n, B))
        best_cost = np.full(B, np.inf)
        best_pos = np.full(B, np.inf)
        best_rot = np.full(B, np.inf)
        used = np.zeros(B, dtype=np.int64)  # seeds started per target
        solved = ~valid
        # When few targets are left, each gets several rows at once: the per-call overhead dominates
        # a small batch, so the extra rows come almost free and shorten the tail of hard targets.
        min_rows = max(64, B // 4)
        max_rows_per_target = 8

        tgt = np.flatnonzero(valid)
        u = self.seeds_u(tgt, used[tgt])
        used[tgt] += 1
        first = tgt
        best_u[:, first] = u
        it = np.zeros(len(tgt), dtype=np.int64)
        prev_cost = np.full(len(tgt), np.inf)
        centre, half = self.centre[:, None], self.half[:, None]
        qpos0 = kin.qpos0[:, None]
        while len(tgt):
            sin_u = np.sin(u)
            chain = kin.chain_soa(centre + half * sin_u - qpos0)
            e_pos = Tp_all[:, tgt] - chain.tip_pos
            e_rot = _rotation_error_soa(Tr_all[:, :, tgt], chain.tip_cols)
            pos_err = np.sqrt(np.einsum("ib,ib->b", e_pos, e_pos))
            rot_err = np.sqrt(np.einsum("ib,ib->b", e_rot, e_rot))
            e = np.concatenate([e_pos, w * e_rot])
            cost = 0.5 * np.einsum("ib,ib->b", e, e)
            cost = np.where(np.isfinite(cost), cost, np.inf)

            better = cost < best_cost[tgt]
            if np.any(better):
                rows = np.flatnonzero(better)
                rows = rows[np.argsort(-cost[rows])]  # duplicates of a target: the lowest cost lands last
                t = tgt[rows]
                best_cost[t], best_pos[t], best_rot[t] = cost[rows], pos_err[rows], rot_err[rows]
                best_u[:, t] = u[:, rows]
            done = (pos_err <= stop_pos) & (rot_err <= stop_rot)
            solved[tgt[done]] = True

            with np.errstate(invalid="ignore"):
                progress = (prev_cost - cost) / np.maximum(prev_cost, 1e-300)
            stalled = (it >= cfg.iterations_per_seed) | ((it >= 6) & (progress < 1e-3))
            restart = stalled & ~solved[tgt]
            leave = solved[tgt] | (restart & (used[tgt] >= attempts))
            restart &= ~leave
            if np.any(leave):
                stay = ~leave
                tgt, u, sin_u, it, prev_cost = tgt[stay], u[:, stay], sin_u[:, stay], it[stay], prev_cost[stay]
                cost, e, restart = cost[stay], e[:, stay], restart[stay]
                chain = SoaChain(chain.joint_axis[..., stay], chain.joint_pos[..., stay],
                                 chain.tip_cols[..., stay], chain.tip_pos[..., stay], None)
            if not len(tgt):
                break

            J = kin.jacobian_soa(chain)
            J[3:] *= w
            J *= (half * np.sqrt(np.maximum(1.0 - sin_u * sin_u, 0.0)) * np.sign(np.cos(u)))[None]
            A = np.einsum("ikb,jkb->ijb", J, J)
            mu = cost + cfg.damping_bias
            for d in range(6):
                A[d, d] += mu
            y = _solve_spd_soa(A, e)
            du = np.einsum("ikb,ib->kb", J, y)
            norm = np.sqrt(np.einsum("kb,kb->b", du, du))
            du *= np.minimum(1.0, cfg.max_step / np.maximum(norm, 1e-300))
            u = u + du
            it += 1
            prev_cost = cost

            if np.any(restart):
                r = np.flatnonzero(restart)
                u[:, r] = self.seeds_u(tgt[r], used[tgt[r]])
                used[tgt[r]] += 1
                it[r], prev_cost[r] = 0, np.inf
            if len(tgt) < min_rows:
                extra = self._extra_rows(tgt, used, attempts, min_rows, max_rows_per_target)
                if len(extra):
                    u = np.concatenate([u, self.seeds_u(extra, used[extra])], axis=1)
                    np.add.at(used, extra, 1)
                    tgt = np.concatenate([tgt, extra])
                    it = np.concatenate([it, np.zeros(len(extra), dtype=np.int64)])
                    prev_cost = np.concatenate([prev_cost, np.full(len(extra), np.inf)])
        return best_u, best_pos, best_rot

    @staticmethod
    def _extra_rows(tgt: np.ndarray, used: np.ndarray, attempts: int, min_rows: int, cap: int) -> np.ndarray:
        """Return target indices to start new rows for (at most ``cap`` rows per target in total)."""
        live, count = np.unique(tgt, return_counts=True)
        if not len(live):
            return live
        want = min(cap, max(1, min_rows // len(live)))
        room = np.minimum(want - count, attempts - used[live])
        room = np.maximum(room, 0)
        return np.repeat(live, room)


def _rotation_error_soa(Rt: FloatArray, cols: FloatArray) -> FloatArray:
    """Return (3, R) ``log(R_t R^T)`` for target rotations Rt: (3, 3, R) and current columns cols: (3, 3, R)."""
    # (R_t R^T)[i, j] = sum_k R_t[i, k] R[j, k] and R[j, k] = cols[k, j].
    E = np.einsum("ikb,kjb->ijb", Rt, cols)
    w = 0.5 * np.stack([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    sin = np.sqrt(np.einsum("ib,ib->b", w, w))
    cos = np.clip(0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0), -1.0, 1.0)
    angle = np.arctan2(sin, cos)
    small = sin < 1e-8
    scale = np.where(small, 1.0 + angle * angle / 6.0, angle / np.where(small, 1.0, sin))
    out = w * scale
    near_pi = cos < -0.99
    if np.any(near_pi):
        out[:, near_pi] = rotation_log(E[:, :, near_pi].transpose(2, 0, 1)).T
    return out


def _solve_spd_soa(A: FloatArray, b: FloatArray) -> FloatArray:
    """Return x with A x = b for symmetric positive definite A: (m, m, R), b: (m, R) (Cholesky, batch last)."""
    m = A.shape[0]
    L = np.zeros_like(A)
    for j in range(m):
        s = A[j, j] - np.einsum("kb,kb->b", L[j, :j], L[j, :j]) if j else A[j, j].copy()
        d = np.sqrt(np.maximum(s, 1e-300))
        L[j, j] = d
        if j + 1 < m:
            rest = A[j + 1 :, j] - np.einsum("ikb,kb->ib", L[j + 1 :, :j], L[j, :j]) if j else A[j + 1 :, j]
            L[j + 1 :, j] = rest / d
    y = np.empty_like(b)
    for j in range(m):
        y[j] = (b[j] - np.einsum("kb,kb->b", L[j, :j], y[:j])) / L[j, j] if j else b[j] / L[j, j]
    x = np.empty_like(b)
    for j in reversed(range(m)):
        x[j] = (y[j] - np.einsum("kb,kb->b", L[j + 1 :, j], x[j + 1 :])) / L[j, j]
    return x


def _check_seeds(seeds: object | None, B: int, n: int) -> FloatArray:
    if seeds is None:
        return np.zeros((B, 0, n))
    arr = np.asarray(seeds, dtype=np.float64) if not isinstance(seeds, np.ndarray) else seeds
    if arr.ndim == 2:
        arr = check_array("seeds", arr, (B, n))[:, None, :]
    elif arr.ndim == 3:
        arr = check_array("seeds", arr, (B, None, n))
    else:
        raise ShapeError("seeds", expected=f"shape ({B}, {n}) or ({B}, K, {n})", got=f"shape {arr.shape}")
    return arr


def _valid_targets(T: FloatArray) -> np.ndarray:
    """Return (B,) bool: finite rows whose rotation is orthonormal (det +1) and last row (0, 0, 0, 1)."""
    finite = np.all(np.isfinite(T), axis=(1, 2))
    Tf = np.where(finite[:, None, None], T, np.eye(4))
    R = Tf[:, :3, :3]
    ortho = np.all(np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)) < 1e-6, axis=(1, 2))
    det = np.linalg.det(R) > 0.0
    bottom = np.all(np.abs(Tf[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])) < 1e-9, axis=1)
    return finite & ortho & det & bottom
