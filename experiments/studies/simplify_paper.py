"""Simplification alone at a given scale: ``python -m experiments.studies.simplify_paper out=CSV [dim=paper|N] [seeds=3|0,2] [tasks=a,b]``.

Simplification needs no planning, so it can run at the paper's scale (90 x 90 and
100 x 100 cloths) even where planning at that scale cannot: for each task and each of its
subgoals, build the goal (``kp_warp.tasks.make_task``; goals are cached), run
``kp_warp.simplify.reduce_action_space`` with the planners' default settings, and time it.
One CSV row per (task, subgoal, seed): ``task, subgoal, particles, seed, n_elements,
n_key_particles, key_particles, simplify_seconds, error_history, element_counts``. ``experiments.make_results``
puts these next to the paper's counts and its 0.125 s / 0.730 s when
``SWEEP_DIR/simplify_paper.csv`` exists.
"""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path

from ..aggregate import _ints, _join
from ..common import TASKS

COLUMNS = ["task", "subgoal", "particles", "seed", "n_elements", "n_key_particles", "key_particles",
           "simplify_seconds", "error_history", "element_counts"]


def simplify_rows(tasks=TASKS, dim: int | None = None, seeds=(0, 1, 2)) -> list[dict]:
    import warp as wp

    from kp_warp.simplify import reduce_action_space
    from kp_warp.tasks import make_task

    wp.config.quiet = True
    rows = []
    for name in tasks:
        task = make_task(name, dim=None if name.startswith("rope") else dim, device="cpu")
        for sg in task.subgoals:
            for seed in seeds:
                t0 = time.perf_counter()
                red = reduce_action_space(task.rest_q, sg.goal_q, task.faces, seed=seed)
                seconds = time.perf_counter() - t0
                key = [int(k) for k in red.key_particles]
                rows.append({"task": name, "subgoal": sg.name, "particles": int(task.model.particle_count),
                             "seed": seed, "n_elements": int(red.n_elements), "n_key_particles": len(key),
                             "key_particles": _ints(key), "simplify_seconds": f"{seconds:.5g}",
                             "error_history": _join(red.error_history),
                             "element_counts": _ints(red.element_counts)})
                print(f"{name}/{sg.name} seed {seed}: N_S = {red.n_elements}, {len(key)} key particles, "
                      f"{seconds:.3f} s", flush=True)
    return rows


def write_csv(rows: list[dict], out) -> Path:
    from kp_warp.io import atomic_write_bytes

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return atomic_write_bytes(Path(out), buf.getvalue().encode())


OPTIONS = {"out": str, "dim": "paper", "seeds": "3", "tasks": "all"}
"""The command's keys: the CSV to write; the cloth side, ``paper`` (90 / 100 as each task
file says) or N; the seeds (a count or a comma list); the tasks (``all`` or a comma list)."""


def main(argv=None) -> None:
    import sys

    from ..common import names, parse_options, seed_list

    a = parse_options(argv, OPTIONS, __doc__, required=("out",))
    try:
        dim = None if a["dim"] == "paper" else int(a["dim"])
        tasks, seeds = names(a["tasks"], TASKS, "tasks"), seed_list(a["seeds"])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    out = write_csv(simplify_rows(tasks, dim, seeds), a["out"])
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
