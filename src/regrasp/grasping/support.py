"""Supportive grasp sampling (paper V-B): the ranked, separated, doubled candidate set Q.

Pipeline (each step in its own module):

1. :mod:`.topview` -- a virtual depth camera straight above the object's centre (world -z) renders
   depth and mask of the (deformed) mesh lying on the table (``top_view``). Given a reference point
   (``reference_world``: the supportive arm's shoulder, which reaches a table object only with
   approaches tilted toward its own side), tilted views are added: cameras ``view_tilts_deg`` from
   straight down (``reach_view_tilts_deg`` with a reach test) at the azimuths ``view_azimuths_deg``
   about the direction from the object toward the
   reference, looking at the object's centre -- the paper's "multiple image pairs with different
   virtual camera poses"; their grasps approach along their viewing directions. When the views so far
   select fewer than ``extra_views_below`` grasps (a lying watering can whose spout points up leaves
   the palm no way down), ``extra_views`` side views (``side_elevation_deg`` above the table's plane,
   evenly spaced in azimuth) are added as well.
2. :mod:`.sampler` -- Dex-Net-style antipodal pairs of depth-edge pixels within the friction cone and
   the gripper's opening, given a depth; palm, finger and table collisions rejected on the image, and
   candidates with a finger whose pad sees no object where it closes (``overhang_test``: past the end of
   a short part, which the mesh's pad test would reject). With a ``reach`` (the supportive arm's test,
   :class:`regrasp.planning.support_reach.SupportReach`), candidates whose hand would hit the table or the
   robot (``functional_hand_test``: or overlap the functional hand at its grasp) in both turns are dropped
   here, before the random subset of the mesh stage is drawn.
3. :mod:`.quality` -- on the mesh: finger-pad contact area (no grasp by a thin tip), then the robust
   antipodal margin under pose noise times a gravity-torque factor (replacing GQ-CNN's prior). With
   ``min_part_width`` / ``min_closure_rate`` (off by default), parts thinner than it (a can's spout or
   handle) and grasps in force closure under fewer of the pose perturbations are left to the fallback of
   step 4: the last resort.
4. With a ``reach``: the best separated candidates are asked whether the arm reaches them (IK, both turns),
   until a few pass in a few places (``reach_regions``: a retry excludes the grasps near the failed one);
   the selection takes those first (on the settled scenes of the trials every selected grasp of 11-22 of
   90 watering cans and mugs was out of the arm's reach). Candidates near grasps that failed before
   (``exclude_obj``) are neither tested nor selected.
   With fewer than ``fallback_below`` reached (apart from the functional grasp), everything once more with
   candidates whose hand fails the image stage's hand test lifted off the table (``fallback_hand_lifts``),
   thin parts and fragile closures allowed (with ``min_part_width`` / ``min_closure_rate``), and the reach's
   larger IK budget (``reach.fallback()``), that set taken when it reached more.
5. :mod:`.selection` -- greedy choice with 1 cm horizontal separation (among the grasps of one view
   with ``separate_views``), threshold stop after ten grasps, every view keeping at least
   ``min_grasps_per_view``, each grasp doubled by its 180-degree turn about the approach axis.

Grasps come back in the object frame (``T_obj_grasp``; +z approach = the view's direction, world down
for the top view, +x closing), with ``width`` the distance of the two mesh contacts, ``quality`` the score and
``contacts_obj`` the two contact points.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import trimesh

from regrasp.config import option
from regrasp.errors import ConfigError, NoSupportGraspError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.geometry.transforms import check_pose, invert
from regrasp.grasping.grasp import Grasp
from regrasp.grasping.gripper import SupportGripper
from regrasp.grasping.quality import QualityParams, pad_contact, robust_quality, slide_to_pads
from regrasp.grasping.raycast import MeshRayCaster
from regrasp.grasping.sampler import REJECTIONS as IMAGE_REJECTIONS
from regrasp.grasping.sampler import ImageSamplerParams, sample_image_candidates
from regrasp.grasping.selection import double_by_turning, horizontal_coordinates, select_greedy
from regrasp.grasping.topview import TopView, render_view, view_direction
from regrasp.typing import FloatArray, check_array

#: Why a sampled candidate was not selectable (index = ``SupportGraspResult.candidate_reason``):
#: the image checks (:data:`regrasp.grasping.sampler.REJECTIONS`; with a ``reach``, "hand": the supportive
#: hand would hit the table or the robot (with ``functional_hand_test``: or overlap the functional hand at its
#: grasp), in both turns of the grasp),
#: then the finger-pad contact test
#: (thin tips, edges) and no robust force closure (fewer than ``min_closure_rate`` of the pose perturbations in
#: closure) or a width outside the gripper's range.
REJECTIONS: tuple[str, ...] = IMAGE_REJECTIONS + ("pads", "no_closure")

#: The ``what`` of the NoSupportGraspError raised where the sampler finds no grasp at all.
SAMPLING = "supportive grasp sampling"

__all__ = ["REJECTIONS", "GraspReach", "SupportSamplerConfig", "SupportGraspResult", "sample_support_grasps"]


class GraspReach(Protocol):
    """What the sampler may ask of the supportive arm (:class:`regrasp.planning.support_reach.SupportReach`)."""

    def hand_clear(self, T_world_grasp: FloatArray) -> np.ndarray:
        """(N,) whether the hand at grasp poses (N, 4, 4) is clear of the table and the robot (no IK)."""
        ...

    def hand_free(self, T_world_grasp: FloatArray) -> np.ndarray:
        """(N,) whether the hand at grasp poses (N, 4, 4) is clear of the table and the robot and keeps clear of
        the functional hand at its grasp (no IK)."""
        ...

    def reachable(self, T_world_grasp: FloatArray, *, rng: np.random.Generator) -> np.ndarray:
        """(N,) whether the arm reaches grasp poses (N, 4, 4) clear of the world (True is certain)."""
        ...

    # Optional: ``fallback() -> GraspReach``, the same test with a larger IK budget, for the fallback pass; and
    # ``T_world_functional`` ((4, 4) or None), the functional grasp the fallback's count keeps apart from.


@dataclass(frozen=True)
class SupportSamplerConfig:
    """Supportive grasp sampling (paper V-B)."""

    image_size: int = option(160, "Virtual depth image size in pixels (square).")
    camera_height: float = option(0.5, "Virtual camera distance above the object's top (m).")
    fov_margin: float = option(1.25, "The image spans the object's horizontal extent times this.")
    friction_coef: float = option(0.6, "Friction coefficient of the finger pads (cone half angle atan(mu)).")
    edge_slope: float = option(3.0, "Depth-edge threshold: surface slope (depth per metre sideways).")
    max_edge_points: int = option(400, "Edge pixels paired (all pairs of a random subset).")
    max_candidates: int = option(150, "Image survivors scored on the mesh (a random subset).")
    depth_fraction: float = option(0.5, "Grasp depth: this fraction of the object's height under the contacts.")
    n_noise_samples: int = option(8, "Pose perturbations per grasp for the robust quality (nominal included).")
    sigma_translation: float = option(0.003, "Std of the grasp-centre noise per axis (m).")
    sigma_rotation_deg: float = option(5.0, "Std of the grasp-rotation noise per axis (deg).")
    torque_length: float = option(0.04, "Length scale of the gravity-torque factor (m).")
    min_part_width: float = option(
        0.0, "Least width (m) of a supportive grasp, above the gripper's own least (1.4 cm), except in the fallback "
        "pass (fallback_below: where no wider grasp is reached) or, without a reach test, where nothing else is found: "
        "a part thinner than this (a watering can's spout or handle, 2-3 cm) lies between the pads only where the "
        "registration's error (1-2 cm) spares it. Traced evaluation trials: all 6 supportive grasps of can spouts and "
        "handles 2.0-3.0 cm wide closed on nothing (the can pushed 7-43 mm, the re-plan from there found no grasp); "
        "15 of 20 on bodies 6-14 cm held, their 5 misses after registration errors of 28-161 mm or a 30 cm push. Off "
        "by default (the pipeline sets it per category, regrasp.episode.pipeline.SUPPORT_RULES: 0.035 for spray "
        "bottles, 0.04 for watering cans); with 0.035 and min_closure_rate 0.5, bench plan --rest on 90 cans planned "
        "0.856 against 0.889 (the fallback taken in 20 scenes, sampling CPU median 0.54 against 0.45 s). The image "
        "stage pairs edges only at the widths kept.")
    min_closure_rate: float = option(
        0.0, "Least fraction of the pose perturbations (nominal included) in force closure for a candidate to be "
        "selectable, except in the fallback pass (fallback_below) or, without a reach test, where nothing else is "
        "found: a grasp in closure only as sampled has no hold to spare for the registration's error (the "
        "evaluation's supportive grasps with 1 of 8 in closure, robust margin 0.00-0.01, closed on nothing on a spray "
        "bottle and a watering can). Off by default, see min_part_width (0.5 alone, 10 replayed trials: the spray "
        "bottle's then found no grasp, the same failure, the can's took another fragile one; of 7 that had "
        "succeeded, 2 failed further on with other grasps).")
    min_pad_contact: float = option(0.25, "Least fraction of a finger pad's rays touching the object.")
    min_pad_coverage: float = option(0.4, "Least fraction of a finger pad's width touching the object (two of its "
                                     "five columns: a paired finger may overhang the end of a short body, a mug "
                                     "lying across, by up to 60 percent of its width).")
    pad_slide_step: float = option(0.006, "Step (m) by which a candidate failing the pad test is slid along its "
                                   "grasp y axis (across the closing plane), toward a short body's middle.")
    pad_slide_steps: int = option(2, "Slides tried either way; the first place passing the pad test is kept (0: none).")
    min_separation: float = option(0.01, "Least horizontal distance between selected grasp centres (m).")
    min_grasps: int = option(10, "Select at least this many grasps (before doubling).")
    max_grasps: int = option(30, "Select at most this many grasps (before doubling).")
    quality_threshold: float = option(0.5, "After min_grasps, stop at the first grasp below this quality.")
    extra_views: int = option(2, "Side views around the object, added when the top view gives few grasps (not with a "
                              "reach test: the supportive hand rarely takes a table object from the side).")
    extra_views_below: int = option(3, "Add the side views when the top view alone selects fewer grasps than this.")
    side_elevation_deg: float = option(30.0, "Elevation of the side views above the table's plane (deg).")
    view_tilts_deg: tuple[float, ...] = option(
        (30.0, 50.0, 70.0, 85.0), "Tilted views: their viewing directions' angles from straight down (deg), each at "
        "every azimuth of view_azimuths_deg; used only when the caller gives a reference point (and no reach test).",
        cli=False)
    reach_view_tilts_deg: tuple[float, ...] = option(
        (30.0,), "The tilted views' tilts when the caller gives a reach test: steeper tilts (50, 70, 85 deg) gave 4 of "
        "170 reachable grasps on the settled scenes of all three categories, at three times the time (the hand "
        "meets the table there); the others of view_tilts_deg are added, one view at a time, only while fewer than "
        "reach_wanted candidates are reached. Without the test the selection cannot tell, and all views are used.",
        cli=False)
    view_azimuths_deg: tuple[float, ...] = option(
        (-90.0, -60.0, -30.0, 0.0, 30.0), "Tilted views: azimuths (deg, about world z) of the cameras relative to the "
        "direction from the object toward the reference point (the supportive shoulder).", cli=False)
    top_view: bool = option(True, "Sample the paper's straight-down view as well as the tilted ones.")
    separate_views: bool = option(True, "The separation applies among the grasps of one view only (those of "
                                  "different views approach from different directions).")
    min_grasps_per_view: int = option(4, "With separate_views: every view keeps at least this many of its best "
                                      "separated grasps (after the threshold stop of the whole set).")
    tilted_image_size: int = option(96, "Image size (pixels, square) of the tilted views.")
    tilted_max_candidates: int = option(40, "Image survivors of each tilted view scored on the mesh.")
    tilted_max_edge_points: int = option(200, "Edge pixels paired in each tilted view (all pairs of a random subset).")
    reach_batch: int = option(24, "With a reach test: scored candidates (both turns) whose arm reachability is tested "
                              "per IK batch, best first.")
    reach_wanted: int = option(16, "With a reach test: stop testing (and adding tilted variants) once this many "
                               "candidates are reachable (8 left a watering can's handover search too few grasps).")
    reach_views_below: int = option(
        6, "With a reach test: the steeper views are added (one at a time) while fewer than this many candidates are "
        "reachable (a view costs what testing ~50 candidates does). At the protocol's pose 5 gave a watering can 0.83 "
        "feasible, 12 0.91; at the settled pose the trials plan from (bench plan --rest, 90 scenes each) 6 and 12 "
        "planned the same scenes (cans 81, spray bottles 82) at 0.23 against 0.55 s CPU median for the can (spray "
        "0.20 against 0.22), second plans 66 against 67 of 81 cans, 78 and 78 spray bottles (9: 0.47 s). At the "
        "protocol's pose itself (bench plan without --rest, cans) 6 plans 0.856 against 12's 0.911 (9: 0.900).")
    reach_max: int = option(96, "With a reach test: test at most this many candidates.")
    reach_regions: int = option(1, "With a reach test: go on testing (and tilting) until the reached candidates lie in "
                                "at least this many places reach_region_radius apart (object frame), as well as "
                                "reach_wanted of them: a trial whose first grasp closed on nothing plans again with "
                                "the grasps near it excluded (2.5 cm), and a watering can's reached grasps often lay "
                                "all in one place (25 of 90 such retries found none reachable). 3 with the overhang "
                                "test (bench plan: feasible the same, retries 0.54 -> 0.61 on mugs) left 57 of 90 "
                                "spray-bottle trials functional against 65 without (regrasp eval, same trials), so "
                                "both are off by default.")
    functional_hand_test: bool = option(
        False, "With a reach test: the image stage's hand test also drops candidates whose hand overlaps the "
        "functional hand at its grasp (SupportReach.hand_free; the reach test checks that anyway): it tripled a spray "
        "bottle's sampling time (0.23 -> 0.73 s CPU median on 10 scenes) for no measured gain.")
    overhang_test: bool = option(False, "Drop candidates with a finger that sees no object in the image where its pad "
                                 "closes (regrasp.grasping.sampler), before the random subset of the mesh stage.")
    reach_region_radius: float = option(0.03, "With a reach test: distance (m) between grasp centres that counts them "
                                        "as different places (reach_regions).")
    variant_tilts_deg: tuple[float, ...] = option(
        (25.0, -25.0, 45.0, -45.0), "With a reach test that finds fewer than reach_wanted: the best tested candidates "
        "are tilted about their closing axes by these angles (deg; same contacts, another approach), one tilt after "
        "the other until enough are reachable (a far, low spray bottle: none of its top-view grasps in reach).",
        cli=False)
    variant_bases: int = option(12, "Candidates tilted (the best tested ones the arm did not reach).")
    hand_lifts: tuple[float, ...] = option(
        (), "Image stage: a candidate whose hand fails the reach's hand test is raised toward the camera by these "
        "lifts (m, in turn) and kept at the first height that passes (see regrasp.grasping.sampler).", cli=False)
    functional_separation: float = option(
        0.04, "With a reach test whose arm has a functional grasp: the fallback (fallback_hand_lifts) counts only "
        "reached grasps this far (m) from it (the handover search's min_grasp_separation drops nearer ones).")
    fallback_below: int = option(
        1, "With a reach test: the fallback (fallback_hand_lifts) runs when fewer selected grasps than this were "
        "reached (functional_separation or more from the functional grasp), and its set is taken only when it reached "
        "more; 0: never.", cli=False)
    fallback_hand_lifts: tuple[float, ...] = option(
        (0.005, 0.01, 0.015, 0.02), "The fallback's hand_lifts (m); it draws from a generator of its own (the "
        "caller's stream is left as it was). A spray bottle or can lying on a flat side (4.4-5.6 cm high) had every "
        "candidate's fingertip spheres in the table. Replayed plans: of 15 settled ground-truth scenes without a plan "
        "2 planned with it, of the 12 end-to-end spray scenes without one (perceived shapes) none; 24 of 24 "
        "end-to-end scenes with a plan unchanged.", cli=False)

    def __post_init__(self) -> None:
        if self.image_size < 16:
            raise ConfigError("image_size", expected=">= 16 pixels", got=repr(self.image_size))
        for name in ("camera_height", "fov_margin", "friction_coef", "edge_slope", "depth_fraction", "torque_length",
                     "reach_region_radius", "functional_separation"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(name, expected="a finite value > 0", got=repr(v))
        if not 0.0 < self.depth_fraction <= 1.0:
            raise ConfigError("depth_fraction", expected="in (0, 1]", got=repr(self.depth_fraction))
        for name in ("min_pad_contact", "min_pad_coverage", "min_closure_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(name, expected="a fraction in [0, 1]", got=repr(v))
        if self.extra_views < 0 or not -10.0 <= self.side_elevation_deg < 90.0:
            raise ConfigError("side views", expected="extra_views >= 0, elevation in [-10, 90) deg",
                              got=f"{self.extra_views}, {self.side_elevation_deg}")
        for name in ("hand_lifts", "fallback_hand_lifts"):
            lifts = getattr(self, name)
            if not all(np.isfinite(v) and v > 0 for v in lifts) or list(lifts) != sorted(lifts):
                raise ConfigError(name, expected="increasing lifts > 0 m", got=repr(lifts))
        for name in ("view_tilts_deg", "reach_view_tilts_deg"):
            if not all(np.isfinite(t) and 0.0 < t < 90.0 for t in getattr(self, name)):
                raise ConfigError(name, expected="angles in (0, 90) deg from straight down",
                                  got=repr(getattr(self, name)))
        if not all(np.isfinite(a) for a in self.view_azimuths_deg):
            raise ConfigError("view_azimuths_deg", expected="finite angles (deg)", got=repr(self.view_azimuths_deg))
        if not (np.isfinite(self.pad_slide_step) and self.pad_slide_step > 0) or self.pad_slide_steps < 0:
            raise ConfigError("pad sliding", expected="pad_slide_step > 0 m and pad_slide_steps >= 0",
                              got=f"{self.pad_slide_step}, {self.pad_slide_steps}")
        if not (np.isfinite(self.min_part_width) and self.min_part_width >= 0):
            raise ConfigError("min_part_width", expected="a finite length >= 0 m", got=repr(self.min_part_width))
        if self.fallback_below < 0:
            raise ConfigError("fallback_below", expected=">= 0", got=repr(self.fallback_below))
        if self.min_grasps_per_view < 0:
            raise ConfigError("min_grasps_per_view", expected=">= 0", got=repr(self.min_grasps_per_view))
        if self.tilted_image_size < 16:
            raise ConfigError("tilted_image_size", expected=">= 16 pixels", got=repr(self.tilted_image_size))
        for name in ("max_edge_points", "max_candidates", "tilted_max_candidates", "tilted_max_edge_points",
                     "n_noise_samples", "max_grasps", "reach_batch", "reach_wanted", "reach_max", "reach_views_below",
                     "reach_regions"):
            if getattr(self, name) < 1:
                raise ConfigError(name, expected=">= 1", got=repr(getattr(self, name)))
        if not 0 <= self.min_grasps <= self.max_grasps:
            raise ConfigError("min_grasps", expected=f"in [0, max_grasps={self.max_grasps}]", got=repr(self.min_grasps))

    def image_params(self, *, tilted: bool = False) -> ImageSamplerParams:
        """The image stage's parameters (of a tilted view with ``tilted``)."""
        return ImageSamplerParams(friction_coef=self.friction_coef, edge_slope=self.edge_slope,
                                  max_edge_points=self.tilted_max_edge_points if tilted else self.max_edge_points,
                                  max_candidates=self.tilted_max_candidates if tilted else self.max_candidates,
                                  depth_fraction=self.depth_fraction, overhang_test=self.overhang_test,
                                  pad_columns=self.quality_params().pad_columns, hand_lifts=self.hand_lifts)

    def quality_params(self) -> QualityParams:
        """The mesh stage's parameters."""
        return QualityParams(friction_coef=self.friction_coef, n_samples=self.n_noise_samples,
                             sigma_translation=self.sigma_translation, sigma_rotation_deg=self.sigma_rotation_deg,
                             torque_length=self.torque_length, min_pad_contact=self.min_pad_contact,
                             min_pad_coverage=self.min_pad_coverage)


