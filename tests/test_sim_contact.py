"""The hash-grid self-collision pass against the all-pairs kernel (kernels/contact.py).

The grid only chooses which pairs are tested; the all-pairs kernel tests every pair, so
the two must agree on any state: a fold, an instance dragged out of its slot onto its
neighbour's cells, and one lifted above the grid's height (its cells wrap in y). They sum
the pushes differently (fixed point against float), so they agree to float32 rounding.
"""

import numpy as np
import pytest
import warp as wp

from kp_warp.kernels import contact
from kp_warp.sim.model import build_cloth
from kp_warp.sim.solver import Solver, cloth_solver_config
from kp_warp.sim.state import Control

wp.config.quiet = True

DIM = 14  # 196 particles: above contact.ALL_PAIRS_MAX, so the solver takes the grid


def folded_states(model, batch: int, seed: int) -> np.ndarray:
    """(B, N, 3): the cloth with its left half folded over the right 5 mm above it,
    jittered by 2 mm per instance, so every instance has cross-layer contacts."""
    rng = np.random.default_rng(seed)
    rest = model.rest_q_np
    x = rest[:, 0]
    mid = 0.5 * (x.min() + x.max())
    q = rest.copy()
    left = x < mid
    q[left, 0] = 2 * mid - x[left]
    q[left, 1] += 0.005
    out = np.repeat(q[None], batch, axis=0)
    out += rng.normal(0, 0.002, out.shape)
    return out.astype(np.float32)


def all_pairs(model, solver, q, q_prev, control):
    out = wp.zeros_like(q)
    c = solver.config
    wp.launch(contact.solve_self_collision_all_pairs, dim=q.shape,
              inputs=[q, q_prev, model.rest_q, model.inv_mass, control.pick_index, c.collision_distance,
                      c.collision_exclusion, c.collision_relaxation, c.particle_friction],
              outputs=[out], device=model.device)
    return out.numpy()


def test_grid_pass_equals_all_pairs_on_folds_drift_and_height():
    model = build_cloth(DIM, DIM).bound_picker(0.1, 0.3)
    solver = Solver(model, cloth_solver_config())
    batch = 6
    q_np = folded_states(model, batch, 0)
    q_np[3, :, 0] += 1.9     # dragged out of its slot onto the next instances' cells
    q_np[4, :, 1] += 1.5     # far above the grid's height: its cells wrap in y
    q_np[5, :, 2] -= 2.7     # dragged the other way along z
    prev_np = q_np + np.random.default_rng(1).normal(0, 0.001, q_np.shape).astype(np.float32)
    q = wp.array(q_np, dtype=wp.vec3)
    prev = wp.array(prev_np, dtype=wp.vec3)
    control = Control.zeros(batch, model.device)
    control.pick_index.assign(np.array([-1, 3, -1, 50, -1, 7], np.int32))
    (_, b, _), collider = solver._buffers(batch)
    assert not collider.all_pairs
    contact.launch_self_collision(model, solver, collider, q, prev, control, b)
    grid = b.numpy()
    ref = all_pairs(model, solver, q, prev, control)
    moved = np.linalg.norm(ref - q_np, axis=-1) > 1e-5
    # the check is not empty: every instance has particles in contact
    assert moved.sum(axis=1).min() > 20
    np.testing.assert_allclose(grid, ref, rtol=0, atol=2e-6)


def test_grid_dims_keep_slots_disjoint_and_are_capped():
    col = contact.SelfCollision(100, 1600, "cpu", extent=1.1, height=0.36)
    dim_x, dim_y, dim_z, pitch = col.grid_dims(0.0274)
    assert col.slots == 10
    cells = int(np.ceil(1.1 / 0.0274))
    # K whole slots along x and z, each a whole number of cells >= the extent
    assert dim_x == dim_z == 10 * cells and pitch == pytest.approx(cells * 0.0274) and pitch >= 1.1
    assert dim_y == int(np.ceil(0.36 / 0.0274))
    big = contact.SelfCollision(4000, 10000, "cpu", extent=1.1, height=0.36)
    bx, by, bz, _ = big.grid_dims(0.0168)
    assert bx * by * bz <= contact.MAX_GRID_CELLS
    assert bx == bz and bx < big.slots * int(np.ceil(1.1 / 0.0168))
