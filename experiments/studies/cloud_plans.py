"""Plans toward a camera's cloud of the goal against plans toward the indexed goal:
``python -m experiments.studies.cloud_plans``.

    python -m experiments.studies.cloud_plans [preset=sweep] [dir=sweeps/cloud_plans] [seeds=2|0,3]
        [tasks=cloth_diagonal_fold,cloth_side_fold] [planner=cem_simple]
        [arms=indexed,fitted,chamfer] [points=2000] [noise=0.002] [generator=top|camera] [plot=true]
        [report_only=false] [HYDRA_OVERRIDE ...]

Every task x arm x seed runs ``experiments.run`` in-process with the same planner and
budget (the preset's):

- ``indexed``: the task as it is, planned toward its indexed goal (the paper);
- ``fitted``: ``cloud.cost=fitted``, planned by the mean distance to the goal fitted to a
  top-view cloud of ``points`` points with ``noise`` metres of noise;
- ``chamfer``: ``cloud.cost=chamfer``, planned by the visible-surface Chamfer distance to
  that cloud.

``generator=camera`` makes the clouds by ``kp_warp.simplify.cloud.camera_cloud`` (per-column
top-most surface samples) instead of the fit's own renderer.

In the two cloud arms the key particles come from the fitted goal. Every arm's executed
state is scored on the task's own indexed metric, so ``final_cost`` compares like with
like. Each cell writes ``DIR/cells/NAME.json`` atomically and a rerun skips the finished
ones (:func:`experiments.studies.cells.run_cell`).

It writes ``DIR/cloud_plans.csv`` (one row per run), ``DIR/cloud_plans.md`` and prints a
markdown table: per task and arm the final cost on the true metric, its ratio to the
indexed arm's of the same seed (target: within 1.2x), the folds (at most 5% of the side,
layers in order), the fit's error against the true goal, and how far the cloud arm's key
particles lie from the indexed arm's on the rest cloth.
With ``plot=true``, ``DIR/figures/cloud_plans_seedS.png`` shows each run's true goal with its
key particles and its final state from above and from the side (replayed from its actions).
``report_only=true`` runs nothing and reports the cell files under ``DIR/cells``.
Any argument that is not a key above is a Hydra override for every run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..common import TASKS, cpu_name, git, names, seed_list
from .cells import Cell, finish, fmt, study_main, write_csv
from kp_warp.tasks.metrics import fold_success

DEFAULTS = {
    "preset": "sweep", "dir": "sweeps/cloud_plans", "seeds": "2", "tasks": "cloth_diagonal_fold,cloth_side_fold",
    "planner": "cem_simple", "arms": "indexed,fitted,chamfer", "points": "2000", "noise": "0.002",
    "generator": "top", "plot": True, "report_only": False,
}
"""The study's own keys and their defaults."""
ARMS = ("indexed", "fitted", "chamfer")
COLUMNS = ["task", "arm", "seed", "final_cost", "final_fraction", "layer_order", "folded", "ratio_to_indexed",
           "fit_error_mean_m", "fit_error_max_m", "fit_residual_m", "n_key_particles", "key_offset_mean_m",
           "key_offset_max_spacings", "key_particles", "rollouts", "planning_seconds", "wall_seconds"]


def make_cells(opts: dict, passthrough: list[str]) -> list[Cell]:
    """Every run of the study, seed-major."""
    seeds = seed_list(opts["seeds"])
    tasks = names(opts["tasks"], [t for t in TASKS if t.startswith("cloth_")], "tasks")
    planner = names(opts["planner"], ["cem_simple", "cem_original", "cem_random", "scripted"], "planner")
    if len(planner) != 1:
        raise ValueError(f"planner takes one planner, got {planner}")
    arms = names(opts["arms"], list(ARMS), "arms")
    points, noise = int(opts["points"]), float(opts["noise"])
    from kp_warp.tasks.cloud_goals import CLOUD_GENERATORS

    if opts["generator"] not in CLOUD_GENERATORS:
        raise ValueError(f"generator must be one of {list(CLOUD_GENERATORS)}, got {opts['generator']!r}")
    if points < 1 or noise < 0:
        raise ValueError(f"need points >= 1 and noise >= 0 metres, got {points} and {noise}")
    cells = []
    for seed in seeds:
        for task in tasks:
            for arm in arms:
                ov = [f"preset={opts['preset']}", f"task={task}", f"planner={planner[0]}", "gif=false",
                      "progress=false", *passthrough, f"seed={seed}"]
                if arm != "indexed":
                    ov += [f"cloud.cost={arm}", f"cloud.points={points}", f"cloud.noise={noise}"]
                    if opts["generator"] != "top":
                        ov.append(f"cloud.generator={opts['generator']}")
                cells.append(Cell("cloud", task, "nominal", arm, seed, None, tuple(ov)))
    return cells


