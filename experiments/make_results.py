"""``RESULTS.md`` from a sweep: ``python -m experiments.make_results dir=SWEEP_DIR [out=RESULTS.md]``.

Every number and every verdict in the page is computed here from the sweep's CSV
(``SWEEP_DIR/results.csv``) and its log (``SWEEP_DIR/sweep.json``, for the wall time);
nothing is simulated again and no claim is written by hand. The paper's claims are
encoded in :data:`PAPER_CLAIMS` and :data:`PAPER_ELEMENTS`, and each is checked against our
numbers with Welch's 95% interval of the difference of mean final costs
(:func:`experiments.aggregate.welch_ci`). Where we disagree, the page says so.

The figures of ``SWEEP_DIR/figures`` (``python -m experiments.plot``) and the CSV are
copied into ``docs/figures/`` and ``docs/results/`` so the page renders from the repository.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from pathlib import Path

import numpy as np

from experiments.aggregate import floats, mean_ci, ok_rows, read_csv, welch_ci
from experiments.common import REPO, cpu_name, git
from experiments.plot import planner_label, planners_of, tasks_of

WARM_LABEL = {"none": "mean 0", "scripted": "scripted"}
"""The scale table's 'first plan' column: a CEM run's first sampling mean (``planner.warm_start``)."""

PAPER_ELEMENTS = {
    "rope_straighten": (2, "key particles"),
    "rope_fold": (4, "key particles"),
    "cloth_diagonal_fold": (4, "triangles"),
    "cloth_side_fold": (6, "triangles"),
    "cloth_reflective_fold": (12, "triangles"),
    "cloth_underneath_fold": (16, "triangles"),
}
"""Paper Sec. IV-C.1: the simplified model's size per task (rope: key particles = corners)."""

PAPER_ITERATION_S = {"rope": 10.8, "cloth": 171.3}
PAPER_SIMPLIFY_S = {"rope": 0.125, "cloth": 0.730}
PAPER_POPULATION = {"rope": 200, "cloth": 333}
PAPER_PARTICLES = {"rope": 41, "cloth": 10000}

ROPE = ["rope_straighten", "rope_fold"]
CLOTH = ["cloth_diagonal_fold", "cloth_side_fold", "cloth_reflective_fold", "cloth_underneath_fold"]
PAPER_CLAIMS = (
    [(t, "cem_simple", "cem_original", "CEM(Simple) reaches a lower cost than CEM(Original)") for t in ROPE + CLOTH]
    + [(t, "cem_original", "cem_random", "CEM(Random) is worse than CEM(Original) (worst on the rope)")
       for t in ROPE]
    + [(t, "cem_simple", "cem_random", "CEM(Random) is worse than CEM(Simple) (worst on the rope)") for t in ROPE]
    + [("rope_straighten", "cem_simple", "scripted", "the scripted policy is slightly worse than CEM(Simple)")]
    + [(t, "cem_random", "cem_original", "CEM(Random) is slightly better than CEM(Original)") for t in CLOTH]
    + [(t, "cem_simple", "scripted", "the planner beats the scripted policy") for t in CLOTH[1:]]
)
"""(task, A, B, the paper's words): the paper says mean final cost of A < that of B (Sec. IV-C.2)."""

GAP_TASKS = ["cloth_side_fold", "cloth_reflective_fold", "cloth_underneath_fold"]
"""The paper: the CEM(Original) - CEM(Simple) gap grows from side to reflective to underneath."""


def _f(x: float, nd: int = 4) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    if x != 0 and abs(x) < 10 ** -(nd - 1):  # e.g. a straightened rope's 1e-5 m error
        return f"{x:.2e}"
    return f"{x:.{nd}f}"


def _g(x: float) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    return f"{x:.3g}"


def costs(rows, task, planner) -> np.ndarray:
    return np.array([float(r["final_cost"]) for r in rows if r["task"] == task and r["planner"] == planner])


def verdict(a: np.ndarray, b: np.ndarray) -> tuple[str, str]:
    """Whether ``mean(a) < mean(b)`` holds: (one word, the numbers in words)."""
    d, lo, hi, p = welch_ci(a, b)
    if not np.isfinite(d):
        return "untested", "not enough runs"
    nums = diff_text(a, b)
    if not np.isfinite(lo):
        return "untested", nums + " (fewer than two runs on a side: no interval)"
    if hi < 0:
        return "agrees", nums
    if lo > 0:
        return "disagrees", nums
    return ("agrees, not significant" if d < 0 else "disagrees, not significant"), nums


def diff_text(a: np.ndarray, b: np.ndarray) -> str:
    """``mean(a) - mean(b)`` in words: metres, percent of ``mean(b)``, Welch CI and p."""
    d, lo, hi, p = welch_ci(a, b)
    mb = float(np.mean(b[np.isfinite(b)])) if np.isfinite(b).any() else np.nan
    rel = d / mb * 100 if mb else np.nan
    return f"mean difference {_f(d)} m ({'+' if rel > 0 else ''}{_g(rel)}%), 95% CI [{_f(lo)}, {_f(hi)}] m, Welch p = {_g(p)}"


def _mode(values):
    c = Counter(values)
    return c.most_common(1)[0][0] if c else None


def _counts(values, empty: str = "n/a") -> str:
    """The distinct values, each with its count where there are several; ``empty`` for none."""
    c = Counter(values)
    return ", ".join(f"{k} (×{n})" for k, n in sorted(c.items())) if len(c) > 1 else str(next(iter(c), empty))


