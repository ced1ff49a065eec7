"""Grasp quality on the mesh: finger-pad contact (thin-tip rejection) and robust antipodal force closure.

What replaces Dex-Net's learned prior. The paper ranked candidates by GQ-CNN's predicted success
probability. GQ-CNN's weights and its training data are not available here, and the network was
trained to predict one analytic label: the *robust* force-closure / Ferrari-Canny metric of the grasp
on the known mesh under pose noise. The mesh is known here too (the registered, deformed mesh), so the
score is computed on it directly instead of predicted from pixels:

* **Robust antipodal margin.** The grasp is perturbed ``n_samples`` times (centre ~N(0, sigma_t) per
  axis, rotation ~N(0, sigma_r) per axis; sample 0 is the nominal grasp). For each perturbation the two
  fingers close along the perturbed axis: their contacts and surface normals are the first mesh hits of
  rays from the preshape opening toward the centre. Two point contacts are in force closure when the
  contact line lies in both friction cones (Nguyen); the margin is ``1 - max(alpha_a, alpha_b) / atan(mu)``
  clipped to [0, 1] (alpha: the angle between the contact line and the inward normal), zero when a
  finger misses or the width leaves the gripper's range. The mean over the perturbations is the
  robust margin: a grasp near a face's edge or a rounded end loses it under noise.
* **Gravity torque.** Two soft contacts resist torque about their common axis only by torsional
  friction, which is small: the object swings about the finger axis when its centre of mass lies
  beside it. The factor ``1 / (1 + (r / r_ref)^2)``, with r the horizontal offset of the centre of mass
  from the contact axis, prefers grasps across the centre of mass.

The score is their product, in [0, 1].

**Thin-tip rejection** (beyond the paper, whose watering cans failed 6 times when the supportive hand
took the spout's tip with one finger barely touching): each finger pad is sampled by a grid of rays
across its width and length, closing along the grasp axis (each finger on its own: the gripper is
underactuated). A ray touches when it meets the object within ``compliance`` of that finger's first
contact, which must come before the grasp's centre plane. Every finger must touch with at least
``min_pad_contact`` of its rays and in at least ``min_pad_coverage`` of its columns (across the pad's
width), in the grasp and in its 180-degree turn: a grasp on the end of a thin part (one of the two
paired fingers past the tip), on a corner or across a narrow rim fails this.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.grasping.gripper import SupportGripper
from regrasp.grasping.raycast import MeshRayCaster
from regrasp.typing import FloatArray

__all__ = ["QualityParams", "PadContact", "QualityResult", "pad_contact", "robust_quality", "slide_to_pads"]


@dataclass(frozen=True)
class QualityParams:
    """Knobs of the mesh stage (see :class:`regrasp.grasping.support.SupportSamplerConfig`)."""

    friction_coef: float = 0.6
    n_samples: int = 8
    sigma_translation: float = 0.003
    sigma_rotation_deg: float = 5.0
    torque_length: float = 0.04
    pad_columns: int = 5
    pad_rows: int = 3
    compliance: float = 0.005
    min_pad_contact: float = 0.25
    min_pad_coverage: float = 0.4


@dataclass(frozen=True, eq=False)
class PadContact:
    """Finger-pad contact of N grasps (contact a on the -x side, b on the +x side).

    Attributes:
        ok: (N,) bool, every finger holds firmly, in the grasp and in its 180-degree turn.
        contacts: (N, 2, 3) contact points of the central closing line (NaN where missed), object frame.
        normals: (N, 2, 3) outward mesh normals there.
        fraction: (N,) the least fraction of a finger's rays touching, over the fingers used.
        coverage: (N,) the least fraction of a finger's pad width touching, over the fingers used.
    """

    ok: np.ndarray
    contacts: FloatArray
    normals: FloatArray
    fraction: FloatArray
    coverage: FloatArray


@dataclass(frozen=True, eq=False)
class QualityResult:
    """Quality of N grasps.

    Attributes:
        quality: (N,) the score in [0, 1] (robust margin x torque factor).
        robust_margin: (N,) mean antipodal margin under pose noise.
        force_closure_rate: (N,) fraction of the perturbations in force closure.
        torque_factor: (N,) the gravity-torque factor.
    """

    quality: FloatArray
    robust_margin: FloatArray
    force_closure_rate: FloatArray
    torque_factor: FloatArray


def _close_rays(
    caster: MeshRayCaster, centre: FloatArray, x: FloatArray, reach: FloatArray, offsets: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Cast both fingers' rays: origins centre -/+ reach * x + offsets, toward the centre.

    centre, x: (N, 3); reach: (N,); offsets: (N, R, 3). Returns distances (N, 2, R) (inf = miss),
    hit points (N, 2, R, 3) and normals (N, 2, R, 3).
    """
    n, r = offsets.shape[:2]
    sign = np.array([-1.0, 1.0])
    origins = (centre[:, None, None, :] + sign[None, :, None, None] * reach[:, None, None, None] * x[:, None, None, :]
               + offsets[:, None, :, :])
    dirs = np.broadcast_to(-sign[None, :, None, None] * x[:, None, None, :], origins.shape)
    hits = caster.cast(origins.reshape(-1, 3), dirs.reshape(-1, 3), cutoff=float(2.0 * reach.max()) if n else 0.0)
    dist = hits.distance.reshape(n, 2, r)
    # A hit past the far side of the centre belongs to the other finger's half: treat as a miss.
    dist = np.where(dist <= 2.0 * reach[:, None, None], dist, np.inf)
    points = origins + np.where(np.isfinite(dist), dist, np.nan)[..., None] * dirs
    return dist, points, hits.normal.reshape(n, 2, r, 3)


