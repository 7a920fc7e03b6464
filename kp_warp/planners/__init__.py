"""Planners over the batched simulator: CEM (Simple / Original / Random) and scripted."""

from kp_warp.planners.base import PlanResult
from kp_warp.planners.cem import CEMConfig, cem_plan
from kp_warp.planners.scripted import scripted_actions, scripted_plan

__all__ = ["CEMConfig", "PlanResult", "cem_plan", "scripted_actions", "scripted_plan"]