def scale_section(rows) -> list[str]:
    out = ["## Scale", "", "| task | particles | planner | population | elites | iterations | first plan "
           "| rollouts per run | seeds | preset | device |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in tasks_of(rows):
        for p in planners_of([r for r in rows if r["task"] == t]):
            pr = [r for r in rows if r["task"] == t and r["planner"] == p]
            r = pr[0]
            cem = p != "scripted"
            out.append(f"| {t} | {_counts([x['particles'] for x in pr])} | {planner_label(p)} | "
                       f"{r['population'] if cem else '–'} | {(r['elites'] or 'n/a') if cem else '–'} | "
                       f"{r['iterations'] if cem else '–'} | "
                       f"{_counts([WARM_LABEL.get(x.get('warm_start') or 'none', x.get('warm_start')) for x in pr]) if cem else '–'} | "
                       f"{_counts([x['rollouts'] for x in pr])} | {len(pr)} | {r['preset']} | {r['device']} |")
    return out + [""]


def _key_table(rows, scale: str) -> tuple[list[str], list[str]]:
    out = [f"| task | particles | paper | ours: N_S | ours: key particles | verdict |",
           "|---|---|---|---|---|---|"]
    disagreements = []
    for t in tasks_of(rows):
        tr = [r for r in rows if r["task"] == t]
        n_el = [int(r["n_elements"]) for r in tr if r["n_elements"]]
        n_key = [int(r["n_key_particles"]) for r in tr if r["n_key_particles"]]
        parts = _counts([r["particles"] for r in tr])
        paper = PAPER_ELEMENTS.get(t)
        if paper is None:
            out.append(f"| {t} | {parts} | n/a | {_counts(n_el)} | {_counts(n_key)} | no paper number |")
            continue
        ours = n_key if paper[1] == "key particles" else n_el
        hits = sum(o == paper[0] for o in ours)
        med = float(np.median(ours)) if ours else float("nan")
        if ours and hits == len(ours):
            v = "agrees"
        elif 2 * hits >= len(ours) > 0:
            v = f"agrees in {hits} of {len(ours)} runs"
        else:
            v = (f"**differs** (median {med:g} vs {paper[0]} {paper[1]}"
                 + (f"; equal in {hits} of {len(ours)} runs)" if hits else ")"))
            disagreements.append(f"{t} ({scale}, {parts} particles): the simplified model has {_counts(ours)} "
                                 f"{paper[1]}, the paper {paper[0]}.")
        out.append(f"| {t} | {parts} | {paper[0]} {paper[1]} | {_counts(n_el)} | {_counts(n_key)} | {v} |")
    return out + [""], disagreements


def key_section(rows, paper_rows=None) -> tuple[list[str], list[str]]:
    """Key-particle counts of the sweep's runs (last subgoal) and, if given, of the
    simplification-only run at the paper's scale (``experiments.studies.simplify_paper``)."""
    out = ["## Key particles (paper Sec. IV-C.1, Fig. 4)", "",
           "The paper reports the simplified model's size: key particles for the rope, triangles for the "
           "cloth. Ours is N_S (rope: corners = key particles; cloth: triangles) and the key particles kept "
           "after the geodesic filter, for the last subgoal.", ""]
    disagreements = []
    if paper_rows:
        last = {}
        for r in paper_rows:  # the last subgoal of each task, as for the sweep's runs
            last.setdefault(r["task"], []).append(r)
        final = []
        for t, rs in last.items():
            name = rs[-1]["subgoal"]
            final += [r for r in rs if r["subgoal"] == name]
        lines, dis = _key_table(final, "paper scale")
        out += ["### At the paper's scale (simplification only, `experiments.studies.simplify_paper`)", ""] + lines
        disagreements += dis
    lines, dis = _key_table(rows, "sweep scale")
    out += ["### In the sweep (its goals, at the sweep's scale)", ""] + lines
    return out, disagreements + dis


def summary_section(rows) -> list[str]:
    """One table: mean executed final cost [95% t-interval] per task and planner; the lowest mean in bold."""
    ps = planners_of(rows)
    out = ["## Summary: final cost per task and planner", "",
           "Mean executed final cost in metres [95% Student-t interval] over seeds; lower is better, the lowest "
           "mean in bold.", "", "| task | " + " | ".join(planner_label(p) for p in ps) + " |",
           "|---|" + "---|" * len(ps)]
    for t in tasks_of(rows):
        cells, means = [], {}
        for p in ps:
            c = costs(rows, t, p)
            m, lo, hi, n = mean_ci(c) if len(c) else (np.nan, np.nan, np.nan, 0)
            means[p] = float(m)
            cells.append(f"{_f(float(m))} [{_f(float(lo))}, {_f(float(hi))}]" if len(c) else "–")
        best = min((p for p in ps if np.isfinite(means[p])), key=lambda p: means[p], default=None)
        cells = [f"**{c}**" if p == best else c for p, c in zip(ps, cells)]
        out.append(f"| {t} | " + " | ".join(cells) + " |")
    return out + [""]


def success(rows, task, planner) -> tuple[int, int, float]:
    """(runs that succeeded, runs, mean final cost as a percentage of the object size).

    A run succeeds by :func:`kp_warp.tasks.metrics.fold_success`: final cost at most 5% of
    its object's size and, where the row records a layer order (folds), at least 90% of
    each folded layer on the layer below. Runs without a recorded size count as unknown
    and are left out."""
    from kp_warp.tasks.metrics import fold_success

    rs = [r for r in rows if r["task"] == task and r["planner"] == planner and r.get("object_size_m")]
    if not len(rs):
        return 0, 0, float("nan")
    c = np.array([float(r["final_cost"]) for r in rs])
    size = np.array([float(r["object_size_m"]) for r in rs])
    order = [float(r["layer_order"]) if r.get("layer_order") else None for r in rs]
    wins = sum(fold_success(ci, si, oi) for ci, si, oi in zip(c, size, order))
    return int(wins), len(rs), float(np.mean(c / size) * 100)


def success_section(rows) -> list[str]:
    """Success rate and mean cost as a share of the object's size, per task and planner."""
    ps = planners_of(rows)
    out = ["## Success: final cost at most 5% of the object's size, layers in order", "",
           "Seeds whose executed final cost is at most 5% of the object's size (the cloth's side, the rope's "
           "length) and, for a fold recorded with its layer order, with at least 90% of each folded layer "
           "lying on the layer below; in brackets the mean final cost as a percentage of that size.", "",
           "| task | size (m) | " + " | ".join(planner_label(p) for p in ps) + " |", "|---|---|" + "---|" * len(ps)]
    for t in tasks_of(rows):
        sizes = {float(r["object_size_m"]) for r in rows if r["task"] == t and r.get("object_size_m")}
        cells = []
        for p in ps:
            k, n, pct = success(rows, t, p)
            cells.append(f"{k}/{n} ({_g(pct)}%)" if n else "–")
        out.append(f"| {t} | {', '.join(_f(x, 3) for x in sorted(sizes)) or 'n/a'} | " + " | ".join(cells) + " |")
    return out + [""] + rollouts_to_fold_section(rows)


def rollouts_to_fold_section(rows) -> list[str]:
    """Per task and CEM planner: after how many rollouts the best plan first cost at most
    5% of the object's size (median over the seeds that got there, and how many did)."""
    ps = [p for p in planners_of(rows) if p != "scripted"]
    if not ps or not any("rollouts_to_fold" in r for r in rows):   # a CSV from before the column
        return []
    out = ["### Rollouts to fold", "",
           "Rollouts (earlier subgoals' included) after which the best plan of the last subgoal first cost at "
           "most 5% of the object's size: the median over the seeds that got there, and how many of the seeds "
           "did; the budget in brackets. A plan's cost is the planning model's, before execution.", "",
           "| task | " + " | ".join(planner_label(p) for p in ps) + " |", "|---|" + "---|" * len(ps)]
    for t in tasks_of(rows):
        cells = []
        for p in ps:
            sel = [r for r in rows if r["task"] == t and r["planner"] == p]
            hits = [float(r["rollouts_to_fold"]) for r in sel if r.get("rollouts_to_fold") not in (None, "")]
            budget = max((int(float(r["rollouts"])) for r in sel if r.get("rollouts")), default=0)
            cells.append("–" if not sel else f"{int(np.median(hits)) if hits else 'none'} ({len(hits)}/{len(sel)}; "
                                             f"of {budget})")
        out.append(f"| {t} | " + " | ".join(cells) + " |")
    return out + [""]


def reference_section(rows, docs: Path, out_parent: Path) -> list[str]:
    """Each task's reachable bound, ``docs/reference/reference_plans.json``
    (``experiments.studies.reference_plans``, ``experiments.studies.hand_plans``): the best
    15-action plan seen by any means, replayed; beside it each planner's best and mean run
    of the sweep as multiples of it."""
    path = docs / "reference" / "reference_plans.json"
    goal_path = docs / "reference" / "goal_costs.json"
    index = json.loads(path.read_text()) if path.exists() else {}
    goals = json.loads(goal_path.read_text()) if goal_path.exists() else {}
    tasks = [t for t in tasks_of(rows) if t in index or t in goals]
    if not tasks:
        return []
    ps = planners_of(rows)
    horizon = next((index[t].get("horizon", 15) for t in tasks if t in index), 15)
    out = ["### Reachable bound: the best plan seen", "",
           f"The best {horizon}-action plan found for each task by any means "
           f"([reference_plans.json]({os.path.relpath(path, out_parent)}), replayed from its actions): what a plan "
           "with one picker has been seen to reach, not what is reachable at best. Beside it, each planner's best "
           "and mean final cost in the sweep as multiples of it."]
    if goals:
        out[-1] += (f" *Goal scores*: the task's own settled goal under its metric "
                    f"([goal_costs.json]({os.path.relpath(goal_path, out_parent)}), "
                    "`python -m experiments.studies.goal_costs`), the level a plan that reproduces the goal reaches; "
                    "its layers lie a contact distance apart, so it is not zero, and a plan can end below it.")
    out += ["", "| task | bound (m) | % of size | layer order | found by | "
            + ("goal scores | " if goals else "") + " | ".join(planner_label(p) for p in ps) + " |",
            "|---|---|---|---|---|" + ("---|" if goals else "") + "---|" * len(ps)]
    for t in tasks:
        ref = index.get(t)
        cells = []
        for p in ps:
            c = costs(rows, t, p)
            cells.append(f"best {_g(c.min() / ref['cost_m'])}x, mean {_g(c.mean() / ref['cost_m'])}x"
                         if len(c) and ref else "–")
        g = goals.get(t)
        goal = [f"{_f(g['cost_m'])} m ({_g(100 * g['fraction_of_size'])}%)" if g else "–"] if goals else []
        if ref is None:
            out.append(f"| {t} | – | – | – | no plan yet | " + " | ".join(goal + cells) + " |")
            continue
        order = ref.get("layer_order")
        found = f"{ref['planner']}, {ref['rollouts']} rollouts" if ref.get("rollouts") else str(ref["planner"])
        if ref.get("chain") not in (None, "paper"):
            found += f", `task.chain={ref['chain']}`"
        out.append(f"| {t} | {_f(ref['cost_m'])} | {_g(100 * ref['fraction_of_side'])}% | "
                   f"{'–' if order is None else _g(order)} | {found} | " + " | ".join(goal + cells) + " |")
    return out + [""]


def planner_section(rows) -> tuple[list[str], list[str]]:
    out = ["## Planners: final cost (paper Sec. IV-C.2, Fig. 7)", "",
           "Executed final cost in metres (the task metric after running the plan), mean over seeds with a "
           "95% Student-t interval; lower is better. *Winner* is the lowest mean; the margin is to the "
           "runner-up, with Welch's 95% interval of the difference.", ""]
    disagreements = []
    for t in tasks_of(rows):
        tr = [r for r in rows if r["task"] == t]
        ps = planners_of(tr)
        out += [f"### {t}", "", "| planner | n | mean final cost (m) | 95% CI (m) | mean best cost at the last CEM iteration, last subgoal (m) |",
                "|---|---|---|---|---|"]
        means = {}
        for p in ps:
            c = costs(rows, t, p)
            m, lo, hi, n = mean_ci(c)
            means[p] = float(m)
            last = [floats(r["cost_history"])[-1] for r in tr if r["planner"] == p and r["cost_history"]]
            out.append(f"| {planner_label(p)} | {int(n)} | {_f(float(m))} | [{_f(float(lo))}, {_f(float(hi))}] | "
                       f"{_f(float(np.mean(last))) if last else 'n/a'} |")
        ranked = sorted(means, key=lambda p: (not np.isfinite(means[p]), means[p]))
        if len(ranked) >= 2:
            w, r2 = ranked[0], ranked[1]
            a, b = costs(rows, t, w), costs(rows, t, r2)
            d, lo, hi, p = welch_ci(a, b)
            sig = "significant" if np.isfinite(hi) and hi < 0 else "not significant"
            out += ["", f"Winner: **{planner_label(w)}**, {_f(-d)} m ({_g(-d / np.mean(b) * 100)}%) below "
                        f"the runner-up {planner_label(r2)} ({planner_label(w)} − {planner_label(r2)}: "
                        f"{diff_text(a, b)}; {sig} at 95%)."]
        out += ["", "| paper's claim | ours | numbers |", "|---|---|---|"]
        for task, a, b, words in PAPER_CLAIMS:
            if task != t or a not in means or b not in means:
                continue
            v, nums = verdict(costs(rows, t, a), costs(rows, t, b))
            out.append(f"| {words} | {v if v.startswith('agrees') else '**' + v + '**'} | {nums} |")
            if v.startswith("disagrees"):
                disagreements.append(f"{t}: the paper says {words}; we measure {planner_label(a)} − "
                                     f"{planner_label(b)} = {nums} ({v}).")
        out.append("")
    gaps = []
    for t in GAP_TASKS:
        a, b = costs(rows, t, "cem_original"), costs(rows, t, "cem_simple")
        if len(a) and len(b):
            gaps.append((t, welch_ci(a, b)))
    if len(gaps) == len(GAP_TASKS):
        out += ["### The gap grows with the task's difficulty", "",
                "The paper: the CEM(Original) − CEM(Simple) gap grows from side to reflective to underneath folding.",
                "", "| task | CEM(Original) − CEM(Simple) (m) | 95% CI (m) |", "|---|---|---|"]
        out += [f"| {t} | {_f(g[0])} | [{_f(g[1])}, {_f(g[2])}] |" for t, g in gaps]
        grows = all(gaps[i][1][0] < gaps[i + 1][1][0] for i in range(len(gaps) - 1))
        out += ["", f"Ours: the mean gap {'grows' if grows else '**does not grow**'} in that order "
                f"({' → '.join(_f(g[0]) for _, g in gaps)} m)" + ("." if grows else
                                                                   ", which disagrees with the paper."), ""]
        if not grows:
            disagreements.append("the CEM(Original) − CEM(Simple) gap does not grow from side to reflective to "
                                 f"underneath folding ({' → '.join(_f(g[0]) for _, g in gaps)} m).")
    return out, disagreements


def timing_section(rows, sweep_log: dict, paper_rows=None, n_carried: int = 0) -> list[str]:
    inv = sweep_log.get("invocations", [])
    jobs = _counts([i.get("n_jobs") for i in inv]) if inv else "unknown"
    cpus = _counts([i.get("cpu_count") for i in inv]) if inv else str(os.cpu_count())
    out = ["## Timings", "",
           f"Machine: {_counts([i.get('cpu_name') for i in inv if i.get('cpu_name')], '') or cpu_name()}, {cpus} cores (shared with other work while the sweep ran), {jobs} runs "
           "in parallel, each on one rollout thread (`workers=1`) when more than one ran at a time. "
           "The paper: Xeon E5-2650 with a GTX 1070, 8 rollout processes.", "",
           "| quantity | paper | ours (measured) | ours at the paper's scale (extrapolated) |",
           "|---|---|---|---|"]
    for kind in ("rope", "cloth"):
        kr = [r for r in rows if r["kind"] == kind and r["planner"] != "scripted" and r["mean_iteration_seconds"]]
        if not kr:
            continue
        it = np.array([float(r["mean_iteration_seconds"]) for r in kr])
        per_rollout = it / np.array([float(r["population"]) for r in kr])
        parts = np.array([float(r["particles"]) for r in kr])
        ext = per_rollout * PAPER_POPULATION[kind] * (PAPER_PARTICLES[kind] / parts)
        m, lo, hi, _ = mean_ci(it)
        paper_ms = PAPER_ITERATION_S[kind] / PAPER_POPULATION[kind] * 1e3
        out.append(f"| CEM iteration, {kind} | {PAPER_ITERATION_S[kind]} s ({_g(paper_ms)} ms per rollout, "
                   f"population {PAPER_POPULATION[kind]}, {PAPER_PARTICLES[kind]} particles) | {_g(float(m))} s "
                   f"(95% CI [{_g(float(lo))}, {_g(float(hi))}]; population {_counts([r['population'] for r in kr])}, "
                   f"{_counts([r['particles'] for r in kr])} particles; {_g(float(per_rollout.mean()) * 1e3)} ms "
                   f"per rollout) | {_g(float(ext.mean()))} s (population {PAPER_POPULATION[kind]}, "
                   f"{PAPER_PARTICLES[kind]} particles, assuming time linear in both) |")
    for kind in ("rope", "cloth"):
        s = np.concatenate([floats(r["simplify_seconds"]) for r in rows if r["kind"] == kind] or [np.zeros(0)])
        if len(s):
            parts = _counts([r["particles"] for r in rows if r["kind"] == kind])
            out.append(f"| simplification, {kind} (per subgoal) | {PAPER_SIMPLIFY_S[kind]} s | {_g(float(s.mean()))} s "
                       f"(median {_g(float(np.median(s)))} s; {parts} particles) | not extrapolated |")
    for kind in ("rope", "cloth"):
        pr = [r for r in paper_rows or [] if r["task"].startswith(kind)]
        if pr:
            s = np.array([float(r["simplify_seconds"]) for r in pr])
            out.append(f"| simplification, {kind} (per subgoal), paper scale | {PAPER_SIMPLIFY_S[kind]} s | "
                       f"{_g(float(s.mean()))} s (median {_g(float(np.median(s)))} s; "
                       f"{_counts([r['particles'] for r in pr])} particles) | measured at that scale |")
    wall = np.array([float(r["wall_seconds"]) for r in rows if r["wall_seconds"]])
    out.append("")
    if inv:
        total = sum(float(i.get("wall_seconds", 0)) for i in inv)
        out.append(f"The sweep took **{total / 60:.1f} min** of wall time over {len(inv)} invocation(s) of "
                   f"`python -m experiments.sweep` (n_jobs {_counts([i.get('n_jobs') for i in inv])}); its "
                   f"{len(rows)} finished runs add up to {wall.sum() / 60:.1f} min of run time "
                   f"(median {np.median(wall):.1f} s per run)."
                   + (f" sweep.json logs only the invocations that ran in this directory; {n_carried} of the runs "
                      "were carried from an earlier table, and their invocations are not in it."
                      if n_carried else ""))
    else:
        out.append(f"No sweep.json was found, so the sweep's wall time is unknown; its {len(rows)} runs add up to "
                   f"{wall.sum() / 60:.1f} min of run time.")
    return out + [""]


def copy_artifacts(sweep_dir: Path, csv_path: Path, docs: Path, prefix: str) -> tuple[list[Path], Path]:
    """Copy the figures and the CSV into ``docs`` (atomically) and return their new paths."""
    from kp_warp.io import atomic_write_bytes

    figs = []
    for p in sorted((sweep_dir / "figures").glob("*.png")):
        figs.append(atomic_write_bytes(docs / "figures" / f"{prefix}{p.name}", p.read_bytes()))
    csv_copy = atomic_write_bytes(docs / "results" / f"{prefix.rstrip('_') or 'sweep'}.csv", csv_path.read_bytes())
    return figs, csv_copy


PLAN_FIGURES = ("fig4_simplification", "plan_snapshots")
"""The figures that read each run's plan.npz (experiments.plot), not the CSV alone."""


def _seed_span(rows) -> str:
    s = sorted({int(r["seed"]) for r in rows})
    return f"{s[0]}-{s[-1]}" if s == list(range(s[0], s[-1] + 1)) and len(s) > 1 else ", ".join(map(str, s))


FIGURE_CAPTIONS = {
    "fig7_cost_per_iteration": "Best cost per CEM iteration, mean and 95% t-interval over seeds; scripted "
                               "as a dashed line (paper Fig. 7). Reflective and underneath folds show their "
                               "last subgoal.",
    "final_cost": "Executed final cost per planner: seeds as dots, mean and 95% t-interval.",
    "fig4_simplification": "Simplification error against N_S, the goal, and the key particles (paper Fig. 4).",
    "plan_snapshots": "Start, goal and each planner's final state (the seed with the median final cost).",
}


def grad_section(docs: Path) -> list[str]:
    """cem_grad against cem_simple, from ``docs/results/bench_grad_*.json`` (experiments.bench.grad)."""
    files = sorted((docs / "results").glob("bench_grad_*.json"))
    if not files:
        return []
    lines = ["## Gradient-refined CEM (`cem_grad`) against CEM(Simple)", "",
             "From `python -m experiments.bench.grad` (the JSON files in docs/results). Same population and "
             "iterations for both; each gradient step counts as 3 rollouts (taped forward + backward counted as 2), "
             "each re-scored refined sample as 1. Target: `cem_grad` reaches `cem_simple`'s final cost within half "
             "of `cem_simple`'s rollout budget.", "",
             "| task | seed | CEM(Simple) cost (m) | cem_grad cost (m) | cem_grad rollouts to reach it | budget | "
             "wall s (Simple / grad) |", "|---|---|---|---|---|---|---|"]
    verdicts = []
    for f in files:
        data = json.loads(f.read_text())
        if "budgets" in data:
            b = data["budgets"]
            verdicts.append(f"- {f.name}: cloth {data['dim']} x {data['dim']} particles (the paper's size), "
                            f"{b['cloth']['population']} samples x {b['cloth']['iterations']} iterations; rope "
                            f"{b['rope']['population']} x {b['rope']['iterations']}.")
        for task, t in data["tasks"].items():
            for r in t["rows"]:
                reach = r["grad_rollouts_to_reach"]
                lines.append(f"| {task} | {r['seed']} | {_f(r['simple_cost'])} | {_f(r['grad_cost'])} | "
                             f"{reach if reach is not None else 'not reached'} | {r['simple_rollouts']} | "
                             f"{r['simple_wall_s']:.1f} / {r['grad_wall_s']:.1f} |")
            fracs = [r["grad_rollouts_to_reach"] / r["simple_rollouts"] for r in t["rows"]
                     if r["grad_rollouts_to_reach"] is not None]
            n = len(t["rows"])
            met = len(fracs) == n and max(fracs) <= 0.5
            better = sum(r["grad_cost"] < r["simple_cost"] for r in t["rows"])
            verdicts.append(f"- {task}: cem_grad ends lower in {better} of {n} seeds; it reaches CEM(Simple)'s "
                            f"cost in {len(fracs)} of {n} seeds"
                            + (f", after {np.mean(fracs):.2f} of the budget on average (max {max(fracs):.2f})"
                               if fracs else "")
                            + f": the 0.5 target is **{'met' if met else 'missed'}**.")
    tape = [(task, r) for f in files for task, t in json.loads(f.read_text())["tasks"].items() for r in t["rows"]
            if r.get("tape_gap_m") is not None]
    if tape:
        lines_t = ["", "What the tape's missing self-collision costs (cem_grad's refinements, per run): the tape's error "
                   "on elites the full simulator scored, and the improvement the Adam steps made on the tape against "
                   "the improvement left once the refined samples are re-scored with self-collision on.", "",
                   "| task | seed | mean abs(tape − full) on the same elites (m) | gain on the tape (m) | gain re-scored (m) | "
                   "refined samples |", "|---|---|---|---|---|---|"]
        lines_t += [f"| {task} | {r['seed']} | {_f(r['tape_gap_m'])} | {_f(r['tape_gain_m'])} | {_f(r['full_gain_m'])} | "
                    f"{r['refined_samples']} |" for task, r in tape]
        lines += lines_t
    return lines + [""] + verdicts + [""]


def _by(rows, **match) -> np.ndarray:
    return np.array([float(r["final_cost"]) for r in rows if all(str(r[k]) == str(v) for k, v in match.items())])


def _sd(x) -> float:
    """Sample standard deviation (ddof 1, as experiments/studies/mpc.py's table and figure);
    0 for one value."""
    x = np.asarray(x, dtype=float)
    return float(x.std(ddof=1)) if len(x) > 1 else 0.0


def _setting(rows: list[dict], column: str, **match) -> str:
    """The value of ``column`` over the matching rows of mpc.csv, as written there; several
    distinct values are listed, and a column the CSV does not have says so."""
    found = sorted({r.get(column) or "" for r in rows if all(r.get(k) == v for k, v in match.items())})
    if not rows or column not in rows[0]:
        return f"(no {column} in mpc.csv)"
    return " / ".join(v or "(task default)" for v in found) or "(no such rows)"


def mismatch_words(rows: list[dict]) -> str:
    """The mismatched execution model, from mpc.csv's mismatched rows."""
    if not rows or "stretch_scale" not in rows[0]:
        return "a model whose settings this mpc.csv does not record (an older study)"
    m = {"execution": "mismatched"}
    return (f"a model with {_setting(rows, 'stretch_scale', **m)}x stretch, {_setting(rows, 'bend_scale', **m)}x "
            f"bend stiffness, {_setting(rows, 'mass_scale', **m)}x mass and ground friction "
            f"{_setting(rows, 'friction', **m)}")


def _folded(rows: list[dict], **where) -> tuple[int, int]:
    """(runs that folded, runs) among the MPC study's CSV rows matching ``where``."""
    from experiments.studies.cells import flag

    sel = [r for r in rows if all(r[k] == v for k, v in where.items())]
    return sum(flag(r["success"]) for r in sel), len(sel)


def mpc_section(mpc_dir: Path | None, docs: Path, out_parent: Path, coarse_dir: Path | None = None) -> list[str]:
    """Issue 12's study (``python -m experiments.studies.mpc``), from ``mpc.csv`` in
    ``mpc_dir`` and ``coarse.csv`` in ``coarse_dir`` (default ``mpc_dir``): open loop against
    MPC on the nominal and the mismatched model, and the executed cost, folds and planning
    time against the coarse cloth's side."""
    from kp_warp.io import atomic_write_bytes

    coarse_dir = coarse_dir if coarse_dir is not None else mpc_dir
    mpc_csv = mpc_dir / "mpc.csv" if mpc_dir is not None else None
    coarse_csv = coarse_dir / "coarse.csv" if coarse_dir is not None else None
    has = lambda p: p is not None and p.exists()  # noqa: E731
    if not has(mpc_csv) and not has(coarse_csv):
        return []
    rows = read_csv(mpc_csv) if has(mpc_csv) else []
    coarse_rows = read_csv(coarse_csv) if has(coarse_csv) else []
    sources = " and ".join(dict.fromkeys(str(d) for d, r in ((mpc_dir, rows), (coarse_dir, coarse_rows)) if r)) or str(mpc_dir)
    lines = ["## Closed loop under model mismatch, and planning on a coarse cloth", "",
             f"From `python -m experiments.studies.mpc` ({sources}); the CSVs are copied to docs/results/."]
    if rows:
        lines[-1] += (f" Plans are made on the task's model; *mismatched* executes them on {mismatch_words(rows)}. "
                      f"MPC replans every {_setting(rows, 'replan_every', arm='mpc')} actions from the state reached, "
                      "at equal total planning rollouts (experiments/studies/mpc.py).")
    else:
        lines[-1] += " The open loop against MPC comparison was not part of these runs."
    lines.append("")
    for d, name, fig, found in ((mpc_dir, "mpc.csv", "mpc.png", rows), (coarse_dir, "coarse.csv", "coarse.png", coarse_rows)):
        if found:   # an empty CSV (a study that skipped this part) never replaces a real copy
            atomic_write_bytes(docs / "results" / name, (d / name).read_bytes())
            if (d / "figures" / fig).exists():
                atomic_write_bytes(docs / "figures" / fig, (d / "figures" / fig).read_bytes())
    if rows:
        folds = "success" in (rows[0] if rows else {})
        lines += ["| task | execution | open loop (m) | MPC (m) | MPC vs open loop | Welch p | seeds |"
                  + (" folded, open loop | folded, MPC |" if folds else ""),
                  "|---|---|---|---|---|---|---|" + ("---|---|" if folds else "")]
        verdicts = []
        for t in sorted({r["task"] for r in rows}, key=lambda x: (x.startswith("cloth"), x)):
            for e in ("nominal", "mismatched"):
                a, b = _by(rows, task=t, execution=e, arm="mpc"), _by(rows, task=t, execution=e, arm="open")
                if not len(a) or not len(b):
                    continue
                d, lo, hi, p = welch_ci(a, b)
                rel = d / np.mean(b) * 100
                line = (f"| {t} | {e} | {_f(np.mean(b))} ± {_f(_sd(b))} | {_f(np.mean(a))} ± {_f(_sd(a))} | "
                        f"{'+' if rel > 0 else ''}{_g(rel)}% | {_g(p)} | {len(a)} |")
                won = None
                if folds:
                    fo, fm = (_folded(rows, task=t, execution=e, arm=arm) for arm in ("open", "mpc"))
                    line += f" {fo[0]}/{fo[1]} | {fm[0]}/{fm[1]} |"
                    won = 100 * (fm[0] / fm[1] - fo[0] / fo[1])
                lines.append(line)
                if e == "mismatched" and t.startswith("cloth"):
                    cost = (f"{_g(-rel)}% below open loop's" if rel <= 0 else f"{_g(rel)}% above open loop's")
                    rate = "" if won is None else f" and its success rate {won:+.0f} points"
                    met = -rel >= 30 or (won is not None and won >= 30)
                    verdicts.append(f"- {t}: under mismatch MPC's mean executed cost is {cost}{rate} (target: 30% "
                                    f"below, or 30 points more success): **{'met' if met else 'missed'}**.")
        lines += [""] + verdicts + [""]
        if (mpc_dir / "figures" / "mpc.png").exists():
            lines += [f"![mpc]({os.path.relpath(docs / 'figures' / 'mpc.png', out_parent)})", "",
                      "Mean executed final cost (± one sample standard deviation over seeds) of open loop and MPC, on the "
                      "nominal and the mismatched model.", ""]
    if has(coarse_csv) and not coarse_rows:
        lines += ["The coarse curve was not part of this study (`coarse=false`); planning on a coarse cloth is timed "
                  "by `python -m experiments.bench.fold` (README, 'Time to fold').", ""]
    if coarse_rows:
        rows = coarse_rows
        full = [r for r in rows if r["model"] == "full"]
        f_cost = np.mean([float(r["final_cost"]) for r in full]) if full else np.nan
        f_time = np.mean([float(r["planning_seconds"]) for r in full]) if full else np.nan
        folds = "success" in rows[0]
        materials = sorted({r.get("material") or "(material not recorded)" for r in rows})
        lines += [f"{rows[0]['task']}, cloth material {' / '.join(materials)}: planned on M x M, executed and scored "
                  "on the full cloth, nominal model.", "",
                  "| planning cloth | particles | executed cost (m) | planning s | speed-up | cost vs full | seeds |"
                  + (" folded |" if folds else ""),
                  "|---|---|---|---|---|---|---|" + ("---|" if folds else "")]
        from experiments.studies.cells import flag
        from experiments.studies.mpc import fine_iterations_of, fine_suffix

        rate = lambda rs: sum(flag(r["success"]) for r in rs) / len(rs)  # noqa: E731
        hits = []
        # "coarse" plans on M x M; "coarse+fineK" then refines by K CEM iterations on the full cloth
        groups = sorted({(r["model"], r["coarse_dim"]) for r in rows if r["model"].startswith("coarse")},
                        key=lambda g: (g[0], int(g[1])))
        for model, m in groups + [("full", "full")]:
            rs = full if m == "full" else [r for r in rows if (r["model"], r["coarse_dim"]) == (model, m)]
            if not rs:
                continue
            c = np.mean([float(r["final_cost"]) for r in rs])
            ts = np.mean([float(r["planning_seconds"]) for r in rs])
            label = f"full ({rs[0]['particles']} particles)" if m == "full" else f"{m} x {m}{fine_suffix(model)}"
            n_folded = sum(flag(r["success"]) for r in rs) if folds else None
            lines.append(f"| {label} | {rs[0]['planning_particles']} | {_f(c)} | {ts:.1f} | {f_time / ts:.1f}x | "
                         f"{(c / f_cost - 1) * 100:+.0f}% | {len(rs)} |" + (f" {n_folded}/{len(rs)} |" if folds else ""))
            both_fold = not folds or (full and rate(rs) >= 0.9 and rate(full) >= 0.9)
            if m != "full" and f_time / ts >= 5 and c <= 1.2 * f_cost and both_fold:
                k = fine_iterations_of(model)
                hits.append(f"{m} (then {k} on the full cloth)" if k else m)
        lines += ["", "Target: at some M, at least 5x faster planning with an executed cost within 20% of planning "
                  "on the full cloth" + (", both folding (at least 90% of the seeds each)" if folds else "")
                  + f": **{'met at M = ' + ', '.join(hits) if hits else 'missed'}**."
                  + ("" if folds else " Read it with the success table: a cost ratio between plans that both leave "
                                      "the cloth unfolded says nothing about folding."), ""]
        if (coarse_dir / "figures" / "coarse.png").exists():
            lines += [f"![coarse]({os.path.relpath(docs / 'figures' / 'coarse.png', out_parent)})", "",
                      "Executed cost on the full cloth and planning time against the planning cloth's side.", ""]
    return lines


def planned_on(rows: list[dict]) -> str:
    """A sentence on the cloth the plans were made on and the material, from a study CSV's
    ``planner_model``, ``coarse_dim``, ``fine_iterations`` and ``material`` columns ("" when
    the CSV predates them)."""
    models = {(r.get("planner_model"), r.get("coarse_dim"), r.get("fine_iterations")) for r in rows}
    materials = sorted({r.get("material") for r in rows if r.get("material")})
    if not any(m[0] for m in models):
        return ""
    parts = []
    for model, dim, fine in sorted(models, key=str):
        if model == "coarse":
            parts.append(f"a {dim} x {dim} cloth (`planner.model=coarse`)"
                         + (f", each plan then refined by {fine} CEM iteration(s) on the task's cloth"
                            if fine not in (None, "", "0", 0) else ""))
        else:
            parts.append("the task's own cloth")
    return (" The plans were made on " + " / ".join(parts)
            + (f"; cloth material {' / '.join(materials)}." if materials else "."))


def mismatch_section(mismatch_dir: Path, docs: Path, out_parent: Path) -> list[str]:
    """Issue 19's mismatch sweep (``python -m experiments.studies.mismatch``), from
    ``mismatch.csv`` in ``mismatch_dir``: per task and execution model, open loop against MPC,
    and where closed loop pays by the issue's bar."""
    from experiments.studies import mismatch as M
    from kp_warp.io import atomic_write_bytes

    path = mismatch_dir / "mismatch.csv"
    rows = read_csv(path) if path.exists() else []
    if not rows:
        return []
    atomic_write_bytes(docs / "results" / "mismatch.csv", path.read_bytes())
    lines = ["## Where closed loop pays: a sweep of model mismatch", "",
             f"From `python -m experiments.studies.mismatch` ({mismatch_dir}; docs/results/mismatch.csv). Plans are "
             "made on the task's model and executed on one that differs in one factor: every spring's stiffness "
             "(`stiffnessS`, x S), the ground friction (`frictionF`, the coefficient F) or every mass (`massM`, "
             "x M). MPC replans from the state reached at the open loop's planning rollouts."
             + planned_on(rows), "", M.markdown_table(rows), ""]
    for task in dict.fromkeys(r["task"] for r in rows):
        cmp = {e: M.compare(rows, task, e) for e in dict.fromkeys(r["execution"] for r in rows if r["task"] == task)
               if e != "nominal"}
        cmp = {e: c for e, c in cmp.items() if c is not None}
        if not cmp:
            lines.append(f"- {task}: no mismatched model has both an open-loop and an MPC run to compare.")
            continue
        pays = [e for e, c in cmp.items() if c["pays"]]
        lines.append(f"- {task}: closed loop pays under " + (", ".join(pays) if pays else "none of the models")
                     + f" ({len(cmp)} compared).")
    fig = mismatch_dir / "figures" / "mismatch.png"
    if fig.exists():
        atomic_write_bytes(docs / "figures" / "mismatch.png", fig.read_bytes())
        lines += ["", f"![mismatch]({os.path.relpath(docs / 'figures' / 'mismatch.png', out_parent)})", "",
                  "Executed cost against each factor (mean ± one standard deviation over seeds), one line per arm; "
                  "dashed, the nominal model's mean."]
    return lines + [""]


def make_results(sweep_dir, out=None, csv_path=None, docs=None, prefix: str = "sweep_",
                 note: str | None = None, mpc_dir=None, coarse_dir=None, mismatch_dir=None) -> Path:
    from kp_warp.io import atomic_write_bytes

    sweep_dir = Path(sweep_dir)
    csv_path = Path(csv_path) if csv_path else sweep_dir / "results.csv"
    out = Path(out) if out else REPO / "RESULTS.md"
    docs = Path(docs) if docs else REPO / "docs"
    all_rows = read_csv(csv_path)
    rows = ok_rows(all_rows)
    if not rows:
        raise ValueError(f"{csv_path} holds no finished run")
    log_path = sweep_dir / "sweep.json"
    sweep_log = json.loads(log_path.read_text()) if log_path.exists() else {}
    figs, csv_copy = copy_artifacts(sweep_dir, csv_path, docs, prefix)
    simp_path = sweep_dir / "simplify_paper.csv"
    paper_rows = read_csv(simp_path) if simp_path.exists() else None
    if paper_rows:
        from kp_warp.io import atomic_write_bytes as _w

        _w(docs / "results" / "simplify_paper.csv", simp_path.read_bytes())
    rel = lambda p: os.path.relpath(p, out.parent)  # noqa: E731
    seeds = sorted({int(r["seed"]) for r in rows})
    # rows of an earlier table (experiments.aggregate --keep): no run directory here
    is_here = [(sweep_dir / r["run_dir"]).is_dir() for r in rows]
    carried = [r for r, h in zip(rows, is_here) if not h]
    here = [r for r, h in zip(rows, is_here) if h]
    lines = ["# Results", "",
             f"Generated by `python -m experiments.make_results {sweep_dir}` on "
             f"{time.strftime('%Y-%m-%d %H:%M %Z')} from {len(rows)} finished runs "
             f"({len(all_rows) - len(rows)} failed or unfinished"
             + (f"; {len(carried)} carried from an earlier table, without their run directories"
                if 0 < len(carried) < len(rows) else "") + "); the runs used the code at commit "
             f"{_counts(['`' + str(r['commit']) + '`' for r in rows if r.get('commit')], '') or _counts(['`' + str(i.get('code', 'unknown')) + '`' for i in sweep_log.get('invocations', [])], '') or 'unknown'}, "
             f"this page was generated at `{git('rev-parse', '--short', 'HEAD')}`. "
             f"Every number and verdict below is computed from the sweep table [{csv_copy.name}]({rel(csv_copy)}); "
             "nothing here is written by hand. Paper numbers are from Sec. IV-C.", "",
             f"Seeds: {len(seeds)} ({seeds[0]}–{seeds[-1]}). Tasks: {', '.join(tasks_of(rows))}.", ""]
    if note:
        # the one hand-written paragraph, marked as such: what the table cannot know about itself
        lines += [f"> **Note, written by hand at generation:** {note}", ""]
    lines += ["Reproduce with `python -m experiments.sweep sweep=NAME` (resumable), "
              "`python -m experiments.studies.simplify_paper sweeps/NAME/simplify_paper.csv` and "
              "`python -m experiments.make_results sweeps/NAME`; see docs/sweep.md.", ""]
    lines += scale_section(rows) + summary_section(rows) + success_section(rows)
    lines += reference_section(rows, docs, out.parent)
    key_lines, key_dis = key_section(rows, paper_rows)
    plan_lines, plan_dis = planner_section(rows)
    dis = key_dis + plan_dis
    lines += ["## Where we disagree with the paper", ""]
    lines += ([f"- {d}" for d in dis] if dis else ["Nowhere: every checked claim holds in our sweep."])
    lines += ["", "Our scale is not the paper's wherever the scale table differs from 200 samples (rope) / "
              "333 samples (cloth), 30 iterations and 8100–10 000 cloth particles; verdicts hold for our scale.", ""]
    lines += key_lines + plan_lines + timing_section(rows, sweep_log, paper_rows, len(carried)) + grad_section(docs)
    if mpc_dir is not None or coarse_dir is not None:
        lines += mpc_section(Path(mpc_dir) if mpc_dir else None, docs, out.parent,
                             Path(coarse_dir) if coarse_dir else None)
    if mismatch_dir is not None:
        lines += mismatch_section(Path(mismatch_dir), docs, out.parent)
    gpu = [r for r in rows if str(r["device"]).startswith("cuda")]
    lines += ["## GPU", "", (f"{len(gpu)} runs of this sweep ran on a GPU ({_counts([r['device'] for r in gpu])})."
                             if gpu else "No GPU was lent to this task, so no paper-scale GPU run was made; "
                                         "every run above ran on the CPU."), ""]
    failed = [r for r in all_rows if r["status"] != "ok"]
    if failed:
        lines += ["## Runs that did not finish", ""]
        lines += [f"- `{r['run_dir']}`: {r['status']} {r['error']}" for r in failed] + [""]
    lines += ["## Figures", ""]
    for p in figs:
        stem = p.stem[len(prefix):] if p.stem.startswith(prefix) else p.stem
        caption = FIGURE_CAPTIONS.get(stem, stem)
        if stem in PLAN_FIGURES and 0 < len(carried) < len(rows):
            caption += (f" Drawn from the {len(here)} runs whose directory is in the sweep "
                        f"({', '.join(tasks_of(here))}, seeds {_seed_span(here)}); the {len(carried)} runs carried "
                        "from an earlier table have no plan.npz here.")
            if stem == "plan_snapshots":
                caption += (" Where a median run is one of those, the panel shows the median of the runs that are "
                            "here, and its title says so.")
        lines += [f"![{stem}]({rel(p)})", "", caption, ""]
    atomic_write_bytes(out, "\n".join(lines).encode())
    return out


STUDY_HEADINGS = ("## Closed loop under model mismatch, and planning on a coarse cloth",
                  "## Where closed loop pays: a sweep of model mismatch")
"""The headings of the sections :func:`update_study_sections` owns (:func:`mpc_section`'s and
:func:`mismatch_section`'s)."""


def update_study_sections(page, mpc_dir=None, coarse_dir=None, mismatch_dir=None, docs=None) -> Path:
    """Rewrite only the MPC / coarse and mismatch sections of an existing RESULTS.md page.

    A fresh clone has no sweep run directories (they are not in git), so regenerating the
    whole page there would drop what only those directories know (the sweep's wall time,
    the plan figures). This keeps every other line of ``page`` as it is and replaces each of
    :data:`STUDY_HEADINGS`'s sections (heading to the next ``## `` heading) by the one the
    given directories generate; a section with no directory given is kept, and a new one goes
    where the old one was, else before ``## GPU``, else at the end. Each new section says the
    commit it was generated at. Written atomically.

    Raises:
        FileNotFoundError: ``page`` does not exist.
        ValueError: no directory given, or the directories generate nothing (no mpc.csv,
            coarse.csv or mismatch.csv with rows).
    """
    from kp_warp.io import atomic_write_bytes

    page = Path(page)
    if not page.is_file():
        raise FileNotFoundError(f"{page}: no page to update (run make_results on the sweep first)")
    if mpc_dir is None and coarse_dir is None and mismatch_dir is None:
        raise ValueError("give at least one of --mpc, --coarse, --mismatch")
    if coarse_dir is not None and mpc_dir is None:
        # the section holds both tables: rewriting it from the coarse curve alone would drop the MPC one
        raise ValueError("--coarse rewrites the section that also holds the MPC table: give --mpc DIR too (on a fresh "
                         "clone, a folder holding copies of docs/results/mpc.csv and docs/figures/mpc.png under figures/)")
    docs = Path(docs) if docs else REPO / "docs"
    new = {}
    if mpc_dir is not None or coarse_dir is not None:
        new[STUDY_HEADINGS[0]] = mpc_section(Path(mpc_dir) if mpc_dir else None, docs, page.parent,
                                             Path(coarse_dir) if coarse_dir else None)
    if mismatch_dir is not None:
        new[STUDY_HEADINGS[1]] = mismatch_section(Path(mismatch_dir), docs, page.parent)
    new = {h: ls for h, ls in new.items() if ls}
    if not new:
        raise ValueError(f"nothing to write: no study table with rows under {mpc_dir or coarse_dir or mismatch_dir}")
    stamp = f"_This section was regenerated at `{git('rev-parse', '--short', 'HEAD')}` on {time.strftime('%Y-%m-%d %H:%M %Z')} (`make_results --studies-only`)._"
    for h, ls in new.items():
        assert ls[0] == h, (ls[0], h)
        new[h] = [ls[0], "", stamp] + ls[1:]
    lines = page.read_text().split("\n")
    out, placed, i = [], set(), 0
    while i < len(lines):
        if lines[i] in new:
            h = lines[i]
            j = i + 1
            while j < len(lines) and not lines[j].startswith("## "):
                j += 1
            out += new[h]
            placed.add(h)
            i = j
            continue
        if lines[i] == "## GPU":
            for h in STUDY_HEADINGS:   # sections the page did not have yet, in their usual place
                if h in new and h not in placed:
                    out += new[h]
                    placed.add(h)
        out.append(lines[i])
        i += 1
    for h in STUDY_HEADINGS:
        if h in new and h not in placed:
            out += [""] + new[h]
    atomic_write_bytes(page, "\n".join(out).encode())
    return page


OPTIONS = {"dir": str, "studies_only": False, "csv": str, "out": str, "docs": str, "note": str, "mpc": str,
           "coarse": str, "mismatch": str}
OPTIONS_HELP = """Keys: ``dir`` the sweep's directory (not with ``studies_only=true``);
``studies_only=true`` rewrites only the MPC / coarse and mismatch sections of the existing
page (``out``, default RESULTS.md) from ``mpc`` / ``coarse`` / ``mismatch``, keeping every
other line (for a fresh clone, which has no sweep run directories); ``csv`` the sweep CSV
(default DIR/results.csv); ``out`` the page to write (default RESULTS.md at the repository
root); ``docs`` where figures/ and results/ copies go (default docs/); ``note`` a
hand-written paragraph shown, marked as such, under the header; ``mpc`` the MPC study's
directory (``python -m experiments.studies.mpc``: mpc.csv, coarse.csv, figures/);
``coarse`` a directory whose coarse.csv (``python -m experiments.studies.mpc mpc=false``)
replaces the MPC study's coarse curve; ``mismatch`` the mismatch study's directory
(``python -m experiments.studies.mismatch``: mismatch.csv, figures/)."""


def main(argv=None) -> None:
    import sys

    from experiments.common import parse_options

    a = parse_options(argv, OPTIONS, __doc__ + "\n" + OPTIONS_HELP)

    def fail(message: str):
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)

    if a["studies_only"]:
        if a["dir"] is not None:
            fail("studies_only=true takes no dir")
        try:
            page = update_study_sections(a["out"] or REPO / "RESULTS.md", a["mpc"], a["coarse"], a["mismatch"], a["docs"])
        except (FileNotFoundError, ValueError) as e:
            fail(str(e))
        print(f"wrote {page}")
        return
    if a["dir"] is None:
        fail("a sweep directory is needed: dir=SWEEP_DIR (or studies_only=true)")
    page = make_results(a["dir"], a["out"], a["csv"], a["docs"], note=a["note"], mpc_dir=a["mpc"],
                        coarse_dir=a["coarse"], mismatch_dir=a["mismatch"])
    print(f"wrote {page}")


if __name__ == "__main__":
    main()
