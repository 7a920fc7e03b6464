"""Roofline of the cloth step: ``python -m experiments.bench.roofline [dim=100] [batches=1,64]
[quick=false] [instructions=false] [variants=false]``.

What one sim step of ``cloth_solver_config()`` costs against what this CPU can do, on one
core (workers=1; every figure is per core). Prints tables, then one line of JSON (the last).

- Counts (:func:`step_counts`): flops, square roots, divisions and bytes per particle of
  each kernel launch of a substep, counted by hand from ``kernels/`` (:data:`FLOP_RULE`),
  and their sum per particle-substep.
- Peaks (:func:`cpu_peaks`, :func:`memory_bandwidth`): C loops of independent instructions
  (built with ``cc``) for the clock, the scalar and 256-bit float throughput and the
  divide / square-root unit; NumPy copies for the memory and L2 bandwidth.
- Achieved (:func:`kernel_times`): each launch of the substep timed on its own at each
  batch B (at B = 1 an instance's arrays fit in L2; at B = 64 the step's arrays take about
  60 MB, past the 32 MB L3), from a state part way through the corner carry; and whole
  steps at the smallest B, as a check on the sum.
- Limits: particle-substeps/s under each peak, against the achieved rate.
- ``instructions=true`` (needs ``cc`` and ``valgrind``): instructions executed per spring
  particle-iteration, counted by callgrind in the fused spring kernel's compiled object,
  called from a C harness (:data:`HARNESS_C`, which assumes Warp 1.20's ``array_t``).
- ``variants=true``: the fused spring kernel compiled with other Warp / LLVM options
  (:func:`variants`), each checked for bit-identity with the shipped one and timed against
  it in alternation (and counted, with ``instructions=true``).

Times are the launching thread's CPU time (``time.thread_time``; a CPU launch runs on the
calling thread): the machine is shared, and wall time counts the slices other processes
take. Each figure is the median of several short trials, with the best beside it; the
JSON's ``machine`` holds the load average. ``quick=true`` is a smoke run on a 12 x 12 cloth.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .timing import emit, machine, print_table, timed
from ..common import parse_options

DEFAULTS = {"dim": 100, "batches": [1, 64], "quick": False, "instructions": False, "variants": False}

FLOP_RULE = ("an add, subtract, multiply, divide or square root is one flop; compares, min / max, "
             "negation and integer work are none. Divisions and square roots are also counted on "
             "their own: each holds the one divide / square-root unit for several cycles")

PAPER_ROLLOUT_STEPS = 333 * 15 * 8
"""Sim steps of one paper cloth CEM iteration: 333 rollouts x 15 actions x 8 steps."""


# ---------------------------------------------------------------------------------------
# Counts, by hand from kernels/ (per particle and launch)

def spring_counts(springs_per_particle: float, compliant_kinds: int, iterations: int) -> dict:
    """:func:`kernels.springs.solve_grid_springs_fused`, one launch (``iterations``
    Jacobi iterations of :func:`kernels.springs.grid_springs_update`).

    Per gathered spring (:func:`kernels.springs.grid_spring` and its caller): d = xi - xj
    (3), |d| (3 mul, 2 add, 1 sqrt), l - L (1), k wi (l - L) (2), wi + wj + alpha (2),
    (...) l (1), the division (1), d * s (3), dx += (3), count += (1): 23 flops, 1 sqrt,
    1 div. Per particle: the three alpha = compliance / h^2 (3), ``compliant_count`` of
    each kind with compliance (2 w, + alpha, the division: 3), relaxation / count (1 div),
    dx * s (3), xi + (3): 10 + 3 per compliant kind.

    Bytes: the launch reads q_in once and writes q_out and the scratch (36); one
    instance's three arrays (360 KB at 100 x 100) stay in L2 across its iterations, so the
    neighbour reads (12 B and 4 B of inverse mass per spring) are cache hits ("touched").
    """
    per_iteration = 23 * springs_per_particle + 10 + 3 * compliant_kinds
    return {"flops": iterations * per_iteration, "sqrt": iterations * springs_per_particle,
            "div": iterations * (springs_per_particle + 1 + compliant_kinds), "bytes": 36.0,
            "touched": iterations * (12 + 16 * springs_per_particle + 4 + 12)}


def soa_spring_counts(iterations: int) -> dict:
    """:func:`kernels.springs_soa.launch_solve_springs_soa`, one call: the pack, ``iterations``
    launches of :func:`kernels.springs_soa.solve_grid_springs_soa`, the unpack.

    The vectorised kernel evaluates all 12 grid springs of every particle and masks the
    missing ones with selects, so it does :func:`spring_counts`'s 23 flops, 1 sqrt and 1
    div for each of the 12 (not the 11.8 a 100 x 100 grid has on average). Per particle:
    the three alpha (3), every family's count share computed and selected (3 each: 9, and
    3 div), relaxation / count (1 div), g * r (3), xi + (3): 19 flops, 4 div.

    Bytes: the pack reads the vec3 and the inverse mass and writes x, y, z, w (32); each
    iteration reads x, y, z, w and the mask and writes x, y, z (32); the unpack reads 12 and
    writes 12. The neighbours' reads (16 B a spring) are cache hits ("touched").
    """
    per_iteration = 23 * 12 + 19
    return {"flops": iterations * per_iteration, "sqrt": iterations * 12.0, "div": iterations * 16.0,
            "bytes": 32.0 + 24.0 + 32.0 * iterations, "touched": 56.0 + iterations * (32 + 16 * 12)}


INTEGRATE = {"flops": 17, "sqrt": 0, "div": 0, "bytes": 40, "touched": 40}
""":func:`kernels.integration.integrate_particles`: g h (3), v + (3), damping h (1), 1 - (1),
* (3), v h (3), x + (3); reads q, qd and the inverse mass, writes the prediction."""

UPDATE = {"flops": 23, "sqrt": 1, "div": 4, "bytes": 48, "touched": 48}
""":func:`kernels.integration.update_velocities` for a particle on the ground and sliding (the
most work): pen (1), tangential slip (2), its length (3 mul, 2 add, 1 sqrt), mu pen (1),
lim / lt (1 div), x - dt s (6), v = (x - x0) / h (3 sub, 3 div); off the ground only the
last: 7 flops, 3 div. Reads two positions, writes a position and a velocity."""


def contact_counts(model, config) -> dict:
    """One self-collision pass, :mod:`kernels.contact` (shift, grid build, query), for a
    flat cloth: a query visits the 2 x 2 cells around the particle (cells are
    ``CELL_FACTOR`` query radii wide), 4 (w / s)^2 candidates; each costs the grid-space
    distance test (8 flops), and the few within the radius (the rest-shape neighbours)
    the distance and rest-exclusion tests (16 more); the particle's sums 9. The shift
    adds the slot offset (6). Folded layers add candidates and contacts (about 40 flops
    each), so this is the least a pass costs. Bytes: shift 24, query 48 (q, the last
    pass's q, the particle's grid point, the result); the grid build's sort is integer work
    and is not counted; candidates' reads are cache hits ("touched", 12 B each)."""
    from kp_warp.kernels.contact import CELL_FACTOR

    spacing = float(model.grid_springs.rest_length[0])
    radius = config.collision_distance * (1.0 + config.collision_margin)
    candidates = 4.0 * (CELL_FACTOR * radius / spacing) ** 2
    reach = int(radius / spacing) + 1
    within = sum(1 for r in range(-reach, reach + 1) for c in range(-reach, reach + 1)
                 if (r or c) and spacing * np.hypot(r, c) < radius)
    return {"flops": 6 + 8 * candidates + 16 * within + 9, "sqrt": 0, "div": 0, "bytes": 72,
            "touched": 72 + 12 * candidates, "candidates": candidates}


