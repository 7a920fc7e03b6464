"""Tasks x planners x seeds, resumable, then one CSV and the figures.

    python -m experiments.sweep [sweep=NAME] [tasks=all|a,b] [planners=all|p,q] [seeds=10|0,3,7]
                                [preset=sweep] [n_jobs=2] [launcher=joblib|slurm|basic]
                                [dir=sweeps/NAME] [cpus=4] [gif=false] [plot=true] [dry_run=false]
                                [HYDRA_OVERRIDE ...]

The open-loop vs MPC study (nominal and mismatched execution, planning on coarse cloths) is
its own command, ``python -m experiments.studies.mpc``.

This is a thin driver over a plain Hydra multirun; ``dry_run=true`` prints the exact
command, which can also be typed by hand. What it adds:

- a **stable sweep directory** (``dir``, default ``sweeps/NAME``) with Hydra's usual
  ``TASK/PLANNER/seedS`` subdirectories, so running the same command again resumes: a run
  whose ``results.json`` holds this same config (``experiments.run``'s ``config_hash``) is
  skipped, anything else (failed, killed, changed config) runs again;
- **seed-major job order** (all tasks and planners of seed 0, then seed 1, ...), so a
  sweep stopped early has complete seeds rather than complete tasks;
- ``workers=1`` for each run when ``n_jobs > 1`` (rollout threads must not oversubscribe
  the cores that the parallel jobs already share);
- jobs run through :mod:`experiments.sweep_job`, which keeps a failed run's error in its
  ``failed.json`` instead of stopping the batch;
- afterwards :mod:`experiments.aggregate` writes ``DIR/results.csv`` and
  :mod:`experiments.plot` writes ``DIR/figures/*.png``; each invocation is logged in
  ``DIR/sweep.json`` (command, start, wall time).

Launchers (Hydra plugins, no job system of our own):

- ``launcher=joblib`` (default): ``hydra/launcher=joblib`` with ``n_jobs`` processes.
- ``launcher=basic``: Hydra's sequential launcher, one run at a time on all cores.
- ``launcher=slurm``: ``conf/hydra/launcher/slurm.yaml`` (hydra-submitit-launcher, the
  optional ``slurm`` extra: ``pip install hydra-submitit-launcher``); each run is one
  Slurm job of ``cpus`` cores (``workers=cpus``). Tune it with Hydra overrides, e.g.
  ``hydra.launcher.partition=cpu hydra.launcher.timeout_min=120``.

Any argument that is not one of the driver's own keys is passed to every run as a Hydra
override, e.g. ``++planner.budget.cloth.iterations=5`` or ``device=cuda``.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

from .common import (PACKAGE, PLANNER_CONFIGS, PLANNERS, REPO, TASKS, code_version, cpu_name, names,
                     parse_options_and_overrides, seed_list)

DEFAULTS = {
    "sweep": "default", "tasks": "all", "planners": "all", "seeds": "10", "preset": "sweep", "n_jobs": 2,
    "launcher": "joblib", "dir": str, "cpus": 4, "gif": "false", "plot": True, "dry_run": False,
    "entry": f"{PACKAGE}.sweep_job",
}
"""The driver's own keys (:func:`experiments.common.parse_options`); ``cpus`` is the cores
per Slurm job, ``entry`` the Hydra app, ``gif`` is passed to every run as it is typed."""


def parse_args(argv: list[str]) -> tuple[dict, list[str]]:
    """The driver's options and the Hydra overrides passed through to every run."""
    opts, passthrough = parse_options_and_overrides(argv, DEFAULTS, __doc__,
                                                    choices={"launcher": ("joblib", "basic", "slurm")})
    if opts["dir"] is None:
        opts["dir"] = str(Path("sweeps") / opts["sweep"])
    return opts, passthrough


