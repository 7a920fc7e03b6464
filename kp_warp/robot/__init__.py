"""Franka Panda joint trajectories from executed plans (the last stage of the pipeline).

Importing this package is cheap: torch, pytorch-kinematics and matplotlib are imported
inside the functions that use them.
"""

from kp_warp.robot.ik import IKParams, UnreachableWaypointError
from kp_warp.robot.panda import Q_MAX, Q_MIN, QD_MAX, QDD_MAX, Q_READY, load_panda_chain
from kp_warp.robot.trajectory import (PandaTrajectory, TrajectoryCheckError,
                                      TrajectoryParams, plan_to_trajectory,
                                      write_trajectory)
from kp_warp.robot.waypoints import GraspParams, Plan, SimToRobot, TablePose, load_plan

__all__ = [
    "GraspParams", "IKParams", "PandaTrajectory", "Plan", "QDD_MAX", "QD_MAX", "Q_MAX",
    "Q_MIN", "Q_READY", "SimToRobot", "TablePose", "TrajectoryCheckError",
    "TrajectoryParams", "UnreachableWaypointError", "load_panda_chain", "load_plan",
    "plan_to_trajectory", "write_trajectory",
]
