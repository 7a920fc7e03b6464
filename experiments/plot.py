"""The sweep's figures: ``python -m experiments.plot dir=SWEEP_DIR [csv=PATH] [out=DIR]``.

``csv``: the sweep CSV (default SWEEP_DIR/results.csv, aggregated if missing); ``out``: the
figure directory (default SWEEP_DIR/figures). Written atomically (PNG):

- ``fig7_cost_per_iteration.png`` (paper Fig. 7): per task, the best cost after each CEM
  iteration for each CEM planner, the mean over seeds with a 95% Student-t confidence band
  (:func:`experiments.aggregate.mean_ci`); the scripted policy, which has no iterations, is
  a horizontal line at its mean cost. Multi-subgoal tasks show their last subgoal.
- ``final_cost.png``: per task, each planner's executed final cost, every seed as a dot
  and the mean with its 95% t interval.
- ``fig4_simplification.png`` (paper Fig. 4): per task, the simplification error against
  N_S, the goal, and the key particles on the goal (for a rope, the simplified polyline
  through them).
- ``plan_snapshots.png``: per task, the start, the goal and each planner's final state
  (the run with the median final cost), top view coloured by height.

The first two come from the CSV alone. The last two also read each run's ``plan.npz``
for the geometry (positions only; nothing is simulated again): they show only the runs
whose directory is under SWEEP_DIR (rows carried from an earlier table by
``experiments.aggregate keep=...`` have none), and are skipped, with a message, when no run
directory is there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .aggregate import floats, ints, mean_ci, ok_rows, read_csv

PLANNER_STYLE = {
    "cem_simple": ("CEM(Simple)", "tab:blue"),
    "cem_original": ("CEM(Original)", "tab:orange"),
    "cem_random": ("CEM(Random)", "tab:green"),
    "scripted": ("Scripted", "black"),
    "cem_grad": ("CEM+grad", "tab:purple"),
}
TASK_ORDER = ["rope_straighten", "rope_fold", "cloth_diagonal_fold", "cloth_side_fold", "cloth_reflective_fold",
              "cloth_underneath_fold"]


def planner_label(p: str) -> str:
    return PLANNER_STYLE.get(p, (p, None))[0]


def _color(p: str):
    return PLANNER_STYLE.get(p, (p, "tab:gray"))[1]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, dpi: int = 100) -> Path:
    from kp_warp.io import atomic_savefig

    out = atomic_savefig(path, fig, dpi=dpi)
    _plt().close(fig)
    return out


def _ordered(values, order):
    values = list(dict.fromkeys(values))
    return [v for v in order if v in values] + sorted(v for v in values if v not in order)


def tasks_of(rows):
    return _ordered((r["task"] for r in rows), TASK_ORDER)


def planners_of(rows):
    return _ordered((r["planner"] for r in rows), list(PLANNER_STYLE))


def _grid(n: int, plt, w: float = 4.2, h: float = 3.2):
    cols = min(3, n)
    rows = -(-n // cols)
    # at least 6.5 inches wide, so that the figure's title fits above a single panel
    fig, axes = plt.subplots(rows, cols, figsize=(max(w * cols, 6.5), h * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def history_matrix(histories: list[np.ndarray]) -> np.ndarray:
    """(runs, iterations): shorter histories (an early stop) are padded with their last value,
    which is what an elitist CEM's best-so-far cost stays at."""
    n = max(len(h) for h in histories)
    return np.stack([np.pad(h, (0, n - len(h)), mode="edge") if len(h) else np.full(n, np.nan)
                     for h in histories])


def _scale_note(rows) -> str:
    r = rows[0]
    return f"{r['particles']} particles, population {r['population']}, {len({x['seed'] for x in rows})} seeds"


