"""One cloth material at every grid: ``python -m experiments.bench.material
[grids=20,25,30,40,60,90,100] [materials=xpbd,jacobi] [convergence=true] [convergence_dim=20]
[population=100] [population_dim=40] [collision_every=K,...]``.

Prints one JSON line per measurement (docs/sim.md, "One material at every grid"):

- ``{"carry": dim, "material": ...}``: the corner carry of :mod:`kp_warp.sim.fidelity` (the
  one-pick diagonal fold) on a ``dim`` x ``dim`` cloth at the paper's size (0.556 m for
  dim < 100, 0.619 m at 100: the diagonal and the other tasks' cloths), with the material's
  masses, springs and solve (``build_cloth(..., material=M)``,
  ``cloth_solver_config(spacing, material=M)``), its figures against the fidelity bounds and
  the names of the bounds it misses;
- ``convergence=true``: the same carry on ``convergence_dim`` with self-collision off (the
  springs alone), at 1x, 2x, 4x and 8x the material's substeps: its mean and p99 strain.
  A material converges when more substeps change its strain less and less;
- ``collision_every=K,...``: run each grid's carry once per cadence K (a contact pass every
  K-th substep) instead of each material's own (xpbd: ``xpbd_cloth_substeps``; jacobi:
  ``cloth_solver_config``'s), to see how the figures depend on it (docs/sim.md, "One
  material at every grid");
- ``population=B`` (0: skip): seconds for B rollouts of 15 random actions x 8 steps on
  ``population_dim`` (the sweep preset's 40 x 40 at the paper's size) on every core, the
  planner's cost of one CEM iteration, for each material in the same run, and the ratio to
  the first material's.

One core (workers=1). The fidelity figures are deterministic; the seconds are not.
"""

from __future__ import annotations

import json

DEFAULTS = {"grids": [20, 25, 30, 40, 60, 90, 100], "materials": ["xpbd", "jacobi"], "convergence": True,
            "convergence_dim": 20, "population": 100, "population_dim": 40, "collision_every": ""}

BOUNDS = {"carry_mean_strain": 0.02, "carry_p99_strain": 0.25, "carry_snap_back_m": 0.01,
          "one_pick_fold_cost": 0.025, "fold_fixed_drift_m": 0.005}
"""The fidelity bounds (tests/test_sim_fidelity.py's TARGETS, by CarryResult.summary's keys)."""


def side_of(dim: int) -> float:
    """The paper's cloth side, metres: the diagonal task's 90 x 6.25 mm below 100 particles a
    side, the other tasks' 100 x 6.25 mm at 100 (so 90 and 100 are the paper's grids)."""
    from kp_warp.geometry import CLOTH_SPACING

    return (99 if dim >= 100 else 89) * CLOTH_SPACING


def carry(dim: int, material: str, substeps_scale: int = 1, self_collision: bool = True,
          collision_every: int | None = None) -> dict:
    """The corner carry on ``dim`` x ``dim`` of ``material``; see the module docstring.
    ``collision_every`` (None: the material's) replaces the contact cadence before the
    ``substeps_scale`` multiplies it."""
    from kp_warp.sim.fidelity import corner_carry
    from kp_warp.sim.model import build_cloth
    from kp_warp.sim.solver import cloth_solver_config
    from kp_warp.tasks import diagonal_fold_scoring

    spacing = side_of(dim) / (dim - 1)
    base = cloth_solver_config(spacing, material=material)
    cfg = cloth_solver_config(spacing, material=material, substeps=base.substeps * substeps_scale,
                              collision_every=(base.collision_every if collision_every is None
                                               else collision_every) * substeps_scale,
                              self_collision=self_collision)
    cloth = build_cloth(dim, dim, spacing, material=material)
    r = corner_carry(cloth, cfg, *diagonal_fold_scoring(cloth))
    s = r.summary()
    out = {"carry": dim, "material": material, "spacing_m": round(spacing, 5), "substeps": cfg.substeps,
           "iterations": cfg.iterations, "collision_every": cfg.collision_every,
           "self_collision": self_collision, **{k: round(float(v), 5) for k, v in s.items()}}
    if self_collision:
        out["misses"] = [k for k, bound in BOUNDS.items() if s[k] > bound]
    return out


def population_seconds(dim: int, material: str, batch: int, seed: int = 0) -> float:
    """Wall seconds of ``batch`` rollouts of 15 uniform random actions over every particle on
    a ``dim`` x ``dim`` cloth of ``material``, on every core (the second of two runs, so the
    kernels are loaded and the buffers allocated)."""
    import time

    import numpy as np

    from kp_warp.sim.model import build_cloth
    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.sim.solver import cloth_solver_config

    spacing = side_of(dim) / (dim - 1)
    cloth = build_cloth(dim, dim, spacing, material=material)
    sim = BatchedSimulator(cloth, cloth_solver_config(spacing, material=material), action_repeat=8)
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (batch, 15, 4))
    seconds = []
    for _ in range(2):
        t0 = time.perf_counter()
        sim.rollout(cloth.rest_q_np, actions)
        seconds.append(time.perf_counter() - t0)
    sim.close()
    return seconds[-1]


def main(argv=None):
    from ..common import parse_options

    opts = parse_options(argv, DEFAULTS, __doc__)
    import warp as wp

    wp.config.quiet = True
    materials = opts["materials"]
    try:
        cadences = [int(k) for k in opts["collision_every"].strip("[]").split(",") if k.strip()] or [None]
    except ValueError:
        cadences = [0]
    if any(k is not None and k < 1 for k in cadences):
        raise SystemExit(f"collision_every must be a comma list of integers >= 1, got {opts['collision_every']!r}")
    for dim in opts["grids"]:
        for m in materials:
            for k in cadences:
                print(json.dumps(carry(dim, m, collision_every=k)), flush=True)
    batch = opts["population"]
    if batch > 0:
        pdim = opts["population_dim"]
        times = {m: population_seconds(pdim, m, batch) for m in materials}
        first = materials[0]
        print(json.dumps({"population": batch, "dim": pdim, "seconds": {m: round(t, 3) for m, t in times.items()},
                          f"ratio_to_{first}": {m: round(t / times[first], 3) for m, t in times.items()}}),
              flush=True)
    if opts["convergence"]:
        dim = opts["convergence_dim"]
        for m in materials:
            for k in (1, 2, 4, 8):
                r = carry(dim, m, k, self_collision=False)
                print(json.dumps({"convergence": dim, "material": m, "substeps": r["substeps"],
                                  "iterations": r["iterations"], "carry_mean_strain": r["carry_mean_strain"],
                                  "carry_p99_strain": r["carry_p99_strain"]}), flush=True)


if __name__ == "__main__":
    main()
