"""Newton at equal fidelity: ``python -m experiments.bench.newton [quick=true] [sweep=true]``.

Needs NVIDIA Newton 1.8 (``pip install -e '.[bench]'``), imported only when the script runs.
Prints a table, then one line of JSON (the last line).

What is measured and why: a peer comparison at equal fidelity, a
Newton cloth solver set up to pass the same corner-carry test (``kp_warp.sim.fidelity``)
on the same cloth, timed against kp-warp in the same run. The cloth is the 90 x 90 grid
(0.00625 m spacing, 0.55625 m side), flat on the ground at y = 0.005 m, y up, gravity
-9.8 m/s^2, ground friction 0.75. Self-collision is off on both sides. The carry is
``fidelity.corner_carry`` itself: :func:`newton_carry` swaps Newton in for the
``BatchedSimulator`` it uses, so the actions, the figures and the timer are the ones the
kp-warp carry uses. Those are 11 actions of 8 steps of 0.01 s, 0.88 s simulated. The
figures are the mean positive structural-edge strain (bound 2%) and the 99th percentile
(bound 25%), both worst over the action boundaries; how far the corner moves in the action
after release (bound 1 cm); and the one-pick diagonal fold cost.

How Newton is set up (1.8, CPU, one core):
- Cloth: ``ModelBuilder.add_cloth_grid`` (89 x 89 cells, rotated so that particle
  row * 90 + col is kp-warp's particle), 0.2 kg/m^2, i.e. 7.8e-6 kg a particle; Newton
  needs physical masses, kp-warp's inverse mass 1 has no unit. Semi-implicit and XPBD
  get kp-warp's spring topology. Stretch and shear springs have stiffness ``spring_ke``
  and the two-apart bend springs ``bend_ke`` (rows marked "kp springs"). Rows marked
  "newton springs" use ``add_springs=True`` instead. Its springs across each triangle pair
  act as bending springs as stiff as the stretch ones. VBD and Style3D use Newton's
  triangles (``tri_ke``, ``tri_aniso_ke``) and dihedral bending (``edge_ke``).
- Ground: ``add_ground_plane`` plus ``CollisionPipeline.collide`` before every substep,
  as in Newton's cloth examples. Particle radius 0.005 m, friction 0.75 on both the
  shape and ``soft_contact_mu``.
- Held corner: kinematic. While it is held its mass and inverse mass are 0. Before every
  substep its position and velocity are set so that it moves by the picker's delta split
  evenly over the substeps. Semi-implicit and XPBD integrate a zero-mass particle at its
  velocity; VBD and Style3D keep it where it is, so they get the substep's target position
  first. After the substep it is put back exactly on the target. On release it keeps the
  velocity it was carried at, as in kp-warp.
- Self-collision off: ``model.particle_grid = None`` and ``enable_tri_contact=False``
  (semi-implicit); ``particle_max_radius = 0``, which skips XPBD's particle-particle pass
  (the ground contact uses the per-particle radius); ``particle_enable_self_contact=False``
  (VBD); the three self-contact stiffnesses of ``SolverStyle3D.collision`` set to 0 (its
  ground contact stays).

Settings tried (``sweep=true`` reruns them all, about 10 min). The figures and times below
are from one such run: CPU, one core, on the shared 2-core machine (load average 3 to 4). S = substeps per 0.01 s step, it =
iterations, kf = contact friction slope (semi-implicit), contact ke = 10 N/m (semi-implicit)
or 100 N/m (VBD, Style3D). The columns are mean strain / p99 strain / snap-back / fold
cost / rollout seconds:

| solver | settings | mean | p99 | snap-back | fold | s |
|---|---|---|---|---|---|---|
| XPBD, newton springs | S 4, it 4, ke 1e4 | diverged | | | | |
| XPBD, newton springs | S 16, it 1, ke 10 | diverged | | | | |
| XPBD, newton springs | S 32, it 1, ke 3 | 1.55% | 13.9% | 4.8 cm | 0.046 | 7.7 |
| XPBD, newton springs | S 64, it 1, ke 10 | 0.69% | 5.2% | 2.9 cm | 0.096 | 15.7 |
| XPBD, kp springs | S 24, it 1, ke 3, bend 0.03 | 2.23% | 21.8% | 2.3 cm | 0.029 | 5.5 |
| XPBD, kp springs | S 32, it 1, ke 3, bend 0.03 | 2.15% | 20.8% | 2.7 cm | 0.033 | 7.9 |
| XPBD, kp springs | S 32, it 1, ke 4, bend 0.04 | 1.83% | 16.9% | 4.1 cm | 0.046 | 7.8 |
| XPBD, kp springs | S 32, it 1, ke 5, bend 0.05 | 1.64% | 14.8% | 5.0 cm | 0.054 | 7.7 |
| XPBD, kp springs | S 64, it 1, ke 10, bend 0.1 | 0.98% | 8.1% | 2.9 cm | 0.090 | 17.9 |
| semi-implicit, newton springs | S 8, ke 1, tri 0.1, kf 0.01 | 3.11% | 31.2% | 11.4 cm | 0.015 | 3.0 |
| semi-implicit, newton springs | S 16, ke 3, tri 0.3, kf 0.01 | 1.58% | 13.4% | 4.6 cm | 0.078 | 6.9 |
| semi-implicit, newton springs | S 32, ke 10, tri 1, kf 0.01 | 0.70% | 4.7% | 4.5 cm | 0.115 | 11.8 |
| semi-implicit, newton springs | S 32, ke 10, kd 5e-4, tri 1, kf 0.01 | 0.64% | 4.3% | 8.9 cm | 0.107 | 11.8 |
| semi-implicit, newton springs | S 64, ke 40, tri 4, kf 0.01 | 0.27% | 2.2% | 11.1 cm | 0.133 | 25.0 |
| semi-implicit, kp springs | S 12, ke 3.5, bend 0.035, kf 0.05 | 2.06% | 18.9% | 3.9 cm | 0.076 | 4.6 |
| semi-implicit, kp springs | S 16, ke 3, bend 0.03, kf 0.01 | 2.23% | 20.5% | 3.3 cm | 0.067 | 6.6 |
| **semi-implicit, kp springs** | **S 16, ke 4, bend 0.04, kf 0.05** | **1.86%** | **16.3%** | **1.7 cm** | **0.078** | **5.3** |
| semi-implicit, kp springs | S 16, ke 4, bend 0.04, kf 0.2 | 1.85% | 16.5% | 4.3 cm | 0.078 | 5.2 |
| semi-implicit, kp springs | S 16, ke 4, bend 0.04, kd 5e-4, kf 0.05 | 1.70% | 15.0% | 3.9 cm | 0.062 | 5.4 |
| semi-implicit, kp springs | S 24, ke 6, bend 0.06, kf 0.05 | 1.44% | 12.7% | 4.0 cm | 0.090 | 7.5 |
| semi-implicit, kp springs | S 32, ke 10, bend 0.1, kf 0.01 | 1.01% | 8.0% | 7.7 cm | 0.110 | 10.1 |
| VBD | S 2, it 8, tri 1e3, edge 1e-5 | 2.77% | 44.4% | 38.7 cm | 0.182 | 26.3 |
| VBD | S 4, it 4, tri 1e2, edge 1e-5 | 2.44% | 33.0% | 32.5 cm | 0.140 | 25.9 |
| VBD | S 4, it 8, tri 1e2, edge 1e-7 | 1.87% | 21.2% | 18.1 cm | 0.070 | 44.6 |
| Style3D | S 2, it 4, lin 10, tri 1e3, edge 1e-5, contact ke 10 | 0.61% | 11.8% | 10.2 cm | 0.808 | 6.2 |
| Style3D | S 4, it 4, lin 10, tri 1e3, edge 1e-5 | 0.17% | 4.8% | 9.3 cm | 0.995 | 12.6 |
| Style3D | S 8, it 4, lin 5, tri 1e3, edge 1e-5 | 0.15% | 3.7% | 7.3 cm | 0.789 | 16.1 |
| Style3D | S 8, it 4, lin 5, tri 1e3, edge 1e-7 | 0.17% | 3.6% | 6.9 cm | 0.765 | 15.1 |
| Style3D | S 16, it 2, lin 5, tri 1e3, edge 1e-7 | 0.11% | 2.8% | 5.3 cm | 0.817 | 15.6 |

kp-warp in the same run, one core: self-collision off 1.65% / 16.1% / 3.1 cm / 0.032 /
2.4 s; self-collision on (the default) 1.97% / 21.0% / 0.7 cm / 0.016 / 3.2 s.

What the sweep shows:
- No setting passes the 1 cm snap-back bound with self-collision off, and kp-warp does not
  pass it either (3.1 cm). The corner is put down 8 mm above the cloth. Without
  self-collision it falls through the cloth to the ground and slides. The figure depends
  on where it lands: 1.7 to 5 cm across neighbouring settings, with no trend.
- Newton's XPBD is Jacobi without averaging. Stiff springs diverge unless roughly
  ke dt^2 / m < 1 / (springs per particle), so its springs are as step-bound as the explicit
  solver's. VBD on the CPU costs about 25 ms per iteration (no tile solve there). At the
  iteration counts tried it leaves the edges next to the held corner stretched 11 to 20
  fold (p99 21 to 44%), and the corner snaps back 18 to 39 cm. Style3D holds the strain best, but its
  ground friction is too weak in the carry. The whole cloth slides 0.5 m with the corner,
  which gives fold costs of 0.8 to 1.0. Stiffer springs drag more of the cloth and raise
  the fold cost, for every solver.

The setting run here, :data:`NEWTON_SOLVER` / :data:`NEWTON_SETTINGS`, is the cheapest that
passes both strain bounds with a snap-back no worse than kp-warp's own with self-collision
off. It is the closest to passing all three. ``newton_speedup`` is Newton's rollout time
over kp-warp's (self-collision off): both rollouts simulate the same 0.88 s, on one core,
in one process.
"""

