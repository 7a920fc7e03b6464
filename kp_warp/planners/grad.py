"""Gradient refinement of CEM elites (``planner=cem_grad``), in the spirit of GradCEM /
CEM-GD: after each CEM iteration the best elites' continuous deltas take a few Adam steps
on the task cost, differentiated with ``wp.Tape`` through the batched rollout
(``kp_warp.sim.grad``), and the refined samples re-enter the elite set.

How the gradient path treats the discrete parts:
- picks are held fixed: which particle is held (and when it is released) is a discrete
  choice with no gradient; CEM keeps searching over it;
- self-collision is off on the tape (its neighbour search has no adjoint), so the
  gradient is that of a slightly simpler model; every refined sample is then re-scored
  by the full simulator, self-collision on, and only that cost is used;
- the ground contact and friction are on and piecewise differentiable.
Each gradient step costs one taped forward rollout plus one backward pass, counted as
1 + 2 = 3 rollouts; the re-scoring costs one more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kp_warp.sim.actions import decode_actions
from kp_warp.tasks.metrics import finite_costs


@dataclass
class RefineConfig:
    """Attributes:
        elites: how many of the best elites to refine per iteration.
        steps: Adam steps per refinement.
        lr: Adam step size, in normalised action units (deltas live in [-1, 1]).
        beta1, beta2, eps: Adam constants.
    """

    elites: int = 4
    steps: int = 5
    lr: float = 0.05
    beta1: float = 0.9
    beta2: float = 0.999
    eps: float = 1e-8

    def __post_init__(self):
        if self.elites < 1 or self.steps < 1 or self.lr <= 0:
            raise ValueError(f"refine needs elites >= 1, steps >= 1, lr > 0; got {self}")


ROLLOUTS_PER_GRADIENT_STEP = 3
"""A taped forward rollout (1) plus its backward pass (counted as 2)."""


def make_refiner(task, sim, start_q: np.ndarray, candidates: np.ndarray, metric, settings: dict,
                 start_qd: np.ndarray | None = None):
    """A ``refine(elite_actions, elite_costs) -> (actions, costs, rollouts)`` hook for the
    ``cem_plan`` that starts from ``start_q``.

    Args:
        task, sim: the planning task and its simulator.
        start_q: (N, 3) the plan's start, metres (in MPC, each replan's own start).
        candidates: (C,) int, the plan's candidate particles.
        metric: the subgoal's metric (``Subgoal.make_metric`` of the subgoal's start), with
            ``terms``.
        settings: :class:`RefineConfig` fields.
        start_qd: (N, 3) the start's velocities, m/s, or None at rest. The taped rollout
            (``rollout_grad``) starts at rest whatever they are; the refined samples are
            re-scored on the full model from the moving start.
    """
    import warp as wp

    from kp_warp.sim.grad import rollout_grad

    cfg = RefineConfig(**settings)
    terms = metric.terms(task.model.particle_count)
    n = task.model.particle_count

    def refine(elite_actions: np.ndarray, elite_costs: np.ndarray):
        a = np.array(elite_actions[: cfg.elites], dtype=np.float64)
        pick, _ = decode_actions(a, candidates, n, sim.max_delta)
        m = np.zeros_like(a[..., 1:])
        v = np.zeros_like(m)
        # A sample whose taped loss or gradient goes non-finite is dropped: it stops moving
        # and costs +inf, so it can never be an elite (a zeroed NaN gradient would keep it).
        dropped = np.zeros(len(a), dtype=bool)
        tape_losses = []
        for k in range(1, cfg.steps + 1):
            deltas = wp.array((a[..., 1:] * sim.max_delta).astype(np.float32), dtype=wp.vec3,
                              device=task.model.device, requires_grad=True)
            out = rollout_grad(task.model, task.solver, start_q, pick, deltas, sim.action_repeat, terms=terms)
            g = out.grad_deltas.astype(np.float64) * sim.max_delta      # d cost / d normalised delta
            tape_losses.append(np.asarray(out.loss, dtype=np.float64).copy())
            dropped |= ~np.isfinite(out.loss) | ~np.isfinite(g).all(axis=(1, 2))
            live = ~dropped
            m[live] = cfg.beta1 * m[live] + (1 - cfg.beta1) * g[live]
            v[live] = cfg.beta2 * v[live] + (1 - cfg.beta2) * g[live] ** 2
            step = cfg.lr * (m[live] / (1 - cfg.beta1 ** k)) / (np.sqrt(v[live] / (1 - cfg.beta2 ** k)) + cfg.eps)
            a[live, :, 1:] = np.clip(a[live, :, 1:] - step, -1.0, 1.0)
        res = sim.rollout(start_q, a, candidates, start_qd=start_qd)
        costs = finite_costs(metric(res.final_q), res.finite & ~dropped)
        # what the tape's simpler model (no self-collision) makes of the same actions: its
        # loss at the elites as CEM scored them (full model), and the full model's cost of
        # the refined samples, for experiments.bench.grad
        refine.history.append({"full_cost_before": np.asarray(elite_costs[: cfg.elites], np.float64).tolist(),
                               "tape_loss_before": tape_losses[0].tolist(),
                               "tape_loss_last_step": tape_losses[-1].tolist(),
                               "full_cost_after": costs.tolist()})
        return a, costs, len(a) * (cfg.steps * ROLLOUTS_PER_GRADIENT_STEP + 1)

    refine.history = []
    return refine
