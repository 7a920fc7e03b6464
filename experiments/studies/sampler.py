"""The paper's CEM sampler against the sample-efficient one:
``python -m experiments.studies.sampler``.

    python -m experiments.studies.sampler [preset=sweep] [dir=sweeps/sampler] [seeds=2|0,3]
        [tasks=cloth_diagonal_fold,cloth_side_fold] [planners=cem_simple,cem_original]
        [samplers=paper,icem] [population=100] [elites=10] [iterations=10] [plot=true]
        [report_only=false] [HYDRA_OVERRIDE ...]

Every task x planner x sampler x seed runs ``experiments.run`` in-process at the same
budget (``population`` x ``iterations`` per subgoal, ``elites`` refitted), with
``++planner.budget.<kind>.sampler=<sampler>``. Each cell writes ``DIR/cells/NAME.json``
atomically and a rerun skips the cells whose file holds its config's hash
(:func:`experiments.studies.cells.run_cell`), so a long study (the paper's 333 x 30 takes
about half an hour a run at the sweep preset) resumes where it stopped.

It writes ``DIR/sampler.csv`` (one row per run: final cost, the cost as a fraction of the
object's size, whether it folded and when), ``DIR/figures/sampler.png`` (the best plan
cost against rollouts, both samplers on the same axes, each seed a thin line) and prints a
markdown table.

A run has *folded* when its final cost is at most 5% of the object's size and at least 90%
of each folded layer lies on the layer below (:func:`kp_warp.tasks.metrics.fold_success`).
*Rollouts to fold* is the rollout count at which the best plan's cost first falls to 5% of
the object's size (:data:`kp_warp.tasks.metrics.SUCCESS_COST_FRACTION`), counting the earlier subgoals' rollouts; empty
where it never does (the layer order is known only for the executed plan).
``report_only=true`` runs nothing: it writes the CSV, figure and report from every cell
file under ``DIR/cells``, whatever code or config made them (a finished study read back
after the code has moved on). Any argument that is not a key above is a Hydra override for every run.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from ..aggregate import rollout_curve, rollouts_to_fold
from ..common import TASKS, cpu_name, git, names, seed_list
from .cells import Cell, compose, finish, fmt, study_main, write_csv
from kp_warp.tasks.metrics import SUCCESS_COST_FRACTION, fold_success

DEFAULTS = {
    "preset": "sweep", "dir": "sweeps/sampler", "seeds": "2", "tasks": "cloth_diagonal_fold,cloth_side_fold",
    "planners": "cem_simple,cem_original", "samplers": "paper,icem", "population": "100", "elites": "10",
    "iterations": "10", "plot": True, "report_only": False,
}
"""The study's own keys and their defaults."""
COLUMNS = ["task", "planner", "sampler", "seed", "final_cost", "final_fraction", "layer_order", "folded",
           "rollouts_to_fold",
           "rollouts", "population", "elites", "iterations", "planning_seconds", "wall_seconds", "n_key_particles",
           "object_size_m", "cost_history", "rollout_history"]


def make_cells(opts: dict, passthrough: list[str]) -> list[Cell]:
    """Every run of the study, seed-major."""
    seeds = seed_list(opts["seeds"])
    tasks = names(opts["tasks"], TASKS, "tasks")
    planners = names(opts["planners"], ["cem_simple", "cem_original", "cem_random"], "planners")
    samplers = names(opts["samplers"], ["paper", "icem"], "samplers")
    budget = {k: int(opts[k]) for k in ("population", "elites", "iterations")}
    if budget["population"] < 2 or not 1 <= budget["elites"] < budget["population"] or budget["iterations"] < 1:
        raise ValueError(f"need population >= 2, 1 <= elites < population, iterations >= 1; got {budget}")
    cells = []
    for seed in seeds:
        for task in tasks:
            kind = str(compose([f"task={task}"]).task.kind)
            for planner in planners:
                for sampler in samplers:
                    ov = [f"preset={opts['preset']}", f"task={task}", f"planner={planner}", "gif=false",
                          "progress=false", f"planner.budget.{kind}.population={budget['population']}",
                          f"planner.budget.{kind}.elites={budget['elites']}",
                          f"planner.cem.iterations={budget['iterations']}",
                          f"++planner.budget.{kind}.sampler={sampler}", *passthrough, f"seed={seed}"]
                    cells.append(Cell("sampler", task, "nominal", f"{planner}-{sampler}", seed, None, tuple(ov)))
    return cells


def row(record: dict) -> dict:
    r = record["results"]
    planner, sampler = record["arm"].rsplit("-", 1)
    x, cost = rollout_curve(r)
    fold_at = rollouts_to_fold(r)
    return {"task": r["task"], "planner": planner, "sampler": sampler, "seed": r["seed"],
            "final_cost": r["final_cost"], "final_fraction": r["final_cost"] / r["object_size_m"],
            "layer_order": r.get("layer_order"),
            "folded": fold_success(r["final_cost"], r["object_size_m"], r.get("layer_order")),
            "rollouts_to_fold": fold_at, "rollouts": r["rollouts"], "population": r["population"],
            "elites": r["elites"], "iterations": r["iterations"], "planning_seconds": r["planning_seconds"],
            "wall_seconds": r["wall_seconds"], "n_key_particles": len(r["key_particles"]),
            "object_size_m": r["object_size_m"], "cost_history": ";".join(f"{c:.6g}" for c in cost),
            "rollout_history": ";".join(str(int(v)) for v in x)}


