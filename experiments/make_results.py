"""``RESULTS.md`` from a sweep: ``python -m experiments.make_results dir=SWEEP_DIR [out=RESULTS.md]``.

Every number and every verdict in the page is computed here from the sweep's CSV
(``SWEEP_DIR/results.csv``, else ``SWEEP_DIR/sweep.csv``) and its log (``SWEEP_DIR/sweep.json``,
for the wall time and the machine); nothing is simulated again. The paper's claims are
encoded in :data:`PAPER_CLAIMS` and :data:`PAPER_ELEMENTS`, and each is checked against our
numbers with Welch's 95% interval of the difference of mean final costs
(:func:`experiments.aggregate.welch_ci`). Where we disagree, the page says so.

What the table cannot know (each task's command and wall time, what the snapshots show) is
read from ``docs/results/sweep_notes.yaml`` (:data:`NOTES`), written by hand, and the page
marks it as such.

The figures of ``SWEEP_DIR/figures`` (``python -m experiments.plot``) and the CSV are
copied into ``docs/figures/`` and ``docs/results/`` so the page renders from the repository.
A directory without figures (a clone holds no run directories, so it cannot redraw the two
figures read from ``plan.npz``) keeps the copies already in ``docs/figures/`` and the page
shows those. On such a clone the page is regenerated from the tables in docs/results alone::

    python -m experiments.make_results dir=docs/results mpc=docs/results mismatch=docs/results
"""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import numpy as np

from .aggregate import floats, mean_ci, ok_rows, read_csv, welch_ci
from .common import REPO, WORK, cpu_name, git
from .plot import planner_label, planners_of, tasks_of

NOTES = Path("results") / "sweep_notes.yaml"
"""The hand-written notes of the sweep, relative to the docs folder (keys: ``machine``, ``rows``,
``plan_figures``, ``snapshots``, ``findings``; see the file)."""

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


def _anchor(heading: str) -> str:
    """The fragment GitHub gives a markdown heading (``## Key particles (x)`` -> ``#key-particles-x``)."""
    text = heading.lstrip("#").strip().lower()
    return "#" + "".join(c for c in text if c.isalnum() or c in " -_").replace(" ", "-")


def _pointer(*keys) -> str:
    """An RFC 6901 JSON pointer to ``keys`` (``~`` and ``/`` escaped)."""
    return "".join("/" + str(k).replace("~", "~0").replace("/", "~1") for k in keys)


def _jlink(text: str, path: Path, out_parent: Path, *keys) -> str:
    """``text`` as a link into the JSON file that holds the number, at its JSON pointer."""
    return f"[{text}]({os.path.relpath(path, out_parent)}#{_pointer(*keys)})"


def load_notes(docs: Path) -> dict:
    """The hand-written notes of the sweep (:data:`NOTES` under ``docs``); {} when absent."""
    import yaml

    path = Path(docs) / NOTES
    return (yaml.safe_load(path.read_text()) or {}) if path.exists() else {}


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


KEY_HEADING = "## Key particles (paper Sec. IV-C.1, Fig. 4)"
PLANNER_HEADING = "## Planners: final cost (paper Sec. IV-C.2, Fig. 7)"
GAP_HEADING = "### The gap grows with the task's difficulty"
SNAPSHOT_HEADING = "## What the plans do"