def contact_passes(config) -> int:
    """Self-collision passes per sim step (every ``collision_every``-th substep and the last)."""
    if not config.self_collision:
        return 0
    return sum(1 for s in range(config.substeps)
               if (s + 1) % config.collision_every == 0 or s == config.substeps - 1)


def step_counts(model, config) -> dict:
    """Per-launch counts (per particle) of every kernel of a substep on the CPU, with launches
    per substep, and their sum per particle-substep (key ``"substep"``). The springs are
    one launcher call per substep: the vectorised flat-array path (``springs_soa``) when
    ``config.soa_springs``, else the fused kernel."""
    g = model.grid_springs
    adj = model.adj_offset.numpy()
    per_particle = float(np.mean(np.diff(adj)))
    compliant = sum(1 for k, a in zip(g.stiffness, g.compliance) if k > 0 and a > 0)
    if config.soa_springs:  # the CPU's default spring path (kp_warp.sim.solver.Solver.step)
        spring_row = ("springs_soa", soa_spring_counts(config.iterations))
    else:
        spring_row = ("solve_grid_springs_fused", spring_counts(per_particle, compliant, config.iterations))
    rows = {
        "integrate_particles": dict(INTEGRATE, launches=1.0),
        spring_row[0]: dict(spring_row[1], launches=1.0),
        "self_collision": dict(contact_counts(model, config), launches=contact_passes(config) / config.substeps),
        "update_velocities": dict(UPDATE, launches=1.0),
    }
    total = {k: sum(r[k] * r["launches"] for r in rows.values()) for k in ("flops", "sqrt", "div", "bytes", "touched")}
    return {"kernels": rows, "substep": total, "springs_per_particle": per_particle}


