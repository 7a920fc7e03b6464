"""Planning on a coarse cloth: the particle maps against a brute-force
nearest search, the settings' checks, and the pipeline end to end on tiny cloths."""

import numpy as np
import pytest

from kp_warp.pipeline import PlannerSpec, check_planning_model, run_pipeline
from kp_warp.planners import CEMConfig
from kp_warp.planners.coarse import CoarseMap, unique_in_order
from kp_warp.sim.model import build_cloth

SIDE = 0.6   # metres


def _rest(dim):
    return build_cloth(dim, dim, spacing=SIDE / (dim - 1)).rest_q_np


def _check_nearest(mapping, points, targets):
    """``mapping[i]`` is a nearest target of point i, by the distance to every target; where
    the nearest is unique by a clear margin it is that one."""
    d = np.linalg.norm(points[:, None, :] - targets[None, :, :], axis=2)
    best = d.min(axis=1)
    np.testing.assert_allclose(d[np.arange(len(points)), mapping], best, rtol=0, atol=1e-12)
    second = np.partition(d, 1, axis=1)[:, 1] if d.shape[1] > 1 else np.full(len(d), np.inf)
    clear = second > best + 1e-9
    assert clear.any()
    np.testing.assert_array_equal(mapping[clear], d.argmin(axis=1)[clear])


@pytest.mark.parametrize("fine, coarse", [(40, 17), (90, 25), (12, 6), (10, 4), (7, 5)])
def test_maps_are_the_nearest_particles_at_rest(fine, coarse):
    qf, qc = _rest(fine), _rest(coarse)
    m = CoarseMap.between(qf, qc)
    assert m.coarse_of_fine.shape == (fine * fine,) and m.fine_of_coarse.shape == (coarse * coarse,)
    _check_nearest(m.coarse_of_fine, qf, qc)
    _check_nearest(m.fine_of_coarse, qc, qf)
    # corners map to corners
    for cf, cc in zip([0, fine - 1, fine * fine - 1], [0, coarse - 1, coarse * coarse - 1]):
        assert m.coarse_of_fine[cf] == cc and m.fine_of_coarse[cc] == cf


def test_key_particles_map_to_their_nearest_coarse_particles_deduped_in_order():
    qf, qc = _rest(40), _rest(17)
    m = CoarseMap.between(qf, qc)
    key = np.array([1599, 0, 1, 39, 41, 1560, 0])       # 0, 1 and 41 share a coarse particle
    near = [int(np.argmin(np.linalg.norm(qc - qf[i], axis=1))) for i in key]
    expect = []
    for c in near:
        if c not in expect:
            expect.append(c)
    np.testing.assert_array_equal(m.coarse_particles(key), expect)
    assert expect == [288, 0, 16, 272]
    np.testing.assert_array_equal(unique_in_order([3, 1, 3, 2, 1]), [3, 1, 2])


def test_coarse_picks_map_back_in_order_and_states_restrict_by_interpolation():
    qf, qc = _rest(90), _rest(25)
    faces = build_cloth(90, 90, spacing=SIDE / 89).faces()
    m = CoarseMap.between(qf, qc, faces)
    picks = np.array([624, 0, 312, 0])
    near = [int(np.argmin(np.linalg.norm(qf - qc[j], axis=1))) for j in picks]
    np.testing.assert_array_equal(m.fine_particles(picks), near)          # slots keep their order
    q = np.random.default_rng(0).normal(size=(2, len(qf), 3))             # any fine state, batched
    r = m.restrict(q)
    assert r.shape == (2, len(qc), 3)
    for j in (0, 1, 300, 624):
        # reference: the weights solved from the rest positions of the three fine particles
        v = m.restrict_vertices[j]
        w = np.linalg.lstsq(np.c_[qf[v][:, [0, 2]], np.ones(3)].T, np.r_[qc[j, [0, 2]], 1.0], rcond=None)[0]
        np.testing.assert_allclose(r[:, j], np.einsum("k,bkd->bd", w, q[:, v]), atol=1e-12)
    # an affine motion of the fine cloth is the same motion of the coarse one
    a = np.array([[0.9, 0.2, 0.0], [-0.1, 1.1, 0.3], [0.05, 0.0, 1.2]])
    np.testing.assert_allclose(m.restrict(qf @ a.T + [0.1, 0.2, -0.3]), qc @ a.T + [0.1, 0.2, -0.3], atol=1e-12)


