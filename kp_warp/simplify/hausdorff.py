"""Hausdorff distance between a cloth goal mesh and its simplification (paper Eq. 4).

Point-to-triangle distances, no random sampling, so the goal against itself reads 0 and
layers a few millimetres apart are resolved:

- goal -> simplified: every goal particle against every simplified triangle, exact (the
  goal is taken as its particles in this direction);
- simplified -> goal: the supremum over each simplified triangle of the distance to the
  goal mesh, by branch and bound (:meth:`HausdorffError._triangle_to_goal`): the triangle
  is cut into four, and again, only where a bound on a piece could still exceed the best
  exact distance found. The result is a distance at a real point of the model, so never
  above the supremum, and at most :data:`TOLERANCE` goal edges below it (0.31 mm on the
  paper's 6.25 mm grid). Each piece vertex's distance to the goal mesh comes from Warp's
  BVH (``wp.Mesh``, :meth:`HausdorffError.nearest_face`): the query finds the nearest
  goal triangle, and the distance to it is taken in float64.

Alg. 1 needs the error only well enough to compare it with its threshold, so it passes
the threshold as ``resolve``: below it the supremum is only shown to be within
``resolve + tolerance``, which keeps a model lying on the goal (error 0) from being cut
into pieces a tolerance wide. (The lattice this replaces, two goal edges apart, could read
up to spacing / sqrt(2) low: 8.8 mm on 100 x 100, 20 mm on the 40 x 40 paper-size cloth.)

Both directions are maxima over per-triangle pieces (every particle's distance to one
simplified triangle; one simplified triangle's largest distance to the goal), cached by
the triangle's vertex positions: the successive models of Alg. 1 share all but the few
triangles around one collapse, so each piece is computed once per goal.
"""

from __future__ import annotations

import numpy as np

TOLERANCE = 0.05
"""How far below the true simplified-to-goal distance the measured one may read, in median
goal-mesh edge lengths: 0.31 mm at the paper's 6.25 mm spacing, 0.71 mm on the 40 x 40
paper-size cloth, a tenth or less of the half-layer-gap thresholds (about 4 mm) it is
compared with."""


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


def _cover_radius(side: np.ndarray) -> np.ndarray:
    """(T,) the farthest any point of a triangle lies from its nearest vertex, from its side
    lengths (T, 3): the circumradius of an acute triangle, else half its longest side."""
    a, b, c = np.sort(side, axis=1).T
    s2 = 0.5 * (a + b + c)
    area = np.sqrt(np.maximum(s2 * (s2 - a) * (s2 - b) * (s2 - c), 0.0))
    acute = c * c < a * a + b * b
    return np.where(acute, a * b * c / np.maximum(4.0 * area, 1e-300), 0.5 * c)


def _split(pieces: np.ndarray) -> np.ndarray:
    """Each triangle (T, 3, 3) cut at its side midpoints into four half as wide: (4T, 3, 3)."""
    v0, v1, v2 = pieces[:, 0], pieces[:, 1], pieces[:, 2]
    m01, m12, m20 = 0.5 * (v0 + v1), 0.5 * (v1 + v2), 0.5 * (v2 + v0)
    return np.concatenate([np.stack(t, axis=1) for t in
                           ((v0, m01, m20), (m01, v1, m12), (m20, m12, v2), (m01, m12, m20))])


def point_columns(cache: dict, points: np.ndarray, tris: np.ndarray, keys: list) -> list[np.ndarray]:
    """Per triangle (F, 3, 3), the (P,) exact distances from ``points`` to it, metres, each
    computed once per key and kept in ``cache``."""
    new = [k for k, key in enumerate(keys) if key not in cache]
    if new:
        cols = Triangles(tris[new, 0], tris[new, 1], tris[new, 2]).distance_all(points)
        cache.update({keys[k]: cols[:, i] for i, k in enumerate(new)})
    return [cache[key] for key in keys]


def partial_distance(d: np.ndarray, weight: np.ndarray, fraction: float) -> float:
    """The least distance with at most ``fraction`` of the total ``weight`` farther
    (Huttenlocher, Klanderman and Rucklidge, 1993); the max of ``d`` for ``fraction`` <= 0.

    Args:
        d: (P,) distances, metres.
        weight: (P,) each distance's share (an area, say).
        fraction: the share left out.
    """
    if fraction <= 0:
        return float(d.max())
    order = np.argsort(-d, kind="stable")
    beyond = np.cumsum(weight[order])                       # weight at or beyond each distance
    k = np.searchsorted(beyond, fraction * beyond[-1], side="right")
    return float(d[order][min(k, len(d) - 1)])


