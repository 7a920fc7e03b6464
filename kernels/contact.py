"""Particle self-collision over one hash grid shared by the whole population.

All B instances sit at the origin, so for the spatial index each instance is shifted to
its own place on a lattice (:func:`instance_offset`); one ``wp.HashGrid`` over the B x N
shifted points then serves every instance, and neighbours from another instance are
rejected by index. Pairs closer than ``exclusion`` in the rest shape (mesh neighbours)
never collide, so the springs, not the contacts, hold the rest spacing.

The response is a Jacobi step: each particle is pushed out of every neighbour closer than
``distance``, weighted by inverse mass, and writes only itself (deterministic, no atomics).
The ground plane and its friction live in :mod:`kernels.integration`.
"""

from __future__ import annotations

import warp as wp

from kernels.picking import effective_inv_mass

INSTANCE_SPACING = 7.3
"""Lattice pitch (m) of the instance shift used only inside the hash grid; larger than any object."""
INSTANCES_PER_ROW = 61


@wp.func
def instance_offset(b: int):
    """Shift of instance ``b`` in the hash grid's space, metres."""
    return wp.vec3(
        float(b % INSTANCES_PER_ROW) * INSTANCE_SPACING,
        0.0,
        float(b // INSTANCES_PER_ROW) * INSTANCE_SPACING,
    )


@wp.kernel
def shift_instances(
    particle_q: wp.array2d(dtype=wp.vec3),
    # outputs
    grid_points: wp.array(dtype=wp.vec3),
):
    """Write each particle, shifted by its instance offset, into a flat (B * N) buffer."""
    b, i = wp.tid()
    n = particle_q.shape[1]
    grid_points[b * n + i] = particle_q[b, i] + instance_offset(b)


@wp.kernel
def solve_self_collision(
    grid: wp.uint64,
    particle_q: wp.array2d(dtype=wp.vec3),
    rest_q: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    distance: float,
    query_radius: float,
    exclusion: float,
    relaxation: float,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """Push particle i out of every same-instance particle closer than ``distance``; dim = (B, N)."""
    b, i = wp.tid()
    n = particle_q.shape[1]
    pick = pick_index[b]
    xi = particle_q[b, i]
    wi = effective_inv_mass(inv_mass, pick, i)
    if wi == 0.0:
        particle_q_out[b, i] = xi
        return
    ri = rest_q[i]
    dx = wp.vec3(0.0)
    query = wp.hash_grid_query(grid, xi + instance_offset(b), query_radius)
    index = int(0)
    while wp.hash_grid_query_next(query, index):
        if index // n != b:
            continue
        j = index - b * n
        if j == i:
            continue
        if wp.length(rest_q[j] - ri) < exclusion:
            continue
        d = xi - particle_q[b, j]
        l = wp.length(d)
        if l < distance and l > 1.0e-9:
            wj = effective_inv_mass(inv_mass, pick, j)
            dx = dx + d * ((distance - l) * wi / ((wi + wj) * l))
    particle_q_out[b, i] = xi + dx * relaxation


@wp.kernel
def solve_self_collision_all_pairs(
    particle_q: wp.array2d(dtype=wp.vec3),
    rest_q: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    distance: float,
    exclusion: float,
    relaxation: float,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """As :func:`solve_self_collision`, testing all N - 1 others: cheaper than a grid query
    for small objects (a 41-particle rope); dim = (B, N)."""
    b, i = wp.tid()
    n = particle_q.shape[1]
    pick = pick_index[b]
    xi = particle_q[b, i]
    wi = effective_inv_mass(inv_mass, pick, i)
    if wi == 0.0:
        particle_q_out[b, i] = xi
        return
    ri = rest_q[i]
    dx = wp.vec3(0.0)
    for j in range(n):
        if j == i:
            continue
        d = xi - particle_q[b, j]
        l = wp.length(d)
        if l < distance and l > 1.0e-9:
            if wp.length(rest_q[j] - ri) >= exclusion:
                wj = effective_inv_mass(inv_mass, pick, j)
                dx = dx + d * ((distance - l) * wi / ((wi + wj) * l))
    particle_q_out[b, i] = xi + dx * relaxation


ALL_PAIRS_MAX = 128
"""Objects with at most this many particles use the all-pairs test instead of the grid."""


class SelfCollision:
    """Hash grid and scratch buffer for one population size; rebuilt once per sim step.

    Args:
        batch: B, instances.
        particle_count: N.
        device: Warp device.
    """

    def __init__(self, batch: int, particle_count: int, device):
        self.all_pairs = particle_count <= ALL_PAIRS_MAX
        self.device = device
        if not self.all_pairs:
            self.grid = wp.HashGrid(128, 128, 128, device=device)
            self.points = wp.zeros(batch * particle_count, dtype=wp.vec3, device=device)

    def build(self, particle_q, cell_width: float) -> None:
        """Index the positions ``particle_q`` (B, N) vec3 (nothing to do for all pairs)."""
        if particle_q.shape[0] == 0 or self.all_pairs:
            return
        wp.launch(shift_instances, dim=particle_q.shape, inputs=[particle_q], outputs=[self.points],
                  device=self.device)
        self.grid.build(self.points, cell_width)


def launch_self_collision(model, solver, collider: SelfCollision, q_in, control, q_out) -> None:
    """Launcher for :func:`solve_self_collision` from ``q_in`` into ``q_out`` (B, N)."""
    if q_in.shape[0] == 0:
        return
    if collider.all_pairs:
        wp.launch(
            solve_self_collision_all_pairs,
            dim=q_in.shape,
            inputs=[q_in, model.rest_q, model.inv_mass, control.pick_index, solver.collision_distance,
                    solver.collision_exclusion, solver.collision_relaxation],
            outputs=[q_out],
            device=model.device,
        )
        return
    wp.launch(
        solve_self_collision,
        dim=q_in.shape,
        inputs=[collider.grid.id, q_in, model.rest_q, model.inv_mass, control.pick_index,
                solver.collision_distance, solver.collision_distance * (1.0 + solver.collision_margin),
                solver.collision_exclusion, solver.collision_relaxation],
        outputs=[q_out],
        device=model.device,
    )
