"""Planning on a coarse cloth, executing on the fine one (``planner.model=coarse``).

The planner's rollouts run on an M x M cloth of the same physical size as the task's
N x N one; the plan is executed and scored on the fine cloth. Three maps join the two,
all by nearest particle at rest (3-D rest positions, metres):

- fine -> coarse particles: the key particles (extracted on the fine goal) become the
  coarse particles nearest them, duplicates dropped, order kept;
- coarse -> fine particles: a coarse candidate becomes the fine particle nearest it. A
  plan's actions (normalised deltas, pick slots over its candidate list) are kept as they
  are; only the candidate list is mapped, so slot i picks the fine particle nearest coarse
  candidate i;
- fine -> coarse state (restriction): coarse particle j takes the fine state interpolated
  at its rest position, barycentrically over the fine rest triangle it lies on (the fine
  cloth's faces; without faces, the fine particle nearest it). The flat fine cloth then
  restricts to the flat coarse cloth at rest exactly, and any affine motion of the fine
  cloth to the same motion of the coarse one; nearest-particle snapping started each coarse
  plan with edge strains of -38% to +23% (40 to 25), a spring-back the fine cloth does not
  have. Each subgoal's, and each MPC replan's, coarse planning starts from the
  executed fine state (positions and velocities) restricted this way.

Array code only (NumPy, SciPy's KD-tree); no simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def nearest_particles(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """For each point, the index of the nearest target (Euclidean).

    Args:
        points: (P, 3) positions, metres.
        targets: (Q, 3) positions, metres, Q >= 1.

    Returns:
        (P,) int64 indices into ``targets``. Among equally near targets (a coarse particle
        midway between two fine ones) any one of them; the same one on every call.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    targets = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    if len(targets) == 0:
        raise ValueError("nearest_particles needs at least one target")
    _, idx = cKDTree(targets).query(points, k=1)
    return np.asarray(idx, dtype=np.int64)


def unique_in_order(idx: np.ndarray) -> np.ndarray:
    """``idx`` with repeats dropped, each kept where it first appears."""
    idx = np.asarray(idx, dtype=np.int64).ravel()
    _, first = np.unique(idx, return_index=True)
    return idx[np.sort(first)]


