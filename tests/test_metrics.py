"""The one cost module against hand-computed values and independent formulas."""

import numpy as np
import pytest

from kp_warp.geometry import cloth_rest_positions
from kp_warp.tasks import goals as G
from kp_warp.tasks.metrics import (
    UP,
    BipartiteDistance,
    DistanceTerms,
    EndpointLengthError,
    FoldDistance,
    MeanParticleDistance,
    finite_costs,
    layer_order_fraction,
)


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


def test_order_term_charges_the_wrong_side_only_between_moving_layers():
    q = np.zeros((2, 3, 3))
    q[:, 1] = [0.0, -0.01, 0.0]             # particle 1 lies 1 cm *below* 0 ...
    q[1, 1] = [0.0, 0.01, 0.0]              # ... and, in the second state, above it
    pair = [(np.array([1]), np.array([0]))]  # 1 should lie on 0
    moving = FoldDistance(pair, np.array([2]), np.zeros((1, 3)), order_weight=3.0, order_margin=0.005)
    # below by 1 cm: 3 x (0.005 + 0.01); above by 1 cm, past the 5 mm margin: no order cost
    np.testing.assert_allclose(moving(q), [0.01 + 3 * 0.015, 0.01], atol=1e-12)
    # within the margin (2 mm above) the hinge still charges the 3 mm missing
    q2 = q[1:].copy()
    q2[0, 1] = [0.0, 0.002, 0.0]
    np.testing.assert_allclose(moving(q2), [0.002 + 3 * 0.003], atol=1e-12)
    np.testing.assert_allclose(FoldDistance(pair, np.array([2]), np.zeros((1, 3)), order_weight=0.0)(q), [0.01, 0.01])
    # onto a fixed particle: no order term (the fixed term charges lifting it)
    onto_fixed = FoldDistance(pair, np.array([0]), np.zeros((1, 3)))
    np.testing.assert_allclose(onto_fixed(q), [0.01, 0.01 + 1.2 * 0.0], atol=1e-12)
    assert not onto_fixed.terms(3).is_order().any()


def test_distance_terms_against_a_direct_formula():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(3, 6, 3))
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    t = DistanceTerms(i=np.array([0, 1, 2, 3]), j=np.array([-1, 4, 5, 5]),
                      target=np.stack([rng.normal(size=3), np.zeros(3), n, -UP]),
                      length=np.array([0.1, 0.2, 0.3, 0.05]), weight=np.array([1.0, 2.0, 3.0, 4.0]))
    assert t.is_order().tolist() == [False, False, True, True]
    want = (1.0 * np.abs(np.linalg.norm(q[:, 0] - t.target[0], axis=1) - 0.1)
            + 2.0 * np.abs(np.linalg.norm(q[:, 1] - q[:, 4], axis=1) - 0.2)
            + 3.0 * np.maximum(0.3 - (q[:, 2] - q[:, 5]) @ n, 0.0)
            + 4.0 * np.maximum(0.05 + (q[:, 3, 1] - q[:, 5, 1]), 0.0))
    np.testing.assert_allclose(t.evaluate(q), want, rtol=1e-12)


def test_side_and_diagonal_keep_the_papers_unsigned_form():
    for fg in (G.cloth_side_fold_goal(12), G.cloth_diagonal_fold_goal(12)):
        assert not FoldDistance(fg.pairs, fg.fixed, np.zeros((len(fg.fixed), 3))).terms(144).is_order().any()


def _z_fold_costs(goals: dict, start: np.ndarray, dim: int) -> dict:
    """cost[(metric, goal)] of the reflective and underneath metrics on both goals."""
    fgs = {fg.name: fg for fg in G.cloth_subgoals("underneath", dim)}
    return {(m, g): FoldDistance(fgs[m].pairs, fgs[m].fixed, start[fgs[m].fixed])(goals[g])[0]
            for m in ("reflective", "underneath") for g in ("reflective", "underneath")}


