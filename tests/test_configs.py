"""Every task x planner pair composes with Hydra's compose API and instantiates."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from kp_warp.pipeline import PlannerSpec
from kp_warp.planners import CEMConfig

CONF = str(Path(__file__).resolve().parents[1] / "conf")
TASKS = sorted(p.stem for p in Path(CONF, "task").glob("*.yaml") if p.stem != "custom")
PLANNERS = sorted(p.stem for p in Path(CONF, "planner").glob("*.yaml"))


def _compose(overrides):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose(config_name="config", overrides=overrides)


def test_six_tasks_and_the_planners_exist():
    assert TASKS == sorted(["rope_straighten", "rope_fold", "cloth_diagonal_fold", "cloth_side_fold",
                            "cloth_reflective_fold", "cloth_underneath_fold"])
    assert {"cem_simple", "cem_original", "cem_random", "scripted"} <= set(PLANNERS)


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("planner", PLANNERS)
def test_compose_and_instantiate_planner(task, planner):
    cfg = _compose([f"task={task}", f"planner={planner}"])
    args = OmegaConf.to_container(cfg.planner, resolve=True)
    args.pop("budget")
    spec = instantiate(args, _convert_="all")
    assert isinstance(spec, PlannerSpec) and isinstance(spec.cem, CEMConfig)
    assert spec.name == planner
    if planner != "scripted":
        # the paper's CEM numbers at the default preset
        kind = cfg.task.kind
        assert (spec.cem.population, spec.cem.elites, spec.cem.iterations) == (
            (200, 20, 30) if kind == "rope" else (333, 33, 30))


@pytest.mark.parametrize("task", TASKS)
def test_instantiate_task_tiny(task, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cfg = _compose([f"task={task}", "preset=tiny"])
    args = OmegaConf.to_container(cfg.task, resolve=True)
    t = instantiate(args, solver=args.pop("solver"), settle_steps=5)
    assert t.name == task and t.kind == cfg.task.kind
    assert t.start_q.shape == (t.model.particle_count, 3)
    n_sub = {"cloth_reflective_fold": 2, "cloth_underneath_fold": 3}.get(task, 1)
    assert len(t.subgoals) == n_sub
    for sg in t.subgoals:
        assert sg.goal_q.shape == t.start_q.shape
        assert sg.make_metric(t.start_q)(sg.goal_q[None]).shape == (1,)


@pytest.mark.parametrize("task", [t for t in TASKS if t.startswith("cloth_")])
def test_cloth_task_files_hold_no_rope_only_keys(task):
    """rope_metric and start_seed (the crumpled rope start) mean nothing to a cloth task."""
    keys = set(OmegaConf.load(Path(CONF, "task", f"{task}.yaml")))
    assert not keys & {"rope_metric", "start_seed"}


def test_wrong_names_fail_clearly():
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException, match="no_such_task"):
        _compose(["task=no_such_task"])
    from kp_warp.tasks import make_task

    with pytest.raises(ValueError, match="unknown task"):
        make_task("cloth_sideways")
    with pytest.raises(ValueError, match="unknown planner"):
        PlannerSpec(name="cem_best")


CEM_PLANNERS = [p for p in PLANNERS if p.startswith("cem_")]


@pytest.mark.parametrize("preset", sorted(p.stem for p in Path(CONF, "preset").glob("*.yaml")))
@pytest.mark.parametrize("planner", CEM_PLANNERS)
def test_the_budget_block_sets_each_cem_setting(preset, planner):
    """Under every preset, ``++planner.budget.<kind>.<key>`` reaches what the planner reads
    (``planner.cem.*``, ``planner.warm_start``) for the task's kind, and leaves the other
    kind's resolved values as they were."""
    values = {"population": 37, "elites": 5, "iterations": 3, "sampler": "icem", "warm_start": "scripted"}
    reads = {"warm_start": ("warm_start",)}
    for task, kind, other in (("rope_fold", "rope", "cloth"), ("cloth_side_fold", "cloth", "rope")):
        base = [f"preset={preset}", f"task={task}", f"planner={planner}"]
        before = _compose(base)
        for key, value in values.items():
            path = reads.get(key, ("cem", key))
            cfg = _compose(base + [f"++planner.budget.{kind}.{key}={value}"])
            assert OmegaConf.select(cfg.planner, ".".join(path)) == value, (key, kind)
            cfg = _compose(base + [f"++planner.budget.{other}.{key}={value}"])
            assert OmegaConf.select(cfg.planner, ".".join(path)) == OmegaConf.select(before.planner, ".".join(path))


def test_the_cem_planners_share_one_base():
    """The CEM planner files hold only what tells them apart; base/cem.yaml is not a planner."""
    assert "base" not in PLANNERS and Path(CONF, "planner", "base", "cem.yaml").exists()
    for planner in CEM_PLANNERS:
        own = OmegaConf.load(Path(CONF, "planner", f"{planner}.yaml"))
        assert own.defaults[0] == "base/cem@_here_", planner
        assert set(own) - {"defaults", "name", "candidates", "refine"} == set(), planner
