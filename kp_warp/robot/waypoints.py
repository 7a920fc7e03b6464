"""From a plan (sim frame) to Cartesian gripper waypoints (robot frame).

Stage: results -> robot trajectory. Reads the ``plan.npz`` that a task run writes; no
torch here.

Sim frame: metres, y up, ground at y = 0, object centred at the origin in x-z.
Robot frame: the Panda base frame, metres, z up.

The mapping is ``p_robot = scale * R @ p_sim + t`` with
``R = Rot_z(yaw) @ R_YUP_TO_ZUP``: sim x stays x, sim z becomes -y, sim y (up) becomes z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

R_YUP_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""(3, 3) rotation taking the y-up sim frame to a z-up frame (+90 deg about x)."""

# Waypoint kinds, stored as small ints in the trajectory files.
HOME, TRANSIT, APPROACH, GRASP, CLOSE, FOLLOW, OPEN, RETREAT = range(8)
KIND_NAMES = ("home", "transit", "approach", "grasp", "close", "follow", "open", "retreat")


@dataclass
class Plan:
    """A plan as executed in simulation (the contents of ``plan.npz``).

    Attributes:
        actions: (T, 4) float32 normalised actions in [-1, 1].
        pick_particles: (T,) int64 particle held during action t, -1 for none.
        deltas: (T, 3) float32 displacement of the held particle per sim step, metres.
        action_repeat: sim steps per action.
        dt: seconds per sim step.
        states: (T + 1, N, 3) float32 particle positions at action boundaries, metres.
        rest_q: (N, 3) float32 rest positions, metres.
        goal_q: (N, 3) float32 goal positions, metres.
        kind: 'rope' or 'cloth'.
    """

    actions: np.ndarray
    pick_particles: np.ndarray
    deltas: np.ndarray
    action_repeat: int
    dt: float
    states: np.ndarray
    rest_q: np.ndarray
    goal_q: np.ndarray
    kind: str

    @property
    def action_count(self) -> int:
        return int(self.pick_particles.shape[0])


def load_plan(path: Path | str) -> Plan:
    """Read a ``plan.npz`` and check its shapes.

    Raises:
        ValueError: when arrays are missing or their shapes disagree.
    """
    with np.load(path, allow_pickle=False) as z:
        keys = ("actions", "pick_particles", "deltas", "action_repeat", "dt", "states",
                "rest_q", "goal_q", "kind")
        missing = [k for k in keys if k not in z.files]
        if missing:
            raise ValueError(f"{path}: plan is missing {missing}")
        plan = Plan(
            actions=np.asarray(z["actions"], np.float32),
            pick_particles=np.asarray(z["pick_particles"], np.int64).reshape(-1),
            deltas=np.asarray(z["deltas"], np.float32),
            action_repeat=int(z["action_repeat"]),
            dt=float(z["dt"]),
            states=np.asarray(z["states"], np.float32),
            rest_q=np.asarray(z["rest_q"], np.float32),
            goal_q=np.asarray(z["goal_q"], np.float32),
            kind=str(z["kind"]),
        )
    t = plan.action_count
    n = plan.rest_q.shape[0]
    if plan.deltas.shape != (t, 3) or plan.states.shape != (t + 1, n, 3):
        raise ValueError(
            f"{path}: inconsistent plan shapes: pick_particles {(t,)}, deltas "
            f"{plan.deltas.shape}, states {plan.states.shape}, rest_q {plan.rest_q.shape}"
        )
    if plan.pick_particles.max(initial=-1) >= n:
        raise ValueError(f"{path}: pick_particles index >= particle count {n}")
    return plan


