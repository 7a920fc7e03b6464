"""experiments.studies.mpc: the equal-rollout budget rule, the old sweep=mpc entry refused, and the
whole study at a tiny size (its cells, resume, CSVs, figures and table)."""

import csv
import json
import math

import pytest

from experiments.studies import mpc as S


@pytest.mark.parametrize("pop, elites, iters, horizon, k", [
    (200, 20, 30, 20, 5), (20, 3, 4, 15, 5), (12, 2, 5, 15, 5), (8, 2, 2, 6, 5), (333, 33, 30, 15, 4),
    (10, 2, 3, 20, 1), (50, 5, 10, 15, 15), (50, 5, 10, 15, 20),
])
def test_mpc_budget_spends_the_open_loop_rollouts(pop, elites, iters, horizon, k):
    b = S.mpc_budget(pop, elites, iters, horizon, k)
    replans = len(range(horizon, 0, -k))                       # the pipeline's plan horizons
    assert b["replans"] == replans == math.ceil(horizon / k)
    spent = b["population"] * b["iterations"] * replans
    assert abs(spent - pop * iters) <= b["iterations"] * replans / 2
    assert b["iterations"] == max(1, iters // replans)
    assert 1 <= b["elites"] < b["population"]
    if k >= horizon:                                            # one plan: open loop's own budget
        assert (b["population"], b["elites"], b["iterations"]) == (pop, elites, iters)


def test_mpc_budget_refuses_nonsense():
    with pytest.raises(ValueError, match="replan_every"):
        S.mpc_budget(10, 2, 3, 15, 0)


def test_sweep_mpc_names_the_study_command(capsys):
    """The study is its own command now; the old ``sweep=mpc`` is refused with its name."""
    from experiments import sweep

    assert sweep.main(["sweep=mpc", "preset=tiny", "seeds=2"]) == 2
    assert "python -m experiments.studies.mpc" in capsys.readouterr().err


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_tiny_study_runs_resumes_and_reports(tmp_path, monkeypatch, capsys):
    import experiments.run as R
    out = tmp_path / "study"
    args = ["preset=tiny", "seeds=1", "tasks=rope_fold,cloth_side_fold", "coarse_dims=6,40", f"dir={out}",
            "workers=1", "task.settle_steps=5"]
    assert S.main(args) == 0
    text = capsys.readouterr()
    assert "| rope_fold | nominal |" in text.out and "| cloth_side_fold | mismatched |" in text.out
    assert "skipping M = [40]" in text.err                       # not below the tiny preset's 12

    mpc = _rows(out / "mpc.csv")
    assert len(mpc) == 2 * 2 * 2
    assert {(r["task"], r["execution"], r["arm"]) for r in mpc} == {
        (t, e, a) for t in ("rope_fold", "cloth_side_fold") for e in S.EXECUTIONS for a in S.ARMS[:2]}
    for r in mpc:
        assert math.isfinite(float(r["final_cost"])) and float(r["planning_seconds"]) > 0
        assert int(r["rollouts"]) == 8 * 2                     # the tiny budget, MPC's too
        assert int(r["replans"]) == (2 if r["arm"] == "mpc" else 1)   # horizon 6, K = 5
        # the execution model's settings, which RESULTS.md states from the CSV
        mismatched = r["execution"] == "mismatched"
        assert (r["stretch_scale"], r["bend_scale"], r["mass_scale"], r["friction"]) == (
            ("0.7", "0.7", "1.3", "0.5") if mismatched else ("1.0", "1.0", "1.0", ""))
    cell = json.loads((out / "cells" / "mpc__cloth_side_fold__mismatched__mpc__seed0.json").read_text())
    assert cell["results"]["mismatch"] is True and cell["results"]["mode"] == "mpc"
    assert cell["results"]["execute"]["solver"] == {"friction": 0.5}
    assert cell["results"]["execute"]["stretch_scale"] == 0.7
    nominal = json.loads((out / "cells" / "mpc__cloth_side_fold__nominal__open__seed0.json").read_text())
    assert nominal["results"]["mismatch"] is False

    coarse = _rows(out / "coarse.csv")
    assert sorted((r["model"], int(r["coarse_dim"]), int(r["planning_particles"])) for r in coarse) == [
        ("coarse", 6, 36), ("full", 12, 144)]
    assert all(int(r["particles"]) == 144 and math.isfinite(float(r["final_cost"])) for r in coarse)
    for fig in ("mpc.png", "coarse.png"):
        assert (out / "figures" / fig).stat().st_size > 0

    # a second invocation runs nothing and writes the same tables
    before = (out / "mpc.csv").read_text(), (out / "coarse.csv").read_text()
    def ran_again(*a, **k):
        raise RuntimeError("a finished cell ran again")

    monkeypatch.setattr(R, "plan_run", ran_again)
    assert S.main(args + ["plot=false"]) == 0
    assert ((out / "mpc.csv").read_text(), (out / "coarse.csv").read_text()) == before
    # another setting is another config: its cell runs again (here: fails, and says so)
    assert S.main(args + ["plot=false", "coarse=false", "stretch=0.5"]) == 1
    text = capsys.readouterr().out
    assert "failed: mpc__rope_fold__mismatched__open__seed0: RuntimeError: a finished cell ran again" in text
    assert "failed: mpc__rope_fold__nominal" not in text


def test_bad_study_options_fail_before_any_run(capsys):
    assert S.main(["tasks=rope_knot"]) == 2
    assert "rope_knot" in capsys.readouterr().err
    assert S.main(["stretch=-1"]) == 2
    assert "stretch" in capsys.readouterr().err
    assert S.main(["coarse_task=rope_fold"]) == 2
    assert "cloth task" in capsys.readouterr().err
    assert S.main(["mpc=false", "coarse=false"]) == 2
    assert "nothing to run" in capsys.readouterr().err


def test_mpc_false_runs_the_coarse_curve_alone(tmp_path):
    """``mpc=false``: only the coarse cells, each row with its fold flag and material."""
    out = tmp_path / "study"
    assert S.main(["preset=tiny", "seeds=1", "mpc=false", "coarse_task=cloth_side_fold", "coarse_dims=6", f"dir={out}",
                   "workers=1", "task.settle_steps=5", "plot=false"]) == 0
    assert _rows(out / "mpc.csv") == []
    coarse = _rows(out / "coarse.csv")
    assert sorted(r["model"] for r in coarse) == ["coarse", "full"]
    assert all(r["success"] in ("True", "False") and r["material"] == "jacobi" for r in coarse)
    # coarse_fine_iterations=0,1 adds the refined arm in cells of its own; the others are reused
    full_cell = out / "cells" / "coarse__cloth_side_fold__nominal__full__seed0.json"
    before = full_cell.stat().st_mtime_ns
    assert S.main(["preset=tiny", "seeds=1", "mpc=false", "coarse_task=cloth_side_fold", "coarse_dims=6", f"dir={out}",
                   "workers=1", "task.settle_steps=5", "plot=true", "coarse_fine_iterations=0,1"]) == 0
    assert full_cell.stat().st_mtime_ns == before
    coarse = {r["model"]: r for r in _rows(out / "coarse.csv")}
    assert set(coarse) == {"coarse", "coarse+fine1", "full"}
    assert coarse["coarse+fine1"]["fine_iterations"] == "1" and coarse["coarse"]["fine_iterations"] == "0"
    assert int(coarse["coarse+fine1"]["rollouts"]) > int(coarse["coarse"]["rollouts"])
    assert (out / "cells" / "coarse__cloth_side_fold__nominal__coarse_fine1_M6__seed0.json").exists()
    assert (out / "figures" / "coarse.png").exists()


def test_reextract_adds_an_mpc_arm_at_mpcs_budget(tmp_path, capsys):
    """``arms=open,mpc,mpc_reextract`` adds MPC + re-extraction beside open loop and MPC:
    the same budget and replans as MPC, its candidates growing from the goal's key
    particles."""
    out = tmp_path / "study"
    args = ["preset=tiny", "seeds=1", "tasks=rope_fold", "coarse=false", "arms=open,mpc,mpc_reextract", f"dir={out}",
            "workers=1", "task.settle_steps=5"]
    assert S.main(args) == 0
    assert "MPC + re-extraction" in capsys.readouterr().out
    rows = _rows(out / "mpc.csv")
    assert {r["arm"] for r in rows} == set(S.ARMS) and len(rows) == 2 * 3
    capsys.readouterr()
    assert S.main([a for a in args if not a.startswith("arms=")] + ["arms=open,closed"]) == 2
    assert "unknown arms ['closed']" in capsys.readouterr().err
    for r in rows:
        if r["arm"] == "mpc_reextract":
            twin = next(m for m in rows if (m["execution"], m["arm"]) == (r["execution"], "mpc"))
            assert (r["rollouts"], r["replans"], r["population"]) == (twin["rollouts"], twin["replans"],
                                                                      twin["population"])
    cell = json.loads((out / "cells" / "mpc__rope_fold__nominal__mpc_reextract__seed0.json").read_text())
    assert cell["results"]["reextract"] is True
    sub = cell["results"]["subgoals"][0]
    per_plan = sub["candidates_per_plan"]
    assert len(per_plan) == 2 and per_plan[0] == sub["key_particles"]
    assert per_plan[1][:len(per_plan[0])] == per_plan[0] and sub["candidates"] == per_plan[-1]
