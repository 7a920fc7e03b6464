"""The scripted baseline (paper Sec. IV-C): the picker takes each key particle, lifts it,
moves it above its goal position, lowers it and releases it."""

from __future__ import annotations

import time

import numpy as np

from kp_warp.planners.base import PlanResult
from kp_warp.sim.actions import MAX_DELTA, encode_pick


def scripted_actions(start_q: np.ndarray, goal_q: np.ndarray, key_particles: np.ndarray, horizon: int,
                     action_repeat: int, lift: float = 0.05, min_move: float = 0.01,
                     max_delta: float = MAX_DELTA) -> np.ndarray:
    """Pick-lift-carry-lower-release per key particle, within ``horizon`` actions.

    Key particles that must move by less than ``min_move`` metres are skipped; the others
    go in order of decreasing distance to travel, each taking the actions it needs (lift
    by ``lift``, carry to ``lift`` above its goal position, release) until the horizon
    runs out. Each action moves at most ``max_delta * action_repeat`` per axis.

    Returns:
        (horizon, 4) normalised actions over the candidates ``key_particles``.
    """
    k = len(key_particles)
    disp = np.linalg.norm(goal_q[key_particles] - start_q[key_particles], axis=1)
    order = [i for i in np.argsort(-disp, kind="stable") if disp[i] >= min_move]
    none = np.array([1.0, 0.0, 0.0, 0.0])
    actions = np.tile(none, (horizon, 1))
    if not order:
        return actions
    step = max_delta * action_repeat
    t = 0
    for slot in order:
        if horizon - t < 2:
            break
        p = key_particles[slot]
        moves = []
        for seg in (np.array([0.0, lift, 0.0]), goal_q[p] - start_q[p]):
            n = max(1, int(np.ceil(np.max(np.abs(seg)) / step - 1e-9)))
            moves += [seg / n] * n
        moves = moves[: horizon - t - 1]        # keep one action to release
        for d in moves:
            actions[t] = np.concatenate([[encode_pick(slot, k)], np.clip(d / step, -1, 1)])
            t += 1
        actions[t] = none
        t += 1
    return actions


def sim_scripted_actions(sim, start_q, goal_q, candidates, horizon: int, lift: float | None = None) -> np.ndarray:
    """:func:`scripted_actions` at ``sim``'s action scale: (horizon, 4) normalised actions
    over ``candidates``. ``lift`` defaults to one action's largest move, capped at 0.05 m
    (:func:`scripted_plan`). Also the warm start of a CEM planner with
    ``warm_start="scripted"`` (``kp_warp.pipeline.PlannerSpec``), over its own candidates."""
    if lift is None:
        lift = min(0.05, sim.max_delta * sim.action_repeat)
    return scripted_actions(start_q, goal_q, np.asarray(candidates), horizon, sim.action_repeat, lift,
                            max_delta=sim.max_delta)


def scripted_plan(sim, start_q, goal_q, key_particles, metric, horizon: int, lift: float | None = None,
                  start_qd=None) -> PlanResult:
    """Run the scripted policy once on the batched simulator and score it.

    ``lift`` defaults to one action's largest move, capped at 0.05 m: 0.02 m for the rope
    (2 steps x 0.01 m), whose 20 actions cannot spare three for a 5 cm lift per particle;
    0.05 m for the cloth (8 steps x 0.01 m, capped). ``start_qd``: the start's
    velocities (N, 3), m/s (None: at rest).
    """
    t0 = time.perf_counter()
    actions = sim_scripted_actions(sim, start_q, goal_q, key_particles, horizon, lift)
    res = sim.rollout(start_q, actions[None], key_particles, start_qd=start_qd)
    from kp_warp.tasks.metrics import finite_costs

    cost = float(finite_costs(metric(res.final_q), res.finite)[0])
    return PlanResult(actions, np.asarray(key_particles), cost, [cost], [time.perf_counter() - t0], 1, horizon)
