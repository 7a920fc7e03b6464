"""A whole sim step in one launch for small grid objects (the rope), on the CPU.

A rope of 41 particles at B = 200 runs about 15 launches a step through
:class:`kp_warp.sim.solver.Solver`: per substep the prediction, the fused springs, the
tethers and the velocity update, plus one all-pairs contact pass. Each of them is a
(B, N) launch of 8 200 threads that each do a few dozen flops, so the launches' Python
side and Warp's per-thread cost are most of the step, and two worker threads wait on each
other for the GIL between launches. :func:`step_fused` runs the same step with one
thread per instance, walking the instance's particles through every substep.

The arithmetic is the per-particle functions the (B, N) kernels call
(:func:`kernels.integration.predict_position`, :func:`kernels.springs.grid_springs_update`,
:func:`kernels.springs.tether_position`, :func:`kernels.contact.all_pairs_position`,
:func:`kernels.integration.ground_contact`), in the same order and on the same data, so a
step is bit-identical to the solver's launches (tests/test_sim_rollout.py). Forward only.
"""

from __future__ import annotations

import warp as wp

from .contact import all_pairs_position
from .integration import ground_contact, predict_position
from .picking import effective_inv_mass
from .springs import grid_springs_update, tether_position

wp.set_module_options({"enable_backward": False})


@wp.kernel
def step_fused(
    q_in: wp.array2d(dtype=wp.vec3),
    qd_in: wp.array2d(dtype=wp.vec3),
    inv_mass: wp.array(dtype=float),
    rest_q: wp.array(dtype=wp.vec3),
    pick_index: wp.array(dtype=int),
    pick_delta: wp.array(dtype=wp.vec3),
    anchors: wp.array(dtype=int),
    gravity: wp.vec3,
    damping: float,
    h: float,
    substep_fraction: float,
    substeps: int,
    picker_lower: wp.vec3,
    picker_upper: wp.vec3,
    cols: int,
    rows: int,
    rest_length: wp.vec3,
    stiffness: wp.vec3,
    compliance: wp.vec3,
    relaxation: float,
    inv_h2: float,
    iterations: int,
    collide: int,
    collision_every: int,
    distance: float,
    exclusion: float,
    collision_relaxation: float,
    mu: float,
    ground_height: float,
    friction: float,
    # scratch: (3 B, N), rows k B + b for buffer k of instance b
    scratch: wp.array2d(dtype=wp.vec3),
    # outputs
    q_out: wp.array2d(dtype=wp.vec3),
    qd_out: wp.array2d(dtype=wp.vec3),
):
    """One sim step of instance b from (q_in, qd_in) into (q_out, qd_out); dim = B.

    Per substep, as :meth:`kp_warp.sim.solver.Solver.step`: predict (buffer 0),
    ``iterations`` Jacobi passes of the grid springs (ping-pong through buffer 2 into
    buffer 1), the tethers to each of ``anchors`` (-1: the held particle) when
    ``len(anchors) > 0``, the all-pairs contact pass every ``collision_every``-th substep
    and on the last when ``collide``, then the ground and the velocities. The contact
    pass's push directions come from the step's start until the first pass, then from the
    state at the start of the substep, as the solver's.
    """
    b = wp.tid()
    n = q_in.shape[1]
    batch = q_in.shape[0]
    pick = pick_index[b]
    delta = pick_delta[b]
    contacted = int(0)
    for sub in range(substeps):
        # 1. prediction into buffer 0
        r0 = b
        for i in range(n):
            x = q_out[b, i]
            v = qd_out[b, i]
            if sub == 0:
                x = q_in[b, i]
                v = qd_in[b, i]
            scratch[r0, i] = predict_position(x, v, inv_mass[i], i == pick, delta, substep_fraction, gravity,
                                              damping, h, picker_lower, picker_upper)
        # 2. springs: buffer 0 -> (2 <-> 1) -> 1, as kernels.springs.solve_grid_springs_fused
        r1 = batch + b
        r2 = 2 * batch + b
        for it in range(iterations):
            to_out = (iterations - 1 - it) % 2 == 0
            src = r0
            if it > 0:
                src = r1
                if to_out:
                    src = r2
            dst = r2
            if to_out:
                dst = r1
            for i in range(n):
                xi = scratch[src, i]
                wi = effective_inv_mass(inv_mass, pick, i)
                xn = xi
                if wi != 0.0:
                    xn = grid_springs_update(scratch, inv_mass, src, i, pick, xi, wi, cols, rows, rest_length,
                                             stiffness, compliance, relaxation, inv_h2)
                scratch[dst, i] = xn
        cur = r1
        # 3. tethers, ping-pong between buffers 1 and 0
        for k in range(anchors.shape[0]):
            other = r0
            if cur == r0:
                other = r1
            for i in range(n):
                scratch[other, i] = tether_position(scratch, rest_q, inv_mass, cur, i, pick, anchors[k])
            cur = other
        # 4. contacts
        if collide != 0 and ((sub + 1) % collision_every == 0 or sub == substeps - 1):
            other = r0
            if cur == r0:
                other = r1
            for i in range(n):
                if contacted == 0:
                    scratch[other, i] = all_pairs_position(scratch, cur, q_in, b, rest_q, inv_mass, i, pick,
                                                           distance, exclusion, collision_relaxation, mu)
                else:
                    scratch[other, i] = all_pairs_position(scratch, cur, q_out, b, rest_q, inv_mass, i, pick,
                                                           distance, exclusion, collision_relaxation, mu)
            cur = other
            contacted = 1
        # 5. ground and velocities
        for i in range(n):
            x0 = q_out[b, i]
            if sub == 0:
                x0 = q_in[b, i]
            x = ground_contact(x0, scratch[cur, i], ground_height, friction)
            q_out[b, i] = x
            qd_out[b, i] = (x - x0) / h


