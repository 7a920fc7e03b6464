"""Open loop against MPC, on the nominal and on a mismatched model, and planning on coarse
cloths: ``python -m experiments.studies.mpc``.

    python -m experiments.studies.mpc [preset=sweep] [dir=sweeps/mpc] [seeds=5|0,3,7]
        [tasks=rope_fold,cloth_diagonal_fold,cloth_side_fold] [planner=cem_simple] [replan_every=5]
        [stretch=0.7] [bend=0.7] [mass=1.3] [friction=0.5]
        [coarse_task=cloth_side_fold] [coarse_dims=15,25,40] [coarse_fine_dim=null] [coarse=true]
        [coarse_fine_iterations=0]
        [arms=open,mpc] [executions=nominal,mismatched] [mpc=true] [plot=true] [HYDRA_OVERRIDE ...]

**The MPC study**: every task x {nominal, mismatched} execution x {open loop, MPC} x seed.

- *Mismatched* executes on the model ``execute.stretch_scale=stretch
  execute.bend_scale=bend execute.mass_scale=mass execute.solver.friction=friction``
  (conf/config.yaml ``execute``; kp_warp/sim/mismatch.py); planning always sees the task's.
- *MPC* is ``planner.mode=mpc planner.replan_every=K``: R = ceil(T / K) plans per subgoal.
- ``mpc=false`` skips the MPC study's cells (the coarse curve alone).
- ``arms`` picks among ``open``, ``mpc`` and ``mpc_reextract``, *MPC + re-extraction*:
  MPC with ``planner.reextract=true``, at MPC's budget (at each replan the reached
  state's own key particles join the candidates; kp_warp.pipeline.PlannerSpec), and
  ``executions`` among ``nominal`` and ``mismatched``.
- **Equal planning rollouts.** Open loop spends P x I rollouts per subgoal (the preset's
  population and iterations, after the overrides). MPC gets I // R iterations per replan
  (at least 1) and a population of round(P I / (R (I // R))), elites scaled with it, so
  that its R replans spend P x I rollouts too, give or take half a replan's iterations
  (:func:`mpc_budget`). Later replans plan over shorter horizons, so they simulate fewer
  steps for the same rollouts.

**The coarse curve**: ``coarse_task`` planned open loop on M x M cloths (``planner.model=coarse``)
for each M in ``coarse_dims`` below the fine cloth's side, and on the full cloth, executed
and scored on the full cloth, nominal model; the fine cloth's side is ``coarse_fine_dim``
(default the preset's ``task.dim``). It reports executed cost and planning seconds
(``planning_seconds``: the CEM iterations' wall time) against M.
``coarse_fine_iterations=0,K`` adds, beside the plain coarse plans (0), each coarse plan
refined by K CEM iterations on the full cloth (``planner.fine_iterations=K``), an arm of its
own (model ``coarse+fineK``, cells ``coarse_fineK_M<M>``); cells already made are reused.

Each cell (one run) writes ``DIR/cells/NAME.json`` atomically: its settings, its config
hash and experiments.run's results record. A cell whose file holds this config's hash
is skipped, so running the same command again resumes; a failed cell writes nothing and
runs again. Then ``DIR/mpc.csv``, ``DIR/coarse.csv``, ``DIR/figures/mpc.png`` (bars of
the mean executed cost, +- one standard deviation over seeds), ``DIR/figures/coarse.png``,
and a markdown table on stdout.

Any argument that is not one of the keys above is a Hydra override for every run, e.g.
``++planner.budget.cloth.iterations=10`` or ``workers=1``.
"""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path

import numpy as np

from ..common import TASKS as ALL_TASKS
from ..common import int_list, names, parse_options_and_overrides, seed_list
from .cells import Cell, compose, compose_and_run, finish, fmt, stats, write_csv

TASKS = ["rope_fold", "cloth_diagonal_fold", "cloth_side_fold"]
DEFAULTS = {
    "preset": "sweep", "dir": "sweeps/mpc", "seeds": "5", "tasks": ",".join(TASKS), "planner": "cem_simple",
    "replan_every": "5", "stretch": "0.7", "bend": "0.7", "mass": "1.3", "friction": "0.5",
    "coarse_task": "cloth_side_fold", "coarse_dims": "15,25,40", "coarse_fine_dim": None, "coarse": True,
    "coarse_fine_iterations": "0", "arms": "open,mpc", "executions": "nominal,mismatched", "mpc": True, "plot": True,
}
"""The study's own keys and their defaults; the values that go into the runs' overrides
stay strings, as typed (:func:`experiments.common.parse_options`)."""
EXECUTIONS = ("nominal", "mismatched")
ARMS = ("open", "mpc", "mpc_reextract")
"""Every arm the study can run (``arms``; the default runs the first two)."""
ARM_LABELS = {"open": "open loop", "mpc": "MPC", "mpc_reextract": "MPC + re-extraction"}
MPC_COLUMNS = ["task", "execution", "arm", "seed", "final_cost", "success", "planning_seconds", "wall_seconds", "rollouts",
               "population", "elites", "iterations", "replan_every", "replans", "stretch_scale", "bend_scale",
               "mass_scale", "friction"]
