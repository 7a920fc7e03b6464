"""Key-particle extraction (Alg. 1 line 7, paper Sec. III-C, last paragraph)."""

from __future__ import annotations

import numpy as np

DEFAULT_GEODESIC_MIN_DIST = 0.05
"""Least rest-mesh geodesic distance between two key particles, metres (the authors' 0.05 m)."""


def rest_graph(rest_q: np.ndarray, edges: np.ndarray):
    """Sparse graph of the rest mesh weighted by rest edge lengths.

    Args:
        rest_q: (N, 3) rest positions, metres.
        edges: (E, 2) int particle pairs.

    Returns:
        (N, N) scipy CSR matrix, metres.
    """
    import scipy.sparse as sp

    w = np.linalg.norm(rest_q[edges[:, 0]] - rest_q[edges[:, 1]], axis=1)
    w = np.maximum(w, 1e-12)  # a zero weight would read as "no edge"
    g = sp.coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(len(rest_q), len(rest_q)))
    return (g + g.T).tocsr()


def extract_key_particles(
    vertices_q: np.ndarray,
    goal_q: np.ndarray,
    rest_q: np.ndarray,
    edges: np.ndarray,
    min_dist: float = DEFAULT_GEODESIC_MIN_DIST,
) -> np.ndarray:
    """Nearest goal particle to each simplified vertex, then a geodesic filter.

    A candidate is kept only if its shortest-path distance over the rest mesh's edges is at
    least ``min_dist`` from every particle already kept; candidates are visited in the
    order of ``vertices_q``. Creases put several simplified vertices within a cell of each
    other, and this keeps one of them.

    Args:
        vertices_q: (M, 3) simplified vertices at the goal, metres.
        goal_q: (N, 3) goal positions, metres.
        rest_q: (N, 3) rest positions, metres.
        edges: (E, 2) int rest-mesh edges.
        min_dist: metres; 0 keeps every distinct nearest particle.

    Returns:
        (K,) int64 key particles, sorted.
    """
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    nearest = cKDTree(goal_q).query(vertices_q)[1]
    _, first = np.unique(nearest, return_index=True)
    cand = nearest[np.sort(first)].astype(np.int64)
    if min_dist <= 0 or len(cand) < 2:
        return np.sort(cand)
    dist = dijkstra(rest_graph(rest_q, edges), directed=False, indices=cand, limit=min_dist)
    dist = dist[:, cand]  # (K, K), inf beyond min_dist
    kept: list[int] = []
    for i in range(len(cand)):
        if all(dist[j, i] >= min_dist for j in kept):
            kept.append(i)
    return np.sort(cand[kept])
