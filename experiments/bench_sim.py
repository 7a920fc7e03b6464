"""Simulator benchmark: ``python -m experiments.bench_sim [device=cpu|cuda] [quick=true]``.

Prints a table, then one line of JSON (the last line). Measured on whatever else the
machine is doing: compare only ratios taken within one run.

- rope_iteration_s: one paper-size rope CEM iteration, 200 rollouts x 20 actions x 2 sim
  steps, recommended rope settings, all cores; median of 3.
- cloth_iteration_s: one paper-size cloth CEM iteration, 100 x 100, 333 rollouts x 15
  actions x 8 sim steps, extrapolated linearly in the rollout count from a measured
  32-rollout population (16 per core) over the full horizon (quick: 4 rollouts x 2
  actions); the full 333-rollout population is then run for one action as a check that
  the per-particle cost is flat in B.
- cloth_particle_steps_per_s: particles x sim steps per wall second of that measurement,
  self-collision on.
- numpy_speedup: Warp's sim step over NumPy's (kp_warp.sim.numpy_ref: same algorithm and
  counts, grid slices, cKDTree contacts), cloth B = 32, one core each; ``_all_cores``
  gives Warp both cores; with and without self-collision.
- newton_speedup: Newton 1.8 (if installed), same 100 x 100 cloth, B = 32 worlds, its
  semi-implicit solver at the cheapest setting that holds the cloth's stretch near ours
  (NEWTON_SPRING_KE, NEWTON_SUBSTEPS), self-collision off on both sides, wall time per
  simulated second, one core each.
- cold_start_s / warm_start_s: a subprocess, empty / warm kernel cache, from ``import
  warp`` to the first finished rope rollout.
- two_core_speedup: the same cloth population on 1 vs 2 workers.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def parse_args(argv):
    opts = {"device": "cpu", "quick": "false"}
    for a in argv:
        k, _, v = a.partition("=")
        if k not in opts or not v:
            raise SystemExit(f"usage: python -m experiments.bench_sim [device=cpu|cuda] [quick=true]; got {a!r}")
        opts[k] = v
    return opts["device"], opts["quick"].lower() in ("1", "true", "yes")


def timed(fn, reps):
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), times


COLD_SCRIPT = r"""
import sys, time
t0 = time.perf_counter()
import warp as wp
wp.config.quiet = True
wp.config.kernel_cache_dir = sys.argv[1]
import numpy as np
from kp_warp.sim.model import build_rope
from kp_warp.sim.rollout import BatchedSimulator
from kp_warp.sim.solver import rope_solver_config
model = build_rope(device=sys.argv[2])
sim = BatchedSimulator(model, rope_solver_config(), action_repeat=2)
sim.rollout(model.rest_q_np, np.random.default_rng(0).uniform(-1, 1, (200, 20, 4)))
print(time.perf_counter() - t0)
"""


def start_times(device):
    with tempfile.TemporaryDirectory() as cache:
        run = lambda: float(subprocess.run([sys.executable, "-c", COLD_SCRIPT, cache, device], check=True,
                                           capture_output=True, text=True).stdout.strip().splitlines()[-1])
        cold = run()
        warm = run()
    return cold, warm


NEWTON_SPRING_KE = 1.0e6
NEWTON_SUBSTEPS = 64
"""Newton's semi-implicit cloth (springs ke, triangles ke / 10), chosen by a sweep of
ke in 1e3..1e6 and 1, 4, 16, 64 substeps per 0.01 s, hanging by one edge for 0.25 s:
everything below 64 substeps, or softer, stretched >= 100% (ke 1e5 at 16: 114%; 1e4 at 4:
350%); ke 1e6 at 64 substeps is the cheapest setting that holds the stretch near ours
(12%, against <= 3% for kp-warp's cloth settings)."""


def newton_rate(device, batch, sim_time, rows=100, cols=100):
    """Wall seconds per simulated second of Newton's semi-implicit cloth, B worlds.

    Returns (seconds per simulated second or None, description, max strain of the probe).
    """
    try:
        import newton
        import warp as wp
    except Exception as e:  # noqa: BLE001 - any import failure means "not available"
        return None, f"newton not importable: {type(e).__name__}: {e}", None

    def build(worlds):
        cloth = newton.ModelBuilder()
        cloth.add_cloth_grid(pos=wp.vec3(0.0, 0.0, 1.0), rot=wp.quat_identity(), vel=wp.vec3(0.0),
                             dim_x=cols - 1, dim_y=rows - 1, cell_x=0.00625, cell_y=0.00625, mass=1.0,
                             fix_left=True, particle_radius=0.005, add_springs=True,
                             spring_ke=NEWTON_SPRING_KE, spring_kd=0.0, tri_ke=NEWTON_SPRING_KE / 10)
        scene = newton.ModelBuilder()
        scene.replicate(cloth, worlds)
        model = scene.finalize(device=device)
        model.particle_grid = None  # particle-particle self-contact off (Newton's documented switch)
        return model

    def simulate(model, steps):
        solver = newton.solvers.SolverSemiImplicit(model, enable_tri_contact=False)
        s0, s1 = model.state(), model.state()
        control = model.control()
        h = 0.01 / NEWTON_SUBSTEPS
        for _ in range(steps * NEWTON_SUBSTEPS):
            s0.clear_forces()
            solver.step(s0, s1, control, None, h)
            s0, s1 = s1, s0
        wp.synchronize()
        return s0.particle_q.numpy()

    probe = build(1)
    q = simulate(probe, 25)
    pairs = probe.spring_indices.numpy().reshape(-1, 2)
    strain = float((np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1) / probe.spring_rest_length.numpy() - 1).max())
    model = build(batch)
    simulate(model, 1)  # warm
    steps = max(1, int(round(sim_time / 0.01)))
    t = time.perf_counter()
    simulate(model, steps)
    wall = time.perf_counter() - t
    return (wall / (steps * 0.01),
            f"SolverSemiImplicit, springs ke {NEWTON_SPRING_KE:g}, {NEWTON_SUBSTEPS} substeps per 0.01 s "
            f"(max strain {strain:.0%} hanging 0.25 s)", strain)


