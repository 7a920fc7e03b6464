"""Execution on a mismatched model: the scaled Model against the builders
given the scaled parameters, its views against each other, physics that the scales should
change, and the pipeline: bit for bit without a mismatch, executed on the other model with
one, MPC replanning from the state reached there."""

import numpy as np
import pytest

from kp_warp.sim.mismatch import Mismatch, execution_model, perturbed_model, scale_springs
from kp_warp.sim.model import build_cloth, build_rope
from kp_warp.sim.rollout import BatchedSimulator
from kp_warp.sim.solver import cloth_solver_config

VIEWS = ("spring_stiffness", "spring_compliance", "adj_stiffness", "adj_compliance", "inv_mass")


def _np(a):
    return a if isinstance(a, np.ndarray) else a.numpy()


def assert_same_model(a, b):
    for name in VIEWS + ("inv_mass_np", "spring_rest_length", "adj_offset", "adj_spring", "rest_q"):
        np.testing.assert_array_equal(_np(getattr(a, name)), _np(getattr(b, name)), err_msg=name)
    assert a.grid_springs == b.grid_springs


def assert_views_agree(m):
    """The grid record, the per-spring arrays and their CSR copies hold the same values."""
    k, a = m.spring_stiffness.numpy(), m.spring_compliance.numpy()
    np.testing.assert_array_equal(m.adj_stiffness.numpy(), k[m.adj_spring.numpy()])
    np.testing.assert_array_equal(m.adj_compliance.numpy(), a[m.adj_spring.numpy()])
    g = m.grid_springs
    for t in (0, 1, 2):
        sel = m.spring_kind == t
        if sel.any():
            np.testing.assert_array_equal(k[sel], np.float32(g.stiffness[t]))
            np.testing.assert_array_equal(a[sel], np.float32(g.compliance[t]))
    np.testing.assert_array_equal(m.inv_mass.numpy(), m.inv_mass_np)


def test_scaled_cloth_is_the_cloth_built_with_the_scaled_parameters():
    base = build_cloth(6, 5, bend_compliance=1e-4, inv_mass=1.0)
    m = perturbed_model(base, stretch_scale=0.7, bend_scale=0.7, mass_scale=1.3)
    # stretch and shear are position based (compliance 0): k x 0.7; bend is compliant: alpha / 0.7
    ref = build_cloth(6, 5, stretch=0.8 * 0.7, shear=0.9 * 0.7, bend=1.0, bend_compliance=1e-4 / 0.7,
                      inv_mass=1 / 1.3)
    assert_same_model(m, ref)
    assert_views_agree(m)
    # the planning model is untouched
    assert_same_model(base, build_cloth(6, 5, bend_compliance=1e-4, inv_mass=1.0))


def test_stiffening_saturates_at_a_full_projection_and_pinned_particles_stay_pinned():
    base = build_cloth(5, 5, bend_compliance=1e-4, inv_mass=1.0, pinned=[0, 4])
    m = perturbed_model(base, stretch_scale=1.5, bend_scale=2.0, mass_scale=0.5)
    assert m.grid_springs.stiffness == (1.0, 1.0, 1.0)            # 0.8 x 1.5 and 0.9 x 1.5 clip to 1
    assert m.grid_springs.compliance[2] == pytest.approx(0.5e-4)
    assert_views_agree(m)
    inv = m.inv_mass_np
    assert inv[0] == 0 and inv[4] == 0 and np.all(inv[1:4] == 2.0)
    np.testing.assert_array_equal(m.tether_anchors.numpy(), [0, 4])


def test_scaled_rope_is_the_rope_built_with_the_scaled_parameters():
    base = build_rope(9, stretch=0.95, bend=0.95, mass=0.8)
    m = perturbed_model(base, stretch_scale=0.7, bend_scale=0.5, mass_scale=1.3)
    # the rope's bend springs are position based too (no compliance): k x 0.5
    ref = build_rope(9, stretch=0.95 * 0.7, bend=0.95 * 0.5, mass=0.8 * 1.3)
    for name in ("spring_stiffness", "spring_compliance", "adj_stiffness", "adj_compliance"):
        np.testing.assert_array_equal(_np(getattr(m, name)), _np(getattr(ref, name)), err_msg=name)
    np.testing.assert_allclose(m.inv_mass_np, ref.inv_mass_np, rtol=1e-7)
    assert m.grid_springs == ref.grid_springs
    assert_views_agree(m)


