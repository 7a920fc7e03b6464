"""Key particles of the settled cloth goals agree across grids and decimation seeds.

The goals are the planner's: ``make_task(name, dim=M)`` at the paper's cloth size, settled
by our simulator and cached under ``~/.cache/kp_warp/goals`` (the first run settles them:
about 10 s for the 90 x 90 diagonal fold and 22 s for the 100 x 100 reflective chain on one
core). The paper gives its models' triangle counts (4, 6, 12 and 16), whose vertices are the
cloth's corners and the creases' ends; the tests check the key particles against those
landmarks. ``python -m experiments.studies.key_particles_grid`` prints the whole table.
"""

import functools

import numpy as np
import pytest

SEEDS = (0, 1, 2)
SPREAD = 4
"""The target: every count within +-2 of one value, over grids and seeds."""


@functools.lru_cache(maxsize=None)
def _task(name: str, dim: int):
    from kp_warp.tasks import make_task

    return make_task(name, dim=dim)


def _landmarks(goal: str, n: int) -> list[int]:
    """The corners and the creases' ends of a fold on an n x n cloth (kp_warp.tasks.goals)."""
    h = n // 2
    creases = {"diagonal": [], "side": [h], "reflective": [h // 2, h]}[goal]
    cells = [(0, 0), (0, n - 1), (n - 1, 0), (n - 1, n - 1)] + [(r, c) for c in creases for r in (0, n - 1)]
    return [r * n + c for r, c in cells]


@functools.lru_cache(maxsize=None)
def _reduce(name: str, dim: int, goal: str, seed: int) -> np.ndarray:
    """Key particles of one subgoal with the planner's defaults; each scan meets its
    threshold (no knee fallback)."""
    from kp_warp.simplify import reduce_action_space

    task = _task(name, dim)
    sg = next(s for s in task.subgoals if s.name == goal)
    res = reduce_action_space(task.rest_q, sg.goal_q, task.faces, seed=seed)
    assert res.stopped_by == "threshold", (goal, dim, seed, res.error_history, res.layer_error_history)
    return res.key_particles


def _key_particles(name: str, dims: tuple[int, ...], goals: tuple[str, ...]) -> dict:
    """{(subgoal, dim, seed): (key particles, the task)}."""
    return {(g, dim, seed): (_reduce(name, dim, g, seed), _task(name, dim))
            for dim in dims for g in goals for seed in SEEDS}


def _check_counts_and_landmarks(found: dict, goal: str) -> None:
    counts = {k[1:]: len(v[0]) for k, v in found.items() if k[0] == goal}
    assert max(counts.values()) - min(counts.values()) <= SPREAD, counts
    n_landmarks = len(_landmarks(goal, 40))
    for (g, dim, seed), (keys, task) in found.items():
        if g != goal:
            continue
        # every corner and crease end stands within the geodesic filter's radius of a key
        # particle (in the flat cloth), and a few extra keys at most
        rest = task.rest_q
        miss = [np.min(np.linalg.norm(rest[keys] - rest[i], axis=1)) for i in _landmarks(goal, dim)]
        assert max(miss) < 0.05, (goal, dim, seed, miss)
        assert abs(len(keys) - n_landmarks) <= 2, (goal, dim, seed, len(keys))


def test_diagonal_fold_key_particles_agree_at_40_and_90():
    """4 key particles at 40 x 40 and at 90 x 90, every seed (the paper's 4)."""
    _check_counts_and_landmarks(_key_particles("cloth_diagonal_fold", (40, 90), ("diagonal",)), "diagonal")


def test_side_and_reflective_key_particles_agree_at_40_and_100():
    """Side 6 at both grids and every seed (the paper's 6); reflective 9, 8, 8 at 40 x 40
    and 8 at 100 x 100: the corners and the creases' ends."""
    found = _key_particles("cloth_reflective_fold", (40, 100), ("side", "reflective"))
    _check_counts_and_landmarks(found, "side")
    _check_counts_and_landmarks(found, "reflective")


@pytest.mark.slow
@pytest.mark.parametrize("dims", [(40, 100), (40, 60, 100)])
def test_underneath_fold_key_particle_counts_agree(dims):
    """8, 7, 8 key particles at 40 x 40, 8, 8, 8 at 60 x 60 and 8, 9, 8 at 100 x 100 (seeds
    0-2). Before the placed vertices, flips and kept corners, 60 x 60 read 11, 11, 14: its
    decimations found no model with every layer below 9-17 triangles."""
    found = _key_particles("cloth_underneath_fold", dims, ("underneath",))
    counts = {k[1:]: len(v[0]) for k, v in found.items()}
    assert max(counts.values()) - min(counts.values()) <= SPREAD, counts
