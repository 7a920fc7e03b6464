"""Spring kernels against NumPy references written from the formulas, element by element."""

import numpy as np
import pytest
import warp as wp

from kp_warp.kernels import springs, springs_soa
from kp_warp.sim.model import build_cloth, build_rope
from kp_warp.sim.solver import Solver, SolverConfig
from kp_warp.sim.state import Control, State

wp.config.quiet = True


def perturbed(model, batch, rng, scale=0.3):
    """(B, N, 3) rest positions jittered by ``scale`` spacings, float32."""
    q = np.broadcast_to(model.rest_q_np, (batch, model.particle_count, 3)).copy()
    return (q + rng.normal(0.0, scale * 0.00625, q.shape)).astype(np.float32)


def numpy_spring_iteration(model, q, pick, relaxation, h):
    """One Jacobi iteration of springs.solve_springs, from its formula, float64."""
    i, j = model.spring_indices[:, 0], model.spring_indices[:, 1]
    rest = np.linalg.norm(model.rest_q_np[i] - model.rest_q_np[j], axis=1)
    k = model.spring_stiffness.numpy().astype(np.float64)
    alpha = model.spring_compliance.numpy().astype(np.float64)
    out = np.empty_like(q, dtype=np.float64)
    acting = k > 0
    a = alpha / h**2
    for b in range(q.shape[0]):
        w = model.inv_mass_np.astype(np.float64).copy()
        if pick[b] >= 0:
            w[pick[b]] = 0.0
        # each acting spring counts by its share 2 w / (2 w + alpha / h^2) of a rigid one
        with np.errstate(invalid="ignore"):  # 0 / 0 for a rigid spring at a held particle, unused
            share_i = np.where(a > 0, 2 * w[i] / (2 * w[i] + a), 1.0)
            share_j = np.where(a > 0, 2 * w[j] / (2 * w[j] + a), 1.0)
        count = (np.bincount(i[acting], share_i[acting], minlength=model.particle_count)
                 + np.bincount(j[acting], share_j[acting], minlength=model.particle_count))
        x = q[b].astype(np.float64)
        d = x[i] - x[j]
        l = np.linalg.norm(d, axis=1)
        lam = (l - rest) / (w[i] + w[j] + alpha / h**2)
        n = d / l[:, None]
        dx = np.zeros_like(x)
        np.add.at(dx, i, -(k * w[i] * lam)[:, None] * n)
        np.add.at(dx, j, (k * w[j] * lam)[:, None] * n)
        out[b] = x + relaxation * dx / np.maximum(count, 1)[:, None]
    return out


def small_model(kind, rows, cols):
    """The rope (bend springs off, k = 0: they must not count in the average), a cloth with
    compliant bend springs, or the ``"xpbd"`` cloth (every spring compliant)."""
    if kind == "rope":
        return build_rope(9, bend=0.0)
    if kind == "cloth_xpbd":
        return build_cloth(rows, cols, material="xpbd")
    return build_cloth(rows, cols, bend_compliance=1e-4)


@pytest.mark.parametrize("kind", ["rope", "cloth", "cloth_xpbd"])
def test_solve_springs_matches_numpy(kind):
    rng = np.random.default_rng(1)
    model = small_model(kind, 5, 6)
    pick = np.array([-1, 3, 0], dtype=np.int32)
    q = perturbed(model, 3, rng)
    cfg = SolverConfig(relaxation=1.3)
    solver = Solver(model, cfg)
    control = Control.zeros(3, "cpu")
    control.pick_index.assign(pick)
    q_in = wp.array(q, dtype=wp.vec3)
    q_out = wp.zeros_like(q_in)
    h = 0.0025
    springs.launch_solve_springs(model, solver, q_in, control, q_out, h)
    expected = numpy_spring_iteration(model, q, pick, 1.3, h)
    got = q_out.numpy()
    # element by element: every coordinate within float32 rounding of the reference
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-7)
    # and the iteration does move particles (the test is not comparing two copies of q)
    assert np.abs(expected - q).max() > 1e-4
    # held particles do not move
    assert np.array_equal(got[1, 3], q[1, 3]) and np.array_equal(got[2, 0], q[2, 0])


@pytest.mark.parametrize("kind", ["rope", "cloth", "cloth_xpbd"])
def test_soa_springs_match_numpy_and_the_fused_kernel(kind):
    """The vectorised flat-array path: one iteration within float32 rounding of the NumPy
    formula, and 3 iterations bit-identical to the fused kernel, on a non-square grid with
    compliant bend springs, a held particle per instance and instances side by side."""
    rng = np.random.default_rng(2)
    model = small_model(kind, 5, 7)
    pick = np.array([-1, 3, 0, model.particle_count - 1], dtype=np.int32)
    q = perturbed(model, 4, rng)
    solver = Solver(model, SolverConfig(relaxation=1.3))
    control = Control.zeros(4, "cpu")
    control.pick_index.assign(pick)
    g = model.grid_springs
    bufs = springs_soa.SoaSpringBuffers(4, g.rows, g.cols, "cpu")
    q_in = wp.array(q, dtype=wp.vec3)
    h = 0.0025
    one = wp.zeros_like(q_in)
    springs_soa.launch_solve_springs_soa(model, solver, q_in, control, bufs, one, h, 1)
    expected = numpy_spring_iteration(model, q, pick, 1.3, h)
    np.testing.assert_allclose(one.numpy(), expected, rtol=0, atol=2e-7)
    assert np.abs(expected - q).max() > 1e-4
    soa, fused, scratch = wp.zeros_like(q_in), wp.zeros_like(q_in), wp.zeros_like(q_in)
    springs_soa.launch_solve_springs_soa(model, solver, q_in, control, bufs, soa, h, 3)
    springs.launch_solve_springs_fused(model, solver, q_in, control, scratch, fused, h, 3)
    np.testing.assert_array_equal(soa.numpy(), fused.numpy())


