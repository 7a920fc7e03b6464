"""Goals from a camera's point cloud: fit the object's rest mesh to an unordered cloud.

Stage: goal -> key particles, before Alg. 1. A goal file may hold ``goal_points`` (M, 3), an
unordered cloud in metres such as a depth camera above the table gives, in place of
``goal_q``. Alg. 1 needs an indexed goal (where particle i must go), so
:func:`fit_cloud` turns the cloud into one: a configuration of the rest mesh whose top
surface matches the cloud, with the mesh's edge lengths kept.

A camera above a folded cloth sees only the upper layer, so the layer beneath must come
out of the fit. It comes from a fold prior: the cloth folded once along a straight line
(the flat cloth is a candidate too), the line chosen by how well the candidate's visible
surface matches the cloud (a two-sided Chamfer distance). A non-rigid refinement then
moves every particle: Chamfer on the visible surface, edge lengths, bending, the ground and
layer separation (:func:`refine`). The hidden layer moves only as the edges drag it.

Conventions (``kp_warp.geometry``): metres, y up, the cloth flat in x-z.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from kp_warp.geometry import picker_box

MIN_CLOUD_POINTS = 100
"""Fewest cloud points a fit accepts: below this a cloud does not cover the paper's 40 x 40
cloth at one point per 4 x 4 cells."""

MAX_EXTENT_RATIO = 1.5
"""A cloud wider (largest x-z extent) than this times the rest mesh's diagonal cannot be
the object: a cloth without stretch spans at most its diagonal."""

REACH_FRACTION = 0.9
"""Share of a goal cloud's points that must lie inside the picker's workspace
(:func:`kp_warp.geometry.picker_box` of the rest mesh, any height from the table up): a
goal outside it cannot be reached by any plan, since the held particle stays in the box.
The rest may be outliers."""

MIN_EXTENT_RATIO = 0.1
"""A cloud narrower than this times the rest mesh's smallest side is refused: folded in
half three times a square still spans 1/8 of its side, and a cloud in the wrong units
(centimetres, millimetres read as metres) is 100-1000x off."""
MIN_LAYER_GAP = 0.004
"""Metres. A folded layer rests at least a contact distance (8 mm on the paper's grid, 12-13
mm at 40 x 40) above the one beneath; a cloud whose upper points lie less than half that
above the rest plane shows a single layer, and no fold is searched for."""

REFINE_GAIN = 0.75
"""The refinement is kept only if it brings the fit's residual below this fraction of the
fold prior's. On the settled side fold the prior's residual is already at the cloud's noise:
refining lowered it by 0-10% and roughened the fit, so that Alg. 1 found 12-19 key
particles instead of 6. On the diagonal fold, whose settled top layer lies ~9 mm from a
mirror image, refining cut the residual by ~70% and the error from ~5 to ~1.5 mm."""


# ---------------------------------------------------------------------------------------
# What a camera above the table sees
# ---------------------------------------------------------------------------------------


def height_map(q: np.ndarray, faces: np.ndarray, pixel: float, origin: np.ndarray | None = None,
               shape: tuple[int, int] | None = None):
    """Orthographic depth image from above: the highest mesh surface over each pixel.

    Args:
        q: (N, 3) particle positions, metres.
        faces: (F, 3) int triangles.
        pixel: pixel side, metres.
        origin: (2,) x-z of pixel (0, 0)'s corner; None: the mesh's x-z minimum.
        shape: (W, H) pixels along x and z; None: enough to cover the mesh.

    Returns:
        (heights, origin): heights (W, H) float64 metres, -inf where no surface is.
    """
    q = np.asarray(q, np.float64)
    xz = q[:, [0, 2]]
    if origin is None:
        origin = xz.min(axis=0) - pixel
    if shape is None:
        shape = tuple(int(v) for v in np.ceil((xz.max(axis=0) + pixel - origin) / pixel) + 1)
    heights = np.full(shape, -np.inf)
    tri = (xz[faces] - origin) / pixel          # (F, 3, 2) in pixel units
    ty = q[faces, 1]                            # (F, 3)
    lo = np.floor(tri.min(axis=1)).astype(np.int64)
    span = int(np.ceil((tri.max(axis=1) - lo).max())) + 1
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-12
    a, b, c, det, lo, ty = a[ok], b[ok], c[ok], det[ok], lo[ok], ty[ok]
    for du in range(span):
        for dv in range(span):
            px = lo + np.array([du, dv])
            p = px + 0.5                         # pixel centre
            w1 = ((p[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (p[:, 1] - a[:, 1])) / det
            w2 = ((b[:, 0] - a[:, 0]) * (p[:, 1] - a[:, 1]) - (p[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
            w0 = 1.0 - w1 - w2
            inside = (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
            inside &= (px[:, 0] >= 0) & (px[:, 0] < shape[0]) & (px[:, 1] >= 0) & (px[:, 1] < shape[1])
            if not inside.any():
                continue
            y = w0 * ty[:, 0] + w1 * ty[:, 1] + w2 * ty[:, 2]
            np.maximum.at(heights, (px[inside, 0], px[inside, 1]), y[inside])
    return heights, np.asarray(origin, np.float64)


def top_view_cloud(q: np.ndarray, faces: np.ndarray, n_points: int = 1500, noise: float = 0.002,
                   seed: int = 0, pixel: float = 0.002) -> np.ndarray:
    """The point cloud a depth camera straight above the table sees of a configuration.

    Renders :func:`height_map` at ``pixel`` metres, picks ``n_points`` covered pixels at
    random (each once while there are enough), places each at a uniform spot in its pixel at
    the surface height there, and adds isotropic Gaussian noise of ``noise`` metres.

    Returns:
        (n_points, 3) float64, metres, in no particular order.
    """
    rng = np.random.default_rng(seed)
    heights, origin = height_map(q, faces, pixel)
    cells = np.argwhere(np.isfinite(heights))
    pick = rng.choice(len(cells), n_points, replace=n_points > len(cells))
    ij = cells[pick]
    xz = origin + (ij + rng.uniform(0.0, 1.0, (n_points, 2))) * pixel
    pts = np.stack([xz[:, 0], heights[ij[:, 0], ij[:, 1]], xz[:, 1]], axis=1)
    return pts + rng.normal(0.0, noise, pts.shape)


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def camera_cloud(q: np.ndarray, faces: np.ndarray, n_points: int = 2000, noise: float = 0.002,
                 column: float = 0.004, outliers: float = 0.0, hole: float = 0.0, tilt_deg: float = 0.0,
                 seed: int = 0) -> np.ndarray:
    """A top-view cloud made another way than :func:`top_view_cloud`, as a depth pipeline
    might deliver it, to test the fit on clouds it was not built with.

    Dense random samples over the surface's triangles (about 20 per output point, placed by
    area); per ``column`` x ``column`` cell of the table the top-most sample only (what a
    camera above sees); ``n_points`` of those at random; isotropic Gaussian noise of
    ``noise``; a disc of radius ``hole`` removed around a random surface point (a gripper in
    view); a share ``outliers`` of the points replaced by points uniform in the cloud's box,
    up to 0.1 m above it; and the whole cloud turned by ``tilt_deg`` about a random
    horizontal axis through its centre (a camera not quite level).

    Args:
        q: (N, 3) the configuration, metres.
        faces: (F, 3) int triangles.
        n_points, noise, column, outliers, hole, tilt_deg: as above; metres and degrees.
        seed: seed of every draw.

    Returns:
        (M, 3) float64, metres, no order; M is ``n_points`` less the hole's points.
    """
    rng = np.random.default_rng(seed)
    tri = np.asarray(q, np.float64)[np.asarray(faces, np.int64)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    dense = 20 * n_points
    f = rng.choice(len(tri), dense, p=area / area.sum())
    u, v = rng.random(dense), rng.random(dense)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    pts = tri[f, 0] + u[:, None] * (tri[f, 1] - tri[f, 0]) + v[:, None] * (tri[f, 2] - tri[f, 0])
    cell = np.floor(pts[:, [0, 2]] / column).astype(np.int64)
    key = (cell[:, 0] - cell[:, 0].min()) * (cell[:, 1].max() - cell[:, 1].min() + 1) + cell[:, 1] - cell[:, 1].min()
    order = np.lexsort((-pts[:, 1], key))             # per cell, the highest first
    first = np.ones(len(order), bool)
    first[1:] = key[order][1:] != key[order][:-1]
    top = pts[order[first]]
    top = top[rng.choice(len(top), n_points, replace=n_points > len(top))]
    top = top + rng.normal(0.0, noise, top.shape)
    if hole > 0.0:
        centre = top[rng.integers(len(top)), [0, 2]]
        top = top[np.linalg.norm(top[:, [0, 2]] - centre, axis=1) > hole]
    if outliers > 0.0:
        k = int(round(outliers * len(top)))
        lo, hi = top.min(0), top.max(0) + np.array([0.0, 0.1, 0.0])
        top[rng.choice(len(top), k, replace=False)] = rng.uniform(lo, hi, (k, 3))
    if tilt_deg:
        phi = rng.uniform(0.0, 2.0 * np.pi)
        rot = _axis_rotation(np.array([np.cos(phi), 0.0, np.sin(phi)]), np.radians(tilt_deg))
        centre = top.mean(0)
        top = (top - centre) @ rot.T + centre
    return top


# ---------------------------------------------------------------------------------------
# Checking a cloud
# ---------------------------------------------------------------------------------------


def validate_cloud(points, rest_q: np.ndarray) -> np.ndarray:
    """Check a goal cloud against the object it should show; raises ValueError naming the
    problem: not (M, 3), empty, non-numeric, NaN or inf, fewer than
    :data:`MIN_CLOUD_POINTS` points, far larger or smaller than the object, or out of the
    picker's reach (fewer than :data:`REACH_FRACTION` of its points in the workspace; the
    message says where the cloud lies and where the cloth and the workspace are).

    Returns:
        (M, 3) float64, metres.
    """
    a = np.asarray(points)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"goal_points must have shape (M, 3), got {a.shape}")
    if len(a) == 0:
        raise ValueError("goal_points is empty: the cloud has no points")
    if not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"goal_points must be numeric, got dtype {a.dtype}")
    a = a.astype(np.float64)
    bad = ~np.all(np.isfinite(a), axis=1)
    if bad.any():
        raise ValueError(f"goal_points contains NaN or inf ({int(bad.sum())} of {len(a)} points)")
    if len(a) < MIN_CLOUD_POINTS:
        raise ValueError(f"goal_points has {len(a)} points, too few to fit (at least {MIN_CLOUD_POINTS})")
    rest_xz = np.ptp(rest_q[:, [0, 2]], axis=0)
    diag, side = float(np.linalg.norm(rest_xz)), float(rest_xz.max())
    extent = float(np.ptp(a[:, [0, 2]], axis=0).max())
    if extent > MAX_EXTENT_RATIO * diag:
        raise ValueError(f"goal_points spans {extent:.3g} m in x-z, far larger than the object "
                         f"(rest diagonal {diag:.3g} m); are its units metres?")
    if extent < MIN_EXTENT_RATIO * side:
        raise ValueError(f"goal_points spans {extent:.3g} m in x-z, far smaller than the object "
                         f"(rest side {side:.3g} m); are its units metres?")
    lo, hi = picker_box(rest_q)
    xz = a[:, [0, 2]]
    inside = np.all((xz >= lo[[0, 2]]) & (xz <= hi[[0, 2]]), axis=1) & (a[:, 1] <= hi[1])
    if inside.mean() < REACH_FRACTION:
        def where(p):
            lo_p, hi_p = p.min(0), p.max(0)
            return (f"x [{lo_p[0]:.3f}, {hi_p[0]:.3f}], z [{lo_p[2]:.3f}, {hi_p[2]:.3f}] m, "
                    f"centre ({0.5 * (lo_p[0] + hi_p[0]):.3f}, {0.5 * (lo_p[2] + hi_p[2]):.3f})")
        raise ValueError(f"goal_points lies out of the picker's reach: {100 * (1 - inside.mean()):.0f}% of its "
                         f"points are outside the workspace x [{lo[0]:.3f}, {hi[0]:.3f}], z [{lo[2]:.3f}, "
                         f"{hi[2]:.3f}] m, up to y = {hi[1]:.3f} m. The cloud lies at {where(a)}; the cloth "
                         f"lies at {where(np.asarray(rest_q, dtype=np.float64))}. Is the cloud in the table's "
                         "frame (metres, y up, the cloth centred on the origin)?")
    return a


AMBIGUITY_RATIO = 1.05
"""Two fold lines explain a cloud alike when the runner-up's top-view score is within this
factor of the best's, on the coarse grid of :func:`fold_prior`. Measured on the settled
40 x 40 goals: sparse diagonal clouds (1000 points in 3 mm columns) whose fit took a wrong
line score 1.004-1.006; diagonal clouds with 5% outliers, fitted on the right line,
1.02-1.05 (warned too); every other cloud tried, 1.065-1.71."""
AMBIGUITY_ANGLE_DEG = 15.0
AMBIGUITY_OFFSET = 0.1
"""A fold line is another hypothesis, not a neighbour of the best on the grid, when it turns
the line by at least :data:`AMBIGUITY_ANGLE_DEG` or moves it by at least this fraction of
the cloth's side (the same line, folding the same side over)."""

