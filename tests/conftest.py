"""Shared fixtures."""

import inspect

import pytest


def coarse_task_like(task, dim: int, settle_steps: int = 5):
    """``task`` (a named cloth task) on a ``dim`` x ``dim`` cloth of the same physical size.

    Where ``make_task`` keeps a cloth's size at any ``dim`` (it takes ``side``), that is
    all this is. Before that, ``make_task(dim=...)`` kept the spacing instead (a smaller
    cloth), so the same-size cloth is assembled here from the same parts make_task uses:
    ``build_cloth`` at spacing side / (dim - 1), the goals at that spacing, settled by
    the task's own solver. Delete that branch once make_task takes ``side``.
    """
    from kp_warp.tasks import make_task

    if "side" in inspect.signature(make_task).parameters:
        return make_task(task.name, dim=dim, horizon=task.horizon, action_repeat=task.action_repeat,
                         settle_steps=settle_steps, side=task.object_size_m, device=task.model.device)
    from kp_warp.sim.model import build_cloth
    from kp_warp.tasks import goals as G
    from kp_warp.tasks import tasks as T
    from kp_warp.tasks.metrics import FoldDistance

    spacing = task.object_size_m / (dim - 1)
    model = build_cloth(dim, dim, spacing, device=task.model.device)
    subgoals = []
    for fg in G.cloth_subgoals(task.name[len("cloth_"):-len("_fold")], dim, spacing):
        goal = T.settle(model, task.solver, T.stack_layers(fg.goal_q, fg.layer_offset,
                                                           task.solver.collision_distance), settle_steps)
        subgoals.append(T.Subgoal(fg.name, goal, lambda s0, fg=fg: FoldDistance(fg.pairs, fg.fixed, s0[fg.fixed])))
    return T.Task(task.name, "cloth", model, task.solver, task.action_repeat, task.horizon, model.rest_q_np.copy(),
                  subgoals, model.faces(), {"dim": dim})


@pytest.fixture
def same_size_coarse_task():
    """:func:`coarse_task_like` as a fixture."""
    return coarse_task_like
