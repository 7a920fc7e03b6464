"""The pages a user reads (README.md, RESULTS.md, docs/*.md): short blocks of prose, every
figure of docs/figures shown on some page, each docs page opening with what it covers, and
every relative link landing on a file and heading that exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", REPO / "RESULTS.md", *sorted((REPO / "docs").glob("*.md"))]
MAX_WORDS = 120
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def prose_blocks(text: str) -> list[str]:
    """Paragraphs and list items (with their continuation lines), outside code fences and
    tables; headings, tables and HTML comments are not prose."""
    out, cur, code = [], [], False

    def close():
        if cur:
            out.append(" ".join(cur))
        cur.clear()

    for line in text.split("\n"):
        s = line.strip()
        if s.startswith("```"):
            code = not code
            close()
            continue
        if code or not s or s.startswith(("|", "#", "<!--", "![")):
            close()
            continue
        if re.match(r"([-*+]|\d+\.)\s", s):   # a list item starts a block of its own
            close()
        cur.append(s)
    close()
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation but ``-`` and ``_`` dropped,
    spaces to hyphens."""
    h = heading.strip().lower()
    h = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", h)
    return re.sub(r"[^\w\- ]", "", h).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    code = False
    for line in path.read_text().split("\n"):
        if line.startswith("```"):
            code = not code
        if code or not re.match(r"#{1,6} ", line):
            continue
        base = slug(line.lstrip("#"))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def bad_links(path: Path) -> list[str]:
    bad, code = [], False
    for n, line in enumerate(path.read_text().split("\n"), 1):
        if line.startswith("```"):
            code = not code
        if code:
            continue
        for target in LINK.findall(line):
            if re.match(r"[a-z]+://|mailto:", target):
                continue
            file, _, frag = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if not dest.exists():
                bad.append(f"{path.name}:{n}: {target} (no such file)")
            elif frag and dest.suffix == ".md" and frag not in anchors(dest):
                bad.append(f"{path.name}:{n}: {target} (no heading #{frag} in {dest.name})")
    return bad


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_no_block_of_prose_over_120_words(page):
    long = [b[:80] + "..." for b in prose_blocks(page.read_text()) if len(b.split()) > MAX_WORDS]
    assert long == []


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_relative_link_lands(page):
    assert bad_links(page) == []


def test_every_figure_is_shown_on_a_page():
    shown = {(p.parent / t.partition("#")[0]).resolve() for p in PAGES for t in LINK.findall(p.read_text())}
    figures = sorted((REPO / "docs" / "figures").glob("*.png"))
    assert figures
    assert [f.name for f in figures if f.resolve() not in shown] == []


@pytest.mark.parametrize("page", sorted((REPO / "docs").glob("*.md")), ids=lambda p: p.name)
def test_each_docs_page_opens_with_what_it_covers(page):
    lines = [line for line in page.read_text().split("\n") if line.strip()]
    assert lines[0].startswith("# "), page.name
    assert not lines[1].startswith(("#", "|", "```", "- ", "![")), f"{page.name}: the title is followed by {lines[1]!r}"


def test_the_checks_catch_a_long_block_a_dead_link_and_a_missing_anchor(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# Other\n\n## A heading, with `code`\n")
    page.write_text("# Page\n\n" + " ".join(["word"] * 121) + "\n\n- short item\n"
                    "[ok](other.md#a-heading-with-code) [dead](missing.md) [anchor](other.md#nowhere)\n")
    assert [len(b.split()) for b in prose_blocks(page.read_text())] == [121, 6]
    assert bad_links(page) == ["page.md:6: missing.md (no such file)",
                               "page.md:6: other.md#nowhere (no heading #nowhere in other.md)"]
