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
- fine -> coarse state (restriction): coarse particle j takes the position of the fine
  particle nearest it at rest. Each subgoal's, and each MPC replan's, coarse planning
  starts from the executed fine state restricted this way.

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


@dataclass(frozen=True)
class CoarseMap:
    """Particle correspondences between a fine cloth and a coarse cloth of the same size.

    Attributes:
        coarse_of_fine: (N,) int, the coarse particle nearest each fine particle at rest.
        fine_of_coarse: (M,) int, the fine particle nearest each coarse particle at rest.
    """

    coarse_of_fine: np.ndarray
    fine_of_coarse: np.ndarray

    @classmethod
    def between(cls, fine_rest: np.ndarray, coarse_rest: np.ndarray, tol: float = 1e-6) -> "CoarseMap":
        """The map between two rest shapes that cover the same extent.

        Args:
            fine_rest: (N, 3) the fine cloth at rest, metres.
            coarse_rest: (M, 3) the coarse cloth at rest, metres.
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
        return cls(nearest_particles(fine, coarse), nearest_particles(coarse, fine))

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
        """Fine positions (..., N, 3) -> coarse positions (..., M, 3), metres: each coarse
        particle at the fine particle nearest it at rest."""
        return np.asarray(fine_q)[..., self.fine_of_coarse, :]