def test_scale_springs_rule_elementwise():
    k, a = scale_springs([0.8, 1.0, 0.5], [0.0, 1e-4, 0.0], [2.0, 4.0, 0.5])
    np.testing.assert_allclose(k, [1.0, 1.0, 0.25])
    np.testing.assert_allclose(a, [0.0, 0.25e-4, 0.0])


def test_no_mismatch_is_the_planning_model_itself():
    model, solver = build_cloth(4, 4), cloth_solver_config()
    mm = Mismatch()
    assert not mm.active
    assert mm.factors() == {"stretch": 1.0, "bend": 1.0, "mass": 1.0, "friction": 1.0}
    m2, s2 = execution_model(model, solver, mm)
    assert m2 is model and s2 is solver
    # scales of 1 rebuild every view bit for bit
    assert_same_model(perturbed_model(model), model)


def test_solver_overrides_and_the_seeded_perturbation():
    model, solver = build_cloth(4, 4), cloth_solver_config()
    m2, s2 = execution_model(model, solver, Mismatch(solver={"friction": 0.5, "substeps": 8}, stretch_scale=0.7))
    assert s2.friction == 0.5 and s2.substeps == 8 and s2.damping == solver.damping
    assert solver.friction == 0.75                                # planning settings untouched
    assert m2.grid_springs.stiffness[0] == pytest.approx(0.56)

    mm = Mismatch(solver={"friction": 0.5}, perturb=0.2, perturb_seed=4)
    z = np.random.default_rng(4).normal(0.0, 0.2, 4)              # stretch, bend, mass, friction
    f = mm.factors()
    np.testing.assert_allclose([f["stretch"], f["bend"], f["mass"], f["friction"]], np.exp(z))
    assert mm.factors() == f and Mismatch(perturb=0.2, perturb_seed=5).factors() != f
    m3, s3 = execution_model(model, solver, mm)
    assert s3.friction == pytest.approx(0.5 * f["friction"])
    np.testing.assert_allclose(m3.inv_mass_np, 1.0 / f["mass"], rtol=1e-6)
    assert mm.record()["active"] and mm.record()["factors"] == f


@pytest.mark.parametrize("kwargs, match", [
    (dict(solver={"fricton": 0.5}), "fricton"),
    (dict(stretch_scale=0.0), "stretch_scale"),
    (dict(mass_scale=-1.0), "mass_scale"),
    (dict(bend_scale=float("nan")), "bend_scale"),
    (dict(perturb=-0.1), "perturb"),
    (dict(perturb_seed=-1), "perturb_seed"),
])
def test_bad_mismatch_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Mismatch(**kwargs)


def _corner_lift(model, solver):
    """Hold corner 0 and carry it up and sideways for 6 actions; edge strain at the end."""
    sim = BatchedSimulator(model, solver, action_repeat=8, workers=1)
    a = np.zeros((1, 6, 4))
    a[..., 0] = -1.0                  # slot 0 of the candidates: particle 0
    a[..., 1], a[..., 2] = -1.0, 1.0
    res = sim.rollout(model.rest_q_np, a, candidates=[0])
    sim.close()
    q = res.final_q[0]
    s = model.spring_indices[model.spring_kind == 0]
    rest = model.spring_rest_length.numpy()[model.spring_kind == 0]
    return float(np.mean(np.linalg.norm(q[s[:, 0]] - q[s[:, 1]], axis=1) / rest - 1.0))


