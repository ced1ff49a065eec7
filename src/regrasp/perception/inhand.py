"""In-hand pose refinement (paper IV-C, V-D): where is the object in the supportive hand, really?

After the supportive grasp the object has moved in an unpredictable way. At the observation pose the
head camera sees it again; the points of the holding hand are removed with a cuboid around the hand
(its pose from forward kinematics — no segmentation needed, so no false positives), the view is cropped
to the neighbourhood of the expected object, and ICP against the registered (deformed) mesh, started
at the expected in-hand pose, measures the displacement.

``T_view`` is returned as a world-frame correction: ``T_world_obj_actual = T_view @ T_world_obj_expected``,
so every planned pose attached to the object moves the same way: ``f' = T_view @ f*`` (the paper writes
the same correction on the right, expressed in the grasp frame).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from regrasp.config import option
from regrasp.errors import ConfigError, TooFewPointsError
from regrasp.geometry.icp import RegistrationTarget, register, register_multi
from regrasp.geometry.norms import vector_norms
from regrasp.geometry.pointcloud import box_mask
from regrasp.geometry.rotations import rotations_about_axis
from regrasp.geometry.transforms import check_pose, invert
from regrasp.perception.frame import RGBDFrame
from regrasp.typing import FloatArray, check_array

__all__ = ["InHandConfig", "InHandResult", "refine_in_hand"]


#: Per frame: (centre (3,), radius, the frame's world points within it, in pixel order) of the last
#: neighbourhood taken from the whole image; later crops inside that ball are taken from its points.
_NEIGHBOURHOODS: weakref.WeakKeyDictionary[RGBDFrame, tuple[FloatArray, float, FloatArray]] = (
    weakref.WeakKeyDictionary())
#: How much larger (m) than the crop asked for the cached ball is: the pipeline refines one view from many
#: starts (turned copies of the expected pose about the model's centroid, then the best fits), whose crops
#: lie within a few centimetres of each other.
_NEIGHBOURHOOD_SLACK = 0.05


def _points_near(frame: RGBDFrame, centre: FloatArray, radius: float) -> FloatArray:
    """Return ``frame.points_world()`` within ``radius`` (m) of ``centre`` (3,) (the same points, same order).

    The whole image is back-projected and searched only when the ball is not inside the cached one of
    this frame (:data:`_NEIGHBOURHOODS`): by the triangle inequality its points are then a superset, and
    the same distance test on them selects the same points.
    """
    cached = _NEIGHBOURHOODS.get(frame)
    if cached is None or float(np.linalg.norm(centre - cached[0])) + radius > cached[1] - 1e-9:
        points = frame.points_world()
        big = radius + _NEIGHBOURHOOD_SLACK
        cached = (centre.copy(), big, points[vector_norms(points - centre) < big])
        _NEIGHBOURHOODS[frame] = cached
    near = cached[2]
    return near[vector_norms(near - centre) < radius]


@dataclass(frozen=True)
class InHandConfig:
    """Parameters of the in-hand refinement."""

    hand_half_extents: tuple[float, ...] = option((0.07, 0.07, 0.09), "Half sizes of the cuboid around the hand, m.")
    crop_margin_m: float = option(0.05, "Points farther than the object's radius plus this from it are ignored.")
    table_margin: float = option(0.01, "With a table height given: points lower than this above the table are ignored "
                                 "(a long bottle's crop ball reaches down to the table: 89% of its points were "
                                 "table at one observation pose).")
    min_points: int = option(60, "Fewest object points needed after the crops.")
    voxel: float = option(0.004, "ICP voxel of the observed points, metres.")
    max_distance: float = option(0.04, "First correspondence distance of the robust ICP, metres.")
    final_distance: float = option(0.004, "Last correspondence distance of the robust ICP, metres.")
    max_iterations: int = option(30, "ICP iterations per stage of its schedule at most (a coarse ranking of many "
                                 "starts needs fewer: the pipeline's 18 turned starts with 10 kept the 6 replayed "
                                 "spray trials' in-hand poses bitwise, in 0.85x the time).")
    flips: bool = option(True, "Also try the object turned about its long axes (90/180 degrees) and keep the best.")
    axis_turns: int = option(12, "Also try the object turned about its standing axis in this many equal steps (a "
                             "mug's or can's body fits any turn; the handle decides); 0 or 1: none.")


@dataclass(frozen=True)
class InHandResult:
    """The measured in-hand pose.

    Attributes:
        T_world_obj: (4, 4) refined object pose.
        T_view: (4, 4) world-frame correction, ``T_world_obj = T_view @ T_world_obj_expected``.
        inlier_fraction: observed points on the model surface after ICP.
        n_points: object points used.
    """

    T_world_obj: np.ndarray
    T_view: np.ndarray
    inlier_fraction: float
    n_points: int


def refine_in_hand(
    frame: RGBDFrame,
    model_points_obj: np.ndarray | RegistrationTarget,
    T_world_obj_expected: np.ndarray,
    T_world_hand: np.ndarray,
    *,
    config: InHandConfig | None = None,
    table_z: float | None = None,
) -> InHandResult:
    """Return the object's pose in hand measured from ``frame``.

    Args:
        frame: the head camera's view at the observation pose.
        model_points_obj: (M, 3) surface points of the registered (deformed) mesh in the object frame,
            or a prepared :class:`RegistrationTarget` of them.
        T_world_obj_expected: (4, 4) where the plan expects the object (grasp as planned).
        T_world_hand: (4, 4) pose of the holding hand's cuboid centre, from forward kinematics.
        config: parameters.
        table_z: the table's height (world z), when known: its points are removed from the view.

    Raises:
        TooFewPointsError: too few object points remain after removing the hand and cropping.
    """
    config = config or InHandConfig()
    T_exp = check_pose("T_world_obj_expected", T_world_obj_expected)
    T_hand = check_pose("T_world_hand", T_world_hand)
    target = model_points_obj if isinstance(model_points_obj, RegistrationTarget) else RegistrationTarget(
        check_array("model_points_obj", model_points_obj, ("M", 3)), voxel=0.003)
    # The object's neighbourhood: a ball around the expected pose of the model's centre.
    centre_world = T_exp[:3, :3] @ target.centroid + T_exp[:3, 3]
    radius = float(np.max(vector_norms(target.points - target.centroid)))
    points = _points_near(frame, centre_world, radius + config.crop_margin_m)
    if table_z is not None:
        if not np.isfinite(table_z):
            raise ConfigError("table_z", expected="a finite height (m) or None", got=repr(table_z))
        points = points[points[:, 2] > table_z + config.table_margin]
    points = points[box_mask(points, T_hand, np.asarray(config.hand_half_extents), invert=True)]
    if len(points) < config.min_points:
        raise TooFewPointsError("object points in hand", expected=f"at least {config.min_points} after removing the "
                                "hand and cropping", got=str(len(points)),
                                hint="is the object in view at the observation pose?")
    kwargs = dict(T_init=invert(T_exp), max_correspondence_distance=config.max_distance,
                  final_distance=config.final_distance, voxel=config.voxel, inlier_distance=0.004,
                  max_iterations=config.max_iterations)
    if config.flips:
        # Turns about the model's own axes through its centroid: the 90-degree flips that the paper's
        # in-hand ICP fell into, kept as explicit hypotheses so the best fit wins.
        hyps = np.concatenate([rotations_about_axis(axis, 4) for axis in np.eye(3)]
                              + ([rotations_about_axis(np.array([0.0, 0.0, 1.0]), config.axis_turns)[1:]]
                                 if config.axis_turns > 1 else []))
        result = register_multi(points, target, hypotheses=hyps, **kwargs)  # type: ignore[arg-type]
    else:
        result = register(points, target, **kwargs)  # type: ignore[arg-type]
    T_world_obj = invert(result.T_target_source)
    return InHandResult(T_world_obj=T_world_obj, T_view=T_world_obj @ invert(T_exp),
                        inlier_fraction=result.inlier_fraction, n_points=len(points))
