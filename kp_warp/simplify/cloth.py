"""Quadric edge-collapse decimation of a cloth goal (paper Sec. III-C).

Garland-Heckbert quadrics (face planes, uniformly weighted), plus boundary-constraint planes
(through each boundary edge, perpendicular to its face, heavily weighted) so the outline
and its corners survive. Every collapse ``u -> v`` removes ``u`` and keeps ``v``, one of the
edge's endpoints, so each simplified vertex stands for a real particle (``vertex_ids``, the
action space of Alg. 1 line 7). Where the summed quadric has a well-defined minimiser near
the edge, the kept vertex moves there (optimal placement, as the authors ran pymeshlab):
the two-triangle model of a diagonal fold then puts its crease ends between the layers,
4.5 % of the side from the goal instead of 8.5 % with the vertices on particles.

A collapse is rejected if it would
- pinch the surface (both endpoints on the boundary but the edge is interior),
- break the link condition (the endpoints share other neighbours than the edge's
  opposite vertices), which keeps the mesh manifold,
- flip or degenerate any surviving triangle around ``u`` or the moved ``v``.

Two stages, because a Python loop over 10^4 collapses is too slow and NumPy's per-call
cost is too high for the last few hundred:
1. **Batched rounds** (vectorised NumPy): every round collapses, at once, an independent
   set of the cheaper half of the vertices (random-key local minima, three Luby passes),
   each onto its cheapest neighbour. Their face fans are disjoint, so the collapses
   commute and each is checked exactly as if it ran alone; the merged mesh is checked
   again. This runs until ``stage1_faces`` faces are left. On the piece-wise planar
   goals nearly all of this work has zero quadric cost.
2. **Sequential greedy** collapses (cheapest valid edge first, optimal placement; plain
   Python on adjacency sets, costs in a heap, recomputed around each collapse) from there
   down to 2 faces,
   as the authors chained pymeshlab from 200 faces down. Every mesh with at most
   ``max_faces`` faces is recorded.

Quadrics are stored as their 10 upper-triangle coefficients, with each vertex's monomials
(recomputed when the vertex moves).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

BOUNDARY_WEIGHT = 1e4
"""Weight of a boundary-constraint plane relative to the area weight of a face plane."""


@dataclass
class Snapshot:
    """One decimated mesh.

    Attributes:
        vertex_ids: (M,) int64 the particle each simplified vertex stands for.
        faces: (F_s, 3) int64 indices into ``vertex_ids``.
        q: (M, 3) float64 vertex positions, metres, where the simplifier placed them off
            the particles; None when every vertex sits on its particle.
    """

    vertex_ids: np.ndarray
    faces: np.ndarray

    @property
    def face_count(self) -> int:
        return len(self.faces)

    def positions(self, goal_q: np.ndarray) -> np.ndarray:
        """(M, 3) vertex positions, metres: the particles' goal positions unless the
        simplifier moved its vertices (``q`` set)."""
        return goal_q[self.vertex_ids] if self.q is None else self.q

    q: np.ndarray | None = None


def face_normals(q: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals and areas.

    Args:
        q: (N, 3) positions, metres.
        faces: (F, 3) int.

    Returns:
        ((F, 3) unit normals (zero for degenerate faces), (F,) areas in m^2).
    """
    cr = np.cross(q[faces[:, 1]] - q[faces[:, 0]], q[faces[:, 2]] - q[faces[:, 0]])
    norm = np.linalg.norm(cr, axis=1)
    n = cr / np.where(norm > 0, norm, 1.0)[:, None]
    return n, 0.5 * norm


