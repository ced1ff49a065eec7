"""The public API: a name that disappears from a package breaks its users, so it breaks this test."""

from __future__ import annotations

import importlib

import pytest

PUBLIC = {
    "regrasp.errors": ["RegraspError", "InputError", "ShapeError", "NonFiniteError", "TooFewPointsError",
                       "InvalidPoseError", "UnknownNameError", "MeshError", "AnnotationError", "ArtifactError",
                       "RobotDescriptionError", "PlanningError", "NoSupportGraspError", "NoFeasibleHandoverError",
                       "PerceptionError", "NoDetectionError", "OptionalDependencyError", "NoPathError",
                       "ExecutionError"],
    "regrasp.typing": ["check_array", "check_points", "FloatArray", "Pose"],
    "regrasp.config": ["option", "add_config_arguments", "config_from_namespace"],
    "regrasp.geometry": ["make_pose", "invert", "compose", "interpolate", "transform_points", "pose_error",
                         "pose_from_pos_quat", "pose_to_pos_quat", "check_pose", "random_rotations",
                         "average_quaternions", "depth_to_points", "voxel_downsample", "estimate_normals",
                         "crop_box", "remove_statistical_outliers", "register", "register_multi",
                         "icp_point_to_point", "RegistrationTarget", "IcpResult"],
    "regrasp.geometry.camera": ["CameraIntrinsics"],
    "regrasp.objects": ["get_category", "CATEGORY_NAMES", "Category", "ObjectInstance", "HingedPart",
                        "load_instances", "save_instance", "load_mesh", "prepare_mesh", "load_user_category"],
    "regrasp.robot": ["RobotModel", "Hand", "RobotDescription", "load_description"],
    "regrasp.robot.kinematics": ["ArmKinematics"],
    "regrasp.robot.ik": ["solve_ik", "IkResult", "IkConfig"],
    "regrasp.robot.collision": ["CollisionModel", "DistanceField", "spheres_from_mujoco_geoms"],
    "regrasp.robot.cost": ["joint_limit_cost"],
    "regrasp.shape": ["cpd_nonrigid", "cpd_rigid", "DeformationField", "ShapeSpace", "ShapeFit", "register"],
    "regrasp.perception": ["RGBDFrame", "DepthNoiseConfig", "apply_depth_noise", "render_scene", "hough_vote",
                           "refine_in_hand", "Detector", "Detection", "ClassicalDetector", "RegraspNet", "train"],
    "regrasp.grasping": ["Grasp"],
    "regrasp.sim": ["MeshRenderer", "RenderMesh", "RenderFrame", "look_at"],
    "regrasp.sim.world": ["SimWorld", "SimConfig", "MoveResult"],
    "regrasp.planning.motion": ["plan_motion", "check_path", "HeldObject", "MotionConfig", "MotionPlan"],
    "regrasp.episode": ["TrialSpec", "TrialOutcome", "FAILURE_REASONS", "TABLE_II_STAGES"],
    "regrasp.episode.trial": ["run_trial", "EpisodeConfig"],
    "regrasp.episode.interface": ["RobotInterface"],
    "regrasp.episode.agent": ["RegraspAgent", "AgentConfig", "AgentFailure"],
    "regrasp.perception.consistency": ["view_consistency", "rank_consistent_poses"],
    "regrasp.perception.self_filter": ["SelfFilter"],
}


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_public_names_exist(module):
    mod = importlib.import_module(module)
    missing = [name for name in PUBLIC[module] if not hasattr(mod, name)]
    assert not missing, f"{module} lost {missing}"


@pytest.mark.parametrize("module", ["regrasp.geometry", "regrasp.objects", "regrasp.shape", "regrasp.perception"])
def test_all_lists_only_real_names(module):
    mod = importlib.import_module(module)
    assert all(hasattr(mod, name) for name in mod.__all__)
