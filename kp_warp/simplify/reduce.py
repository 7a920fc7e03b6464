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
(``sqrt`` of the rest area, i.e. the side of a square cloth): 3 %, the paper's scale. It is
in metres of the cloth, so the same on every grid, and it allows the settled creases'
bowing (about 1 cm in the cloth's plane) and the puffed-up ends of a diagonal crease."""
LAYER_GAP_FRACTION = 0.9
"""The layer threshold is this fraction of the goal's measured layer gap
(``kp_warp.simplify.cloth.layer_gap``), or the size threshold where that is smaller; it
applies to the goal-to-model distance, read as in :data:`LAYER_AREA_FRACTION`. A model that
leaves out a layer, or draws two layers with one surface, leaves a whole layer about a gap
away: one gap exactly on two flat layers, 10 % above the threshold, and 1.05-1.62 gaps for
the two-triangle models of the settled reflective and underneath folds at 40, 60 and 100 a
side. A model that has every layer but draws a crease with one line of vertices (as the
paper's six-triangle side fold does) lies a gap from the crease's other side along the
crease only, a strip the partial distance leaves out: the models Alg. 1 chose on those
goals read 0.49-0.88 gaps (docs/simplify.md, "Key particles across grids"). Half a gap,
on the full distance, was the former rule: no model of 32 triangles or fewer met it on the
settled diagonal and underneath folds at 40, 60 and 90 / 100 a side, nor on the reflective
fold from 60 x 60 up, and :func:`knee` then chose, differently per decimation seed and
grid."""
LAYER_AREA_FRACTION = 0.1
"""The goal-to-model side of both cloth distances is the partial Hausdorff distance that
leaves out this share of the goal's area (``HausdorffError.goal_to_simplified``): 90 % of
the goal lies within it. It is a share of the cloth, so the same on every grid. It leaves
out the creases' bulges and their bowing in the cloth's plane (about 1 cm) and the puffed-up
ends of the diagonal crease (up to 29 mm above the ground on the 40 x 40 goal, whose upper
layer lies about 17 mm up), thin strips; a layer left out is a quarter of the goal or
more. A flap under a tenth of the cloth's area can go unmodelled."""
CLOTH_RESTARTS = 1
"""Decimations per cloth goal, each with its own tie-break seed; Alg. 1's Simplify (line 3)
returns the best of their models with N_S faces. One is enough since the decimation places
its vertices and flips its models' edges (``kp_warp.simplify.refine``): on the 12 goals of
``bench.simplify`` (index-copy and settled at the paper's grids, settled at 40 x 40) seeds
0-2 give the same N_S on 11, and 12 or 13 triangles on the settled underneath fold, where
three restarts gave 7, 10 and 12 at twice the time (docs/simplify.md)."""
ROPE_FLAT_TOL = 2e-4
"""A rope error step smaller than this (metres) counts as flat."""
FLAT_PATIENCE = 3
"""Consecutive flat steps that end a rope scan when ``stop_on_flat``."""
KNEE_TOL = 0.2
"""Relative tolerance of :func:`knee` on the lowest error of a scan that never met its
threshold. Measured under the former cloth rule (half the layer gap on the full Hausdorff
distance), which most settled cloth goals never met: on its 21 settled subgoal scans at 40,
60 and 90 / 100 a side 0.2 was the one value tried that chose as that code did everywhere;
0.1 moved one scan and 0.3 two, so the knee was a calibration, and its choice moved with
the decimation's seed (docs/simplify.md). Under the present rule those goals meet the
threshold, and the knee is the fallback for goals that do not."""
FLAT_CEILING = 1.5
"""A plateau only stops a rope scan below this multiple of the threshold, so an early
plateau far above it is not taken for the answer. A cloth scan has no plateau rule: the
models that plateau within 1.5x of the layer threshold draw a stack with too few layers.
With the rule, 6 of the 18 settled reflective and underneath scans (40, 60 and 100 a side,
seeds 0-2; the six at 40 and 60) stopped on a model of 2-4 triangles 1.04-1.37 layer gaps
from the goal (4-6 key particles, against 8-14 where the scan goes on to meet the
threshold)."""


@dataclass
class ReductionResult:
    """Output of :func:`reduce_action_space`.

    Attributes:
        kind: 'rope' or 'cloth'.
        key_particles: (K,) int64 sorted particle indices, the reduced action space.
        n_elements: N_S of the chosen model: corner particles for a rope, triangles for a
            cloth (as in the paper).
        element_counts: N_S of every model evaluated by the Alg. 1 loop, ascending.
        error_history: the error at each of ``element_counts``, metres (Eq. 3 for a rope;
            for a cloth the Hausdorff distance of :func:`reduce_action_space`, whose
            goal-to-model side is the partial one).
        simplified_q: (M, 3) float64 simplified vertices at the goal, metres (a cloth's
            may lie off the particles: optimal placement, ``cloth.QuadricDecimator``).
        simplified_faces: (F_s, 3) int64 into ``simplified_q``, or None for a rope.
        simplified_ids: (M,) int64 particle behind each simplified vertex (rope: the corner
            particles; cloth: the particle the vertex stands for, the one line 7 reads).
        threshold: the threshold on ``error_history``, metres.
        seconds: wall time of the whole call, seconds.
        size: length scale of the object (rope length, sqrt of the cloth rest area), metres.
        layer_gap: cloth only: the goal's measured layer gap, metres (inf: one layer).
        layer_threshold: cloth only: the threshold on ``layer_error_history``, metres.
        layer_error_history: cloth only: the partial goal-to-model distance of each model
            (``LAYER_AREA_FRACTION``), metres; empty with ``one_sided``.
        stopped_by: which rule of Alg. 1 line 6 ended the scan: 'threshold' (the chosen
            model meets it), 'plateau' (a rope with ``stop_on_flat``: the error stopped
            improving) or 'knee' (no model met the threshold; :func:`knee` chose among all
            scanned).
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
    layer_threshold: float | None = None
    layer_error_history: list[float] = field(default_factory=list)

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
            "layer_threshold": None if self.layer_threshold is None else float(self.layer_threshold),
            "layer_error_history": [float(e) for e in self.layer_error_history],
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


def _scaled(error: float, its_threshold: float, threshold: float) -> float:
    """``error``, measured against ``its_threshold``, in the units in which the threshold is
    ``threshold`` (so both are met, or not, alike; a zero threshold is met by zero only)."""
    if its_threshold == threshold:
        return error
    if its_threshold > 0:
        return error * threshold / its_threshold
    return 0.0 if error <= 0 else np.inf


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
    restarts: int = CLOTH_RESTARTS,
) -> ReductionResult:
    """Alg. 1: the simplest model that fits the goal, and its key particles.

    N_S starts at 2 (line 1); each pass simplifies (line 3), measures the error at the goal
    (line 4) and grows N_S (line 5) until the error is at most ``threshold`` (line 6) or,
    for a rope with ``stop_on_flat``, the error curve has flattened; the key particles are
    then extracted (line 7). A scan that never meets its threshold takes :func:`knee`.

    For a cloth, line 3 returns the best of the decimations' models with N_S faces (``restarts``
    plain ones and one guided by the fit, :func:`_decimations`), each refined by flips,
    and line 4 measures two distances (``hausdorff.HausdorffError``):
    - the error: the symmetric Hausdorff distance, its goal-to-model side read as the
      partial distance that leaves out ``LAYER_AREA_FRACTION`` of the goal's area;
    - the layer error: that goal-to-model side alone.
    Line 6 asks the error to be within ``CLOTH_THRESHOLD`` of the cloth's size and the layer
    error within ``LAYER_GAP_FRACTION`` of the goal's layer gap (or the size threshold,
    whichever is smaller): the model lies on the goal, and every layer has a surface of its
    own. The scan (and :func:`knee`) reads the larger of the two, the layer error scaled by
    the ratio of the thresholds.

    Args:
        rest_q: (N, 3) rest configuration, metres.
        goal_q: (N, 3) goal configuration, metres.
        faces: (F, 3) int rest-mesh triangles for a cloth; None for a rope in index order.
        threshold: rope: metres on the Eq. 3 error (default ``ROPE_THRESHOLD``); cloth: a
            fraction of the cloth's size on both cloth distances, in place of the defaults
            above (so no layer gap enters). The result holds it in metres.
        max_elements: the largest N_S tried (corners for a rope, triangles for a cloth).
        stop_on_flat: rope: also stop when the error stops improving (by
            ``ROPE_FLAT_TOL`` m for ``FLAT_PATIENCE`` steps, below ``FLAT_CEILING`` x
            threshold); the model where the plateau began is chosen. A cloth scan runs
            until it meets its thresholds or reaches ``max_elements`` (``FLAT_CEILING``).
        geodesic_min_dist: least rest-mesh geodesic distance between key particles, metres.
        seed: seed of the decimation's tie-breaks between equal-cost collapses; restart i
            uses ``seed * restarts + i``.
        n_samples: rope only: N_E of Eq. 3 (default 40). The cloth error takes no samples:
            it is the Hausdorff distance, read at most ``hausdorff.TOLERANCE`` goal edges
            low above the threshold, and shown to be within it when it reads below.
        one_sided: cloth: use the one-sided Eq. 4 (the model to the goal) as the only
            distance, with no layer error.
        simplifier: 'qem' (ours) or 'pymeshlab' (the authors' tool, if installed; each
            call runs in its own process, and ``restarts`` does not apply).
        rope_polish: refine the chosen rope model on the literal Eq. 3 with a warm-started
            SLSQP (a few % lower error, about 10x the time of the rest of Alg. 1).
        restarts: cloth, ``simplifier='qem'``: decimations with their own seeds
            (``CLOTH_RESTARTS``).

    Returns:
        a :class:`ReductionResult`.
    """
    from kp_warp.simplify.goal_file import validate_goal

    t0 = time.perf_counter()
    spec = validate_goal(rest_q, goal_q, faces)
    if max_elements < 2:
        raise ValueError(f"max_elements must be >= 2, got {max_elements}")
    if restarts < 1:
        raise ValueError(f"restarts must be >= 1, got {restarts}")
    if spec.faces is not None and n_samples is not None:
        raise ValueError("n_samples is the rope's N_E; the cloth error is a Hausdorff distance and takes no samples")
    if spec.faces is None:
        res = _reduce_rope(spec.rest_q, spec.goal_q, threshold, max_elements, stop_on_flat, geodesic_min_dist, n_samples,
                           rope_polish)
    else:
        res = _reduce_cloth(spec.rest_q, spec.goal_q, spec.faces, threshold, max_elements, geodesic_min_dist, seed,
                            one_sided, simplifier, restarts)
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


def _layer_error(err_fn, snap, goal_q) -> float:
    """The layer error of one model: its partial goal-to-model distance, metres, with its
    vertices on the particles they stand for. Line 7 reads those particles, and the layer
    rule asks that every layer have its own: a placed model may draw two layers 4 mm apart
    with one surface between them, 2 mm from each, while its particles leave the upper
    layer's corners out."""
    return err_fn.goal_to_simplified(goal_q[snap.vertex_ids], snap.faces, LAYER_AREA_FRACTION)


