"""Hand-made plans for the side fold, then CEM from the best: is 5% of the side reachable
in T actions with one picker? ``python -m experiments.studies.hand_plans``.

    python -m experiments.studies.hand_plans [horizon=15] [preset=sweep] [orders=MAB,AB,...]
        [refine_iterations=5] [candidates=roles|key] [workers=null] [out=docs/reference]
        [report=docs/results/hand_plans.json]

A family of plans, all evaluated as one batch: the picker takes the moved edge's particles
in turn (``A`` and ``B`` its two corners, ``M`` its middle), each for a share of the
actions, and carries it along an arc (``lift`` metres up at mid-way) to its goal position,
``overshoot`` metres beyond it in the direction of travel. Each carry starts from where the
particle is when it is picked (the batch is stepped one action at a time, with the
velocities carried over), so a corner that the first carry dragged along needs less.
The grid: :data:`SEQUENCES` (or the comma list of pick ``orders`` given) x their action splits x
first-carry lifts x later lifts x overshoots; the report gives the best plan of each order.

The best plan of the grid is then the first mean (and first elite) of a CEM run over the
same three particles (iCEM's sampler, a narrow first spread; ``refine_iterations``
iterations, 0 for none); with ``candidates=key``
both pick among the subgoal's key particles instead, as CEM(Simple) does, with the pick
orders that need only those (every order given must then use key particles only). The better of the two is
replayed whole, as one open-loop rollout, and its cost checked against the stepped one;
if it beats the task's plan in ``OUT/reference_plans.json`` it replaces it
(:func:`experiments.studies.reference_plans.write_reference`).
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

SEQUENCES = {2: [("A", "B"), ("B", "A")], 3: [("M", "A", "B"), ("A", "B", "M"), ("A", "B", "A")],
             4: [("M", "A", "B", "M")]}
"""Pick orders by carry count."""
SPLITS = {2: [(8, 7), (9, 6), (10, 5), (7, 8)], 3: [(7, 4, 4), (8, 4, 3), (6, 5, 4), (9, 3, 3)],
          4: [(6, 3, 3, 3), (5, 4, 3, 3)]}
"""Actions per carry, for T = 15; other horizons scale them (:func:`splits_for`)."""
FIRST_LIFTS = (0.1, 0.2, 0.3)
LATER_LIFTS = (0.05, 0.15)
OVERSHOOTS = (0.0, 0.03)


def splits_for(k: int, horizon: int) -> list[tuple[int, ...]]:
    """The action splits of :data:`SPLITS` for ``k`` carries, rescaled to sum to ``horizon``."""
    out = []
    for s in SPLITS[k]:
        n = np.maximum(1, np.floor(np.array(s) * horizon / 15.0)).astype(int)
        n[0] += horizon - n.sum()
        if n[0] >= 1 and tuple(n) not in out:
            out.append(tuple(int(x) for x in n))
    return out


def plan_grid(horizon: int, orders: list[str] | None = None) -> list[dict]:
    """Every plan of the family: {"roles", "split", "lifts", "overshoot"}; ``orders`` keeps
    only those pick orders (e.g. ``["AB", "BA"]``)."""
    plans = []
    for k, seqs in SEQUENCES.items():
        seqs = [r for r in seqs if orders is None or "".join(r) in orders]
        for roles, split, l0, l1, o in itertools.product(seqs, splits_for(k, horizon), FIRST_LIFTS, LATER_LIFTS,
                                                          OVERSHOOTS):
            plans.append({"roles": roles, "split": split, "lifts": (l0,) + (l1,) * (k - 1), "overshoot": o})
    return plans


def arc(p0: np.ndarray, p1: np.ndarray, n: int, lift: float, overshoot: float) -> np.ndarray:
    """(n, 3) per-action displacements, metres, carrying a particle from ``p0`` to ``p1``
    (``overshoot`` beyond it, horizontally) through a sine arc ``lift`` high."""
    flat = (p1 - p0) * np.array([1.0, 0.0, 1.0])
    dist = np.linalg.norm(flat)
    end = p1 + (overshoot * flat / dist if dist > 1e-9 else 0.0)
    s = np.arange(n + 1) / n
    way = p0 + s[:, None] * (end - p0)
    way[:, 1] += lift * np.sin(np.pi * s)
    return np.diff(way, axis=0)


def role_particles(dim: int) -> dict[str, int]:
    """The moved (left) edge's corners and middle on a dim x dim grid (column 0)."""
    return {"A": 0, "B": (dim - 1) * dim, "M": (dim // 2) * dim}


def task_roles(task) -> dict[str, int]:
    """:func:`role_particles` of the task's cloth grid."""
    return role_particles(int(task.model.grid_shape[1]))


def candidates(task, which: str, seed: int = 0) -> np.ndarray:
    """(K,) the particles the plans pick among: ``roles``, those of A, B and M; ``key``, the
    subgoal's key particles (Alg. 1 with the planner's defaults), as CEM(Simple) has them."""
    roles = task_roles(task)
    if which == "roles":
        return np.array([roles["A"], roles["B"], roles["M"]])
    from kp_warp.simplify import reduce_action_space

    sg = task.subgoals[-1]
    return np.asarray(reduce_action_space(task.rest_q, sg.goal_q, task.faces, seed=seed).key_particles)


def run_grid(sim, task, plans: list[dict], horizon: int, step: float, cand: np.ndarray,
             metric) -> tuple[np.ndarray, np.ndarray]:
    """Step every plan one action at a time; returns ((B, T, 4) normalised actions over the
    candidates ``cand``, which hold every role the plans use, (B,) final costs by
    ``metric``)."""
    from kp_warp.sim.actions import encode_pick
    from kp_warp.tasks.metrics import finite_costs

    roles = task_roles(task)
    slot = {r: int(np.flatnonzero(cand == p)[0]) for r, p in roles.items() if p in cand}
    goal = task.subgoals[-1].goal_q
    b = len(plans)
    q = np.repeat(task.start_q[None].astype(np.float32), b, axis=0)
    qd = np.zeros_like(q)
    actions = np.zeros((b, horizon, 4))
    bounds = [np.cumsum((0,) + p["split"]) for p in plans]
    finite = np.ones(b, bool)
    for t in range(horizon):
        for i, p in enumerate(plans):
            k = int(np.searchsorted(bounds[i], t, side="right") - 1)
            if t == bounds[i][k]:       # a carry starts: plan it from where the particle is now
                part = roles[p["roles"][k]]
                moves = arc(q[i, part].astype(np.float64), goal[part], p["split"][k], p["lifts"][k], p["overshoot"])
                for j, d in enumerate(moves):
                    actions[i, t + j] = np.concatenate([[encode_pick(slot[p["roles"][k]], len(cand))], np.clip(d / step, -1, 1)])
        res = sim.rollout(q, actions[:, t:t + 1], cand, start_qd=qd)
        q, qd, finite = res.final_q, res.final_qd, finite & res.finite
    return actions, finite_costs(metric(q), finite)


OPTIONS = {"task": "cloth_side_fold", "horizon": 15, "preset": "sweep", "refine_iterations": 5, "orders": str,
           "candidates": "roles", "workers": int, "out": Path("docs/reference"),
           "report": Path("docs/results/hand_plans.json")}
"""The command's keys (the module docstring)."""


def main(argv: list[str] | None = None) -> int:
    from ..run import build_task
    from .cells import compose
    from .reference_plans import write_reference
    from kp_warp.io import atomic_write_json
    from kp_warp.planners import CEMConfig, cem_plan
    from kp_warp.sim.actions import decode_actions, over_all_particles
    from kp_warp.tasks.metrics import final_layer_order

    from ..common import parse_options

    args = SimpleNamespace(**parse_options(argv, OPTIONS, __doc__, choices={"candidates": ("roles", "key")}))
    if args.task != "cloth_side_fold":
        print(f"error: task={args.task!r}: the hand-plan family carries the left edge over, which is the "
              "side fold (cloth_side_fold) only", file=sys.stderr)
        return 2
    known = ["".join(r) for seqs in SEQUENCES.values() for r in seqs]
    orders = None if args.orders is None else [o.strip() for o in args.orders.split(",") if o.strip()]
    bad = [o for o in orders or [] if o not in known]
    if bad or orders == []:
        print(f"error: orders={args.orders!r}: unknown pick order {', '.join(bad) or '(none given)'}; "
              f"known: {', '.join(known)}", file=sys.stderr)
        return 2
    if args.horizon < 4:
        print(f"error: horizon={args.horizon}: needs at least 4 actions", file=sys.stderr)
        return 2
    import warp as wp

    wp.config.quiet = True
    from hydra import initialize_config_dir

    from ..common import CONF

    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        cfg = compose([f"task={args.task}", "planner=cem_simple", f"preset={args.preset}",
                       f"task.horizon={args.horizon}"])
    task = build_task(cfg, "cpu")
    size = task.object_size_m
    cand = candidates(task, args.candidates)
    roles = task_roles(task)
    usable = [o for o in (orders or known) if all(roles[r] in cand for r in o)]
    if not usable:
        print(f"error: candidates={args.candidates}: none of the pick orders {', '.join(orders or known)} uses only "
              f"the candidates {cand.tolist()} (roles: {roles})", file=sys.stderr)
        return 2
    orders = usable
    plans = plan_grid(args.horizon, orders)
    metric = task.subgoals[-1].make_metric(task.start_q.astype(np.float64))
    sim = task.simulator(args.workers)
    step = sim.max_delta * sim.action_repeat
    t0 = time.perf_counter()
    try:
        actions, costs = run_grid(sim, task, plans, args.horizon, step, cand, metric)
        grid_s = time.perf_counter() - t0
        order = np.argsort(costs)
        best = int(order[0])
        by_order = {}
        for p, c in zip(plans, costs):
            key = "".join(p["roles"])
            by_order[key] = min(by_order.get(key, np.inf), float(c))
        print("best hand plan by pick order: " + ", ".join(f"{k} {v:.4f} m" for k, v in by_order.items()), flush=True)
        print(f"{len(plans)} hand plans in {grid_s:.0f} s; best {costs[best]:.4f} m ({100 * costs[best] / size:.1f}% "
              f"of the side): {plans[best]}", flush=True)
        t1 = time.perf_counter()
        refined_cost, final = float(costs[best]), actions[best]
        if args.refine_iterations > 0:
            config = CEMConfig(population=100, elites=10, iterations=args.refine_iterations, init_var=0.02,
                               sampler="icem")
            refined = cem_plan(sim, task.start_q, cand, metric, args.horizon, config, seed=0,
                               init_mean=actions[best], init_elites=actions[order[:10]])
            print(f"CEM from it ({config.population} x {config.iterations}): {refined.cost:.4f} m "
                  f"({100 * refined.cost / size:.1f}%) in {time.perf_counter() - t1:.0f} s", flush=True)
            if refined.cost < refined_cost:
                refined_cost, final = float(refined.cost), refined.actions
        cem_s = time.perf_counter() - t1
        picks = decode_actions(final[None], cand, task.model.particle_count)[0][0]
        acts = over_all_particles(final, picks, task.model.particle_count)
        whole = sim.rollout(task.start_q, acts[None], None, record=True)
    finally:
        sim.close()
    cost = float(metric(whole.final_q)[0])
    states = whole.states[0]
    layer = final_layer_order(metric, states[-1])
    print(f"replayed whole: {cost:.4f} m (stepped {refined_cost:.4f} m), layer order {layer}")
    if abs(cost - refined_cost) > 1e-6:
        print(f"error: the plan replayed whole costs {cost:.6f} m, stepped {refined_cost:.6f} m", file=sys.stderr)
        return 1
    report = {"task": args.task, "horizon": args.horizon, "preset": args.preset, "object_size_m": size,
              "orders": orders, "candidates": cand.tolist(),
              "plans": len(plans), "grid_seconds": grid_s, "best_hand_plan": {**plans[best], "cost_m": float(costs[best])},
              "hand_costs_m": {"min": float(costs[order[0]]), "median": float(np.median(costs[np.isfinite(costs)])),
                               "best10": [float(c) for c in costs[order[:10]]]},
              "best_by_pick_order_m": by_order,
              "cem_refined_cost_m": refined_cost, "cem_seconds": cem_s,
              "cem": {"population": 100, "iterations": args.refine_iterations, "init_var": 0.02, "sampler": "icem"},
              "replayed_cost_m": cost, "layer_order": layer, "fraction_of_side": cost / size}
    atomic_write_json(args.report, report)
    index_path = args.out / "reference_plans.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {}
    old = index.get(args.task)
    if args.horizon == 15 and args.candidates == "roles" and (old is None or cost < old["cost_m"]):
        rec = {"results": {"object_size_m": size, "planner": "hand plans + cem_simple", "cem": report["cem"],
                           "population": 100, "iterations": args.refine_iterations,
                           "rollouts": len(plans) + 100 * args.refine_iterations, "actions": acts,
                           "preset": args.preset, "seed": 0},
               "source": f"python -m experiments.studies.hand_plans task={args.task}"}
        rep = {"task": task, "states": states, "actions": acts, "picks": picks,
               "cost": cost, "layer_order": layer}
        index[args.task] = write_reference(args.task, rec, rep, args.out)
        atomic_write_json(index_path, index)
        print(f"{args.task}: new reference plan {cost:.4f} m (was {old['cost_m']:.4f} m)" if old else
              f"{args.task}: reference plan {cost:.4f} m")
    elif old is not None:
        print(f"{args.task}: kept the reference plan {old['cost_m']:.4f} m ({old['source']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
