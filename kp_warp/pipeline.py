"""The paper's pipeline for one task (Fig. 1, Alg. 1, Sec. III-D), with typed arguments:

    for each subgoal: simplify the goal -> key particles -> plan -> execute -> next start

Hydra stops at ``experiments/``; this module takes a :class:`~kp_warp.tasks.Task` and a
:class:`PlannerSpec` and returns a :class:`RunResult`.

Planning and execution may use different models: the plan may be made on a
coarse cloth of the same size (``PlannerSpec.model="coarse"``,
:mod:`kp_warp.planners.coarse`) and executed on another simulator (a mismatched model,
:mod:`kp_warp.sim.mismatch`). What is executed is what is scored.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from kp_warp.planners.base import PlanResult
from kp_warp.planners.cem import CEMConfig, cem_plan
from kp_warp.planners.coarse import CoarseMap
from kp_warp.planners.scripted import scripted_plan, sim_scripted_actions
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
        model: "full" (plan on the task's model) or "coarse" (plan on an M x M cloth of
            the same physical size, execute on the task's; a named cloth task only).
        coarse_dim: M, the coarse cloth's side in particles (model="coarse"; >= 4 and
            fewer than the task's).
        warm_start: "none" (the first CEM mean is 0, as the authors) or "scripted": each
            subgoal's first plan starts from the scripted policy over the planner's own
            candidates (pick each, lift it, carry it above its goal position, release;
            ``kp_warp.planners.scripted``), as its first mean and first sample.
        reextract: in "mpc" mode over key particles, at every replan the key particles of
            the reached state itself (Alg. 1 run on it as if it were the goal: its
            corners, creases and ridges) join the candidates, which only grow within a
            subgoal; False: the goal's key particles throughout, as the paper.
        fine_iterations: model="coarse" only: after each plan made on the coarse cloth,
            this many more CEM iterations on the task's own cloth (the executed one's
            nominal model), warm-started from the coarse plan (its first sample and first
            mean; with ``cem.keep_elites`` > 0 its last elites re-enter), at the first
            variance the coarse plan's last elites spread over (their mean per-dimension
            variance). 0: the coarse plan is executed as it is.
    """

    name: str
    candidates: str = "key"
    cem: CEMConfig = field(default_factory=CEMConfig)
    simplify: dict = field(default_factory=dict)
    refine: dict | None = None
    mode: str = "open_loop"
    replan_every: int | None = None
    model: str = "full"
    coarse_dim: int | None = None
    warm_start: str = "none"
    reextract: bool = False
    fine_iterations: int = 0

    def __post_init__(self):
        if self.name not in PLANNER_KINDS:
            raise ValueError(f"unknown planner {self.name!r}; expected one of {list(PLANNER_KINDS)}")
        if self.candidates not in ("key", "all", "random"):
            raise ValueError(f"candidates must be 'key', 'all' or 'random', got {self.candidates!r}")
        if self.warm_start not in ("none", "scripted"):
            raise ValueError(f"planner.warm_start must be 'none' or 'scripted', got {self.warm_start!r}")
        if self.warm_start != "none" and self.name == "scripted":
            raise ValueError("planner.warm_start starts a CEM plan; the scripted planner does not plan")
        if self.mode not in ("open_loop", "mpc"):
            raise ValueError(f"mode must be 'open_loop' or 'mpc', got {self.mode!r}")
        if not isinstance(self.cem, CEMConfig):
            raise ValueError(f"planner.cem must be a CEMConfig, got {type(self.cem).__name__}")
        if not isinstance(self.simplify, dict):
            raise ValueError(f"planner.simplify must be a mapping of reduce_action_space options, got {self.simplify!r}")
        if self.name == "cem_grad" and self.refine is None:
            raise ValueError("planner cem_grad needs a planner.refine block (elites, steps, lr); without it, it is "
                             "plain CEM: use planner=cem_simple")
        if self.refine is not None and self.name != "cem_grad":
            raise ValueError(f"planner.refine is set on planner {self.name!r}; only cem_grad refines elites "
                             f"(use planner=cem_grad, or drop the refine block)")
        if self.mode == "mpc":
            if self.name == "scripted":
                raise ValueError("mode=mpc needs a CEM planner; the scripted policy does not plan")
            k = self.replan_every
            if isinstance(k, bool) or not isinstance(k, (int, float)) or not float(k).is_integer() or k < 1:
                raise ValueError(f"mode=mpc needs planner.replan_every, an integer >= 1 (actions between "
                                 f"replans), got {k!r}")
            self.replan_every = int(k)
            if self.cem.cost_mode != "final":
                raise ValueError("mode=mpc executes the first replan_every actions of each plan; "
                                 "use cem.cost_mode=final")
        elif self.replan_every is not None:
            raise ValueError(f"planner.replan_every={self.replan_every!r} is set but planner.mode={self.mode!r}; "
                             f"set planner.mode=mpc to replan, or drop replan_every")
        if not isinstance(self.reextract, bool):
            raise ValueError(f"planner.reextract must be true or false, got {self.reextract!r}")
        if self.reextract and (self.mode != "mpc" or self.candidates != "key" or self.model != "full"):
            raise ValueError("planner.reextract re-extracts the key particles at each replan: it needs "
                             f"planner.mode=mpc, candidates=key and model=full (got mode={self.mode!r}, "
                             f"candidates={self.candidates!r}, model={self.model!r})")
        if self.model not in ("full", "coarse"):
            raise ValueError(f"planner.model must be 'full' or 'coarse', got {self.model!r}")
        if self.model == "coarse":
            if self.name == "scripted":
                raise ValueError("planner.model=coarse needs a CEM planner; the scripted policy does not plan")
            m = self.coarse_dim
            if isinstance(m, bool) or not isinstance(m, int) or m < 4:
                raise ValueError(f"planner.model=coarse needs planner.coarse_dim, an integer >= 4 (the coarse "
                                 f"cloth's side in particles), got {m!r}")
        elif self.coarse_dim is not None:
            raise ValueError(f"planner.coarse_dim={self.coarse_dim!r} is set but planner.model=full; "
                             f"set planner.model=coarse to plan on the coarse cloth")
        f = self.fine_iterations
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not float(f).is_integer() or f < 0:
            raise ValueError(f"planner.fine_iterations must be an integer >= 0, got {f!r}")
        self.fine_iterations = int(f)
        if self.fine_iterations and self.model != "coarse":
            raise ValueError(f"planner.fine_iterations={self.fine_iterations} refines a coarse plan on the task's "
                             "cloth: it needs planner.model=coarse (with model=full every iteration already runs "
                             "there; raise planner.cem.iterations instead)")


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
    per_plan = 1 if spec.name == "scripted" else spec.cem.rollouts()
    return (per_plan * len(plan_horizons(task, spec)) + 1) * len(task.subgoals)


