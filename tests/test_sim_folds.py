"""Folded goals hold under the recommended cloth settings: a settled fold stays folded.

The reflective and underneath goals are three-layer z-folds; the simulator must keep
them (contacts with friction), or no planner could reach them. The reference is the
index-copy goal itself: after settling, every moved particle must still lie on its
partner (fold distance near the stacked layer gap, far below the flat cloth's).
"""

import functools

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.model import build_cloth
from kp_warp.sim.solver import cloth_solver_config
from kp_warp.tasks import goals as G
from kp_warp.tasks.metrics import FoldDistance, layer_order_fraction
from kp_warp.tasks.tasks import settle, stack_layers

wp.config.quiet = True
pytestmark = pytest.mark.xdist_group("sim_folds")  # one worker: settled_goal settles each grid once

GRIDS = [(40, "spacing"), (60, "spacing"), (40, "paper"),
         pytest.param(0, "spacing", marks=pytest.mark.slow)]
"""(dim, size): at the paper's 6.25 mm spacing; the presets' 40 x 40 at the task's paper size
(0.556 m diagonal, 0.619 m the others); dim 0: the task's own paper grid (90 x 90 diagonal,
100 x 100 the others), the paper preset's."""

LAYER_ORDER_MISSED = {
    # (goal, dim, size): the measured fraction of the worst pair (tucked b over a), against 0.95
    ("underneath", 40, "spacing"): 0.843,
    ("underneath", 60, "spacing"): 0.828,
    ("diagonal", 12, "paper"): 0.742,
}
"""Grids whose settled goals miss the layer-order criterion: small napkins at the paper's
spacing (0.24 m, 0.37 m; no preset uses them) and the tiny preset's 12 x 12 smoke-test cloth."""


@functools.lru_cache(maxsize=None)
def settled_goal(name: str, dim: int, size: str):
    """The goal ``name`` on a dim x dim cloth (dim 0: the task's paper grid), settled as
    ``make_task`` settles it: layers stacked at the contact distance of that spacing, 100 steps.

    Returns:
        the FoldGoal, the model, its contact distance (metres), the settled (N, 3) positions.
    """
    dim = dim or G.CLOTH_DIMS[name]
    spacing = 0.00625 if size == "spacing" else (G.CLOTH_DIMS[name] - 1) * 0.00625 / (dim - 1)
    fg = G.CLOTH_GOALS[name](dim, spacing)
    model = build_cloth(dim, dim, spacing)
    cfg = cloth_solver_config(spacing)
    q = settle(model, cfg, stack_layers(fg.goal_q, fg.layer_offset, cfg.collision_distance), 100)
    return fg, model, cfg.collision_distance, q


@pytest.mark.parametrize("name", ["side", "diagonal", "reflective", "underneath"])
# below 40 x 40 the settled tuck does not hold (30 x 30: its pairs read 0.062 m against the
# bound below)
@pytest.mark.parametrize("dim,size", GRIDS)
def test_settled_fold_stays_folded(name, dim, size):
    fg, model, distance, q = settled_goal(name, dim, size)
    # the pair distances alone (no order terms): that every layer lies on its partner;
    # the order is checked by test_settled_fold_layers_stay_apart
    metric = FoldDistance(fg.pairs, fg.fixed, model.rest_q_np[fg.fixed], order_weight=0.0)
    flat = metric(model.rest_q_np[None])[0]
    folded = metric(q[None])[0]
    assert np.all(np.isfinite(q)) and q[:, 1].min() >= 0.0
    # two-layer folds: within about a layer gap of their partners, 1.5 contact distances
    # (12 mm at 8 mm; measured 8-8.3 mm at 6.25 mm spacing, 13.1 / 14.5 mm side / diagonal at
    # 40 x 40 paper size, where the distance is 13.1 / 12.1 mm). Z-folds: two pair terms,
    # each a gap plus the 1-2 cm by which the creases shift a tucked layer off its index
    # partner (measured underneath: 0.045 / 0.042 / 0.027 m at 40 / 60 / 100 at 6.25 mm,
    # 0.028 m at 40 x 40 paper size); an opened fold reads the flat cloth's 0.19-0.31 m
    bound = 0.05 if name in ("reflective", "underneath") else 1.5 * distance
    assert folded < bound, (folded, flat)
    assert folded < 0.5 * flat


