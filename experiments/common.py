"""What every entry point in ``experiments/`` shares: the task and planner names, the
``key=value`` option parsing of the commands (:func:`parse_options`), and where the code
and the machine come from.

This module imports nothing from ``experiments`` (tests/test_structure.py checks that the
entry points import each other without a circle), so any driver, study or benchmark may
import it.
"""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
"""The checkout the code runs from (in an installed package: the ``kp_warp`` folder)."""
WORK = REPO if (REPO / "pyproject.toml").is_file() else Path.cwd()
"""Where the tools write by default (RESULTS.md, docs/, sweeps/): the clone's root, or, once
installed, the directory a command runs in, never the installed package."""
CONF = REPO / "conf"
"""Hydra's config directory (``kp_warp/conf`` in an installed package, the same relative place)."""
PACKAGE = __package__
"""The entry points' package: ``experiments`` from a clone, ``kp_warp.experiments`` installed;
what a subprocess runs with ``python -m``."""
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


def parse_options(argv: list[str] | None, defaults: dict, doc: str, choices: dict | None = None,
                  required: tuple = ()) -> dict:
    """A command's ``key=value`` arguments over ``defaults``; anything else is an error.

    Every command in ``experiments/`` that is not a Hydra app reads its arguments with this
    (or :func:`parse_options_and_overrides`): each argument is ``key=value``, ``-h`` /
    ``--help`` prints ``doc`` and the defaults, and exits. A value takes its default's type:

    - ``bool``: :func:`parse_bool` (``true/false``, ``1/0``, ``yes/no``, ``on/off``);
    - ``int``, ``float``: the number;
    - ``list``: a comma list (``1,2,3``, brackets allowed, empty for none), each element
      of the type of the default's first element (``str`` for an empty default);
    - ``str``: the value as typed (so that an option forwarded as a Hydra override keeps its
      spelling, and with it the run's config hash);
    - a type (``int``, ``float``, ``str``, ``Path``) in place of a default: no default, the
      value is None unless given, else of that type; ``null`` gives None;
    - None: the value as typed, ``null`` gives None.

    ``choices`` maps a key to the values it may take; ``required`` names the keys that must
    be given.

    An unknown key, an argument without ``=``, a bad value or a missing required key prints
    an error naming the key and the known ones, and exits with status 2 (:class:`UsageError`).
    """
    opts, _ = _parse(argv, defaults, doc, choices, required, overrides=False)
    return opts


def parse_options_and_overrides(argv: list[str] | None, defaults: dict, doc: str, choices: dict | None = None,
                                required: tuple = ()) -> tuple[dict, list[str]]:
    """:func:`parse_options` for a command that passes every other argument through to
    Hydra: (its own options, the rest in order). A mistyped key of the command's own
    therefore reaches Hydra, which refuses it as an override of a key it does not have."""
    return _parse(argv, defaults, doc, choices, required, overrides=True)


def _parse(argv, defaults: dict, doc: str, choices: dict | None, required: tuple,
           overrides: bool) -> tuple[dict, list[str]]:
    import sys

    argv = sys.argv[1:] if argv is None else argv
    choices = choices or {}
    opts = {k: None if isinstance(v, type) else v for k, v in defaults.items()}
    rest = []
    known = "known options: " + ", ".join(defaults) + ("; any other key=value is a Hydra override" if overrides else "")
    for a in argv:
        key, eq, value = a.partition("=")
        if a in ("-h", "--help"):
            print(doc.strip() + "\n\ndefaults: " + " ".join(f"{k}={_spell(v)}" for k, v in defaults.items()))
            raise SystemExit(0)
        if eq and key in defaults:
            try:
                opts[key] = _convert(value, defaults[key])
                if key in choices and opts[key] not in choices[key]:
                    raise ValueError("expected one of " + ", ".join(map(str, choices[key])))
            except ValueError as e:
                _fail(f"{key}={value!r}: {e}", known)
        elif overrides:
            rest.append(a)
        elif eq:
            _fail(f"unknown option {key!r}", known)
        else:
            _fail(f"expected key=value, got {a!r}", known)
    missing = [k for k in required if opts[k] is None]
    if missing:
        _fail("missing " + ", ".join(f"{k}=..." for k in missing), known)
    return opts, rest


class UsageError(SystemExit):
    """A bad command line: exit status 2, as a usage error; the message is printed to stderr
    and kept as the exception's text."""

    def __init__(self, message: str):
        super().__init__(message)
        self.code = 2


def _fail(message: str, known: str):
    import sys

    message = f"error: {message}; {known} (-h for help)"
    print(message, file=sys.stderr)
    raise UsageError(message)


def _spell(default) -> str:
    if isinstance(default, type):
        return "null"
    if isinstance(default, (list, tuple)):
        return ",".join(map(_spell, default))
    if isinstance(default, bool):
        return str(default).lower()
    return "null" if default is None else str(default)


def _convert(value: str, default):
    """``value`` as the type of ``default`` (:func:`parse_options`'s rules)."""
    if isinstance(default, type) or default is None:
        if value.lower() in ("null", "none"):
            return None
        return _convert(value, "" if default is None else default())   # int() is 0, Path() is ".", ...
    if isinstance(default, bool):
        return parse_bool(value)
    if isinstance(default, (list, tuple)):
        item = default[0] if default else ""
        try:
            return [_convert(v.strip(), item) for v in value.strip("[]").split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"expected a comma list of {_what(item, plural=True)}") from None
    try:
        return type(default)(value)
    except ValueError:
        raise ValueError(f"expected {_what(default)}") from None


def _what(default, plural: bool = False) -> str:
    if plural:
        return {bool: "true or false values", int: "integers", float: "numbers"}.get(type(default), "values")
    return {bool: "true or false", int: "an integer", float: "a number"}.get(type(default), "a value")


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
