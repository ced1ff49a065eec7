"""Greedy selection of the supportive grasp set Q (paper V-B) and its 180-degree doubling.

"We greedily take the next best grasp, while obeying a minimal horizontal separation of 1 cm between
the grasps. Grasp selection stops when the estimated success rate surpasses a defined value but at
least ten grasps have been selected. Finally, the number of grasps are doubled by rotating each grasp
by 180 degrees around the grasp axis." The candidates are visited in decreasing quality; the walk stops
at the first candidate whose quality falls below the threshold once ``min_count`` grasps are in, or at
``max_count``. Below ``min_count`` it keeps taking grasps whatever their quality (but never one with
zero quality, which is not in force closure at all).

With ``priority`` the walk visits the candidates class by class (highest priority first, by quality
within a class): the supportive sampler puts the grasps its arm is known to reach first, so the set
holds the reachable grasps first and is filled up with the others only below ``min_count``.
"""

from __future__ import annotations

import numpy as np

from regrasp.errors import ConfigError
from regrasp.grasping.grasp import Grasp
from regrasp.typing import FloatArray, check_array

__all__ = ["select_greedy", "double_by_turning", "horizontal_coordinates"]


def select_greedy(
    quality: object,
    centres_h: object,
    *,
    min_separation: float = 0.01,
    min_count: int = 10,
    max_count: int = 40,
    threshold: float = 0.5,
    groups: object | None = None,
    priority: object | None = None,
) -> np.ndarray:
    """Return the indices (K,) of the selected candidates, best first.

    Args:
        quality: (N,) scores; larger is better; zero or less is never selected.
        centres_h: (N, 2) grasp centres in the horizontal plane (metres).
        min_separation: least horizontal distance between two selected centres.
        min_count: take at least this many (when there are that many separated candidates).
        max_count: take at most this many.
        threshold: once ``min_count`` are in, stop at the first candidate scoring below it.
        groups: (N,) int labels; the separation applies only between candidates of the same label
            (grasps of different views approach from different directions: not duplicates). None: one group.
        priority: (N,) int classes, visited highest first; once ``min_count`` are in, the walk also
            stops where the first class ends. None: one class.
    """
    q = check_array("quality", quality, ("N",))
    c = check_array("centres_h", centres_h, ("N", 2))
    if len(c) != len(q):
        raise ConfigError("centres_h", expected=f"{len(q)} centres, one per quality", got=f"{len(c)}")
    if not (np.isfinite(min_separation) and min_separation >= 0):
        raise ConfigError("min_separation", expected="a finite distance >= 0", got=repr(min_separation))
    if min_count < 0 or max_count < 1 or min_count > max_count:
        raise ConfigError("selection counts", expected="0 <= min_count <= max_count, max_count >= 1",
                          got=f"min_count={min_count}, max_count={max_count}")
    g = np.zeros(len(q), dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
    if g.shape != q.shape:
        raise ConfigError("groups", expected=f"({len(q)},) labels, one per quality", got=f"shape {g.shape}")
    p = np.zeros(len(q), dtype=np.int64) if priority is None else np.asarray(priority, dtype=np.int64)
    if p.shape != q.shape:
        raise ConfigError("priority", expected=f"({len(q)},) classes, one per quality", got=f"shape {p.shape}")
    order = np.lexsort((-q, -p))  # by priority, then by quality (stable for ties)
    order = order[q[order] > 0.0]
    top = p[order[0]] if len(order) else 0
    chosen: list[int] = []
    taken = np.zeros((0, 2))
    taken_group = np.zeros(0, dtype=np.int64)
    sep2 = min_separation**2
    for idx in order:  # greedy: each choice depends on the ones before
        if len(chosen) >= max_count or (len(chosen) >= min_count and (q[idx] < threshold or p[idx] < top)):
            break
        same = taken_group == g[idx]
        if np.any(same) and np.min(np.sum((taken[same] - c[idx]) ** 2, axis=1)) < sep2:
            continue
        chosen.append(int(idx))
        taken = np.vstack([taken, c[idx]])
        taken_group = np.append(taken_group, g[idx])
    return np.asarray(chosen, dtype=np.int64)


def double_by_turning(grasps: list[Grasp]) -> list[Grasp]:
    """Return each grasp followed by its 180-degree turn about the approach axis (``Grasp.turned``)."""
    out: list[Grasp] = []
    for g in grasps:
        out += [g, g.turned()]
    return out


def horizontal_coordinates(points: FloatArray, up: FloatArray) -> FloatArray:
    """Return (N, 2) coordinates of points (N, 3) in a plane orthogonal to ``up`` (3,)."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    a = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(up, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    return np.stack([points @ e1, points @ e2], axis=1)
