"""State (what changes during a rollout) and Control (what the picker does)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp


@dataclass
class State:
    """Particle state of a population.

    Attributes:
        particle_q: (B, N) vec3, metres.
        particle_qd: (B, N) vec3, m/s.
    """

    particle_q: wp.array
    particle_qd: wp.array

    @classmethod
    def zeros(cls, batch: int, particle_count: int, device, requires_grad: bool = False) -> "State":
        return cls(
            wp.zeros((batch, particle_count), dtype=wp.vec3, device=device, requires_grad=requires_grad),
            wp.zeros((batch, particle_count), dtype=wp.vec3, device=device, requires_grad=requires_grad),
        )

    @classmethod
    def from_numpy(cls, q: np.ndarray, device, qd: np.ndarray | None = None, requires_grad: bool = False) -> "State":
        """From positions (B, N, 3) metres, and velocities of the same shape (zero if None)."""
        q = np.ascontiguousarray(q, dtype=np.float32)
        qd = np.zeros_like(q) if qd is None else np.ascontiguousarray(qd, dtype=np.float32)
        return cls(
            wp.array(q, dtype=wp.vec3, device=device, requires_grad=requires_grad),
            wp.array(qd, dtype=wp.vec3, device=device, requires_grad=requires_grad),
        )

    @property
    def batch(self) -> int:
        return int(self.particle_q.shape[0])


@dataclass
class Control:
    """What the single picker of each instance does during one sim step.

    Attributes:
        pick_index: (B,) int, the held particle, or -1 for None.
        pick_delta: (B,) vec3, metres per sim step (split evenly over the substeps).
    """

    pick_index: wp.array
    pick_delta: wp.array

    @classmethod
    def zeros(cls, batch: int, device, requires_grad: bool = False) -> "Control":
        return cls(
            wp.full(batch, -1, dtype=int, device=device),
            wp.zeros(batch, dtype=wp.vec3, device=device, requires_grad=requires_grad),
        )
