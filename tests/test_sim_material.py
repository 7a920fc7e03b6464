"""One cloth material at every grid: the ``"xpbd"`` cloth
(``kp_warp.sim.model.CLOTH_MATERIALS``) has one stretch and shear compliance at every
spacing, and its solve is a convergence setting (``kp_warp.sim.solver.xpbd_cloth_substeps``).

The grid sweep runs the corner carry of ``kp_warp.sim.fidelity`` (the one-pick diagonal fold)
at the paper's size on 20 to 100 particles a side against the fidelity bounds of
tests/test_sim_fidelity.py. The law holds every bound at 90 x 90 and none fails by more than
a third anywhere; the bounds it misses are named per grid, measured by
``python -m experiments.bench.material`` (docs/sim.md, "One material at every grid"). A
grid that misses a bound not named for it fails; one that misses a named bound is an xfail
that prints the figure.
"""

import math

import numpy as np
import pytest
import warp as wp

from experiments.bench.material import BOUNDS, side_of
from kp_warp.geometry import CLOTH_SPACING
from kp_warp.sim.fidelity import corner_carry
from kp_warp.sim.model import XPBD_CLOTH_COMPLIANCE, build_cloth, cloth_resolution_parameters
from kp_warp.sim.solver import (XPBD_CONTACT_INTERVAL, XPBD_SOFTNESS, cloth_solver_config,
                                xpbd_cloth_substeps)
from kp_warp.tasks import diagonal_fold_scoring

wp.config.quiet = True

TARGETS = BOUNDS
"""tests/test_sim_fidelity.py's bounds, by ``CarryResult.summary``'s keys (the bench's)."""

KNOWN_MISSES = {
    20: ("carry_mean_strain", "one_pick_fold_cost", "fold_fixed_drift_m"),   # 2.65%, 0.0315 m, 6.0 mm
    25: ("carry_mean_strain", "one_pick_fold_cost", "fold_fixed_drift_m"),   # 2.55%, 0.0326 m, 6.4 mm
    30: ("carry_mean_strain", "one_pick_fold_cost", "fold_fixed_drift_m"),   # 2.42%, 0.02506 m, 5.95 mm
    40: ("carry_mean_strain", "fold_fixed_drift_m"),                         # 2.26%, 5.28 mm
    60: (),
    90: (),
    100: (),
}
"""What ``python -m experiments.bench.material`` measured per grid (docs/sim.md)."""

LIMIT = 1.35
"""No figure of any grid may exceed its bound by more than this factor (the worst measured:
the 20 x 20 mean strain, 1.32x)."""


def xpbd_carry(dim, **overrides):
    spacing = side_of(dim) / (dim - 1)
    cloth = build_cloth(dim, dim, spacing, material="xpbd")
    cfg = cloth_solver_config(spacing, material="xpbd", **overrides)
    return corner_carry(cloth, cfg, *diagonal_fold_scoring(cloth))


def test_one_compliance_at_every_spacing_and_substeps_that_grow_as_one_over_spacing():
    """The law: every grid's stretch and shear springs have the same compliance at full PBD
    strength, the bend keeps its s^4 rule, and the substeps are the fewest that keep the
    springs' alpha / (h^2 w) at least XPBD_SOFTNESS (checked against one substep fewer), so
    they grow as 1 / s; contacts are at most XPBD_CONTACT_INTERVAL apart."""
    seen = []
    for dim in (12, 20, 40, 90):
        spacing = side_of(dim) / (dim - 1)
        cloth = build_cloth(dim, dim, spacing, material="xpbd")
        kinds = cloth.spring_kind
        a = cloth.spring_compliance.numpy()
        k = cloth.spring_stiffness.numpy()
        assert np.all(a[kinds < 2] == np.float32(XPBD_CLOTH_COMPLIANCE))
        assert np.all(k[kinds < 2] == 1.0)
        assert np.allclose(a[kinds == 2], cloth_resolution_parameters(spacing)["bend_compliance"])
        n, every = xpbd_cloth_substeps(spacing)
        w = cloth_resolution_parameters(spacing)["inv_mass"]
        ratio = lambda sub: XPBD_CLOTH_COMPLIANCE / ((0.01 / sub) ** 2 * w)
        assert ratio(n) >= XPBD_SOFTNESS > (ratio(n - 1) if n > 1 else 0.0)
        h = 0.01 / n
        # every substep where a substep is longer than the interval (12 x 12: 2 ms)
        assert (every == 1 or every * h <= XPBD_CONTACT_INTERVAL + 1e-12) and (every + 1) * h > XPBD_CONTACT_INTERVAL
        cfg = cloth_solver_config(spacing, material="xpbd")
        assert (cfg.substeps, cfg.iterations, cfg.collision_every, cfg.relaxation) == (n, 1, every, 1.0)
        seen.append((spacing, n))
    # substeps x spacing stays within a substep's rounding of a constant
    products = [s * n for s, n in seen]
    assert max(products) / min(products) < 1.25, seen
    assert [n for _, n in seen] == sorted(n for _, n in seen)      # finer grid, more substeps


