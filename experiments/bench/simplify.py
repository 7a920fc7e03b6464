"""Alg. 1 on the task goals, ours against the authors' tool; ends with one line of JSON.

    python -m experiments.bench.simplify [repeats=3] [curves=true] [settled=false] [reference=PATH]

Timings: ``rope_s`` / ``cloth_s`` are the mean over the rope / cloth tasks of one full
Alg. 1 run on the index-copy goals (best of ``repeats``), ``rope_fold_per_call_s`` the mean
of 5 calls on the rope folding goal; ``key_particles`` and ``n_elements`` are Alg. 1's
answers.

``curves=true``: each cloth goal's error curve, Alg. 1's error at N_S = 2..16 as a
percentage of the side (``kp_warp.simplify.error_curve``, resolved to 0.1 % of the side),
ours (``ours_pct``) and, with pymeshlab importable, the authors' tool's (``pymeshlab_pct``),
with ``ratio`` = ours / theirs at each N_S (both read at least 0.1 %, the resolution, so two
models that both lie on the goal read 1) and ``max_ratio``; ``decimate_s`` and
``pymeshlab_s`` are the two decimations' times on that goal in the same run (ours with its
flips), ``pymeshlab_speedup`` their ratio summed over the goals.

``settled=true`` adds the settled goals (``kp_warp.tasks.make_task``, cached after the first
build) at 40 x 40 and at the paper's grids: the diagonal and side folds and the underneath
fold's two subgoals, with Alg. 1's choice on each (``settled``) and, with ``curves=true``,
their curves.

``reference=PATH`` (pymeshlab needed) only writes pymeshlab's curves on the index-copy goals
at 40 x 40 to PATH, the reference ``tests/test_simplify_cloth.py`` holds our curves to
(``tests/data/pymeshlab_curves_40.json``).
"""

from __future__ import annotations

import time

import numpy as np

from .timing import emit

PAPER_N_S = {"diagonal": 4, "side": 6, "reflective": 12, "underneath": 16}
CURVE_COUNTS = tuple(range(2, 17))
RATIO_TARGET = 1.25
"""Our error at most this multiple of pymeshlab's at every N_S of the curve."""


def _pct(curve: dict) -> dict:
    return {c: round(100 * e / curve["size"], 3) for c, e in curve["error"].items()}


def settled_goals() -> dict:
    """{name: (rest_q, goal_q, faces)} of the settled cloth goals at 40 x 40 and at the
    paper's grids (``s40_<subgoal>``, ``paper_<subgoal>``)."""
    import warp as wp

    from kp_warp.tasks import make_task

    wp.config.quiet = True
    out = {}
    for dim, tag in ((40, "s40"), (None, "paper")):
        for task in ("cloth_diagonal_fold", "cloth_side_fold", "cloth_underneath_fold"):
            t = make_task(task, dim=dim)
            for sg in t.subgoals:
                out[f"{tag}_{sg.name}"] = (t.rest_q, sg.goal_q, t.faces)
    return out


def compare_curves(name: str, rest_q, goal_q, faces, have_meshlab: bool) -> dict:
    """One goal's curves, ours and pymeshlab's, and their ratio (module docstring)."""
    from kp_warp.simplify import error_curve
    from kp_warp.simplify.reduce import CURVE_RESOLVE

    ours = error_curve(rest_q, goal_q, faces, CURVE_COUNTS)
    row = {"ours_pct": _pct(ours), "decimate_s": round(ours["seconds"], 4)}
    line = f"{name:18s} ours %      {row['ours_pct']}"
    if have_meshlab:
        theirs = error_curve(rest_q, goal_q, faces, CURVE_COUNTS, simplifier="pymeshlab")
        row["pymeshlab_pct"] = _pct(theirs)
        row["pymeshlab_s"] = round(theirs["seconds"], 4)
        floor = 100 * CURVE_RESOLVE
        row["ratio"] = {c: round(max(row["ours_pct"][c], floor) / max(row["pymeshlab_pct"][c], floor), 3)
                        for c in row["ours_pct"] if c in row["pymeshlab_pct"]}
        row["max_ratio"] = max(row["ratio"].values())
        row["over_target"] = [c for c, r in row["ratio"].items() if r > RATIO_TARGET]
        line += (f"\n{'':18s} pymeshlab % {row['pymeshlab_pct']}\n{'':18s} ratio       {row['ratio']}"
                 f"\n{'':18s} max ratio {row['max_ratio']:.2f}, above {RATIO_TARGET}: {row['over_target']}; "
                 f"decimation {row['decimate_s']:.3f} s, pymeshlab {row['pymeshlab_s']:.3f} s")
    print(line, flush=True)
    return row


REFERENCE_DIM = 40


