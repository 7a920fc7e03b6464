"""Goal configurations of the six tasks, built in pure NumPy (no simulator).

These are the "index-copy goals" of docs/paper.md ("The six tasks"): a group of particles
is copied onto the mirrored rest positions of another group, with a small +y offset per
layer. They are not settled by a simulator; once the tasks can settle them, the settled
goals replace these for planning, and the simplifier (``kp_warp.simplify``) accepts both.

Conventions (``kp_warp.geometry``): metres, y up, cloth flat in x-z at ``CLOTH_HEIGHT``,
particle index ``row * N + col`` with ``col`` along +x and ``row`` along +z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kp_warp.geometry import (
    CLOTH_HEIGHT,
    CLOTH_SPACING,
    ROPE_SPACING,
    cloth_rest_positions,
    rope_rest_positions,
)

LAYER_OFFSET = 0.05
"""Height added per folded layer in the index-copy cloth goals, metres (docs/paper.md)."""


@dataclass
class FoldGoal:
    """A cloth fold goal.

    Attributes:
        name: task name ('diagonal', 'side', 'reflective', 'underneath').
        dim: cloth side, particles (the cloth is ``dim x dim``).
        goal_q: goal positions.
            (N, 3) float64, metres, N = dim * dim.
        groups: particle groups by name (e.g. 'a', 'b', 'c', 'd').
            name -> (k,) int64 particle indices.
        pairs: fold-distance pairs (upper, lower): the particle ``upper[i]`` should lie
            on ``lower[i]``, one layer above it (``kp_warp.tasks.metrics.FoldDistance``).
            list of ((k,) int64, (k,) int64).
        fixed: particles that must not move from the start.
            (m,) int64.
        layer_offset: height per layer, metres.
    """

    name: str
    dim: int
    goal_q: np.ndarray
    groups: dict[str, np.ndarray] = field(default_factory=dict)
    pairs: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    fixed: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    layer_offset: float = LAYER_OFFSET


# ---------------------------------------------------------------------------------------
# Rope
# ---------------------------------------------------------------------------------------


def rope_straight_goal(n: int = 41) -> np.ndarray:
    """Rope straightening goal: the straight rest rope along x.

    Returns:
        (n, 3) float64, metres.
    """
    return rope_rest_positions(n)


def _walk(angles: np.ndarray, spacing: float) -> np.ndarray:
    step = np.stack([np.cos(angles), np.sin(angles)], axis=1) * spacing
    return np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])


def rope_crumpled_start(n: int = 41, seed: int = 0, end_to_end: float = 0.22) -> np.ndarray:
    """Crumpled rope start for the straightening task (docs/paper.md, task 1).

    A planar random walk in x-z with every neighbour distance equal to ``ROPE_SPACING``;
    the turning amplitude is bisected so the end-to-end distance is ``end_to_end``.

    Args:
        n: particle count.
        seed: random seed of the turning pattern.
        end_to_end: distance between the two ends, metres (0.22 in the original).

    Returns:
        (n, 3) float64, metres, centred on the origin at the rest height.
    """
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(n - 1)
    # Smooth turning (a curvature-like random walk) looks like a dropped rope, not a zig-zag.
    noise = np.convolve(noise, np.ones(3) / 3.0, mode="same")
    base = rng.uniform(0, 2 * np.pi)

    def e2e(amp: float) -> float:
        xy = _walk(base + amp * np.cumsum(noise), ROPE_SPACING)
        return float(np.linalg.norm(xy[-1] - xy[0]))

    lo, hi = 0.0, 0.05
    while e2e(hi) > end_to_end and hi < 10.0:
        hi *= 1.5
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if e2e(mid) > end_to_end:
            lo = mid
        else:
            hi = mid
    xy = _walk(base + hi * np.cumsum(noise), ROPE_SPACING)
    xy -= xy.mean(axis=0)
    q = np.zeros((n, 3))
    q[:, 0] = xy[:, 0]
    q[:, 1] = ROPE_SPACING
    q[:, 2] = xy[:, 1]
    return q


ROPE_FOLD_CORNERS_X = np.array([-3.0, 0.0, 3.0, 0.0, -3.0, 0.0, 3.0]) / 60.0
ROPE_FOLD_CORNERS_Z = np.array([0.0, 3.0, 6.0, 6.0, 6.0, 3.0, 0.0]) * np.sqrt(3.0) / 60.0


def rope_fold_goal(n: int = 41, crossing_lift: float = ROPE_SPACING) -> np.ndarray:
    """Rope folding goal: the crossed triangle of docs/paper.md (task 2).

    The polyline ``x = [-3, 0, 3, 0, -3, 0, 3] / 60``, ``z = [0, 3, 6, 6, 6, 3, 0] * sqrt(3) / 60``
    has corners at arc lengths 0, 6, 12, 15, 18, 24, 30 (x 0.5 / 30 m, total 0.5 m); its
    true corners (direction changes) are at particles 0, 16, 24 and 40 of a 41-particle
    rope. The legs cross at particles 8 and 32; the later leg gets a smooth +y bump of
    height ``crossing_lift`` there so the crossing is not coincident.

    Args:
        n: particle count.
        crossing_lift: height of the crossing bump, metres.

    Returns:
        (n, 3) float64, metres.
    """
    pts = np.stack([ROPE_FOLD_CORNERS_X, ROPE_FOLD_CORNERS_Z], axis=1)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n)
    q = np.zeros((n, 3))
    q[:, 0] = np.interp(t, s, pts[:, 0])
    q[:, 2] = np.interp(t, s, pts[:, 1])
    q[:, 1] = ROPE_SPACING
    # The second pass over the crossing point is at arc length 24 of 30.
    u = (t / s[-1] - 24.0 / 30.0) * (n - 1)
    width = 3.0
    q[:, 1] += crossing_lift * np.clip(1.0 - np.abs(u) / width, 0.0, None) ** 2
    return q


# ---------------------------------------------------------------------------------------
# Cloth
# ---------------------------------------------------------------------------------------


def _rc(dim: int) -> tuple[np.ndarray, np.ndarray]:
    r, c = np.meshgrid(np.arange(dim), np.arange(dim), indexing="ij")
    return r.ravel(), c.ravel()


def _copy(goal_q: np.ndarray, rest: np.ndarray, moved: np.ndarray, target: np.ndarray, layer: int) -> None:
    goal_q[moved] = rest[target]
    goal_q[moved, 1] = CLOTH_HEIGHT + layer * LAYER_OFFSET


def cloth_diagonal_fold_goal(dim: int = 90, spacing: float = CLOTH_SPACING) -> FoldGoal:
    """Diagonal fold (task 3): the upper-left triangle onto the lower-right one.

    Group ``a`` = ``row + col <= N - 1``, each particle copied to the rest position of its
    mirror across the anti-diagonal ``(r, c) -> (N-1-c, N-1-r)``, one layer up (+0.05 y).
    The anti-diagonal itself mirrors onto itself and is the hinge: it keeps layer 0.
    Group ``b`` = the rest, fixed.
    """
    rest = cloth_rest_positions(dim, dim, spacing)
    r, c = _rc(dim)
    idx = r * dim + c
    a = idx[r + c <= dim - 1]
    b = idx[r + c > dim - 1]
    ra, ca = a // dim, a % dim
    mirror = (dim - 1 - ca) * dim + (dim - 1 - ra)
    goal = rest.copy()
    off = ra + ca < dim - 1
    _copy(goal, rest, a[off], mirror[off], 1)
    return FoldGoal("diagonal", dim, goal, {"a": a, "b": b}, [(a, mirror)], b)


def _side_parts(dim: int):
    h = dim // 2
    r, c = _rc(dim)
    idx = r * dim + c
    left = idx[c < h]
    # Column c maps onto column 2h-1-c (= N-1-c for even N).
    mirror = r[c < h] * dim + (2 * h - 1 - c[c < h])
    return h, r, c, idx, left, mirror


def cloth_side_fold_goal(dim: int = 100, spacing: float = CLOTH_SPACING) -> FoldGoal:
    """Side fold (task 4): columns ``0..h-1`` onto the mirrored columns ``N-1..h``, +0.05 y.

    Groups: ``a`` = the left half (moved), ``b`` = the right half (fixed).
    """
    rest = cloth_rest_positions(dim, dim, spacing)
    h, r, c, idx, left, mirror = _side_parts(dim)
    goal = rest.copy()
    _copy(goal, rest, left, mirror, 1)
    right = idx[c >= h]
    return FoldGoal("side", dim, goal, {"a": left, "b": right}, [(left, mirror)], right)


def _z_fold(dim: int, name: str, a_on_top: bool, spacing: float = CLOTH_SPACING) -> FoldGoal:
    rest = cloth_rest_positions(dim, dim, spacing)
    h = dim // 2
    q = h // 2
    r, c = _rc(dim)
    idx = r * dim + c
    a = idx[c < q]
    b = idx[(c >= q) & (c < h)]
    cq = idx[(c >= h) & (c < h + q)]
    d = idx[c >= h]
    # b column j lands on column 2h-1-j (in c); a column j lands on b's column 2q-1-j,
    # i.e. on the rest position of column 2h-2q+j.
    b_target = (b // dim) * dim + (2 * h - 1 - b % dim)
    a_on_b = (a // dim) * dim + (2 * q - 1 - a % dim)
    a_target = (a // dim) * dim + (2 * h - 2 * q + a % dim)
    goal = rest.copy()
    _copy(goal, rest, b, b_target, 1 if a_on_top else 2)
    _copy(goal, rest, a, a_target, 2 if a_on_top else 1)
    groups = {"a": a, "b": b, "c": cq, "d": d}
    if a_on_top:
        pairs = [(a, a_on_b), (b, b_target)]
    else:
        # Tucked: b lies on a where a is beneath it (b columns q..2q-1), else on c (the
        # column next to the crease when h is odd); a lies on c.
        bc = b % dim
        over_a = bc <= 2 * q - 1
        b_lower = np.where(over_a, (b // dim) * dim + (2 * q - 1 - bc), b_target)
        pairs = [(b, b_lower), (a, a_target)]
    return FoldGoal(name, dim, goal, groups, pairs, d)


def cloth_reflective_fold_goal(dim: int = 100, spacing: float = CLOTH_SPACING) -> FoldGoal:
    """Reflective fold (task 5): a z-fold, three layers over the inner-right quarter.

    With ``h = N // 2`` and ``q = h // 2``: ``b`` = columns ``h-1..q`` onto ``c`` = columns
    ``h..h+q-1`` (layer 1), and ``a`` = columns ``0..q-1`` onto ``b`` (layer 2), so from the
    bottom the layers are c, b, a. ``d`` = the right half ``h..N-1``, fixed.
    ``pairs`` = [(a, the b particle it lies on), (b, the c particle it lies on)].
    """
    return _z_fold(dim, "reflective", a_on_top=True, spacing=spacing)


def cloth_underneath_fold_goal(dim: int = 100, spacing: float = CLOTH_SPACING) -> FoldGoal:
    """Underneath fold (task 6): the reflective footprint with ``a`` tucked under ``b``.

    Layers from the bottom: c (0), a (1), b (2). Groups as in
    :func:`cloth_reflective_fold_goal`; ``pairs`` = [(b, the a particle it lies on, or the
    c particle where no a is beneath), (a, the c particle it lies on)]. The authors reused
    the reflective pairs, which charge the tucked goal two layer gaps for b over c and so
    score the reflective fold better than the tuck (docs/paper.md task 6).
    """
    return _z_fold(dim, "underneath", a_on_top=False, spacing=spacing)


CLOTH_GOALS = {
    "diagonal": cloth_diagonal_fold_goal,
    "side": cloth_side_fold_goal,
    "reflective": cloth_reflective_fold_goal,
    "underneath": cloth_underneath_fold_goal,
}

CLOTH_DIMS = {"diagonal": 90, "side": 100, "reflective": 100, "underneath": 100}
"""Cloth side per task, particles (docs/paper.md)."""


def cloth_quarter_fold_goal(dim: int = 100, spacing: float = CLOTH_SPACING) -> FoldGoal:
    """Quarter fold, an intermediate goal of the ``"tuck"`` chain (:data:`CHAINS`): the outer
    quarter ``a`` = columns ``0..q-1`` onto ``b`` = columns ``q..2q-1`` (column j onto column
    2q-1-j), one layer up, with ``q = (N // 2) // 2`` as in the z-folds. Flipping the
    b-and-a stack over the middle crease onto ``c`` then gives the underneath goal exactly:
    b's column j lands on 2h-1-j, and a's, over 2q-1-j, on 2h-2q+j (its layers from the
    bottom c, a, b). ``pairs`` = [(a, the b particle it lies on)]; every other particle
    is fixed."""
    rest = cloth_rest_positions(dim, dim, spacing)
    q = (dim // 2) // 2
    r, c = _rc(dim)
    idx = r * dim + c
    a = idx[c < q]
    on_b = (a // dim) * dim + (2 * q - 1 - a % dim)
    goal = rest.copy()
    _copy(goal, rest, a, on_b, 1)
    return FoldGoal("quarter", dim, goal, {"a": a, "rest": idx[c >= q]}, [(a, on_b)], idx[c >= q])


INTERMEDIATE_GOALS = {"quarter": cloth_quarter_fold_goal}
"""Intermediate goals that are no task's own goal."""

CHAINS = {
    "paper": {"diagonal": ["diagonal"], "side": ["side"], "reflective": ["side", "reflective"],
              "underneath": ["side", "reflective", "underneath"]},
    "tuck": {"underneath": ["quarter", "underneath"]},
}
"""The intermediate goals each cloth task plans through, by chain. ``paper``: the authors'
(paper Sec. III-D, docs/paper.md), where the underneath fold goes through the reflective
goal, whose top layer ``a`` the last subgoal must then move under the layer it lies on.
``tuck``: the underneath fold as two folds, ``a`` onto ``b`` (:func:`cloth_quarter_fold_goal`)
and that stack flipped onto ``c``, so no subgoal swaps two layers."""


def cloth_subgoals(task_name: str, dim: int, spacing: float = CLOTH_SPACING, chain: str = "paper") -> list[FoldGoal]:
    """The ordered intermediate goals a cloth task plans through (paper Sec. III-D), by
    ``chain`` (:data:`CHAINS`).

    paper: diagonal -> [diagonal]; side -> [side]; reflective -> [side, reflective];
    underneath -> [side, reflective, underneath]. tuck: underneath -> [quarter, underneath].
    ``spacing``: rest distance between neighbouring particles, metres.
    """
    if chain not in CHAINS:
        raise ValueError(f"unknown chain {chain!r}; expected one of {sorted(CHAINS)}")
    chains = CHAINS[chain]
    if task_name not in CHAINS["paper"]:
        raise ValueError(f"unknown cloth task {task_name!r}; expected one of {sorted(CHAINS['paper'])}")
    if task_name not in chains:
        raise ValueError(f"chain {chain!r} applies to the {', '.join(f'{t} fold' for t in chains)} only, "
                         f"not the {task_name} fold")
    return [{**CLOTH_GOALS, **INTERMEDIATE_GOALS}[name](dim, spacing) for name in chains[task_name]]