from __future__ import annotations

import json
import os
from types import SimpleNamespace

import numpy as np
import warp as wp

from kp_warp.sim import fidelity
from kp_warp.sim.actions import decode_actions
from kp_warp.sim.model import build_cloth
from kp_warp.sim.rollout import DT
from kp_warp.sim.solver import cloth_solver_config
from kp_warp.tasks import diagonal_fold_scoring

ROWS = 90
SPACING = 0.00625
RADIUS = 0.005
MU = 0.75
MASS = 0.2 * SPACING**2
"""kg per particle: 0.2 kg/m^2, a light cloth."""

BOUNDS = {"carry_mean_strain": 0.02, "carry_p99_strain": 0.25, "carry_snap_back_m": 0.01}

SI_GROUND = {"contact_ke": 10.0, "contact_kd": 1e-3}
IMPLICIT_GROUND = {"contact_ke": 100.0, "contact_kd": 1e-3}

NEWTON_SOLVER = "semi_implicit"
NEWTON_SETTINGS = {"substeps": 16, "spring_ke": 4.0, "bend_ke": 0.04, **SI_GROUND, "contact_kf": 0.05}


def _kp(ke, **extra):
    return {"spring_ke": ke, "bend_ke": ke / 100, **extra}


def _nt(ke, **extra):
    return {"newton_springs": True, "spring_ke": ke, **extra}


