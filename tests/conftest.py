"""Shared fixtures."""

import pytest


def coarse_task_like(task, dim: int, settle_steps: int = 5):
    """``task`` (a named cloth task) on a ``dim`` x ``dim`` cloth of the same physical size."""
    from kp_warp.pipeline import make_coarse_task

    return make_coarse_task(task, dim, settle_steps=settle_steps)


@pytest.fixture
def same_size_coarse_task():
    """:func:`coarse_task_like` as a fixture."""
    return coarse_task_like