class HausdorffError:
    """Alg. 1 line 4 for cloth: distance between the goal mesh and a simplified mesh.

    Args:
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) int goal-mesh triangles.
        tolerance: how far below the true simplified-to-goal distance the result may read,
            in median goal-mesh edge lengths (:data:`TOLERANCE`).
    """

    def __init__(self, goal_q: np.ndarray, faces: np.ndarray, tolerance: float = TOLERANCE):
        self.goal_q = np.asarray(goal_q, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.goal_tris = Triangles(*(self.goal_q[self.faces[:, k]] for k in range(3)))
        sides = np.sqrt(self.goal_tris.side2)                        # (F, 3)
        edge = float(np.median(sides))
        self.tolerance = tolerance * edge
        """Metres: the simplified-to-goal distance reads within this below the supremum."""
        area2 = np.linalg.norm(np.cross(self.goal_tris.side[:, 0], -self.goal_tris.side[:, 2]), axis=1)
        flat = self.faces.ravel()
        self._tol = 1e-9 * float(np.max(np.ptp(self.goal_q, axis=0)))
        self.particle_area = np.bincount(flat, weights=np.repeat(area2 / 6.0, 3), minlength=len(self.goal_q))
        """(N,) m^2: a third of the goal area of each particle's triangles (they sum to the
        goal mesh's area), the weights of the partial :meth:`goal_to_simplified`."""
        self._to_tri: dict[bytes, np.ndarray] = {}
        self._from_tri: dict[bytes, tuple[float, float]] = {}
        self._mesh = None

    def nearest_face(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact distance from each point to the goal mesh, metres, and the goal triangle
        that gives it: Warp's BVH query (``kp_warp.kernels.geometry.closest_face``, float32)
        finds the triangle, and the distance to it is taken in float64, so it is the
        distance to a real point of the goal, within float32 rounding (about 1e-8 m) of the
        least.

        Args:
            points: (P, 3) metres.

        Returns:
            ((P,) float64 metres, (P,) int64 goal triangles).
        """
        import warp as wp

        from kp_warp.kernels.geometry import closest_face

        points = np.asarray(points, np.float64)
        if self._mesh is None:
            wp.init()
            self._mesh = wp.Mesh(points=wp.array(self.goal_q.astype(np.float32), dtype=wp.vec3, device="cpu"),
                                 indices=wp.array(self.faces.astype(np.int32).ravel(), dtype=wp.int32, device="cpu"))
        face = wp.empty(len(points), dtype=int, device="cpu")
        wp.launch(closest_face, dim=len(points), device="cpu",
                  inputs=[self._mesh.id, wp.array(points.astype(np.float32), dtype=wp.vec3, device="cpu"), 1.0e6],
                  outputs=[face])
        g = face.numpy().astype(np.int64)
        return self.goal_tris.distance(points, g), g

    @staticmethod
    def _key(tri: np.ndarray) -> bytes:
        return tri[np.lexsort(tri.T[::-1])].tobytes()

    def _triangle_to_goal(self, tri: np.ndarray, floor: float, resolve: float = 0.0) -> float:
        """max(floor, the supremum over one simplified triangle of the distance to the goal
        mesh), within :attr:`tolerance` below it, metres; a supremum below ``resolve`` is
        only shown to be below ``resolve + tolerance`` (and a lower value returned).

        Branch and bound over the triangle cut into four, and again, where needed. The
        distance to the goal mesh, d, is 1-Lipschitz, and the distance to one goal triangle
        g is convex, so over a piece T with vertices v_i:
        sup_T d <= min(max_i d(v_i) + r(T), min_i (d(v_i) + max_j |v_j - v_i|),
        min_i max_j dist(v_j, g_i)), with r(T) the farthest any point of T lies from its
        nearest vertex (the circumradius, or half the longest side for a right or obtuse
        T) and g_i the goal triangle at distance d(v_i) from v_i (:meth:`nearest_face`).
        A piece whose bound is
        within ``tolerance`` of the best exact distance found (or of the floor, or of
        ``resolve``) is done;
        the others get exact distances at their vertices and are cut. Each piece is half
        as wide as its parent, so the loop ends once the pieces are about ``tolerance``
        wide, and only near where the supremum is.

        Cached per triangle as (the largest exact distance found, a bound on the supremum).
        """
        key = self._key(tri)
        lower, upper = self._from_tri.get(key, (-np.inf, np.inf))
        best = max(floor, lower)
        if upper <= max(best, resolve) + self.tolerance:
            return best
        tol = self.tolerance + self._tol
        pieces = tri[None].astype(np.float64)                            # (T, 3, 3)
        found, bound_done = lower, -np.inf
        while len(pieces):
            verts, inverse = np.unique(pieces.reshape(-1, 3), axis=0, return_inverse=True)
            d, g = self.nearest_face(verts)
            found = max(found, float(d.max()))
            best = max(best, found)
            inverse = inverse.reshape(-1, 3)
            bound = self._piece_bound(pieces, d[inverse], g[inverse])
            done = bound <= max(best, resolve) + tol
            bound_done = max(bound_done, float(bound[done].max(initial=-np.inf)))
            pieces = _split(pieces[~done])
        self._from_tri[key] = (found, min(upper, max(bound_done, found)))
        return best

    def _piece_bound(self, pieces: np.ndarray, d: np.ndarray, g: np.ndarray) -> np.ndarray:
        """(T,) upper bound on the distance to the goal over each piece (T, 3, 3), from
        upper bounds ``d`` (T, 3) on its vertices' distances and goal triangles ``g``
        (T, 3) within them (:meth:`_triangle_to_goal`)."""
        side = np.linalg.norm(pieces[:, [1, 2, 0]] - pieces, axis=2)     # v0v1, v1v2, v2v0
        reach = np.maximum(side, side[:, [2, 0, 1]])                     # farthest vertex from v_i
        lipschitz = np.min(d + reach, axis=1)
        pieces_all = np.repeat(pieces, 3, axis=0).reshape(-1, 3)         # every vertex against every g_i
        convex = self.goal_tris.distance(pieces_all, np.repeat(g.reshape(-1), 3)).reshape(-1, 3, 3).max(axis=2)
        convex = np.where(g >= 0, convex, np.inf).min(axis=1)
        return np.minimum(np.minimum(lipschitz, d.max(axis=1) + _cover_radius(side)), convex)

    def goal_distances(self, simplified_q: np.ndarray, simplified_faces: np.ndarray) -> np.ndarray:
        """(N,) distance from each goal particle to the simplified mesh, metres (exact)."""
        tris = np.asarray(simplified_q, np.float64)[simplified_faces]
        return np.min(point_columns(self._to_tri, self.goal_q, tris, [self._key(t) for t in tris]), axis=0)

    def goal_to_simplified(self, simplified_q: np.ndarray, simplified_faces: np.ndarray, fraction: float = 0.0) -> float:
        """Distance from the goal to the simplified mesh, metres (exact at the particles).

        ``fraction`` = 0: the max over the goal particles (the directed Hausdorff distance).
        Above 0, the partial distance (Huttenlocher, Klanderman and Rucklidge, 1993): the
        least d such that at most ``fraction`` of the goal's area lies farther than d from
        the simplified mesh, each particle standing for a third of its triangles' area
        (:attr:`particle_area`)."""
        return partial_distance(self.goal_distances(simplified_q, simplified_faces), self.particle_area, fraction)

    def simplified_to_goal(self, simplified_q: np.ndarray, simplified_faces: np.ndarray, floor: float = 0.0,
                           resolve: float = 0.0) -> float:
        """max(floor, the supremum over the simplified mesh of the distance to the goal
        mesh), metres: a distance measured at a point of the simplified mesh, so never above
        the supremum, and at most :attr:`tolerance` below it where the supremum exceeds
        ``resolve``. Below ``resolve`` it is only shown that the supremum is at most
        ``resolve + tolerance`` (Alg. 1 passes its threshold: what it needs to know is
        whether the error meets it). A triangle is measured only where it could exceed the
        floor, so the symmetric distance passes the goal-to-simplified one."""
        best = float(floor)
        for tri in np.asarray(simplified_q, np.float64)[simplified_faces]:
            best = self._triangle_to_goal(tri, best, resolve)
        return best

    def __call__(self, simplified_q: np.ndarray, simplified_faces: np.ndarray, one_sided: bool = False,
                 resolve: float = 0.0) -> float:
        """Hausdorff distance, metres.

        Args:
            simplified_q: (M, 3) simplified vertices at the goal, metres.
            simplified_faces: (F_s, 3) int.
            one_sided: Eq. 4 as written, max over the simplified model of the distance to
                the goal; otherwise the symmetric distance (also the goal to the
                simplified model, which is what catches a missing layer).
            resolve: the simplified-to-goal distance is resolved to within
                :attr:`tolerance` above this, metres (:meth:`simplified_to_goal`); 0: everywhere.
        """
        if one_sided:
            return self.simplified_to_goal(simplified_q, simplified_faces, resolve=resolve)
        return self.simplified_to_goal(simplified_q, simplified_faces, self.goal_to_simplified(simplified_q, simplified_faces),
                                       resolve)
