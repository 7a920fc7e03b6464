"""Smoke tests on CUDA: rollouts and gradients run there and agree with the CPU. Skipped
without a CUDA device (CI has none); run them with ``pytest -m gpu`` on a GPU machine."""

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.grad import rollout_grad
from kp_warp.sim.model import build_cloth
from kp_warp.sim.rollout import BatchedSimulator
from kp_warp.sim.solver import cloth_solver_config

wp.config.quiet = True


def _cuda():
    wp.init()
    return wp.is_cuda_available()


pytestmark = [pytest.mark.gpu, pytest.mark.skipif(not _cuda(), reason="no CUDA device")]


def test_cuda_rollout_matches_cpu():
    acts = np.random.default_rng(0).uniform(-1, 1, (4, 3, 4))
    out = {}
    for dev in ("cpu", "cuda:0"):
        model = build_cloth(20, 20, device=dev)
        sim = BatchedSimulator(model, cloth_solver_config(), action_repeat=8, workers=4)
        assert dev == "cpu" or sim.workers == 1
        res = sim.rollout(model.rest_q_np, acts, candidates=[0, 19, 380, 399])
        assert res.finite.all()
        out[dev] = res.final_q
    # same algorithm, other summation order (fused CPU kernel vs one thread per particle)
    np.testing.assert_allclose(out["cuda:0"], out["cpu"], atol=2e-3)


def test_cuda_gradients_match_cpu():
    pick = np.array([[0, 0, 5], [3, -1, 2]], np.int32)
    deltas = np.random.default_rng(1).uniform(-0.01, 0.01, (2, 3, 3)).astype(np.float32)
    grads = {}
    for dev in ("cpu", "cuda:0"):
        model = build_cloth(6, 6, device=dev)
        start = (model.rest_q_np + [0.0, 0.5, 0.0]).astype(np.float32)
        out = rollout_grad(model, cloth_solver_config(tethers=False), start, pick,
                           wp.array(deltas, dtype=wp.vec3, requires_grad=True, device=dev), action_repeat=2,
                           goal_q=model.rest_q_np + [0.05, 0.4, 0.0], weight=np.ones(model.particle_count))
        assert np.isfinite(out.grad_deltas).all()
        grads[dev] = out.grad_deltas
    np.testing.assert_allclose(grads["cuda:0"], grads["cpu"], rtol=1e-3, atol=1e-4)
