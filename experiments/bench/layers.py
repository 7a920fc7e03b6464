"""Layer order of folded cloths: ``python -m experiments.bench.layers [dim=40] [size=paper|spacing]
[distance=default|thickness|cell:H|scaled:K|METRES]
[exclusion=default|x:K|METRES] [solver.FIELD=VALUE ...] [goals=side,diagonal,reflective,underneath]
[carry=true] [material=jacobi|xpbd]``.

Prints one JSON line per measurement (docs/sim.md, "Layers on coarse grids"):

- each settled goal (``make_task``'s settling: :func:`kp_warp.tasks.tasks.stack_layers` at the
  contact distance, then 100 sim steps): per pair, the fraction of the upper layer at least
  2 mm above its index partner (:func:`kp_warp.tasks.metrics.layer_order_fraction`), the
  median height over the partner, and the fold's pair distance;
- ``carry=true``: the corner carry of :mod:`kp_warp.sim.fidelity` (the one-pick diagonal
  fold) on the diagonal task's cloth: its fidelity figures, seconds per rollout, and the
  layer fraction of the final state against the nearest lower-layer particle and the index
  partner.

``size=paper``: the task's paper size (0.556 m diagonal, 0.619 m the others) on ``dim``
particles, as the sweep and small presets build it; ``size=spacing``: the paper's 6.25 mm
spacing. ``distance`` overrides the contact distance of ``cloth_solver_config(spacing)`` (default:
the rule, :func:`kp_warp.sim.solver.cloth_contact_distance`): ``thickness`` (8 mm),
``cell:H`` (the rule with clearance H metres), ``scaled:K`` (K x spacing) or metres;
``exclusion``: ``x:K`` (max(15 mm, K x spacing)) or metres; ``solver.FIELD=VALUE``: any
other ``SolverConfig`` field (e.g. ``solver.collision_every=3``); ``material``: the cloth's
(``kp_warp.sim.model.CLOTH_MATERIALS``, with its solve). One core (workers=1).
"""

from __future__ import annotations

import json

import numpy as np


DEFAULTS = {"dim": 40, "size": "paper", "distance": "default", "exclusion": "default",
            "goals": ["side", "diagonal", "reflective", "underneath"], "carry": True,
            "material": "jacobi"}


def config(spacing: float, opts: dict):
    from kp_warp.sim.solver import cloth_solver_config

    from kp_warp.sim.solver import CLOTH_THICKNESS, cloth_contact_distance

    over = {}
    d = opts["distance"]
    if d == "thickness":
        over["collision_distance"] = CLOTH_THICKNESS
    elif d.startswith("cell:"):
        over["collision_distance"] = cloth_contact_distance(spacing, clearance=float(d[5:]))
    elif d.startswith("scaled:"):
        over["collision_distance"] = float(d[7:]) * spacing
    elif d != "default":
        over["collision_distance"] = float(d)
    e = opts["exclusion"]
    if e.startswith("x:"):
        over["collision_exclusion"] = max(cloth_solver_config().collision_exclusion, float(e[2:]) * spacing)
    elif e != "default":
        over["collision_exclusion"] = float(e)
    over.update(opts["solver"])
    return cloth_solver_config(spacing, material=opts["material"], **over)


def parse_args(argv: list[str] | None) -> dict:
    """The bench's options (:data:`DEFAULTS`), with ``opts["solver"]`` the
    ``solver.FIELD=VALUE`` arguments as SolverConfig overrides, each VALUE of its field's
    type (every SolverConfig field with a default is a key)."""
    import dataclasses

    from ..common import parse_options
    from kp_warp.sim.solver import SolverConfig

    fields = {f"solver.{f.name}": getattr(SolverConfig(), f.name) for f in dataclasses.fields(SolverConfig)}
    fields = {k: v for k, v in fields.items() if isinstance(v, (bool, int, float, str))}
    opts = parse_options(argv, {**DEFAULTS, **fields}, __doc__, choices={"size": ("paper", "spacing")})
    opts["solver"] = {k[len("solver."):]: opts.pop(k) for k in fields if opts[k] != fields[k]}
    return opts


def spacing_of(name: str, dim: int, size: str) -> float:
    from kp_warp.geometry import CLOTH_SPACING
    from kp_warp.tasks import goals as G

    return CLOTH_SPACING if size == "spacing" else (G.CLOTH_DIMS[name] - 1) * CLOTH_SPACING / (dim - 1)


def settled_goal(name: str, dim: int, size: str, opts: dict) -> dict:
    from kp_warp.sim.model import build_cloth
    from kp_warp.tasks import goals as G
    from kp_warp.tasks.metrics import FoldDistance, layer_order_fraction
    from kp_warp.tasks.tasks import settle, stack_layers

    spacing = spacing_of(name, dim, size)
    fg = G.CLOTH_GOALS[name](dim, spacing)
    model = build_cloth(dim, dim, spacing, material=opts["material"])
    cfg = config(spacing, opts)
    q = settle(model, cfg, stack_layers(fg.goal_q, fg.layer_offset, cfg.collision_distance), 100)
    fold = FoldDistance(fg.pairs, fg.fixed, model.rest_q_np[fg.fixed], order_weight=0.0)(q[None])[0]
    out = {"goal": name, "dim": dim, "material": opts["material"], "spacing_m": round(spacing, 5), "distance_m": cfg.collision_distance,
           "exclusion_m": cfg.collision_exclusion, "pair_distance_m": round(float(fold), 4), "pairs": []}
    for upper, lower in fg.pairs:
        keep = upper != lower
        dy = q[upper[keep], 1] - q[lower[keep], 1]
        out["pairs"].append({"order_fraction": round(layer_order_fraction(q, [(upper, lower)]), 3),
                             "order_fraction_nearest": round(layer_order_fraction(q, [(upper, lower)],
                                                                                  partner="nearest"), 3),
                             "median_dy_mm": round(1e3 * float(np.median(dy)), 2)})
    return out


def carry(dim: int, size: str, opts: dict) -> dict:
    from kp_warp.sim.fidelity import corner_carry
    from kp_warp.sim.model import build_cloth
    from kp_warp.tasks import diagonal_fold_scoring
    from kp_warp.tasks.goals import cloth_diagonal_fold_goal
    from kp_warp.tasks.metrics import layer_order_fraction

    spacing = spacing_of("diagonal", dim, size)
    cfg = config(spacing, opts)
    cloth = build_cloth(dim, dim, spacing, material=opts["material"])
    r = corner_carry(cloth, cfg, *diagonal_fold_scoring(cloth))
    pairs = cloth_diagonal_fold_goal(dim, spacing).pairs
    final = r.states[-1]
    out = {"carry": dim, "material": opts["material"], "spacing_m": round(spacing, 5), "distance_m": cfg.collision_distance,
           **{k: round(float(v), 5) for k, v in r.summary().items()},
           "order_fraction_nearest": round(layer_order_fraction(final, pairs, partner="nearest"), 3),
           "order_fraction_index": round(layer_order_fraction(final, pairs), 3)}
    return out


def main(argv=None):
    opts = parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    dim = opts["dim"]
    if opts["carry"]:
        print(json.dumps(carry(dim, opts["size"], opts)), flush=True)
    for name in opts["goals"]:
        print(json.dumps(settled_goal(name, dim, opts["size"], opts)), flush=True)


if __name__ == "__main__":
    main()
