"""Panda trajectories from plans: model, frames, waypoints, IK targets, files, entry point."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kp_warp.robot import (GraspParams, TablePose, TrajectoryParams, UnreachableWaypointError,
                           load_plan, plan_to_trajectory, write_trajectory)
from kp_warp.robot import panda as P
from kp_warp.robot.synthetic import save_plan, synthetic_cloth_plan
from kp_warp.robot.timing import joint_velocities, waypoint_accelerations
from kp_warp.robot.waypoints import (APPROACH, CLOSE, FOLLOW, GRASP, HOME, OPEN, RETREAT,
                                     SimToRobot, down_rotation, pick_segments,
                                     plan_to_waypoints)

REPO = Path(__file__).resolve().parents[1]
OUTPUT_NAMES = ("panda_trajectory.npz", "panda_trajectory.csv", "panda_summary.json",
                "panda_joints.png")


def _rot_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(B,) angle between rotations a and b (B, 3, 3), radians, via the trace."""
    c = (np.einsum("bij,bij->b", a, b) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


# --- model -------------------------------------------------------------------------------

def test_urdf_chain_matches_dh_table():
    """pytorch-kinematics on the generated URDF equals a plain NumPy DH product."""
    import torch

    q = np.random.default_rng(0).uniform(P.Q_MIN, P.Q_MAX, (64, 7))
    chain = P.load_panda_chain()
    m = chain.forward_kinematics(torch.as_tensor(q)).get_matrix().numpy()
    # pytorch-kinematics parses URDF origins in float32: agreement to ~1e-7 m.
    np.testing.assert_allclose(m, P.mdh_forward_kinematics(q), atol=1e-6)


def test_ready_pose_tcp():
    """Franka's ready pose puts the TCP 0.307 m ahead, 0.487 m up, pointing down."""
    m = P.mdh_forward_kinematics(P.Q_READY)[0]
    np.testing.assert_allclose(m[:3, 3], [0.3069, 0.0, 0.4869], atol=2e-4)
    np.testing.assert_allclose(m[:3, :3], down_rotation(0.0), atol=1e-9)


def test_real_limits_are_franka_published():
    assert np.all(P.Q_MIN < P.Q_MAX)
    assert P.Q_MAX[3] < 0 and P.Q_MIN[5] < 0 < P.Q_MAX[5]
    np.testing.assert_allclose(P.QD_MAX, [2.175] * 4 + [2.61] * 3)
    assert np.all(P.joint_limit_margin(P.Q_READY) > 0)


@pytest.mark.skipif(importlib.util.find_spec("pybullet_data") is None,
                    reason="pybullet not installed (optional cross-check)")
def test_fk_agrees_with_pybullet_panda_urdf():
    """Our DH-built model and pybullet's panda.urdf give the same hand frame."""
    import pybullet_data
    import pytorch_kinematics as pk
    import torch

    text = (Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf").read_bytes()
    theirs = pk.build_serial_chain_from_urdf(text, "panda_hand").to(dtype=torch.float64)
    ours = P.load_panda_chain(P.HAND_LINK)
    q = torch.as_tensor(np.random.default_rng(1).uniform(P.Q_MIN, P.Q_MAX, (64, 7)))
    np.testing.assert_allclose(ours.forward_kinematics(q).get_matrix().numpy(),
                               theirs.forward_kinematics(q).get_matrix().numpy(), atol=1e-6)


# --- frames and waypoints ----------------------------------------------------------------

def test_sim_to_robot_map_is_explicit():
    plan = synthetic_cloth_plan("diagonal", side_m=0.6)
    table = TablePose(centre_m=(0.5, 0.1, 0.02))
    frame = SimToRobot(table.resolve_scale(plan.rest_q), table.rotation(),
                       np.asarray(table.centre_m))
    assert math.isclose(frame.scale, 0.5, rel_tol=1e-6)
    assert math.isclose(np.linalg.det(frame.rotation), 1.0)
    # sim up (+y) is robot up (+z); sim x stays x; sim z becomes -y.
    np.testing.assert_allclose(frame.vectors([0, 1, 0]), [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(frame.vectors([1, 0, 0]), [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(frame.vectors([0, 0, 1]), [0, -0.5, 0], atol=1e-12)
    np.testing.assert_allclose(frame.points([0, 0, 0]), [0.5, 0.1, 0.02])
    side = np.ptp(frame.points(plan.rest_q)[:, :2], axis=0)
    np.testing.assert_allclose(side, [0.30, 0.30], atol=1e-6)
    assert TablePose(scale=2.0).resolve_scale(plan.rest_q) == 2.0


def test_pick_segments_release_on_change_or_none():
    holds = pick_segments(np.array([-1, 5, 5, 7, 7, -1, 5, -1]))
    assert holds == [(5, 1, 3), (7, 3, 5), (5, 6, 7)]


def test_waypoints_approach_grasp_follow_release():
    plan = synthetic_cloth_plan("side")
    grasp = GraspParams(approach_height_m=0.12, retreat_height_m=0.08)
    frame = SimToRobot(0.5, TablePose().rotation(), np.array([0.5, 0.0, 0.0]))
    home = np.array([0.3, 0.0, 0.5])
    wp = plan_to_waypoints(plan, frame, grasp, home)
    assert wp.kind[0] == HOME and wp.kind[-1] == HOME
    for pick, (particle, t0, t1) in enumerate(pick_segments(plan.pick_particles)):
        idx = np.flatnonzero(wp.pick == pick)
        kinds = wp.kind[idx]
        n_follow = (t1 - t0) * plan.action_repeat
        assert list(kinds) == [APPROACH, GRASP, CLOSE] + [FOLLOW] * n_follow + [OPEN, RETREAT]
        p = wp.pos[idx]
        grasp_p = frame.points(plan.states[t0, particle])
        grasp_p[2] = max(grasp_p[2], grasp.min_tcp_height_m)
        np.testing.assert_allclose(p[1], grasp_p, atol=1e-9)
        np.testing.assert_allclose(p[0] - p[1], [0, 0, 0.12], atol=1e-9)
        # Following the deltas ends where the plan put the particle (clamped above table).
        end = frame.points(plan.states[t1, particle])
        end[2] = max(end[2], grasp.min_tcp_height_m)
        np.testing.assert_allclose(p[-2], end, atol=1e-6)
        np.testing.assert_allclose(p[-1] - p[-2], [0, 0, 0.08], atol=1e-9)
        assert list(wp.gripper[idx]) == [0, 0, 1] + [1] * n_follow + [0, 0]
    assert np.all(wp.pos[:, 2] >= grasp.min_tcp_height_m - 1e-12)
    np.testing.assert_allclose(wp.rot[:, 2], [0, 0, -1])  # gripper points down


# --- trajectories on synthetic folds -----------------------------------------------------

@pytest.fixture(scope="module", params=[pytest.param(fold, marks=pytest.mark.xdist_group("robot_folded"))  # planned once
                                        for fold in ("diagonal", "side")])
def folded(request):
    plan = synthetic_cloth_plan(request.param)
    return request.param, plan, plan_to_trajectory(plan)


def test_trajectory_meets_targets(folded):
    fold, plan, traj = folded
    # FK by the NumPy DH reference, not the solver's own FK.
    m = P.mdh_forward_kinematics(traj.q)
    assert np.linalg.norm(m[:, :3, 3] - traj.target_pos, axis=1).max() <= 1e-3
    rot = np.broadcast_to(traj.target_rot, m[:, :3, :3].shape)
    assert _rot_angle(m[:, :3, :3], rot).max() <= math.radians(1.0)
    assert np.all(traj.q >= P.Q_MIN) and np.all(traj.q <= P.Q_MAX)
    assert np.abs(np.diff(traj.q, axis=0)).max() <= 0.1
    assert np.all(np.diff(traj.t) > 0)
    assert np.all(np.abs(joint_velocities(traj.q, traj.t)) <= P.QD_MAX * (1 + 1e-9))
    assert np.all(np.abs(waypoint_accelerations(traj.q, traj.t)) <= P.QDD_MAX * (1 + 1e-6))
    # Starts and ends at home, with the gripper open.
    np.testing.assert_allclose(traj.q[0], P.Q_READY, atol=1e-3)
    assert traj.gripper[0] == 0 and traj.gripper[-1] == 0
    assert traj.summary()["n_picks"] == (1 if fold == "diagonal" else 2)


def test_gripper_closes_and_opens_in_place(folded):
    _, _, traj = folded
    change = np.flatnonzero(np.diff(traj.gripper) != 0)
    assert change.size == 2 * traj.summary()["n_picks"]
    np.testing.assert_array_equal(traj.q[change], traj.q[change + 1])
    assert np.all(np.diff(traj.t)[change] >= GraspParams().gripper_dwell_s)


def test_bisection_keeps_joint_steps_small():
    """Coarse Cartesian spacing plus a tight joint-step bound: bisection inserts points."""
    plan = synthetic_cloth_plan("diagonal", actions_per_pick=4)
    params = TrajectoryParams(max_cartesian_step_m=0.05, max_joint_step_rad=0.02)
    traj = plan_to_trajectory(plan, params=params)
    assert np.abs(np.diff(traj.q, axis=0)).max() <= 0.02
    coarse = plan_to_trajectory(plan, params=TrajectoryParams(max_cartesian_step_m=0.05))
    assert len(traj.q) > len(coarse.q)


# --- files and errors --------------------------------------------------------------------

def test_write_trajectory_files(tmp_path, folded):
    _, _, traj = folded
    write_trajectory(tmp_path, traj)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(OUTPUT_NAMES)
    s = json.loads((tmp_path / "panda_summary.json").read_text())
    for k in ("n_waypoints", "duration_s", "max_fk_position_error_m",
              "max_fk_orientation_error_rad", "min_joint_limit_margin_rad",
              "max_joint_step_rad"):
        assert k in s
    assert s["max_fk_position_error_m"] <= 1e-3 and s["max_joint_step_rad"] <= 0.1
    assert s["min_joint_limit_margin_rad"] >= 0
    with open(tmp_path / "panda_trajectory.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "q1", "q2", "q3", "q4", "q5", "q6", "q7", "gripper"]
    table = np.array(rows[1:], float)
    z = np.load(tmp_path / "panda_trajectory.npz")
    assert table.shape == (s["n_waypoints"], 9)
    np.testing.assert_allclose(table[:, 1:8], z["q"], atol=1e-7)
    np.testing.assert_allclose(table[:, 0], z["t"], atol=1e-6)
    assert math.isclose(z["t"][-1], s["duration_s"])


def test_unreachable_waypoint_names_it_and_writes_nothing(tmp_path):
    from experiments.panda import run_panda

    save_plan(tmp_path / "plan.npz", synthetic_cloth_plan("diagonal"))
    cfg = {"enabled": True, "table": {"centre_m": [1.6, 0.0, 0.0]}}
    with pytest.raises(UnreachableWaypointError) as err:
        run_panda(tmp_path, cfg)
    assert isinstance(err.value, ValueError)
    msg = str(err.value)
    assert f"waypoint {err.value.index}" in msg and "unreachable" in msg
    assert np.array2string(err.value.pos, precision=4, separator=", ") in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.npz"]


def test_plan_file_round_trip_and_shape_check(tmp_path):
    plan = synthetic_cloth_plan("side")
    save_plan(tmp_path / "plan.npz", plan)
    back = load_plan(tmp_path / "plan.npz")
    np.testing.assert_array_equal(back.pick_particles, plan.pick_particles)
    assert back.kind == "cloth" and back.action_repeat == plan.action_repeat
    z = dict(np.load(tmp_path / "plan.npz"))
    z["deltas"] = z["deltas"][:-1]
    np.savez(tmp_path / "bad.npz", **z)
    with pytest.raises(ValueError, match="inconsistent"):
        load_plan(tmp_path / "bad.npz")


# --- configs and entry point -------------------------------------------------------------

def test_robot_config_group_composes():
    from hydra import compose, initialize_config_dir

    from experiments.panda import robot_params, run_panda

    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base=None):
        cfg = compose(config_name="panda", overrides=["run_dir=/nonexistent"])
        table, grasp, ik, traj = robot_params(cfg.robot)
        assert table.object_size_m == 0.30 and ik.chunk_size > 0
        assert traj.max_joint_step_rad == 0.1
        none = compose(config_name="panda", overrides=["run_dir=/x", "robot=none"])
        assert run_panda(Path("/nonexistent"), none.robot) == {}
        # experiments.run includes the same group: robot=none by default, robot=panda on.
        run_cfg = compose(config_name="config", overrides=["robot=panda"])
        assert run_cfg.robot.enabled and robot_params(run_cfg.robot)[0].object_size_m == 0.30
        assert not compose(config_name="config").robot.enabled


def test_plan_without_picks_stays_home():
    plan = synthetic_cloth_plan("diagonal")
    plan.pick_particles[:] = -1
    traj = plan_to_trajectory(plan)
    assert traj.q.shape == (1, 7) and traj.summary()["n_picks"] == 0


def test_entry_point_smoke(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "experiments.panda", f"run_dir={tmp_path}",
                        "synthetic=diagonal", "robot.trajectory.velocity_scale=0.25"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    for n in OUTPUT_NAMES:
        assert (tmp_path / n).is_file()
    s = json.loads((tmp_path / "panda_summary.json").read_text())
    assert s["max_velocity_fraction"] <= 0.25 + 1e-9


def _run_with_panda(tmp_path, overrides):
    """experiments.run with ``overrides`` and robot=panda into ``tmp_path``; checks that it
    succeeded and that every hold of the plan became a pick, and returns the trajectory npz."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "experiments.run", *overrides, "robot=panda", "gif=false",
                        "progress=false", f"hydra.run.dir={tmp_path}"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    plan = load_plan(tmp_path / "plan.npz")
    s = json.loads((tmp_path / "panda_summary.json").read_text())
    assert s["n_picks"] == len(pick_segments(plan.pick_particles)) > 0
    return np.load(tmp_path / "panda_trajectory.npz")


@pytest.mark.slow
@pytest.mark.parametrize("task", ["cloth_diagonal_fold", "cloth_side_fold"])
def test_real_task_run_gives_verified_trajectory(tmp_path, task):
    """experiments.run with robot=panda on a tiny real task run: the plan.npz it writes
    becomes a trajectory that meets the same targets."""
    z = _run_with_panda(tmp_path, [f"task={task}", "planner=scripted", "preset=tiny"])
    m = P.mdh_forward_kinematics(z["q"])
    assert np.linalg.norm(m[:, :3, 3] - z["target_pos"], axis=1).max() <= 1e-3
    rot = np.broadcast_to(z["target_rot"], m[:, :3, :3].shape)
    assert _rot_angle(m[:, :3, :3], rot).max() <= math.radians(1.0)
    assert np.all(z["q"] >= P.Q_MIN) and np.all(z["q"] <= P.Q_MAX)
    assert np.abs(np.diff(z["q"], axis=0)).max() <= 0.1


@pytest.mark.parametrize("name", ["plan_cloth_diagonal_tiny.npz", "plan_cloth_side_tiny.npz"])
def test_recorded_task_plan_gives_verified_trajectory(tmp_path, name):
    """Plans recorded from the project's simulator (tasks cloth_diagonal_fold and
    cloth_side_fold, scripted planner, preset tiny, 144 particles; key particles set to
    the most displaced ones, as the simplifier had not landed yet), via run_panda."""
    from experiments.panda import run_panda

    src = REPO / "tests" / "fixtures" / name
    (tmp_path / "plan.npz").write_bytes(src.read_bytes())
    s = run_panda(tmp_path, {"enabled": True})
    plan = load_plan(src)
    assert s["n_picks"] == len(pick_segments(plan.pick_particles)) > 0
    z = np.load(tmp_path / "panda_trajectory.npz")
    m = P.mdh_forward_kinematics(z["q"])
    assert np.linalg.norm(m[:, :3, 3] - z["target_pos"], axis=1).max() <= 1e-3
    rot = np.broadcast_to(z["target_rot"], m[:, :3, :3].shape)
    assert _rot_angle(m[:, :3, :3], rot).max() <= math.radians(1.0)
    assert np.all(z["q"] >= P.Q_MIN) and np.all(z["q"] <= P.Q_MAX)
    assert np.abs(np.diff(z["q"], axis=0)).max() <= 0.1


def test_held_path_is_the_delta_sum_inside_the_box_and_the_sim_path_at_its_wall():
    """The TCP follows where the simulator moved the held particle: with no clamp that is
    the running sum of the per-step deltas (the old waypoint rule); at the picker's box
    wall it is the clamped path the cloth actually followed."""
    from kp_warp.robot.waypoints import Plan, held_path
    from kp_warp.tasks import make_task

    task = make_task("cloth_diagonal_fold", dim=8, settle_steps=0, use_cache=False)
    a = np.zeros((1, 6, 4))
    a[..., 0] = -0.99
    a[:, :2, 1] = 0.5   # +x, inside the box
    a[:, 2:, 1] = -1.0  # then -x at full speed, into the wall at x = -0.417 m
    res = task.simulator(1).rollout(task.start_q, a, candidates=[0], record=True)
    plan = Plan(actions=a[0].astype(np.float32), pick_particles=res.pick[0].astype(np.int64),
                deltas=res.delta[0], action_repeat=8, dt=0.01, states=res.states[0],
                rest_q=task.start_q.astype(np.float32), goal_q=task.start_q.astype(np.float32), kind="cloth")
    path = held_path(plan, 0, 0, 6)
    assert path.shape == (48, 3)
    summed = task.start_q[0] + np.cumsum(np.repeat(res.delta[0], 8, axis=0), axis=0)
    np.testing.assert_allclose(path[:16], summed[:16], atol=1e-5)
    np.testing.assert_allclose(path[-1], res.final_q[0, 0], atol=1e-6)
    lo = task.model.picker_bounds[0][0]
    assert summed[-1, 0] < lo - 0.05 and path[-1, 0] == pytest.approx(lo, abs=1e-5)


def test_held_path_bends_where_one_axis_meets_the_box_mid_action():
    """The corner carried at full speed in -x and a quarter of it in -z reaches the box's
    x wall (0.139 m out) 13.9 steps in, in the middle of the second 8-step action, and
    goes on in z. The TCP path must be the simulator's own per step: the same rollout
    stepped one sim step per action (action_repeat 1) records every step. A straight line
    between the action boundaries cuts the corner by about 15 mm."""
    from kp_warp.robot.waypoints import Plan, held_path
    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.tasks import make_task

    task = make_task("cloth_diagonal_fold", dim=8, settle_steps=0, use_cache=False)
    a = np.zeros((1, 4, 4))
    a[..., 0] = -0.99
    a[..., 1], a[..., 3] = -1.0, -0.25
    sim = task.simulator(1)
    res = sim.rollout(task.start_q, a, candidates=[0], record=True)
    sim.close()
    plan = Plan(actions=a[0].astype(np.float32), pick_particles=res.pick[0].astype(np.int64),
                deltas=res.delta[0], action_repeat=8, dt=0.01, states=res.states[0],
                rest_q=task.start_q.astype(np.float32), goal_q=task.start_q.astype(np.float32), kind="cloth")
    step = BatchedSimulator(task.model, task.solver, action_repeat=1, workers=1)
    ref = step.rollout(task.start_q, np.repeat(a, 8, axis=1), candidates=[0], record=True).states[0, 1:, 0]
    step.close()
    path = held_path(plan, 0, 0, 4)
    lo = task.model.picker_bounds[0]
    assert ref[12, 0] > lo[0] + 1e-3 and ref[13, 0] == pytest.approx(lo[0], abs=1e-6)   # the wall, mid-action 2
    assert ref[-1, 2] > lo[2] + 0.05                                                   # z goes on
    np.testing.assert_allclose(path, ref, rtol=0, atol=1e-5)
    b = plan.states[:, 0].astype(np.float64)
    line = (b[:-1, None] + (b[1:] - b[:-1])[:, None] * (np.arange(1, 9) / 8)[None, :, None]).reshape(-1, 3)
    assert np.abs(line - ref).max() > 0.01


def _corner_tour_plan(task) -> dict:
    """A plan that holds one corner and drives the picker at full speed into every corner
    of the task's workspace box (the simulator clamps it there), then releases."""
    moves = [(-1, 1, -1), (1, 0, 0), (0, 0, 1), (-1, 0, 0), (0, -1, 0), (1, 0, 0), (0, 0, -1), (-1, 0, 0)]
    acts = [np.array([-0.99, *m], float) for m in moves for _ in range(12)]
    acts.append(np.array([0.99, 0.0, 0.0, 0.0]))
    a = np.array(acts)[None]
    res = task.simulator(1).rollout(task.start_q, a, candidates=[0], record=True)
    return dict(actions=a[0].astype(np.float32), pick_particles=res.pick[0].astype(np.int64), deltas=res.delta[0],
                action_repeat=np.int64(task.action_repeat), dt=np.float64(0.01), states=res.states[0],
                rest_q=task.start_q.astype(np.float32), goal_q=task.start_q.astype(np.float32), kind="cloth")


def test_default_table_pose_reaches_every_corner_of_the_picker_box(tmp_path):
    """No plan can leave the picker's box (kp_warp.tasks.tasks.bound_picker), so a table pose
    that reaches the box's corners reaches any plan. The default pose (0.5 m ahead, cloth
    scaled to 0.30 m) does, for the larger (0.619 m) cloth's box: before the box, a real
    diagonal-fold CEM plan put a waypoint 0.26 m from the base, out of reach."""
    from experiments.panda import run_panda
    from kp_warp.tasks import make_task

    task = make_task("cloth_side_fold", dim=8, settle_steps=0, use_cache=False)
    plan = _corner_tour_plan(task)
    held = plan["states"][:, 0]
    lo, hi = (np.array(b) for b in task.model.picker_bounds)
    # the tour touched all eight corners of the box
    for corner in np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T:
        assert np.min(np.linalg.norm(held - corner, axis=1)) < 1e-4, corner
    np.savez(tmp_path / "plan.npz", **plan)
    s = run_panda(tmp_path, {"enabled": True})
    assert s["n_picks"] == 1
    z = np.load(tmp_path / "panda_trajectory.npz")
    m = P.mdh_forward_kinematics(z["q"])
    assert np.linalg.norm(m[:, :3, 3] - z["target_pos"], axis=1).max() <= 1e-3
    assert np.all(z["q"] >= P.Q_MIN) and np.all(z["q"] <= P.Q_MAX)


def test_real_cem_plan_at_the_sweep_preset_gives_a_trajectory(tmp_path):
    """experiments.run with robot=panda at the defaults on a real CEM(Simple) plan of the
    diagonal fold at the sweep preset's cloth (0.556 m, 40 x 40), with the CEM budget cut to
    8 samples x 2 iterations so that it runs in the suite."""
    z = _run_with_panda(tmp_path, ["task=cloth_diagonal_fold", "planner=cem_simple", "preset=sweep",
                                   "planner.budget.cloth.population=8", "planner.budget.cloth.elites=2",
                                   "planner.budget.cloth.iterations=2"])
    m = P.mdh_forward_kinematics(z["q"])
    assert np.linalg.norm(m[:, :3, 3] - z["target_pos"], axis=1).max() <= 1e-3
