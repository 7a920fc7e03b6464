"""Hausdorff distance between a cloth goal mesh and its simplification (paper Eq. 4).

Both surfaces are sampled densely (``trimesh.sample.sample_surface`` with a fixed seed)
and nearest neighbours are found with a scipy KD-tree. The goal side (samples and tree) is
built once per goal and reused for every N_S of Alg. 1.
"""

from __future__ import annotations

import numpy as np

DEFAULT_SAMPLES = 10_000
"""Surface samples per mesh. The noise floor (goal vs itself, two seeds) is 2.0-2.4 % of the
side of the task cloths with 10k samples (measured), 1.1-1.3 % with 20k (REFERENCE.md)."""


def surface_samples(q: np.ndarray, faces: np.ndarray, n_samples: int, seed: int) -> np.ndarray:
    """Area-uniform random points on a triangle mesh.

    Args:
        q: (M, 3) vertices, metres.
        faces: (F, 3) int.
        n_samples: number of points.
        seed: sampling seed.

    Returns:
        (n_samples, 3) float64, metres.
    """
    import trimesh

    mesh = trimesh.Trimesh(vertices=q, faces=faces, process=False, validate=False)
    pts, _ = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
    return np.asarray(pts, dtype=np.float64)


class HausdorffError:
    """Alg. 1 line 4 for cloth: distance from the goal mesh to a simplified mesh.

    Args:
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) int goal-mesh triangles.
        n_samples: samples per mesh.
        seed: seed of the goal samples; the simplified mesh uses ``seed + 1``.
    """

    def __init__(self, goal_q: np.ndarray, faces: np.ndarray, n_samples: int = DEFAULT_SAMPLES, seed: int = 0):
        from scipy.spatial import cKDTree

        self.goal_q, self.faces = goal_q, faces
        self.n_samples, self.seed = n_samples, seed
        self.goal_samples = surface_samples(goal_q, faces, n_samples, seed)
        self.goal_tree = cKDTree(self.goal_samples)

    def __call__(self, simplified_q: np.ndarray, simplified_faces: np.ndarray, one_sided: bool = False) -> float:
        """Hausdorff distance, metres.

        Args:
            simplified_q: (M, 3) simplified vertices at the goal, metres.
            simplified_faces: (F_s, 3) int.
            one_sided: Eq. 4 as written, max over the simplified model of the distance to
                the goal; otherwise the symmetric distance (also the goal to the
                simplified model, which is what catches a missing layer).
        """
        from scipy.spatial import cKDTree

        pts = surface_samples(simplified_q, simplified_faces, self.n_samples, self.seed + 1)
        d_sg = float(np.max(self.goal_tree.query(pts)[0]))
        if one_sided:
            return d_sg
        d_gs = float(np.max(cKDTree(pts).query(self.goal_samples)[0]))
        return max(d_sg, d_gs)

    def noise_floor(self) -> float:
        """Symmetric distance of the goal to itself sampled with another seed, metres."""
        return self(self.goal_q, self.faces)