def test_softer_stretch_springs_stretch_more_under_the_same_pull():
    model = build_cloth(10, 10, bend_compliance=1e-4, inv_mass=1.0)
    solver = cloth_solver_config()
    nominal = _corner_lift(model, solver)
    soft = _corner_lift(*execution_model(model, solver, Mismatch(stretch_scale=0.3)))
    assert soft > 1.5 * nominal > 0


def test_a_uniform_mass_scale_acts_only_through_compliant_springs():
    """With a kinematic picker, a position-based solve sees only mass ratios: scaling every
    mass leaves the rope (no compliant springs) where it was, to rounding; the cloth's
    compliant bend springs do feel it."""
    from kp_warp.sim.solver import rope_solver_config

    def carry(model, solver, repeat):
        sim = BatchedSimulator(model, solver, repeat, workers=1)
        a = np.zeros((1, 6, 4))
        a[..., 0], a[..., 1], a[..., 2] = -1.0, 0.5, 1.0
        q = sim.rollout(model.rest_q_np, a, candidates=[0]).final_q[0]
        sim.close()
        return q

    rope, cloth = build_rope(41, stretch=0.95, bend=0.95, mass=0.8), build_cloth(10, 10, bend_compliance=1e-4)
    for model, solver, repeat, moved in ((rope, rope_solver_config(), 2, False),
                                         (cloth, cloth_solver_config(), 8, True)):
        d = np.abs(carry(model, solver, repeat) - carry(perturbed_model(model, mass_scale=1.3), solver, repeat)).max()
        assert (d > 1e-4) if moved else (d < 1e-6), (model.kind, d)


# ---- the pipeline -------------------------------------------------------------------


@pytest.fixture(scope="module")
def rope_task():
    from kp_warp.tasks import make_task

    return make_task("rope_fold", settle_steps=5, horizon=6)


MISMATCH = Mismatch(solver={"friction": 0.5}, stretch_scale=0.7, bend_scale=0.7, mass_scale=1.3)


def _spec(replan_every=None):
    from kp_warp.pipeline import PlannerSpec
    from kp_warp.planners import CEMConfig

    return PlannerSpec("cem_simple", cem=CEMConfig(population=8, elites=2, iterations=2),
                       mode="open_loop" if replan_every is None else "mpc", replan_every=replan_every)


def _exec_sim(task, mismatch):
    model, solver = execution_model(task.model, task.solver, mismatch)
    return BatchedSimulator(model, solver, task.action_repeat, workers=1)


@pytest.mark.parametrize("replan_every", [None, 2])
def test_no_mismatch_runs_bit_for_bit_as_before(rope_task, replan_every):
    from kp_warp.pipeline import run_pipeline

    a = run_pipeline(rope_task, _spec(replan_every), seed=3, workers=1)
    sim = _exec_sim(rope_task, Mismatch())
    b = run_pipeline(rope_task, _spec(replan_every), seed=3, workers=1, exec_sim=sim)
    sim.close()
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.final_cost == b.final_cost
    if replan_every is None:
        # and as the pipeline did before there was an execution model: plan, then roll the
        # plan out on the same simulator
        from kp_warp.planners import cem_plan

        sim = rope_task.simulator(1)
        sg = rope_task.subgoals[0]
        metric = sg.make_metric(rope_task.start_q)
        plan = cem_plan(sim, rope_task.start_q, a.subgoals[0].key_particles, metric, rope_task.horizon,
                        _spec().cem, seed=3)
        ex = sim.rollout(rope_task.start_q, plan.actions[None], plan.candidates, record=True)
        sim.close()
        np.testing.assert_array_equal(a.states, ex.states[0])
        assert a.final_cost == float(metric(ex.final_q)[0])


