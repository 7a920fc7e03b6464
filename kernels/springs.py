"""Distance constraints: stretch, shear and bend springs, solved position-based.

Every spring s between particles (i, j) has rest length L_s, stiffness k_s in [0, 1] and
compliance alpha_s (m/N). One Jacobi iteration moves each particle by the average of its
constraint corrections (a per-particle gather over a CSR adjacency, so no atomics, a
deterministic result, and an out-of-place write that ``wp.Tape`` can differentiate):

    dx_i = omega / n_i * sum_s  -k_s * w_i / (w_i + w_j + alpha_s / h^2) * (|x_i - x_j| - L_s) * n_ij

with n_ij the unit vector from j to i and n_i the count of the springs at i with k_s > 0,
each weighted by its share of a rigid spring's correction (:func:`compliant_count`). With
alpha = 0 this is PBD; with alpha > 0 and the multiplier reset each iteration it is the
small-step XPBD form.
"""

from __future__ import annotations

import warp as wp

from .picking import effective_inv_mass


@wp.func
def compliant_count(wi: float, alpha_h2: float):
    """What one spring adds to the Jacobi average's count: 1 for a rigid spring, its share
    2 w / (2 w + alpha / h^2) of a rigid one's correction for a compliant one. A bend spring
    whose compliance makes it nearly slack at small substeps then no longer dilutes the
    stretch corrections (at 16 substeps the 4 bend springs of a grid particle count 0.004
    each instead of 1: 8 instead of 12 springs share the average)."""
    if alpha_h2 <= 0.0:
        return 1.0
    return 2.0 * wi / (2.0 * wi + alpha_h2)