@dataclass
class TablePose:
    """Where the object lies in front of the robot, and how large.

    Attributes:
        centre_m: (3,) robot-frame position of the sim origin (object centre on the
            table surface), metres.
        yaw_rad: rotation of the object about the robot z axis, radians.
        object_size_m: target side of the object (largest x-z extent of ``rest_q``),
            metres; 0.30 as in the paper's real-robot demo. Used when `scale` is None.
        scale: explicit sim-to-robot scale factor; overrides `object_size_m`.
    """

    centre_m: tuple[float, float, float] = (0.5, 0.0, 0.0)
    yaw_rad: float = 0.0
    object_size_m: float = 0.30
    scale: float | None = None

    def rotation(self) -> np.ndarray:
        """(3, 3) sim-to-robot rotation."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_YUP_TO_ZUP

    def resolve_scale(self, rest_q: np.ndarray) -> float:
        """Sim-to-robot scale, from `scale` or from `object_size_m` and the rest shape."""
        if self.scale is not None:
            return float(self.scale)
        extent = np.ptp(np.asarray(rest_q, np.float64)[:, [0, 2]], axis=0).max()
        if extent <= 0:
            raise ValueError("rest_q has zero x-z extent; give TablePose.scale")
        return float(self.object_size_m / extent)


@dataclass
class SimToRobot:
    """The explicit map ``p_robot = scale * rotation @ p_sim + translation``.

    Attributes:
        scale: dimensionless.
        rotation: (3, 3) rotation matrix.
        translation: (3,) metres.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def points(self, p_sim: np.ndarray) -> np.ndarray:
        """(..., 3) sim positions (m) -> (..., 3) robot positions (m)."""
        return self.scale * np.asarray(p_sim, np.float64) @ self.rotation.T + self.translation

    def vectors(self, v_sim: np.ndarray) -> np.ndarray:
        """(..., 3) sim displacements (m) -> (..., 3) robot displacements (m)."""
        return self.scale * np.asarray(v_sim, np.float64) @ self.rotation.T

    def as_dict(self) -> dict:
        return {"scale": self.scale, "rotation": self.rotation.tolist(),
                "translation_m": self.translation.tolist()}


@dataclass
class GraspParams:
    """How the gripper reaches, holds and leaves a particle.

    Attributes:
        approach_height_m: height of the approach pose above the grasp point, metres.
        retreat_height_m: height of the retreat pose above the release point, metres.
        grasp_height_offset_m: TCP offset above the particle when grasping, metres.
        min_tcp_height_m: lowest TCP height above the table; a real gripper can grasp
            only close to, not through, the table, so every target is clamped here.
        gripper_yaw_rad: fixed rotation of the down-pointing gripper about z, radians.
        gripper_dwell_s: time the gripper is given to close or open, seconds.
        home_q: (7,) joint angles where the trajectory starts and ends, radians; the
            Franka ready pose when None.
    """

    approach_height_m: float = 0.10
    retreat_height_m: float = 0.10
    grasp_height_offset_m: float = 0.0
    min_tcp_height_m: float = 0.005
    gripper_yaw_rad: float = 0.0
    gripper_dwell_s: float = 0.5
    home_q: tuple[float, ...] | None = None


@dataclass
class Waypoints:
    """Cartesian TCP waypoints in the robot frame.

    Attributes:
        pos: (W, 3) TCP positions, metres.
        gripper: (W,) 1 closed, 0 open, the state reached at this waypoint.
        kind: (W,) int waypoint kind (index into `KIND_NAMES`).
        pick: (W,) int index of the pick (0, 1, ...) the waypoint belongs to, -1 if none.
        stop: (W,) bool, the arm comes to rest here (corners of the Cartesian path).
        rot: (3, 3) TCP orientation shared by all waypoints (gripper points down).
    """

    pos: np.ndarray
    gripper: np.ndarray
    kind: np.ndarray
    pick: np.ndarray
    stop: np.ndarray
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __len__(self) -> int:
        return int(self.pos.shape[0])


