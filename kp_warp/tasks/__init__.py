"""Tasks: start states, goals and metrics of the six tasks (paper Sec. IV-B)."""

from kp_warp.tasks.tasks import TASK_NAMES, Subgoal, Task, diagonal_fold_scoring, make_custom_task, make_task

__all__ = ["TASK_NAMES", "Subgoal", "Task", "diagonal_fold_scoring", "make_custom_task", "make_task"]
