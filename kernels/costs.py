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


@wp.kernel
def distance_terms_loss(
    particle_q: wp.array2d(dtype=wp.vec3),
    term_i: wp.array(dtype=int),
    term_j: wp.array(dtype=int),
    term_target: wp.array(dtype=wp.vec3),
    term_length: wp.array(dtype=float),
    term_weight: wp.array(dtype=float),
    # outputs
    loss: wp.array(dtype=float),
):
    """loss[b] += sum_k weight_k * e_k, the terms of ``kp_warp.tasks.metrics.DistanceTerms``;
    dim = (B, K); ``loss`` must start at zero.

    With p_k = q[b, j_k] where j_k >= 0 and target_k otherwise: a distance term,
    e_k = | ||q[b, i_k] - p_k|| - length_k |, unless j_k >= 0 and target_k = n_k != 0,
    which makes it an order term, e_k = max(0, length_k - n_k . (q[b, i_k] - q[b, j_k])).
    """
    b, k = wp.tid()
    j = term_j[k]
    p = term_target[k]
    if j >= 0:
        p = particle_q[b, j]
    d = particle_q[b, term_i[k]] - p
    e = float(0.0)
    if j >= 0 and wp.dot(term_target[k], term_target[k]) > 0.0:
        e = wp.max(term_length[k] - wp.dot(term_target[k], d), 0.0)
    else:
        l2 = wp.dot(d, d)
        l = float(0.0)
        if l2 > 0.0:
            l = wp.sqrt(l2)
        e = wp.abs(l - term_length[k])
    wp.atomic_add(loss, b, term_weight[k] * e)


def launch_distance_terms_loss(model, particle_q, terms, loss) -> None:
    """Launcher for :func:`distance_terms_loss`; ``terms`` is a dict of wp arrays i, j
    (int), target (vec3), length, weight (float), each (K,)."""
    if particle_q.shape[0] == 0 or terms["i"].shape[0] == 0:
        return
    wp.launch(
        distance_terms_loss,
        dim=(particle_q.shape[0], terms["i"].shape[0]),
        inputs=[particle_q, terms["i"], terms["j"], terms["target"], terms["length"], terms["weight"]],
        outputs=[loss],
        device=model.device,
    )
