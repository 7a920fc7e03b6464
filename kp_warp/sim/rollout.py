"""Batched rollouts: a whole CEM population as parallel instances of the Warp kernels.

On the CPU a Warp launch runs on one core, but it releases the GIL, so the population is
split into contiguous shards, one per worker thread, each with its own buffers. On CUDA
one shard holds the whole population.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np
import warp as wp

from kp_warp.sim.actions import MAX_DELTA, decode_actions
from kp_warp.sim.model import Model
from kp_warp.sim.solver import Solver, SolverConfig
from kp_warp.sim.state import Control, State

DT = 0.01
"""Sim step, seconds (docs/paper.md)."""


@dataclass
class RolloutResult:
    """What a batched rollout returns.

    Attributes:
        final_q: (B, N, 3) float32 positions after the last action, metres.
        finite: (B,) bool, False where the instance ever went non-finite (its positions are
            then not to be trusted; planners give it cost +inf).
        states: (B, T + 1, N, 3) float32 positions at each action boundary, or None.
        step_costs: (B, T + 1) float64 ``cost_fn`` at each action boundary, or None.
        pick: (B, T) int32 decoded picked particle per action (-1 None).
        delta: (B, T, 3) float32 decoded delta per sim step, metres.
        final_qd: (B, N, 3) float32 velocities after the last action, m/s: with
            ``final_q`` the state a next rollout (a next subgoal, an MPC chunk) starts
            from, so that a cloth still moving is not stopped dead between them.
    """

    final_q: np.ndarray
    finite: np.ndarray
    states: np.ndarray | None
    step_costs: np.ndarray | None
    pick: np.ndarray
    delta: np.ndarray
    final_qd: np.ndarray | None = None


def load_kernels(device: str, model=None, config=None) -> None:
    """Compile (or load from the kernel cache) the kernel modules once, before threads race
    to: all of them, or with ``model`` and its solver ``config`` those its steps launch (a
    rope's one-launch step needs only :mod:`kernels.step_fused`, a cloth skips it, so a
    cold start compiles what it runs)."""
    from kp_warp.kernels import contact, integration, picking, springs, springs_soa, step_fused
    from kp_warp.sim.solver import uses_fused_step, uses_soa_springs

    if model is not None and uses_fused_step(model, config):
        # the one-launch step inlines the other modules' functions; their kernels compile
        # only if the gradient path launches them
        modules = [step_fused]
    else:
        modules = [contact, integration, picking, springs]
        if model is None or uses_soa_springs(model, config):
            modules.append(springs_soa)
        if model is None:
            modules.append(step_fused)
    for module in modules:
        wp.load_module(module, device=device)


def default_workers(device: str) -> int:
    """Threads for CPU rollouts: every core (``os.sched_getaffinity``); 1 on CUDA."""
    if not str(device).startswith("cpu"):
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class BatchedSimulator:
    """Runs (B, T, 4) action batches from one start state on ``workers`` shards.

    Args:
        model: the object.
        config: solver settings.
        action_repeat: sim steps per action (rope 2, cloth 8).
        workers: CPU threads (default: all cores); always 1 on CUDA.
        dt: sim step, seconds.
        max_delta: metres per sim step at a normalised delta of 1.
    """

    def __init__(self, model: Model, config: SolverConfig | None = None, action_repeat: int = 2,
                 workers: int | None = None, dt: float = DT, max_delta: float = MAX_DELTA):
        if action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {action_repeat}")
        self.model = model
        self.config = config or SolverConfig()
        self.action_repeat = int(action_repeat)
        # one stream on CUDA whatever ``workers`` says: the population is one launch there
        cpu = str(model.device).startswith("cpu")
        self.workers = int(workers or default_workers(model.device)) if cpu else 1
        self.dt, self.max_delta = float(dt), float(max_delta)
        # One solver per worker: each owns its scratch buffers and hash grid.
        self._solvers = [Solver(model, self.config) for _ in range(self.workers)]
        self._pool = ThreadPoolExecutor(self.workers) if self.workers > 1 else None
        load_kernels(model.device, model, self.config)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def rollout(self, start_q: np.ndarray, actions: np.ndarray, candidates: np.ndarray | None = None,
                record: bool = False, cost_fn: Callable[[np.ndarray], np.ndarray] | None = None,
                start_qd: np.ndarray | None = None) -> RolloutResult:
        """Simulate every action sequence of the batch from ``start_q``.

        Args:
            start_q: (N, 3) shared start, or (B, N, 3) per instance, metres.
            actions: (B, T, 4) normalised actions (Eq. 1): pick, dx, dy, dz in [-1, 1].
            candidates: (K,) particles the pick value chooses among; None = all N.
            record: also return the positions at every action boundary.
            cost_fn: maps positions (b, N, 3) to costs (b,); evaluated at each action
                boundary, inside the worker threads.
            start_qd: velocities like ``start_q``, m/s (zero if None).

        Returns:
            A :class:`RolloutResult`.
        """
        n = self.model.particle_count
        cand = np.arange(n) if candidates is None else np.asarray(candidates)
        pick, delta = decode_actions(actions, cand, n, self.max_delta)
        batch, horizon = pick.shape
        q0 = self._broadcast(start_q, batch, "start_q")
        qd0 = np.zeros_like(q0) if start_qd is None else self._broadcast(start_qd, batch, "start_qd")
        bounds = np.linspace(0, batch, min(self.workers, max(batch, 1)) + 1).astype(int)
        shards = [(s, e) for s, e in zip(bounds[:-1], bounds[1:]) if e > s]
        final = np.empty((batch, n, 3), np.float32)
        final_qd = np.empty((batch, n, 3), np.float32)
        finite = np.ones(batch, bool)
        states = np.empty((batch, horizon + 1, n, 3), np.float32) if record else None
        costs = np.empty((batch, horizon + 1)) if cost_fn is not None else None

        def run(k):
            s, e = shards[k]
            self._run_shard(self._solvers[k], q0[s:e], qd0[s:e], pick[s:e], delta[s:e],
                            final[s:e], final_qd[s:e], finite[s:e], None if states is None else states[s:e],
                            cost_fn, None if costs is None else costs[s:e])

        if self._pool is None or len(shards) == 1:
            for k in range(len(shards)):
                run(k)
        else:
            list(self._pool.map(run, range(len(shards))))
        return RolloutResult(final, finite, states, costs, pick, delta, final_qd)

    def _broadcast(self, q, batch, name):
        q = np.asarray(q, dtype=np.float32)
        n = self.model.particle_count
        if q.shape == (n, 3):
            return np.broadcast_to(q, (batch, n, 3))
        if q.shape != (batch, n, 3):
            raise ValueError(f"{name} must have shape ({n}, 3) or ({batch}, {n}, 3), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{name} contains NaN or inf")
        return q

    def _run_shard(self, solver, q0, qd0, pick, delta, final, final_qd, finite, states, cost_fn, costs):
        dev = self.model.device
        b, horizon = pick.shape
        with wp.ScopedDevice(dev):
            s0 = State.from_numpy(q0, dev, qd0)
            s1 = State.zeros(b, self.model.particle_count, dev)
            control = Control.zeros(b, dev)

            def observe(t, q):
                ok = np.isfinite(q).all(axis=(1, 2))
                finite[:] &= ok
                if states is not None:
                    states[:, t] = q
                if costs is not None:
                    c = np.asarray(cost_fn(q), dtype=np.float64)
                    costs[:, t] = np.where(finite, c, np.inf)

            if states is not None or costs is not None:
                observe(0, s0.particle_q.numpy())
            for t in range(horizon):
                control.pick_index.assign(pick[:, t])
                control.pick_delta.assign(delta[:, t])
                for _ in range(self.action_repeat):
                    solver.step(s0, s1, control, self.dt)
                    s0, s1 = s1, s0
                if states is not None or costs is not None:
                    observe(t + 1, s0.particle_q.numpy())
            q = s0.particle_q.numpy()
            final[:] = q
            final_qd[:] = s0.particle_qd.numpy()
            finite[:] &= np.isfinite(q).all(axis=(1, 2)) & np.isfinite(final_qd).all(axis=(1, 2))