def pad_contact(
    caster: MeshRayCaster, T_obj_grasp: FloatArray, width: FloatArray, gripper: SupportGripper, params: QualityParams,
    *, failed_detail: bool = True,
) -> PadContact:
    """Return the finger-pad contact test of grasps ``T_obj_grasp`` (N, 4, 4) of nominal ``width`` (N,).

    Every finger of the gripper (``fingers_minus_x``, ``fingers_plus_x``) is a pad of
    ``pad_width x pad_height/2`` sampled by ``pad_columns x pad_rows`` rays closing along x. The
    fingers close independently (an underactuated gripper), so each finger's contact is its own
    first hit; it holds firmly when that hit comes before the grasp's centre plane and its rays
    touching within ``compliance`` of it cover ``min_pad_coverage`` of its width and
    ``min_pad_contact`` of its rays. The test must pass for the grasp and for its 180-degree turn
    (the doubling of V-B puts the single finger on the other side).

    ``failed_detail=False``: the fingers are cast one at a time, each only for the grasps that every finger
    before it held (most candidates fail at their first or second finger: some 2 % of a sampler call's pass),
    and ``fraction`` and ``coverage`` of the grasps that fail are NaN; ``ok``, ``contacts``, ``normals`` and the
    values of the grasps that pass are the same as with True.
    """
    n = len(T_obj_grasp)
    x, y, z = T_obj_grasp[:, :3, 0], T_obj_grasp[:, :3, 1], T_obj_grasp[:, :3, 2]
    centre = T_obj_grasp[:, :3, 3]
    reach = 0.5 * gripper.preshape_opening(width)
    # Central closing line: the contacts that define width, centre and force closure.
    dist0, points0, normals0 = _close_rays(caster, centre, x, reach, np.zeros((n, 1, 3)))
    if not failed_detail:
        return _pad_contact_cascade(caster, centre, x, y, z, reach, dist0, points0, normals0, gripper, params)
    minus, plus = np.asarray(gripper.fingers_minus_x), np.asarray(gripper.fingers_plus_x)
    # Finger positions (grasp y) used on each side: as sampled, and turned by 180 degrees (y -> -y).
    ys = np.unique(np.concatenate([minus, plus, -minus, -plus]))
    # Column rays at the centres of pad_columns equal strips across the pad (so that the share of columns
    # touching is the share of the pad's width in contact); rows at the centres of the pad's two
    # halves of its contact length and between them.
    n_cols = max(int(params.pad_columns), 1)
    cols = ((np.arange(n_cols) + 0.5) / n_cols - 0.5) * gripper.pad_width
    rows = (np.linspace(-1.0, 1.0, params.pad_rows) if params.pad_rows > 1 else np.zeros(1)) * gripper.pad_height / 4
    grid = np.array([(f, c, r) for f in ys for c in cols for r in rows])  # (F*C*R, 3): finger y, column, row
    offsets = (grid[None, :, 0, None] + grid[None, :, 1, None]) * y[:, None, :] + grid[None, :, 2, None] * z[:, None, :]
    dist, _, _ = _close_rays(caster, centre, x, reach, offsets)
    F, C, Rw = len(ys), len(cols), len(rows)
    dist = dist.reshape(n, 2, F, C, Rw)
    first = dist.min(axis=(3, 4))  # (n, 2, F): each finger's own first contact
    touch = np.isfinite(dist) & (dist <= first[..., None, None] + params.compliance)
    fraction = touch.mean(axis=(3, 4))
    coverage = touch.any(axis=4).mean(axis=3)
    # A finger must meet the object before it crosses the grasp's centre plane (else it slips past a
    # tip or closes on another part); the fingers close independently, so their depths may differ.
    firm = ((first < reach[:, None, None]) & (fraction >= params.min_pad_contact)
            & (coverage >= params.min_pad_coverage))

    def used(side_minus: np.ndarray, side_plus: np.ndarray) -> np.ndarray:
        """(2, F) bool: fingers on the -x and +x sides of the original grasp."""
        return np.stack([np.isin(ys, side_minus), np.isin(ys, side_plus)])

    layouts = (used(minus, plus), used(-plus, -minus))  # as sampled; turned (its -x side is our +x side)
    ok = np.asarray(np.isfinite(dist0[:, :, 0]).all(axis=1))
    worst_fraction = np.ones(n)
    worst_coverage = np.ones(n)
    for layout in layouts:  # two finger layouts, not candidates
        ok &= np.where(layout[None], firm, True).all(axis=(1, 2))
        worst_fraction = np.minimum(worst_fraction, np.where(layout[None], fraction, 1.0).min(axis=(1, 2)))
        worst_coverage = np.minimum(worst_coverage, np.where(layout[None], coverage, 1.0).min(axis=(1, 2)))
    return PadContact(ok=ok, contacts=points0[:, :, 0], normals=normals0[:, :, 0], fraction=worst_fraction,
                      coverage=worst_coverage)