def _plane_quadrics(n: np.ndarray, d: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(K, 10) weighted plane quadrics, the upper triangle of w h h^T with h = (n, d)."""
    h = np.concatenate([n, d[:, None]], axis=1)
    return w[:, None] * h[:, _QI] * h[:, _QJ]


_QI, _QJ = np.triu_indices(4)
"""A symmetric 4 x 4 quadric Q is stored as its 10 upper-triangle entries Q[_QI, _QJ];
the error of a point x is m(x) . Q with the monomials m of ``_monomials``."""


def _monomials(q: np.ndarray) -> np.ndarray:
    """(N, 10) products x_i x_j (x = (q, 1)) over the upper triangle, off-diagonal doubled."""
    x = np.concatenate([q, np.ones((len(q), 1))], axis=1)
    return x[:, _QI] * x[:, _QJ] * np.where(_QI == _QJ, 1.0, 2.0)


def edge_table(faces: np.ndarray, n_vertices: int):
    """Unique edges of a triangle mesh.

    Returns:
        edges (E, 2) int64 sorted per row; keys (E,) int64, sorted; face_count (E,) int64
        (1 = boundary); inverse (3F,) index of each face side into ``edges`` (sides
        ordered (0,1), (1,2), (2,0)).
    """
    sides = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    sides = np.sort(sides, axis=1)
    key = sides[:, 0] * n_vertices + sides[:, 1]
    keys, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    edges = np.stack([keys // n_vertices, keys % n_vertices], axis=1)
    return edges, keys, counts, inverse


def initial_quadrics(q: np.ndarray, faces: np.ndarray, boundary_weight: float = BOUNDARY_WEIGHT) -> np.ndarray:
    """Per-vertex quadrics: face planes plus boundary-constraint planes.

    Returns:
        (N, 10) float64, see ``_QI``.
    """
    n_v = len(q)
    nrm, area = face_normals(q, faces)
    # Garland-Heckbert's original unweighted plane sum (scaled by the mean area to keep
    # area x distance^2 units), not the area-weighted variant: on a folded grid the thin
    # crease walls are made of few large, serrated triangles, and area weighting lets them
    # outvote the flat layers, which then get slanted onto the crease.
    weight = np.where(area > 0, np.mean(area), 0.0)
    kf = _plane_quadrics(nrm, -np.einsum("ij,ij->i", nrm, q[faces[:, 0]]), weight)
    edges, _, counts, inverse = edge_table(faces, n_v)
    side_face = np.tile(np.arange(len(faces)), 3)
    bmask = counts[inverse] == 1
    f = side_face[bmask]
    e = edges[inverse[bmask]]
    a, b = q[e[:, 0]], q[e[:, 1]]
    m = np.cross(b - a, nrm[f])
    mlen = np.linalg.norm(m, axis=1)
    m = m / np.where(mlen > 0, mlen, 1.0)[:, None]
    # Weight by the squared edge length so the constraint scales like the face terms.
    kb = _plane_quadrics(m, -np.einsum("ij,ij->i", m, a), boundary_weight * np.sum((b - a) ** 2, axis=1))
    owner = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2], e[:, 0], e[:, 1]])
    terms = np.concatenate([kf, kf, kf, kb, kb])
    return np.stack([np.bincount(owner, weights=terms[:, c], minlength=n_v) for c in range(10)], axis=1)


LOOKAHEAD = 6
"""Cheapest valid collapses compared by the fit of the model they leave, per step of the
small models (``QuadricDecimator``'s ``fit``)."""
PLACEMENT_CONDITION = 1e-6
"""A quadric's minimiser is used when 4 det / trace^3 of its 3 x 3 part, a lower bound on
its smallest eigenvalue over its largest, is above this: the planes it sums meet at a point
(a corner, a crease against a layer), not along a line or a plane, where the endpoints do
as well."""


CORNER_TURN_DEG = 45.0
"""An outline corner turns the rest boundary by more than this."""


def outline_corners(rest_q: np.ndarray, faces: np.ndarray, turn_deg: float = CORNER_TURN_DEG) -> np.ndarray:
    """The corners of a cloth's outline: boundary vertices where the rest boundary turns
    by more than ``turn_deg`` (a rectangle's four; none on a disc). The decimation keeps
    them, the particles a fold is grasped by: with the boundary planes alone, a model could
    spend the partial distance's tenth of the area (``reduce.LAYER_AREA_FRACTION``) on
    leaving out the lower layer's corner of a side fold.

    Args:
        rest_q: (N, 3) rest positions, metres.
        faces: (F, 3) int.

    Returns:
        (K,) int64 particle indices.
    """
    edges, _, counts, _ = edge_table(faces, len(rest_q))
    b = edges[counts == 1]
    if not len(b):
        return np.zeros(0, np.int64)
    ends = np.concatenate([b, b[:, ::-1]])
    order = np.argsort(ends[:, 0], kind="stable")
    ends = ends[order]
    verts, start, n = np.unique(ends[:, 0], return_index=True, return_counts=True)
    ok = n == 2                                 # a manifold boundary: two boundary edges each
    v, a, c = verts[ok], ends[start[ok], 1], ends[start[ok] + 1, 1]
    d1, d2 = rest_q[a] - rest_q[v], rest_q[c] - rest_q[v]
    cos = np.einsum("ij,ij->i", d1, d2) / np.maximum(np.linalg.norm(d1, axis=1) * np.linalg.norm(d2, axis=1), 1e-300)
    # straight on: the two edges point apart (cos -1); a turn of t degrees: cos = -cos(t)
    return np.sort(v[cos > -np.cos(np.radians(turn_deg))]).astype(np.int64)


LAYER_NEIGHBOURS = 32
"""Nearest goal particles searched for one on another layer (``layer_gap``): enough to reach
past a particle's own layer out to about 3 grid cells."""


def layer_gap(goal_q: np.ndarray, rest_q: np.ndarray, max_gap: float, samples: int = 500) -> float:
    """Typical distance between the stacked layers of a folded cloth goal, metres.

    For an evenly strided sample of the particles: the nearest particle no more than
    ``max_gap`` away in the goal but at least 3x as far in the rest cloth, so on another
    layer rather than a neighbour on its own (a sheet keeps its lengths; across a fold the
    rest distance is about twice the distance to the crease). The gap is the median of
    those distances over the sampled particles that have one, if at least a tenth do.

    Args:
        goal_q: (N, 3) goal positions, metres.
        rest_q: (N, 3) rest positions, metres.
        max_gap: the largest gap looked for, metres.
        samples: particles sampled.

    Returns:
        The gap in metres, or inf for a single layer.
    """
    from scipy.spatial import cKDTree

    sample = np.arange(0, len(goal_q), max(1, len(goal_q) // samples))
    k = min(LAYER_NEIGHBOURS, len(goal_q))
    d, j = cKDTree(goal_q).query(goal_q[sample], k=k, distance_upper_bound=max_gap)
    found = np.isfinite(d)
    jj = np.where(found, j, 0)
    rest_d = np.linalg.norm(rest_q[jj] - rest_q[sample][:, None], axis=2)
    other = found & (rest_d > 3.0 * d)
    gap = np.where(other, d, np.inf).min(axis=1)
    if np.mean(np.isfinite(gap)) < 0.1:
        return float("inf")
    return float(np.median(gap[np.isfinite(gap)]))


def _grouped(src: np.ndarray, dst: np.ndarray, u: np.ndarray, n_v: int) -> tuple[np.ndarray, np.ndarray]:
    """(owner, item): for each query ``u[k]`` (repeats allowed), every ``dst[i]`` with
    ``src[i] == u[k]``, in the order of ``src``. Only the entries of the queried vertices
    are sorted, so the cost follows the queries, not the mesh."""
    mark = np.zeros(n_v, dtype=bool)
    mark[u] = True
    keep = mark[src]
    src, dst = src[keep], dst[keep]
    order = np.argsort(src, kind="stable")
    src, dst = src[order], dst[order]
    start = np.searchsorted(src, u)
    counts = np.searchsorted(src, u, side="right") - start
    owner = np.repeat(np.arange(len(u)), counts)
    offs = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return owner, dst[start[owner] + offs]


def _valid(q, faces, edges, keys, u, v, is_boundary_edge, boundary_vertex):
    """Validity of collapses u -> v (vectors); see the module docstring."""
    n_v = len(q)
    ok = ~(boundary_vertex[u] & boundary_vertex[v] & ~is_boundary_edge)
    # Link condition: common neighbours = 1 opposite vertex on the boundary, else 2.
    owner, w = _grouped(np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]]), u, n_v)
    vv = v[owner]
    key = np.minimum(vv, w) * n_v + np.maximum(vv, w)
    pos = np.minimum(np.searchsorted(keys, key), len(keys) - 1)
    hit = (keys[pos] == key) & (w != vv)
    ok &= np.bincount(owner[hit], minlength=len(u)) == np.where(is_boundary_edge, 1, 2)
    # Flip test over the faces around u that survive (those not containing v).
    owner, fid = _grouped(faces.ravel(), np.repeat(np.arange(len(faces)), 3), u, n_v)
    f_old = faces[fid]
    uu, vv = u[owner], v[owner]
    survives = ~np.any(f_old == vv[:, None], axis=1)
    f_new = np.where(f_old == uu[:, None], vv[:, None], f_old)
    n_old, a_old = face_normals(q, f_old)
    n_new, a_new = face_normals(q, f_new)
    good = (np.einsum("ij,ij->i", n_old, n_new) > 0.0) & (a_new > 1e-12 * np.maximum(a_old, 1e-30))
    ok &= np.bincount(owner[survives & ~good], minlength=len(u)) == 0
    return ok


def _normal(a, b, c) -> tuple[tuple, float]:
    """Unit normal and area of one triangle given as three coordinate lists."""
    e = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    f = (c[0] - a[0], c[1] - a[1], c[2] - a[2])
    n = (e[1] * f[2] - e[2] * f[1], e[2] * f[0] - e[0] * f[2], e[0] * f[1] - e[1] * f[0])
    norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) ** 0.5
    return (tuple(x / norm for x in n) if norm > 0 else (0.0, 0.0, 0.0)), 0.5 * norm