def estimate_seconds(task: Task, spec: PlannerSpec, workers: int | None = None,
                     plan_task: Task | None = None) -> tuple[float, float]:
    """About how long a run takes, from two timed batches of one action each.

    A batched rollout costs a fixed overhead per launch plus a share per instance, so one
    rollout timed alone says little about a population of 200 (the rope's overhead is
    nearly all of it). Two batch sizes, ``workers`` and up to ``8 x workers`` instances,
    give that line. It is extrapolated to the population and scaled by the horizon, then
    multiplied by the CEM iterations of every plan (MPC replans over shorter horizons),
    plus one execution rollout per subgoal. A crumpled cloth's contacts cost more than the flat start's, so for a cloth
    the figure is a lower estimate (about 1.3x; docs/sim.md). The batches are timed on
    ``plan_task`` (the coarse task of ``planner.model=coarse``; default ``task``), where
    the rollouts are spent; the execution rollouts are counted at its rate too.

    Returns:
        (seconds for the whole run, seconds per planning iteration, or per scripted
        rollout).
    """
    plan_task = task if plan_task is None else plan_task
    sim = plan_task.simulator(workers)
    pop = 1 if spec.name == "scripted" else spec.cem.population
    pops = [1] if spec.name == "scripted" else [spec.cem.population_at(i) for i in range(spec.cem.iterations)]
    small = sim.workers
    large = max(2 * small, min(pop, 8 * small))
    try:
        def timed(batch: int) -> float:
            acts = np.zeros((batch, 1, 4))
            acts[..., 0] = 1.0  # nothing held: the cost of the physics, not of a pick
            t = time.perf_counter()
            sim.rollout(plan_task.start_q, acts, candidates=[0])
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
    planning = sum(batch_seconds(p, h) for h in plan_horizons(task, spec) for p in pops)
    total = len(task.subgoals) * (planning + batch_seconds(1, task.horizon))
    return total, per_iteration