def _si(s, tri=None, kf=0.01, **springs):
    tri = {} if tri is None else {"tri_ke": tri, "tri_ka": tri}
    return {"substeps": s, **springs, **tri, **SI_GROUND, "contact_kf": kf}


def _style3d(s, it, lin, edge, ground=IMPLICIT_GROUND):
    return {"substeps": s, "iterations": it, "linear_iterations": lin, "tri_aniso_ke": [1e3, 1e3, 1e2],
            "edge_aniso_ke": [edge] * 3, **ground}


SETTINGS_TRIED = [
    ("xpbd", {"substeps": 4, "iterations": 4, **_nt(1e4)}),
    ("xpbd", {"substeps": 16, "iterations": 1, **_nt(10.0)}),
    ("xpbd", {"substeps": 32, "iterations": 1, **_nt(3.0)}),
    ("xpbd", {"substeps": 64, "iterations": 1, **_nt(10.0)}),
    ("xpbd", {"substeps": 24, "iterations": 1, **_kp(3.0)}),
    ("xpbd", {"substeps": 32, "iterations": 1, **_kp(3.0)}),
    ("xpbd", {"substeps": 32, "iterations": 1, **_kp(4.0)}),
    ("xpbd", {"substeps": 32, "iterations": 1, **_kp(5.0)}),
    ("xpbd", {"substeps": 64, "iterations": 1, **_kp(10.0)}),
    ("semi_implicit", _si(8, 0.1, **_nt(1.0))),
    ("semi_implicit", _si(16, 0.3, **_nt(3.0))),
    ("semi_implicit", _si(32, 1.0, **_nt(10.0))),
    ("semi_implicit", _si(32, 1.0, **_nt(10.0, spring_kd=5e-4))),
    ("semi_implicit", _si(64, 4.0, **_nt(40.0))),
    ("semi_implicit", _si(12, kf=0.05, **_kp(3.5))),
    ("semi_implicit", _si(16, **_kp(3.0))),
    (NEWTON_SOLVER, NEWTON_SETTINGS),
    ("semi_implicit", _si(16, kf=0.2, **_kp(4.0))),
    ("semi_implicit", _si(16, kf=0.05, **_kp(4.0, spring_kd=5e-4))),
    ("semi_implicit", _si(24, kf=0.05, **_kp(6.0))),
    ("semi_implicit", _si(32, **_kp(10.0))),
    ("vbd", {"substeps": 2, "iterations": 8, "tri_ke": 1e3, "tri_ka": 1e3, "edge_ke": 1e-5, **IMPLICIT_GROUND}),
    ("vbd", {"substeps": 4, "iterations": 4, "tri_ke": 1e2, "tri_ka": 1e2, "edge_ke": 1e-5, **IMPLICIT_GROUND}),
    ("vbd", {"substeps": 4, "iterations": 8, "tri_ke": 1e2, "tri_ka": 1e2, "edge_ke": 1e-7, **IMPLICIT_GROUND}),
    ("style3d", _style3d(2, 4, 10, 1e-5, {"contact_ke": 10.0, "contact_kd": 1e-3})),
    ("style3d", _style3d(4, 4, 10, 1e-5)),
    ("style3d", _style3d(8, 4, 5, 1e-5)),
    ("style3d", _style3d(8, 4, 5, 1e-7)),
    ("style3d", _style3d(16, 2, 5, 1e-7)),
]
"""Every (solver, settings) of the docstring's table, in its order."""


