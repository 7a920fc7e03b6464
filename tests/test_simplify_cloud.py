"""Goals from a camera's point cloud: fits to top-view clouds of the settled side
and diagonal folds on the paper's cloth at 40 x 40, the key particles Alg. 1 finds on them,
the refinement's gradient, the goal-file format and its refusals.

The fit bounds are the worst of experiments.bench.cloud's 18 clouds (1000, 2000 and 3000
points, seeds 0-2, 2 mm noise), with a margin: mean error 2.4 mm (side) and 1.7 mm
(diagonal), mean residual 2.6 mm, every true key particle within 2 rows or columns of a
fitted one.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kp_warp.simplify import load_goal_file, reduce_action_space
from kp_warp.simplify.cloud import (LEVEL_MIN_TILT_DEG, MIN_CLOUD_POINTS, RefineWeights, RoundLoss, camera_cloud,
                                    fit_cloud, key_particle_offsets, level_cloud, top_view_cloud, visible_particles)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def settled():
    from kp_warp.tasks import make_task

    out = {}
    for fold in ("side", "diagonal"):
        t = make_task(f"cloth_{fold}_fold", dim=40)
        out[fold] = (t.rest_q, t.subgoals[-1].goal_q, t.faces)
    return out


@pytest.mark.parametrize("fold", ["side", "diagonal"])
def test_fit_from_top_view_cloud(settled, fold):
    rest, goal, faces = settled[fold]
    spacing = float(np.linalg.norm(rest[1] - rest[0]))
    cloud = top_view_cloud(goal, faces, 1500, noise=0.002, seed=0)
    # the camera sees the upper layer only: many particles are under it
    hidden = ~visible_particles(goal, faces, spacing, 0.5 * 0.012)
    assert hidden.mean() > 0.35
    fit = fit_cloud(rest, faces, cloud)
    err = np.linalg.norm(fit.goal_q - goal, axis=1)
    assert err.mean() < 0.005, f"mean error {err.mean() * 1e3:.2f} mm"
    # the layer the camera cannot see comes out of the fit too
    assert err[hidden].mean() < 0.005, f"hidden-layer error {err[hidden].mean() * 1e3:.2f} mm"
    assert fit.residual < 0.004 and fit.prior["fold"]
    assert fit.edge_strain[0] < 0.03
    keys_true = reduce_action_space(rest, goal, faces).key_particles
    keys_fit = reduce_action_space(rest, fit.goal_q, faces).key_particles
    _, rows_cols = key_particle_offsets(rest, keys_true, keys_fit)
    assert np.all(rows_cols <= 2.01 * spacing), (keys_true, keys_fit, rows_cols / spacing)


def test_camera_cloud_keeps_the_top_surface_and_takes_its_noise_hole_outliers_and_tilt():
    """The second cloud generator against what it promises: a flat square's cloud lies at
    its height within the noise, a hole empties its disc, outliers are the share asked, and
    a tilt turns the cloud's plane by that angle."""
    from kp_warp.geometry import cloth_rest_positions, grid_faces

    q, faces = cloth_rest_positions(20, 20), grid_faces(20, 20)
    flat = camera_cloud(q, faces, 1000, noise=0.001, column=0.004, seed=1)
    assert flat.shape == (1000, 3) and abs(flat[:, 1].mean() - q[0, 1]) < 3e-4 and flat[:, 1].std() < 1.5e-3
    holed = camera_cloud(q, faces, 1000, noise=0.0, hole=0.03, seed=1)
    assert 0 < 1000 - len(holed) < 1000 * 0.5      # the disc's share of the 0.12 m square, at most
    stray = camera_cloud(q, faces, 1000, noise=0.0, outliers=0.1, seed=1)
    assert np.sum(np.abs(stray[:, 1] - q[0, 1]) > 2e-3) == pytest.approx(100, abs=5)
    tilted = camera_cloud(q, faces, 1000, noise=0.0, tilt_deg=4.0, seed=1)
    normal = np.linalg.svd(tilted - tilted.mean(0))[2][-1]
    assert np.degrees(np.arccos(abs(normal[1]))) == pytest.approx(4.0, abs=0.05)


def test_level_cloud_finds_the_tilt_and_leaves_a_level_cloud_alone():
    from kp_warp.geometry import cloth_rest_positions, grid_faces

    q, faces = cloth_rest_positions(30, 30), grid_faces(30, 30)
    level = camera_cloud(q, faces, 1500, noise=0.001, seed=2)
    out, tilt = level_cloud(level)
    assert tilt < LEVEL_MIN_TILT_DEG and out is level
    tilted = camera_cloud(q, faces, 1500, noise=0.001, outliers=0.05, tilt_deg=3.0, seed=2)
    out, tilt = level_cloud(tilted)
    assert tilt == pytest.approx(3.0, abs=0.2)
    inliers = np.abs(out[:, 1] - np.median(out[:, 1])) < 0.004
    normal = np.linalg.svd(out[inliers] - out[inliers].mean(0))[2][-1]
    assert np.degrees(np.arccos(abs(normal[1]))) < 0.2
    with pytest.raises(ValueError, match="tilted"):
        level_cloud(camera_cloud(q, faces, 1500, noise=0.001, tilt_deg=30.0, seed=2))


