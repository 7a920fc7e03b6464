"""What every planner returns, and how it reports progress."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass
class PlanResult:
    """A plan for one subgoal.

    Attributes:
        actions: (T, 4) normalised actions (Eq. 1) over ``candidates``.
        candidates: (K,) particles the pick value chooses among.
        cost: planner cost of the plan, metres.
        cost_history: best cost after each iteration (one entry for scripted plans).
        iteration_seconds: wall time of each iteration.
        rollouts: rollouts simulated.
        steps: actions to execute (best-step mode may stop early), <= T.
    """

    actions: np.ndarray
    candidates: np.ndarray
    cost: float
    cost_history: list = field(default_factory=list)
    iteration_seconds: list = field(default_factory=list)
    rollouts: int = 0
    steps: int | None = None
    extra: dict = field(default_factory=dict)


ProgressFn = Callable[[int, float], None]
"""Called after each iteration with (iteration, best cost so far)."""
