"""Physical fidelity of the default cloth settings under the task's own actions
(``kp_warp.sim.fidelity``): a picked cloth follows the picker, stretches a few per cent,
and stays where it is put down; ground friction obeys Coulomb's law.

The bounds are the fidelity targets: mean edge strain <= 2% and 99th percentile <= 25% at
every action boundary of a corner carried at full picker speed; the released corner moves
<= 1 cm in the next action; the same motion, the one-pick diagonal fold, ends at a fold
cost <= 0.025 m with the fixed half in place.
"""

import numpy as np
import pytest
import warp as wp

from kp_warp.sim.fidelity import carry_actions, coulomb_stopping_distance, corner_carry, ground_slide
from kp_warp.tasks import diagonal_fold_scoring
from kp_warp.sim.model import build_cloth
from kp_warp.sim.solver import cloth_solver_config

wp.config.quiet = True


PAPER_DIAGONAL_SIDE = 89 * 0.00625
"""The diagonal task's cloth, metres (90 particles a side at 6.25 mm)."""


TARGETS = {"mean strain": 0.02, "p99 strain": 0.25, "released corner moves (m)": 0.01,
           "one-pick fold (m)": 0.025, "fixed half moves (m)": 0.005}
"""The bounds of every grid, the README's physical targets: a cloth carried at full speed
stretches a few per cent, stays where it is put down, and the carry folds it."""


def check_carry(dim, side=None, known_misses=()):
    """The corner carry on a dim x dim cloth of ``side`` metres (None: the paper's 6.25 mm
    spacing) with the masses, bending, solve and contact distance of its resolution, as
    ``make_task`` builds, against :data:`TARGETS`. A target in ``known_misses`` that the grid
    misses makes the test an xfail that names the measured figure; any other miss fails it."""
    spacing = 0.00625 if side is None else side / (dim - 1)
    cloth = build_cloth(dim, dim, spacing)
    r = corner_carry(cloth, cloth_solver_config(spacing), *diagonal_fold_scoring(cloth))
    assert np.isfinite(r.states).all()
    # the corner went where the picker took it (it is kinematic while held)
    assert r.corner_error_m < 1e-4, r.corner_error_m
    assert r.summary()["carry_actions"] == len(carry_actions(build_cloth(dim, dim, spacing), cloth_solver_config())[0])
    measured = dict(zip(TARGETS, (r.mean_strain.max(), r.p99_strain.max(), r.snap_back_m, r.fold_cost,
                                  r.fixed_drift_m)))
    misses = {k: v for k, v in measured.items() if v > TARGETS[k]}
    unexpected = set(misses) - set(known_misses)
    assert not unexpected, {k: (measured[k], TARGETS[k]) for k in unexpected}
    if misses:
        pytest.xfail(f"{dim} x {dim} at {1000 * spacing:.2f} mm misses: "
                     + ", ".join(f"{k} {v:.4g} > {TARGETS[k]}" for k, v in misses.items()))
    return r


def test_corner_carry_90():
    """The diagonal task's own cloth (90 x 90, about 3.3 s per rollout here). Measured at
    the defaults: mean strain 1.87%, p99 19.8%, snap-back 8.8 mm, fold cost 0.018 m, fixed
    half 2.4 mm."""
    check_carry(90)


@pytest.mark.slow
def test_corner_carry_100():
    """The other tasks' cloth (100 x 100): mean 1.87%, p99 21.1%, snap-back 2.3 mm, fold
    cost 0.017 m. (At relaxation 1.5 its mean strain read 2.01%.)"""
    check_carry(100)


def test_corner_carry_sweep_preset():
    """The sweep and small presets' cloth: the diagonal task's 0.556 m on 40 x 40 (14.3 mm
    spacing, contact distance 12.1 mm), with ``COARSE_CLOTH_SOLVE``. A known miss: mean
    strain 2.4% against 2%; p99 23.3%, snap-back 7.7 mm, fold 0.018 m and fixed half 3.6 mm
    hold. The released corner is a calibration at 40, not a law: it scatters around the
    10 mm bound with the grid and the contact cadence (36 / 38 / 42 / 44 particles a side:
    18.3 / 14.1 / 4.6 / 6.1 mm; contacts every 3rd substep: 13.5 mm here; docs/sim.md,
    "Layers on coarse grids"). At the old 8 mm it read 8.7 mm because the corner fell
    through the fixed half to the ground."""
    check_carry(40, PAPER_DIAGONAL_SIDE, known_misses=("mean strain",))


