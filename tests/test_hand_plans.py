"""The hand-plan family of experiments/studies/hand_plans.py: its arcs, grid and refusals."""

import numpy as np
import pytest

from experiments.studies import hand_plans as hp


def test_an_arc_lands_beyond_its_goal_and_rises_by_its_lift():
    p0, p1 = np.array([-0.3, 0.005, 0.1]), np.array([0.3, 0.02, 0.1])
    moves = hp.arc(p0, p1, 8, lift=0.2, overshoot=0.03)
    way = p0 + np.cumsum(moves, axis=0)
    # lands 3 cm beyond the goal along the horizontal travel, at the goal's height
    np.testing.assert_allclose(way[-1], [0.33, 0.02, 0.1], atol=1e-12)
    # the midway point is the lift above the straight line
    mid = p0 + 0.5 * (np.array([0.33, 0.02, 0.1]) - p0)
    np.testing.assert_allclose(way[3], mid + [0.0, 0.2, 0.0], atol=1e-12)
    assert np.all(np.abs(moves[:, 0]) <= 0.08 + 1e-12)       # within one action's reach at 8 actions


@pytest.mark.parametrize("horizon", [15, 20, 10])
def test_the_grid_fills_the_horizon_with_every_carry(horizon):
    plans = hp.plan_grid(horizon)
    assert all(sum(p["split"]) == horizon and min(p["split"]) >= 1 for p in plans)
    assert all(len(p["split"]) == len(p["roles"]) == len(p["lifts"]) for p in plans)
    keys = {(p["roles"], p["split"], p["lifts"], p["overshoot"]) for p in plans}
    assert len(keys) == len(plans)
    if horizon == 15:
        assert len(plans) == 264


def test_the_roles_are_the_moved_edges_corners_and_middle():
    from kp_warp.tasks.goals import cloth_side_fold_goal

    dim = 10
    g = cloth_side_fold_goal(dim)
    roles = hp.role_particles(dim)
    moved = set(g.groups["a"].tolist())
    assert set(roles.values()) <= moved
    # the two corners and the middle of the left edge (column 0)
    assert [roles[k] for k in "ABM"] == [0, (dim - 1) * dim, (dim // 2) * dim]


def test_the_study_refuses_what_its_family_does_not_cover(capsys):
    assert hp.main(["task=rope_fold"]) == 2
    assert "side fold" in capsys.readouterr().err
    assert hp.main(["horizon=3"]) == 2
    assert "at least 4 actions" in capsys.readouterr().err
    assert hp.main(["orders=AB,XYZ"]) == 2
    assert "unknown pick order XYZ" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="candidates='all': expected one of roles, key"):
        hp.main(["candidates=all"])


def test_orders_keep_only_their_plans():
    plans = hp.plan_grid(15, ["AB", "MAB"])
    assert {"".join(p["roles"]) for p in plans} == {"AB", "MAB"}
    assert len(plans) == 48 + 48            # 4 splits x 3 first lifts x 2 later lifts x 2 overshoots, each


def test_the_study_runs_end_to_end_at_the_tiny_preset(tmp_path):
    """The whole study on the tiny cloth: the grid, one CEM iteration from its best plan,
    the replay whole (its cost must match the stepped one, or main returns 1), the report
    and a reference plan written where none was."""
    import json

    out, report = tmp_path / "ref", tmp_path / "r.json"
    assert hp.main(["preset=tiny", "refine_iterations=1", f"out={out}", f"report={report}"]) == 0
    r = json.loads(report.read_text())
    assert r["plans"] == 264 and r["cem_refined_cost_m"] <= r["best_hand_plan"]["cost_m"]
    assert abs(r["replayed_cost_m"] - r["cem_refined_cost_m"]) <= 1e-6
    index = json.loads((out / "reference_plans.json").read_text())
    assert index["cloth_side_fold"]["cost_m"] == pytest.approx(r["replayed_cost_m"])
    assert (out / "cloth_side_fold.png").exists() and (out / "cloth_side_fold.npz").exists()
