"""Sweep tooling: aggregation to CSV, confidence intervals, figures from the CSV, RESULTS.md,
the sweep command line, and resuming an interrupted multirun."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from experiments import aggregate as agg
from experiments import make_results, plot, sweep

REPO = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"


# --- synthetic sweeps ---------------------------------------------------------------

def _rope_goal(n=41):
    s = np.linspace(0, 0.5, n)
    return np.stack([s - 0.25, np.full(n, 0.01), 0.1 * np.sin(6 * s)], axis=1)


def _cloth_goal(dim=6):
    r, c = np.meshgrid(np.arange(dim), np.arange(dim), indexing="ij")
    q = np.stack([c.ravel() * 0.00625, np.full(dim * dim, 0.005), r.ravel() * 0.00625], axis=1)
    q[c.ravel() < dim // 2, 1] += 0.05
    return q


def write_run(sweep_dir: Path, task: str, planner: str, seed: int, final_cost: float, iters: int = 5,
              kind: str | None = None, with_plan: bool = True, n_elements: int = 4, key=(0, 13, 27, 40)):
    """One run dir as experiments.run leaves it: config.yaml, plan.npz, results.json."""
    kind = kind or ("rope" if task.startswith("rope") else "cloth")
    d = sweep_dir / task / planner / f"seed{seed}"
    d.mkdir(parents=True)
    goal = _rope_goal() if kind == "rope" else _cloth_goal()
    n = len(goal)
    key = [k for k in key if k < n]
    scripted = planner == "scripted"
    hist = [final_cost] if scripted else list(final_cost * (1 + 2.0 * np.exp(-np.arange(iters))))
    (d / "config.yaml").write_text(f"task:\n  name: {task}\n  horizon: 20\nplanner:\n  name: {planner}\n"
                                   f"  cem:\n    elites: 4\nseed: {seed}\npreset_name: synthetic\n")
    if with_plan:
        states = np.stack([goal + 0.01 * seed, goal + 0.001])
        np.savez(d / "plan.npz", states=states, goal_q=goal, start_q=goal + 0.02, rest_q=goal,
                 kind=np.array(kind), subgoal_goals=goal[None])
    sub = {"name": "goal", "key_particles": key, "n_candidates": len(key), "n_elements": n_elements,
           "error_history": list(np.geomspace(0.02, 0.001, n_elements - 1)), "simplify_seconds": 0.05,
           "element_counts": list(range(2, n_elements + 1)) if kind == "cloth" else [],
           "cost_history": hist, "iteration_seconds": [0.5] * len(hist), "plan_cost": hist[-1],
           "final_cost": final_cost, "rollouts": 8 * len(hist)}
    res = {"task": task, "planner": planner, "seed": seed, "device": "cpu", "preset": "synthetic", "kind": kind,
           "particles": n, "population": 1 if scripted else 8, "iterations": 1 if scripted else iters,
           "key_particles": key, "key_particles_per_subgoal": [key], "cost_history": hist,
           "final_cost": final_cost, "iteration_seconds": [0.5] * len(hist), "rollouts": 8 * len(hist),
           "wall_seconds": 3.0 + seed, "subgoals": [sub], "config_hash": f"h{seed}"}
    (d / "results.json").write_text(json.dumps(res))
    return d


MEANS = {"cem_simple": 0.02, "cem_original": 0.05, "cem_random": 0.08, "scripted": 0.04}


def synthetic_sweep(root: Path, seeds=4, with_plan=True, tasks=("rope_fold", "cloth_side_fold")) -> Path:
    rng = np.random.default_rng(1)
    for t in tasks:
        for p, m in MEANS.items():
            if t.startswith("cloth") and p == "cem_original":
                m = 0.01  # a disagreement with the paper, on purpose
            for s in range(seeds):
                write_run(root, t, p, s, float(m + 0.005 * rng.standard_normal()), with_plan=with_plan,
                          n_elements=4 if t == "rope_fold" else 7)
    failed = root / "rope_fold" / "cem_simple" / "seed99"
    (failed / ".hydra").mkdir(parents=True)
    (failed / ".hydra" / "config.yaml").write_text("task:\n  name: rope_fold\nplanner:\n  name: cem_simple\nseed: 99\n")
    (failed / ".hydra" / "overrides.yaml").write_text("[]\n")
    (failed / "failed.json").write_text(json.dumps({"error": "RuntimeError: went non-finite"}))
    unfinished = root / "rope_fold" / "scripted" / "seed98" / ".hydra"
    unfinished.mkdir(parents=True)
    (unfinished / "overrides.yaml").write_text("[]\n")
    return root


# --- aggregation --------------------------------------------------------------------

def test_aggregate_one_row_per_run(tmp_path):
    sd = synthetic_sweep(tmp_path / "sw")
    out = agg.aggregate(sd)
    assert out == sd / "results.csv"
    assert not [p for p in sd.iterdir() if p.name.startswith(".results.csv")], "temporary file left behind"
    rows = agg.read_csv(out)
    assert list(rows[0]) == agg.COLUMNS
    assert len(rows) == 2 * 4 * 4 + 2
    status = {r["run_dir"]: r["status"] for r in rows}
    assert status["rope_fold/cem_simple/seed99"] == "failed"
    assert status["rope_fold/scripted/seed98"] == "unfinished"
    failed = next(r for r in rows if r["status"] == "failed")
    assert failed["error"] == "RuntimeError: went non-finite" and failed["seed"] == "99"
    ok = agg.ok_rows(rows)
    assert len(ok) == 32
    # runs made before planner.warm_start existed started from mean 0; the scripted policy has no first mean
    assert {r["warm_start"] for r in ok if r["planner"] != "scripted"} == {"none"}
    assert {r["warm_start"] for r in ok if r["planner"] == "scripted"} == {""}
    r = next(r for r in ok if r["task"] == "rope_fold" and r["planner"] == "cem_random" and r["seed"] == "2")
    res = json.loads((sd / r["run_dir"] / "results.json").read_text())
    np.testing.assert_allclose(agg.floats(r["cost_history"]), res["cost_history"], rtol=1e-7)
    np.testing.assert_allclose(agg.floats(r["error_history"]), res["subgoals"][0]["error_history"], rtol=1e-5)
    assert float(r["final_cost"]) == pytest.approx(res["final_cost"], rel=1e-7)
    assert agg.ints(r["key_particles"]) == res["key_particles"]
    assert r["n_key_particles"] == "4" and r["n_elements"] == "4" and r["elites"] == "4" and r["horizon"] == "20"
    assert r["element_counts"] == ""  # rope runs here did not record them
    cloth = next(r for r in ok if r["task"] == "cloth_side_fold")
    assert agg.ints(cloth["element_counts"]) == list(range(2, 8))
    assert float(r["mean_iteration_seconds"]) == pytest.approx(0.5)
    assert r["rollouts"] == "40" and r["population"] == "8" and r["iterations"] == "5"


def test_aggregate_serialises_inf_and_reads_it_back(tmp_path):
    write_run(tmp_path, "rope_fold", "cem_simple", 0, float("inf"))
    rows = agg.read_csv(agg.aggregate(tmp_path))
    assert rows[0]["final_cost"] == "inf" and np.isinf(agg.floats(rows[0]["cost_history"])).all()


def test_aggregate_keep_carries_the_runs_whose_directories_are_gone(tmp_path):
    # the earlier sweep: 2 tasks x 4 planners x seeds 0-3, aggregated, then its run dirs lost
    old = agg.read_csv(agg.aggregate(synthetic_sweep(tmp_path / "old")))
    table = tmp_path / "sweep.csv"
    shutil.copy(tmp_path / "old" / "results.csv", table)
    # the new directory: seeds 4-5 of one task, and seed 0 of one arm again (it must win)
    new = tmp_path / "new"
    for s in (4, 5):
        for p in MEANS:
            write_run(new, "cloth_side_fold", p, s, 0.03 + 0.001 * s)
    write_run(new, "rope_fold", "cem_simple", 0, 0.5)
    rows = agg.read_csv(agg.aggregate(new, keep=table))
    assert list(rows[0]) == agg.COLUMNS
    key = lambda r: (r["task"], r["planner"], r["seed"])  # noqa: E731
    assert len({key(r) for r in rows}) == len(rows), "a run appears twice"
    old_ok = {key(r): r for r in agg.ok_rows(old)}
    assert len(rows) == len(old_ok) + 8  # seeds 4-5 added; rope_fold cem_simple seed 0 replaced, not added
    by = {key(r): r for r in rows}
    assert float(by["rope_fold", "cem_simple", "0"]["final_cost"]) == pytest.approx(0.5)
    carried = by["rope_fold", "cem_random", "2"]
    assert carried == {c: old_ok["rope_fold", "cem_random", "2"][c] for c in agg.COLUMNS}
    assert not (new / carried["run_dir"]).exists()
    # the failed and unfinished runs of the earlier table are not carried
    assert {r["status"] for r in rows} == {"ok"}
    # the plan figures draw only the runs that are here; the CSV figures draw them all
    written = plot.plot_sweep(new)
    assert sorted(p.name for p in written) == ["fig4_simplification.png", "fig7_cost_per_iteration.png",
                                                "final_cost.png", "plan_snapshots.png"]
    assert {r["task"] for r in plot.plan_rows(rows, new)} == {"cloth_side_fold", "rope_fold"}
    assert len(plot.plan_rows(rows, new)) == 9
    # a snapshot shows the median over all rows where its run is here, else the median of those here
    picked = plot.snapshot_runs(rows, new)
    side = sorted((r for r in rows if r["task"] == "cloth_side_fold" and r["planner"] == "cem_random"),
                  key=lambda r: float(r["final_cost"]))
    assert len(side) == 6
    r, plan, note = picked["cloth_side_fold", "cem_random"]
    true_median = side[2]
    assert not (new / true_median["run_dir"]).is_dir()  # seeds 4-5 cost 0.034-0.035, below the carried 0.08s
    assert r["seed"] == "4" and note == ", median of the 2 of 6 runs here" and plan is not None
    r, plan, note = picked["rope_fold", "cem_simple"]  # the median is a carried seed; only seed 0 is here
    assert r["seed"] == "0" and note == ", median of the 1 of 4 runs here" and plan is not None
    r, plan, note = picked["rope_fold", "cem_random"]  # no run of it here: no plan, no note
    assert plan is None and note == ""
    text = make_results.make_results(new, out=tmp_path / "R.md", docs=tmp_path / "docs").read_text()
    assert (f"Runs: {len(rows)} finished (0 failed or unfinished), 6 seeds (0–5); {len(rows) - 9} carried from an "
            "earlier table without their run directories, 9 with theirs.") in text
    assert "Drawn from the 9 runs whose directory is in the sweep (rope_fold, cloth_side_fold, seeds 0, 4, 5)" in text
    assert f"{len(rows) - 9} of the runs were carried from an earlier table" not in text  # no sweep.json here
    # a file that is not a sweep table is refused by name
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="bad.csv is not a sweep table"):
        agg.aggregate(new, keep=bad)
    with pytest.raises(FileNotFoundError, match="no such sweep table"):
        agg.aggregate(new, keep=tmp_path / "nope.csv")


# --- confidence intervals -----------------------------------------------------------

def test_mean_ci_matches_scipy_t_interval():
    rng = np.random.default_rng(0)
    x = rng.normal(1.0, 0.3, size=(10, 7))
    m, lo, hi, n = agg.mean_ci(x)
    ref_lo, ref_hi = stats.t.interval(0.95, 9, loc=x.mean(0), scale=stats.sem(x, axis=0))
    np.testing.assert_allclose(m, x.mean(0), rtol=1e-12)
    np.testing.assert_allclose(lo, ref_lo, rtol=1e-10)
    np.testing.assert_allclose(hi, ref_hi, rtol=1e-10)
    assert (n == 10).all()


def test_mean_ci_textbook_value_and_edge_cases():
    # n = 10, s = 1: half-width t_{0.975, 9} / sqrt(10) = 2.2622 / 3.1623 (statistics tables)
    x = np.array([-1.5, -1.0, -0.5, 0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 1.5])
    x = x / x.std(ddof=1)
    m, lo, hi, _ = agg.mean_ci(x)
    assert hi - m == pytest.approx(2.2622 / np.sqrt(10), abs=1e-4)
    # non-finite samples are dropped, one sample has no interval
    m, lo, hi, n = agg.mean_ci(np.array([1.0, 2.0, np.inf, np.nan, 3.0]))
    assert n == 3 and m == pytest.approx(2.0)
    assert (lo, hi) == pytest.approx(stats.t.interval(0.95, 2, loc=2.0, scale=stats.sem([1.0, 2.0, 3.0])))
    m, lo, hi, n = agg.mean_ci(np.array([4.0]))
    assert m == 4.0 and np.isnan(lo) and np.isnan(hi) and n == 1


def test_welch_ci_matches_scipy():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.02, 0.01, 10), rng.normal(0.05, 0.03, 7)
    d, lo, hi, p = agg.welch_ci(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False)
    ci = ref.confidence_interval(0.95)
    assert d == pytest.approx(a.mean() - b.mean())
    assert (lo, hi) == pytest.approx((ci.low, ci.high), rel=1e-9)
    assert p == pytest.approx(ref.pvalue, rel=1e-9)
    assert np.isnan(agg.welch_ci([1.0], [1.0, 2.0])[1])


# --- figures and RESULTS.md -----------------------------------------------------------

def _is_png(p: Path) -> bool:
    return p.read_bytes()[:8] == PNG


def test_plots_from_csv_alone(tmp_path):
    sd = synthetic_sweep(tmp_path / "sw", with_plan=False)
    csv_only = tmp_path / "only"
    csv_only.mkdir()
    shutil.copy(agg.aggregate(sd), csv_only / "results.csv")
    written = plot.plot_sweep(csv_only)
    names = sorted(p.name for p in written)
    assert names == ["fig7_cost_per_iteration.png", "final_cost.png"]
    for p in written:
        assert p.parent == csv_only / "figures" and _is_png(p) and p.stat().st_size < 500_000
    assert not [p for p in (csv_only / "figures").iterdir() if p.name.startswith(".")]


def test_plots_with_plan_geometry(tmp_path):
    sd = synthetic_sweep(tmp_path / "sw")
    written = plot.plot_sweep(sd)
    assert sorted(p.name for p in written) == ["fig4_simplification.png", "fig7_cost_per_iteration.png",
                                                "final_cost.png", "plan_snapshots.png"]
    assert all(_is_png(p) and p.stat().st_size < 500_000 for p in written)


def test_history_matrix_pads_with_the_last_best_cost():
    h = plot.history_matrix([np.array([3.0, 2.0, 1.0]), np.array([5.0, 4.0])])
    np.testing.assert_array_equal(h, [[3, 2, 1], [5, 4, 4]])


def test_make_results_states_scale_verdicts_and_disagreements(tmp_path):
    sd = synthetic_sweep(tmp_path / "sw")
    agg.aggregate(sd)
    plot.plot_sweep(sd)
    (sd / "sweep.json").write_text(json.dumps({"invocations": [{"wall_seconds": 600.0, "n_jobs": 2}]}))
    out = make_results.make_results(sd, out=tmp_path / "RESULTS.md", docs=tmp_path / "docs")
    text = out.read_text()
    assert (tmp_path / "docs" / "figures" / "sweep_fig7_cost_per_iteration.png").exists()
    assert (tmp_path / "docs" / "results" / "sweep.csv").exists()
    assert "](docs/figures/sweep_fig7_cost_per_iteration.png)" in text
    assert "10.8 s" in text and "171.3 s" in text and "0.125 s" in text and "0.73 s" in text
    assert "10.0 min" in text  # the sweep's wall time from sweep.json
    # rope_fold: 4 key particles, as the paper; cloth side fold: 7 triangles, not 6
    assert "| rope_fold | 41 | 4 key particles | 4 | 4 | agrees |" in text
    assert "**differs** (median 7 vs 6 triangles)" in text
    # synthetic cloth: CEM(Original) is made better than CEM(Simple), which must be called out
    dis = text.split("## Where we disagree with the paper")[1].split("## ")[0]
    assert "cloth_side_fold: the paper says CEM(Simple) reaches a lower cost than CEM(Original)" in dis
    assert "rope_fold: the paper says" not in dis
    assert "Winner: **CEM(Simple)**" in text and "Winner: **CEM(Original)**" in text
    assert "failed RuntimeError: went non-finite" in text
    assert "written by hand" not in text   # no notes file under this docs folder, no note=
    # a note, when given, is shown under the header and marked as hand-written
    noted = make_results.make_results(sd, out=tmp_path / "NOTED.md", docs=tmp_path / "docs",
                                      note="these runs predate the fidelity fix").read_text()
    assert "- Note, written by hand: these runs predate the fidelity fix" in noted.split("## Provenance")[1]


def test_success_counts_runs_within_five_percent_of_the_object_size():
    rows = [{"task": "t", "planner": "p", "final_cost": c, "object_size_m": "0.5"} for c in ("0.02", "0.025", "0.03")]
    rows.append({"task": "t", "planner": "p", "final_cost": "0.001", "object_size_m": ""})  # size unknown: left out
    k, n, pct = make_results.success(rows, "t", "p")
    assert (k, n) == (2, 3)  # 0.02 and 0.025 are <= 0.05 x 0.5 m; 0.03 is not
    assert pct == pytest.approx((0.02 + 0.025 + 0.03) / 3 / 0.5 * 100)
    assert make_results.success(rows, "t", "other")[1] == 0
    table = "\n".join(make_results.success_section(rows[:3]))
    assert "| t | 0.500 | 2/3 (5%) |" in table


def test_mpc_section_computes_the_targets(tmp_path):
    """The MPC and coarse tables of RESULTS.md from hand-made study CSVs: MPC 38% below
    open loop under mismatch meets the 30% target; a coarse M that is 6x faster and 10%
    costlier meets the coarse target, one 2x faster does not."""
    d = tmp_path / "mpc"
    d.mkdir()
    head = "task,execution,arm,seed,final_cost,planning_seconds,replan_every,stretch_scale,bend_scale,mass_scale,friction\n"
    setting = {("nominal", "open"): ",1.0,1.0,1.0,", ("nominal", "mpc"): "3,1.0,1.0,1.0,",
               ("mismatched", "open"): ",0.6,0.8,1.2,0.4", ("mismatched", "mpc"): "3,0.6,0.8,1.2,0.4"}
    body = "".join(f"cloth_side_fold,{e},{a},{s},{c + 0.01 * s:.3f},1,{setting[e, a]}\n" for e, a, c in
                   [("nominal", "open", 0.10), ("nominal", "mpc", 0.09), ("mismatched", "open", 0.20),
                    ("mismatched", "mpc", 0.12)] for s in range(3))
    (d / "mpc.csv").write_text(head + body)
    (d / "coarse.csv").write_text("task,model,coarse_dim,planning_particles,particles,seed,final_cost,planning_seconds\n"
                                  "cloth_side_fold,full,,1600,1600,0,0.100,60\n"
                                  "cloth_side_fold,coarse,10,100,1600,0,0.110,10\n"
                                  "cloth_side_fold,coarse,25,625,1600,0,0.100,30\n")
    text = "\n".join(make_results.mpc_section(d, tmp_path / "docs", tmp_path))
    # sample standard deviations (ddof 1) of 0.20, 0.21, 0.22, as the study's own table
    assert "| cloth_side_fold | mismatched | 0.2100 ± 0.0100 | 0.1300 ± 0.0100 | -38.1% |" in text
    # the settings are the CSV's, not the study's defaults
    assert "0.6x stretch, 0.8x bend stiffness, 1.2x mass and ground friction 0.4" in text
    assert "MPC replans every 3 actions" in text
    assert ("- cloth_side_fold under mismatch; target (MPC's mean executed cost 30% below open loop's, or 30 points "
            "more success) **met**.") in text
    assert "| 10 x 10 | 100 | 0.1100 | 10.0 | 6.0x | +10% | 1 |" in text
    assert "**met at M = 10**" in text and (tmp_path / "docs" / "results" / "coarse.csv").exists()


def test_mpc_section_counts_folds_and_says_when_mpc_is_worse(tmp_path):
    """With the study's success column: the folded counts of each arm, a costlier MPC said
    to be above open loop (not "-x% below"), the success-rate target, and an empty coarse
    CSV said to be not run rather than a missed target."""
    d = tmp_path / "mpc"
    d.mkdir()
    head = "task,execution,arm,seed,final_cost,success,planning_seconds,replan_every\n"
    body = "".join(f"cloth_diagonal_fold,mismatched,{a},{s},{c + 0.001 * s:.4f},{ok(s)},1,5\n"
                   for a, c, ok in [("open", 0.020, lambda s: s < 2), ("mpc", 0.022, lambda s: s < 4)]
                   for s in range(5))
    (d / "mpc.csv").write_text(head + body)
    (d / "coarse.csv").write_text("task,model,coarse_dim,planning_particles,particles,seed,final_cost,planning_seconds\n")
    text = "\n".join(make_results.mpc_section(d, tmp_path / "docs", tmp_path))
    assert "| 2/5 | 4/5 |" in text
    assert "| +9.09% |" in text and "under mismatch: MPC's success rate +40 points against open loop's" in text
    assert "**met**" in text
    assert "not part of this study" in text and "**missed**" not in text and "coarse.png" not in text
    (d / "mpc.csv").write_text(head + body.replace(",True,", ",False,"))
    text = "\n".join(make_results.mpc_section(d, tmp_path / "docs", tmp_path))
    assert "| 0/5 | 0/5 |" in text and "success rate +0 points" in text and "**missed**" in text


def test_coarse_curve_from_its_own_dir_needs_both_arms_to_fold(tmp_path):
    """``coarse_dir`` replaces the MPC study's coarse curve (no mpc.csv needed): with a
    success column the table counts folds, and a fast, cheap coarse M meets the target only
    when it and the full cloth both fold in at least 90% of the seeds."""
    d = tmp_path / "coarse"
    d.mkdir()
    head = "task,model,coarse_dim,planning_particles,particles,seed,final_cost,success,planning_seconds,material\n"
    full = "".join(f"cloth_diagonal_fold,full,,1600,1600,{s},0.020,True,300,xpbd\n" for s in range(3))
    m15 = "".join(f"cloth_diagonal_fold,coarse,15,225,1600,{s},0.018,True,50,xpbd\n" for s in range(3))
    m10 = "".join(f"cloth_diagonal_fold,coarse,10,100,1600,{s},0.021,{s < 2},40,xpbd\n" for s in range(3))
    (d / "coarse.csv").write_text(head + full + m15 + m10)
    text = "\n".join(make_results.mpc_section(None, tmp_path / "docs", tmp_path, coarse_dir=d))
    assert "cloth material xpbd" in text and str(d) in text and "not part of these runs" in text
    assert "| 15 x 15 | 225 | 0.0180 | 50.0 | 6.0x | -10% | 3 | 3/3 |" in text
    assert "| 10 x 10 | 100 | 0.0210 | 40.0 | 7.5x | +5% | 3 | 2/3 |" in text
    assert "**met at M = 15**" in text                     # M = 10 folds 2 of 3: not both folding
    # a refined arm (planner.fine_iterations) is a line of its own, not merged into its M
    ref = "".join(f"cloth_diagonal_fold,coarse+fine1,10,100,1600,{s},0.019,True,55,xpbd\n" for s in range(3))
    (d / "coarse.csv").write_text(head + full + m10 + ref)
    text = "\n".join(make_results.mpc_section(None, tmp_path / "docs", tmp_path, coarse_dir=d))
    assert "| 10 x 10 | 100 | 0.0210 | 40.0 | 7.5x | +5% | 3 | 2/3 |" in text
    assert "| 10 x 10, then 1 iteration on the full cloth | 100 | 0.0190 | 55.0 | 5.5x | -5% | 3 | 3/3 |" in text
    assert "**met at M = 10 (then 1 on the full cloth)**" in text
    (d / "coarse.csv").write_text(head + full.replace("True", "False") + m15)
    text = "\n".join(make_results.mpc_section(None, tmp_path / "docs", tmp_path, coarse_dir=d))
    assert "**missed**" in text
    assert make_results.mpc_section(None, tmp_path / "docs", tmp_path, coarse_dir=tmp_path / "none") == []
    # a study run with mpc=false leaves a header-only mpc.csv: it is not a table, and never
    # replaces the MPC study's copy in docs/results
    (tmp_path / "docs" / "results" / "mpc.csv").write_text("the real one")
    (d / "mpc.csv").write_text("task,execution,arm,seed,final_cost,success,planning_seconds,replan_every\n")
    text = "\n".join(make_results.mpc_section(d, tmp_path / "docs", tmp_path))
    assert "| task | execution |" not in text and "not part of these runs" in text
    assert (tmp_path / "docs" / "results" / "mpc.csv").read_text() == "the real one"


def test_mismatch_section_says_where_closed_loop_pays(tmp_path):
    """The mismatch study's table in RESULTS.md, its CSV and figure copied, and the models
    under which MPC clears the bar named per task (the nominal one never counts)."""
    d = tmp_path / "mm"
    (d / "figures").mkdir(parents=True)
    (d / "figures" / "mismatch.png").write_bytes(b"png")
    head = "task,factor,value,execution,arm,seed,final_cost,success\n"
    rows = [("nominal", "", "nominal", "open", 0.02, True), ("nominal", "", "nominal", "mpc", 0.01, True),
            ("friction", "0.3", "friction0.3", "open", 0.10, False), ("friction", "0.3", "friction0.3", "mpc", 0.05, True),
            ("mass", "1.5", "mass1.5", "open", 0.02, True), ("mass", "1.5", "mass1.5", "mpc", 0.019, True)]
    body = "".join(f"cloth_side_fold,{f},{v},{e},{a},{s},{c + 0.001 * s},{ok}\n" for f, v, e, a, c, ok in rows
                   for s in range(2))
    (d / "mismatch.csv").write_text(head + body)
    text = "\n".join(make_results.mismatch_section(d, tmp_path / "docs", tmp_path))
    assert "| cloth_side_fold | friction0.3 | 0.1005 (0/2) | 0.0505 (2/2) | +100 points | -50% |" in text
    assert "- cloth_side_fold: closed loop pays under friction0.3 (2 compared)." in text
    assert (tmp_path / "docs" / "results" / "mismatch.csv").exists()
    assert (tmp_path / "docs" / "figures" / "mismatch.png").read_bytes() == b"png"
    assert make_results.mismatch_section(tmp_path / "none", tmp_path / "docs", tmp_path) == []


def test_mpc_section_says_when_the_csv_does_not_record_the_settings(tmp_path):
    d = tmp_path / "mpc"
    d.mkdir()
    (d / "mpc.csv").write_text("task,execution,arm,seed,final_cost,planning_seconds,replan_every\n"
                               "rope_fold,mismatched,mpc,0,0.1,1,4\nrope_fold,mismatched,open,0,0.2,1,\n")
    text = "\n".join(make_results.mpc_section(d, tmp_path / "docs", tmp_path))
    assert "settings this mpc.csv does not record" in text and "0.7x" not in text
    assert "MPC replans every 4 actions" in text


def test_verdict_words():
    a, b = np.array([1.0, 1.1, 0.9, 1.0]), np.array([2.0, 2.1, 1.9, 2.0])
    assert make_results.verdict(a, b)[0] == "agrees"
    assert make_results.verdict(b, a)[0] == "disagrees"
    assert make_results.verdict(a, a + 0.01)[0] == "agrees, not significant"


# --- the sweep command ------------------------------------------------------------------

def test_sweep_command_is_seed_major_with_a_stable_dir(tmp_path):
    opts, rest = sweep.parse_args(["sweep=s1", "tasks=rope_fold,cloth_side_fold", "planners=all", "seeds=3",
                                   "n_jobs=2", "planner.cem.iterations=3"])
    cmd = sweep.multirun_command(opts, rest)
    i = cmd.index("--multirun")
    assert cmd[i + 1:i + 4] == ["seed=0,1,2", "task=rope_fold,cloth_side_fold",
                                "planner=cem_simple,cem_original,cem_random,scripted"]
    assert f"hydra.sweep.dir={(Path('sweeps') / 's1').resolve()}" in cmd
    assert "hydra/launcher=joblib" in cmd and "hydra.launcher.n_jobs=2" in cmd and "workers=1" in cmd
    assert cmd[-1] == "planner.cem.iterations=3" and "preset=sweep" in cmd
    one = sweep.multirun_command(*sweep.parse_args(["seeds=0,5", "n_jobs=1", f"dir={tmp_path}"]))
    assert "seed=0,5" in one and "workers=1" not in one and f"hydra.sweep.dir={tmp_path.resolve()}" in one
    with pytest.raises(ValueError, match="unknown tasks"):
        sweep.multirun_command(*sweep.parse_args(["tasks=rope_knot"]))
    with pytest.raises(ValueError, match="seeds"):
        sweep.seed_list("ten")


def test_sweep_preset_composes_with_equal_budgets_and_the_cloth_warm_start():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(REPO / "conf"), version_base=None):
        budget = set()
        for planner in ("cem_simple", "cem_original", "cem_random"):
            for task, kind in (("rope_fold", "rope"), ("cloth_side_fold", "cloth")):
                cfg = compose("config", overrides=[f"task={task}", f"planner={planner}", "preset=sweep"])
                c = cfg.planner.cem
                budget.add((kind, c.population, c.elites, c.iterations))
                if kind == "cloth":
                    assert cfg.task.dim == 40
                budget.add((kind, c.sampler))
                budget.add((kind, cfg.planner.warm_start))
        assert budget == {("rope", 200, 20, 30), ("cloth", 100, 10, 10), ("rope", "paper"), ("cloth", "icem"),
                          ("rope", "none"), ("cloth", "scripted")}
        # the scripted planner takes no warm start, and the paper preset keeps mean 0
        cfg = compose("config", overrides=["task=cloth_side_fold", "planner=scripted", "preset=sweep"])
        assert "warm_start" not in cfg.planner
        cfg = compose("config", overrides=["task=cloth_side_fold", "planner=cem_simple", "preset=paper"])
        assert cfg.planner.warm_start == "none"
        cfg = compose("config", overrides=["task=cloth_side_fold", "planner=cem_simple", "preset=sweep",
                                           "planner.warm_start=none"])
        assert cfg.planner.warm_start == "none"


# --- resuming a multirun --------------------------------------------------------------

def _run_sweep(args, timeout=240):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "experiments.sweep", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _logs(sweep_dir: Path) -> str:
    return "".join(p.read_text() for p in sorted(sweep_dir.rglob("*.log")))


def _resume_check(sweep_dir: Path, args: list[str], n_runs: int):
    first = _run_sweep(args)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    results = sorted(sweep_dir.rglob("results.json"))
    results = [p for p in results if p.parent != sweep_dir]
    assert len(results) == n_runs, first.stdout[-2000:]
    mtimes = {p: p.stat().st_mtime_ns for p in results}
    # An interrupted sweep: one run lost its results.json (killed before its atomic write).
    lost = results[1]
    lost.unlink()
    second = _run_sweep(args)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert lost.exists()
    for p, t in mtimes.items():
        if p != lost:
            assert p.stat().st_mtime_ns == t, f"{p} was re-run although it had finished"
    assert _logs(sweep_dir).count("skipping:") == n_runs - 1
    rows = agg.read_csv(sweep_dir / "results.csv")
    assert len(rows) == n_runs and all(r["status"] == "ok" for r in rows)
    log = json.loads((sweep_dir / "sweep.json").read_text())
    assert len(log["invocations"]) == 2


def test_resume_reruns_only_unfinished_runs_stub(tmp_path):
    """Hydra joblib multirun through experiments.sweep, with a simulator-free entry point."""
    sd = tmp_path / "sw"
    _resume_check(sd, ["tasks=rope_fold", "planners=cem_simple,scripted", "seeds=2", "preset=tiny", "n_jobs=2",
                       f"dir={sd}", "plot=false", "entry=tests.fixtures.sweep_stub"], 4)


def test_resume_reruns_only_unfinished_runs_real(tmp_path):
    """The same with experiments.run at preset=tiny: 1 rope task x 2 planners x 2 seeds."""
    sd = tmp_path / "sw"
    _resume_check(sd, ["tasks=rope_straighten", "planners=cem_simple,scripted", "seeds=2", "preset=tiny",
                       "n_jobs=2", f"dir={sd}", "plot=false"], 4)


def test_the_preset_warm_start_keeps_run_hashes():
    """Making the warm start the sweep preset's cloth default left every finished run's
    hash as it was: a cloth CEM run hashes as one with ``planner.warm_start=scripted``
    given by hand, a rope run as one made before the preset had the key, and a cold cloth
    run as one made before the option existed (``planner.warm_start=none`` is left out)."""
    from hydra import compose, initialize_config_dir

    from experiments.run import config_hash

    with initialize_config_dir(str(REPO / "conf"), version_base=None):
        def h(*overrides):
            return config_hash(compose("config", overrides=["preset=sweep", *overrides]))

        cloth = ["task=cloth_diagonal_fold", "planner=cem_simple"]
        assert h(*cloth) == h(*cloth, "planner.warm_start=scripted")
        assert h(*cloth) != h(*cloth, "planner.warm_start=none")
        assert h(*cloth, "planner.warm_start=none") == h(*cloth, "planner.warm_start=none",
                                                         "~planner.budget.cloth.warm_start")
        rope = ["task=rope_fold", "planner=cem_random"]
        assert h(*rope) == h(*rope, "~planner.budget.cloth.warm_start")


def test_the_material_key_keeps_run_hashes():
    """``task.material`` at its default, jacobi, hashes as a run made before the
    key existed (the key deleted from the config); xpbd is another run."""
    from hydra import compose, initialize_config_dir

    from experiments.run import config_hash

    with initialize_config_dir(str(REPO / "conf"), version_base=None):
        def h(*overrides):
            return config_hash(compose("config", overrides=["preset=sweep", *overrides]))

        for task in ("cloth_diagonal_fold", "cloth_underneath_fold"):
            run = [f"task={task}", "planner=cem_simple"]
            assert h(*run) == h(*run, "~task.material")
            assert h(*run) != h(*run, "task.material=xpbd")


def test_studies_only_rewrites_the_study_sections_and_keeps_every_other_line(tmp_path):
    """``make_results studies_only=true`` (for a fresh clone, which has no run directories):
    the MPC / coarse section is replaced by the one the directories give, the mismatch
    section is added before ``## GPU``, every other line stays, and bad input is refused by
    name."""
    d = tmp_path / "mpc"
    d.mkdir()
    head = "task,execution,arm,seed,final_cost,success,planning_seconds,replan_every\n"
    (d / "mpc.csv").write_text(head + "".join(f"cloth_diagonal_fold,mismatched,{a},{s},{c},{s < k},1,5\n"
                                              for a, c, k in [("open", 0.020, 1), ("mpc", 0.010, 3)]
                                              for s in range(3)))
    page = tmp_path / "RESULTS.md"
    before = ["# Results", "", "header line", "", "## Timings", "", "kept timing line", "",
              make_results.STUDY_HEADINGS[0], "", "the old MPC table", "", "## GPU", "", "gpu line", "",
              "## Figures", "", "![x](x.png)"]
    page.write_text("\n".join(before))
    with pytest.raises(ValueError, match="give mpc="):
        make_results.update_study_sections(page, coarse_dir=d, docs=tmp_path / "docs")
    with pytest.raises(FileNotFoundError, match="no page"):
        make_results.update_study_sections(tmp_path / "none.md", mpc_dir=d, docs=tmp_path / "docs")
    with pytest.raises(ValueError, match="nothing to write"):
        make_results.update_study_sections(page, mpc_dir=tmp_path / "empty", docs=tmp_path / "docs")
    assert page.read_text() == "\n".join(before)   # a refused call leaves the page as it was
    make_results.update_study_sections(page, mpc_dir=d, docs=tmp_path / "docs")
    after = page.read_text().split("\n")
    assert "the old MPC table" not in after and after.count(make_results.STUDY_HEADINGS[0]) == 1
    assert "| 1/3 | 3/3 |" in "\n".join(after) and "regenerated at" in "\n".join(after)
    kept = [ln for ln in before if ln and ln != "the old MPC table"]
    assert [ln for ln in after if ln in kept] == kept   # every other line, in its order
    assert all(ln in after for ln in ("header line", "kept timing line", "gpu line", "![x](x.png)"))
    assert after.index(make_results.STUDY_HEADINGS[0]) < after.index("## GPU")
    # the mismatch section, absent before, goes before ## GPU
    mm = tmp_path / "mm"
    mm.mkdir()
    (mm / "mismatch.csv").write_text(
        "task,factor,value,execution,arm,seed,final_cost,final_fraction,success,planning_seconds\n"
        + "".join(f"cloth_diagonal_fold,friction,0.3,friction0.3,{a},{s},{c},0.1,{a == 'mpc'},1\n"
                  for a, c in [("open", 0.03), ("mpc", 0.01)] for s in range(3)))
    make_results.update_study_sections(page, mismatch_dir=mm, docs=tmp_path / "docs")
    after2 = page.read_text().split("\n")
    assert after2.index(make_results.STUDY_HEADINGS[1]) < after2.index("## GPU")
    assert "| 1/3 | 3/3 |" in "\n".join(after2)           # the MPC section kept from the previous call


def test_planned_on_says_which_cloth_the_plans_were_made_on():
    """The mismatch section's sentence on the planning cloth, from the CSV's columns; none
    for a CSV that predates them."""
    rows = [{"planner_model": "coarse", "coarse_dim": "15", "fine_iterations": "", "material": "xpbd"}]
    assert make_results.planned_on(rows) == (" The plans were made on a 15 x 15 cloth (`planner.model=coarse`); "
                                             "cloth material xpbd.")
    rows[0]["fine_iterations"] = "1"
    assert "refined by 1 CEM iteration(s) on the task's cloth" in make_results.planned_on(rows)
    assert make_results.planned_on([{"planner_model": "full", "material": ""}]) == " The plans were made on the task's own cloth."
    assert make_results.planned_on([{"task": "t"}]) == ""
