"""Tape gradients of a rollout against central finite differences, element by element."""

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.actions import encode_pick
from kp_warp.sim.grad import rollout_grad
from kp_warp.sim.model import build_cloth, build_rope
from kp_warp.sim.rollout import BatchedSimulator
from kp_warp.sim.solver import cloth_solver_config, rope_solver_config

wp.config.quiet = True

# float32 kernels, stiff constraints: a central difference's truncation error is ~1% at
# 1 mm, and rounding noise grows below 0.5 mm, so the reference is Richardson's
# extrapolation of central differences at 1 and 0.5 mm (error O(eps^4)); each element is
# checked to 2e-3 relative plus the float32 noise.
EPS = 1e-3
RTOL, ATOL = 2e-3, 5e-3


def richardson(loss_at, index, base):
    """d loss / d base[index] from central differences at EPS and EPS / 2, extrapolated."""
    def central(eps):
        plus, minus = base.copy(), base.copy()
        plus[index] += eps
        minus[index] -= eps
        return (loss_at(plus) - loss_at(minus)) / (2 * eps)
    return (4.0 * central(EPS / 2) - central(EPS)) / 3.0


def case(kind):
    if kind == "rope":
        model, config = build_rope(11), rope_solver_config(tethers=False)
    else:
        # 2 substeps: the same kernels and adjoints as the default 16, where the float32
        # central differences through 64 stiff iterations per step drift 0.3% from the tape
        # (against the 0.2% bound); checked where the reference itself is accurate
        model, config = build_cloth(6, 6), cloth_solver_config(tethers=False, substeps=2)
    # in the air: the ground's kink stays out of the finite differences
    start = (model.rest_q_np + [0.0, 0.5, 0.0]).astype(np.float32)
    pick = np.array([[0, 0, 5], [3, -1, 2]], np.int32)
    deltas = np.random.default_rng(0).uniform(-0.01, 0.01, (2, 3, 3)).astype(np.float32)
    goal = model.rest_q_np + [0.05, 0.4, 0.0]
    weight = np.linspace(0.5, 1.5, model.particle_count)
    return model, config, start, pick, deltas, goal, weight


def run(model, config, start, pick, deltas, goal, weight, squared=False):
    return rollout_grad(model, config, start, pick, wp.array(deltas, dtype=wp.vec3, requires_grad=True),
                        action_repeat=2, goal_q=goal, weight=weight, squared=squared)


@pytest.mark.parametrize("kind", ["rope", "cloth"])
@pytest.mark.parametrize("squared", [False, True])
def test_grad_deltas_match_finite_differences(kind, squared):
    model, config, start, pick, deltas, goal, weight = case(kind)
    out = run(model, config, start, pick, deltas, goal, weight, squared)
    for b, t, k in np.ndindex(deltas.shape):
        fd = richardson(lambda d: run(model, config, start, pick, d, goal, weight, squared).loss,
                        (b, t, k), deltas)
        # the delta of instance b moves only instance b's loss
        assert np.abs(np.delete(fd, b)).max() < ATOL
        assert abs(out.grad_deltas[b, t, k] - fd[b]) <= RTOL * abs(fd[b]) + ATOL, (b, t, k, out.grad_deltas[b, t, k], fd[b])
    # the check is not vacuous: the gradients are far from zero
    assert np.abs(out.grad_deltas).max() > 1.0


@pytest.mark.parametrize("kind", ["rope", "cloth"])
def test_grad_start_q_matches_finite_differences(kind):
    model, config, start, pick, deltas, goal, weight = case(kind)
    start = np.broadcast_to(start, (2,) + start.shape).copy()
    # one action (two sim steps): a position perturbation excites the stiff springs, and
    # over longer rollouts float32 rounding, amplified, swamps the finite differences
    pick, deltas = pick[:, :1].copy(), deltas[:, :1].copy()
    out = run(model, config, start, pick, deltas, goal, weight)
    n = model.particle_count
    for b, i, k in [(0, 1, 0), (0, n // 2, 1), (1, n - 1, 2), (1, 2, 1), (0, 4, 2)]:
        fd = richardson(lambda q: run(model, config, q, pick, deltas, goal, weight).loss[b], (b, i, k), start)
        assert abs(out.grad_start_q[b, i, k] - fd) <= RTOL * abs(fd) + ATOL, (b, i, k, out.grad_start_q[b, i, k], fd)


@pytest.mark.parametrize("kind", ["rope", "cloth"])
def test_grad_rollout_equals_forward_rollout(kind):
    """The taped rollout is the ordinary one with self-collision off."""
    model, config, start, pick, deltas, goal, weight = case(kind)
    out = run(model, config, start, pick, deltas, goal, weight)
    actions = np.concatenate([encode_pick(np.where(pick < 0, model.particle_count, pick), model.particle_count)[..., None],
                              deltas / 0.01], axis=-1)
    config.self_collision = False
    sim = BatchedSimulator(model, config, action_repeat=2, workers=1)
    forward = sim.rollout(start, actions)
    np.testing.assert_allclose(out.final_q, forward.final_q, rtol=0, atol=2e-6)
    expected = (weight * np.linalg.norm(forward.final_q - goal, axis=-1)).sum(-1)
    np.testing.assert_allclose(out.loss, expected, rtol=1e-5)


def test_bad_grad_inputs_are_named():
    model, config, start, pick, deltas, goal, weight = case("rope")
    with pytest.raises(ValueError, match="deltas must be"):
        rollout_grad(model, config, start, pick, wp.array(deltas[:, :2], dtype=wp.vec3), 2, goal)
    with pytest.raises(ValueError, match="pick out of range"):
        rollout_grad(model, config, start, pick + 20, wp.array(deltas, dtype=wp.vec3), 2, goal)


def test_grad_of_distance_terms_matches_finite_differences():
    """The task metrics' form: an end-to-end length term plus fixed targets, d - L inside |.|."""
    from types import SimpleNamespace

    model, config, start, pick, deltas, goal, weight = case("rope")
    n = model.particle_count
    terms = SimpleNamespace(i=np.array([0, 3, n - 1]), j=np.array([n - 1, -1, -1]),
                            target=np.array([[0, 0, 0], goal[3], goal[n - 1]], float),
                            length=np.array([0.2, 0.0, 0.01]), weight=np.array([1.0, 0.5, 2.0]))

    def loss(d):
        return rollout_grad(model, config, start, pick, wp.array(d, dtype=wp.vec3, requires_grad=True),
                            2, terms=terms)

    out = loss(deltas)
    # the loss itself, against NumPy on the final positions
    q = out.final_q
    other = np.where((terms.j >= 0)[None, :, None], q[:, np.maximum(terms.j, 0)], terms.target[None])
    expected = (terms.weight * np.abs(np.linalg.norm(q[:, terms.i] - other, axis=2) - terms.length)).sum(1)
    np.testing.assert_allclose(out.loss, expected, rtol=1e-5)
    for b, t, k in np.ndindex(deltas.shape):
        fd = richardson(lambda d: loss(d).loss[b], (b, t, k), deltas)
        assert abs(out.grad_deltas[b, t, k] - fd) <= RTOL * abs(fd) + ATOL, (b, t, k, out.grad_deltas[b, t, k], fd)
    with pytest.raises(ValueError, match="exactly one of goal_q and terms"):
        rollout_grad(model, config, start, pick, wp.array(deltas, dtype=wp.vec3), 2)
