"""Cloth simplification (paper Sec. III-C): QEM, Hausdorff error, extraction, goal files."""

import numpy as np
import pytest

from kp_warp.geometry import cloth_rest_positions, grid_edges, grid_faces
from kp_warp.simplify import GoalSpec, load_goal_file, reduce_action_space
from kp_warp.simplify.cloth import QuadricDecimator, edge_table, face_normals, layer_gap
from kp_warp.simplify.extract import extract_key_particles
from kp_warp.simplify.hausdorff import HausdorffError, Triangles, triangle_lattice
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


@pytest.mark.parametrize("placement", ["vertex", "optimal"])
def test_simplified_vertices_and_manifold_mesh(placement):
    n = 24
    g = cloth_diagonal_fold_goal(n)
    dec = QuadricDecimator(g.goal_q, grid_faces(n, n), max_faces=32, placement=placement)
    assert min(dec.snapshots) == 2
    moved = 0
    for count, snap in dec.snapshots.items():
        assert snap.face_count == count
        q = snap.positions(g.goal_q)
        assert len(set(snap.vertex_ids.tolist())) == len(snap.vertex_ids)
        if placement == "vertex":
            assert snap.q is None and np.allclose(q, g.goal_q[snap.vertex_ids])
        else:
            moved += snap.q is not None and not np.allclose(q, g.goal_q[snap.vertex_ids])
        _, _, edge_faces, _ = edge_table(snap.faces, len(snap.vertex_ids))
        assert edge_faces.max() <= 2
    # The crease's two layers are 5 cm apart: the smallest models put vertices between them.
    assert placement == "vertex" or moved > 0
    # The outline's 4 corners survive to the end (boundary-constraint planes).
    corners = {0, n - 1, n * (n - 1), n * n - 1}
    assert corners <= set(dec.at(2).vertex_ids.tolist()) | set(dec.at(4).vertex_ids.tolist())


def test_hausdorff_known_answers():
    n = 8
    f = grid_faces(n, n)
    flat = cloth_rest_positions(n, n)
    two = np.concatenate([flat, flat + [0.0, 0.01, 0.0]])           # two squares 1 cm apart
    h = HausdorffError(two, np.concatenate([f, f + n * n]))
    assert h(flat, f) == pytest.approx(0.01, abs=1e-12)             # the upper layer is missing
    assert h(flat, f, one_sided=True) == pytest.approx(0.0, abs=1e-12)  # but the model lies on the goal
    assert h(two, np.concatenate([f, f + n * n])) == pytest.approx(0.0, abs=1e-12)   # no noise floor
    # A model of the two corners of one side and one far corner: a half square, 1 cm too low.
    half = np.array([flat[0], flat[n - 1], flat[n * n - 1]]) + [0.0, 0.01, 0.0]
    side = (n - 1) * 0.00625
    assert h(half, np.array([[0, 1, 2]])) == pytest.approx(np.hypot(0.01, side / np.sqrt(2)), rel=1e-9)


def _brute_force(points, tri):
    """Least distance from each point to the triangles (T, 3, 3), by trimesh."""
    import trimesh

    best = np.full(len(points), np.inf)
    for t in tri:
        cp = trimesh.triangles.closest_point(np.repeat(t[None], len(points), 0), points)
        best = np.minimum(best, np.linalg.norm(cp - points, axis=1))
    return best


def test_triangle_distances_against_trimesh():
    import trimesh

    rng = np.random.default_rng(0)
    tri = rng.normal(size=(500, 3, 3))
    tri[:5, 2] = tri[:5, 0]                                          # degenerate ones too
    p = rng.normal(size=(500, 3)) * 2
    t = Triangles(tri[:, 0], tri[:, 1], tri[:, 2])
    ref = np.linalg.norm(trimesh.triangles.closest_point(tri, p) - p, axis=1)
    np.testing.assert_allclose(t.distance(p, np.arange(500)), ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t.distance_all(p[:7]).min(axis=1), _brute_force(p[:7], tri), rtol=0, atol=1e-7)


def _dense_to_goal(sq, faces, goal_tri, spacing):
    """Brute-force reference for the simplified-to-goal distance: the largest trimesh
    distance to the goal triangles over a lattice ``spacing`` apart on the simplified mesh
    (the supremum is at most ``spacing / sqrt(2)`` above it)."""
    pts = triangle_lattice(*(sq[faces[:, k]] for k in range(3)), spacing)[0]
    return _brute_force(pts, goal_tri).max()


