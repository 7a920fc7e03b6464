"""The paper's pipeline for one task (Fig. 1, Alg. 1, Sec. III-D), with typed arguments:

    for each subgoal: simplify the goal -> key particles -> plan -> execute -> next start

Hydra stops at ``experiments/``; this module takes a :class:`~kp_warp.tasks.Task` and a
:class:`PlannerSpec` and returns a :class:`RunResult`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from kp_warp.planners.base import PlanResult
from kp_warp.planners.cem import CEMConfig, cem_plan
from kp_warp.planners.scripted import scripted_plan
from kp_warp.sim.rollout import RolloutResult
from kp_warp.tasks import Task

PLANNER_KINDS = ("cem_simple", "cem_original", "cem_random", "scripted", "cem_grad")


@dataclass
class PlannerSpec:
    """Which planner, over which candidates.

    Attributes:
        name: one of :data:`PLANNER_KINDS`.
        candidates: "key" (key particles), "all", or "random" (a seeded random subset of
            the key-particle count).
        cem: CEM settings (ignored by the scripted planner).
        simplify: keyword arguments of ``kp_warp.simplify.reduce_action_space``.
        refine: optional gradient-refinement settings for ``cem_grad``.
        mode: "open_loop" (plan once per subgoal, as the paper) or "mpc" (plan, execute
            the first ``replan_every`` actions, replan from the state reached over the
            remaining horizon, warm-started from the previous mean shifted by them).
        replan_every: K, actions executed between replans in "mpc" mode.
    """

    name: str
    candidates: str = "key"
    cem: CEMConfig = field(default_factory=CEMConfig)
    simplify: dict = field(default_factory=dict)
    refine: dict | None = None
    mode: str = "open_loop"
    replan_every: int | None = None

    def __post_init__(self):
        if self.name not in PLANNER_KINDS:
            raise ValueError(f"unknown planner {self.name!r}; expected one of {list(PLANNER_KINDS)}")
        if self.candidates not in ("key", "all", "random"):
            raise ValueError(f"candidates must be 'key', 'all' or 'random', got {self.candidates!r}")
        if self.mode not in ("open_loop", "mpc"):
            raise ValueError(f"mode must be 'open_loop' or 'mpc', got {self.mode!r}")
        if self.mode == "mpc":
            if self.name == "scripted":
                raise ValueError("mode=mpc needs a CEM planner; the scripted policy does not plan")
            if self.replan_every is None or int(self.replan_every) < 1:
                raise ValueError(f"mode=mpc needs replan_every >= 1 (actions between replans), "
                                 f"got {self.replan_every!r}")
            if self.cem.cost_mode != "final":
                raise ValueError("mode=mpc executes the first replan_every actions of each plan; "
                                 "use cem.cost_mode=final")


@dataclass
class SubgoalRun:
    name: str
    key_particles: np.ndarray
    candidates: np.ndarray
    plan: PlanResult
    reduction: object
    start_q: np.ndarray
    states: np.ndarray
    final_cost: float
    simplify_seconds: float


@dataclass
class RunResult:
    """Everything a run produced.

    Attributes:
        subgoals: one :class:`SubgoalRun` per subgoal, in order.
        states: (T_total + 1, N, 3) positions at each executed action boundary, metres.
        actions: (T_total, 4) executed normalised actions.
        pick_particles: (T_total,) int, the held particle per action, -1 None.
        deltas: (T_total, 3) metres per sim step.
        final_cost: the task metric of the last subgoal after execution, metres.
    """

    subgoals: list
    states: np.ndarray
    actions: np.ndarray
    pick_particles: np.ndarray
    deltas: np.ndarray
    final_cost: float


def choose_candidates(spec: PlannerSpec, key_particles: np.ndarray, n: int, seed: int) -> np.ndarray:
    """The particles a planner picks among: key particles, all N, or a random subset."""
    if spec.candidates == "all":
        return np.arange(n)
    if spec.candidates == "random":
        rng = np.random.default_rng(seed + 7919)
        return np.sort(rng.choice(n, size=min(len(key_particles), n), replace=False))
    return np.asarray(key_particles)


def plan_horizons(task: Task, spec: PlannerSpec) -> list[int]:
    """The horizon of each plan made for one subgoal: [T] open loop; T, T - K, T - 2K, ...
    in MPC mode."""
    if spec.mode != "mpc":
        return [task.horizon]
    return list(range(task.horizon, 0, -int(spec.replan_every)))


def planned_rollouts(task: Task, spec: PlannerSpec) -> int:
    """Rollouts a run spends: population x iterations per plan for CEM (one plan per
    subgoal open loop, one per replan in MPC mode; cem_grad's refinement comes on top),
    one per subgoal for the scripted policy; plus one execution rollout per subgoal."""
    per_plan = 1 if spec.name == "scripted" else spec.cem.population * spec.cem.iterations
    return (per_plan * len(plan_horizons(task, spec)) + 1) * len(task.subgoals)


def estimate_seconds(task: Task, spec: PlannerSpec, workers: int | None = None) -> tuple[float, float]:
    """About how long a run takes, from two timed batches of one action each.

    A batched rollout costs a fixed overhead per launch plus a share per instance, so one
    rollout timed alone says little about a population of 200 (the rope's overhead is
    nearly all of it). Two batch sizes, ``workers`` and up to ``8 x workers`` instances,
    give that line. It is extrapolated to the population and scaled by the horizon, then
    multiplied by the CEM iterations of every plan (MPC replans over shorter horizons),
    plus one execution rollout per subgoal. A crumpled cloth's contacts cost more than the flat start's, so for a cloth
    the figure is a lower estimate (about 1.3x; docs/sim.md).

    Returns:
        (seconds for the whole run, seconds per planning iteration, or per scripted
        rollout).
    """
    sim = task.simulator(workers)
    pop = 1 if spec.name == "scripted" else spec.cem.population
    iterations = 1 if spec.name == "scripted" else spec.cem.iterations
    small = sim.workers
    large = max(2 * small, min(pop, 8 * small))
    try:
        def timed(batch: int) -> float:
            acts = np.zeros((batch, 1, 4))
            acts[..., 0] = 1.0  # nothing held: the cost of the physics, not of a pick
            t = time.perf_counter()
            sim.rollout(task.start_q, acts, candidates=[0])
            return time.perf_counter() - t

        timed(small)  # first use allocates buffers
        t_small, t_large = timed(small), timed(large)
    finally:
        sim.close()
    slope = max((t_large - t_small) / (large - small), 0.0)
    fixed = max(t_small - slope * small, 0.0)

    def batch_seconds(batch: int, horizon: int) -> float:
        return (fixed + slope * batch) * horizon

    per_iteration = batch_seconds(pop, task.horizon)
    planning = sum(iterations * batch_seconds(pop, h) for h in plan_horizons(task, spec))
    total = len(task.subgoals) * (planning + batch_seconds(1, task.horizon))
    return total, per_iteration


def mpc_plan_execute(sim, start: np.ndarray, cand: np.ndarray, metric, horizon: int, spec: PlannerSpec,
                     seed: int, progress=None, refine=None) -> tuple[PlanResult, RolloutResult]:
    """Closed-loop CEM for one subgoal: plan over the remaining horizon, execute the first
    K = ``spec.replan_every`` actions, observe the state reached, replan from it, each
    replan warm-started from the previous sampling mean shifted by K. The key particles
    (``cand``) stay those of the subgoal.

    With K >= horizon this is one plan executed whole: the open-loop run, bit for bit.

    Returns:
        A :class:`PlanResult` of the executed actions (its cost is the executed final
        state's metric, its ``rollouts`` the planning rollouts of every replan;
        ``extra["replans"]``), and the executed trajectory.
    """
    k_exec = int(spec.replan_every)
    state, mean, done, r = np.asarray(start, dtype=np.float64), None, 0, 0
    actions, states, picks, deltas = [], [np.asarray(start, np.float32)[None]], [], []
    history, seconds, rollouts = [], [], 0
    finite = True
    while done < horizon:
        plan = cem_plan(sim, state, cand, metric, horizon - done, spec.cem, seed=seed + 7 * r,
                        progress=progress if r == 0 else None, refine=refine, init_mean=mean)
        k = min(k_exec, horizon - done)
        ex = sim.rollout(state, plan.actions[None, :k], cand, record=True)
        finite &= bool(ex.finite[0])
        actions.append(plan.actions[:k])
        states.append(ex.states[0, 1:])
        picks.append(ex.pick[0])
        deltas.append(ex.delta[0])
        history += plan.cost_history
        seconds += plan.iteration_seconds
        rollouts += plan.rollouts
        state = ex.final_q[0].astype(np.float64)
        mean = plan.extra["mean"][k:]
        done += k
        r += 1
    acts = np.concatenate(actions)
    final = state[None].astype(np.float32)
    cost = float(metric(final)[0]) if finite else float("inf")
    result = PlanResult(acts, np.asarray(cand), cost, history, seconds, rollouts, horizon, {"replans": r})
    return result, RolloutResult(final, np.array([finite]), np.concatenate(states)[None], None,
                                 np.concatenate(picks)[None], np.concatenate(deltas)[None])


def run_pipeline(task: Task, spec: PlannerSpec, seed: int = 0, workers: int | None = None,
                 progress_factory: Callable | None = None, log: Callable[[str], None] = lambda s: None) -> RunResult:
    """Simplify, plan and execute every subgoal of ``task`` in turn (paper Sec. III-D).

    Args:
        task: the task.
        spec: the planner.
        seed: planner seed (the random subset uses it too).
        workers: CPU threads for rollouts (None: all cores).
        progress_factory: ``f(subgoal_name, iterations) -> (callback, close)`` for a
            progress bar; callback(iteration, best_cost).
        log: line logger.
    """
    from kp_warp.simplify import reduce_action_space

    sim = task.simulator(workers)
    start = task.start_q.copy()
    runs, all_states, all_actions, all_pick, all_delta = [], [start[None].astype(np.float32)], [], [], []
    try:
        for k, sg in enumerate(task.subgoals):
            t0 = time.perf_counter()
            red = reduce_action_space(task.rest_q, sg.goal_q, task.faces, seed=seed, **spec.simplify)
            simplify_s = time.perf_counter() - t0
            key = np.asarray(red.key_particles)
            cand = choose_candidates(spec, key, task.model.particle_count, seed + 1000 * k)
            log(f"[{sg.name}] {len(key)} key particles {key.tolist()} (N_S = {red.n_elements}); "
                f"planning over {len(cand)} candidates")
            metric = sg.make_metric(start)
            if spec.name == "scripted":
                plan = scripted_plan(sim, start, sg.goal_q, key, metric, task.horizon)
            else:
                cb, close = (None, lambda: None)
                if progress_factory is not None:
                    cb, close = progress_factory(sg.name, spec.cem.iterations)
                refine = None
                if spec.refine is not None:
                    from kp_warp.planners.grad import make_refiner

                    refine = make_refiner(task, sim, start, cand, sg, spec.refine)
                try:
                    if spec.mode == "mpc":
                        plan, ex = mpc_plan_execute(sim, start, cand, metric, task.horizon, spec, seed + 1000 * k,
                                                    cb, refine)
                    else:
                        plan = cem_plan(sim, start, cand, metric, task.horizon, spec.cem, seed=seed + 1000 * k,
                                        progress=cb, refine=refine)
                finally:
                    close()
                if refine is not None:
                    plan.extra["refine_history"] = refine.history
            steps = plan.steps or task.horizon
            actions = plan.actions[:steps]
            if spec.mode != "mpc":
                ex = sim.rollout(start, actions[None], plan.candidates, record=True)
            if not ex.finite[0]:
                raise RuntimeError(f"executing the plan for subgoal {sg.name!r} went non-finite")
            final_cost = float(metric(ex.final_q)[0])
            runs.append(SubgoalRun(sg.name, key, np.asarray(plan.candidates), plan, red, start.copy(),
                                   ex.states[0], final_cost, simplify_s))
            all_states.append(ex.states[0, 1:])
            all_actions.append(actions)
            all_pick.append(ex.pick[0])
            all_delta.append(ex.delta[0])
            start = ex.final_q[0].astype(np.float64)
            log(f"[{sg.name}] plan cost {plan.cost:.4f} m, executed cost {final_cost:.4f} m")
    finally:
        sim.close()
    return RunResult(runs, np.concatenate(all_states), np.concatenate(all_actions).astype(np.float32),
                     np.concatenate(all_pick).astype(np.int64), np.concatenate(all_delta).astype(np.float32),
                     runs[-1].final_cost)