@pytest.mark.parametrize("fold", ["side", "diagonal"])
def test_a_tilted_camera_still_gives_the_fold(settled, fold):
    """A camera 3 degrees off level: without finding the table's plane the diagonal fold was
    fitted 0.10 m from the goal on average, with a wrong fold line; levelled, within 1 cm."""
    rest, goal, faces = settled[fold]
    fit = fit_cloud(rest, faces, camera_cloud(goal, faces, 2000, noise=0.002, tilt_deg=3.0, seed=0))
    assert fit.prior["cloud_tilt_deg"] == pytest.approx(3.0, abs=0.4)
    assert np.linalg.norm(fit.goal_q - goal, axis=1).mean() < 0.01


def test_a_cloud_that_fits_two_folds_alike_says_so(settled):
    """A sparse diagonal cloud (1000 points, 3 mm columns) whose top view two fold lines
    explain alike: the fit warns, and records both; a dense one does not."""
    rest, goal, faces = settled["diagonal"]
    with pytest.warns(UserWarning, match="fits two folds alike"):
        fit = fit_cloud(rest, faces, camera_cloud(goal, faces, 1000, noise=0.001, column=0.003, seed=0),
                        refine_rounds=0)
    alt = fit.prior["alternative"]
    assert fit.prior["ambiguous"] and alt["score_ratio"] < 1.05
    assert abs(alt["angle_deg"] - fit.prior["angle_deg"]) > 10.0      # another line, not a neighbour
    assert fit.to_json()["prior"]["alternative"] == alt              # what results.json records
    import warnings as w

    with w.catch_warnings():
        w.simplefilter("error")
        dense = fit_cloud(rest, faces, top_view_cloud(goal, faces, 2000, 0.002, 0), refine_rounds=0)
    assert not dense.prior["ambiguous"] and dense.prior["alternative"]["score_ratio"] > 1.05


def test_flat_cloud_gives_the_flat_cloth():
    from kp_warp.geometry import cloth_rest_positions, grid_faces

    rest, faces = cloth_rest_positions(20, 20), grid_faces(20, 20)
    fit = fit_cloud(rest, faces, top_view_cloud(rest, faces, 800, noise=0.001, seed=1))
    assert not fit.prior["fold"]
    assert np.linalg.norm(fit.goal_q - rest, axis=1).mean() < 0.002


def test_round_loss_gradient_against_finite_differences():
    """Element by element, float64, at a folded, perturbed cloth with every term active."""
    from kp_warp.geometry import cloth_rest_positions, grid_faces
    from kp_warp.simplify.cloud import fold_candidate

    rest, faces = cloth_rest_positions(6, 6), grid_faces(6, 6)
    rng = np.random.default_rng(0)
    q0 = fold_candidate(rest, 0.0, 0.0, -1, 0.004)
    q = q0 + rng.normal(0, 0.002, q0.shape)
    q[3, 1] = rest[3, 1] - 0.003                      # below the table
    cloud = top_view_cloud(q0, faces, 200, noise=0.001, seed=0)
    loss = RoundLoss(q, q0, rest, faces, cloud, 0.004, RefineWeights())
    assert len(loss.close) > 0
    f0, g = loss(q.ravel())
    h = 1e-7
    fd = np.empty_like(g)
    for i in range(len(g)):
        e = np.zeros_like(g)
        e[i] = h
        fd[i] = (loss(q.ravel() + e)[0] - loss(q.ravel() - e)[0]) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-9 * np.abs(g).max())


def _cloth_file(tmp_path, points, **extra):
    from kp_warp.geometry import cloth_rest_positions, grid_faces

    p = tmp_path / "cloud.npz"
    np.savez(p, rest_q=cloth_rest_positions(20, 20), faces=grid_faces(20, 20), goal_points=points, **extra)
    return p


def _flat_cloud(n=500):
    from kp_warp.geometry import cloth_rest_positions, grid_faces

    return top_view_cloud(cloth_rest_positions(20, 20), grid_faces(20, 20), n, 0.001, 0)


