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
    """A metric as a weighted sum of terms, the one form that both NumPy (here) and the
    differentiable Warp kernel (``kernels.costs.distance_terms_loss``) evaluate:

        cost[b] = sum_k weight_k * e_k[b],   p_k = q[b, j_k] if j_k >= 0 else target_k,

    with two kinds of term:
    - a distance term (``j_k < 0``, or ``j_k >= 0`` with ``target_k = 0``):
      e_k = | ||q[b, i_k] - p_k|| - length_k |;
    - an order term (``j_k >= 0`` with ``target_k = n_k != 0``, a unit direction): a hinge
      on the signed separation of the pair along n_k,
      e_k = max(0, length_k - n_k . (q[b, i_k] - q[b, j_k])),
      zero while i_k lies at least length_k beyond j_k along n_k (layer order: n = +y).
    A pair term has no use for a target position, so its ``target`` carries the direction.

    Attributes:
        i: (K,) int particle indices.
        j: (K,) int partner particle indices, -1 for a fixed target.
        target: (K, 3) metres where j_k = -1; a unit direction (order term) or zero
            (distance term) where j_k >= 0.
        length: (K,) metres, subtracted from each distance (0 for plain distances), or
            the least separation of an order term.
        weight: (K,) dimensionless.
    """

    i: np.ndarray
    j: np.ndarray
    target: np.ndarray
    length: np.ndarray
    weight: np.ndarray

    def is_order(self) -> np.ndarray:
        """(K,) bool: which terms are order terms."""
        return (self.j >= 0) & np.any(self.target != 0, axis=1)

    def evaluate(self, q: np.ndarray) -> np.ndarray:
        q = _as_batch(q)
        pair = (self.j >= 0)[None, :, None]
        rel = q[:, self.i] - np.where(pair, q[:, np.maximum(self.j, 0)], self.target[None])
        e = np.abs(np.linalg.norm(rel, axis=2) - self.length[None])
        k = np.flatnonzero(self.is_order())
        if len(k):
            e[:, k] = np.maximum(self.length[k] - np.einsum("bkx,kx->bk", rel[:, k], self.target[k]), 0.0)
        return (self.weight[None] * e).sum(axis=1)

    @staticmethod
    def concat(parts: list) -> "DistanceTerms":
        return DistanceTerms(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                               ("i", "j", "target", "length", "weight")))


