"""Where closed loop pays: open loop against MPC over a sweep of model mismatch:
``python -m experiments.studies.mismatch``.

    python -m experiments.studies.mismatch [preset=sweep] [dir=sweeps/mismatch] [seeds=3|0,3,7]
        [tasks=cloth_diagonal_fold,cloth_side_fold] [planner=cem_simple] [replan_every=5]
        [stiffness=0.5,2] [friction=0.3,1.0] [mass=0.7,1.5] [nominal=true]
        [arms=open,mpc] [plot=true] [report_only=false] [HYDRA_OVERRIDE ...]

Planning always sees the task's model; execution runs on a model that differs in one
factor at a time (one-at-a-time sweep), each value a cell of every task x arm x seed:

- ``stiffness=S,...``: every spring family scaled by S (``execute.stretch_scale=S
  execute.bend_scale=S``; kp_warp/sim/mismatch.py). On the default Jacobi cloth the stretch
  and shear springs are position based (k = 0.8 and 0.9), so a scale above 1.25 (stretch)
  or 1.11 (shear) saturates at a full projection (k = 1) and only the bend keeps scaling;
  on ``task.material=xpbd`` every family's compliance scales exactly;
- ``friction=F,...``: the ground friction coefficient F itself (``execute.solver.friction=F``;
  the cloth's own is 0.75);
- ``mass=M,...``: every particle's mass x M (``execute.mass_scale=M``). With a kinematic
  picker a uniform mass scale acts only through the compliant springs (the bend; every
  family on xpbd);
- ``nominal=true``: the unperturbed execution as well, the reference each value is read
  against.

Arms are the MPC study's (:mod:`experiments.studies.mpc`): ``open`` (open loop) and ``mpc``
(replanning every ``replan_every`` actions from the state reached), at equal planning
rollouts per subgoal (:func:`experiments.studies.mpc.mpc_overrides`), and ``mpc_reextract``.

Cells run seed-major and resume as the MPC study's do (``DIR/cells/NAME.json``, skipped
when it holds this config's hash). Then ``DIR/mismatch.csv``, ``DIR/figures/mismatch.png``
(executed cost against each factor, one line per arm, the nominal execution dashed) and a
markdown table on stdout: per task and execution model, the open-loop and MPC arms' mean
executed cost and success count, MPC's change in success (points) and cost against open
loop with Welch's p, and whether closed loop pays there by the bar
(:data:`PAYS_POINTS` more successes, or a mean cost :data:`PAYS_COST` lower with Welch's
p below :data:`PAYS_P`). With 3 seeds one more fold is 33 points, so read the verdict with
its n. ``report_only=true`` reads the cell files back without running anything.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path


from ..common import TASKS as ALL_TASKS
from ..common import names, seed_list
from .cells import Cell, compose, finish, flag, study_main, stats, write_csv
from .mpc import ARM_LABELS, ARMS, mpc_overrides

DEFAULTS = {
    "preset": "sweep", "dir": "sweeps/mismatch", "seeds": "3", "tasks": "cloth_diagonal_fold,cloth_side_fold",
    "planner": "cem_simple", "replan_every": "5", "stiffness": "0.5,2", "friction": "0.3,1.0", "mass": "0.7,1.5",
    "nominal": True, "arms": "open,mpc", "plot": True, "report_only": False,
}
"""The study's own keys and their defaults."""
FACTORS = ("stiffness", "friction", "mass")
"""The factors, in the table's and the figure's order."""
PAYS_POINTS = 30.0
"""Where closed loop pays: MPC's success rate at least this many points above open loop ..."""
PAYS_COST = 0.30
"""... or its mean executed cost at least this fraction lower ..."""
PAYS_P = 0.05
"""... with Welch's p on the costs below this."""
COLUMNS = ["task", "factor", "value", "execution", "arm", "seed", "final_cost", "final_fraction", "success",
           "planning_seconds", "wall_seconds", "rollouts", "stretch_scale", "bend_scale", "mass_scale", "friction",
           "material", "planner_model", "coarse_dim", "fine_iterations"]


def factor_overrides(factor: str, value: float) -> list[str]:
    """The ``execute.*`` overrides of one factor at one value (the module docstring)."""
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{factor} values must be finite numbers > 0, got {value!r}")
    if factor == "stiffness":
        return [f"execute.stretch_scale={value}", f"execute.bend_scale={value}"]
    if factor == "friction":
        return [f"++execute.solver.friction={value}"]
    if factor == "mass":
        return [f"execute.mass_scale={value}"]
    raise ValueError(f"unknown factor {factor!r}; expected one of {FACTORS}")