"""The last four are the execution model's settings (results.json's ``execute``; friction
empty where the task's own is kept), so that RESULTS.md states what was run."""
COARSE_COLUMNS = ["task", "model", "coarse_dim", "planning_particles", "particles", "seed", "final_cost",
                  "success", "planning_seconds", "wall_seconds", "rollouts", "material", "fine_iterations"]


def fine_iterations_of(model: str) -> int:
    """K of a coarse.csv ``model`` "coarse+fineK" (refined by K CEM iterations on the full
    cloth); 0 for "coarse" and "full"."""
    return int(model.split("+fine")[1]) if "+fine" in model else 0


def fine_suffix(model: str) -> str:
    """The refinement of a coarse.csv ``model`` as words: ", then K iteration(s) on the full
    cloth" ("" for none)."""
    k = fine_iterations_of(model)
    return f", then {k} iteration{'s' if k != 1 else ''} on the full cloth" if k else ""


def mpc_budget(population: int, elites: int, iterations: int, horizon: int, replan_every: int) -> dict:
    """CEM settings for MPC that spend what open loop spends per subgoal (the module
    docstring's rule).

    Returns:
        {"population", "elites", "iterations", "replans"}: iterations per replan, and the
        replans R = ceil(horizon / replan_every).
    """
    if min(population, iterations, horizon, replan_every) < 1 or elites < 1:
        raise ValueError(f"population, elites, iterations, horizon and replan_every must be >= 1, got "
                         f"{population}, {elites}, {iterations}, {horizon}, {replan_every}")
    replans = math.ceil(horizon / replan_every)
    it = max(1, iterations // replans)
    pop = max(2, round(population * iterations / (replans * it)))
    return {"population": pop, "elites": min(pop - 1, max(1, round(elites * pop / population))),
            "iterations": it, "replans": replans}


def mpc_overrides(cfg, replan_every: int) -> list[str]:
    """The Hydra overrides that turn the open-loop run ``cfg`` (a composed config) into MPC
    replanning every ``replan_every`` actions at the same planning rollouts per subgoal
    (:func:`mpc_budget` of its CEM settings and horizon)."""
    cem = cfg.planner.cem
    budget = mpc_budget(int(cem.population), int(cem.elites), int(cem.iterations), int(cfg.task.horizon),
                        replan_every)
    return ["planner.mode=mpc", f"planner.replan_every={replan_every}",
            f"planner.cem.population={budget['population']}", f"planner.cem.elites={budget['elites']}",
            f"planner.cem.iterations={budget['iterations']}"]


def parse_args(argv: list[str]) -> tuple[dict, list[str]]:
    """The study's options (``key=value`` for a key of :data:`DEFAULTS`) and the Hydra
    overrides passed to every run (everything else)."""
    return parse_options_and_overrides(argv, DEFAULTS, __doc__)


def _positive(opts: dict, key: str) -> float:
    try:
        v = float(opts[key])
    except ValueError:
        raise ValueError(f"{key} must be a number, got {opts[key]!r}") from None
    if not v > 0:
        raise ValueError(f"{key} must be > 0, got {v}")
    return v


def make_cells(opts: dict, passthrough: list[str]) -> list[Cell]:
    """Every cell of the study, seed-major (a study stopped early has whole seeds).
    Must run inside ``hydra.initialize_config_dir`` (it composes the configs to read the
    budgets and the cloth size)."""
    seeds = seed_list(opts["seeds"])
    tasks = names(opts["tasks"], TASKS, "tasks", ALL_TASKS)
    k = int_list(opts["replan_every"], "replan_every")[0]
    if k < 1:
        raise ValueError(f"replan_every must be >= 1, got {k}")
    mismatch = [f"execute.stretch_scale={_positive(opts, 'stretch')}", f"execute.bend_scale={_positive(opts, 'bend')}",
                f"execute.mass_scale={_positive(opts, 'mass')}",
                f"++execute.solver.friction={_positive(opts, 'friction')}"]
    base = [f"preset={opts['preset']}", f"planner={opts['planner']}", "gif=false", "progress=false", *passthrough]
    run_arms = names(opts["arms"], list(ARMS), "arms")
    executions = names(opts["executions"], list(EXECUTIONS), "executions")
    arms: list[tuple] = []
    for task in tasks if opts["mpc"] else []:
        mpc = mpc_overrides(compose([*base, f"task={task}"]), k)
        for execution in executions:
            for arm in run_arms:
                extra = ((mismatch if execution == "mismatched" else []) + (mpc if arm != "open" else [])
                         + (["planner.reextract=true"] if arm == "mpc_reextract" else []))
                arms.append(("mpc", task, execution, arm, None, [*base, f"task={task}", *extra]))
    if opts["coarse"]:
        task = opts["coarse_task"]
        names(task, TASKS, "coarse_task", ALL_TASKS)
        if not task.startswith("cloth_"):
            raise ValueError(f"coarse_task must be a cloth task, got {task!r}")
        fine = [*base, f"task={task}"] + ([f"task.dim={int(opts['coarse_fine_dim'])}"]
                                          if opts["coarse_fine_dim"] not in (None, "", "null") else [])
        side = int(compose(fine).task.dim)
        dims = int_list(opts["coarse_dims"], "coarse_dims")
        skipped = [m for m in dims if not 4 <= m < side]
        if skipped:
            print(f"coarse curve: skipping M = {skipped} (needs 4 <= M < the fine cloth's {side})", file=sys.stderr)
        fis = int_list(opts["coarse_fine_iterations"], "coarse_fine_iterations")
        if min(fis) < 0:
            raise ValueError(f"coarse_fine_iterations must be >= 0, got {fis}")
        for fi, m in ((fi, m) for fi in dict.fromkeys(fis) for m in sorted(set(dims) - set(skipped))):
            arms.append(("coarse", task, "nominal", "coarse" if fi == 0 else f"coarse_fine{fi}_M", m,
                         [*fine, "planner.model=coarse", f"planner.coarse_dim={m}"]
                         + ([f"planner.fine_iterations={fi}"] if fi else [])))
        arms.append(("coarse", task, "nominal", "full", None, fine))
    if not arms:
        raise ValueError("nothing to run: mpc=false and coarse=false")
    return [Cell(study, task, execution, arm, seed, m, tuple(ov + [f"seed={seed}"]))
            for seed in seeds for study, task, execution, arm, m, ov in arms]


def _row(record: dict, columns: list[str]) -> dict:
    r = record["results"]
    replans = [s["replans"] for s in r["subgoals"]]
    ex = r.get("execute", {})
    fi = int(r.get("fine_iterations") or 0)   # runs before the option: none
    values = {**record, **r, **{k: ex.get(k) for k in ("stretch_scale", "bend_scale", "mass_scale")},
              "friction": ex.get("solver", {}).get("friction"), "fine_iterations": fi,
              "model": r["planner_model"] + (f"+fine{fi}" if fi else ""), "replans": max(replans),
              "coarse_dim": record["coarse_dim"] or int(round(math.sqrt(r["planning_particles"])))}
    return {c: values.get(c) for c in columns}


def markdown_tables(mpc_rows: list[dict], coarse_rows: list[dict]) -> str:
    """The study's results as markdown: executed cost (m) by task x execution x arm, and
    executed cost and planning seconds by M."""
    lines = []
    if mpc_rows:
        present = [a for a in ARMS if any(r["arm"] == a for r in mpc_rows)]
        lines += ["Executed cost, metres (mean ± std over seeds (n)); MPC at the open loop's planning rollouts.", "",
                  "| task | execution | " + " | ".join(ARM_LABELS[a] for a in present) + " |",
                  "|---|---|" + "---|" * len(present)]
        for task in dict.fromkeys(r["task"] for r in mpc_rows):
            for ex in EXECUTIONS:
                cells = [[r["final_cost"] for r in mpc_rows if (r["task"], r["execution"], r["arm"]) == (task, ex, a)]
                         for a in present]
                if any(cells):
                    lines.append(f"| {task} | {ex} | " + " | ".join(fmt(c) for c in cells) + " |")
    if coarse_rows:
        lines += ["", f"Planning on M x M, executing on the full cloth ({coarse_rows[0]['task']}, nominal model).", "",
                  "| M | model | executed cost, m | planning seconds |", "|---|---|---|---|"]
        for (m, model) in sorted({(int(r["coarse_dim"]), r["model"]) for r in coarse_rows}):
            sel = [r for r in coarse_rows if (int(r["coarse_dim"]), r["model"]) == (m, model)]
            lines.append(f"| {m} | {model} | {fmt([r['final_cost'] for r in sel])} | "
                         f"{fmt([r['planning_seconds'] for r in sel], 2)} |")
    return "\n".join(lines)


def plot_mpc(rows: list[dict], path: Path) -> Path:
    """Grouped bars: per task, {nominal, mismatched} x {open loop, MPC}, mean executed cost
    +- one standard deviation over seeds."""
    from ..plot import _plt, _save

    plt = _plt()
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, ax = plt.subplots(figsize=(max(5.0, 2.4 * len(tasks)), 3.6))
    present = [a for a in ARMS if any(r["arm"] == a for r in rows)]
    combos = [(e, a) for e in EXECUTIONS for a in present]
    width = 0.8 / len(combos)
    colours = {"open": "tab:blue", "mpc": "tab:orange", "mpc_reextract": "tab:green"}
    for j, (ex, arm) in enumerate(combos):
        bars = [stats([r["final_cost"] for r in rows if (r["task"], r["execution"], r["arm"]) == (t, ex, arm)])
                 for t in tasks]
        x = np.arange(len(tasks)) + (j - (len(combos) - 1) / 2) * width
        ax.bar(x, [s[0] for s in bars], width, yerr=[s[1] for s in bars], capsize=3,
               color=colours[arm], hatch="//" if ex == "mismatched" else None,
               edgecolor="black", linewidth=0.5, label=f"{ARM_LABELS[arm]}, {ex}")
    ax.set_xticks(np.arange(len(tasks)), tasks)
    ax.set_ylabel("executed cost (m)")
    ax.set_title("Open loop vs MPC at equal planning rollouts\n(mean ± std over seeds)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_coarse(rows: list[dict], path: Path) -> Path:
    """Executed cost and planning seconds against the planning cloth's side M (the full
    cloth at its own side), mean +- one standard deviation over seeds."""
    from ..plot import _plt, _save

    plt = _plt()
    groups = sorted({(int(r["coarse_dim"]), r["model"]) for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.4))
    for ax, key, label in ((axes[0], "final_cost", "executed cost (m)"),
                           (axes[1], "planning_seconds", "planning seconds")):
        models = sorted({mo for _, mo in groups}, key=lambda mo: (mo == "full", mo))
        for model, marker in zip(models, itertools.cycle("o^vD")):
            pts = [(m, stats([r[key] for r in rows if (int(r["coarse_dim"]), r["model"]) == (m, model)]))
                   for m, mo in groups if mo == model]
            legend = "planned on the full cloth" if model == "full" else "planned on M x M" + fine_suffix(model)
            if pts:
                ax.errorbar([p[0] for p in pts], [p[1][0] for p in pts], yerr=[p[1][1] for p in pts],
                            marker="s" if model == "full" else marker, capsize=3,
                            linestyle="none" if model == "full" else "-", label=legend)
        ax.set_xlabel("planning cloth side M (particles)")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    fig.suptitle(f"{rows[0]['task']}: planning on a coarse cloth, executed on the full one")
    fig.tight_layout()
    return _save(fig, path)


def main(argv: list[str] | None = None) -> int:
    opts, passthrough = parse_args(argv)
    out_dir = Path(opts["dir"]).resolve()
    done = compose_and_run(make_cells, opts, passthrough, out_dir, "mpc study")
    if done is None:
        return 2
    cells, records, failed = done
    mpc_rows = [_row(r, MPC_COLUMNS) for r in records if r["study"] == "mpc"]
    coarse_rows = [_row(r, COARSE_COLUMNS) for r in records if r["study"] == "coarse"]
    write_csv(out_dir / "mpc.csv", mpc_rows, MPC_COLUMNS)
    write_csv(out_dir / "coarse.csv", coarse_rows, COARSE_COLUMNS)
    if opts["plot"]:
        if mpc_rows:
            plot_mpc(mpc_rows, out_dir / "figures" / "mpc.png")
        if coarse_rows:
            plot_coarse(coarse_rows, out_dir / "figures" / "coarse.png")
    print(markdown_tables(mpc_rows, coarse_rows))
    return finish(records, cells, failed, out_dir)


if __name__ == "__main__":
    sys.exit(main())