UP = np.array([0.0, 1.0, 0.0])
"""The direction of an order term that keeps one layer above another (y is up)."""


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
    """Rope straightening: | ||p_0 - p_{N-1}|| - L |, metres (docs/paper.md task 1).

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
    """Cloth fold distance (docs/paper.md tasks 3-6), metres:

        sum_k mean_i ||q[upper_k,i] - q[lower_k,i]||                          (the paper's form)
        + order_weight * sum_k mean_i max(0, margin - (y[upper_k,i] - y[lower_k,i]))  (only between moving layers)
        + fixed_weight * mean_j ||q[fixed_j] - start[fixed_j]||

    Each folded particle should lie on its partner (current positions, so a perfect fold
    reads the layer gap), and the fixed part must not move from where the subgoal began.

    The unsigned pair distances cannot see which of two layers is on top, so where both
    layers of a pair move (the z-folds' a and b) an order term charges the depth by which
    the upper one lies below the lower one. A layer folded onto the fixed part needs none:
    it cannot get beneath it without lifting it, which the fixed term charges. So the side
    and diagonal folds, whose pairs all end on the fixed half, keep the paper's form exactly.

    Attributes:
        pairs: list of ((k,) int, (k,) int) particle index pairs (upper, lower): upper[i]
            should lie on lower[i].
        fixed: (m,) int particle indices.
        fixed_start: (m, 3) metres, their positions at the start.
        fixed_weight: w, 1.2 in the authors' code.
        order_weight: weight of the order terms (0: the paper's unsigned form throughout).
        order_margin: metres the upper layer must lie above the lower before its order term
            reads 0: half the settled goals' layer gap (1.25 contact distances, 10 mm).

    Why 3 and 5 mm (docs/planners.md has the table): measured on the settled side,
    reflective and underneath goals at 40, 60 and 100 a side (paper-size cloth), each
    scored by each metric. Without the order term the 100 x 100 tuck scores worse on its
    own metric than the reflective goal (0.85x). Any weight from 1 separates all three at
    every grid; the separation grows with the weight (worst grid 1.31x at 1, 2.20x at 3,
    3.06x at 5, margin 5 mm), so 3 is a trade: each goal at least 2.2x ahead on its own
    metric, while a layer one gap out of order costs 3 x 15 mm per particle, a few times
    the pair term of a good fold rather than swamping it. The margin is half the settled
    layer gap, so a layer resting in order reads 0 with half a gap of slack for sag; the
    separation peaks between 5 and 7.5 mm at every weight and grid.
    """

    pairs: list
    fixed: np.ndarray
    fixed_start: np.ndarray
    fixed_weight: float = 1.2
    order_weight: float = 3.0
    order_margin: float = 0.005

    def terms(self, particle_count: int) -> DistanceTerms:
        parts = []
        for upper, lower in self.pairs:
            upper, lower = np.asarray(upper, np.int64), np.asarray(lower, np.int64)
            if not len(upper):
                continue
            parts.append(_terms(upper, lower, weight=1.0 / len(upper)))
            moving = ~np.isin(lower, self.fixed) & (upper != lower)
            if self.order_weight and np.any(moving):
                parts.append(_terms(upper[moving], lower[moving], target=np.tile(UP, (int(moving.sum()), 1)),
                                    length=self.order_margin, weight=self.order_weight / len(upper)))
        if len(self.fixed):
            parts.append(_terms(self.fixed, target=self.fixed_start, weight=self.fixed_weight / len(self.fixed)))
        return DistanceTerms.concat(parts)


@dataclass
class VisibleChamfer:
    """Two-sided Chamfer distance from what a camera above the table would see of each
    configuration to a goal cloud seen the same way, metres:

        cost[b] = 1/2 mean_{p in S_b} min_{c in C} ||p - c|| + 1/2 mean_{c in C} min_{p in S_b} ||p - c||

    where C is the cloud and S_b the visible surface of ``q[b]``: its particles within
    ``tol`` of the mesh's top surface straight above them
    (:func:`kp_warp.simplify.cloud.visible_particles`) and the centroids of the faces whose
    corners are all visible. It needs no correspondence: the planner scores a rollout by
    the picture alone, so a layer beneath an upper one counts only through what shows.
    A flat cloth scores ~50 mm against a settled 40 x 40 side fold's cloud; the goal
    itself ~5 mm, the floor set by the cloud's 2 mm noise and its point spacing. About
    13 ms per configuration of a 40 x 40 cloth in NumPy (1.3 s per 100 rollouts, ~6% of
    their simulation).

    Attributes:
        points: (M, 3) the goal cloud, metres, no order.
        faces: (F, 3) int triangles of the object's mesh.
        spacing: the mesh's rest edge, metres (the depth image's pixel is a quarter of it).
        tol: metres below the top surface a particle still counts as seen (half a spacing:
            less than a folded layer's gap of 1.25 contact distances).
    """

    points: np.ndarray
    faces: np.ndarray
    spacing: float
    tol: float

    def terms(self, particle_count: int) -> DistanceTerms:
        raise ValueError("the visible-surface Chamfer cost has no gradient terms; plan toward the "
                         "fitted goal (cloud.cost=fitted) for gradient planners")

    def __call__(self, q: np.ndarray) -> np.ndarray:
        from scipy.spatial import cKDTree

        from kp_warp.simplify.cloud import chamfer, surface_points, visible_particles

        q = _as_batch(q)
        tree = self.__dict__.get("_tree")
        if tree is None:
            tree = self.__dict__["_tree"] = cKDTree(np.asarray(self.points, np.float64))
        out = np.empty(q.shape[0])
        for b in range(q.shape[0]):
            if not np.all(np.isfinite(q[b])):
                out[b] = np.inf
                continue
            vis = visible_particles(q[b], self.faces, self.spacing, self.tol)
            out[b] = chamfer(surface_points(q[b], self.faces, vis), tree, len(self.points))
        return out


LAYER_ORDER_MARGIN = 0.002
"""How far, metres, an upper layer's particle must lie above its lower partner to count as
in order in :func:`layer_order_fraction`: a particle that fell through the layer below, or
sits in the lower layer's plane, reads 0 or less, a resting layer about a contact distance."""


def layer_order_fraction(q: np.ndarray, pairs: list, margin: float = LAYER_ORDER_MARGIN,
                         partner: str = "index") -> np.ndarray | float:
    """Fraction of the upper layer's particles that lie at least ``margin`` above their
    lower partner, for the worst of ``pairs``; metres in, dimensionless out.

    Each pair is (upper, lower) as in :class:`FoldDistance` (``upper[i]`` should lie on
    ``lower[i]``); particles that are their own partner (a diagonal fold's hinge) are left
    out. The lower partner of ``upper[i]`` is:

    - ``partner="index"``: ``lower[i]``, the goal's own pair (for goals and states close
      to them);
    - ``partner="nearest"``: the particle of the pair's lower layer (the set ``lower``)
      nearest to it in the x-z plane, what actually lies beneath it (for a fold that
      ended off its index partners, e.g. a one-pick fold).

    Args:
        q: (N, 3) or (B, N, 3) positions, metres.
        pairs: list of ((k,) int, (k,) int) index pairs (upper, lower).
        margin: metres.
        partner: "index" or "nearest".

    Returns:
        The smallest per-pair fraction, a float for one configuration, (B,) for a batch.
    """
    if partner not in ("index", "nearest"):
        raise ValueError(f"partner must be 'index' or 'nearest', got {partner!r}")
    single = np.asarray(q).ndim == 2
    q = _as_batch(q)
    worst = np.ones(q.shape[0])
    for upper, lower in pairs:
        upper, lower = np.asarray(upper, np.int64), np.asarray(lower, np.int64)
        keep = upper != lower
        upper, lower = upper[keep], lower[keep]
        if not len(upper):
            continue
        frac = np.empty(q.shape[0])
        for b in range(q.shape[0]):
            below = lower
            if partner == "nearest":
                from scipy.spatial import cKDTree

                layer = np.unique(lower)
                below = layer[cKDTree(q[b, layer][:, [0, 2]]).query(q[b, upper][:, [0, 2]])[1]]
            frac[b] = np.mean(q[b, upper, 1] - q[b, below, 1] >= margin)
        worst = np.minimum(worst, frac)
    return float(worst[0]) if single else worst


SUCCESS_COST_FRACTION = 0.05
"""A run succeeds when its final cost is at most this fraction of the object's size (the
rope's length, the cloth's side): 2.8-3.1 cm on the paper's cloths, 2.5 cm on the rope."""

SUCCESS_LAYER_ORDER = 0.9
"""...and, for a fold, when at least this fraction of each folded layer lies on the layer
below (:func:`layer_order_fraction`, nearest partner): a flap through the cloth scores
as well in the plane as one on it, so the cost alone cannot tell them apart."""


def fold_success(cost: float, object_size: float, layer_order: float | None) -> bool:
    """A run's success: cost <= :data:`SUCCESS_COST_FRACTION` x the object's size, and
    a layer order of at least :data:`SUCCESS_LAYER_ORDER` where the task has folded layers
    (``layer_order`` None: a rope, no layers)."""
    if not np.isfinite(cost) or cost > SUCCESS_COST_FRACTION * object_size:
        return False
    return layer_order is None or layer_order >= SUCCESS_LAYER_ORDER


def final_layer_order(metric, q: np.ndarray) -> float | None:
    """:func:`layer_order_fraction` of a final state (N, 3) over ``metric``'s folded
    pairs, nearest partner; None for a metric without pairs (the rope tasks)."""
    pairs = getattr(metric, "pairs", None)
    return None if not pairs else float(layer_order_fraction(q, pairs, partner="nearest"))


def finite_costs(cost: np.ndarray, finite: np.ndarray | None = None) -> np.ndarray:
    """Costs with every non-finite value, or non-finite rollout, set to +inf (never an elite)."""
    c = np.asarray(cost, dtype=np.float64).copy()
    c[~np.isfinite(c)] = np.inf
    if finite is not None:
        c[~np.asarray(finite, bool)] = np.inf
    return c