def _values(opts: dict, factor: str) -> list[float]:
    """The factor's distinct values, in the order given; two values that would share a cell
    name (:func:`execution_name`) are an error."""
    text = str(opts[factor]).strip("[]")
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{factor} must be a comma list of numbers, got {opts[factor]!r}") from None
    named: dict[str, float] = {}
    for v in values:
        name = execution_name(factor, v)
        if name in named and named[name] != v:
            raise ValueError(f"{factor} values {named[name]!r} and {v!r} would share the cell name {name!r}")
        named.setdefault(name, v)
    return list(named.values())


def execution_name(factor: str | None, value: float | None) -> str:
    """A cell's execution label: ``nominal``, or factor and value (``stiffness0.5``)."""
    return "nominal" if factor is None else f"{factor}{value:g}"


def make_cells(opts: dict, passthrough: list[str]) -> list[Cell]:
    """Every cell, seed-major. Must run inside ``hydra.initialize_config_dir``."""
    seeds = seed_list(opts["seeds"])
    tasks = names(opts["tasks"], list(ALL_TASKS), "tasks")
    try:
        k = int(opts["replan_every"])
    except ValueError:
        raise ValueError(f"replan_every must be an integer, got {opts['replan_every']!r}") from None
    if k < 1:
        raise ValueError(f"replan_every must be >= 1, got {k}")
    run_arms = names(opts["arms"], list(ARMS), "arms")
    executions: list[tuple[str | None, float | None, list[str]]] = []
    if opts["nominal"]:
        executions.append((None, None, []))
    for factor in FACTORS:
        for v in _values(opts, factor):
            executions.append((factor, v, factor_overrides(factor, v)))
    if not executions:
        raise ValueError("nothing to run: nominal=false and no factor values")
    base = [f"preset={opts['preset']}", f"planner={opts['planner']}", "gif=false", "progress=false", *passthrough]
    arms = []
    for task in tasks:
        mpc = mpc_overrides(compose([*base, f"task={task}"]), k)
        for factor, value, extra in executions:
            for arm in run_arms:
                ov = [*base, f"task={task}", *extra, *(mpc if arm != "open" else []),
                      *(["planner.reextract=true"] if arm == "mpc_reextract" else [])]
                arms.append((task, execution_name(factor, value), arm, ov))
    return [Cell("mismatch", task, ex, arm, seed, None, tuple(ov + [f"seed={seed}"]))
            for seed in seeds for task, ex, arm, ov in arms]


def row(record: dict) -> dict:
    """One mismatch.csv row of a finished cell's record."""
    r = record["results"]
    ex = r.get("execute", {})
    factor = next((f for f in FACTORS if record["execution"].startswith(f)), None)
    # the value that ran, from the execution model's record (the cell name rounds to 6 digits)
    value = {None: None, "stiffness": ex.get("stretch_scale"), "mass": ex.get("mass_scale"),
             "friction": ex.get("solver", {}).get("friction")}[factor]
    values = {**r, "task": record["task"], "arm": record["arm"], "seed": record["seed"],
              "execution": record["execution"], "factor": factor or "nominal", "value": value,
              **{k: ex.get(k) for k in ("stretch_scale", "bend_scale", "mass_scale")},
              "friction": ex.get("solver", {}).get("friction")}
    return {c: values.get(c) for c in COLUMNS}


def _success(rows) -> tuple[int, int]:
    flags = [flag(r["success"]) for r in rows]
    return sum(flags), len(flags)


def compare(rows: list[dict], task: str, execution: str) -> dict | None:
    """Open loop against MPC for one task and execution model: each arm's mean cost and
    successes, MPC's success change in points, its cost change as a fraction of open
    loop's, Welch's p of the costs, and whether closed loop pays (the module docstring's
    bar; a zero or undefined open-loop mean gives a NaN change, which never pays). None when
    either arm has no finished cell."""
    from ..aggregate import welch_ci

    sel = {a: [r for r in rows if (r["task"], r["execution"], r["arm"]) == (task, execution, a)] for a in ("open", "mpc")}
    if not sel["open"] or not sel["mpc"]:
        return None
    cost = {a: [float(r["final_cost"]) for r in sel[a]] for a in sel}
    succ = {a: _success(sel[a]) for a in sel}
    rate = {a: 100.0 * succ[a][0] / succ[a][1] for a in sel}
    mean = {a: stats(cost[a])[0] for a in sel}
    points = rate["mpc"] - rate["open"]
    change = (mean["mpc"] - mean["open"]) / mean["open"] if mean["open"] > 0 else math.nan
    p = welch_ci(cost["mpc"], cost["open"])[3]
    return {"open": (mean["open"], *succ["open"]), "mpc": (mean["mpc"], *succ["mpc"]), "points": points,
            "change": change, "p": p, "n": min(succ["open"][1], succ["mpc"][1]),
            "pays": bool(points >= PAYS_POINTS - 1e-9 or (change <= -PAYS_COST + 1e-9 and p < PAYS_P))}