def test_the_default_material_is_unchanged():
    """``material="jacobi"`` is the cloth of every result so far: rigid springs at the
    docs/paper.md strengths and the banded solve."""
    spacing = side_of(40) / 39
    a, b = build_cloth(40, 40, spacing), build_cloth(40, 40, spacing, material="jacobi")
    assert np.array_equal(a.spring_compliance.numpy(), b.spring_compliance.numpy())
    assert np.all(a.spring_compliance.numpy()[a.spring_kind < 2] == 0.0)
    assert cloth_solver_config(spacing) == cloth_solver_config(spacing, material="jacobi")
    assert cloth_solver_config(spacing).substeps == 12


@pytest.mark.parametrize("bad", ["XPBD", "fem", ""])
def test_an_unknown_material_names_the_choices(bad):
    with pytest.raises(ValueError, match="unknown cloth material.*jacobi.*xpbd"):
        build_cloth(8, 8, material=bad)
    with pytest.raises(ValueError, match="unknown cloth material"):
        cloth_solver_config(material=bad)


def test_the_strain_converges_with_substeps_where_the_rigid_springs_do_not():
    """With contacts off (the springs alone) on the 20 x 20 carry: doubling the xpbd cloth's
    substeps twice changes its mean strain by under 5% (measured 2.45% -> 2.35%), and each
    doubling changes it less than the one before; the rigid Jacobi springs' strain is what
    the solve leaves unconverged, and two doublings take it from 1.85% to 0.59%."""
    spacing = side_of(20) / 19
    base = cloth_solver_config(spacing, material="xpbd")
    xp = [xpbd_carry(20, substeps=base.substeps * k, self_collision=False).mean_strain.max() for k in (1, 2, 4)]
    assert abs(xp[2] - xp[0]) / xp[0] < 0.05, xp
    assert abs(xp[2] - xp[1]) < abs(xp[1] - xp[0]), xp
    cloth = build_cloth(20, 20, spacing)
    jac = []
    for k in (1, 4):
        cfg = cloth_solver_config(spacing, self_collision=False)
        cfg = cloth_solver_config(spacing, self_collision=False, substeps=cfg.substeps * k)
        jac.append(corner_carry(cloth, cfg, *diagonal_fold_scoring(cloth)).mean_strain.max())
    assert jac[1] < 0.5 * jac[0], jac


def check_grid(dim):
    r = xpbd_carry(dim)
    assert np.isfinite(r.states).all()
    assert r.corner_error_m < 1e-4, r.corner_error_m
    s = r.summary()
    ratios = {k: s[k] / bound for k, bound in TARGETS.items()}
    assert max(ratios.values()) <= LIMIT, ratios
    misses = {k for k, v in ratios.items() if v > 1.0}
    unexpected = misses - set(KNOWN_MISSES[dim])
    assert not unexpected, {k: (s[k], TARGETS[k]) for k in unexpected}
    if misses:
        pytest.xfail(f"xpbd {dim} x {dim} misses: " + ", ".join(f"{k} {s[k]:.4g} > {TARGETS[k]}" for k in sorted(misses)))


@pytest.mark.parametrize("dim", [20, 25, 30, 40, 60])
def test_xpbd_corner_carry_grid_sweep(dim):
    """The coarse grids, about 1-3 s each."""
    check_grid(dim)


@pytest.mark.slow
@pytest.mark.parametrize("dim", [90, 100])
def test_xpbd_corner_carry_paper_grids(dim):
    """The paper's grids: every bound at 90 x 90 (1.75% / 18.4%, 9.6 mm, 0.0169 m, 1.7 mm)
    and at 100 x 100 (1.77% / 18.9%, 2.7 mm, 0.0125 m, 1.6 mm). About 10 s each on one core."""
    check_grid(dim)


@pytest.mark.parametrize("goal", ["reflective", "underneath"])
def test_xpbd_three_layer_goals_settle_in_order_at_the_sweep_grid(goal):
    """The sweep preset's 40 x 40 at the paper's size: the settled three-layer goals keep
    every layer over the one it lies on (measured 1.0 for both pairs of both goals)."""
    from kp_warp.tasks import goals as G
    from kp_warp.tasks.metrics import layer_order_fraction
    from kp_warp.tasks.tasks import settle, stack_layers

    spacing = (G.CLOTH_DIMS[goal] - 1) * CLOTH_SPACING / 39
    fg = G.CLOTH_GOALS[goal](40, spacing)
    cloth = build_cloth(40, 40, spacing, material="xpbd")
    cfg = cloth_solver_config(spacing, material="xpbd")
    q = settle(cloth, cfg, stack_layers(fg.goal_q, fg.layer_offset, cfg.collision_distance), 100)
    assert np.isfinite(q).all()
    for pair in fg.pairs:
        assert layer_order_fraction(q, [pair]) >= 0.95, (goal, layer_order_fraction(q, [pair]))