def key_offsets(task_name: str, records: list[dict]) -> dict:
    """For each (arm, seed), how far its last subgoal's key particles lie from the nearest
    of the indexed arm's (same seed) on the rest cloth: mean Euclidean in metres and the
    largest per-axis distance in grid spacings."""
    from kp_warp.simplify.cloud import key_particle_offsets
    from kp_warp.tasks import make_task

    by = {(r["arm"], r["seed"]): r["results"] for r in records if r["task"] == task_name}
    if not by:
        return {}
    any_r = next(iter(by.values()))
    dim = int(round(np.sqrt(any_r["particles"])))
    t = make_task(task_name, dim=dim)
    spacing = t.info["spacing_m"]
    out = {}
    for (arm, seed), r in by.items():
        ref = by.get(("indexed", seed))
        if ref is None:
            continue
        eu, ax = key_particle_offsets(t.rest_q, r["key_particles"], ref["key_particles"])
        out[(arm, seed)] = (float(eu.mean()), float(ax.max() / spacing))
    return out


def rows_of(records: list[dict]) -> list[dict]:
    offsets = {}
    for task in dict.fromkeys(r["task"] for r in records):
        offsets.update({(task, *k): v for k, v in key_offsets(task, records).items()})
    indexed = {(r["task"], r["seed"]): r["results"]["final_cost"] for r in records if r["arm"] == "indexed"}
    rows = []
    for rec in records:
        r = rec["results"]
        cloud = r.get("cloud") or {}
        sub = (cloud.get("subgoals") or [{}])[-1]
        ref = indexed.get((rec["task"], rec["seed"]))
        off = offsets.get((rec["task"], rec["arm"], rec["seed"]), (None, None))
        rows.append({
            "task": rec["task"], "arm": rec["arm"], "seed": rec["seed"], "final_cost": r["final_cost"],
            "final_fraction": r["final_cost"] / r["object_size_m"], "layer_order": r.get("layer_order"),
            "folded": fold_success(r["final_cost"], r["object_size_m"], r.get("layer_order")),
            "ratio_to_indexed": None if ref is None else r["final_cost"] / ref,
            "fit_error_mean_m": sub.get("fit_error_mean_m"), "fit_error_max_m": sub.get("fit_error_max_m"),
            "fit_residual_m": (sub.get("fit") or {}).get("residual_m"),
            "n_key_particles": len(r["key_particles"]), "key_offset_mean_m": off[0],
            "key_offset_max_spacings": off[1], "key_particles": " ".join(map(str, r["key_particles"])),
            "rollouts": r["rollouts"], "planning_seconds": r["planning_seconds"], "wall_seconds": r["wall_seconds"]})
    return rows


