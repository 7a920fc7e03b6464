"""CEM on a problem with a known optimum, elitism and +inf handling, pick decoding, scripted plans."""

import numpy as np
import pytest

from kp_warp.planners import CEMConfig, cem_plan, scripted_actions
from kp_warp.sim.actions import decode_actions, decode_pick, encode_pick
from kp_warp.sim.rollout import RolloutResult
from kp_warp.tasks.metrics import finite_costs


class QuadraticSim:
    """Stands in for the simulator: the 'final state' of a plan is its (dx, dy, dz) deltas."""

    action_repeat = 1
    max_delta = 0.01

    def __init__(self, nan_above=None):
        self.calls = 0
        self.nan_above = nan_above

    def rollout(self, start_q, actions, candidates, record=False, cost_fn=None):
        self.calls += 1
        q = actions[:, :, 1:].astype(np.float64).copy()      # (B, T, 3) as (B, N, 3)
        finite = np.ones(len(actions), bool)
        if self.nan_above is not None:
            bad = actions[:, 0, 1] > self.nan_above
            q[bad] = np.nan
            finite[bad] = False
        return RolloutResult(q, finite, None, None, None, None)


def quad_metric(target):
    return lambda q: np.sum((q - target) ** 2, axis=(1, 2))


def test_cem_finds_quadratic_optimum():
    target = np.array([[0.3, -0.5, 0.2], [-0.7, 0.1, 0.6]])
    res = cem_plan(QuadraticSim(), None, np.arange(3), quad_metric(target), horizon=2,
                   config=CEMConfig(population=200, elites=20, iterations=30), seed=0)
    np.testing.assert_allclose(res.actions[:, 1:], target, atol=0.02)
    assert res.cost < 1e-3
    assert res.rollouts == 200 * 30
    # elitism: the best cost never increases
    assert np.all(np.diff(res.cost_history) <= 1e-15)


def test_cem_same_seed_same_plan_other_seed_other_plan():
    target = np.full((3, 3), 0.4)
    cfg = CEMConfig(population=30, elites=5, iterations=3)
    a = cem_plan(QuadraticSim(), None, np.arange(2), quad_metric(target), 3, cfg, seed=7)
    b = cem_plan(QuadraticSim(), None, np.arange(2), quad_metric(target), 3, cfg, seed=7)
    c = cem_plan(QuadraticSim(), None, np.arange(2), quad_metric(target), 3, cfg, seed=8)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not np.array_equal(a.actions, c.actions)


def test_nonfinite_rollouts_are_never_elites():
    # The optimum (0.9) lies where the 'simulator' blows up: CEM must stay below 0.5.
    target = np.array([[0.9, 0.0, 0.0]])
    res = cem_plan(QuadraticSim(nan_above=0.5), None, np.arange(2), quad_metric(target), 1,
                   CEMConfig(population=100, elites=10, iterations=10), seed=0)
    assert res.actions[0, 1] <= 0.5
    assert np.isfinite(res.cost)


def test_cem_config_errors():
    with pytest.raises(ValueError, match="elites"):
        CEMConfig(population=10, elites=20)
    with pytest.raises(ValueError, match="cost_mode"):
        CEMConfig(cost_mode="mean")


def test_pick_decoding_matches_reference_formula():
    k = 4
    u = np.linspace(-1, 1, 101)
    slot = decode_pick(u, k)
    expected = np.minimum(np.floor((u + 1) / 2 * (k + 1)), k)
    np.testing.assert_array_equal(slot, expected)
    assert slot[-1] == k                                   # u = 1 -> None
    np.testing.assert_array_equal(decode_pick(encode_pick(np.arange(k + 1), k), k), np.arange(k + 1))
    pick, delta = decode_actions(np.array([[[-1.0, 1.0, -0.5, 2.0], [1.0, 0, 0, 0]]]), [7, 9, 11, 13], 20)
    assert pick.tolist() == [[7, -1]]
    np.testing.assert_allclose(delta[0, 0], [0.01, -0.005, 0.01])


