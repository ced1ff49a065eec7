"""Shape-space registration (paper V-A, inference): latent code + local rigid transform (+ scale) to a view.

The model is a fixed set of area-uniform samples of the canonical surface; under latent code z they sit at
``offset + jac @ z`` (exact: the field is linear in z, :meth:`ShapeSpace.linear_map`). In the world they are
``m = s R p(z) + t``. The cost for observed points o_j (partial, noisy, single view) is

    (1 / N) sum_j w_j huber_delta(d_j) / noise^2 + (weight / N) (|z|^2 + (log s / scale_prior)^2),
    d_j^2 = r_j^T (n n^T + a (I - n n^T)) r_j,  r_j = m_c(j) - o_j,

where c(j) is the closest model point and n its (warped) normal: a point-to-plane distance with a small
point-to-point part ``a`` so that the fit neither slides freely along flat patches nor needs exact normals.
The latent prior is the PCA's unit Gaussian. The point weights w_j (mean 1) give the points near the
warped functional grasp a share ``focus_share`` of the data term when the shape is free: the grasp's
part may be a thin handle, a few percent of the view, whose fit the body would otherwise decide (on the
rendered can views most of the functional error lay along the handle bar). The observed-to-model
distances alone leave a model part free where the view shows nothing (a spout or handle drawn out past
the observed one costs nothing); for a category in CATEGORY_REGISTRATION (the watering can) a share of
the data term goes to reverse pairs, model points facing the camera matched to their closest observed
point (left out beyond ``reverse_trim``: hidden behind another part). Each outer iteration
re-estimates the correspondences with a KD-tree on the current model, then L-BFGS minimises the cost
with analytic gradients over
(rotation increment omega about the matched points' centroid, translation increment, log scale, z).
Several rotated starts absorb a coarse pose off by tens of degrees; the best after a short rigid fit is
refined in full.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import weakref
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import small_gicp
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from regrasp.config import option
from regrasp.errors import ConfigError, InvalidPoseError, RegistrationError
from regrasp.geometry.norms import vector_dots, vector_norms
from regrasp.shape.field import DeformationField, polar_rotation
from regrasp.shape.lbfgs import minimize_lbfgsb
from regrasp.shape.space import ShapeSpace
from regrasp.typing import check_array, check_points

__all__ = [
    "ACCEPT_COST", "CATEGORY_REGISTRATION", "RegistrationConfig", "ShapeFit", "FunctionalTransfer", "register",
    "register_first_good", "MIN_OBSERVED_POINTS",
]

_log = logging.getLogger(__name__)

#: Fewest observed points a registration accepts.
MIN_OBSERVED_POINTS = 20
# Units of the optimiser's variables, so that one unit of each moves the model by a similar amount.
_OMEGA_UNIT = 0.1  # rad
_SHIFT_UNIT = 0.01  # m
_LOGS_UNIT = 0.05
#: Largest extra weight of a point near the functional grasp (on the can views a cap of 20 cost 0.5 mm median).
_FOCUS_MAX = 200.0
#: Settings of a category for the RegistrationConfig fields left None (:meth:`RegistrationConfig.resolved`);
#: other categories get _GENERIC. bench shape, 24 held-out watering cans (seeds 100-111 and 200-211):
#: reverse_share 0 -> 0.35 took the functional error 8.6 -> 7.3 mm median (p90 19.5 -> 18.3), 3.1 -> 2.5 deg,
#: chamfer 4.7 -> 4.5 mm, +7 % CPU; then tangent_weight 0.1 -> 0.05: 7.3 -> 6.0 mm (p90 16.7), 2.5 -> 2.4
#: deg, chamfer 4.5 -> 4.2 mm (0.03: 5.6 mm, 2.1 deg, 4.4 mm). On the same 24 spray bottles the reverse pairs
#: took the functional error 1.4 -> 1.8 mm and tangent 0.05 1.4 -> 1.5 mm / 1.6 -> 1.7 deg, on mugs 3.0 -> 3.8
#: mm and p90 40 -> 53 mm: the generic settings stay there.
CATEGORY_REGISTRATION: dict[str, dict[str, float]] = {
    "watering_can": {"reverse_share": 0.35, "tangent_weight": 0.05},
}
_GENERIC: dict[str, float] = {"reverse_share": 0.0, "tangent_weight": 0.1}

@dataclass(frozen=True)
class RegistrationConfig:
    """Parameters of shape-space registration."""

    model_points: int = option(2000, "Area-uniform samples of the canonical surface used as the model.")
    outer_iterations: int = option(15, "Correspondence updates (KD-tree rebuilds) of the full fit at most.")
    inner_iterations: int = option(5, "L-BFGS iterations per correspondence update.")
    huber: float = option(0.006, "Huber threshold of the point distances (m); farther points count linearly.")
    noise: float = option(0.003, "Expected residual scale (m) that weighs the data against the latent prior.")
    tangent_weight: float | None = option(
        None, "Weight of the point-to-point part of the point-to-plane distance (None: the category's setting, "
        "CATEGORY_REGISTRATION, else 0.1).",
    )
    latent_weight: float = option(1.0, "Weight of the latent prior |z|^2 (1: the PCA's Gaussian).")
    estimate_scale: bool = option(True, "Fit a global scale besides the latent code.")
    scale_prior: float = option(0.1, "Standard deviation of log(scale) in the prior.")
    init_angle_deg: float = option(30.0, "Rotation of the extra starts about each object axis (deg); 0: one start.")
    refine_starts: int = option(2, "Best-ranked starts refined in full; the lowest final cost wins.")
    init_outer_iterations: int = option(3, "Rigid correspondence updates per start before choosing the best.")
    init_keep: int = option(5, "Successive halving of the rigid starts: after their first correspondence update "
                            "only this many best continue to init_outer_iterations (0: every start runs them all; "
                            "on 36 rendered trial frames 5 kept the functional grasp's errors and took 0.6x the "
                            "time).")
    max_init_distance: float = option(0.1, "Refuse clouds whose median distance to the initial model exceeds this (m).")
    max_observed: int = option(1000, "Observed points used at most (a seeded random subset beyond); the thin "
                               "handle of a can is only a few percent of a view, 600 left too few of them.")
    init_points: int = option(300, "Observed points used to rank the rotated starts.")
    focus_share: float = option(
        0.6, "Share of the data term given to the observed points near the warped functional grasp, where "
        "their own share is smaller (0: no focus): a can's thin handle, a few percent of the view, would "
        "otherwise be outweighed by the body, and the grasp sits on it (bench shape, watering can: functional "
        "error 13.1 -> 9.8 mm median; 0.7 gave 9.0 mm but a spray bottle p90 of 9.2 mm instead of 7.3).",
    )
    focus_radius: float = option(0.04, "Gaussian radius (m) of the region around the functional grasp.")
    focus_rigid: bool = option(
        False, "Focus the rigid starts' ranking as well (on a toy bottle 30 deg off it then chose a wrong start: "
        "the focus follows the misplaced grasp).",
    )
    tolerance: float = option(2e-4, "Converged when an outer step moves the model less than this (m) ...")
    cost_tolerance: float = option(1e-3, "... or changes the cost by less than this fraction.")
    seed: int = option(0, "Seed of the model surface sampling.")
    reverse_share: float | None = option(
        None, "Share of the data term given to the reverse pairs: model points facing the camera, each matched "
        "to its closest observed point, so that model parts the view does not show where it should (a spout too "
        "long, a handle too far out) cost as well (None: the category's setting, CATEGORY_REGISTRATION, else 0).",
    )
    reverse_trim: float = option(
        0.025, "Reverse pairs farther apart than this (m) are left out: a model point that faces the camera but "
        "is hidden behind another part saw nothing (bench shape, watering can: without it the functional error "
        "grew; 20 / 25 / 30 mm gave 7.3 / 7.3 / 7.5 mm).",
    )
    reverse_points: int = option(300, "Model points facing the camera in the reverse term at most (of a fixed "
                                 "subset of twice as many).")

    def __post_init__(self) -> None:
        if not 0.0 <= self.focus_share < 1.0:
            raise ConfigError("focus_share", expected="in [0, 1)", got=repr(self.focus_share))
        if self.tangent_weight is not None and not 0.0 <= self.tangent_weight <= 1.0:
            raise ConfigError("tangent_weight", expected="in [0, 1] or None", got=repr(self.tangent_weight))
        if self.reverse_share is not None and not 0.0 <= self.reverse_share < 1.0:
            raise ConfigError("reverse_share", expected="in [0, 1) or None", got=repr(self.reverse_share))
        if not self.reverse_trim >= 0.0 or self.reverse_points < 1:
            raise ConfigError("reverse_trim / reverse_points", expected=">= 0 / >= 1",
                              got=f"{self.reverse_trim!r} / {self.reverse_points!r}")
        for name in ("huber", "noise", "scale_prior", "focus_radius", "max_init_distance", "tolerance",
                     "cost_tolerance"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(name, expected="a positive number", got=repr(getattr(self, name)))
        if min(self.outer_iterations, self.inner_iterations, self.init_outer_iterations, self.refine_starts) < 1:
            raise ConfigError("iterations", expected=">= 1")
        if self.init_keep < 0:
            raise ConfigError("init_keep", expected=">= 0", got=repr(self.init_keep))
        if self.model_points < 100:
            raise ConfigError("model_points", expected=">= 100", got=repr(self.model_points))

    def resolved(self, category: str) -> RegistrationConfig:
        """Return this config with every field left None set to ``category``'s setting or the generic one."""
        settings: dict[str, Any] = {**_GENERIC, **CATEGORY_REGISTRATION.get(category, {})}
        return dataclasses.replace(self, **{k: v for k, v in settings.items() if getattr(self, k) is None})


