"""experiments.studies.mismatch: the one-at-a-time cells and their execution models, the
closed-loop verdict against hand-computed numbers, and the whole study at a tiny size
(resume, CSV, figure, table, report_only)."""

import csv
import json
import math

import pytest

from experiments.studies import mismatch as S


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_factor_overrides_name_the_execution_model():
    assert S.factor_overrides("stiffness", 2.0) == ["execute.stretch_scale=2.0", "execute.bend_scale=2.0"]
    assert S.factor_overrides("friction", 0.3) == ["++execute.solver.friction=0.3"]
    assert S.factor_overrides("mass", 0.7) == ["execute.mass_scale=0.7"]
    with pytest.raises(ValueError, match="stiffness values must be"):
        S.factor_overrides("stiffness", -1.0)
    with pytest.raises(ValueError, match="unknown factor"):
        S.factor_overrides("damping", 2.0)
    assert S.execution_name(None, None) == "nominal" and S.execution_name("mass", 1.5) == "mass1.5"


def test_factor_values_are_distinct_and_named_apart():
    assert S._values({"stiffness": "2,2.0,0.5"}, "stiffness") == [2.0, 0.5]
    with pytest.raises(ValueError, match="share the cell name"):
        S._values({"stiffness": "1,1.0000001"}, "stiffness")
    assert S._values({"mass": ""}, "mass") == []


def _fake(task, execution, arm, costs, successes):
    return [{"task": task, "execution": execution, "arm": arm, "factor": execution, "value": None,
             "final_cost": c, "success": str(s)} for c, s in zip(costs, successes)]


def test_compare_applies_the_issues_bar():
    """MPC pays with 30 points more folds, or with a cost 30% lower; 20 points and 10% do not."""
    rows = (_fake("t", "a", "open", [0.10, 0.10, 0.10, 0.10, 0.10], [False] * 5)
            + _fake("t", "a", "mpc", [0.10, 0.10, 0.10, 0.09, 0.11], [True, True, False, False, False]))
    c = S.compare(rows, "t", "a")
    assert c["points"] == pytest.approx(40.0) and c["change"] == pytest.approx(0.0, abs=1e-12) and c["pays"]
    rows = (_fake("t", "b", "open", [0.10, 0.11, 0.09, 0.10, 0.10], [False] * 5)
            + _fake("t", "b", "mpc", [0.07, 0.071, 0.069, 0.07, 0.07], [False] * 5))
    c = S.compare(rows, "t", "b")
    assert c["change"] == pytest.approx(-0.30) and c["p"] < 0.05 and c["pays"]
    rows = (_fake("t", "d", "open", [0.10, 0.20], [False] * 2) + _fake("t", "d", "mpc", [0.05, 0.16], [False] * 2))
    c = S.compare(rows, "t", "d")                            # 30% lower, but two noisy seeds: p = 0.7
    assert c["change"] == pytest.approx(-0.30) and c["p"] > 0.05 and not c["pays"]
    rows = (_fake("t", "stiffness2", "open", [0.0, 0.0], [True] * 2)
            + _fake("t", "stiffness2", "mpc", [0.01, 0.01], [True] * 2))
    c = S.compare(rows, "t", "stiffness2")                   # a zero open-loop mean: no change to read
    assert math.isnan(c["change"]) and not c["pays"]
    assert "| t | stiffness2 | 0.0000 (2/2) | 0.0100 (2/2) | +0 points | n/a |" in S.markdown_table(
        [{**r, "factor": "stiffness"} for r in rows])
    rows = (_fake("t", "c", "open", [0.10, 0.10, 0.10, 0.10, 0.10], [False] * 5)
            + _fake("t", "c", "mpc", [0.09, 0.09, 0.09, 0.09, 0.09], [True, False, False, False, False]))
    c = S.compare(rows, "t", "c")
    assert c["points"] == pytest.approx(20.0) and c["change"] == pytest.approx(-0.10) and not c["pays"]
    assert S.compare(rows, "t", "missing") is None


def test_tiny_study_runs_resumes_and_reports(tmp_path, monkeypatch, capsys):
    import experiments.run as R

    out = tmp_path / "study"
    args = ["preset=tiny", "seeds=1", "tasks=cloth_side_fold", "stiffness=2", "friction=0.3", "mass=", f"dir={out}",
            "workers=1", "task.settle_steps=5"]
    assert S.main(args) == 0
    text = capsys.readouterr().out
    assert "| cloth_side_fold | nominal |" in text and "| cloth_side_fold | stiffness2 |" in text
    assert "| cloth_side_fold | friction0.3 |" in text and "mass" not in text.split("closed loop pays |")[1]
    rows = _rows(out / "mismatch.csv")
    assert sorted((r["execution"], r["arm"]) for r in rows) == sorted(
        (e, a) for e in ("nominal", "stiffness2", "friction0.3") for a in ("open", "mpc"))
    for r in rows:
        assert math.isfinite(float(r["final_cost"])) and int(r["rollouts"]) == 8 * 2   # equal budgets
        settings = (r["factor"], r["value"], r["stretch_scale"], r["bend_scale"], r["mass_scale"], r["friction"])
        assert settings == {"nominal": ("nominal", "", "1.0", "1.0", "1.0", ""),
                            "stiffness2": ("stiffness", "2.0", "2.0", "2.0", "1.0", ""),
                            "friction0.3": ("friction", "0.3", "1.0", "1.0", "1.0", "0.3")}[r["execution"]]
    cell = json.loads((out / "cells" / "mismatch__cloth_side_fold__stiffness2__mpc__seed0.json").read_text())
    assert cell["results"]["mismatch"] is True and cell["results"]["mode"] == "mpc"
    assert (out / "figures" / "mismatch.png").stat().st_size > 0

    before = (out / "mismatch.csv").read_text()

    def ran_again(*a, **k):
        raise RuntimeError("a finished cell ran again")

    monkeypatch.setattr(R, "plan_run", ran_again)
    assert S.main(args + ["plot=false"]) == 0
    assert (out / "mismatch.csv").read_text() == before
    assert S.main(args + ["plot=false", "report_only=true", "stiffness=9"]) == 0   # reads the files, runs nothing
    assert sorted((out / "mismatch.csv").read_text().splitlines()) == sorted(before.splitlines())


def test_bad_options_fail_before_any_run(capsys):
    assert S.main(["tasks=cloth_knot"]) == 2
    assert "cloth_knot" in capsys.readouterr().err
    assert S.main(["mass=heavy"]) == 2
    assert "mass must be a comma list" in capsys.readouterr().err
    assert S.main(["friction=0"]) == 2
    assert "friction values must be" in capsys.readouterr().err
    assert S.main(["nominal=false", "stiffness=", "friction=", "mass="]) == 2
    assert "nothing to run" in capsys.readouterr().err
