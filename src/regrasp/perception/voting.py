"""Hough voting for object centres from per-pixel unit directions (PoseCNN-style, paper IV-B).

Every pixel of a class predicts the unit 2D direction from itself to the projected centre of the
object it belongs to. A candidate centre collects the votes of the pixels whose direction points at it
(within an angular tolerance); centres are taken greedily from the vote map, each taking its voters
out of the map (non-maximum suppression by voters, not by distance, so two touching objects stay
apart). Each centre is then refined to the least-squares intersection of its voters' rays, and every
pixel of the class is assigned to the centre its direction agrees with best.

Vectorised: votes are a (candidates x voters) cosine matrix on a strided candidate grid, computed in
chunks to bound memory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from regrasp.config import option
from regrasp.errors import ConfigError, ShapeError
from regrasp.typing import check_array

__all__ = ["VotingConfig", "VotedCentre", "hough_vote", "intersect_rays"]


@dataclass(frozen=True)
class VotingConfig:
    """Parameters of the centre voting."""

    stride: int = option(4, "Spacing of the candidate-centre grid, pixels.")
    max_voters: int = option(1500, "Voting pixels per class (a random subset when there are more).")
    angle_tol_deg: float = option(8.0, "A pixel votes for a candidate its direction points at within this angle.")
    min_votes: int = option(25, "Fewest votes (among the voters) for a centre to count as an object.")
    min_vote_fraction: float = option(0.1, "Fewest votes as a fraction of the voters, for later centres.")
    margin_px: int = option(40, "How far outside the class pixels' bounding box centres are searched.")
    max_instances: int = option(8, "Most centres returned per class.")

    def __post_init__(self) -> None:
        if self.stride < 1 or self.max_voters < 1 or self.min_votes < 1 or self.max_instances < 1:
            raise ConfigError("VotingConfig", expected="stride, max_voters, min_votes, max_instances >= 1",
                              got=str(self))
        if not 0.0 < self.angle_tol_deg < 90.0:
            raise ConfigError("VotingConfig.angle_tol_deg", expected="in (0, 90)", got=str(self.angle_tol_deg))


@dataclass(frozen=True)
class VotedCentre:
    """One object centre found by voting.

    Attributes:
        center_px: (2,) sub-pixel (u, v) of the projected object centre.
        votes: how many of the voters pointed at it.
        pixels: (K, 2) int (row, col) of the class pixels assigned to this centre.
        angle_excess: (K,) radians by which each assigned pixel's direction misses the centre (less
            the grid slack; negative = well inside the tolerance).
    """

    center_px: np.ndarray
    votes: int
    pixels: np.ndarray
    angle_excess: np.ndarray

    def mask(self, shape: tuple[int, int]) -> np.ndarray:
        """Return the (H, W) bool mask of the assigned pixels."""
        m = np.zeros(shape, dtype=bool)
        m[self.pixels[:, 0], self.pixels[:, 1]] = True
        return m


def intersect_rays(origins: np.ndarray, directions: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Return the (2,) point closest, in the least-squares sense, to the 2D rays ``origins + t * directions``.

    Args:
        origins: (N, 2) ray origins; directions: (N, 2) unit directions; weights: (N,) or None.
    """
    d = directions / np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
    w = np.ones(len(d)) if weights is None else np.asarray(weights, dtype=float)
    proj = np.eye(2)[None] - d[:, :, None] * d[:, None, :]  # (N, 2, 2) projectors orthogonal to each ray
    A = np.einsum("n,nij->ij", w, proj)
    b = np.einsum("n,nij,nj->i", w, proj, origins)
    if abs(np.linalg.det(A)) < 1e-9:  # all rays parallel: no unique intersection
        return np.average(origins, axis=0, weights=w)
    return np.linalg.solve(A, b)


def _angle_excess(cands: np.ndarray, pts: np.ndarray, dirs: np.ndarray, slack_px: float,
                  chunk: int = 1024) -> np.ndarray:
    """(C, N) float32: angle (rad) between each voter's direction and the direction to each candidate,
    less the angle that ``slack_px`` subtends at that distance (a strided grid, or a pixel right beside
    its centre, cannot be expected to point exactly)."""
    out = np.empty((len(cands), len(pts)), dtype=np.float32)
    for s in range(0, len(cands), chunk):
        vec = cands[s : s + chunk, None, :] - pts[None, :, :]
        norm = np.maximum(np.linalg.norm(vec, axis=-1), 1e-6)
        cos = np.einsum("cnk,nk->cn", vec, dirs) / norm
        out[s : s + chunk] = np.arccos(np.clip(cos, -1.0, 1.0)) - np.arctan2(slack_px, norm)
    return out


