"""The executed state carries its velocities: a rollout split into
chunks, each started from the last one's positions and velocities, is the same rollout
run whole; so are MPC's chunks and a run's subgoals."""

import numpy as np
import pytest

from kp_warp.sim.actions import encode_pick, over_all_particles


def _held_corner_actions(n_actions, slot_count, rng):
    """One corner held throughout (slot 0), lifted and carried with some jitter."""
    acts = np.zeros((1, n_actions, 4))
    acts[..., 0] = encode_pick(0, slot_count)
    acts[..., 1:] = np.array([0.8, 0.6, 0.3]) + 0.2 * rng.standard_normal((n_actions, 3))
    return np.clip(acts, -1, 1)


def test_chunked_cloth_rollout_equals_the_whole_one():
    """A 12 x 12 side-fold cloth, one corner held for 6 actions, split into 2-action chunks.
    Started from rest in every chunk instead, it ends millimetres away (the old defect)."""
    from kp_warp.tasks import make_task

    task = make_task("cloth_side_fold", dim=12, settle_steps=5)
    sim = task.simulator(1)
    cand = np.array([0])
    acts = _held_corner_actions(6, 1, np.random.default_rng(0))
    whole = sim.rollout(task.start_q, acts, cand, record=True)
    q, qd, q_rest = task.start_q, None, task.start_q
    for c in range(3):
        part = sim.rollout(q, acts[:, 2 * c:2 * c + 2], cand, record=True, start_qd=qd)
        np.testing.assert_array_equal(part.states[0], whole.states[0, 2 * c:2 * c + 3])
        q, qd = part.final_q[0], part.final_qd[0]
        q_rest = sim.rollout(q_rest, acts[:, 2 * c:2 * c + 2], cand).final_q[0]
    np.testing.assert_array_equal(qd, whole.final_qd[0])
    # the reference can disagree: dropping the velocities moves the cloth by millimetres
    assert np.abs(q_rest - whole.final_q[0]).max() > 1e-3
    sim.close()


def test_mpc_chunks_execute_as_one_rollout():
    """The executed MPC trajectory (three replans of two actions) is the rollout of its
    six executed actions in one go."""
    from kp_warp.pipeline import PlannerSpec, Scene, plan_and_execute
    from kp_warp.planners import CEMConfig
    from kp_warp.tasks import make_task

    task = make_task("rope_fold", settle_steps=5, horizon=6)
    spec = PlannerSpec("cem_simple", cem=CEMConfig(population=8, elites=2, iterations=2, sampler="icem"),
                       mode="mpc", replan_every=2)
    sg, cand = task.subgoals[0], np.array([0, 20, 40])
    sim = task.simulator(1)
    scene = Scene(sim, cand, sg.make_metric(task.start_q))
    plan, ex = plan_and_execute(scene, scene, task.start_q, 6, spec, 0)
    whole = sim.rollout(task.start_q, plan.actions[None], cand, record=True)
    np.testing.assert_array_equal(ex.states[0], whole.states[0])
    np.testing.assert_array_equal(ex.final_qd[0], whole.final_qd[0])
    assert plan.extra["replans"] == 3
    sim.close()


def test_subgoals_start_from_the_executed_state_with_its_velocities():
    """Two subgoals (the reflective fold): the run's states are those of all its executed
    actions rolled out in one go, the picks re-encoded over all particles."""
    from kp_warp.pipeline import PlannerSpec, run_pipeline
    from kp_warp.tasks import make_task

    task = make_task("cloth_reflective_fold", dim=12, settle_steps=5, horizon=4)
    r = run_pipeline(task, PlannerSpec("scripted"), seed=0, workers=1)
    assert len(r.subgoals) == 2
    acts = over_all_particles(r.actions, r.pick_particles, task.model.particle_count)
    sim = task.simulator(1)
    whole = sim.rollout(task.start_q, acts[None], None, record=True)
    np.testing.assert_allclose(r.states, whole.states[0], atol=1e-6)
    sim.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_start_velocities_are_refused(bad):
    from kp_warp.tasks import make_task

    task = make_task("rope_fold", settle_steps=5, horizon=2)
    sim = task.simulator(1)
    qd = np.zeros((2,) + task.start_q.shape)
    qd[1, 3, 0] = bad
    with pytest.raises(ValueError, match="start_qd"):
        sim.rollout(np.broadcast_to(task.start_q, qd.shape), np.zeros((2, 1, 4)), None, start_qd=qd)
    sim.close()
