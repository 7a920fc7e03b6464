"""``experiments.run`` in-process: what the entry point hands the library (typed arguments,
never a DictConfig) and which planner budget a task gets."""

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, ListConfig

import kp_warp.tasks
from experiments import run as R

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def _compose(overrides):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose(config_name="config", overrides=overrides)


def _no_omegaconf(x):
    if isinstance(x, (DictConfig, ListConfig)):
        return False
    if isinstance(x, dict):
        return all(_no_omegaconf(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return all(_no_omegaconf(v) for v in x)
    return True


def _recorder(monkeypatch, name):
    got = {}

    def record(**kwargs):
        got.update(kwargs)
        return "task"

    monkeypatch.setattr(kp_warp.tasks, name, record)
    return got


def test_make_task_gets_plain_arguments(monkeypatch):
    got = _recorder(monkeypatch, "make_task")
    R.build_task(_compose(["task=rope_fold", "+task.solver.substeps=3"]), "cpu")
    assert type(got["solver"]) is dict and got["solver"] == {"substeps": 3}
    assert all(_no_omegaconf(v) for v in got.values()), {k: type(v) for k, v in got.items()}


def test_make_custom_task_gets_plain_arguments(monkeypatch, tmp_path):
    from kp_warp.geometry import rope_rest_positions
    from kp_warp.tasks.goals import rope_fold_goal

    goal = tmp_path / "goal.npz"
    np.savez(goal, rest_q=rope_rest_positions(41), goal_q=rope_fold_goal(41))
    got = _recorder(monkeypatch, "make_custom_task")
    R.build_task(_compose(["task=custom", f"goal_file={goal}", "+task.solver.iterations=2"]), "cpu")
    assert type(got["solver"]) is dict and got["solver"] == {"iterations": 2}
    assert isinstance(got["rest_q"], np.ndarray) and got["rest_q"].shape == (41, 3)
    assert all(_no_omegaconf(v) for v in got.values()), {k: type(v) for k, v in got.items()}


@pytest.mark.parametrize("kind, budget", [("rope", (200, 20)), ("cloth", (333, 33))])
def test_custom_goal_gets_its_kinds_planner_budget(tmp_path, kind, budget):
    """The budget interpolates ${task.kind}; a custom goal file sets the kind before it resolves."""
    from kp_warp.geometry import cloth_rest_positions, grid_faces, rope_rest_positions

    goal = tmp_path / "goal.npz"
    if kind == "rope":
        q = rope_rest_positions(11)
        np.savez(goal, rest_q=q, goal_q=q)
    else:
        q = cloth_rest_positions(4, 4)
        np.savez(goal, rest_q=q, goal_q=q, faces=grid_faces(4, 4))
    cfg = _compose(["task=custom", f"goal_file={goal}", "planner=cem_simple"])
    R.read_custom_goal(cfg)
    spec = R.planner_spec(cfg)
    assert cfg.task.kind == kind
    assert (spec.cem.population, spec.cem.elites) == budget