def test_soa_springs_keep_instances_apart():
    """Neighbouring instances share the flat arrays: a NaN instance must not leak into the
    border particles of the instances beside it (masked by a select, not a product)."""
    model = build_cloth(4, 4)
    q = perturbed(model, 3, np.random.default_rng(3))
    solver = Solver(model, SolverConfig())
    control = Control.zeros(3, "cpu")
    g = model.grid_springs
    bufs = springs_soa.SoaSpringBuffers(3, g.rows, g.cols, "cpu")

    def run(q_np):
        out = wp.zeros((3, model.particle_count), dtype=wp.vec3)
        springs_soa.launch_solve_springs_soa(model, solver, wp.array(q_np, dtype=wp.vec3), control, bufs, out,
                                             0.0025, 2)
        return out.numpy()

    clean = run(q)
    bad = q.copy()
    bad[1] = np.nan
    dirty = run(bad)
    assert np.isnan(dirty[1]).all()
    np.testing.assert_array_equal(dirty[[0, 2]], clean[[0, 2]])


def test_grid_spring_mask_counts_the_springs():
    """Each particle's mask has one bit per spring it has; over the grid every spring is
    counted twice (once from each end)."""
    rows, cols = 5, 7
    mask = springs_soa.grid_spring_mask(rows, cols)
    bits = np.array([[(m >> k) & 1 for k in range(12)] for m in mask])
    stretch = rows * (cols - 1) + (rows - 1) * cols
    shear = 2 * (rows - 1) * (cols - 1)
    bend = rows * (cols - 2) + (rows - 2) * cols
    fam = np.array([f for _, f in springs_soa.GRID_SPRINGS])
    assert [int(bits[:, fam == f].sum()) for f in range(3)] == [2 * stretch, 2 * shear, 2 * bend]
    assert mask[0] == (1 << 1) | (1 << 5) | (1 << 7) | (1 << 9) | (1 << 11)  # corner (0, 0): right, down, down-right, 2 right, 2 down


def test_eval_spring_forces_matches_hooke_and_damping():
    rng = np.random.default_rng(2)
    model = build_cloth(4, 5)
    q = perturbed(model, 2, rng)
    qd = rng.normal(0.0, 0.5, q.shape).astype(np.float32)
    ke, kd = 80.0, 0.7
    state = State.from_numpy(q, "cpu", qd)
    f = wp.zeros((2, model.particle_count), dtype=wp.vec3)
    springs.launch_eval_spring_forces(model, state, f, ke, kd)
    i, j = model.spring_indices[:, 0], model.spring_indices[:, 1]
    rest = np.linalg.norm(model.rest_q_np[i] - model.rest_q_np[j], axis=1)
    for b in range(2):
        x, v = q[b].astype(np.float64), qd[b].astype(np.float64)
        d = x[i] - x[j]
        l = np.linalg.norm(d, axis=1)
        n = d / l[:, None]
        mag = ke * (l - rest) + kd * np.einsum("sk,sk->s", v[i] - v[j], n)
        expected = np.zeros_like(x)
        np.add.at(expected, i, -mag[:, None] * n)
        np.add.at(expected, j, mag[:, None] * n)
        np.testing.assert_allclose(f.numpy()[b], expected, rtol=1e-5, atol=1e-5)
    # forces of a closed system of springs sum to zero (Newton's third law)
    assert np.abs(f.numpy().sum(axis=1)).max() < 1e-4


def test_tethers_match_numpy():
    rng = np.random.default_rng(3)
    model = build_cloth(4, 4, pinned=[0, 3])
    q = perturbed(model, 2, rng, scale=2.0)
    pick = np.array([-1, 9], dtype=np.int32)
    control = Control.zeros(2, "cpu")
    control.pick_index.assign(pick)
    q_out = wp.zeros((2, 16), dtype=wp.vec3)
    springs.launch_solve_tethers(model, wp.array(q, dtype=wp.vec3), control, q_out)
    rest = model.rest_q_np
    for b in range(2):
        anchors = ([pick[b]] if pick[b] >= 0 else []) + [0, 3]
        for i in range(16):
            x = q[b, i].astype(np.float64)
            if i in anchors:
                np.testing.assert_array_equal(q_out.numpy()[b, i], q[b, i])
                continue
            for a in anchors:
                d = x - q[b, a]
                cap = np.linalg.norm(rest[i] - rest[a])
                if np.linalg.norm(d) > cap:
                    x = q[b, a] + d * cap / np.linalg.norm(d)
            np.testing.assert_allclose(q_out.numpy()[b, i], x, rtol=0, atol=1e-6)