def import_newton():
    try:
        import newton
    except ImportError as e:
        raise SystemExit(f"experiments.bench.newton needs NVIDIA Newton ({e}): pip install -e '.[bench]'") from e
    return newton


@wp.kernel
def _hold(q: wp.array(dtype=wp.vec3), qd: wp.array(dtype=wp.vec3), i: int, x: wp.vec3, v: wp.vec3):
    q[i] = x
    qd[i] = v


@wp.kernel
def _set_mass(mass: wp.array(dtype=float), inv_mass: wp.array(dtype=float), i: int, m: float):
    mass[i] = m
    inv_mass[i] = wp.where(m > 0.0, 1.0 / m, 0.0)


def _add_cloth(newton, b, solver, s):
    half = 0.5 * (ROWS - 1) * SPACING
    # local (x, y, 0) -> world (x, 0, y): col along +x, row along +z, particle row * 90 + col
    grid = dict(pos=wp.vec3(-half, RADIUS, -half), rot=wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), 0.5 * wp.pi),
                vel=wp.vec3(0.0), dim_x=ROWS - 1, dim_y=ROWS - 1, cell_x=SPACING, cell_y=SPACING, mass=MASS,
                particle_radius=RADIUS)
    if solver == "style3d":
        newton.solvers.style3d.add_cloth_grid(b, **grid, tri_aniso_ke=wp.vec3(*s["tri_aniso_ke"]),
                                              edge_aniso_ke=wp.vec3(*s["edge_aniso_ke"]), tri_kd=0.0)
        return
    newton_springs = s.get("newton_springs", False)
    b.add_cloth_grid(**grid, tri_ke=s.get("tri_ke", 0.0), tri_ka=s.get("tri_ka", 0.0), tri_kd=0.0,
                     edge_ke=s.get("edge_ke", 0.0), edge_kd=0.0, add_springs=newton_springs,
                     spring_ke=s.get("spring_ke", 0.0), spring_kd=s.get("spring_kd", 0.0))
    if "spring_ke" in s and not newton_springs:
        ke = (s["spring_ke"], s["spring_ke"], s.get("bend_ke", 0.0))  # kp-warp kinds: stretch, shear, bend
        cloth = build_cloth(ROWS, ROWS)
        for (i, j), kind in zip(cloth.spring_indices.tolist(), cloth.spring_kind.tolist()):
            if ke[kind] > 0.0:
                b.add_spring(i, j, ke[kind], s.get("spring_kd", 0.0), 0.0)


