"""Index-copy goals of the six tasks (docs/paper.md, "The six tasks")."""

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


def _flip_over_middle(q: np.ndarray, n: int, spacing: float) -> np.ndarray:
    """Positions rotated 180 degrees about the crease between columns h-1 and h (the line
    x = x_h - spacing / 2 at the cloth's height), the way a stack folded over it lands."""
    from kp_warp.geometry import CLOTH_HEIGHT

    rest = cloth_rest_positions(n, n, spacing)
    x0 = rest[n // 2, 0] - spacing / 2
    out = q.copy()
    out[:, 0] = 2 * x0 - q[:, 0]
    out[:, 1] = 2 * CLOTH_HEIGHT - q[:, 1]
    return out


@pytest.mark.parametrize("n", [20, 22])
def test_tuck_chain_flips_the_quarter_fold_into_the_underneath_goal(n):
    """The tuck chain's quarter fold puts a on b, one layer up, and everything else stays;
    flipping its b-and-a stack over the middle crease (a rotation, computed here, not by the
    goal code) lands b and a where the underneath goal has them, with a under b."""
    from kp_warp.geometry import CLOTH_SPACING
    from kp_warp.tasks.goals import cloth_quarter_fold_goal

    quarter, under = cloth_quarter_fold_goal(n), cloth_underneath_fold_goal(n)
    rest = cloth_rest_positions(n, n)
    a, b = under.groups["a"], under.groups["b"]
    assert np.array_equal(quarter.groups["a"], a)
    assert np.allclose(quarter.goal_q[a, 1], CLOTH_HEIGHT + 0.05)
    (upper, lower), = quarter.pairs
    assert np.allclose(quarter.goal_q[upper][:, [0, 2]], rest[lower][:, [0, 2]]) and np.all(np.isin(lower, b))
    assert np.allclose(quarter.goal_q[quarter.fixed], rest[quarter.fixed])
    flipped = _flip_over_middle(quarter.goal_q, n, CLOTH_SPACING)
    # in the plane, the flipped stack lies where the underneath goal puts b and a
    assert np.allclose(flipped[b][:, [0, 2]], under.goal_q[b][:, [0, 2]])
    assert np.allclose(flipped[a][:, [0, 2]], under.goal_q[a][:, [0, 2]])
    # and the order reverses: a, above b before the flip, is under it after
    assert quarter.goal_q[a, 1].min() > quarter.goal_q[b, 1].max()
    assert under.goal_q[a, 1].max() < under.goal_q[b, 1].min()


def test_chains_name_their_goals_and_refuse_what_they_do_not_cover():
    assert [s.name for s in cloth_subgoals("underneath", 12, chain="tuck")] == ["quarter", "underneath"]
    assert [s.name for s in cloth_subgoals("underneath", 12, chain="paper")] == ["side", "reflective", "underneath"]
    with pytest.raises(ValueError, match="applies to the underneath fold only"):
        cloth_subgoals("side", 12, chain="tuck")
    with pytest.raises(ValueError, match="unknown chain"):
        cloth_subgoals("underneath", 12, chain="zigzag")


def test_make_task_takes_the_chain_and_the_rope_refuses_it():
    from kp_warp.tasks import make_task

    t = make_task("cloth_underneath_fold", dim=12, settle_steps=5, chain="tuck")
    assert [s.name for s in t.subgoals] == ["quarter", "underneath"] and t.info["chain"] == "tuck"
    assert t.info["build"]["chain"] == "tuck"                     # a coarse twin keeps it
    with pytest.raises(ValueError, match="cloth option"):
        make_task("rope_fold", chain="tuck")
