"""Batched rollouts: batch == singles, determinism, input checks, non-finite flags."""

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.model import build_cloth, build_rope
from kp_warp.sim.rollout import BatchedSimulator
from kp_warp.sim.solver import cloth_solver_config, rope_solver_config

wp.config.quiet = True


@pytest.fixture(scope="module")
def rope_sim():
    model = build_rope()
    sim = BatchedSimulator(model, rope_solver_config(), action_repeat=2, workers=2)
    yield sim
    sim.close()


@pytest.fixture(scope="module")
def cloth_sim():
    model = build_cloth(16, 16)
    sim = BatchedSimulator(model, cloth_solver_config(), action_repeat=8, workers=2)
    yield sim
    sim.close()


def random_actions(batch, horizon, seed):
    return np.random.default_rng(seed).uniform(-1, 1, (batch, horizon, 4))


@pytest.mark.parametrize("name", ["rope_sim", "cloth_sim"])
def test_batch_equals_single_rollouts(name, request):
    sim = request.getfixturevalue(name)
    actions = random_actions(5, 6, 0)
    start = sim.model.rest_q_np
    batch = sim.rollout(start, actions, record=True)
    for b in range(5):
        single = sim.rollout(start, actions[b:b + 1], record=True)
        # bit-identical: no instance sees another (one-sided contacts, per-instance grid cells)
        np.testing.assert_array_equal(batch.states[b], single.states[0])
    assert batch.finite.all()
    # the actions did move the object (the comparison is not between two rest shapes)
    assert np.abs(batch.final_q - start).max() > 0.01


@pytest.mark.parametrize("name", ["rope_sim", "cloth_sim"])
def test_same_actions_give_bit_identical_results(name, request):
    sim = request.getfixturevalue(name)
    actions = random_actions(7, 4, 1)
    a = sim.rollout(sim.model.rest_q_np, actions)
    b = sim.rollout(sim.model.rest_q_np, actions)
    np.testing.assert_array_equal(a.final_q, b.final_q)
    # and on one worker (shards of a different size)
    single = BatchedSimulator(sim.model, sim.config, sim.action_repeat, workers=1)
    np.testing.assert_array_equal(single.rollout(sim.model.rest_q_np, actions).final_q, a.final_q)


def test_wrong_action_shape_is_named(rope_sim):
    with pytest.raises(ValueError, match=r"shape \(B, T, 4\)"):
        rope_sim.rollout(rope_sim.model.rest_q_np, np.zeros((3, 5, 3)))
    with pytest.raises(ValueError, match=r"shape \(B, T, 4\)"):
        rope_sim.rollout(rope_sim.model.rest_q_np, np.zeros((5, 4)))


def test_nan_actions_are_named(rope_sim):
    actions = np.zeros((3, 5, 4))
    actions[1, 2, 3] = np.nan
    with pytest.raises(ValueError, match=r"NaN.*\(1, 2, 3\)"):
        rope_sim.rollout(rope_sim.model.rest_q_np, actions)


def test_out_of_range_pick_candidate_is_named(rope_sim):
    with pytest.raises(ValueError, match="candidate particle out of range"):
        rope_sim.rollout(rope_sim.model.rest_q_np, np.zeros((2, 3, 4)), candidates=[0, 41])
    with pytest.raises(ValueError, match="candidate particle out of range"):
        rope_sim.rollout(rope_sim.model.rest_q_np, np.zeros((2, 3, 4)), candidates=[-1, 3])


def test_bad_start_shape_is_named(rope_sim):
    with pytest.raises(ValueError, match="start_q must have shape"):
        rope_sim.rollout(np.zeros((40, 3)), np.zeros((2, 3, 4)))


