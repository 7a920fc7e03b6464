"""The one cost module: task metrics used by the planner, the logs and the tests.

Every metric maps a batch of configurations ``q`` (B, N, 3), metres, to costs (B,),
metres, lower is better, and is a small picklable object so that rollout worker threads
can evaluate it at every action boundary. The planner's cost is the metric of the final
state (paper Eq. 2) by default, or its best value along the rollout (the authors' code).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _as_batch(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.ndim == 2:
        q = q[None]
    if q.ndim != 3 or q.shape[2] != 3:
        raise ValueError(f"configurations must have shape (B, N, 3), got {q.shape}")
    return q


@dataclass
class EndpointLengthError:
    """Rope straightening: | ||p_0 - p_{N-1}|| - L |, metres (REFERENCE.md task 1).

    Attributes:
        length: L, the rope's rest length, metres.
    """

    length: float

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q = _as_batch(q)
        return np.abs(np.linalg.norm(q[:, 0] - q[:, -1], axis=1) - self.length)


@dataclass
class MeanParticleDistance:
    """Mean distance of each particle to its own goal position (Eq. 2 by index), metres.

    Attributes:
        goal_q: (N, 3) metres.
    """

    goal_q: np.ndarray

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q = _as_batch(q)
        return np.linalg.norm(q - self.goal_q[None], axis=2).mean(axis=1)


@dataclass
class BipartiteDistance:
    """Mean distance under the best one-to-one matching of particles to goal positions
    (Hungarian algorithm, scipy), metres: SoftGym's rope configuration metric.

    Attributes:
        goal_q: (N, 3) metres.
    """

    goal_q: np.ndarray

    def __call__(self, q: np.ndarray) -> np.ndarray:
        from scipy.optimize import linear_sum_assignment
        from scipy.spatial.distance import cdist

        q = _as_batch(q)
        out = np.empty(q.shape[0])
        for b in range(q.shape[0]):
            if not np.all(np.isfinite(q[b])):
                out[b] = np.inf
                continue
            d = cdist(q[b], self.goal_q)
            r, c = linear_sum_assignment(d)
            out[b] = d[r, c].mean()
        return out


@dataclass
class FoldDistance:
    """Cloth fold distance (REFERENCE.md tasks 3-6):

        sum_k mean_i ||q[moved_k,i] - q[target_k,i]|| + w * mean_j ||q[fixed_j] - start[fixed_j]||

    Moved particles should lie on their partners (current positions, so a perfect fold
    reads the layer gap), and the fixed part must not move from where the subgoal began.

    Attributes:
        pairs: list of ((k,) int, (k,) int) particle index pairs.
        fixed: (m,) int particle indices.
        fixed_start: (m, 3) metres, their positions at the start.
        fixed_weight: w, 1.2 in the authors' code.
    """

    pairs: list
    fixed: np.ndarray
    fixed_start: np.ndarray
    fixed_weight: float = 1.2

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q = _as_batch(q)
        cost = np.zeros(q.shape[0])
        for moved, target in self.pairs:
            cost += np.linalg.norm(q[:, moved] - q[:, target], axis=2).mean(axis=1)
        if len(self.fixed):
            cost += self.fixed_weight * np.linalg.norm(q[:, self.fixed] - self.fixed_start[None], axis=2).mean(axis=1)
        return cost


def finite_costs(cost: np.ndarray, finite: np.ndarray | None = None) -> np.ndarray:
    """Costs with every non-finite value, or non-finite rollout, set to +inf (never an elite)."""
    c = np.asarray(cost, dtype=np.float64).copy()
    c[~np.isfinite(c)] = np.inf
    if finite is not None:
        c[~np.asarray(finite, bool)] = np.inf
    return c