def build_newton(solver: str, s: dict):
    """(newton, model, solver) for the 90 x 90 cloth on the ground, self-collision off, CPU."""
    newton = import_newton()
    b = newton.ModelBuilder(up_axis=newton.Axis.Y, gravity=(0.0, -9.8, 0.0))
    if solver == "style3d":
        newton.solvers.SolverStyle3D.register_custom_attributes(b)
    ground = b.default_shape_cfg.copy()
    ground.mu, ground.ke, ground.kd = MU, s.get("contact_ke", 100.0), s.get("contact_kd", 0.1)
    ground.kf = s.get("contact_kf", 100.0)  # XPBD uses only mu
    b.add_ground_plane(cfg=ground)
    _add_cloth(newton, b, solver, s)
    if solver == "vbd":
        b.color(include_bending=True)
    model = b.finalize(device="cpu")
    model.soft_contact_ke, model.soft_contact_kd, model.soft_contact_kf = ground.ke, ground.kd, ground.kf
    model.soft_contact_mu = MU
    model.particle_grid = None
    S = newton.solvers
    if solver == "semi_implicit":
        sol = S.SolverSemiImplicit(model, enable_tri_contact=False)
    elif solver == "xpbd":
        model.particle_max_radius = 0.0
        sol = S.SolverXPBD(model, iterations=s["iterations"])
    elif solver == "vbd":
        sol = S.SolverVBD(model, iterations=s["iterations"], particle_enable_self_contact=False,
                          particle_enable_tile_solve=False)
    elif solver == "style3d":
        sol = S.SolverStyle3D(model, config=S.SolverStyle3D.Config(iterations=s["iterations"],
                                                                   linear_iterations=s["linear_iterations"]))
        sol.collision.stiff_vf = sol.collision.stiff_ee = sol.collision.stiff_ef = 0.0
    else:
        raise ValueError(f"unknown Newton solver {solver!r}")
    return newton, model, sol


def _blown_up(cloth, q):
    return not np.isfinite(q).all() or float(np.clip(fidelity.edge_strain(cloth, q), 0.0, None).mean()) > 1.0