def plot_cost_per_iteration(rows: list[dict], path: Path, level: float = 0.95) -> Path:
    """Paper Fig. 7: mean best cost per CEM iteration with a t band; scripted as a line."""
    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    tasks = tasks_of(rows)
    fig, axes = _grid(len(tasks), plt)
    for ax, task in zip(axes, tasks):
        tr = [r for r in rows if r["task"] == task]
        for p in planners_of(tr):
            pr = [r for r in tr if r["planner"] == p]
            hs = [floats(r["cost_history"]) for r in pr]
            label, color = planner_label(p), _color(p)
            if p == "scripted" or max(len(h) for h in hs) <= 1:
                costs = np.array([h[-1] if len(h) else float(r["plan_cost"] or "nan") for h, r in zip(hs, pr)])
                m, lo, hi, n = mean_ci(costs, level)
                ax.axhline(float(m), color=color, ls="--", lw=1.5, label=f"{label} (n={int(n)})")
                if np.isfinite(lo):
                    ax.axhspan(float(lo), float(hi), color=color, alpha=0.08, lw=0)
                continue
            h = history_matrix(hs)
            m, lo, hi, n = mean_ci(h, level, axis=0)
            it = np.arange(1, h.shape[1] + 1)
            ax.plot(it, m, color=color, lw=1.8, label=f"{label} (n={int(n.max())})")
            ax.fill_between(it, lo, hi, color=color, alpha=0.2, lw=0)
        ax.set_title(f"{task}\n({_scale_note([r for r in tr if r['planner'] != 'scripted'] or tr)})", fontsize=9)
        ax.set_xlabel("CEM iteration")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel("best cost (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Best cost per CEM iteration: mean and {level:.0%} t-interval over seeds", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def plot_final_costs(rows: list[dict], path: Path, level: float = 0.95) -> Path:
    """Each planner's executed final cost: seeds as dots, mean with its t interval."""
    plt = _plt()
    tasks = tasks_of(rows)
    fig, axes = _grid(len(tasks), plt, w=4.0, h=3.0)
    rng = np.random.default_rng(0)
    for ax, task in zip(axes, tasks):
        tr = [r for r in rows if r["task"] == task]
        ps = planners_of(tr)
        for i, p in enumerate(ps):
            c = np.array([float(r["final_cost"]) for r in tr if r["planner"] == p])
            m, lo, hi, n = mean_ci(c, level)
            ax.scatter(i + rng.uniform(-0.12, 0.12, len(c)), c, s=10, color=_color(p), alpha=0.5)
            yerr = None if not np.isfinite(lo) else [[m - lo], [hi - m]]
            ax.errorbar([i + 0.3], [m], yerr=yerr, fmt="o", color=_color(p), capsize=4, ms=5)
        ax.set_xticks(range(len(ps)))
        ax.set_xticklabels([planner_label(p) for p in ps], rotation=20, fontsize=8)
        ax.set_title(task, fontsize=9)
        ax.set_ylabel("final cost (m)")
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"Executed final cost: seeds (dots), mean and {level:.0%} t-interval (bars)", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _load_plan(sweep_dir: Path, row: dict):
    path = sweep_dir / row["run_dir"] / "plan.npz"
    if not path.exists():
        return None
    with np.load(path) as f:
        return {k: f[k] for k in ("states", "goal_q", "start_q", "rest_q", "kind") if k in f}


def _top(ax, q: np.ndarray, kind: str, vmax: float, faint: bool = False, s=None):
    """Top view (x, z), coloured by height y, as in ``kp_warp.viz``."""
    if s is None:  # cloth dots shrink with the particle count so the sheet reads as a surface
        s = 10.0 if kind == "rope" else float(np.clip(2000.0 / len(q), 0.5, 12.0))
    if faint:
        ax.scatter(q[:, 0], q[:, 2], s=s, color="0.85", zorder=0, lw=0)
        return None
    if kind == "rope":
        ax.plot(q[:, 0], q[:, 2], "-", color="0.5", lw=0.8, zorder=1)
    return ax.scatter(q[:, 0], q[:, 2], c=q[:, 1], s=s, cmap="viridis", vmin=0.0, vmax=vmax, zorder=2, lw=0)


def _frame(ax, qs, title):
    q = np.concatenate([x.reshape(-1, 3) for x in qs])
    q = q[np.all(np.isfinite(q), axis=1)]
    lo, hi = q.min(0), q.max(0)
    pad = 0.05 * max(hi[0] - lo[0], hi[2] - lo[2]) + 0.01
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[2] - pad, hi[2] + pad)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("z (m)", fontsize=7)
    ax.tick_params(labelsize=6)