def _key_table(rows, scale: str) -> tuple[list[str], list[str]]:
    """The key-particle table of ``rows`` and the tasks whose size differs from the paper's."""
    out = ["| task | particles | paper | ours: N_S | ours: key particles | verdict |",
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
            disagreements.append(t)
        out.append(f"| {t} | {parts} | {paper[0]} {paper[1]} | {_counts(n_el)} | {_counts(n_key)} | {v} |")
    return out + [""], disagreements


def key_section(rows, paper_rows=None, figure: list[str] = ()) -> tuple[list[str], list[str]]:
    """Key-particle counts of the sweep's runs (last subgoal) and, if given, of the
    simplification-only run at the paper's scale (``experiments.studies.simplify_paper``),
    with ``figure`` (markdown lines) below; and the disagreements with the paper, one line
    per scale naming the tasks (the numbers stay in the tables)."""
    out = [KEY_HEADING, "",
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
        if dis:
            disagreements.append(f"The simplified model's size differs from the paper's at the paper's scale: "
                                 f"{', '.join(dis)} ([Key particles]({_anchor(KEY_HEADING)})).")
    lines, dis = _key_table(rows, "sweep scale")
    out += ["### In the sweep (its goals, at the sweep's scale)", ""] + lines + list(figure)
    if dis:
        disagreements.append(f"The simplified model's size differs from the paper's at the sweep's scale: "
                             f"{', '.join(dis)} ([Key particles]({_anchor(KEY_HEADING)})).")
    return out, disagreements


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


def planner_section(rows, figures: list[str] = (), findings: dict | None = None) -> tuple[list[str], list[str]]:
    """Per task: the winner and each of the paper's claims as Welch comparisons of mean final
    cost, then the task's hand-written ``findings``; the gap across the three-layer folds;
    ``figures`` (markdown lines) under the intro. Returns the lines and the disagreements
    (words and a link to the table; the numbers stay in it)."""
    findings = findings or {}
    out = [PLANNER_HEADING, "",
           "Each table compares two planners' mean executed final costs (the summary table's means) with "
           "Welch's 95% interval of the difference A − B and its p; the percentage is of B's mean. *Winner* is "
           "the lowest mean, the runner-up the next.", ""]
    plan_gap = []
    for t in tasks_of(rows):
        for p in planners_of([r for r in rows if r["task"] == t and r["planner"] != "scripted"]):
            last = [floats(r["cost_history"])[-1] for r in rows
                    if r["task"] == t and r["planner"] == p and r["cost_history"]]
            if last and _f(float(np.mean(last))) != _f(float(np.mean(costs(rows, t, p)))):
                plan_gap.append((t, p, float(np.mean(last))))
    if plan_gap:
        out += ["Where a CEM planner's mean best cost at its last iteration (last subgoal, the planning model's) "
                "differs from its mean executed final cost:", "", "| task | planner | mean best cost at the last CEM "
                "iteration, last subgoal (m) |", "|---|---|---|"]
        out += [f"| {t} | {planner_label(p)} | {_f(c)} |" for t, p, c in plan_gap] + [""]
    else:
        out += ["On every task each CEM planner's mean best cost at its last iteration (last subgoal, the planning "
                "model's) equals its mean executed final cost to the digits shown.", ""]
    out += list(figures)
    disagreements = []
    for t in tasks_of(rows):
        ps = planners_of([r for r in rows if r["task"] == t])
        means = {p: float(np.mean(costs(rows, t, p))) for p in ps if len(costs(rows, t, p))}
        ranked = sorted(means, key=lambda p: (not np.isfinite(means[p]), means[p]))
        pairs = [(a, b, words) for task, a, b, words in PAPER_CLAIMS if task == t and a in means and b in means]
        out += [f"### {t}", ""]
        winner_row = None
        if len(ranked) >= 2:
            w, r2 = ranked[0], ranked[1]
            out += [f"Winner: **{planner_label(w)}**; runner-up {planner_label(r2)}.", ""]
            if not any({a, b} == {w, r2} for a, b, _ in pairs):
                d, lo, hi, pv = welch_ci(costs(rows, t, w), costs(rows, t, r2))
                sig = "significant" if np.isfinite(hi) and hi < 0 else "not significant"
                winner_row = (w, r2, None, f"{sig} at 95%")
        out += ["| A − B | the paper says | ours | mean difference (m) | % of B | 95% CI (m) | Welch p |",
                "|---|---|---|---|---|---|---|"]
        for a, b, words, v in ([winner_row] if winner_row else []) + [(a, b, words, None) for a, b, words in pairs]:
            ca, cb = costs(rows, t, a), costs(rows, t, b)
            if v is None:
                v, _ = verdict(ca, cb)
                if v.startswith("disagrees"):
                    disagreements.append(f"{t}: the paper says {words}; ours **{v}** ([{t}](#{t})).")
                v = v if v.startswith("agrees") else f"**{v}**"
            d, lo, hi, pv = welch_ci(ca, cb)
            mb = float(np.mean(cb))
            rel = d / mb * 100 if mb else np.nan
            both = " (winner and runner-up)" if len(ranked) >= 2 and {a, b} == set(ranked[:2]) else ""
            out.append(f"| {planner_label(a)} − {planner_label(b)}{both} | {words or '–'} | {v} | {_f(d)} | "
                       f"{'+' if rel > 0 else ''}{_g(rel)}% | [{_f(lo)}, {_f(hi)}] | {_g(pv)} |")
        out.append("")
        if findings.get(t):
            out += [f"- {x}" for x in findings[t]] + [""]
    gaps = []
    for t in GAP_TASKS:
        a, b = costs(rows, t, "cem_original"), costs(rows, t, "cem_simple")
        if len(a) and len(b):
            gaps.append((t, welch_ci(a, b)))
    if len(gaps) == len(GAP_TASKS):
        out += [GAP_HEADING, "",
                "The paper: the CEM(Original) − CEM(Simple) gap grows from side to reflective to underneath folding.",
                "", "| task | CEM(Original) − CEM(Simple) (m) | 95% CI (m) |", "|---|---|---|"]
        out += [f"| {t} | {_f(g[0])} | [{_f(g[1])}, {_f(g[2])}] |" for t, g in gaps]
        grows = all(gaps[i][1][0] < gaps[i + 1][1][0] for i in range(len(gaps) - 1))
        out += ["", f"Ours: the mean gap {'grows' if grows else '**does not grow**'} in that order"
                + ("." if grows else ", which disagrees with the paper."), ""]
        if not grows:
            disagreements.append("The CEM(Original) − CEM(Simple) gap does not grow from side to reflective to "
                                 f"underneath folding ([the gap]({_anchor(GAP_HEADING)})).")
    return out, disagreements


def machine_words(sweep_log: dict, notes: dict) -> str:
    """The machine the sweep's runs ran on: from ``sweep.json``'s invocations, else the notes'
    ``machine``, else this machine (``experiments.common.cpu_name``), said to be this one."""
    inv = sweep_log.get("invocations", [])
    names = [i.get("cpu_name") for i in inv if i.get("cpu_name")]
    if names:
        return (f"{_counts(names)}, {_counts([i.get('cpu_count') for i in inv])} cores, "
                f"{_counts([i.get('n_jobs') for i in inv])} runs in parallel (sweep.json)")
    if notes.get("machine"):
        return " ".join(str(notes["machine"]).split())
    return f"not recorded; this page was generated on {cpu_name()}, {os.cpu_count()} cores"


def timing_section(rows, sweep_log: dict, paper_rows=None, n_carried: int = 0) -> list[str]:
    inv = sweep_log.get("invocations", [])
    out = ["## Timings", "",
           "Ours on the machine of [Provenance](#provenance); the paper's on a Xeon E5-2650 with a GTX 1070, "
           "8 rollout processes.", "",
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
    runs = (f"{len(rows)} finished runs add up to {wall.sum() / 60:.1f} min of run time "
            f"(median {np.median(wall):.1f} s per run)")
    if inv:
        total = sum(float(i.get("wall_seconds", 0)) for i in inv)
        out.append(f"The sweep took **{total / 60:.1f} min** of wall time over {len(inv)} invocation(s) of "
                   f"`python -m experiments.sweep` (n_jobs {_counts([i.get('n_jobs') for i in inv])}); its {runs}."
                   + (f" sweep.json logs only the invocations that ran in this directory; {n_carried} of the runs "
                      "were carried from an earlier table, and their invocations are not in it."
                      if n_carried else ""))
    else:
        out.append(f"The {runs}; each task's wall time is in [Provenance](#provenance).")
    return out + [""]


def copy_artifacts(sweep_dir: Path, csv_path: Path, docs: Path, prefix: str) -> tuple[list[Path], Path]:
    """Copy the figures and the CSV into ``docs`` (atomically) and return their new paths."""
    from kp_warp.io import atomic_write_bytes

    figs = []
    for p in sorted((sweep_dir / "figures").glob("*.png")):
        figs.append(atomic_write_bytes(docs / "figures" / f"{prefix}{p.name}", p.read_bytes()))
    csv_copy = docs / "results" / f"{prefix.rstrip('_') or 'sweep'}.csv"
    if not (csv_copy.exists() and csv_copy.resolve() == Path(csv_path).resolve()):   # the table itself: no copy
        atomic_write_bytes(csv_copy, csv_path.read_bytes())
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


def grad_section(docs: Path, out_parent: Path | None = None) -> list[str]:
    """cem_grad against cem_simple, from ``docs/results/bench_grad_*.json`` (experiments.bench.grad);
    every number read from a JSON file is a link to it at its JSON pointer (``out_parent``: the
    page's folder, default the repository's)."""
    out_parent = Path(out_parent) if out_parent is not None else WORK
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
            at = lambda text, *keys: _jlink(text, f, out_parent, *keys)  # noqa: E731
            verdicts.append(f"- {f.name}: cloth {at(str(data['dim']), 'dim')} x {data['dim']} particles (the paper's "
                            f"size), {at(str(b['cloth']['population']), 'budgets', 'cloth', 'population')} samples x "
                            f"{at(str(b['cloth']['iterations']), 'budgets', 'cloth', 'iterations')} iterations; rope "
                            f"{at(str(b['rope']['population']), 'budgets', 'rope', 'population')} x "
                            f"{at(str(b['rope']['iterations']), 'budgets', 'rope', 'iterations')}.")
        for task, t in data["tasks"].items():
            for i, r in enumerate(t["rows"]):
                at = lambda key, text: _jlink(text, f, out_parent, "tasks", task, "rows", i, key)  # noqa: E731
                reach = r["grad_rollouts_to_reach"]
                lines.append(f"| {task} | {r['seed']} | {at('simple_cost', _f(r['simple_cost']))} | "
                             f"{at('grad_cost', _f(r['grad_cost']))} | "
                             f"{at('grad_rollouts_to_reach', str(reach)) if reach is not None else 'not reached'} | "
                             f"{at('simple_rollouts', str(r['simple_rollouts']))} | "
                             f"{at('simple_wall_s', format(r['simple_wall_s'], '.1f'))} / "
                             f"{at('grad_wall_s', format(r['grad_wall_s'], '.1f'))} |")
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
    tape = [(f, task, i, r) for f in files for task, t in json.loads(f.read_text())["tasks"].items()
            for i, r in enumerate(t["rows"]) if r.get("tape_gap_m") is not None]
    if tape:
        lines_t = ["", "What the tape's missing self-collision costs (cem_grad's refinements, per run): the tape's error "
                   "on elites the full simulator scored, and the improvement the Adam steps made on the tape against "
                   "the improvement left once the refined samples are re-scored with self-collision on.", "",
                   "| task | seed | mean abs(tape − full) on the same elites (m) | gain on the tape (m) | gain re-scored (m) | "
                   "refined samples |", "|---|---|---|---|---|---|"]
        for f, task, i, r in tape:
            at = lambda key, text: _jlink(text, f, out_parent, "tasks", task, "rows", i, key)  # noqa: E731
            lines_t.append(f"| {task} | {r['seed']} | {at('tape_gap_m', _f(r['tape_gap_m']))} | "
                           f"{at('tape_gain_m', _f(r['tape_gain_m']))} | {at('full_gain_m', _f(r['full_gain_m']))} | "
                           f"{at('refined_samples', str(r['refined_samples']))} |")
        lines += lines_t
    return lines + [""] + verdicts + [""]


def _is_docs(d: Path | None, docs: Path) -> bool:
    """Whether study directory ``d`` is the docs' own ``results`` folder (nothing to copy)."""
    return d is not None and Path(d).resolve() == (Path(docs) / "results").resolve()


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
    from .studies.cells import flag

    sel = [r for r in rows if all(r[k] == v for k, v in where.items())]
    return sum(flag(r["success"]) for r in sel), len(sel)


def mpc_section(mpc_dir: Path | None, docs: Path, out_parent: Path, coarse_dir: Path | None = None) -> list[str]:
    """The MPC study (``python -m experiments.studies.mpc``), from ``mpc.csv`` in
    ``mpc_dir`` and ``coarse.csv`` in ``coarse_dir`` (default ``mpc_dir``): open loop against
    MPC on the nominal and the mismatched model, and the executed cost, folds and planning
    time against the coarse cloth's side. A directory without ``figures/`` (docs/results on a
    clone) shows the figure already in ``docs/figures``."""
    from kp_warp.io import atomic_write_bytes

    coarse_dir = coarse_dir if coarse_dir is not None else mpc_dir
    mpc_csv = mpc_dir / "mpc.csv" if mpc_dir is not None else None
    coarse_csv = coarse_dir / "coarse.csv" if coarse_dir is not None else None
    has = lambda p: p is not None and p.exists()  # noqa: E731
    if not has(mpc_csv) and not has(coarse_csv):
        return []
    rows = read_csv(mpc_csv) if has(mpc_csv) else []
    coarse_rows = read_csv(coarse_csv) if has(coarse_csv) else []
    sources = [str(d) for d, r in ((mpc_dir, rows), (coarse_dir, coarse_rows)) if r and not _is_docs(d, docs)]
    sources = " and ".join(dict.fromkeys(sources))
    lines = ["## Closed loop under model mismatch, and planning on a coarse cloth", "",
             f"From `python -m experiments.studies.mpc`"
             + (f" ({sources}; the CSVs are copied to docs/results/)." if sources else " (docs/results/mpc.csv, "
                "docs/results/coarse.csv).")]
    if rows:
        lines[-1] += (f" Plans are made on the task's model; *mismatched* executes them on {mismatch_words(rows)}. "
                      f"MPC replans every {_setting(rows, 'replan_every', arm='mpc')} actions from the state reached, "
                      "at equal total planning rollouts (experiments/studies/mpc.py).")
    else:
        lines[-1] += " The open loop against MPC comparison was not part of these runs."
    lines.append("")
    for d, name, fig, found in ((mpc_dir, "mpc.csv", "mpc.png", rows), (coarse_dir, "coarse.csv", "coarse.png", coarse_rows)):
        if found and not _is_docs(d, docs):   # an empty CSV (a study that skipped this part) never replaces a real copy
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
                    rate = "" if won is None else f": MPC's success rate {won:+.0f} points against open loop's"
                    met = -rel >= 30 or (won is not None and won >= 30)
                    verdicts.append(f"- {t} under mismatch{rate}; target (MPC's mean executed cost 30% below open "
                                    f"loop's, or 30 points more success) **{'met' if met else 'missed'}**.")
        lines += [""] + verdicts + [""]
        if (mpc_dir / "figures" / "mpc.png").exists() or (docs / "figures" / "mpc.png").exists():
            lines += [f"![mpc]({os.path.relpath(docs / 'figures' / 'mpc.png', out_parent)})", "",
                      "Mean executed final cost (± one sample standard deviation over seeds) of open loop and MPC, on the "
                      "nominal and the mismatched model.", ""]
    if has(coarse_csv) and not coarse_rows:
        lines += ["The coarse curve was not part of this study (`coarse=false`); planning on a coarse cloth is timed "
                  "by `python -m experiments.bench.fold` (docs/performance.md, 'Time to fold').", ""]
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
        from .studies.cells import flag
        from .studies.mpc import fine_iterations_of, fine_suffix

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
        if (coarse_dir / "figures" / "coarse.png").exists() or (docs / "figures" / "coarse.png").exists():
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
    """The mismatch sweep (``python -m experiments.studies.mismatch``), from ``mismatch.csv``
    in ``mismatch_dir``: per task and execution model, open loop against MPC, and where closed
    loop pays (:func:`experiments.studies.mismatch.compare`'s bar). A directory without
    ``figures/`` shows the figure already in ``docs/figures``."""
    from .studies import mismatch as M
    from kp_warp.io import atomic_write_bytes

    path = mismatch_dir / "mismatch.csv"
    rows = read_csv(path) if path.exists() else []
    if not rows:
        return []
    here = _is_docs(mismatch_dir, docs)
    if not here:
        atomic_write_bytes(docs / "results" / "mismatch.csv", path.read_bytes())
    lines = ["## Where closed loop pays: a sweep of model mismatch", "",
             f"From `python -m experiments.studies.mismatch` ({'' if here else f'{mismatch_dir}; '}"
             "docs/results/mismatch.csv). Plans are "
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
    if fig.exists() and not here:
        atomic_write_bytes(docs / "figures" / "mismatch.png", fig.read_bytes())
    if (docs / "figures" / "mismatch.png").exists():
        lines += ["", f"![mismatch]({os.path.relpath(docs / 'figures' / 'mismatch.png', out_parent)})", "",
                  "Executed cost against each factor (mean ± one standard deviation over seeds), one line per arm; "
                  "dashed, the nominal model's mean."]
    return lines + [""]


def snapshot_section(rows, figure: list[str], notes: dict) -> list[str]:
    """The plan-snapshot figure and, per task and planner, the run each panel shows (the
    median-cost seed, :func:`experiments.plot.snapshot_runs`'s pick over every row) with its
    cost from the table and what the panel shows (the notes' ``snapshots``, hand-written)."""
    from .plot import _median_run

    if not figure:
        return []
    words = notes.get("snapshots") or {}
    out = [SNAPSHOT_HEADING, ""] + list(figure)
    if not words:
        return out
    out += ["The panels' runs, from the table, and what each final state shows (written by hand from the figure "
            "and the runs; layer order: the share of each folded layer on the layer below).", "",
            "| task | planner | seed | final cost (m) | % of size | layer order | the final state |",
            "|---|---|---|---|---|---|---|"]
    for t in tasks_of(rows):
        for p in planners_of(rows):
            pr = [r for r in rows if r["task"] == t and r["planner"] == p]
            if not pr or not (words.get(t) or {}).get(p):
                continue
            r = _median_run(pr)
            c = float(r["final_cost"])
            size = float(r["object_size_m"]) if r.get("object_size_m") else np.nan
            order = _g(float(r["layer_order"])) if r.get("layer_order") else "–"
            out.append(f"| {t} | {planner_label(p)} | {r['seed']} | {_f(c)} | {_g(100 * c / size)}% | {order} | "
                       f"{words[t][p]} |")
    return out + [""]


def provenance_section(command: str, csv_copy: Path, rel, all_rows, rows, carried, sweep_log: dict,
                       notes: dict, note: str | None, notes_path: Path) -> list[str]:
    """Short bullets: the command and commit that made the page, the runs it reads, the code
    each task's rows ran (the table's ``commit``), the notes' commands and wall times, the
    machine."""
    seeds = sorted({int(r["seed"]) for r in rows})
    out = ["## Provenance", "",
           f"- Page: `{command}` at `{git('rev-parse', '--short', 'HEAD')}`; every table is computed from "
           f"[{csv_copy.name}]({rel(csv_copy)}) and the study tables named in each section. Paper numbers are "
           "from Sec. IV-C.",
           f"- Runs: {len(rows)} finished ({len(all_rows) - len(rows)} failed or unfinished), {len(seeds)} seeds "
           f"({seeds[0]}–{seeds[-1]}); " + ("read from the table alone: run directories are not in git, so a clone "
                                            "regenerates the page with this command, and the figures drawn from "
                                            "them are the copies in docs/figures."
                                            if len(carried) == len(rows) else
                                            f"{len(carried)} carried from an earlier table without their run "
                                            f"directories, {len(rows) - len(carried)} with theirs." if carried
                                            else "every run with its directory."),
           f"- Machine: {machine_words(sweep_log, notes)}. Device: "
           f"{_counts([str(r['device']) for r in rows])} (the table's `device`)."]
    if note:
        out.append(f"- Note, written by hand: {note}")
    by_task = dict(notes.get("rows") or {})
    out += ["", "How each task's rows were made: the code (the table's `commit`, with its count of runs)"
            + (f", and the commands and wall times written by hand in [{NOTES.name}]({rel(notes_path)})." if by_task
               else "."), ""]
    groups = [k for k in by_task if k != "all"]
    listed = {t for k in groups for t in k.split(", ")}
    for key in groups + [t for t in tasks_of(rows) if t not in listed]:
        tasks = key.split(", ")
        code = _counts(["`" + str(r["commit"]) + "`" for r in rows if r["task"] in tasks and r.get("commit")],
                       "unknown")
        out.append(f"- {key}: code {code}.")
        out += [f"  - {x}" for x in by_task.get(key) or []]
    if by_task.get("all"):
        out.append("- Every task:")
        out += [f"  - {x}" for x in by_task["all"]]
    out += ["", "To make a sweep and its page: `python -m experiments.sweep sweep=NAME` (resumable), "
            "`python -m experiments.studies.simplify_paper out=sweeps/NAME/simplify_paper.csv`, "
            "`python -m experiments.make_results dir=sweeps/NAME`; docs/sweep.md.", ""]
    return out


def _arg(path) -> str:
    """A path for the command line the page names: relative to the repository when inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(WORK)) if p.is_relative_to(WORK) else str(path)


def _figure_lines(fig: Path | None, stem: str, caption: str, rel) -> list[str]:
    return [f"![{stem}]({rel(fig)})", "", caption, ""] if fig is not None else []


def make_results(sweep_dir, out=None, csv_path=None, docs=None, prefix: str = "sweep_",
                 note: str | None = None, mpc_dir=None, coarse_dir=None, mismatch_dir=None) -> Path:
    """Write the page (``out``, default RESULTS.md) from ``sweep_dir``; see the module docstring.

    The command the provenance bullets name is rebuilt from these arguments."""
    from kp_warp.io import atomic_write_bytes

    sweep_dir = Path(sweep_dir)
    command = " ".join(["python -m experiments.make_results", f"dir={_arg(sweep_dir)}"]
                       + [f"{k}={_arg(v)}" for k, v in (("csv", csv_path), ("out", out), ("docs", docs),
                                                        ("mpc", mpc_dir), ("coarse", coarse_dir),
                                                        ("mismatch", mismatch_dir)) if v]
                       + (["note=..."] if note else []))
    if csv_path is None and not (sweep_dir / "results.csv").exists() and (sweep_dir / "sweep.csv").exists():
        csv_path = sweep_dir / "sweep.csv"   # docs/results on a clone: the sweep's table copy
    csv_path = Path(csv_path) if csv_path else sweep_dir / "results.csv"
    out = Path(out) if out else WORK / "RESULTS.md"
    docs = Path(docs) if docs else WORK / "docs"
    all_rows = read_csv(csv_path)
    rows = ok_rows(all_rows)
    if not rows:
        raise ValueError(f"{csv_path} holds no finished run")
    log_path = sweep_dir / "sweep.json"
    sweep_log = json.loads(log_path.read_text()) if log_path.exists() else {}
    notes = load_notes(docs)
    copied, csv_copy = copy_artifacts(sweep_dir, csv_path, docs, prefix)
    simp_path = sweep_dir / "simplify_paper.csv"
    paper_rows = read_csv(simp_path) if simp_path.exists() else None
    if paper_rows and not _is_docs(sweep_dir, docs):
        atomic_write_bytes(docs / "results" / "simplify_paper.csv", simp_path.read_bytes())
    rel = lambda p: os.path.relpath(p, out.parent)  # noqa: E731
    # rows of an earlier table (experiments.aggregate keep=...): no run directory here
    is_here = [(sweep_dir / r["run_dir"]).is_dir() for r in rows]
    carried = [r for r, h in zip(rows, is_here) if not h]
    here = [r for r, h in zip(rows, is_here) if h]
    # each figure: the sweep's copy, else the one docs/figures already holds (a clone cannot redraw them all)
    figs = {p.stem[len(prefix):]: p for p in copied}
    for stem in FIGURE_CAPTIONS:
        if stem not in figs and (docs / "figures" / f"{prefix}{stem}.png").exists():
            figs[stem] = docs / "figures" / f"{prefix}{stem}.png"

    shown_plan_figure = []   # the first plan figure's caption says which runs; the other refers to it

    def figure(stem: str) -> list[str]:
        if stem not in figs:
            return []
        caption = FIGURE_CAPTIONS[stem]
        if stem in PLAN_FIGURES and shown_plan_figure and (0 < len(carried) < len(rows) or not copied):
            caption += f" Drawn from the runs of the [{shown_plan_figure[0]}]({_anchor(SNAPSHOT_HEADING)}) figure."
        elif stem in PLAN_FIGURES and not copied and notes.get("plan_figures"):
            caption += " " + " ".join(str(notes["plan_figures"]).split())
        elif stem in PLAN_FIGURES and 0 < len(carried) < len(rows):
            caption += (f" Drawn from the {len(here)} runs whose directory is in the sweep "
                        f"({', '.join(tasks_of(here))}, seeds {_seed_span(here)}); the {len(carried)} runs carried "
                        "from an earlier table have no plan.npz here.")
            if stem == "plan_snapshots":
                caption += (" Where a median run is one of those, the panel shows the median of the runs that are "
                            "here, and its title says so.")
        if stem in PLAN_FIGURES:
            shown_plan_figure.append(stem)
        return _figure_lines(figs[stem], stem, caption, rel)

    findings = notes.get("findings") or {}
    lines = ["# Results", "",
             f"Goal-conditioned action space reduction (CEM(Simple)) against CEM(Original), CEM(Random) and the "
             f"scripted policy on {len(tasks_of(rows))} tasks, {len({r['seed'] for r in rows})} seeds each; the "
             "paper's claims checked against ours. Lower cost is better; costs are metres of the task metric. How "
             "the page was made is in [Provenance](#provenance).", ""]
    lines += summary_section(rows) + success_section(rows)
    lines += snapshot_section(rows, figure("plan_snapshots"), notes)
    key_lines, key_dis = key_section(rows, paper_rows, figure("fig4_simplification"))
    plan_lines, plan_dis = planner_section(rows, figure("final_cost") + figure("fig7_cost_per_iteration"), findings)
    dis = key_dis + plan_dis
    lines += ["## Where we disagree with the paper", ""]
    lines += ([f"- {d}" for d in dis] if dis else ["Nowhere: every checked claim holds in our sweep."])
    lines += ["", "Our scale is not the paper's wherever the [scale table](#scale) differs from 200 samples (rope) / "
              "333 samples (cloth), 30 iterations and 8100–10 000 cloth particles; verdicts hold for our scale.", ""]
    lines += scale_section(rows) + key_lines + plan_lines
    ref = reference_section(rows, docs, out.parent)
    if ref and findings.get("reachable_bound"):
        ref = ref[:-1] + [""] + [f"- {x}" for x in findings["reachable_bound"]] + [""]
    lines += ref
    lines += timing_section(rows, sweep_log, paper_rows, len(carried)) + grad_section(docs, out.parent)
    if mpc_dir is not None or coarse_dir is not None:
        lines += mpc_section(Path(mpc_dir) if mpc_dir else None, docs, out.parent,
                             Path(coarse_dir) if coarse_dir else None)
    if mismatch_dir is not None:
        lines += mismatch_section(Path(mismatch_dir), docs, out.parent)
    failed = [r for r in all_rows if r["status"] != "ok"]
    if failed:
        lines += ["## Runs that did not finish", ""]
        lines += [f"- `{r['run_dir']}`: {r['status']} {r['error']}" for r in failed] + [""]
    lines += provenance_section(command, csv_copy, rel, all_rows, rows, carried, sweep_log, notes, note, docs / NOTES)
    atomic_write_bytes(out, "\n".join(lines).rstrip("\n").encode() + b"\n")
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
    where the old one was, else before ``## Provenance`` (``## GPU`` on an older page), else at the end. Each new section says the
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
        raise ValueError("give at least one of mpc=, coarse=, mismatch=")
    if coarse_dir is not None and mpc_dir is None:
        # the section holds both tables: rewriting it from the coarse curve alone would drop the MPC one
        raise ValueError("coarse= rewrites the section that also holds the MPC table: give mpc=DIR too (on a fresh "
                         "clone, a folder holding copies of docs/results/mpc.csv and docs/figures/mpc.png under figures/)")
    docs = Path(docs) if docs else WORK / "docs"
    new = {}
    if mpc_dir is not None or coarse_dir is not None:
        new[STUDY_HEADINGS[0]] = mpc_section(Path(mpc_dir) if mpc_dir else None, docs, page.parent,
                                             Path(coarse_dir) if coarse_dir else None)
    if mismatch_dir is not None:
        new[STUDY_HEADINGS[1]] = mismatch_section(Path(mismatch_dir), docs, page.parent)
    new = {h: ls for h, ls in new.items() if ls}
    if not new:
        raise ValueError(f"nothing to write: no study table with rows under {mpc_dir or coarse_dir or mismatch_dir}")
    stamp = f"_This section: regenerated at `{git('rev-parse', '--short', 'HEAD')}` by `make_results studies_only=true`._"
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
        if lines[i] in ("## Provenance", "## GPU"):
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

    from .common import parse_options

    a = parse_options(argv, OPTIONS, __doc__ + "\n" + OPTIONS_HELP)

    def fail(message: str):
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)

    if a["studies_only"]:
        if a["dir"] is not None:
            fail("studies_only=true takes no dir")
        try:
            page = update_study_sections(a["out"] or WORK / "RESULTS.md", a["mpc"], a["coarse"], a["mismatch"], a["docs"])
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