def _edge_strain(q, dim):
    from kp_warp.sim.fidelity import edge_strain

    return edge_strain(build_cloth(dim, dim, spacing=SIDE / (dim - 1)), q[None])[0]


@pytest.mark.parametrize("coarse", [25, 15, 10])
def test_the_flat_fine_cloth_restricts_to_the_coarse_cloth_at_rest(coarse):
    """Nearest-particle snapping strained the coarse start (-38% to +23% at 40 to
    25); the interpolated restriction of the flat 40 x 40 cloth is the coarse rest shape."""
    qf, qc = _rest(40), _rest(coarse)
    m = CoarseMap.between(qf, qc, build_cloth(40, 40, spacing=SIDE / 39).faces())
    assert np.abs(_edge_strain(m.restrict(qf), coarse)).max() < 0.01
    np.testing.assert_allclose(m.restrict(qf), qc, atol=1e-9)
    snapped = CoarseMap.between(qf, qc)                   # no faces: the old nearest snapping
    assert np.abs(_edge_strain(snapped.restrict(qf), coarse)).max() > 0.05


def test_a_coarse_cloth_of_another_size_is_refused():
    with pytest.raises(ValueError, match="same physical size"):
        CoarseMap.between(build_cloth(12, 12).rest_q_np, build_cloth(6, 6).rest_q_np)


@pytest.mark.parametrize("kwargs, match", [
    (dict(model="medium"), "planner.model"),
    (dict(model="coarse"), "coarse_dim"),
    (dict(model="coarse", coarse_dim=3), "coarse_dim"),
    (dict(model="coarse", coarse_dim=6.0), "coarse_dim"),
    (dict(model="coarse", coarse_dim=True), "coarse_dim"),
    (dict(coarse_dim=6), "planner.model=coarse"),
])
def test_bad_coarse_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlannerSpec("cem_simple", **kwargs)


def test_coarse_needs_a_cem_planner_and_a_cloth_task_it_is_coarser_than():
    from kp_warp.tasks import make_task

    with pytest.raises(ValueError, match="CEM planner"):
        PlannerSpec("scripted", model="coarse", coarse_dim=6)
    spec = PlannerSpec("cem_simple", model="coarse", coarse_dim=6)
    with pytest.raises(ValueError, match="cloth"):
        check_planning_model(spec, "rope", "rope_fold")
    with pytest.raises(ValueError, match="goal file"):
        check_planning_model(spec, "cloth", "custom")
    check_planning_model(spec, "cloth", "cloth_side_fold")            # the size is checked once built
    cloth = make_task("cloth_side_fold", dim=6, settle_steps=5, horizon=3)
    with pytest.raises(ValueError, match="not coarser"):
        run_pipeline(cloth, spec, workers=1)


@pytest.fixture(scope="module")
def side_fold():
    from kp_warp.tasks import make_task

    return make_task("cloth_side_fold", dim=12, settle_steps=5, horizon=3)


def _coarse_spec(mode="open_loop", candidates="key"):
    return PlannerSpec("cem_simple", candidates=candidates, cem=CEMConfig(population=8, elites=2, iterations=2),
                       mode=mode, replan_every=2 if mode == "mpc" else None, model="coarse", coarse_dim=6)