def _assert_own_goal_best(cost: dict) -> None:
    # "clearly": the other three-layer goal costs at least 1.25x the metric's own goal
    for own, other in (("reflective", "underneath"), ("underneath", "reflective")):
        assert cost[own, own] * 1.25 < cost[own, other], cost


# below 40 x 40 the settled tuck is too thick for its width to hold (30 x 30: its own
# metric reads 0.09 m, the reflective goal 0.08 m)
@pytest.mark.parametrize("dim", [40, 60])
def test_each_three_layer_goal_scores_best_on_its_own_metric(dim):
    from kp_warp.tasks import make_task

    index_copy = {fg.name: fg.goal_q for fg in G.cloth_subgoals("underneath", dim)}
    _assert_own_goal_best(_z_fold_costs(index_copy, cloth_rest_positions(dim, dim), dim))
    task = make_task("cloth_underneath_fold", dim=dim)
    settled = {sg.name: sg.goal_q for sg in task.subgoals}
    cost = _z_fold_costs(settled, task.start_q, dim)
    _assert_own_goal_best(cost)
    # the planner's metric (the task's own) is this one
    for sg in task.subgoals[1:]:
        assert sg.make_metric(task.start_q)(settled[sg.name])[0] == pytest.approx(cost[sg.name, sg.name])


@pytest.mark.slow
def test_each_three_layer_goal_scores_best_on_its_own_metric_at_paper_size():
    from kp_warp.tasks import make_task

    task = make_task("cloth_underneath_fold")
    _assert_own_goal_best(_z_fold_costs({sg.name: sg.goal_q for sg in task.subgoals}, task.start_q, 100))


def test_nonfinite_costs_become_inf():
    c = finite_costs(np.array([1.0, np.nan, 2.0, np.inf]), np.array([True, True, False, True]))
    assert c[0] == 1.0 and np.all(np.isinf(c[1:]))
    with pytest.raises(ValueError, match="shape"):
        MeanParticleDistance(np.zeros((3, 3)))(np.zeros((2, 3, 2)))


def test_layer_order_fraction_counts_particles_a_margin_above_their_partner():
    # lower layer 0..3 flat at y = 0; upper 4..7 above them by 5, 2, 1.9 and -1 mm; particle 8
    # is its own partner (a hinge) and is left out
    q = np.zeros((9, 3))
    q[:4, 0] = q[4:8, 0] = [0.0, 0.1, 0.2, 0.3]
    q[4:8, 1] = [0.005, 0.002, 0.0019, -0.001]
    pairs = [(np.array([4, 5, 6, 7, 8]), np.array([0, 1, 2, 3, 8]))]
    assert layer_order_fraction(q, pairs) == pytest.approx(0.5)
    assert layer_order_fraction(q, pairs, margin=0.0) == pytest.approx(0.75)
    # batch form; the worst of two pairs
    second = (np.array([4]), np.array([7]))
    np.testing.assert_allclose(layer_order_fraction(np.stack([q, q]), pairs + [second]), [0.5, 0.5])
    shifted = q.copy()
    shifted[7, 1] = 0.004
    assert layer_order_fraction(shifted, [second]) == 0.0


def test_layer_order_fraction_nearest_partner_is_what_lies_beneath():
    # the upper layer slid one cell along x: by index it reads against the wrong particles
    q = np.zeros((8, 3))
    q[:4, 0] = [0.0, 0.1, 0.2, 0.3]
    q[:4, 1] = [0.0, 0.0, 0.0, 0.01]           # the lower layer's last particle is raised
    q[4:, 0] = q[:4, 0] + 0.1
    q[4:, 1] = 0.005
    pairs = [(np.arange(4, 8), np.arange(4))]
    # by index particle 7 (over x 0.4, nothing beneath) is checked against the raised particle 3;
    # nearest: particles 6 and 7 both lie over 3
    assert layer_order_fraction(q, pairs) == pytest.approx(0.75)
    assert layer_order_fraction(q, pairs, partner="nearest") == pytest.approx(0.5)
    with pytest.raises(ValueError):
        layer_order_fraction(q, pairs, partner="closest")