@functools.lru_cache(maxsize=16)
def _pad_grid(gripper: SupportGripper, params: QualityParams) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                                                       np.ndarray]:
    """The pad rays of :func:`pad_contact`: finger positions ys (F,), columns (C,), rows (Rw,), the grid (F*C*R, 3)
    (finger y, column, row) and the fingers each side uses (2, F) bool (-x side, +x side; grasp or its turn)."""
    minus, plus = np.asarray(gripper.fingers_minus_x), np.asarray(gripper.fingers_plus_x)
    ys = np.unique(np.concatenate([minus, plus, -minus, -plus]))
    n_cols = max(int(params.pad_columns), 1)
    cols = ((np.arange(n_cols) + 0.5) / n_cols - 0.5) * gripper.pad_width
    rows = (np.linspace(-1.0, 1.0, params.pad_rows) if params.pad_rows > 1 else np.zeros(1)) * gripper.pad_height / 4
    grid = np.array([(f, c, r) for f in ys for c in cols for r in rows])
    used = np.stack([np.isin(ys, minus) | np.isin(ys, -plus), np.isin(ys, plus) | np.isin(ys, -minus)])
    for a in (ys, cols, rows, grid, used):  # shared by every call with these (frozen) settings
        a.flags.writeable = False
    return ys, cols, rows, grid, used


def _pad_contact_cascade(
    caster: MeshRayCaster, centre: FloatArray, x: FloatArray, y: FloatArray, z: FloatArray, reach: FloatArray,
    dist0: FloatArray, points0: FloatArray, normals0: FloatArray, gripper: SupportGripper, params: QualityParams,
) -> PadContact:
    """:func:`pad_contact` with ``failed_detail=False``: finger by finger, each for the grasps still holding.

    Every ray is the one :func:`_close_rays` casts in the full test (same origin, direction and per-grasp cut),
    and a finger's verdict depends on its own rays only, so the grasps that pass get the same values.
    """
    n = len(centre)
    ys, cols, rows, grid, used = _pad_grid(gripper, params)
    per = len(cols) * len(rows)
    sign = np.array([-1.0, 1.0])
    fraction = np.full(n, np.nan)
    coverage = np.full(n, np.nan)
    alive = np.flatnonzero(np.isfinite(dist0[:, :, 0]).all(axis=1))
    worst_f = np.ones(len(alive))
    worst_c = np.ones(len(alive))
    # The outer fingers first (they overhang a short part's ends), the two sides in turn.
    order = sorted(((side, f) for side in range(2) for f in range(len(ys)) if used[side, f]),
                   key=lambda sf: (-abs(float(ys[sf[1]])), sf[1], sf[0]))
    for side, f in order:
        if not len(alive):
            break
        g = grid[f * per: (f + 1) * per]
        yk, zk, ck, rk = y[alive], z[alive], centre[alive], reach[alive]
        offsets = (g[None, :, 0, None] + g[None, :, 1, None]) * yk[:, None, :] + g[None, :, 2, None] * zk[:, None, :]
        s = sign[side]
        origins = ck[:, None, :] + s * rk[:, None, None] * x[alive][:, None, :] + offsets
        dirs = np.broadcast_to(-s * x[alive][:, None, :], origins.shape)
        hits = caster.cast(origins.reshape(-1, 3), dirs.reshape(-1, 3), cutoff=float(2.0 * rk.max()))
        dist = hits.distance.reshape(len(alive), per)
        dist = np.where(dist <= 2.0 * rk[:, None], dist, np.inf)
        first = dist.min(axis=1)
        touch = (np.isfinite(dist) & (dist <= first[:, None] + params.compliance)).reshape(len(alive), len(cols),
                                                                                         len(rows))
        frac = touch.mean(axis=(1, 2))
        cov = touch.any(axis=2).mean(axis=1)
        firm = (first < rk) & (frac >= params.min_pad_contact) & (cov >= params.min_pad_coverage)
        worst_f, worst_c = np.minimum(worst_f, frac)[firm], np.minimum(worst_c, cov)[firm]
        alive = alive[firm]
    ok = np.zeros(n, dtype=bool)
    ok[alive] = True
    fraction[alive], coverage[alive] = worst_f, worst_c
    return PadContact(ok=ok, contacts=points0[:, :, 0], normals=normals0[:, :, 0], fraction=fraction,
                      coverage=coverage)


