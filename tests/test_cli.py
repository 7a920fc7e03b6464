"""One command-line convention for every command in ``experiments/`` that is not a Hydra
app: ``key=value`` arguments read by :func:`experiments.common.parse_options`, typed from
the defaults, ``-h`` printing the module docstring, and an unknown key or a bad value
refused by name."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from experiments.common import UsageError, parse_options, parse_options_and_overrides

STRICT = ["experiments.plot", "experiments.aggregate", "experiments.make_results", "experiments.make_cloud_goal",
          "experiments.studies.simplify_paper", "experiments.studies.key_particles_grid",
          "experiments.studies.goal_costs", "experiments.studies.hand_plans", "experiments.studies.reference_plans",
          "experiments.studies.coarse_restrict", "experiments.bench.simplify", "experiments.bench.cloud",
          "experiments.bench.grad", "experiments.bench.ik", "experiments.bench.layers", "experiments.bench.roofline",
          "experiments.bench.material", "experiments.bench.sim", "experiments.bench.newton",
          "experiments.bench.quickstart"]
"""Commands whose every argument is one of their own keys."""
HYDRA_PASS_THROUGH = ["experiments.sweep", "experiments.studies.mpc", "experiments.studies.mismatch",
                      "experiments.studies.sampler", "experiments.studies.cloud_plans", "experiments.bench.fold"]
"""Commands that pass every other ``key=value`` through to each run as a Hydra override."""
HYDRA_APPS = {"experiments.run", "experiments.simplify", "experiments.panda", "experiments.sweep_job"}


def test_every_command_is_listed():
    root = Path(__file__).resolve().parents[1]
    commands = {".".join(p.relative_to(root).with_suffix("").parts) for p in (root / "experiments").rglob("*.py")
                if 'if __name__ == "__main__":' in p.read_text()}
    assert commands == set(STRICT) | set(HYDRA_PASS_THROUGH) | HYDRA_APPS


def test_values_take_their_defaults_types():
    defaults = {"n": 3, "x": 0.5, "flag": False, "dims": [15, 25], "names": ["a"], "free": [], "seeds": "10",
                "dir": str, "workers": int, "out": Path("o"), "fine": None}
    opts = parse_options(["n=4", "x=1", "flag=yes", "dims=[6,8]", "names=b,c", "free=p,q", "seeds=2",
                          "dir=sweeps/s", "workers=3", "out=z", "fine=null"], defaults, "doc")
    assert opts == {"n": 4, "x": 1.0, "flag": True, "dims": [6, 8], "names": ["b", "c"], "free": ["p", "q"],
                    "seeds": "2", "dir": "sweeps/s", "workers": 3, "out": Path("z"), "fine": None}
    assert type(opts["x"]) is float and type(opts["seeds"]) is str
    assert parse_options([], defaults, "doc") == {**defaults, "dir": None, "workers": None}
    assert parse_options(["workers=null", "dims="], defaults, "doc")["dims"] == []


@pytest.mark.parametrize("argv, message", [
    (["n=x"], "n='x': expected an integer"),
    (["dims=1,a"], "dims='1,a': expected a comma list of integers"),
    (["flag=maybe"], "flag='maybe': expected true or false"),
    (["colour=red"], "unknown option 'colour'"),
    (["n"], "expected key=value, got 'n'"),
    (["t=x"], "t='x': expected one of side, diagonal"),
])
def test_bad_arguments_are_refused_by_name(argv, message, capsys):
    with pytest.raises(UsageError, match=re.escape(message)) as e:
        parse_options(argv, {"n": 3, "dims": [1], "flag": False, "t": "side"}, "doc", choices={"t": ("side", "diagonal")})
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "known options: n, dims, flag, t" in err


def test_required_keys_and_hydra_overrides():
    with pytest.raises(UsageError, match="missing dir="):
        parse_options([], {"dir": str}, "doc", required=("dir",))
    opts, rest = parse_options_and_overrides(["seeds=3", "planner.cem.iterations=5", "~task.material", "seedz=1"],
                                             {"seeds": "10"}, "doc")
    assert opts == {"seeds": "3"} and rest == ["planner.cem.iterations=5", "~task.material", "seedz=1"]


@pytest.mark.parametrize("module", STRICT + HYDRA_PASS_THROUGH)
def test_help_prints_the_docstring_whose_usage_is_key_value(module, capsys):
    mod = importlib.import_module(module)
    with pytest.raises(SystemExit) as e:
        mod.main(["-h"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(mod.__doc__.strip()) and "\ndefaults: " in out
    usage = mod.__doc__[mod.__doc__.index(f"python -m {module}"):]
    assert not re.search(r"(^|[\s\[])--[a-z]", usage), f"{module}'s docstring still shows --options"


@pytest.mark.parametrize("module", STRICT)
def test_an_unknown_key_is_refused(module, capsys):
    mod = importlib.import_module(module)
    with pytest.raises(SystemExit) as e:
        mod.main(["no_such_key=1"])
    assert e.value.code == 2
    assert "unknown option 'no_such_key'; known options: " in capsys.readouterr().err
