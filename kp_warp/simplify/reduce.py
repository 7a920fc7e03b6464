"""Alg. 1 of the paper: action space reduction by goal-conditioned model simplification."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from kp_warp.simplify.extract import DEFAULT_GEODESIC_MIN_DIST, extract_key_particles

ROPE_THRESHOLD = 0.005
"""Default rope threshold on the Eq. 3 error, metres (1 % of the 0.5 m rope)."""
CLOTH_THRESHOLD = 0.03
"""Default cloth threshold on the Hausdorff error, as a fraction of the cloth's size
(``sqrt`` of the rest area, i.e. the side of a square cloth): 3 %, the paper's scale, unless
the goal's layers lie closer (``LAYER_GAP_FRACTION``)."""
LAYER_GAP_FRACTION = 0.5
"""The default cloth threshold is at most this fraction of the goal's measured layer gap
(``kp_warp.simplify.cloth.layer_gap``). A surface between two layers lies at least half
their gap from one of them, so no model that merges two layers, or runs between them,
passes: every layer must have a surface of its own. At 3 % of a 0.625 m side (19 mm) a
threshold could not tell apart the settled folds' layers, about 6 mm apart."""
ROPE_FLAT_TOL = 2e-4
"""A rope error step smaller than this (metres) counts as flat."""
CLOTH_FLAT_TOL = 1.0 / 6.0
"""A cloth error step smaller than this fraction of the threshold counts as flat (0.5 % of
the size at the 3 % threshold)."""
FLAT_PATIENCE = 3
"""Consecutive flat steps that end the scan when ``stop_on_flat``."""
KNEE_TOL = 0.2
"""Relative tolerance of :func:`knee` on the lowest error of a scan. Measured on the 21
settled subgoal scans at 40, 60 and 90 / 100 a side (docs/simplify.md): 0.2 is the one
value tried that chose as the final code does everywhere; 0.1 moves one scan (100 x 100
underneath, 14 -> 28 triangles for 13 % less error) and 0.3 two (100 x 100 reflective,
17 -> 6). The settled plateaus drift by 10-20 % of their level, and a tolerance inside
that band takes where the plateau starts."""
FLAT_CEILING = 1.5
"""A plateau only stops the scan below this multiple of the threshold, so an early plateau
far above it (e.g. 7.6 % at 6-8 faces on the reflective fold) is not taken for the answer.
On the 21 settled scans (docs/simplify.md) 1.25 and 1.5 choose alike; from 2 up, four scans
stop on a plateau at 1.5-2x the threshold that a later model meets."""


@dataclass
class ReductionResult:
    """Output of :func:`reduce_action_space`.

    Attributes:
        kind: 'rope' or 'cloth'.
        key_particles: (K,) int64 sorted particle indices, the reduced action space.
        n_elements: N_S of the chosen model: corner particles for a rope, triangles for a
            cloth (as in the paper).
        element_counts: N_S of every model evaluated by the Alg. 1 loop, ascending.
        error_history: the error at each of ``element_counts``, metres (Eq. 3 for a rope,
            Hausdorff for a cloth).
        simplified_q: (M, 3) float64 simplified vertices at the goal, metres.
        simplified_faces: (F_s, 3) int64 into ``simplified_q``, or None for a rope.
        simplified_ids: (M,) int64 particle behind each simplified vertex (rope: the corner
            particles; cloth: the particle the vertex sits on).
        threshold: the threshold used, metres.
        seconds: wall time of the whole call, seconds.
        size: length scale of the object (rope length, sqrt of the cloth rest area), metres.
        layer_gap: cloth only: the goal's measured layer gap, metres (inf: one layer).
        stopped_by: which rule of Alg. 1 line 6 ended the scan: 'threshold' (the chosen
            model meets it), 'plateau' (``stop_on_flat``: the error stopped improving) or
            'knee' (no model met the threshold; :func:`knee` chose among all scanned).
    """

    kind: str
    key_particles: np.ndarray
    n_elements: int
    element_counts: list[int]
    error_history: list[float]
    simplified_q: np.ndarray
    simplified_faces: np.ndarray | None
    threshold: float
    seconds: float
    simplified_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    size: float = 0.0
    layer_gap: float | None = None
    stopped_by: str = "threshold"

    def to_json(self) -> dict:
        """A JSON-ready dict (lists and floats)."""
        return {
            "kind": self.kind,
            "key_particles": [int(i) for i in self.key_particles],
            "n_elements": int(self.n_elements),
            "element_counts": [int(c) for c in self.element_counts],
            "error_history": [float(e) for e in self.error_history],
            "threshold": float(self.threshold),
            "seconds": float(self.seconds),
            "size": float(self.size),
            "layer_gap": None if self.layer_gap is None or not np.isfinite(self.layer_gap) else float(self.layer_gap),
            "stopped_by": self.stopped_by,
            "simplified_ids": [int(i) for i in self.simplified_ids],
            "simplified_faces": None if self.simplified_faces is None else self.simplified_faces.tolist(),
        }


