"""The paper's normalised action (Eq. 1; docs/paper.md "Action") and its decoding."""

from __future__ import annotations

import numpy as np

MAX_DELTA = 0.01
"""Largest picker displacement per sim step along each axis, metres."""


def decode_pick(u: np.ndarray, candidate_count: int) -> np.ndarray:
    """Pick value u in [-1, 1] -> candidate slot: floor((u + 1) / 2 * (K + 1)), K = None.

    Args:
        u: (...) pick values.
        candidate_count: K, the number of candidate particles.

    Returns:
        (...) int64 in [0, K]; K means None (hold nothing).
    """
    s = np.floor((np.clip(u, -1.0, 1.0) + 1.0) * 0.5 * (candidate_count + 1)).astype(np.int64)
    return np.minimum(s, candidate_count)


def encode_pick(slot: np.ndarray, candidate_count: int) -> np.ndarray:
    """Inverse of :func:`decode_pick`: the centre of a slot's interval, in [-1, 1]."""
    return (np.asarray(slot, dtype=np.float64) + 0.5) / (candidate_count + 1) * 2.0 - 1.0


def over_all_particles(actions: np.ndarray, pick_particles: np.ndarray, particle_count: int) -> np.ndarray:
    """Executed actions re-encoded to pick among all N particles (``candidates=None``), so
    that a plan made over any candidates (or several subgoals' candidate sets) replays as
    one rollout with the same picks and deltas.

    Args:
        actions: (..., T, 4) normalised actions.
        pick_particles: (..., T) int, the particle each action held (-1 none).
        particle_count: N.

    Returns:
        (..., T, 4) float64, the pick slot over N particles (slot N: none).
    """
    out = np.array(actions, dtype=np.float64)
    picks = np.asarray(pick_particles)
    if picks.shape != out.shape[:-1]:
        raise ValueError(f"pick_particles must have shape {out.shape[:-1]}, got {picks.shape}")
    out[..., 0] = encode_pick(np.where(picks >= 0, picks, particle_count), particle_count)
    return out


def validate_actions(actions: np.ndarray) -> np.ndarray:
    """Check a (B, T, 4) action batch; raise ValueError naming the problem."""
    a = np.asarray(actions)
    if a.ndim != 3 or a.shape[2] != 4:
        raise ValueError(f"actions must have shape (B, T, 4) = (pick, dx, dy, dz), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"actions contain NaN or inf, first at (b, t, dim) = {tuple(int(x) for x in bad)}")
    return a


def decode_actions(actions: np.ndarray, candidates: np.ndarray, particle_count: int,
                   max_delta: float = MAX_DELTA) -> tuple[np.ndarray, np.ndarray]:
    """Normalised actions -> picked particles and per-step deltas.

    Args:
        actions: (B, T, 4) in [-1, 1] (values outside are clipped): pick, dx, dy, dz.
        candidates: (K,) int, the particles the planner may pick (key particles, all, ...).
        particle_count: N, to check the candidates.
        max_delta: metres per sim step at |d| = 1.

    Returns:
        pick: (B, T) int32 particle index, -1 for None.
        delta: (B, T, 3) float32, metres per sim step.
    """
    a = validate_actions(actions)
    cand = np.asarray(candidates, dtype=np.int64).ravel()
    if cand.size == 0:
        raise ValueError("candidates is empty: the planner needs at least one particle to pick")
    if cand.min() < 0 or cand.max() >= particle_count:
        raise ValueError(f"candidate particle out of range [0, {particle_count}): "
                         f"min {cand.min()}, max {cand.max()}")
    slot = decode_pick(a[..., 0], cand.size)
    lut = np.append(cand, -1)
    pick = lut[slot].astype(np.int32)
    delta = (np.clip(a[..., 1:], -1.0, 1.0) * max_delta).astype(np.float32)
    return pick, delta