LEVEL_TOLERANCE = 0.004
"""Metres: a point within this of a candidate plane lies on it (twice a depth camera's
noise of 1-2 mm; a folded cloth's bumps reach well past it)."""
LEVEL_MIN_TILT_DEG = 1.0
"""A dominant plane tilted less than this is taken as level and the cloud left as it is:
the settled diagonal fold's upper layer itself slopes by 0.2-0.6 degrees in level clouds,
and 1 degree lifts the far edge of a 0.6 m cloth by 5 mm."""
LEVEL_MAX_TILT_DEG = 20.0
"""A dominant plane tilted more than this is not a camera a little off level: refused."""


def level_cloud(points: np.ndarray, tol: float = LEVEL_TOLERANCE, trials: int = 256,
                seed: int = 0) -> tuple[np.ndarray, float]:
    """Find the table's plane in a top-view cloud, as depth pipelines do, and turn the cloud
    so that it is level.

    A cloth lying on the table, flat or folded, shows layers parallel to it, so the
    cloud's dominant plane has the table's tilt. RANSAC: of ``trials`` planes through three
    random points, the one with the most points within ``tol``, refitted by least squares
    (SVD) to those; then the rotation that takes its normal to +y about their centroid.

    Args:
        points: (M, 3) the cloud, metres.
        tol: metres, see :data:`LEVEL_TOLERANCE`.
        trials: planes tried.
        seed: seed of the draws.

    Returns:
        (the levelled cloud (M, 3), the tilt found in degrees). A tilt under
        :data:`LEVEL_MIN_TILT_DEG` returns the cloud unchanged.

    Raises:
        ValueError: a tilt over :data:`LEVEL_MAX_TILT_DEG` (is y up?).
    """
    rng = np.random.default_rng(seed)
    tri = points[rng.integers(0, len(points), (trials, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    n, tri = n[ok] / norm[ok, None], tri[ok]
    dist = np.abs((points[None, :, :] - tri[:, None, 0, :]) @ n[..., None])[..., 0]
    best = np.argmax((dist < tol).sum(axis=1))
    on = points[dist[best] < tol]
    centre = on.mean(axis=0)
    normal = np.linalg.svd(on - centre, full_matrices=False)[2][-1]
    normal = normal if normal[1] >= 0 else -normal
    tilt = float(np.degrees(np.arccos(np.clip(normal[1], -1.0, 1.0))))
    if tilt > LEVEL_MAX_TILT_DEG:
        raise ValueError(f"goal_points: the cloud's dominant plane is tilted {tilt:.1f} degrees from level (at most "
                         f"{LEVEL_MAX_TILT_DEG:g}); is it in the table's frame, y up?")
    if tilt < LEVEL_MIN_TILT_DEG:
        return points, tilt
    axis = np.cross(normal, [0.0, 1.0, 0.0])
    rot = _axis_rotation(axis / np.linalg.norm(axis), np.radians(tilt))   # normal -> +y
    return (points - centre) @ rot.T + centre, tilt


# ---------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------


@dataclass
class CloudFit:
    """An indexed goal fitted to a cloud.

    Attributes:
        goal_q: the fitted configuration of the rest mesh.
            (N, 3) float64, metres.
        residual: mean distance from a cloud point to the fit's visible surface, metres.
        residual_p90: its 90th percentile, metres.
        prior: the fold prior the refinement started from: {"fold": bool, "angle_deg",
            "offset_m", "side", "layer_gap_m", "image_score_m", "depth_score_m",
            "chamfer_m", "residual_m"}.
        refined: whether the refinement was kept (it is when it lowers the residual
            below :data:`REFINE_GAIN` times the prior's).
        edge_strain: mean and max |edge length / rest length - 1| of the fit.
        seconds: wall time of the fit.
    """

    goal_q: np.ndarray
    residual: float
    residual_p90: float
    prior: dict = field(default_factory=dict)
    refined: bool = False
    edge_strain: tuple[float, float] = (0.0, 0.0)
    seconds: float = 0.0

    def to_json(self) -> dict:
        return {"residual_m": self.residual, "residual_p90_m": self.residual_p90, "prior": self.prior,
                "refined": self.refined,
                "edge_strain_mean": self.edge_strain[0], "edge_strain_max": self.edge_strain[1],
                "seconds": self.seconds}


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 2) int64 unique undirected edges of a triangle mesh."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _spacing(rest_q: np.ndarray, edges: np.ndarray) -> float:
    return float(np.median(np.linalg.norm(rest_q[edges[:, 0]] - rest_q[edges[:, 1]], axis=1)))


def visible_particles(q: np.ndarray, faces: np.ndarray, spacing: float, tol: float) -> np.ndarray:
    """(N,) bool: particles within ``tol`` metres of the mesh's top surface straight above
    them (:func:`height_map` at a quarter ``spacing``): what a camera above the table sees."""
    pixel = 0.25 * spacing
    h, origin = height_map(q, faces, pixel)
    ij = np.clip(np.floor((q[:, [0, 2]] - origin) / pixel).astype(np.int64), 0, np.array(h.shape) - 1)
    return q[:, 1] >= h[ij[:, 0], ij[:, 1]] - tol


def surface_points(q: np.ndarray, faces: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Visible particles and the centroids of the faces whose corners are all visible."""
    f = faces[visible[faces].all(axis=1)]
    return np.concatenate([q[visible], q[f].mean(axis=1)])


def chamfer(a: np.ndarray, tree_b, b_count: int) -> float:
    """Two-sided mean nearest distance between point sets ``a`` and ``b`` (``tree_b`` its
    cKDTree), metres; inf when ``a`` is empty."""
    from scipy.spatial import cKDTree

    if len(a) == 0 or b_count == 0:
        return float("inf")
    d_ab = tree_b.query(a)[0]
    d_ba = cKDTree(a).query(tree_b.data)[0]
    return 0.5 * (float(d_ab.mean()) + float(d_ba.mean()))


def fold_candidate(rest_q: np.ndarray, angle: float, offset: float, side: int, gap: float) -> np.ndarray:
    """The rest cloth folded once: the particles on ``side`` of the line (normal at
    ``angle`` radians in x-z, ``offset`` metres from the origin along it) reflected across
    it and raised by ``gap`` metres.

    Returns:
        (N, 3) float64, metres.
    """
    n = np.array([np.cos(angle), np.sin(angle)])
    s = rest_q[:, [0, 2]] @ n - offset
    moved = side * s > 0
    q = rest_q.copy()
    q[moved, 0] -= 2 * s[moved] * n[0]
    q[moved, 2] -= 2 * s[moved] * n[1]
    q[moved, 1] += gap
    return q


def layer_gap_from_cloud(points: np.ndarray, rest_height: float) -> float:
    """Height of the upper layer above the rest plane, read off the cloud, metres: the
    median height of the points in the cloud's upper half of heights."""
    h = points[:, 1] - rest_height
    upper = h > 0.5 * np.percentile(h, 95)
    return float(np.clip(np.median(h[upper]) if upper.any() else 0.0, 0.0, None))


class TopImage:
    """The cloud as a top-view height image on x-z bins of 1.5 spacings: a bin that side
    holds at least one particle of a square lattice of that spacing at any rotation, so a
    candidate configuration's image has no holes where its surface is."""

    def __init__(self, points: np.ndarray, spacing: float, lo: np.ndarray, hi: np.ndarray):
        """``points`` (M, 3) metres; the bins cover x-z from ``lo`` to ``hi`` (2,) metres
        (a candidate beyond them is clipped onto the border bins)."""
        self.bin = 1.5 * spacing
        self.origin = np.asarray(lo, np.float64)
        self.shape = tuple(int(v) for v in np.ceil((np.asarray(hi) - self.origin) / self.bin) + 1)
        ij = self._bins(points)
        flat = ij[:, 0] * self.shape[1] + ij[:, 1]
        count = np.bincount(flat, minlength=self.shape[0] * self.shape[1])
        # mean height per bin: every cloud point of a top view lies on the top surface
        total = np.bincount(flat, weights=points[:, 1], minlength=len(count))
        self.occupied = count > 0
        self.height = np.where(self.occupied, total / np.maximum(count, 1), 0.0)

    def _bins(self, x: np.ndarray) -> np.ndarray:
        ij = np.floor((x[:, [0, 2]] - self.origin) / self.bin).astype(np.int64)
        return np.clip(ij, 0, np.array(self.shape) - 1)

    def score(self, q: np.ndarray) -> float:
        """Mean over the bins either image covers of |height difference| where both do and
        one bin side where only one does, metres."""
        ij = self._bins(q)
        flat = ij[:, 0] * self.shape[1] + ij[:, 1]
        top = np.full(len(self.occupied), -np.inf)
        np.maximum.at(top, flat, q[:, 1])
        occ = np.isfinite(top)
        both = occ & self.occupied
        either = occ | self.occupied
        miss = np.count_nonzero(either) - np.count_nonzero(both)
        return float((np.abs(top[both] - self.height[both]).sum() + self.bin * miss) / np.count_nonzero(either))


class DepthScore:
    """A finer score of a candidate against the cloud, on the candidate's own depth image
    (:func:`height_map` at a quarter spacing): the mean over cloud points of the height
    error under them (one spacing where the candidate has no surface there), plus one
    spacing times the fraction of the candidate's top view that no cloud point is near. A
    lower layer peeking out past an upper one shows here; on particle bins it is hidden."""

    def __init__(self, points: np.ndarray, faces: np.ndarray, spacing: float, covered_area: float):
        from scipy.spatial import cKDTree

        self.points, self.faces, self.spacing = points, faces, spacing
        self.pixel = 0.25 * spacing
        # a pixel is "seen" if a cloud point lies within 1.5 mean cloud spacings of it
        self.reach = 1.5 * np.sqrt(covered_area / len(points))
        self.tree_xz = cKDTree(points[:, [0, 2]])

    def score(self, q: np.ndarray) -> float:
        h, origin = height_map(q, self.faces, self.pixel)
        ij = np.floor((self.points[:, [0, 2]] - origin) / self.pixel).astype(np.int64)
        inside = np.all((ij >= 0) & (ij < np.array(h.shape)), axis=1)
        err = np.full(len(self.points), self.spacing)
        hy = h[ij[inside, 0], ij[inside, 1]]
        err[inside] = np.minimum(np.abs(self.points[inside, 1] - hy), self.spacing)
        cells = np.argwhere(np.isfinite(h))
        d = self.tree_xz.query(origin + (cells + 0.5) * self.pixel, distance_upper_bound=self.reach)[0]
        return float(err.mean() + self.spacing * np.mean(~np.isfinite(d)))


def fold_prior(rest_q: np.ndarray, faces: np.ndarray, points: np.ndarray, angle_step_deg: float = 7.5,
               offsets: int = 16, refine_rounds: int = 3):
    """The single fold (or none) whose top view best matches the cloud.

    A grid over fold lines (angles in [0, 180) x ``offsets`` across the cloth x both sides),
    then ``refine_rounds`` grids three times finer around the best, each scored by
    :meth:`TopImage.score` (a height-image distance, ~100x cheaper than a Chamfer distance
    with its KD-trees). The winner's two-sided Chamfer distance to the cloud is reported.
    No fold is tried where the cloud's upper points lie less than :data:`MIN_LAYER_GAP`
    above the rest plane.

    The best of the coarse grid is compared with the best coarse candidate that is another
    hypothesis (:data:`AMBIGUITY_OFFSET`):
    ``alternative`` records that line and the ratio of its score to the best's, and
    ``ambiguous`` is true when the ratio is under :data:`AMBIGUITY_RATIO`, the cloud
    telling the two folds apart no better than that.

    Returns:
        (q (N, 3), info dict: fold, angle_deg, offset_m (from the rest centre), side,
        layer_gap_m, image_score_m, chamfer_m, ambiguous, alternative (None, or angle_deg,
        offset_m, side, score_ratio)).
    """
    from scipy.spatial import cKDTree

    edges = mesh_edges(faces)
    spacing = _spacing(rest_q, edges)
    rest_height = float(rest_q[:, 1].min())
    gap = layer_gap_from_cloud(points, rest_height)
    centre = rest_q[:, [0, 2]].mean(axis=0)
    rest = rest_q.copy()
    rest[:, [0, 2]] -= centre
    pts = points.copy()
    pts[:, [0, 2]] -= centre
    radius = 0.5 * float(np.linalg.norm(np.ptp(rest[:, [0, 2]], axis=0)))
    # bins over the rest cloth too, so a candidate reaching past the cloud is charged for it
    both = np.concatenate([pts, rest])[:, [0, 2]]
    image = TopImage(pts, spacing, both.min(axis=0) - 2 * spacing, both.max(axis=0) + 2 * spacing)
    best = {"fold": False, "angle_deg": 0.0, "offset_m": 0.0, "side": 0, "layer_gap_m": gap,
            "image_score_m": image.score(rest)}
    best_q = rest
    angles = np.deg2rad(np.arange(0.0, 180.0, angle_step_deg))
    d_step = 2 * radius / offsets
    grid = [(a, d, s) for a in angles for d in -radius + d_step * (np.arange(offsets) + 0.5) for s in (1, -1)]
    a_step = np.deg2rad(angle_step_deg)
    if gap < MIN_LAYER_GAP:
        grid = []
    coarse = [] if grid else None
    alternative = {"ambiguous": False, "alternative": None}
    for _ in range(refine_rounds + 1):
        for a, d, s in grid:
            q = fold_candidate(rest, a, d, s, gap)
            if np.array_equal(q, rest):
                continue
            c = image.score(q)
            if coarse is not None:
                coarse.append((c, a, d, s))
            if c < best["image_score_m"]:
                best = {"fold": True, "angle_deg": float(np.rad2deg(a)), "offset_m": float(d), "side": int(s),
                        "layer_gap_m": gap, "image_score_m": c}
                best_q = q
        if not best["fold"]:
            break
        if coarse is not None:
            alternative = _alternative(coarse, float(np.ptp(rest[:, [0, 2]], axis=0).max()))
            coarse = None
        a_step, d_step = a_step / 3, d_step / 3
        a0, d0, s0 = np.deg2rad(best["angle_deg"]), best["offset_m"], best["side"]
        grid = [(a0 + i * a_step, d0 + j * d_step, s0) for i in range(-3, 4) for j in range(-3, 4) if i or j]
    if best["fold"]:
        # the bins are 1.5 spacings: settle the line's offset and angle on depth images
        depth = DepthScore(pts, faces, spacing, float(image.occupied.sum()) * image.bin**2)
        a0, d0, s0 = np.deg2rad(best["angle_deg"]), best["offset_m"], best["side"]
        best["depth_score_m"] = depth.score(best_q)
        for i in range(-2, 3):
            for j in range(-4, 5):
                a, d = a0 + i * np.deg2rad(0.5), d0 + j * 0.125 * spacing
                q = fold_candidate(rest, a, d, s0, gap)
                c = depth.score(q)
                if c < best["depth_score_m"]:
                    best.update(angle_deg=float(np.rad2deg(a)), offset_m=float(d), depth_score_m=c)
                    best_q = q
    best.update(alternative)
    tol = 0.5 * max(gap, spacing * 0.3)
    best["chamfer_m"] = chamfer(surface_points(best_q, faces, visible_particles(best_q, faces, spacing, tol)), cKDTree(pts), len(pts))
    q = best_q.copy()
    q[:, [0, 2]] += centre
    return q, best


def _alternative(coarse: list, side_length: float) -> dict:
    """``ambiguous`` and ``alternative`` of :func:`fold_prior` from its coarse grid's
    (score, angle, offset, side) list; ``side_length`` the cloth's side, metres. A line
    (angle, offset, side) is the line (angle + pi, -offset, -side), so each is compared in
    the form that folds its positive side."""
    def canonical(a, d, s):
        return (a, d) if s > 0 else (a + np.pi, -d)

    coarse = sorted(coarse, key=lambda c: c[0])
    c0, a0, d0, s0 = coarse[0]
    a0, d0 = canonical(a0, d0, s0)
    for c, a, d, s in coarse[1:]:
        ca, cd = canonical(a, d, s)
        turn = abs((ca - a0 + np.pi) % (2 * np.pi) - np.pi)
        if turn >= np.deg2rad(AMBIGUITY_ANGLE_DEG) or abs(cd - d0) >= AMBIGUITY_OFFSET * side_length:
            ratio = float(c / c0) if c0 > 0 else float("inf")
            return {"ambiguous": ratio < AMBIGUITY_RATIO,
                    "alternative": {"angle_deg": float(np.rad2deg(a)), "offset_m": float(d), "side": int(s),
                                    "score_ratio": ratio}}
    return {"ambiguous": False, "alternative": None}


def _pair_terms(q: np.ndarray, pairs: np.ndarray, target: np.ndarray, weight: float, grad: np.ndarray,
                hinge: bool = False) -> float:
    """weight x sum over pairs of (|q_i - q_j| - target)^2 (only where shorter than target
    if ``hinge``), its gradient added into ``grad``."""
    if len(pairs) == 0:
        return 0.0
    diff = q[pairs[:, 0]] - q[pairs[:, 1]]
    length = np.maximum(np.linalg.norm(diff, axis=1), 1e-12)
    gap = length - target
    if hinge:
        gap = np.minimum(gap, 0.0)
    g = (2 * weight * gap / length)[:, None] * diff
    np.add.at(grad, pairs[:, 0], g)
    np.subtract.at(grad, pairs[:, 1], g)
    return float(weight * (gap**2).sum())


@dataclass
class RefineWeights:
    """Weights of :func:`refine`'s loss terms (each term is in metres squared)."""

    edge: float = 10.0
    bend: float = 2.0
    ground: float = 10.0
    sep: float = 10.0
    anchor: float = 1.0
    hidden: float = 10.0


class RoundLoss:
    """One round of :func:`refine`: the loss with its visible surface, correspondences and
    close pairs fixed at ``q``, as a function of the positions with its gradient.

    Terms (every distance in metres):
      - cloud -> visible surface + visible surface -> cloud, mean squared nearest distance
        (a two-sided Chamfer; the surface is the visible particles and the centroids of
        the faces they close);
      - ``edge`` x mean over edges of (length - rest length)^2;
      - ``bend`` x mean |uniform Laplacian of q - that of the rest|^2 (smoothness);
      - ``ground`` x mean depth below the rest height^2 (the table);
      - ``sep`` x sum over pairs more than 2.5 spacings apart on the rest mesh of
        (clearance - distance)^2 where closer than the clearance (0.8 x ``gap``, at
        least half a spacing), / N: the layers do not pass through each other;
      - an anchor to ``q0``: ``anchor`` x mean x-z displacement^2 of the particles
        visible in ``q0`` (the cloud fixes their height, not where they slide in the
        plane), ``hidden`` x that of the hidden ones in 3D (the cloud says nothing of
        them, so they keep the prior's place unless the edges drag them).
    """

    def __init__(self, q: np.ndarray, q0: np.ndarray, rest_q: np.ndarray, faces: np.ndarray,
                 points: np.ndarray, gap: float, weights: RefineWeights):
        import scipy.sparse as sp
        from scipy.spatial import cKDTree

        n = len(rest_q)
        self.edges = mesh_edges(faces)
        spacing = _spacing(rest_q, self.edges)
        tol = 0.5 * max(gap, spacing * 0.3)
        self.clearance = max(0.8 * gap, 0.5 * spacing)
        self.rest_height = float(rest_q[:, 1].min())
        self.w, self.q0, self.points = weights, q0, points
        self.e0 = np.linalg.norm(rest_q[self.edges[:, 0]] - rest_q[self.edges[:, 1]], axis=1)
        e = self.edges
        adj = sp.coo_matrix((np.ones(2 * len(e)), (e.ravel(), e[:, ::-1].ravel())), shape=(n, n)).tocsr()
        self.lap = (sp.diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj - sp.identity(n)).tocsr()
        self.lap_rest = self.lap @ rest_q
        vis0 = visible_particles(q0, faces, spacing, tol)
        self.anchor = np.where(vis0, weights.anchor, weights.hidden)[:, None] * np.array([[1.0, 0.0, 1.0]]) + np.where(
            vis0, 0.0, weights.hidden)[:, None] * np.array([[0.0, 1.0, 0.0]])
        vis = visible_particles(q, faces, spacing, tol)
        vf = np.flatnonzero(vis[faces].all(axis=1))
        centroid = sp.csr_matrix((np.full(3 * len(vf), 1 / 3), (np.repeat(np.arange(len(vf)), 3), faces[vf].ravel())),
                                 shape=(len(vf), n))
        self.sample = sp.vstack([sp.identity(n, format="csr")[np.flatnonzero(vis)], centroid]).tocsr()
        surf = self.sample @ q
        self.s_of_c = self.sample[cKDTree(surf).query(points)[1]]   # the surface point nearest each cloud point
        self.c_of_s = points[cKDTree(points).query(surf)[1]]        # the cloud point nearest each surface point
        close = cKDTree(q).query_pairs(self.clearance, output_type="ndarray")
        if len(close):
            close = close[np.linalg.norm(rest_q[close[:, 0]] - rest_q[close[:, 1]], axis=1) > 2.5 * spacing]
        self.close = close.reshape(-1, 2)

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(loss, gradient (3N,)) at the flat positions ``x`` (3N,)."""
        w = self.w
        x = x.reshape(-1, 3)
        n, m, k = len(x), len(self.points), self.sample.shape[0]
        grad = np.zeros_like(x)
        r1 = self.s_of_c @ x - self.points
        r2 = self.sample @ x - self.c_of_s
        loss = (r1**2).sum() / m + (r2**2).sum() / k
        grad += self.s_of_c.T @ (2 * r1 / m) + self.sample.T @ (2 * r2 / k)
        loss += _pair_terms(x, self.edges, self.e0, w.edge / len(self.edges), grad)
        rb = self.lap @ x - self.lap_rest
        loss += w.bend * (rb**2).sum() / n
        grad += self.lap.T @ (2 * w.bend * rb / n)
        below = np.minimum(x[:, 1] - self.rest_height, 0.0)
        loss += w.ground * (below**2).sum() / n
        grad[:, 1] += 2 * w.ground * below / n
        loss += _pair_terms(x, self.close, self.clearance, w.sep / n, grad, hinge=True)
        dq = x - self.q0
        loss += (self.anchor * dq**2).sum() / n
        grad += 2 * self.anchor * dq / n
        return float(loss), grad.ravel()


def refine(q0: np.ndarray, rest_q: np.ndarray, faces: np.ndarray, points: np.ndarray, gap: float,
           rounds: int = 8, iterations: int = 15, weights: RefineWeights | None = None) -> np.ndarray:
    """Non-rigid refinement of ``q0`` towards the cloud: ``rounds`` ICP-style rounds, each
    re-finding the visible surface, the nearest-point correspondences and the close pairs
    (:class:`RoundLoss`), then ``iterations`` of L-BFGS on that round's loss.

    NumPy and SciPy, with the gradient by hand: torch's import alone took ~5 s here.

    Returns:
        (N, 3) float64, metres.
    """
    from scipy.optimize import minimize

    weights = weights or RefineWeights()
    q0 = np.asarray(q0, np.float64)
    q = q0.copy()
    for _ in range(rounds):
        loss = RoundLoss(q, q0, rest_q, faces, points, gap, weights)
        q = minimize(loss, q.ravel(), jac=True, method="L-BFGS-B", options={"maxiter": iterations}).x.reshape(-1, 3)
    return q


def fit_residual(q: np.ndarray, faces: np.ndarray, points: np.ndarray, gap: float) -> np.ndarray:
    """(M,) distance from each cloud point to the nearest point of ``q``'s visible surface
    (its visible particles and face centroids, upsampled by face midpoints), metres."""
    from scipy.spatial import cKDTree

    edges = mesh_edges(faces)
    spacing = _spacing(q, edges)
    vis = visible_particles(q, faces, spacing, 0.5 * max(gap, spacing * 0.3))
    f = faces[vis[faces].all(axis=1)]
    tri = q[f]
    # 6 points per face besides its corners: centroid and the three edge midpoints, and
    # the midpoints from centroid to corners, so the residual floor is ~spacing / 6
    w = np.array([[1, 1, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4]], np.float64)
    w /= w.sum(axis=1, keepdims=True)
    surf = np.concatenate([q[vis], np.einsum("kj,fjd->fkd", w, tri).reshape(-1, 3)])
    return cKDTree(surf).query(points)[0]


def fit_cloud(rest_q: np.ndarray, faces: np.ndarray, points: np.ndarray, refine_rounds: int = 8) -> CloudFit:
    """An indexed goal for a cloth from a top-view cloud of its goal.

    Fold prior (:func:`fold_prior`), then :func:`refine` (``refine_rounds`` rounds; 0
    keeps the prior), kept if it lowers the residual enough (:data:`REFINE_GAIN`). The cloud is checked first (:func:`validate_cloud`).

    Args:
        rest_q: (N, 3) rest positions, metres.
        faces: (F, 3) int triangles of the rest mesh.
        points: (M, 3) the goal cloud, metres, no order.
        refine_rounds: ICP rounds of the non-rigid refinement.

    Returns:
        :class:`CloudFit`.
    """
    t0 = time.perf_counter()
    rest_q = np.asarray(rest_q, np.float64)
    faces = np.asarray(faces, np.int64)
    points = validate_cloud(points, rest_q)
    points, tilt = level_cloud(points)
    q, prior = fold_prior(rest_q, faces, points)
    prior["cloud_tilt_deg"] = tilt
    if prior.get("ambiguous"):
        alt = prior["alternative"]
        warnings.warn(f"the goal cloud fits two folds alike: the line at {prior['angle_deg']:.1f} deg, "
                      f"{prior['offset_m']:+.3f} m from the cloth's centre (kept) and the one at {alt['angle_deg']:.1f} deg, "
                      f"{alt['offset_m']:+.3f} m score within {100 * (alt['score_ratio'] - 1):.1f}% of each other; "
                      "the fit may have taken the wrong one (a denser cloud tells them apart)", stacklevel=2)
    gap = prior["layer_gap_m"]
    res = fit_residual(q, faces, points, gap)
    prior["residual_m"] = float(res.mean())
    refined = False
    if refine_rounds > 0:
        q_ref = refine(q, rest_q, faces, points, gap, rounds=refine_rounds)
        res_ref = fit_residual(q_ref, faces, points, gap)
        # A refinement that barely lowers the residual is fitting the noise: its bumps
        # reach Alg. 1's layer threshold (0.9 of the layer gap, on 90 % of the area) and
        # add key particles.
        if res_ref.mean() < REFINE_GAIN * res.mean():
            q, res, refined = q_ref, res_ref, True
    edges = mesh_edges(faces)
    e0 = np.linalg.norm(rest_q[edges[:, 0]] - rest_q[edges[:, 1]], axis=1)
    strain = np.abs(np.linalg.norm(q[edges[:, 0]] - q[edges[:, 1]], axis=1) / e0 - 1.0)
    return CloudFit(q, float(res.mean()), float(np.percentile(res, 90)), prior, refined,
                    (float(strain.mean()), float(strain.max())), time.perf_counter() - t0)


def key_particle_offsets(rest_q: np.ndarray, keys: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far each of ``keys`` lies from the nearest of ``other`` on the rest cloth, where
    a planner would pick: (Euclidean, largest per-axis) distance in x-z, (len(keys),) metres
    each. On a grid the per-axis one in spacings is the number of rows or columns apart."""
    d = rest_q[np.asarray(keys)][:, None, [0, 2]] - rest_q[np.asarray(other)][None, :, [0, 2]]
    near = np.argmin(np.linalg.norm(d, axis=2), axis=1)
    dn = d[np.arange(len(near)), near]
    return np.linalg.norm(dn, axis=1), np.abs(dn).max(axis=1)
