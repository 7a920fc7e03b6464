"""Whole-solver physics against analytic or structural references."""

import numpy as np
import pytest
import warp as wp
from scipy.optimize import brentq

from kp_warp.sim.model import build_cloth, build_model, build_rope
from kp_warp.sim.rollout import DT
from kp_warp.sim.solver import Solver, cloth_solver_config, rope_solver_config
from kp_warp.sim.state import Control, State

wp.config.quiet = True


def simulate(model, config, q0, steps, every=None):
    """Step one Solver from rest velocity; returns final (q, qd) and, every ``every`` steps,
    the total energy per instance (kinetic + gravitational, J) of the free particles."""
    solver = Solver(model, config)
    s0 = State.from_numpy(np.asarray(q0, np.float32), model.device)
    s1 = State.zeros(s0.batch, model.particle_count, model.device)
    control = Control.zeros(s0.batch, model.device)
    w = model.inv_mass_np
    mass = np.where(w > 0, 1.0 / np.maximum(w, 1e-12), 0.0)
    energies = []
    for step in range(steps):
        solver.step(s0, s1, control, DT)
        s0, s1 = s1, s0
        if every and (step + 1) % every == 0:
            q, qd = s0.particle_q.numpy(), s0.particle_qd.numpy()
            energies.append((0.5 * mass * (qd**2).sum(-1) + mass * 9.8 * q[..., 1]).sum(-1))
    return s0.particle_q.numpy(), s0.particle_qd.numpy(), np.array(energies)


def test_rope_hangs_as_catenary():
    """A rope of length L between pins D apart hangs as y = a cosh(x / a) + c,
    L = 2 a sinh(D / (2 a)). Bending off (the catenary has none).

    Position-based stiffness depends on the iteration count: at the rope's planning
    settings (2 substeps x 4 iterations) the rope stretches 6% under its own weight and
    sags 8% too far; 8 x 8, used here, converges to within 1-2% (docs/sim.md).
    """
    n, spacing = 41, 0.0125
    length = (n - 1) * spacing
    span = 0.35
    model = build_rope(n, spacing, bend=0.0, pinned=[0, n - 1])
    q0 = np.zeros((1, n, 3))
    q0[0, :, 0] = np.linspace(-span / 2, span / 2, n)
    q0[0, :, 1] = 1.0
    q, qd, _ = simulate(model, rope_solver_config(substeps=8, iterations=8, damping=4.0, self_collision=False), q0, 500)
    assert np.abs(qd).max() < 1e-2, "rope has not come to rest"
    a = brentq(lambda a: 2 * a * np.sinh(span / (2 * a)) - length, 1e-3, 10.0)
    x, y = q[0, :, 0].astype(np.float64), q[0, :, 1].astype(np.float64)
    catenary = 1.0 + a * np.cosh(x / a) - a * np.cosh(span / (2 * a))
    sag = 1.0 - catenary.min()
    assert abs((1.0 - y.min()) - sag) / sag < 0.03, (1.0 - y.min(), sag)
    # the whole shape, not just the sag: every particle within 3% of the sag
    assert np.abs(y - catenary).max() / sag < 0.03
    # inextensible: arc length within 2% of L
    arc = np.linalg.norm(np.diff(q[0], axis=0), axis=1).sum()
    assert abs(arc - length) / length < 0.02


def test_cloth_pinned_at_two_corners_stays_inextensible():
    """100 x 100 cloth hung from the two corners of one edge: after 2 s every stretch
    spring within 5% of rest (recommended cloth settings with tethers on, self-collision off
    for speed)."""
    model = build_cloth(100, 100, pinned=[0, 99])
    q0 = model.rest_q_np.copy()[None]
    q0[..., 1] += 1.0
    q, _, _ = simulate(model, cloth_solver_config(self_collision=False, tethers=True), q0, 200)
    assert np.isfinite(q).all()
    s = model.spring_indices[model.spring_kind == 0]
    rest = np.linalg.norm(model.rest_q_np[s[:, 0]] - model.rest_q_np[s[:, 1]], axis=1)
    strain = np.linalg.norm(q[0, s[:, 0]] - q[0, s[:, 1]], axis=1) / rest - 1.0
    assert strain.max() <= 0.05, strain.max()
    # it did hang (fell about a cloth length), not stay flat
    assert q[0, :, 1].min() < 1.0 - 0.5


def test_dropped_cloth_settles_on_ground():
    model = build_cloth(30, 30)
    rng = np.random.default_rng(0)
    q0 = model.rest_q_np.copy()[None]
    # tilted, so it lands edge first and folds a little
    q0[..., 1] += 0.1 + 0.3 * q0[..., 0] + 0.002 * rng.random(q0.shape[:2])
    q, qd, energy = simulate(model, cloth_solver_config(), q0, 150, every=10)
    assert np.isfinite(q).all() and np.isfinite(energy).all()
    assert q[..., 1].min() >= model.particle_radius - 1e-6
    e = energy[:, 0]
    # energy decays: never rises by more than 1% of the initial drop energy between checks
    drop = e[0] - e[-1]
    assert drop > 0 and np.diff(e).max() < 0.01 * drop, np.diff(e).max()
    assert np.abs(qd).max() < 0.05, "cloth has not settled"


def two_layers(rows, cols, gap):
    """Two rows x cols cloths as one model: the upper ``gap`` above the lower. Their rest
    shapes lie 1 m apart, so the rest-distance exclusion never hides one from the other."""
    one = build_cloth(rows, cols)
    n = one.particle_count
    rest = np.concatenate([one.rest_q_np, one.rest_q_np + [1.0, 0.0, 0.0]])
    springs = np.concatenate([one.spring_indices, one.spring_indices + n])
    kinds = np.concatenate([one.spring_kind, one.spring_kind])
    model = build_model("cloth", rest, springs, kinds, {0: 0.8, 1: 0.9, 2: 1.0}, {0: 0.0, 1: 0.0, 2: 1e-4},
                        np.ones(2 * n), one.particle_radius)
    q0 = np.concatenate([one.rest_q_np, one.rest_q_np + [0.5 * 0.00625, gap, 0.5 * 0.00625]])[None]
    return model, q0, n


@pytest.mark.parametrize("collide", [True, False])
def test_stacked_layers_keep_their_order(collide):
    model, q0, n = two_layers(20, 20, 0.03)
    q, _, _ = simulate(model, cloth_solver_config(self_collision=collide), q0, 100)
    lower, upper = q[0, :n], q[0, n:]
    above = upper[:, 1] > lower[:, 1]
    if collide:
        assert above.all(), f"{(~above).sum()} upper particles below their partners"
        assert (upper[:, 1] - lower[:, 1]).min() > 0.5 * 0.006
    else:
        # the reference case: without contacts the layers do interpenetrate
        assert not above.all()