class NewtonSim:
    """The simulator ``fidelity.corner_carry`` is given in place of ``BatchedSimulator`` (one instance).

    ``rollout`` stops early, filling the remaining states with NaN, once the mean strain
    passes 100% (diverged).
    """

    def __init__(self, solver: str, settings: dict, action_repeat: int, cloth):
        self.solver_name, self.action_repeat, self.cloth = solver, action_repeat, cloth
        self.newton, self.model, self.solver = build_newton(solver, settings)
        self.pipeline = self.newton.CollisionPipeline(self.model)
        self.contacts = self.pipeline.contacts()
        self.substeps = int(settings["substeps"])
        self.mass = float(self.model.particle_mass.numpy()[0])
        s0, s1 = self.model.state(), self.model.state()
        self._substep(s0, s1, DT / self.substeps)  # load every kernel before the timed rollout

    def _substep(self, s0, s1, h):
        s0.clear_forces()
        self.pipeline.collide(s0, self.contacts)
        self.solver.step(s0, s1, None, self.contacts, h)

    def _set_mass(self, i, m):
        wp.launch(_set_mass, 1, [self.model.particle_mass, self.model.particle_inv_mass, i, m], device="cpu")

    def rollout(self, start_q, actions, candidates=None, record=True):
        n = self.model.particle_count
        pick, delta = decode_actions(actions, np.arange(n) if candidates is None else np.asarray(candidates), n)
        S, h = self.substeps, DT / self.substeps
        moves_first = self.solver_name in ("semi_implicit", "xpbd")  # integrate a zero-mass particle at its velocity
        s0, s1 = self.model.state(), self.model.state()
        s0.particle_q.assign(np.asarray(start_q, np.float32))
        s0.particle_qd.zero_()
        states = [s0.particle_q.numpy().copy()]
        held, x = -1, None
        for t in range(pick.shape[1]):
            if pick[0, t] != held:
                if held >= 0:
                    self._set_mass(held, self.mass)
                held = int(pick[0, t])
                if held >= 0:
                    self._set_mass(held, 0.0)
                    x = s0.particle_q.numpy()[held].astype(np.float64)
            d = delta[0, t].astype(np.float64)
            v = wp.vec3(*(d / DT))
            for _ in range(self.action_repeat * S):
                if held >= 0:
                    nxt = x + d / S
                    wp.launch(_hold, 1, [s0.particle_q, s0.particle_qd, held, wp.vec3(*(x if moves_first else nxt)), v],
                              device="cpu")
                self._substep(s0, s1, h)
                if held >= 0:
                    x = nxt
                    wp.launch(_hold, 1, [s1.particle_q, s1.particle_qd, held, wp.vec3(*x), v], device="cpu")
                s0, s1 = s1, s0
            states.append(s0.particle_q.numpy().copy())
            if _blown_up(self.cloth, states[-1]):
                states += [np.full_like(states[-1], np.nan)] * (pick.shape[1] - t - 1)
                break
        if held >= 0:
            self._set_mass(held, self.mass)
        return SimpleNamespace(states=np.stack(states)[None])

    def close(self):
        pass


def newton_carry(solver: str, settings: dict) -> dict:
    """``fidelity.corner_carry`` on the 90 x 90 cloth, stepped by Newton: its summary."""
    cloth = build_cloth(ROWS, ROWS)
    sim = NewtonSim(solver, settings, 8, cloth)
    return fidelity.corner_carry(cloth, cloth_solver_config(self_collision=False), *diagonal_fold_scoring(cloth),
                                 simulator=sim).summary()


def kpwarp_carry(self_collision: bool) -> dict:
    """kp-warp's own corner carry, one worker: its summary."""
    cloth = build_cloth(ROWS, ROWS)
    return fidelity.corner_carry(cloth, cloth_solver_config(self_collision=self_collision),
                                 *diagonal_fold_scoring(cloth)).summary()


def passes(r: dict) -> dict:
    return {k: bool(r[k] <= bound) for k, bound in BOUNDS.items()}


