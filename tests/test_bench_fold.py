"""experiments.bench.fold (time to fold) at a tiny size: each run stops at the
first CEM iteration that reaches the stop cost, its folds are judged on the executed
cloth, and a rerun reuses the measured runs."""

import json

import pytest

from experiments.bench import fold as F


def test_settings_overrides_and_refusals():
    assert F.setting_overrides("own40", "cloth_side_fold") == ["task.dim=40"]
    assert F.setting_overrides("own_paper", "cloth_diagonal_fold") == ["task.dim=90"]
    assert F.setting_overrides("own_paper", "cloth_side_fold") == ["task.dim=100"]
    assert F.setting_overrides("coarse15_40", "cloth_side_fold") == [
        "task.dim=40", "planner.model=coarse", "planner.coarse_dim=15"]
    assert F.setting_overrides("coarse10_paper", "cloth_diagonal_fold")[0] == "task.dim=90"
    assert F.setting_overrides("coarse10_paper", "cloth_side_fold")[0] == "task.dim=100"
    with pytest.raises(ValueError, match="unknown setting"):
        F.setting_overrides("coarse15_60", "cloth_side_fold")
    assert F.SIDES_M["cloth_diagonal_fold"] == pytest.approx(0.55625)
    assert F.main(["settings=own41"]) == 2


def test_time_to_fold_runs_stop_and_resume(tmp_path, capsys):
    tiny = ["task.dim=10", "planner.budget.cloth.population=6", "planner.budget.cloth.elites=2",
            "planner.cem.iterations=3"]
    # a stop every plan reaches: the preset's warm start (the scripted plan) reaches it, so
    # it is the plan after its one rollout, and no population is drawn
    argv = [f"dir={tmp_path}", "seeds=1", "settings=own40", *tiny, "planner.cem.stop_cost=10"]
    assert F.main(argv) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    run = out["runs"][0]
    assert out["bench"] == "fold" and run["iterations_run"] == 1 and run["rollouts"] == 1
    assert run["particles"] == 100 and run["wall_s"] > 0
    # a 10 x 10 cloth planned for one iteration does not fold: the run says so
    assert run["folded"] is False and out["summary"][0]["time_to_fold_s"] is None
    bench = tmp_path / "own40" / "cloth_diagonal_fold" / "seed0" / "bench.json"
    assert json.loads(bench.read_text()) == run
    # the rerun reads the measured run back instead of running it again
    assert F.main(argv) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["runs"][0]
    assert again == run
    assert out["overrides"] == argv[3:] and run["overrides"] == argv[3:] and run["material"] == "jacobi"
    # a run measured with other overrides is not reused: it runs again, and its record says so
    other = argv[:-1] + ["planner.cem.stop_cost=20"]
    assert F.main(other) == 0
    fresh = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["runs"][0]
    assert fresh["overrides"] == other[3:] and fresh["wall_s"] != run["wall_s"]
    assert json.loads(bench.read_text()) == fresh