def test_tasks_and_custom_cloths_take_the_material_from_their_spacing():
    """``make_task(..., material="xpbd")`` builds the material's cloth and solve and records
    it; a custom mesh of another connectivity (each cell split along the other diagonal)
    gets the same compliance on its edges and the solve of its spacing, with no band
    measured for its springs; a rope refuses a cloth material."""
    from kp_warp.tasks import make_task
    from kp_warp.tasks.tasks import make_custom_task

    t = make_task("cloth_diagonal_fold", dim=20, material="xpbd", use_cache=False, settle_steps=5)
    spacing = t.info["spacing_m"]
    assert t.info["material"] == "xpbd" and t.info["build"]["material"] == "xpbd"
    assert t.solver == cloth_solver_config(spacing, material="xpbd")
    a = t.model.spring_compliance.numpy()
    assert np.all(a[t.model.spring_kind < 2] == np.float32(XPBD_CLOTH_COMPLIANCE))
    # a coarse planning cloth of the task is the same material, with its own grid's solve
    from kp_warp.pipeline import make_coarse_task

    coarse = make_coarse_task(t, 8)
    assert coarse.info["material"] == "xpbd"
    assert coarse.solver == cloth_solver_config(coarse.info["spacing_m"], material="xpbd")
    assert coarse.solver.substeps < t.solver.substeps

    rest = build_cloth(12, 12, 0.02).rest_q_np
    idx = np.arange(144).reshape(12, 12)
    a00, a01, a10, a11 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a00, a01, a10], 1), np.stack([a01, a11, a10], 1)])
    c = make_custom_task(rest, rest, faces, material="xpbd")
    assert c.info["material"] == "xpbd"
    edges = c.model.spring_kind == 0
    assert np.all(c.model.spring_compliance.numpy()[edges] == np.float32(XPBD_CLOTH_COMPLIANCE))
    assert c.solver.substeps == xpbd_cloth_substeps(0.02)[0]
    assert c.solver.collision_distance == pytest.approx(cloth_solver_config(0.02).collision_distance)
    with pytest.raises(ValueError, match="cloth material"):
        make_task("rope_fold", material="xpbd")
    with pytest.raises(ValueError, match="cloth material"):
        make_custom_task(rest[:5], rest[:5], material="xpbd")


def test_the_material_bench_prints_one_line_per_measurement(capsys):
    """``experiments.bench.material`` at a toy size: a carry line per grid and material with
    the bounds it misses, the population timing with the ratio to the first material, and
    the convergence lines."""
    import json

    from experiments.bench import material as M

    M.main(["grids=8", "materials=xpbd,jacobi", "population=4", "population_dim=8", "convergence_dim=8"])
    lines = [json.loads(l) for l in capsys.readouterr().out.splitlines() if l.startswith("{")]
    carries = [l for l in lines if "carry" in l]
    assert [(l["carry"], l["material"]) for l in carries] == [(8, "xpbd"), (8, "jacobi")]
    for l in carries:
        assert set(l["misses"]) <= set(M.BOUNDS)
        assert l["misses"] == [k for k, b in M.BOUNDS.items() if l[k] > b]
    assert carries[0]["substeps"] == xpbd_cloth_substeps(side_of(8) / 7)[0]
    pop = [l for l in lines if "population" in l]
    assert len(pop) == 1 and pop[0]["ratio_to_xpbd"]["xpbd"] == 1.0 and pop[0]["seconds"]["jacobi"] > 0
    conv = [l for l in lines if "convergence" in l]
    assert [l["substeps"] for l in conv if l["material"] == "xpbd"] == [carries[0]["substeps"] * k for k in (1, 2, 4, 8)]


def test_the_material_bench_runs_each_asked_contact_cadence(capsys):
    """``collision_every=1,3`` runs the carry once per cadence, each line recording the
    cadence it ran, and a cadence below 1 is refused."""
    import json

    from experiments.bench import material as M

    M.main(["grids=8", "materials=xpbd", "population=0", "convergence=false", "collision_every=1,3"])
    lines = [json.loads(l) for l in capsys.readouterr().out.splitlines() if l.startswith("{")]
    assert [(l["carry"], l["collision_every"]) for l in lines] == [(8, 1), (8, 3)]
    for bad in ("0", "1.5"):
        with pytest.raises(SystemExit, match="collision_every"):
            M.main(["grids=8", "materials=xpbd", "population=0", "convergence=false", f"collision_every={bad}"])
