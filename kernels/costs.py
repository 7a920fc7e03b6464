"""Differentiable per-instance reductions of a population's positions (gradient planners).

One thread per particle adds its term with ``wp.atomic_add``, which ``wp.Tape``
differentiates (a sum carried through a dynamic loop it does not). On the CPU the
threads run in order, so the sum is deterministic; on CUDA its rounding may vary.
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def weighted_goal_distance(
    particle_q: wp.array2d(dtype=wp.vec3),
    goal_q: wp.array(dtype=wp.vec3),
    weight: wp.array(dtype=float),
    squared: int,
    # outputs
    loss: wp.array(dtype=float),
):
    """loss[b] += sum_i weight_i * ||q[b, i] - goal_i|| (or its square if ``squared``);
    dim = (B, N); ``loss`` must start at zero.

    The plain distance has no gradient where q equals the goal exactly; there it
    contributes 0 (a subgradient).
    """
    b, i = wp.tid()
    w = weight[i]
    if w != 0.0:
        d = particle_q[b, i] - goal_q[i]
        l2 = wp.dot(d, d)
        if squared != 0:
            wp.atomic_add(loss, b, w * l2)
        elif l2 > 0.0:
            wp.atomic_add(loss, b, w * wp.sqrt(l2))


def launch_weighted_goal_distance(model, particle_q, goal_q, weight, loss, squared: bool) -> None:
    """Launcher for :func:`weighted_goal_distance`: ``particle_q`` (B, N) vec3 into ``loss`` (B,)."""
    if particle_q.shape[0] == 0:
        return
    wp.launch(
        weighted_goal_distance,
        dim=particle_q.shape,
        inputs=[particle_q, goal_q, weight, int(bool(squared))],
        outputs=[loss],
        device=model.device,
    )
