"""Cross-entropy method over open-loop action sequences (paper Sec. IV-A; REFERENCE.md
"CEM as the authors ran it"): one plan of dimension 4T, Gaussian samples clipped to
[-1, 1], mean and variance refitted to the elites with no smoothing, and the best sample
so far kept in the population (elitism) and returned."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from kp_warp.planners.base import PlanResult, ProgressFn
from kp_warp.tasks.metrics import finite_costs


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
    """

    population: int = 200
    elites: int = 20
    iterations: int = 30
    init_var: float = 0.5
    elitism: bool = True
    cost_mode: str = "final"
    min_std: float = 0.0

    def __post_init__(self):
        if self.population < 2 or not 1 <= self.elites <= self.population:
            raise ValueError(f"need population >= 2 and 1 <= elites <= population, got "
                             f"{self.population}, {self.elites}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if self.cost_mode not in ("final", "best_step"):
            raise ValueError(f"cost_mode must be 'final' or 'best_step', got {self.cost_mode!r}")


def evaluate(sim, start_q, actions, candidates, metric, cost_mode: str):
    """Costs (B,) of an action batch (B, T, 4), and the action count to execute (B,).

    Non-finite rollouts cost +inf. In "best_step" mode the cost is the metric's minimum
    over action boundaries 1..T and the count is where it is reached.
    """
    if cost_mode == "final":
        res = sim.rollout(start_q, actions, candidates)
        cost = finite_costs(metric(res.final_q), res.finite)
        return cost, np.full(len(cost), actions.shape[1])
    res = sim.rollout(start_q, actions, candidates, cost_fn=metric)
    step_costs = finite_costs(res.step_costs[:, 1:], res.finite)
    best = np.argmin(step_costs, axis=1)
    return step_costs[np.arange(len(best)), best], best + 1


def cem_plan(sim, start_q: np.ndarray, candidates: np.ndarray, metric, horizon: int, config: CEMConfig,
             seed: int = 0, progress: ProgressFn | None = None, refine=None,
             init_mean: np.ndarray | None = None) -> PlanResult:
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

    Returns:
        A :class:`PlanResult` with the best plan found; ``extra["mean"]`` holds the
        sampling mean after the last iteration, (horizon, 4).
    """
    rng = np.random.default_rng(seed)
    dim = (horizon, 4)
    if init_mean is not None and np.shape(init_mean) != dim:
        raise ValueError(f"init_mean must have shape {dim}, got {np.shape(init_mean)}")
    mean = np.zeros(dim) if init_mean is None else np.array(init_mean, dtype=np.float64)
    std = np.full(dim, np.sqrt(config.init_var))
    best_a, best_c, best_steps = None, np.inf, horizon
    history, seconds, rollouts, rollout_history = [], [], 0, []
    for it in range(config.iterations):
        t0 = time.perf_counter()
        samples = np.clip(mean + std * rng.standard_normal((config.population,) + dim), -1.0, 1.0)
        if config.elitism and best_a is not None:
            samples[0] = best_a
        cost, steps = evaluate(sim, start_q, samples, candidates, metric, config.cost_mode)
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
    if best_a is None:
        raise RuntimeError("every CEM rollout went non-finite; no plan to return")
    return PlanResult(best_a, np.asarray(candidates), best_c, history, seconds, rollouts, best_steps,
                      {"rollout_history": rollout_history, "mean": mean})