def test_coarse_cloth_without_its_solve_overshoots():
    """Why a coarse grid needs its own solve: the fine grid's 16 x 4 iterations on the 40 x 40
    cloth of the same size converge, the flap is pulled taut and overshoots where it is put
    down (measured: released corner 38 mm, one-pick fold 0.057 m, mean strain 0.75%)."""
    spacing = PAPER_DIAGONAL_SIDE / 39
    cloth = build_cloth(40, 40, spacing)
    r = corner_carry(cloth, cloth_solver_config(), *diagonal_fold_scoring(cloth))
    assert r.snap_back_m > 0.02 and r.fold_cost > 0.04, (r.snap_back_m, r.fold_cost)
    assert r.mean_strain.max() < 0.012, r.mean_strain


def test_corner_carry_small_napkin():
    """30 x 30 at the paper's spacing (a 0.18 m napkin): the strain bounds hold (mean 1.1%,
    p99 10.7%), but the whole light napkin is dragged along by the flap's momentum, so a
    known miss: its corner moves 37 mm after release, the fold scores 0.058 m and the fixed
    half moves 12 mm. The presets keep the paper's cloth size instead
    (test_corner_carry_sweep_preset)."""
    check_carry(30, known_misses=("released corner moves (m)", "one-pick fold (m)", "fixed half moves (m)"))


def _stopping_distance_by_integration(v0, mu, c, g, dt=1e-6):
    """Distance to stop under dv/dt = -mu g - c v, stepped in time (error O(dt)),
    independently of ``coulomb_stopping_distance``'s closed form."""
    v, x = v0, 0.0
    while v > 0.0:
        a = mu * g + c * v
        h = min(dt, v / a)                    # the last step ends at rest
        x += v * h - 0.5 * a * h * h
        v -= a * h
    return x


@pytest.mark.parametrize("damping", [0.0, 4.0])
def test_ground_friction_stops_at_coulomb_distance(damping):
    """A flat cloth launched sideways at 1 m/s on the ground stops after v0^2 / (2 mu g)
    (0.068 m at mu = 0.75), or, with the solver's velocity damping c, where
    dv/dt = -mu g - c v brings it to rest (integrated here, not read from the library)."""
    cfg = cloth_solver_config(damping=damping, self_collision=False)
    model = build_cloth(20, 20)
    r = ground_slide(model, cfg, v0=1.0, seconds=0.5)
    g, mu = -float(model.gravity[1]), cfg.friction
    expected = 1.0 / (2.0 * mu * g) if damping == 0.0 else _stopping_distance_by_integration(1.0, mu, damping, g)
    assert r.expected_m == pytest.approx(expected, rel=1e-4)
    assert abs(r.distance_m - expected) <= 0.1 * expected, (r.distance_m, expected)


def test_coulomb_stopping_distance_formula():
    # undamped: v0^2 / (2 mu g); damped: below it, and tends to it as the damping vanishes
    assert coulomb_stopping_distance(2.0, 0.5, 0.0, 10.0) == pytest.approx(0.4)
    assert coulomb_stopping_distance(2.0, 0.5, 1e-4, 10.0) == pytest.approx(0.4, rel=1e-3)
    assert coulomb_stopping_distance(2.0, 0.5, 4.0, 10.0) < 0.4


@pytest.mark.parametrize("dim, side, actions", [(90, None, 11), (100, None, 12), (40, PAPER_DIAGONAL_SIDE, 11)])
def test_the_carry_takes_lift_travel_lower_release_and_wait(dim, side, actions, monkeypatch):
    """The corner carry's action count: a lift, the diagonal's x (= z) travel at 0.01 m per
    step over 8-step actions, a lowering, the release and one more action; what
    experiments.bench.sim reports beside its rollout time (it used to say 15)."""
    from types import SimpleNamespace

    from experiments.bench import sim as bench_sim
    from kp_warp.sim import fidelity

    spacing = 0.00625 if side is None else side / (dim - 1)
    model, cfg = build_cloth(dim, dim, spacing), cloth_solver_config(spacing)
    acts, release, _ = carry_actions(model, cfg)
    travel = (dim - 1) * spacing
    assert len(acts) == 1 + int(np.ceil(travel / (0.01 * 8) - 1e-9)) + 1 + 2 == actions
    assert release == actions - 2
    fake = {"carry_mean_strain": 0.0, "carry_p99_strain": 0.0, "carry_snap_back_m": 0.0, "one_pick_fold_cost": 0.0,
            "rollout_s": 1.0, "carry_actions": len(acts)}
    monkeypatch.setattr(fidelity, "corner_carry", lambda *a, **k: SimpleNamespace(summary=lambda: fake))
    rows = []
    bench_sim.cloth_fidelity("cpu", {}, rows)
    assert (f"  one rollout ({actions} actions x 8 steps)", "1.00 s", "one core") in rows
