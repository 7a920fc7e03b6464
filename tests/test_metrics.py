"""The one cost module against hand-computed values and independent formulas."""

import numpy as np
import pytest

from kp_warp.tasks.metrics import BipartiteDistance, EndpointLengthError, FoldDistance, MeanParticleDistance, finite_costs


def test_endpoint_length_error_straight_and_bent():
    q = np.zeros((2, 3, 3))
    q[0, :, 0] = [0.0, 0.25, 0.5]          # straight, 0.5 m end to end
    q[1, :, 0] = [0.0, 0.3, 0.0]           # folded back: ends coincide
    err = EndpointLengthError(0.5)(q)
    assert err[0] == pytest.approx(0.0, abs=1e-12)
    assert err[1] == pytest.approx(0.5)


def test_mean_particle_distance_by_index():
    goal = np.random.default_rng(0).normal(size=(5, 3))
    shift = np.array([0.03, -0.04, 0.0])    # |shift| = 0.05
    q = np.stack([goal, goal + shift])
    d = MeanParticleDistance(goal)(q)
    np.testing.assert_allclose(d, [0.0, 0.05], atol=1e-12)


def test_bipartite_distance_ignores_order_but_index_distance_does_not():
    rng = np.random.default_rng(1)
    goal = rng.normal(size=(8, 3))
    perm = goal[rng.permutation(8)]
    assert BipartiteDistance(goal)(perm)[0] == pytest.approx(0.0, abs=1e-12)
    assert MeanParticleDistance(goal)(perm)[0] > 0.1
    # and it never exceeds the by-index distance (the identity is one matching)
    q = goal + rng.normal(scale=0.05, size=goal.shape)
    assert BipartiteDistance(goal)(q)[0] <= MeanParticleDistance(goal)(q)[0] + 1e-12


def test_fold_distance_terms():
    q = np.zeros((1, 4, 3))
    q[0, 0] = [0.0, 0.0, 0.0]
    q[0, 1] = [0.0, 0.3, 0.4]               # 0.5 from particle 0
    q[0, 2] = [1.0, 0.0, 0.0]
    q[0, 3] = [2.0, 0.0, 0.0]
    start = np.array([[1.0, 0.0, 0.1], [2.0, 0.0, 0.0]])   # particle 2 moved 0.1, 3 not
    m = FoldDistance([(np.array([1]), np.array([0]))], np.array([2, 3]), start, fixed_weight=1.2)
    assert m(q)[0] == pytest.approx(0.5 + 1.2 * 0.05)


def test_nonfinite_costs_become_inf():
    c = finite_costs(np.array([1.0, np.nan, 2.0, np.inf]), np.array([True, True, False, True]))
    assert c[0] == 1.0 and np.all(np.isinf(c[1:]))
    with pytest.raises(ValueError, match="shape"):
        MeanParticleDistance(np.zeros((3, 3)))(np.zeros((2, 3, 2)))
