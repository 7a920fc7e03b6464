"""Time to fold: the wall time a user waits from starting ``experiments.run`` to
an executed fold, on this machine; ends with one line of JSON.

    python -m experiments.bench.fold [full=false] [seeds=3|0,2] [tasks=cloth_diagonal_fold]
        [settings=own40,coarse15_40] [dir=sweeps/bench_fold] [planner=cem_simple] [HYDRA_OVERRIDE ...]

Each run is ``python -m experiments.run task=T planner=P preset=sweep seed=S ...`` in a
fresh process, with ``planner.cem.stop_cost`` at 5% of the task's side, so that planning
stops at the first CEM iteration whose best plan reaches a fold's cost; the time is the
process's wall time, imports, goal settling, Alg. 1, planning, execution and writing the
results included (``gif=false``). The run is *folded* when its executed cost is at most 5%
of the side and at least 90% of the folded layer lies on the layer below
(:func:`kp_warp.tasks.metrics.fold_success`): reaching the stop is not enough, since a coarse
plan is scored again on the fine cloth.

Settings (the cloth at the paper's size throughout; the sweep preset's budget, 100 samples
x 10 iterations per subgoal, iCEM's sampler):

- ``own40``: planning on the executed cloth itself, 40 x 40;
- ``own_paper``: planning on the executed cloth itself at the paper's grid (90 x 90
  diagonal, 100 x 100 the others);
- ``coarseM_40`` (M = 10, 15, 20, 25): planning on an M x M cloth, executed on 40 x 40;
- ``coarseM_paper``: planning on an M x M cloth, executed on the paper's grid (90 x 90
  diagonal, 100 x 100 the others).

The default runs the headline settings (``own40`` and ``coarse15_40`` on the diagonal fold,
3 seeds: about 20 minutes on 2 cores); ``full=true`` runs every setting on the diagonal and
side folds. Each run writes ``DIR/SETTING/TASK/seedS/`` (experiments.run's files, and
``bench.json`` with the measured wall time, written last); a rerun reuses the runs whose
``bench.json`` exists, so a long benchmark resumes where it stopped.

Per setting and task: the success rate over seeds, and the median wall time of the runs
that folded (``time_to_fold_s``; the target for the paper's 90 x 90 diagonal is 60 s).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .timing import emit
from ..common import PACKAGE, WORK, names, parse_options_and_overrides, seed_list
from kp_warp.geometry import CLOTH_SPACING
from kp_warp.tasks.metrics import SUCCESS_COST_FRACTION, fold_success

DEFAULTS = {"full": False, "seeds": "3", "tasks": "", "settings": "", "dir": "sweeps/bench_fold",
            "planner": "cem_simple"}
"""The benchmark's own keys and their defaults (empty: the headline or full lists)."""
PAPER_DIMS = {"cloth_diagonal_fold": 90, "cloth_side_fold": 100, "cloth_reflective_fold": 100,
              "cloth_underneath_fold": 100}
COARSE_DIMS = (10, 15, 20, 25)
ALL_SETTINGS = ("own40", "own_paper", *(f"coarse{m}_40" for m in COARSE_DIMS),
                *(f"coarse{m}_paper" for m in COARSE_DIMS))
HEADLINE = {"settings": ("own40", "coarse15_40"), "tasks": ("cloth_diagonal_fold",)}
FULL = {"settings": ALL_SETTINGS, "tasks": ("cloth_diagonal_fold", "cloth_side_fold")}
SIDES_M = {t: (d - 1) * CLOTH_SPACING for t, d in PAPER_DIMS.items()}
"""Each task's side, metres: its paper grid at 6.25 mm, which every ``dim`` keeps (``make_task``)."""


def setting_overrides(setting: str, task: str) -> list[str]:
    """The Hydra overrides of a setting (module docstring)."""
    if setting == "own40":
        return ["task.dim=40"]
    if setting == "own_paper":
        return [f"task.dim={PAPER_DIMS[task]}"]
    name, _, grid = setting.partition("_")
    if not name.startswith("coarse") or grid not in ("40", "paper"):
        raise ValueError(f"unknown setting {setting!r}; expected one of {list(ALL_SETTINGS)}")
    m = int(name[len("coarse"):])
    dim = 40 if grid == "40" else PAPER_DIMS[task]
    return [f"task.dim={dim}", "planner.model=coarse", f"planner.coarse_dim={m}"]


