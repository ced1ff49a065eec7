"""Antipodal grasp candidates on a top-down depth image, in the manner of Dex-Net's depth-image sampler.

Dex-Net (Mahler et al., 2017) samples parallel-jaw grasps parallel to the image plane: depth edges
(pixels of large depth gradient) are the places fingers can touch; the depth gradient's direction is
the edge's outward surface normal in the image plane; two edge points form an antipodal pair when the
line joining them lies inside both friction cones (half angle ``atan(mu)``) and their distance fits
the gripper's opening. Here every pair of a subsample of edge pixels is tested at once (numpy, no
loop over pairs), pairs whose segment leaves the object (closing across a gap, e.g. between a can's
handle and its body) are dropped, near-duplicates are merged on a grid of centre and angle, and each
survivor gets a depth: halfway down the object under the contacts, but no deeper than the palm
allows and high enough that the fingers stay above the table (a part above the table, such as a spout,
is held halfway through its own thickness: one ray from the table up finds its underside). Grasps
whose palm would hit the object or whose descending fingers would hit it outside the contacts are
rejected on the depth image.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from regrasp.grasping.gripper import SupportGripper
from regrasp.grasping.raycast import MeshRayCaster
from regrasp.grasping.topview import TopView
from regrasp.typing import FloatArray

#: Why a candidate was rejected on the image (index = ``ImageCandidates.reason``; 0 = not rejected):
#: before the contacts are deep enough, the descending fingers would reach the table, the palm would
#: reach the object, or a descending finger would reach the object outside the contacts; then the caller's
#: test of the whole hand (``hand_clear``: e.g. its collision spheres against the table, in both turns);
#: "overhang": a finger (of either turn) whose pad sees no object in the image on its way to the grasp's
#: centre plane (past the end of a short body or a spout), which the mesh's pad test would reject.
REJECTIONS: tuple[str, ...] = ("ok", "table", "palm", "fingers", "hand", "overhang")

__all__ = ["REJECTIONS", "ImageSamplerParams", "ImageCandidates", "edge_pixels", "sample_image_candidates"]


@dataclass(frozen=True)
class ImageSamplerParams:
    """Knobs of the image stage (see :class:`regrasp.grasping.support.SupportSamplerConfig`)."""

    friction_coef: float = 0.6
    edge_slope: float = 3.0
    max_edge_points: int = 400
    max_candidates: int = 200
    min_inside_fraction: float = 0.9
    depth_fraction: float = 0.5
    min_contact_depth: float = 0.005
    table_clearance: float = 0.005
    palm_clearance: float = 0.005
    merge_distance: float = 0.003
    merge_angle_deg: float = 10.0
    hand_test_factor: int = 2
    overhang_test: bool = True
    overhang_test_factor: int = 4
    pad_columns: int = 5
    overhang_steps: int = 6
    hand_lifts: tuple[float, ...] = ()


@dataclass(frozen=True, eq=False)
class ImageCandidates:
    """Grasp candidates from the depth image, in the camera frame (z down onto the table).

    Attributes:
        uv: (N, 2, 2) pixel coordinates (u, v) of the two edge contacts of each candidate.
        centre_cam: (N, 3) grasp centres (camera frame; z = the grasp depth).
        axis_cam: (N, 3) unit closing directions, parallel to the image plane (z = 0).
        width: (N,) distance between the edge contacts (metres, in the grasp plane).
        reason: (N,) int, 0 for candidates that passed the image checks, else the index into
            :data:`REJECTIONS` of the check that rejected them.
        edges_uv: (E, 2) the edge pixels the pairs were drawn from (diagnostics).
        counts: how many pairs survived each step (edge_pixels, pairs, antipodal, width, inside,
            merged), how many each image check rejected (table, palm, fingers), how many passed
            them (image_ok) and how many of those were kept for the mesh stage (sampled).
    """

    uv: FloatArray
    centre_cam: FloatArray
    axis_cam: FloatArray
    width: FloatArray
    reason: np.ndarray
    edges_uv: FloatArray
    counts: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.width)


def edge_pixels(view: TopView, *, edge_slope: float) -> tuple[np.ndarray, FloatArray]:
    """Return the object's depth-edge pixels ((E, 2) int (v, u)) and their image-plane normals ((E, 2) (du, dv)).

    An edge pixel lies on the object where the surface is steeper than ``edge_slope`` (depth change
    per metre of image-plane travel): walls and silhouettes seen from above. Its normal is the depth
    gradient's direction, which points away from the object (toward larger depth, the table).
    """
    d = view.depth
    # Sobel over 3x3 with weights summing to 8 per side: divide to get metres per pixel.
    gu = ndimage.sobel(d, axis=1, mode="nearest") / 8.0
    gv = ndimage.sobel(d, axis=0, mode="nearest") / 8.0
    g = np.hypot(gu, gv)
    pixel = d / view.intrinsics.fx
    edges = view.mask & (g > edge_slope * pixel)
    v, u = np.nonzero(edges)
    n = np.stack([gu[v, u], gv[v, u]], axis=1) / g[v, u][:, None]
    return np.stack([v, u], axis=1), n


@functools.lru_cache(maxsize=8)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (i < j) of n points: ``np.triu_indices(n, k=1)``, read-only (the same few sizes every view)."""
    i, j = np.triu_indices(n, k=1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def _kept(n: int, passed: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """Return the sorted indices of range(n) left when the ``passed`` ones not ``chosen`` (a subset) are dropped."""
    keep = np.ones(n, dtype=bool)
    keep[passed] = False
    keep[chosen] = True
    return np.flatnonzero(keep)


def _grid(n: int) -> FloatArray:
    return np.linspace(-1.0, 1.0, n) if n > 1 else np.zeros(1)


def sample_image_candidates(
    view: TopView,
    gripper: SupportGripper,
    params: ImageSamplerParams,
    rng: np.random.Generator,
    *,
    caster: MeshRayCaster | None = None,
    hand_clear: Callable[[FloatArray, FloatArray], np.ndarray] | None = None,
) -> ImageCandidates:
    """Return antipodal, collision-checked grasp candidates on ``view`` (see the module docstring).

    ``hand_clear(centre_cam (N, 3), axis_cam (N, 3)) -> (N,) bool``: a further test of the candidates that
    passed the image checks, before the random subset of ``max_candidates`` is drawn (so that the subset
    is drawn from candidates the hand can take); failures get the reason "hand". It sees a random subset of
    ``hand_test_factor * max_candidates`` of them at most (the others are dropped like the subset's).
    With ``params.hand_lifts`` (m, increasing), a candidate failing it is raised toward the camera by each
    lift in turn (its contacts stay at least ``min_contact_depth`` under the top) and kept at the first
    height it passes: a body lying 4-6 cm high leaves the hand's planning posture, whose fingertips reach
    3.8 cm beyond the grasp plane, in the table at the depth the fingers' own reach allows.

    Before it, the overhang test (:func:`_overhanging`, on a random subset of ``overhang_test_factor *
    max_candidates`` at most): every finger of the gripper, in the grasp and in its 180-degree turn, must see
    the object in the image in at least one of its pad's ``pad_columns`` strips between its preshaped
    start and the grasp's centre plane. A finger the mesh's pad test finds touching sees the object
    there in the image (the image is the object's projection along the approach), so the test drops only
    candidates that test would drop; 55-90 % of its failures on lying watering cans and mugs were such
    (the paired fingers, 7.4 cm apart, past the end of a part), and the random subset then held few
    candidates that could pass it.

    With ``caster`` (the mesh the view shows) the part's underside under each grasp centre is found
    by a ray from the table upwards, so that a part hanging above the table (a spout, a handle) is
    held halfway through its own thickness; without it the table is taken as the underside.
    """
    counts: dict[str, int] = {}
    vu, normals = edge_pixels(view, edge_slope=params.edge_slope)
    counts["edge_pixels"] = len(vu)
    if len(vu) > params.max_edge_points:
        keep = rng.choice(len(vu), params.max_edge_points, replace=False)
        vu, normals = vu[keep], normals[keep]
    uv = vu[:, ::-1].astype(np.float64)
    depth = view.depth[vu[:, 0], vu[:, 1]]
    xy = view.pixels_to_cam(uv, depth)[:, :2]
    empty = ImageCandidates(np.zeros((0, 2, 2)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                            np.zeros(0, dtype=np.int64), uv, counts)

    i, j = _pairs(len(uv))
    counts["pairs"] = len(i)
    # Coordinate by coordinate (1-D arrays: several times faster than rows of two), the same arithmetic as
    # np.linalg.norm and a row-wise dot product of the (M, 2) vectors.
    x_, y_ = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    dx, dy = x_[j] - x_[i], y_[j] - y_[i]
    dist = np.sqrt(dx * dx + dy * dy)
    ok = dist > 1e-9
    ax, ay = np.zeros_like(dx), np.zeros_like(dy)
    np.divide(dx, dist, out=ax, where=ok)
    np.divide(dy, dist, out=ay, where=ok)
    # Outward normals facing away from each other, each within the friction cone of the contact axis: the
    # second contact's cone is tested only on the pairs whose first contact passes (most pairs fail there).
    cos_cone = np.cos(np.arctan(params.friction_coef))
    nx, ny = np.ascontiguousarray(normals[:, 0]), np.ascontiguousarray(normals[:, 1])
    k = np.flatnonzero(ok & (nx[i] * ax + ny[i] * ay <= -cos_cone))
    jk = j[k]
    ok = np.zeros(len(i), dtype=bool)
    ok[k[nx[jk] * ax[k] + ny[jk] * ay[k] >= cos_cone]] = True
    counts["antipodal"] = int(ok.sum())
    ok &= (dist >= gripper.min_width) & (dist <= gripper.max_width)
    counts["width"] = int(ok.sum())
    i, j = i[ok], j[ok]
    if len(i) == 0:
        return empty

    # The closing segment must stay on the object (no gap between the fingers).
    s = np.linspace(0.1, 0.9, 9)
    H, W = view.mask.shape
    uu, vv = np.ascontiguousarray(uv[:, 0]), np.ascontiguousarray(uv[:, 1])  # coordinate by coordinate, as above
    su = np.clip(np.rint(uu[i][:, None] + s[None, :] * (uu[j] - uu[i])[:, None]).astype(np.int64), 0, W - 1)
    sv = np.clip(np.rint(vv[i][:, None] + s[None, :] * (vv[j] - vv[i])[:, None]).astype(np.int64), 0, H - 1)
    inside = view.mask.ravel().take(sv * W + su).mean(axis=1) >= params.min_inside_fraction
    counts["inside"] = int(inside.sum())
    i, j = i[inside], j[inside]
    if len(i) == 0:
        return empty
    # Close along the bisector of the two edge normals rather than the contact line: on a long part
    # (a spout, a body) it is the part's cross direction, which the paired fingers of a three-finger
    # gripper need (their pads sit several centimetres apart along the part).
    bis = normals[j] - normals[i]
    axis = bis / np.linalg.norm(bis, axis=1, keepdims=True)
    dist = np.einsum("ij,ij->i", xy[j] - xy[i], axis)

    # Merge near-duplicates: one pair per (centre cell, axis-angle bin); the axis is a line (mod 180 deg).
    mid = 0.5 * (xy[i] + xy[j])
    angle = np.mod(np.arctan2(axis[:, 1], axis[:, 0]), np.pi)
    cells = np.stack([np.floor(mid[:, 0] / params.merge_distance), np.floor(mid[:, 1] / params.merge_distance),
                      np.floor(angle / np.radians(params.merge_angle_deg))], axis=1).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    # One integer per cell (row-major): np.unique on a 1-D key is an order of magnitude faster than on rows.
    key = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, first = np.unique(key, return_index=True)
    counts["merged"] = len(first)
    first = np.sort(first)
    i, j, axis, dist, mid = i[first], j[first], axis[first], dist[first], mid[first]
    n = len(i)
    side = np.stack([-axis[:, 1], axis[:, 0]], axis=1)  # image-plane direction across the pads

    K = view.intrinsics

    def sample(along: FloatArray, across: FloatArray) -> FloatArray:
        """Depth at grasp-plane offsets (N, A) along the axis x (N, B) across it from each centre: (N, A*B)."""
        return view.depth_at_components(*pixels(along, across)).reshape(n, -1)

    def sample_table(along: FloatArray, across: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """:func:`sample`, and whether the depth there is the background (table): (N, A*B) each."""
        pu, pv = pixels(along, across)
        background = view.background_at(np.stack([pu, pv], axis=-1))  # once, for off the image and the table test
        d = view.depth_at_components(pu, pv, background=background)
        return d.reshape(n, -1), (d >= background - 1e-9).reshape(n, -1)

    def pixels(along: FloatArray, across: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pixel coordinates u and v (N, A, B) of the offsets, one coordinate at a time (contiguous arrays)."""
        scale = (K.fx / depth_ref)[:, None, None]
        out = []
        for c, k0 in ((K.cx, 0), (K.cy, 1)):
            p = mid[:, k0, None, None] + along[:, :, None] * axis[:, k0, None, None]
            p = p + across[:, None, :] * side[:, k0, None, None]
            out.append(p * scale + c)
        return out[0], out[1]

    depth_ref = np.minimum(depth[i], depth[j])
    half_w = 0.5 * dist
    along = half_w[:, None] * _grid(7)[None, :]
    across = np.broadcast_to(0.5 * gripper.pad_width * _grid(3), (n, 3))
    z_top = sample(along, across).min(axis=1)
    palm_along = np.broadcast_to(0.5 * gripper.palm_size[0] * _grid(7), (n, 7))
    palm_across = np.broadcast_to(0.5 * gripper.palm_size[1] * _grid(7), (n, 7))
    palm_min = sample(palm_along, palm_across).min(axis=1)
    # Fingers descend open (width + margin) outside each contact, one pixel further out (the edge
    # pixels lie up to a pixel inside the silhouette): their tips must stay short of what lies there,
    # object or table.
    inner = 0.5 * gripper.preshape_opening(2.0 * half_w) + depth_ref / K.fx
    t = np.linspace(0.0, 1.0, 3)
    strip = inner[:, None] + t[None, :] * gripper.finger_thickness
    strip_a, bg_a = sample_table(-strip, across)
    strip_b, bg_b = sample_table(strip, across)
    strips, strips_bg = np.concatenate([strip_a, strip_b], axis=1), np.concatenate([bg_a, bg_b], axis=1)
    k_min = np.argmin(strips, axis=1)
    strip_min = strips[np.arange(n), k_min]
    strip_on_table = strips_bg[np.arange(n), k_min]

    # The part's far side under each grasp centre: one ray per candidate from behind it toward the camera.
    centre_uv = mid * (K.fx / depth_ref)[:, None] + np.array([K.cx, K.cy])
    behind = np.minimum(view.background_at(centre_uv), view.far_depth + 0.01)
    z_bottom = behind.copy()
    if caster is not None:
        # Start 1 cm behind (under the table): a ray starting on a face the object rests on may miss it.
        far = behind + 0.01
        start = np.concatenate([mid * (far / depth_ref)[:, None], far[:, None]], axis=1)
        o_obj = start @ view.T_obj_cam[:3, :3].T + view.T_obj_cam[:3, 3]
        back = np.broadcast_to(-view.T_obj_cam[:3, 2], o_obj.shape)
        under = caster.cast(o_obj, back, cutoff=float(np.max(far - z_top)))
        z_bottom = np.minimum(np.where(under.hit, far - under.distance, behind), behind)
    z_bottom = np.maximum(z_bottom, z_top)
    # Deep enough to hold (a fraction of the part's thickness under the contacts), shallow enough that
    # the palm face (z - palm_offset) stays short of everything under it, and the fingertips too.
    palm_limit = palm_min + gripper.palm_offset - params.palm_clearance
    finger_limit = strip_min - gripper.finger_reach - params.table_clearance
    z = np.minimum(z_top + params.depth_fraction * (z_bottom - z_top), np.minimum(palm_limit, finger_limit))
    reason = np.zeros(n, dtype=np.int64)
    too_high = (z < z_top + params.min_contact_depth) | (z > z_bottom - params.min_contact_depth)
    palm_binding = palm_limit <= finger_limit
    reason[too_high & palm_binding] = REJECTIONS.index("palm")
    reason[too_high & ~palm_binding & strip_on_table] = REJECTIONS.index("table")
    reason[too_high & ~palm_binding & ~strip_on_table] = REJECTIONS.index("fingers")
    passed = np.flatnonzero(reason == 0) if params.overhang_test else np.zeros(0, dtype=np.int64)
    cap = params.overhang_test_factor * params.max_candidates
    if len(passed) > cap:  # the overhang test on a random subset big enough for the later stages' shares
        keep = _kept(n, passed, rng.choice(passed, cap, replace=False))
        i, j, reason = i[keep], j[keep], reason[keep]
        axis, dist, mid, z, depth_ref, z_top = (a[keep] for a in (axis, dist, mid, z, depth_ref, z_top))
        side = side[keep]
        n = len(i)
        passed = np.flatnonzero(reason == 0)
    if len(passed):
        reach = 0.5 * gripper.preshape_opening(dist[passed] * z[passed] / depth_ref[passed])
        over = _overhanging(view, gripper, params, mid[passed], axis[passed], side[passed], depth_ref[passed],
                            z[passed], reach)
        reason[passed[over]] = REJECTIONS.index("overhang")
    if hand_clear is not None:
        passed = np.flatnonzero(reason == 0)
        cap = params.hand_test_factor * params.max_candidates
        if len(passed) > cap:  # the hand test on a random subset big enough for the mesh stage's share
            keep = _kept(n, passed, rng.choice(passed, cap, replace=False))
            i, j, reason = i[keep], j[keep], reason[keep]
            axis, dist, mid, z, depth_ref, z_top = (a[keep] for a in (axis, dist, mid, z, depth_ref, z_top))
            side = side[keep]
            n = len(i)
            passed = np.flatnonzero(reason == 0)
        if len(passed):
            c = np.concatenate([mid[passed] * (z[passed] / depth_ref[passed])[:, None], z[passed, None]], axis=1)
            a3 = np.concatenate([axis[passed], np.zeros((len(passed), 1))], axis=1)
            reason[passed[~np.asarray(hand_clear(c, a3), dtype=bool)]] = REJECTIONS.index("hand")
        # Raised toward the camera (smaller z), the contacts still min_contact_depth under the top, each candidate
        # to the first lift that passes. Every lift of every candidate in one test (it is per pose).
        failed = np.flatnonzero(reason == REJECTIONS.index("hand"))
        lifts = np.asarray(params.hand_lifts, dtype=np.float64)
        at, up = np.nonzero(z[failed][None] - lifts[:, None] >= (z_top[failed] + params.min_contact_depth)[None])
        if len(up):
            up = failed[up]
            zl = z[up] - lifts[at]
            c = np.concatenate([mid[up] * (zl / depth_ref[up])[:, None], zl[:, None]], axis=1)
            a3 = np.concatenate([axis[up], np.zeros((len(up), 1))], axis=1)
            ok_up = np.asarray(hand_clear(c, a3), dtype=bool)
            # np.nonzero lists the tries lift by lift: the first passing try of a candidate is its lowest lift.
            won = np.flatnonzero(ok_up)
            won = won[np.unique(up[won], return_index=True)[1]]
            z[up[won]] = zl[won]
            reason[up[won]] = 0
            counts["lifted"] = counts.get("lifted", 0) + len(won)
    for code, name in enumerate(REJECTIONS[1:], start=1):
        counts[name] = int((reason == code).sum())
    counts["image_ok"] = int((reason == 0).sum())
    # The mesh stage costs ~50 rays per candidate: keep a random subset of the image survivors
    # (the rejected ones stay for the diagnostics picture).
    passed = np.flatnonzero(reason == 0)
    if len(passed) > params.max_candidates:
        keep = _kept(n, passed, rng.choice(passed, params.max_candidates, replace=False))
        i, j, reason = i[keep], j[keep], reason[keep]
        axis, dist, mid, z, depth_ref = (a[keep] for a in (axis, dist, mid, z, depth_ref))
        n = len(i)
    counts["sampled"] = int((reason == 0).sum())

    pairs_uv = np.stack([uv[i], uv[j]], axis=1)
    # Rays through the contact pixels, at the grasp depth (the edge pixels see the wall above it).
    centre_xy = mid * (z / depth_ref)[:, None]
    width = dist * z / depth_ref
    centre = np.concatenate([centre_xy, z[:, None]], axis=1)
    axis3 = np.concatenate([axis, np.zeros((n, 1))], axis=1)
    return ImageCandidates(uv=pairs_uv, centre_cam=centre, axis_cam=axis3, width=width, reason=reason,
                           edges_uv=uv, counts=counts)


def _overhanging(view: TopView, gripper: SupportGripper, params: ImageSamplerParams, mid: FloatArray,
                 axis: FloatArray, side: FloatArray, depth_ref: FloatArray, z: FloatArray,
                 reach: FloatArray) -> np.ndarray:
    """Return (N,) whether a finger of candidates sees no object in the image where its pad closes.

    Candidates: centre ``mid`` (N, 2) in the image plane at depth ``depth_ref`` (N,) (pixel = mid * fx /
    depth_ref + c), closing ``axis`` and the direction across the pads ``side`` (N, 2), grasp depth ``z`` (N,),
    the fingers' preshaped start ``reach`` (N,, metres from the centre at depth z). Each side's fingers (of
    the grasp and of its turn: every finger position of the gripper) are strips ``pad_width / pad_columns``
    wide whose rays close at depths up to ``pad_height / 4`` beyond z (the pad test's rows). A ray meeting the
    object at a pixel means the surface the image sees there is no deeper, so a finger sees the object
    when one of its strips, sampled at ``overhang_steps`` points from its start to the centre plane, has
    an object pixel no deeper than that.
    """
    K = view.intrinsics
    ys = np.unique(np.concatenate([gripper.fingers_minus_x, gripper.fingers_plus_x,
                                   -np.asarray(gripper.fingers_minus_x), -np.asarray(gripper.fingers_plus_x)]))
    n_cols = max(int(params.pad_columns), 1)
    cols = ((np.arange(n_cols) + 0.5) / n_cols - 0.5) * gripper.pad_width
    across = (ys[:, None] + cols[None, :]).ravel()  # (F*C,)
    t = np.linspace(0.0, 1.0, max(int(params.overhang_steps), 2))
    H, W = view.mask.shape
    centre_uv = mid * (K.fx / depth_ref)[:, None] + np.array([K.cx, K.cy])
    scale = K.fx / z  # pixels per metre in the grasp plane
    deepest = z + 0.25 * gripper.pad_height + 0.003  # the lowest pad row, and a little for the pixel grid
    over = np.zeros(len(mid), dtype=bool)
    for sign in (-1.0, 1.0):
        along = sign * reach[:, None] * t[None, :]  # (N, T)
        offset = along[:, :, None, None] * axis[:, None, None, :] + across[None, None, :, None] * side[:, None, None, :]
        uv = centre_uv[:, None, None, :] + scale[:, None, None, None] * offset  # (N, T, F*C, 2)
        u, v = np.rint(uv[..., 0]).astype(np.int64), np.rint(uv[..., 1]).astype(np.int64)
        inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        u, v = np.clip(u, 0, W - 1), np.clip(v, 0, H - 1)
        seen = inside & view.mask[v, u] & (view.depth[v, u] <= deepest[:, None, None])
        strips = seen.any(axis=1).reshape(len(mid), len(ys), n_cols)
        over |= ~strips.any(axis=2).all(axis=1)
    return over