def markdown_table(rows: list[dict]) -> str:
    """Per task and execution model: open loop and MPC (mean executed cost, successes), MPC's
    change and whether closed loop pays."""
    lines = ["Executed cost, metres (mean over seeds) and folds (success count / seeds); MPC at the open "
             f"loop's planning rollouts; Welch's p on the costs. Closed loop pays: {PAYS_POINTS:.0f} points more "
             f"folds, or a {100 * PAYS_COST:.0f}% lower cost with p < {PAYS_P:g}.", "",
             "| task | execution | open loop | MPC | success, MPC − open | cost, MPC vs open | p | closed loop pays |",
             "|---|---|---|---|---|---|---|---|"]
    order = ["nominal"] + [e for f in FACTORS for e in sorted({r["execution"] for r in rows if r["factor"] == f},
                                                              key=lambda e: float(e[len(f):]))]
    for task in dict.fromkeys(r["task"] for r in rows):
        for ex in order:
            c = compare(rows, task, ex)
            if c is None:
                continue
            arm = lambda a: f"{c[a][0]:.4f} ({c[a][1]}/{c[a][2]})"  # noqa: E731
            change = "n/a" if not math.isfinite(c["change"]) else f"{100 * c['change']:+.0f}%"
            p = "n/a" if not math.isfinite(c["p"]) else f"{c['p']:.2g}"
            lines.append(f"| {task} | {ex} | {arm('open')} | {arm('mpc')} | {c['points']:+.0f} points | "
                         f"{change} | {p} | {'**yes**' if c['pays'] else 'no'} |")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> Path:
    """Executed cost against each factor's value (one panel per task x factor), one line
    per arm with +- one standard deviation over seeds; the nominal execution's mean dashed."""
    from ..plot import _plt, _save

    plt = _plt()
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    factors = [f for f in FACTORS if any(r["factor"] == f for r in rows)]
    arms = [a for a in ARMS if any(r["arm"] == a for r in rows)]
    colours = {"open": "tab:blue", "mpc": "tab:orange", "mpc_reextract": "tab:green"}
    fig, axes = plt.subplots(len(tasks), max(1, len(factors)), figsize=(3.4 * max(1, len(factors)), 2.9 * len(tasks)),
                             squeeze=False)
    for i, task in enumerate(tasks):
        for j, factor in enumerate(factors or [None]):
            ax = axes[i][j]
            for arm in arms:
                nominal = [float(r["final_cost"]) for r in rows if (r["task"], r["arm"], r["factor"]) == (task, arm, "nominal")]
                if nominal:
                    ax.axhline(stats(nominal)[0], color=colours[arm], linestyle="--", linewidth=1)
                pts = sorted({float(r["value"]) for r in rows if (r["task"], r["factor"]) == (task, factor)})
                s = [stats([r["final_cost"] for r in rows if (r["task"], r["arm"], r["factor"]) == (task, arm, factor)
                            and float(r["value"]) == v]) for v in pts]
                if pts:
                    ax.errorbar(pts, [m for m, _, _ in s], yerr=[d for _, d, _ in s], marker="o", capsize=3,
                                color=colours[arm], label=ARM_LABELS[arm])
            if factor in ("stiffness", "mass"):
                ticks = sorted({1.0, *(float(r["value"]) for r in rows if r["factor"] == factor)})
                ax.set_xscale("log")
                ax.set_xticks(ticks, [f"{t:g}x" for t in ticks])
                ax.minorticks_off()
                ax.set_xlim(ticks[0] / 1.25, ticks[-1] * 1.25)
            ax.set_xlabel({"stiffness": "stiffness scale", "friction": "ground friction", "mass": "mass scale",
                           None: ""}[factor])
            ax.set_ylabel("executed cost (m)")
            ax.set_title(task, fontsize=9)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, title="dashed: nominal", title_fontsize=7)
    fig.suptitle("Open loop vs MPC under model mismatch (mean ± std over seeds)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def main(argv: list[str] | None = None) -> int:
    done = study_main(argv, DEFAULTS, __doc__, make_cells, "mismatch study", "mismatch")
    if done is None:
        return 2
    opts, out_dir, cells, records, failed = done
    rows = [row(r) for r in records]
    write_csv(out_dir / "mismatch.csv", rows, COLUMNS)
    if rows and opts["plot"]:
        plot(rows, out_dir / "figures" / "mismatch.png")
    print(markdown_table(rows))
    return finish(records, cells, failed, out_dir)


if __name__ == "__main__":
    sys.exit(main())