@dataclass(frozen=True, eq=False)
class SupportGraspResult:
    """The supportive grasp set and what it took to get it.

    Attributes:
        grasps: the selected grasps, each followed by its 180-degree turn (object frame), best first.
        view: the first view (the paper's top view unless ``top_view`` is off): depth image, mask, camera.
        views: every view used (the top view, the tilted views tilt by tilt, then the side views when
            ``extra_views`` were needed).
        candidates_uv: (N, 2, 2) pixel coordinates (u, v) of the two edge contacts of every sampled
            candidate of the top view (after merging duplicates).
        candidate_quality: (N,) their quality (0 where rejected).
        candidate_reason: (N,) int, 0 for candidates that reached the selection, else the index into
            :data:`REJECTIONS` of the check that rejected them.
        edges_uv: (E, 2) the top view's depth-edge pixels the pairs were drawn from.
        selected_view: (K,) index into ``views`` of each selected grasp (before doubling), best first.
        counts: survivors of the image steps (edge_pixels, pairs, antipodal, width, inside, merged),
            rejections per check (table, palm, fingers, pads, no_closure), image_ok, sampled (image
            survivors scored on the mesh), summed over the views; views, selected.
        timings: seconds per step (caster, render, image, pads, quality, select, total).
    """

    grasps: list[Grasp]
    view: TopView
    views: list[TopView]
    candidates_uv: FloatArray
    candidate_quality: FloatArray
    candidate_reason: np.ndarray
    edges_uv: FloatArray
    selected_view: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The top view's camera."""
        return self.view.intrinsics

    @property
    def selected_uv(self) -> FloatArray:
        """(K, 2, 2) pixel coordinates in the top view of the selected grasps' two contacts."""
        if not self.grasps:
            return np.zeros((0, 2, 2))
        contacts = np.stack([g.contacts_obj for g in self.grasps[::2]])
        T_cam_obj = invert(self.view.T_obj_cam)
        p_cam = contacts @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
        return self.view.cam_to_pixels(p_cam)