def row(name, r):
    return (f"{name:<44} {r['carry_mean_strain']:7.2%} {r['carry_p99_strain']:7.1%} "
            f"{100 * r['carry_snap_back_m']:7.1f} cm {r['one_pick_fold_cost']:7.3f} {r['rollout_s']:7.2f} s")


def parse_args(argv):
    """(quick, sweep) from ``key=value`` arguments (:func:`experiments.common.parse_options`)."""
    from ..common import parse_options

    opts = parse_options(argv, {"quick": False, "sweep": False}, __doc__)
    return opts["quick"], opts["sweep"]


def main(argv=None):
    quick, sweep = parse_args(argv)
    import_newton()
    wp.config.quiet = True
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, for both simulators
    reps = 1 if quick else 3
    sim_s = DT * 8 * len(fidelity.carry_actions(build_cloth(ROWS, ROWS), cloth_solver_config())[0])
    header = f"{'corner carry, 90 x 90, one core':<44} {'mean':>7} {'p99':>7} {'snap-back':>10} {'fold':>7} {'rollout':>9}"
    print(header)
    lines = []
    if sweep:
        for solver, settings in SETTINGS_TRIED:
            r = newton_carry(solver, settings)
            print(row(solver, r), json.dumps(settings), flush=True)
    # alternate the two, keep each one's fastest: the machine's load moves between runs
    kp, nt = [], []
    for _ in range(reps):
        kp.append(kpwarp_carry(False))
        nt.append(newton_carry(NEWTON_SOLVER, NEWTON_SETTINGS))
    kp_r = min(kp, key=lambda r: r["rollout_s"])
    nt_r = min(nt, key=lambda r: r["rollout_s"])
    lines.append(row("kp-warp, self-collision off", kp_r))
    lines.append(row(f"Newton {NEWTON_SOLVER}, self-collision off", nt_r))
    kp_sc = None if quick else kpwarp_carry(True)
    if kp_sc is not None:
        lines.append(row("kp-warp, self-collision on (reference)", kp_sc))
    print("\n".join(lines))
    bounds = "<= 2%, <= 25%, <= 1 cm"
    print(f"bounds {bounds}; {sim_s:.2f} s simulated per rollout; Newton passes: {passes(nt_r)}")
    speedup = nt_r["rollout_s"] / kp_r["rollout_s"]
    print(f"newton_speedup (Newton time / kp-warp time, same simulated time, one core): {speedup:.2f}")
    out = {"newton_solver": NEWTON_SOLVER, "newton_settings": NEWTON_SETTINGS,
           "newton_carry_mean_strain": nt_r["carry_mean_strain"], "newton_carry_p99_strain": nt_r["carry_p99_strain"],
           "newton_carry_snap_back_m": nt_r["carry_snap_back_m"], "newton_one_pick_fold_cost": nt_r["one_pick_fold_cost"],
           "newton_passes": passes(nt_r), "newton_rollout_s": nt_r["rollout_s"],
           "newton_s_per_sim_s": nt_r["rollout_s"] / sim_s,
           "kpwarp_carry_mean_strain_no_self_collision": kp_r["carry_mean_strain"],
           "kpwarp_carry_p99_strain_no_self_collision": kp_r["carry_p99_strain"],
           "kpwarp_carry_snap_back_m_no_self_collision": kp_r["carry_snap_back_m"],
           "kpwarp_one_pick_fold_cost_no_self_collision": kp_r["one_pick_fold_cost"],
           "kpwarp_passes_no_self_collision": passes(kp_r),
           "kpwarp_rollout_s_no_self_collision": kp_r["rollout_s"],
           "kpwarp_s_per_sim_s_no_self_collision": kp_r["rollout_s"] / sim_s,
           "kpwarp_rollout_s_self_collision": None if kp_sc is None else kp_sc["rollout_s"],
           "kpwarp_carry_snap_back_m_self_collision": None if kp_sc is None else kp_sc["carry_snap_back_m"],
           "newton_speedup": speedup, "sim_seconds": sim_s, "repeats": reps,
           "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
