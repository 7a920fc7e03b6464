"""What each task's own settled goal scores: ``python -m experiments.studies.goal_costs``.

    python -m experiments.studies.goal_costs [tasks=cloth_diagonal_fold,...] [preset=sweep]
        [out=docs/reference/goal_costs.json]

A fold goal is an index copy of the rest lattice, stacked at the contact distance and
settled (:func:`kp_warp.tasks.tasks.settle`). Its layers then lie about a contact distance
apart, and the fold metric's pair distances do not vanish there. The goal's own cost is
the level a plan that reproduces the goal reaches, and a success bar of 5% of the side is
only that far above it. It is not a hard floor: a plan whose layers end closer together or
offset in the plane can score below it (the diagonal fold's best plans do). For each task
the last subgoal's metric, started from the previous subgoal's goal as a plan of it is,
scores that subgoal's own goal.

Writes ``OUT`` (atomically) with, per task: ``cost_m``, ``fraction_of_size``, the folded
layers' ``layer_order``, the ``preset`` and the ``particles``; RESULTS.md shows it beside the
reachable bound (``experiments.make_results``). Seconds per task (the settled goals are
cached).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..common import CONF, TASKS, WORK, names, parse_options

CLOTH_TASKS = [t for t in TASKS if t.startswith("cloth_")]


def goal_cost(task) -> dict:
    """The last subgoal's metric (started from the previous subgoal's goal, or the task's
    start) on that subgoal's own settled goal, in metres and as a fraction of the object."""
    from kp_warp.tasks.metrics import final_layer_order

    subgoals = task.subgoals
    start = subgoals[-2].goal_q if len(subgoals) > 1 else task.start_q
    metric = subgoals[-1].make_metric(start)
    goal = subgoals[-1].goal_q
    cost = float(np.asarray(metric(goal[None])).ravel()[0])
    order = final_layer_order(metric, goal)
    return {"cost_m": cost, "fraction_of_size": cost / task.object_size_m,
            "layer_order": None if order is None else float(order), "particles": int(task.model.particle_count)}


def main(argv=None) -> int:
    a = parse_options(argv, {"tasks": ",".join(CLOTH_TASKS), "preset": "sweep",
                             "out": str(WORK / "docs" / "reference" / "goal_costs.json")}, __doc__)
    try:
        tasks = names(a["tasks"], TASKS, "tasks")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from hydra import compose, initialize_config_dir

    from .. import run as R
    from kp_warp.io import atomic_write_json

    out: dict = {}
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        for name in tasks:
            cfg = compose(config_name="config", overrides=[f"preset={a['preset']}", f"task={name}"])
            out[name] = {"task": name, "preset": a["preset"], **goal_cost(R.build_task(cfg, "cpu"))}
            r = out[name]
            order = "–" if r["layer_order"] is None else f"{r['layer_order']:.2f}"
            print(f"{name}: its settled goal scores {r['cost_m']:.4f} m ({100 * r['fraction_of_size']:.1f}% of the "
                  f"object), layer order {order}", flush=True)
    path = Path(a["out"])
    old = json.loads(path.read_text()) if path.exists() else {}
    atomic_write_json(path, {**old, **out})
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