def slide_to_pads(
    caster: MeshRayCaster, T_obj_grasp: FloatArray, width: FloatArray, gripper: SupportGripper, params: QualityParams,
    shifts: FloatArray, *, failed_detail: bool = True,
) -> tuple[FloatArray, FloatArray, PadContact]:
    """Slide grasps along their y axis (across the closing plane) until the pad contact test passes.

    A grasp across a short body (a mug lying on its side, 7-8 cm long) holds only near the body's middle:
    the two paired fingers, 7.4 cm apart, overhang both ends, and an image pair a centimetre off the middle
    fails the pad test. Each grasp is tried at its own place and shifted by ``shifts`` (S,) metres along its
    y axis, in that order; the first place that passes is kept (the grasp's own when none does).

    Args:
        T_obj_grasp: (N, 4, 4) grasps; width: (N,) their nominal widths.
        shifts: (S,) offsets along y to try after the grasp's own place (e.g. 6 mm, -6 mm, 12 mm, -12 mm).

    Returns:
        T: (N, 4, 4) the grasps at the chosen places; shift: (N,) the offset taken (0 where none passed);
        pads: the :class:`PadContact` there (``failed_detail``: see :func:`pad_contact`).
    """
    T_out = np.array(T_obj_grasp, dtype=np.float64, copy=True)
    width = np.asarray(width, dtype=np.float64)
    offsets = np.asarray(shifts, dtype=np.float64).ravel()
    n, S = len(T_out), len(offsets)
    # Every place of every grasp in one test (a few calls instead of one per place; the test is per grasp, so each
    # place's verdict is the one it gets alone): the grasp's own place first, unless its failures are wanted in
    # detail, then the shifts in order; the first place that passes is taken.
    own = not failed_detail
    rows = np.arange(n)
    if failed_detail:
        pads = pad_contact(caster, T_out, width, gripper, params, failed_detail=True)
        rows = np.flatnonzero(~pads.ok)
    tries = np.broadcast_to(T_out[rows], (int(own) + S, len(rows), 4, 4)).copy()
    tries[int(own):, :, :3, 3] += offsets[:, None, None] * tries[int(own):, :, :3, 1]
    p = pad_contact(caster, tries.reshape(-1, 4, 4), np.tile(width[rows], int(own) + S), gripper, params,
                    failed_detail=False)
    if own:
        pads = PadContact(ok=p.ok[:n], contacts=p.contacts[:n], normals=p.normals[:n], fraction=p.fraction[:n],
                          coverage=p.coverage[:n])
    ok, contacts, normals = pads.ok.copy(), pads.contacts.copy(), pads.normals.copy()
    fraction, coverage = pads.fraction.copy(), pads.coverage.copy()
    taken = np.zeros(n)
    passed = p.ok.reshape(int(own) + S, len(rows))[int(own):]
    slid = np.flatnonzero(passed.any(axis=0) & ~ok[rows]) if S else np.zeros(0, dtype=np.int64)
    if len(slid):
        first = np.argmax(passed, axis=0)
        k = (int(own) + first[slid]) * len(rows) + slid  # the first place that passes, in the flat test
        hold = rows[slid]
        T_out[hold] = tries.reshape(-1, 4, 4)[k]
        taken[hold] = offsets[first[slid]]
        ok[hold] = True
        contacts[hold], normals[hold] = p.contacts[k], p.normals[k]
        fraction[hold], coverage[hold] = p.fraction[k], p.coverage[k]
    return T_out, taken, PadContact(ok=ok, contacts=contacts, normals=normals, fraction=fraction, coverage=coverage)