def _choose(errors: list[float], threshold: float, stop_on_flat: bool, flat_tol: float) -> tuple[int, str | None]:
    """Index of the chosen model, and the rule that ends the scan there (Alg. 1 line 6):
    'threshold', 'plateau', or None while the scan goes on (the index is then the knee's)."""
    k = len(errors) - 1
    if errors[k] <= threshold:
        return k, "threshold"
    if stop_on_flat and k >= FLAT_PATIENCE:
        window = errors[k - FLAT_PATIENCE:]
        steps = np.abs(np.diff(window))
        if np.all(steps < flat_tol) and errors[k] <= FLAT_CEILING * threshold:
            return k - FLAT_PATIENCE, "plateau"
    return knee(errors), None


def knee(errors) -> int:
    """Where a scan that never met its threshold settles: the smallest model whose error
    is within ``KNEE_TOL`` of the lowest seen. The settled z-folds' creases bow about 1 cm
    between particles, so their error flattens near 9 mm (reflective, from 6 triangles on)
    and never reaches half their layer gap; the lowest error itself then falls at some
    N_S far out on the plateau (27-32 triangles) by a fraction of a millimetre."""
    e = np.asarray(errors, dtype=np.float64)
    return int(np.flatnonzero(e <= (1.0 + KNEE_TOL) * e.min())[0])


def _cloth_edges(faces: np.ndarray) -> np.ndarray:
    from kp_warp.simplify.cloth import edge_table

    return edge_table(faces, int(faces.max()) + 1)[0]


def reduce_action_space(
    rest_q: np.ndarray,
    goal_q: np.ndarray,
    faces: np.ndarray | None = None,
    *,
    threshold: float | None = None,
    max_elements: int = 32,
    stop_on_flat: bool = True,
    geodesic_min_dist: float = DEFAULT_GEODESIC_MIN_DIST,
    seed: int = 0,
    n_samples: int | None = None,
    one_sided: bool = False,
    simplifier: str = "qem",
    rope_polish: bool = False,
) -> ReductionResult:
    """Alg. 1: the simplest model that fits the goal, and its key particles.

    N_S starts at 2 (line 1); each pass simplifies (line 3), measures the error at the goal
    (line 4) and grows N_S (line 5) until the error is at most ``threshold`` (line 6) or,
    with ``stop_on_flat``, the error curve has flattened; the key particles are then
    extracted (line 7).

    Args:
        rest_q: (N, 3) rest configuration, metres.
        goal_q: (N, 3) goal configuration, metres.
        faces: (F, 3) int rest-mesh triangles for a cloth; None for a rope in index order.
        threshold: rope: metres on the Eq. 3 error (default ``ROPE_THRESHOLD``); cloth: a
            fraction of the cloth's size on the Hausdorff error (default
            ``CLOTH_THRESHOLD``, but at most ``LAYER_GAP_FRACTION`` of the goal's layer
            gap). The result holds it in metres.
        max_elements: the largest N_S tried (corners for a rope, triangles for a cloth).
        stop_on_flat: also stop when the error stops improving (by ``ROPE_FLAT_TOL`` m or
            ``CLOTH_FLAT_TOL`` x threshold for ``FLAT_PATIENCE`` steps, below
            ``FLAT_CEILING`` x threshold); the model where the plateau began is chosen.
        geodesic_min_dist: least rest-mesh geodesic distance between key particles, metres.
        seed: seed of the decimation's tie-breaks between equal-cost collapses.
        n_samples: rope only: N_E of Eq. 3 (default 40). The cloth error takes no samples:
            it is the Hausdorff distance, read at most ``hausdorff.TOLERANCE`` goal edges
            low above the threshold, and shown to be within it when it reads below.
        one_sided: cloth: use the one-sided Eq. 4 instead of the symmetric distance.
        simplifier: 'qem' (ours) or 'pymeshlab' (the authors' tool, if installed; each
            call runs in its own process).
        rope_polish: refine the chosen rope model on the literal Eq. 3 with a warm-started
            SLSQP (a few % lower error, about 10x the time of the rest of Alg. 1).

    Returns:
        a :class:`ReductionResult`.
    """
    from kp_warp.simplify.goal_file import validate_goal

    t0 = time.perf_counter()
    spec = validate_goal(rest_q, goal_q, faces)
    if max_elements < 2:
        raise ValueError(f"max_elements must be >= 2, got {max_elements}")
    if spec.faces is not None and n_samples is not None:
        raise ValueError("n_samples is the rope's N_E; the cloth error is a Hausdorff distance and takes no samples")
    if spec.faces is None:
        res = _reduce_rope(spec.rest_q, spec.goal_q, threshold, max_elements, stop_on_flat, geodesic_min_dist, n_samples,
                           rope_polish)
    else:
        res = _reduce_cloth(spec.rest_q, spec.goal_q, spec.faces, threshold, max_elements, stop_on_flat,
                            geodesic_min_dist, seed, one_sided, simplifier)
    res.seconds = time.perf_counter() - t0
    return res


