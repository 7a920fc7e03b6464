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


class _Clock:
    """A stand-in for ``time``: ``perf_counter`` reads seconds that the fake simulator adds."""

    def __init__(self):
        self.t = 0.0

    def perf_counter(self):
        return self.t


class _TimedSimulator:
    """A simulator whose batch of B rollouts over T actions takes (fixed + slope B) T
    seconds on ``clock``, and whose first call also pays ``first_use`` seconds."""

    def __init__(self, clock, fixed, slope, first_use, workers=1):
        self.clock, self.fixed, self.slope, self.first_use, self.workers = clock, fixed, slope, first_use, workers
        self.batches = []

    def rollout(self, start_q, actions, candidates=None, **kwargs):
        batch, steps = np.shape(actions)[:2]
        self.clock.t += (self.fixed + self.slope * batch) * steps + (self.first_use if not self.batches else 0.0)
        self.batches.append(batch)

    def close(self):
        pass


@pytest.mark.parametrize("mode, replan_every", [("open_loop", None), ("mpc", 4)])
def test_estimate_is_the_run_time_of_a_fixed_plus_per_rollout_cost(task, monkeypatch, mode, replan_every):
    """On a simulator whose batches cost a fixed launch overhead plus a share per rollout
    (the rope's overhead dominates: 50 ms a step against 2 ms a rollout), the estimate is
    what the run would take: every CEM iteration of every plan (MPC: one per replan, over
    the remaining horizon) plus one execution rollout per subgoal. The first-use cost is
    left out. Scaling one rollout by the population would read 16x too much here."""
    import kp_warp.pipeline as P

    clock = _Clock()
    fixed, slope, first_use = 0.05, 0.002, 3.0
    sim = _TimedSimulator(clock, fixed, slope, first_use)
    monkeypatch.setattr(P, "time", clock)
    monkeypatch.setattr(task, "simulator", lambda workers=None: sim)
    pop, iterations = 40, 3
    spec = PlannerSpec("cem_simple", cem=CEMConfig(population=pop, elites=4, iterations=iterations),
                       mode=mode, replan_every=replan_every)
    total, per_iteration = estimate_seconds(task, spec, workers=1)
    h = task.horizon
    horizons = [h] if mode == "open_loop" else [h - d for d in range(0, h, replan_every)]
    plans = sum(iterations * (fixed + slope * pop) * t for t in horizons)
    expected = len(task.subgoals) * (plans + (fixed + slope) * h)
    assert per_iteration == pytest.approx((fixed + slope * pop) * h, rel=1e-9)
    assert total == pytest.approx(expected, rel=1e-9), (total, expected)
    assert len(sim.batches) == 3 and len(set(sim.batches[1:])) == 2   # two batch sizes, after a warm-up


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
