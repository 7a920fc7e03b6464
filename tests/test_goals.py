"""Index-copy goals of the six tasks (REFERENCE.md)."""

import numpy as np
import pytest

from kp_warp.geometry import CLOTH_HEIGHT, ROPE_SPACING, cloth_rest_positions
from kp_warp.tasks.goals import (
    CLOTH_GOALS,
    cloth_diagonal_fold_goal,
    cloth_reflective_fold_goal,
    cloth_side_fold_goal,
    cloth_subgoals,
    cloth_underneath_fold_goal,
    rope_crumpled_start,
    rope_fold_goal,
    rope_straight_goal,
)


def test_rope_goals():
    s = rope_straight_goal()
    assert s.shape == (41, 3)
    assert np.isclose(np.linalg.norm(s[0] - s[-1]), 0.5)
    c = rope_crumpled_start(41, seed=0)
    assert np.allclose(np.linalg.norm(np.diff(c, axis=0), axis=1), ROPE_SPACING)
    assert abs(np.linalg.norm(c[0] - c[-1]) - 0.22) < 1e-3
    assert np.allclose(c[:, 1], ROPE_SPACING)
    assert not np.allclose(c, rope_crumpled_start(41, seed=1))


def test_rope_fold_corners_and_crossing():
    f = rope_fold_goal()
    s3 = np.sqrt(3)
    assert np.allclose(f[[0, 16, 24, 40]][:, [0, 2]], np.array([[-3, 0], [3, 6 * s3], [-3, 6 * s3], [3, 0]]) / 60)
    # Particles 8 and 32 meet in x-z; the later one is lifted.
    assert np.allclose(f[8, [0, 2]], f[32, [0, 2]])
    assert f[32, 1] > f[8, 1] + 0.005
    assert np.allclose(np.linalg.norm(np.diff(f[:, [0, 2]], axis=0), axis=1), ROPE_SPACING)


@pytest.mark.parametrize("dim", [20, 21])
def test_side_fold(dim):
    g = cloth_side_fold_goal(dim)
    rest = cloth_rest_positions(dim, dim)
    moved, target = g.pairs[0]
    assert np.allclose(g.goal_q[moved][:, [0, 2]], rest[target][:, [0, 2]])
    assert np.allclose(g.goal_q[moved][:, 1], CLOTH_HEIGHT + 0.05)
    assert np.allclose(g.goal_q[g.fixed], rest[g.fixed])
    h = dim // 2
    assert (target % dim).min() >= h and set(moved % dim) == set(range(h))


def test_diagonal_fold():
    n = 20
    g = cloth_diagonal_fold_goal(n)
    rest = cloth_rest_positions(n, n)
    r, c = g.groups["a"] // n, g.groups["a"] % n
    assert np.all(r + c <= n - 1)
    moved, target = g.pairs[0]
    assert np.allclose(g.goal_q[moved][:, [0, 2]], rest[target][:, [0, 2]])
    crease = r + c == n - 1
    assert np.allclose(g.goal_q[moved[~crease], 1], CLOTH_HEIGHT + 0.05)
    assert np.allclose(g.goal_q[moved[crease]], rest[moved[crease]])


@pytest.mark.parametrize("fn,layers", [(cloth_reflective_fold_goal, ("c", "b", "a")), (cloth_underneath_fold_goal, ("c", "a", "b"))])
@pytest.mark.parametrize("n", [20, 22])  # h = n // 2 even and odd
def test_z_folds_layer_order(fn, layers, n):
    g = fn(n)
    rest = cloth_rest_positions(n, n)
    h, q = n // 2, n // 4
    y = {k: g.goal_q[g.groups[k], 1] for k in "abc"}
    for level, name in enumerate(layers):
        assert np.allclose(y[name], CLOTH_HEIGHT + 0.05 * level)
    # All three layers lie over b's footprint, columns h..2h-1-q: the inner-right quarter
    # h..h+q-1 when h is even, one column more when it is odd.
    x_lo, x_hi = rest[h, 0], rest[2 * h - 1 - q, 0]
    for k in "abc":
        x = g.goal_q[g.groups[k], 0]
        assert x.min() >= x_lo - 1e-12 and x.max() <= x_hi + 1e-12
    # Pairs (upper, lower): every upper particle lies over its lower one.
    for upper, lower in g.pairs:
        assert np.allclose(g.goal_q[upper][:, [0, 2]], g.goal_q[lower][:, [0, 2]])
        assert np.all(g.goal_q[upper, 1] - g.goal_q[lower, 1] > 0.05 - 1e-12)
    assert np.allclose(g.goal_q[g.fixed], rest[g.fixed])


def test_subgoal_chains():
    assert [s.name for s in cloth_subgoals("underneath", 12)] == ["side", "reflective", "underneath"]
    assert [s.name for s in cloth_subgoals("reflective", 12)] == ["side", "reflective"]
    assert [s.name for s in cloth_subgoals("diagonal", 12)] == ["diagonal"]
    with pytest.raises(ValueError, match="unknown cloth task"):
        cloth_subgoals("twist", 12)
    assert set(CLOTH_GOALS) == {"diagonal", "side", "reflective", "underneath"}
