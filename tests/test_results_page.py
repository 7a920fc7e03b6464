"""RESULTS.md as a page for users: short paragraphs, no table column that repeats another,
benchmark figures linked into their JSON, and a page a clone without run directories
regenerates from the tables in docs/results alone (``experiments.make_results``)."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

from test_docs_pages import MAX_WORDS, prose_blocks
from test_figures import check_link, figure_links
from test_sweep import PNG, synthetic_sweep

from experiments import aggregate as agg
from experiments import make_results

REPO = Path(__file__).resolve().parents[1]


def long_paragraphs(text: str) -> list[str]:
    return [p for p in prose_blocks(text) if len(p.split()) > MAX_WORDS]


def tables(text: str) -> list[list[list[str]]]:
    """Each markdown table as its rows of cells (header first, the ``|---|`` line left out)."""
    out, cur = [], []
    for line in text.split("\n") + [""]:
        if line.startswith("|"):
            if not re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", line.strip()):
                cur.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif cur:
            out.append(cur)
            cur = []
    return out


def duplicate_columns(text: str, min_rows: int = 3) -> list[tuple[str, str]]:
    """(header, header) of every pair of columns of one table, of at least ``min_rows`` rows,
    whose cells are equal row by row and not one value throughout (a column of "–" or of one
    seed count repeats nothing)."""
    dups = []
    for t in tables(text):
        head, body = t[0], t[1:]
        if len(body) < min_rows:
            continue
        cols = list(zip(*body))
        dups += [(head[i], head[j]) for i in range(len(cols)) for j in range(i + 1, len(cols))
                 if cols[i] == cols[j] and len(set(cols[i])) > 1]
    return dups


def misquoted_links(page: Path, root: Path) -> tuple[int, list[str]]:
    """How many figure links ``page`` holds, and why each misquoted one is wrong
    (tests/test_figures.py's check)."""
    links = figure_links(page.read_text())
    return len(links), [e for link in links if (e := check_link(page, root, *link))]


def test_the_checks_catch_what_they_look_for():
    long = "Word " * (MAX_WORDS + 1)
    page = f"# T\n\n{long}\n\n- {long}\n\n| a | b |\n|---|---|\n| 1 | 1 |\n| 2 | 2 |\n\n```\n{long}\n```\n"
    assert len(long_paragraphs(page)) == 2   # the paragraph and the list item; a code block is not prose
    assert duplicate_columns(page, min_rows=2) == [("a", "b")]
    assert duplicate_columns("| a | b |\n|---|---|\n| 1 | 1 |\n| 2 | 3 |\n", min_rows=2) == []
    assert duplicate_columns("| a | b |\n|---|---|\n| – | – |\n| – | – |\n", min_rows=2) == []
    # the page's per-task planner tables repeated the final cost as "mean best cost": caught
    old = ("| planner | n | mean final cost (m) | 95% CI (m) | mean best cost at the last CEM iteration (m) |\n"
           "|---|---|---|---|---|\n| CEM(Simple) | 10 | 0.0137 | [0.0135, 0.0139] | 0.0137 |\n"
           "| CEM(Original) | 10 | 0.0290 | [0.0243, 0.0337] | 0.0290 |\n| Scripted | 10 | 0.0228 | [0.0217, 0.0239] | 0.0228 |\n")
    assert duplicate_columns(old) == [("mean final cost (m)", "mean best cost at the last CEM iteration (m)")]


def test_the_generated_page_has_short_paragraphs_and_no_repeated_column(tmp_path):
    sd = synthetic_sweep(tmp_path / "sw")
    agg.aggregate(sd)
    (sd / "sweep.json").write_text(json.dumps({"invocations": [{"wall_seconds": 60.0, "n_jobs": 2, "cpu_count": 4,
                                                                "cpu_name": "Test CPU"}]}))
    docs = tmp_path / "docs"
    (docs / "results").mkdir(parents=True)
    bench = {"dim": 40, "budgets": {"cloth": {"population": 16, "iterations": 5}, "rope": {"population": 200,
                                                                                         "iterations": 30}},
             "tasks": {"cloth_side_fold": {"rows": [
                 {"seed": 0, "simple_cost": 0.27849, "grad_cost": 0.26701, "grad_rollouts_to_reach": 32,
                  "simple_rollouts": 80, "simple_wall_s": 89.23, "grad_wall_s": 305.95, "tape_gap_m": 0.00203,
                  "tape_gain_m": -0.000863, "full_gain_m": 0.00205, "refined_samples": 15}]}}}
    (docs / "results" / "bench_grad_cloth.json").write_text(json.dumps(bench))
    text = make_results.make_results(sd, out=tmp_path / "RESULTS.md", docs=docs).read_text()
    assert long_paragraphs(text) == []
    assert duplicate_columns(text) == []
    assert "mean best cost at the last CEM iteration" in text   # the planning cost, said once, not a column
    assert "| planner | n | mean final cost (m)" not in text     # the summary table's means are not repeated
    assert misquoted_links(tmp_path / "RESULTS.md", tmp_path) == (15, [])   # every number of the benchmark row and budgets
    # the machine the runs ran on, from sweep.json, in the provenance bullets, which come last
    prov = text.split("## Provenance")[1]
    assert "- Machine: Test CPU, 4 cores, 2 runs in parallel (sweep.json)." in prov and "## " not in prov
    order = [text.index(h) for h in ("## Summary", "## Success", "## Where we disagree", "## Key particles",
                                     "## Planners", "## Timings", "## Provenance")]
    assert order == sorted(order)


def test_a_clone_without_run_directories_shows_the_figures_and_notes_docs_hold(tmp_path):
    """The tables alone (a folder holding sweep.csv): the figures already in docs/figures are
    shown, the plan figures' caption and the snapshot words come from the notes file, and the
    provenance names the command."""
    sd = synthetic_sweep(tmp_path / "sw")
    tables_dir = tmp_path / "tables"
    tables_dir.mkdir()
    shutil.copy(agg.aggregate(sd), tables_dir / "sweep.csv")
    docs = tmp_path / "docs"
    (docs / "figures").mkdir(parents=True)
    for stem in make_results.FIGURE_CAPTIONS:
        (docs / "figures" / f"sweep_{stem}.png").write_bytes(PNG)
    (docs / "results").mkdir()
    (docs / make_results.NOTES).write_text(
        "machine: Old CPU, 2 cores\nplan_figures: Drawn from the 3 runs whose directory was there.\n"
        "snapshots:\n  rope_fold:\n    cem_simple: the crossed triangle on the goal\n"
        "findings:\n  rope_fold:\n    - A finding about the rope.\n"
        "rows:\n  rope_fold:\n    - \"`python -m experiments.sweep tasks=rope_fold`, 7 min\"\n")
    text = make_results.make_results(tables_dir, out=tmp_path / "RESULTS.md", docs=docs).read_text()
    for stem in make_results.FIGURE_CAPTIONS:
        assert f"![{stem}](docs/figures/sweep_{stem}.png)" in text
    assert text.count("Drawn from the 3 runs whose directory was there.") == 1   # once, the other figure refers to it
    assert "| rope_fold | CEM(Simple) |" in text and "| the crossed triangle on the goal |" in text
    assert "- A finding about the rope." in text.split("### rope_fold")[1].split("### ")[0]
    prov = text.split("## Provenance")[1]
    assert f"`python -m experiments.make_results dir={tables_dir} out={tmp_path / 'RESULTS.md'} docs={docs}`" in prov
    assert "- Machine: Old CPU, 2 cores." in prov and "read from the table alone: run directories are not in git" in prov
    assert "  - `python -m experiments.sweep tasks=rope_fold`, 7 min" in prov
    assert long_paragraphs(text) == [] and duplicate_columns(text) == []
    # the summary and success tables and the snapshot figure first; each figure in its section
    order = [text.index(h) for h in ("## Summary", "## Success", "![plan_snapshots]", "## Key particles",
                                     "![fig4_simplification]", "## Planners", "![final_cost]",
                                     "![fig7_cost_per_iteration]", "### rope_fold", "## Provenance")]
    assert order == sorted(order)


def test_the_checked_in_page_has_short_paragraphs_no_repeated_column_and_linked_benchmarks():
    text = (REPO / "RESULTS.md").read_text()
    assert long_paragraphs(text) == []
    assert duplicate_columns(text) == []
    count, wrong = misquoted_links(REPO / "RESULTS.md", REPO)
    assert count > 0 and wrong == []


def test_the_checked_in_page_is_what_the_tables_in_docs_regenerate():
    """The provenance command, run on this clone (no run directories), gives the checked-in
    page, all but the commit it names."""
    out = REPO / f".RESULTS.check.{os.getpid()}.md"
    results = REPO / "docs" / "results"
    try:
        make_results.make_results(results, out=out, mpc_dir=results, mismatch_dir=results)
        made = out.read_text()
    finally:
        out.unlink(missing_ok=True)
    strip = lambda t: re.sub(r"` at `[0-9a-f]+(\+dirty)?`", "", t.replace(f" out={out.name}", ""))  # noqa: E731
    assert strip(made) == strip((REPO / "RESULTS.md").read_text())
