"""Checks on a custom object before any work is done: refuse positions the simulator cannot
hold, or that are plainly not a tabletop rope or cloth in metres. Each check raises a
ValueError whose message names the problem and where it is.
"""

from __future__ import annotations

import numpy as np

MAX_EXTENT = 10.0
"""Metres: the widest object accepted (the largest side of its bounding box)."""
MIN_SPACING = 1e-4
"""Metres: the shortest median rest edge accepted."""
ZERO_LENGTH = 1e-9
"""Metres: an edge shorter than this has no direction; its spring cannot act."""


def rest_edges(n: int, faces: np.ndarray | None = None) -> np.ndarray:
    """The (E, 2) particle pairs of the rest shape's edges: a rope's index chain, or the
    unique edges of a cloth's triangles."""
    if faces is None:
        i = np.arange(n)
        return np.stack([i[:-1], i[1:]], 1)
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def check_positions(name: str, q, shape: tuple | None = None) -> np.ndarray:
    """``q`` as float64, checked: its shape, then finite values, then its extent.

    Args:
        name: how the message calls the array, e.g. "start_q".
        q: (N, 3) positions, metres.
        shape: the shape it must have, e.g. that of rest_q; None: any (N, 3).
    """
    q = np.asarray(q)
    want = shape if shape is not None else "(N, 3)"
    if q.ndim != 2 or q.shape[1] != 3 or (shape is not None and q.shape != tuple(shape)):
        raise ValueError(f"{name} must have shape {want}, got {q.shape}")
    q = q.astype(np.float64)
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        k = int(bad.sum())
        raise ValueError(f"{name} holds non-finite values (NaN or inf) at {k} particle{'s' * (k != 1)}; "
                         f"the first is particle {int(np.flatnonzero(bad)[0])}")
    extent = float(np.ptp(q, axis=0).max()) if len(q) else 0.0
    if extent > MAX_EXTENT:
        raise ValueError(f"{name} spans {extent:.3g} m; a tabletop rope or cloth spans at most "
                         f"{MAX_EXTENT:g} m (are the positions in metres?)")
    return q


def rest_spacing(rest_q: np.ndarray, faces: np.ndarray | None = None) -> float:
    """The object's rest spacing, metres: the median length of its rest edges
    (:func:`rest_edges`); a grid cloth's spacing, whichever diagonal splits its cells."""
    q = np.asarray(rest_q, dtype=np.float64)
    edges = rest_edges(len(q), faces)
    return float(np.median(np.linalg.norm(q[edges[:, 0]] - q[edges[:, 1]], axis=1)))


def check_rest_edges(rest_q: np.ndarray, faces: np.ndarray | None = None) -> None:
    """Refuse zero-length rest edges (e.g. every particle at one point) and a rest spacing
    too fine for a tabletop object."""
    q = np.asarray(rest_q, dtype=np.float64)
    edges = rest_edges(len(q), faces)
    if not len(edges):
        return
    length = np.linalg.norm(q[edges[:, 0]] - q[edges[:, 1]], axis=1)
    zero = np.flatnonzero(length < ZERO_LENGTH)
    if len(zero):
        k = int(zero[0])
        raise ValueError(f"rest_q has {len(zero)} zero-length edges/springs of {len(edges)} (first: edge {k}, "
                         f"particles {int(edges[k, 0])} and {int(edges[k, 1])} at the same point); "
                         "every rest edge needs a length")
    spacing = rest_spacing(q, faces)
    if spacing < MIN_SPACING:
        raise ValueError(f"rest_q's edges are {spacing:.3g} m long (median); a tabletop rope or cloth needs "
                         f"at least {MIN_SPACING:g} m (are the positions in metres?)")


def check_custom_object(rest_q, goal_q, faces=None, start_q=None, start_name: str = "start_q") -> None:
    """Every check on a custom task's object: rest, goal and start positions, and rest edges.

    Args:
        rest_q: (N, 3) rest positions, metres.
        goal_q: (N, 3) goal positions, metres.
        faces: (F, 3) rest-mesh triangles of a cloth, None for a rope.
        start_q: optional (N, 3) start positions, metres.
        start_name: how the messages call ``start_q`` (e.g. the file it came from).
    """
    rest = check_positions("rest_q", rest_q)
    check_positions("goal_q", goal_q, rest.shape)
    if start_q is not None:
        check_positions(start_name, start_q, rest.shape)
    check_rest_edges(rest, faces)
