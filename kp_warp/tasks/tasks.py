"""The six tasks of the paper (Sec. IV-B; docs/paper.md "The six tasks") and custom goals.

A :class:`Task` bundles the object (a sim ``Model`` and solver settings), its start
configuration, and the ordered subgoals it plans through (paper Sec. III-D). Goals are
made by index copy plus a layer offset (``kp_warp.tasks.goals``) and then settled by our
own simulator; settled goals are cached outside the package (``~/.cache/kp_warp/goals``,
or ``$XDG_CACHE_HOME``), keyed by a hash of everything that produced them: the task key, the
solver settings, the starting positions, every array and parameter of the ``Model``, and
the source of the kernels and the solver that settle them.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from kp_warp.geometry import CLOTH_HEIGHT, CLOTH_SPACING, ROPE_SPACING, picker_reach
from kp_warp.io import atomic_save_npz
from kp_warp.sim.model import (Model, build_cloth, build_model, build_rope, cloth_material_parameters,
                               cloth_resolution_parameters)
from kp_warp.sim.rollout import BatchedSimulator
from kp_warp.sim.solver import SolverConfig
from kp_warp.tasks import goals as G
from kp_warp.tasks.metrics import BipartiteDistance, EndpointLengthError, FoldDistance, MeanParticleDistance
from kp_warp.tasks.validate import check_custom_object, rest_spacing

TASK_NAMES = (
    "rope_straighten", "rope_fold",
    "cloth_diagonal_fold", "cloth_side_fold", "cloth_reflective_fold", "cloth_underneath_fold",
)
GOAL_CACHE_VERSION = 2


@dataclass
class Subgoal:
    """One goal to plan to.

    Attributes:
        name: e.g. "side".
        goal_q: (N, 3) metres, settled goal configuration.
        make_metric: start configuration (N, 3) -> metric (``kp_warp.tasks.metrics``); the
            fold metrics measure the fixed part against where the subgoal began. The
            planner minimises it.
        make_score: the same for the metric the executed state is scored by, where it is
            not the planner's: a plan toward a camera's cloud of the goal
            (:mod:`kp_warp.tasks.cloud_goals`) is scored on the indexed goal it was made
            from. None: ``make_metric``.
    """

    name: str
    goal_q: np.ndarray
    make_metric: Callable[[np.ndarray], Callable]
    make_score: Callable[[np.ndarray], Callable] | None = None

    def score_metric(self, start_q: np.ndarray):
        """The metric the executed state is scored by (``make_score``, else ``make_metric``)."""
        return (self.make_score or self.make_metric)(start_q)


@dataclass
class Task:
    """A planning problem.

    Attributes:
        name: task name.
        kind: "rope" or "cloth".
        model: the sim model.
        solver: solver settings used for planning, execution and settling.
        action_repeat: sim steps per action.
        horizon: actions per subgoal, T.
        start_q: (N, 3) metres.
        subgoals: the goals in order; the last is the task's goal.
        faces: (F, 3) rest-mesh triangles for a cloth, None for a rope.
        info: what built it: ``make_task``'s ``{"dim", "spacing_m", "material", "rope_metric"}`` where
            they apply, and ``"build"``, the arguments that build the same task on another
            grid (solver overrides, settle steps, ...).
    """

    name: str
    kind: str
    model: Model
    solver: SolverConfig
    action_repeat: int
    horizon: int
    start_q: np.ndarray
    subgoals: list[Subgoal]
    faces: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def rest_q(self) -> np.ndarray:
        return self.model.rest_q_np

    @property
    def object_size_m(self) -> float:
        """The object's size, metres: a rope's rest length, a cloth's side (the larger
        extent of its flat rest shape in x-z)."""
        q = self.model.rest_q_np
        if self.kind == "rope":
            return float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum())
        return float(np.max(q[:, [0, 2]].max(0) - q[:, [0, 2]].min(0)))

    def simulator(self, workers: int | None = None) -> BatchedSimulator:
        return BatchedSimulator(self.model, self.solver, self.action_repeat, workers=workers)


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "kp_warp" / "goals"


def settle(model: Model, solver: SolverConfig, q: np.ndarray, steps: int) -> np.ndarray:
    """Let ``q`` (N, 3) fall and come to rest for ``steps`` sim steps with nothing held."""
    if steps <= 0:
        return np.asarray(q, dtype=np.float64)
    sim = BatchedSimulator(model, solver, action_repeat=1, workers=1)
    actions = np.zeros((1, steps, 4))
    actions[..., 0] = 1.0  # pick slot K: None
    res = sim.rollout(q, actions, candidates=[0])
    if not res.finite[0]:
        raise RuntimeError("settling the goal went non-finite; check the solver settings")
    return res.final_q[0].astype(np.float64)


def _hash_value(h, x) -> None:
    """Feed ``x`` to hash ``h``: arrays by dtype, shape and bytes, records field by field."""
    import warp as wp

    if isinstance(x, wp.array):
        x = x.numpy()
    if isinstance(x, np.ndarray):
        x = np.ascontiguousarray(x)
        h.update(f"array{x.dtype.str}{x.shape}:".encode())
        h.update(x.tobytes())
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        h.update(f"{type(x).__name__}(".encode())
        for f in dataclasses.fields(x):
            h.update(f"{f.name}=".encode())
            _hash_value(h, getattr(x, f.name))
        h.update(b")")
    elif isinstance(x, (tuple, list)):
        h.update(f"{type(x).__name__}{len(x)}(".encode())
        for v in x:
            _hash_value(h, v)
        h.update(b")")
    elif isinstance(x, dict):
        h.update(f"dict{len(x)}(".encode())
        for k in sorted(x, key=repr):
            h.update(f"{k!r}:".encode())
            _hash_value(h, x[k])
        h.update(b")")
    else:
        h.update(f"{x!r};".encode())


def model_digest(model: Model) -> str:
    """Hash of every field of ``model`` (topology, rest lengths, stiffness, compliance,
    masses, radius, gravity, grid springs, ...), whatever fields ``Model`` holds.

    The device is left out: the arrays are hashed by value, so a goal settled on one
    device serves the other.
    """
    h = hashlib.sha256()
    for f in dataclasses.fields(model):
        if f.name != "device":
            h.update(f"{f.name}=".encode())
            _hash_value(h, getattr(model, f.name))
    return h.hexdigest()


def code_files() -> list[Path]:
    """The source that turns a model and a start into a settled goal: every ``.py`` file of
    the imported ``kernels`` package, and the solver and rollout modules that launch them."""
    from kp_warp import kernels
    from kp_warp.sim import rollout, solver

    root = Path(kernels.__file__).parent
    return sorted(root.rglob("*.py")) + [Path(solver.__file__), Path(rollout.__file__)]


def code_digest(files=None) -> str:
    """Hash of the names and contents of ``files`` (default :func:`code_files`, read once
    per process)."""
    if files is None:
        return _default_code_digest()
    h = hashlib.sha256()
    for path in files:
        h.update(f"{Path(path).name}:".encode())
        h.update(Path(path).read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _default_code_digest() -> str:
    return code_digest(code_files())


def goal_cache_path(key: dict, model: Model, solver: SolverConfig, q: np.ndarray, steps: int,
                    code: str | None = None) -> Path:
    """Where :func:`settled` keeps this goal: a hash of ``key``, the solver, the steps, ``q``,
    :func:`model_digest` and ``code`` (default :func:`code_digest`), so a changed model
    parameter or kernel never reads a goal the old one settled."""
    blob = json.dumps({"key": key, "solver": asdict(solver), "steps": steps, "v": GOAL_CACHE_VERSION,
                       "model": model_digest(model), "code": code if code is not None else code_digest()},
                      sort_keys=True, default=str).encode() + np.ascontiguousarray(q, np.float64).tobytes()
    digest = hashlib.sha256(blob).hexdigest()[:16]
    return cache_dir() / f"{key.get('task', 'goal')}-{digest}.npz"


def settled(key: dict, model: Model, solver: SolverConfig, q: np.ndarray, steps: int) -> np.ndarray:
    """:func:`settle`, cached at :func:`goal_cache_path`."""
    path = goal_cache_path(key, model, solver, q, steps)
    if path.exists():
        try:
            return np.load(path)["q"]
        except Exception:  # a corrupt cache entry is simply rebuilt
            pass
    out = settle(model, solver, q, steps)
    atomic_save_npz(path, q=out)
    return out


def diagonal_fold_scoring(model: Model) -> tuple[FoldDistance, np.ndarray]:
    """What the corner carry (:func:`kp_warp.sim.fidelity.corner_carry`) on a square grid
    cloth is scored by: the diagonal fold's metric from the flat rest state, and the
    fold's fixed half.

    Returns:
        (the metric, (B, N, 3) -> (B,) metres; (F,) int, the fixed particles).
    """
    rows, cols = model.grid_shape
    if rows != cols:
        raise ValueError(f"the diagonal fold needs a square cloth, got {rows} x {cols}")
    goal = G.cloth_diagonal_fold_goal(rows, float(model.grid_springs.rest_length[0]))
    rest = model.rest_q_np
    return FoldDistance(goal.pairs, goal.fixed, rest[goal.fixed]), np.asarray(goal.fixed)


def stack_layers(goal_q: np.ndarray, layer_offset: float, collision_distance: float) -> np.ndarray:
    """Index-copy goal with its layers brought down to 1.25 contact distances apart.

    The index-copy goals stack layers ``layer_offset`` (0.05 m) apart; dropped from there
    the upper layers crumple as they fall. Settling starts instead from layers just
    clear of each other, so the settled goal is the flat fold the task means.
    """
    q = np.array(goal_q, dtype=np.float64)
    base = q[:, 1].min()
    layer = np.round((q[:, 1] - base) / layer_offset)
    q[:, 1] = base + layer * 1.25 * collision_distance
    return q


def bound_picker(model: Model) -> Model:
    """The tasks' picker workspace (``Model.bound_picker``): the rest shape's square
    +- :data:`~kp_warp.geometry.PICKER_MARGIN` of its size, up to
    :data:`~kp_warp.geometry.PICKER_HEIGHT` of it above the table
    (:func:`kp_warp.geometry.picker_reach`). Plans cannot carry the picker out of it, so a
    robot placed to cover the box can follow any plan (docs/robot.md)."""
    return model.bound_picker(*picker_reach(model.rest_q_np))


def _solver(kind: str, overrides: dict | None, spacing: float | None = None, material: str = "jacobi") -> SolverConfig:
    from kp_warp.sim import solver as S

    if kind == "cloth":
        cfg = S.cloth_solver_config(spacing, material=material)
    else:
        base = getattr(S, f"{kind}_solver_config", None)
        cfg = base() if callable(base) else SolverConfig()
    return SolverConfig(**{**asdict(cfg), **(overrides or {})})


def make_task(
    name: str,
    dim: int | None = None,
    horizon: int | None = None,
    action_repeat: int | None = None,
    settle_steps: int = 100,
    rope_metric: str = "index",
    start_seed: int = 0,
    solver: dict | None = None,
    device: str = "cpu",
    use_cache: bool = True,
    kind: str | None = None,
    side: float | None = None,
    material: str = "jacobi",
    chain: str = "paper",
) -> Task:
    """Build one of the six tasks.

    Args:
        name: one of :data:`TASK_NAMES`.
        dim: cloth side in particles (None: 90 for the diagonal fold, 100 otherwise).
        horizon: actions per subgoal (None: rope 20, cloth 15).
        action_repeat: sim steps per action (None: rope 2, cloth 8).
        settle_steps: sim steps to settle index-copy goals and the crumpled rope.
        rope_metric: rope folding metric, "index" (mean distance by index, Eq. 2) or
            "bipartite" (Hungarian matching).
        start_seed: seed of the crumpled rope start.
        solver: SolverConfig field overrides.
        device: Warp device.
        use_cache: cache settled goals on disk.
        kind: optional check: "rope" or "cloth", must match the task.
        side: cloth side, metres, the extent of the flat grid (None: the paper's,
            (paper dim - 1) x 6.25 mm: 0.556 m diagonal, 0.619 m the others). Any ``dim``
            keeps it: the spacing is side / (dim - 1), with the masses, bending and solve
            of that resolution (``kp_warp.sim.model.cloth_resolution_parameters``,
            ``kp_warp.sim.solver.cloth_solver_config``).
        material: the cloth's material, ``"jacobi"`` (the default, every result so far) or
            ``"xpbd"`` (``kp_warp.sim.model.CLOTH_MATERIALS``: one compliance at every
            grid, the solve a convergence setting); a rope task takes only ``"jacobi"``.
        chain: the intermediate goals a cloth task plans through
            (:data:`kp_warp.tasks.goals.CHAINS`): ``"paper"`` (the authors'), or ``"tuck"``
            for the underneath fold (a quarter fold, then that stack flipped under).
    """
    if name not in TASK_NAMES:
        raise ValueError(f"unknown task {name!r}; expected one of {list(TASK_NAMES)} or 'custom'")
    # what the same task on another grid is built with (kp_warp.pipeline.make_coarse_task)
    build = {"settle_steps": settle_steps, "rope_metric": rope_metric, "start_seed": start_seed,
             "solver": dict(solver or {}), "use_cache": use_cache, "material": material, "chain": chain}
    cloth_material_parameters(material)     # an unknown material fails before anything is built
    if kind is not None and kind != name.split("_")[0]:
        raise ValueError(f"task {name!r} is a {name.split('_')[0]} task, but kind={kind!r}")
    kind = name.split("_")[0]
    fold = name[len("cloth_"):-len("_fold")] if kind == "cloth" else None
    spacing = None
    if kind == "cloth":
        paper_dim = G.CLOTH_DIMS[fold]
        dim = int(dim or paper_dim)
        if dim < 4:
            raise ValueError(f"cloth dim must be >= 4 particles a side, got {dim}")
        if side is not None and not side > 0:
            raise ValueError(f"cloth side must be positive metres, got {side}")
        spacing = CLOTH_SPACING if side is None and dim == paper_dim else (
            (side if side is not None else (paper_dim - 1) * CLOTH_SPACING) / (dim - 1))
    if kind == "rope" and chain != "paper":
        raise ValueError(f"chain={chain!r} is a cloth option; the rope tasks take 'paper'")
    if kind == "rope" and material != "jacobi":
        raise ValueError(f"material={material!r} is a cloth material; the rope tasks take 'jacobi'")
    cfg = _solver(kind, solver, spacing, material)
    settle_fn = settled if use_cache else (lambda key, m, s, q, n: settle(m, s, q, n))
    if kind == "rope":
        if rope_metric not in ("index", "bipartite"):
            raise ValueError(f"rope_metric must be 'index' or 'bipartite', got {rope_metric!r}")
        params = dict(stretch=0.9, bend=0.8, mass=0.5) if name == "rope_straighten" else dict(
            stretch=0.95, bend=0.95, mass=0.8)
        model = bound_picker(build_rope(41, device=device, **params))
        rest = model.rest_q_np
        lift = np.array([0.0, rest[0, 1] - G.rope_straight_goal(41)[0, 1], 0.0])
        key = {"task": name, "params": params}
        if name == "rope_straighten":
            start = settle_fn({**key, "what": "start", "seed": start_seed}, model, cfg,
                              G.rope_crumpled_start(41, seed=start_seed) + lift, settle_steps)
            length = ROPE_SPACING * 40
            sub = [Subgoal("straight", rest.copy(), lambda s0: EndpointLengthError(length))]
        else:
            start = rest.copy()
            goal = settle_fn({**key, "what": "goal"}, model, cfg, G.rope_fold_goal(41) + lift, settle_steps)
            metric = MeanParticleDistance if rope_metric == "index" else BipartiteDistance
            sub = [Subgoal("fold", goal, lambda s0, g=goal: metric(g))]
        return Task(name, "rope", model, cfg, action_repeat or 2, horizon or 20, start, sub, None,
                    {"rope_metric": rope_metric, "build": build})
    model = bound_picker(build_cloth(dim, dim, spacing, device=device, material=material))
    start = model.rest_q_np.copy()
    subgoals = []
    # the default material keeps the cache keys of the goals settled before materials existed
    mat_key = {} if material == "jacobi" else {"material": material}
    for fg in G.cloth_subgoals(fold, dim, spacing, chain):
        goal = settle_fn({"task": f"cloth_{fg.name}", "dim": dim, "spacing": spacing, **mat_key}, model, cfg,
                         stack_layers(fg.goal_q, fg.layer_offset, cfg.collision_distance), settle_steps)
        subgoals.append(Subgoal(fg.name, goal, lambda s0, fg=fg: FoldDistance(fg.pairs, fg.fixed, s0[fg.fixed])))
    return Task(name, "cloth", model, cfg, action_repeat or 8, horizon or 15, start, subgoals,
                model.faces(), {"dim": dim, "spacing_m": spacing, "material": material, "chain": chain,
                                "build": build})


def mesh_springs(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stretch springs on the mesh edges and bend springs across each interior edge.

    Returns:
        springs (S, 2) int, kinds (S,) int (0 stretch, 2 bend).
    """
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    opp = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    e_sorted = np.sort(e, axis=1)
    edges, inv = np.unique(e_sorted, axis=0, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    inv_s, opp_s = inv[order], opp[order]
    first = np.r_[True, inv_s[1:] != inv_s[:-1]]
    starts = np.flatnonzero(first)
    counts = np.diff(np.r_[starts, len(inv_s)])
    two = starts[counts == 2]
    bend = np.stack([opp_s[two], opp_s[two + 1]], 1)
    springs = np.concatenate([edges, bend])
    kinds = np.concatenate([np.zeros(len(edges)), np.full(len(bend), 2)])
    return springs, kinds


def lattice_shape(rest_q: np.ndarray, faces: np.ndarray) -> tuple[int, int] | None:
    """(rows, cols) where ``rest_q`` and ``faces`` are :func:`kp_warp.sim.model.build_cloth`'s
    flat lattice of their spacing (positions within 1 micrometre, in index order, and the
    same triangles in any order), else None."""
    from kp_warp.geometry import cloth_rest_positions, grid_faces

    q, f = np.asarray(rest_q, np.float64), np.asarray(faces, np.int64)
    n = len(q)
    spacing = rest_spacing(q, f)
    key = np.unique(np.sort(f, axis=1), axis=0)
    for rows in range(2, n // 2 + 1):
        cols = n // rows
        if rows * cols != n or cols < 2 or len(f) != 2 * (rows - 1) * (cols - 1):
            continue
        if (np.array_equal(np.unique(np.sort(grid_faces(rows, cols), axis=1), axis=0), key)
                and np.allclose(cloth_rest_positions(rows, cols, spacing, CLOTH_HEIGHT), q, atol=1e-6, rtol=0)):
            return rows, cols
    return None


def make_custom_task(
    rest_q: np.ndarray,
    goal_q: np.ndarray,
    faces: np.ndarray | None = None,
    start_q: np.ndarray | None = None,
    horizon: int | None = None,
    action_repeat: int | None = None,
    solver: dict | None = None,
    device: str = "cpu",
    material: str = "jacobi",
) -> Task:
    """A task to any goal (the goal-file format of ``experiments.simplify``).

    A file without faces is a rope in index order (stretch + bend springs, the rope
    folding parameters). With faces, a cloth of the same material law as the named tasks,
    by its rest spacing s (the median rest edge): mass per particle and bend compliance
    from :func:`kp_warp.sim.model.cloth_resolution_parameters`, and the solve and contact
    distance of :func:`kp_warp.sim.solver.cloth_solver_config` at s. A mesh that is
    ``build_cloth``'s lattice (:func:`lattice_shape`) gets that grid's cloth exactly: the
    same springs, masses, solve and contact distance as a named task of that grid, so a
    goal file written from a task plans on that task's cloth. Any other mesh gets stretch
    springs on its edges and bend springs across them, the masses and bend compliance of
    its spacing, the contact distance of its spacing, and the paper grid's 16 x 4 solve:
    the coarse bands' fewer iterations were measured on the lattice's springs. On a 40 x 40
    mesh of the paper's diagonal cloth with every cell split along the other diagonal, the
    corner carry (``kp_warp.sim.fidelity``) measured: this build, released corner 14 mm
    and one-pick fold 0.033 m; with the 40 x 40 band's 8 x 1 solve, 107 mm and 0.051 m;
    the earlier custom build (1 kg per particle, the paper's bend compliance), 35 mm and
    0.042 m; against bounds of 10 mm and 0.025 m, which the lattice meets (7.7 mm, 0.018 m).
    The metric is the mean particle distance to ``goal_q`` (Eq. 2).

    ``material="xpbd"`` (``kp_warp.sim.model.CLOTH_MATERIALS``) gives any cloth, lattice or
    mesh, the one compliance of every grid and the solve of its spacing
    (``kp_warp.sim.solver.xpbd_cloth_substeps``): its material then comes from its spacing
    alone, with no band measured for its connectivity.

    Raises:
        ValueError: positions of the wrong shape, non-finite, wider than a tabletop
            object, or rest edges of zero length or too fine
            (:func:`kp_warp.tasks.validate.check_custom_object`).
    """
    check_custom_object(rest_q, goal_q, faces, start_q)
    cloth_material_parameters(material)
    rest_q = np.asarray(rest_q, dtype=np.float64)
    kind = "rope" if faces is None else "cloth"
    if kind == "rope" and material != "jacobi":
        raise ValueError(f"material={material!r} is a cloth material; a goal file without faces is a rope")
    n = len(rest_q)
    shape = None
    if kind == "rope":
        i = np.arange(n)
        springs = np.concatenate([np.stack([i[:-1], i[1:]], 1), np.stack([i[:-2], i[2:]], 1)])
        kinds = np.concatenate([np.zeros(n - 1), np.full(max(n - 2, 0), 2)])
        model = build_model("rope", rest_q, springs, kinds, {0: 0.95, 1: 0.95, 2: 0.95}, {0: 0, 1: 0, 2: 0},
                            np.full(n, 1 / 0.8), 0.0125, device)
    else:
        spacing = rest_spacing(rest_q, faces)
        shape = lattice_shape(rest_q, faces)
        if shape is not None:
            # the named tasks' cloth of that grid, spring for spring
            model = build_cloth(*shape, spacing, device=device, material=material)
        else:
            springs, kinds = mesh_springs(faces)
            law = cloth_resolution_parameters(spacing)
            mat = {"stretch": 0.8, "shear": 0.9, "stretch_compliance": 0.0, "shear_compliance": 0.0,
                   **cloth_material_parameters(material)}
            model = build_model("cloth", rest_q, springs, kinds, {0: mat["stretch"], 1: mat["shear"], 2: 1.0},
                                {0: mat["stretch_compliance"], 1: mat["shear_compliance"], 2: law["bend_compliance"]},
                                np.full(n, law["inv_mass"]), CLOTH_HEIGHT, device)
    model = bound_picker(model)
    solve_spacing = None          # the rope's solve; a cloth's of its spacing
    if kind == "cloth" and material == "xpbd":
        solve_spacing = spacing
    elif kind == "cloth" and shape is None:
        # A mesh of another connectivity keeps the paper grid's solve (16 x 4), with the
        # contact distance of its spacing: its springs are not the lattice's, for which the
        # coarse bands were measured (see the docstring).
        from kp_warp.sim.solver import cloth_contact_distance

        solver = {"collision_distance": cloth_contact_distance(spacing), **(solver or {})}
    elif kind == "cloth":
        solve_spacing = spacing
    cfg = _solver(kind, solver, solve_spacing, material)
    goal = np.asarray(goal_q, dtype=np.float64)
    start = rest_q.copy() if start_q is None else np.asarray(start_q, dtype=np.float64)
    sub = [Subgoal("custom", goal, lambda s0: MeanParticleDistance(goal))]
    return Task("custom", kind, model, cfg, action_repeat or (2 if kind == "rope" else 8),
                horizon or (20 if kind == "rope" else 15), start, sub,
                None if faces is None else np.asarray(faces, np.int64),
                {"material": material} if kind == "cloth" else {})
