"""The package as a user installs it: a wheel that holds the configs and takes no top-level
name but ``kp_warp``, whose main job, console script and README example run from a
directory outside the clone.

The default suite installs the wheel with ``pip --target`` (its dependencies are the test
environment's); the ``slow`` test installs it into a fresh virtual environment with its
dependencies from the package registry, as a user would.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from test_readme import code_blocks

# one worker builds the module's wheel and runs every test on it
pytestmark = pytest.mark.xdist_group("wheel")

REPO = Path(__file__).resolve().parents[1]
SKIP = {"build", "outputs", "multirun", "sweeps", "docs", "__pycache__"}


def readme_example() -> str:
    (block,) = code_blocks((REPO / "README.md").read_text(), "python")
    return block


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of the source (so that the build leaves nothing in the clone)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    # dot-names too: .git, .venv, and the scratch files other tests write beside the page
    shutil.copytree(REPO, src, ignore=lambda d, names: [n for n in names if n in SKIP or n.startswith(".")
                                                         or n.endswith(".egg-info")])
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                           "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    (whl,) = (tmp / "dist").glob("kp_warp-*.whl")
    return whl


def test_the_wheel_ships_the_configs_and_no_other_top_level_name(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"kp_warp"}
    shipped = {n for n in names if n.startswith("kp_warp/conf/")}
    for path in (REPO / "conf").rglob("*.yaml"):
        assert f"kp_warp/conf/{path.relative_to(REPO / 'conf').as_posix()}" in shipped, path
    for folder in ("kernels", "experiments"):
        for path in (REPO / folder).rglob("*.py"):
            assert f"kp_warp/{folder}/{path.relative_to(REPO / folder).as_posix()}" in names, path
    meta = {n.rsplit("/", 1)[1]: n for n in names if ".dist-info/" in n}
    entry = zipfile.ZipFile(wheel).read(meta["entry_points.txt"]).decode()
    assert re.search(r"^kp-warp = kp_warp\.experiments\.run:cli$", entry, flags=re.M), entry
    assert any(n.endswith("LICENSE") for n in names)


def run_outside(cmd: list[str], cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, (cmd, done.stdout[-2000:], done.stderr[-4000:])
    return done


def check_main_job(out_root: Path, iterations: int) -> None:
    """The run wrote its results where a user's outputs go, with the rope fold's key
    particles (docs/paper.md, task 2) and one cost per CEM iteration."""
    (results,) = out_root.glob("outputs/rope_fold/cem_simple/*/results.json")
    record = json.loads(results.read_text())
    assert record["task"] == "rope_fold" and record["key_particles"] == [0, 16, 24, 40], record["key_particles"]
    assert len(record["cost_history"]) == iterations and record["final_cost"] == pytest.approx(record["cost_history"][-1])


def test_the_wheel_runs_from_outside_the_clone(wheel, tmp_path):
    site = tmp_path / "site"
    run_outside([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)], tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    where = run_outside([sys.executable, "-c", "import kp_warp.kernels, kp_warp.experiments.run as r; "
                         "print(kp_warp.kernels.__file__); print(r.__file__)"], work, env).stdout.split()
    assert all(Path(p).is_relative_to(site) for p in where), where   # the wheel's code, not the clone's
    run_outside([sys.executable, "-m", "kp_warp.experiments.run", "task=rope_fold", "planner=cem_simple",
                 "preset=tiny", "gif=false", "progress=false"], work, env)
    check_main_job(work, iterations=2)
    shutil.rmtree(work / "outputs")
    run_outside([str(site / "bin" / "kp-warp"), "task=rope_fold", "planner=cem_simple", "preset=tiny", "gif=false"],
                work, env)
    check_main_job(work, iterations=2)
    example = readme_example().replace("iterations=30", "iterations=2")   # the README's budget is the slow test's
    assert "iterations=2" in example
    out = run_outside([sys.executable, "-c", example], work, env).stdout
    assert "key particles: [0, 16, 24, 40]" in out, out


@pytest.mark.slow
def test_a_fresh_virtual_environment_installs_the_wheel_and_runs_the_main_job_and_the_example(wheel, tmp_path):
    venv = tmp_path / "venv"
    run_outside([sys.executable, "-m", "venv", str(venv)], tmp_path)
    py = venv / "bin" / "python"
    # torch pinned in the same command, as in the README, so that pip takes the CPU build
    run_outside([str(py), "-m", "pip", "install", "-q", "torch==2.13.0", str(wheel)], tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    run_outside([str(venv / "bin" / "kp-warp"), "task=rope_fold", "planner=cem_simple"], work, env)
    check_main_job(work, iterations=30)
    out = run_outside([str(py), "-c", readme_example()], work, env).stdout
    assert "key particles: [0, 16, 24, 40]" in out, out