def down_rotation(yaw_rad: float) -> np.ndarray:
    """(3, 3) TCP orientation with its z axis pointing down, turned by `yaw_rad` about z."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rz @ np.diag([1.0, -1.0, -1.0])


def pick_segments(pick_particles: np.ndarray) -> list[tuple[int, int, int]]:
    """Split the action sequence into holds.

    A hold is a run of consecutive actions with the same particle >= 0; it is released
    when the next action picks a different particle or none.

    Returns:
        list of (particle, first_action, last_action + 1).
    """
    holds: list[tuple[int, int, int]] = []
    t = 0
    p = np.asarray(pick_particles).reshape(-1)
    while t < p.shape[0]:
        if p[t] < 0:
            t += 1
            continue
        end = t
        while end < p.shape[0] and p[end] == p[t]:
            end += 1
        holds.append((int(p[t]), t, end))
        t = end
    return holds


def held_path(plan: Plan, particle: int, t0: int, t1: int) -> np.ndarray:
    """The held particle's path in actions t0..t1-1, one point per sim step, sim frame.

    A held particle is kinematic: every substep moves it by its share of the action's
    per-step delta and clamps each axis to the picker's box (``kernels.picking.
    held_position``). Clamping a constant increment every substep is clamping the running
    sum, so after k steps of an action each axis is at p0 + k d, stopped at the wall where
    it reaches one: the wall is then where the action ends (``plan.states``). One axis can
    stop mid-action while the others go on, so the path bends inside the action, which a
    straight line between the action boundaries would cut.

    Returns:
        ((t1 - t0) * action_repeat, 3) metres.
    """
    p = plan.states[t0:t1 + 1, particle].astype(np.float64)                 # (A + 1, 3)
    d = plan.deltas[t0:t1].astype(np.float64)                                # (A, 3) per step
    k = np.arange(1, plan.action_repeat + 1, dtype=np.float64)[None, :, None]
    free = p[:-1, None, :] + k * d[:, None, :]                               # (A, R, 3) unclamped
    end = p[1:, None, :]
    # moving up an axis it stops at the action's end value, moving down likewise; an axis
    # with no delta can only have been put back inside the box at the first substep
    path = np.where(d[:, None, :] > 0, np.minimum(free, end),
                    np.where(d[:, None, :] < 0, np.maximum(free, end), end))
    path[:, -1] = p[1:]
    return path.reshape(-1, 3)


def plan_to_waypoints(
    plan: Plan, frame: SimToRobot, grasp: GraspParams, home_pos: np.ndarray
) -> Waypoints:
    """Waypoints for every hold: approach, descend, close, follow deltas, open, retreat.

    The TCP follows the held particle from the grasp point, one waypoint per sim step
    (:func:`held_path`: where the simulator moved it, the picker's workspace box included).
    Transit between holds is a straight line from one retreat to the next approach.

    Args:
        plan: the executed plan, sim frame.
        frame: sim-to-robot map.
        grasp: grasp parameters.
        home_pos: (3,) TCP position of the home pose, robot frame, metres.

    Returns:
        Waypoints starting and ending at `home_pos`.
    """
    table_z = float(frame.translation[2])
    z_min = table_z + grasp.min_tcp_height_m
    up = np.array([0.0, 0.0, 1.0])
    pos: list[np.ndarray] = [np.asarray(home_pos, np.float64)]
    gripper, kind, pick = [0], [HOME], [-1]

    def add(p: np.ndarray, g: int, k: int, i: int) -> None:
        pos.append(p)
        gripper.append(g)
        kind.append(k)
        pick.append(i)

    for i, (particle, t0, t1) in enumerate(pick_segments(plan.pick_particles)):
        grasp_p = frame.points(plan.states[t0, particle]) + grasp.grasp_height_offset_m * up
        grasp_p[2] = max(grasp_p[2], z_min)
        add(grasp_p + grasp.approach_height_m * up, 0, APPROACH, i)
        add(grasp_p, 0, GRASP, i)
        add(grasp_p.copy(), 1, CLOSE, i)
        follow = frame.points(held_path(plan, particle, t0, t1)) + grasp.grasp_height_offset_m * up
        follow[:, 2] = np.maximum(follow[:, 2], z_min)
        for p in follow:
            add(p, 1, FOLLOW, i)
        release = pos[-1].copy()
        add(release, 0, OPEN, i)
        add(release + grasp.retreat_height_m * up, 0, RETREAT, i)
    add(np.asarray(home_pos, np.float64).copy(), 0, HOME, -1)
    return Waypoints(
        pos=np.stack(pos),
        gripper=np.asarray(gripper, np.int64),
        kind=np.asarray(kind, np.int64),
        pick=np.asarray(pick, np.int64),
        stop=np.asarray(kind) != FOLLOW,
        rot=down_rotation(grasp.gripper_yaw_rad),
    )


def densify(wp: Waypoints, max_step_m: float) -> Waypoints:
    """Insert evenly spaced waypoints so no two consecutive ones are over `max_step_m` apart.

    Zero-length moves with an unchanged gripper are dropped (they would carry no time).
    Inserted points take the kind and pick of the segment's end, and the gripper state
    of its start (the gripper only changes at zero-length segments).

    Returns:
        New Waypoints, (W', 3) with W' >= distinct waypoints.
    """
    pos, grip, kind, pick = [wp.pos[0]], [wp.gripper[0]], [wp.kind[0]], [wp.pick[0]]
    stop = [wp.stop[0]]
    for j in range(1, len(wp)):
        d = wp.pos[j] - pos[-1]
        dist = float(np.linalg.norm(d))
        if dist < 1e-9 and wp.gripper[j] == grip[-1]:
            continue
        n = max(1, math.ceil(dist / max_step_m))
        start = pos[-1]
        for k in range(1, n):
            pos.append(start + d * (k / n))
            grip.append(grip[-1])
            kind.append(wp.kind[j])
            pick.append(wp.pick[j])
            stop.append(False)
        pos.append(wp.pos[j])
        grip.append(wp.gripper[j])
        kind.append(wp.kind[j])
        pick.append(wp.pick[j])
        stop.append(wp.stop[j])
    return Waypoints(np.stack(pos), np.asarray(grip), np.asarray(kind), np.asarray(pick),
                     np.asarray(stop, bool), wp.rot)