def _model_error(err_fn, snap, goal_q, layer: float | None, resolve: float) -> float:
    """The error of one model (Alg. 1 line 4): the model-to-goal side, measured where it
    exceeds the layer error ``layer`` (None: one-sided) and resolved above ``resolve``, metres."""
    return err_fn.simplified_to_goal(snap.positions(goal_q), snap.faces, floor=layer or 0.0, resolve=resolve)


def _decimations(goal_q, faces, max_faces: int, seed: int, restarts: int, fit, keep=None) -> list[dict]:
    """Alg. 1 line 3's decimations of one cloth goal, their models by face count:
    ``restarts`` plain ones (restart i of seed s with seed s * restarts + i, so two seeds
    share none), then one whose last steps ``fit`` guides (``QuadricDecimator.guided``, from
    the first one's batched stage). Neither kind is better everywhere: on the 100 x 100 index-copy side fold
    the guided one's four-triangle model is 4.7 % of the side from the goal and the plain
    one's 27 %, on the settled 40 x 40 diagonal fold the plain one's 6-8-triangle models
    1.3 % and the guided one's 2.1 % (docs/simplify.md). ``keep``: the outline's corners
    (``cloth.outline_corners``), never removed."""
    from kp_warp.simplify.cloth import QuadricDecimator

    decs = [QuadricDecimator(goal_q, faces, max_faces=max_faces, seed=seed * restarts + i, keep=keep)
            for i in range(restarts)]
    return [d.snapshots for d in decs] + [decs[0].guided(fit)]


