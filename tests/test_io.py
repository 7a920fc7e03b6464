"""Atomic result files: an interrupted write leaves the earlier file whole and no debris."""

import json

import numpy as np
import pytest

from kp_warp.io import atomic_save_npz, atomic_write_json


class Boom(Exception):
    pass


def test_interrupted_json_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "results.json"
    atomic_write_json(path, {"final_cost": 1.0})

    class Exploding:
        pass

    # an unserialisable value makes json.dumps fail before anything is written
    with pytest.raises(TypeError):
        atomic_write_json(path, {"final_cost": Exploding()})
    assert json.loads(path.read_text()) == {"final_cost": 1.0}
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_interrupted_npz_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "plan.npz"
    atomic_save_npz(path, actions=np.zeros((3, 4)))

    def fail(*args, **kwargs):
        raise Boom("disk full")

    monkeypatch.setattr(np, "savez_compressed", fail)
    with pytest.raises(Boom):
        atomic_save_npz(path, actions=np.ones((5, 4)))
    monkeypatch.undo()
    with np.load(path) as f:
        assert f["actions"].shape == (3, 4)
    assert [p.name for p in tmp_path.iterdir()] == ["plan.npz"]


def test_written_files_are_ordinary_results(tmp_path):
    """mkstemp makes 0600 files; a result file is readable by others like any other."""
    for p in (atomic_write_json(tmp_path / "a.json", {"x": np.float32(1.5)}),
              atomic_save_npz(tmp_path / "b.npz", x=np.zeros(2))):
        assert p.stat().st_mode & 0o777 == 0o644
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1.5}


def test_kp_warp_io_is_the_one_atomic_writer():
    """Every other module writes its results through kp_warp.io, not a writer of its own."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    own = [str(p.relative_to(root)) for d in ("kp_warp", "experiments", "kernels") for p in (root / d).rglob("*.py")
           if p != root / "kp_warp" / "io.py" and any(s in p.read_text() for s in ("os.replace(", "mkstemp("))]
    assert own == []