@wp.kernel
def solve_springs(
    particle_q: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    adj_offset: wp.array(dtype=int),
    adj_other: wp.array(dtype=int),
    adj_rest_length: wp.array(dtype=float),
    adj_stiffness: wp.array(dtype=float),
    adj_compliance: wp.array(dtype=float),
    relaxation: float,
    inv_h2: float,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """One Jacobi iteration over all springs, gathered per particle; dim = (B, N).

    The spring parameters are stored per CSR entry (``Model.adj_*``), so the inner loop
    reads contiguous arrays and never goes through the spring index.
    """
    b, i = wp.tid()
    pick = pick_index[b]
    xi = particle_q[b, i]
    wi = effective_inv_mass(inv_mass, pick, i)
    start = adj_offset[i]
    end = adj_offset[i + 1]
    if wi == 0.0 or end == start:
        particle_q_out[b, i] = xi
        return
    dx = wp.vec3(0.0)
    count = float(0.0)
    for k in range(start, end):
        j = adj_other[k]
        wj = effective_inv_mass(inv_mass, pick, j)
        d = xi - particle_q[b, j]
        l = wp.length(d)
        stiffness = adj_stiffness[k]
        alpha = adj_compliance[k] * inv_h2
        if stiffness > 0.0:
            count += compliant_count(wi, alpha)
        if l > 1.0e-9:
            c = l - adj_rest_length[k]
            denom = wi + wj + alpha
            dx = dx - d * (stiffness * wi * c / (denom * l))
    # averaged over the springs that act (a zero-stiffness spring must not dilute the rest)
    particle_q_out[b, i] = xi + dx * (relaxation / wp.max(count, 1.0))


@wp.kernel
def eval_spring_forces(
    particle_q: wp.array2d(dtype=wp.vec3),
    particle_qd: wp.array2d(dtype=wp.vec3),
    adj_offset: wp.array(dtype=int),
    adj_spring: wp.array(dtype=int),
    adj_other: wp.array(dtype=int),
    spring_rest_length: wp.array(dtype=float),
    ke: float,
    kd: float,
    # outputs
    particle_f: wp.array2d(dtype=wp.vec3),
):
    """Hooke spring plus damping force on each particle, N (diagnostics and tests).

    f_i = sum_s -(ke (l - L_s) + kd (v_i - v_j) . n) n, n = (x_i - x_j) / l.
    """
    b, i = wp.tid()
    xi = particle_q[b, i]
    vi = particle_qd[b, i]
    f = wp.vec3(0.0)
    for k in range(adj_offset[i], adj_offset[i + 1]):
        s = adj_spring[k]
        j = adj_other[k]
        d = xi - particle_q[b, j]
        l = wp.length(d)
        if l > 1.0e-9:
            n = d / l
            f = f - n * (ke * (l - spring_rest_length[s]) + kd * wp.dot(vi - particle_qd[b, j], n))
    particle_f[b, i] = f


@wp.func
def grid_spring(
    xi: wp.vec3,
    wi: float,
    particle_q: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    b: int,
    pick: int,
    j: int,
    rest_length: float,
    stiffness: float,
    compliance_h2: float,
):
    """Correction of particle i from its spring to j (the CSR kernel's inner loop body)."""
    wj = effective_inv_mass(inv_mass, pick, j)
    d = xi - particle_q[b, j]
    l = wp.length(d)
    if l > 1.0e-9:
        return -d * (stiffness * wi * (l - rest_length) / ((wi + wj + compliance_h2) * l))
    return wp.vec3(0.0)


@wp.func
def grid_springs_update(
    particle_q: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    b: int,
    i: int,
    pick: int,
    xi: wp.vec3,
    wi: float,
    cols: int,
    rows: int,
    rest_length: wp.vec3,
    stiffness: wp.vec3,
    compliance: wp.vec3,
    relaxation: float,
    inv_h2: float,
):
    """Particle i's position after one Jacobi iteration of its grid springs (wi > 0)."""
    r = i / cols
    c = i - r * cols
    a0 = compliance[0] * inv_h2
    a1 = compliance[1] * inv_h2
    a2 = compliance[2] * inv_h2
    dx = wp.vec3(0.0)
    count = float(0.0)
    k0 = float(0.0)
    k1 = float(0.0)
    k2 = float(0.0)
    if stiffness[0] > 0.0:
        k0 = compliant_count(wi, a0)
    if stiffness[1] > 0.0:
        k1 = compliant_count(wi, a1)
    if stiffness[2] > 0.0:
        k2 = compliant_count(wi, a2)
    if c > 0:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i - 1, rest_length[0], stiffness[0], a0)
        count += k0
    if c < cols - 1:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i + 1, rest_length[0], stiffness[0], a0)
        count += k0
    if r > 0:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i - cols, rest_length[0], stiffness[0], a0)
        count += k0
        if c > 0:
            dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i - cols - 1, rest_length[1], stiffness[1], a1)
            count += k1
        if c < cols - 1:
            dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i - cols + 1, rest_length[1], stiffness[1], a1)
            count += k1
    if r < rows - 1:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i + cols, rest_length[0], stiffness[0], a0)
        count += k0
        if c > 0:
            dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i + cols - 1, rest_length[1], stiffness[1], a1)
            count += k1
        if c < cols - 1:
            dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i + cols + 1, rest_length[1], stiffness[1], a1)
            count += k1
    if c > 1:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i - 2, rest_length[2], stiffness[2], a2)
        count += k2
    if c < cols - 2:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i + 2, rest_length[2], stiffness[2], a2)
        count += k2
    if r > 1:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i - 2 * cols, rest_length[2], stiffness[2], a2)
        count += k2
    if r < rows - 2:
        dx += grid_spring(xi, wi, particle_q, inv_mass, b, pick, i + 2 * cols, rest_length[2], stiffness[2], a2)
        count += k2
    return xi + dx * (relaxation / wp.max(count, 1.0))


