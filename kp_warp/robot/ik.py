"""Batched inverse kinematics for the Panda, on pytorch-kinematics FK and Jacobians.

The solver is damped least squares (Levenberg-Marquardt style) with a null-space term
that pulls the redundant seventh degree of freedom towards one fixed rest posture, and a
projection onto the real joint limits after every step. Because every waypoint's
redundancy is resolved towards the same posture, the solution is a continuous function
of the target, and solutions of neighbouring waypoints stay close.

Waypoints are solved in chunks of ``chunk_size`` rows at once; every row of a chunk is
seeded from the last solution of the chunk before it (the first from the home pose).
pytorch-kinematics' own ``PseudoInverseIK`` shares its seeds across all targets, so it
cannot seed each chunk from the previous solution; hence this small loop.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from kp_warp.robot.panda import Q_MAX, Q_MIN

if TYPE_CHECKING:  # pragma: no cover
    import pytorch_kinematics as pk
    import torch


class UnreachableWaypointError(ValueError):
    """A waypoint that IK could not reach within tolerance, or within the joint limits.

    Attributes:
        index: waypoint index in the (densified) waypoint sequence.
        pos: (3,) target TCP position, robot frame, metres.
        rot: (3, 3) target TCP orientation.
        pos_error: remaining position error, metres.
        rot_error: remaining orientation error, radians.
    """

    def __init__(self, index: int, pos: np.ndarray, rot: np.ndarray, pos_error: float,
                 rot_error: float, detail: str = ""):
        self.index, self.pos, self.rot = int(index), np.asarray(pos), np.asarray(rot)
        self.pos_error, self.rot_error = float(pos_error), float(rot_error)
        p = np.array2string(self.pos, precision=4, separator=", ")
        r = np.array2string(self.rot, precision=3, separator=", ").replace("\n", "")
        msg = (f"waypoint {self.index} unreachable: target position {p} m, orientation "
               f"{r}; best IK error {self.pos_error * 1e3:.2f} mm, "
               f"{np.degrees(self.rot_error):.2f} deg")
        super().__init__(msg + (f" ({detail})" if detail else ""))


@dataclass
class IKParams:
    """Solver settings.

    Attributes:
        chunk_size: waypoints solved together in one batch.
        max_iterations: iterations per chunk before unconverged rows are reported.
        min_iterations: iterations always run, to let the null-space term settle.
        pos_tolerance_m: convergence threshold on position error, metres.
        rot_tolerance_rad: convergence threshold on orientation error, radians.
        damping: damped-least-squares lambda (m or rad).
        max_pos_step_m: clip on the position error fed to one step, metres.
        max_rot_step_rad: clip on the orientation error fed to one step, radians.
        nullspace_gain: fraction of the distance to the rest posture moved per step.
        nullspace_tolerance_rad: iterations go on (up to `max_iterations`) until the
            null-space step is below this, so that chunks seeded differently settle on
            the same redundancy resolution and meet without a joint jump.
        limit_margin_rad: solutions are kept this far inside the real joint limits.
        device: torch device.
        torch_threads: CPU threads for torch during the solve (restored after). One is
            fastest for these small (B, 7) problems; more threads mostly add overhead
            and collapse when the cores are shared. None leaves torch's setting.
    """

    chunk_size: int = 128
    max_iterations: int = 200
    min_iterations: int = 3
    pos_tolerance_m: float = 1e-4
    rot_tolerance_rad: float = 1e-3
    damping: float = 1e-3
    max_pos_step_m: float = 0.05
    max_rot_step_rad: float = 0.2
    nullspace_gain: float = 0.2
    nullspace_tolerance_rad: float = 1e-4
    limit_margin_rad: float = 0.01
    device: str = "cpu"
    torch_threads: int | None = 1


@contextmanager
def torch_threads(n: int | None):
    """Run the block with `n` torch CPU threads (None: unchanged), then restore."""
    import torch

    old = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def rotation_error(r_target: "torch.Tensor", r_current: "torch.Tensor") -> "torch.Tensor":
    """Axis-angle vector taking `r_current` to `r_target`, in the base frame.

    Args:
        r_target: (B, 3, 3) rotations.
        r_current: (B, 3, 3) rotations.

    Returns:
        (B, 3) rotation vectors, radians (exact away from 180 degrees).
    """
    import torch

    r = r_target @ r_current.transpose(1, 2)
    v = 0.5 * torch.stack(
        [r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], dim=1
    )
    s = v.norm(dim=1, keepdim=True)
    c = 0.5 * (r.diagonal(dim1=1, dim2=2).sum(dim=1, keepdim=True) - 1.0)
    angle = torch.atan2(s, c)
    return torch.where(s > 1e-12, v * angle / s.clamp_min(1e-12), v)


def forward_kinematics(chain: "pk.SerialChain", q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP poses of joint configurations.

    Args:
        chain: serial chain ending at the TCP.
        q: (B, 7) joint angles, radians.

    Returns:
        (B, 3) positions in metres and (B, 3, 3) rotations, robot base frame.
    """
    import torch

    with torch.no_grad():
        m = chain.forward_kinematics(torch.as_tensor(q, dtype=chain.dtype, device=chain.device))
        m = m.get_matrix().cpu().numpy().astype(np.float64)
    return m[:, :3, 3], m[:, :3, :3]


