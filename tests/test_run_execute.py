"""experiments.run with a mismatched execution model and with a coarse planning model:
what results.json and plan.npz record, and that bad settings fail before any work."""

import json
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from test_run_smoke import run

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def _compose(overrides):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose(config_name="config", overrides=overrides)


def test_mismatched_run_records_its_settings_and_executes_on_the_other_model(tmp_path):
    common = ["task=rope_fold", "preset=tiny", "gif=false", "progress=false", "workers=1"]
    run([*common, f"hydra.run.dir={tmp_path / 'nominal'}"], tmp_path)
    run([*common, f"hydra.run.dir={tmp_path / 'mismatched'}", "execute.stretch_scale=0.7", "execute.bend_scale=0.7",
         "execute.mass_scale=1.3", "+execute.solver.friction=0.5"], tmp_path)
    nominal = json.loads((tmp_path / "nominal" / "results.json").read_text())
    r = json.loads((tmp_path / "mismatched" / "results.json").read_text())
    assert nominal["mismatch"] is False and nominal["execute"]["factors"]["stretch"] == 1.0
    assert r["mismatch"] is True
    assert r["execute"]["solver"] == {"friction": 0.5}
    assert (r["execute"]["stretch_scale"], r["execute"]["bend_scale"], r["execute"]["mass_scale"]) == (0.7, 0.7, 1.3)
    assert r["planner_model"] == "full" and r["coarse_dim"] is None
    assert r["planning_seconds"] == pytest.approx(sum(r["iteration_seconds"]))
    assert r["config_hash"] != nominal["config_hash"]
    # planned on the same (nominal) model with the same seed: the same plan, executed elsewhere
    with np.load(tmp_path / "nominal" / "plan.npz") as a, np.load(tmp_path / "mismatched" / "plan.npz") as b:
        np.testing.assert_array_equal(a["actions"], b["actions"])
        assert not np.array_equal(a["states"], b["states"])
    assert r["final_cost"] != nominal["final_cost"]


@pytest.mark.parametrize("args, message", [
    (["execute.stretch_scale=0"], "stretch_scale"),
    (["+execute.solver.fricton=0.5"], "fricton"),
    (["planner.model=coarse"], "coarse_dim"),
    (["planner.model=coarse", "planner.coarse_dim=6"], "cloth"),        # rope_fold is no cloth
])
def test_bad_execute_and_coarse_settings_fail_before_work(tmp_path, args, message):
    p = run(["task=rope_fold", "preset=tiny", "progress=false", f"hydra.run.dir={tmp_path / 'out'}", *args],
            tmp_path, check=False)
    assert p.returncode != 0 and message in p.stderr + p.stdout
    assert not (tmp_path / "out" / "results.json").exists()


@pytest.mark.parametrize("args, build, message", [
    (["planner.mode=closed"], "planner_spec", "mode must be 'open_loop' or 'mpc', got 'closed'"),
    (["execute.stretch_scale=0"], "mismatch_spec", "stretch_scale"),
])
def test_the_library_message_is_raised_not_hydras_wrapper(args, build, message):
    """What ``cli`` prints is the ValueError's own message: Hydra wraps an error raised
    inside ``instantiate`` in an InstantiationException ("Error in call to target ..."),
    which is no ValueError and which ``cli`` would not catch."""
    import experiments.run as R

    cfg = _compose(["task=rope_fold", "preset=tiny", *args])
    with pytest.raises(ValueError, match=message) as e:
        getattr(R, build)(cfg)
    assert type(e.value) is ValueError and "Error in call to target" not in str(e.value)


def test_every_cem_planner_config_has_the_planning_model_keys():
    for name in ("cem_simple", "cem_original", "cem_random", "cem_grad"):
        planner = _compose([f"planner={name}"]).planner   # with its base (conf/planner/base/cem.yaml)
        assert planner.model == "full" and planner.coarse_dim is None, name


def test_coarse_run_through_the_entry_point(tmp_path, monkeypatch, caplog):
    """plan_run + results_record (what experiments.run.main runs) with planner.model=coarse
    on the tiny preset's 12 x 12 cloth, planned on 6 x 6. On the default Jacobi cloth it warns
    that the coarse grid is another material; results.json records the material."""
    import logging

    import experiments.run as R
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cfg = _compose(["task=cloth_side_fold", "preset=tiny", "task.horizon=3", "task.settle_steps=5", "workers=1",
                    "planner.model=coarse", "planner.coarse_dim=6"])
    with caplog.at_level(logging.WARNING):
        run_ = R.plan_run(cfg)
    assert any("another material" in m and "task.material=xpbd" in m for m in caplog.messages), caplog.messages
    r = R.results_record(cfg, run_, 0.0)
    assert r["material"] == "jacobi"
    assert (r["planner_model"], r["coarse_dim"], r["planning_particles"], r["particles"]) == ("coarse", 6, 36, 144)
    sub = r["subgoals"][0]
    assert max(sub["coarse_candidates"]) < 36
    assert sub["candidates"] == run_.result.subgoals[0].candidates.tolist()
    assert np.isfinite(r["final_cost"]) and r["planning_seconds"] > 0
    json.dumps(r)                                     # results.json can hold it