def _fit(err_fn):
    """The guide of the decimation's last steps and of the flips (kp_warp.simplify.refine)."""
    from kp_warp.simplify.refine import ModelFit

    return ModelFit(err_fn, GUIDE_AREA_FRACTION)


def _refined(runs: list[dict], goal_q, fit) -> list[dict]:
    """Each decimation's models, refined by flips when first read (kp_warp.simplify.refine)."""
    return [_Refined(run, goal_q, fit) for run in runs]


GUIDE_AREA_FRACTION = 0.0
"""The share of the goal's area the guide of the decimation and of the flips leaves out
(``refine.ModelFit``): none, the whole goal-to-model distance. Alg. 1's own test leaves out
``LAYER_AREA_FRACTION``, and a guide that did as well steers towards models that spend that
slack on a layer's corner: on a side fold with layers 4 mm apart it found a three-triangle
model 3.3 mm from 90 % of the goal whose particles leave out a corner of the upper layer."""
CURVE_RESOLVE = 1e-3
""":func:`error_curve` resolves each error to this fraction of the cloth's size (and
:data:`~kp_warp.simplify.hausdorff.TOLERANCE`): 0.6 mm on the paper's cloths."""


def error_curve(rest_q: np.ndarray, goal_q: np.ndarray, faces: np.ndarray, counts=range(2, 17), *,
                simplifier: str = "qem", seed: int = 0, resolve: float = CURVE_RESOLVE) -> dict:
    """Alg. 1's cloth error at every N_S of ``counts``, without its stopping rule: the error
    curves of docs/simplify.md and ``bench.simplify``.

    The model at N_S is, of each decimation, the one with the most faces at most N_S
    (pymeshlab, asked for N_S faces, may return fewer); for ``simplifier='qem'`` the best of
    Alg. 1's decimations, refined by flips, as :func:`reduce_action_space` measures them
    (the larger of the error and the layer error lowest).

    Args:
        rest_q: (N, 3) rest positions, metres.
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) int rest-mesh triangles.
        counts: the N_S to measure.
        simplifier: 'qem' or 'pymeshlab'.
        seed: the decimation's tie-break seed.
        resolve: errors are resolved above this fraction of the cloth's size.

    Returns:
        {"size": metres, "seconds": the decimation's wall time (flips included), "error":
        {N_S: metres}, "layer_error": {N_S: metres}, "faces": {N_S: the model's face count}}.
    """
    from kp_warp.simplify.cloth import face_normals, outline_corners
    from kp_warp.simplify.goal_file import validate_goal
    from kp_warp.simplify.hausdorff import HausdorffError

    spec = validate_goal(rest_q, goal_q, faces)
    if spec.faces is None:
        raise ValueError("error_curve takes a cloth goal (faces); a rope's curve is reduce_action_space's")
    goal_q, counts = spec.goal_q, sorted(int(c) for c in counts)
    size = float(np.sqrt(np.sum(face_normals(spec.rest_q, spec.faces)[1])))
    err_fn = HausdorffError(goal_q, spec.faces)
    t0 = time.perf_counter()
    if simplifier == "qem":
        fit = _fit(err_fn)
        runs = _refined(_decimations(goal_q, spec.faces, max(counts), seed, CLOTH_RESTARTS, fit,
                                     outline_corners(spec.rest_q, spec.faces)), goal_q, fit)
        for run in runs:      # the flips, timed with the decimations
            for c in list(run):
                run[c]
    elif simplifier == "pymeshlab":
        from kp_warp.simplify.meshlab import pymeshlab_snapshots

        runs = [{s.face_count: s for s in pymeshlab_snapshots(goal_q, spec.faces, counts)}]
    else:
        raise ValueError(f"unknown simplifier {simplifier!r}; expected 'qem' or 'pymeshlab'")
    seconds = time.perf_counter() - t0
    out = {"size": size, "seconds": seconds, "error": {}, "layer_error": {}, "faces": {}}
    for c in counts:
        best = None
        for run in runs:
            below = [k for k in run if k <= c]
            if not below:
                continue
            snap = run[max(below)]
            layer = _layer_error(err_fn, snap, goal_q)
            e = _model_error(err_fn, snap, goal_q, layer, resolve * size)
            if best is None or max(e, layer) < max(best[0], best[1]):
                best = (e, layer, snap.face_count)
        if best is not None:
            out["error"][c], out["layer_error"][c], out["faces"][c] = best
    return out


