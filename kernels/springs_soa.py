"""Grid springs over a structure-of-arrays copy that the CPU compiler vectorises.

The same Jacobi update as :func:`kernels.springs.grid_springs_update` (module docstring of
:mod:`kernels.springs`), with the same floating-point operations in the same order, so the
result is bit-identical to :func:`kernels.springs.solve_grid_springs_fused`
(``tests/test_sim_rollout.py``). What differs is the layout and the control flow:

- positions are three flat ``float`` arrays (x, y, z), and the held particle's zero inverse
  mass is folded into a flat array ``w``, each ``B * N`` long with a pad of zeros at both
  ends. The kernel reads them through five views shifted by -2, -1, 0, +1 and +2 rows, so
  every neighbour of particle ``t`` (flat index ``b * N + i``) sits at index ``t + 2 + dc``
  of one view, dc in -2..2: a constant, non-negative offset, read in bounds;
- a spring that does not exist (grid border, or a neighbour in the next instance) is
  masked by a bit of ``mask[t]`` and a select instead of a branch.

Warp's CPU backend runs a 1-D launch as a plain loop over the threads; with constant,
non-negative offsets and no branches, Clang's loop vectoriser turns it into 8-lane AVX2
code (8 square roots or divisions per instruction). Three things defeat it, each checked
by reading the compiled object: a runtime offset such as ``t - cols`` (Warp wraps negative
indices Python-style, so the compiler cannot prove the index non-negative and gathers);
``vec3`` values in the loop (aggregates the vectoriser cannot widen); and branches. Hence
the views, the scalar arithmetic and the selects. One kernel serves every grid width.
docs/sim.md ("Roofline") has the figures.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .picking import effective_inv_mass

# (flat offset as a multiple of (cols, 1), spring family 0 stretch / 1 shear / 2 bend), in
# grid_springs_update's order, which fixes the order of the float sums; bit k of the mask
# says whether spring k exists.
GRID_SPRINGS = (
    ((0, -1), 0), ((0, 1), 0), ((-1, 0), 0), ((-1, -1), 1), ((-1, 1), 1),
    ((1, 0), 0), ((1, -1), 1), ((1, 1), 1), ((0, -2), 2), ((0, 2), 2), ((-2, 0), 2), ((2, 0), 2),
)


def grid_spring_mask(rows: int, cols: int) -> np.ndarray:
    """(rows * cols,) int32: bit k set where particle (r, c) has spring k of
    :data:`GRID_SPRINGS` (its neighbour (r + dr, c + dc) lies on the grid)."""
    r, c = np.divmod(np.arange(rows * cols), cols)
    mask = np.zeros(rows * cols, np.int32)
    for k, ((dr, dc), _) in enumerate(GRID_SPRINGS):
        inside = (r + dr >= 0) & (r + dr < rows) & (c + dc >= 0) & (c + dc < cols)
        mask |= inside.astype(np.int32) << k
    return mask


@wp.func
def soa_spring_factor(ex: float, ey: float, ez: float, wi: float, wj: float, rest_length: float,
                      stiffness: float, compliance_h2: float):
    """The scalar of :func:`kernels.springs.grid_spring`: its correction is ``-e * factor``
    for e = x_i - x_j (metres); 0 for a spring shorter than 1e-9 m (or masked, e = 0)."""
    l = wp.sqrt(ex * ex + ey * ey + ez * ez)
    return wp.where(l > 1.0e-9, stiffness * wi * (l - rest_length) / ((wi + wj + compliance_h2) * l), 0.0)


@wp.func
def soa_spring_count(stiffness: float, wi: float, alpha_h2: float):
    """:func:`kernels.springs.compliant_count` of one spring family, 0 if its stiffness is 0."""
    return wp.where(stiffness > 0.0, wp.where(alpha_h2 <= 0.0, 1.0, 2.0 * wi / (2.0 * wi + alpha_h2)), 0.0)


# per spring of GRID_SPRINGS: (row view, index offset from t in it, family)
_SPRINGS = tuple((dr, dc + 2, family) for (dr, dc), family in GRID_SPRINGS)


@wp.func
def row_view(row: int, a_c: wp.array(dtype=float), a_u1: wp.array(dtype=float), a_u2: wp.array(dtype=float),
             a_d1: wp.array(dtype=float), a_d2: wp.array(dtype=float), j: int):
    """``a[j]`` from the view of row offset ``row`` (a compile-time constant at every call,
    so the compiler keeps one load and drops the branches)."""
    v = a_c[j]
    if row == -1:
        v = a_u1[j]
    if row == -2:
        v = a_u2[j]
    if row == 1:
        v = a_d1[j]
    if row == 2:
        v = a_d2[j]
    return v


@wp.kernel(enable_backward=False)
def solve_grid_springs_soa(
    x_c: wp.array(dtype=float), y_c: wp.array(dtype=float), z_c: wp.array(dtype=float), w_c: wp.array(dtype=float),
    x_u1: wp.array(dtype=float), y_u1: wp.array(dtype=float), z_u1: wp.array(dtype=float), w_u1: wp.array(dtype=float),
    x_u2: wp.array(dtype=float), y_u2: wp.array(dtype=float), z_u2: wp.array(dtype=float), w_u2: wp.array(dtype=float),
    x_d1: wp.array(dtype=float), y_d1: wp.array(dtype=float), z_d1: wp.array(dtype=float), w_d1: wp.array(dtype=float),
    x_d2: wp.array(dtype=float), y_d2: wp.array(dtype=float), z_d2: wp.array(dtype=float), w_d2: wp.array(dtype=float),
    mask: wp.array(dtype=wp.int32),
    rest_length: wp.vec3,
    stiffness: wp.vec3,
    compliance: wp.vec3,
    relaxation: float,
    inv_h2: float,
    # outputs
    x_out: wp.array(dtype=float),
    y_out: wp.array(dtype=float),
    z_out: wp.array(dtype=float),
):
    """One Jacobi iteration of a grid's springs over flat arrays; dim = B * N.

    Each input set ``x_v, y_v, z_v, w_v`` is a view of the same padded flat arrays (positions
    in metres, inverse masses in 1/kg with each held particle at 0), shifted so that
    particle t's neighbour in row offset v (c: 0, u1 / u2: -1 / -2, d1 / d2: +1 / +2) and
    column offset dc sits at index t + 2 + dc (:func:`launch_solve_springs_soa`). ``mask``
    (B * N,) int32 is :func:`grid_spring_mask` per instance; ``rest_length`` (m),
    ``stiffness`` and ``compliance`` (m/N) hold the stretch, shear and bend families;
    ``relaxation`` is omega, ``inv_h2`` 1 / h^2 (1/s^2). Writes ``x_out`` etc., views
    shifted like ``x_c``.
    """
    t = wp.tid()
    m = mask[t]
    xi = x_c[t + 2]
    yi = y_c[t + 2]
    zi = z_c[t + 2]
    wi = w_c[t + 2]
    a0 = compliance[0] * inv_h2
    a1 = compliance[1] * inv_h2
    a2 = compliance[2] * inv_h2
    k0 = soa_spring_count(stiffness[0], wi, a0)
    k1 = soa_spring_count(stiffness[1], wi, a1)
    k2 = soa_spring_count(stiffness[2], wi, a2)
    gx = float(0.0)
    gy = float(0.0)
    gz = float(0.0)
    count = float(0.0)
    # unrolled at codegen, in GRID_SPRINGS' order (the order of the float sums)
    for k in range(wp.static(len(_SPRINGS))):
        row = wp.static(_SPRINGS[k][0])
        j = t + wp.static(_SPRINGS[k][1])
        family = wp.static(_SPRINGS[k][2])
        on = (m & wp.static(1 << k)) != 0
        ex = wp.where(on, xi - row_view(row, x_c, x_u1, x_u2, x_d1, x_d2, j), 0.0)
        ey = wp.where(on, yi - row_view(row, y_c, y_u1, y_u2, y_d1, y_d2, j), 0.0)
        ez = wp.where(on, zi - row_view(row, z_c, z_u1, z_u2, z_d1, z_d2, j), 0.0)
        wj = row_view(row, w_c, w_u1, w_u2, w_d1, w_d2, j)
        alpha = wp.where(family == 0, a0, wp.where(family == 1, a1, a2))
        f = soa_spring_factor(ex, ey, ez, wi, wj, rest_length[family], stiffness[family], alpha)
        gx += -ex * f
        gy += -ey * f
        gz += -ez * f
        count += wp.where(on, wp.where(family == 0, k0, wp.where(family == 1, k1, k2)), 0.0)
    r = relaxation / wp.max(count, 1.0)
    x_out[t + 2] = wp.where(wi == 0.0, xi, xi + gx * r)
    y_out[t + 2] = wp.where(wi == 0.0, yi, yi + gy * r)
    z_out[t + 2] = wp.where(wi == 0.0, zi, zi + gz * r)


@wp.kernel
def pack_soa(
    particle_q: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    pad: int,
    # outputs
    xs: wp.array(dtype=float),
    ys: wp.array(dtype=float),
    zs: wp.array(dtype=float),
    w: wp.array(dtype=float),
):
    """(B, N) vec3 positions into the padded flat arrays, with each instance's held particle
    at inverse mass 0; dim = (B, N)."""
    b, i = wp.tid()
    k = pad + b * particle_q.shape[1] + i
    x = particle_q[b, i]
    xs[k] = x[0]
    ys[k] = x[1]
    zs[k] = x[2]
    w[k] = effective_inv_mass(inv_mass, pick_index[b], i)


@wp.kernel
def unpack_soa(
    xs: wp.array(dtype=float),
    ys: wp.array(dtype=float),
    zs: wp.array(dtype=float),
    pad: int,
    # outputs
    particle_q: wp.array2d(dtype=wp.vec3),
):
    """The padded flat arrays back into (B, N) vec3 positions; dim = (B, N)."""
    b, i = wp.tid()
    k = pad + b * particle_q.shape[1] + i
    particle_q[b, i] = wp.vec3(xs[k], ys[k], zs[k])


ROW_VIEWS = (0, -1, -2, 1, 2)
"""Row offsets of the views :func:`solve_grid_springs_soa` takes, in its argument order."""


class SoaSpringBuffers:
    """The flat arrays of one batch size, all on ``device``: two position sets (x, y, z) to
    ping-pong between and the inverse masses ``w``, each B * N long plus a pad of
    2 cols + 2 zeros at each end (read, and masked out, by the border particles of the end
    instances); the per-instance spring mask; and the views the kernel takes, made once."""

    def __init__(self, batch: int, rows: int, cols: int, device):
        self.pad = 2 * cols + 2
        self.batch, self.n = batch, rows * cols
        size = batch * rows * cols + 2 * self.pad
        self.sets = [[wp.zeros(size, dtype=float, device=device) for _ in range(3)] for _ in range(2)]
        self.w = wp.zeros(size, dtype=float, device=device)
        self.mask = wp.array(np.tile(grid_spring_mask(rows, cols), batch), dtype=wp.int32, device=device)
        count = batch * rows * cols + 4

        def view(a, row):
            first = self.pad + row * cols - 2
            return a[first:first + count]

        # per set: the kernel's inputs (x, y, z, w of each row view) and its outputs
        self.inputs = [[view(a, row) for row in ROW_VIEWS for a in (*xyz, self.w)] for xyz in self.sets]
        self.outputs = [[view(a, 0) for a in xyz] for xyz in self.sets]


def launch_solve_springs_soa(model, solver, q_in, control, buffers: SoaSpringBuffers, q_out, h: float,
                             iterations: int) -> None:
    """Launcher: ``iterations`` Jacobi iterations of a grid model's springs from ``q_in`` into
    ``q_out`` (both (B, N) vec3, may not alias) through ``buffers``: pack, iterate between the
    two sets, unpack. Forward only; bit-identical to
    :func:`kernels.springs.launch_solve_springs_fused`."""
    batch, n = q_in.shape
    if batch == 0:
        return
    if (batch, n) != (buffers.batch, buffers.n):
        raise ValueError(f"SoaSpringBuffers hold {buffers.batch} x {buffers.n} particles, got {batch} x {n}")
    g, dev = model.grid_springs, model.device
    wp.launch(pack_soa, dim=(batch, n), inputs=[q_in, model.inv_mass, control.pick_index, buffers.pad],
              outputs=[*buffers.sets[0], buffers.w], device=dev)
    consts = [wp.vec3(*g.rest_length), wp.vec3(*g.stiffness), wp.vec3(*g.compliance),
              solver.config.relaxation, 1.0 / (h * h)]
    src = 0
    for _ in range(iterations):
        wp.launch(solve_grid_springs_soa, dim=batch * n, inputs=[*buffers.inputs[src], buffers.mask, *consts],
                  outputs=buffers.outputs[1 - src], device=dev)
        src = 1 - src
    wp.launch(unpack_soa, dim=(batch, n), inputs=[*buffers.sets[src], buffers.pad], outputs=[q_out], device=dev)
