"""Shared fixtures."""

import os
from collections import namedtuple

import pytest

if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    # one BLAS / OpenMP thread per test worker, as experiments.sweep gives each joblib job:
    # the workers already fill the cores (set before any test module imports numpy or torch)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")

Call = namedtuple("Call", "kind start_q steps sim")
"""One rollout seen by a :class:`RecordingSimulator`: "plan" or "exec", its (N, 3) start
(float64 copy), its actions and the wrapper's name."""


def pytest_configure(config):
    """Warp initialised once per test process, before any test: its kernel cache is then the
    user's (or ``WARP_CACHE_PATH``'s), whichever test runs first and whatever it sets
    ``XDG_CACHE_HOME`` to."""
    import warp as wp

    wp.config.quiet = True
    wp.init()


def kernel_cache_root() -> str:
    """The folder to pass as ``WARP_CACHE_PATH`` to a subprocess so that it shares this
    process's compiled kernels (Warp adds its version below it)."""
    import warp as wp

    wp.init()
    return os.path.dirname(os.path.realpath(wp.config.kernel_cache_dir))


def coarse_task_like(task, dim: int, settle_steps: int = 5):
    """``task`` (a named cloth task) on a ``dim`` x ``dim`` cloth of the same physical size."""
    from kp_warp.pipeline import make_coarse_task

    return make_coarse_task(task, dim, settle_steps=settle_steps)


@pytest.fixture
def same_size_coarse_task():
    """:func:`coarse_task_like` as a fixture."""
    return coarse_task_like


class RecordingSimulator:
    """A simulator wrapper that records every rollout into ``calls`` as a :class:`Call`:
    kind "exec" for a recorded rollout (``record=True``, what the pipeline executes) and
    "plan" for the planner's batches. Other keywords (``start_qd``, ``cost_fn``) pass through."""

    def __init__(self, sim, calls: list, name: str = ""):
        self.sim, self.calls, self.name = sim, calls, name

    def rollout(self, start_q, actions, candidates=None, **kwargs):
        import numpy as np

        kind = "exec" if kwargs.get("record") else "plan"
        self.calls.append(Call(kind, np.array(start_q, dtype=np.float64, copy=True), int(np.shape(actions)[1]),
                               self.name))
        return self.sim.rollout(start_q, actions, candidates, **kwargs)

    def __getattr__(self, name):
        return getattr(self.sim, name)


def replans(calls: list) -> list:
    """``RecordingSimulator.calls`` cut at each execution: [(planning calls, execution call)]."""
    out, plans = [], []
    for call in calls:
        if call.kind == "exec":
            out.append((plans, call))
            plans = []
        else:
            plans.append(call)
    return out
