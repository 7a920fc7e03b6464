"""Simulator benchmark: ``python -m experiments.bench.sim [device=cpu|cuda] [quick=true] [full=true]``.

Prints a table, then one line of JSON (the last line). Every figure is taken with the
default settings (``cloth_solver_config()``, ``rope_solver_config()``), the ones that pass
the fidelity tests (``tests/test_sim_fidelity.py``). Measured on whatever else the machine
is doing: compare only ratios taken within one run. One function per figure:

- :func:`cloth_fidelity`: ``cloth_carry_mean_strain``, ``cloth_carry_p99_strain`` (worst
  action boundary), ``cloth_carry_snap_back_m``, ``cloth_one_pick_fold_cost``: the corner
  carry / one-pick diagonal fold of ``kp_warp.sim.fidelity`` on the 90 x 90 cloth: 11
  actions of 8 steps (lift, 7 at full speed, lower, release, one more).
- :func:`rope_iteration`: one paper-size rope CEM iteration, 200 rollouts x 20 actions x 2
  sim steps, all cores; median of 3.
- :func:`cloth_iteration`: one paper-size cloth CEM iteration, 100 x 100, self-collision
  on: all 333 rollouts of random actions over 3 actions x 8 sim steps (quick: 32 x 1),
  from a mid-fold state (the corner carry's state after 5 actions), scaled by the horizon
  only (x 15 / 3). No scaling in the rollout count.
- :func:`full_cloth_iteration` (``full=true`` only, about 20 min on 2 cores): one whole
  paper cloth CEM iteration, 333 rollouts x 15 actions x 8 steps of the 100 x 100 cloth
  from the flat start, actions drawn as CEM's first iteration draws them (N(0, 0.5)
  clipped to [-1, 1]), self-collision on. Nothing is scaled.
- :func:`two_core_speedup`: the same 16 cloth rollouts on 1 vs 2 workers.
- :func:`soa_speedup` (CPU): the same cloth rollouts (the mid-fold 100 x 100 cloth, and the
  sweep preset's 40 x 40) on one worker with the vectorised flat-array springs
  (``soa_springs``, the default) against the fused kernel, trials interleaved, CPU time;
  and whether the two agree bit for bit.
- :func:`numpy_speedup`: Warp's sim step over NumPy's (``kp_warp.sim.numpy_ref``: same
  algorithm and counts), cloth B = 32, one core each, with and without self-collision.
- :func:`start_times`: ``cold_start_s`` / ``warm_start_s``, a subprocess with an empty /
  warm kernel cache, from ``import warp`` to the first finished rope rollout.

``newton_speedup`` is null here: ``python -m experiments.bench.newton`` (the ``bench``
extra) measures it against Newton configured for the same corner carry (docs/sim.md).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from .timing import emit, print_table, timed


def parse_args(argv):
    """(device, quick, full) from ``key=value`` arguments (:func:`experiments.common.parse_options`)."""
    from ..common import parse_options

    opts = parse_options(argv, {"device": "cpu", "quick": False, "full": False}, __doc__)
    return opts["device"], opts["quick"], opts["full"]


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


def cloth_fidelity(device, out, rows):
    from kp_warp.sim.fidelity import corner_carry
    from kp_warp.sim.model import build_cloth
    from kp_warp.sim.solver import cloth_solver_config
    from kp_warp.tasks import diagonal_fold_scoring

    cloth = build_cloth(90, 90, device=device)
    r = corner_carry(cloth, cloth_solver_config(), *diagonal_fold_scoring(cloth)).summary()
    out.update({"cloth_carry_mean_strain": r["carry_mean_strain"], "cloth_carry_p99_strain": r["carry_p99_strain"],
                "cloth_carry_snap_back_m": r["carry_snap_back_m"], "cloth_one_pick_fold_cost": r["one_pick_fold_cost"],
                "cloth_carry_rollout_s": r["rollout_s"]})
    # The same figures in the units the docs quote them in (percent, millimetres).
    out.update({"cloth_carry_mean_strain_pct": 100 * r["carry_mean_strain"],
                "cloth_carry_p99_strain_pct": 100 * r["carry_p99_strain"],
                "cloth_carry_snap_back_mm": 1000 * r["carry_snap_back_m"]})
    rows.append(("corner carry 90 x 90: mean / p99 edge strain", f"{r['carry_mean_strain']:.2%} / "
                 f"{r['carry_p99_strain']:.1%}", "target <= 2% / <= 25%"))
    rows.append(("  released corner moves", f"{1000 * r['carry_snap_back_m']:.1f} mm", "target <= 10 mm"))
    rows.append(("  one-pick diagonal fold cost", f"{r['one_pick_fold_cost']:.4f} m", "target <= 0.025 m"))
    rows.append((f"  one rollout ({r['carry_actions']} actions x 8 steps)", f"{r['rollout_s']:.2f} s", "one core"))


def rope_iteration(device, rng, quick, out, rows):
    from kp_warp.sim.model import build_rope
    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.sim.solver import rope_solver_config

    rope = build_rope(device=device)
    sim = BatchedSimulator(rope, rope_solver_config(), action_repeat=2)
    acts = rng.uniform(-1, 1, (200, 20, 4))
    sim.rollout(rope.rest_q_np, acts)
    out["rope_iteration_s"], _ = timed(lambda: sim.rollout(rope.rest_q_np, acts), 2 if quick else 3)
    sim.close()
    rows.append(("rope CEM iteration (200 x 20 x 2 steps)", f"{out['rope_iteration_s']:.3f} s",
                 "target <= 0.1 s; paper 10.8 s"))


CANDIDATES = np.array([0, 99, 9900, 9999, 5050])
"""Picks of the random cloth rollouts: the 100 x 100 cloth's corners and centre."""