@pytest.mark.parametrize("name", ["side", "diagonal", "reflective", "underneath"])
@pytest.mark.parametrize("dim,size", GRIDS + [(12, "paper")])
def test_settled_fold_layers_stay_apart(name, dim, size, request):
    """Every layer of a settled goal lies on, not in, the one beneath: at least 95% of each
    pair's upper particles 2 mm or more above their index partners.

    At 40 x 40 at the paper's size with the paper's 8 mm contact distance, the folded
    particles fell through the holes of the lattice below (14-16 mm spacing, half-diagonal
    10-11 mm): side 0.0, diagonal 0.20, reflective and underneath 0.1 and 0.0 on one pair.
    The contact distance of the spacing (``cloth_contact_distance``) holds them all at 1.0."""
    missed = LAYER_ORDER_MISSED.get((name, dim, size))
    if missed is not None:
        request.applymarker(pytest.mark.xfail(strict=True, reason=f"measured {missed} of the upper layer "
                                                                  "2 mm above its partner, against 0.95"))
    fg, _, _, q = settled_goal(name, dim, size)
    assert np.all(np.isfinite(q)) and q[:, 1].min() >= 0.0
    fractions = [layer_order_fraction(q, [pair]) for pair in fg.pairs]
    assert min(fractions) >= 0.95, fractions


def test_one_pick_fold_layers_stay_apart():
    """The fidelity scenario's one-pick diagonal fold on the presets' 40 x 40 cloth (0.556 m):
    the folded flap lies on the fixed half, 95% or more of it 2 mm or more above the particle
    of the fixed half nearest it in x-z (``partner="nearest"``: the flap ends off its index
    partners). Measured 0.999 (index partners 0.992); at 8 mm it read 0.70."""
    from kp_warp.sim.fidelity import corner_carry
    from kp_warp.tasks import diagonal_fold_scoring

    spacing = 89 * 0.00625 / 39
    cloth = build_cloth(40, 40, spacing)
    r = corner_carry(cloth, cloth_solver_config(spacing), *diagonal_fold_scoring(cloth))
    pairs = G.cloth_diagonal_fold_goal(40, spacing).pairs
    assert np.isfinite(r.states).all()
    fraction = layer_order_fraction(r.states[-1], pairs, partner="nearest")
    assert fraction >= 0.95, fraction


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


def test_contact_distance_follows_the_spacing():
    """The contact distance comes from the grid's spacing (``cloth_contact_distance``), for
    the named tasks at any dim and for custom cloths: 8 mm on the paper's grid and finer, and
    on a coarser one the distance at which a particle over a cell's centre rests as high as
    on the paper's grid, so it cannot fall through the cell."""
    from kp_warp.sim.solver import CLOTH_THICKNESS, CONTACT_CLEARANCE, cloth_contact_distance
    from kp_warp.tasks.tasks import make_custom_task, make_task

    assert cloth_solver_config().collision_distance == CLOTH_THICKNESS == 0.008
    assert cloth_solver_config(0.00625).collision_distance == 0.008
    assert cloth_contact_distance(0.004) == 0.008
    # the height over a cell's centre, from its four corners s / sqrt(2) away in the plane
    for s in (0.00625, 0.0105, 0.0143, 0.0159, 0.0563):
        d = cloth_contact_distance(s)
        assert np.sqrt(d * d - s * s / 2) == pytest.approx(CONTACT_CLEARANCE)
    assert 0.0066 < CONTACT_CLEARANCE < 0.0067
    for name, dim in (("cloth_diagonal_fold", 40), ("cloth_side_fold", 40), ("cloth_side_fold", 100)):
        task = make_task(name, dim=dim, settle_steps=0, use_cache=False)
        assert task.solver.collision_distance == cloth_contact_distance(task.info["spacing_m"])
    assert task.solver.collision_distance == 0.008
    spacing = 0.619 / 39
    model = build_cloth(40, 40, spacing)
    custom = make_custom_task(model.rest_q_np, model.rest_q_np, model.faces())
    assert custom.solver.collision_distance == pytest.approx(cloth_contact_distance(spacing))
    assert make_custom_task(model.rest_q_np, model.rest_q_np, model.faces(),
                            solver={"collision_distance": 0.01}).solver.collision_distance == 0.01


