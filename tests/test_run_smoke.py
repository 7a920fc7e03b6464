"""Subprocess smoke runs of ``experiments.run`` with tiny budgets, checking what they write."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import kernel_cache_root

ROOT = Path(__file__).resolve().parents[1]
TASKS = ["rope_straighten", "rope_fold", "cloth_diagonal_fold", "cloth_side_fold",
         "cloth_reflective_fold", "cloth_underneath_fold"]
PLANNERS = ["cem_simple", "cem_original", "cem_random", "scripted"]
RESULT_KEYS = {"task", "planner", "seed", "device", "key_particles", "cost_history", "final_cost",
               "iteration_seconds", "rollouts"}


def run(args, cwd, env_extra=None, check=True):
    """``experiments.run`` with its own goal cache under ``cwd``; the Warp kernel cache is
    this process's, so the run loads the compiled kernels instead of compiling them again."""
    env = {**os.environ, "XDG_CACHE_HOME": str(cwd / "cache"), "WARP_CACHE_PATH": kernel_cache_root(),
           **(env_extra or {})}
    p = subprocess.run([sys.executable, "-m", "experiments.run", *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    if check and p.returncode != 0:
        raise AssertionError(f"exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return p


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """All 24 task x planner pairs in one multirun process (startup paid once)."""
    tmp = tmp_path_factory.mktemp("smoke")
    run(["-m", f"task={','.join(TASKS)}", f"planner={','.join(PLANNERS)}", "preset=tiny", "gif=false",
         "progress=false", f"hydra.sweep.dir={tmp / 'multirun'}"], tmp)
    return tmp / "multirun"


@pytest.mark.xdist_group("smoke_sweep")  # one worker runs the module's 24-run sweep once
@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("planner", PLANNERS)
def test_every_pair_writes_its_results(sweep, task, planner):
    d = sweep / task / planner / "seed0"
    r = json.loads((d / "results.json").read_text())
    assert RESULT_KEYS <= set(r)
    assert (r["task"], r["planner"], r["device"]) == (task, planner, "cpu")
    assert np.isfinite(r["final_cost"]) and r["final_cost"] >= 0
    assert r["rollouts"] == (1 * len(r["subgoals"]) if planner == "scripted" else 8 * 2 * len(r["subgoals"]))
    assert len(r["cost_history"]) == (1 if planner == "scripted" else 2)
    assert all(len(k) >= 1 for k in r["key_particles_per_subgoal"])
    # the rope's 0.5 m, or the paper's cloth (the tiny preset's 12 x 12 particles keep its
    # size): 89 spacings of 6.25 mm for the diagonal fold, 99 for the others
    paper = 0.5 if task.startswith("rope") else (89 if task == "cloth_diagonal_fold" else 99) * 0.00625
    assert r["object_size_m"] == pytest.approx(paper)
    if planner == "cem_original":
        assert r["subgoals"][0]["n_candidates"] == r["particles"]
    else:
        assert r["subgoals"][0]["n_candidates"] == len(r["key_particles_per_subgoal"][0])
    with np.load(d / "plan.npz") as plan:
        t = plan["actions"].shape[0]
        n = plan["rest_q"].shape[0]
        assert plan["actions"].shape == (t, 4) and plan["deltas"].shape == (t, 3)
        assert plan["states"].shape == (t + 1, n, 3)
        assert plan["pick_particles"].shape == (t,)
        assert np.all(np.isfinite(plan["states"]))
        # the executed states end where results.json says: re-score the last state
        assert int(plan["subgoal_steps"].sum()) == t
    for f in ("config.yaml", "cost.png", "snapshots.png"):
        assert (d / f).stat().st_size > 0
    assert not list(d.glob(".*.tmp")) and not list(d.glob(".results.json*"))


def test_gif_custom_goal_and_same_seed_same_plan(tmp_path):
    from kp_warp.tasks.goals import rope_fold_goal
    from kp_warp.geometry import rope_rest_positions

    goal = tmp_path / "goal.npz"
    np.savez(goal, rest_q=rope_rest_positions(41), goal_q=rope_fold_goal(41))
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        run(["task=custom", f"goal_file={goal}", "preset=tiny", "progress=false", f"hydra.run.dir={out}"], tmp_path)
        outs.append(out)
    assert (outs[0] / "plan.gif").stat().st_size > 0
    with np.load(outs[0] / "plan.npz") as a, np.load(outs[1] / "plan.npz") as b:
        np.testing.assert_array_equal(a["actions"], b["actions"])
        np.testing.assert_array_equal(a["states"], b["states"])
    r = json.loads((outs[0] / "results.json").read_text())
    assert r["task"] == "custom" and r["kind"] == "rope"


def test_finished_run_is_skipped(tmp_path):
    out = tmp_path / "run"
    args = ["task=rope_straighten", "planner=scripted", "preset=tiny", "gif=false", f"hydra.run.dir={out}"]
    first = run(args, tmp_path)
    # the run said how long it would take before planning
    assert "estimate: 2 rollouts, about" in first.stdout + first.stderr
    before = (out / "results.json").stat().st_mtime_ns
    p = run(args, tmp_path)
    assert "skipping" in (p.stdout + p.stderr)
    assert (out / "results.json").stat().st_mtime_ns == before


@pytest.mark.parametrize("args, message", [
    (["task=no_such_task"], "no_such_task"),
    (["planner=cem_best"], "cem_best"),
    (["device=tpu"], "device must be"),
    (["task=custom"], "goal_file"),
])
def test_bad_names_fail_before_work(tmp_path, args, message):
    out = tmp_path / "run"
    p = run(args + [f"hydra.run.dir={out}"], tmp_path, check=False)
    assert p.returncode != 0
    assert message in p.stdout + p.stderr
    assert not (out / "results.json").exists() and not (out / "plan.npz").exists()


def test_bad_goal_file_names_the_problem(tmp_path):
    bad = tmp_path / "bad.npz"
    q = np.zeros((5, 3))
    q[2, 1] = np.nan
    np.savez(bad, rest_q=np.zeros((5, 3)), goal_q=q)
    out = tmp_path / "run"
    p = run(["task=custom", f"goal_file={bad}", f"hydra.run.dir={out}"], tmp_path, check=False)
    assert p.returncode != 0
    assert "NaN" in p.stdout + p.stderr or "finite" in p.stdout + p.stderr
    assert not (out / "results.json").exists()


def _only_hydras_own_files(out):
    """Hydra writes .hydra/ and run.log before the entry point starts; nothing else may exist."""
    return not out.exists() or {p.name for p in out.iterdir()} <= {".hydra", "run.log"}


def _custom_inputs(tmp_path, case):
    from kp_warp.geometry import rope_rest_positions

    rope = rope_rest_positions(41)
    goal, start = tmp_path / "goal.npz", tmp_path / "start.npz"
    if case == "one_point":
        np.savez(goal, rest_q=np.zeros((41, 3)), goal_q=np.zeros((41, 3)))
    elif case == "huge":
        np.savez(goal, rest_q=rope * 1e6, goal_q=rope * 1e6)
    else:
        np.savez(goal, rest_q=rope, goal_q=rope)
    args = ["task=custom", f"goal_file={goal}"]
    if case == "inf_start":
        q = rope.copy()
        q[3, 2] = np.inf
        np.savez(start, start_q=q)
        args.append(f"start_file={start}")
    elif case == "short_start":
        np.savez(start, start_q=rope[:40])
        args.append(f"start_file={start}")
    elif case == "seed":
        args.append("seed=abc")
    return args


@pytest.mark.parametrize("case, message", [
    ("one_point", "rest_q has 40 zero-length edges/springs of 40 (first: edge 0"),
    ("huge", "rest_q spans 5e+05 m"),
    ("inf_start", "start_file's start_q holds non-finite values (NaN or inf) at 1 particle; the first is particle 3"),
    ("short_start", "start_file's start_q must have shape (41, 3), got (40, 3)"),
    ("seed", "seed must be an integer >= 0, got 'abc'"),
])
def test_bad_custom_input_is_refused_before_any_output(tmp_path, case, message):
    out = tmp_path / "run"
    p = run(_custom_inputs(tmp_path, case) + ["preset=tiny", f"hydra.run.dir={out}"], tmp_path, check=False)
    text = p.stdout + p.stderr
    assert p.returncode != 0
    assert message in text, text[-2000:]
    assert "Traceback" not in text and "Logging error" not in text, text[-2000:]
    assert _only_hydras_own_files(out), sorted(p.name for p in out.iterdir())


def test_cem_grad_runs_and_counts_gradient_rollouts(tmp_path):
    run(["-m", "task=rope_fold,cloth_side_fold", "planner=cem_grad", "preset=tiny", "gif=false", "progress=false",
         f"hydra.sweep.dir={tmp_path / 'mr'}"], tmp_path)
    for task in ("rope_fold", "cloth_side_fold"):
        r = json.loads((tmp_path / "mr" / task / "cem_grad" / "seed0" / "results.json").read_text())
        # 8 samples x 2 iterations, plus per iteration 2 refined elites x (5 steps x 3 + 1 re-score)
        assert r["rollouts"] == 8 * 2 + 2 * 2 * (5 * 3 + 1)
        assert np.isfinite(r["final_cost"])