class FunctionalTransfer(NamedTuple):
    """The canonical functional grasp carried onto the observed instance."""

    T_obj_functional: npt.NDArray[np.float64]  # (4, 4) in the fitted object frame
    functional_point_obj: npt.NDArray[np.float64]  # (3,)
    T_world_functional: npt.NDArray[np.float64]  # (4, 4)
    functional_point_world: npt.NDArray[np.float64]  # (3,)


@dataclass(frozen=True, eq=False)
class ShapeFit:
    """A registration result.

    Attributes:
        space: the shape space the code lives in.
        code: (K,) latent code.
        scale: global scale applied after the field (1 when not estimated).
        T_world_obj: (4, 4) corrected rigid pose of the fitted object frame.
        cost: final value of the registration cost.
        converged: the last outer step moved the model less than the tolerance.
        iterations: outer iterations of the final fit.
        rms_distance: RMS point-to-plane distance of the observed points at the end (m).
    """

    space: ShapeSpace
    code: npt.NDArray[np.float64]
    scale: float
    T_world_obj: npt.NDArray[np.float64]
    cost: float
    converged: bool
    iterations: int
    rms_distance: float

    @property
    def field(self) -> DeformationField:
        """The deformation field of the code (canonical object frame -> fitted object frame, before scale)."""
        return self.space.field(self.code)

    @property
    def mesh(self) -> trimesh.Trimesh:
        """The canonical mesh deformed onto the instance, in the fitted object frame (same faces)."""
        vertices, faces = self.space.surface()
        return trimesh.Trimesh(self.warp_points(vertices), faces, process=False)

    def warp_points(self, p_obj: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return canonical object-frame points (N, 3) carried into the fitted object frame: (N, 3)."""
        return self.scale * self.field.apply(check_points("p_obj", p_obj))

    def warp_pose(self, T_obj_x: npt.NDArray[np.float64], *, radius: float = 0.0) -> npt.NDArray[np.float64]:
        """Return a canonical object-frame pose (4, 4) carried into the fitted object frame.

        Position through the field; rotation through the field's local Jacobian (I + dD/dx),
        re-orthonormalised by polar decomposition (a global scale does not rotate). ``radius`` > 0
        averages the Jacobian around the origin (:meth:`DeformationField.warp_pose`).
        """
        out = self.field.warp_pose(T_obj_x, radius=radius)
        out[:3, 3] *= self.scale
        return out

    def transfer_functional(self, *, radius: float = 0.05, rotation: str = "surface") -> FunctionalTransfer:
        """Return the canonical functional grasp pose and point warped onto the observed instance.

        The origin and the functional point go through the field. The rotation (``rotation``):

        * ``"surface"``: the grasp turns with the canonical surface around it, the weighted best rigid
          fit (:meth:`DeformationField.local_rotation`) of the canonical mesh vertices, Gaussian weights of
          width ``radius`` (m) about the grasp origin, to their warped positions: the part the hand holds.
        * ``"jacobian"``: the field's Jacobian averaged over a cube of half-width ``radius`` about the
          origin (:meth:`warp_pose`); inside a handle's loop the field is only interpolated, and where it
          stretches a part unevenly (a can's handle moved out further at the top than at the bottom) its
          shear reads as a turn the handle does not make.

        On the rendered held-out views of bench shape (12 per category, 16-instance spaces) the median
        rotation error of the functional grasp was 3.0 / 1.5 / 1.6 deg with "surface" against 5.9 / 1.9 /
        1.8 with "jacobian" (watering can / spray bottle / mug).

        Raises:
            ConfigError: an unknown ``rotation``, or a radius that is negative (or 0 with "surface").
        """
        if rotation not in ("surface", "jacobian"):
            raise ConfigError("rotation", expected="surface or jacobian", got=repr(rotation))
        if not (np.isfinite(radius) and (radius > 0.0 or (radius == 0.0 and rotation == "jacobian"))):
            raise ConfigError("radius", expected="a positive length (m; 0 only with jacobian)", got=repr(radius))
        T_src = self.space.T_obj_functional
        if rotation == "jacobian":
            T_obj = self.warp_pose(T_src, radius=radius)
        else:
            v = self.space.vertices
            g = np.exp(-0.5 * np.sum((v - T_src[:3, 3]) ** 2, axis=1) / radius**2)
            if not float(g.sum()) > 1e-9:  # the grasp far from every vertex: no surface to follow
                T_obj = self.warp_pose(T_src, radius=radius)
            else:
                T_obj = np.eye(4)
                T_obj[:3, :3] = self.field.local_rotation(v, g) @ T_src[:3, :3]
                T_obj[:3, 3] = self.warp_points(T_src[None, :3, 3])[0]
        point = self.warp_points(self.space.functional_point[None])[0]
        return FunctionalTransfer(T_obj, point, self.T_world_obj @ T_obj, self.T_world_obj[:3, :3] @ point
                                  + self.T_world_obj[:3, 3])


class _Model(NamedTuple):
    offset: npt.NDArray[np.float64]  # (P, 3) sample positions under the mean shape
    jac: npt.NDArray[np.float64]  # (P, 3, K) their motion per unit of latent code
    normals: npt.NDArray[np.float64]  # (P, 3) canonical normals
    field_jac: npt.NDArray[np.float64]  # (P, 3, 3, K + 1) dD/dx at the samples: mean, then per code unit
    mean_normals: npt.NDArray[np.float64]  # (P, 3) unit normals under the mean shape (code 0: every rigid start)
    focus_offset: npt.NDArray[np.float64]  # (3,) the functional grasp origin under the mean shape
    focus_jac: npt.NDArray[np.float64]  # (3, K) its motion per unit of latent code


class _State(NamedTuple):
    R: npt.NDArray[np.float64]
    t: npt.NDArray[np.float64]
    logs: float
    z: npt.NDArray[np.float64]


def _skew(v: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _exp_so3(omega: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Rodrigues' formula: the rotation matrix of rotation vector ``omega``."""
    theta = float(np.linalg.norm(omega))
    K = _skew(omega)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + math.sin(theta) / theta * K + (1.0 - math.cos(theta)) / theta**2 * K @ K


def _left_jacobian(omega: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """SO(3) left Jacobian: Exp(omega + d) ~ Exp(J_l(omega) d) Exp(omega)."""
    theta = float(np.linalg.norm(omega))
    K = _skew(omega)
    if theta < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 6.0
    return (np.eye(3) + (1.0 - math.cos(theta)) / theta**2 * K
            + (theta - math.sin(theta)) / theta**3 * K @ K)


class _Problem:
    """The cost of one outer iteration (fixed correspondences and normals) and its analytic gradient."""

    def __init__(
        self, obs: npt.NDArray[np.float64], p0: npt.NDArray[np.float64], E: npt.NDArray[np.float64] | None,
        n_world: npt.NDArray[np.float64], state: _State, pivot: npt.NDArray[np.float64],
        cfg: RegistrationConfig, *, free_shape: bool, weights: npt.NDArray[np.float64] | None = None,
    ) -> None:
        """``E`` (N, 3, K): the pairs' motion per unit of code; None only for a rigid fit at code 0."""
        self.obs, self.p0, self.E, self.state, self.pivot, self.cfg = obs, p0, E, state, pivot, cfg
        if E is None and (free_shape or np.any(state.z)):
            raise ConfigError("registration problem", expected="the code Jacobian E", got="None")
        # (3N, K) view for matrix-vector products (a batched (N, 3, K) @ (K,) is several times slower).
        self.E2 = None if E is None else np.ascontiguousarray(E).reshape(-1, E.shape[2])
        # Per-point weights of mean 1 (the data term's scale against the prior stays that of N points).
        self.weights = None if weights is None else weights * (weights.shape[0] / float(np.sum(weights)))
        self.free_shape = free_shape
        a = _GENERIC["tangent_weight"] if cfg.tangent_weight is None else cfg.tangent_weight
        self.normals = n_world
        self.tangent = a
        self.k = state.z.shape[0]
        # A rigid fit moves the model only by the increment (omega, shift): its shape and scale, hence
        # s R p + t - pivot, are the same at every evaluation (the same arithmetic as residuals' otherwise).
        self._last: tuple[npt.NDArray[np.float64], tuple[Any, ...]] | None = None  # x and its residuals
        self._rigid_base: npt.NDArray[np.float64] | None = None
        self._rigid_sp: npt.NDArray[np.float64] | None = None
        if not free_shape:
            z = state.z
            p = self.p0 if self.E2 is None else self.p0 + (self.E2 @ z).reshape(-1, 3)
            s = math.exp(state.logs + 0.0)
            self._rigid_sp = s * p @ state.R.T
            self._rigid_base = self._rigid_sp + state.t - pivot

    def unpack(self, x: npt.NDArray[np.float64]) -> tuple[Any, Any, float, Any]:
        omega = x[:3] * _OMEGA_UNIT
        shift = x[3:6] * _SHIFT_UNIT
        if self.free_shape:
            dlogs = x[6] * _LOGS_UNIT if self.cfg.estimate_scale else 0.0
            z = x[7:]
        else:
            dlogs, z = 0.0, self.state.z
        return omega, shift, dlogs, z

    def x0(self) -> npt.NDArray[np.float64]:
        return np.concatenate([np.zeros(7), self.state.z]) if self.free_shape else np.zeros(6)

    def residuals(self, x: npt.NDArray[np.float64]) -> tuple[Any, ...]:
        # The optimiser's last evaluation is usually at its result, whose residuals _fit asks for again.
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1]
        own = np.array(x, dtype=np.float64)  # the outputs' views (the code z) into an array the optimiser cannot reuse
        out = self._residuals(own)
        self._last = (own, out)
        return out

    def _residuals(self, x: npt.NDArray[np.float64]) -> tuple[Any, ...]:
        omega, shift, dlogs, z = self.unpack(x)
        Rw = _exp_so3(omega)
        s = math.exp(self.state.logs + dlogs)
        if self._rigid_base is not None and self._rigid_sp is not None:
            sp_world = self._rigid_sp
            a = self._rigid_base @ Rw.T
        else:
            assert self.E2 is not None  # set for every free-shape problem (__init__)
            p = self.p0 + (self.E2 @ z).reshape(-1, 3)  # (N, 3) object frame
            sp_world = s * p @ self.state.R.T  # s R p
            a = (sp_world + self.state.t - self.pivot) @ Rw.T
        r = a + self.pivot + shift - self.obs
        # M r with M = a I + (1 - a) n n^T, without forming the (N, 3, 3) matrices.
        nr = vector_dots(self.normals, r)  # np.sum(normals * r, axis=1), the same bits, faster
        Mr = self.tangent * r + ((1.0 - self.tangent) * nr)[:, None] * self.normals
        d = np.sqrt(np.maximum(vector_dots(r, Mr), 0.0))
        return omega, Rw, s, z, sp_world, a, Mr, d

    def cost_and_grad(self, x: npt.NDArray[np.float64]) -> tuple[float, npt.NDArray[np.float64]]:
        cfg = self.cfg
        omega, Rw, s, z, sp_world, a, Mr, d = self.residuals(x)
        n = self.obs.shape[0]
        delta = cfg.huber
        inlier = d <= delta
        rho = np.where(inlier, 0.5 * d * d, delta * d - 0.5 * delta * delta)
        weight = np.where(inlier, 1.0, delta / np.maximum(d, 1e-300))
        if self.weights is not None:
            rho = rho * self.weights
            weight = weight * self.weights
        norm = 1.0 / (n * cfg.noise**2)
        G = (weight * norm)[:, None] * Mr  # d cost / d m_j
        logs = self.state.logs + (x[6] * _LOGS_UNIT if self.free_shape and cfg.estimate_scale else 0.0)
        prior = cfg.latent_weight / n
        cost = norm * float(rho.sum())
        grad = np.zeros_like(x)
        # sum_j a_j x G_j = sum over the antisymmetric part of sum_j a_j G_j^T.
        C = a.T @ G
        axg = np.array([C[1, 2] - C[2, 1], C[2, 0] - C[0, 2], C[0, 1] - C[1, 0]])
        grad[:3] = _left_jacobian(omega).T @ axg * _OMEGA_UNIT
        grad[3:6] = G.sum(axis=0) * _SHIFT_UNIT
        if self.free_shape:
            cost += prior * (float(z @ z) + (logs / cfg.scale_prior) ** 2 if cfg.estimate_scale else float(z @ z))
            if cfg.estimate_scale:
                grad[6] = (float(np.sum(G * (sp_world @ Rw.T))) + prior * 2.0 * logs / cfg.scale_prior**2) * _LOGS_UNIT
            # d m / d z = Rw s R E: pull G back into the object frame once, then contract with E.
            back = s * (G @ Rw) @ self.state.R  # (N, 3)
            assert self.E2 is not None
            grad[7:] = back.reshape(-1) @ self.E2 + prior * 2.0 * z
        return cost, grad

    def apply(self, x: npt.NDArray[np.float64]) -> _State:
        omega, shift, dlogs, z = self.unpack(x)
        Rw = _exp_so3(omega)
        st = self.state
        t = Rw @ (st.t - self.pivot) + self.pivot + shift
        return _State(Rw @ st.R, t, st.logs + dlogs, np.array(z, dtype=np.float64))


#: Models already sampled per shape space and (model_points, seed): registering many views of one
#: category then pays the kernel evaluations once.
_MODELS: weakref.WeakKeyDictionary[ShapeSpace, dict[tuple[int, int], _Model]] = weakref.WeakKeyDictionary()


def _model(space: ShapeSpace, cfg: RegistrationConfig) -> _Model:
    cached = _MODELS.setdefault(space, {})
    key = (cfg.model_points, cfg.seed)
    if key in cached:
        return cached[key]
    mesh = space.canonical_mesh()
    points, faces = trimesh.sample.sample_surface(mesh, cfg.model_points, seed=cfg.seed)
    canonical = np.asarray(points, dtype=np.float64)
    offset, jac = space.linear_map(canonical)
    # The field's Jacobian is linear in the code as well (it is linear in the field parameters).
    zero = DeformationField.identity(space.centres, space.beta)
    field_jac = np.stack(
        [zero.from_parameters(space.mean).jacobian(canonical)]
        + [zero.from_parameters(b).jacobian(canonical) for b in space.basis],
        axis=3,
    )
    normals = np.asarray(mesh.face_normals[faces], dtype=np.float64)
    f_offset, f_jac = space.linear_map(space.T_obj_functional[None, :3, 3])
    model = _Model(offset, jac, normals, field_jac, _warped_normals(normals, field_jac, np.zeros(len(space.basis))),
                   f_offset[0], f_jac[0])
    cached[key] = model
    return model


def _positions(model: _Model, state: _State) -> npt.NDArray[np.float64]:
    """Return the world positions (P, 3) of all model samples under ``state``."""
    jac = model.jac.reshape(-1, model.jac.shape[2])  # (3P, K) view: one matrix-vector product
    p_obj = model.offset + (jac @ state.z).reshape(-1, 3)
    return math.exp(state.logs) * p_obj @ state.R.T + state.t


def _warped_normals(normals: npt.NDArray[np.float64], field_jac: npt.NDArray[np.float64],
                    z: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    # Normals move with the field: n' ~ (I + dD/dx)^-T n.
    J = np.eye(3) + (field_jac.reshape(-1, field_jac.shape[3]) @ np.concatenate([[1.0], z])).reshape(-1, 3, 3)
    out = np.linalg.solve(np.transpose(J, (0, 2, 1)), normals[:, :, None])[:, :, 0]
    return out / np.maximum(vector_norms(out)[:, None], 1e-12)


def _normals(model: _Model, z: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Return the unit normals (P, 3) of the model samples under code ``z``, in the object frame."""
    if not np.any(z):  # the rigid starts: solved once per model
        return model.mean_normals
    return _warped_normals(model.normals, model.field_jac, z)


def _fit(
    model: _Model, space: ShapeSpace, obs: npt.NDArray[np.float64], state: _State, cfg: RegistrationConfig, *,
    outer: int, free_shape: bool, camera: npt.NDArray[np.float64] | None,
) -> tuple[_State, float, bool, int, float]:
    converged, cost, rms, it = False, math.inf, math.inf, 0
    normals_obj, normals_code = None, None
    # Reverse pairs (shape free, a camera known): a fixed subset of the model, about half of which faces the
    # camera, the same at every update; each facing one is matched to its closest observed point.
    share = cfg.reverse_share or 0.0
    reverse = free_shape and share > 0.0 and camera is not None
    if reverse:
        obs_tree = cKDTree(obs)
        rev_pick = np.sort(np.random.default_rng(cfg.seed).permutation(model.offset.shape[0])[: 2 * cfg.reverse_points])
    previous = math.inf
    moved: npt.NDArray[np.float64] | None = None  # the model's positions under the current state, when known
    for step in range(1, outer + 1):
        it = step
        if normals_code is None or not np.array_equal(normals_code, state.z):
            normals_obj, normals_code = _normals(model, state.z), state.z.copy()
        assert normals_obj is not None  # set on the first step (internal invariant, not user input)
        world = _positions(model, state) if moved is None else moved
        n_world = normals_obj @ state.R.T
        keep = np.arange(world.shape[0])
        if camera is not None:
            # Only the side facing the camera can have produced the observed points.
            facing = np.flatnonzero(vector_dots(n_world, camera - world) > 0.0)
            if facing.size >= MIN_OBSERVED_POINTS:
                keep = facing
        idx = keep[_nearest(world[keep], obs)]
        pivot = world[idx].mean(axis=0)
        weights = None
        if cfg.focus_share > 0.0 and (free_shape or cfg.focus_rigid):
            weights = _focus_weights(obs, model, state, cfg)
        pairs_obs, pairs_idx = obs, idx
        if reverse:
            rev_idx = np.intersect1d(keep, rev_pick, assume_unique=True)
            rdist, onear = obs_tree.query(world[rev_idx])
            if cfg.reverse_trim > 0.0:
                near = rdist <= cfg.reverse_trim
                rev_idx, onear = rev_idx[near], onear[near]
            if rev_idx.size:
                # The forward weights keep their mean 1; the reverse pairs together get ``share`` of the total.
                w_fwd = np.ones(obs.shape[0]) if weights is None else weights * (obs.shape[0] / float(np.sum(weights)))
                w_rev = np.full(rev_idx.size, share / (1.0 - share) * obs.shape[0] / rev_idx.size)
                weights = np.concatenate([w_fwd, w_rev])
                pairs_obs, pairs_idx = np.concatenate([obs, obs[onear]]), np.concatenate([idx, rev_idx])
        # A rigid fit at code 0 needs no code Jacobian of its pairs (the largest array gathered here).
        E = model.jac[pairs_idx] if free_shape or np.any(state.z) else None
        problem = _Problem(
            pairs_obs, model.offset[pairs_idx], E, n_world[pairs_idx], state, pivot, cfg,
            free_shape=free_shape, weights=weights,
        )
        # SciPy's L-BFGS-B, the same iterates as scipy.optimize.minimize without its per-call wrappers.
        x_opt, cost = minimize_lbfgsb(problem.cost_and_grad, problem.x0(), maxiter=cfg.inner_iterations)
        new_state = problem.apply(x_opt)
        rms = float(np.sqrt(np.mean(problem.residuals(x_opt)[-1][: obs.shape[0]] ** 2)))
        moved = _positions(model, new_state)  # also the next iteration's model
        motion = moved[idx] - world[idx]
        state = new_state
        settled = abs(previous - cost) <= cfg.cost_tolerance * abs(cost)
        previous = cost
        if float(np.max(vector_norms(motion))) < cfg.tolerance or settled:
            converged = True
            break
    return state, cost, converged, it, rms


def _nearest(points: npt.NDArray[np.float64], queries: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Return the index (Q,) of each query's (Q, 3) nearest point of ``points`` (P, 3) (exact, as cKDTree's).

    small_gicp's k-d tree (nanoflann) builds and answers these in half the time of scipy's cKDTree: one
    tree per outer iteration was a fifth of a registration's time.
    """
    tree = small_gicp.KdTree(np.ascontiguousarray(points), num_threads=1)
    return np.asarray(tree.batch_nearest_neighbor_search(np.ascontiguousarray(queries), num_threads=1)[0],
                      dtype=np.int64)


def _focus_weights(
    obs: npt.NDArray[np.float64], model: _Model, state: _State, cfg: RegistrationConfig
) -> npt.NDArray[np.float64] | None:
    """Return weights 1 + alpha g (N,) of the observed points, g their Gaussian nearness to the warped grasp.

    With G = sum g, the points near the grasp hold the share (1 + alpha) G / (N + alpha G) of the weight;
    alpha makes it ``focus_share`` where it is smaller (None: it is not), up to ``_FOCUS_MAX``: where the
    grasp's part was hardly seen, a handful of points must not carry the fit.
    """
    focus = math.exp(state.logs) * state.R @ (model.focus_offset + model.focus_jac @ state.z) + state.t
    g = np.exp(-0.5 * np.sum((obs - focus) ** 2, axis=1) / cfg.focus_radius**2)
    near, share = float(g.sum()), cfg.focus_share
    if not near > 1e-9 or near >= share * obs.shape[0]:
        return None
    alpha = min((share * obs.shape[0] - near) / (near * (1.0 - share)), _FOCUS_MAX)
    return 1.0 + alpha * g


def _starts(angle_deg: float, centre_obj: npt.NDArray[np.float64]) -> list[npt.NDArray[np.float64]]:
    """Return object-frame motions (4, 4): identity, then ``angle`` about 14 axes through ``centre_obj``.

    The axes are the 6 coordinate directions and the 8 cube diagonals, so any misalignment up to about
    ``angle`` lies within roughly half of it from one start.
    """
    out = [np.eye(4)]
    if angle_deg <= 0.0:
        return out
    axes = [*np.eye(3), *-np.eye(3)]
    axes += [np.array([a, b, c]) / math.sqrt(3.0) for a in (1, -1) for b in (1, -1) for c in (1, -1)]
    for axis in axes:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(math.radians(angle_deg) * axis).as_matrix()
        T[:3, 3] = centre_obj - T[:3, :3] @ centre_obj
        out.append(T)
    return out


def register(
    space: ShapeSpace,
    observed_world: npt.NDArray[np.float64],
    T_world_obj_init: npt.NDArray[np.float64],
    *,
    config: RegistrationConfig | None = None,
    camera_position: npt.NDArray[np.float64] | None = None,
) -> ShapeFit:
    """Return the shape-space fit of ``space``'s model to observed points (N, 3) in the world.

    Args:
        T_world_obj_init: (4, 4) coarse pose of the object frame (pose estimation, ICP).
        camera_position: (3,) world position of the camera that saw the points; when given, only
            model points facing it are matched (a single view never sees the far side).

    Raises:
        TooFewPointsError, ShapeError, NonFiniteError: bad points.
        InvalidPoseError: the initial pose is not a rigid transform.
        RegistrationError: the cloud is far from the model at the initial pose.
    """
    cfg = config or RegistrationConfig()
    cfg = cfg.resolved(space.category)
    obs = check_points("observed_world", observed_world, min_points=MIN_OBSERVED_POINTS)
    T0 = check_array("T_world_obj_init", T_world_obj_init, (4, 4))
    R0 = T0[:3, :3]
    if not (np.allclose(T0[3], (0, 0, 0, 1)) and np.allclose(R0.T @ R0, np.eye(3), atol=1e-6)
            and np.linalg.det(R0) > 0):
        raise InvalidPoseError("T_world_obj_init", expected="a rigid 4x4 transform", got="a non-rigid matrix")
    camera = None if camera_position is None else check_array("camera_position", camera_position, (3,))
    model = _model(space, cfg)
    k = space.latent_size
    world = model.offset @ R0.T + T0[:3, 3]
    median = float(np.median(cKDTree(world).query(obs)[0]))
    if median > cfg.max_init_distance:
        raise RegistrationError(
            "observed points", expected=f"within {cfg.max_init_distance:.3f} m of the model at the initial pose",
            got=f"median distance {median:.3f} m", hint="check the coarse pose and the segmentation",
        )
    rng = np.random.default_rng(cfg.seed)
    if obs.shape[0] > cfg.max_observed:
        obs = obs[rng.choice(obs.shape[0], cfg.max_observed, replace=False)]
    few = obs[rng.choice(obs.shape[0], min(cfg.init_points, obs.shape[0]), replace=False)]
    centre = model.offset.mean(axis=0)
    candidates = []
    halving = 0 < cfg.init_keep and cfg.init_outer_iterations > 1
    first = 1 if halving else cfg.init_outer_iterations
    for motion in _starts(cfg.init_angle_deg, centre):
        T = T0 @ motion
        start = _State(T[:3, :3], T[:3, 3], 0.0, np.zeros(k))
        state, cost, _, _, _ = _fit(model, space, few, start, cfg, outer=first, free_shape=False, camera=camera)
        candidates.append((cost, state))
    candidates.sort(key=lambda c: c[0])
    if halving:
        # Starts far from the truth already fit badly after one correspondence update; only the best
        # continue (the rest stay ranked behind them).
        go_on = [_fit(model, space, few, st, cfg, outer=cfg.init_outer_iterations - 1, free_shape=False,
                      camera=camera)[:2] for _, st in candidates[: cfg.init_keep]]
        candidates = sorted([(c, st) for st, c in go_on], key=lambda c: c[0]) + candidates[cfg.init_keep:]
    # Refine the best few in full (shape and scale free): the rigid ranking of a nearly symmetric object
    # can be close, and the deformation decides between them.
    fits = [
        _fit(model, space, obs, start, cfg, outer=cfg.outer_iterations, free_shape=True, camera=camera)
        for _, start in candidates[: cfg.refine_starts]
    ]
    state, cost, converged, iterations, rms = min(fits, key=lambda f: f[1])
    T = np.eye(4)
    T[:3, :3] = polar_rotation(state.R)  # products of increments drift from orthonormal by rounding only
    T[:3, 3] = state.t
    _log.debug("shape registration: cost %.4g after %d iterations (converged %s)", cost, iterations, converged)
    return ShapeFit(space, state.z, float(math.exp(state.logs)), T, cost, converged, iterations, rms)


#: Per category: a fit of at most this cost is taken without registering the remaining pose candidates
#: (:func:`register_first_good`). Spray bottle, the pipeline's two ranked turns on the first frames of 30
#: trials (instances 0-29, the protocol's yaws, bench perceive's frames): fits within 5 deg of the truth
#: cost 0.21-0.46, the other turn's fits 0.52-2.3 (0.64 and up where more than 35 deg off); at 0.5 the first
#: candidate was taken in 24 of 30 frames, each time the one the lowest cost of both would choose. Not set
#: for the watering can (a turn 179 deg off fitted at 0.40 where the right one cost 0.24) nor the mug (turns
#: 178 deg off at 0.26 and below): they register every candidate.
ACCEPT_COST: dict[str, float] = {"spray_bottle": 0.5}


def register_first_good(
    space: ShapeSpace,
    observed_world: npt.NDArray[np.float64],
    starts: list[npt.NDArray[np.float64]],
    *,
    accept_cost: float | None = None,
    config: RegistrationConfig | None = None,
    camera_position: npt.NDArray[np.float64] | None = None,
) -> ShapeFit:
    """Return the lowest-cost :func:`register` fit over initial poses ``starts`` (4, 4), best-ranked first,
    stopping at the first fit whose cost is at most ``accept_cost``.

    ``accept_cost``: None takes the category's :data:`ACCEPT_COST` (every start is registered where it has
    none); ``math.inf`` stops after the first, 0 registers them all (a cost is positive).

    Raises:
        ConfigError: no starts, or a negative or NaN ``accept_cost``.
        As :func:`register`.
    """
    if not starts:
        raise ConfigError("registration starts", expected="at least one initial pose", got="none")
    limit = ACCEPT_COST.get(space.category, 0.0) if accept_cost is None else float(accept_cost)
    if not limit >= 0.0:
        raise ConfigError("accept_cost", expected="a cost >= 0 (or None)", got=repr(accept_cost))
    best: ShapeFit | None = None
    for T0 in starts:
        fit = register(space, observed_world, T0, config=config, camera_position=camera_position)
        if best is None or fit.cost < best.cost:
            best = fit
        if fit.cost <= limit:
            break
    assert best is not None
    return best