def test_layers_bench_cell_distance_is_the_rule_at_its_clearance():
    """``experiments.bench.layers distance=cell:H``: at the rule's clearance it is the rule's
    distance; at another clearance a particle over a cell's centre rests H above the layer."""
    from experiments.bench.layers import DEFAULTS, config
    from kp_warp.sim.solver import CONTACT_CLEARANCE, cloth_contact_distance

    cell_distance = lambda s, h: cloth_contact_distance(s, clearance=h)  # noqa: E731

    s = 0.619 / 39
    assert cell_distance(s, CONTACT_CLEARANCE) == pytest.approx(cloth_contact_distance(s), rel=1e-12)
    d = cell_distance(s, 0.004)
    assert np.sqrt(d * d - s * s / 2) == pytest.approx(0.004)
    assert cell_distance(0.004, 0.001) == 0.008  # never under the cloth's thickness
    opts = dict(DEFAULTS, distance="cell:0.004", solver={})
    assert config(s, opts).collision_distance == pytest.approx(d)


def test_custom_cloth_takes_the_material_of_its_spacing():
    """A task=custom cloth's material comes from its spacing, not from a task
    name. A goal file written from a named task's 40 x 40 cloth (a lattice) gets that task's
    cloth spring for spring, and its solve; a mesh of another connectivity gets the masses
    and bend compliance of its spacing (the paper grid's solve, see make_custom_task)."""
    from dataclasses import asdict

    from kp_warp.sim.model import cloth_resolution_parameters
    from kp_warp.tasks.tasks import lattice_shape, make_custom_task, make_task

    named = make_task("cloth_diagonal_fold", dim=40, settle_steps=0, use_cache=False)
    custom = make_custom_task(named.rest_q, named.rest_q, named.faces[::-1])   # triangles in another order
    assert lattice_shape(named.rest_q, named.faces) == (40, 40)
    for a, b in ((named.model.spring_indices, custom.model.spring_indices),
                 (named.model.spring_kind, custom.model.spring_kind),
                 (named.model.inv_mass_np, custom.model.inv_mass_np)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(custom.model.rest_q_np, named.rest_q, atol=1e-12)
    want, got = asdict(named.solver), asdict(custom.solver)
    assert got.pop("collision_distance") == pytest.approx(want.pop("collision_distance"))
    assert got == want and (got["substeps"], got["iterations"]) == (12, 1)   # the 10-19 mm band
    # every cell split along the other diagonal: not the lattice
    r, c = np.meshgrid(np.arange(39), np.arange(39), indexing="ij")
    i00 = (r * 40 + c).ravel()
    flip = np.concatenate([np.stack([i00, i00 + 40, i00 + 1], 1), np.stack([i00 + 1, i00 + 40, i00 + 41], 1)])
    assert lattice_shape(named.rest_q, flip) is None
    other = make_custom_task(named.rest_q, named.rest_q, flip)
    law = cloth_resolution_parameters(named.info["spacing_m"])
    np.testing.assert_allclose(other.model.inv_mass_np, law["inv_mass"])
    assert (other.solver.substeps, other.solver.iterations) == (16, 4)
    assert other.solver.collision_distance == pytest.approx(named.solver.collision_distance)
    # a lattice moved off the table's centre is not build_cloth's, and keeps its positions
    moved = named.rest_q + np.array([0.01, 0.0, 0.0])
    assert lattice_shape(moved, named.faces) is None
    np.testing.assert_array_equal(make_custom_task(moved, moved, named.faces).model.rest_q_np, moved)