def reference_goals() -> dict:
    """{name: (rest_q, goal_q, faces)} of the four index-copy cloth goals at 40 x 40."""
    from kp_warp.geometry import cloth_rest_positions, grid_faces
    from kp_warp.tasks import goals

    n = REFERENCE_DIM
    return {name: (cloth_rest_positions(n, n), fn(n).goal_q, grid_faces(n, n)) for name, fn in goals.CLOTH_GOALS.items()}


def write_reference(path: str) -> None:
    """pymeshlab's error curves on :func:`reference_goals`, as JSON at ``path`` (atomic)."""
    import json

    import pymeshlab

    from kp_warp.io import atomic_write_json
    from kp_warp.simplify import error_curve
    from kp_warp.simplify.reduce import CURVE_RESOLVE

    curves = {name: _pct(error_curve(*goal, CURVE_COUNTS, simplifier="pymeshlab"))
              for name, goal in reference_goals().items()}
    doc = {"what": "pymeshlab's Alg. 1 error, % of the side, index-copy goals at 40 x 40 "
                   "(python -m experiments.bench.simplify reference=PATH)",
           "pymeshlab": getattr(pymeshlab, "__version__", "2025.7"), "dim": REFERENCE_DIM,
           "resolve_pct": 100 * CURVE_RESOLVE, "curves": curves}
    atomic_write_json(path, doc)
    print(json.dumps(curves))


def main(argv=None) -> None:
    from ..common import parse_options
    from ..simplify import TASK_GOALS, task_goal
    from kp_warp.simplify import reduce_action_space

    opts = parse_options(argv, {"repeats": 3, "curves": True, "settled": False, "reference": ""}, __doc__)
    if opts["reference"]:
        write_reference(opts["reference"])
        return
    try:
        import pymeshlab  # noqa: F401

        have_meshlab = True
    except ImportError:
        have_meshlab = False

    out: dict = {"rope_s": None, "cloth_s": None, "key_particles": {}, "n_elements": {}, "seconds": {},
                 "targets": {"cloth_s": 0.1, "rope_s": 0.01, "max_ratio": RATIO_TARGET}}
    rope_t, cloth_t = [], []
    goals = {}
    for name in TASK_GOALS:
        rest_q, goal_q, faces = task_goal(name)
        best, res = np.inf, None
        for _ in range(opts["repeats"]):
            res = reduce_action_space(rest_q, goal_q, faces)
            best = min(best, res.seconds)
        (rope_t if faces is None else cloth_t).append(best)
        out["key_particles"][name] = res.key_particles.tolist()
        out["n_elements"][name] = res.n_elements
        out["seconds"][name] = round(best, 4)
        extra = "" if faces is not None else f"  errors(m)={[round(e, 5) for e in res.error_history]}"
        if faces is not None:
            goals[f"copy_{name}"] = (rest_q, goal_q, faces)
            extra = f"  (paper N_S {PAPER_N_S[name]})"
        print(f"{name:14s} {best * 1e3:8.1f} ms  N_S={res.n_elements:2d}  keys={res.key_particles.tolist()}{extra}",
              flush=True)
    rest_q, goal_q, _ = task_goal("rope_fold")
    t = time.perf_counter()
    for _ in range(5):
        reduce_action_space(rest_q, goal_q)
    out["rope_fold_per_call_s"] = (time.perf_counter() - t) / 5
    out["rope_s"] = float(np.mean(rope_t))
    out["cloth_s"] = float(np.mean(cloth_t))
    if opts["settled"]:
        settled = settled_goals()
        out["settled"] = {}
        for name, (rest_q, goal_q, faces) in settled.items():
            best, res = np.inf, None
            for _ in range(opts["repeats"]):
                res = reduce_action_space(rest_q, goal_q, faces)
                best = min(best, res.seconds)
            out["settled"][name] = {"n_elements": res.n_elements, "key_particles": res.key_particles.tolist(),
                                    "seconds": round(best, 4), "stopped_by": res.stopped_by}
            print(f"{name:18s} {best * 1e3:8.1f} ms  N_S={res.n_elements:2d}  keys={len(res.key_particles)} "
                  f"({res.stopped_by})", flush=True)
        goals.update(settled)
    if opts["curves"]:
        out["curves"] = {name: compare_curves(name, *goal, have_meshlab) for name, goal in goals.items()}
        if have_meshlab:
            rows = out["curves"].values()
            out["max_ratio"] = max(r["max_ratio"] for r in rows)
            out["pymeshlab_speedup"] = round(sum(r["pymeshlab_s"] for r in rows) / sum(r["decimate_s"] for r in rows), 3)
            out["goals_over_target"] = {n: r["over_target"] for n, r in out["curves"].items() if r["over_target"]}
    emit(out)


if __name__ == "__main__":
    main()
