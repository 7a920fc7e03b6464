"""The CEM samplers: the paper's sampler unchanged bit for bit, the coloured
noise's spectrum and variance, the elite memory, population decay, and the settings'
checks."""

import numpy as np
import pytest

from kp_warp.planners import CEMConfig, cem_plan
from kp_warp.planners.cem import powerlaw_noise
from kp_warp.sim.rollout import RolloutResult
from kp_warp.tasks.metrics import finite_costs


class RecordingSim:
    """The 'final state' of a plan is its (dx, dy, dz) deltas; every batch is recorded."""

    action_repeat = 1
    max_delta = 0.01

    def __init__(self):
        self.batches = []

    def rollout(self, start_q, actions, candidates, record=False, cost_fn=None):
        self.batches.append(np.array(actions))
        q = actions[:, :, 1:].astype(np.float64).copy()
        return RolloutResult(q, np.ones(len(actions), bool), None, None, None, None)


def quad_metric(target):
    return lambda q: np.sum((q - target) ** 2, axis=(1, 2))


def paper_cem_reference(sim, metric, horizon, population, elites, iterations, init_var, seed):
    """The CEM of main at 0007158 (the authors' settings), restated: white Gaussian noise
    clipped to [-1, 1], the best sample so far in slot 0, mean and std refitted to the
    elites."""
    rng = np.random.default_rng(seed)
    dim = (horizon, 4)
    mean, std = np.zeros(dim), np.full(dim, np.sqrt(init_var))
    best_a, best_c, history = None, np.inf, []
    for _ in range(iterations):
        samples = np.clip(mean + std * rng.standard_normal((population,) + dim), -1.0, 1.0)
        if best_a is not None:
            samples[0] = best_a
        res = sim.rollout(None, samples, None)
        cost = finite_costs(metric(res.final_q), res.finite)
        idx = np.argsort(cost, kind="stable")[:elites]
        e = samples[idx]
        if cost[idx[0]] < best_c:
            best_a, best_c = e[0].copy(), float(cost[idx[0]])
        mean, std = e.mean(axis=0), e.std(axis=0)
        history.append(best_c)
    return best_a, best_c, history


def test_paper_sampler_is_the_old_cem_bit_for_bit():
    target = np.array([[0.3, -0.5, 0.2], [-0.7, 0.1, 0.6], [0.2, 0.2, -0.9]])
    metric = quad_metric(target)
    ref_sim, new_sim = RecordingSim(), RecordingSim()
    a, c, hist = paper_cem_reference(ref_sim, metric, 3, 40, 6, 5, 0.5, seed=11)
    res = cem_plan(new_sim, None, np.arange(3), metric, 3,
                   CEMConfig(population=40, elites=6, iterations=5, sampler="paper"), seed=11)
    np.testing.assert_array_equal(res.actions, a)
    assert res.cost == c and res.cost_history == hist
    for x, y in zip(ref_sim.batches, new_sim.batches):
        np.testing.assert_array_equal(x, y)
    # and the paper's sampler is what a bare CEMConfig gives
    cfg = CEMConfig()
    assert (cfg.noise_beta, cfg.keep_elites, cfg.population_decay, cfg.mean_last) == (0.0, 0.0, 1.0, False)


def _spectral_slope(x):
    """Log-log slope of the mean periodogram of x (M, T) over its nonzero frequencies."""
    p = np.mean(np.abs(np.fft.rfft(x, axis=-1)) ** 2, axis=0)
    f = np.fft.rfftfreq(x.shape[-1])
    keep = slice(1, len(f) - 1)
    return np.polyfit(np.log(f[keep]), np.log(p[keep]), 1)[0]


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0, 2.5])
@pytest.mark.parametrize("t", [15, 64])
def test_coloured_noise_has_the_asked_spectrum_and_unit_variance(beta, t):
    x = powerlaw_noise(np.random.default_rng(0), beta, (20000, t))
    # a periodogram of 1/f^beta noise has slope -beta
    assert _spectral_slope(x) == pytest.approx(-beta, abs=0.1)
    # each step is N(0, 1): 20000 draws give the variance to about 1%
    np.testing.assert_allclose(x.var(axis=0), 1.0, atol=0.05)
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=0.05)


