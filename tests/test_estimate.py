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


def test_estimate_is_rollouts_times_measured_seconds(task):
    spec = PlannerSpec("cem_simple", cem=CEMConfig(population=10, elites=2, iterations=3))
    total, per_rollout = estimate_seconds(task, spec, workers=1)
    assert np.isfinite(per_rollout) and per_rollout > 0
    assert total == pytest.approx(planned_rollouts(task, spec) * per_rollout)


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