@pytest.mark.parametrize("mode", ["open_loop", "mpc"])
def test_coarse_plan_runs_end_to_end_and_is_executed_on_the_fine_cloth(side_fold, same_size_coarse_task, mode,
                                                                     monkeypatch):
    from conftest import RecordingSimulator, replans

    task = side_fold
    coarse = same_size_coarse_task(task, 6)
    spec = _coarse_spec(mode)
    calls = []
    make_fine, make_coarse = task.simulator, coarse.simulator
    monkeypatch.setattr(task, "simulator", lambda workers=None: RecordingSimulator(make_fine(workers), calls, "fine"))
    monkeypatch.setattr(coarse, "simulator", lambda workers=None: RecordingSimulator(make_coarse(workers), calls, "coarse"))
    r = run_pipeline(task, spec, seed=1, workers=1, coarse_task=coarse)
    cmap = CoarseMap.between(task.rest_q, coarse.rest_q, task.faces)
    sg = r.subgoals[0]
    assert np.isfinite(r.final_cost)
    assert r.states.shape == (task.horizon + 1, 144, 3) and r.actions.shape == (task.horizon, 4)
    # the key particles were extracted on the fine goal; planned over the coarse ones nearest
    coarse_cand = sg.plan.extra["coarse_candidates"]
    np.testing.assert_array_equal(coarse_cand, cmap.coarse_particles(sg.key_particles))
    assert coarse_cand.max() < 36
    # the candidates reported are fine particles: those nearest the coarse candidates
    np.testing.assert_array_equal(sg.candidates, cmap.fine_particles(coarse_cand))
    assert set(r.pick_particles.tolist()) <= set(sg.candidates.tolist()) | {-1}
    metric = task.subgoals[0].make_metric(task.start_q)
    assert r.final_cost == pytest.approx(float(metric(r.states[-1][None])[0]), abs=1e-12)
    # every plan is made on the coarse cloth and every execution on the fine one
    assert {(c.kind, c.sim) for c in calls} == {("plan", "coarse"), ("exec", "fine")}
    sim = make_fine(1)
    if mode == "open_loop":
        # executed on the fine cloth: the fine rollout of the plan's actions over those particles
        ex = sim.rollout(task.start_q, sg.plan.actions[None], sg.candidates, record=True)
        np.testing.assert_array_equal(r.states, ex.states[0])
    else:
        # horizon 3, two actions per replan: replan k plans on the coarse cloth from the fine
        # state reached after 2k actions, restricted to the coarse particles, over the
        # actions left, and those actions are executed on the fine cloth from that state
        assert sg.plan.extra["replans"] == 2
        cuts = replans(calls)
        assert len(cuts) == 2
        for k, (plans, ex) in enumerate(cuts):
            reached = r.states[2 * k]
            np.testing.assert_array_equal(ex.start_q.astype(np.float32), reached)
            assert ex.steps == min(2, 3 - 2 * k) and len(plans) >= 2
            for p in plans:
                np.testing.assert_allclose(p.start_q, cmap.restrict(reached.astype(np.float64)), rtol=0, atol=1e-6)
                assert p.steps == 3 - 2 * k
        first = sim.rollout(task.start_q, sg.plan.actions[None, :2], sg.candidates, record=True)
        rest = sim.rollout(r.states[2], sg.plan.actions[None, 2:], sg.candidates, record=True,
                           start_qd=first.final_qd[0])   # the state passed on has its velocities
        np.testing.assert_array_equal(r.states, np.concatenate([first.states[0], rest.states[0, 1:]]))
    sim.close()


def test_coarse_all_candidates_are_every_coarse_particle(side_fold, same_size_coarse_task):
    coarse = same_size_coarse_task(side_fold, 6)
    r = run_pipeline(side_fold, _coarse_spec(candidates="all"), seed=0, workers=1, coarse_task=coarse)
    np.testing.assert_array_equal(r.subgoals[0].plan.extra["coarse_candidates"], np.arange(36))
    assert len(r.subgoals[0].candidates) == 36 and np.isfinite(r.final_cost)


def test_a_coarse_task_that_is_not_the_task_is_refused(side_fold, same_size_coarse_task):
    from kp_warp.tasks import make_task

    other = make_task("cloth_diagonal_fold", dim=6, settle_steps=5, horizon=3)
    with pytest.raises(ValueError, match="coarse task must be cloth_side_fold"):
        run_pipeline(side_fold, _coarse_spec(), workers=1, coarse_task=other)
    with pytest.raises(ValueError, match="coarse task must be"):
        run_pipeline(side_fold, _coarse_spec(), workers=1, coarse_task=same_size_coarse_task(side_fold, 5))


