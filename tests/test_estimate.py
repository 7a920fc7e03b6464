"""The run-time estimate that experiments.run logs before planning."""

import logging

import numpy as np
import pytest
from omegaconf import OmegaConf

from experiments.run import LONG_RUN_S, log_estimate
from kp_warp.pipeline import PlannerSpec, estimate_seconds, planned_rollouts
from kp_warp.planners.cem import CEMConfig
from kp_warp.tasks import make_task


@pytest.fixture(scope="module")
def task():
    return make_task("rope_fold", settle_steps=5)


def test_planned_rollouts_counts_every_subgoal(task):
    spec = PlannerSpec("cem_simple", cem=CEMConfig(population=10, elites=2, iterations=3))
    assert planned_rollouts(task, spec) == (10 * 3 + 1) * len(task.subgoals)
    assert planned_rollouts(task, PlannerSpec("scripted")) == 2 * len(task.subgoals)


def test_estimate_covers_every_iteration_and_is_near_the_real_run(task):
    import time

    from kp_warp.pipeline import run_pipeline

    spec = PlannerSpec("cem_simple", cem=CEMConfig(population=40, elites=4, iterations=3))
    total, per_iteration = estimate_seconds(task, spec, workers=1)
    assert np.isfinite(per_iteration) and per_iteration > 0
    # at least the iterations of every subgoal, at most one more iteration's worth per subgoal
    n = len(task.subgoals)
    assert n * 3 * per_iteration <= total <= n * 4 * per_iteration
    # a batched population costs far less than its rollouts one by one (the rope: launch
    # overhead), so the estimate must not scale a single rollout: within 4x of a warm run
    # (the first run also pays for first-use allocations, which the estimate leaves out)
    run_pipeline(task, spec, seed=0, workers=1)
    t = time.perf_counter()
    run_pipeline(task, spec, seed=0, workers=1)
    real = time.perf_counter() - t
    assert real / 4 <= total <= 4 * real, (total, real)


def test_long_runs_name_a_faster_preset(task, caplog):
    cfg = OmegaConf.create({"workers": None, "preset_name": "paper"})
    spec = PlannerSpec("cem_simple")
    with caplog.at_level(logging.INFO, logger="kp_warp.run"):
        log_estimate(task, spec, cfg, 6000, 2 * LONG_RUN_S, 0.2)
        log_estimate(task, spec, cfg, 60, 0.5 * LONG_RUN_S, 0.2)
    long, short = caplog.records
    assert long.levelno == logging.WARNING and "preset=small" in long.getMessage()
    assert short.levelno == logging.INFO and "preset=" not in short.getMessage()
    assert "about 20.0 min" in long.getMessage()


def test_mpc_counts_every_replan(task):
    cem = CEMConfig(population=10, elites=2, iterations=3)
    open_loop = PlannerSpec("cem_simple", cem=cem)
    mpc = PlannerSpec("cem_simple", cem=cem, mode="mpc", replan_every=5)
    replans = -(-task.horizon // 5)
    assert planned_rollouts(task, mpc) == (10 * 3 * replans + 1) * len(task.subgoals)
    assert planned_rollouts(task, open_loop) == (10 * 3 + 1) * len(task.subgoals)