def test_open_loop_plan_is_executed_on_the_mismatched_model(rope_task):
    from kp_warp.pipeline import run_pipeline

    nominal = run_pipeline(rope_task, _spec(), seed=3, workers=1)
    sim = _exec_sim(rope_task, MISMATCH)
    r = run_pipeline(rope_task, _spec(), seed=3, workers=1, exec_sim=sim)
    # planning saw the nominal model: the same plan
    np.testing.assert_array_equal(r.actions, nominal.actions)
    assert r.subgoals[0].plan.cost == nominal.subgoals[0].plan.cost
    # what was executed and scored is the rollout on the mismatched model
    ref = sim.rollout(rope_task.start_q, r.subgoals[0].plan.actions[None], r.subgoals[0].candidates, record=True)
    sim.close()
    np.testing.assert_array_equal(r.states, ref.states[0])
    assert not np.array_equal(r.states, nominal.states)
    metric = rope_task.subgoals[0].make_metric(rope_task.start_q)
    assert r.final_cost == float(metric(ref.final_q)[0]) != nominal.final_cost


class RecordingSim:
    """A simulator that notes the start state of every rollout it is asked for."""

    def __init__(self, sim):
        self.sim, self.starts = sim, []

    def __getattr__(self, name):
        return getattr(self.sim, name)

    def rollout(self, start_q, *args, **kwargs):
        self.starts.append(np.array(start_q))
        return self.sim.rollout(start_q, *args, **kwargs)


def test_mpc_replans_from_the_state_reached_on_the_execution_model(rope_task):
    from kp_warp.pipeline import Scene, plan_and_execute

    task, spec = rope_task, _spec(2)
    sg = task.subgoals[0]
    metric, cand = sg.make_metric(task.start_q), np.array([0, 20, 40])
    plan_sim, ex_sim = RecordingSim(task.simulator(1)), _exec_sim(task, MISMATCH)
    plan, ex = plan_and_execute(Scene(plan_sim, cand, metric), Scene(ex_sim, cand, metric), task.start_q,
                                task.horizon, spec, 0)
    # each chunk of two actions ran on the mismatched model from where the last one ended,
    # its velocities included
    qd = None
    for r in range(3):
        chunk = ex_sim.rollout(ex.states[0, 2 * r], plan.actions[None, 2 * r:2 * r + 2], cand, record=True,
                               start_qd=qd)
        np.testing.assert_array_equal(chunk.states[0], ex.states[0, 2 * r:2 * r + 3])
        qd = chunk.final_qd[0]
    # and every replan's CEM started from the state reached there (3 replans x 2 iterations)
    starts = [s for s in plan_sim.starts]
    assert len(starts) == 6
    for r in range(3):
        np.testing.assert_array_equal(starts[2 * r].astype(np.float32), ex.states[0, 2 * r])
    nominal_chunk = plan_sim.sim.rollout(task.start_q, plan.actions[None, :2], cand)
    assert not np.array_equal(nominal_chunk.final_q[0], ex.states[0, 2])
    assert plan.cost == pytest.approx(float(metric(ex.final_q)[0]))
    plan_sim.close()
    ex_sim.close()


def test_each_mpc_replan_refines_from_its_own_start(rope_task):
    """cem_grad in MPC: the refiner of replan r starts from the state executed after r K
    actions, with its velocities (it used to keep the subgoal's first start)."""
    from kp_warp.pipeline import Scene, plan_and_execute

    task, spec = rope_task, _spec(2)
    metric, cand = task.subgoals[0].make_metric(task.start_q), np.array([0, 20, 40])
    starts = []

    def make_refine(q, start_qd):
        starts.append((np.array(q), None if start_qd is None else np.array(start_qd)))

        def refine(elites, costs):
            return elites, costs, 0
        refine.history = [len(starts)]
        return refine

    scene = Scene(task.simulator(1), cand, metric)
    plan, ex = plan_and_execute(scene, scene, task.start_q, task.horizon, spec, 0, make_refine=make_refine)
    assert len(starts) == 3
    for r, (q, qd) in enumerate(starts):
        np.testing.assert_array_equal(q.astype(np.float32), ex.states[0, 2 * r])
        assert (qd is None) == (r == 0)
    assert np.abs(starts[1][1]).max() > 0                    # the rope is moving at the first replan
    assert plan.extra["refine_history"] == [1, 2, 3]         # one refiner per replan, all kept
    scene.sim.close()
