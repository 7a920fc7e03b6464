"""Timings of Alg. 1 on the six task goals; ends with one line of JSON.

    python -m experiments.bench_simplify [--repeats 3] [--pymeshlab]

``rope_s`` / ``cloth_s``: the mean over the rope / cloth tasks of one full Alg. 1 run
(best of ``--repeats``). With pymeshlab importable, it also times the authors' tool in the
same run (``pymeshlab_speedup`` = its time over ours) and prints both error curves.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    from experiments.simplify import TASK_GOALS, task_goal
    from kp_warp.simplify import reduce_action_space
    from kp_warp.simplify.hausdorff import HausdorffError

    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    try:
        import pymeshlab  # noqa: F401

        have_meshlab = True
    except ImportError:
        have_meshlab = False

    out: dict = {"rope_s": None, "cloth_s": None, "key_particles": {}, "n_elements": {}, "seconds": {},
                 "error_curve_pct": {}, "noise_floor_pct": {}}
    rope_t, cloth_t, ml_t = [], [], []
    for name in TASK_GOALS:
        rest_q, goal_q, faces = task_goal(name)
        best, res = np.inf, None
        for _ in range(args.repeats):
            res = reduce_action_space(rest_q, goal_q, faces)
            best = min(best, res.seconds)
        (rope_t if faces is None else cloth_t).append(best)
        out["key_particles"][name] = res.key_particles.tolist()
        out["n_elements"][name] = res.n_elements
        out["seconds"][name] = best
        line = f"{name:14s} {best * 1e3:8.1f} ms  N_S={res.n_elements:2d}  keys={res.key_particles.tolist()}"
        if faces is not None:
            # The whole curve 2..16, for the report (not timed).
            full = reduce_action_space(rest_q, goal_q, faces, threshold=0.0, stop_on_flat=False, max_elements=16)
            curve = {c: round(100 * e / full.size, 2) for c, e in zip(full.element_counts, full.error_history)}
            out["error_curve_pct"][name] = curve
            out["noise_floor_pct"][name] = round(100 * HausdorffError(goal_q, faces).noise_floor() / full.size, 2)
            line += f"\n{'':14s} curve % of side: {curve}  floor {out['noise_floor_pct'][name]}%"
            if have_meshlab:
                t = time.perf_counter()
                ml = reduce_action_space(rest_q, goal_q, faces, threshold=0.0, stop_on_flat=False, max_elements=16,
                                         simplifier="pymeshlab")
                ml_t.append(time.perf_counter() - t)
                mcurve = {c: round(100 * e / ml.size, 2) for c, e in zip(ml.element_counts, ml.error_history)}
                out.setdefault("pymeshlab_curve_pct", {})[name] = mcurve
                t = time.perf_counter()
                reduce_action_space(rest_q, goal_q, faces, threshold=0.0, stop_on_flat=False, max_elements=16)
                ours_full = time.perf_counter() - t
                out.setdefault("pymeshlab_s", {})[name] = ml_t[-1]
                out.setdefault("ours_full_curve_s", {})[name] = ours_full
                line += f"\n{'':14s} pymeshlab %: {mcurve}  ({ml_t[-1]:.3f} s vs ours {ours_full:.3f} s)"
        else:
            line += f"  errors(m)={[round(e, 5) for e in res.error_history]}"
        print(line, flush=True)
    out["rope_s"] = float(np.mean(rope_t))
    out["cloth_s"] = float(np.mean(cloth_t))
    if have_meshlab and ml_t:
        out["pymeshlab_speedup"] = float(np.sum(ml_t) / np.sum(list(out["ours_full_curve_s"].values())))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