def _optimal_point(qs: np.ndarray, a, b):
    """The minimiser of the quadric ``qs`` (10,) and its error, where it is well defined
    and near the edge a-b (within the edge's length of its midpoint), else None (Garland and
    Heckbert's optimal placement). Plain Python on one 3 x 3 system: it runs once per edge
    the sequential stage costs."""
    a00, a01, a02, b0, a11, a12, b1, a22, b2, c = qs.tolist()
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    tr = a00 + a11 + a22
    if tr <= 0 or 4.0 * det <= PLACEMENT_CONDITION * tr ** 3:
        return None
    p = (-(c00 * b0 + c01 * b1 + c02 * b2) / det, -(c01 * b0 + c11 * b1 + c12 * b2) / det,
         -(c02 * b0 + c12 * b1 + c22 * b2) / det)
    mid = [0.5 * (x + y) for x, y in zip(a, b)]
    if sum((x - m) ** 2 for x, m in zip(p, mid)) > sum((x - y) ** 2 for x, y in zip(a, b)):
        return None
    # x^T Q x at the minimiser: c + b . p
    return p, c + b0 * p[0] + b1 * p[1] + b2 * p[2]


def _remap(faces: np.ndarray, u: np.ndarray, v: np.ndarray, n_v: int) -> np.ndarray:
    """Faces after the collapses u -> v, without the ones that degenerate."""
    remap = np.arange(n_v)
    remap[u] = v
    f = remap[faces]
    return f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]