def barycentric_on_mesh(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, candidates: int = 8
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Where each point lies on a triangle mesh that is flat around it (a cloth at rest):
    the triangle that holds it and its barycentric weights there.

    Each point is projected onto the planes of the ``candidates`` triangles whose centroids
    are nearest it; the triangle kept is the one it lies most inside (the largest smallest
    weight, >= 0 inside). A point just off the mesh (a boundary within rounding) gets its
    weights clipped to >= 0 and renormalised.

    Args:
        vertices: (N, 3) mesh vertices, metres.
        faces: (F, 3) int triangles.
        points: (M, 3) query points, metres.

    Returns:
        ((M, 3) int vertex indices, (M, 3) weights >= 0 summing to 1).
    """
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    k = min(candidates, len(f))
    _, tri = cKDTree(v[f].mean(axis=1)).query(p, k=k)
    tri = tri.reshape(len(p), k)
    a, b, c = (v[f[tri, i]] for i in range(3))                       # (M, k, 3) each
    e0, e1, d = b - a, c - a, p[:, None, :] - a
    d00, d01, d11 = (e0 * e0).sum(-1), (e0 * e1).sum(-1), (e1 * e1).sum(-1)
    d20, d21 = (d * e0).sum(-1), (d * e1).sum(-1)
    den = d00 * d11 - d01 * d01
    wb = (d11 * d20 - d01 * d21) / den
    wc = (d00 * d21 - d01 * d20) / den
    w = np.stack([1.0 - wb - wc, wb, wc], axis=-1)                   # (M, k, 3)
    best = np.argmax(w.min(axis=-1), axis=1)
    rows = np.arange(len(p))
    weights = np.clip(w[rows, best], 0.0, None)
    return f[tri[rows, best]], weights / weights.sum(axis=1, keepdims=True)


@dataclass(frozen=True)
class CoarseMap:
    """Particle correspondences between a fine cloth and a coarse cloth of the same size.

    Attributes:
        coarse_of_fine: (N,) int, the coarse particle nearest each fine particle at rest.
        fine_of_coarse: (M,) int, the fine particle nearest each coarse particle at rest.
        restrict_vertices: (M, 3) int, the fine particles whose states make coarse
            particle j's (:meth:`restrict`).
        restrict_weights: (M, 3) their barycentric weights, each row summing to 1.
    """

    coarse_of_fine: np.ndarray
    fine_of_coarse: np.ndarray
    restrict_vertices: np.ndarray
    restrict_weights: np.ndarray

    @classmethod
    def between(cls, fine_rest: np.ndarray, coarse_rest: np.ndarray, fine_faces: np.ndarray | None = None,
                tol: float = 1e-6) -> "CoarseMap":
        """The map between two rest shapes that cover the same extent.

        Args:
            fine_rest: (N, 3) the fine cloth at rest, metres.
            coarse_rest: (M, 3) the coarse cloth at rest, metres.
            fine_faces: (F, 3) int, the fine rest mesh's triangles: the restriction
                interpolates over them. None: it snaps to the nearest fine particle.
            tol: how far (metres, plus the same fraction of the size) the two bounding
                boxes may differ.

        Raises:
            ValueError: the two cloths are not the same physical size (a coarse cloth at
                the fine one's spacing would be a smaller cloth, and its deltas in metres
                would mean other motions).
        """
        fine = np.asarray(fine_rest, dtype=np.float64).reshape(-1, 3)
        coarse = np.asarray(coarse_rest, dtype=np.float64).reshape(-1, 3)
        lo_f, hi_f, lo_c, hi_c = fine.min(0), fine.max(0), coarse.min(0), coarse.max(0)
        size = float(np.max(hi_f - lo_f))
        if np.max(np.abs(np.r_[lo_f - lo_c, hi_f - hi_c])) > tol * (1.0 + size):
            raise ValueError(f"the coarse cloth spans {np.round(hi_c - lo_c, 4).tolist()} m at rest, the fine one "
                             f"{np.round(hi_f - lo_f, 4).tolist()} m: planner.model=coarse needs a coarse cloth "
                             f"of the same physical size")
        near = nearest_particles(coarse, fine)
        if fine_faces is None:
            verts = np.repeat(near[:, None], 3, axis=1)
            weights = np.tile([1.0, 0.0, 0.0], (len(coarse), 1))
        else:
            verts, weights = barycentric_on_mesh(fine, np.asarray(fine_faces, dtype=np.int64), coarse)
        return cls(nearest_particles(fine, coarse), near, verts, weights)

    @property
    def coarse_count(self) -> int:
        return int(len(self.fine_of_coarse))

    def coarse_particles(self, fine_idx: np.ndarray) -> np.ndarray:
        """Fine particle indices (K,) -> the coarse particles nearest them, (K' <= K,),
        repeats dropped, first-appearance order kept."""
        return unique_in_order(self.coarse_of_fine[np.asarray(fine_idx, dtype=np.int64)])

    def fine_particles(self, coarse_idx: np.ndarray) -> np.ndarray:
        """Coarse particle indices (K,) -> the fine particles nearest them, (K,), in the
        same order (a candidate list's slots keep their meaning)."""
        return self.fine_of_coarse[np.asarray(coarse_idx, dtype=np.int64)]

    def restrict(self, fine_q: np.ndarray) -> np.ndarray:
        """Fine positions or velocities (..., N, 3) -> coarse ones (..., M, 3): each coarse
        particle's is the fine state interpolated at its rest position (linear, so an
        affine motion of the fine cloth restricts to the same motion)."""
        q = np.asarray(fine_q)
        return np.einsum("...mkd,mk->...md", q[..., self.restrict_vertices, :], self.restrict_weights)
