"""Cross-entropy method over open-loop action sequences (paper Sec. IV-A; docs/paper.md
"CEM as the authors ran it"): one plan of dimension 4T, Gaussian samples clipped to
[-1, 1], mean and variance refitted to the elites with no smoothing, and the best sample
so far kept in the population (elitism) and returned."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from kp_warp.planners.base import PlanResult, ProgressFn
from kp_warp.tasks.metrics import finite_costs


SAMPLERS = {
    # sampler -> (noise_beta, keep_elites, population_decay, mean_last) when those are unset
    "paper": (0.0, 0.0, 1.0, False),
    "icem": (2.5, 0.3, 1.0, False),
}
"""The samplers' defaults. ``paper``: each action's four values drawn independently
(white noise), as the authors. ``icem``: noise coloured along the horizon with a
1/f^2.5 spectrum and 30% of the last iteration's elites carried over (Pinneri et al.,
"Sample-efficient Cross-Entropy Method for Real-time Planning", CoRL 2020); the numbers
are the iCEM paper's, and the comparison between the two is in docs/planners.md."""


def _check_number(name: str, value, kind: type, low: float | None = None, high: float | None = None,
                  low_open: bool = False) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is a ``kind`` (int: not bool) in
    [low, high] (``low_open``: (low, high])."""
    ok_type = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        ok_type = ok_type and float(value).is_integer()
    if not ok_type or not np.isfinite(value):
        raise ValueError(f"cem.{name} must be {'an integer' if kind is int else 'a number'}, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"cem.{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"cem.{name} must be <= {high}, got {value!r}")


@dataclass
class CEMConfig:
    """CEM settings.

    Attributes:
        population: samples per iteration (rope 200, cloth 333 in the paper).
        elites: samples refitted to (rope 20, cloth 33).
        iterations: 30 in the paper.
        init_var: initial variance per dimension (0.5).
        elitism: keep the best sample so far in the population.
        cost_mode: "final" (Eq. 2, the final state) or "best_step" (the best action
            boundary along the rollout, where execution then stops; the authors' code).
        min_std: floor on the refitted standard deviation (0 = none, as the authors).
        sampler: "paper" (white noise, no memory: the authors' CEM) or "icem"; it sets
            the four fields below where they are left None (:data:`SAMPLERS`).
        noise_beta: exponent beta of the noise's power spectrum along the horizon,
            PSD(f) ~ 1/f^beta, on all four action values (0: white, each action drawn
            independently; 2.5: slowly varying, so one particle tends to stay held for
            several actions and moved one way).
        keep_elites: fraction of the last iteration's elites that re-enter the next
            population, in place of as many fresh samples (0 to 1); in MPC they also
            carry into the next replan, shifted by the executed actions.
        population_decay: gamma >= 1; iteration i draws max(population / gamma^i,
            2 x elites) samples (1: the same population every iteration).
        mean_last: the last iteration also evaluates the sampling mean itself.
        pick_segment: S >= 1; with S > 1 the pick value's noise is one draw per segment
            of S actions (the held particle then changes only at segment boundaries,
            unless the mean does), the deltas' noise as above. 1: the pick is noised like
            the deltas.
        stop_cost: metres of the planner's metric; the plan stops after the first
            iteration whose best cost is at most this (None: every iteration runs, as the
            paper). A warm start (``cem_plan``'s ``init_plan``) is rolled out alone first,
            and is the plan if it reaches the stop already. What a user who only needs a
            fold waits for (``experiments.bench.fold``).
    """

    population: int = 200
    elites: int = 20
    iterations: int = 30
    init_var: float = 0.5
    elitism: bool = True
    cost_mode: str = "final"
    min_std: float = 0.0
    sampler: str = "paper"
    noise_beta: float | None = None
    keep_elites: float | None = None
    population_decay: float | None = None
    mean_last: bool | None = None
    pick_segment: int = 1
    stop_cost: float | None = None

    def __post_init__(self):
        _check_number("population", self.population, int, 2)
        _check_number("elites", self.elites, int, 1, self.population)
        _check_number("iterations", self.iterations, int, 1)
        _check_number("init_var", self.init_var, float, 0.0, low_open=True)
        _check_number("min_std", self.min_std, float, 0.0)
        self.population, self.elites, self.iterations = int(self.population), int(self.elites), int(self.iterations)
        if not isinstance(self.elitism, bool):
            raise ValueError(f"cem.elitism must be true or false, got {self.elitism!r}")
        if self.cost_mode not in ("final", "best_step"):
            raise ValueError(f"cost_mode must be 'final' or 'best_step', got {self.cost_mode!r}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"cem.sampler must be one of {list(SAMPLERS)}, got {self.sampler!r}")
        beta, keep, decay, mean_last = SAMPLERS[self.sampler]
        self.noise_beta = beta if self.noise_beta is None else self.noise_beta
        self.keep_elites = keep if self.keep_elites is None else self.keep_elites
        self.population_decay = decay if self.population_decay is None else self.population_decay
        self.mean_last = mean_last if self.mean_last is None else self.mean_last
        _check_number("noise_beta", self.noise_beta, float, 0.0, 6.0)
        _check_number("keep_elites", self.keep_elites, float, 0.0, 1.0)
        _check_number("population_decay", self.population_decay, float, 1.0)
        if not isinstance(self.mean_last, bool):
            raise ValueError(f"cem.mean_last must be true or false, got {self.mean_last!r}")
        _check_number("pick_segment", self.pick_segment, int, 1)
        self.pick_segment = int(self.pick_segment)
        if self.stop_cost is not None:
            _check_number("stop_cost", self.stop_cost, float, 0.0)
            self.stop_cost = float(self.stop_cost)

    def population_at(self, iteration: int) -> int:
        """Samples drawn at ``iteration`` (0-based): population / gamma^i, at least 2 x elites
        (and never above the population)."""
        n = int(round(self.population / self.population_decay ** iteration))
        return min(self.population, max(n, 2 * self.elites))

    def rollouts(self) -> int:
        """Rollouts one plan spends: the populations of every iteration summed."""
        return sum(self.population_at(i) for i in range(self.iterations))

    def record(self) -> dict:
        """The sampler's settings, resolved, for results.json."""
        return {"sampler": self.sampler, "noise_beta": float(self.noise_beta),
                "keep_elites": float(self.keep_elites), "population_decay": float(self.population_decay),
                "mean_last": bool(self.mean_last), "pick_segment": self.pick_segment,
                "init_var": float(self.init_var),
                "cost_mode": self.cost_mode, "stop_cost": self.stop_cost}


def powerlaw_noise(rng: np.random.Generator, beta: float, shape: tuple) -> np.ndarray:
    """Gaussian noise with power spectrum ~ 1/f^beta along the last axis, unit variance.

    Timmer and Koenig's method (A&A 300, 1995), as the ``colorednoise`` package does it,
    in a few lines of NumPy on the planner's own seeded Generator: each frequency
    f = k / T (k = 1 .. T/2) gets complex Gaussian amplitude with standard deviation
    f^(-beta/2), the zero frequency is given the lowest one's weight (1/T, so a
    horizon-long offset is drawn too), and the inverse real FFT is divided by its
    theoretical standard deviation. beta = 0 is white noise.

    Args:
        rng: the sampler's generator.
        beta: spectral exponent >= 0.
        shape: (..., T); T >= 1.

    Returns:
        float64 array of ``shape``, each entry N(0, 1) marginally, correlated along T.
    """
    t = int(shape[-1])
    if t == 1:
        return rng.standard_normal(shape)
    f = np.fft.rfftfreq(t)
    f[0] = f[1]                       # the cutoff 1/T: a DC component as large as the lowest mode
    w = f ** (-beta / 2.0)
    lead = tuple(shape[:-1]) + (len(f),)
    re = rng.standard_normal(lead) * w
    im = rng.standard_normal(lead) * w
    im[..., 0] = 0.0                  # the DC term is real
    if t % 2 == 0:
        im[..., -1] = 0.0             # so is the Nyquist term
    # x_n = (1/T) sum_k c_k e^(2 pi i k n / T): the DC and Nyquist terms add w^2 / T^2 to
    # the variance, each paired +-f term 4 w^2 / T^2
    paired = slice(1, len(f) - 1 if t % 2 == 0 else len(f))
    var = (np.sum(w ** 2) + 3.0 * np.sum(w[paired] ** 2)) / t ** 2
    return np.fft.irfft(re + 1j * im, n=t, axis=-1) / np.sqrt(var)


def evaluate(sim, start_q, actions, candidates, metric, cost_mode: str, start_qd=None):
    """Costs (B,) of an action batch (B, T, 4), and the action count to execute (B,).

    Non-finite rollouts cost +inf. In "best_step" mode the cost is the metric's minimum
    over action boundaries 1..T and the count is where it is reached. ``start_qd``: the
    start velocities (N, 3), m/s (None: at rest).
    """
    moving = {} if start_qd is None else {"start_qd": start_qd}   # a start at rest: any simulator
    if cost_mode == "final":
        res = sim.rollout(start_q, actions, candidates, **moving)
        cost = finite_costs(metric(res.final_q), res.finite)
        return cost, np.full(len(cost), actions.shape[1])
    res = sim.rollout(start_q, actions, candidates, cost_fn=metric, **moving)
    step_costs = finite_costs(res.step_costs[:, 1:], res.finite)
    best = np.argmin(step_costs, axis=1)
    return step_costs[np.arange(len(best)), best], best + 1


def draw_samples(rng: np.random.Generator, mean: np.ndarray, std: np.ndarray, count: int,
                 beta: float, pick_segment: int = 1) -> np.ndarray:
    """``count`` action sequences (count, T, 4) around ``mean`` (T, 4), clipped to [-1, 1].

    beta = 0 draws every value independently (the paper's sampler, the very same draws);
    beta > 0 colours each of the four action values along the horizon
    (:func:`powerlaw_noise`). ``pick_segment`` S > 1 then redraws the pick value's noise
    once per S actions (drawn after the rest, so S = 1 leaves the other draws as they were)."""
    horizon = mean.shape[0]
    if beta == 0.0:
        noise = rng.standard_normal((count,) + mean.shape)
    else:
        noise = powerlaw_noise(rng, beta, (count, mean.shape[1], horizon)).transpose(0, 2, 1)
    if pick_segment > 1:
        segments = -(-horizon // pick_segment)
        noise[..., 0] = np.repeat(rng.standard_normal((count, segments)), pick_segment, axis=1)[:, :horizon]
    return np.clip(mean + std * noise, -1.0, 1.0)


def cem_plan(sim, start_q: np.ndarray, candidates: np.ndarray, metric, horizon: int, config: CEMConfig,
             seed: int = 0, progress: ProgressFn | None = None, refine=None,
             init_mean: np.ndarray | None = None, start_qd: np.ndarray | None = None,
             init_elites: np.ndarray | None = None, init_plan: np.ndarray | None = None) -> PlanResult:
    """Plan with CEM.

    Args:
        sim: a ``BatchedSimulator`` (the whole population is one batched rollout).
        start_q: (N, 3) start configuration, metres.
        candidates: (K,) particles the pick value chooses among.
        metric: configurations (B, N, 3) -> costs (B,), from ``kp_warp.tasks.metrics``.
        horizon: T, actions per plan.
        config: CEM settings.
        seed: seeds the sampler; the same seed on the CPU gives the same plan.
        progress: called after each iteration with (iteration, best cost).
        refine: optional hook ``refine(elite_actions, elite_costs) -> (actions, costs,
            rollouts_spent)`` run after each iteration (gradient refinement); its samples
            re-enter the elite set.
        init_mean: (horizon, 4) first sampling mean (a warm start, e.g. MPC's previous
            mean shifted by the actions executed); None for 0, as the authors.
        start_qd: (N, 3) start velocities, m/s (None: at rest): a plan made from a
            moving cloth's state.
        init_elites: (E, horizon, 4) elites of an earlier plan (MPC's, shifted by the
            executed actions); with ``config.keep_elites`` > 0 the first iteration
            carries them like its own.
        init_plan: (horizon, 4) a plan to start from (a warm start, e.g. the scripted
            policy's): the first sampling mean (in place of ``init_mean``), and sample 0 of
            the first iteration, so the plan returned costs at most what it does.

    Returns:
        A :class:`PlanResult` with the best plan found; ``extra["mean"]`` holds the
        sampling mean after the last iteration, (horizon, 4); ``extra["elites"]`` the
        last iteration's elites, best first (E, horizon, 4).
    """
    rng = np.random.default_rng(seed)
    dim = (horizon, 4)
    if init_mean is not None and np.shape(init_mean) != dim:
        raise ValueError(f"init_mean must have shape {dim}, got {np.shape(init_mean)}")
    if init_elites is not None and (np.ndim(init_elites) != 3 or np.shape(init_elites)[1:] != dim):
        raise ValueError(f"init_elites must have shape (E, {horizon}, 4), got {np.shape(init_elites)}")
    if init_plan is not None:
        if init_mean is not None:
            raise ValueError("give init_mean or init_plan, not both: init_plan is the first mean")
        if np.shape(init_plan) != dim:
            raise ValueError(f"init_plan must have shape {dim}, got {np.shape(init_plan)}")
        init_mean = np.clip(np.asarray(init_plan, dtype=np.float64), -1.0, 1.0)
    mean = np.zeros(dim) if init_mean is None else np.array(init_mean, dtype=np.float64)
    std = np.full(dim, np.sqrt(config.init_var))
    best_a, best_c, best_steps = None, np.inf, horizon
    history, seconds, rollouts, rollout_history = [], [], 0, []
    elites = np.zeros((0,) + dim) if init_elites is None else np.asarray(init_elites, dtype=np.float64)
    if config.stop_cost is not None and init_plan is not None:
        # a warm start that already reaches the stop is the plan: one rollout, no sampling
        t0 = time.perf_counter()
        c0, s0 = evaluate(sim, start_q, init_mean[None], candidates, metric, config.cost_mode, start_qd)
        rollouts += 1
        if np.isfinite(c0[0]) and c0[0] <= config.stop_cost:
            seconds.append(time.perf_counter() - t0)
            if progress is not None:
                progress(0, float(c0[0]))
            return PlanResult(init_mean.copy(), np.asarray(candidates), float(c0[0]), [float(c0[0])], seconds, rollouts,
                              int(s0[0]), {"rollout_history": [rollouts], "mean": init_mean.copy(),
                                           "elites": init_mean[None].copy(), "warm_start_only": True})
    for it in range(config.iterations):
        t0 = time.perf_counter()
        pop = config.population_at(it)
        samples = draw_samples(rng, mean, std, pop, config.noise_beta, config.pick_segment)
        # iCEM's memory: a fraction of the last elites in place of as many fresh samples
        # (never slot 0, which elitism holds)
        n_keep = min(int(np.ceil(config.keep_elites * len(elites))), pop - 1) if config.keep_elites > 0 else 0
        if n_keep:
            samples[pop - n_keep:] = elites[:n_keep]
        if config.mean_last and it == config.iterations - 1:
            samples[min(1, pop - 1)] = np.clip(mean, -1.0, 1.0)
        if config.elitism and best_a is not None:
            samples[0] = best_a
        elif it == 0 and init_plan is not None:
            samples[0] = init_mean
        cost, steps = evaluate(sim, start_q, samples, candidates, metric, config.cost_mode, start_qd)
        rollouts += len(samples)
        order = np.argsort(cost, kind="stable")
        elite_idx = order[: config.elites]
        elite_idx = elite_idx[np.isfinite(cost[elite_idx])]
        elites, elite_cost, elite_steps = samples[elite_idx], cost[elite_idx], steps[elite_idx]
        if refine is not None and len(elites):
            ra, rc, spent = refine(elites, elite_cost)
            rollouts += spent
            pool_a = np.concatenate([elites, ra])
            pool_c = np.concatenate([elite_cost, rc])
            pool_s = np.concatenate([elite_steps, np.full(len(ra), horizon)])
            keep = np.argsort(pool_c, kind="stable")[: config.elites]
            keep = keep[np.isfinite(pool_c[keep])]
            elites, elite_cost, elite_steps = pool_a[keep], pool_c[keep], pool_s[keep]
        if len(elites) and elite_cost[0] < best_c:
            best_a, best_c, best_steps = elites[0].copy(), float(elite_cost[0]), int(elite_steps[0])
        if len(elites) >= 1:
            mean = elites.mean(axis=0)
            std = np.maximum(elites.std(axis=0), config.min_std)
        history.append(best_c)
        rollout_history.append(rollouts)
        seconds.append(time.perf_counter() - t0)
        if progress is not None:
            progress(it, best_c)
        if config.stop_cost is not None and best_c <= config.stop_cost:
            break
    if best_a is None:
        raise RuntimeError("every CEM rollout went non-finite; no plan to return")
    return PlanResult(best_a, np.asarray(candidates), best_c, history, seconds, rollouts, best_steps,
                      {"rollout_history": rollout_history, "mean": mean, "elites": np.array(elites)})
