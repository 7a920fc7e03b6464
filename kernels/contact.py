"""Particle self-collision over one hash grid shared by the whole population.

All B instances sit at the origin, so for the spatial index each instance is shifted to
its own slot of a lattice in the ground plane (:func:`instance_offset`); one
``wp.HashGrid`` over the B x N shifted points then serves every instance, and neighbours
from another instance fail the distance test. The grid's periodic hash is sized so that
the slots map to disjoint cells (:class:`SelfCollision`): a query then never walks another
instance's points, which at B = 166 halved the cost. The lattice is flat (K x K slots,
one cell layer span high) because a rebuild clears every cell of the grid: a K^3 lattice
a slot high in y cleared 69 MB per pass on the 40 x 40 cloth at B = 100, most of it
empty sky above the picker. Pairs closer than ``exclusion`` in the rest shape (mesh neighbours)
never collide, so the springs, not the contacts, hold the rest spacing.

The response is a Jacobi step: each particle is pushed out of every neighbour closer than
``distance``, weighted by inverse mass, and writes only itself (deterministic, no atomics).
The ground plane and its friction live in :mod:`kernels.integration`.
"""

from __future__ import annotations

import math

import warp as wp

from .picking import effective_inv_mass

# self-collision is never on the tape (kp_warp.sim.grad): no adjoints, a faster cold compile
wp.set_module_options({"enable_backward": False})

FIXED_SCALE = wp.constant(1099511627776.0)
"""2^40: contact pushes are summed as integers of 2^-40 m (about 1e-12 m)."""


@wp.func
def instance_offset(b: int, slots: int, pitch: float):
    """Shift of instance ``b`` in the hash grid's space: slot (b % K, b / K) of a K x K
    lattice of pitch ``pitch`` metres in the ground plane (x, z), K = ``slots``; the
    height (y) is not shifted."""
    return wp.vec3(float(b % slots) * pitch, 0.0, float(b / slots) * pitch)


@wp.func
def contact_push(d: wp.vec3, d_prev: wp.vec3, distance: float, share: float):
    """Particle i's share of the push that restores ``distance`` between a close pair.

    ``d = x_i - x_j`` now; ``d_prev`` the same at the last contact pass, when the pair was
    resolved. The push is along the old direction, so a particle that crossed its
    partner's layer within the step (d has flipped) is pushed back to its own side, not
    on through; for resting contact the two directions agree.
    """
    lp = wp.length(d_prev)
    n = d / wp.max(wp.length(d), 1.0e-9)
    if lp > 1.0e-9:
        n = d_prev / lp
    s = wp.dot(d, n)
    if s >= distance:
        return wp.vec3(0.0)
    return n * ((distance - s) * share)


@wp.func
def contact_slip(d: wp.vec3, d_prev: wp.vec3, distance: float, share: float):
    """Particle i's share of the tangential slip of a close pair since the last contact
    pass (zero for a pair not in contact)."""
    lp = wp.length(d_prev)
    n = d / wp.max(wp.length(d), 1.0e-9)
    if lp > 1.0e-9:
        n = d_prev / lp
    if wp.dot(d, n) >= distance:
        return wp.vec3(0.0)
    rel = d - d_prev
    return (rel - n * wp.dot(rel, n)) * share


@wp.func
def coulomb_limit(slip: wp.vec3, normal: float, mu: float):
    """The friction correction that cancels the mean ``slip`` up to ``mu`` times the total
    normal correction ``normal`` (all of it when smaller: static friction)."""
    lt = wp.length(slip)
    lim = mu * normal
    if lt <= lim:
        return -slip
    return -slip * (lim / lt)


@wp.kernel
def shift_instances(
    particle_q: wp.array2d(dtype=wp.vec3),
    slots: int,
    pitch: float,
    # outputs
    grid_points: wp.array(dtype=wp.vec3),
):
    """Write each particle, shifted by its instance offset, into a flat (B * N) buffer."""
    b, i = wp.tid()
    n = particle_q.shape[1]
    grid_points[b * n + i] = particle_q[b, i] + instance_offset(b, slots, pitch)


