"""The README's quick start, timed as a newcomer meets it:
``python -m experiments.bench.quickstart [repo=.] [tests=true] [keep=false]``.

Clones ``repo`` (its committed HEAD) into a temporary folder and runs there, one after the
other, the two commands of the README's "Quick start" section exactly as the README
gives them: the set-up and main job, then the set-up and tests. Each runs in ``bash`` from
the clone's root with no virtual environment active, so each makes its own ``.venv`` and
installs into it, as a user's does (pip's own download cache is the machine's). Records
each command's wall time and exit status, the main job's ``final cost ... m`` line, and the
test runner's closing line; ends with one line of JSON (``main_job_s``, ``tests_s``,
``main_job_final_cost_m``, ``tests_summary``, ``machine``).

``tests=false`` times the main job alone; ``keep=true`` leaves the clone in place and
prints where it is.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..common import WORK, parse_options
from .timing import emit


def quick_start_commands(readme: str) -> list[str]:
    """The fenced ``bash`` blocks of the README's "## Quick start" section, in order."""
    section = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [b.strip() for b in re.findall(r"^```bash\n(.*?)^```", section, flags=re.S | re.M)]


def run_timed(command: str, cwd: Path) -> tuple[float, int, str]:
    """(wall seconds, exit status, stdout and stderr) of ``bash -c command`` in ``cwd``,
    with the caller's virtual environment taken out of the environment."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    bins = os.environ.get("VIRTUAL_ENV")
    if bins:
        env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                      if not p.startswith(bins))
    t0 = time.perf_counter()
    done = subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True)
    return time.perf_counter() - t0, done.returncode, done.stdout + done.stderr


def main(argv=None) -> dict:
    opts = parse_options(argv, {"repo": str(WORK), "tests": True, "keep": False}, __doc__)
    repo = Path(opts["repo"]).resolve()
    commands = quick_start_commands((repo / "README.md").read_text())
    if len(commands) != 2:
        raise SystemExit(f"error: the README's quick start holds {len(commands)} commands, not 2")
    root = Path(tempfile.mkdtemp(prefix="kp_warp_quickstart_"))
    clone = root / "clone"
    subprocess.run(["git", "clone", "--quiet", str(repo), str(clone)], check=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=clone, capture_output=True,
                            text=True).stdout.strip()
    out = {"bench": "quickstart", "commit": commit, "commands": commands}
    try:
        wall, status, log = run_timed(commands[0], clone)
        cost = re.findall(r"final cost ([0-9.]+) m; wrote", log)
        out.update(main_job_s=round(wall, 1), main_job_status=status,
                   main_job_final_cost_m=float(cost[-1]) if cost else None)
        print(f"main job: {wall:.1f} s, exit {status}, final cost {cost[-1] if cost else 'not printed'} m",
              file=sys.stderr)
        if status != 0:
            print(log[-3000:], file=sys.stderr)
        if opts["tests"]:
            shutil.rmtree(clone / ".venv")   # the second command makes its own, as a new user's would
            wall, status, log = run_timed(commands[1], clone)
            summary = [line.strip() for line in log.splitlines() if re.search(r"\d+ passed", line)]
            out.update(tests_s=round(wall, 1), tests_status=status, tests_summary=summary[-1] if summary else None)
            print(f"tests: {wall:.1f} s, exit {status}, {out['tests_summary']}", file=sys.stderr)
    finally:
        if opts["keep"]:
            print(f"the clone is in {clone}", file=sys.stderr)
        else:
            shutil.rmtree(root, ignore_errors=True)
    return emit(out)


if __name__ == "__main__":
    main()