def pose_errors(chain: "pk.SerialChain", q: np.ndarray, pos: np.ndarray,
                rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """FK position error (B,) metres and orientation error (B,) radians against targets."""
    import torch

    p, r = forward_kinematics(chain, q)
    rot = np.array(np.broadcast_to(rot, r.shape))
    rv = rotation_error(torch.as_tensor(rot), torch.as_tensor(r)).numpy()
    return np.linalg.norm(pos - p, axis=1), np.linalg.norm(rv, axis=1)


def _clip_norm(x: "torch.Tensor", limit: float) -> "torch.Tensor":
    n = x.norm(dim=1, keepdim=True)
    return x * (limit / n.clamp_min(limit))


def solve_batch(
    chain: "pk.SerialChain",
    pos: np.ndarray,
    rot: np.ndarray,
    seeds: np.ndarray,
    q_rest: np.ndarray,
    params: IKParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve B IK problems at once, each from its own seed.

    Args:
        chain: serial chain ending at the TCP.
        pos: (B, 3) target positions, metres.
        rot: (B, 3, 3) or (3, 3) target orientations.
        seeds: (B, 7) initial joint angles, radians.
        q_rest: (7,) rest posture for the null-space term, radians.
        params: solver settings.

    Returns:
        q (B, 7) radians, position errors (B,) metres, orientation errors (B,) radians.
    """
    import torch

    kw = {"dtype": chain.dtype, "device": chain.device}
    b = pos.shape[0]
    p_t = torch.as_tensor(pos, **kw)
    r_t = torch.as_tensor(np.broadcast_to(rot, (b, 3, 3)).copy(), **kw)
    q = torch.as_tensor(seeds, **kw).clone()
    rest = torch.as_tensor(q_rest, **kw).expand(b, -1)
    lo = torch.as_tensor(Q_MIN + params.limit_margin_rad, **kw)
    hi = torch.as_tensor(Q_MAX - params.limit_margin_rad, **kw)
    q = torch.minimum(torch.maximum(q, lo), hi)
    eye6 = torch.eye(6, **kw).expand(b, 6, 6)
    eye7 = torch.eye(7, **kw).expand(b, 7, 7)
    lam2 = params.damping**2
    with torch.no_grad():
        for it in range(params.max_iterations + 1):
            jac, tcp = chain.jacobian(q, ret_eef_pose=True)
            e_pos = p_t - tcp[:, :3, 3]
            e_rot = rotation_error(r_t, tcp[:, :3, :3])
            pos_err, rot_err = e_pos.norm(dim=1), e_rot.norm(dim=1)
            jt = jac.transpose(1, 2)
            j_pinv = jt @ torch.linalg.inv(jac @ jt + lam2 * eye6)  # (B, 7, 6)
            null = eye7 - j_pinv @ jac
            dq_null = (null @ (params.nullspace_gain * (rest - q)).unsqueeze(2)).squeeze(2)
            done = ((pos_err < params.pos_tolerance_m) & (rot_err < params.rot_tolerance_rad)
                    & (dq_null.abs().amax(dim=1) < params.nullspace_tolerance_rad))
            if it == params.max_iterations or (it >= params.min_iterations and bool(done.all())):
                break
            err = torch.cat([_clip_norm(e_pos, params.max_pos_step_m),
                             _clip_norm(e_rot, params.max_rot_step_rad)], dim=1)
            dq = (j_pinv @ err.unsqueeze(2)).squeeze(2) + dq_null
            q = torch.minimum(torch.maximum(q + dq, lo), hi)
    return q.cpu().numpy(), pos_err.cpu().numpy(), rot_err.cpu().numpy()


def solve_sequence(
    chain: "pk.SerialChain",
    pos: np.ndarray,
    rot: np.ndarray,
    q_seed: np.ndarray,
    q_rest: np.ndarray,
    params: IKParams,
    check: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve a waypoint sequence chunk by chunk, each chunk seeded from the last solution.

    Args:
        chain: serial chain ending at the TCP.
        pos: (W, 3) target positions, metres.
        rot: (3, 3) or (W, 3, 3) target orientations.
        q_seed: (7,) seed of the first chunk, radians.
        q_rest: (7,) null-space rest posture, radians.
        params: solver settings.
        check: raise on the first waypoint outside tolerance.

    Returns:
        q (W, 7) radians, position errors (W,) metres, orientation errors (W,) radians.

    Raises:
        UnreachableWaypointError: when `check` and a waypoint is not reached.
    """
    with torch_threads(params.torch_threads):
        return _solve_sequence(chain, pos, rot, q_seed, q_rest, params, check)


def _solve_sequence(chain, pos, rot, q_seed, q_rest, params, check):
    w = pos.shape[0]
    rot_all = np.broadcast_to(rot, (w, 3, 3))
    q = np.empty((w, 7))
    pe, re = np.empty(w), np.empty(w)
    seed = np.asarray(q_seed, np.float64)
    for start in range(0, w, params.chunk_size):
        sl = slice(start, min(w, start + params.chunk_size))
        n = sl.stop - sl.start
        q[sl], pe[sl], re[sl] = solve_batch(chain, pos[sl], rot_all[sl],
                                            np.tile(seed, (n, 1)), q_rest, params)
        if check:
            raise_unreached(pos, rot_all, pe, re, params, sl)
        seed = q[sl.stop - 1]
    return q, pe, re


def raise_unreached(pos: np.ndarray, rot: np.ndarray, pos_err: np.ndarray,
                    rot_err: np.ndarray, params: IKParams, sl: slice = slice(None),
                    index_map: np.ndarray | None = None) -> None:
    """Raise `UnreachableWaypointError` for the first row of `sl` out of tolerance."""
    bad = np.flatnonzero((pos_err[sl] >= params.pos_tolerance_m)
                         | (rot_err[sl] >= params.rot_tolerance_rad))
    if bad.size:
        i = (sl.start or 0) + int(bad[0])
        idx = i if index_map is None else int(index_map[i])
        raise UnreachableWaypointError(idx, pos[i], rot[i], pos_err[i], rot_err[i])
