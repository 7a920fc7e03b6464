"""Cloth simplification (paper Sec. III-C): QEM, Hausdorff error, extraction, goal files."""

import numpy as np
import pytest

from kp_warp.geometry import cloth_rest_positions, grid_edges, grid_faces
from kp_warp.simplify import GoalSpec, load_goal_file, reduce_action_space
from kp_warp.simplify.cloth import QuadricDecimator, edge_table
from kp_warp.simplify.extract import extract_key_particles
from kp_warp.simplify.hausdorff import HausdorffError
from kp_warp.tasks.goals import cloth_diagonal_fold_goal, cloth_reflective_fold_goal, cloth_side_fold_goal


def _rc(idx, n):
    return {(int(i) // n, int(i) % n) for i in idx}


def _near(keys, targets, n, cells=2):
    """Every target (row, col) has a key particle within ``cells`` grid cells."""
    kr = np.array([(k // n, k % n) for k in keys])
    return all(np.min(np.max(np.abs(kr - np.array(t)), axis=1)) <= cells for t in targets)


def test_flat_square_gives_its_four_corners():
    n = 20
    rest = cloth_rest_positions(n, n)
    res = reduce_action_space(rest, rest, grid_faces(n, n))
    assert res.kind == "cloth"
    assert res.n_elements == 2
    assert _rc(res.key_particles, n) == {(0, 0), (0, n - 1), (n - 1, 0), (n - 1, n - 1)}
    assert res.error_history[0] <= res.threshold


def test_side_fold_gives_corners_and_crease_ends():
    n = 30
    g = cloth_side_fold_goal(n)
    rest = cloth_rest_positions(n, n)
    res = reduce_action_space(rest, g.goal_q, grid_faces(n, n))
    assert res.n_elements == 6
    h = n // 2
    targets = [(0, 0), (0, n - 1), (n - 1, 0), (n - 1, n - 1), (0, h), (n - 1, h)]
    assert len(res.key_particles) == 6
    assert _near(res.key_particles, targets, n, cells=1)
    # The curve: 2 faces cannot cover both layers, 6 reach the noise floor.
    assert res.error_history[0] > 5 * res.error_history[-1]


def test_reflective_fold_keeps_all_crease_ends():
    n = 40
    g = cloth_reflective_fold_goal(n)
    rest = cloth_rest_positions(n, n)
    res = reduce_action_space(rest, g.goal_q, grid_faces(n, n), geodesic_min_dist=0.0125)
    h, q = n // 2, n // 4
    targets = [(r, c) for r in (0, n - 1) for c in (0, q, h, n - 1)]
    assert _near(res.key_particles, targets, n, cells=2)
    assert res.n_elements <= 12


def test_simplified_vertices_are_particles_and_mesh_is_manifold():
    n = 24
    g = cloth_diagonal_fold_goal(n)
    dec = QuadricDecimator(g.goal_q, grid_faces(n, n), max_faces=32)
    assert min(dec.snapshots) == 2
    for count, snap in dec.snapshots.items():
        assert snap.face_count == count
        assert np.allclose(snap.positions(g.goal_q), g.goal_q[snap.vertex_ids])
        _, _, edge_faces, _ = edge_table(snap.faces, len(snap.vertex_ids))
        assert edge_faces.max() <= 2
    # The outline's 4 corners survive to the end (boundary-constraint planes).
    corners = {0, n - 1, n * (n - 1), n * n - 1}
    assert corners <= set(dec.at(2).vertex_ids.tolist()) | set(dec.at(4).vertex_ids.tolist())


def test_hausdorff_against_brute_force_and_noise_floor():
    n = 12
    g = cloth_side_fold_goal(n)
    f = grid_faces(n, n)
    h = HausdorffError(g.goal_q, f, n_samples=2000, seed=0)
    floor = h.noise_floor()
    assert 0 < floor < 0.1 * n * 0.00625
    # A flat square against the folded goal: one-sided Eq. 4 <= symmetric.
    flat = cloth_rest_positions(n, n)
    sym = h(flat, f)
    one = h(flat, f, one_sided=True)
    assert one <= sym + 1e-12
    # The folded layer is 0.05 m above the flat square, so sym is about 0.05 m.
    assert 0.045 < sym < 0.06


def test_geodesic_filter():
    n = 20
    rest = cloth_rest_positions(n, n)
    edges = grid_edges(n, n)
    cand = rest[[0, 1, 2, n - 1]]  # three within 2 cells of each other, one far
    keys = extract_key_particles(cand, rest, rest, edges, min_dist=0.05)
    assert keys.tolist() == [0, n - 1]
    keys = extract_key_particles(cand, rest, rest, edges, min_dist=0.0)
    assert keys.tolist() == [0, 1, 2, n - 1]


def _write(tmp_path, **arrays):
    p = tmp_path / "goal.npz"
    np.savez(p, **arrays)
    return p


def test_goal_file_roundtrip_and_errors(tmp_path):
    n = 6
    rest = cloth_rest_positions(n, n)
    f = grid_faces(n, n)
    spec = load_goal_file(_write(tmp_path, rest_q=rest, goal_q=rest, faces=f))
    assert isinstance(spec, GoalSpec) and spec.faces.shape == f.shape
    rope = load_goal_file(_write(tmp_path, rest_q=rest[:5], goal_q=rest[:5]))
    assert rope.faces is None
    bad_nan = rest.copy()
    bad_nan[3, 1] = np.nan
    cases = [
        (dict(rest_q=rest), "missing key"),
        (dict(rest_q=rest, goal_q=rest[:, :2]), r"goal_q must have shape \(N, 3\)"),
        (dict(rest_q=rest, goal_q=bad_nan), "NaN"),
        (dict(rest_q=rest, goal_q=rest[:-1]), "particles"),
        (dict(rest_q=rest, goal_q=rest, faces=f + 100), "out of range"),
        (dict(rest_q=rest, goal_q=rest, faces=f - 100), "negative"),
        (dict(rest_q=rest, goal_q=rest, faces=f[: len(f) // 4]), "disconnected"),
    ]
    for arrays, msg in cases:
        with pytest.raises(ValueError, match=msg):
            load_goal_file(_write(tmp_path, **arrays))
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable npz"):
        load_goal_file(tmp_path / "junk.npz")


def test_against_pymeshlab_when_present():
    pytest.importorskip("pymeshlab")
    from kp_warp.simplify.meshlab import pymeshlab_snapshots

    n = 30
    g = cloth_side_fold_goal(n)
    f = grid_faces(n, n)
    h = HausdorffError(g.goal_q, f)
    ours = QuadricDecimator(g.goal_q, f)
    theirs = {s.face_count: s for s in pymeshlab_snapshots(g.goal_q, f, [2, 4, 6, 8, 12, 16])}
    floor = h.noise_floor()
    converged = 0
    for count, snap in theirs.items():
        mine = ours.at(count)
        e_ours = h(mine.positions(g.goal_q), mine.faces)
        e_ref = h(snap.positions(g.goal_q), snap.faces)
        # Where pymeshlab's model fits (near the floor), ours must fit as well. Above it
        # (e.g. 4 faces: 5 % vs our 8 %) pymeshlab's free vertex placement can do better
        # than vertices pinned to particles; neither model is then below the threshold.
        if e_ref <= 2 * floor:
            converged += 1
            assert e_ours <= max(1.1 * e_ref, 1.5 * floor), (count, e_ours, e_ref)
    assert converged >= 3
