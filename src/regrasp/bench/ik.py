"""``regrasp bench ik``: batched IK throughput and success on random reachable targets, against mink.

Targets are tip poses of uniformly random in-limit configurations (so every one is reachable), per arm
of the default robot. Our solver runs all targets in one batch (median of repeats after a warm-up
that also builds the arm's seed table); the peer, mink's differential IK (a QP per step, iterated to
convergence per target from the arm's home configuration, the other joints frozen by an equality
constraint), runs on the first ``peer_targets`` of the same targets. Success for both: 1 mm and 1 degree.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from regrasp.bench.common import median_time
from regrasp.config import option
from regrasp.errors import OptionalDependencyError
from regrasp.robot.ik import IkConfig, solve_ik
from regrasp.robot.kinematics import ArmKinematics

DESCRIPTION = "batched IK: solutions/s and success (1 mm / 1 deg) on random reachable targets, vs mink"


@dataclass(frozen=True)
class Config:
    """Options of the IK benchmark."""

    targets: int = option(2000, "Random reachable targets per arm.")
    repeats: int = option(3, "Timed repeats (median reported).")
    peer_targets: int = option(100, "Targets (a prefix of ours) given to the peer solver.")
    peer_max_iterations: int = option(300, "Differential-IK steps the peer may take per target.")
    seed: int = option(2026, "Random seed of the targets.")
    threads_note: str = option("numpy single-threaded kernels", "Free text stored with the results.", cli=False)


def _arms() -> tuple[str, Any, dict[str, tuple[ArmKinematics, np.ndarray]]]:
    """Return (robot label, MuJoCo model, {arm: (kinematics, home)}) of the default robot."""
    from regrasp.robot.model import RobotModel

    robot = RobotModel.default()
    out = {}
    for side, arm in robot.description.arms.items():
        kin = ArmKinematics.from_mujoco(robot.model, arm.joints, arm.ee_site, base_body=arm.base_body)
        out[side] = (kin, np.asarray(arm.home, dtype=np.float64))
    label = f"default robot ({Path(robot.description.mjcf_path).name})"
    return label, robot.model, out


def _peer_mink(model: Any, kin: ArmKinematics, home: np.ndarray, T_base_tip: np.ndarray,
               max_iterations: int) -> tuple[float, float, list[int]]:
    """Return (solutions/s, success rate, iterations per target) of mink on the targets."""
    try:
        import mink
    except ImportError:
        raise OptionalDependencyError("mink", expected="the peer solver installed",
                                      hint="pip install -e '.[bench]'") from None
    import mujoco

    joint_ids = [model.joint(n).id for n in kin.joint_names]
    arm_dofs = {int(model.jnt_dofadr[j]) for j in joint_ids}
    frozen = [d for d in range(model.nv) if d not in arm_dofs]
    qadr = [int(model.jnt_qposadr[j]) for j in joint_ids]
    configuration = mink.Configuration(model)
    task = mink.FrameTask(kin.tip_site, "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-6)
    constraints = [mink.DofFreezingTask(model, dof_indices=frozen)] if frozen else []
    limits = [mink.ConfigurationLimit(model)]
    dt = 1.0
    tol_pos, tol_rot = 1e-3, math.radians(1.0)
    successes, iterations = 0, []
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, kin.tip_site)
    t0 = time.perf_counter()
    for T in T_base_tip:
        q = model.qpos0.copy()
        q[qadr] = home
        configuration.update(q)
        T_world = kin.T_world_base @ T
        task.set_target(mink.SE3.from_matrix(T_world))
        ok = False
        steps = 0
        while steps < max_iterations:
            steps += 1
            vel = mink.solve_ik(configuration, [task], dt, "daqp", damping=1e-6, limits=limits,
                                constraints=constraints)
            configuration.integrate_inplace(vel, dt)
            pos = configuration.data.site_xpos[site]
            R = configuration.data.site_xmat[site].reshape(3, 3)
            pos_err = float(np.linalg.norm(pos - T_world[:3, 3]))
            cos = (np.trace(R @ T_world[:3, :3].T) - 1.0) / 2.0
            rot_err = math.acos(max(-1.0, min(1.0, cos)))
            if pos_err <= tol_pos and rot_err <= tol_rot:
                ok = True
                break
        successes += ok
        iterations.append(steps)
    elapsed = time.perf_counter() - t0
    return len(T_base_tip) / elapsed, successes / len(T_base_tip), iterations


def _solve(kin: ArmKinematics, T: np.ndarray, ik_config: IkConfig) -> Any:
    return solve_ik(kin, T, rng=np.random.default_rng(100), config=ik_config)


def run(config: Config) -> dict[str, Any]:
    """Run the benchmark and return its JSON-able result (top-level keys: the worst arm)."""
    label, model, arms = _arms()
    ik_config = IkConfig()
    per_arm: dict[str, Any] = {}
    for side, (kin, home) in arms.items():
        rng = np.random.default_rng(config.seed)
        T = kin.forward(kin.random_configurations(config.targets, rng))
        solve_ik(kin, T[:50], rng=np.random.default_rng(1), config=ik_config)  # warm-up, seed table
        elapsed, result = median_time(functools.partial(_solve, kin, T, ik_config), repeats=config.repeats, warmup=0)
        peer = T[: config.peer_targets]
        peer_rate, peer_success, peer_iters = _peer_mink(model, kin, home, peer, config.peer_max_iterations)
        ours_on_peer = solve_ik(kin, peer, rng=np.random.default_rng(7), config=ik_config)
        per_arm[side] = {
            "solutions_per_s": config.targets / elapsed,
            "success_rate": float(np.mean(result.success)),
            "pos_err_p99_m": float(np.percentile(result.pos_err, 99)),
            "rot_err_p99_rad": float(np.percentile(result.rot_err, 99)),
            "batch_time_s": elapsed,
            "peer_solutions_per_s": peer_rate,
            "peer_success_rate": peer_success,
            "peer_median_iterations": float(np.median(peer_iters)),
            "success_rate_on_peer_targets": float(np.mean(ours_on_peer.success)),
            "speedup_vs_peer": (config.targets / elapsed) / peer_rate,
        }
    worst = min(per_arm, key=lambda s: per_arm[s]["solutions_per_s"])
    top = per_arm[worst]
    return {
        "robot": label,
        "solutions_per_s": min(a["solutions_per_s"] for a in per_arm.values()),
        "success_rate": min(a["success_rate"] for a in per_arm.values()),
        "peer_solutions_per_s": top["peer_solutions_per_s"],
        "peer_success_rate": min(a["peer_success_rate"] for a in per_arm.values()),
        "peer": "mink differential IK (FrameTask on the tip site, daqp QP, other dofs frozen), from home",
        "speedup_vs_peer": min(a["speedup_vs_peer"] for a in per_arm.values()),
        "targets_per_arm": config.targets,
        "peer_targets_per_arm": config.peer_targets,
        "per_arm": per_arm,
        "ik_config": asdict(ik_config),
        "note": "top-level figures are the worst arm's; timings on a shared 2-core machine",
    }