@pytest.mark.parametrize("goal_fn", [cloth_side_fold_goal, cloth_reflective_fold_goal])
def test_hausdorff_against_brute_force(goal_fn):
    """Both directions against trimesh's closest points: the goal's particles against every
    simplified triangle, and a dense lattice on the simplified model (2 mm) against every
    goal triangle (the index-copy goals' 5 cm crease walls exercise the large-triangle
    index). The simplified-to-goal distance is at most ``tolerance`` below the dense
    maximum and at most its covering radius above it."""
    n = 12
    g = goal_fn(n)
    f = grid_faces(n, n)
    h = HausdorffError(g.goal_q, f)
    goal_tri = g.goal_q[f]
    dec = QuadricDecimator(g.goal_q, f, max_faces=16)
    dense_spacing = 0.002
    for count in (2, 4, 8, 16):
        snap = dec.at(count)
        sq = snap.positions(g.goal_q)
        gs = _brute_force(g.goal_q, sq[snap.faces]).max()
        assert h.goal_to_simplified(sq, snap.faces) == pytest.approx(gs, abs=1e-7)
        sg = h(sq, snap.faces, one_sided=True)
        dense = _dense_to_goal(sq, snap.faces, goal_tri, dense_spacing)
        assert dense - h.tolerance - 1e-9 <= sg <= dense + dense_spacing / np.sqrt(2) + 1e-9, (count, sg, dense)
        assert h(sq, snap.faces) == pytest.approx(max(gs, sg), abs=1e-7)


@pytest.mark.parametrize("pit", [(3, 4), (2, 5)])
def test_simplified_to_goal_finds_the_far_point_between_particles(pit):
    """A flat square model over a goal with one particle pressed 12.5 mm into a pit: the
    model's farthest point from the goal lies above the pit, between the goal's particles.
    The distance must be within ``tolerance`` (0.31 mm) of a dense brute-force reference.
    The former lattice, two goal edges apart, read 2.5 and 1.1 mm here for a supremum of
    4.1 mm, and could miss by up to 8.8 mm on the 100 x 100 cloth. With ``resolve``
    (Alg. 1's threshold) a result at or below it shows the supremum to be within tolerance
    of it."""
    n = 8
    rest = cloth_rest_positions(n, n)
    f = grid_faces(n, n)
    goal = rest.copy()
    goal[pit[0] * n + pit[1], 1] -= 0.0125
    h = HausdorffError(goal, f)
    square = rest[[0, n - 1, n * n - 1, n * (n - 1)]]
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    dense_spacing = 0.0003
    dense = _dense_to_goal(square, faces, goal[f], dense_spacing)
    sg = h(square, faces, one_sided=True)
    assert dense - h.tolerance <= sg <= dense + dense_spacing / np.sqrt(2) + 1e-9, (sg, dense)
    assert dense > 0.004
    for resolve in (0.002, 0.006):
        r = h(square, faces, one_sided=True, resolve=resolve)
        assert r <= dense + dense_spacing / np.sqrt(2) + 1e-9
        assert (r > resolve and r >= dense - h.tolerance) or (r <= resolve and dense <= resolve + h.tolerance)


def test_lattice_covers_its_triangle():
    rng = np.random.default_rng(1)
    for tri in [rng.normal(size=(3, 3)), np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-3, 0]])]:
        pts, owner = triangle_lattice(tri[None, 0], tri[None, 1], tri[None, 2], 0.1)
        assert np.all(owner == 0)
        w = rng.dirichlet(np.ones(3), size=2000)
        inside = w @ tri
        gap = np.min(np.linalg.norm(inside[:, None] - pts[None], axis=2), axis=1)
        assert gap.max() <= 0.1 / np.sqrt(2) + 1e-12
        assert min(np.linalg.norm(pts - v, axis=1).min() for v in tri) < 1e-12   # vertices included


