"""Picking: one held particle per instance (paper Eq. 1, REFERENCE.md "Action").

A held particle is kinematic: its inverse mass is 0 for every constraint, and it moves by
the picker's delta every substep. ``pick_index[b] = -1`` means None (nothing held).
"""

from __future__ import annotations

import warp as wp


@wp.func
def effective_inv_mass(inv_mass: wp.array(dtype=float), pick: int, i: int):
    """Inverse mass of particle ``i`` in an instance holding particle ``pick`` (0 if held)."""
    if i == pick:
        return 0.0
    return inv_mass[i]


@wp.func
def held_position(x: wp.vec3, pick_delta: wp.vec3, substep_fraction: float):
    """Where a held particle at ``x`` goes in one substep: its share of the per-step delta."""
    return x + pick_delta * substep_fraction


@wp.kernel
def apply_pick(
    particle_q: wp.array2d(dtype=wp.vec3),
    pick_index: wp.array(dtype=int),
    pick_delta: wp.array(dtype=wp.vec3),
    substep_fraction: float,
    # outputs
    particle_q_pred: wp.array2d(dtype=wp.vec3),
):
    """Move each held particle rigidly by its share of the per-step delta (dim = B).

    The solver does this inside :func:`kernels.integration.integrate_particles` (one write
    per particle, so the tape's adjoints stay right); this kernel serves callers that
    move held particles of an existing buffer.
    """
    b = wp.tid()
    i = pick_index[b]
    if i >= 0:
        particle_q_pred[b, i] = held_position(particle_q[b, i], pick_delta[b], substep_fraction)


@wp.kernel
def select_pick_delta(
    deltas: wp.array2d(dtype=wp.vec3),
    t: int,
    # outputs
    pick_delta: wp.array(dtype=wp.vec3),
):
    """Copy action t's delta of every instance, ``deltas[b, t]``, into ``pick_delta[b]`` (dim = B).

    A kernel rather than a host copy so that ``wp.Tape`` carries gradients back to ``deltas``.
    """
    b = wp.tid()
    pick_delta[b] = deltas[b, t]


def launch_apply_pick(model, state_in, control, q_pred, substep_fraction: float) -> None:
    """Launcher for :func:`apply_pick`; ``q_pred`` is the predicted-position buffer (B, N)."""
    batch = state_in.particle_q.shape[0]
    if batch == 0:
        return
    wp.launch(
        apply_pick,
        dim=batch,
        inputs=[state_in.particle_q, control.pick_index, control.pick_delta, substep_fraction],
        outputs=[q_pred],
        device=model.device,
    )