@dataclass(frozen=True)
class Scene:
    """One side of a subgoal, planning or execution: what is simulated, which particles may
    be picked, and how a state is scored.

    Planning and execution are two scenes. They are the same scene as the paper runs it;
    a mismatched execution model changes ``sim``; a coarse planning cloth changes all four
    fields of the planning scene (:func:`run_pipeline` builds them).

    Attributes:
        sim: a ``BatchedSimulator`` (anything with its ``rollout`` and ``close``).
        candidates: (C,) int, the particles a plan's pick slots mean on this scene's object.
        metric: (B, N, 3) positions, metres -> (B,) cost, metres.
        observe: executed (N_exec, 3) positions or velocities -> this scene's (N, 3); the
            identity where the scene simulates the executed object itself, the
            restriction to the coarse cloth where it does not.
    """

    sim: object
    candidates: np.ndarray
    metric: Callable
    observe: Callable[[np.ndarray], np.ndarray] = field(default=lambda q: q)


def plan_and_execute(planning: Scene, execution: Scene, start: np.ndarray, horizon: int, spec: PlannerSpec,
                     seed: int, start_qd: np.ndarray | None = None, progress=None,
                     make_refine: Callable | None = None,
                     init_plan: np.ndarray | None = None,
                     reextract: Callable[[np.ndarray], np.ndarray] | None = None,
                     fine: Scene | None = None) -> tuple[PlanResult, RolloutResult]:
    """CEM for one subgoal (paper Sec. III-D), open loop or closed loop.

    Open loop (``spec.mode="open_loop"``, the paper): one plan over the horizon, made on
    ``planning`` from the observed start, executed whole on ``execution``.

    MPC (``spec.mode="mpc"``): plan over the remaining horizon, execute the first
    K = ``spec.replan_every`` actions, observe the state reached, replan from it, each
    replan warm-started from the previous sampling mean (and, with
    ``spec.cem.keep_elites`` > 0, its elites) shifted by K. The candidates stay the
    subgoal's. With K >= horizon this is the open-loop run, bit for bit.

    The state passed from chunk to chunk is positions and velocities: a run split into
    chunks executes as the same run whole (tested).

    Args:
        planning, execution: the two scenes; ``planning.candidates[i]`` and
            ``execution.candidates[i]`` are the same pick slot.
        start: (N, 3) executed start, metres; ``start_qd`` its velocities, m/s (None: at rest).
        horizon: T, actions.
        spec: the planner (a CEM one).
        seed: CEM seed of the first plan (replan r uses ``seed + 7 r``).
        progress: ``callback(iteration, best_cost)`` of the first plan.
        make_refine: ``f(planning_start_q, start_qd=planning_start_qd) -> refine`` hook for
            ``cem_plan`` (cem_grad), built for every plan from that plan's own start.
        init_plan: (horizon, 4) warm start of the first plan (``cem_plan``'s
            ``init_plan``); None: the first mean is 0.
        reextract: MPC only, with one scene simulating the other's object (model=full):
            executed (N, 3) positions -> (C,) particles that join the candidates of the
            next replan (``PlannerSpec.reextract``). The candidates only grow, so the
            shifted mean and elites keep their picks: each pick value is re-encoded to its
            particle's slot in the grown set. The result's actions are encoded over the
            last set, ``extra["candidates_per_plan"]`` lists each plan's.
        fine: with ``spec.fine_iterations`` > 0, the scene each plan is refined on after it
            is made on ``planning`` (the task's own cloth, nominal model, over the same
            pick slots; :func:`refine_on_fine`); None: no refinement.

    Returns:
        The :class:`PlanResult` over ``execution.candidates`` (open loop: the plan itself,
        its cost the planning model's prediction; MPC: the executed actions, the executed final state's
        ``execution.metric`` as cost, the planning rollouts of every replan,
        ``extra["replans"]``; cem_grad: ``extra["refine_history"]`` of every plan), and the
        executed trajectory (a :class:`RolloutResult` of
        one instance).
    """
    mpc = spec.mode == "mpc"
    k_exec = int(spec.replan_every) if mpc else horizon
    state = np.asarray(start, dtype=np.float64)
    state_qd = np.zeros_like(state) if start_qd is None else np.asarray(start_qd, dtype=np.float64)
    mean, kept, done, r = None, None, 0, 0
    actions, states, picks, deltas = [], [np.asarray(start, np.float32)[None]], [], []
    history, seconds, rollouts, finite, plan, refined = [], [], 0, True, None, []
    per_plan = []
    while done < horizon:
        if reextract is not None and r > 0:
            grown = grow_candidates(execution.candidates, reextract(state))
            if len(grown) > len(execution.candidates):
                mean = repick(mean, execution.candidates, grown)
                kept = None if kept is None else repick(kept, execution.candidates, grown)
                planning = replace(planning, candidates=grown)
                execution = replace(execution, candidates=grown)
        per_plan.append(np.asarray(execution.candidates))
        moving = {} if r == 0 and start_qd is None else {"start_qd": planning.observe(state_qd)}
        p_start = planning.observe(state)
        refine = None if make_refine is None else make_refine(p_start, start_qd=moving.get("start_qd"))
        plan = cem_plan(planning.sim, p_start, planning.candidates, planning.metric, horizon - done, spec.cem,
                        seed=seed + 7 * r, progress=progress if r == 0 else None, refine=refine,
                        init_mean=mean, init_elites=kept, init_plan=init_plan if r == 0 else None, **moving)
        if refine is not None:
            refined += refine.history
        if fine is not None:
            plan = refine_on_fine(plan, fine, state, state_qd if moving else None, spec, seed + 7 * r + 3)
        k = min(k_exec, horizon - done) if mpc else (plan.steps or horizon)
        ex = execution.sim.rollout(state, plan.actions[None, :k], execution.candidates, record=True,
                                   start_qd=state_qd)
        finite &= bool(ex.finite[0])
        actions.append(plan.actions[:k])
        states.append(ex.states[0, 1:])
        picks.append(ex.pick[0])
        deltas.append(ex.delta[0])
        history += plan.cost_history
        seconds += plan.iteration_seconds
        rollouts += plan.rollouts
        state, state_qd = ex.final_q[0].astype(np.float64), ex.final_qd[0].astype(np.float64)
        done += k if mpc else horizon
        if mpc:
            mean = plan.extra["mean"][k:]
            kept = plan.extra["elites"][:, k:] if len(plan.extra["elites"]) and done < horizon else None
        r += 1
    trajectory = RolloutResult(state[None].astype(np.float32), np.array([finite]), np.concatenate(states)[None],
                               None, np.concatenate(picks)[None], np.concatenate(deltas)[None],
                               state_qd[None].astype(np.float32))
    refine_extra = {} if make_refine is None else {"refine_history": refined}
    if not mpc:
        return replace(plan, candidates=np.asarray(execution.candidates), extra={**plan.extra, **refine_extra}), \
            trajectory
    cost = float(execution.metric(trajectory.final_q)[0]) if finite else float("inf")
    extra = {"replans": r, **refine_extra}
    executed = np.concatenate(actions)
    if reextract is not None:
        # each chunk's picks were slots of that plan's candidates: re-encode them over the last set
        executed = repick(executed, None, np.asarray(execution.candidates), particles=trajectory.pick[0])
        extra["candidates_per_plan"] = per_plan
    result = PlanResult(executed, np.asarray(execution.candidates), cost, history, seconds, rollouts,
                        horizon, extra)
    return result, trajectory