#: The 180-degree turn about the approach axis (:meth:`Grasp.turned`).
_TURN = np.diag([-1.0, -1.0, 1.0, 1.0])


def _frames(centre: FloatArray, x: FloatArray, z: FloatArray) -> FloatArray:
    """Grasp poses (N, 4, 4) from centres, closing axes and approach axes (N, 3)."""
    y = np.cross(z, x)
    T = np.zeros((len(centre), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, centre
    T[:, 3, 3] = 1.0
    return T


def sample_support_grasps(
    mesh: trimesh.Trimesh | MeshRayCaster,
    T_world_obj: object,
    *,
    rng: np.random.Generator,
    table_z: float | None = None,
    gripper: SupportGripper | None = None,
    config: SupportSamplerConfig | None = None,
    reference_world: object | None = None,
    reach: GraspReach | None = None,
    exclude_obj: object | None = None,
    exclude_radius: float = 0.025,
) -> SupportGraspResult:
    """Return the supportive grasp set Q of ``mesh`` lying at ``T_world_obj`` (paper V-B).

    Args:
        mesh: the (deformed) object mesh in the object frame, closed; or a :class:`MeshRayCaster`
            built on it (reuse one across poses of the same mesh to save its ~20 ms build).
        T_world_obj: (4, 4) the object's pose; the world's +z is up.
        rng: randomness of the edge subsample, candidate subsample and pose noise.
        table_z: world height of the support plane; default: the mesh's lowest point.
        gripper: the supportive hand; default: the default robot's (:meth:`SupportGripper.default`).
        config: sampler settings.
        reference_world: (3,) a world point the hand comes from, the supportive arm's shoulder
            (:attr:`regrasp.planning.feasibility.PlanningWorld.support_shoulder`): the tilted views
            (``view_tilts_deg`` x ``view_azimuths_deg``) look at the object from its side, so that their
            grasps approach from there. None: no tilted views (the paper's top view only).
        reach: the supportive arm's reachability test at ``T_world_obj``
            (:class:`regrasp.planning.support_reach.SupportReach`): candidates whose hand would hit the
            table or the robot in both turns are dropped before the mesh stage, the best scored ones are
            tested for an IK solution (``reach_batch`` at a time until ``reach_wanted`` pass, at most
            ``reach_max``), and the selection takes the reachable ones first (the others only to make up
            ``min_grasps``). Each grasp's ``info["reachable"]`` is then 1.0 (reached), 0.0 (tested, not
            reached) or -1.0 (not tested). None: no test (the paper's sampler).
        exclude_obj: (K, 4, 4) object-frame poses of supportive grasps that failed before (a retry): candidates
            whose centre lies within ``exclude_radius`` (m) of one are dropped before the reach test, so that
            the test goes on until grasps elsewhere are reached (``counts["excluded"]``). None: none.

    Raises:
        MeshError: the mesh is empty, not finite or not watertight.
        ShapeError, NonFiniteError, InvalidPoseError: a bad ``T_world_obj``.
        InputError: the object lies below the table plane.
        NoSupportGraspError: no candidate survived; the message says where they were lost and the
            error's ``result`` attribute holds the (empty) :class:`SupportGraspResult` for a picture.
    """
    return _sample(mesh, T_world_obj, rng=rng, table_z=table_z, gripper=gripper, config=config,
                   reference_world=reference_world, reach=reach, exclude_obj=exclude_obj, exclude_radius=exclude_radius,
                   rendered={})


#: A rendered view's key in :func:`_sample`'s ``rendered``: viewing direction, image size, camera height, margin.
_ViewKey = tuple[bytes, int, float, float]


def _sample(
    mesh: trimesh.Trimesh | MeshRayCaster,
    T_world_obj: object,
    *,
    rng: np.random.Generator,
    table_z: float | None,
    gripper: SupportGripper | None,
    config: SupportSamplerConfig | None,
    reference_world: object | None,
    reach: GraspReach | None,
    exclude_obj: object | None,
    exclude_radius: float,
    rendered: dict[_ViewKey, TopView],
) -> SupportGraspResult:
    """:func:`sample_support_grasps`; ``rendered``: the views rendered so far for this mesh, pose and table (the
    fallback pass looks along the same directions as the first: its images are the first pass's, drawn once)."""
    t0 = time.perf_counter()
    cfg = config if config is not None else SupportSamplerConfig()
    T_world_obj = check_pose("T_world_obj", T_world_obj)
    grip = gripper if gripper is not None else SupportGripper.default()
    timings: dict[str, float] = {}
    caster = mesh if isinstance(mesh, MeshRayCaster) else MeshRayCaster(mesh)
    t1 = time.perf_counter()
    timings["caster"] = t1 - t0
    if table_z is None:
        z_world = np.asarray(caster.mesh.vertices) @ T_world_obj[2, :3] + T_world_obj[2, 3]
        table_z = float(z_world.min())
    elif not np.isfinite(table_z):
        raise ConfigError("table_z", expected="a finite height", got=repr(table_z))
    up_obj = T_world_obj[2, :3].copy()  # the world's up axis in the object frame
    com = _centre_of_mass(caster.mesh)
    counts: dict[str, int] = {"excluded": 0}
    excluded = (np.zeros((0, 3)) if exclude_obj is None
                else check_array("exclude_obj", exclude_obj, ("K", 4, 4))[:, :3, 3])
    if not (np.isfinite(exclude_radius) and exclude_radius >= 0):
        raise ConfigError("exclude_radius", expected="a finite distance >= 0 m", got=repr(exclude_radius))

    def apart(v: _ViewScores) -> _ViewScores:
        """The group ``v`` with the candidates near an excluded grasp scored 0 (never tested nor selected)."""
        if not len(excluded) or not len(v.score):
            return v
        near = (np.linalg.norm(v.centre[:, None] - excluded[None], axis=2) < exclude_radius).any(axis=1)
        counts["excluded"] += int(np.count_nonzero(near & (v.score > 0)))
        return dataclasses.replace(v, score=np.where(near, 0.0, v.score))

    planned = _planned_views(caster, T_world_obj, cfg, reference_world,
                             cfg.view_tilts_deg if reach is None else cfg.reach_view_tilts_deg)
    n_planned = len(planned)
    scored: list[_ViewScores] = []
    views: list[TopView] = []
    k = 0
    while k < len(planned):
        direction, size, tilted = planned[k]
        tv = time.perf_counter()
        view = _render(rendered, caster, T_world_obj, float(table_z), direction, size, cfg)
        _add_time(timings, "render", time.perf_counter() - tv)
        views.append(view)
        scored.append(apart(_score_view(view, caster, grip, cfg, rng, up_obj=up_obj, centre_of_mass=com,
                                        counts=counts, timings=timings, tilted=tilted, reach=reach)))
        if k == n_planned - 1 and cfg.extra_views > 0 and reach is None:
            # The fallback side views only when the planned views yield too few separated grasps: each
            # costs as much as a planned view.
            so_far = np.concatenate([v.score for v in scored])
            centres = np.concatenate([v.centre for v in scored])
            n_sel = len(select_greedy(so_far, horizontal_coordinates(centres, up_obj),
                                      min_separation=cfg.min_separation, min_count=cfg.min_grasps,
                                      max_count=cfg.max_grasps, threshold=cfg.quality_threshold))
            if n_sel < cfg.extra_views_below:
                planned += [(view_direction(360.0 * i / cfg.extra_views, cfg.side_elevation_deg), cfg.image_size,
                             False) for i in range(cfg.extra_views)]
        k += 1
    counts["views"] = len(views)
    ts = time.perf_counter()
    T_all = np.concatenate([v.T for v in scored])
    score = np.concatenate([v.score for v in scored])
    source = np.concatenate([np.full(len(v.score), i) for i, v in enumerate(scored)]).astype(np.int64)
    origin = source.copy()  # the view each candidate came from (a tilted variant: its base's)
    coords = horizontal_coordinates(T_all[:, :3, 3], up_obj)
    # Reachability of each candidate and of its turn: 1 reached, 0 tested and not reached, -1 not tested.
    reached = np.full((len(score), 2), -1, dtype=np.int64)
    if reach is not None:
        tr = time.perf_counter()
        groups = source if cfg.separate_views else None
        reached = _reach_test(reach, T_world_obj, T_all, score, coords, groups, cfg, rng)
        n_found = int(np.count_nonzero(reached.max(axis=1) > 0))

        def enough() -> bool:
            """reach_wanted candidates reached, in reach_regions places."""
            return n_found >= cfg.reach_wanted and _regions(T_all[reached.max(axis=1) > 0, :3, 3],
                                                            cfg.reach_region_radius) >= cfg.reach_regions

        def add_group(v: _ViewScores, from_view: np.ndarray) -> int:
            """Append a group of candidates, test it and return how many of it were reached."""
            nonlocal T_all, score, source, origin, coords, reached
            have = T_all[reached.max(axis=1) > 0, :3, 3]
            n0 = len(score)
            scored.append(v)
            origin = np.concatenate([origin, from_view])
            T_all = np.concatenate([T_all, v.T])
            score = np.concatenate([score, v.score])
            source = np.concatenate([source, np.full(len(v.score), len(scored) - 1)])
            coords = np.concatenate([coords, horizontal_coordinates(v.T[:, :3, 3], up_obj)])
            more = _reach_test(reach, T_world_obj, v.T, v.score, coords[n0:], None, cfg, rng, have=have)
            reached = np.concatenate([reached, more])
            return int(np.count_nonzero(more.max(axis=1) > 0))

        steeper = tuple(t for t in cfg.view_tilts_deg if t not in cfg.reach_view_tilts_deg)
        if n_found < cfg.reach_views_below and steeper and reference_world is not None:
            # Too few reachable: the steeper tilted views too (a watering can lying as the protocol puts it,
            # its spout up, is reached from the side), one view at a time until enough are reached.
            for direction, size, tilted in _planned_views(caster, T_world_obj, dataclasses.replace(cfg, top_view=False),
                                                          reference_world, steeper):
                tv = time.perf_counter()
                view = _render(rendered, caster, T_world_obj, float(table_z), direction, size, cfg)
                _add_time(timings, "render", time.perf_counter() - tv)
                views.append(view)
                v = apart(_score_view(view, caster, grip, cfg, rng, up_obj=up_obj, centre_of_mass=com, counts=counts,
                                      timings=timings, tilted=tilted, reach=reach))
                n_found += add_group(v, np.full(len(v.score), len(views) - 1))
                if n_found >= cfg.reach_views_below:
                    break
            counts["views"] = len(views)
        if not enough() and cfg.variant_tilts_deg:
            # Still too few: the best tested candidates tilted about their closing axes (same contacts,
            # width and quality, another approach), each tilt a group of its own.
            base = np.flatnonzero((reached[:, 0] >= 0) & (reached.max(axis=1) <= 0))
            base = base[np.argsort(-score[base], kind="stable")][: cfg.variant_bases]
            parts = _tilted_variants(caster, grip, cfg, scored, source, origin, base)
            counts["variants"] = sum(len(v.score) for v, _ in parts)
            for v, b in parts:
                n_found += add_group(v, b)
                if enough():
                    break
        timings["reach"] = time.perf_counter() - tr
        counts["reach_tested"] = int(np.count_nonzero(reached[:, 0] >= 0))
        counts["reachable"] = int(np.count_nonzero(reached.max(axis=1) > 0))
        counts["reach_regions"] = _regions(T_all[reached.max(axis=1) > 0, :3, 3], cfg.reach_region_radius)
    local = np.concatenate([np.arange(len(v.score)) for v in scored]).astype(np.int64)
    priority = (reached.max(axis=1) > 0).astype(np.int64)
    chosen_idx = select_greedy(score, coords, min_separation=cfg.min_separation, min_count=cfg.min_grasps,
                               max_count=cfg.max_grasps, threshold=cfg.quality_threshold,
                               groups=source if cfg.separate_views else None, priority=priority)
    if cfg.separate_views and cfg.min_grasps_per_view > 0 and len(scored) > 1:
        chosen_idx = _at_least_per_view(chosen_idx, score, coords, source, cfg,
                                        None if reach is None else priority > 0)
    chosen = [scored[source[c]].grasp(local[c], grip) for c in chosen_idx]
    grasps = double_by_turning(chosen)
    if reach is not None:
        for k, c in enumerate(chosen_idx):
            grasps[2 * k].info["reachable"] = float(reached[c, 0])
            grasps[2 * k + 1].info["reachable"] = float(reached[c, 1])
    top = scored[0]
    counts["selected"] = len(chosen)
    timings["select"] = time.perf_counter() - ts
    timings["total"] = time.perf_counter() - t0
    result = SupportGraspResult(grasps=grasps, view=views[0], views=views, candidates_uv=top.candidates_uv,
                                candidate_quality=top.candidate_quality, candidate_reason=top.candidate_reason,
                                edges_uv=top.edges_uv, selected_view=origin[chosen_idx], counts=counts,
                                timings=timings)
    first = _useful_reached(result, reach, T_world_obj, cfg) if reach is not None else 0
    if reach is not None and cfg.fallback_hand_lifts and not cfg.hand_lifts and first < cfg.fallback_below:
        # (Almost) nothing reached apart from the functional grasp: once more with the hands lifted off the table
        # (a low, flat body), the reach's larger IK budget (its fallback()), thin parts and fragile closures allowed
        # (min_part_width, min_closure_rate: the last resort) and new draws, taken only when that reaches more, so
        # that every scene reaching fallback_below candidates keeps exactly its first set.
        more = getattr(reach, "fallback", None)
        try:
            lifted: SupportGraspResult | None = _sample(
                caster, T_world_obj, rng=_independent(rng), table_z=table_z, gripper=grip,
                config=dataclasses.replace(cfg, hand_lifts=cfg.fallback_hand_lifts, min_part_width=0.0,
                                           min_closure_rate=0.0), reference_world=reference_world,
                reach=more() if more is not None else reach, exclude_obj=exclude_obj, exclude_radius=exclude_radius,
                rendered=rendered)
        except NoSupportGraspError:
            lifted = None
        counts["fallback"] = 0
        if lifted is not None and _useful_reached(lifted, reach, T_world_obj, cfg) > first:
            lifted.counts["fallback"] = 1
            lifted.timings["first_pass"] = timings["total"]
            result = lifted
        result.timings["total"] = time.perf_counter() - t0
        grasps = result.grasps
    if not grasps and reach is None and (cfg.min_part_width > 0.0 or cfg.min_closure_rate > 0.0):
        # Without a reach test there is no fallback pass: thin parts and fragile closures, the last resort, here.
        return _sample(caster, T_world_obj, rng=rng, table_z=table_z, gripper=grip,
                       config=dataclasses.replace(cfg, min_part_width=0.0, min_closure_rate=0.0),
                       reference_world=reference_world, reach=None, exclude_obj=exclude_obj,
                       exclude_radius=exclude_radius, rendered=rendered)
    if not grasps:
        steps = ", ".join(f"{k} {v}" for k, v in counts.items())
        err = NoSupportGraspError(SAMPLING, expected="at least one grasp in force closure",
                                  got=f"none survived ({steps})",
                                  hint="check the gripper's opening against the object's size and pose")
        err.result = result  # type: ignore[attr-defined]  # diagnostics for a picture of what went wrong
        raise err
    return result


def _render(rendered: dict[_ViewKey, TopView], caster: MeshRayCaster, T_world_obj: FloatArray, table_z: float,
            direction: FloatArray, size: int, cfg: SupportSamplerConfig) -> TopView:
    """The view along ``direction`` (:func:`render_view`), from ``rendered`` when it was drawn before (the caller
    keeps one ``rendered`` per mesh, pose and table height)."""
    key = (np.asarray(direction, dtype=np.float64).tobytes(), int(size), float(cfg.camera_height),
           float(cfg.fov_margin))
    if key not in rendered:
        rendered[key] = render_view(caster, T_world_obj, table_z=table_z, direction=direction, image_size=size,
                                    camera_height=cfg.camera_height, fov_margin=cfg.fov_margin)
    return rendered[key]


def _independent(rng: np.random.Generator) -> np.random.Generator:
    """A generator of its own, derived from ``rng`` without drawing from it: the caller's later draws (the
    handover search's, the next scene's) are the same whether or not the fallback ran."""
    jumped = getattr(rng.bit_generator, "jumped", None)
    return np.random.Generator(jumped()) if jumped is not None else rng.spawn(1)[0]


def _useful_reached(result: SupportGraspResult, reach: GraspReach, T_world_obj: FloatArray,
                    cfg: SupportSamplerConfig) -> int:
    """Return how many selected grasps of ``result`` the arm reached at ``cfg.functional_separation`` or more from
    the reach's functional grasp (``T_world_functional`` in the object frame; all reached ones without it)."""
    T_wf = getattr(reach, "T_world_functional", None)
    n = 0
    for g in result.grasps:
        if g.info.get("reachable", -1.0) <= 0:
            continue
        if T_wf is not None:
            p = T_world_obj[:3, :3] @ g.T_obj_grasp[:3, 3] + T_world_obj[:3, 3]
            if float(np.linalg.norm(p - np.asarray(T_wf)[:3, 3])) < cfg.functional_separation:
                continue
        n += 1
    return n


def _at_least_per_view(chosen: np.ndarray, score: FloatArray, coords: FloatArray, source: np.ndarray,
                       cfg: SupportSamplerConfig, allowed: np.ndarray | None = None) -> np.ndarray:
    """Extend the selection ``chosen`` so that every view keeps its ``min_grasps_per_view`` best separated grasps.

    The threshold stop of the whole set would otherwise leave the views of lower quality (the tilted
    ones, whose grasps the supportive arm can reach) with none. Within one view the greedy order is that
    of the whole set's selection (separation per view), so its choice there is a prefix of this one.
    ``allowed``: (N,) bool, the candidates that may be added (the reachable ones, when the arm was asked,
    which then come first in the result); None: all.
    """
    extra: list[np.ndarray] = [chosen]
    for v in np.unique(source):
        idx = np.flatnonzero((source == v) & (True if allowed is None else allowed))
        have = int(np.count_nonzero(source[chosen] == v))
        want = max(have, cfg.min_grasps_per_view)
        if want > have:
            sel = select_greedy(score[idx], coords[idx], min_separation=cfg.min_separation, min_count=want,
                                max_count=want, threshold=cfg.quality_threshold)
            extra.append(idx[sel[have:]])
    out = np.concatenate(extra).astype(np.int64)
    first = np.zeros(len(out)) if allowed is None else allowed[out].astype(np.float64)
    return out[np.lexsort((-score[out], -first))]


def _regions(centres: FloatArray, radius: float) -> int:
    """Return how many of the points ``centres`` (N, 3) lie ``radius`` or more from every one counted before them."""
    kept: list[FloatArray] = []
    for c in centres:
        if all(float(np.linalg.norm(c - k)) >= radius for k in kept):
            kept.append(c)
    return len(kept)


def _reach_test(reach: GraspReach, T_world_obj: FloatArray, T_obj: FloatArray, score: FloatArray,
                coords: FloatArray, groups: np.ndarray | None, cfg: SupportSamplerConfig,
                rng: np.random.Generator, *, have: FloatArray | None = None) -> np.ndarray:
    """Return (N, 2) int: whether the arm reaches each candidate (column 0) and its turn (column 1).

    1 reached, 0 not, -1 not tested. The candidates the selection could take (positive score, separated
    as it separates them) are tested best first, ``reach_batch`` at a time (both turns in one IK batch),
    until ``reach_wanted`` are reached (either turn) in ``reach_regions`` places ``reach_region_radius``
    apart, counting ``have`` ((K, 3) centres, object frame, of candidates reached before), or ``reach_max``
    were tested: the near-duplicates of a tested candidate would only be skipped by the selection.
    """
    out = np.full((len(score), 2), -1, dtype=np.int64)
    order = select_greedy(score, coords, min_separation=cfg.min_separation, min_count=cfg.reach_max,
                          max_count=cfg.reach_max, threshold=0.0, groups=groups)
    before = np.zeros((0, 3)) if have is None else np.asarray(have, dtype=np.float64).reshape(-1, 3)
    centres: list[FloatArray] = [before]
    for b0 in range(0, len(order), cfg.reach_batch):
        idx = order[b0: b0 + cfg.reach_batch]
        Tw = T_world_obj @ T_obj[idx]
        ok = np.asarray(reach.reachable(np.concatenate([Tw, Tw @ _TURN]), rng=rng), dtype=bool)
        out[idx, 0], out[idx, 1] = ok[: len(idx)], ok[len(idx):]
        centres.append(T_obj[idx[ok[: len(idx)] | ok[len(idx):]], :3, 3])
        found = np.concatenate(centres)
        if len(found) >= cfg.reach_wanted and _regions(found, cfg.reach_region_radius) >= cfg.reach_regions:
            break
    return out


def _tilted_variants(caster: MeshRayCaster, grip: SupportGripper, cfg: SupportSamplerConfig,
                     scored: list[_ViewScores], source: np.ndarray, origin: np.ndarray,
                     base: np.ndarray) -> list[tuple[_ViewScores, np.ndarray]]:
    """Return, per tilt of ``cfg.variant_tilts_deg``, the candidates ``base`` (indices into the concatenated
    groups of ``scored``) turned about their closing (x) axes through the grasp centre, with the view each
    variant's base came from (``origin`` of the base, for ``selected_view``).

    The turn keeps both contacts, the width and the contact normals, so an antipodal grasp stays antipodal
    and keeps its quality; only the approach (and with it palm and arm) swings. Variants whose palm face
    would lie inside the mesh, or whose finger pads fail the pad test (the paired fingers' row swings
    too), are dropped.
    """
    if not len(base):
        return []
    offsets = np.cumsum([0] + [len(v.score) for v in scored])
    group = source[base]
    local = base - offsets[group]
    T = np.stack([scored[g].T[i] for g, i in zip(group, local)])
    width = np.array([scored[g].width[i] for g, i in zip(group, local)])
    score = np.array([scored[g].score[i] for g, i in zip(group, local)])
    contacts = np.stack([scored[g].contacts[i] for g, i in zip(group, local)])
    keys = set.intersection(*(set(scored[g].info) for g in np.unique(group)))
    info = {k: np.array([scored[g].info[k][i] for g, i in zip(group, local)]) for k in keys}
    palm = np.array([[0.0, 0.0], [0.5, 0.5], [0.5, -0.5], [-0.5, 0.5], [-0.5, -0.5]]) * np.asarray(grip.palm_size)
    empty = np.zeros(0)
    out: list[tuple[_ViewScores, np.ndarray]] = []
    for t in np.radians(cfg.variant_tilts_deg):
        c, s_ = np.cos(t), np.sin(t)
        Tv = T @ np.array([[1.0, 0.0, 0.0, 0.0], [0.0, c, -s_, 0.0], [0.0, s_, c, 0.0], [0.0, 0.0, 0.0, 1.0]])
        x, y, z, o = Tv[:, :3, 0], Tv[:, :3, 1], Tv[:, :3, 2], Tv[:, :3, 3]
        pts = (o - grip.palm_offset * z)[:, None] + palm[None, :, :1] * x[:, None] + palm[None, :, 1:] * y[:, None]
        # Inside a closed mesh: the first surface a ray meets faces away from the point.
        d = np.broadcast_to(np.array([0.2672612419124244, 0.5345224838248488, 0.8017837257372732]),
                            (pts.shape[0] * pts.shape[1], 3))
        hits = caster.cast(pts.reshape(-1, 3), d)
        inside = (hits.hit & (hits.normal @ d[0] > 0.0)).reshape(len(Tv), -1).any(axis=1)
        keep = np.flatnonzero(~inside)
        if len(keep):
            keep = keep[pad_contact(caster, Tv[keep], width[keep], grip, cfg.quality_params(),
                                     failed_detail=False).ok]
        if not len(keep):
            continue
        vinfo = {k: v[keep] for k, v in info.items()}
        vinfo["approach_tilt_deg"] = np.full(len(keep), float(np.degrees(t)))
        out.append((_ViewScores(Tv[keep], width[keep], score[keep], contacts[keep], vinfo, np.zeros((0, 2, 2)), empty,
                                np.zeros(0, dtype=np.int64), np.zeros((0, 2))), origin[base[keep]]))
    return out


def _planned_views(caster: MeshRayCaster, T_world_obj: FloatArray, cfg: SupportSamplerConfig,
                   reference_world: object | None, tilts: tuple[float, ...]) -> list[tuple[FloatArray, int, bool]]:
    """Return the viewing directions (world), image sizes and tilted flags of the views to sample, in order."""
    planned: list[tuple[FloatArray, int, bool]] = []
    if cfg.top_view:
        planned.append((np.array([0.0, 0.0, -1.0]), cfg.image_size, False))
    if reference_world is not None and tilts and cfg.view_azimuths_deg:
        ref = check_array("reference_world", reference_world, (3,))
        verts = np.asarray(caster.mesh.vertices) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
        toward = ref[:2] - 0.5 * (verts.min(axis=0) + verts.max(axis=0))[:2]
        azimuth = float(np.degrees(np.arctan2(toward[1], toward[0])))
        planned += [(view_direction(azimuth + offset, 90.0 - tilt), cfg.tilted_image_size, True)
                    for tilt in tilts for offset in cfg.view_azimuths_deg]
    if not planned:
        raise ConfigError("supportive grasp views", expected="the top view or a reference point for tilted views",
                          got="top_view=False and no reference_world")
    return planned


def _add_time(timings: dict[str, float], key: str, dt: float) -> None:
    timings[key] = timings.get(key, 0.0) + dt


@dataclass(frozen=True, eq=False)
class _ViewScores:
    """Scored grasps of one view (M of them) and the view's per-candidate diagnostics."""

    T: FloatArray  # (M, 4, 4) grasp poses, object frame
    width: FloatArray
    score: FloatArray
    contacts: FloatArray  # (M, 2, 3)
    info: dict[str, FloatArray]
    candidates_uv: FloatArray
    candidate_quality: FloatArray
    candidate_reason: np.ndarray
    edges_uv: FloatArray

    @property
    def centre(self) -> FloatArray:
        return self.T[:, :3, 3]

    def grasp(self, i: int, gripper: SupportGripper) -> Grasp:
        info = {k: float(v[i]) for k, v in self.info.items()}
        info["preshape_width"] = float(gripper.preshape_opening(self.width[i]))
        return Grasp(self.T[i], width=float(self.width[i]), quality=float(self.score[i]),
                     contacts_obj=self.contacts[i], info=info)


def _score_view(
    view: TopView,
    caster: MeshRayCaster,
    grip: SupportGripper,
    cfg: SupportSamplerConfig,
    rng: np.random.Generator,
    *,
    up_obj: FloatArray,
    centre_of_mass: FloatArray,
    counts: dict[str, int],
    timings: dict[str, float],
    tilted: bool = False,
    reach: GraspReach | None = None,
) -> _ViewScores:
    """Image stage, pad test and quality of one view; adds to ``counts`` and ``timings``."""
    t = time.perf_counter()
    hand_clear = None
    if reach is not None:
        T_cam = view.T_world_cam

        def hand_clear(centre_cam: FloatArray, axis_cam: FloatArray) -> np.ndarray:
            """Either turn of the grasp free (the set holds both): approach along the camera's z."""
            Tw = _frames(centre_cam @ T_cam[:3, :3].T + T_cam[:3, 3], axis_cam @ T_cam[:3, :3].T,
                         np.broadcast_to(T_cam[:3, 2], centre_cam.shape))
            # With functional_hand_test, clear of the functional hand too, before the random subset of the mesh
            # stage is drawn: a grasp whose hand overlaps it can never be handed over (a mug's body by its handle).
            test = reach.hand_free if cfg.functional_hand_test else reach.hand_clear
            ok = np.asarray(test(Tw), dtype=bool).copy()
            # The turn is asked only where the grasp itself fails: the test is per pose, so the verdict is the same.
            fail = np.flatnonzero(~ok)
            if len(fail):
                ok[fail] = np.asarray(test(Tw[fail] @ _TURN), dtype=bool)
            return ok

    # The image stage pairs edges only at widths the mesh stage may keep, so that its random subset is drawn from them.
    lo, hi = _width_range(grip, cfg)
    grip_image = grip if (lo, hi) == (grip.min_width, grip.max_width) else dataclasses.replace(
        grip, min_width=lo, max_width=hi)
    cands = sample_image_candidates(view, grip_image, cfg.image_params(tilted=tilted), rng, caster=caster,
                                    hand_clear=hand_clear)
    for key, value in {**cands.counts, "pads": 0, "slid": 0, "no_closure": 0}.items():  # "hand" among the image's
        counts[key] = counts.get(key, 0) + value
    _add_time(timings, "image", time.perf_counter() - t)
    R_obj_cam, p_obj_cam = view.T_obj_cam[:3, :3], view.T_obj_cam[:3, 3]
    quality_all = np.zeros(len(cands))
    reason = cands.reason.copy()
    todo = np.flatnonzero(reason == 0)
    empty = np.zeros(0)
    out = _ViewScores(np.zeros((0, 4, 4)), empty, empty, np.zeros((0, 2, 3)), {}, cands.uv, quality_all, reason,
                      cands.edges_uv)
    if len(todo) == 0:
        return out
    t = time.perf_counter()
    centre = cands.centre_cam[todo] @ R_obj_cam.T + p_obj_cam
    x = cands.axis_cam[todo] @ R_obj_cam.T
    z = np.broadcast_to(R_obj_cam[:, 2], x.shape)
    step = cfg.pad_slide_step
    shifts = np.array([sign * step * (i + 1) for i in range(cfg.pad_slide_steps) for sign in (1.0, -1.0)])
    # Only the candidates that pass are scored: the pad values of the others are not needed.
    _, shift, pads = slide_to_pads(caster, _frames(centre, x, z), cands.width[todo], grip, cfg.quality_params(),
                                   shifts, failed_detail=False)
    reason[todo[~pads.ok]] = REJECTIONS.index("pads")
    counts["pads"] += int((~pads.ok).sum())
    counts["slid"] = counts.get("slid", 0) + int((pads.ok & (shift != 0.0)).sum())
    _add_time(timings, "pads", time.perf_counter() - t)
    t = time.perf_counter()
    keep = np.flatnonzero(pads.ok)
    contacts = pads.contacts[keep]
    # Recentre on the mesh contacts: the fingers meet the mesh, not the image's edge pixels.
    centre_k = contacts.mean(axis=1)
    width_k = np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=1)
    T_k = _frames(centre_k, x[keep], z[keep])
    fits = (width_k >= lo) & (width_k <= hi)
    q = robust_quality(caster, T_k, width_k, grip, cfg.quality_params(), centre_of_mass=centre_of_mass,
                       up_obj=up_obj, rng=rng)
    # Robust, not nominal, force closure (Dex-Net's label): a grasp that holds only where it was sampled is dropped
    # here, so that the reach test goes on to grasps that hold (it stops once reach_wanted are reached).
    score = np.where(fits & (q.force_closure_rate >= cfg.min_closure_rate), q.quality, 0.0)
    quality_all[todo[keep]] = score
    reason[todo[keep[score <= 0]]] = REJECTIONS.index("no_closure")
    counts["no_closure"] += int((score <= 0).sum())
    _add_time(timings, "quality", time.perf_counter() - t)
    info = {"robust_margin": q.robust_margin, "force_closure_rate": q.force_closure_rate,
            "torque_factor": q.torque_factor, "pad_contact": pads.fraction[keep], "pad_coverage": pads.coverage[keep]}
    return _ViewScores(T_k, width_k, score, contacts, info, cands.uv, quality_all, reason, cands.edges_uv)


def _width_range(grip: SupportGripper, cfg: SupportSamplerConfig) -> tuple[float, float]:
    """The widths (m) a supportive grasp may have: the gripper's range, and at least ``min_part_width``."""
    return max(grip.min_width, cfg.min_part_width), grip.max_width


def _centre_of_mass(mesh: trimesh.Trimesh) -> FloatArray:
    """Centre of mass of a closed mesh of uniform density (its centroid when the volume degenerates)."""
    if mesh.volume > 1e-12:
        return np.asarray(mesh.center_mass, dtype=np.float64)
    return np.asarray(mesh.centroid, dtype=np.float64)