def markdown_table(rows: list[dict]) -> str:
    """Final cost (m, mean ± std (n)), its share of the object's size, folds, and the
    median rollouts to fold, by task, planner and sampler."""
    lines = ["| task | planner | sampler | final cost, m | % of side | folded | rollouts to fold (median of folded) |",
             "|---|---|---|---|---|---|---|"]
    keys = list(dict.fromkeys((r["task"], r["planner"], r["sampler"]) for r in rows))
    for task, planner, sampler in keys:
        sel = [r for r in rows if (r["task"], r["planner"], r["sampler"]) == (task, planner, sampler)]
        pct = 100 * np.mean([r["final_fraction"] for r in sel])
        hits = [r["rollouts_to_fold"] for r in sel if r["rollouts_to_fold"] is not None]
        med = f"{int(np.median(hits))}" if hits else f"none within {max(r['rollouts'] for r in sel)}"
        lines.append(f"| {task} | {planner} | {sampler} | {fmt([r['final_cost'] for r in sel])} | {pct:.1f}% | "
                     f"{sum(r['folded'] for r in sel)}/{len(sel)} | {med} |")
    return "\n".join(lines)


def write_report(path: Path, rows: list[dict], records: list[dict], opts: dict) -> Path:
    """``sampler.md``: the settings, the code version and the machine, and the table."""
    import time as _time

    from kp_warp.io import atomic_write_bytes

    commits = sorted({rec["results"].get("commit", "") for rec in records} - {""})
    lines = [f"Generated by `python -m experiments.studies.sampler` on {_time.strftime('%Y-%m-%d %H:%M UTC', _time.gmtime())} "
             f"at commit `{git('rev-parse', '--short', 'HEAD') or 'unknown'}`"
             + (f" (runs made at {', '.join(commits)})" if commits else "") + f", on {cpu_name()}.", "",
             f"Preset {', '.join(sorted({str(rec['results'].get('preset')) for rec in records}))}; "
             + "; ".join(f"{p} samples x {i} iterations per subgoal, {e} elites"
                         for p, e, i in sorted({(r['population'], r['elites'], r['iterations']) for r in rows}))
             + f", the same for every arm; seeds {sorted({r['seed'] for r in rows})}. A run has "
             "folded when its final cost is at most 5% of the side and at least 90% of each folded layer lies on the "
             "layer below; rollouts to fold is when the best plan's cost first reached 5% of the side.", "",
             markdown_table(rows), ""]
    return atomic_write_bytes(path, "\n".join(lines).encode())


def plot_sampler(rows: list[dict], path: Path, logx: bool = False) -> Path:
    """Best plan cost against rollouts, one panel per task and planner, both samplers on
    the same axes (each seed a line), with the fold threshold; ``logx`` for budgets that
    differ by orders of magnitude (rows read back from several studies' CSVs)."""
    from ..aggregate import floats
    from ..plot import _plt, _save

    plt = _plt()
    panels = list(dict.fromkeys((r["task"], r["planner"]) for r in rows))
    cols = min(2, len(panels))
    fig, axes = plt.subplots(math.ceil(len(panels) / cols), cols, figsize=(5.2 * cols, 3.6 * math.ceil(len(panels) / cols)),
                             squeeze=False)
    for ax, (task, planner) in zip(axes.flat, panels):
        for sampler, color in (("paper", "tab:blue"), ("icem", "tab:red")):
            for k, r in enumerate(r for r in rows if (r["task"], r["planner"], r["sampler"]) == (task, planner, sampler)):
                ax.plot(floats(r["rollout_history"]), floats(r["cost_history"]), color=color, lw=1.2, alpha=0.8,
                        label=f"{'paper (white noise)' if sampler == 'paper' else 'iCEM (1/f^2.5 + elite memory)'}"
                        if k == 0 else None)
        size = next(r["object_size_m"] for r in rows if r["task"] == task)
        ax.axhline(SUCCESS_COST_FRACTION * size, color="gray", ls="--", lw=1, label="5% of the side")
        ax.set_yscale("log")
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel("rollouts")
        ax.set_ylabel("best plan cost (m)")
        ax.set_title(f"{task} / {planner}", fontsize=10)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)


def main(argv: list[str] | None = None) -> int:
    done = study_main(argv, DEFAULTS, __doc__, make_cells, "sampler study", "sampler")
    if done is None:
        return 2
    opts, out_dir, cells, records, failed = done
    rows = [row(r) for r in records]
    write_csv(out_dir / "sampler.csv", rows, COLUMNS)
    if rows and opts["plot"]:
        plot_sampler(rows, out_dir / "figures" / "sampler.png")
    if rows:
        print(markdown_table(rows))
        write_report(out_dir / "sampler.md", rows, records, opts)
    return finish(records, cells, failed, out_dir)


if __name__ == "__main__":
    sys.exit(main())