def refine_on_fine(plan: PlanResult, fine: Scene, start: np.ndarray, start_qd: np.ndarray | None,
                   spec: PlannerSpec, seed: int) -> PlanResult:
    """``spec.fine_iterations`` CEM iterations on the fine scene, warm-started from a plan
    made on a coarse one (``PlannerSpec.fine_iterations``).

    The coarse plan is the first sample and the first mean, so the result costs at most
    what the coarse plan costs on the fine cloth; with ``spec.cem.keep_elites`` > 0 its
    last elites re-enter too. The first variance is the mean per-dimension variance of
    those elites (the spread the coarse search ended at; ``spec.cem.init_var`` when there
    is at most one elite), floored at 1e-4.

    Args:
        plan: the coarse plan; its actions (T, 4) hold pick slots of ``fine.candidates``.
        fine: the task's own cloth, its candidates and metric.
        start: (N, 3) the fine cloth's start, metres; ``start_qd`` its velocities (None: at rest).

    Returns:
        The refined :class:`PlanResult`: its cost is the fine model's; cost history,
        iteration seconds and rollouts are the coarse plan's followed by the refinement's;
        ``extra["coarse_cost"]`` is the coarse plan's own predicted cost.
    """
    from kp_warp.planners.cem import cem_plan

    horizon = plan.actions.shape[0]
    elites = np.asarray(plan.extra.get("elites", np.zeros((0, horizon, 4))))
    var = float(np.mean(np.var(elites, axis=0))) if len(elites) > 1 else float(spec.cem.init_var)
    cfg = replace(spec.cem, iterations=spec.fine_iterations, init_var=max(var, 1e-4))
    moving = {} if start_qd is None else {"start_qd": np.asarray(start_qd, dtype=np.float64)}
    fp = cem_plan(fine.sim, np.asarray(start, dtype=np.float64), fine.candidates, fine.metric, horizon, cfg, seed=seed,
                  init_plan=np.asarray(plan.actions, dtype=np.float64),
                  init_elites=elites if len(elites) else None, **moving)
    return replace(fp, cost_history=list(plan.cost_history) + list(fp.cost_history),
                   iteration_seconds=list(plan.iteration_seconds) + list(fp.iteration_seconds),
                   rollouts=plan.rollouts + fp.rollouts,
                   extra={**fp.extra, "coarse_cost": float(plan.cost),
                          **{k: v for k, v in plan.extra.items() if k not in fp.extra}})


