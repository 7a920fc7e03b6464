"""Picking: one held particle per instance (paper Eq. 1, docs/paper.md "Action").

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
def held_position(x: wp.vec3, pick_delta: wp.vec3, substep_fraction: float, lower: wp.vec3, upper: wp.vec3):
    """Where a held particle at ``x`` goes in one substep: its share of the per-step delta,
    kept inside the picker's workspace box [lower, upper] (metres; SoftGym bounds its
    picker the same way)."""
    p = x + pick_delta * substep_fraction
    return wp.vec3(wp.clamp(p[0], lower[0], upper[0]), wp.clamp(p[1], lower[1], upper[1]),
                   wp.clamp(p[2], lower[2], upper[2]))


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