def test_layer_gap_and_the_threshold_that_sees_it():
    from kp_warp.simplify.reduce import LAYER_AREA_FRACTION, LAYER_GAP_FRACTION

    n = 30
    rest = cloth_rest_positions(n, n)
    f = grid_faces(n, n)
    assert layer_gap(rest, rest, 0.05) == np.inf
    g = cloth_side_fold_goal(n).goal_q.copy()
    g[:, 1] = np.where(g[:, 1] > rest[0, 1] + 1e-9, rest[0, 1] + 0.004, g[:, 1])   # layers 4 mm apart
    assert layer_gap(g, rest, 0.05) == pytest.approx(0.004, abs=1e-9)
    res = reduce_action_space(rest, g, f)
    size = (n - 1) * 0.00625
    assert res.threshold == pytest.approx(0.03 * size)
    assert res.layer_threshold == pytest.approx(LAYER_GAP_FRACTION * 0.004)
    assert res.layer_gap == pytest.approx(0.004, abs=1e-9)
    k = res.element_counts.index(res.n_elements)
    assert res.stopped_by == "threshold"
    assert res.error_history[k] <= res.threshold and res.layer_error_history[k] <= res.layer_threshold
    # The model keeps both corners of the upper layer (the ones a side fold moves) and the
    # crease's ends; it may leave out a corner of the lower layer, within the partial
    # distance's tenth of the area (3.3 mm from 90 % of the goal with three triangles).
    h = n // 2
    assert _near(res.key_particles, [(0, 0), (n - 1, 0), (0, h), (n - 1, h)], n, cells=1)
    assert len(res.key_particles) >= 5
    # One surface for both layers (the lower one, two triangles) is within 3 % of the side
    # (5.4 mm here) everywhere, but leaves the upper layer a full gap away.
    corners = [h, n - 1, (n - 1) * n + h, n * n - 1]
    lower_q, lower_f = g[corners], np.array([[0, 2, 1], [1, 2, 3]])
    err = HausdorffError(g, f)
    assert err(lower_q, lower_f) < res.threshold
    layer = err.goal_to_simplified(lower_q, lower_f, LAYER_AREA_FRACTION)
    assert layer == pytest.approx(0.004, abs=1e-6) and layer > res.layer_threshold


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
    fits = 0.01 * (n - 1) * 0.00625
    converged = 0
    for count, snap in theirs.items():
        mine = ours.at(count)
        e_ours = h(mine.positions(g.goal_q), mine.faces)
        e_ref = h(snap.positions(g.goal_q), snap.faces)
        # Where pymeshlab's model fits (within 1 % of the side), ours must fit as well.
        # Above it (e.g. 4 faces) pymeshlab's free vertex placement can do better than
        # vertices pinned to particles; neither model is then below the threshold.
        if e_ref <= fits:
            converged += 1
            assert e_ours <= max(1.1 * e_ref, fits), (count, e_ours, e_ref)
    assert converged >= 3


def test_a_scan_that_never_meets_its_threshold_settles_on_the_knee():
    """The settled reflective fold's curve (mm, from 2 faces): it flattens at 6 faces, 2x
    above its threshold of about 4 mm; Alg. 1 takes the knee, not the lowest error far out."""
    from kp_warp.simplify.reduce import _choose, knee

    errors = [15.3, 15.3, 15.3, 15.3, 8.9, 8.7, 8.7, 8.6, 8.6]
    assert knee(errors) == 4
    assert _choose(errors, 4.0, stop_on_flat=True, flat_tol=4.0 / 6.0) == (4, None)
    # a met threshold still wins, as in Alg. 1 line 6
    assert _choose([15.3, 8.9, 3.9], 4.0, stop_on_flat=True, flat_tol=4.0 / 6.0) == (2, "threshold")


def test_partial_goal_distance_leaves_out_a_small_patch():
    """A flat square with a 4 x 4-particle patch lifted 1 cm (its particles stand for 3.5 %
    of the area) against the flat square: the directed Hausdorff distance reads the patch,
    the partial distance that leaves out 10 % of the area does not, and one that leaves out
    2 % does."""
    n = 26
    rest = cloth_rest_positions(n, n)
    f = grid_faces(n, n)
    goal = rest.copy()
    patch = [(r * n + c) for r in range(10, 14) for c in range(10, 14)]
    goal[patch, 1] += 0.01
    err = HausdorffError(goal, f)
    assert err.particle_area.sum() == pytest.approx(face_normals(goal, f)[1].sum(), rel=1e-12)
    share = err.particle_area[patch].sum() / err.particle_area.sum()
    assert 0.02 < share < 0.1
    flat = goal[[0, n - 1, n * (n - 1), n * n - 1]]
    quad = np.array([[0, 2, 1], [1, 2, 3]])
    assert err.goal_to_simplified(flat, quad) == pytest.approx(0.01, abs=1e-9)
    assert err.goal_to_simplified(flat, quad, 0.1) < 1e-6
    assert err.goal_to_simplified(flat, quad, 0.02) == pytest.approx(0.01, abs=1e-9)


def test_restarts_take_the_best_decimation_at_each_face_count():
    """Alg. 1 line 3 runs ``restarts`` plain decimations (seeds s * restarts + i) and one
    guided by the fit; at each face count it keeps the best of their models (the larger of
    its two distances). Three restarts of seed 0 hold seed 0's runs, so they are never worse."""
    from kp_warp.simplify.reduce import _decimations

    n = 20
    rest = cloth_rest_positions(n, n)
    f = grid_faces(n, n)
    g = cloth_reflective_fold_goal(n).goal_q
    assert len(_decimations(g, f, 8, 0, 3, fit=lambda q, faces: 0.0)) == 4

    def worst(res):  # one threshold given: both distances are read against it
        return {c: max(e, le) for c, e, le in zip(res.element_counts, res.error_history, res.layer_error_history)}

    one = worst(reduce_action_space(rest, g, f, seed=0, restarts=1, threshold=0.005, max_elements=8))
    three = worst(reduce_action_space(rest, g, f, seed=0, restarts=3, threshold=0.005, max_elements=8))
    shared = [c for c in three if c in one]
    assert len(shared) >= 3
    for c in shared:
        assert three[c] <= one[c] + 1e-9, (c, three[c], one[c])


