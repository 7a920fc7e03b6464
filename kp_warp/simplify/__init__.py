"""Goal-conditioned model simplification and key-particle extraction (paper Sec. III).

Stage: goal -> key particles. Needs no simulator.

Public API::

    from kp_warp.simplify import reduce_action_space, ReductionResult, load_goal_file, GoalSpec
"""

from kp_warp.simplify.extract import DEFAULT_GEODESIC_MIN_DIST, extract_key_particles
from kp_warp.simplify.goal_file import GoalSpec, load_goal_file, validate_goal
from kp_warp.simplify.reduce import CLOTH_THRESHOLD, ROPE_THRESHOLD, ReductionResult, error_curve, reduce_action_space

__all__ = [
    "CLOTH_THRESHOLD",
    "DEFAULT_GEODESIC_MIN_DIST",
    "GoalSpec",
    "ROPE_THRESHOLD",
    "ReductionResult",
    "error_curve",
    "extract_key_particles",
    "load_goal_file",
    "reduce_action_space",
    "validate_goal",
]
