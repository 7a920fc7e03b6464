"""Franka Emika Panda kinematic model, built from Franka's published parameters.

The model is generated here as URDF text from the modified (Craig) Denavit-Hartenberg
table that Franka publishes for the Panda arm, plus the flange-to-hand and hand-to-TCP
offsets of the Franka Hand. It carries kinematics only (no meshes, no inertia), which is
all that inverse kinematics needs, and it needs no download and no third-party URDF.

Joint position and velocity limits are Franka's published limits for the real robot,
which are tighter than the limits written in most Panda URDFs (e.g. pybullet's).

Frames: ``panda_link0`` is the robot base (z up). ``panda_link8`` is the flange,
``panda_hand`` is the flange turned by -pi/4 about z (as the Franka Hand mounts), and
``panda_tcp`` is the point between the fingertips, 0.1034 m along the hand's z axis.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pytorch_kinematics as pk
    import torch

JOINT_COUNT = 7

# Modified DH parameters, one row per joint i: (a_{i-1} [m], d_i [m], alpha_{i-1} [rad]).
# The transform from frame i-1 to frame i is Rot_x(alpha) Trans_x(a) Rot_z(q_i) Trans_z(d).
PANDA_MDH = np.array(
    [
        [0.0, 0.333, 0.0],
        [0.0, 0.0, -math.pi / 2],
        [0.0, 0.316, math.pi / 2],
        [0.0825, 0.0, math.pi / 2],
        [-0.0825, 0.384, -math.pi / 2],
        [0.0, 0.0, math.pi / 2],
        [0.088, 0.0, math.pi / 2],
    ]
)
"""(7, 3) modified DH rows (a_{i-1} m, d_i m, alpha_{i-1} rad)."""

FLANGE_D = 0.107
"""Distance from joint 7's frame to the flange along its z axis, metres."""
HAND_YAW = -math.pi / 4
"""Rotation of the Franka Hand about the flange z axis, radians."""
TCP_D = 0.1034
"""Distance from the flange to the tool centre point along the hand z axis, metres."""

# Franka's published limits for the Panda (not the URDF's wider ones).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
"""(7,) lower joint position limits, radians."""
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
"""(7,) upper joint position limits, radians."""
QD_MAX = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
"""(7,) joint velocity limits, rad/s."""
QDD_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
"""(7,) joint acceleration limits, rad/s^2."""
Q_READY = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
"""(7,) Franka's 'ready' configuration, radians: TCP about 0.31 m in front, pointing down."""

TCP_LINK = "panda_tcp"
HAND_LINK = "panda_hand"
BASE_LINK = "panda_link0"


def _origin(a: float, d: float, alpha: float) -> tuple[str, str]:
    """URDF joint origin (xyz, rpy) of Rot_x(alpha) Trans_x(a) Trans_z(d)."""
    xyz = (a, -math.sin(alpha) * d, math.cos(alpha) * d)
    fmt = lambda v: " ".join(f"{x:.17g}" for x in v)  # noqa: E731
    return fmt(xyz), fmt((alpha, 0.0, 0.0))


def panda_urdf_text() -> str:
    """Kinematics-only Panda URDF, generated from `PANDA_MDH` and the real joint limits.

    Returns:
        URDF XML text with links ``panda_link0..8``, ``panda_hand`` and ``panda_tcp``.
    """
    lines = ['<?xml version="1.0"?>', '<robot name="panda_kinematic">']
    lines += [f'  <link name="panda_link{i}"/>' for i in range(9)]
    lines += [f'  <link name="{HAND_LINK}"/>', f'  <link name="{TCP_LINK}"/>']
    for i, (a, d, alpha) in enumerate(PANDA_MDH):
        xyz, rpy = _origin(a, d, alpha)
        lines += [
            f'  <joint name="panda_joint{i + 1}" type="revolute">',
            f'    <parent link="panda_link{i}"/>',
            f'    <child link="panda_link{i + 1}"/>',
            f'    <origin xyz="{xyz}" rpy="{rpy}"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{Q_MIN[i]}" upper="{Q_MAX[i]}" velocity="{QD_MAX[i]}" '
            'effort="0"/>',
            "  </joint>",
        ]
    fixed = [
        ("panda_joint8", "panda_link7", "panda_link8", f"0 0 {FLANGE_D}", "0 0 0"),
        ("panda_hand_joint", "panda_link8", HAND_LINK, "0 0 0", f"0 0 {HAND_YAW:.17g}"),
        ("panda_tcp_joint", HAND_LINK, TCP_LINK, f"0 0 {TCP_D}", "0 0 0"),
    ]
    for name, parent, child, xyz, rpy in fixed:
        lines += [
            f'  <joint name="{name}" type="fixed">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{xyz}" rpy="{rpy}"/>',
            "  </joint>",
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def mdh_forward_kinematics(q: np.ndarray, tcp: bool = True) -> np.ndarray:
    """NumPy forward kinematics straight from the DH table, as an independent reference.

    Args:
        q: (B, 7) joint angles, radians.
        tcp: end at the TCP if True, else at ``panda_hand`` (flange turned by -pi/4).

    Returns:
        (B, 4, 4) base-to-frame homogeneous transforms, metres.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    T = np.tile(np.eye(4), (q.shape[0], 1, 1))

    def rot_x(t: float) -> np.ndarray:
        c, s = math.cos(t), math.sin(t)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def trans(x: float, y: float, z: float) -> np.ndarray:
        m = np.eye(4)
        m[:3, 3] = (x, y, z)
        return m

    def rot_z(t: np.ndarray) -> np.ndarray:
        c, s = np.cos(t), np.sin(t)
        m = np.tile(np.eye(4), (t.shape[0], 1, 1))
        m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1] = c, -s, s, c
        return m

    for i, (a, d, alpha) in enumerate(PANDA_MDH):
        T = T @ (rot_x(alpha) @ trans(a, 0, 0)) @ rot_z(q[:, i]) @ trans(0, 0, d)
    T = T @ trans(0, 0, FLANGE_D) @ rot_z(np.full(q.shape[0], HAND_YAW))
    if tcp:
        T = T @ trans(0, 0, TCP_D)
    return T


def load_panda_chain(
    end_link: str = TCP_LINK, dtype: "torch.dtype | None" = None, device: str = "cpu"
) -> "pk.SerialChain":
    """pytorch-kinematics serial chain from the base to `end_link`.

    Args:
        end_link: last link of the chain (``panda_tcp`` or ``panda_hand``).
        dtype: torch dtype of the chain; float64 when None (IK tolerances are sub-mm).
        device: torch device string.

    Returns:
        A 7-DOF ``pytorch_kinematics.SerialChain``.
    """
    import pytorch_kinematics as pk
    import torch

    chain = pk.build_serial_chain_from_urdf(panda_urdf_text().encode(), end_link)
    return chain.to(dtype=dtype or torch.float64, device=device)


def joint_limit_margin(q: np.ndarray) -> np.ndarray:
    """Distance of each joint to its nearer real limit, negative outside the limits.

    Args:
        q: (..., 7) joint angles, radians.

    Returns:
        (..., 7) margins, radians.
    """
    return np.minimum(q - Q_MIN, Q_MAX - q)