class QuadricDecimator:
    """Decimates one cloth goal mesh and records every mesh with <= ``max_faces`` faces.

    Args:
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) int rest-mesh triangles (e.g. ``kp_warp.geometry.grid_faces``).
        max_faces: the largest face count to record (Alg. 1's largest N_S).
        stage1_faces: where the batched stage hands over to the sequential one.
        boundary_weight: weight of the boundary-constraint planes.
        seed: seed of the random tie-break between equal-cost collapses in stage 1.
        placement: 'optimal' (the quadric's minimiser where it is well defined, stage 2) or
            'vertex' (every vertex stays on its particle).
        fit: optional ``fit(q (M, 3), faces (F, 3)) -> comparable``, lower is better
            (``kp_warp.simplify.refine.ModelFit``): from ``max_faces`` + 2 faces down, each
            collapse is the best-fitting of the ``lookahead`` cheapest valid ones.
        lookahead: collapses compared per step with ``fit``.
        keep: particles never removed nor moved (:func:`outline_corners`).
    """

    def __init__(self, goal_q: np.ndarray, faces: np.ndarray, max_faces: int = 32,
                 stage1_faces: int = 200, boundary_weight: float = BOUNDARY_WEIGHT, seed: int = 0,
                 placement: str = "optimal", fit=None, lookahead: int = LOOKAHEAD, keep=None):
        self.q = np.asarray(goal_q, dtype=np.float64)
        if placement not in ("optimal", "vertex"):
            raise ValueError(f"placement must be 'optimal' or 'vertex', got {placement!r}")
        self.placement = placement
        self.fit, self.lookahead = fit, int(lookahead)
        self.keep = np.zeros(len(self.q), dtype=bool)
        if keep is not None:
            self.keep[np.asarray(keep, dtype=np.int64)] = True
        self._moved = self._positions = None
        self.faces0 = np.asarray(faces, dtype=np.int64)
        self.max_faces = int(max_faces)
        self.stage1_faces = int(max(stage1_faces, 4 * max_faces))
        self.boundary_weight = boundary_weight
        self.rng = np.random.default_rng(seed)
        extent = float(np.max(np.ptp(self.q, axis=0))) if len(self.q) else 1.0
        # Costs below this (m^4: area x squared distance) count as ties.
        self.cost_tol = 1e-12 * max(extent, 1e-9) ** 4
        self.snapshots: dict[int, Snapshot] = {}
        self._run()

    # -- driver ---------------------------------------------------------------------------
    def _run(self) -> None:
        n_v = len(self.q)
        # Vertices never move (every collapse lands on an existing vertex), so each one's
        # quadric monomials are fixed.
        self.mono = _monomials(self.q)
        self.quad = initial_quadrics(self.q, self.faces0, self.boundary_weight)
        # Working arrays are compacted to the surviving vertices as the mesh shrinks;
        # ``self.ids`` maps a working index to its particle.
        self.ids = np.arange(n_v, dtype=np.int64)
        faces = self.faces0.copy()
        self._record(faces)
        faces = self._batched(faces)
        faces = self._compact(faces)
        self._stage1, self._pre = faces.copy(), dict(self.snapshots)
        self._sequential(faces)

    def guided(self, fit, lookahead: int = LOOKAHEAD) -> dict:
        """The models of a second stage 2, run from this decimation's stage-1 mesh with its
        last steps guided by ``fit`` (see ``fit`` above): {face count: Snapshot}. The two
        share the batched stage."""
        plain, own = self.snapshots, (self.fit, self.lookahead)
        self.snapshots, self.fit, self.lookahead = dict(self._pre), fit, int(lookahead)
        try:
            self._sequential(self._stage1.copy())
            return self.snapshots
        finally:
            self.snapshots, (self.fit, self.lookahead) = plain, own

    def _compact(self, faces: np.ndarray) -> np.ndarray:
        used, inv = np.unique(faces, return_inverse=True)
        self.ids, self.q, self.mono, self.quad = self.ids[used], self.q[used], self.mono[used], self.quad[used]
        return inv.reshape(-1, 3).astype(np.int64)

    def _record(self, faces: np.ndarray) -> None:
        f = len(faces)
        if f <= self.max_faces and f not in self.snapshots:
            used, inv = np.unique(faces, return_inverse=True)
            q = None
            if self._moved is not None and any(self._moved[i] for i in used):
                q = np.asarray([self._positions[i] for i in used], dtype=np.float64)
            self.snapshots[f] = Snapshot(self.ids[used], inv.reshape(-1, 3).astype(np.int64), q=q)

    def _costs(self, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Quadric error of collapsing each edge onto its first / second endpoint."""
        a, b = edges[:, 0], edges[:, 1]
        qs = self.quad[a] + self.quad[b]
        return np.einsum("ek,ek->e", self.mono[a], qs), np.einsum("ek,ek->e", self.mono[b], qs)

    # -- stage 1 --------------------------------------------------------------------------
    def _batched(self, faces: np.ndarray) -> np.ndarray:
        n_v = len(self.q)
        edges, keys, counts, _ = edge_table(faces, n_v)
        blocked = np.zeros(n_v, dtype=bool)
        while len(faces) > self.stage1_faces:
            if 2 * len(faces) < n_v:
                old_ids = self.ids
                faces = self._compact(faces)
                blocked = blocked[np.searchsorted(old_ids, self.ids)]
                n_v = len(self.q)
                edges, keys, counts, _ = edge_table(faces, n_v)
            is_b = counts == 1
            bvert = np.zeros(n_v, dtype=bool)
            bvert[edges[is_b].ravel()] = True
            a, b = edges[:, 0], edges[:, 1]
            ca, cb = self._costs(edges)
            # Directed collapses u -> v: (b -> a) costs ca, (a -> b) costs cb.
            du = np.concatenate([b, a])
            dv = np.concatenate([a, b])
            dc = np.maximum(np.concatenate([ca, cb]), 0.0)
            dbe = np.concatenate([is_b, is_b])
            dc[bvert[du] & bvert[dv] & ~dbe] = np.inf            # would pinch the boundary
            dc[self.keep[self.ids[du]]] = np.inf                 # an outline corner stays
            # Each vertex's cheapest outgoing collapse (the first such edge on ties).
            cost_u = np.full(n_v, np.inf)
            np.minimum.at(cost_u, du, dc)
            first = np.full(n_v, len(du))
            best = np.flatnonzero(dc == cost_u[du])
            np.minimum.at(first, du[best], best)
            target = np.where(first < len(du), dv[np.minimum(first, len(du) - 1)], -1)
            cost_u[blocked] = np.inf
            finite = np.isfinite(cost_u)
            if not np.any(finite):
                break
            # Cheap first: only the cheaper half (ties of flat regions all pass).
            level = np.floor(cost_u / self.cost_tol)
            gate = np.quantile(level[finite], 0.5)
            cand = finite & (level <= gate)
            # Random-key local minima, three Luby passes: an independent vertex set, so
            # the removed vertices have disjoint face fans.
            key = np.where(cand, level + self.rng.random(n_v), np.inf)
            chosen = np.zeros(n_v, dtype=bool)
            alive = cand.copy()
            for _ in range(3):
                k = np.where(alive, key, np.inf)
                nb = np.full(n_v, np.inf)
                np.minimum.at(nb, a, k[b])
                np.minimum.at(nb, b, k[a])
                new = alive & (k < nb)
                chosen |= new
                gone = new.copy()
                gone[b[new[a]]] = True
                gone[a[new[b]]] = True
                alive &= ~gone
                if not np.any(alive):
                    break
            sel = np.flatnonzero(chosen)
            sel = sel[np.argsort(cost_u[sel], kind="stable")]
            sel = sel[: max(1, (len(faces) - self.stage1_faces + 1) // 2)]
            if len(sel) == 0:
                break
            u, v = sel, target[sel]
            eidx = np.searchsorted(keys, np.minimum(u, v) * n_v + np.maximum(u, v))
            ok = _valid(self.q, faces, edges, keys, u, v, is_b[eidx], bvert)
            # Rejected vertices wait one round; while a round makes no progress they stay
            # blocked, so the loop cannot cycle and ends when no candidate is left.
            new_block = np.zeros(n_v, dtype=bool)
            new_block[u[~ok]] = True
            u, v = u[ok], v[ok]
            # Collapses in one round are checked one by one; a pair of them can still
            # interact through shared neighbours, so verify the merged mesh and retry
            # without the collapses near any defect.
            for _ in range(8):
                if len(u) == 0:
                    break
                new_faces = _remap(faces, u, v, n_v)
                n_edges, n_keys, n_counts, _ = edge_table(new_faces, n_v)
                bad_v = np.zeros(n_v, dtype=bool)
                bad_v[n_edges[n_counts > 2].ravel()] = True
                nb_count = np.bincount(n_edges[n_counts == 1].ravel(), minlength=n_v)
                bad_v |= (nb_count != 0) & (nb_count != 2)
                if not np.any(bad_v):
                    break
                near = bad_v[v] | bad_v[u]
                near |= np.isin(u, np.concatenate([b[bad_v[a]], a[bad_v[b]]]))
                if not np.any(near):
                    near[:] = True
                new_block[u[near]] = True
                u, v = u[~near], v[~near]
            else:
                u = u[:0]
            if len(u) == 0:
                blocked |= new_block
                continue
            blocked = new_block
            np.add.at(self.quad, v, self.quad[u])
            faces = new_faces
            edges, keys, counts = n_edges, n_keys, n_counts
        return faces

    # -- stage 2 --------------------------------------------------------------------------
    def _sequential(self, faces: np.ndarray) -> None:
        """Greedy single collapses, the cheapest valid edge first. The mesh is small here
        (about ``stage1_faces``), where NumPy's per-call cost dominates, so this is plain
        Python on adjacency sets, with the costs kept in a heap and recomputed only around
        the vertex that each collapse changes."""
        q, mono = [tuple(x) for x in self.q.tolist()], self.mono.copy()
        quad = self.quad.copy()
        moved = [False] * len(q)
        self._positions, self._moved = q, moved
        keep = self.keep[self.ids].tolist()
        faces = [list(f) for f in faces.tolist()]
        alive = [True] * len(faces)
        vf = [set() for _ in q]              # vertex -> ids of its live faces
        for fid, f in enumerate(faces):
            for x in f:
                vf[x].add(fid)
        nbr = [set() for _ in q]
        for f in faces:
            for x, y in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
                nbr[x].add(y)
                nbr[y].add(x)

        def edge_faces(x, y):
            return vf[x] & vf[y]

        def on_boundary(x):
            return any(len(edge_faces(x, y)) == 1 for y in nbr[x])

        bvert = [on_boundary(x) for x in range(len(q))]
        heap, stamp = [], {}

        def push(x, y):
            x, y = min(x, y), max(x, y)
            kx, ky = keep[x], keep[y]
            if kx and ky:
                return
            qs = quad[x] + quad[y]
            ca, cb = float(mono[x] @ qs), float(mono[y] @ qs)
            if kx or ky:     # an outline corner stays, where it is
                ca, cb = (ca, np.inf) if kx else (np.inf, cb)
            u, v, c = (y, x, ca) if ca <= cb else (x, y, cb)
            pos = q[v]
            if self.placement == "optimal" and not keep[v]:
                opt = _optimal_point(qs, q[x], q[y])
                if opt is not None and opt[1] < c:
                    pos, c = opt
            stamp[x, y] = stamp.get((x, y), 0) + 1
            heapq.heappush(heap, (max(c, 0.0), x, y, stamp[x, y], u, v, pos))

        def valid(u, v, pos):
            be = len(edge_faces(u, v)) == 1
            if bvert[u] and bvert[v] and not be:
                return False
            if len(nbr[u] & nbr[v]) != (1 if be else 2):
                return False
            # Every surviving face around u or v, with both at ``pos``, keeps its side.
            for fid in vf[u] ^ vf[v]:
                f = faces[fid]
                g = [pos if x in (u, v) else q[x] for x in f]
                n_old, a_old = _normal(q[f[0]], q[f[1]], q[f[2]])
                n_new, a_new = _normal(*g)
                if not (sum(i * j for i, j in zip(n_old, n_new)) > 0.0 and a_new > 1e-12 * max(a_old, 1e-30)):
                    return False
            return True

        for x in range(len(q)):
            for y in nbr[x]:
                if x < y:
                    push(x, y)
        count = len(faces)
        self._record_faces(faces, alive)
        while count > 2:
            # The cheapest valid collapse; once the mesh is small enough to be recorded and a
            # ``fit`` is given, the best-fitting of the ``lookahead`` cheapest valid ones.
            want = self.lookahead if (self.fit is not None and count <= self.max_faces + 2) else 1
            skipped, found = [], []
            while heap and len(found) < want:
                entry = heapq.heappop(heap)
                c, x, y, st, u, v, pos = entry
                if stamp.get((x, y)) != st:
                    continue
                (found if valid(u, v, pos) else skipped).append(entry)
            if not found:
                break
            pick = found[0]
            if len(found) > 1:
                live = [f for f, a in zip(faces, alive) if a]
                scores = []
                for entry in found:
                    u, v, pos = entry[4], entry[5], entry[6]
                    g = [[v if w == u else w for w in f] for f in live]
                    g = np.array([f for f in g if len(set(f)) == 3], dtype=np.int64)
                    used, inv = np.unique(g, return_inverse=True)
                    pts = np.array([pos if w == v else q[w] for w in used.tolist()], dtype=np.float64)
                    scores.append(self.fit(pts, inv.reshape(-1, 3)))
                pick = found[min(range(len(found)), key=lambda i: scores[i])]
            for entry in skipped + [e for e in found if e is not pick]:
                heapq.heappush(heap, entry)
            c, x, y, st, u, v, pos = pick
            # Collapse u -> v.
            del stamp[x, y]
            quad[v] = quad[v] + quad[u]
            if pos != q[v]:
                q[v] = pos
                mono[v] = _monomials(np.asarray([pos]))[0]
                moved[v] = True
            for fid in list(vf[u]):
                f = faces[fid]
                if v in f:
                    alive[fid] = False
                    count -= 1
                    for z in f:
                        vf[z].discard(fid)
                else:
                    f[f.index(u)] = v
                    vf[v].add(fid)
            vf[u].clear()
            for w in nbr[u]:
                nbr[w].discard(u)
                stamp.pop((min(u, w), max(u, w)), None)
                if w != v:
                    nbr[w].add(v)
                    nbr[v].add(w)
            nbr[u].clear()
            for w in nbr[v] | {v}:
                bvert[w] = on_boundary(w)
            for w in nbr[v]:
                push(v, w)
            self._record_faces(faces, alive)

    def _record_faces(self, faces: list, alive: list) -> None:
        if sum(alive) <= self.max_faces:
            self._record(np.array([f for f, a in zip(faces, alive) if a], dtype=np.int64).reshape(-1, 3))

    # -- access ---------------------------------------------------------------------------
    def at(self, n_faces: int) -> Snapshot:
        """The recorded mesh with the largest face count <= ``n_faces`` (or the smallest)."""
        counts = sorted(self.snapshots)
        if not counts:
            raise RuntimeError("decimation recorded no mesh; is the goal mesh empty?")
        below = [c for c in counts if c <= n_faces]
        return self.snapshots[below[-1] if below else counts[0]]