def grow_candidates(candidates: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """``candidates`` in their order, then the particles of ``extra`` not among them,
    ascending: (C + new,) int."""
    cand = np.asarray(candidates, dtype=np.int64)
    new = np.setdiff1d(np.asarray(extra, dtype=np.int64), cand)
    return np.concatenate([cand, new])


def repick(actions: np.ndarray, old: np.ndarray | None, new: np.ndarray,
           particles: np.ndarray | None = None) -> np.ndarray:
    """Actions (..., T, 4) whose pick values select from ``old`` candidates, re-encoded to
    select the same particles (or none) from ``new``, a superset; the deltas are kept.

    Args:
        particles: (..., T) the particle each action holds (-1 none), instead of decoding
            them from ``old`` (for executed actions whose chunks had different sets).
    """
    from kp_warp.sim.actions import decode_pick, encode_pick

    out = np.array(actions, dtype=np.float64)
    new = np.asarray(new, dtype=np.int64)
    if particles is None:
        old = np.asarray(old, dtype=np.int64)
        slot = decode_pick(out[..., 0], len(old))
        particles = np.where(slot < len(old), old[np.minimum(slot, len(old) - 1)], -1)
    particles = np.asarray(particles)
    where = {int(p): k for k, p in enumerate(new)}
    missing = sorted({int(p) for p in particles.ravel() if p >= 0 and int(p) not in where})
    if missing:
        raise ValueError(f"particles {missing} are not among the new candidates")
    slots = np.array([where.get(int(p), len(new)) for p in particles.ravel()], dtype=np.int64).reshape(particles.shape)
    out[..., 0] = encode_pick(slots, len(new))
    return out


def check_planning_model(spec: PlannerSpec, kind: str, name: str, grid_shape: tuple | None = None) -> None:
    """Refuse a planning model that the task cannot have.

    Args:
        spec: the planner.
        kind, name: the task's ("cloth", "cloth_side_fold").
        grid_shape: the task's (rows, cols) once it is built; None checks what the name
            and kind say (before building the task, so a bad setting fails early).

    Raises:
        ValueError: ``spec.model="coarse"`` on a rope or custom task, or with a
            ``coarse_dim`` not below the task's cloth side.
    """
    if spec.model != "coarse":
        return
    if kind != "cloth" or name == "custom":
        raise ValueError(f"planner.model=coarse needs one of the named cloth tasks (a grid cloth); "
                         f"task {name!r} is a {kind}" + (" from a goal file" if name == "custom" else ""))
    if grid_shape is not None and spec.coarse_dim >= min(grid_shape):
        raise ValueError(f"planner.coarse_dim={spec.coarse_dim} is not coarser than the task's "
                         f"{grid_shape[0]} x {grid_shape[1]} cloth; use a smaller M or planner.model=full")


def make_coarse_task(task: Task, dim: int, solver: dict | None = None, settle_steps: int | None = None) -> Task:
    """``task`` on a ``dim`` x ``dim`` cloth: ``make_task`` with the arguments ``task`` was
    built with (``task.info["build"]``: its solver overrides, settle steps, goal cache),
    the same horizon, action repeat, device and physical size. ``make_task`` gives the
    coarse cloth its resolution's solver settings, and the task's overrides go on top of
    them, so a fine task with friction 0.3 plans on a coarse cloth with friction 0.3.

    Args:
        solver: overrides on top of the task's own (None: the task's alone).
        settle_steps: None: the task's.
    """
    from kp_warp.tasks import make_task

    build = dict(task.info.get("build", {}))
    overrides = {**build.pop("solver", {}), **(solver or {})}
    if settle_steps is not None:
        build["settle_steps"] = settle_steps
    return make_task(task.name, **{**build, "dim": int(dim), "horizon": task.horizon,
                                   "action_repeat": task.action_repeat, "solver": overrides or None,
                                   "device": task.model.device, "side": task.object_size_m})


def coarse_map(task: Task, spec: PlannerSpec, coarse_task: Task) -> CoarseMap:
    """The particle map between ``task`` and the coarse task it is planned on, after
    checking that the coarse task is that task at ``spec.coarse_dim``.

    Raises:
        ValueError: another task, size, horizon or action repeat, or another physical
            size of cloth (:meth:`CoarseMap.between`).
    """
    m = spec.coarse_dim
    found = (coarse_task.name, coarse_task.model.grid_shape, coarse_task.horizon, coarse_task.action_repeat,
             len(coarse_task.subgoals))
    want = (task.name, (m, m), task.horizon, task.action_repeat, len(task.subgoals))
    if found != want:
        raise ValueError(f"the coarse task must be {task.name} on a {m} x {m} cloth with the task's horizon and "
                         f"action repeat; (name, grid, horizon, action_repeat, subgoals) = {found}, expected {want}")
    return CoarseMap.between(task.rest_q, coarse_task.rest_q, task.faces)


def run_pipeline(task: Task, spec: PlannerSpec, seed: int = 0, workers: int | None = None,
                 progress_factory: Callable | None = None, log: Callable[[str], None] = lambda s: None,
                 exec_sim=None, coarse_task: Task | None = None) -> RunResult:
    """Simplify, plan and execute every subgoal of ``task`` in turn (paper Sec. III-D).

    Key particles are always extracted on the task's goals, and plans always executed and
    scored on the task's cloth or rope. With ``spec.model="coarse"`` the plans are made
    on the coarse task (:mod:`kp_warp.planners.coarse`): candidates mapped to the coarse
    particles nearest them, each plan started from the executed state restricted to the
    coarse cloth and scored by the coarse subgoal's metric; the plan's pick slots are
    mapped back to the fine particles nearest the coarse candidates.

    Args:
        task: the task.
        spec: the planner.
        seed: planner seed (the random subset uses it too).
        workers: CPU threads for rollouts (None: all cores).
        progress_factory: ``f(subgoal_name, iterations) -> (callback, close)`` for a
            progress bar; callback(iteration, best_cost).
        log: line logger.
        exec_sim: a ``BatchedSimulator`` of the task's object that the plans are executed
            on, e.g. a mismatched model (:func:`kp_warp.sim.mismatch.execution_model`);
            None: the simulator plans are made on, as the paper. The caller closes it.
        coarse_task: with ``spec.model="coarse"``, the task on the coarse cloth (None:
            :func:`make_coarse_task`).

    Raises:
        ValueError: a planning model the task cannot have (:func:`check_planning_model`,
            :func:`coarse_map`).
    """
    from kp_warp.simplify import reduce_action_space

    check_planning_model(spec, task.kind, task.name, task.model.grid_shape)
    cmap = None
    if spec.model == "coarse":
        coarse_task = coarse_task if coarse_task is not None else make_coarse_task(task, spec.coarse_dim)
        cmap = coarse_map(task, spec, coarse_task)
    plan_task = task if cmap is None else coarse_task
    sim = task.simulator(workers)
    plan_sim = sim if cmap is None else plan_task.simulator(workers)
    ex_sim = sim if exec_sim is None else exec_sim
    start = task.start_q.copy()
    start_qd = None   # at rest; each subgoal then starts from the executed state, velocities included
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
            # what the planner sees: the task's own object, or the coarse cloth
            p_cand, p_metric, x_cand = cand, metric, cand
            if cmap is not None:
                p_sg, p_start = plan_task.subgoals[k], cmap.restrict(start)
                p_cand = np.arange(cmap.coarse_count) if spec.candidates == "all" else cmap.coarse_particles(cand)
                p_metric, x_cand = p_sg.make_metric(p_start), cmap.fine_particles(p_cand)
                log(f"[{sg.name}] on the {spec.coarse_dim} x {spec.coarse_dim} cloth: coarse candidates "
                    f"{p_cand.tolist()}, executed as fine particles {x_cand.tolist()}")
            if spec.name == "scripted":
                plan = scripted_plan(sim, start, sg.goal_q, key, metric, task.horizon, start_qd=start_qd)
                ex = ex_sim.rollout(start, plan.actions[None, :plan.steps or task.horizon], plan.candidates,
                                    record=True, start_qd=start_qd)
            else:
                cb, close = (None, lambda: None)
                if progress_factory is not None:
                    cb, close = progress_factory(sg.name, spec.cem.iterations)
                make_refine = None
                if spec.refine is not None:
                    from kp_warp.planners.grad import make_refiner

                    make_refine = functools.partial(make_refiner, plan_task, plan_sim, candidates=p_cand,
                                                    metric=p_metric, settings=spec.refine)
                planning = Scene(plan_sim, p_cand, p_metric, (lambda q: q) if cmap is None else cmap.restrict)
                # the scripted policy over the executed candidates; a pick slot means the
                # same particle on both scenes
                init_plan = None if spec.warm_start == "none" else \
                    sim_scripted_actions(sim, start, sg.goal_q, x_cand, task.horizon)
                reextract = None
                if spec.reextract:
                    def reextract(q, sub=k):
                        found = reduce_action_space(task.rest_q, q, task.faces, seed=seed + 1000 * sub,
                                                    **spec.simplify).key_particles
                        return np.asarray(found, dtype=np.int64)
                try:
                    fine = Scene(sim, x_cand, metric) if cmap is not None and spec.fine_iterations else None
                    plan, ex = plan_and_execute(planning, Scene(ex_sim, x_cand, metric), start, task.horizon, spec,
                                                seed + 1000 * k, start_qd=start_qd, progress=cb,
                                                make_refine=make_refine, init_plan=init_plan, reextract=reextract,
                                                fine=fine)
                finally:
                    close()
                if cmap is not None:
                    plan = replace(plan, extra={**plan.extra, "coarse_candidates": p_cand})
                if spec.reextract:
                    log(f"[{sg.name}] re-extracted candidates per plan: "
                        f"{[c.tolist() for c in plan.extra['candidates_per_plan']]}")
            actions = plan.actions[:ex.pick.shape[1]]
            if not ex.finite[0]:
                raise RuntimeError(f"executing the plan for subgoal {sg.name!r} went non-finite")
            final_cost = float(sg.score_metric(start)(ex.final_q)[0])
            runs.append(SubgoalRun(sg.name, key, np.asarray(plan.candidates), plan, red, start.copy(),
                                   ex.states[0], final_cost, simplify_s))
            all_states.append(ex.states[0, 1:])
            all_actions.append(actions)
            all_pick.append(ex.pick[0])
            all_delta.append(ex.delta[0])
            start, start_qd = ex.final_q[0].astype(np.float64), ex.final_qd[0].astype(np.float64)
            scored = " (scored on the indexed goal)" if sg.make_score is not None else ""
            log(f"[{sg.name}] plan cost {plan.cost:.4f} m, executed cost {final_cost:.4f} m{scored}")
    finally:
        sim.close()
        if plan_sim is not sim:
            plan_sim.close()
    return RunResult(runs, np.concatenate(all_states), np.concatenate(all_actions).astype(np.float32),
                     np.concatenate(all_pick).astype(np.int64), np.concatenate(all_delta).astype(np.float32),
                     runs[-1].final_cost)
