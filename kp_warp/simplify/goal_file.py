"""Goal files: an npz with ``rest_q`` (N, 3), ``goal_q`` (N, 3) and, for a cloth, ``faces``;
or, for a cloth, ``goal_points`` (M, 3) in place of ``goal_q``: an unordered point cloud of
the goal, as a camera above the table sees it, fitted to an indexed goal on loading
(:func:`kp_warp.simplify.cloud.fit_cloud`)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np


@dataclass
class GoalSpec:
    """A validated goal.

    Attributes:
        rest_q: (N, 3) float64 rest configuration, metres.
        goal_q: (N, 3) float64 goal configuration, metres.
        faces: (F, 3) int64 triangles of the rest mesh, or None for a rope in index order.
        cloud_fit: for a goal given as ``goal_points``, the fit that made ``goal_q``
            (:class:`kp_warp.simplify.cloud.CloudFit`: its residual, fold prior and time);
            None for an indexed goal.
        goal_points: (M, 3) float64 metres, the checked cloud it was fitted to; None for
            an indexed goal.
    """

    rest_q: np.ndarray
    goal_q: np.ndarray
    faces: np.ndarray | None = None
    cloud_fit: object | None = None
    goal_points: np.ndarray | None = None


def _positions(name: str, a: np.ndarray) -> np.ndarray:
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    if not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {a.dtype}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf ({int(np.sum(~np.isfinite(a)))} values)")
    return a


def validate_goal(rest_q, goal_q, faces=None) -> GoalSpec:
    """Check a goal and return it as a :class:`GoalSpec`; raises ValueError naming the problem."""
    rest_q = _positions("rest_q", np.asarray(rest_q))
    goal_q = _positions("goal_q", np.asarray(goal_q))
    if len(rest_q) != len(goal_q):
        raise ValueError(f"rest_q has {len(rest_q)} particles but goal_q has {len(goal_q)}")
    n = len(rest_q)
    if n < 2:
        raise ValueError(f"a goal needs at least 2 particles, got {n}")
    if faces is None:
        return GoalSpec(rest_q, goal_q, None)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"faces must have shape (F, 3) with F >= 1, got {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        if not (np.issubdtype(faces.dtype, np.floating) and np.all(np.isfinite(faces)) and np.all(faces == np.round(faces))):
            raise ValueError(f"faces must hold integer particle indices, got dtype {faces.dtype}")
    faces = faces.astype(np.int64)
    if faces.min() < 0:
        raise ValueError(f"faces holds a negative index ({int(faces.min())})")
    if faces.max() >= n:
        raise ValueError(f"faces holds index {int(faces.max())}, out of range for N = {n} particles")
    if np.any((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])):
        raise ValueError("faces holds a triangle with a repeated vertex")
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    n_comp, _ = connected_components(g, directed=False)
    if n_comp != 1:
        raise ValueError(f"the rest mesh is disconnected: {n_comp} components (every particle must be on a connected mesh)")
    return GoalSpec(rest_q, goal_q, faces)


def load_goal_file(path: str | os.PathLike) -> GoalSpec:
    """Read and validate a goal npz.

    Keys: ``rest_q`` (N, 3) metres, ``faces`` (F, 3) int (absent: a rope in index order), and
    one of ``goal_q`` (N, 3) metres, the indexed goal, or ``goal_points`` (M, 3) metres, an
    unordered cloud of a cloth's goal seen from above (needs ``faces``), which is fitted to
    an indexed goal here (:func:`kp_warp.simplify.cloud.fit_cloud`; seconds).

    Raises:
        ValueError: unreadable file, missing keys, wrong shapes, NaN/inf, bad face indices,
            a disconnected mesh or an N mismatch; for ``goal_points``: both goal keys, no
            faces, or a cloud that is empty, non-finite, has too few points or is far
            larger or smaller than the object. The message names the problem.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ValueError(f"goal file {os.fspath(path)!r} does not exist") from None
    except Exception as exc:  # zip/pickle/format errors all mean "not a goal npz"
        raise ValueError(f"goal file {os.fspath(path)!r} is not a readable npz: {exc}") from None
    name = os.fspath(path)
    if "goal_points" in arrays:
        if "goal_q" in arrays:
            raise ValueError(f"goal file {name!r} holds both goal_q and goal_points; give one")
        if "rest_q" not in arrays:
            raise ValueError(f"goal file {name!r} is missing key(s) ['rest_q']; found {sorted(arrays)}")
        if arrays.get("faces") is None:
            raise ValueError(f"goal file {name!r}: goal_points needs the cloth's faces (a rope goal "
                             "from a point cloud is not supported; give goal_q)")
        from kp_warp.simplify.cloud import fit_cloud, validate_cloud

        mesh = validate_goal(arrays["rest_q"], arrays["rest_q"], arrays["faces"])
        points = validate_cloud(arrays["goal_points"], mesh.rest_q)
        fit = fit_cloud(mesh.rest_q, mesh.faces, points)
        return GoalSpec(mesh.rest_q, fit.goal_q, mesh.faces, fit, points)
    missing = [k for k in ("rest_q", "goal_q") if k not in arrays]
    if missing:
        raise ValueError(f"goal file {name!r} is missing key(s) {missing} (or goal_points in place of "
                         f"goal_q); found {sorted(arrays)}")
    return validate_goal(arrays["rest_q"], arrays["goal_q"], arrays.get("faces"))
