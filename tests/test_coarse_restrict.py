"""experiments.studies.coarse_restrict: the idle motion of the task's cloth and of the coarse
cloth restricted from it, from a hand-made run directory."""

import numpy as np
import pytest

from experiments.studies import coarse_restrict as CR


def _run_dir(tmp_path, states, task="cloth_diagonal_fold"):
    """A run directory as experiments.run writes it: its resolved config.yaml and plan.npz."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from experiments.common import REPO

    d = tmp_path / "run"
    d.mkdir()
    np.savez(d / "plan.npz", states=states)
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base=None):
        cfg = compose(config_name="config", overrides=[f"task={task}", "task.dim=12", "task.material=xpbd",
                                                       "task.settle_steps=5"] if task.startswith("cloth")
                      else [f"task={task}"])
    (d / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return d


def test_a_flat_cloth_at_rest_stays_put_on_both_cloths(tmp_path):
    from kp_warp.tasks import make_task

    task = make_task("cloth_diagonal_fold", dim=12, material="xpbd", settle_steps=5)
    lifted = task.start_q.copy()
    lifted[:, 1] += 0.05                              # dropped from 5 cm: both fall about as far
    d = _run_dir(tmp_path, np.stack([task.start_q, lifted]).astype(np.float32))
    rows = CR.idle_motion(d, 6, [0, 1])
    assert [r["state"] for r in rows] == [0, 1]
    assert rows[0]["fine_max_mm"] < 1.0 and rows[0]["coarse_max_mm"] < 1.0
    assert rows[1]["fine_mean_mm"] > 5 and rows[1]["coarse_mean_mm"] > 5
    assert rows[1]["coarse_mean_mm"] == pytest.approx(rows[1]["fine_mean_mm"], rel=0.5)


def test_bad_input_is_refused_by_name(tmp_path, capsys):
    d = _run_dir(tmp_path, np.zeros((2, 41, 3), np.float32), task="rope_fold")
    with pytest.raises(ValueError, match="cloth run"):
        CR.idle_motion(d, 6, [0])
    assert CR.main([f"run_dir={tmp_path / 'nowhere'}"]) == 2
    for argv in ([f"run_dir={d}", "colour=red"], [str(d)], []):
        with pytest.raises(SystemExit) as e:
            CR.main(argv)
        assert e.value.code == 2
    err = capsys.readouterr().err
    assert "unknown option 'colour'" in err and "expected key=value" in err and "missing run_dir" in err
