"""Synthetic cloth pick-and-place plans in the ``plan.npz`` format.

For tests and benchmarks while no task run is at hand. Only the held particle moves in
`states`; the robot pipeline reads the pick positions and the deltas, nothing else.
"""

from __future__ import annotations

import numpy as np

from kp_warp.robot.waypoints import Plan


def _grid(side_m: float, grid: int) -> np.ndarray:
    """(grid * grid, 3) flat cloth at y = 0 centred at the origin; index i * grid + j."""
    u = np.linspace(-side_m / 2, side_m / 2, grid)
    x, z = np.meshgrid(u, u, indexing="ij")
    return np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1).astype(np.float32)


def _arc_deltas(p0: np.ndarray, p1: np.ndarray, actions: int, action_repeat: int,
                lift: float) -> np.ndarray:
    """(actions, 3) per-sim-step deltas moving p0 to p1 along a raised arc, metres."""
    s = np.linspace(0.0, 1.0, actions + 1)[:, None]
    path = (1 - s) * p0 + s * p1
    path[:, 1] += lift * np.linalg.norm(p1 - p0) * np.sin(np.pi * s[:, 0])
    return (np.diff(path, axis=0) / action_repeat).astype(np.float32)


def synthetic_cloth_plan(fold: str = "diagonal", side_m: float = 0.6, grid: int = 11,
                         actions_per_pick: int = 8, action_repeat: int = 10,
                         dt: float = 0.01, lift: float = 0.3) -> Plan:
    """A cloth fold plan: one hold per moved corner, then an idle action.

    Args:
        fold: 'diagonal' (one corner onto the opposite corner) or 'side' (both near
            corners onto the far corners, one after the other without a pause, so the
            second pick releases the first).
        side_m: cloth side in the sim, metres.
        grid: particles per side.
        actions_per_pick: actions per hold.
        action_repeat: sim steps per action.
        dt: seconds per sim step.
        lift: arc height as a fraction of the move's length.

    Returns:
        A `Plan` with (T, ...) arrays as written by a task run.
    """
    rest = _grid(side_m, grid)
    c = lambda i, j: i * grid + j  # noqa: E731
    if fold == "diagonal":
        moves = [(c(0, 0), c(grid - 1, grid - 1))]
    elif fold == "side":
        moves = [(c(0, 0), c(0, grid - 1)), (c(grid - 1, 0), c(grid - 1, grid - 1))]
    else:
        raise ValueError(f"fold must be 'diagonal' or 'side', got {fold!r}")
    picks, deltas = [], []
    state = rest.copy()
    states = [state.copy()]
    for src, dst in moves:
        d = _arc_deltas(state[src], rest[dst], actions_per_pick, action_repeat, lift)
        for k in range(actions_per_pick):
            picks.append(src)
            deltas.append(d[k])
            state[src] += action_repeat * d[k]
            states.append(state.copy())
    picks.append(-1)
    deltas.append(np.zeros(3, np.float32))
    states.append(state.copy())
    deltas = np.stack(deltas)
    picks = np.asarray(picks, np.int64)
    pick_xz = np.where(picks[:, None] >= 0, rest[np.maximum(picks, 0)][:, [0, 2]] / side_m * 2,
                       -1.0)
    actions = np.clip(np.concatenate([pick_xz, deltas[:, [0, 2]] * 100.0], axis=1), -1, 1)
    goal = state.copy()
    return Plan(actions=actions.astype(np.float32), pick_particles=picks, deltas=deltas,
                action_repeat=action_repeat, dt=dt, states=np.stack(states),
                rest_q=rest, goal_q=goal, kind="cloth")


def save_plan(path, plan: Plan) -> None:
    """Write `plan` as a ``plan.npz`` (same keys as a task run writes), atomically."""
    from kp_warp.io import atomic_save_npz

    atomic_save_npz(path, actions=plan.actions, pick_particles=plan.pick_particles,
                    deltas=plan.deltas, action_repeat=np.int64(plan.action_repeat),
                    dt=np.float64(plan.dt), states=plan.states, rest_q=plan.rest_q,
                    goal_q=plan.goal_q, kind=np.str_(plan.kind))