def main(argv=None):
    device, quick = parse_args(sys.argv[1:] if argv is None else argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from kp_warp.sim.model import build_cloth, build_rope
    from kp_warp.sim.numpy_ref import NumpyClothSolver
    from kp_warp.sim.rollout import DT, BatchedSimulator, default_workers, load_kernels
    from kp_warp.sim.solver import Solver, cloth_solver_config, rope_solver_config
    from kp_warp.sim.state import Control, State

    if device == "cuda":
        device = "cuda:0"
    if device.startswith("cuda") and not wp.is_cuda_available():
        raise SystemExit("device=cuda asked, but no CUDA device is present")
    load_kernels(device)
    rng = np.random.default_rng(0)
    rows = []
    out = {"device": device, "quick": quick, "workers": default_workers(device),
           "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}

    # rope CEM iteration
    rope = build_rope(device=device)
    rope_cfg = rope_solver_config()
    sim = BatchedSimulator(rope, rope_cfg, action_repeat=2)
    acts = rng.uniform(-1, 1, (200, 20, 4))
    sim.rollout(rope.rest_q_np, acts)
    rope_s, _ = timed(lambda: sim.rollout(rope.rest_q_np, acts), 2 if quick else 3)
    sim.close()
    out["rope_iteration_s"] = rope_s
    rows.append(("rope CEM iteration (200 x 20 x 2 steps)", f"{rope_s:.3f} s", "target <= 0.1 s; paper 10.8 s"))

    # cloth CEM iteration, measured subset
    cloth = build_cloth(100, 100, device=device)
    cloth_cfg = cloth_solver_config()
    n = cloth.particle_count
    batch, horizon = (4, 2) if quick else (32, 15)
    if device.startswith("cuda"):
        batch = 333 if not quick else 64
    acts = rng.uniform(-1, 1, (batch, horizon, 4))
    cand = np.array([0, 99, 9900, 9999, 5050])
    csim = BatchedSimulator(cloth, cloth_cfg, action_repeat=8)
    csim.rollout(cloth.rest_q_np, acts[:, :1], candidates=cand)
    t = time.perf_counter()
    res = csim.rollout(cloth.rest_q_np, acts, candidates=cand)
    cloth_s = time.perf_counter() - t
    csim.close()
    pps = batch * n * horizon * 8 / cloth_s
    out["cloth_particle_steps_per_s"] = pps
    out["cloth_iteration_s"] = 333 * 15 * 8 * n / pps
    out["cloth_iteration_extrapolated"] = batch != 333 or horizon != 15
    out["cloth_iteration_how"] = (f"measured {batch} rollouts x {horizon} actions x 8 steps ({cloth_s:.2f} s, "
                                  f"{int(res.finite.sum())}/{batch} finite), scaled linearly to 333 x 15 x 8")
    rows.append(("cloth particle-steps/s (self-collision on)", f"{pps / 1e6:.2f} M", "target >= 2.3 M"))
    if not quick and batch < 333:
        # is the per-particle cost flat in B? one action of the full 333-rollout population
        full = BatchedSimulator(cloth, cloth_cfg, action_repeat=8)
        acts333 = rng.uniform(-1, 1, (333, 1, 4))
        t = time.perf_counter()
        full.rollout(cloth.rest_q_np, acts333, candidates=cand)
        full_s = time.perf_counter() - t
        full.close()
        out["cloth_particle_steps_per_s_full_population"] = 333 * n * 8 / full_s
        out["cloth_iteration_how"] += (f"; check: 333 rollouts x 1 action (incl. first-use allocation) ran at "
                                       f"{333 * n * 8 / full_s / 1e6:.2f} M particle-steps/s")
        rows.append(("  same, 333 rollouts x 1 action (check)", f"{333 * n * 8 / full_s / 1e6:.2f} M", ""))
    rows.append(("cloth CEM iteration (333 x 15 x 8 steps)", f"{out['cloth_iteration_s']:.1f} s",
                 "extrapolated; target <= 171 s"))

    # two cores: the same cloth population on 1 and 2 workers
    if not device.startswith("cuda"):
        tb, th = (4, 1) if quick else (8, 3)
        acts2 = rng.uniform(-1, 1, (tb, th, 4))
        times = {}
        for w in (1, 2):
            s = BatchedSimulator(cloth, cloth_cfg, action_repeat=8, workers=w)
            s.rollout(cloth.rest_q_np, acts2[:, :1], candidates=cand)
            times[w], _ = timed(lambda: s.rollout(cloth.rest_q_np, acts2, candidates=cand), 1 if quick else 2)
            s.close()
        out["two_core_speedup"] = times[1] / times[2]
        rows.append((f"two cores ({tb} cloth rollouts, 1 vs 2 workers)", f"{out['two_core_speedup']:.2f}x",
                     "target >= 1.7"))

    # NumPy, the same step, B = 32, one core each
    B = 32
    q0 = np.broadcast_to(cloth.rest_q_np, (B, n, 3)).astype(np.float32).copy()
    q0[..., 1] += rng.uniform(0, 0.002, (B, n)).astype(np.float32)
    pick = rng.choice(cand, B).astype(np.int32)
    delta = rng.uniform(-0.01, 0.01, (B, 3)).astype(np.float32)
    np_steps, wp_steps = (1, 2) if quick else (2, 4)
    for collide in (True, False):
        cfg = cloth_solver_config(self_collision=collide)
        ref = NumpyClothSolver(cloth, cfg)
        q, qd = q0, np.zeros_like(q0)
        ref.step(q, qd, pick, delta, DT)

        def run_np():
            qq, vv = q0, np.zeros_like(q0)
            for _ in range(np_steps):
                qq, vv = ref.step(qq, vv, pick, delta, DT)
        t_np, _ = timed(run_np, 1)
        t_np /= np_steps
        solver = Solver(cloth, cfg)
        s0, s1 = State.from_numpy(q0, device), State.zeros(B, n, device)
        control = Control.zeros(B, device)
        control.pick_index.assign(pick)
        control.pick_delta.assign(delta)
        solver.step(s0, s1, control, DT)

        def run_wp():
            a, b = s0, s1
            for _ in range(wp_steps):
                solver.step(a, b, control, DT)
                a, b = b, a
            wp.synchronize()
        t_wp, _ = timed(run_wp, 1)
        t_wp /= wp_steps
        tag = "" if collide else "_no_self_collision"
        out["numpy_speedup" + tag] = t_np / t_wp
        if "two_core_speedup" in out:
            out["numpy_speedup_all_cores" + tag] = t_np / t_wp * out["two_core_speedup"]
        rows.append((f"NumPy step, B=32, {'with' if collide else 'without'} self-collision",
                     f"{t_np:.3f} s vs Warp {t_wp:.3f} s", f"{t_np / t_wp:.1f}x on one core; target >= 10"))

    # Newton, self-collision off both sides, same simulated time
    sim_time = 0.02 if quick else 0.04
    newton_s, why, _ = newton_rate(device, 32, sim_time)
    cfg = cloth_solver_config(self_collision=False)
    solver = Solver(cloth, cfg)
    s0, s1 = State.from_numpy(q0, device), State.zeros(B, n, device)
    control = Control.zeros(B, device)
    solver.step(s0, s1, control, DT)
    steps = int(round(sim_time / DT))
    t = time.perf_counter()
    for _ in range(steps):
        solver.step(s0, s1, control, DT)
        s0, s1 = s1, s0
    wp.synchronize()
    ours = (time.perf_counter() - t) / (steps * DT)
    out["newton_solver"] = why
    out["newton_speedup"] = None if newton_s is None else newton_s / ours
    rows.append(("Newton 1.8, B=32, no self-collision, s per sim s",
                 "n/a" if newton_s is None else f"{newton_s:.1f} vs ours {ours:.1f}",
                 why if newton_s is None else f"{newton_s / ours:.1f}x, one core each; {why}; target >= 5"))

    cold, warm = start_times(device)
    out["cold_start_s"], out["warm_start_s"] = cold, warm
    rows.append(("cold start (empty cache) -> first rope rollout", f"{cold:.1f} s", "target <= 10 s"))
    rows.append(("warm start -> first rope rollout", f"{warm:.1f} s", "target <= 2 s"))

    width = max(len(r[0]) for r in rows)
    print(f"\nkp-warp simulator benchmark, device={device}, quick={quick}, load average {out['load_average']}")
    for name, value, note in rows:
        print(f"  {name:<{width}}  {value:>24}  {note}")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