def _antipodal_margin(points: FloatArray, normals: FloatArray, mu: float) -> tuple[FloatArray, FloatArray]:
    """Margin in [0, 1] and force-closure flag of contact pairs: points, normals (..., 2, 3)."""
    line = points[..., 1, :] - points[..., 0, :]
    length = np.linalg.norm(line, axis=-1)
    u = line / np.where(length > 1e-12, length, 1.0)[..., None]
    # The finger at contact a pushes along u, the one at b along -u; each inside its inward friction cone.
    cos_a = np.clip(np.einsum("...i,...i->...", -normals[..., 0, :], u), -1.0, 1.0)
    cos_b = np.clip(np.einsum("...i,...i->...", -normals[..., 1, :], -u), -1.0, 1.0)
    alpha = np.maximum(np.arccos(cos_a), np.arccos(cos_b))
    cone = np.arctan(mu)
    margin = np.clip(1.0 - alpha / cone, 0.0, 1.0)
    return margin, alpha < cone


def robust_quality(
    caster: MeshRayCaster,
    T_obj_grasp: FloatArray,
    width: FloatArray,
    gripper: SupportGripper,
    params: QualityParams,
    *,
    centre_of_mass: FloatArray,
    up_obj: FloatArray,
    rng: np.random.Generator,
) -> QualityResult:
    """Return the quality of grasps ``T_obj_grasp`` (N, 4, 4) of nominal ``width`` (N,) (module docstring).

    Args:
        centre_of_mass: (3,) the object's centre of mass, object frame.
        up_obj: (3,) the world's up direction in the object frame (gravity acts along -up_obj).
    """
    n = len(T_obj_grasp)
    k = max(int(params.n_samples), 1)
    R = T_obj_grasp[:, :3, :3]
    centre = T_obj_grasp[:, :3, 3]
    dt = rng.normal(0.0, params.sigma_translation, size=(n, k, 3))
    rv = rng.normal(0.0, np.radians(params.sigma_rotation_deg), size=(n, k, 3))
    dt[:, 0] = 0.0
    rv[:, 0] = 0.0
    dR = Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(n, k, 3, 3)
    # Noise in the grasp frame: R' = R dR, c' = c + R dt.
    Rk = np.einsum("nij,nkjl->nkil", R, dR)
    ck = centre[:, None, :] + np.einsum("nij,nkj->nki", R, dt)
    xk = Rk[..., 0].reshape(-1, 3)
    reach = np.repeat(0.5 * gripper.preshape_opening(width), k)
    dist, points, normals = _close_rays(caster, ck.reshape(-1, 3), xk, reach, np.zeros((n * k, 1, 3)))
    points, normals = points[:, :, 0].reshape(n, k, 2, 3), normals[:, :, 0].reshape(n, k, 2, 3)
    hit = np.isfinite(dist[:, :, 0]).all(axis=1).reshape(n, k)
    margin, closure = _antipodal_margin(np.nan_to_num(points), normals, params.friction_coef)
    w = np.linalg.norm(points[:, :, 1] - points[:, :, 0], axis=-1)
    w = np.nan_to_num(w, nan=np.inf)
    fits = hit & (w >= gripper.min_width) & (w <= gripper.max_width)
    margin = np.where(fits, margin, 0.0)
    closure = fits & closure
    robust = margin.mean(axis=1)
    # Gravity torque about the contact axis: the centre of mass's horizontal offset across the axis.
    up = np.asarray(up_obj, dtype=np.float64) / np.linalg.norm(up_obj)
    across = np.cross(up[None, :], R[:, :, 0])
    across /= np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-12)
    r = np.abs(np.einsum("ij,ij->i", np.asarray(centre_of_mass)[None, :] - centre, across))
    torque = 1.0 / (1.0 + (r / params.torque_length) ** 2)
    return QualityResult(quality=robust * torque, robust_margin=robust, force_closure_rate=closure.mean(axis=1),
                         torque_factor=torque)
