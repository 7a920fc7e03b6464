"""Time parameterisation of a piecewise-linear joint path under Franka's limits.

The path is parameterised by a scalar sigma whose length over segment i is
``ds_i = max_j |dq_ij| / qdd_max_j`` (seconds squared), so that a path acceleration
``sigma'' <= 1`` keeps every joint's acceleration along the segment within its limit,
and a path speed ``sigma' <= min_j qd_max_j * ds_i / |dq_ij|`` keeps every joint's
velocity within its limit. The speed profile comes from the usual forward-backward pass
(``w_{k+1}^2 <= w_k^2 + 2 ds_k`` and its mirror), with full stops at the given waypoints
(approach, grasp, release, retreat: where the Cartesian path has corners) and wherever
the arm stands still while the gripper moves.
"""

from __future__ import annotations

import numpy as np

from kp_warp.robot.panda import QD_MAX, QDD_MAX


def time_parameterise(
    q: np.ndarray,
    gripper: np.ndarray,
    stop: np.ndarray,
    qd_max: np.ndarray = QD_MAX,
    qdd_max: np.ndarray = QDD_MAX,
    gripper_dwell_s: float = 0.5,
) -> np.ndarray:
    """Segment durations of the fastest profile within the limits.

    Args:
        q: (W, 7) joint waypoints, radians.
        gripper: (W,) gripper state at each waypoint (1 closed, 0 open); a segment over
            which it changes lasts at least `gripper_dwell_s`.
        stop: (W,) bool, waypoints where the arm comes to rest.
        qd_max: (7,) velocity limits used, rad/s.
        qdd_max: (7,) acceleration limits used, rad/s^2.
        gripper_dwell_s: time for the gripper to close or open, seconds.

    Returns:
        (W - 1,) segment durations, seconds.
    """
    dq = np.abs(np.diff(q, axis=0))  # (W-1, 7)
    ds = (dq / qdd_max).max(axis=1)  # (W-1,) s^2
    moving = ds > 1e-15
    with np.errstate(divide="ignore", invalid="ignore"):
        vcap = np.where(moving, (qd_max * ds[:, None] / dq).min(axis=1), 0.0)
    w_cap = np.full(q.shape[0], np.inf)
    # Corners between segments (the plan's deltas change at action boundaries): the
    # joint velocity jumps by w * |u_k - u_{k-1}| (u = dq / ds, per unit sigma) within
    # about (ds_{k-1} + ds_k) / (2 w) seconds, so cap w there to keep that jump within
    # the acceleration limits.
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(moving[:, None], np.diff(q, axis=0) / ds[:, None], 0.0)
        turn = np.abs(np.diff(u, axis=0))  # (W-2, 7)
        corner = np.sqrt(qdd_max * 0.5 * (ds[:-1] + ds[1:])[:, None] / turn).min(axis=1)
    w_cap[1:-1] = np.minimum(w_cap[1:-1], np.nan_to_num(corner, nan=np.inf))
    w_cap[:-1] = np.minimum(w_cap[:-1], vcap)
    w_cap[1:] = np.minimum(w_cap[1:], vcap)
    stop = np.asarray(stop, bool).copy()
    stop[[0, -1]] = True
    stop[:-1] |= ~moving  # the arm stands still while the gripper works
    stop[1:] |= ~moving
    w_cap[stop] = 0.0
    w = w_cap.copy()
    for k in range(len(ds)):  # forward: accelerate from rest at most at sigma'' = 1
        w[k + 1] = min(w[k + 1], np.sqrt(w[k] ** 2 + 2.0 * ds[k]))
    for k in range(len(ds) - 1, -1, -1):  # backward: brake in time
        w[k] = min(w[k], np.sqrt(w[k + 1] ** 2 + 2.0 * ds[k]))
    a, b = w[:-1], w[1:]
    peak = np.minimum(vcap, np.sqrt(np.maximum(ds + 0.5 * (a**2 + b**2), 0.0)))
    peak = np.maximum(peak, np.maximum(a, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        cruise = np.where(peak > 0, (ds - 0.5 * (peak**2 - a**2) - 0.5 * (peak**2 - b**2))
                          / peak, 0.0)
    t = (peak - a) + (peak - b) + np.maximum(cruise, 0.0)
    t = np.where(moving, t, 0.0)
    grip_change = np.diff(gripper) != 0
    return np.where(grip_change, np.maximum(t, gripper_dwell_s), t)


def time_stamps(durations: np.ndarray) -> np.ndarray:
    """(W - 1,) segment durations -> (W,) waypoint times starting at 0, seconds."""
    return np.concatenate([[0.0], np.cumsum(durations)])


def joint_velocities(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(W - 1, 7) mean joint velocity over each segment, rad/s (0 on empty segments)."""
    dt = np.diff(t)[:, None]
    return np.divide(np.diff(q, axis=0), dt, out=np.zeros((len(dt), q.shape[1])),
                     where=dt > 0)


def waypoint_accelerations(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(W, 7) finite-difference joint accelerations at the waypoints, rad/s^2.

    Velocity change of the mean segment velocities, over the mean of the two adjacent
    durations; the trajectory starts and ends at rest. A diagnostic: the profile
    inside a segment is a trapezoid, so this understates nothing at stops and
    smooths the rest.
    """
    vel = joint_velocities(q, t)
    vel = np.concatenate([np.zeros((1, q.shape[1])), vel, np.zeros((1, q.shape[1]))])
    d = np.diff(t)
    pad = np.concatenate([[0.0], d, [0.0]])
    span = 0.5 * (pad[:-1] + pad[1:])
    return np.divide(np.diff(vel, axis=0), span[:, None],
                     out=np.zeros((q.shape[0], q.shape[1])), where=span[:, None] > 0)


def stretch_to_acceleration_limits(q: np.ndarray, durations: np.ndarray,
                                   qdd_max: np.ndarray = QDD_MAX,
                                   max_rounds: int = 500) -> np.ndarray:
    """Slow down locally wherever `waypoint_accelerations` exceeds `qdd_max`.

    The profile of `time_parameterise` keeps the acceleration along each segment within
    its limits, but a piecewise-linear path also turns at every waypoint. This final
    pass makes the output, as written (linear between waypoints), respect `qdd_max` in
    the finite-difference sense: a waypoint over by a factor r slows both its segments
    by sqrt(r) (acceleration scales as 1 / duration^2). Durations only grow.

    Args:
        q: (W, 7) joint waypoints, radians.
        durations: (W - 1,) segment durations, seconds.
        qdd_max: (7,) acceleration limits, rad/s^2.
        max_rounds: stretching rounds.

    Returns:
        (W - 1,) durations, seconds.
    """
    d = np.asarray(durations, np.float64).copy()
    for _ in range(max_rounds):
        ratio = (np.abs(waypoint_accelerations(q, time_stamps(d))) / qdd_max).max(axis=1)
        over = ratio > 1.0
        if not over.any():
            break
        f = np.where(over, np.sqrt(ratio) * 1.001, 1.0)
        d = d * np.maximum(f[:-1], f[1:])
    return d