class _Refined(dict):
    """A decimation's models by face count, each refined by flips when first read."""

    def __init__(self, run: dict, goal_q: np.ndarray, fit):
        super().__init__(run)
        self._goal_q, self._fit, self._done = goal_q, fit, set()

    def __getitem__(self, n_s):
        if n_s not in self._done:
            from kp_warp.simplify.refine import refine_model

            super().__setitem__(n_s, refine_model(super().__getitem__(n_s), self._goal_q, self._fit))
            self._done.add(n_s)
        return super().__getitem__(n_s)


def _reduce_cloth(rest_q, goal_q, faces, threshold, max_elements, min_dist, seed, one_sided, simplifier,
                  restarts) -> ReductionResult:
    from kp_warp.simplify.cloth import face_normals, layer_gap, outline_corners
    from kp_warp.simplify.hausdorff import HausdorffError

    size = float(np.sqrt(np.sum(face_normals(rest_q, faces)[1])))
    gap = layer_gap(goal_q, rest_q, CLOTH_THRESHOLD * size / LAYER_GAP_FRACTION)
    if threshold is None:
        thr = CLOTH_THRESHOLD * size
        layer_thr = min(thr, LAYER_GAP_FRACTION * gap)
    else:
        thr = layer_thr = float(threshold) * size
    err_fn = HausdorffError(goal_q, faces)
    if simplifier == "qem":
        fit = _fit(err_fn)
        runs = _decimations(goal_q, faces, max_elements, seed, restarts, fit, outline_corners(rest_q, faces))
    elif simplifier == "pymeshlab":
        from kp_warp.simplify.meshlab import pymeshlab_snapshots

        runs = [{s.face_count: s for s in pymeshlab_snapshots(goal_q, faces, list(range(2, max_elements + 1)))}]
    else:
        raise ValueError(f"unknown simplifier {simplifier!r}; expected 'qem' or 'pymeshlab'")
    face_counts = sorted({c for run in runs for c in run if 2 <= c <= max_elements})
    if not face_counts:
        raise ValueError("the decimation produced no mesh with 2..max_elements faces")

    def layer_error(snap):
        """The layer error of one model (None with ``one_sided``), and it scaled to the
        error's threshold (a lower bound on the larger of the two), metres."""
        if one_sided:
            return None, 0.0
        layer = _layer_error(err_fn, snap, goal_q)
        return layer, _scaled(layer, layer_thr, thr)

    def error(snap, layer):
        return _model_error(err_fn, snap, goal_q, layer, thr)

    if simplifier == "qem":
        runs = _refined(runs, goal_q, fit)

    counts, snaps, errors, layer_errors, worst = [], [], [], [], []
    chosen, stop = 0, None
    for n_s in face_counts:  # Alg. 1 lines 1-6, over the distinct face counts the decimations hit
        # Line 3: the best of the restarts' models with N_S faces, the larger of the two
        # distances being the lowest (ties: the lower layer error, then the earlier
        # restart). The layer error is cheap and bounds the larger from below, so the
        # model-to-goal side is measured only on models that can still win.
        models = sorted(((*layer_error(run[n_s]), i) for i, run in enumerate(runs) if n_s in run),
                        key=lambda m: (m[1], m[2]))
        best = None
        for layer, bound, i in models:
            if best is not None and bound >= best[2]:
                break
            e = error(runs[i][n_s], layer)
            if best is None or max(e, bound) < best[2]:
                best = (e, layer, max(e, bound), runs[i][n_s])
        error_, layer, larger, snap = best
        counts.append(n_s)
        snaps.append(snap)
        errors.append(error_)
        layer_errors.append(layer)
        worst.append(larger)
        # Line 6: both distances within their thresholds.
        chosen, stop = _choose(worst, thr, stop_on_flat=False, flat_tol=0.0)
        if stop:
            break
    snap = snaps[chosen]
    verts = snap.positions(goal_q)
    # Line 7: each vertex's particle (the one it stands for; a placed vertex may lie between
    # two layers, where "nearest" could pick either), then the geodesic filter.
    keys = extract_key_particles(goal_q[snap.vertex_ids], goal_q, rest_q, _cloth_edges(faces), min_dist)
    return ReductionResult("cloth", keys, int(counts[chosen]), counts, errors, verts, snap.faces,
                           thr, 0.0, snap.vertex_ids, size, gap, stop or "knee",
                           None if one_sided else layer_thr, [] if one_sided else layer_errors)
