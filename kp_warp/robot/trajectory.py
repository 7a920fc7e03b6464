"""Plan -> verified Panda joint trajectory, and its files.

Pipeline: plan (sim frame) -> Cartesian waypoints (robot frame) -> densified waypoints
-> chunked, seeded IK -> bisection wherever a joint would step more than the limit ->
time stamps under the velocity limits -> checks -> atomic writes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kp_warp.robot import ik as ik_mod
from kp_warp.robot.panda import (QD_MAX, QDD_MAX, Q_MAX, Q_MIN, Q_READY, joint_limit_margin,
                                 load_panda_chain)
from kp_warp.robot.timing import (joint_velocities, stretch_to_acceleration_limits,
                                  time_parameterise, time_stamps, waypoint_accelerations)
from kp_warp.robot.waypoints import (KIND_NAMES, GraspParams, Plan, SimToRobot, TablePose,
                                     Waypoints, densify, plan_to_waypoints)

POS_TARGET_M = 1e-3
"""FK position target for every waypoint, metres."""
ROT_TARGET_RAD = float(np.radians(1.0))
"""FK orientation target for every waypoint, radians."""


class TrajectoryCheckError(ValueError):
    """A trajectory that misses a target (FK error, joint limits, joint step)."""


@dataclass
class TrajectoryParams:
    """Waypoint spacing and timing.

    Attributes:
        max_cartesian_step_m: largest TCP move between consecutive waypoints, metres.
        max_joint_step_rad: largest joint move between consecutive waypoints, radians;
            segments over it are bisected in Cartesian space and re-solved.
        max_refinements: bisection rounds before giving up.
        velocity_scale: fraction of Franka's joint velocity limits used, (0, 1].
        acceleration_scale: fraction of Franka's joint acceleration limits used, (0, 1].
    """

    max_cartesian_step_m: float = 0.005
    max_joint_step_rad: float = 0.1
    max_refinements: int = 8
    velocity_scale: float = 0.5
    acceleration_scale: float = 0.3


@dataclass
class PandaTrajectory:
    """A time-stamped joint trajectory and what it was checked against.

    Attributes:
        t: (M,) time stamps, seconds.
        q: (M, 7) joint angles, radians.
        gripper: (M,) gripper state reached at each waypoint, 1 closed, 0 open.
        target_pos: (M, 3) TCP targets, robot frame, metres.
        target_rot: (3, 3) TCP target orientation (gripper down).
        fk_pos: (M, 3) TCP positions by FK of `q`, metres.
        pos_error: (M,) FK position errors, metres.
        rot_error: (M,) FK orientation errors, radians.
        kind: (M,) waypoint kinds (indices into `KIND_NAMES`).
        pick: (M,) pick index of each waypoint, -1 if none.
        stop: (M,) bool, the arm is at rest at this waypoint.
        frame: the sim-to-robot map used.
        ik_seconds: wall time spent in IK, seconds.
    """

    t: np.ndarray
    q: np.ndarray
    gripper: np.ndarray
    target_pos: np.ndarray
    target_rot: np.ndarray
    fk_pos: np.ndarray
    pos_error: np.ndarray
    rot_error: np.ndarray
    kind: np.ndarray
    pick: np.ndarray
    stop: np.ndarray
    frame: SimToRobot
    ik_seconds: float

    def summary(self) -> dict:
        """The figures of ``panda_summary.json``."""
        steps = np.abs(np.diff(self.q, axis=0))
        return {
            "n_waypoints": int(self.q.shape[0]),
            "n_picks": int(self.pick.max(initial=-1) + 1),
            "duration_s": float(self.t[-1]),
            "max_fk_position_error_m": float(self.pos_error.max()),
            "max_fk_orientation_error_rad": float(self.rot_error.max()),
            "min_joint_limit_margin_rad": float(joint_limit_margin(self.q).min()),
            "max_joint_step_rad": float(steps.max(initial=0.0)),
            "max_velocity_fraction": float((np.abs(joint_velocities(self.q, self.t))
                                            / QD_MAX).max(initial=0.0)),
            "max_waypoint_acceleration_fraction": float(
                (np.abs(waypoint_accelerations(self.q, self.t)) / QDD_MAX)
                .max(initial=0.0)),
            "ik_seconds": self.ik_seconds,
            "sim_to_robot": self.frame.as_dict(),
        }


def _with_detail(err: ik_mod.UnreachableWaypointError, wp: Waypoints) -> ValueError:
    i = err.index
    name = KIND_NAMES[wp.kind[i]]
    on_way = not wp.stop[i] and name != "follow"  # a point inserted by densify
    detail = (f"{'on the way to the ' if on_way else ''}{name} waypoint of pick "
              f"{wp.pick[i]}")
    return ik_mod.UnreachableWaypointError(i, err.pos, err.rot, err.pos_error,
                                           err.rot_error, detail)


def _insert_midpoints(wp: Waypoints, q: np.ndarray, after: np.ndarray, chain, home_q,
                      ik_params) -> tuple[Waypoints, np.ndarray]:
    """Bisect segments ``after[k] -> after[k] + 1``; solve each midpoint from its left end."""
    mid = 0.5 * (wp.pos[after] + wp.pos[after + 1])
    qm, pe, re = ik_mod.solve_batch(chain, mid, wp.rot, q[after], home_q, ik_params)
    bad = np.flatnonzero((pe >= ik_params.pos_tolerance_m) | (re >= ik_params.rot_tolerance_rad))
    if bad.size:
        k = int(bad[0])
        j = int(after[k]) + 1
        raise ik_mod.UnreachableWaypointError(
            j + k, mid[k], wp.rot, pe[k], re[k],
            f"midpoint before {KIND_NAMES[wp.kind[j]]} waypoint of pick {wp.pick[j]}")
    ins = after + 1
    new = Waypoints(
        pos=np.insert(wp.pos, ins, mid, axis=0),
        gripper=np.insert(wp.gripper, ins, wp.gripper[after]),
        kind=np.insert(wp.kind, ins, wp.kind[after + 1]),
        pick=np.insert(wp.pick, ins, wp.pick[after + 1]),
        stop=np.insert(wp.stop, ins, False),
        rot=wp.rot,
    )
    return new, np.insert(q, ins, qm, axis=0)


def solve_waypoints(
    wp: Waypoints,
    home_q: np.ndarray,
    ik_params: ik_mod.IKParams,
    max_joint_step_rad: float,
    max_refinements: int,
    chain=None,
) -> tuple[Waypoints, np.ndarray]:
    """IK for every waypoint, refined until no joint steps over `max_joint_step_rad`.

    Returns:
        The (possibly refined) waypoints and their (W, 7) joint angles, radians.

    Raises:
        UnreachableWaypointError: a waypoint IK cannot reach.
        TrajectoryCheckError: a joint jump that bisection does not remove.
    """
    chain = chain if chain is not None else load_panda_chain(device=ik_params.device)
    try:
        q, _, _ = ik_mod.solve_sequence(chain, wp.pos, wp.rot, home_q, home_q, ik_params)
    except ik_mod.UnreachableWaypointError as e:
        raise _with_detail(e, wp) from None
    # The gripper closes and opens in place: keep the arm exactly still meanwhile.
    for j in range(1, len(wp)):
        if np.array_equal(wp.pos[j], wp.pos[j - 1]):
            q[j] = q[j - 1]
    for _ in range(max_refinements):
        steps = np.abs(np.diff(q, axis=0)).max(axis=1)
        after = np.flatnonzero(steps > max_joint_step_rad)
        if after.size == 0:
            return wp, q
        wp, q = _insert_midpoints(wp, q, after, chain, home_q, ik_params)
    steps = np.abs(np.diff(q, axis=0)).max(axis=1)
    if steps.max(initial=0.0) > max_joint_step_rad:
        j = int(steps.argmax())
        raise TrajectoryCheckError(
            f"joint step {steps[j]:.3f} rad between waypoints {j} and {j + 1} (targets "
            f"{wp.pos[j].round(4).tolist()} -> {wp.pos[j + 1].round(4).tolist()} m) "
            f"exceeds {max_joint_step_rad} rad after {max_refinements} bisections")
    return wp, q


def plan_to_trajectory(
    plan: Plan,
    table: TablePose | None = None,
    grasp: GraspParams | None = None,
    ik_params: ik_mod.IKParams | None = None,
    params: TrajectoryParams | None = None,
) -> PandaTrajectory:
    """Turn an executed plan into a verified, time-stamped Panda joint trajectory.

    Args:
        plan: the plan, sim frame.
        table: object pose on the table (defaults: 30 cm object, 0.5 m in front).
        grasp: grasp parameters.
        ik_params: IK settings.
        params: waypoint spacing and timing.

    Returns:
        The trajectory, checked against the FK, joint-limit and joint-step targets.

    Raises:
        UnreachableWaypointError: a waypoint IK cannot reach (names index and pose).
        TrajectoryCheckError: a target missed.
    """
    table, grasp = table or TablePose(), grasp or GraspParams()
    ik_params, params = ik_params or ik_mod.IKParams(), params or TrajectoryParams()
    frame = SimToRobot(table.resolve_scale(plan.rest_q), table.rotation(),
                       np.asarray(table.centre_m, np.float64))
    home_q = np.asarray(grasp.home_q if grasp.home_q is not None else Q_READY, np.float64)
    if np.any(joint_limit_margin(home_q) < 0):
        raise ValueError(f"home_q {home_q.tolist()} is outside the joint limits")
    chain = load_panda_chain(device=ik_params.device)
    home_pos, _ = ik_mod.forward_kinematics(chain, home_q[None])
    wp = plan_to_waypoints(plan, frame, grasp, home_pos[0])
    wp = densify(wp, params.max_cartesian_step_m)

    t0 = time.perf_counter()
    with ik_mod.torch_threads(ik_params.torch_threads):
        wp, q = solve_waypoints(wp, home_q, ik_params, params.max_joint_step_rad,
                                params.max_refinements, chain)
    ik_seconds = time.perf_counter() - t0

    fk_pos, _ = ik_mod.forward_kinematics(chain, q)
    pos_err, rot_err = ik_mod.pose_errors(chain, q, wp.pos, wp.rot)
    for name in ("velocity_scale", "acceleration_scale"):
        if not 0.0 < getattr(params, name) <= 1.0:
            raise ValueError(f"{name} must be in (0, 1], got {getattr(params, name)}")
    durations = time_parameterise(q, wp.gripper, wp.stop, params.velocity_scale * QD_MAX,
                                  params.acceleration_scale * QDD_MAX, grasp.gripper_dwell_s)
    t = time_stamps(stretch_to_acceleration_limits(q, durations, QDD_MAX))
    traj = PandaTrajectory(t=t, q=q, gripper=wp.gripper, target_pos=wp.pos,
                           target_rot=wp.rot, fk_pos=fk_pos, pos_error=pos_err,
                           rot_error=rot_err, kind=wp.kind, pick=wp.pick, stop=wp.stop, frame=frame,
                           ik_seconds=ik_seconds)
    check_trajectory(traj, params.max_joint_step_rad)
    return traj


def check_trajectory(traj: PandaTrajectory, max_joint_step_rad: float = 0.1) -> None:
    """Raise `TrajectoryCheckError` unless every target holds."""
    problems = []
    if traj.pos_error.max() > POS_TARGET_M:
        problems.append(f"FK position error {traj.pos_error.max():.2e} m > {POS_TARGET_M}")
    if traj.rot_error.max() > ROT_TARGET_RAD:
        problems.append(f"FK orientation error {traj.rot_error.max():.2e} rad")
    if np.any(traj.q < Q_MIN) or np.any(traj.q > Q_MAX):
        problems.append("joint outside the real Franka limits")
    step = float(np.abs(np.diff(traj.q, axis=0)).max(initial=0.0))
    if step > max_joint_step_rad:
        problems.append(f"joint step {step:.3f} rad > {max_joint_step_rad}")
    if np.any(np.diff(traj.t) <= 0):
        problems.append("time stamps do not increase")
    else:
        if np.any(np.abs(joint_velocities(traj.q, traj.t)) > QD_MAX * (1 + 1e-9)):
            problems.append("joint velocity over Franka's limits")
        if np.any(np.abs(waypoint_accelerations(traj.q, traj.t)) > QDD_MAX * (1 + 1e-6)):
            problems.append("joint acceleration over Franka's limits")
    if problems:
        raise TrajectoryCheckError("; ".join(problems))


def _plot(traj: PandaTrajectory, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(8, 1, figsize=(9, 12), sharex=True)
    for j in range(7):
        ax = axes[j]
        ax.plot(traj.t, traj.q[:, j], lw=1)
        for lim in (Q_MIN[j], Q_MAX[j]):
            ax.axhline(lim, color="r", ls="--", lw=0.6)
        ax.set_ylabel(f"q{j + 1} [rad]")
    axes[7].step(traj.t, traj.gripper, where="post")
    axes[7].set_ylabel("gripper")
    axes[7].set_xlabel("t [s]")
    fig.suptitle("Panda joint trajectory (dashed: Franka joint limits)")
    fig.tight_layout()
    fig.savefig(path, dpi=80, format="png")  # into memory: write_trajectory writes it
    plt.close(fig)


def write_trajectory(run_dir: Path | str, traj: PandaTrajectory) -> dict[str, Path]:
    """Write the trajectory files into `run_dir`, each atomically (``kp_warp.io``).

    Files: ``panda_trajectory.npz``, ``panda_trajectory.csv`` (t, q1..q7, gripper),
    ``panda_summary.json``, ``panda_joints.png``. All are rendered in memory first, so a
    failure while rendering writes none of them.

    Returns:
        Name -> final path.
    """
    from io import BytesIO, StringIO

    from kp_warp.io import atomic_write_bytes, json_bytes

    run_dir = Path(run_dir)
    npz = BytesIO()
    np.savez(npz, t=traj.t, q=traj.q, gripper=traj.gripper,
             target_pos=traj.target_pos, target_rot=traj.target_rot,
             fk_pos=traj.fk_pos, pos_error=traj.pos_error,
             rot_error=traj.rot_error, kind=traj.kind, pick=traj.pick, stop=traj.stop,
             kind_names=np.array(KIND_NAMES), q_min=Q_MIN, q_max=Q_MAX,
             sim_to_robot_scale=traj.frame.scale,
             sim_to_robot_rotation=traj.frame.rotation,
             sim_to_robot_translation=traj.frame.translation)
    table = StringIO()
    np.savetxt(table, np.column_stack([traj.t, traj.q, traj.gripper]), delimiter=",",
               header="t,q1,q2,q3,q4,q5,q6,q7,gripper", comments="",
               fmt=["%.6f"] + ["%.8f"] * 7 + ["%d"])
    png = BytesIO()
    _plot(traj, png)
    files = {
        "panda_trajectory.npz": npz.getvalue(),
        "panda_trajectory.csv": table.getvalue().encode(),
        "panda_summary.json": json_bytes(traj.summary()) + b"\n",
        "panda_joints.png": png.getvalue(),
    }
    return {n: atomic_write_bytes(run_dir / n, data) for n, data in files.items()}