def test_the_coarse_task_keeps_the_tasks_overrides():
    """make_coarse_task once dropped the task's solver overrides and settle steps (a
    fine task with friction 0.3 and damping 1.0 planned on a coarse one with 0.75 and 4.0)."""
    from kp_warp.pipeline import make_coarse_task
    from kp_warp.tasks import make_task

    overrides = {"friction": 0.3, "damping": 1.0}
    task = make_task("cloth_side_fold", dim=12, settle_steps=7, horizon=3, solver=overrides)
    coarse = make_coarse_task(task, 6)
    assert (coarse.solver.friction, coarse.solver.damping) == (0.3, 1.0)
    # everything else is the 6 x 6 cloth's own at the same physical size, settled the same way
    ref = make_task("cloth_side_fold", dim=6, settle_steps=7, horizon=3, solver=overrides, side=task.object_size_m)
    assert coarse.solver == ref.solver and coarse.model.grid_shape == (6, 6)
    np.testing.assert_array_equal(coarse.subgoals[0].goal_q, ref.subgoals[0].goal_q)
    assert coarse.object_size_m == pytest.approx(task.object_size_m)
    # explicit arguments go on top of the task's
    assert make_coarse_task(task, 6, solver={"friction": 0.5}).solver.damping == 1.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(fine_iterations=1), "needs planner.model=coarse"),
    (dict(model="coarse", coarse_dim=6, fine_iterations=-1), "fine_iterations"),
    (dict(model="coarse", coarse_dim=6, fine_iterations=1.5), "fine_iterations"),
    (dict(model="coarse", coarse_dim=6, fine_iterations=True), "fine_iterations"),
])
def test_bad_fine_iterations_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlannerSpec("cem_simple", **kwargs)


def test_fine_iterations_refine_the_coarse_plan_on_the_fine_cloth(side_fold, same_size_coarse_task, monkeypatch):
    """``fine_iterations=1``: after the coarse plan, one CEM iteration on the task's own
    cloth, from that plan. Its cost is the fine cloth's and at most what the coarse plan
    (the same one, found without refinement) costs there; its history and rollouts are the
    coarse plan's followed by the refinement's; and the fine cloth is planned on."""
    from dataclasses import replace

    from conftest import RecordingSimulator

    task = side_fold
    coarse = same_size_coarse_task(task, 6)
    base = _coarse_spec()
    plain = run_pipeline(task, base, seed=2, workers=1, coarse_task=coarse).subgoals[0]
    calls = []
    make_fine, make_coarse = task.simulator, coarse.simulator
    monkeypatch.setattr(task, "simulator", lambda workers=None: RecordingSimulator(make_fine(workers), calls, "fine"))
    monkeypatch.setattr(coarse, "simulator", lambda workers=None: RecordingSimulator(make_coarse(workers), calls, "coarse"))
    r = run_pipeline(task, replace(base, fine_iterations=1), seed=2, workers=1, coarse_task=coarse)
    sg = r.subgoals[0]
    assert {(c.kind, c.sim) for c in calls} == {("plan", "coarse"), ("plan", "fine"), ("exec", "fine")}
    np.testing.assert_array_equal(sg.candidates, plain.candidates)
    assert sg.plan.cost_history[:2] == plain.plan.cost_history and len(sg.plan.cost_history) == 3
    assert sg.plan.rollouts == plain.plan.rollouts + 8 and len(sg.plan.iteration_seconds) == 3
    assert sg.plan.extra["coarse_cost"] == pytest.approx(plain.plan.cost, abs=0)
    sim = make_fine(1)
    metric = task.subgoals[0].make_metric(task.start_q)
    on_fine = float(metric(sim.rollout(task.start_q, plain.plan.actions[None], plain.candidates).final_q)[0])
    sim.close()
    assert sg.plan.cost <= on_fine + 1e-9            # the coarse plan is the refinement's first sample
    assert r.final_cost == pytest.approx(sg.plan.cost, abs=1e-6)   # executed on the model it was refined on