@pytest.mark.parametrize("name", ["rope_sim", "cloth_sim"])
def test_non_finite_instance_is_flagged_and_others_unaffected(name, request):
    sim = request.getfixturevalue(name)
    n = sim.model.particle_count
    actions = random_actions(4, 3, 2)
    start = np.broadcast_to(sim.model.rest_q_np, (4, n, 3)).astype(np.float32)
    qd = np.zeros((4, n, 3), np.float32)
    qd[2, :, 1] = 3.0e38  # finite, but overflows to inf within the first step
    costs = []
    result = sim.rollout(start, actions, start_qd=qd, cost_fn=lambda q: q[..., 1].mean(-1))
    assert result.finite.tolist() == [True, True, False, True]
    assert np.isinf(result.step_costs[2, -1]) and np.isfinite(result.step_costs[[0, 1, 3]]).all()
    clean = sim.rollout(start, actions)
    np.testing.assert_array_equal(result.final_q[[0, 1, 3]], clean.final_q[[0, 1, 3]])


@pytest.mark.parametrize("name", ["rope_sim", "cloth_sim"])
def test_fused_and_soa_springs_are_bit_identical(name, request):
    """The CPU's two faster spring paths, one launch for all iterations (fused) and the
    vectorised flat arrays (soa, the default), give exactly the per-iteration result."""
    sim = request.getfixturevalue(name)
    actions = random_actions(3, 4, 3)

    def run(**flags):
        other = BatchedSimulator(sim.model, type(sim.config)(**{**sim.config.__dict__, **flags}),
                                 sim.action_repeat, workers=1)
        return other.rollout(sim.model.rest_q_np, actions).final_q

    plain = run(fused_springs=False, soa_springs=False)
    fused = run(fused_springs=True, soa_springs=False)
    assert sim.config.soa_springs
    soa = sim.rollout(sim.model.rest_q_np, actions).final_q
    assert np.abs(plain - sim.model.rest_q_np).max() > 0.01  # the actions moved the object
    np.testing.assert_array_equal(fused, plain)
    np.testing.assert_array_equal(soa, plain)


def test_picker_stays_in_its_workspace_box():
    """A held corner driven outward for 10 steps stops at the task's box (SoftGym bounds its
    picker the same way): exactly on the bound along x and y, unbounded z untouched, and
    the NumPy twin does the same."""
    from kp_warp.sim.numpy_ref import NumpyClothSolver
    from kp_warp.tasks import make_task

    task = make_task("cloth_diagonal_fold", dim=8, settle_steps=0, use_cache=False)
    lo, hi = (np.array(b) for b in task.model.picker_bounds)
    a = np.zeros((1, 6, 4))
    a[..., 0] = -0.99  # slot 0 of one candidate: hold particle 0
    a[..., 1], a[..., 2] = -1.0, 1.0  # -x and up at full speed: 6 x 8 x 0.01 m = 0.48 m each
    res = task.simulator(1).rollout(task.start_q, a, candidates=[0], record=True)
    q0 = res.final_q[0, 0]
    assert q0[0] == pytest.approx(lo[0], abs=1e-6) and q0[1] == pytest.approx(hi[1], abs=1e-6)
    assert q0[2] == pytest.approx(task.start_q[0, 2], abs=1e-6)
    assert np.all(res.states[0, :, 0, 0] >= lo[0] - 1e-6)
    # the twin clamps the same way
    ref = NumpyClothSolver(task.model, task.solver)
    q, qd = task.start_q[None].astype(np.float32), np.zeros((1, task.model.particle_count, 3), np.float32)
    for _ in range(6 * 8):
        q, qd = ref.step(q, qd, np.array([0]), np.array([[-0.01, 0.01, 0.0]], np.float32), 0.01)
    np.testing.assert_allclose(q[0, 0], q0, atol=1e-5)


def test_a_rest_shape_that_is_not_flat_gets_a_box_around_it():
    """A rope standing upright (no x-z extent) gets a box from its 3-D extent: every rest
    particle inside it, and its top particle, held still, stays where it is. The box used
    to be built from the x-z extent alone: x = z = 0 and y in [0.0125, 0], which snapped
    the held particle to the floor."""
    from kp_warp.tasks import make_custom_task
    from kp_warp.geometry import PICKER_MARGIN

    n = 21
    rest = np.zeros((n, 3))
    rest[:, 1] = 0.0125 + np.linspace(0.0, 0.5, n)
    task = make_custom_task(rest, rest, horizon=2)
    lo, hi = (np.array(b) for b in task.model.picker_bounds)
    assert np.all(rest >= lo - 1e-12) and np.all(rest <= hi + 1e-12)
    assert np.all(hi - lo > 0) and hi[1] >= rest[:, 1].max() + PICKER_MARGIN * 0.5 - 1e-12
    a = np.zeros((1, 2, 4))
    a[..., 0] = -0.99                      # hold candidate 0, the top particle, and do not move it
    sim = task.simulator(1)
    res = sim.rollout(task.start_q, a, candidates=[n - 1], record=True)
    sim.close()
    np.testing.assert_allclose(res.states[0, :, n - 1], np.repeat(rest[None, n - 1], 3, axis=0), atol=1e-6)


