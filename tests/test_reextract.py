"""Key particles re-extracted from the reached state at each MPC replan:
the candidate set grows, the carried mean keeps its picks, and the executed actions replay."""

import numpy as np
import pytest

from kp_warp.pipeline import PlannerSpec, Scene, grow_candidates, plan_and_execute, repick
from kp_warp.planners import CEMConfig
from kp_warp.sim.actions import decode_actions


def test_grow_candidates_keeps_the_order_and_appends_new_particles():
    np.testing.assert_array_equal(grow_candidates([7, 2, 9], [9, 4, 2, 11]), [7, 2, 9, 4, 11])
    np.testing.assert_array_equal(grow_candidates([7, 2], [2, 7]), [7, 2])


def test_repick_selects_the_same_particles_from_the_grown_set():
    rng = np.random.default_rng(0)
    old, new = np.array([5, 0, 30]), np.array([5, 0, 30, 12, 40])
    acts = rng.uniform(-1, 1, (4, 6, 4))
    pick_old, delta_old = decode_actions(acts, old, 41)
    moved = repick(acts, old, new)
    pick_new, delta_new = decode_actions(moved, new, 41)
    np.testing.assert_array_equal(pick_new, pick_old)       # -1 (none) stays none
    np.testing.assert_array_equal(delta_new, delta_old)
    assert (pick_old == -1).any() and (pick_old >= 0).any()
    with pytest.raises(ValueError, match="not among the new candidates"):
        repick(acts, old, np.array([5, 0]))


def test_reextract_settings_are_checked():
    cem = CEMConfig(population=4, elites=2, iterations=1)
    with pytest.raises(ValueError, match="reextract"):
        PlannerSpec("cem_simple", cem=cem, reextract=True)                      # open loop
    with pytest.raises(ValueError, match="reextract"):
        PlannerSpec("cem_original", candidates="all", cem=cem, mode="mpc", replan_every=2, reextract=True)
    with pytest.raises(ValueError, match="true or false"):
        PlannerSpec("cem_simple", cem=cem, mode="mpc", replan_every=2, reextract="yes")


def test_mpc_with_reextraction_grows_the_candidates_and_replays():
    """Three replans of two actions on the rope fold; each replan adds the reached state's
    own key particles. The executed trajectory is the rollout of the result's actions over
    its (last) candidates, and the first plan sees the goal's key particles only."""
    from kp_warp.simplify import reduce_action_space
    from kp_warp.tasks import make_task

    task = make_task("rope_fold", settle_steps=5, horizon=6)
    spec = PlannerSpec("cem_simple", cem=CEMConfig(population=8, elites=2, iterations=2, sampler="icem"),
                       mode="mpc", replan_every=2, reextract=True)
    sg = task.subgoals[0]
    goal_keys = np.asarray(reduce_action_space(task.rest_q, sg.goal_q, task.faces, seed=0).key_particles)
    sim = task.simulator(1)
    scene = Scene(sim, goal_keys, sg.make_metric(task.start_q))
    seen = []

    def reextract(q):
        keys = np.asarray(reduce_action_space(task.rest_q, q, task.faces, seed=0).key_particles)
        seen.append(keys)
        return keys

    plan, ex = plan_and_execute(scene, scene, task.start_q, 6, spec, 0, reextract=reextract)
    per_plan = plan.extra["candidates_per_plan"]
    assert len(per_plan) == 3 and len(seen) == 2
    np.testing.assert_array_equal(per_plan[0], goal_keys)
    for before, after, found in zip(per_plan, per_plan[1:], seen):
        np.testing.assert_array_equal(after[:len(before)], before)          # grows, keeps the order
        assert set(found) <= set(after)
    np.testing.assert_array_equal(plan.candidates, per_plan[-1])
    # the rope reached has key particles of its own that the goal lacks
    assert len(per_plan[-1]) > len(goal_keys)
    whole = sim.rollout(task.start_q, plan.actions[None], plan.candidates, record=True)
    np.testing.assert_array_equal(ex.states[0], whole.states[0])
    np.testing.assert_array_equal(whole.pick[0], ex.pick[0])
    sim.close()
