"""Physical-fidelity scenarios for the cloth: what a user sees the cloth do under the
task's own actions. The tests (``tests/test_sim_fidelity.py``) assert on them and
``experiments.bench.sim`` reports them next to the timings, with the same settings.

- :func:`corner_carry`: pick a corner, lift it, carry it at full picker speed to the
  opposite corner, lower it, release. Edge strain at every action boundary and how far the
  corner moves in the action after release.
- The same motion is the one-pick diagonal fold: :attr:`CarryResult.fold_cost` scores it
  with the diagonal task's metric (``kp_warp.tasks.metrics.FoldDistance``).
- :func:`ground_slide`: a flat cloth launched sideways stops after Coulomb's distance.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from kp_warp.sim.actions import MAX_DELTA, encode_pick
from kp_warp.sim.model import Model
from kp_warp.sim.rollout import DT, BatchedSimulator
from kp_warp.sim.solver import SolverConfig


def edge_strain(model: Model, q: np.ndarray) -> np.ndarray:
    """Stretch strain l / L - 1 of every structural (kind 0) spring.

    Args:
        model: the cloth.
        q: (..., N, 3) positions, metres.

    Returns:
        (..., S0) dimensionless; negative where an edge is compressed.
    """
    s = model.spring_indices[model.spring_kind == 0]
    rest = np.linalg.norm(model.rest_q_np[s[:, 0]] - model.rest_q_np[s[:, 1]], axis=-1)
    q = np.asarray(q, dtype=np.float64)
    return np.linalg.norm(q[..., s[:, 0], :] - q[..., s[:, 1], :], axis=-1) / rest - 1.0


def carry_actions(model: Model, config: SolverConfig, action_repeat: int = 8, lift: float = 0.05,
                  max_delta: float = MAX_DELTA) -> tuple[np.ndarray, int, int]:
    """Normalised actions (T, 4) over the single candidate particle 0 (the corner at row 0,
    col 0): lift by ``lift`` m, carry at full speed (``max_delta`` m per step per axis) to
    above the opposite corner, lower onto it (one contact distance above it), release, and
    one more action with nothing held.

    Returns:
        actions (T, 4), the index of the release action, and the opposite corner's index.
    """
    rows, cols = model.grid_shape
    rest = model.rest_q_np
    corner, opposite = 0, rows * cols - 1
    step = max_delta * action_repeat
    travel = rest[opposite] - rest[corner]
    moves = [np.array([0.0, lift, 0.0])]
    n = int(np.ceil(np.max(np.abs(travel)) / step - 1e-9))
    moves += [np.array([travel[0], 0.0, travel[2]]) / n] * n
    moves.append(np.array([0.0, -lift + config.collision_distance, 0.0]))
    hold = encode_pick(0, 1)
    actions = [np.concatenate([[hold], np.clip(d / step, -1.0, 1.0)]) for d in moves]
    none = np.array([encode_pick(1, 1), 0.0, 0.0, 0.0])
    release = len(actions)
    actions += [none, none]
    return np.array(actions), release, opposite


@dataclass
class CarryResult:
    """What :func:`corner_carry` measured.

    Attributes:
        mean_strain: (T + 1,) mean positive edge strain at each action boundary.
        p99_strain: (T + 1,) 99th percentile of the edge strain.
        max_strain: (T + 1,) largest edge strain.
        snap_back_m: how far the corner moved in the action after release, metres.
        corner_error_m: distance of the released corner from above the opposite corner.
        fold_cost: the diagonal fold metric of the final state, metres.
        fixed_drift_m: mean displacement of the fold's fixed half, metres.
        seconds: wall time of the rollout.
        states: (T + 1, N, 3) positions at the action boundaries.
    """

    mean_strain: np.ndarray
    p99_strain: np.ndarray
    max_strain: np.ndarray
    snap_back_m: float
    corner_error_m: float
    fold_cost: float
    fixed_drift_m: float
    seconds: float
    states: np.ndarray

    def summary(self) -> dict:
        """The scalar figures (worst over the action boundaries), for logs and JSON, and the
        number of actions the carry took (11 on the 0.556 m cloth, 12 on the 0.619 m one)."""
        return {"carry_mean_strain": float(self.mean_strain.max()), "carry_p99_strain": float(self.p99_strain.max()),
                "carry_max_strain": float(self.max_strain.max()), "carry_snap_back_m": self.snap_back_m,
                "carry_corner_error_m": self.corner_error_m, "one_pick_fold_cost": self.fold_cost,
                "fold_fixed_drift_m": self.fixed_drift_m, "rollout_s": self.seconds,
                "carry_actions": int(len(self.states) - 1)}


def corner_carry(model: Model, config: SolverConfig, fold_metric: Callable[[np.ndarray], np.ndarray],
                 fixed: np.ndarray, action_repeat: int = 8, lift: float = 0.05, workers: int = 1,
                 simulator=None) -> CarryResult:
    """Run the corner carry (the one-pick diagonal fold) on a square grid cloth.

    The scenario is physics only; what it is scored by comes in, so that the simulator
    does not import the tasks above it (``kp_warp.tasks.diagonal_fold_scoring(model)``
    gives the diagonal fold's).

    Args:
        model, config: the cloth (square grid) and its solver settings.
        fold_metric: (B, N, 3) positions, metres -> (B,) fold cost, metres.
        fixed: (F,) int, the particles of the fold's fixed half.
        simulator: anything with ``BatchedSimulator``'s ``rollout(start_q, actions,
            candidates, record)`` and ``close()`` (e.g. another engine, for a comparison
            at equal fidelity); None builds a ``BatchedSimulator`` of ``model`` and
            ``config``.
    """
    rows, cols = model.grid_shape
    if rows != cols:
        raise ValueError(f"the corner carry needs a square cloth, got {rows} x {cols}")
    actions, release, opposite = carry_actions(model, config, action_repeat, lift)
    sim = simulator or BatchedSimulator(model, config, action_repeat, workers=workers)
    start = model.rest_q_np
    t0 = time.perf_counter()
    res = sim.rollout(start, actions[None], candidates=[0], record=True)
    seconds = time.perf_counter() - t0
    sim.close()
    states = res.states[0].astype(np.float64)
    strain = edge_strain(model, states)
    fixed = np.asarray(fixed, dtype=np.int64)
    final = states[-1]
    above = start[opposite] + [0.0, config.collision_distance, 0.0]
    return CarryResult(
        mean_strain=np.clip(strain, 0.0, None).mean(axis=1),
        p99_strain=np.percentile(strain, 99, axis=1),
        max_strain=strain.max(axis=1),
        snap_back_m=float(np.linalg.norm(states[release + 1, 0] - states[release, 0])),
        corner_error_m=float(np.linalg.norm(states[release, 0] - above)),
        fold_cost=float(np.asarray(fold_metric(final[None]))[0]),
        fixed_drift_m=float(np.linalg.norm(final[fixed] - start[fixed], axis=1).mean()),
        seconds=seconds,
        states=states,
    )


@dataclass
class SlideResult:
    """What :func:`ground_slide` measured.

    Attributes:
        distance_m: how far the cloth's centre slid before it stopped, metres.
        expected_m: Coulomb's stopping distance, with the solver's velocity damping, metres.
    """

    distance_m: float
    expected_m: float


def coulomb_stopping_distance(v0: float, mu: float, damping: float, g: float = 9.8) -> float:
    """Distance to stop from ``v0`` under dv/dt = -mu g - c v (c = ``damping``, 1/s):
    v0^2 / (2 mu g) for c = 0, else v0 / c - (mu g / c^2) ln(1 + c v0 / (mu g))."""
    a = mu * g
    if damping <= 0.0:
        return v0 * v0 / (2.0 * a)
    return v0 / damping - a / damping**2 * np.log1p(damping * v0 / a)


def ground_slide(model: Model, config: SolverConfig, v0: float = 1.0, seconds: float = 0.5) -> SlideResult:
    """A flat cloth resting on the ground (y = particle radius), every particle launched at
    ``v0`` m/s along +x; the distance its centre slides against Coulomb's law."""
    sim = BatchedSimulator(model, config, action_repeat=1, workers=1)
    q0 = model.rest_q_np.copy()
    qd0 = np.zeros_like(q0)
    qd0[:, 0] = v0
    steps = int(round(seconds / DT))
    actions = np.zeros((1, steps, 4))
    actions[..., 0] = 1.0  # nothing held
    res = sim.rollout(q0, actions, candidates=[0], start_qd=qd0[None])
    sim.close()
    dist = float(res.final_q[0, :, 0].mean() - q0[:, 0].mean())
    return SlideResult(dist, float(coulomb_stopping_distance(v0, config.friction, config.damping,
                                                             -float(model.gravity[1]))))
