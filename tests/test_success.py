"""The success measure: a fold counts only with its cost at most 5% of the side and
its layers in order."""

import numpy as np
import pytest

from kp_warp.tasks.metrics import FoldDistance, final_layer_order, fold_success


def _two_layer(gap):
    """Particles 0-3 folded over 4-7: the upper layer ``gap`` metres above the lower one."""
    lower = np.stack([np.arange(4) * 0.01, np.full(4, 0.005), np.zeros(4)], axis=1)
    upper = lower + np.array([0.0, gap, 0.0])
    return np.concatenate([upper, lower]), FoldDistance([(np.arange(4), np.arange(4, 8))], np.arange(4, 8),
                                                         lower.copy())


def test_success_needs_both_the_cost_and_the_layer_order():
    assert fold_success(0.02, 0.5, 1.0)
    assert not fold_success(0.026, 0.5, 1.0)          # 5.2% of the side
    assert not fold_success(0.02, 0.5, 0.85)           # a flap partly through the cloth
    assert fold_success(0.02, 0.5, None)               # a rope has no layers
    assert not fold_success(float("nan"), 0.5, 1.0)


def test_final_layer_order_reads_the_metric_pairs():
    q, metric = _two_layer(0.008)
    assert final_layer_order(metric, q) == 1.0
    q, metric = _two_layer(0.0)                        # in the lower layer's plane
    assert final_layer_order(metric, q) == 0.0
    q[0, 1] += 0.004                                   # one of four lifted 4 mm above it
    assert final_layer_order(metric, q) == 0.25
    assert final_layer_order(object(), q) is None      # a metric without pairs


def test_results_success_table_counts_layer_order():
    from experiments.make_results import success

    row = dict(task="cloth_side_fold", planner="cem_simple", object_size_m="0.6")
    rows = [dict(row, final_cost="0.02", layer_order="0.95"), dict(row, final_cost="0.02", layer_order="0.5"),
            dict(row, final_cost="0.05", layer_order="1.0"), dict(row, final_cost="0.01", layer_order="")]
    wins, n, pct = success(rows, "cloth_side_fold", "cem_simple")
    # the second has its flap through the cloth, the third is 8.3% of the side; an old row
    # without a layer order is judged on its cost
    assert (wins, n) == (2, 4)
    assert pct == pytest.approx(np.mean([0.02, 0.02, 0.05, 0.01]) / 0.6 * 100)


def test_rollouts_to_fold_table_and_column():
    """The sweep table's rollouts_to_fold: the first crossing of 5% of the size
    in the last subgoal's best-cost history, earlier subgoals' rollouts counted; and the
    RESULTS.md table's median over the seeds that got there."""
    from experiments.aggregate import _fold_at
    from experiments.make_results import rollouts_to_fold_section

    sub = {"rollouts": 300, "cost_history": [0.3, 0.02, 0.01], "rollout_history": [100, 200, 300]}
    res = {"planner": "cem_simple", "object_size_m": 0.5, "population": 100, "subgoals": [{"rollouts": 300}, sub]}
    assert _fold_at(res) == 300 + 200                       # 0.02 m is 4% of 0.5 m
    assert _fold_at({**res, "planner": "scripted"}) is None
    assert _fold_at({**res, "subgoals": [dict(sub, cost_history=[0.3, 0.03, 0.026])]}) is None
    row = dict(task="cloth_diagonal_fold", planner="cem_simple", rollouts="1001")
    rows = [dict(row, rollouts_to_fold="600"), dict(row, rollouts_to_fold="800"), dict(row, rollouts_to_fold=""),
            dict(row, planner="scripted", rollouts="2", rollouts_to_fold="")]
    table = "\n".join(rollouts_to_fold_section(rows))
    assert "| cloth_diagonal_fold | 700 (2/3; of 1001) |" in table
    assert "Scripted" not in table and rollouts_to_fold_section([{k: v for k, v in rows[0].items()
                                                                  if k != "rollouts_to_fold"}]) == []


