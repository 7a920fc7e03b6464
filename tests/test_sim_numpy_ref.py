"""The Warp solver against an independent NumPy implementation of the same step."""

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.model import build_cloth
from kp_warp.sim.numpy_ref import NumpyClothSolver
from kp_warp.sim.rollout import DT
from kp_warp.sim.solver import Solver, cloth_solver_config
from kp_warp.sim.state import Control, State

wp.config.quiet = True


@pytest.mark.parametrize("collide, material", [(False, "jacobi"), (True, "jacobi"), (True, "xpbd")])
def test_warp_step_matches_numpy_step(collide, material):
    """``material="xpbd"``: every spring family compliant, one iteration a substep."""
    model = build_cloth(12, 10, material=material)
    # the same algorithm at 2 substeps: Coulomb's stick-slip switch turns float32 rounding
    # into 1e-5 m differences once it has been crossed over the 48 substeps of 3 default steps
    cfg = cloth_solver_config(self_collision=collide, substeps=2, collision_every=1, material=material)
    rng = np.random.default_rng(0)
    B = 3
    q = np.broadcast_to(model.rest_q_np, (B, model.particle_count, 3)).astype(np.float32).copy()
    # a fold: the far half of the cloth lifted over the near half, 7 mm above it
    if collide:
        rest = model.rest_q_np
        far = rest[:, 2] > 0
        q[:, far, 2] = -rest[far, 2]
        q[:, far, 1] += 0.007
    q += rng.normal(0, 0.0005, q.shape).astype(np.float32)
    qd = rng.normal(0, 0.05, q.shape).astype(np.float32)
    pick = np.array([5, -1, 60], np.int32)
    delta = rng.uniform(-0.01, 0.01, (B, 3)).astype(np.float32)

    ref = NumpyClothSolver(model, cfg)
    qn, qdn = q, qd
    solver = Solver(model, cfg)
    s0, s1 = State.from_numpy(q, "cpu", qd), State.zeros(B, model.particle_count, "cpu")
    control = Control.zeros(B, "cpu")
    control.pick_index.assign(pick)
    control.pick_delta.assign(delta)
    for _ in range(3):
        qn, qdn = ref.step(qn, qdn, pick, delta, DT)
        solver.step(s0, s1, control, DT)
        s0, s1 = s1, s0
    moved = np.abs(qn - q).max()
    assert moved > 1e-3
    np.testing.assert_allclose(s0.particle_q.numpy(), qn, rtol=0, atol=2e-5 * max(1.0, moved / 0.01))
    np.testing.assert_allclose(s0.particle_qd.numpy(), qdn, rtol=0, atol=2e-2)