def mid_fold_state(device):
    """(N, 3) the 100 x 100 cloth half way through the corner carry (after 5 actions)."""
    from kp_warp.sim.fidelity import carry_actions
    from kp_warp.sim.model import build_cloth
    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.sim.solver import cloth_solver_config

    cloth = build_cloth(100, 100, device=device)
    acts, _, _ = carry_actions(cloth, cloth_solver_config())
    sim = BatchedSimulator(cloth, cloth_solver_config(), action_repeat=8, workers=1)
    q = sim.rollout(cloth.rest_q_np, acts[None, :5], candidates=[0]).final_q[0]
    sim.close()
    return cloth, q


def cloth_iteration(device, rng, quick, out, rows):
    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.sim.solver import cloth_solver_config

    cloth, start = mid_fold_state(device)
    n = cloth.particle_count
    batch, horizon = (32, 1) if quick else (333, 3)
    acts = rng.uniform(-1, 1, (batch, horizon, 4))
    sim = BatchedSimulator(cloth, cloth_solver_config(), action_repeat=8)
    sim.rollout(start, acts[:2, :1], candidates=CANDIDATES)
    t = time.perf_counter()
    res = sim.rollout(start, acts, candidates=CANDIDATES)
    seconds = time.perf_counter() - t
    sim.close()
    out["cloth_particle_steps_per_s"] = batch * n * horizon * 8 / seconds
    out["cloth_million_particle_steps_per_s"] = out["cloth_particle_steps_per_s"] / 1e6
    out["cloth_iteration_s"] = seconds * 15 / horizon * 333 / batch
    out["cloth_iteration_how"] = (f"measured {batch} rollouts x {horizon} actions x 8 steps from a mid-fold state "
                                  f"({seconds:.1f} s, {int(res.finite.sum())}/{batch} finite), scaled by horizon "
                                  f"only (x {15 / horizon:g})" + ("" if batch == 333 else f" and rollouts (x {333 / batch:g})"))
    rows.append(("cloth particle-steps/s (self-collision on)", f"{out['cloth_particle_steps_per_s'] / 1e6:.2f} M", ""))
    rows.append(("cloth CEM iteration (333 x 15 x 8 steps, 100 x 100)", f"{out['cloth_iteration_s']:.0f} s",
                 "target <= 171 s (paper's GPU workstation)"))
    return cloth, start


def full_cloth_iteration(device, rng, out, rows):
    from kp_warp.sim.model import build_cloth
    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.sim.solver import cloth_solver_config

    cloth = build_cloth(100, 100, device=device)
    acts = np.clip(rng.normal(0.0, np.sqrt(0.5), (333, 15, 4)), -1.0, 1.0)
    sim = BatchedSimulator(cloth, cloth_solver_config(), action_repeat=8)
    sim.rollout(cloth.rest_q_np, acts[:2, :1], candidates=CANDIDATES)
    t = time.perf_counter()
    res = sim.rollout(cloth.rest_q_np, acts, candidates=CANDIDATES)
    out["cloth_full_iteration_s"] = time.perf_counter() - t
    sim.close()
    rows.append(("full cloth CEM iteration, measured (333 x 15 x 8, flat start)",
                 f"{out['cloth_full_iteration_s']:.0f} s", f"{int(res.finite.sum())}/333 finite; target <= 171 s"))


def two_core_speedup(cloth, start, rng, quick, out, rows):
    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.sim.solver import cloth_solver_config

    acts = rng.uniform(-1, 1, (4 if quick else 16, 1, 4))
    times = {}
    for w in (1, 2):
        s = BatchedSimulator(cloth, cloth_solver_config(), action_repeat=8, workers=w)
        s.rollout(start, acts[:2], candidates=CANDIDATES)
        times[w], _ = timed(lambda: s.rollout(start, acts, candidates=CANDIDATES), 1 if quick else 2)
        s.close()
    out["two_core_speedup"] = times[1] / times[2]
    rows.append((f"two cores ({len(acts)} cloth rollouts, 1 vs 2 workers)", f"{out['two_core_speedup']:.2f}x",
                 "target >= 1.7"))


