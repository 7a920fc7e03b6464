"""What the README promises a newcomer: its Python example runs and does what it prints,
its two quick-start commands are the ones CI runs, and its results table is RESULTS.md's."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def code_blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


def table(text: str, start: str) -> list[list[str]]:
    """The rows (cells stripped) of the first markdown table after the line ``start``
    begins, header and separator left out."""
    lines = text.splitlines()
    i = next(n for n, line in enumerate(lines) if line.startswith(start))
    while not lines[i].startswith("|"):
        i += 1
    rows = []
    while i < len(lines) and lines[i].startswith("|"):
        rows.append([c.strip() for c in lines[i].strip("|").split("|")])
        i += 1
    return rows[2:]


def test_the_python_example_runs_and_finds_the_rope_fold_key_particles(tmp_path):
    (example,) = code_blocks(README, "python")
    done = subprocess.run([sys.executable, "-c", example], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "key particles: [0, 16, 24, 40]" in done.stdout, done.stdout   # docs/paper.md, task 2
    cost = re.search(r"final cost: ([0-9.]+) m", done.stdout).group(1)
    assert 0.0 < float(cost) < 0.025, done.stdout    # 5% of the 0.5 m rope: the example folds it
    # the main job of the quick start is the same run (task, planner, budget, seed 0): what
    # the README says it prints is what it gives
    quoted = re.search(r"`final cost ([0-9.]+) m; wrote", README.replace("\n", " ")).group(1)
    assert quoted == cost, (quoted, done.stdout)


def test_the_quick_start_holds_exactly_the_two_commands_and_ci_runs_the_second():
    from experiments.bench.quickstart import quick_start_commands   # what the quick-start benchmark runs

    commands = quick_start_commands(README)
    assert len(commands) == 2, commands
    assert commands[0].endswith("python -m experiments.run task=rope_fold planner=cem_simple")
    ci = (REPO / ".ci" / "run").read_text().replace("pip install -q ", "pip install ")   # CI installs quietly
    assert commands[1] in ci, (commands[1], ci)


def test_the_results_table_is_the_one_in_results_md():
    results = (REPO / "RESULTS.md").read_text()
    ours = table(README.split("<!-- results-table", 1)[1], "|")
    theirs = table(results, "## Success")
    assert ours, "README has no results table"
    # the page's size column, which the README states in words, is not repeated
    assert [[r[0]] + r[2:] for r in theirs] == ours
