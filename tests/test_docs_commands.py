"""Every ``python -m experiments.run`` command in the README's and docs' code blocks
composes with the project's Hydra configs: a key that does not exist, or a ``+key`` that
the preset already sets, fails here instead of in a reader's shell."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def documented_run_commands() -> list[tuple[str, list[str]]]:
    """(where, overrides) of each full ``experiments.run`` command in a fenced code block;
    commands with placeholders (``...``, ``[...]``, ``<...>``) are left out."""
    out = []
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        in_block = False
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if line.startswith("```"):
                in_block = not in_block
                continue
            if not in_block or "python -m experiments.run " not in line:
                continue
            cmd = line.split("python -m experiments.run ", 1)[1].split("#", 1)[0].strip()
            if re.search(r"\.\.\.|\[|<|\$", cmd):
                continue
            out.append((f"{path.name}:{n}", shlex.split(cmd)))
    return out


COMMANDS = documented_run_commands()


def test_the_docs_hold_run_commands():
    assert len(COMMANDS) >= 8, COMMANDS


@pytest.mark.parametrize("where,overrides", COMMANDS, ids=[w for w, _ in COMMANDS])
def test_documented_command_composes(where, overrides):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(REPO / "conf"), version_base=None):
        cfg = compose("config", overrides=overrides)
    for o in overrides:  # each override took effect (a typo in a value would not be caught otherwise)
        key, _, value = o.lstrip("+").partition("=")
        if "/" in key or key in ("task", "planner", "preset", "robot"):
            continue
        node = cfg
        for k in key.split("."):
            node = node[k]
        assert str(node) == value or (value.replace(".", "", 1).isdigit() and float(node) == float(value)), (where, o)
