"""Subprocess smoke runs of ``python -m experiments.simplify`` that check what they wrote."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from kp_warp.geometry import cloth_rest_positions, grid_faces, rope_rest_positions
from kp_warp.tasks.goals import cloth_side_fold_goal, rope_fold_goal

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path, *args):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "experiments.simplify", *args, f"hydra.run.dir={out}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    return proc, out


def test_rope_goal_file(tmp_path):
    p = tmp_path / "rope.npz"
    np.savez(p, rest_q=rope_rest_positions(41), goal_q=rope_fold_goal(41))
    proc, out = _run(tmp_path, f"goal_file={p}")
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "key_particles.json").read_text())
    assert data["key_particles"] == [0, 16, 24, 40]
    assert data["n_elements"] == 4
    assert len(data["error_history"]) == 3 and data["seconds"] > 0 and data["threshold"] == 0.005
    assert (out / "simplified.png").stat().st_size > 10_000


def test_cloth_goal_file_with_threshold(tmp_path):
    n = 20
    p = tmp_path / "cloth.npz"
    np.savez(p, rest_q=cloth_rest_positions(n, n), goal_q=cloth_side_fold_goal(n).goal_q, faces=grid_faces(n, n))
    proc, out = _run(tmp_path, f"goal_file={p}", "threshold=0.05")
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "key_particles.json").read_text())
    assert data["n_elements"] == 6 and len(data["key_particles"]) == 6
    assert np.isclose(data["threshold"], 0.05 * n * 0.00625, rtol=0.1)
    assert (out / "simplified.png").exists()


def test_malformed_file_writes_nothing(tmp_path):
    n = 8
    p = tmp_path / "bad.npz"
    np.savez(p, rest_q=cloth_rest_positions(n, n), goal_q=cloth_rest_positions(n, n), faces=grid_faces(n, n) + 1000)
    proc, out = _run(tmp_path, f"goal_file={p}")
    assert proc.returncode != 0
    assert "out of range" in proc.stderr
    assert not (out / "key_particles.json").exists()
    assert not list(out.glob("*.png")) if out.exists() else True
