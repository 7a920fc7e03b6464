"""Key particles of the settled cloth goals across grids:
``python -m experiments.studies.key_particles_grid [dims=40,60,paper] [seeds=0,1,2|3] [options={}] [out=JSON]``.

For every subgoal of the four cloth tasks (diagonal; side, reflective and underneath, the
last task's three subgoals), on each grid of the paper's cloth size (``make_task(name,
dim=M)``: "paper" is the task's own 90 or 100), and each seed of
``reduce_action_space``: N_S, the key-particle count, the rule of Alg. 1 line 6 that ended
the scan (threshold / plateau / knee), the thresholds and the goal's layer gap, and the
error and layer-error curves (mm per N_S scanned). Settled goals are cached by ``make_task`` under
``~/.cache/kp_warp/goals``, so only the first run of a grid settles it (about 30 s for the
100 x 100 underneath chain on one core). The last lines are a table of counts per goal,
grid and seed, and the largest spread of each goal's counts over grids and seeds.

``dims``: a comma list of cloth sides, ``paper`` for the task's own; ``seeds``: a count or a
comma list. Extra keyword arguments of ``reduce_action_space`` go in ``options`` as JSON,
e.g. ``'options={"threshold": 0.03}'``; ``out`` also writes the rows as JSON.
"""

from __future__ import annotations

import json
import time

import numpy as np

TASKS = {"diagonal": "cloth_diagonal_fold", "underneath": "cloth_underneath_fold"}
"""The tasks whose subgoals cover every cloth goal: the underneath chain holds the side and
reflective goals (the same settled goals as the side and reflective tasks' own)."""
PAPER_TRIANGLES = {"diagonal": 4, "side": 6, "reflective": 12, "underneath": 16}


def measure(dims: list[str], seeds: list[int], options: dict) -> list[dict]:
    import warp as wp

    from kp_warp.simplify import reduce_action_space
    from kp_warp.tasks import make_task
    from kp_warp.tasks.goals import CLOTH_DIMS

    wp.config.quiet = True
    rows = []
    for fold, task_name in TASKS.items():
        for d in dims:
            dim = CLOTH_DIMS[fold] if d == "paper" else int(d)
            task = make_task(task_name, dim=dim)
            for sg in task.subgoals:
                for seed in seeds:
                    t0 = time.perf_counter()
                    res = reduce_action_space(task.rest_q, sg.goal_q, task.faces, seed=seed, **options)
                    row = {"goal": sg.name, "dim": dim, "seed": seed, "n_elements": res.n_elements,
                           "key_particles": len(res.key_particles), "stopped_by": res.stopped_by,
                           "threshold_mm": 1e3 * res.threshold,
                           "layer_gap_mm": 1e3 * res.layer_gap if np.isfinite(res.layer_gap) else None,
                           "layer_threshold_mm": None if res.layer_threshold is None else 1e3 * res.layer_threshold,
                           "seconds": time.perf_counter() - t0,
                           "curve_mm": {int(c): round(1e3 * e, 2) for c, e in zip(res.element_counts, res.error_history)},
                           "layer_curve_mm": {int(c): round(1e3 * e, 2) for c, e in
                                              zip(res.element_counts, res.layer_error_history)}}
                    rows.append(row)
                    gap = "none" if row["layer_gap_mm"] is None else f"{row['layer_gap_mm']:.1f} mm"
                    print(f"{sg.name:10s} {dim:3d} seed {seed}: N_S {res.n_elements:2d}, {len(res.key_particles):2d} key "
                          f"particles, {res.stopped_by:9s} threshold {row['threshold_mm']:.1f} mm, layer gap {gap}, "
                          f"{row['seconds']:.2f} s\n    error (mm) by N_S: "
                          + " ".join(f"{c}:{e:.1f}" for c, e in row["curve_mm"].items()), flush=True)
                    if row["layer_curve_mm"]:
                        print(f"    layer error (mm, threshold {row['layer_threshold_mm']:.1f}): "
                              + " ".join(f"{c}:{e:.1f}" for c, e in row["layer_curve_mm"].items()), flush=True)
    return rows


def table(rows: list[dict]) -> str:
    """Counts per goal x grid, the seeds in order, N_S in brackets; and each goal's spread."""
    goals = list(PAPER_TRIANGLES)
    dims = sorted({r["dim"] for r in rows})
    out = ["| goal | " + " | ".join(f"{d} x {d}" for d in dims) + " | spread | paper (triangles) |",
           "|---" * (len(dims) + 3) + "|"]
    for g in goals:
        cells, counts = [], []
        for d in dims:
            rs = [r for r in rows if r["goal"] == g and r["dim"] == d]
            counts += [r["key_particles"] for r in rs]
            cells.append(", ".join(str(r["key_particles"]) for r in rs)
                         + " (" + ", ".join(str(r["n_elements"]) for r in rs) + ")" if rs else "")
        spread = max(counts) - min(counts) if counts else 0
        out.append(f"| {g} | " + " | ".join(cells) + f" | {spread} | {PAPER_TRIANGLES[g]} |")
    return "\n".join(out)


OPTIONS = {"dims": ["40", "60", "paper"], "seeds": "0,1,2", "options": "{}", "out": str}
"""The command's keys (the module docstring)."""


def main(argv=None) -> None:
    import sys

    from ..common import parse_options, seed_list

    a = parse_options(argv, OPTIONS, __doc__)
    try:
        seeds, options = seed_list(a["seeds"]), json.loads(a["options"])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    rows = measure(a["dims"], seeds, options)
    print(table(rows))
    if a["out"]:
        from kp_warp.io import atomic_write_json

        print(f"wrote {atomic_write_json(a['out'], {'rows': rows})}")


if __name__ == "__main__":
    main()
