"""Hausdorff distance between a cloth goal mesh and its simplification (paper Eq. 4).

Exact point-to-triangle distances, no random sampling, so the goal against itself reads 0
and layers a few millimetres apart are resolved:

- goal -> simplified: every goal particle against every simplified triangle;
- simplified -> goal: points on each simplified triangle (its vertices, points along its
  sides and a lattice inside, as fine as the goal mesh's edges) against the goal mesh's
  triangles. A KD-tree over the goal particles finds, for each point, its nearest
  particle, whose triangles give a distance that is an upper bound (and usually the
  answer); only points whose bound could raise the maximum are measured exactly, against
  every goal triangle that can hold their nearest goal point.

The first direction is exact at the particles. The second is exact at the lattice points,
and the supremum over the simplified surface exceeds their maximum by at most the
lattice's covering radius, ``spacing / sqrt(2)``.

Both directions are maxima over per-triangle pieces (every particle's distance to one
simplified triangle; one simplified triangle's largest distance to the goal), cached by
the triangle's vertex positions: the successive models of Alg. 1 share all but the few
triangles around one collapse, so each piece is computed once per goal.
"""

from __future__ import annotations

import numpy as np

LATTICE_SPACING = 2.0
"""Spacing of the points on the simplified triangles, in median goal-mesh edge lengths."""
REFINE = 8
"""Nearest goal index points whose triangles bound a lattice point's distance before it is
measured against every goal triangle that can hold its nearest goal point."""