class FusedStepBuffers:
    """The (3 B, N) scratch of :func:`step_fused` and the tether anchors of one model."""

    def __init__(self, batch: int, particle_count: int, anchors, device):
        self.scratch = wp.zeros((3 * batch, particle_count), dtype=wp.vec3, device=device)
        self.anchors = wp.array(anchors, dtype=int, device=device)


def launch_step_fused(model, solver, state_in, state_out, control, buffers: FusedStepBuffers, dt: float) -> None:
    """Launcher for :func:`step_fused`: one step of ``dt`` seconds, ``state_in`` ->
    ``state_out`` (they may not alias), for a grid model (``model.grid_springs``) of at most
    ``kernels.contact.ALL_PAIRS_MAX`` particles; the scalars are computed as the solver's
    launchers compute them."""
    batch = state_in.particle_q.shape[0]
    if batch == 0:
        return
    c = solver.config
    g = model.grid_springs
    h = dt / c.substeps
    wp.launch(
        step_fused,
        dim=batch,
        inputs=[state_in.particle_q, state_in.particle_qd, model.inv_mass, model.rest_q, control.pick_index,
                control.pick_delta, buffers.anchors, wp.vec3(*model.gravity), c.damping, h, 1.0 / c.substeps,
                c.substeps, wp.vec3(*model.picker_bounds[0]), wp.vec3(*model.picker_bounds[1]), g.cols, g.rows,
                wp.vec3(*g.rest_length), wp.vec3(*g.stiffness), wp.vec3(*g.compliance), c.relaxation, 1.0 / (h * h),
                int(c.iterations), int(bool(c.self_collision)), int(c.collision_every), c.collision_distance,
                c.collision_exclusion, c.collision_relaxation, c.particle_friction, model.particle_radius,
                c.friction],
        outputs=[buffers.scratch, state_out.particle_q, state_out.particle_qd],
        device=model.device,
    )
