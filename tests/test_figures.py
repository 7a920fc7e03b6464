"""Every benchmark figure quoted in README.md, RESULTS.md and docs/*.md as a link into a
JSON file under docs/results/ (``[47.3 s](docs/results/bench_fold.json#/summary/0/time_to_fold_s)``,
an RFC 6901 pointer as the fragment, the path relative to the markdown file) is the value
that file holds: the link text's first number equals the value rounded to the text's
decimals. The text quotes the unit the JSON holds (a value in seconds is not quoted in ms).
A .json file that is not one JSON document is read as JSON lines (a list, one element per
line). docs/performance.md, the page of benchmark figures, holds such a link in each section.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from urllib.parse import unquote

import pytest

REPO = Path(__file__).resolve().parents[1]

LINK = re.compile(r"\[((?:[^\[\]]|\[[^\]]*\])*)\]\(([^)\s]+?\.json)#(/[^)\s]*)\)")
"""A markdown link to a .json file with a JSON-pointer fragment: (text, path, pointer)."""
NUMBER = re.compile(r"[-+]?\d+(?:\.(\d+))?(?:[eE]([-+]?\d+))?")
"""The first number of a link's text: digits, optionally a sign, decimals and an exponent
(``1.7e-6`` is compared at two significant digits)."""
PERFORMANCE_SECTIONS = ("Simulator", "Simplification", "Time to fold", "Robot", "Gradients", "Reproduce")
"""The ``##`` sections of docs/performance.md, each quoting at least one figure."""


def figure_pages(root: Path) -> list[Path]:
    """The markdown files whose figure links are checked."""
    return [p for p in (root / "README.md", root / "RESULTS.md", *sorted((root / "docs").glob("*.md")))
            if p.is_file()]


def figure_links(markdown: str) -> list[tuple[str, str, str]]:
    """(text, path, pointer) of every link into a .json file with a ``#/...`` fragment."""
    return LINK.findall(markdown)


def load_json(path: Path):
    """One JSON document, or JSON lines (a list, one element per non-empty line)."""
    text = path.read_text()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return [json.loads(line) for line in text.splitlines() if line.strip()]


def resolve_pointer(doc, pointer: str):
    """The value at an RFC 6901 pointer (percent-encoded as a URI fragment); KeyError if absent."""
    value = doc
    for token in unquote(pointer).split("/")[1:]:
        token = token.replace("~1", "/").replace("~0", "~")
        if isinstance(value, dict):
            if token not in value:
                raise KeyError(token)
            value = value[token]
        elif isinstance(value, list):
            if not re.fullmatch(r"0|[1-9]\d*", token) or int(token) >= len(value):
                raise KeyError(token)
            value = value[int(token)]
        else:
            raise KeyError(token)
    return value


def check_link(page: Path, root: Path, text: str, target: str, pointer: str) -> str | None:
    """Why the link ``[text](target#pointer)`` on ``page`` misquotes its figure, or None.
    Links to .json files outside ``root``/docs/results are not figure links (None)."""
    path = (page.parent / target).resolve()
    if path.parent != (root / "docs" / "results").resolve():
        return None
    where = f"{page.relative_to(root)}: [{text}]({target}#{pointer})"
    if not path.is_file():
        return f"{where}: {target} does not exist"
    try:
        value = resolve_pointer(load_json(path), pointer)
    except KeyError as e:
        return f"{where}: the pointer {pointer} is not in {target} (no {e.args[0]!r})"
    quoted = NUMBER.search(text)
    if quoted is None:
        return f"{where}: the link text holds no number (the JSON holds {value!r})"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{where}: the text reads {quoted.group()} but the JSON holds {value!r}, not a number"
    number = quoted.group().lstrip("+")
    decimals = len(quoted.group(1) or "")
    rounded = f"{value:.{decimals}{'e' if quoted.group(2) else 'f'}}"
    if float(rounded) != float(number):
        return f"{where}: the text reads {number} but the JSON holds {value!r} ({rounded} at that precision)"
    return None


def misquoted(root: Path) -> list[str]:
    """Every figure link of :func:`figure_pages` under ``root`` that misquotes its figure."""
    errors = []
    for page in figure_pages(root):
        for text, target, pointer in figure_links(page.read_text()):
            error = check_link(page, root, text, target, pointer)
            if error:
                errors.append(error)
    return errors