# ---------------------------------------------------------------------------------------
# Peaks

PEAKS_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static double now(void) { struct timespec t; clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
#define R8(x) x x x x x x x x
#define FMA12(op, r) op " " r "12," r "13," r "0\n\t" op " " r "12," r "13," r "1\n\t" op " " r "12," r "13," r "2\n\t" \
    op " " r "12," r "13," r "3\n\t" op " " r "12," r "13," r "4\n\t" op " " r "12," r "13," r "5\n\t" \
    op " " r "12," r "13," r "6\n\t" op " " r "12," r "13," r "7\n\t" op " " r "12," r "13," r "8\n\t" \
    op " " r "12," r "13," r "9\n\t" op " " r "12," r "13," r "10\n\t" op " " r "12," r "13," r "11\n\t"
#define CLOBBER "xmm0","xmm1","xmm2","xmm3","xmm4","xmm5","xmm6","xmm7","xmm8","xmm9","xmm10","xmm11"
int main(int argc, char **argv) {
  long n = atol(argv[1]), i; double t; long a = 0;
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(R8("add $1, %0\n\t") : "+r"(a)); t = now() - t;
  printf("clock_hz %g\n", 8.0 * n / t);  /* dependent adds: one a cycle */
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(
    "vaddss %%xmm12,%%xmm0,%%xmm0\n\tvmulss %%xmm13,%%xmm6,%%xmm6\n\tvaddss %%xmm12,%%xmm1,%%xmm1\n\tvmulss %%xmm13,%%xmm7,%%xmm7\n\t"
    "vaddss %%xmm12,%%xmm2,%%xmm2\n\tvmulss %%xmm13,%%xmm8,%%xmm8\n\tvaddss %%xmm12,%%xmm3,%%xmm3\n\tvmulss %%xmm13,%%xmm9,%%xmm9\n\t"
    "vaddss %%xmm12,%%xmm4,%%xmm4\n\tvmulss %%xmm13,%%xmm10,%%xmm10\n\tvaddss %%xmm12,%%xmm5,%%xmm5\n\tvmulss %%xmm13,%%xmm11,%%xmm11\n\t"
    ::: CLOBBER); t = now() - t;
  printf("scalar_addmul_flops %g\n", 12.0 * n / t);
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(FMA12("vfmadd231ss", "%%xmm") ::: CLOBBER); t = now() - t;
  printf("scalar_fma_flops %g\n", 24.0 * n / t);
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(FMA12("vfmadd231ps", "%%ymm") ::: CLOBBER); t = now() - t;
  printf("vector_fma_flops %g\n", 12.0 * 16 * n / t);
  n /= 4;
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(R8("vsqrtss %%xmm12,%%xmm12,%%xmm0\n\t") ::: "xmm0"); t = now() - t;
  printf("sqrtss_per_s %g\n", 8.0 * n / t);
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(R8("vdivss %%xmm13,%%xmm12,%%xmm0\n\t") ::: "xmm0"); t = now() - t;
  printf("divss_per_s %g\n", 8.0 * n / t);
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(R8("vsqrtss %%xmm12,%%xmm12,%%xmm0\n\tvdivss %%xmm13,%%xmm12,%%xmm1\n\t") ::: "xmm0", "xmm1"); t = now() - t;
  printf("sqrt_div_pairs_per_s %g\n", 8.0 * n / t);
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(R8("vsqrtps %%ymm12,%%ymm0\n\t") ::: "xmm0"); t = now() - t;
  printf("sqrtps_per_s %g\n", 8.0 * n / t);
  t = now(); for (i = 0; i < n; i++) __asm__ volatile(R8("vdivps %%ymm13,%%ymm12,%%ymm0\n\t") ::: "xmm0"); t = now() - t;
  printf("divps_per_s %g\n", 8.0 * n / t);
  return (int)(a & 1);
}
"""
"""x86-64 with AVX2 and FMA only; each loop's instructions are independent, so it runs at
the unit's throughput. The rates are per second of the thread's CPU time."""


def _build_c(source: str, out: Path, *objects: str, flags=("-O2", "-march=native")) -> Path | None:
    cc = shutil.which("cc")
    if cc is None:
        return None
    src = out.with_suffix(".c")
    src.write_text(source)
    done = subprocess.run([cc, *flags, "-no-pie", "-o", str(out), str(src), *objects, "-lm"], capture_output=True, text=True)
    return out if done.returncode == 0 else None


def cpu_peaks(loops: int) -> dict | None:
    """Clock (Hz) and throughputs (per CPU second) of one core, or None without ``cc`` or
    on a CPU the loops do not build for (they need AVX2 and FMA)."""
    with tempfile.TemporaryDirectory() as tmp:
        exe = _build_c(PEAKS_C, Path(tmp) / "peaks")
        if exe is None:
            return None
        out = subprocess.run([str(exe), str(loops)], capture_output=True, text=True)
    if out.returncode > 1:
        return None
    peaks = {k: float(v) for k, v in (line.split() for line in out.stdout.splitlines())}
    clock = peaks["clock_hz"]
    peaks.update({"scalar_flops_per_cycle": peaks["scalar_addmul_flops"] / clock,
                  "vector_flops_per_cycle": peaks["vector_fma_flops"] / clock,
                  "sqrtss_cycles": clock / peaks["sqrtss_per_s"], "divss_cycles": clock / peaks["divss_per_s"]})
    return peaks


def memory_bandwidth(big_bytes: int, small_bytes: int = 192 << 10) -> dict:
    """Copy bandwidth, bytes read + written per CPU second (a write-allocate read is not
    counted): a ``big_bytes`` array (DRAM) and a ``small_bytes`` one (source and copy in
    L2), best of a few."""
    out = {}
    for key, size, reps in (("dram_copy_bytes_per_s", big_bytes, 1), ("l2_copy_bytes_per_s", small_bytes, 400)):
        a = np.ones(size // 4, np.float32)
        # 512 B off the source's alignment: two arrays at the same address mod 4 KiB make
        # every load wait on a store to the other (a 128 KB copy read 5 GB/s, 256 KB 62 GB/s)
        b = np.empty(size // 4 + 256, np.float32)[128:128 + size // 4]
        np.copyto(b, a)

        def run():
            for _ in range(reps):
                np.copyto(b, a)
        best = min(timed(run, 3, clock=time.thread_time)[1])
        out[key] = 2.0 * size * reps / best
    return out


# ---------------------------------------------------------------------------------------
# Achieved

def carry_state(model, config, actions: int):
    """(N, 3) positions and velocities after the corner carry's first ``actions`` actions."""
    from kp_warp.sim.fidelity import carry_actions
    from kp_warp.sim.rollout import BatchedSimulator

    acts, _, _ = carry_actions(model, config)
    sim = BatchedSimulator(model, config, action_repeat=8, workers=1)
    res = sim.rollout(model.rest_q_np, acts[None, :actions], candidates=[0])
    sim.close()
    return res.final_q[0], res.final_qd[0]


def _median_best(fn, trials: int, reps: int) -> tuple[float, float]:
    """(median, best) CPU seconds of one call of ``fn`` over ``trials`` trials of ``reps``."""
    def run():
        for _ in range(reps):
            fn()
    _, times = timed(run, trials, clock=time.thread_time)
    return float(np.median(times)) / reps, float(min(times)) / reps


def kernel_times(model, config, q, qd, batch: int, trials: int, budget_s: float) -> dict:
    """CPU seconds per launch (median, best) of each kernel of a substep at ``batch``
    instances of the state (q, qd), each launch on its own; the springs by each of their
    three paths: vectorised flat arrays (the default), fused, and ``iterations`` separate
    launches (``fused_springs=False, soa_springs=False``)."""
    import warp as wp

    from kp_warp.kernels import contact, integration, springs, springs_soa
    from kp_warp.sim.solver import Solver
    from kp_warp.sim.state import Control, State

    n = model.particle_count
    solver = Solver(model, config)
    (a, b, scratch), collider = solver._buffers(batch)  # the step's own scratch and hash grid
    soa = solver._soa_buffers(batch)
    s0 = State.from_numpy(np.broadcast_to(q, (batch, n, 3)), model.device, np.broadcast_to(qd, (batch, n, 3)))
    s1 = State.zeros(batch, n, model.device)
    control = Control.zeros(batch, model.device)
    h = 0.01 / config.substeps
    launches = {
        "integrate_particles": lambda: integration.launch_integrate(model, solver, s0, control, a, h, 1.0 / config.substeps),
        "springs_soa": lambda: springs_soa.launch_solve_springs_soa(model, solver, s0.particle_q, control, soa, b, h,
                                                                     config.iterations),
        "solve_grid_springs_fused": lambda: springs.launch_solve_springs_fused(model, solver, s0.particle_q, control,
                                                                               scratch, b, h, config.iterations),
        "self_collision": lambda: contact.launch_self_collision(model, solver, collider, s0.particle_q,
                                                                s0.particle_q, control, b),
        "update_velocities": lambda: integration.launch_update_velocities(model, solver, s0, a, s1, h),
        "springs, one launch per iteration": lambda: [springs.launch_solve_springs(model, solver, s0.particle_q,
                                                                                   control, b, h)
                                                      for _ in range(config.iterations)],
    }
    out = {}
    for name, fn in launches.items():
        fn()
        wp.synchronize()
        t0 = time.thread_time()
        fn()
        one = max(time.thread_time() - t0, 1e-6)
        reps = max(1, int(budget_s / trials / one))
        out[name] = _median_best(fn, trials, reps)
    return out


def step_time(model, config, q, qd, batch: int, trials: int) -> tuple[float, float]:
    """CPU seconds (median, best) of one whole sim step (``Solver.step``) at ``batch``."""
    from kp_warp.sim.solver import Solver
    from kp_warp.sim.state import Control, State

    n = model.particle_count
    solver = Solver(model, config)
    s0 = State.from_numpy(np.broadcast_to(q, (batch, n, 3)), model.device, np.broadcast_to(qd, (batch, n, 3)))
    s1 = State.zeros(batch, n, model.device)
    control = Control.zeros(batch, model.device)
    solver.step(s0, s1, control, 0.01)  # from the same state every time: s0 is only read
    return _median_best(lambda: solver.step(s0, s1, control, 0.01), trials, 1)


# ---------------------------------------------------------------------------------------
# Instructions (callgrind) and compile variants of the fused spring kernel

HARNESS_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include <stdint.h>
#include <math.h>
typedef struct { void *data, *grad; int shape[4], strides[4]; uint16_t ndim, flags; } arr;  /* wp::array_t */
typedef struct { float v[3]; } vec3;
typedef struct { arr q, inv_mass, pick; int cols, rows; vec3 rest, stiff, comp; float relax, inv_h2; int iters; arr scratch, out; } args_t;
typedef struct { uint32_t shape[1]; size_t size, coord_mult; } bounds_t;  /* wp::launch_bounds_t<1> */
int _wp_isnan(float x) { return isnan(x); }
void FN(bounds_t *, args_t *);
static arr a2(void *p, int n) { arr a = {p, 0, {1, n, 0, 0}, {n * 12, 12, 0, 0}, 2, 0}; return a; }
static arr a1(void *p, int n, int e) { arr a = {p, 0, {n, 0, 0, 0}, {e, 0, 0, 0}, 1, 0}; return a; }
int main(int argc, char **argv) {
  int rows = atoi(argv[1]), cols = atoi(argv[2]), iters = atoi(argv[3]), reps = atoi(argv[10]), n = rows * cols, pick = -1;
  float *q = malloc(n * 12), *sc = malloc(n * 12), *out = malloc(n * 12), *w = malloc(n * 4);
  float s = atof(argv[4]);
  for (int i = 0; i < n; i++) { w[i] = 1.0f; q[3*i] = (i % cols) * s; q[3*i+1] = 0.005f + 1e-4f * (i % 7); q[3*i+2] = (i / cols) * s; }
  args_t a = {a2(q, n), a1(w, n, 4), a1(&pick, 1, 4), cols, rows, {{s, s * 1.41421356f, 2 * s}},
              {{atof(argv[5]), atof(argv[6]), atof(argv[7])}}, {{0, 0, atof(argv[8])}}, 1.65f, atof(argv[9]), iters, a2(sc, n), a2(out, n)};
  bounds_t d = {{1}, 1, 1};
  for (int r = 0; r < reps; r++) FN(&d, &a);
  printf("%g\n", out[3 * (n / 2) + 1]);
  return 0;
}
"""
"""Calls a compiled :func:`kernels.springs.solve_grid_springs_fused` on one flat instance, so
that callgrind counts its instructions without Python's. The structs copy Warp 1.20's
``array_t`` and ``launch_bounds_t``; ``_wp_isnan`` is the one symbol the object needs."""


def kernel_object(kernel) -> Path | None:
    """The compiled CPU object of ``kernel``'s module in the kernel cache, or None."""
    import warp as wp

    # CPU launches run with block_dim 1, and the cached module's name carries its hash
    d = Path(wp.config.kernel_cache_dir) / kernel.module.get_module_identifier(block_dim=1)
    objs = sorted(d.glob("*.o"), key=lambda p: p.stat().st_mtime) if d.is_dir() else []
    return objs[-1] if objs else None


def instructions_per_particle_iteration(kernel, model, config) -> float | None:
    """Instructions executed per particle-iteration by ``kernel`` (a compiled copy of
    :func:`kernels.springs.solve_grid_springs_fused`), from callgrind: one launch's count,
    the difference of two runs of the harness (2 and 1 launches). None without the tools."""
    obj = kernel_object(kernel)
    if obj is None or shutil.which("valgrind") is None or shutil.which("nm") is None:
        return None
    symbol = f"{kernel.get_mangled_name()}_cpu_forward"
    if symbol not in subprocess.run(["nm", str(obj)], capture_output=True, text=True).stdout.split():
        return None
    g = model.grid_springs
    h = 0.01 / config.substeps
    with tempfile.TemporaryDirectory() as tmp:
        exe = _build_c(HARNESS_C, Path(tmp) / "harness", str(obj), flags=("-O2", f"-DFN={symbol}"))
        if exe is None:
            return None
        counts = []
        for reps in (1, 2):
            args = [g.rows, g.cols, config.iterations, g.rest_length[0], *g.stiffness, g.compliance[2],
                    1.0 / (h * h), reps]
            run = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out", str(exe),
                                  *[str(x) for x in args]], capture_output=True, text=True)
            found = re.search(r"refs:\s+([\d,]+)", run.stderr)
            if run.returncode != 0 or found is None:
                return None
            counts.append(int(found.group(1).replace(",", "")))
    return (counts[1] - counts[0]) / (g.rows * g.cols * config.iterations)