def markdown_table(rows: list[dict]) -> str:
    """Per task and arm: the true final cost, ratio to indexed, folds, fit error, keys."""
    def mean(sel, k, scale=1.0, digits=1):
        v = [r[k] for r in sel if r[k] is not None]
        return "-" if not v else f"{scale * np.mean(v):.{digits}f}"

    lines = ["| task | arm | final cost on the indexed metric, m | % of side | ratio to indexed (per seed) | folded "
             "| fit error mean / max, mm | key particles | key offset from indexed, mm (max, spacings) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for task, arm in dict.fromkeys((r["task"], r["arm"]) for r in rows):
        sel = sorted((r for r in rows if (r["task"], r["arm"]) == (task, arm)), key=lambda r: r["seed"])
        ratios = ", ".join("-" if r["ratio_to_indexed"] is None else f"{r['ratio_to_indexed']:.2f}" for r in sel)
        keys = ", ".join(str(r["n_key_particles"]) for r in sel)
        fit = "-" if arm == "indexed" else f"{mean(sel, 'fit_error_mean_m', 1e3)} / {mean(sel, 'fit_error_max_m', 1e3)}"
        off = "-" if arm == "indexed" else (f"{mean(sel, 'key_offset_mean_m', 1e3)} "
                                            f"({max((r['key_offset_max_spacings'] or 0) for r in sel):.0f})")
        lines.append(f"| {task} | {arm} | {fmt([r['final_cost'] for r in sel])} | "
                     f"{100 * np.mean([r['final_fraction'] for r in sel]):.1f}% | {ratios} | "
                     f"{sum(r['folded'] for r in sel)}/{len(sel)} | {fit} | {keys} | {off} |")
    return "\n".join(lines)


def write_report(path: Path, rows: list[dict], records: list[dict]) -> Path:
    import time as _time

    from kp_warp.io import atomic_write_bytes

    commits = sorted({rec["results"].get("commit", "") for rec in records} - {""})
    budgets = sorted({(rec["results"]["population"], rec["results"]["iterations"]) for rec in records})
    lines = [f"Generated by `python -m experiments.studies.cloud_plans` on "
             f"{_time.strftime('%Y-%m-%d %H:%M UTC', _time.gmtime())} at commit "
             f"`{git('rev-parse', '--short', 'HEAD') or 'unknown'}`"
             + (f" (runs made at {', '.join(commits)})" if commits else "") + f", on {cpu_name()}.", "",
             f"Planner {', '.join(sorted({rec['results']['planner'] for rec in records}))}, "
             + "; ".join(f"{p} samples x {i} iterations per subgoal" for p, i in budgets)
             + f", the same for every arm; seeds {sorted({r['seed'] for r in rows})}. Every arm is scored on the "
             "task's indexed metric; a fold is at most 5% of the side with at least 90% of the folded layer on the "
             "layer below. Key offsets: from each cloud arm's key particles to the nearest of the indexed arm's "
             "(same seed) on the rest cloth.", "", markdown_table(rows), ""]
    return atomic_write_bytes(path, "\n".join(lines).encode())


def plot_runs(records: list[dict], path: Path, seed: int) -> Path | None:
    """One row per task and arm of ``seed``: the true goal with the arm's key particles,
    the executed final state from above and from the side (replayed from the actions,
    :func:`experiments.studies.reference_plans.replay`, which checks the recorded cost to
    2 mm: results.json keeps the actions in float32, and the replay of a crumpled side fold
    from them has differed from the executed one by 0.3 mm, the diagonal's by 7 um)."""
    from ..plot import _plt, _save
    from .reference_plans import replay
    from kp_warp import viz

    sel = [r for r in records if r["seed"] == seed]
    if not sel:
        return None
    plt = _plt()
    fig, axes = plt.subplots(len(sel), 3, figsize=(12, 3.4 * len(sel)), squeeze=False,
                             gridspec_kw={"width_ratios": [1, 1, 1.5]})
    for row, rec in zip(axes, sel):
        rep = replay({**rec, "source": rec.get("source", rec["task"])}, tol=2e-3)
        task, final = rep["task"], rep["states"][-1]
        goal = task.subgoals[-1].goal_q
        lim = viz.view_limits(task.start_q, goal, final)
        r = rec["results"]
        viz.draw_top(row[0], goal, "cloth", f"{rec['task']}: true goal, {rec['arm']}'s keys",
                     key=np.asarray(r["key_particles"]), lim=lim)
        viz.draw_top(row[1], final, "cloth", f"{rec['arm']}: final {r['final_cost']:.4f} m "
                     f"({100 * r['final_cost'] / r['object_size_m']:.1f}%)", lim=lim)
        viz.draw_side(row[2], final, "cloth", f"{rec['arm']}: final from the side, layer order "
                      f"{r.get('layer_order') or 0:.2f}", xlim=lim[0])
    fig.tight_layout()
    return _save(fig, path)


def main(argv: list[str] | None = None) -> int:
    done = study_main(argv, DEFAULTS, __doc__, make_cells, "cloud-goal study", "cloud")
    if done is None:
        return 2
    opts, out_dir, cells, records, failed = done
    rows = rows_of(records)
    write_csv(out_dir / "cloud_plans.csv", rows, COLUMNS)
    if rows:
        print(markdown_table(rows))
        write_report(out_dir / "cloud_plans.md", rows, records)
        if opts["plot"]:
            for seed in sorted({r["seed"] for r in rows}):
                plot_runs(records, out_dir / "figures" / f"cloud_plans_seed{seed}.png", seed)
    return finish(records, cells, failed, out_dir)


if __name__ == "__main__":
    sys.exit(main())