class Triangles:
    """Triangles prepared for exact point distances.

    Attributes (F triangles):
        a: (F, 3) first vertices, metres.
        frame: (F, 3, 3) rows n, gv, gw: for d = p - a, d.n is the height of p over the
            plane and (d.gv, d.gw) the barycentric coordinates of its projection along
            b - a and c - a; all zero for a degenerate triangle (never "inside").
        start: (F, 3, 3) the three sides' start points a, b, c, metres.
        side: (F, 3, 3) the sides b - a, c - b, a - c, metres.
        side2: (F, 3) their squared lengths, m^2.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray, c: np.ndarray):
        a, b, c = (np.asarray(x, np.float64) for x in (a, b, c))
        e0, e1 = b - a, c - a
        n = np.cross(e0, e1)
        nn = np.linalg.norm(n, axis=1, keepdims=True)
        d00, d01, d11 = (np.sum(x * y, axis=1, keepdims=True) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
        den = d00 * d11 - d01 * d01
        ok = (nn > 1e-12 * np.maximum(d00, d11)) & (den > 0)
        den = np.where(ok, den, 1.0)
        self.a = a
        self.frame = np.where(ok[:, :, None], np.stack([n / np.where(ok, nn, 1.0), (d11 * e0 - d01 * e1) / den,
                                                        (d00 * e1 - d01 * e0) / den], axis=1), 0.0)
        self.start = np.stack([a, b, c], axis=1)
        self.side = np.stack([b - a, c - b, a - c], axis=1)
        self.side2 = np.sum(self.side ** 2, axis=2)

    def __len__(self) -> int:
        return len(self.a)

    def distance(self, p: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Exact distance from each point to its own triangle, metres.

        Args:
            p: (P, 3) points, metres.
            k: (P,) int, the triangle of each point.

        Returns:
            (P,) float64.
        """
        d = p - self.a[k]
        hvw = np.einsum("px,pyx->py", d, self.frame[k])
        h, v, w = hvw[:, 0], hvw[:, 1], hvw[:, 2]
        inside = (v >= 0) & (w >= 0) & (v + w <= 1) & np.any(hvw != 0, axis=1)
        d2 = np.where(inside, h * h, np.inf)
        start, side, side2 = self.start[k], self.side[k], self.side2[k]
        for e in range(3):
            ds, sd = p - start[:, e], side[:, e]
            t = np.clip(np.einsum("px,px->p", ds, sd) / np.where(side2[:, e] > 0, side2[:, e], 1.0), 0.0, 1.0)
            r = ds - t[:, None] * sd
            d2 = np.minimum(d2, np.einsum("px,px->p", r, r))
        return np.sqrt(d2)

    def distance_all(self, p: np.ndarray) -> np.ndarray:
        """Exact distance from every point to every triangle, metres: (P, F) float64.

        The same formulas as :meth:`distance`, with the dot products expanded into one
        matrix product (so squared distances near zero carry rounding of about
        ``eps * |p|^2``: distances of about 1e-8 m read for points on a triangle)."""
        f = len(self)
        vecs = np.concatenate([self.frame, self.side, self.start], axis=1)      # (F, 9, 3)
        # einsum, not a BLAS product: a threaded BLAS on a (P, 3) x (3, 9F) product loses
        # more to its threads than it gains on a shared machine.
        pc = np.einsum("px,kx->pk", p, vecs.reshape(-1, 3)).reshape(len(p), f, 9)
        off = np.einsum("fkx,fkx->fk", vecs, np.concatenate([np.repeat(self.a[:, None], 3, 1), self.start,
                                                             self.start], axis=1))   # a.frame, s.side, s.s
        h, v, w = (pc[:, :, i] - off[:, i] for i in range(3))
        ok = np.any(self.frame != 0, axis=(1, 2))
        d2 = np.where(ok & (v >= 0) & (w >= 0) & (v + w <= 1), h * h, np.inf)
        pp = np.einsum("px,px->p", p, p)[:, None]
        for e in range(3):
            pd = pc[:, :, 3 + e] - off[:, 3 + e]
            ps = pp - 2.0 * pc[:, :, 6 + e] + off[:, 6 + e]
            length2 = self.side2[:, e]
            t = np.clip(pd / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
            d2 = np.minimum(d2, ps - 2.0 * t * pd + t * t * length2)
        return np.sqrt(np.maximum(d2, 0.0))


def triangle_lattice(a: np.ndarray, b: np.ndarray, c: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic points on triangles: rows parallel to each one's longest side, at
    most ``spacing / 2`` apart, each cut into intervals of at most ``spacing``. The rows
    include the vertices and the sides, and the count grows with the area (a sliver gets
    little more than its sides). The cross-sections parallel to the longest side shrink
    from it to the opposite vertex, so every point of a triangle lies within half a row
    gap of a longer row at its own position along it, hence within ``spacing / sqrt(2)``
    of one of its lattice points.

    Args:
        a, b, c: (T, 3) vertices, metres.

    Returns:
        ((P, 3) float64 points, metres; (P,) int64 triangle of each point).
    """
    tri = np.stack([a, b, c], axis=1).astype(np.float64)                  # (T, 3, 3)
    sides = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)                 # a-b, b-c, c-a
    k = np.argmax(sides, axis=1)[:, None]
    a, b, c = (np.take_along_axis(tri, ((k + i) % 3)[:, :, None], axis=1)[:, 0] for i in range(3))
    base = np.linalg.norm(b - a, axis=1)
    height = np.linalg.norm(np.cross(b - a, c - a), axis=1) / np.maximum(base, 1e-300)
    rows = np.maximum(1, np.ceil(2.0 * height / spacing)).astype(np.int64) + 1   # per triangle
    tri_of_row = np.repeat(np.arange(len(tri)), rows)
    t = (np.arange(rows.sum()) - np.repeat(np.cumsum(rows) - rows, rows)) / (rows[tri_of_row] - 1)
    counts = np.maximum(1, np.ceil((1.0 - t) * base[tri_of_row] / spacing)).astype(np.int64)
    row = np.repeat(np.arange(len(t)), counts + 1)
    s = (np.arange(len(row)) - np.repeat(np.cumsum(counts + 1) - counts - 1, counts + 1)) / counts[row]
    owner = tri_of_row[row]
    left = a[owner] + t[row, None] * (c - a)[owner]
    right = b[owner] + t[row, None] * (c - b)[owner]
    return left + s[:, None] * (right - left), owner


class HausdorffError:
    """Alg. 1 line 4 for cloth: distance between the goal mesh and a simplified mesh.

    Args:
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) int goal-mesh triangles.
        lattice_spacing: spacing of the points measured on the simplified triangles, in
            median goal-mesh edge lengths.
    """

    def __init__(self, goal_q: np.ndarray, faces: np.ndarray, lattice_spacing: float = LATTICE_SPACING):
        from scipy.spatial import cKDTree

        self.goal_q = np.asarray(goal_q, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.goal_tris = Triangles(*(self.goal_q[self.faces[:, k]] for k in range(3)))
        sides = np.sqrt(self.goal_tris.side2)                        # (F, 3)
        edge = float(np.median(sides))
        self.spacing = lattice_spacing * edge
        # An index of points on the goal mesh, each listing triangles it lies on, such that
        # every goal point lies within rho of an index point that lists its triangle. Every
        # point of a triangle lies within its "reach" (circumradius, or longest side) of a
        # vertex, so the particles, listing the triangles around them, cover the triangles
        # of reach <= rho; the few larger ones (an index-copy goal's crease walls) add
        # lattices of their own, rho * sqrt(2) apart.
        area2 = np.linalg.norm(np.cross(self.goal_tris.side[:, 0], -self.goal_tris.side[:, 2]), axis=1)
        reach = np.minimum(np.prod(sides, axis=1) / np.maximum(2.0 * area2, 1e-300), sides.max(axis=1))
        self.rho = 1.5 * float(np.median(reach))
        flat = self.faces.ravel()
        order = np.argsort(flat, kind="stable")
        counts = np.bincount(flat, minlength=len(self.goal_q))
        slot = np.arange(len(flat)) - np.repeat(np.cumsum(counts) - counts, counts)
        fan = np.full((len(self.goal_q), max(1, counts.max())), -1, np.int64)
        fan[flat[order], slot] = order // 3
        large = np.flatnonzero(reach > self.rho)
        extra, owner = triangle_lattice(*(self.goal_q[self.faces[large, k]] for k in range(3)), self.rho * np.sqrt(2.0))
        own = np.full((len(extra), fan.shape[1]), -1, np.int64)
        own[:, 0] = large[owner]
        self._index_tris = np.concatenate([fan, own])                 # (index points, D)
        self.tree = cKDTree(np.concatenate([self.goal_q, extra]))
        self._tol = 1e-9 * float(np.max(np.ptp(self.goal_q, axis=0)))
        self._to_tri: dict[bytes, np.ndarray] = {}
        self._from_tri: dict[bytes, float] = {}

    @staticmethod
    def _key(tri: np.ndarray) -> bytes:
        return tri[np.lexsort(tri.T[::-1])].tobytes()

    def _to_listed(self, points: np.ndarray, index: np.ndarray) -> np.ndarray:
        """(P,) least distance from each point to the goal triangles listed by its index
        points ``index[p]`` (an upper bound on its distance to the goal mesh)."""
        tris = self._index_tris[index].reshape(len(points), -1)
        owner, slot = np.nonzero(tris >= 0)
        out = np.full(len(points), np.inf)
        np.minimum.at(out, owner, self.goal_tris.distance(points[owner], tris[owner, slot]))
        return out

    def distance_to_goal(self, points: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
        """Exact distance from each point to the goal mesh, metres.

        Args:
            points: (P, 3) metres.
            bound: (P,) an upper bound on each distance, metres.
        """
        if bound is None:
            bound = self._to_listed(points, self.tree.query(points)[1])
        balls = self.tree.query_ball_point(points, bound + self.rho + self._tol)
        owner = np.repeat(np.arange(len(points)), [len(b) for b in balls])
        tris = self._index_tris[np.concatenate([np.asarray(b, np.int64) for b in balls])]
        keep = tris >= 0
        nf = len(self.faces)
        pair = np.unique(np.repeat(owner, tris.shape[1])[keep.ravel()] * nf + tris[keep])
        out = np.full(len(points), np.inf)
        np.minimum.at(out, pair // nf, self.goal_tris.distance(points[pair // nf], pair % nf))
        return out

    def _triangle_to_goal(self, tri: np.ndarray, floor: float) -> float:
        """max(floor, max over one simplified triangle's lattice of the exact distance to
        the goal), metres; cached per triangle, as the exact maximum or, where the lattice
        provably lies within a floor of the goal, as that floor."""
        key = self._key(tri)
        known, exact = self._from_tri.get(key, (None, False))
        if known is not None and (exact or known <= floor):
            return max(floor, known)
        pts = triangle_lattice(tri[None, 0], tri[None, 1], tri[None, 2], self.spacing)[0]
        # Index points lie on the goal, so one within the floor of every lattice point
        # bounds the triangle below the floor (a search bounded by it is quick).
        near = self.tree.query(pts, distance_upper_bound=floor)[0] if floor > 0 else np.array([np.inf])
        if np.all(np.isfinite(near)):
            self._from_tri[key] = (float(near.max()), False)
            return floor
        index = self.tree.query(pts)[1]
        # Upper bounds, tightened while a point stays in the running: the triangles listed
        # at its nearest index point, then at the REFINE nearest ones, then the exact
        # distance.
        upper = self._to_listed(pts, index)
        best, batch = -np.inf, 1
        cand = np.argsort(-upper, kind="stable")
        while len(cand):
            now, cand = cand[:batch], cand[batch:]
            upper[now] = np.minimum(upper[now], self._to_listed(pts[now], self.tree.query(pts[now], k=REFINE)[1]))
            now = now[upper[now] > best + self._tol]
            if len(now):
                best = max(best, float(self.distance_to_goal(pts[now], upper[now]).max()))
            cand = cand[upper[cand] > best + self._tol]
            batch *= 4
        self._from_tri[key] = (best, True)
        return max(floor, best)

    def goal_to_simplified(self, simplified_q: np.ndarray, simplified_faces: np.ndarray) -> float:
        """max over goal particles of the distance to the simplified mesh, metres (exact)."""
        tris = np.asarray(simplified_q, np.float64)[simplified_faces]
        keys = [self._key(t) for t in tris]
        new = [k for k, key in enumerate(keys) if key not in self._to_tri]
        if new:
            cols = Triangles(tris[new, 0], tris[new, 1], tris[new, 2]).distance_all(self.goal_q)
            self._to_tri.update({keys[k]: cols[:, i] for i, k in enumerate(new)})
        return float(np.min([self._to_tri[key] for key in keys], axis=0).max())

    def simplified_to_goal(self, simplified_q: np.ndarray, simplified_faces: np.ndarray, floor: float = 0.0) -> float:
        """max(floor, max over the simplified mesh's lattice points of the exact distance to
        the goal mesh), metres. A triangle is measured only where it could exceed the
        floor, so the symmetric distance passes the goal-to-simplified one."""
        best = float(floor)
        for tri in np.asarray(simplified_q, np.float64)[simplified_faces]:
            best = self._triangle_to_goal(tri, best)
        return best

    def __call__(self, simplified_q: np.ndarray, simplified_faces: np.ndarray, one_sided: bool = False) -> float:
        """Hausdorff distance, metres.

        Args:
            simplified_q: (M, 3) simplified vertices at the goal, metres.
            simplified_faces: (F_s, 3) int.
            one_sided: Eq. 4 as written, max over the simplified model of the distance to
                the goal; otherwise the symmetric distance (also the goal to the
                simplified model, which is what catches a missing layer).
        """
        if one_sided:
            return self.simplified_to_goal(simplified_q, simplified_faces)
        return self.simplified_to_goal(simplified_q, simplified_faces, self.goal_to_simplified(simplified_q, simplified_faces))
