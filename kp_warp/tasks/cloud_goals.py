"""Plan toward a camera's view of the goal instead of the indexed goal.

A task's subgoal holds an indexed goal: where each particle must go. A robot's user has a
depth camera's top view of the goal, an unordered cloud that shows only the upper layer.
:func:`toward_clouds` makes that cloud from each subgoal's settled goal
(:func:`kp_warp.simplify.cloud.top_view_cloud`) and replaces what the planner sees:

- Alg. 1 and the key particles run on the goal fitted to the cloud
  (:func:`kp_warp.simplify.cloud.fit_cloud`), never on the true one;
- the planner's cost is either the mean particle distance to that fitted goal
  (``cost="fitted"``, Eq. 2 by index) or the two-sided Chamfer distance from each
  rollout's visible surface to the cloud (``cost="chamfer"``,
  :class:`kp_warp.tasks.metrics.VisibleChamfer`);
- the executed state is still scored on the task's own indexed metric
  (``Subgoal.make_score``), so a plan toward the cloud and one toward the indexed goal are
  compared on the same number.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from kp_warp.tasks.metrics import MeanParticleDistance, VisibleChamfer
from kp_warp.tasks.tasks import Subgoal, Task
from kp_warp.tasks.validate import rest_spacing

CLOUD_COSTS = ("fitted", "chamfer")


def cloud_metric(cost: str, points: np.ndarray, fitted_q: np.ndarray, faces: np.ndarray, spacing: float):
    """The planner's metric toward a cloud: ``"fitted"`` the mean distance to the fitted
    goal (N, 3), ``"chamfer"`` the visible-surface Chamfer distance to ``points`` (M, 3)."""
    if cost == "fitted":
        return MeanParticleDistance(np.asarray(fitted_q, np.float64))
    if cost == "chamfer":
        return VisibleChamfer(np.asarray(points, np.float64), np.asarray(faces, np.int64), float(spacing),
                              0.5 * float(spacing))
    raise ValueError(f"cloud cost must be one of {list(CLOUD_COSTS)}, got {cost!r}")


CLOUD_GENERATORS = ("top", "camera")
"""How a goal's cloud is made: ``top`` (``cloud.top_view_cloud``, the fit's own renderer) or
``camera`` (``cloud.camera_cloud``: per-column top-most samples of the surface, as a depth
pipeline delivers them)."""


def toward_clouds(task: Task, cost: str, points: int = 2000, noise: float = 0.002, seed: int = 0,
                  generator: str = "top"):
    """The task with every subgoal planned toward a top-view cloud of its settled goal.

    Args:
        task: a cloth task (``make_task``).
        cost: "fitted" or "chamfer" (module docstring).
        points: cloud points per subgoal, M.
        noise: the cloud's Gaussian noise, metres.
        seed: the cloud's seed (subgoal k uses ``seed + k``).
        generator: :data:`CLOUD_GENERATORS`.

    Returns:
        (task, records): the new task, whose subgoals carry the fitted goal as ``goal_q``
        and the original metric as ``make_score`` (``task.info["cloud"]`` records the
        settings and ``records``); and one dict per subgoal with the fit
        (:meth:`CloudFit.to_json`), its error against the true goal (mean and max particle
        distance, metres) and the cloud's size.

    Raises:
        ValueError: a rope task, an unknown cost or generator.
    """
    from kp_warp.simplify.cloud import camera_cloud, fit_cloud, top_view_cloud

    if task.kind != "cloth" or task.faces is None:
        raise ValueError(f"planning toward a point cloud needs a cloth task; {task.name!r} is a {task.kind}")
    if cost not in CLOUD_COSTS:
        raise ValueError(f"cloud cost must be one of {list(CLOUD_COSTS)}, got {cost!r}")
    if generator not in CLOUD_GENERATORS:
        raise ValueError(f"cloud generator must be one of {list(CLOUD_GENERATORS)}, got {generator!r}")
    make = top_view_cloud if generator == "top" else camera_cloud
    spacing = rest_spacing(task.rest_q, task.faces)
    subgoals, records = [], []
    for k, sg in enumerate(task.subgoals):
        cloud = make(sg.goal_q, task.faces, points, noise, seed=seed + k)
        fit = fit_cloud(task.rest_q, task.faces, cloud)
        err = np.linalg.norm(fit.goal_q - sg.goal_q, axis=1)
        metric = cloud_metric(cost, cloud, fit.goal_q, task.faces, spacing)
        subgoals.append(Subgoal(sg.name, fit.goal_q, lambda s0, m=metric: m,
                                make_score=sg.make_score or sg.make_metric))
        records.append({"name": sg.name, "cost": cost, "points": int(points), "noise_m": float(noise),
                        "fit": fit.to_json(), "fit_error_mean_m": float(err.mean()),
                        "fit_error_max_m": float(err.max())})
    info = {**task.info, "cloud": {"cost": cost, "points": int(points), "noise_m": float(noise), "seed": int(seed),
                                   "generator": generator, "subgoals": records}}
    return dataclasses.replace(task, subgoals=subgoals, info=info), records


def chamfer_toward(task: Task, points: np.ndarray) -> Task:
    """A one-subgoal task (``make_custom_task`` of a fitted goal) planned by the Chamfer
    distance to the cloud ``points`` (M, 3) it was fitted to, instead of the mean distance
    to the fitted goal; nothing scores it on an indexed goal, since none is known."""
    if task.kind != "cloth" or len(task.subgoals) != 1:
        raise ValueError("the Chamfer cost to a goal cloud needs a one-subgoal cloth task")
    sg = task.subgoals[0]
    metric = cloud_metric("chamfer", points, sg.goal_q, task.faces, rest_spacing(task.rest_q, task.faces))
    info = {**task.info, "cloud": {"cost": "chamfer", "points": int(len(points))}}
    return dataclasses.replace(task, subgoals=[Subgoal(sg.name, sg.goal_q, lambda s0: metric)], info=info)
