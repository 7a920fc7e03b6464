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
class DistanceTerms:
    """A metric as a weighted sum of distance terms, the one form that both NumPy (here) and
    the differentiable Warp kernel (``kernels.costs.distance_terms_loss``) evaluate:

        cost[b] = sum_k weight_k * | ||q[b, i_k] - p_k|| - length_k |,
        p_k = q[b, j_k] if j_k >= 0 else target_k.

    Attributes:
        i: (K,) int particle indices.
        j: (K,) int partner particle indices, -1 for a fixed target.
        target: (K, 3) metres, used where j_k = -1.
        length: (K,) metres, subtracted from each distance (0 for plain distances).
        weight: (K,) dimensionless.
    """

    i: np.ndarray
    j: np.ndarray
    target: np.ndarray
    length: np.ndarray
    weight: np.ndarray

    def evaluate(self, q: np.ndarray) -> np.ndarray:
        q = _as_batch(q)
        other = np.where((self.j >= 0)[None, :, None], q[:, np.maximum(self.j, 0)], self.target[None])
        d = np.linalg.norm(q[:, self.i] - other, axis=2)
        return (self.weight[None] * np.abs(d - self.length[None])).sum(axis=1)

    @staticmethod
    def concat(parts: list) -> "DistanceTerms":
        return DistanceTerms(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                               ("i", "j", "target", "length", "weight")))


def _terms(i, j=None, target=None, length=None, weight=1.0) -> DistanceTerms:
    i = np.asarray(i, dtype=np.int64).ravel()
    k = len(i)
    return DistanceTerms(
        i,
        np.full(k, -1, np.int64) if j is None else np.asarray(j, dtype=np.int64).ravel(),
        np.zeros((k, 3)) if target is None else np.asarray(target, dtype=np.float64).reshape(k, 3),
        np.zeros(k) if length is None else np.broadcast_to(np.asarray(length, float), (k,)).copy(),
        np.broadcast_to(np.asarray(weight, float), (k,)).copy(),
    )


class TermsMetric:
    """Base of the metrics that define ``terms(particle_count)``; evaluates them in NumPy.

    The terms depend only on the metric's fixed data, so they are built once per particle
    count and reused: the planner calls a metric every iteration (and, in best-step mode,
    at every action boundary).
    """

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q = _as_batch(q)
        cache = self.__dict__.setdefault("_terms_cache", {})
        n = q.shape[1]
        if n not in cache:
            cache[n] = self.terms(n)
        return cache[n].evaluate(q)


@dataclass
class EndpointLengthError(TermsMetric):
    """Rope straightening: | ||p_0 - p_{N-1}|| - L |, metres (REFERENCE.md task 1).

    Attributes:
        length: L, the rope's rest length, metres.
    """

    length: float

    def terms(self, particle_count: int) -> DistanceTerms:
        return _terms([0], [particle_count - 1], length=[self.length])


@dataclass
class MeanParticleDistance(TermsMetric):
    """Mean distance of each particle to its own goal position (Eq. 2 by index), metres.

    Attributes:
        goal_q: (N, 3) metres.
    """

    goal_q: np.ndarray

    def terms(self, particle_count: int) -> DistanceTerms:
        n = len(self.goal_q)
        return _terms(np.arange(n), target=self.goal_q, weight=1.0 / n)


@dataclass
class BipartiteDistance:
    """Mean distance under the best one-to-one matching of particles to goal positions
    (Hungarian algorithm, scipy), metres: SoftGym's rope configuration metric.

    Attributes:
        goal_q: (N, 3) metres.
    """

    goal_q: np.ndarray

    def terms(self, particle_count: int) -> DistanceTerms:
        raise ValueError("the bipartite matching distance has no gradient; use rope_metric=index "
                         "for gradient planners")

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
class FoldDistance(TermsMetric):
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

    def terms(self, particle_count: int) -> DistanceTerms:
        parts = [_terms(m, t, weight=1.0 / len(m)) for m, t in self.pairs if len(m)]
        if len(self.fixed):
            parts.append(_terms(self.fixed, target=self.fixed_start, weight=self.fixed_weight / len(self.fixed)))
        return DistanceTerms.concat(parts)


def finite_costs(cost: np.ndarray, finite: np.ndarray | None = None) -> np.ndarray:
    """Costs with every non-finite value, or non-finite rollout, set to +inf (never an elite)."""
    c = np.asarray(cost, dtype=np.float64).copy()
    c[~np.isfinite(c)] = np.inf
    if finite is not None:
        c[~np.asarray(finite, bool)] = np.inf
    return c