def test_coloured_noise_correlates_neighbouring_actions():
    """What the planner needs of it: at beta = 2.5 consecutive actions of one sample are
    close (lag-1 correlation near 1); white noise has none."""
    red = powerlaw_noise(np.random.default_rng(1), 2.5, (5000, 15))
    white = powerlaw_noise(np.random.default_rng(1), 0.0, (5000, 15))
    lag1 = lambda x: np.corrcoef(x[:, :-1].ravel(), x[:, 1:].ravel())[0, 1]
    assert lag1(red) > 0.8
    assert abs(lag1(white)) < 0.05


def test_elite_memory_puts_the_last_elites_into_the_next_population():
    target = np.full((4, 3), 0.3)
    sim = RecordingSim()
    cfg = CEMConfig(population=20, elites=5, iterations=3, sampler="icem", keep_elites=0.4)
    cem_plan(sim, None, np.arange(2), quad_metric(target), 4, cfg, seed=0)
    metric = quad_metric(target)
    for prev, cur in zip(sim.batches[:-1], sim.batches[1:]):
        elites = prev[np.argsort(metric(prev[:, :, 1:]), kind="stable")[:5]]
        # ceil(0.4 x 5) = 2 kept, in the last two slots; slot 0 holds the best so far
        np.testing.assert_array_equal(cur[-2:], elites[:2])
        np.testing.assert_array_equal(cur[0], elites[0])
        assert not any(np.array_equal(cur[-3], e) for e in elites)


def test_init_elites_enter_the_first_population():
    sim = RecordingSim()
    warm = np.random.default_rng(3).uniform(-1, 1, (4, 5, 4))
    cfg = CEMConfig(population=10, elites=4, iterations=1, sampler="icem", keep_elites=0.5)
    cem_plan(sim, None, np.arange(2), quad_metric(np.zeros((5, 3))), 5, cfg, seed=0, init_elites=warm)
    np.testing.assert_array_equal(sim.batches[0][-2:], warm[:2])
    with pytest.raises(ValueError, match="init_elites"):
        cem_plan(sim, None, np.arange(2), quad_metric(np.zeros((5, 3))), 5, cfg, init_elites=warm[:, :3])


def test_icem_samples_are_smooth_along_the_horizon():
    sim = RecordingSim()
    cem_plan(sim, None, np.arange(2), quad_metric(np.zeros((15, 3))), 15,
             CEMConfig(population=400, elites=10, iterations=1, sampler="icem"), seed=0)
    cem_plan(sim, None, np.arange(2), quad_metric(np.zeros((15, 3))), 15,
             CEMConfig(population=400, elites=10, iterations=1, sampler="paper"), seed=0)
    step = [np.abs(np.diff(b, axis=1)).mean() for b in sim.batches]
    assert step[0] < 0.5 * step[1]


def test_population_decay_and_mean_last():
    sim = RecordingSim()
    cfg = CEMConfig(population=40, elites=4, iterations=4, population_decay=2.0, mean_last=True)
    res = cem_plan(sim, None, np.arange(2), quad_metric(np.full((3, 3), 0.2)), 3, cfg, seed=0)
    sizes = [len(b) for b in sim.batches]
    assert sizes == [40, 20, 10, 8]              # 40 / 2^i, floored at 2 x elites
    assert res.rollouts == sum(sizes) == cfg.rollouts()
    # the last population holds the mean of the third iteration's elites
    b2, b3 = sim.batches[2], sim.batches[3]
    metric = quad_metric(np.full((3, 3), 0.2))
    e = b2[np.argsort(metric(b2[:, :, 1:]), kind="stable")[:4]]
    np.testing.assert_allclose(b3[1], np.clip(e.mean(axis=0), -1, 1))


