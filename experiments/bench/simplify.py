"""Timings of Alg. 1 on the six task goals; ends with one line of JSON.

    python -m experiments.bench.simplify [repeats=3] [settled=false]

``rope_s`` / ``cloth_s``: the mean over the rope / cloth tasks of one full Alg. 1 run on
the index-copy goals (best of ``repeats``); ``rope_fold_per_call_s``: the mean of 5
calls on the rope folding goal. With pymeshlab importable, it also times the authors' tool
in the same run (``pymeshlab_speedup`` = its time over ours) and prints both error curves.
``settled=true`` adds the settled paper-size goals (``kp_warp.tasks.make_task``, cached after
the first build): Alg. 1's choice, its threshold and the goal's layer gap, and the whole
error curve up to 32 triangles (``settled``).
"""

from __future__ import annotations

import time

import numpy as np

from .timing import emit

PAPER_N_S = {"diagonal": 4, "side": 6, "reflective": 12, "underneath": 16}


def _curve(res) -> dict:
    return {c: round(100 * e / res.size, 2) for c, e in zip(res.element_counts, res.error_history)}


def settled_report(repeats: int) -> dict:
    """Alg. 1 on the settled paper-size cloth goals, with the full error curves."""
    import warp as wp

    from kp_warp.simplify import reduce_action_space
    from kp_warp.tasks import make_task

    wp.config.quiet = True
    goals = {sg.name: (t.rest_q, sg.goal_q, t.faces) for t in
             (make_task("cloth_diagonal_fold"), make_task("cloth_underneath_fold")) for sg in t.subgoals}
    out = {}
    for name in PAPER_N_S:
        rest_q, goal_q, faces = goals[name]
        best, res = np.inf, None
        for _ in range(repeats):
            res = reduce_action_space(rest_q, goal_q, faces)
            best = min(best, res.seconds)
        full = reduce_action_space(rest_q, goal_q, faces, threshold=0.0, stop_on_flat=False)
        out[name] = {"n_elements": res.n_elements, "paper_n_elements": PAPER_N_S[name],
                     "key_particles": res.key_particles.tolist(), "seconds": best,
                     "threshold_pct": round(100 * res.threshold / res.size, 3),
                     "layer_gap_m": None if not np.isfinite(res.layer_gap) else round(res.layer_gap, 5),
                     "curve_pct": _curve(full)}
        print(f"settled {name:11s} {best * 1e3:7.1f} ms  N_S={res.n_elements:2d} (paper {PAPER_N_S[name]})  "
              f"keys={len(res.key_particles)}  threshold {out[name]['threshold_pct']}% (layer gap "
              f"{out[name]['layer_gap_m']} m)\n{'':20s}curve % of side: {out[name]['curve_pct']}", flush=True)
    return out


def main(argv=None) -> None:
    from ..common import parse_options
    from ..simplify import TASK_GOALS, task_goal
    from kp_warp.simplify import reduce_action_space

    opts = parse_options(argv, {"repeats": 3, "settled": False}, __doc__)
    try:
        import pymeshlab  # noqa: F401

        have_meshlab = True
    except ImportError:
        have_meshlab = False

    out: dict = {"rope_s": None, "cloth_s": None, "key_particles": {}, "n_elements": {}, "seconds": {},
                 "error_curve_pct": {}}
    rope_t, cloth_t, ml_t = [], [], []
    for name in TASK_GOALS:
        rest_q, goal_q, faces = task_goal(name)
        best, res = np.inf, None
        for _ in range(opts["repeats"]):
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
            out["error_curve_pct"][name] = _curve(full)
            line += f"\n{'':14s} curve % of side: {out['error_curve_pct'][name]}"
            if have_meshlab:
                t = time.perf_counter()
                ml = reduce_action_space(rest_q, goal_q, faces, threshold=0.0, stop_on_flat=False, max_elements=16,
                                         simplifier="pymeshlab")
                ml_t.append(time.perf_counter() - t)
                out.setdefault("pymeshlab_curve_pct", {})[name] = _curve(ml)
                t = time.perf_counter()
                reduce_action_space(rest_q, goal_q, faces, threshold=0.0, stop_on_flat=False, max_elements=16)
                ours_full = time.perf_counter() - t
                out.setdefault("pymeshlab_s", {})[name] = ml_t[-1]
                out.setdefault("ours_full_curve_s", {})[name] = ours_full
                line += (f"\n{'':14s} pymeshlab %: {out['pymeshlab_curve_pct'][name]}  "
                         f"({ml_t[-1]:.3f} s vs ours {ours_full:.3f} s)")
        else:
            line += f"  errors(m)={[round(e, 5) for e in res.error_history]}"
        print(line, flush=True)
    rest_q, goal_q, _ = task_goal("rope_fold")
    t = time.perf_counter()
    for _ in range(5):
        reduce_action_space(rest_q, goal_q)
    out["rope_fold_per_call_s"] = (time.perf_counter() - t) / 5
    out["rope_s"] = float(np.mean(rope_t))
    out["cloth_s"] = float(np.mean(cloth_t))
    if have_meshlab and ml_t:
        out["pymeshlab_speedup"] = float(np.sum(ml_t) / np.sum(list(out["ours_full_curve_s"].values())))
    if opts["settled"]:
        out["settled"] = settled_report(opts["repeats"])
    emit(out)


if __name__ == "__main__":
    main()
