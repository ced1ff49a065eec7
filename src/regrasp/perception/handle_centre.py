"""Centre a handle grasp on the handle the in-hand view shows (beyond the paper).

The functional grasp of a handle is carried onto the novel instance by the shape-space registration
(paper V-A). The registered mesh's handle may match the view well while the grasp carried onto it
lies off the middle of that very handle, along the bar: the deformation field moves the grasp with
the canonical handle's surroundings, not with the instance's handle length. In the last evaluation
of watering cans the open hand reached the handle 14-30 mm from its middle on most misses (two traced:
18 and 22 mm off along the bar, the hand's own error 3-5 mm), and closing does not move a grasp along
the bar (0-5 mm), so those grasps ended near the handle's end.

At the observation pose the camera sees the bar. The view's points in a box around the bar's
expected centreline (``across`` it, ``front`` of and ``behind`` it, not as far as the body,
``half_length`` along it) trace the arch: per bin of ``bin`` metres along the bar, the median depth
toward the body follows the bar's centreline, which bends toward the body on both sides of its
middle. A parabola fitted to that profile has its vertex near the arch's apex, the bar's middle,
wherever the registration put the grasp; the registered mesh's own bar in the same box gives a
second vertex. Seven traced cans (the grasp 0-22 mm, mean 11.3, off along the bar): the view's vertex
was 0-16 mm (mean 6.4) from the true middle, the mesh's 0-10 mm (mean 5.0), their mean 2-8 mm (mean
4.2; the worst single estimates, 16 and 10 mm, were on a long, nearly straight bar and on a short
one). The grasp moves to the mean of the vertices found, along its own bar axis (+y), nothing else.
A profile with too few bins (``min_bins``: the bar hidden by the supportive hand), no arch (a
curvature under ``min_curvature``) or a vertex farther than ``max_shift`` gives no vertex; with
neither, the grasp stays as it was, with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from regrasp.config import option
from regrasp.errors import ConfigError
from regrasp.geometry.transforms import check_pose, invert, transform_points
from regrasp.typing import FloatArray, Pose, check_points

__all__ = ["BarArch", "HandleCentreConfig", "HandleCentring", "bar_arch", "centre_handle_grasp"]


@dataclass(frozen=True)
class HandleCentreConfig:
    """Where the bar is looked for (the functional grasp's frame: +y along the bar, +z the approach)."""

    across: float = option(0.025, "Half width (m) of the box across the bar (grasp x).")
    front: float = option(0.03, "How far (m) in front of the bar's centreline the box reaches (toward the camera, -z).")
    behind: float = option(0.02, "How far (m) behind the centreline it reaches (toward the object's body, +z).")
    half_length: float = option(0.09, "Half length (m) of the box along the bar (grasp y).")
    bin: float = option(0.003, "Bin length (m) of the profile along the bar.")
    min_count: int = option(3, "Least points in a bin for it to count.")
    min_bins: int = option(8, "Least bins with points for a profile to be fitted (at 3 mm: 2.4 cm of bar).")
    min_curvature: float = option(0.5, "Least curvature (1/m: the parabola's coefficient) of an arch.")
    max_shift: float = option(0.03, "Largest shift (m) of the grasp along the bar.")

    def __post_init__(self) -> None:
        for name in ("across", "front", "behind", "half_length", "bin", "max_shift"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(name, expected="a positive length (m)", got=repr(value))
        if self.max_shift >= self.half_length:
            raise ConfigError("max_shift", expected=f"less than half_length ({self.half_length})",
                              got=repr(self.max_shift))
        if self.min_count < 1 or self.min_bins < 3 or not self.min_curvature > 0:
            raise ConfigError("min_count, min_bins, min_curvature", expected=">= 1, >= 3, > 0",
                              got=f"{self.min_count}, {self.min_bins}, {self.min_curvature}")


class HandleCentring(NamedTuple):
    """The handle grasp as the in-hand view centres it.

    Attributes:
        T_obj_functional: (4, 4) the grasp moved along its bar axis by ``shift`` (the input where not applied).
        shift: metres along the grasp's +y (0 where not applied).
        source: what gave the bar's middle: "view+model" (the mean of both vertices), "view", "model" (the
            registered mesh's), or "" where neither did.
        n_points: the view's points in the box.
        applied: whether the grasp was moved.
        reason: why the view or the mesh gave no vertex ("" where both did).
    """

    T_obj_functional: Pose
    shift: float
    source: str
    n_points: int
    applied: bool
    reason: str


class BarArch(NamedTuple):
    """A parabola z = curvature * (y - apex)^2 + c fitted to a bar's profile (:func:`bar_arch`)."""

    apex: float
    curvature: float
    n_bins: int


def bar_arch(points_grasp: FloatArray, config: HandleCentreConfig) -> BarArch | None:
    """Return the arch traced by ``points_grasp`` (N, 3, grasp frame) in the box, or None with too few bins.

    Per bin along the bar (y) with at least ``min_count`` points in the box, the median z (toward the body);
    a least-squares parabola through those.
    """
    p = check_points("points_grasp", points_grasp, min_points=0)
    inside = ((np.abs(p[:, 0]) <= config.across) & (p[:, 2] >= -config.front) & (p[:, 2] <= config.behind)
              & (np.abs(p[:, 1]) < config.half_length))
    q = p[inside]
    idx = np.floor((q[:, 1] + config.half_length) / config.bin).astype(np.int64)
    bins, counts = np.unique(idx, return_counts=True)
    bins = bins[counts >= config.min_count]
    if len(bins) < config.min_bins:
        return None
    z = np.array([np.median(q[idx == b, 2]) for b in bins])
    y = (bins + 0.5) * config.bin - config.half_length
    a, b, _ = np.polyfit(y, z, 2)
    if not np.isfinite(a) or abs(a) < 1e-12:
        return BarArch(0.0, 0.0, len(bins))
    return BarArch(float(-b / (2.0 * a)), float(a), len(bins))


def centre_handle_grasp(points_world: FloatArray, T_world_obj: Pose, T_obj_functional: Pose,
                        model_points_obj: FloatArray, *, config: HandleCentreConfig | None = None) -> HandleCentring:
    """Return the handle grasp moved along its bar to the apex of its arch (:class:`HandleCentring`): the mean of
    the vertices of the view's and the registered mesh's arches, where found.

    Args:
        points_world: (N, 3) the in-hand view's points (world; the robot's own removed).
        T_world_obj: (4, 4) the object's measured pose (after the in-hand ICP).
        T_obj_functional: (4, 4) the functional grasp on the registered shape (object frame).
        model_points_obj: (M, 3) surface samples of the registered mesh (object frame).
        config: the box and the acceptance thresholds.
    """
    cfg = config or HandleCentreConfig()
    pts = check_points("points_world", points_world, min_points=0)
    model = check_points("model_points_obj", model_points_obj)
    T_obj_f = check_pose("T_obj_functional", T_obj_functional)
    T_world_f = check_pose("T_world_obj", T_world_obj) @ T_obj_f
    seen = transform_points(invert(T_world_f), pts) if len(pts) else np.zeros((0, 3))
    in_box = int(np.count_nonzero((np.abs(seen[:, 0]) <= cfg.across) & (seen[:, 2] >= -cfg.front)
                                  & (seen[:, 2] <= cfg.behind) & (np.abs(seen[:, 1]) < cfg.half_length)))
    why: list[str] = []
    found: dict[str, float] = {}
    for source, points in (("view", seen), ("model", transform_points(invert(T_obj_f), model))):
        arch = bar_arch(points, cfg)
        if arch is None:
            why.append(f"{source}: too little of the bar in the box")
        elif arch.curvature < cfg.min_curvature:
            why.append(f"{source}: no arch (curvature {arch.curvature:.2f} /m)")
        elif abs(arch.apex) > cfg.max_shift:
            why.append(f"{source}: the apex {arch.apex * 1000:+.0f} mm along the bar, more than "
                       f"{cfg.max_shift * 1000:.0f} mm")
        else:
            found[source] = arch.apex
    if found:
        shift = float(np.mean(list(found.values())))
        M = np.eye(4)
        M[1, 3] = shift
        return HandleCentring(T_obj_f @ M, shift, "+".join(found), in_box, True, "; ".join(why))
    return HandleCentring(T_obj_f.copy(), 0.0, "", in_box, False, "; ".join(why))