@wp.kernel
def solve_grid_springs(
    particle_q: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    cols: int,
    rows: int,
    rest_length: wp.vec3,
    stiffness: wp.vec3,
    compliance: wp.vec3,
    relaxation: float,
    inv_h2: float,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """:func:`solve_springs` for a rows x cols grid cloth with one rest length, stiffness and
    compliance per kind (x: stretch, y: shear, z: bend); dim = (B, N).

    The springs of particle (r, c) are found from its grid neighbours, so the loop reads no
    topology arrays; the result equals :func:`solve_springs` to float32 rounding (the terms
    are summed in another order).
    """
    b, i = wp.tid()
    pick = pick_index[b]
    xi = particle_q[b, i]
    wi = effective_inv_mass(inv_mass, pick, i)
    if wi == 0.0:
        particle_q_out[b, i] = xi
        return
    particle_q_out[b, i] = grid_springs_update(particle_q, inv_mass, b, i, pick, xi, wi, cols, rows, rest_length,
                                               stiffness, compliance, relaxation, inv_h2)


@wp.kernel
def solve_grid_springs_fused(
    particle_q: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    cols: int,
    rows: int,
    rest_length: wp.vec3,
    stiffness: wp.vec3,
    compliance: wp.vec3,
    relaxation: float,
    inv_h2: float,
    iterations: int,
    # outputs
    scratch: wp.array2d(dtype=wp.vec3),
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """``iterations`` Jacobi iterations of :func:`solve_grid_springs` in one launch; dim = B.

    One thread per instance walks its particles once per iteration, ping-ponging between
    ``particle_q_out`` and ``scratch`` (``particle_q`` is only read), and leaves the
    result in ``particle_q_out``: on the CPU, where threads run one after another anyway,
    this saves the per-launch and per-thread cost of ``iterations`` launches and keeps an
    instance in cache. The arithmetic is :func:`grid_springs_update`'s, so the result is
    bit-identical to ``iterations`` launches of :func:`solve_grid_springs`. Forward only.
    """
    b = wp.tid()
    n = particle_q.shape[1]
    pick = pick_index[b]
    for it in range(iterations):
        # the last iteration writes particle_q_out: count back from it
        to_out = (iterations - 1 - it) % 2 == 0
        for i in range(n):
            xi = wp.vec3(0.0)
            if it == 0:
                xi = particle_q[b, i]
            elif to_out:
                xi = scratch[b, i]
            else:
                xi = particle_q_out[b, i]
            wi = effective_inv_mass(inv_mass, pick, i)
            xn = xi
            if wi != 0.0:
                if it == 0:
                    xn = grid_springs_update(particle_q, inv_mass, b, i, pick, xi, wi, cols, rows, rest_length,
                                             stiffness, compliance, relaxation, inv_h2)
                elif to_out:
                    xn = grid_springs_update(scratch, inv_mass, b, i, pick, xi, wi, cols, rows, rest_length,
                                             stiffness, compliance, relaxation, inv_h2)
                else:
                    xn = grid_springs_update(particle_q_out, inv_mass, b, i, pick, xi, wi, cols, rows, rest_length,
                                             stiffness, compliance, relaxation, inv_h2)
            if to_out:
                particle_q_out[b, i] = xn
            else:
                scratch[b, i] = xn


def launch_solve_springs_fused(model, solver, q_in, control, scratch, q_out, h: float, iterations: int) -> None:
    """Launcher for :func:`solve_grid_springs_fused` (grid models, forward only): all
    ``iterations`` from ``q_in`` into ``q_out``, using ``scratch``; all (B, N)."""
    if q_in.shape[0] == 0:
        return
    g = model.grid_springs
    wp.launch(
        solve_grid_springs_fused,
        dim=q_in.shape[0],
        inputs=[q_in, model.inv_mass, control.pick_index, g.cols, g.rows, wp.vec3(*g.rest_length),
                wp.vec3(*g.stiffness), wp.vec3(*g.compliance), solver.config.relaxation, 1.0 / (h * h), int(iterations)],
        outputs=[scratch, q_out],
        device=model.device,
    )


def launch_solve_springs(model, solver, q_in, control, q_out, h: float) -> None:
    """Launcher for :func:`solve_springs`: one iteration from ``q_in`` into ``q_out``, (B, N)."""
    if q_in.shape[0] == 0 or model.spring_count == 0:
        wp.copy(q_out, q_in)
        return
    if model.grid_springs is not None:
        g = model.grid_springs
        wp.launch(
            solve_grid_springs,
            dim=q_in.shape,
            inputs=[q_in, model.inv_mass, control.pick_index, g.cols, g.rows, wp.vec3(*g.rest_length),
                    wp.vec3(*g.stiffness), wp.vec3(*g.compliance), solver.config.relaxation, 1.0 / (h * h)],
            outputs=[q_out],
            device=model.device,
        )
        return
    wp.launch(
        solve_springs,
        dim=q_in.shape,
        inputs=[q_in, model.inv_mass, control.pick_index, model.adj_offset, model.adj_other,
                model.adj_rest_length, model.adj_stiffness, model.adj_compliance,
                solver.config.relaxation, 1.0 / (h * h)],
        outputs=[q_out],
        device=model.device,
    )


def launch_eval_spring_forces(model, state, particle_f, ke: float, kd: float) -> None:
    """Launcher for :func:`eval_spring_forces` into ``particle_f`` (B, N) vec3, newtons."""
    if state.particle_q.shape[0] == 0:
        return
    wp.launch(
        eval_spring_forces,
        dim=state.particle_q.shape,
        inputs=[state.particle_q, state.particle_qd, model.adj_offset, model.adj_spring,
                model.adj_other, model.spring_rest_length, ke, kd],
        outputs=[particle_f],
        device=model.device,
    )


@wp.func
def tether(x: wp.vec3, anchor: wp.vec3, max_length: float):
    """``x`` pulled back onto the sphere of radius ``max_length`` about ``anchor`` if outside."""
    d = x - anchor
    l = wp.length(d)
    if l > max_length and l > 1.0e-9:
        return anchor + d * (max_length / l)
    return x


@wp.func
def tether_position(
    particle_q: wp.array2d(dtype=wp.vec3),
    rest_q: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    b: int,
    i: int,
    pick: int,
    anchor: int,
):
    """Particle i of row b of ``particle_q`` after :func:`solve_tether` (its body, shared
    with :mod:`kernels.step_fused`)."""
    xi = particle_q[b, i]
    a = anchor
    if a < 0:
        a = pick
    if a < 0 or effective_inv_mass(inv_mass, pick, i) == 0.0:
        return xi
    return tether(xi, particle_q[b, a], wp.length(rest_q[i] - rest_q[a]))


@wp.kernel
def solve_tether(
    particle_q: wp.array2d(dtype=wp.vec3),
    rest_q: wp.array(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    anchor: int,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """Long-range attachment (Kim et al. 2012) to one kinematic particle; dim = (B, N).

    Every free particle is kept within its rest distance of the anchor: particle
    ``anchor``, or the held one where ``anchor`` is -1 (nothing happens in an instance
    holding none). The constraint is one-sided, so it never resists folding or slack,
    only the stretch that a few Jacobi iterations cannot remove: they carry a correction
    one spring per iteration, far too slowly across a 100-particle cloth hung by corners.
    """
    b, i = wp.tid()
    particle_q_out[b, i] = tether_position(particle_q, rest_q, inv_mass, b, i, pick_index[b], anchor)


def launch_solve_tethers(model, q_in, control, q_out, fresh: bool = False):
    """Tethers to the held particle, then to each pinned one (``model.tether_anchors``),
    one launch of :func:`solve_tether` each (no loop-carried state, so ``wp.Tape`` can
    differentiate it).

    Returns the array holding the result: ``q_out`` with no pinned particles; otherwise
    the launches ping-pong between ``q_out`` and ``q_in`` (overwriting it), or, with
    ``fresh`` (the gradient path), write a new array each.
    """
    if q_in.shape[0] == 0:
        return q_in
    anchors = [-1] + [int(x) for x in model.tether_anchors_np]
    src, dst = q_in, q_out
    for k, a in enumerate(anchors):
        if k > 0:
            src, dst = dst, (wp.zeros_like(q_in, requires_grad=True) if fresh else src)
        wp.launch(solve_tether, dim=q_in.shape,
                  inputs=[src, model.rest_q, model.inv_mass, control.pick_index, a],
                  outputs=[dst], device=model.device)
    return dst


@wp.kernel
def spring_corrections(
    particle_q: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    spring_i: wp.array(dtype=int),
    spring_j: wp.array(dtype=int),
    spring_rest_length: wp.array(dtype=float),
    spring_stiffness: wp.array(dtype=float),
    spring_compliance: wp.array(dtype=float),
    inv_h2: float,
    # outputs
    particle_dx: wp.array2d(dtype=wp.vec3),
):
    """Scatter form of :func:`solve_springs` for the gradient path; dim = (B, S).

    Each spring adds its two corrections with ``wp.atomic_add`` (differentiable, unlike a
    local summed in a dynamic loop); :func:`apply_spring_corrections` then averages.
    """
    b, s = wp.tid()
    i = spring_i[s]
    j = spring_j[s]
    pick = pick_index[b]
    wi = effective_inv_mass(inv_mass, pick, i)
    wj = effective_inv_mass(inv_mass, pick, j)
    d = particle_q[b, i] - particle_q[b, j]
    l = wp.length(d)
    if l > 1.0e-9 and wi + wj > 0.0:
        lam = spring_stiffness[s] * (l - spring_rest_length[s]) / ((wi + wj + spring_compliance[s] * inv_h2) * l)
        wp.atomic_add(particle_dx, b, i, -d * (lam * wi))
        wp.atomic_add(particle_dx, b, j, d * (lam * wj))


@wp.kernel
def apply_spring_corrections(
    particle_q: wp.array2d(dtype=wp.vec3),
    particle_dx: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    adj_offset: wp.array(dtype=int),
    adj_stiffness: wp.array(dtype=float),
    adj_compliance: wp.array(dtype=float),
    relaxation: float,
    inv_h2: float,
    # outputs
    particle_q_out: wp.array2d(dtype=wp.vec3),
):
    """x_out = x + omega dx / n_i, n_i the compliance-weighted count of the acting springs
    at i, as in :func:`solve_springs`; dim = (B, N)."""
    b, i = wp.tid()
    wi = effective_inv_mass(inv_mass, pick_index[b], i)
    count = float(0.0)
    for k in range(adj_offset[i], adj_offset[i + 1]):
        if adj_stiffness[k] > 0.0:
            count += compliant_count(wi, adj_compliance[k] * inv_h2)
    particle_q_out[b, i] = particle_q[b, i] + particle_dx[b, i] * (relaxation / wp.max(count, 1.0))


def launch_solve_springs_scatter(model, solver, q_in, control, q_out, h: float) -> None:
    """One spring iteration as scatter + average (the gradient path): ``q_in`` -> ``q_out``."""
    batch = q_in.shape[0]
    if batch == 0 or model.spring_count == 0:
        wp.copy(q_out, q_in)
        return
    dx = wp.zeros_like(q_in)
    wp.launch(spring_corrections, dim=(batch, model.spring_count),
              inputs=[q_in, model.inv_mass, control.pick_index, model.spring_i, model.spring_j,
                      model.spring_rest_length, model.spring_stiffness, model.spring_compliance,
                      1.0 / (h * h)],
              outputs=[dx], device=model.device)
    wp.launch(apply_spring_corrections, dim=q_in.shape,
              inputs=[q_in, dx, model.inv_mass, control.pick_index, model.adj_offset, model.adj_stiffness,
                      model.adj_compliance, solver.config.relaxation, 1.0 / (h * h)],
              outputs=[q_out], device=model.device)
