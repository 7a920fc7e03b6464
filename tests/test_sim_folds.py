"""Folded goals hold under the recommended cloth settings: a settled fold stays folded.

The reflective and underneath goals are three-layer z-folds; the simulator must keep
them (contacts with friction), or no planner could reach them. The reference is the
index-copy goal itself: after settling, every moved particle must still lie on its
partner (fold distance near the stacked layer gap, far below the flat cloth's).
"""

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.model import build_cloth
from kp_warp.sim.solver import cloth_solver_config
from kp_warp.tasks import goals as G
from kp_warp.tasks.metrics import FoldDistance
from kp_warp.tasks.tasks import settle, stack_layers

wp.config.quiet = True


@pytest.mark.parametrize("name", ["side", "diagonal", "reflective", "underneath"])
# below 40 x 40 the settled tuck does not hold (30 x 30: its pairs read 0.062 m against the
# bound below)
# (dim, size): at the paper's spacing, and the presets' 40 x 40 at the task's paper size
# (0.556 m diagonal, 0.619 m the others)
@pytest.mark.parametrize("dim,size", [(40, "spacing"), (60, "spacing"), (40, "paper"),
                                      pytest.param(100, "spacing", marks=pytest.mark.slow)])
def test_settled_fold_stays_folded(name, dim, size):
    spacing = 0.00625 if size == "spacing" else (G.CLOTH_DIMS[name] - 1) * 0.00625 / (dim - 1)
    fg = G.CLOTH_GOALS[name](dim, spacing)
    model = build_cloth(dim, dim, spacing)
    cfg = cloth_solver_config(spacing)
    q = settle(model, cfg, stack_layers(fg.goal_q, fg.layer_offset, cfg.collision_distance), 100)
    # the pair distances alone (no order terms): that every layer lies on its partner;
    # the order is checked below
    metric = FoldDistance(fg.pairs, fg.fixed, model.rest_q_np[fg.fixed], order_weight=0.0)
    flat = metric(model.rest_q_np[None])[0]
    folded = metric(q[None])[0]
    assert np.all(np.isfinite(q)) and q[:, 1].min() >= 0.0
    # two-layer folds: within about a layer gap (10 mm) of their partners. Z-folds: two pair
    # terms, each a gap plus the 1-2 cm by which the creases shift a tucked layer off its
    # index partner (measured underneath: 0.045 / 0.040 / 0.028 m at 40 / 60 / 100); an
    # opened fold reads the flat cloth's 0.19-0.31 m
    bound = 0.05 if name in ("reflective", "underneath") else 0.012
    assert folded < bound, (folded, flat)
    assert folded < 0.5 * flat
    # the moved layer stays above what it was folded onto
    moved, target = fg.pairs[-1]
    assert np.mean(q[moved, 1] >= q[target, 1]) > 0.8


def test_scripted_side_fold_leaves_the_fixed_half_in_place():
    """Carrying the free half over must not drag the fixed half (tethers to the held
    particle did: 0.30 m final cost on 30 x 30). A regression guard on the cloth settings.

    60 x 60 (0.37 m): on a napkin at the paper's spacing the 1 m/s picker drags the whole
    light cloth along (mean drift 0.14 m at 24 x 24, 0.045 m at 40 x 40, 0.016 m here)."""
    from kp_warp.planners.scripted import scripted_actions
    from kp_warp.sim.rollout import BatchedSimulator

    dim = 60
    fg = G.cloth_side_fold_goal(dim)
    model = build_cloth(dim, dim)
    key = np.array([0, dim - 1, dim * (dim - 1), dim * dim - 1, dim // 2 - 1, dim * (dim - 1) + dim // 2 - 1])
    acts = scripted_actions(model.rest_q_np, fg.goal_q, key, horizon=15, action_repeat=8)
    res = BatchedSimulator(model, cloth_solver_config(), action_repeat=8, workers=1).rollout(
        model.rest_q_np, acts[None], key)
    q = res.final_q[0]
    drift = np.linalg.norm(q[fg.fixed] - model.rest_q_np[fg.fixed], axis=1).mean()
    assert drift < 0.02, drift