def run_one(setting: str, task: str, seed: int, planner: str, out: Path, passthrough: list[str]) -> dict:
    """One run in a fresh process, or its earlier measurement read back when that was made
    with the same Hydra overrides (``passthrough``; a record without them was made with none)."""
    bench = out / "bench.json"
    if bench.exists():
        try:
            old = json.loads(bench.read_text())
        except ValueError:
            old = None
        if old is not None and old.get("overrides", []) == list(passthrough):
            return old
    stop = SUCCESS_COST_FRACTION * SIDES_M[task]
    cmd = [sys.executable, "-m", f"{PACKAGE}.run", f"task={task}", f"planner={planner}", "preset=sweep",
           f"seed={seed}", "gif=false", "progress=false", "resume=false", f"planner.cem.stop_cost={stop:.6f}",
           *setting_overrides(setting, task), *passthrough, f"hydra.run.dir={out}"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=WORK, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"{setting} {task} seed {seed} failed: {' | '.join(tail)}")
    r = json.loads((out / "results.json").read_text())
    record = {"setting": setting, "task": task, "seed": seed, "wall_s": wall, "final_cost": r["final_cost"],
              "final_fraction": r["final_cost"] / r["object_size_m"], "layer_order": r.get("layer_order"),
              "folded": fold_success(r["final_cost"], r["object_size_m"], r.get("layer_order")),
              "iterations_run": len(r["cost_history"]), "rollouts": r["rollouts"],
              "planning_s": r["planning_seconds"], "particles": r["particles"],
              "planning_particles": r["planning_particles"], "material": r.get("material"),
              "overrides": list(passthrough), "commit": r.get("commit")}
    from kp_warp.io import atomic_write_json

    atomic_write_json(bench, record)
    return record


def summarize(records: list[dict]) -> list[dict]:
    """Per (setting, task): folds / runs, and the median wall time of the folded runs."""
    out = []
    for setting, task in dict.fromkeys((r["setting"], r["task"]) for r in records):
        sel = [r for r in records if (r["setting"], r["task"]) == (setting, task)]
        folded = [r["wall_s"] for r in sel if r["folded"]]
        out.append({"setting": setting, "task": task, "runs": len(sel), "folded": len(folded),
                    "success_rate": len(folded) / len(sel),
                    "time_to_fold_s": float(np.median(folded)) if folded else None,
                    "wall_s_median": float(np.median([r["wall_s"] for r in sel])),
                    "final_fraction_median": float(np.median([r["final_fraction"] for r in sel])),
                    "particles": sel[0]["particles"], "planning_particles": sel[0]["planning_particles"]})
    return out


def markdown(summary: list[dict]) -> str:
    lines = ["| setting | task | planned on / executed on (particles) | folded | time to fold, median of folded (s) "
             "| median wall (s) | median final cost, % of side |", "|---|---|---|---|---|---|---|"]
    for s in summary:
        ttf = "-" if s["time_to_fold_s"] is None else f"{s['time_to_fold_s']:.0f}"
        lines.append(f"| {s['setting']} | {s['task']} | {s['planning_particles']} / {s['particles']} | "
                     f"{s['folded']}/{s['runs']} | {ttf} | {s['wall_s_median']:.0f} | "
                     f"{100 * s['final_fraction_median']:.1f}% |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    opts, passthrough = parse_options_and_overrides(argv, DEFAULTS, __doc__)
    base = FULL if opts["full"] else HEADLINE
    try:
        settings = names(opts["settings"], list(ALL_SETTINGS), "settings") if opts["settings"] else list(base["settings"])
        tasks = names(opts["tasks"], list(PAPER_DIMS), "tasks") if opts["tasks"] else list(base["tasks"])
        seeds = seed_list(opts["seeds"])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out_dir = Path(opts["dir"]).resolve()
    from tqdm import tqdm

    jobs = [(s, t, seed) for t in tasks for s in settings for seed in seeds]
    records, failed = [], []
    for setting, task, seed in tqdm(jobs, desc="time to fold", unit="run", file=sys.stderr):
        try:
            records.append(run_one(setting, task, seed, opts["planner"], out_dir / setting / task / f"seed{seed}",
                                   passthrough))
        except RuntimeError as e:
            failed.append(str(e))
    summary = summarize(records) if records else []
    if summary:
        print(markdown(summary))
    for f in failed:
        print(f"failed: {f}", file=sys.stderr)
    emit({"bench": "fold", "planner": opts["planner"], "overrides": passthrough, "summary": summary,
          "runs": records, "failed": failed})
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
