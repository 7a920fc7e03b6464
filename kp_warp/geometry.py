"""Rest geometry shared by the simulator, the simplifier and the tasks.

Conventions (docs/paper.md): metres, y is up, the ground is y = 0. Objects are centred on
the origin in x-z. A cloth particle index is ``row * cols + col``; ``col`` runs along +x
and ``row`` along +z.
"""

from __future__ import annotations

import numpy as np

ROPE_SPACING = 0.0125
"""Rest distance between neighbouring rope particles, metres (41 particles = 0.5 m)."""
CLOTH_SPACING = 0.00625
"""Rest distance between neighbouring cloth grid particles, metres."""
CLOTH_HEIGHT = 0.005
"""Height of the flat cloth above the ground, metres."""
PICKER_MARGIN = 0.25
"""The picker's box reaches this fraction of the object's size beyond its rest shape in x
and z (0.139 m for the 0.556 m cloth: x, z within +-0.42 m, about SoftGym's +-0.4 m)."""
PICKER_HEIGHT = 0.5
"""The picker's box reaches this fraction of the object's size above the table."""


def picker_reach(rest_q: np.ndarray) -> tuple[float, float]:
    """(margin, height) of the picker's box around a rest shape, metres: the box reaches
    ``margin`` beyond the rest shape's x-z square and ``height`` above the table.

    The size is the largest extent of the rest shape in x, y or z, so that an object not
    lying flat (a standing rope: no x-z extent) still gets a box around it. The height is
    :data:`PICKER_HEIGHT` of the size, and at least :data:`PICKER_MARGIN` of it above the
    rest shape's top.

    Args:
        rest_q: (N, 3) rest positions, metres.
    """
    q = np.asarray(rest_q, dtype=np.float64)
    size = float(np.max(q.max(0) - q.min(0)))
    return PICKER_MARGIN * size, max(PICKER_HEIGHT * size, float(q[:, 1].max()) + PICKER_MARGIN * size)


def picker_box(rest_q: np.ndarray, margin: float | None = None,
               height: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The picker's workspace around a rest shape as (lower, upper) corners, (3,) metres:
    x and z within the rest extent's centre +- (half its larger x-z side + ``margin``), y
    from the table to ``height`` (None: those of :func:`picker_reach`).
    ``Model.bound_picker`` keeps every held particle in this box (with the particle radius
    as its floor)."""
    q = np.asarray(rest_q, dtype=np.float64)
    if margin is None or height is None:
        margin, height = picker_reach(q)
    centre = 0.5 * (q.min(0) + q.max(0))
    half = 0.5 * float(np.max(q[:, [0, 2]].max(0) - q[:, [0, 2]].min(0))) + margin
    return (np.array([centre[0] - half, 0.0, centre[2] - half]), np.array([centre[0] + half, height, centre[2] + half]))


def rope_rest_positions(n: int = 41, spacing: float = ROPE_SPACING, height: float = ROPE_SPACING) -> np.ndarray:
    """A straight rope along x, centred on the origin.

    Args:
        n: particle count.
        spacing: rest distance between neighbours, metres.
        height: y of every particle, metres.

    Returns:
        (n, 3) float64 positions, metres.
    """
    if n < 2:
        raise ValueError(f"a rope needs at least 2 particles, got n={n}")
    x = (np.arange(n) - 0.5 * (n - 1)) * spacing
    q = np.zeros((n, 3))
    q[:, 0] = x
    q[:, 1] = height
    return q


def cloth_rest_positions(
    rows: int, cols: int, spacing: float = CLOTH_SPACING, height: float = CLOTH_HEIGHT
) -> np.ndarray:
    """A flat square-grid cloth in the x-z plane at ``y = height``, centred on the origin.

    Returns:
        (rows * cols, 3) float64 positions, metres; index = row * cols + col.
    """
    if rows < 2 or cols < 2:
        raise ValueError(f"a cloth needs at least 2 x 2 particles, got {rows} x {cols}")
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    q = np.zeros((rows * cols, 3))
    q[:, 0] = (c.ravel() - 0.5 * (cols - 1)) * spacing
    q[:, 1] = height
    q[:, 2] = (r.ravel() - 0.5 * (rows - 1)) * spacing
    return q


def grid_faces(rows: int, cols: int) -> np.ndarray:
    """Triangles of the rest grid: two per cell, split along the (r, c)-(r+1, c+1) diagonal.

    Returns:
        (2 * (rows - 1) * (cols - 1), 3) int64 particle indices, counter-clockwise seen from +y.
    """
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    i00 = (r * cols + c).ravel()
    i01 = i00 + 1
    i10 = i00 + cols
    i11 = i10 + 1
    upper = np.stack([i00, i10, i11], axis=1)
    lower = np.stack([i00, i11, i01], axis=1)
    return np.concatenate([upper, lower], axis=0).astype(np.int64)


def grid_edges(rows: int, cols: int) -> np.ndarray:
    """Unique edges of :func:`grid_faces` (the structural and one shear diagonal).

    Returns:
        (E, 2) int64, each row sorted ascending.
    """
    f = grid_faces(rows, cols)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)
