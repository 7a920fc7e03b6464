"""Rope simplification (paper Sec. III-B) against known answers and random-start SLSQP."""

import numpy as np
import pytest
from scipy.optimize import minimize

from kp_warp.geometry import rope_rest_positions
from kp_warp.simplify import reduce_action_space
from kp_warp.simplify.rope import RopeFitter, rope_error, sample_polyline
from kp_warp.tasks.goals import rope_crumpled_start, rope_fold_goal, rope_straight_goal


def _polyline_rope(corners_xz, n=41):
    """A rope of n particles evenly spaced by arc length along a polyline in x-z."""
    pts = np.array(corners_xz, dtype=float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    t = np.linspace(0, s[-1], n)
    q = np.zeros((n, 3))
    q[:, 0] = np.interp(t, s, pts[:, 0])
    q[:, 2] = np.interp(t, s, pts[:, 1])
    q[:, 1] = 0.0125
    return q, np.searchsorted(t, s - 1e-12)


def test_straight_rope_gives_its_two_ends():
    res = reduce_action_space(rope_rest_positions(41), rope_straight_goal())
    assert res.kind == "rope"
    assert res.key_particles.tolist() == [0, 40]
    assert res.n_elements == 2
    assert res.error_history[0] < 1e-9


@pytest.mark.parametrize("corner_idx", [[0, 20, 40], [0, 10, 30, 40], [0, 8, 20, 28, 40]])
def test_polyline_with_k_corners_gives_those_corners(corner_idx):
    rng = np.random.default_rng(len(corner_idx))
    # Corner particles on a 41-particle rope at spacing 0.0125: random turns of 60-120 deg.
    heading, p = 0.0, np.zeros(2)
    pts = [p.copy()]
    for a, b in zip(corner_idx[:-1], corner_idx[1:]):
        p = p + (b - a) * 0.0125 * np.array([np.cos(heading), np.sin(heading)])
        pts.append(p.copy())
        heading += rng.choice([-1, 1]) * rng.uniform(np.pi / 3, 2 * np.pi / 3)
    goal, found = _polyline_rope(pts)
    assert found.tolist() == corner_idx
    res = reduce_action_space(rope_rest_positions(41), goal)
    assert res.key_particles.tolist() == corner_idx
    assert res.n_elements == len(corner_idx)


def test_rope_fold_goal_gives_four_corners():
    res = reduce_action_space(rope_rest_positions(41), rope_fold_goal())
    assert res.n_elements == 4
    expected = np.array([0, 16, 24, 40])
    assert len(res.key_particles) == 4
    assert np.all(np.abs(res.key_particles - expected) <= 1)
    # The error curve falls monotonically to below the threshold at N_S = 4.
    assert np.all(np.diff(res.error_history) < 0)
    assert res.error_history[-1] <= res.threshold < res.error_history[-2]


def _slsqp_best(goal, n_corners, starts, rng, n_samples=40):
    """The authors' method: SLSQP over corner positions on the literal Eq. 3, random starts."""
    target = sample_polyline(goal, n_samples)

    def f(x):
        return rope_error(goal, x.reshape(n_corners, 3), n_samples)

    best = np.inf
    for _ in range(starts):
        idx = np.sort(rng.choice(np.arange(1, len(goal) - 1), n_corners - 2, replace=False))
        x0 = goal[np.concatenate([[0], idx, [len(goal) - 1]])] + rng.normal(0, 0.01, (n_corners, 3))
        r = minimize(f, x0.ravel(), method="SLSQP", options={"maxiter": 100, "ftol": 1e-9})
        best = min(best, float(r.fun))
    assert np.isfinite(best) and target.shape == (n_samples, 3)
    return best


@pytest.mark.parametrize("seed", [
    1,
    # Known gap, kept visible: at N_S = 5 random-start SLSQP on the literal Eq. 3 finds a
    # basin (breakpoints ~13, 20, 28, free end corners) that neither DP surrogate ranks
    # first: ours 0.00744 m vs 0.00710 m.
    pytest.param(4, marks=pytest.mark.xfail(strict=True, reason="DP surrogate misses a literal-Eq.3 basin at N_S=5")),
])
def test_dp_qp_beats_random_start_slsqp_for_every_ns(seed):
    goal = rope_crumpled_start(41, seed=seed)
    fitter = RopeFitter(goal)
    rng = np.random.default_rng(seed)
    for n_s in range(2, 7):
        ours = fitter.polish(fitter.fit(n_s)).error
        ref = _slsqp_best(goal, n_s, starts=6, rng=rng)
        # ours must not be worse than the best SLSQP run (1e-6 m for solver tolerance)
        assert ours <= ref + 1e-6, (n_s, ours, ref)


def test_fit_error_is_eq3_of_returned_corners():
    goal = rope_crumpled_start(41, seed=3)
    fit = RopeFitter(goal).fit(5)
    assert fit.corner_idx[0] == 0 and fit.corner_idx[-1] == 40
    assert np.isclose(fit.error, rope_error(goal, fit.corners_q))
    # Ground constraint of the QP.
    assert np.all(fit.corners_q[:, 1] >= -1e-9)