@wp.kernel
def solve_self_collision(
    grid: wp.uint64,
    grid_points: wp.array(dtype=wp.vec3),
    particle_q: wp.array2d(dtype=wp.vec3),
    particle_q_prev: wp.array2d(dtype=wp.vec3),
    rest_q: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    distance: float,
    query_radius: float,
    exclusion: float,
    relaxation: float,
    mu: float,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """Push particle i out of every same-instance particle closer than ``distance``, with
    friction ``mu`` on the pair's tangential motion; dim = (B, N).

    Candidates are tested against the shifted points the grid was built from, distance
    first: a particle of another instance is metres away and fails that test, so neither
    the instance check nor the rest-shape exclusion is paid for the (many) far candidates.
    """
    b, i = wp.tid()
    n = particle_q.shape[1]
    pick = pick_index[b]
    xi = particle_q[b, i]
    wi = effective_inv_mass(inv_mass, pick, i)
    if wi == 0.0:
        particle_q_out[b, i] = xi
        return
    xi_prev = particle_q_prev[b, i]
    xs = grid_points[b * n + i]
    # Queried around the point the grid was built from (once per step); the margin in
    # query_radius covers the drift of both particles since then.
    d2max = distance * distance
    exclusion2 = exclusion * exclusion
    # Fixed-point sum: the grid visits candidates in an order that depends on where the
    # instance sits in it (its shard and slot), and float addition is not associative;
    # integer addition is, so an instance's result is bit-identical in any batch.
    sx = wp.int64(0)
    sy = wp.int64(0)
    sz = wp.int64(0)
    fx = wp.int64(0)
    fy = wp.int64(0)
    fz = wp.int64(0)
    pn = wp.int64(0)
    contacts = int(0)
    query = wp.hash_grid_query(grid, xs, query_radius)
    index = int(0)
    while wp.hash_grid_query_next(query, index):
        dg = xs - grid_points[index]
        if wp.dot(dg, dg) < query_radius * query_radius:
            j = index - b * n
            if j >= 0 and j < n and j != i:
                d = xi - particle_q[b, j]
                l2 = wp.dot(d, d)
                if l2 < d2max and l2 > 1.0e-18:
                    dr = rest_q[j] - rest_q[i]
                    if wp.dot(dr, dr) >= exclusion2:
                        wj = effective_inv_mass(inv_mass, pick, j)
                        dp = xi_prev - particle_q_prev[b, j]
                        p = contact_push(d, dp, distance, wi / (wi + wj))
                        sx += wp.int64(p[0] * FIXED_SCALE)
                        sy += wp.int64(p[1] * FIXED_SCALE)
                        sz += wp.int64(p[2] * FIXED_SCALE)
                        pn += wp.int64(wp.length(p) * FIXED_SCALE)
                        f = contact_slip(d, dp, distance, wi / (wi + wj))
                        if wp.length(f) > 0.0:
                            fx += wp.int64(f[0] * FIXED_SCALE)
                            fy += wp.int64(f[1] * FIXED_SCALE)
                            fz += wp.int64(f[2] * FIXED_SCALE)
                            contacts += 1
    dx = wp.vec3(float(sx), float(sy), float(sz)) / FIXED_SCALE
    if contacts > 0:
        # Coulomb: the mean slip over the contacts is cancelled up to mu times the
        # particle's whole normal correction (a per-contact limit, averaged, would divide
        # the friction by the number of contacts)
        fr = wp.vec3(float(fx), float(fy), float(fz)) / (FIXED_SCALE * float(contacts))
        dx = dx + coulomb_limit(fr, float(pn) / FIXED_SCALE, mu)
    particle_q_out[b, i] = xi + dx * relaxation


@wp.func
def all_pairs_position(
    particle_q: wp.array2d(dtype=wp.vec3),
    b: int,
    particle_q_prev: wp.array2d(dtype=wp.vec3),
    b_prev: int,
    rest_q: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    i: int,
    pick: int,
    distance: float,
    exclusion: float,
    relaxation: float,
    mu: float,
):
    """Particle i after :func:`solve_self_collision_all_pairs` (its body, shared with
    :mod:`kernels.step_fused`): the positions are row ``b`` of ``particle_q``, those of
    the last contact pass row ``b_prev`` of ``particle_q_prev``."""
    n = particle_q.shape[1]
    xi = particle_q[b, i]
    wi = effective_inv_mass(inv_mass, pick, i)
    if wi == 0.0:
        return xi
    ri = rest_q[i]
    xi_prev = particle_q_prev[b_prev, i]
    d2max = distance * distance
    exclusion2 = exclusion * exclusion
    dx = wp.vec3(0.0)
    df = wp.vec3(0.0)
    normal = float(0.0)
    contacts = int(0)
    for j in range(n):
        d = xi - particle_q[b, j]
        l2 = wp.dot(d, d)
        # squared distance first: almost every pair is far, and j == i has l2 = 0
        if l2 < d2max and l2 > 1.0e-18:
            dr = rest_q[j] - ri
            if wp.dot(dr, dr) >= exclusion2:
                wj = effective_inv_mass(inv_mass, pick, j)
                dp = xi_prev - particle_q_prev[b_prev, j]
                p = contact_push(d, dp, distance, wi / (wi + wj))
                dx = dx + p
                normal += wp.length(p)
                f = contact_slip(d, dp, distance, wi / (wi + wj))
                if wp.length(f) > 0.0:
                    df = df + f
                    contacts += 1
    if contacts > 0:
        dx = dx + coulomb_limit(df / float(contacts), normal, mu)
    return xi + dx * relaxation


@wp.kernel
def solve_self_collision_all_pairs(
    particle_q: wp.array2d(dtype=wp.vec3),
    particle_q_prev: wp.array2d(dtype=wp.vec3),
    rest_q: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    distance: float,
    exclusion: float,
    relaxation: float,
    mu: float,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """As :func:`solve_self_collision`, testing all N - 1 others: cheaper than a grid query
    for small objects (a 41-particle rope); dim = (B, N)."""
    b, i = wp.tid()
    particle_q_out[b, i] = all_pairs_position(particle_q, b, particle_q_prev, b, rest_q, inv_mass, i, pick_index[b],
                                              distance, exclusion, relaxation, mu)


ALL_PAIRS_MAX = 128
"""Objects with at most this many particles use the all-pairs test instead of the grid."""


CELL_FACTOR = 2.0
"""Hash-grid cell width as a multiple of the query radius. At 1 a query visits 3 x 3 x 3
cells; at >= 2 it visits at most 2 x 2 x 2, and on the CPU the per-cell cost dominates the
per-candidate cost while the cloth is flat (100 x 100, B = 8, M particles/s at 1 / 2 / 3:
2.3 / 5.9 / 6.2); once random actions have crumpled it (15 actions), bigger cells hold
more candidates (1.25 / 1.86 / 1.36), so 2."""


MAX_GRID_CELLS = 1 << 24
"""Most cells in one hash grid (16.8 M: 128 MiB of cell ranges). A larger lattice is
narrowed in x and z until it fits, so neighbouring slots share cells: still correct (a
particle of another instance fails the distance test), only slower."""


class SelfCollision:
    """Hash grid and scratch buffer for one population size; rebuilt before every pass.

    Args:
        batch: B, instances.
        particle_count: N.
        device: Warp device.
        extent: metres, bound on the object's size plus drift along x and z (the slot pitch).
        height: metres, bound on the height (y) the object reaches above the ground (the
            grid's span in y; None: ``extent``). A particle above it wraps onto a lower
            cell of its own slot: correct, only more candidates there.
    """

    def __init__(self, batch: int, particle_count: int, device, extent: float = 1.0,
                 height: float | None = None):
        self.all_pairs = particle_count <= ALL_PAIRS_MAX
        self.device = device
        self.batch = batch
        self.extent = float(extent)
        self.height = float(extent if height is None else height)
        self.slots = max(1, int(math.ceil(math.sqrt(batch) - 1e-9)))
        self.grid = None
        self.cell_width = None
        if not self.all_pairs:
            self.points = wp.zeros(batch * particle_count, dtype=wp.vec3, device=device)

    def grid_dims(self, width: float) -> tuple[int, int, int, float]:
        """(dim_x, dim_y, dim_z, slot pitch in metres) of the hash grid for cells of
        ``width`` metres: K slots of a whole number of cells along x and z, the height
        along y, narrowed to :data:`MAX_GRID_CELLS`."""
        cells = int(math.ceil(self.extent / width))
        dim_y = max(1, int(math.ceil(self.height / width)))
        dim_xz = cells * self.slots
        if dim_xz * dim_xz * dim_y > MAX_GRID_CELLS:
            dim_xz = max(1, int(math.sqrt(MAX_GRID_CELLS / dim_y)))
        return dim_xz, dim_y, dim_xz, cells * width

    def build(self, particle_q, query_radius: float) -> None:
        """Index the positions ``particle_q`` (B, N) vec3 (nothing to do for all pairs)."""
        if particle_q.shape[0] == 0 or self.all_pairs:
            return
        width = query_radius * CELL_FACTOR
        if self.grid is None or width != self.cell_width:
            # slot pitch: a whole number of cells covering the object (plus its drift);
            # the grid's period is K pitches, so slots hash to disjoint cells
            dim_x, dim_y, dim_z, self.pitch = self.grid_dims(width)
            self.grid = wp.HashGrid(dim_x, dim_y, dim_z, device=self.device)
            self.cell_width = width
        wp.launch(shift_instances, dim=particle_q.shape, inputs=[particle_q, self.slots, self.pitch],
                  outputs=[self.points], device=self.device)
        self.grid.build(self.points, width)


def launch_self_collision(model, solver, collider: SelfCollision, q_in, q_prev, control, q_out) -> None:
    """Launcher for :func:`solve_self_collision` from ``q_in`` into ``q_out`` (B, N);
    ``q_prev`` holds the positions after the previous contact pass (the push directions).

    The grid is rebuilt from ``q_in`` first (a build costs about a tenth of a query pass),
    so the query radius needs no allowance for drift beyond ``collision_margin``.
    """
    if q_in.shape[0] == 0:
        return
    query_radius = solver.config.collision_distance * (1.0 + solver.config.collision_margin)
    collider.build(q_in, query_radius)
    if collider.all_pairs:
        wp.launch(
            solve_self_collision_all_pairs,
            dim=q_in.shape,
            inputs=[q_in, q_prev, model.rest_q, model.inv_mass, control.pick_index, solver.config.collision_distance,
                    solver.config.collision_exclusion, solver.config.collision_relaxation, solver.config.particle_friction],
            outputs=[q_out],
            device=model.device,
        )
        return
    wp.launch(
        solve_self_collision,
        dim=q_in.shape,
        inputs=[collider.grid.id, collider.points, q_in, q_prev, model.rest_q, model.inv_mass, control.pick_index,
                solver.config.collision_distance, query_radius,
                solver.config.collision_exclusion, solver.config.collision_relaxation, solver.config.particle_friction],
        outputs=[q_out],
        device=model.device,
    )