def test_scripted_moves_each_key_particle_above_its_goal():
    start = np.zeros((3, 3))
    start[:, 0] = [0.0, 0.1, 0.2]
    goal = start.copy()
    goal[0, 0] = 0.15                                     # particle 0 travels 0.15 m
    key = np.array([0, 2])                                # particle 2 stays: skipped
    acts = scripted_actions(start, goal, key, horizon=12, action_repeat=2, lift=0.04)
    pick, delta = decode_actions(acts[None], key, 3)
    held = pick[0] == 0
    moved = (delta[0][held] * 2).sum(axis=0)              # 2 sim steps per action
    np.testing.assert_allclose(moved, goal[0] - start[0] + [0, 0.04, 0], atol=1e-6)
    assert not np.any(pick[0] == 2)
    assert pick[0][-1] == -1                              # released at the end


@pytest.mark.parametrize("poison", ["grad", "loss"])
def test_refined_sample_with_nonfinite_gradient_costs_inf(monkeypatch, poison):
    """cem_grad: a refined sample whose taped gradient (or loss) goes NaN is dropped with cost
    +inf, never kept with its NaN gradient zeroed; the other samples are refined as usual."""
    import kp_warp.sim.grad as sim_grad
    from kp_warp.geometry import rope_rest_positions
    from kp_warp.planners.grad import make_refiner
    from kp_warp.tasks import make_custom_task
    from kp_warp.tasks.goals import rope_fold_goal

    rest = rope_rest_positions(11)
    task = make_custom_task(rest, rope_fold_goal(11), horizon=3)
    sim = task.simulator(workers=1)
    real, calls = sim_grad.rollout_grad, []

    def poisoned(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 2:                       # sample 1 goes non-finite at the second step
            if poison == "grad":
                out.grad_deltas[1, 0, 0] = np.nan
            else:
                out.loss[1] = np.nan
        return out

    monkeypatch.setattr(sim_grad, "rollout_grad", poisoned)
    cand = np.array([0, 5, 10])
    refine = make_refiner(task, sim, task.start_q, cand, task.subgoals[0].make_metric(task.start_q),
                          {"elites": 3, "steps": 3})
    elites = np.random.default_rng(0).uniform(-1, 1, (3, 3, 4))
    elites[:, :, 0] = -1.0                        # every action holds candidate 0
    before = finite_costs(task.subgoals[0].make_metric(task.start_q)(sim.rollout(task.start_q, elites, cand).final_q))
    a, costs, spent = refine(elites, before)
    assert len(calls) == 3 and spent == 3 * (3 * 3 + 1)
    assert costs[1] == np.inf                     # the zeroed-gradient sample would have scored finite
    assert np.all(np.isfinite(costs[[0, 2]])) and np.all(np.isfinite(a))
    assert not np.array_equal(a[0], elites[0])    # the healthy samples still took their steps


def _mpc_run(replan_every, calls=None, monkeypatch=None):
    from kp_warp.pipeline import PlannerSpec, run_pipeline
    from kp_warp.tasks import make_task

    task = make_task("rope_fold", settle_steps=5, horizon=6)
    if calls is not None:
        from conftest import RecordingSimulator

        make = task.simulator
        monkeypatch.setattr(task, "simulator", lambda workers=None: RecordingSimulator(make(workers), calls))
    cem = CEMConfig(population=8, elites=2, iterations=2)
    spec = PlannerSpec("cem_simple", cem=cem, mode="open_loop" if replan_every is None else "mpc",
                       replan_every=replan_every)
    return task, run_pipeline(task, spec, seed=3, workers=1)


def test_mpc_with_k_equal_to_the_horizon_is_open_loop_bit_for_bit():
    (_, a), (_, b) = _mpc_run(None), _mpc_run(6)
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.final_cost == b.final_cost
    assert b.subgoals[0].plan.extra["replans"] == 1


def test_mpc_replans_from_the_state_reached(monkeypatch):
    """Replan r plans every rollout from the state that executing the first 2r actions
    reached (not from the subgoal's start), over the 6 - 2r actions left, and executes
    its first two actions from that same state."""
    from conftest import replans

    calls = []
    task, r = _mpc_run(2, calls, monkeypatch)
    sg = r.subgoals[0]
    assert sg.plan.extra["replans"] == 3          # horizon 6, two actions per replan
    assert sg.plan.rollouts == 8 * 2 * 3          # population x iterations per replan
    assert r.actions.shape == (6, 4) and r.states.shape[0] == 7
    cuts = replans(calls)
    assert len(cuts) == 3
    for k, (plans, ex) in enumerate(cuts):
        reached = r.states[2 * k]                   # float32, as the simulator returns states
        assert ex.steps == 2
        np.testing.assert_array_equal(ex.start_q.astype(np.float32), reached)
        assert len(plans) >= 2                   # CEM's iterations
        for p in plans:
            np.testing.assert_array_equal(p.start_q.astype(np.float32), reached)
            assert p.steps == 6 - 2 * k
    # the later replans start where the rope was moved to, not at the subgoal's start
    assert np.abs(r.states[2] - task.start_q).max() > 1e-3
    # the executed trajectory is what is scored: its last state's metric is the cost
    assert sg.final_cost == pytest.approx(sg.plan.cost)


def test_mpc_settings_are_checked():
    from kp_warp.pipeline import PlannerSpec

    with pytest.raises(ValueError, match="replan_every"):
        PlannerSpec("cem_simple", mode="mpc")
    with pytest.raises(ValueError, match="scripted"):
        PlannerSpec("scripted", mode="mpc", replan_every=2)
    with pytest.raises(ValueError, match="mode"):
        PlannerSpec("cem_simple", mode="closed")


def test_tape_gap_summarises_the_refinements():
    """experiments.bench.grad's account of the tape's missing self-collision, on a made-up
    refinement history: the mean |tape - full| on the same elites, and both gains."""
    from experiments.bench.grad import tape_gap

    hist = [{"full_cost_before": [0.30, 0.20], "tape_loss_before": [0.28, 0.21],
             "tape_loss_last_step": [0.20, 0.15], "full_cost_after": [0.25, float("inf")]},
            {"full_cost_before": [0.10], "tape_loss_before": [0.10], "tape_loss_last_step": [0.09],
             "full_cost_after": [0.12]}]
    g = tape_gap(hist)
    # the inf sample is left out of every mean: rows (0.30, 0.28, 0.20, 0.25) and (0.10, 0.10, 0.09, 0.12)
    assert g["tape_gap_m"] == pytest.approx((0.02 + 0.0) / 2)
    assert g["tape_gain_m"] == pytest.approx((0.08 + 0.01) / 2)
    assert g["full_gain_m"] == pytest.approx((0.05 - 0.02) / 2)
    assert g["refined_samples"] == 3 and tape_gap([]) == {}


class RecordingQuadraticSim(QuadraticSim):
    """QuadraticSim that keeps every batch of actions it is asked to roll out."""

    def __init__(self):
        super().__init__()
        self.batches = []

    def rollout(self, start_q, actions, candidates, record=False, cost_fn=None):
        self.batches.append(np.array(actions))
        return super().rollout(start_q, actions, candidates, record, cost_fn)


@pytest.mark.parametrize("sampler", ["paper", "icem"])
def test_warm_start_plan_is_the_first_mean_and_first_sample(sampler):
    """With ``init_plan`` the first population holds the plan itself (clipped) as sample 0,
    the rest is drawn around it, and the plan returned costs at most what it does."""
    target = np.array([[0.3, -0.5, 0.2], [-0.7, 0.1, 0.6], [0.2, 0.2, 0.2]])
    plan = np.zeros((3, 4))
    plan[:, 1:] = target + 0.05
    plan[0, 0] = 1.7                       # out of bounds: clipped to 1 like any sample
    sim = RecordingQuadraticSim()
    cfg = CEMConfig(population=40, elites=4, iterations=2, sampler=sampler, init_var=1e-4)
    res = cem_plan(sim, None, np.arange(3), quad_metric(target), 3, cfg, seed=0, init_plan=plan)
    first = sim.batches[0]
    clipped = np.clip(plan, -1, 1)
    np.testing.assert_array_equal(first[0], clipped)
    # drawn around the plan (std 0.01), not around 0
    assert np.abs(first[1:, :, 1:] - clipped[None, :, 1:]).max() < 0.1
    plan_cost = float(quad_metric(target)(clipped[None, :, 1:])[0])
    assert res.cost <= plan_cost + 1e-12
    # without it, the first mean is 0 and no sample is the plan
    cold = RecordingQuadraticSim()
    cem_plan(cold, None, np.arange(3), quad_metric(target), 3, cfg, seed=0)
    assert np.abs(cold.batches[0][:, :, 1:]).max() < 0.1


def test_a_warm_start_that_reaches_the_stop_is_the_plan():
    """With ``stop_cost`` a warm start is rolled out alone first: if it reaches the stop it
    is returned after that one rollout; if not, planning goes on as without the check,
    draw for draw, one rollout dearer."""
    target = np.array([[0.3, -0.5, 0.2], [-0.7, 0.1, 0.6], [0.2, 0.2, 0.2]])
    plan = np.zeros((3, 4))
    plan[:, 1:] = target + 0.01
    metric = quad_metric(target)
    plan_cost = float(metric(plan[None, :, 1:])[0])
    sim = RecordingQuadraticSim()
    cfg = CEMConfig(population=40, elites=4, iterations=3, stop_cost=2 * plan_cost)
    res = cem_plan(sim, None, np.arange(3), metric, 3, cfg, seed=0, init_plan=plan)
    assert len(sim.batches) == 1 and len(sim.batches[0]) == 1 and res.rollouts == 1
    np.testing.assert_array_equal(res.actions, plan)
    assert res.cost == pytest.approx(plan_cost) and res.extra["warm_start_only"]
    # a stop the warm start misses: the same iterations as with no stop check at all
    far = cem_plan(RecordingQuadraticSim(), None, np.arange(3), metric, 3,
                   CEMConfig(population=40, elites=4, iterations=3), seed=0, init_plan=plan)
    miss_sim = RecordingQuadraticSim()
    miss = cem_plan(miss_sim, None, np.arange(3), metric, 3,
                    CEMConfig(population=40, elites=4, iterations=3, stop_cost=0.5 * plan_cost * 1e-9), seed=0,
                    init_plan=plan)
    assert len(miss_sim.batches) == 1 + 3 and miss.rollouts == far.rollouts + 1
    np.testing.assert_array_equal(miss.actions, far.actions)
    assert miss.cost_history == far.cost_history


def test_warm_start_arguments_are_checked():
    from kp_warp.pipeline import PlannerSpec

    cfg = CEMConfig(population=4, elites=2, iterations=1)
    with pytest.raises(ValueError, match="init_plan must have shape"):
        cem_plan(QuadraticSim(), None, np.arange(2), quad_metric(np.zeros((2, 3))), 2, cfg, init_plan=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="not both"):
        cem_plan(QuadraticSim(), None, np.arange(2), quad_metric(np.zeros((2, 3))), 2, cfg,
                 init_plan=np.zeros((2, 4)), init_mean=np.zeros((2, 4)))
    with pytest.raises(ValueError, match="warm_start must be"):
        PlannerSpec("cem_simple", warm_start="hand")
    with pytest.raises(ValueError, match="scripted planner does not plan"):
        PlannerSpec("scripted", warm_start="scripted")


def test_warm_started_rope_plan_is_no_worse_than_the_scripted_one():
    """The pipeline's warm start is the scripted policy over the planner's candidates: on the
    rope fold CEM(Simple) started from it ends at or below the scripted run's cost (the
    simulator is deterministic, so the first sample reproduces it), and a cold start with
    the same seed plans something else (on this rope, 6 cold samples happen to beat the
    scripted policy: it carries the key particles in turn and undoes earlier moves)."""
    from kp_warp.pipeline import PlannerSpec, run_pipeline
    from kp_warp.tasks import make_task

    task = make_task("rope_fold", settle_steps=5, horizon=8)
    cem = CEMConfig(population=6, elites=2, iterations=1)
    scripted = run_pipeline(task, PlannerSpec("scripted"), seed=0, workers=1)
    warm = run_pipeline(task, PlannerSpec("cem_simple", cem=cem, warm_start="scripted"), seed=0, workers=1)
    cold = run_pipeline(task, PlannerSpec("cem_simple", cem=cem), seed=0, workers=1)
    assert warm.final_cost <= scripted.final_cost + 1e-6
    assert not np.array_equal(warm.actions, cold.actions)