def soa_speedup(cloth, start, rng, quick, out, rows):
    import dataclasses

    from kp_warp.sim.rollout import BatchedSimulator
    from kp_warp.sim.solver import cloth_solver_config
    from kp_warp.tasks import make_task

    small = make_task("cloth_side_fold", dim=40, device=cloth.device)  # the sweep preset's cloth and solve
    cases = [("100x100", cloth, cloth_solver_config(), start, CANDIDATES),
             ("40x40", small.model, small.solver, small.start_q, np.array([0, 39, 1560, 1599]))]
    for tag, model, cfg, q0, cands in cases:
        acts = rng.uniform(-1, 1, (8 if quick else 32, 1, 4))
        sims = {flag: BatchedSimulator(model, dataclasses.replace(cfg, soa_springs=flag), action_repeat=8, workers=1)
                for flag in (True, False)}
        finals = {flag: s.rollout(q0, acts[:2], candidates=cands).final_q for flag, s in sims.items()}
        times = {True: [], False: []}
        for _ in range(1 if quick else 3):
            for flag, s in sims.items():
                t = time.process_time()
                finals[flag] = s.rollout(q0, acts, candidates=cands).final_q
                times[flag].append(time.process_time() - t)
        for s in sims.values():
            s.close()
        ratio = float(np.median(times[False]) / np.median(times[True]))
        same = bool(np.array_equal(finals[True], finals[False]))
        out[f"soa_speedup_{tag}"] = ratio
        out[f"soa_bit_identical_{tag}"] = same
        rows.append((f"vectorised springs, whole step ({len(acts)} rollouts x 1 action, {tag}, 1 worker)",
                     f"{ratio:.2f}x", f"over the fused kernel; bit-identical: {same}"))


def numpy_speedup(cloth, device, rng, quick, out, rows):
    import warp as wp

    from kp_warp.sim.numpy_ref import NumpyClothSolver
    from kp_warp.sim.rollout import DT
    from kp_warp.sim.solver import Solver, cloth_solver_config
    from kp_warp.sim.state import Control, State

    B, n = 32, cloth.particle_count
    q0 = np.broadcast_to(cloth.rest_q_np, (B, n, 3)).astype(np.float32).copy()
    q0[..., 1] += rng.uniform(0, 0.002, (B, n)).astype(np.float32)
    pick = rng.choice(CANDIDATES, B).astype(np.int32)
    delta = rng.uniform(-0.01, 0.01, (B, 3)).astype(np.float32)
    wp_steps = 1 if quick else 2
    for collide in (True, False):
        cfg = cloth_solver_config(self_collision=collide)
        ref = NumpyClothSolver(cloth, cfg)
        t_np, _ = timed(lambda: ref.step(q0, np.zeros_like(q0), pick, delta, DT), 1)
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
        rows.append((f"NumPy step, B=32, {'with' if collide else 'without'} self-collision",
                     f"{t_np:.2f} s vs Warp {t_wp:.2f} s", f"{t_np / t_wp:.1f}x on one core; target >= 10"))


def main(argv=None):
    device, quick, full = parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from kp_warp.sim.rollout import default_workers, load_kernels

    if device == "cuda":
        device = "cuda:0"
    if device.startswith("cuda") and not wp.is_cuda_available():
        raise SystemExit("device=cuda asked, but no CUDA device is present")
    load_kernels(device)
    rng = np.random.default_rng(0)
    rows = []
    out = {"device": device, "quick": quick, "workers": default_workers(device),
           "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}
    cloth_fidelity(device, out, rows)
    rope_iteration(device, rng, quick, out, rows)
    cloth, start = cloth_iteration(device, rng, quick, out, rows)
    if full:
        full_cloth_iteration(device, rng, out, rows)
    if not device.startswith("cuda"):
        two_core_speedup(cloth, start, rng, quick, out, rows)
        soa_speedup(cloth, start, rng, quick, out, rows)
    numpy_speedup(cloth, device, rng, quick, out, rows)
    out["newton_speedup"] = None
    out["newton_solver"] = "measured by python -m experiments.bench.newton"
    out["cold_start_s"], out["warm_start_s"] = start_times(device)
    rows.append(("cold start (empty cache) -> first rope rollout", f"{out['cold_start_s']:.1f} s", "target <= 10 s"))
    rows.append(("warm start -> first rope rollout", f"{out['warm_start_s']:.1f} s", "target <= 2 s"))

    print_table(f"kp-warp simulator benchmark, device={device}, quick={quick}, load average {out['load_average']}",
                rows)
    return emit(out)


if __name__ == "__main__":
    main()