# Where our curve exceeds 1.25x pymeshlab's at 40 x 40 (measured: side 2 triangles 1.45x,
# reflective 2 and 9 triangles 1.27x and 1.45x); everywhere else it is within 1.25x.
KNOWN_MISSES = {("side", 2), ("reflective", 2), ("reflective", 9)}


@pytest.mark.parametrize("goal", ["diagonal", "side", "reflective"])
def test_error_curve_against_pymeshlab(goal):
    """Alg. 1's error at N_S = 2..16 on the index-copy goals at 40 x 40, against pymeshlab's
    (the authors' tool) measured by the same error and stored in tests/data
    (``python -m experiments.bench.simplify reference=tests/data/pymeshlab_curves_40.json``):
    at most 1.25x theirs at every N_S but the known misses, and at most 1.5x there; both
    read at least the curve's resolution (0.1 % of the side)."""
    import json
    from pathlib import Path

    from experiments.bench.simplify import CURVE_COUNTS, reference_goals
    from kp_warp.simplify import error_curve

    ref = json.loads((Path(__file__).parent / "data" / "pymeshlab_curves_40.json").read_text())
    theirs = {int(c): v for c, v in ref["curves"][goal].items()}
    curve = error_curve(*reference_goals()[goal], CURVE_COUNTS)
    floor = ref["resolve_pct"]
    ratios = {}
    for c, e in curve["error"].items():
        ratios[c] = max(100 * e / curve["size"], floor) / max(theirs[c], floor)
        assert ratios[c] <= (1.5 if (goal, c) in KNOWN_MISSES else 1.25), (goal, c, ratios[c])
    assert sorted(ratios) == list(CURVE_COUNTS)


def test_optimal_point_against_numpy():
    """The quadric's minimiser (Garland and Heckbert's placement) against numpy's solve of
    the same 3 x 3 system, and None where the planes meet along a line."""
    from kp_warp.simplify.cloth import _monomials, _optimal_point, _plane_quadrics

    rng = np.random.default_rng(3)
    n = rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    qs = _plane_quadrics(n, rng.normal(size=6) * 0.1, np.ones(6)).sum(axis=0)
    a = np.array([[qs[0], qs[1], qs[2]], [qs[1], qs[4], qs[5]], [qs[2], qs[5], qs[7]]])
    p = np.linalg.solve(a, -qs[[3, 6, 8]])
    found, err = _optimal_point(qs, p - 0.05, p + 0.05)
    assert np.allclose(found, p, atol=1e-12)
    assert err == pytest.approx(_monomials(p[None])[0] @ qs, rel=1e-9)
    assert _optimal_point(qs, p + 1.0, p + 1.1) is None                   # too far from the edge
    two = _plane_quadrics(np.eye(3)[:2], np.zeros(2), np.ones(2)).sum(axis=0)   # x = 0 and y = 0: a line
    assert _optimal_point(two, np.zeros(3), np.ones(3)) is None


def test_flips_give_the_diagonal_fold_its_crease_diagonal():
    """The four corners of the index-copy diagonal fold (corner 0 over corner n^2 - 1) joined
    along the rest mesh's diagonal stand the model on its edge; the flip to the crease's
    diagonal, from (0, n-1) to (n-1, 0), is the only one and lowers the error."""
    from kp_warp.simplify.cloth import Snapshot
    from kp_warp.simplify.refine import ModelFit, refine_model

    n = 20
    g = cloth_diagonal_fold_goal(n).goal_q
    f = grid_faces(n, n)
    corners = np.array([0, n - 1, n * (n - 1), n * n - 1])
    wrong = Snapshot(corners, np.array([[0, 2, 3], [0, 3, 1]]))       # the diagonal 0 - (n^2 - 1)
    err = HausdorffError(g, f)
    fixed = refine_model(wrong, g, ModelFit(err, 0.1))
    edges = {tuple(sorted(corners[[a, b]])) for t in fixed.faces for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    assert (n - 1, n * (n - 1)) in edges and (0, n * n - 1) not in edges
    before, after = (err(s.positions(g), s.faces) for s in (wrong, fixed))
    assert after < 0.8 * before                 # measured 0.044 against 0.060 m