def _hit_matrix(cands: np.ndarray, pts: np.ndarray, dirs: np.ndarray, tol: float, slack_px: float,
                chunk: int = 1024) -> np.ndarray:
    """(C, N) bool: candidate c lies in front of voter n within the cone ``tol`` widened by ``slack_px``.

    The same test as ``_angle_excess < tol`` up to the small-angle approximation, written with
    multiply-adds only (distance to the ray against the cone's half-width), which makes it several
    times faster on the big candidate-by-voter matrix.
    """
    out = np.empty((len(cands), len(pts)), dtype=bool)
    c32, p32, d32 = cands.astype(np.float32), pts.astype(np.float32), dirs.astype(np.float32)
    tan_tol = np.float32(np.tan(tol))
    for s in range(0, len(cands), chunk):
        du = c32[s : s + chunk, 0:1] - p32[None, :, 0]
        dv = c32[s : s + chunk, 1:2] - p32[None, :, 1]
        along = du * d32[None, :, 0] + dv * d32[None, :, 1]
        perp = np.abs(dv * d32[None, :, 0] - du * d32[None, :, 1])
        out[s : s + chunk] = (perp < slack_px + along * tan_tol) & (along > -slack_px)
    return out


def hough_vote(
    class_mask: np.ndarray,
    directions: np.ndarray,
    *,
    rng: np.random.Generator,
    config: VotingConfig | None = None,
) -> list[VotedCentre]:
    """Return the object centres of one class, most-voted first (an empty list when nothing is found).

    Args:
        class_mask: (H, W) bool, the pixels of the class.
        directions: (H, W, 2) float, per pixel the predicted unit direction (du, dv) towards the
            projected centre of its object (need not be normalised).
        rng: picks the voter subset when the class has more than ``config.max_voters`` pixels.
        config: voting parameters.
    """
    config = config or VotingConfig()
    class_mask = check_array("class_mask", class_mask, ("H", "W"), dtype=bool)
    directions = check_array("directions", directions, (None, None, 2), finite=False)
    if directions.shape[:2] != class_mask.shape:
        raise ShapeError("directions", expected=f"shape {class_mask.shape + (2,)}", got=f"shape {directions.shape}")
    h, w = class_mask.shape
    rows, cols = np.nonzero(class_mask & np.all(np.isfinite(directions), axis=-1))
    if len(rows) < config.min_votes:
        return []
    pts_all = np.stack([cols, rows], axis=1).astype(np.float64)  # (u, v)
    dirs_all = directions[rows, cols].astype(np.float64)
    dirs_all /= np.maximum(np.linalg.norm(dirs_all, axis=1, keepdims=True), 1e-12)

    voters = np.arange(len(rows))
    if len(voters) > config.max_voters:
        voters = np.sort(rng.choice(len(rows), size=config.max_voters, replace=False))
    pts, dirs = pts_all[voters], dirs_all[voters]

    lo = np.maximum(pts.min(axis=0) - config.margin_px, 0)
    hi = np.minimum(pts.max(axis=0) + config.margin_px, [w - 1, h - 1])
    gu = np.arange(lo[0], hi[0] + 1, config.stride)
    gv = np.arange(lo[1], hi[1] + 1, config.stride)
    cands = np.stack(np.meshgrid(gu, gv), axis=-1).reshape(-1, 2).astype(np.float64)

    tol = np.radians(config.angle_tol_deg)
    slack = config.stride * 0.71  # half the grid diagonal
    hits = _hit_matrix(cands, pts, dirs, tol, slack)
    votes = hits.sum(axis=1)

    alive = np.ones(len(pts), dtype=bool)
    centres: list[np.ndarray] = []
    counts: list[int] = []
    while len(centres) < config.max_instances:
        best = int(np.argmax(votes))
        n = int(votes[best])
        need = config.min_votes if not centres else max(config.min_votes, config.min_vote_fraction * len(pts))
        if n < need:
            break
        members = hits[best] & alive
        center = intersect_rays(pts[members], dirs[members])
        # Re-collect the voters that agree with the refined centre and refine once more.
        members = alive & ((_angle_excess(center[None], pts, dirs, slack)[0] < tol) | members)
        center = intersect_rays(pts[members], dirs[members])
        centres.append(center)
        counts.append(n)
        alive &= ~members
        votes = (hits & alive[None, :]).sum(axis=1)

    if not centres:
        return []
    # Assign every class pixel (not only the voters) to the centre its direction agrees with best.
    excess = _angle_excess(np.stack(centres), pts_all, dirs_all, slack).astype(np.float64)  # (K, N)
    owner = np.argmin(excess, axis=0)
    best = excess[owner, np.arange(len(owner))]
    result = []
    for k, (center, n) in enumerate(zip(centres, counts)):
        sel = (owner == k) & (best < tol)
        result.append(VotedCentre(
            center_px=center, votes=n, pixels=np.stack([rows[sel], cols[sel]], axis=1), angle_excess=best[sel],
        ))
    return result
