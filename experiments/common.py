"""What every entry point in ``experiments/`` shares: the task and planner names, the
``key=value`` option parsing of the drivers, and where the code and the machine come from.

This module imports nothing from ``experiments`` (tests/test_structure.py checks that the
entry points import each other without a circle), so any driver, study or benchmark may
import it.
"""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
"""The checkout the code runs from."""
CONF = REPO / "conf"
"""Hydra's config directory."""
TASKS = ["rope_straighten", "rope_fold", "cloth_diagonal_fold", "cloth_side_fold", "cloth_reflective_fold",
         "cloth_underneath_fold"]
"""The paper's six tasks, in its order."""
PLANNERS = ["cem_simple", "cem_original", "cem_random", "scripted"]
"""``planners=all``: the paper's four. Any planner config in conf/planner/ may be named."""
PLANNER_CONFIGS = sorted(p.stem for p in (CONF / "planner").glob("*.yaml"))


def parse_bool(s) -> bool:
    """``true/false``, ``1/0``, ``yes/no``, ``on/off``; anything else is an error."""
    if str(s).lower() in ("1", "true", "yes", "on"):
        return True
    if str(s).lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"expected true or false, got {s!r}")


def names(value: str, allowed: list[str], what: str, known: list[str] | None = None) -> list[str]:
    """``all`` -> ``allowed``; else a comma list, each in ``known`` (default ``allowed``)."""
    out = allowed if value == "all" else [v for v in str(value).strip("[]").split(",") if v]
    bad = [n for n in out if n not in (known or allowed)]
    if bad or not out:
        raise ValueError(f"unknown {what} {bad or value!r}; expected 'all' or a comma list of {known or allowed}")
    return out


def seed_list(value: str) -> list[int]:
    """``"10"`` means seeds 0..9; ``"3,5"`` or ``"[3,5]"`` means exactly those."""
    v = str(value).strip("[]")
    try:
        seeds = [int(s) for s in v.split(",") if s] if "," in v else list(range(int(v)))
    except ValueError:
        raise ValueError(f"seeds must be a count (10) or a comma list (0,3,7), got {value!r}") from None
    if not seeds:
        raise ValueError("seeds is empty")
    return seeds


def int_list(value: str, what: str) -> list[int]:
    """``"15,25,40"`` -> [15, 25, 40]; an empty or non-integer list is an error naming ``what``."""
    try:
        out = [int(v) for v in str(value).strip("[]").split(",") if v]
    except ValueError:
        raise ValueError(f"{what} must be a comma list of integers, got {value!r}") from None
    if not out:
        raise ValueError(f"{what} is empty")
    return out


def split_options(argv: list[str], defaults: dict, doc: str) -> tuple[dict, list[str]]:
    """``key=value`` arguments whose key is in ``defaults`` (over the defaults), and the rest
    (Hydra overrides to pass through); ``-h`` / ``--help`` prints ``doc`` and exits."""
    opts, passthrough = dict(defaults), []
    for a in argv:
        key, eq, value = a.partition("=")
        if eq and key in defaults:
            opts[key] = value
        elif a in ("-h", "--help"):
            print(doc)
            raise SystemExit(0)
        else:
            passthrough.append(a)
    return opts, passthrough


def git(*args: str) -> str:
    """``git ARGS`` in the checkout, stripped; "" where git is missing or fails."""
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def code_version() -> str:
    """The git commit of the code the runs import (with ``+dirty`` for local changes to
    tracked files), or "unknown"."""
    sha = git("rev-parse", "--short", "HEAD")
    if not sha:
        return "unknown"
    return sha + ("+dirty" if git("status", "--porcelain", "--untracked-files=no") else "")


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