def test_results_reachable_bound_table(tmp_path):
    """RESULTS.md's reachable-bound table: each task's reference plan beside each planner's
    best and mean final cost as multiples of it; nothing without a reference file."""
    import json

    from experiments.make_results import reference_section

    row = dict(task="cloth_side_fold", object_size_m="0.6")
    rows = [dict(row, planner="cem_simple", final_cost="0.03"), dict(row, planner="cem_simple", final_cost="0.05"),
            dict(row, planner="scripted", final_cost="0.1"), dict(row, task="rope_fold", planner="scripted",
                                                                final_cost="0.01")]
    assert reference_section(rows, tmp_path, tmp_path) == []
    (tmp_path / "reference").mkdir()
    (tmp_path / "reference" / "reference_plans.json").write_text(json.dumps({"cloth_side_fold": {
        "cost_m": 0.02, "fraction_of_side": 0.02 / 0.6, "layer_order": 1.0, "planner": "hand plans + cem_simple",
        "rollouts": 764, "horizon": 15}}))
    table = "\n".join(reference_section(rows, tmp_path, tmp_path))
    assert ("| cloth_side_fold | 0.0200 | 3.33% | 1 | hand plans + cem_simple, 764 rollouts | best 1.5x, mean 2x | "
            "best 5x, mean 5x |") in table
    assert "rope_fold" not in table


def test_reachable_bound_table_shows_each_goals_own_score(tmp_path):
    """With goal_costs.json the table gains the settled goal's own cost, and a task that has
    one but no reference plan gets a row that says so."""
    import json

    from experiments.make_results import reference_section

    rows = [dict(task=t, object_size_m="0.6", planner="cem_simple", final_cost="0.03")
            for t in ("cloth_side_fold", "cloth_underneath_fold")]
    (tmp_path / "reference").mkdir()
    (tmp_path / "reference" / "reference_plans.json").write_text(json.dumps({"cloth_side_fold": {
        "cost_m": 0.02, "fraction_of_side": 0.02 / 0.6, "layer_order": 1.0, "planner": "hand", "horizon": 15},
        "cloth_reflective_fold": {"cost_m": 0.04, "fraction_of_side": 0.04 / 0.6, "layer_order": 1.0,
                                  "planner": "cem_simple", "rollouts": 2000, "chain": "tuck"}}))
    rows.append(dict(task="cloth_reflective_fold", object_size_m="0.6", planner="cem_simple", final_cost="0.08"))
    (tmp_path / "reference" / "goal_costs.json").write_text(json.dumps({
        "cloth_side_fold": {"cost_m": 0.0131, "fraction_of_size": 0.0212},
        "cloth_underneath_fold": {"cost_m": 0.0278, "fraction_of_size": 0.0449}}))
    table = "\n".join(reference_section(rows, tmp_path, tmp_path))
    assert "| cloth_side_fold | 0.0200 | 3.33% | 1 | hand | 0.0131 m (2.12%) | best 1.5x, mean 1.5x |" in table
    assert "| cloth_underneath_fold | – | – | – | no plan yet | 0.0278 m (4.49%) | – |" in table
    assert "goal_costs.json" in table
    assert "| cloth_reflective_fold | 0.0400 | 6.67% | 1 | cem_simple, 2000 rollouts, `task.chain=tuck` | – | best 2x, mean 2x |" in table


def test_goal_cost_is_about_one_contact_distance_per_layer_pair():
    """A settled three-layer goal's own cost is its two pairs' distances: each about one
    contact distance, the gap its layers were stacked and settled at (measured 2.26 x the
    distance on the tiny 12 x 12 cloth), so it lies between 1.8 and 2.6 contact distances,
    with every pair in order."""
    from experiments.studies.goal_costs import goal_cost
    from kp_warp.tasks import make_task

    task = make_task("cloth_reflective_fold", dim=12, settle_steps=20)
    r = goal_cost(task)
    d = task.solver.collision_distance
    assert 1.8 * d <= r["cost_m"] <= 2.6 * d, (r["cost_m"], d)
    assert r["fraction_of_size"] == r["cost_m"] / task.object_size_m
    assert r["layer_order"] == 1.0 and r["particles"] == 144
