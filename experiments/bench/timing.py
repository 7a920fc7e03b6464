"""Timing and reporting shared by the benchmarks in :mod:`experiments.bench`."""

from __future__ import annotations

import json
import os
import platform
import time
from typing import Callable

import numpy as np

from ..common import cpu_name


def timed(fn: Callable[[], object], repeats: int = 1, sync: Callable[[], object] | None = None,
          clock: Callable[[], float] = time.perf_counter) -> tuple[float, list[float]]:
    """Call ``fn`` ``repeats`` times; ``sync`` (e.g. ``torch.cuda.synchronize``) runs
    before the clock starts and after ``fn`` returns, so that queued GPU work is counted.
    ``clock`` is wall time by default; ``time.thread_time`` counts only the calling
    thread's CPU time (a Warp CPU launch runs on it), which on a shared machine leaves out
    the time slices other processes took.

    Returns:
        (the median time, every time), seconds.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    times = []
    for _ in range(repeats):
        if sync is not None:
            sync()
        t = clock()
        fn()
        if sync is not None:
            sync()
        times.append(clock() - t)
    return float(np.median(times)), times


def machine() -> dict:
    """What the figures were taken on: CPU model, cores, the 1-minute load average (other
    work on a shared machine), Python and NumPy versions."""
    return {"cpu_name": cpu_name(), "cpu_count": os.cpu_count(),
            "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "python": platform.python_version(), "numpy": np.__version__}


def print_table(title: str, rows: list[tuple[str, str, str]]) -> None:
    """Rows of (figure, value, note), aligned under a title."""
    print(f"\n{title}")
    if not rows:
        return
    width = max(len(r[0]) for r in rows)
    for name, value, note in rows:
        print(f"  {name:<{width}}  {value:>24}  {note}")


def emit(out: dict) -> dict:
    """Print ``out`` as the benchmark's last line of JSON, with :func:`machine` under
    ``"machine"`` unless it is there already; returns it."""
    out.setdefault("machine", machine())
    print(json.dumps(out), flush=True)
    return out