def multirun_command(opts: dict, passthrough: list[str]) -> list[str]:
    """The Hydra multirun command line of the sweep."""
    tasks = names(opts["tasks"], TASKS, "tasks")
    planners = names(opts["planners"], PLANNERS, "planners", PLANNER_CONFIGS)
    seeds = seed_list(opts["seeds"])
    n_jobs = opts["n_jobs"]
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs}")
    launcher = opts["launcher"]
    sweep_dir = Path(opts["dir"]).resolve()
    cmd = [sys.executable, "-m", opts["entry"], "--multirun",
           "seed=" + ",".join(map(str, seeds)), "task=" + ",".join(tasks), "planner=" + ",".join(planners),
           f"preset={opts['preset']}", f"hydra.sweep.dir={sweep_dir}", f"gif={opts['gif']}", "progress=false"]
    if launcher == "joblib":
        cmd += ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={n_jobs}"]
        cmd += ["workers=1"] if n_jobs > 1 else []
    elif launcher == "basic":
        pass
    elif launcher == "slurm":
        try:
            import hydra_plugins.hydra_submitit_launcher  # noqa: F401
        except ImportError:
            raise ValueError("launcher=slurm needs the optional 'slurm' extra: pip install hydra-submitit-launcher"
                             ) from None
        cmd += ["hydra/launcher=slurm", f"hydra.launcher.cpus_per_task={opts['cpus']}",
                f"workers={opts['cpus']}"]
    else:
        raise ValueError(f"launcher must be joblib, basic or slurm, got {launcher!r}")
    return cmd + passthrough


def _log_invocation(sweep_dir: Path, record: dict) -> None:
    from kp_warp.io import atomic_write_json

    path = sweep_dir / "sweep.json"
    try:
        log = json.loads(path.read_text()) if path.exists() else {}
    except (OSError, ValueError):
        log = {}
    log.setdefault("invocations", []).append(record)
    atomic_write_json(path, log)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "sweep=mpc" in argv:
        print("error: the open-loop vs MPC study is its own command now: python -m experiments.studies.mpc "
              "(same options)", file=sys.stderr)
        return 2
    opts, passthrough = parse_args(argv)
    try:
        cmd = multirun_command(opts, passthrough)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    sweep_dir = Path(opts["dir"]).resolve()
    print("$ " + shlex.join(cmd), flush=True)
    if opts["dry_run"]:
        return 0
    sweep_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if opts["launcher"] == "joblib" and opts["n_jobs"] > 1:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")  # BLAS threads would oversubscribe the cores too
    code = code_version()  # before the runs: later commits do not reach runs already imported
    started = time.time()
    t0 = time.perf_counter()
    try:
        rc = subprocess.call(cmd, env=env)
    except KeyboardInterrupt:
        rc = 130
    wall = time.perf_counter() - t0
    _log_invocation(sweep_dir, {"command": cmd, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z",
                                                                          time.localtime(started)),
                                "wall_seconds": wall, "returncode": rc, "n_jobs": opts["n_jobs"],
                                "launcher": opts["launcher"], "cpu_count": os.cpu_count(),
                                "cpu_name": cpu_name(),
                                "code": code, "code_dir": str(REPO)})
    from .aggregate import aggregate, ok_rows, read_csv

    csv_path = aggregate(sweep_dir)
    rows = read_csv(csv_path)
    n_ok = len(ok_rows(rows))
    expected = (len(names(opts["tasks"], TASKS, "tasks")) * len(names(opts["planners"], PLANNERS, "planners", PLANNER_CONFIGS))
                * len(seed_list(opts["seeds"])))
    print(f"sweep {sweep_dir}: {n_ok}/{expected} runs finished in this dir, multirun exit {rc}, "
          f"{wall:.0f} s this invocation; table {csv_path}", flush=True)
    for r in rows:
        if r["status"] != "ok":
            print(f"  {r['status']}: {r['run_dir']} {r['error']}", flush=True)
    if opts["plot"] and n_ok:
        from .plot import plot_sweep

        for p in plot_sweep(sweep_dir, csv_path):
            print(f"  figure {p}", flush=True)
    return 0 if rc == 0 and n_ok >= expected else 1


if __name__ == "__main__":
    sys.exit(main())