@contextlib.contextmanager
def _quiet_stderr():
    """Silence file descriptor 2 (the embedded compiler's warnings under -ffast-math)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def variants() -> dict:
    """Module options to compile the fused spring kernel with: None is the shipped kernel."""
    import warp as wp

    flags = wp.config.cpu_compiler_flags or "-march=native"
    return {
        "shipped": None,
        "fast_math option": {"fast_math": True},
        "optimization_level 3": {"optimization_level": 3},
        "-ffp-contract=fast": {"cpu_compiler_flags": flags + " -ffp-contract=fast"},
        "-ffast-math": {"cpu_compiler_flags": flags + " -ffast-math"},
        "-ffast-math -mrecip=all": {"cpu_compiler_flags": flags + " -ffast-math -mrecip=all"},
    }


def compare_variants(model, config, q, rounds: int, count_instructions: bool) -> dict:
    """Each of :func:`variants` at B = 1: bit-identical to the shipped kernel's result?
    CPU seconds per launch (median, best over ``rounds`` rounds that alternate the
    variants), and instructions per particle-iteration when asked."""
    import warp as wp

    from kp_warp.kernels import springs

    g = model.grid_springs
    h = 0.01 / config.substeps
    n = model.particle_count
    q_in = wp.array(q[None], dtype=wp.vec3, device=model.device)
    scratch, out = wp.zeros_like(q_in), wp.zeros_like(q_in)
    pick = wp.full(1, -1, dtype=int, device=model.device)
    inputs = [q_in, model.inv_mass, pick, g.cols, g.rows, wp.vec3(*g.rest_length), wp.vec3(*g.stiffness),
              wp.vec3(*g.compliance), config.relaxation, 1.0 / (h * h), config.iterations]
    kernels, results = {}, {}
    for name, options in variants().items():
        k = springs.solve_grid_springs_fused
        if options is not None:
            key = "fused_" + re.sub(r"\W+", "_", name).strip("_")
            k = wp.kernel(k.func, enable_backward=False, module="unique", module_options=options, name=key)
        with _quiet_stderr():
            wp.load_module(k.module, device=model.device)
        wp.launch(k, dim=1, inputs=inputs, outputs=[scratch, out], device=model.device)
        kernels[name], results[name] = k, out.numpy().copy()
    times = {name: [] for name in kernels}
    reps = max(1, int(2e5 / n))
    for _ in range(rounds):
        for name, k in kernels.items():
            times[name].append(_median_best(lambda: wp.launch(k, dim=1, inputs=inputs, outputs=[scratch, out],
                                                              device=model.device), 1, reps)[0])
    ref = results["shipped"]
    table = {}
    for name, k in kernels.items():
        table[name] = {"bit_identical": bool(np.array_equal(results[name], ref)),
                       "max_abs_diff_m": float(np.abs(results[name] - ref).max()),
                       "s_per_launch": float(np.median(times[name])), "best_s_per_launch": float(min(times[name])),
                       "instructions_per_particle_iteration":
                           instructions_per_particle_iteration(k, model, config) if count_instructions else None}
    return table


# ---------------------------------------------------------------------------------------

DISPATCH_WIDTH = 6
"""Instructions (macro-ops) a Zen 3 core dispatches per cycle at most."""


def limits(counts: dict, peaks: dict | None, bandwidth: dict, spring_instructions: float | None = None) -> dict:
    """Particle-substeps per CPU second that each peak allows the step's counts;
    ``spring_instructions`` (instructions per particle-substep of the spring launches) adds
    the dispatch bound of the springs alone."""
    c = counts["substep"]
    out = {"memory": bandwidth["dram_copy_bytes_per_s"] / c["bytes"]}
    if peaks:
        out.update({
            "scalar_flops": peaks["scalar_addmul_flops"] / c["flops"],
            "vector_flops": peaks["vector_fma_flops"] / c["flops"],
            "scalar_div_sqrt": 1.0 / (c["sqrt"] / peaks["sqrtss_per_s"] + c["div"] / peaks["divss_per_s"]),
            "vector_div_sqrt": 8.0 / (c["sqrt"] / peaks["sqrtps_per_s"] + c["div"] / peaks["divps_per_s"]),
        })
        if spring_instructions:
            out["dispatch_springs_only"] = DISPATCH_WIDTH * peaks["clock_hz"] / spring_instructions
    return out


def main(argv=None):
    opts = parse_options(argv, DEFAULTS, __doc__)
    quick = opts["quick"]
    dim = 12 if quick else opts["dim"]
    batches = [1, 2] if quick else opts["batches"]
    if not batches:
        raise SystemExit("error: batches is empty")
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from kp_warp.sim.model import build_cloth
    from kp_warp.sim.rollout import load_kernels
    from kp_warp.sim.solver import cloth_solver_config

    load_kernels("cpu")
    model = build_cloth(dim, dim)
    config = cloth_solver_config()
    counts = step_counts(model, config)
    peaks = cpu_peaks(200_000 if quick else 20_000_000)
    bandwidth = memory_bandwidth((4 << 20) if quick else (256 << 20))
    q, qd = carry_state(model, config, 1 if quick else 3)
    trials, budget = (3, 0.05) if quick else (7, 0.5)
    measured = {b: kernel_times(model, config, q, qd, b, trials if b <= 4 else 3, budget) for b in batches}
    step = step_time(model, config, q, qd, min(batches), trials)

    n = model.particle_count
    sub = counts["substep"]
    rows = [(name, f"{r['launches']:.3g}", f"{r['flops']:.0f} flops ({r['sqrt']:.1f} sqrt, {r['div']:.1f} div), "
             f"{r['bytes']:.0f} B (touched {r['touched']:.0f} B)") for name, r in counts["kernels"].items()]
    rows.append(("per particle-substep", "",
                 f"{sub['flops']:.0f} flops ({sub['sqrt']:.1f} sqrt, {sub['div']:.1f} div), "
                 f"{sub['bytes']:.0f} B (touched {sub['touched']:.0f} B): {sub['flops'] / sub['bytes']:.1f} flop/B"))
    print_table(f"Counts per particle per launch, {dim} x {dim}, {config.substeps} substeps x {config.iterations} "
                f"iterations, {contact_passes(config)} contact passes per step ({FLOP_RULE})", rows)

    rows = [(k, f"{v:.4g}", "") for k, v in (peaks or {}).items()]
    rows += [(k, f"{v / 1e9:.1f} GB/s", "") for k, v in bandwidth.items()]
    print_table("Peaks of one core (per CPU second)" + ("" if peaks else ": no cc, flop peaks skipped"), rows)

    import dataclasses

    fused_row = "solve_grid_springs_fused"
    fused_counts = step_counts(model, dataclasses.replace(config, soa_springs=False))["kernels"][fused_row]
    achieved = {}
    rows = []
    for b, times in measured.items():
        per_ps = sum(counts["kernels"][k]["launches"] * times[k][0] for k in counts["kernels"]) / (b * n)
        best_ps = sum(counts["kernels"][k]["launches"] * times[k][1] for k in counts["kernels"]) / (b * n)
        achieved[b] = {"particle_substeps_per_s": 1.0 / per_ps, "best_particle_substeps_per_s": 1.0 / best_ps,
                       "flops_per_s": sub["flops"] / per_ps, "bytes_per_s": sub["bytes"] / per_ps, "kernels": {}}
        for k, (med, best) in times.items():
            # the springs' other paths: the fused kernel's counts (the unfused launches do its
            # arithmetic; their bytes are not counted)
            r = counts["kernels"].get(k, dict(fused_counts, bytes=fused_counts["bytes"] if k == fused_row else float("nan")))
            share = r["launches"] * med / (b * n) / per_ps if k in counts["kernels"] else None
            achieved[b]["kernels"][k] = {"ns_per_particle": 1e9 * med / (b * n),
                                         "best_ns_per_particle": 1e9 * best / (b * n),
                                         "flops_per_s": r["flops"] * b * n / med,
                                         "bytes_per_s": r["bytes"] * b * n / med if k in counts["kernels"] else None,
                                         "share_of_step": share}
            rows.append((f"B={b} {k}", f"{1e9 * med / (b * n):.1f} ns/particle",
                         f"best {1e9 * best / (b * n):.1f}; {r['flops'] * b * n / med / 1e9:.2f} GFLOP/s"
                         + (f", {r['bytes'] * b * n / med / 1e9:.2f} GB/s, {share:.0%} of the step" if share else "")))
        rows.append((f"B={b} step (sum of launches)", f"{1e-6 / per_ps:.2f} M particle-substeps/s",
                     f"best {1e-6 / best_ps:.2f}; {sub['flops'] / per_ps / 1e9:.2f} GFLOP/s, "
                     f"{sub['bytes'] / per_ps / 1e9:.2f} GB/s"))
    step_ps = step[0] / (min(batches) * n * config.substeps)
    rows.append((f"B={min(batches)} whole Solver.step", f"{1e-6 / step_ps:.2f} M particle-substeps/s",
                 f"best {min(batches) * n * config.substeps / step[1] / 1e6:.2f}"))
    print_table("Achieved, one core (CPU time; median of trials, best beside it)", rows)

    count_instructions = opts["instructions"]
    ipi = None
    if count_instructions:
        from kp_warp.kernels import springs

        ipi = instructions_per_particle_iteration(springs.solve_grid_springs_fused, model, config)
        print_table("Fused spring kernel, callgrind", [("instructions per particle-iteration",
                                                         "n/a" if ipi is None else f"{ipi:.0f}", "")])
    bounds = limits(counts, peaks, bandwidth, ipi and ipi * config.iterations)
    worst = max(batches)
    rate = achieved[worst]["particle_substeps_per_s"]
    total = PAPER_ROLLOUT_STEPS * config.substeps * n
    rows = [(k, f"{v / 1e6:.2f} M/s", f"achieved (B={worst}) {rate / v:.0%} of it; paper iteration on 2 cores at it: "
             f"{total / (2 * v):.0f} s") for k, v in sorted(bounds.items(), key=lambda kv: kv[1])]
    rows.append(("achieved", f"{rate / 1e6:.2f} M/s", f"paper iteration on 2 cores at it: {total / (2 * rate):.0f} s "
                 "(target 171 s)"))
    vector_note = ("; the springs run as 8-lane vector code (springs_soa), so the scalar rows bound the rest of "
                   "the step, not the whole" if config.soa_springs else "")
    print_table(f"Limits, particle-substeps per second of one core ({n} particles; a paper iteration is "
                f"{total:.3g} particle-substeps{vector_note})", rows)

    out = {"dim": dim, "batches": batches, "config": {"substeps": config.substeps, "iterations": config.iterations,
                                                      "contact_passes_per_step": contact_passes(config)},
           "counts": counts, "peaks": peaks, "bandwidth": bandwidth,
           "achieved": {str(b): v for b, v in achieved.items()},
           "step_s": {"batch": min(batches), "median": step[0], "best": step[1],
                      "particle_substeps_per_s": 1.0 / step_ps},
           "limits_particle_substeps_per_s": bounds,
           "paper_iteration_s_on_2_cores": {k: total / (2 * v) for k, v in {**bounds, "achieved": rate}.items()}}
    out["instructions_per_particle_iteration"] = ipi
    if opts["variants"]:
        table = compare_variants(model, config, q, 3 if quick else 9, count_instructions)
        out["variants"] = table
        base = table["shipped"]["s_per_launch"]
        print_table("Fused spring kernel compiled other ways (B = 1, alternated)", [
            (name, f"{base / v['s_per_launch']:.2f}x",
             f"best {table['shipped']['best_s_per_launch'] / v['best_s_per_launch']:.2f}x"
             f"; {'bit-identical' if v['bit_identical'] else 'differs by %.1e m' % v['max_abs_diff_m']}"
             + ("" if v["instructions_per_particle_iteration"] is None
                else f"; {v['instructions_per_particle_iteration']:.0f} instructions per particle-iteration"))
            for name, v in table.items()])
    out["machine"] = machine()
    return emit(out)


if __name__ == "__main__":
    main()
