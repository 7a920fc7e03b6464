"""Planning toward a camera's cloud of the goal: the visible-surface
Chamfer cost against a brute-force NumPy reference, the cloud task's planner and scoring
metrics, the run's ``cloud`` options and their refusals, and a short plan through the
study runner, scored on the indexed goal.
"""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from kp_warp.simplify.cloud import height_map, top_view_cloud
from kp_warp.tasks import make_task
from kp_warp.tasks.cloud_goals import chamfer_toward, cloud_metric, toward_clouds
from kp_warp.tasks.metrics import FoldDistance, MeanParticleDistance, VisibleChamfer
from kp_warp.tasks.validate import rest_spacing

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def side16():
    """The side fold on a 16 x 16 cloth at the paper's size (goal settled, cached)."""
    return make_task("cloth_side_fold", dim=16)


def _reference_chamfer(q, faces, points, spacing, tol):
    """Brute force: a particle is seen if no face lies more than ``tol`` above it at its
    own x-z (the depth image at a quarter spacing, read at the particle's pixel), plus
    the centroids of all-seen faces; mean nearest distances both ways by full matrices."""
    h, origin = height_map(q, faces, 0.25 * spacing)
    ij = np.clip(np.floor((q[:, [0, 2]] - origin) / (0.25 * spacing)).astype(int), 0, np.array(h.shape) - 1)
    seen = q[:, 1] >= h[ij[:, 0], ij[:, 1]] - tol
    surf = np.concatenate([q[seen], q[faces[seen[faces].all(1)]].mean(1)])
    d = np.linalg.norm(surf[:, None] - points[None], axis=2)
    return 0.5 * (d.min(1).mean() + d.min(0).mean()), seen


def test_visible_chamfer_against_brute_force(side16):
    t = side16
    goal, faces, sp = t.subgoals[-1].goal_q, t.faces, rest_spacing(t.rest_q, t.faces)
    cloud = top_view_cloud(goal, faces, 600, noise=0.002, seed=1)
    m = VisibleChamfer(cloud, faces, sp, 0.5 * sp)
    batch = np.stack([goal, t.rest_q, goal + np.array([0.03, 0.0, 0.0])])
    got = m(batch)
    for b in range(3):
        ref, seen = _reference_chamfer(batch[b], faces, cloud, sp, 0.5 * sp)
        assert got[b] == pytest.approx(ref, rel=1e-12)
    # the folded goal hides its lower half; the flat cloth hides nothing
    assert _reference_chamfer(goal, faces, cloud, sp, 0.5 * sp)[1].mean() < 0.7
    assert _reference_chamfer(t.rest_q, faces, cloud, sp, 0.5 * sp)[1].all()
    # the goal scores at the floor of a 40 mm surface sampling (~10 mm), the flat cloth
    # 7x that; sliding the whole fold 3 cm in the plane costs only ~2 mm: Chamfer sees
    # the outline move, not the surface (measured 10.3, 71.5, 12.1 mm)
    assert got[0] < 0.012 and got[1] > 5 * got[0] and got[2] > got[0] + 0.001, got
    bad = batch.copy()
    bad[1, 5, 0] = np.nan
    assert np.isinf(m(bad)[1]) and np.isfinite(m(bad)[0])


def test_toward_clouds_plans_by_the_cloud_and_scores_by_the_index(side16):
    t = side16
    sg = t.subgoals[-1]
    for cost, kind in (("fitted", MeanParticleDistance), ("chamfer", VisibleChamfer)):
        ct, records = toward_clouds(t, cost, points=1500, noise=0.002, seed=0)
        csg = ct.subgoals[-1]
        assert isinstance(csg.make_metric(t.start_q), kind)
        score = csg.score_metric(t.start_q)
        assert isinstance(score, FoldDistance)
        # the score is the task's own metric: it reads the same on any state
        np.testing.assert_array_equal(score(np.stack([sg.goal_q, t.rest_q])),
                                      sg.make_metric(t.start_q)(np.stack([sg.goal_q, t.rest_q])))
        # Alg. 1 gets the fitted goal, not the true one; the fit lies near it
        err = np.linalg.norm(csg.goal_q - sg.goal_q, axis=1)
        assert 0 < err.mean() < 0.01 and records[-1]["fit_error_mean_m"] == pytest.approx(err.mean())
        assert ct.info["cloud"]["cost"] == cost and ct.info["cloud"]["subgoals"] == records
    # the original task is untouched
    assert t.subgoals[-1] is sg and "cloud" not in t.info
    with pytest.raises(ValueError, match="needs a cloth task"):
        toward_clouds(make_task("rope_fold"), "chamfer")
    with pytest.raises(ValueError, match="cloud cost must be one of"):
        toward_clouds(t, "hausdorff")
    with pytest.raises(ValueError, match="cloud cost must be one of"):
        cloud_metric("l2", np.zeros((3, 3)), t.rest_q, t.faces, 0.01)