def _median_run(rows: list[dict]) -> dict:
    c = np.array([float(r["final_cost"]) for r in rows])
    c = np.where(np.isfinite(c), c, np.inf)
    return rows[int(np.argsort(c, kind="stable")[(len(c) - 1) // 2])]


def plot_simplification(rows: list[dict], sweep_dir: Path, path: Path) -> Path | None:
    """Paper Fig. 4: error curve, goal, and key particles for each task (last subgoal)."""
    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    tasks = tasks_of(rows)
    picked = []
    for task in tasks:
        tr = sorted((r for r in rows if r["task"] == task), key=lambda r: (r["planner"] != "cem_simple", r["seed"]))
        plan = next(((r, pl) for r in tr if (pl := _load_plan(sweep_dir, r)) is not None), None)
        picked.append((task, tr[0], plan))
    if all(p[2] is None for p in picked):
        return None
    fig, axes = plt.subplots(3, len(tasks), figsize=(max(3.1 * len(tasks), 7.5), 8.4), squeeze=False)
    for j, (task, row, plan) in enumerate(picked):
        ax = axes[0, j]
        err = floats(row["error_history"])
        counts = ints(row.get("element_counts", ""))
        kind = row["kind"]
        if len(counts) == len(err) and len(err):
            x, xlabel = np.array(counts), "N_S (rope: corners; cloth: triangles)"
            if row["n_elements"]:
                ax.axvline(int(row["n_elements"]), color="0.4", ls=":", lw=1, label=f"chosen N_S = {row['n_elements']}")
        else:
            # results.json without element_counts: Alg. 1 grows N_S from 2, but not by one
            # at a time for a cloth, so the model's N_S is only known for the chosen one.
            x, xlabel = np.arange(1, len(err) + 1), "Alg. 1 step (models tried, N_S growing)"
            ax.plot([], [], " ", label=f"chosen N_S = {row['n_elements']}")
        ax.plot(x, err * 1000.0, "o-", ms=3, color="tab:red")
        ax.legend(fontsize=7)
        ax.set_xlabel(xlabel, fontsize=7)
        ax.set_ylabel("error (mm)", fontsize=7)
        ax.set_ylim(bottom=0.0, top=max(1e-3, 1.1 * float(np.nanmax(err, initial=0.0)) * 1000.0))
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{task}\nsimplification error", fontsize=8)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
        if plan is None:
            for ax in axes[1:, j]:
                ax.text(0.5, 0.5, "plan.npz not found", ha="center", va="center", transform=ax.transAxes)
                ax.set_axis_off()
            continue
        r, pl = plan
        goal = pl["goal_q"]
        key = np.array(ints(row["key_particles"]), dtype=int)
        vmax = max(0.03, float(np.nanmax(goal[:, 1])))
        _top(axes[1, j], goal, kind, vmax)
        _frame(axes[1, j], [goal], "goal (colour: height)")
        ax = axes[2, j]
        _top(ax, goal, kind, vmax, faint=True)
        if kind == "rope" and len(key):
            ax.plot(goal[np.sort(key), 0], goal[np.sort(key), 2], "-", color="tab:blue", lw=1.2,
                    label="simplified model")
        if len(key):
            ax.scatter(goal[key, 0], goal[key, 2], marker="^", s=45, facecolor="tab:blue", edgecolor="k",
                       zorder=3, label=f"{len(key)} key particles")
        ax.legend(fontsize=6, loc="best")
        _frame(ax, [goal], "key particles on the goal")
    fig.suptitle("Model simplification (paper Fig. 4): error curve, goal, key particles (top view)", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def snapshot_runs(rows: list[dict], sweep_dir: Path) -> dict:
    """The run each snapshot panel shows: (task, planner) -> (row, plan or None, title note).

    The run with the median final cost over every row of that task and planner. Where its
    directory is not under ``sweep_dir`` (a row carried by ``experiments.aggregate keep=...``),
    the median of the runs that are, with a note for the panel's title that says so."""
    out = {}
    for task in tasks_of(rows):
        for p in planners_of(rows):
            pr = [r for r in rows if r["task"] == task and r["planner"] == p]
            if not pr:
                continue
            r = _median_run(pr)
            plan, note = _load_plan(sweep_dir, r), ""
            here = plan_rows(pr, sweep_dir)
            if plan is None and here:
                r = _median_run(here)
                plan, note = _load_plan(sweep_dir, r), f", median of the {len(here)} of {len(pr)} runs here"
            out[task, p] = (r, plan, note)
    return out


def plot_plan_snapshots(rows: list[dict], sweep_dir: Path, path: Path) -> Path | None:
    """Start, goal and each planner's final state (median-cost seed), one row per task with
    any run directory here (:func:`snapshot_runs`)."""
    plt = _plt()
    planners = planners_of(rows)
    picked = snapshot_runs(rows, sweep_dir)
    tasks = [t for t in tasks_of(rows) if any(v[1] is not None for k, v in picked.items() if k[0] == t)]
    grid = {k: v[:2] for k, v in picked.items()}
    of_here = {k: v[2] for k, v in picked.items()}
    if all(v[1] is None for v in grid.values()):
        return None
    cols = 2 + len(planners)
    fig, axes = plt.subplots(len(tasks), cols, figsize=(2.3 * cols, 2.4 * len(tasks)), squeeze=False)
    sc = None
    for i, task in enumerate(tasks):
        plans = [grid.get((task, p), (None, None)) for p in planners]
        ref = next((pl for _, pl in plans if pl is not None), None)
        if ref is None:
            for ax in axes[i]:
                ax.set_axis_off()
            continue
        kind = str(ref["kind"])
        goal, start = ref["goal_q"], ref["start_q"]
        finals = [pl["states"][-1] for _, pl in plans if pl is not None]
        vmax = max(0.03, float(np.nanmax(np.concatenate([goal[:, 1]] + [f[:, 1] for f in finals]))))
        qs = [goal, start] + finals
        sc = _top(axes[i, 0], start, kind, vmax)
        _frame(axes[i, 0], qs, f"{task}\nstart")
        _top(axes[i, 1], goal, kind, vmax)
        _frame(axes[i, 1], qs, "goal")
        for j, (p, (r, pl)) in enumerate(zip(planners, plans)):
            ax = axes[i, 2 + j]
            if pl is None:
                ax.set_axis_off()
                continue
            _top(ax, goal, kind, vmax, faint=True)
            _top(ax, pl["states"][-1], kind, vmax)
            _frame(ax, qs, f"{planner_label(p)} seed {r['seed']}{of_here.get((task, p), '')}\n"
                           f"final cost {float(r['final_cost']):.4f} m")
    fig.suptitle("Plans: start, goal (grey under each final) and final state of the median-cost seed; "
                 "top view", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.91, 1))
    if sc is not None:
        cax = fig.add_axes((0.925, 0.2, 0.012, 0.6))
        fig.colorbar(sc, cax=cax, label="height y (m)")
    return _save(fig, path, dpi=72)


def plan_rows(rows: list[dict], sweep_dir: Path) -> list[dict]:
    """The rows whose run directory under ``sweep_dir`` holds a ``plan.npz``."""
    return [r for r in rows if (Path(sweep_dir) / r["run_dir"] / "plan.npz").exists()]


def plot_sweep(sweep_dir, csv_path=None, out_dir=None) -> list[Path]:
    """Every figure of a sweep; returns the paths written."""
    sweep_dir = Path(sweep_dir)
    csv_path = Path(csv_path) if csv_path else sweep_dir / "results.csv"
    if not csv_path.exists():
        from .aggregate import aggregate

        csv_path = aggregate(sweep_dir)
    rows = ok_rows(read_csv(csv_path))
    if not rows:
        raise ValueError(f"{csv_path} holds no finished run")
    out = Path(out_dir) if out_dir else sweep_dir / "figures"
    written = [plot_cost_per_iteration(rows, out / "fig7_cost_per_iteration.png"),
               plot_final_costs(rows, out / "final_cost.png")]
    # the figures drawn from plan.npz see only the runs whose directory is here: rows carried
    # from an earlier table (experiments.aggregate keep=...) have none
    with_plan = plan_rows(rows, sweep_dir)
    if 0 < len(with_plan) < len(rows):
        print(f"the plan figures show the {len(with_plan)} of {len(rows)} runs whose plan.npz is under {sweep_dir} "
              f"(tasks: {', '.join(tasks_of(with_plan))})")
    for name, fn in (("fig4_simplification.png", plot_simplification), ("plan_snapshots.png", plot_plan_snapshots)):
        # the snapshots pick each median over every row, and fall back to the runs here
        p = fn(rows if fn is plot_plan_snapshots else with_plan, sweep_dir, out / name) if with_plan else None
        if p is None:
            print(f"skipped {name}: no run directory with plan.npz under {sweep_dir}")
        else:
            written.append(p)
    return written


OPTIONS = {"dir": str, "csv": str, "out": str}
"""The command's keys (the module docstring)."""


def main(argv=None) -> None:
    from .common import parse_options

    a = parse_options(argv, OPTIONS, __doc__, required=("dir",))
    for p in plot_sweep(a["dir"], a["csv"], a["out"]):
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
