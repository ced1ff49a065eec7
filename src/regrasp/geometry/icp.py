"""Rigid registration: robust point-to-plane ICP (or GICP) on small_gicp, a multi-hypothesis mode, and a
plain point-to-point ICP baseline.

Naming follows the pose convention: the result ``T_target_source`` maps source points into the target
frame (``p_target = T_target_source @ p_source``). In the pipeline the source is an observed, partial,
noisy view (camera or world frame) and the target the full model surface in the object frame.

Robust mode. small_gicp's Python API has no M-estimator kernels, so robustness comes from a
coarse-to-fine schedule of correspondence-rejection distances (a truncated-quadratic kernel whose
cut-off shrinks geometrically from ``max_correspondence_distance`` to ``final_distance``): far
stages pull the cloud in, the tight final stage ignores outliers and the parts of the model that the
view does not see.

Fit score. A partial view covers only part of the model, so the score is measured from the source
side: the fraction of source points within ``inlier_distance`` of the model surface (every observed
point should lie on the model), then the RMS distance of those inliers. Model points without a
source partner cost nothing. A 90-degree flip of an elongated shape leaves many observed points off
the surface and loses on this score, which is how :func:`register_multi` picks the right hypothesis.

Visible surfaces. Given the camera position (``viewpoint``) and a target prepared with outward
normals, later stages match and score only target surfaces that face the camera (back-face culling,
see :class:`RegistrationTarget`): a view of a mug's thin wall cannot snap onto the wall's far side,
and a flipped hypothesis cannot explain the view with surfaces the camera could not have seen.

Method. Point-to-plane is the default: on the rendered views of the ICP benchmark, GICP's
plane-to-plane residual converged into wrong minima more often from 20-30 degrees of error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import small_gicp
from scipy.spatial import cKDTree

from regrasp.errors import InputError, RegistrationError, TooFewPointsError, UnknownNameError
from regrasp.geometry.rotations import hypothesis_rotations
from regrasp.geometry.transforms import check_pose, check_poses
from regrasp.typing import FloatArray, Pose, check_array, check_points

__all__ = [
    "IcpResult",
    "RegistrationTarget",
    "METHODS",
    "MIN_POINTS",
    "register",
    "register_multi",
    "icp_point_to_point",
    "fit_score",
]

#: Registration methods of :func:`register`: small_gicp factor names.
METHODS: dict[str, str] = {"gicp": "GICP", "plane": "PLANE_ICP", "point": "ICP"}

#: Fewest points (after downsampling) a registration accepts: a 6-DoF fit needs well over 3, and
#: covariance / normal estimation needs a neighbourhood of at least 5.
MIN_POINTS = 10

#: Neighbours for the covariances (GICP) and normals (point-to-plane) of both clouds.
_NEIGHBOURS = 10


@dataclass(frozen=True)
class IcpResult:
    """Outcome of a rigid registration.

    Attributes:
        T_target_source: (4, 4) pose mapping source points into the target frame.
        rmse: RMS distance (m) of the inlier source points to the nearest target point.
        inlier_fraction: fraction of (downsampled) source points within the inlier distance.
        iterations: optimiser iterations over all stages (and, for multi-hypothesis, the winner's).
        converged: whether the final stage met the convergence criteria before its iteration cap.
        hypothesis: index of the winning initial rotation in :func:`register_multi` (0 otherwise).
    """

    T_target_source: Pose
    rmse: float
    inlier_fraction: float
    iterations: int
    converged: bool
    hypothesis: int = 0


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float | np.floating | np.integer) and np.isfinite(value) and value > 0):
        raise InputError(name, expected="a positive finite number", got=repr(value))
    return float(value)


def _method(name: str) -> str:
    if name not in METHODS:
        raise UnknownNameError(f"registration method {name!r}", expected="one of " + ", ".join(METHODS))
    return METHODS[name]


@dataclass(frozen=True)
class _Surface:
    """A target point set ready for small_gicp (normals, covariances, k-d tree) and for scoring."""

    cloud: small_gicp.PointCloud
    tree: small_gicp.KdTree
    kdtree: cKDTree
    points: FloatArray
    centroid: FloatArray


def _surface(points: FloatArray, num_threads: int) -> _Surface:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    cloud = small_gicp.PointCloud(pts)
    tree = small_gicp.KdTree(cloud, num_threads=num_threads)
    small_gicp.estimate_normals_covariances(cloud, tree, num_neighbors=_NEIGHBOURS, num_threads=num_threads)
    return _Surface(cloud=cloud, tree=tree, kdtree=cKDTree(pts), points=pts, centroid=pts.mean(axis=0))


def _fibonacci_sphere(n: int) -> FloatArray:
    """Return n nearly evenly spread unit vectors (n, 3) (golden-angle spiral)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


class RegistrationTarget:
    """A target prepared once (downsampled, normals and covariances, k-d trees) for many registrations.

    With outward ``normals`` (a mesh's, for samples of its surface) the target also keeps, for
    ``view_directions`` directions spread over the sphere, the subset of points whose surface faces
    that direction (back faces culled, with ``view_margin_deg`` of slack). A registration given the
    camera position (``viewpoint``) then matches the observed points only against surfaces that
    face the camera under the current pose estimate, which removes the local minima where a view
    of one side of a thin wall (a mug's) or a flipped shape snaps onto the side facing away.

    Args:
        points: (M, 3) target points, e.g. samples of the model surface, M >= 10.
        normals: optional (M, 3) outward surface normals of the points.
        voxel: downsampling voxel edge (m); 0 keeps every point. With normals one point per voxel
            is kept (so it keeps its normal); without, the voxel centroid.
        view_directions: number of culled views prepared (only with normals).
        view_margin_deg: a point stays in a view when its normal is less than 90 + this many
            degrees away from the view direction (slack for pose error and perspective).
        num_threads: threads for the preparation.

    Attributes:
        points: (M', 3) the prepared (downsampled) points.
        centroid: (3,) their mean, the default pivot of :func:`register_multi`.
        rms_radius: RMS distance (m) of the points from the centroid (the target's size).
        has_views: whether back-face culled views are available.
    """

    def __init__(
        self,
        points: object,
        *,
        normals: object | None = None,
        voxel: float = 0.003,
        view_directions: int = 96,
        view_margin_deg: float = 30.0,
        num_threads: int = 1,
    ) -> None:
        p = check_points("target points", points, min_points=MIN_POINTS)
        if not (np.isfinite(voxel) and voxel >= 0.0):
            raise InputError("voxel", expected="a voxel size >= 0 (0 = no downsampling)", got=str(voxel))
        n: FloatArray | None = None
        if normals is not None:
            n = check_array("target normals", normals, (p.shape[0], 3))
            lengths = np.linalg.norm(n, axis=1)
            if np.any(lengths < 1e-9):
                bad = int(np.sum(lengths < 1e-9))
                raise InputError("target normals", expected="non-zero normals", got=f"{bad} zero vectors")
            n = n / lengths[:, None]
        if voxel > 0.0 and n is not None:
            keys = np.floor(p / voxel).astype(np.int64)
            _, first = np.unique(keys, axis=0, return_index=True)
            first.sort()
            p, n = p[first], n[first]
        elif voxel > 0.0:
            p = np.asarray(small_gicp.voxelgrid_sampling(p, float(voxel), num_threads=num_threads).points())[:, :3]
        if p.shape[0] < MIN_POINTS:
            raise TooFewPointsError(
                "target points", expected=f"at least {MIN_POINTS} points after {voxel} m voxels",
                got=f"{p.shape[0]}", hint="use a smaller voxel",
            )
        self.voxel = float(voxel)
        self.full = _surface(p, num_threads)
        self.points: FloatArray = self.full.points
        self.normals: FloatArray | None = n
        self.centroid: FloatArray = self.points.mean(axis=0)
        self.rms_radius = float(np.sqrt(np.mean(np.sum((self.points - self.centroid) ** 2, axis=1))))
        self.directions: FloatArray = np.zeros((0, 3))
        self._views: list[_Surface] = []
        if n is not None and view_directions > 0:
            cos_limit = -np.sin(np.radians(float(view_margin_deg)))
            self.directions = _fibonacci_sphere(int(view_directions))
            for d in self.directions:
                keep = n @ d > cos_limit
                self._views.append(_surface(p[keep], num_threads) if np.count_nonzero(keep) >= MIN_POINTS
                                   else self.full)

    @property
    def has_views(self) -> bool:
        return bool(self._views)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def surface_facing(self, viewpoint: FloatArray | None) -> _Surface:
        """Return the prepared surface seen from ``viewpoint`` (3,) in the target frame (all of it if None)."""
        if viewpoint is None or not self._views:
            return self.full
        d = viewpoint - self.centroid
        norm = float(np.linalg.norm(d))
        if norm < 1e-9:
            return self.full
        return self._views[int(np.argmax(self.directions @ (d / norm)))]

    def distances(self, points: object) -> FloatArray:
        """Return the distance (N,) of each point (N, 3), given in the target frame, to its nearest target point."""
        p = check_points("points", points, min_points=0)
        d, _ = self.full.kdtree.query(p, k=1)
        return np.asarray(d, dtype=float)


def _as_target(target: RegistrationTarget | object) -> RegistrationTarget:
    return target if isinstance(target, RegistrationTarget) else RegistrationTarget(target)


@dataclass(frozen=True)
class _Source:
    cloud: small_gicp.PointCloud
    points: FloatArray  # (N, 3) the downsampled points the score is measured on


def _prepare_source(
    source: FloatArray, voxel: float, num_threads: int, *, name: str = "source", max_points: int | None = None,
    method: str = METHODS["gicp"],
) -> _Source:
    if voxel > 0.0:
        down = np.asarray(small_gicp.voxelgrid_sampling(source, voxel, num_threads=num_threads).points())[:, :3]
    else:
        down = source
    if max_points is not None and down.shape[0] > max_points:
        # Evenly spaced indices keep the spatial spread of the voxel order, deterministically.
        down = down[np.linspace(0, down.shape[0] - 1, max_points).astype(np.int64)]
    if down.shape[0] < MIN_POINTS:
        raise TooFewPointsError(
            name, expected=f"at least {MIN_POINTS} points after {voxel} m voxel downsampling",
            got=f"{down.shape[0]} (from {source.shape[0]})", hint="pass more points or a smaller voxel",
        )
    down = np.ascontiguousarray(down, dtype=np.float64)
    cloud = small_gicp.PointCloud(down)
    if method == METHODS["gicp"]:
        # Only GICP's factor reads the source's covariances; point-to-plane and point-to-point ICP use the
        # target's normals and the source's points alone (the same poses without them, a k-d tree less).
        small_gicp.estimate_normals_covariances(
            cloud, small_gicp.KdTree(cloud, num_threads=num_threads), num_neighbors=_NEIGHBOURS,
            num_threads=num_threads,
        )
    return _Source(cloud=cloud, points=down)


def fit_score(
    T_target_source: object,
    source: object,
    target: RegistrationTarget | object,
    *,
    inlier_distance: float,
    viewpoint: object | None = None,
) -> tuple[float, float]:
    """Return (inlier fraction, inlier RMS distance in m) of source points (N, 3) under a pose.

    The fraction counts source points within ``inlier_distance`` of the target (of its surfaces that
    face ``viewpoint``, the camera position (3,) in the source frame, when given and the target has
    normals); the RMS is over those points (``inf`` when there are none).
    """
    T = check_pose("T_target_source", T_target_source)
    p = check_points("source", source)
    vp = None if viewpoint is None else check_array("viewpoint", viewpoint, (3,))
    return _score(T, p, _as_target(target), _positive("inlier_distance", inlier_distance), vp)


def _facing(target: RegistrationTarget, T: FloatArray, viewpoint: FloatArray | None) -> _Surface:
    if viewpoint is None:
        return target.full
    return target.surface_facing(T[:3, :3] @ viewpoint + T[:3, 3])


def _score(
    T: FloatArray,
    source_pts: FloatArray,
    target: RegistrationTarget,
    inlier_distance: float,
    viewpoint: FloatArray | None = None,
) -> tuple[float, float]:
    moved = source_pts @ T[:3, :3].T + T[:3, 3]
    d, _ = _facing(target, T, viewpoint).kdtree.query(moved, k=1, distance_upper_bound=inlier_distance)
    inl = np.isfinite(d)
    frac = float(np.mean(inl))
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if np.any(inl) else float("inf")
    return frac, rmse


def _schedule(start: float, final: float, *, robust: bool) -> list[float]:
    """Return the rejection distances, coarse to fine, halving from ``start`` down to ``final``."""
    if not robust or final >= start:
        return [start]
    out = [start]
    while out[-1] / 2.0 > final:
        out.append(out[-1] / 2.0)
    out.append(final)
    return out


def _align(
    target: RegistrationTarget,
    source: _Source,
    T: Pose,
    *,
    method: str,
    distances: list[float],
    max_iterations: int,
    num_threads: int,
    viewpoint: FloatArray | None = None,
    cull_from: int = 1,
) -> tuple[Pose, int, bool]:
    iterations = 0
    converged = False
    for stage, dist in enumerate(distances):
        # The culled view is re-chosen at every stage from the current pose estimate. Stages before
        # ``cull_from`` match the whole target: with tens of degrees of error the estimated camera
        # direction is too far off to cull by, and a culled view missing seen surfaces pulls wrong.
        surface = _facing(target, T, viewpoint if stage >= cull_from else None)
        res = small_gicp.align(
            surface.cloud, source.cloud, surface.tree, init_T_target_source=T, registration_type=method,
            max_correspondence_distance=dist, num_threads=num_threads, max_iterations=max_iterations,
        )
        if res.num_inliers < 6:
            # Too few correspondences: the optimiser's answer is not determined; keep the last pose.
            converged = False
            break
        T = np.asarray(res.T_target_source, dtype=float)
        iterations += int(res.iterations)
        converged = bool(res.converged)
    return T, iterations, converged


def _common_args(
    source: object, T_init: object, max_correspondence_distance: float, voxel: float, max_iterations: int
) -> tuple[FloatArray, Pose, float, float, int]:
    src = check_points("source", source, min_points=MIN_POINTS)
    T0 = check_pose("T_init", T_init)
    dmax = _positive("max_correspondence_distance", max_correspondence_distance)
    if not (np.isfinite(voxel) and voxel >= 0.0):
        raise InputError("voxel", expected="a voxel size >= 0 (0 = no downsampling)", got=str(voxel))
    if not isinstance(max_iterations, int | np.integer) or max_iterations < 1:
        raise InputError("max_iterations", expected="a positive integer", got=repr(max_iterations))
    return src, T0, dmax, float(voxel), int(max_iterations)


def register(
    source: object,
    target: RegistrationTarget | object,
    *,
    T_init: object = np.eye(4),
    max_correspondence_distance: float = 0.03,
    method: str = "plane",
    robust: bool = True,
    final_distance: float = 0.005,
    inlier_distance: float = 0.004,
    voxel: float = 0.005,
    max_iterations: int = 30,
    viewpoint: object | None = None,
    num_threads: int = 1,
    coarse_points: int | None = None,
) -> IcpResult:
    """Return the rigid pose aligning ``source`` (N, 3) to ``target``, refined from ``T_init``.

    Args:
        source: (N, 3) points in the source frame (e.g. a segmented camera view).
        target: a :class:`RegistrationTarget` (prepare once, reuse) or (M, 3) points.
        T_init: (4, 4) initial ``T_target_source``; its error should be inside the convergence basin
            (tens of degrees, a few centimetres); for larger errors use :func:`register_multi`.
        max_correspondence_distance: largest source-target pair distance (m) of the first stage.
        method: ``"gicp"`` (distribution to distribution), ``"plane"`` (point to plane) or
            ``"point"`` (point to point), all small_gicp.
        robust: shrink the rejection distance stage by stage from ``max_correspondence_distance``
            to ``final_distance`` (see the module doc); False runs one stage at the first distance.
        final_distance: rejection distance (m) of the last robust stage; a few times the noise.
        inlier_distance: distance (m) within which a source point counts as fitting (the score).
        voxel: source downsampling voxel (m); 0 keeps every point.
        max_iterations: iteration cap per stage.
        viewpoint: (3,) camera position in the source frame (the origin for camera-frame points).
            With a target prepared with normals, from the second stage on only target surfaces
            facing the camera under the current estimate are matched, and the score counts only
            those (see :class:`RegistrationTarget`).
        num_threads: threads for small_gicp.
        coarse_points: at most this many of the downsampled source points (evenly spread over them) in
            the stages before the last, which only pull the cloud in (None: all of them); the last stage
            and the score use them all.

    Raises:
        ShapeError, NonFiniteError: bad arrays.
        TooFewPointsError: fewer than :data:`MIN_POINTS` source points (after downsampling).
        InvalidPoseError: ``T_init`` not rigid.
        UnknownNameError: unknown ``method``.
        RegistrationError: no source point fits the target at the end (``T_init`` far off).
    """
    src, T0, dmax, vox, iters = _common_args(source, T_init, max_correspondence_distance, voxel, max_iterations)
    kind = _method(method)
    tgt = _as_target(target)
    fine = _prepare_source(src, vox, num_threads, method=kind)
    distances = _schedule(dmax, _positive("final_distance", final_distance), robust=robust)
    vp = None if viewpoint is None else check_array("viewpoint", viewpoint, (3,))
    if coarse_points is not None and not (isinstance(coarse_points, int | np.integer) and coarse_points >= MIN_POINTS):
        raise InputError("coarse_points", expected=f"None or an integer >= {MIN_POINTS}", got=repr(coarse_points))
    T, n_iter, cull_from = T0, 0, 1
    if coarse_points is not None and len(distances) > 1 and fine.points.shape[0] > coarse_points:
        coarse = _prepare_source(fine.points, 0.0, num_threads, max_points=int(coarse_points), method=kind)
        T, n_iter, _ = _align(tgt, coarse, T0, method=kind, distances=distances[:-1], max_iterations=iters,
                              num_threads=num_threads, viewpoint=vp)
        distances, cull_from = distances[-1:], 0  # the last stage culls, as it does in one schedule
    T, n_more, converged = _align(
        tgt, fine, T, method=kind, distances=distances, max_iterations=iters, num_threads=num_threads, viewpoint=vp,
        cull_from=cull_from,
    )
    n_iter += n_more
    frac, rmse = _score(T, fine.points, tgt, _positive("inlier_distance", inlier_distance), vp)
    if frac == 0.0:
        raise RegistrationError(
            "register", expected=f"source points within {max_correspondence_distance} m of the target under T_init",
            got="none fitting after registration", hint="T_init is far off: check frames, or use register_multi",
        )
    return IcpResult(T_target_source=T, rmse=rmse, inlier_fraction=frac, iterations=n_iter, converged=converged)


def _better(a: tuple[float, float], b: tuple[float, float], *, tie: float) -> bool:
    """Whether score ``a`` (fraction, rmse) beats ``b``: more inliers, and the lower RMS among near ties."""
    if abs(a[0] - b[0]) <= tie:
        return a[1] < b[1]
    return a[0] > b[0]


def register_multi(
    source: object,
    target: RegistrationTarget | object,
    *,
    T_init: object = np.eye(4),
    hypotheses: object | None = None,
    pivot: str = "target",
    max_correspondence_distance: float = 0.03,
    method: str = "plane",
    final_distance: float = 0.005,
    inlier_distance: float = 0.004,
    voxel: float = 0.005,
    coarse_voxel: float = 0.01,
    coarse_points: int = 120,
    coarse_iterations: int = 6,
    coarse_distance: float | None = None,
    recentre: bool = True,
    top_k: int = 5,
    coarse_keep: int | None = None,
    medium_points: int = 600,
    fine_points: int | None = None,
    max_iterations: int = 30,
    viewpoint: object | None = None,
    num_threads: int = 1,
) -> IcpResult:
    """Return the best of several registrations started from rotated copies of ``T_init``.

    Each hypothesis ``R_k`` rotates the initial guess about a pivot in the target frame:
    ``T_k = Trans(c) R_k Trans(-c) T_init``. All hypotheses run a short ICP on a coarse copy of the
    source and are ranked by :func:`fit_score` (successive halving: the best third gets the whole
    short schedule); the ``top_k`` best distinct ones get the first fine stages on a copy at twice
    ``voxel``, the best two of those the rest of the fine schedule at full resolution, and the best
    refined fit wins. Hypothesis 0 should be the identity so that a
    good initial guess is always among the candidates (the default sets have it first).

    Args:
        hypotheses: (K, 3, 3) rotations; default :func:`hypothesis_rotations` ``("icosahedral")``
            (60 rotations, every rotation within ~45 degrees of one).
        pivot: ``"target"`` rotates about the target's centroid (right when the initial guess has
            the object's position about right and its orientation wrong, as a pose estimator's),
            ``"source"`` about the centroid of the initially placed source.
        coarse_voxel: source voxel (m) for the ranking stage.
        coarse_points: at most this many source points in the ranking stage (its cost is
            hypotheses x iterations x points).
        coarse_iterations: ICP iterations per hypothesis and stage in the ranking stage.
        coarse_distance: first rejection distance (m) of the ranking stage; None = the larger of
            ``max_correspondence_distance`` and half the target's RMS radius (a hypothesis is up to
            ~45 degrees off, which moves a large object's far points by a good part of its size).
        top_k: hypotheses refined in full.
        coarse_keep: hypotheses that get the rest of the ranking schedule after its first stage (None:
            the larger of ``3 * top_k`` and a third of them).
        medium_points: at most this many source points in the first fine stages (of ``top_k`` hypotheses).
        fine_points: at most this many source points in the last stages and the final score (None: all
            of the ``voxel`` copy).
        recentre: with a ``viewpoint`` and a target prepared with normals, also shift each
            hypothesis so that the view's centroid lands on the centroid of the target surfaces
            facing the camera: a partial view's centroid sits on its visible side, not at the
            object's centre, and a large rotation about the wrong pivot moves the object far.
        Other arguments: as :func:`register`.

    Raises:
        As :func:`register`; InvalidPoseError or ShapeError for bad hypotheses; UnknownNameError for
        an unknown pivot.
    """
    src, T0, dmax, vox, iters = _common_args(source, T_init, max_correspondence_distance, voxel, max_iterations)
    kind = _method(method)
    tgt = _as_target(target)
    if hypotheses is None:
        R = hypothesis_rotations("icosahedral")
    else:
        R = check_array("hypotheses", hypotheses, ("K", 3, 3))
    if R.shape[0] == 0:
        raise InputError("hypotheses", expected="at least one rotation", got="none")
    stack = np.repeat(np.eye(4)[None], R.shape[0], axis=0)
    stack[:, :3, :3] = R
    check_poses("hypotheses", stack)  # every rotation at once (one check each cost a tenth of the ranking)
    if not isinstance(top_k, int | np.integer) or top_k < 1:
        raise InputError("top_k", expected="a positive integer", got=repr(top_k))
    inl = _positive("inlier_distance", inlier_distance)
    final = _positive("final_distance", final_distance)
    cvox = _positive("coarse_voxel", coarse_voxel)
    vp = None if viewpoint is None else check_array("viewpoint", viewpoint, (3,))

    fine = _prepare_source(src, vox, num_threads, max_points=None if fine_points is None else max(int(fine_points),
                                                                                                  MIN_POINTS),
                           method=kind)
    try:
        coarse = _prepare_source(
            src, cvox, num_threads, name="source (coarse copy)", max_points=max(int(coarse_points), MIN_POINTS),
            method=kind,
        )
    except TooFewPointsError:
        coarse = fine  # a small cloud: rank on the fine copy
    if pivot == "target":
        c = tgt.centroid
    elif pivot == "source":
        c = (src @ T0[:3, :3].T + T0[:3, 3]).mean(axis=0)
    else:
        raise UnknownNameError(f"pivot {pivot!r}", expected="one of target, source")

    # Ranking stage: a short robust ICP per hypothesis on the coarse cloud. Its inlier distance is
    # looser because coarse voxels move points off the surface by up to half a voxel.
    coarse_inl = max(inl, 0.5 * cvox)
    if coarse_distance is None:
        cdist = max(dmax, 0.5 * tgt.rms_radius)
    else:
        cdist = _positive("coarse_distance", coarse_distance)
    coarse_dist = [cdist, max(cdist / 2.0, coarse_inl), max(cdist / 4.0, coarse_inl)]

    def rank(poses: list[tuple[int, Pose]], distances: list[float], cull_from: int) -> list[tuple[int, Pose]]:
        scored = []
        for k, Tk in poses:
            Tk, _, _ = _align(
                tgt, coarse, Tk, method=kind, distances=distances, max_iterations=int(coarse_iterations),
                num_threads=num_threads, viewpoint=vp, cull_from=cull_from,
            )
            scored.append((_score(Tk, coarse.points, tgt, coarse_inl, vp), k, Tk))
        scored.sort(key=lambda item: (-item[0][0], item[0][1]))
        return [(k, Tk) for _, k, Tk in scored]

    starts: list[tuple[int, Pose]] = []
    src_mean = coarse.points.mean(axis=0)
    for k in range(R.shape[0]):
        Tk: Pose = np.eye(4)
        Tk[:3, :3] = R[k] @ T0[:3, :3]
        Tk[:3, 3] = R[k] @ (T0[:3, 3] - c) + c
        if recentre and vp is not None and tgt.has_views:
            seen = _facing(tgt, Tk, vp)
            Tk[:3, 3] += seen.centroid - (Tk[:3, :3] @ src_mean + Tk[:3, 3])
        starts.append((k, Tk))
    # Successive halving: one stage for every hypothesis, the rest of the schedule for the best
    # third (hypotheses far from the truth already fit badly after the first stage).
    ranked = rank(starts, coarse_dist[:1], cull_from=1)
    keep = max(3 * int(top_k), len(ranked) // 3) if coarse_keep is None else max(int(coarse_keep), int(top_k))
    ranked = rank(ranked[:keep], coarse_dist[1:], cull_from=0) + ranked[keep:]

    # Refinement: the fine schedule's first stages on a medium-resolution copy from the best distinct
    # coarse poses (several hypotheses often fall into the same basin), then the rest of it at full
    # resolution for the best two.
    medium_inl = max(inl, vox)
    try:
        medium = _prepare_source(src, 2.0 * vox, num_threads, name="source (medium copy)",
                                 max_points=max(int(medium_points), MIN_POINTS), method=kind)
    except TooFewPointsError:
        medium = fine
    fine_dist = _schedule(dmax / 2.0, final, robust=True)
    candidates: list[tuple[tuple[float, float], int, Pose, int]] = []
    for k, Tk in ranked:
        if len(candidates) >= top_k:
            break
        if any(_close(Tk, Tc) for _, _, Tc, _ in candidates):
            continue
        T, n_iter, _ = _align(
            tgt, medium, Tk, method=kind, distances=fine_dist[:2], max_iterations=iters, num_threads=num_threads,
            viewpoint=vp, cull_from=0,
        )
        candidates.append((_score(T, medium.points, tgt, medium_inl, vp), k, T, n_iter))
    candidates.sort(key=lambda item: (-item[0][0], item[0][1]))
    best: IcpResult | None = None
    for _, k, Tk, n_first in candidates[:2]:
        T, n_iter, converged = _align(
            tgt, fine, Tk, method=kind, distances=fine_dist[1:] or fine_dist, max_iterations=iters,
            num_threads=num_threads, viewpoint=vp, cull_from=0,
        )
        score = _score(T, fine.points, tgt, inl, vp)
        cand = IcpResult(T, score[1], score[0], n_first + n_iter, converged, hypothesis=k)
        if best is None or _better(score, (best.inlier_fraction, best.rmse), tie=0.01):
            best = cand
    if best is None:  # unreachable: top_k >= 1 and at least one hypothesis
        raise RegistrationError("register_multi", expected="at least one refined hypothesis", got="none")
    return best


def _close(A: FloatArray, B: FloatArray, *, rot_deg: float = 5.0, trans_m: float = 0.005) -> bool:
    rel = A[:3, :3].T @ B[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)))
    return bool(angle < rot_deg and np.linalg.norm(A[:3, 3] - B[:3, 3]) < trans_m)


