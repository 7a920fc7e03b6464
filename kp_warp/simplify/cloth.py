"""Quadric edge-collapse decimation of a cloth goal (paper Sec. III-C).

Garland-Heckbert quadrics (area-weighted face planes), plus boundary-constraint planes
(through each boundary edge, perpendicular to its face, heavily weighted) so the outline
and its corners survive. Every collapse ``u -> v`` moves ``u`` onto the existing vertex
``v`` (one of the edge's endpoints), so the simplified vertices are always real particles
and the decimation runs on the goal positions with the rest-mesh connectivity.

A collapse is rejected if it would
- pinch the surface (both endpoints on the boundary but the edge is interior),
- break the link condition (the endpoints share other neighbours than the edge's
  opposite vertices), which keeps the mesh manifold,
- flip or degenerate any surviving triangle around ``u``.

Two stages, because a Python loop over 10^4 collapses is too slow:
1. **Batched rounds** (vectorised NumPy): every round ranks all edges by cost and
   collapses, at once, each edge that is the cheapest within two rings of faces around
   it. Such edges touch disjoint sets of faces, so their collapses commute and each is
   checked exactly as if it ran alone. This runs until ``stage1_faces`` faces are left.
   On the piece-wise planar goals nearly all of this work has zero quadric cost.
2. **Sequential greedy** collapses (cheapest valid edge first, all costs recomputed
   vectorised each step) from there down to 2 faces, as the authors chained pymeshlab
   from 200 faces down. Every mesh with at most ``max_faces`` faces is recorded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BOUNDARY_WEIGHT = 1e4
"""Weight of a boundary-constraint plane relative to the area weight of a face plane."""


@dataclass
class Snapshot:
    """One decimated mesh.

    Attributes:
        vertex_ids: (M,) int64 particle index of each simplified vertex.
        faces: (F_s, 3) int64 indices into ``vertex_ids``.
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
    h = np.concatenate([n, d[:, None]], axis=1)
    return w[:, None, None] * h[:, :, None] * h[:, None, :]


def edge_table(faces: np.ndarray, n_vertices: int):
    """Unique edges of a triangle mesh.

    Returns:
        edges (E, 2) int64 sorted per row; keys (E,) int64; face_count (E,) int64 (1 =
        boundary); inverse (3F,) index of each face side into ``edges`` (sides ordered
        (0,1), (1,2), (2,0)).
    """
    sides = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    sides = np.sort(sides, axis=1)
    key = sides[:, 0] * n_vertices + sides[:, 1]
    keys, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    edges = np.stack([keys // n_vertices, keys % n_vertices], axis=1)
    return edges, keys, counts, inverse


def initial_quadrics(q: np.ndarray, faces: np.ndarray, boundary_weight: float = BOUNDARY_WEIGHT,
                     face_weighting: str = "uniform") -> np.ndarray:
    """Per-vertex quadrics: face planes plus boundary-constraint planes.

    Args:
        face_weighting: 'uniform' (every face plane weighs the mean face area) or 'area'.

    Returns:
        (N, 4, 4) float64.
    """
    n_v = len(q)
    nrm, area = face_normals(q, faces)
    # Garland-Heckbert's original unweighted plane sum (scaled by the mean area to keep
    # area x distance^2 units), not the area-weighted variant: on a folded grid the thin
    # crease walls are made of few large, serrated triangles, and area weighting lets them
    # outvote the flat layers, which then get slanted onto the crease.
    weight = np.where(area > 0, np.mean(area), 0.0) if face_weighting == "uniform" else area
    kf = _plane_quadrics(nrm, -np.einsum("ij,ij->i", nrm, q[faces[:, 0]]), weight)
    quad = np.zeros((n_v, 4, 4))
    for k in range(3):
        np.add.at(quad, faces[:, k], kf)
    edges, _, counts, inverse = edge_table(faces, n_v)
    side_face = np.tile(np.arange(len(faces)), 3)
    bmask = counts[inverse] == 1
    if np.any(bmask):
        f = side_face[bmask]
        e = edges[inverse[bmask]]
        a, b = q[e[:, 0]], q[e[:, 1]]
        m = np.cross(b - a, nrm[f])
        mlen = np.linalg.norm(m, axis=1)
        m = m / np.where(mlen > 0, mlen, 1.0)[:, None]
        # Weight by the squared edge length so the constraint scales like the face terms.
        w = boundary_weight * np.sum((b - a) ** 2, axis=1)
        kb = _plane_quadrics(m, -np.einsum("ij,ij->i", m, a), w)
        np.add.at(quad, e[:, 0], kb)
        np.add.at(quad, e[:, 1], kb)
    return quad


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


def _collapse_costs(q4: np.ndarray, quad: np.ndarray, edges: np.ndarray):
    """Cost of collapsing each edge onto either endpoint; returns (cost, u, v)."""
    a, b = edges[:, 0], edges[:, 1]
    qs = quad[a] + quad[b]
    ca = np.einsum("ei,eij,ej->e", q4[a], qs, q4[a])
    cb = np.einsum("ei,eij,ej->e", q4[b], qs, q4[b])
    onto_a = ca <= cb
    cost = np.where(onto_a, ca, cb)
    v = np.where(onto_a, a, b)
    u = np.where(onto_a, b, a)
    return np.maximum(cost, 0.0), u, v


def _vertex_face_csr(faces: np.ndarray, n_v: int):
    flat = faces.ravel()
    order = np.argsort(flat, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n_v))])
    return order // 3, start


