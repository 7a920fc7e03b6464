"""Differentiable rollouts: loss gradients w.r.t. the action deltas and the start state.

Usage (a gradient step on CEM's elites, say)::

    deltas = wp.array(delta_np, dtype=wp.vec3, requires_grad=True)   # (B, T), m per sim step
    out = rollout_grad(model, cloth_solver_config(), start_q, pick, deltas, action_repeat=8,
                       goal_q=goal, weight=w)
    out.loss            # (B,) float64
    out.grad_deltas     # (B, T, 3), d loss[b] / d deltas[b, t]
    out.grad_start_q    # (B, N, 3), d loss[b] / d start_q[b]

The loss may instead be a ``kp_warp.tasks.metrics.DistanceTerms`` (``terms=``), the task
metrics' own form. ``pick`` stays fixed (a discrete choice has no gradient). Each instance's loss depends only
on its own actions, so one backward pass of sum_b loss[b] gives every instance's gradient.

What is differentiable: integration, springs (stretch, shear, bend), tethers, picking and
the ground plane with friction. The ground and the tethers are one-sided, so the gradient
is piecewise: it is exact on either side of a contact change and undefined on it.
Self-collision is switched off on this path: its neighbour search is discrete and its
adjoint is not implemented, so a rollout here equals ``BatchedSimulator`` with
``self_collision=False``. Memory grows with the rollout (one fresh buffer per substep and
iteration); a 100 x 100 cloth holds about 120 KiB per buffer per instance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from kp_warp.kernels import costs, picking
from kp_warp.sim.model import Model
from kp_warp.sim.rollout import DT
from kp_warp.sim.solver import Solver, SolverConfig
from kp_warp.sim.state import Control, State


@dataclass
class GradResult:
    """Attributes:
        loss: (B,) float64, the loss of each instance.
        grad_deltas: (B, T, 3) float32, d loss[b] / d deltas[b, t], per (m per sim step).
        grad_start_q: (B, N, 3) float32, d loss[b] / d start_q[b], per metre.
        final_q: (B, N, 3) float32, final positions, metres.
    """

    loss: np.ndarray
    grad_deltas: np.ndarray
    grad_start_q: np.ndarray
    final_q: np.ndarray


def rollout_grad(model: Model, config: SolverConfig, start_q: np.ndarray, pick: np.ndarray,
                 deltas: wp.array, action_repeat: int, goal_q: np.ndarray | None = None,
                 weight: np.ndarray | None = None, squared: bool = False, dt: float = DT,
                 terms=None) -> GradResult:
    """Roll out B instances under ``wp.Tape`` and back-propagate a weighted goal distance.

    Args:
        model: the object.
        config: solver settings (``self_collision`` is ignored: off on this path).
        start_q: (N, 3) or (B, N, 3) start positions, metres (at rest).
        pick: (B, T) int, the held particle of each action, -1 for None.
        deltas: (B, T) vec3 ``wp.array`` on ``model.device``, metres per sim step; its
            ``.grad`` is filled too when it has ``requires_grad=True``.
        action_repeat: sim steps per action.
        goal_q: (N, 3) goal positions, metres: loss[b] = sum_i weight_i ||q[b, i] - goal_i||.
        weight: (N,) per-particle weights (1 if None), e.g. 1 on the key particles.
        squared: sum of squared distances instead of distances.
        dt: sim step, seconds.
        terms: instead of ``goal_q``, a ``kp_warp.tasks.metrics.DistanceTerms`` (any object
            with arrays i, j, target, length, weight): loss[b] = sum_k weight_k
            | ||q[b, i_k] - p_k|| - length_k |, p_k = q[b, j_k] if j_k >= 0 else target_k.

    Returns:
        A :class:`GradResult`.
    """
    n, dev = model.particle_count, model.device
    pick = np.asarray(pick, dtype=np.int32)
    if pick.ndim != 2:
        raise ValueError(f"pick must have shape (B, T), got {pick.shape}")
    batch, horizon = pick.shape
    if tuple(deltas.shape) != (batch, horizon) or deltas.dtype != wp.vec3:
        raise ValueError(f"deltas must be a ({batch}, {horizon}) vec3 wp.array, got {deltas.shape} {deltas.dtype}")
    if pick.size and (pick.min() < -1 or pick.max() >= n):
        raise ValueError(f"pick out of range [-1, {n}): min {pick.min()}, max {pick.max()}")
    q0 = np.asarray(start_q, dtype=np.float32)
    if q0.shape == (n, 3):
        q0 = np.broadcast_to(q0, (batch, n, 3))
    if q0.shape != (batch, n, 3) or not np.isfinite(q0).all():
        raise ValueError(f"start_q must be finite with shape ({n}, 3) or ({batch}, {n}, 3), got {q0.shape}")
    if (goal_q is None) == (terms is None):
        raise ValueError("give exactly one of goal_q and terms")
    if terms is not None:
        ti = np.asarray(terms.i, dtype=np.int32).ravel()
        tj = np.asarray(terms.j, dtype=np.int32).ravel()
        k = ti.size
        if tj.size != k or (k and (ti.min() < 0 or ti.max() >= n or tj.min() < -1 or tj.max() >= n)):
            raise ValueError(f"terms: i must lie in [0, {n}) and j in [-1, {n}), both of one length")
        term_np = dict(i=ti, j=tj, target=np.asarray(terms.target, np.float32).reshape(k, 3),
                       length=np.asarray(terms.length, np.float32).reshape(k),
                       weight=np.asarray(terms.weight, np.float32).reshape(k))
    else:
        goal = np.asarray(goal_q, dtype=np.float32)
        if goal.shape != (n, 3):
            raise ValueError(f"goal_q must have shape ({n}, 3), got {goal.shape}")
        w = np.ones(n, np.float32) if weight is None else np.asarray(weight, dtype=np.float32)
        if w.shape != (n,):
            raise ValueError(f"weight must have shape ({n},), got {w.shape}")

    cfg = SolverConfig(**{**config.__dict__, "self_collision": False})
    solver = Solver(model, cfg)
    with wp.ScopedDevice(dev):
        state = State.from_numpy(q0, dev, requires_grad=True)
        start = state
        if terms is not None:
            term_wp = {key: wp.array(v, dtype=wp.vec3) if key == "target" else wp.array(v)
                       for key, v in term_np.items()}
        else:
            goal_wp, weight_wp = wp.array(goal, dtype=wp.vec3), wp.array(w)
        loss = wp.zeros(batch, dtype=float, requires_grad=True)
        picks = [wp.array(np.ascontiguousarray(pick[:, t])) for t in range(horizon)]
        tape = wp.Tape()
        with tape:
            for t in range(horizon):
                control = Control(picks[t], wp.zeros(batch, dtype=wp.vec3, requires_grad=True))
                wp.launch(picking.select_pick_delta, dim=batch, inputs=[deltas, t],
                          outputs=[control.pick_delta])
                for _ in range(action_repeat):
                    nxt = State.zeros(batch, n, dev, requires_grad=True)
                    solver.step(state, nxt, control, dt, requires_grad=True)
                    state = nxt
            if terms is not None:
                costs.launch_distance_terms_loss(model, state.particle_q, term_wp, loss)
            else:
                costs.launch_weighted_goal_distance(model, state.particle_q, goal_wp, weight_wp, loss, squared)
        tape.backward(grads={loss: wp.ones(batch, dtype=float)})
        result = GradResult(
            loss=loss.numpy().astype(np.float64),
            grad_deltas=deltas.grad.numpy().copy() if deltas.requires_grad else np.zeros((batch, horizon, 3), np.float32),
            grad_start_q=start.particle_q.grad.numpy().copy(),
            final_q=state.particle_q.numpy(),
        )
        tape.zero()
    return result