def _kabsch(P: FloatArray, Q: FloatArray) -> FloatArray:
    """Return the rigid (4, 4) T minimising sum |T p_i - q_i|^2 for paired (N, 3) arrays."""
    mp, mq = P.mean(axis=0), Q.mean(axis=0)
    H = (P - mp).T @ (Q - mq)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(Vt.T @ U.T))) or 1.0])
    Rm = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = Rm
    T[:3, 3] = mq - Rm @ mp
    return T


def icp_point_to_point(
    source: object,
    target_points: object,
    *,
    T_init: object = np.eye(4),
    max_correspondence_distance: float = 0.03,
    inlier_distance: float = 0.004,
    max_iterations: int = 50,
    tolerance: float = 1e-6,
) -> IcpResult:
    """Return the classic point-to-point ICP fit (Besl & McKay; k-d tree pairs, SVD/Kabsch step).

    The reference baseline: nearest-neighbour pairs within a fixed ``max_correspondence_distance``,
    no downsampling, no robust schedule, stop when the pose update is below ``tolerance`` (m and
    rad) or after ``max_iterations``.

    Raises:
        ShapeError, NonFiniteError, TooFewPointsError, InvalidPoseError: bad input.
        RegistrationError: fewer than 3 pairs within the correspondence distance at some iteration.
    """
    src = check_points("source", source, min_points=3)
    tgt = check_points("target_points", target_points, min_points=3)
    T = check_pose("T_init", T_init)
    dmax = _positive("max_correspondence_distance", max_correspondence_distance)
    inl = _positive("inlier_distance", inlier_distance)
    tree = cKDTree(tgt)
    converged = False
    it = 0
    for it in range(1, int(max_iterations) + 1):  # noqa: B007 - the count is reported
        moved = src @ T[:3, :3].T + T[:3, 3]
        d, idx = tree.query(moved, k=1, distance_upper_bound=dmax)
        ok = np.isfinite(d)
        if np.count_nonzero(ok) < 3:
            raise RegistrationError(
                "point-to-point ICP", expected="at least 3 pairs within the correspondence distance",
                got=f"{int(np.count_nonzero(ok))} at iteration {it}",
                hint="improve T_init or raise max_correspondence_distance",
            )
        step = _kabsch(moved[ok], tgt[idx[ok]])
        T = step @ T
        angle = np.arccos(np.clip((np.trace(step[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
        if angle < tolerance and np.linalg.norm(step[:3, 3]) < tolerance:
            converged = True
            break
    dist, _ = tree.query(src @ T[:3, :3].T + T[:3, 3], k=1, distance_upper_bound=inl)
    ok = np.isfinite(dist)
    rmse = float(np.sqrt(np.mean(dist[ok] ** 2))) if np.any(ok) else float("inf")
    return IcpResult(T, rmse, float(np.mean(ok)), it, converged)
