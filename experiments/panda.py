"""Franka Panda joint trajectory from a finished run's plan.

    python -m experiments.panda run_dir=outputs/<task>/<planner>/<run>
    python -m experiments.panda run_dir=/tmp/demo synthetic=diagonal

Writes ``panda_trajectory.npz``, ``panda_trajectory.csv``, ``panda_summary.json`` and
``panda_joints.png`` into the run dir, or nothing when a waypoint is unreachable.
``experiments.run`` calls `run_panda` after a run when ``robot=panda``.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)


def _plain(cfg: Any) -> dict:
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return dict(cfg) if isinstance(cfg, Mapping) else {}


def robot_params(robot_cfg: Any):
    """Typed parameters from the ``robot`` config group (DictConfig or dict).

    Returns:
        (TablePose, GraspParams, IKParams, TrajectoryParams).
    """
    from kp_warp.robot import GraspParams, IKParams, TablePose, TrajectoryParams

    c = _plain(robot_cfg)
    table = dict(c.get("table", {}))
    if "centre_m" in table:
        table["centre_m"] = tuple(float(x) for x in table["centre_m"])
    grasp = dict(c.get("grasp", {}))
    if grasp.get("home_q") is not None:
        grasp["home_q"] = tuple(float(x) for x in grasp["home_q"])
    return (TablePose(**table), GraspParams(**grasp), IKParams(**c.get("ik", {})),
            TrajectoryParams(**c.get("trajectory", {})))


def run_panda(run_dir: Path, robot_cfg: Any, plan=None) -> dict:
    """Turn ``run_dir/plan.npz`` (or `plan`) into a verified Panda trajectory in `run_dir`.

    Args:
        run_dir: run directory; holds the plan and receives the outputs.
        robot_cfg: the ``robot`` config group (DictConfig or plain dict).
        plan: a `kp_warp.robot.Plan` to use instead of the run dir's plan file.

    Returns:
        The summary written to ``panda_summary.json`` (empty when ``enabled`` is false).

    Raises:
        UnreachableWaypointError: a waypoint out of reach (nothing is written).
        TrajectoryCheckError: a target missed (nothing is written).
    """
    from kp_warp.robot import load_plan, plan_to_trajectory, write_trajectory

    c = _plain(robot_cfg)
    if not c.get("enabled", True):
        return {}
    run_dir = Path(run_dir)
    if plan is None:
        plan = load_plan(run_dir / c.get("plan_file", "plan.npz"))
    table, grasp, ik, params = robot_params(c)
    traj = plan_to_trajectory(plan, table, grasp, ik, params)
    files = write_trajectory(run_dir, traj)
    summary = traj.summary()
    log.info("panda: %d waypoints, %.1f s, FK error %.2e m / %.2e rad, joint margin %.3f rad, "
             "largest step %.3f rad; wrote %s", summary["n_waypoints"], summary["duration_s"],
             summary["max_fk_position_error_m"], summary["max_fk_orientation_error_rad"],
             summary["min_joint_limit_margin_rad"], summary["max_joint_step_rad"],
             ", ".join(p.name for p in files.values()))
    return summary


@hydra.main(config_path="../conf", config_name="panda", version_base=None)
def _entry(cfg: DictConfig) -> None:
    plan = None
    if cfg.synthetic is not None:
        from kp_warp.robot.synthetic import synthetic_cloth_plan

        plan = synthetic_cloth_plan(str(cfg.synthetic))
    try:
        run_panda(Path(cfg.run_dir), cfg.robot, plan=plan)
    except (ValueError, FileNotFoundError) as e:
        log.error("%s", e)
        sys.exit(2)


if __name__ == "__main__":
    _entry()