def sections_without_figures(page: Path, root: Path, headings=PERFORMANCE_SECTIONS) -> list[str]:
    """The ``headings`` that ``page`` lacks as ``## `` sections, or whose section holds no
    figure link into docs/results/ that :func:`check_link` accepts."""
    sections: dict[str, str] = {}
    current = None
    for line in page.read_text().splitlines():
        if line.startswith("## "):
            current = line[3:].strip()
            sections[current] = ""
        elif current is not None:
            sections[current] += line + "\n"
    missing = []
    for heading in headings:
        if heading not in sections:
            missing.append(f"{page.relative_to(root)}: no section '## {heading}'")
            continue
        good = [link for link in figure_links(sections[heading])
                if (page.parent / link[1]).resolve().parent == (root / "docs" / "results").resolve()
                and check_link(page, root, *link) is None]
        if not good:
            missing.append(f"{page.relative_to(root)}: section '## {heading}' quotes no figure from docs/results/")
    return missing


def test_every_quoted_figure_is_its_json_value():
    errors = misquoted(REPO)
    assert not errors, "\n".join(errors)


def test_the_performance_page_quotes_a_figure_in_every_section():
    missing = sections_without_figures(REPO / "docs" / "performance.md", REPO)
    assert not missing, "\n".join(missing)


# The check itself, on a small synthetic page and results folder.

@pytest.fixture
def synthetic(tmp_path):
    results = tmp_path / "docs" / "results"
    results.mkdir(parents=True)
    (results / "bench_x.json").write_text(json.dumps(
        {"rope_s": 0.01234, "rows": [{"fold": "side", "n": 7}], "a/b": 2.5, "none": None, "error_m": 1.7256e-6}))
    (results / "bench_lines.json").write_text('{"grid": 20, "strain": 0.0245}\n{"grid": 40, "strain": 0.0226}\n')
    return tmp_path


def write_page(root: Path, body: str) -> Path:
    page = root / "docs" / "performance.md"
    page.write_text(body)
    return page


def test_the_check_accepts_figures_quoted_at_their_precision(synthetic):
    write_page(synthetic, "Alg. 1 takes [0.012 s](results/bench_x.json#/rope_s), "
                          "[0.0123 s](results/bench_x.json#/rope_s) or [**7** keys](results/bench_x.json#/rows/0/n); "
                          "[2.5](results/bench_x.json#/a~1b), [1.7e-6 m](results/bench_x.json#/error_m); the 40 x 40 carry [0.0226](results/bench_lines.json#/1/strain).\n")
    (synthetic / "README.md").write_text("[0.01 s](docs/results/bench_x.json#/rope_s), "
                                         "[not a figure](docs/other.json#/x)\n")
    assert misquoted(synthetic) == []


def test_the_check_fails_on_a_wrong_figure(synthetic):
    write_page(synthetic, "Alg. 1 takes [0.013 s](results/bench_x.json#/rope_s).\n")
    errors = misquoted(synthetic)
    assert len(errors) == 1
    assert "docs/performance.md" in errors[0] and "results/bench_x.json#/rope_s" in errors[0]
    assert "0.013" in errors[0] and "0.01234" in errors[0]


@pytest.mark.parametrize("text", ["12.3 ms", "1.8e-6 m", "0.0124 s"])
def test_the_check_fails_on_a_figure_in_another_unit_or_rounded_wrong(synthetic, text):
    pointer = "error_m" if text.endswith(" m") else "rope_s"
    write_page(synthetic, f"Alg. 1 takes [{text}](results/bench_x.json#/{pointer}).\n")
    assert len(misquoted(synthetic)) == 1


@pytest.mark.parametrize("link, why", [
    ("[1 s](results/bench_missing.json#/rope_s)", "does not exist"),
    ("[1 s](results/bench_x.json#/rope)", "not in"),
    ("[1 s](results/bench_x.json#/rows/1/n)", "not in"),
    ("[1 s](results/bench_lines.json#/2/grid)", "not in"),
    ("[none](results/bench_x.json#/rope_s)", "no number"),
    ("[1 s](results/bench_x.json#/none)", "not a number"),
])
def test_the_check_fails_on_a_dangling_link(synthetic, link, why):
    write_page(synthetic, f"A figure: {link}.\n")
    errors = misquoted(synthetic)
    assert len(errors) == 1 and why in errors[0], errors


def test_the_section_check_fails_on_a_section_without_a_figure(synthetic):
    ok = "[0.012 s](results/bench_x.json#/rope_s)"
    page = write_page(synthetic, f"Opening.\n\n## Simulator\n\n{ok}\n\n## Robot\n\nNo figure here.\n\n"
                                 f"## Reproduce\n\n[0.5 s](results/bench_x.json#/rope_s) is wrong.\n")
    missing = sections_without_figures(page, synthetic, ("Simulator", "Robot", "Gradients", "Reproduce"))
    assert len(missing) == 3
    assert "'## Robot'" in missing[0] and "'## Gradients'" in missing[1] and "'## Reproduce'" in missing[2]