def test_stop_cost_ends_the_plan_at_the_first_iteration_that_reaches_it():
    """``stop_cost``: the iterations up to the stop are those of the full plan, draw for
    draw; none after it runs."""
    metric = quad_metric(np.full((3, 3), 0.2))
    full_sim = RecordingSim()
    full = cem_plan(full_sim, None, np.arange(2), metric, 3, CEMConfig(population=30, elites=5, iterations=8), seed=3)
    stop = full.cost_history[3]
    k = next(i for i, c in enumerate(full.cost_history) if c <= stop)
    sim = RecordingSim()
    res = cem_plan(sim, None, np.arange(2), metric, 3,
                   CEMConfig(population=30, elites=5, iterations=8, stop_cost=stop), seed=3)
    assert len(res.cost_history) == k + 1 < 8 and res.cost <= stop
    assert res.cost_history == full.cost_history[:k + 1] and len(sim.batches) == k + 1
    for x, y in zip(sim.batches, full_sim.batches):
        np.testing.assert_array_equal(x, y)
    # a stop no plan reaches runs every iteration
    assert len(cem_plan(RecordingSim(), None, np.arange(2), metric, 3,
                        CEMConfig(population=30, elites=5, iterations=8, stop_cost=0.0), seed=3).cost_history) == 8


@pytest.mark.parametrize("field,value,match", [
    ("stop_cost", -0.01, "stop_cost"), ("stop_cost", "0.1", "stop_cost"),
    ("init_var", -0.5, "init_var"), ("iterations", 2.5, "iterations"), ("population", "20", "population"),
    ("elites", 0, "elites"), ("sampler", "gaussian", "sampler"), ("noise_beta", -1.0, "noise_beta"),
    ("keep_elites", 1.5, "keep_elites"), ("population_decay", 0.5, "population_decay"),
    ("elitism", "yes", "elitism"), ("min_std", float("nan"), "min_std"), ("population", True, "population"),
])
def test_bad_cem_settings_are_refused_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        CEMConfig(**{field: value})


def test_integral_floats_are_accepted_as_counts():
    cfg = CEMConfig(population=20.0, elites=4.0, iterations=3.0)
    assert (cfg.population, cfg.elites, cfg.iterations) == (20, 4, 3)
    assert isinstance(cfg.population, int)


@pytest.mark.parametrize("kwargs,match", [
    (dict(mode="mpc", replan_every=2.7), "replan_every"),
    (dict(mode="mpc", replan_every="x"), "replan_every"),
    (dict(mode="mpc", replan_every=0), "replan_every"),
    (dict(mode="open_loop", replan_every=3), "replan_every"),
    (dict(refine={"elites": 2}), "refine"),
    (dict(simplify=[1]), "simplify"),
])
def test_bad_planner_settings_are_refused_naming_the_field(kwargs, match):
    from kp_warp.pipeline import PlannerSpec

    with pytest.raises(ValueError, match=match):
        PlannerSpec("cem_simple", **kwargs)


def test_cem_grad_needs_its_refine_block():
    from kp_warp.pipeline import PlannerSpec

    with pytest.raises(ValueError, match="refine"):
        PlannerSpec("cem_grad")
    assert PlannerSpec("cem_grad", refine={"elites": 2}).refine == {"elites": 2}
    assert PlannerSpec("cem_simple", mode="mpc", replan_every=3.0).replan_every == 3


def test_pick_segments_hold_the_pick_noise_per_segment():
    """pick_segment = 5 over T = 12: the pick value is constant within actions 0-4, 5-9 and
    10-11 of every sample (a zero mean and one std, so only the noise varies), while the
    deltas still vary from action to action."""
    from kp_warp.planners.cem import draw_samples

    x = draw_samples(np.random.default_rng(0), np.zeros((12, 4)), np.full((12, 4), 0.3), 50, 2.5, pick_segment=5)
    for lo, hi in ((0, 5), (5, 10), (10, 12)):
        np.testing.assert_array_equal(x[:, lo:hi, 0], np.repeat(x[:, lo:lo + 1, 0], hi - lo, axis=1))
    assert np.all(x[:, 4, 0] != x[:, 5, 0])
    assert np.all(np.diff(x[:, :, 1], axis=1) != 0)
    # S = 1 is the coloured pick, the same draws as without the option
    a = draw_samples(np.random.default_rng(0), np.zeros((12, 4)), np.ones((12, 4)), 5, 2.5)
    b = draw_samples(np.random.default_rng(0), np.zeros((12, 4)), np.ones((12, 4)), 5, 2.5, pick_segment=1)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="pick_segment"):
        CEMConfig(pick_segment=0)