def _reduce_rope(rest_q, goal_q, threshold, max_elements, stop_on_flat, min_dist, n_samples, polish) -> ReductionResult:
    from kp_warp.simplify.rope import DEFAULT_ROPE_SAMPLES, RopeFitter

    thr = ROPE_THRESHOLD if threshold is None else float(threshold)
    n = len(goal_q)
    fitter = RopeFitter(goal_q, n_samples or DEFAULT_ROPE_SAMPLES, max_corners=min(max_elements, n))
    fits, counts, errors = [], [], []
    chosen, stop = 0, None
    for n_s in range(2, min(max_elements, n) + 1):  # Alg. 1 lines 1-6
        fit = fitter.fit(n_s)
        fits.append(fit)
        counts.append(n_s)
        errors.append(fit.error)
        chosen, stop = _choose(errors, thr, stop_on_flat, ROPE_FLAT_TOL)
        if stop:
            break
    fit = fits[chosen]
    if polish:
        fit = fitter.polish(fit)
        errors[chosen] = fit.error
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    # Line 7: the corners are particles already, so "nearest" is the corner itself.
    keys = extract_key_particles(goal_q[fit.corner_idx], goal_q, rest_q, edges, min_dist)
    length = float(np.sum(np.linalg.norm(np.diff(rest_q, axis=0), axis=1)))
    return ReductionResult("rope", keys, int(counts[chosen]), counts, errors, fit.corners_q, None,
                           thr, 0.0, fit.corner_idx, length, stopped_by=stop or "knee")


def _reduce_cloth(rest_q, goal_q, faces, threshold, max_elements, stop_on_flat, min_dist, seed,
                  one_sided, simplifier) -> ReductionResult:
    from kp_warp.simplify.cloth import QuadricDecimator, face_normals, layer_gap
    from kp_warp.simplify.hausdorff import HausdorffError

    size = float(np.sqrt(np.sum(face_normals(rest_q, faces)[1])))
    gap = layer_gap(goal_q, rest_q, CLOTH_THRESHOLD * size / LAYER_GAP_FRACTION)
    if threshold is None:
        thr = min(CLOTH_THRESHOLD * size, LAYER_GAP_FRACTION * gap)
    else:
        thr = float(threshold) * size
    if simplifier == "qem":
        dec = QuadricDecimator(goal_q, faces, max_faces=max_elements, seed=seed)
        snaps = [dec.snapshots[c] for c in sorted(dec.snapshots) if 2 <= c <= max_elements]
    elif simplifier == "pymeshlab":
        from kp_warp.simplify.meshlab import pymeshlab_snapshots

        snaps = pymeshlab_snapshots(goal_q, faces, list(range(2, max_elements + 1)))
    else:
        raise ValueError(f"unknown simplifier {simplifier!r}; expected 'qem' or 'pymeshlab'")
    if not snaps:
        raise ValueError("the decimation produced no mesh with 2..max_elements faces")
    err_fn = HausdorffError(goal_q, faces)
    counts, errors = [], []
    chosen, stop = 0, None
    for snap in snaps:  # Alg. 1 lines 1-6, over the distinct face counts the decimation hit
        counts.append(snap.face_count)
        errors.append(err_fn(snap.positions(goal_q), snap.faces, one_sided, resolve=thr))
        chosen, stop = _choose(errors, thr, stop_on_flat, CLOTH_FLAT_TOL * thr)
        if stop:
            break
    snap = snaps[chosen]
    verts = snap.positions(goal_q)
    keys = extract_key_particles(verts, goal_q, rest_q, _cloth_edges(faces), min_dist)
    return ReductionResult("cloth", keys, int(counts[chosen]), counts, errors, verts, snap.faces,
                           thr, 0.0, snap.vertex_ids, size, gap, stop or "knee")