def test_only_cloth_grids_take_the_vectorised_springs(monkeypatch):
    """The flat-array springs run for a cloth grid on the CPU; a rope (1 x n grid) and an
    explicit ``soa_springs=False`` keep the fused kernel, and a rope does not load the
    vectorised module at all (its cold start would pay that compile)."""
    from kp_warp.kernels import springs_soa
    from kp_warp.sim import rollout as rollout_mod
    from kp_warp.sim.solver import uses_soa_springs

    rope, cloth = build_rope(), build_cloth(6, 6)
    assert not uses_soa_springs(rope, rope_solver_config())
    assert uses_soa_springs(cloth, cloth_solver_config())
    assert not uses_soa_springs(cloth, cloth_solver_config(soa_springs=False))
    from kp_warp.kernels import step_fused

    loaded = []
    monkeypatch.setattr(rollout_mod.wp, "load_module", lambda module, device: loaded.append(module))
    rollout_mod.load_kernels("cpu", rope, rope_solver_config())
    # the rope's step is one launch: only that module compiles on a cold start
    assert loaded == [step_fused]
    loaded.clear()
    rollout_mod.load_kernels("cpu", build_cloth(12, 12), cloth_solver_config())
    assert springs_soa in loaded and step_fused not in loaded


@pytest.mark.parametrize("make", [
    lambda: (build_rope(), rope_solver_config()),
    # pinned particles: tethers to three anchors, the held one and two pinned
    lambda: (build_rope(pinned=[0, 40]), rope_solver_config()),
    # a 10 x 10 cloth: shear springs, compliant bend, four contact passes a step
    lambda: (build_cloth(10, 10, bend_compliance=1e-4).bound_picker(0.1, 0.3), cloth_solver_config(tethers=True)),
], ids=["rope", "pinned_rope", "small_cloth"])
def test_fused_step_is_bit_identical_to_the_solver_launches(make):
    """A small grid object's step in one launch (kernels/step_fused.py) gives exactly the
    per-substep launches' positions and velocities, over a rollout long enough for
    contacts, with picks, tethers and (for the cloth) several contact passes a step."""
    from kp_warp.sim.solver import uses_fused_step

    model, config = make()
    assert uses_fused_step(model, config)
    actions = random_actions(6, 8, 5)
    # instance 5 holds the first particle throughout (a pick on every action)
    actions[5, :, 0] = -0.99

    def run(**flags):
        sim = BatchedSimulator(model, type(config)(**{**config.__dict__, **flags}), 2, workers=1)
        try:
            return sim.rollout(model.rest_q_np, actions, record=True)
        finally:
            sim.close()

    fused, plain = run(), run(fused_step=False)
    assert np.abs(plain.final_q - model.rest_q_np).max() > 0.01  # the actions moved the object
    np.testing.assert_array_equal(fused.states, plain.states)
    np.testing.assert_array_equal(fused.final_qd, plain.final_qd)


def test_only_small_grid_objects_take_the_fused_step():
    """The one-launch step is for grid objects within the all-pairs contact size on the
    CPU; a larger cloth and an explicit ``fused_step=False`` keep the solver's launches."""
    from kp_warp.kernels.contact import ALL_PAIRS_MAX
    from kp_warp.sim.solver import uses_fused_step

    assert uses_fused_step(build_rope(), rope_solver_config())
    assert not uses_fused_step(build_rope(), rope_solver_config(fused_step=False))
    assert build_cloth(12, 12).particle_count > ALL_PAIRS_MAX
    assert not uses_fused_step(build_cloth(12, 12), cloth_solver_config())
