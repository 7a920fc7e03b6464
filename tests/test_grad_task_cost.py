"""The gradient cem_grad follows: d(task cost)/d(deltas) through a taped rollout, built from
the task metrics' own distance terms, against central finite differences element by element."""

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.grad import rollout_grad
from kp_warp.sim.model import build_cloth, build_rope
from kp_warp.sim.solver import cloth_solver_config, rope_solver_config
from kp_warp.tasks import goals as G
from kp_warp.tasks.metrics import EndpointLengthError, FoldDistance, MeanParticleDistance

from test_sim_grad import ATOL, RTOL, richardson  # the same finite-difference reference

wp.config.quiet = True


def cases():
    rope, rcfg = build_rope(11), rope_solver_config(tethers=False)
    # 2 substeps, as in test_sim_grad: where the finite-difference reference is accurate
    cloth, ccfg = build_cloth(6, 6), cloth_solver_config(tethers=False, substeps=2)
    lift = np.array([0.0, 0.5, 0.0])          # in the air: no ground kink inside the differences
    fold = G.cloth_side_fold_goal(6)
    return {
        "rope_index": (rope, rcfg, MeanParticleDistance(G.rope_fold_goal(11) + lift)),
        "rope_endpoint": (rope, rcfg, EndpointLengthError(0.05)),   # far from |.|'s kink
        "cloth_fold": (cloth, ccfg, FoldDistance(fold.pairs, fold.fixed, cloth.rest_q_np[fold.fixed] + lift)),
    }


@pytest.mark.parametrize("name", ["rope_index", "rope_endpoint", "cloth_fold"])
def test_task_cost_gradient_matches_finite_differences(name):
    model, cfg, metric = cases()[name]
    terms = metric.terms(model.particle_count)
    start = (model.rest_q_np + [0.0, 0.5, 0.0]).astype(np.float32)
    pick = np.array([[0, 0, 5], [3, -1, 2]], np.int32)
    deltas = np.random.default_rng(1).uniform(-0.01, 0.01, (2, 3, 3)).astype(np.float32)

    def run(d):
        return rollout_grad(model, cfg, start, pick, wp.array(d, dtype=wp.vec3, requires_grad=True), 2, terms=terms)

    out = run(deltas)
    # the taped loss is the metric itself (NumPy) on the taped rollout's final state
    np.testing.assert_allclose(out.loss, metric(out.final_q), rtol=1e-5, atol=1e-7)
    for b, t, k in np.ndindex(deltas.shape):
        fd = richardson(lambda d: run(d).loss[b], (b, t, k), deltas)
        assert abs(out.grad_deltas[b, t, k] - fd) <= RTOL * abs(fd) + ATOL, (b, t, k, out.grad_deltas[b, t, k], fd)