@pytest.mark.parametrize("case, message", [
    ("empty", "empty"),
    ("nan", "NaN or inf"),
    ("millimetres", "far larger than the object"),
    ("tiny", "far smaller than the object"),
    ("few", "too few to fit"),
    ("shape", "shape (M, 3)"),
    ("both", "both goal_q and goal_points"),
    ("rope", "needs the cloth's faces"),
    ("moved", "out of the picker's reach"),
    ("half_out", "out of the picker's reach"),
])
def test_bad_clouds_are_refused(tmp_path, case, message):
    cloud = _flat_cloud()
    if case == "empty":
        p = _cloth_file(tmp_path, np.zeros((0, 3)))
    elif case == "nan":
        cloud[7, 2] = np.nan
        p = _cloth_file(tmp_path, cloud)
    elif case == "millimetres":
        p = _cloth_file(tmp_path, cloud * 1000)
    elif case == "tiny":
        p = _cloth_file(tmp_path, cloud * 0.01)
    elif case == "few":
        p = _cloth_file(tmp_path, cloud[:MIN_CLOUD_POINTS - 1])
    elif case == "shape":
        p = _cloth_file(tmp_path, cloud[:, :2])
    elif case == "both":
        p = _cloth_file(tmp_path, cloud, goal_q=np.zeros((400, 3)))
    elif case == "moved":    # 5 m along x: the cloth stays, the goal is nowhere near it
        p = _cloth_file(tmp_path, cloud + [5.0, 0.0, 0.0])
    elif case == "half_out":  # the 0.12 m cloth's goal moved 0.1 m: past the workspace's 0.09 m half-width
        p = _cloth_file(tmp_path, cloud + [0.1, 0.0, 0.0])
    else:
        p = tmp_path / "rope.npz"
        np.savez(p, rest_q=np.zeros((10, 3)), goal_points=cloud)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_goal_file(p)


def test_an_unreachable_cloud_is_refused_with_where_it_lies_and_a_few_outliers_are_not():
    from kp_warp.geometry import cloth_rest_positions, picker_box
    from kp_warp.simplify.cloud import REACH_FRACTION, validate_cloud

    rest, cloud = cloth_rest_positions(20, 20), _flat_cloud()
    with pytest.raises(ValueError) as err:
        validate_cloud(cloud + [5.0, 0.0, 0.0], rest)
    message = str(err.value)
    lo, hi = picker_box(rest)
    assert f"x [{lo[0]:.3f}, {hi[0]:.3f}]" in message and "the cloth lies at x [-0.059, 0.059]" in message
    assert "The cloud lies at x [4.9" in message
    # a camera's stray points (here above the workspace's top): up to 1 - REACH_FRACTION of
    # the cloud may lie out of reach
    n = len(cloud)
    stray = cloud.copy()
    stray[: int(0.5 * (1 - REACH_FRACTION) * n), 1] += hi[1] + 0.1
    assert validate_cloud(stray, rest).shape == cloud.shape
    stray[: int(2 * (1 - REACH_FRACTION) * n), 1] += hi[1] + 0.1
    with pytest.raises(ValueError, match="out of the picker's reach"):
        validate_cloud(stray, rest)


def test_example_cloud_through_both_commands(tmp_path, settled):
    """experiments.make_cloud_goal writes a cloud goal file; experiments.simplify fits and
    simplifies it; experiments.run task=custom reads it into a cloth task."""
    from experiments.make_cloud_goal import main as make_cloud

    p = tmp_path / "side_cloud.npz"
    make_cloud(["task=side", "points=2000", f"out={p}"])
    with np.load(p) as f:
        assert f["goal_points"].shape == (2000, 3) and "goal_q" not in f
        np.testing.assert_array_equal(f["true_goal_q"], settled["side"][1])
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "experiments.simplify", f"goal_file={p}", f"hydra.run.dir={out}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "key_particles.json").read_text())
    assert data["cloud_fit"]["residual_m"] < 0.004 and data["cloud_fit"]["prior"]["fold"]
    assert len(data["key_particles"]) == 6
    with np.load(out / "fitted_goal.npz") as f:
        assert np.linalg.norm(f["goal_q"] - settled["side"][1], axis=1).mean() < 0.005
    # the run's entry point reads the same file into a cloth task before any planning
    from hydra import compose, initialize_config_dir

    from experiments import run as R

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose(config_name="config", overrides=["task=custom", f"goal_file={p}"])
    spec, start = R.read_custom_goal(cfg)
    assert cfg.task.kind == "cloth" and start is None and spec.cloud_fit is not None
    np.testing.assert_allclose(spec.goal_q, np.load(out / "fitted_goal.npz")["goal_q"])


def test_bad_cloud_run_writes_nothing(tmp_path):
    cloud = _flat_cloud()
    cloud[3] = np.inf
    p = _cloth_file(tmp_path, cloud)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "experiments.run", "task=custom", f"goal_file={p}",
                           f"hydra.run.dir={out}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "goal_points contains NaN or inf (1 of 500 points)" in proc.stdout + proc.stderr
    assert not (out / "results.json").exists() and not (out / "plan.npz").exists()
