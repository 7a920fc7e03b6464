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


def _hanging(q: np.ndarray) -> np.ndarray:
    """The cloth turned 90 degrees about z (x becomes height), column 0 on top: a rigid
    turn, so the springs stay at rest."""
    c = q.mean(axis=0)
    out = q.copy()
    out[:, 0] = c[0]
    out[:, 1] = c[1] - (q[:, 0] - c[0])
    return out


def cases():
    rope, rcfg = build_rope(11), rope_solver_config(tethers=False)
    # 2 substeps, as in test_sim_grad: where the finite-difference reference is accurate
    cloth, ccfg = build_cloth(6, 6), cloth_solver_config(tethers=False, substeps=2)
    lift = np.array([0.0, 0.5, 0.0])          # in the air: no ground kink inside the differences
    fold = G.cloth_side_fold_goal(6)
    hang = _hanging(cloth.rest_q_np) + lift
    col = np.arange(36) % 6
    # Order terms (column 5 should lie on column 0, which is 3 cm above it): active, and
    # far from the hinge's kink and from the distance's curvature at small separations.
    order = FoldDistance([(np.flatnonzero(col == 5), np.flatnonzero(col == 0))], np.flatnonzero(col == 3),
                         hang[col == 3])
    return {
        "rope_index": (rope, rcfg, MeanParticleDistance(G.rope_fold_goal(11) + lift), rope.rest_q_np + lift),
        "rope_endpoint": (rope, rcfg, EndpointLengthError(0.05), rope.rest_q_np + lift),   # far from |.|'s kink
        "cloth_fold": (cloth, ccfg, FoldDistance(fold.pairs, fold.fixed, cloth.rest_q_np[fold.fixed] + lift),
                       cloth.rest_q_np + lift),
        "cloth_order": (cloth, ccfg, order, hang),
    }


@pytest.mark.parametrize("name", ["rope_index", "rope_endpoint", "cloth_fold", "cloth_order"])
def test_task_cost_gradient_matches_finite_differences(name):
    model, cfg, metric, start = cases()[name]
    terms = metric.terms(model.particle_count)
    start = start.astype(np.float32)
    pick = np.array([[0, 0, 5], [3, -1, 2]], np.int32)
    deltas = np.random.default_rng(1).uniform(-0.01, 0.01, (2, 3, 3)).astype(np.float32)

    def run(d):
        return rollout_grad(model, cfg, start, pick, wp.array(d, dtype=wp.vec3, requires_grad=True), 2, terms=terms)

    out = run(deltas)
    # the taped loss is the metric itself (NumPy) on the taped rollout's final state
    np.testing.assert_allclose(out.loss, metric(out.final_q), rtol=1e-5, atol=1e-7)
    order = terms.is_order()
    if np.any(order):
        # the order terms are active, and clear of their kink by more than the differences' step
        sep = np.einsum("bkx,kx->bk", out.final_q[:, terms.i[order]] - out.final_q[:, terms.j[order]], terms.target[order])
        assert np.all(sep < -0.005), sep
    for b, t, k in np.ndindex(deltas.shape):
        fd = richardson(lambda d: run(d).loss[b], (b, t, k), deltas)
        assert abs(out.grad_deltas[b, t, k] - fd) <= RTOL * abs(fd) + ATOL, (b, t, k, out.grad_deltas[b, t, k], fd)
