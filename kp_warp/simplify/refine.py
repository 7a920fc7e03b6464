"""Local search on a small simplified cloth model: edge flips (Hoppe et al., 1993), and
placed vertices put back on their particles.

An edge collapse that lands on an existing vertex can reach every vertex set, but not
every triangulation of it: the two-triangle model of a diagonal fold keeps the rest mesh's
diagonal when the fold needs the other one (the model stands on its edge, 8.5 % of the side
from the goal, against 4.5 % for the crease diagonal). Flips fix the connectivity of each
model Alg. 1 measures. A vertex the decimation placed off the particles (optimal placement,
``cloth.QuadricDecimator``) may also go back onto the particle it stands for: the quadric's
minimiser is the least-squares point, not the one nearest in the Hausdorff sense.

The search minimises, lexicographically,
1. the larger of the two distances of Alg. 1 line 4 (``reduce_action_space``): the partial
   goal-to-model distance, exact at :data:`GOAL_SAMPLES` particles, and the model-to-goal distance estimated
   on a lattice of points on each triangle (``hausdorff.triangle_lattice``, three goal edges
   apart; each point's distance is the exact one to the goal triangles around its nearest
   index point, an upper bound that is usually exact);
2. the mean of the squared distances of both sides (goal particles weighted by their area,
   lattice points by the triangle's), so that flips away from the worst spot still count.

Per-triangle pieces of both are cached by the triangle's vertex coordinates. This is a guide
for the search only: Alg. 1 measures the model it returns with the full error.
"""

from __future__ import annotations

import numpy as np

from kp_warp.simplify.cloth import Snapshot
from kp_warp.simplify.hausdorff import HausdorffError, partial_distance, point_columns, triangle_lattice

MAX_PASSES = 32
"""Moves applied at most per model (each pass applies the first that improves it)."""
GOAL_SAMPLES = 2500
"""Goal particles (evenly strided) on which the goal-to-model side is taken."""
LATTICE_EDGES = 3.0
"""Spacing of the lattice on the model's triangles, in median goal edges."""
IMPROVE_TOL = 1e-9
"""Relative change below which an objective counts as unchanged."""


class ModelFit:
    """The objective of the local search for one goal (module docstring).

    Args:
        err: the goal's :class:`HausdorffError` (its caches are shared).
        fraction: the share of the goal's area the goal-to-model side leaves out
            (``reduce.LAYER_AREA_FRACTION``).
        spacing: lattice spacing on the model's triangles, metres (None: two median goal
            edges, :data:`LATTICE_EDGES`).
    """

    def __init__(self, err: HausdorffError, fraction: float, spacing: float | None = None):
        self.err = err
        self.fraction = float(fraction)
        edge = float(np.median(np.sqrt(err.goal_tris.side2)))
        self.spacing = float(spacing) if spacing is not None else LATTICE_EDGES * edge
        stride = max(1, len(err.goal_q) // GOAL_SAMPLES)
        self.points = err.goal_q[::stride]
        area = err.particle_area[::stride]
        self.area = area / area.sum()
        self._s2g: dict[bytes, tuple[float, float, float]] = {}
        self._g2s: dict[bytes, np.ndarray] = {}

    def _to_goal(self, tri: np.ndarray) -> tuple[float, float, float]:
        """(max, area-weighted sum of squares, area) of the lattice distances of one
        triangle (3, 3) to the goal."""
        key = tri.tobytes()
        hit = self._s2g.get(key)
        if hit is None:
            pts, _ = triangle_lattice(tri[None, 0], tri[None, 1], tri[None, 2], self.spacing)
            d = self.err.nearest_face(pts)[0]
            area = 0.5 * float(np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0])))
            hit = (float(d.max()), area * float(np.mean(d * d)), area)
            self._s2g[key] = hit
        return hit

    def __call__(self, q: np.ndarray, faces: np.ndarray) -> tuple[float, float]:
        """(worst, mean square) of the model ``q`` (M, 3) metres, ``faces`` (F, 3)."""
        tris = q[faces]
        d = np.min(point_columns(self._g2s, self.points, tris, [t.tobytes() for t in tris]), axis=0)
        g2s = partial_distance(d, self.area, self.fraction)
        parts = [self._to_goal(t) for t in tris]
        s2g = max(p[0] for p in parts)
        ms = float(self.area @ (d * d)) + sum(p[1] for p in parts) / max(sum(p[2] for p in parts), 1e-300)
        return max(g2s, s2g), ms


def _better(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether objective ``a`` improves on ``b`` (lexicographic, with a tolerance)."""
    if a[0] < b[0] * (1.0 - IMPROVE_TOL) - 1e-15:
        return True
    return a[0] <= b[0] * (1.0 + IMPROVE_TOL) + 1e-15 and a[1] < b[1] * (1.0 - 1e-6)


def _flips(faces: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    """Every legal flip of a manifold triangle mesh: (face i, face j, new (2, 3) faces).

    Faces (a, b, c) and (b, a, d) sharing the interior edge a-b become (a, d, c) and
    (d, b, c), orientation kept; the flip is legal when c != d and c-d is not an edge."""
    edges: dict[tuple[int, int], int] = {}
    for fi, f in enumerate(faces.tolist()):
        for k in range(3):
            edges[f[k], f[(k + 1) % 3]] = fi
    undirected = {(min(a, b), max(a, b)) for a, b in edges}
    out = []
    for (a, b), fi in edges.items():
        fj = edges.get((b, a))
        if fj is None or a > b:
            continue
        c = int(faces[fi][(list(faces[fi]).index(b) + 1) % 3])
        d = int(faces[fj][(list(faces[fj]).index(a) + 1) % 3])
        if c == d or (min(c, d), max(c, d)) in undirected:
            continue
        out.append((fi, fj, np.array([[a, d, c], [d, b, c]], dtype=np.int64)))
    return out


def refine_model(snap: Snapshot, goal_q: np.ndarray, fit: ModelFit, max_passes: int = MAX_PASSES) -> Snapshot:
    """A model improved by flips and by placed vertices moved back onto their particles
    (module docstring); ``vertex_ids`` stay the snapshot's particles.

    Args:
        snap: a simplified model.
        goal_q: (N, 3) goal positions, metres.
        fit: the goal's :class:`ModelFit`.
        max_passes: flips at most.

    Returns:
        a new :class:`Snapshot` (``snap`` itself when no flip helps).
    """
    q = snap.positions(goal_q)
    faces = snap.faces.copy()
    particle = goal_q[snap.vertex_ids]
    best = fit(q, faces)
    changed = False
    tiny = 1e-12 * np.max(np.ptp(q, axis=0)) ** 2
    for _ in range(max_passes):
        # First improvement: each pass applies the first move that improves the model.
        choice = None
        trials = []
        for fi, fj, new in _flips(faces):
            trial = faces.copy()
            trial[[fi, fj]] = new
            tri = q[new]
            cr = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
            if np.all(cr > tiny):
                trials.append((q, trial))
        # A placed vertex back on the particle it stands for.
        for k in np.flatnonzero(np.any(q != particle, axis=1)):
            moved = q.copy()
            moved[k] = particle[k]
            trials.append((moved, faces))
        for tq, tf in trials:
            score = fit(tq, tf)
            if _better(score, best):
                choice = (score, tq, tf)
                break
        if choice is None:
            break
        best, q, faces, changed = choice[0], choice[1], choice[2], True
    if not changed:
        return snap
    placed = None if np.array_equal(q, particle) else q
    return Snapshot(snap.vertex_ids, faces, q=placed)
