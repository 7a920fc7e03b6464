"""Shared fixtures."""

import pytest


def coarse_task_like(task, dim: int, settle_steps: int = 5):
    """``task`` (a named cloth task) on a ``dim`` x ``dim`` cloth of the same physical size."""
    from kp_warp.tasks import make_task

    return make_task(task.name, dim=dim, horizon=task.horizon, action_repeat=task.action_repeat,
                     settle_steps=settle_steps, side=task.object_size_m, device=task.model.device)


@pytest.fixture
def same_size_coarse_task():
    """:func:`coarse_task_like` as a fixture."""
    return coarse_task_like