class _EdgeIndex:
    """Neighbour lists and sorted edge keys of one mesh state, for link-condition counts."""

    def __init__(self, edges: np.ndarray, n_v: int):
        src = np.concatenate([edges[:, 0], edges[:, 1]])
        dst = np.concatenate([edges[:, 1], edges[:, 0]])
        order = np.argsort(src, kind="stable")
        self.nbr = dst[order]
        self.start = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n_v))])
        self.keys = np.sort(edges[:, 0] * n_v + edges[:, 1])
        self.n_v = n_v

    def common(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(K,) number of common neighbours of each pair (u[k], v[k])."""
        counts = self.start[u + 1] - self.start[u]
        owner = np.repeat(np.arange(len(u)), counts)
        offs = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        w = self.nbr[self.start[u][owner] + offs]
        vv = v[owner]
        key = np.minimum(vv, w) * self.n_v + np.maximum(vv, w)
        pos = np.minimum(np.searchsorted(self.keys, key), len(self.keys) - 1)
        hit = (self.keys[pos] == key) & (w != vv)
        return np.bincount(owner[hit], minlength=len(u))


class _DenseAdjacency:
    """Row access like a CSR matrix's ``adj[u].multiply(adj[v]).sum(axis=1)``, for small meshes."""

    def __init__(self, edges: np.ndarray, n_v: int):
        self.m = np.zeros((n_v, n_v), dtype=bool)
        self.m[edges[:, 0], edges[:, 1]] = True
        self.m[edges[:, 1], edges[:, 0]] = True

    def common(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.count_nonzero(self.m[u] & self.m[v], axis=1)


def _adjacency(edges: np.ndarray, n_v: int):
    return _EdgeIndex(edges, n_v)


def _adjacency_matrix(edges: np.ndarray, n_v: int):
    if n_v <= 1500:
        return _DenseAdjacency(edges, n_v)
    import scipy.sparse as sp

    ones = np.ones(len(edges), dtype=np.int32)
    adj = sp.coo_matrix((ones, (edges[:, 0], edges[:, 1])), shape=(n_v, n_v))
    return (adj + adj.T).tocsr()


def _valid(q, faces, u, v, is_boundary_edge, boundary_vertex, adj, vf, vf_start, min_cos=0.0):
    """Validity of collapses u -> v (vectors); see the module docstring."""
    ok = ~(boundary_vertex[u] & boundary_vertex[v] & ~is_boundary_edge)
    # Link condition: common neighbours = 1 opposite vertex on the boundary, else 2.
    if isinstance(adj, (_DenseAdjacency, _EdgeIndex)):
        common = adj.common(u, v)
    else:
        common = np.asarray(adj[u].multiply(adj[v]).sum(axis=1)).ravel()
    ok &= common == np.where(is_boundary_edge, 1, 2)
    # Flip test over the faces around u that survive (those not containing v).
    counts = vf_start[u + 1] - vf_start[u]
    owner = np.repeat(np.arange(len(u)), counts)
    offs = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    fid = vf[vf_start[u][owner] + offs]
    f_old = faces[fid]
    uu, vv = u[owner], v[owner]
    survives = ~np.any(f_old == vv[:, None], axis=1)
    f_new = np.where(f_old == uu[:, None], vv[:, None], f_old)
    n_old, a_old = face_normals(q, f_old)
    n_new, a_new = face_normals(q, f_new)
    good = (np.einsum("ij,ij->i", n_old, n_new) > min_cos) & (a_new > 1e-12 * np.maximum(a_old, 1e-30))
    bad = survives & ~good
    ok &= np.bincount(owner[bad], minlength=len(u)) == 0
    return ok


class QuadricDecimator:
    """Decimates one cloth goal mesh and records every mesh with <= ``max_faces`` faces.

    Args:
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) int rest-mesh triangles (e.g. ``kp_warp.geometry.grid_faces``).
        max_faces: the largest face count to record (Alg. 1's largest N_S).
        stage1_faces: where the batched stage hands over to the sequential one.
        boundary_weight: weight of the boundary-constraint planes.
        seed: seed of the random tie-break between equal-cost collapses in stage 1.
    """

    def __init__(self, goal_q: np.ndarray, faces: np.ndarray, max_faces: int = 32,
                 stage1_faces: int = 200, boundary_weight: float = BOUNDARY_WEIGHT, seed: int = 0):
        self.q = np.asarray(goal_q, dtype=np.float64)
        self.faces0 = np.asarray(faces, dtype=np.int64)
        self.max_faces = int(max_faces)
        self.stage1_faces = int(max(stage1_faces, 4 * max_faces))
        self.boundary_weight = boundary_weight
        self.rng = np.random.default_rng(seed)
        q = self.q
        extent = float(np.max(np.ptp(q, axis=0))) if len(q) else 1.0
        # Costs below this (m^4: area x squared distance) count as ties.
        self.cost_tol = 1e-12 * max(extent, 1e-9) ** 4
        self.snapshots: dict[int, Snapshot] = {}
        self._run()

    # -- driver ---------------------------------------------------------------------------
    def _run(self) -> None:
        q = self.q
        n_v = len(q)
        self.q4 = np.concatenate([q, np.ones((n_v, 1))], axis=1)
        self.quad = initial_quadrics(q, self.faces0, self.boundary_weight)
        # Boundary status is topological and collapses keep it per vertex: a boundary vertex
        # only disappears into a boundary neighbour along a boundary edge.
        # Working arrays are compacted to the surviving vertices as the mesh shrinks;
        # ``self.ids`` maps a working index to its particle.
        self.ids = np.arange(n_v, dtype=np.int64)
        faces = self.faces0.copy()
        self._record(faces)
        faces = self._batched(faces)
        faces = self._compact(faces)
        self._sequential(faces)

    def _compact(self, faces: np.ndarray) -> np.ndarray:
        used, inv = np.unique(faces, return_inverse=True)
        self.ids = self.ids[used]
        self.q = self.q[used]
        self.q4 = self.q4[used]
        self.quad = self.quad[used]
        return inv.reshape(-1, 3).astype(np.int64)

    def _record(self, faces: np.ndarray) -> None:
        f = len(faces)
        if f <= self.max_faces and f not in self.snapshots:
            used, inv = np.unique(faces, return_inverse=True)
            self.snapshots[f] = Snapshot(self.ids[used], inv.reshape(-1, 3).astype(np.int64))

    def _prepare(self, faces: np.ndarray):
        n_v = len(self.q)
        edges, keys, counts, inverse = edge_table(faces, n_v)
        is_b = counts == 1
        boundary_vertex = np.zeros(n_v, dtype=bool)
        boundary_vertex[edges[is_b].ravel()] = True
        cost, u, v = _collapse_costs(self.q4, self.quad, edges)
        return edges, is_b, boundary_vertex, cost, u, v

    def _apply(self, faces: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        remap = np.arange(len(self.q))
        remap[u] = v
        np.add.at(self.quad, v, self.quad[u])
        f = remap[faces]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
        return f[keep]

    # -- stage 1 --------------------------------------------------------------------------
    def _batched(self, faces: np.ndarray) -> np.ndarray:
        n_v = len(self.q)
        edges, keys, counts, _ = edge_table(faces, n_v)
        blocked = np.zeros(n_v, dtype=bool)
        while len(faces) > self.stage1_faces:
            if 2 * len(faces) < n_v:
                old_ids = self.ids
                faces = self._compact(faces)
                keep = np.searchsorted(old_ids, self.ids)
                blocked = blocked[keep]
                n_v = len(self.q)
                edges, keys, counts, _ = edge_table(faces, n_v)
            is_b = counts == 1
            bvert = np.zeros(n_v, dtype=bool)
            bvert[edges[is_b].ravel()] = True
            a, b = edges[:, 0], edges[:, 1]
            qs = self.quad[a] + self.quad[b]
            ca = np.einsum("ei,eij,ej->e", self.q4[a], qs, self.q4[a])
            cb = np.einsum("ei,eij,ej->e", self.q4[b], qs, self.q4[b])
            # Directed collapses u -> v: (b -> a) costs ca, (a -> b) costs cb.
            du = np.concatenate([b, a])
            dv = np.concatenate([a, b])
            dc = np.maximum(np.concatenate([ca, cb]), 0.0)
            dbe = np.concatenate([is_b, is_b])
            pinch = bvert[du] & bvert[dv] & ~dbe
            dc[pinch] = np.inf
            # Each vertex's cheapest outgoing collapse.
            order = np.lexsort((dc, du))
            first = np.ones(len(order), dtype=bool)
            first[1:] = du[order][1:] != du[order][:-1]
            best = order[first]
            u_all = du[best]
            cost_u = np.full(n_v, np.inf)
            cost_u[u_all] = dc[best]
            target = np.full(n_v, -1, dtype=np.int64)
            target[u_all] = dv[best]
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
            # Targets must survive the round.
            chosen &= ~chosen[np.maximum(target, 0)]
            sel = np.flatnonzero(chosen)
            sel = sel[np.argsort(cost_u[sel], kind="stable")]
            sel = sel[: max(1, (len(faces) - self.stage1_faces + 1) // 2)]
            if len(sel) == 0:
                break
            u, v = sel, target[sel]
            ekey = np.minimum(u, v) * n_v + np.maximum(u, v)
            eidx = np.searchsorted(keys, ekey)
            vf, vf_start = _vertex_face_csr(faces, n_v)
            adj = _adjacency(edges, n_v)
            ok = _valid(self.q, faces, u, v, is_b[eidx], bvert, adj, vf, vf_start)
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
                new_faces = self._remap(faces, u, v)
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

    def _remap(self, faces: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        remap = np.arange(len(self.q))
        remap[u] = v
        f = remap[faces]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
        return f[keep]

    # -- stage 2 --------------------------------------------------------------------------
    def _sequential(self, faces: np.ndarray) -> None:
        n_v = len(self.q)
        self._record(faces)
        while len(faces) > 2:
            edges, is_b, bvert, cost, u, v = self._prepare(faces)
            order = np.argsort(cost, kind="stable")
            vf, vf_start = _vertex_face_csr(faces, n_v)
            adj = _adjacency(edges, n_v)
            head = order[:8]
            cand = head[_valid(self.q, faces, u[head], v[head], is_b[head], bvert, adj, vf, vf_start)]
            if len(cand) == 0:
                rest = order[8:]
                cand = rest[_valid(self.q, faces, u[rest], v[rest], is_b[rest], bvert, adj, vf, vf_start)]
            if len(cand) == 0:
                break
            e = cand[:1]
            faces = self._apply(faces, u[e], v[e])
            self._record(faces)

    # -- access ---------------------------------------------------------------------------
    def at(self, n_faces: int) -> Snapshot:
        """The recorded mesh with the largest face count <= ``n_faces`` (or the smallest)."""
        counts = sorted(self.snapshots)
        if not counts:
            raise RuntimeError("decimation recorded no mesh; is the goal mesh empty?")
        below = [c for c in counts if c <= n_faces]
        return self.snapshots[below[-1] if below else counts[0]]
