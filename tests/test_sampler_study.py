"""experiments.studies.sampler: rollouts to fold from a known history, and a tiny study
that writes its CSV, figure and table and resumes without rerunning."""

import csv

import numpy as np
import pytest

from experiments.studies import sampler as S


def _results(costs, size=0.5, population=10, before=0):
    subs = [{"rollouts": before, "cost_history": [1.0], "rollout_history": [before]}] if before else []
    hist = list(np.cumsum([population] * len(costs)))
    subs.append({"rollouts": hist[-1], "cost_history": list(costs), "rollout_history": hist})
    return {"subgoals": subs, "population": population, "object_size_m": size}


def test_rollouts_to_fold_is_the_first_crossing_of_five_percent():
    # 5% of 0.5 m is 0.025 m: crossed at the third iteration, 30 rollouts in
    assert S.rollouts_to_fold(_results([0.2, 0.03, 0.025, 0.01])) == 30
    assert S.rollouts_to_fold(_results([0.2, 0.03, 0.026])) is None
    # earlier subgoals' rollouts count
    assert S.rollouts_to_fold(_results([0.2, 0.01], before=500)) == 520


def test_tiny_study_writes_csv_and_resumes(tmp_path, capsys):
    args = [f"dir={tmp_path}", "preset=tiny", "seeds=1", "tasks=cloth_diagonal_fold", "planners=cem_simple",
            "population=4", "elites=2", "iterations=2", "workers=1"]
    assert S.main(args) == 0
    rows = list(csv.DictReader(open(tmp_path / "sampler.csv")))
    assert [r["sampler"] for r in rows] == ["paper", "icem"]
    for r in rows:
        assert int(r["rollouts"]) == 4 * 2 and len(r["cost_history"].split(";")) == 2
        assert float(r["final_fraction"]) == pytest.approx(float(r["final_cost"]) / float(r["object_size_m"]))
    assert (tmp_path / "figures" / "sampler.png").stat().st_size > 0
    out = capsys.readouterr().out
    assert "| cloth_diagonal_fold | cem_simple | icem |" in out
    # the two samplers ran different plans from the same seed
    assert rows[0]["cost_history"] != rows[1]["cost_history"]
    stamp = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").iterdir()}
    assert S.main(args) == 0
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").iterdir()} == stamp
    # a report read back from the cells alone, with a budget that would not match them
    (tmp_path / "sampler.csv").unlink()
    assert S.main([f"dir={tmp_path}", "report_only=true", "population=50"]) == 0
    back = list(csv.DictReader(open(tmp_path / "sampler.csv")))
    assert sorted(back, key=lambda r: r["sampler"]) == sorted(rows, key=lambda r: r["sampler"])
    # the report gives the budget the cells were run at, not the command line's
    assert "4 samples x 2 iterations per subgoal, 2 elites" in (tmp_path / "sampler.md").read_text()


def test_bad_study_options_are_refused(tmp_path, capsys):
    assert S.main([f"dir={tmp_path}", "samplers=gaussian"]) == 2
    assert "samplers" in capsys.readouterr().err
    assert S.main([f"dir={tmp_path}", "population=4", "elites=4"]) == 2
