"""Time integration of the position-based solver.

Each substep of length h: predict positions from velocities under gravity and damping
(:func:`integrate_particles`), project constraints, then recover velocities from the
position change and apply ground friction (:func:`update_velocities`).
"""

from __future__ import annotations

import warp as wp

from .picking import held_position


@wp.func
def predict_position(
    x: wp.vec3,
    v: wp.vec3,
    inv_mass: float,
    held: bool,
    pick_delta: wp.vec3,
    substep_fraction: float,
    gravity: wp.vec3,
    damping: float,
    h: float,
    picker_lower: wp.vec3,
    picker_upper: wp.vec3,
):
    """One particle's predicted position (:func:`integrate_particles`' body, shared with
    :mod:`kernels.step_fused`)."""
    if held:
        return held_position(x, pick_delta, substep_fraction, picker_lower, picker_upper)
    if inv_mass == 0.0:
        return x
    vn = (v + gravity * h) * wp.max(0.0, 1.0 - damping * h)
    return x + vn * h


@wp.func
def ground_contact(x0: wp.vec3, x: wp.vec3, ground_height: float, friction: float):
    """A projected position ``x`` (from ``x0`` at the substep's start) kept above the
    ground with position-based Coulomb friction (:func:`update_velocities`' body)."""
    pen = ground_height - x[1]
    if pen >= 0.0:
        xg = wp.vec3(x[0], ground_height, x[2])
        dt = wp.vec3(xg[0] - x0[0], 0.0, xg[2] - x0[2])
        lt = wp.length(dt)
        lim = friction * pen
        if lt <= lim:
            return wp.vec3(x0[0], ground_height, x0[2])
        return xg - dt * (lim / lt)
    return x


@wp.kernel
def integrate_particles(
    particle_q: wp.array2d(dtype=wp.vec3),
    particle_qd: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    pick_index: wp.array(dtype=int),
    pick_delta: wp.array(dtype=wp.vec3),
    substep_fraction: float,
    gravity: wp.vec3,
    damping: float,
    h: float,
    picker_lower: wp.vec3,
    picker_upper: wp.vec3,
    # outputs
    particle_q_pred: wp.array2d(dtype=wp.vec3),
):
    """Symplectic-Euler prediction x* = x + h (v + h g) (1 - damping h); dim = (B, N).

    The held particle moves by its share of the picker's delta instead, inside the
    picker's box [picker_lower, picker_upper] (:func:`kernels.picking.held_position`); pinned particles stay. Doing both here, in
    one write per particle, keeps the kernel differentiable: a second kernel overwriting
    the held particle would make ``wp.Tape`` count its adjoint twice.
    """
    b, i = wp.tid()
    particle_q_pred[b, i] = predict_position(particle_q[b, i], particle_qd[b, i], inv_mass[i], i == pick_index[b],
                                             pick_delta[b], substep_fraction, gravity, damping, h, picker_lower,
                                             picker_upper)


@wp.kernel
def update_velocities(
    particle_q_prev: wp.array2d(dtype=wp.vec3),
    particle_q_proj: wp.array2d(dtype=wp.vec3),
    ground_height: float,
    friction: float,
    h: float,
    # outputs
    particle_q: wp.array2d(dtype=wp.vec3),
    particle_qd: wp.array2d(dtype=wp.vec3),
):
    """Ground plane y >= ground_height with Coulomb friction, then v = (x - x_prev) / h.

    Friction (position-based, Macklin et al. 2014): the tangential displacement of a
    particle touching the ground is reduced by ``friction`` times its normal correction,
    and removed entirely if smaller (static friction).
    """
    b, i = wp.tid()
    x0 = particle_q_prev[b, i]
    x = ground_contact(x0, particle_q_proj[b, i], ground_height, friction)
    particle_q[b, i] = x
    particle_qd[b, i] = (x - x0) / h


def launch_integrate(model, solver, state_in, control, q_pred, h: float, substep_fraction: float) -> None:
    """Launcher for :func:`integrate_particles` over the (B, N) population."""
    shape = state_in.particle_q.shape
    if shape[0] == 0:
        return
    wp.launch(
        integrate_particles,
        dim=shape,
        inputs=[state_in.particle_q, state_in.particle_qd, model.inv_mass, control.pick_index,
                control.pick_delta, substep_fraction, wp.vec3(*model.gravity), solver.config.damping, h,
                wp.vec3(*model.picker_bounds[0]), wp.vec3(*model.picker_bounds[1])],
        outputs=[q_pred],
        device=model.device,
    )


def launch_update_velocities(model, solver, state_in, q_proj, state_out, h: float) -> None:
    """Launcher for :func:`update_velocities`; writes positions and velocities of ``state_out``."""
    shape = state_in.particle_q.shape
    if shape[0] == 0:
        return
    wp.launch(
        update_velocities,
        dim=shape,
        inputs=[state_in.particle_q, q_proj, model.particle_radius, solver.config.friction, h],
        outputs=[state_out.particle_q, state_out.particle_qd],
        device=model.device,
    )