def test_chamfer_has_no_gradient_terms(side16):
    m = VisibleChamfer(np.zeros((5, 3)), side16.faces, 0.04, 0.02)
    with pytest.raises(ValueError, match="no gradient terms"):
        m.terms(256)


def _compose(overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        return compose(config_name="config", overrides=overrides)


@pytest.mark.parametrize("overrides, message", [
    (["task=cloth_side_fold", "cloud.cost=hausdorff"], "cloud.cost must be null or one of"),
    (["task=rope_fold", "cloud.cost=chamfer"], "is a rope"),
    (["task=cloth_side_fold", "cloud.cost=chamfer", "planner.model=coarse", "planner.coarse_dim=10"],
     "planner.model=coarse is not supported"),
    (["task=cloth_side_fold", "cloud.cost=fitted", "cloud.points=0"], "cloud.points must be >= 1"),
    (["task=cloth_side_fold", "cloud.cost=fitted", "cloud.noise=-0.001"], "cloud.noise >= 0"),
])
def test_bad_cloud_options_fail_before_anything_is_built(overrides, message):
    from experiments import run as R

    cfg = _compose(overrides)
    with pytest.raises(ValueError, match=message):
        R.check_cloud(cfg, R.planner_spec(cfg))


def test_indexed_runs_keep_their_config_hash():
    """cloud.cost=null, planner.cem.stop_cost=null, planner.warm_start=none,
    planner.reextract=false and planner.fine_iterations=0 leave the hash of the runs made before those options existed (a sweep resumes on it); setting any
    of them changes it."""
    import hashlib

    from omegaconf import OmegaConf

    from experiments import run as R

    cfg = _compose(["task=rope_fold"])
    c = OmegaConf.to_container(cfg, resolve=True)
    for k in ("progress", "gif", "workers", "resume", "hydra", "cloud"):
        c.pop(k, None)
    c["planner"]["cem"].pop("stop_cost")
    assert c["planner"].pop("warm_start") == "none"
    assert c["planner"].pop("reextract") is False
    assert c["planner"].pop("fine_iterations") == 0
    old = hashlib.sha256(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()[:16]
    assert R.config_hash(cfg) == old
    assert R.config_hash(_compose(["task=rope_fold", "cloud.cost=chamfer"])) != old
    assert R.config_hash(_compose(["task=rope_fold", "planner.cem.stop_cost=0.01"])) != old
    assert R.config_hash(_compose(["task=rope_fold", "planner.warm_start=scripted"])) != old
    assert R.config_hash(_compose(["task=rope_fold", "planner.mode=mpc", "planner.replan_every=5"])) != \
        R.config_hash(_compose(["task=rope_fold", "planner.mode=mpc", "planner.replan_every=5",
                                "planner.reextract=true"]))
    coarse = ["task=cloth_side_fold", "planner.model=coarse", "planner.coarse_dim=6"]
    assert R.config_hash(_compose(coarse)) != R.config_hash(_compose(coarse + ["planner.fine_iterations=1"]))


def test_custom_cloud_goal_plans_by_its_own_cloud(tmp_path, side16):
    """task=custom with goal_points: cloud.cost=chamfer plans by the Chamfer distance to
    the file's cloud; fitted (or null) by the distance to its fit."""
    from experiments import run as R

    t = side16
    cloud = top_view_cloud(t.subgoals[-1].goal_q, t.faces, 800, noise=0.002, seed=0)
    p = tmp_path / "cloud.npz"
    np.savez(p, rest_q=t.rest_q, faces=t.faces, goal_points=cloud)
    for cost, kind in (("chamfer", VisibleChamfer), ("fitted", MeanParticleDistance)):
        cfg = _compose(["task=custom", f"goal_file={p}", f"cloud.cost={cost}"])
        custom = R.read_custom_goal(cfg)
        R.check_cloud(cfg, R.planner_spec(cfg))
        task = R.cloud_goals(cfg, R.build_task(cfg, "cpu", custom), custom)
        metric = task.subgoals[0].make_metric(task.start_q)
        assert isinstance(metric, kind)
        if kind is VisibleChamfer:
            np.testing.assert_array_equal(metric.points, custom[0].goal_points)
    with pytest.raises(ValueError, match="one-subgoal cloth task"):
        chamfer_toward(make_task("cloth_reflective_fold", dim=8), cloud)


def test_study_scores_every_arm_on_the_indexed_metric(tmp_path):
    """Two short plans (the tiny preset) through the study: the cloud arm's final cost is
    its executed state's indexed fold distance, and the table compares it with the
    indexed arm's."""
    from experiments.studies import cloud_plans as S
    from kp_warp.sim.actions import over_all_particles

    out = tmp_path / "study"
    assert S.main(["preset=tiny", f"dir={out}", "seeds=1", "tasks=cloth_side_fold", "arms=indexed,chamfer"]) == 0
    with open(out / "cloud_plans.csv") as f:
        rows = {r["arm"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"indexed", "chamfer"}

    rec = json.loads((out / "cells" / "cloud__cloth_side_fold__nominal__chamfer__seed0.json").read_text())
    r = rec["results"]
    assert r["cloud"]["cost"] == "chamfer" and r["cloud"]["subgoals"][0]["fit_error_mean_m"] > 0
    t = make_task("cloth_side_fold", dim=int(round(np.sqrt(r["particles"]))))
    acts = over_all_particles(np.asarray(r["actions"]), np.asarray(r["pick_particles"]), t.model.particle_count)
    sim = t.simulator(1)
    try:
        final = sim.rollout(t.start_q, acts[None], None).final_q
    finally:
        sim.close()
    true = t.subgoals[-1].make_metric(t.start_q)(final)[0]
    assert r["final_cost"] == pytest.approx(true, rel=1e-5)
    assert float(rows["chamfer"]["ratio_to_indexed"]) == pytest.approx(
        r["final_cost"] / float(rows["indexed"]["final_cost"]))
    assert "| cloth_side_fold | chamfer |" in (out / "cloud_plans.md").read_text()


def test_scripted_plan_toward_the_cloud_folds_like_the_indexed_one(tmp_path):
    """The diagonal fold at the sweep preset (40 x 40, the paper's cloth), scripted: the
    plan made from a 2000-point top-view cloud's fit folds where the indexed goal's plan
    does, within 1.2x of its cost on the indexed metric (the target; measured 0.0150
    against 0.0209 m, key particles at most 2 spacings apart)."""
    from experiments.studies import cloud_plans as S

    out = tmp_path / "study"
    assert S.main(["planner=scripted", f"dir={out}", "seeds=1", "tasks=cloth_diagonal_fold",
                   "arms=indexed,fitted"]) == 0
    with open(out / "cloud_plans.csv") as f:
        rows = {r["arm"]: r for r in csv.DictReader(f)}
    assert rows["indexed"]["folded"] == "True" and rows["fitted"]["folded"] == "True", rows
    assert float(rows["fitted"]["ratio_to_indexed"]) <= 1.2
    assert float(rows["fitted"]["fit_error_mean_m"]) < 0.005
    assert float(rows["fitted"]["key_offset_max_spacings"]) <= 2.01


@pytest.mark.parametrize("task", [
    "cloth_side_fold",
    pytest.param("cloth_diagonal_fold", marks=pytest.mark.xfail(
        strict=True, reason="camera clouds of the diagonal fold are fitted 10.6 mm from the true goal on "
                            "average (seed 0), with a fifth key particle; the scripted plan ends at 2.0x the "
                            "indexed plan's cost, unfolded")),
])
def test_scripted_plan_toward_a_camera_cloud_ends_like_the_indexed_one(tmp_path, task):
    """The whole pipeline from a cloud made another way than the fit's renderer
    (``generator=camera``: per-column top-most surface samples, 2000 points, 2 mm noise):
    the fit within 1 cm of the true goal on average, the same number of key particles, and
    the scripted plan within 1.2x of the indexed plan's cost, folded where it folds. The side
    fold at the sweep preset folds on neither arm (0.137 m on both)."""
    from experiments.studies import cloud_plans as S

    out = tmp_path / "study"
    assert S.main(["planner=scripted", f"dir={out}", "seeds=1", f"tasks={task}", "arms=indexed,fitted",
                   "generator=camera", "plot=false"]) == 0
    with open(out / "cloud_plans.csv") as f:
        rows = {r["arm"]: r for r in csv.DictReader(f)}
    assert float(rows["fitted"]["fit_error_mean_m"]) < 0.01
    assert rows["fitted"]["n_key_particles"] == rows["indexed"]["n_key_particles"]
    assert float(rows["fitted"]["ratio_to_indexed"]) <= 1.2
    assert rows["fitted"]["folded"] == rows["indexed"]["folded"]
