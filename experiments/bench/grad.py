"""CEM(Simple) against gradient-refined CEM (``cem_grad``) at equal settings.

    python -m experiments.bench.grad [seeds=3|0,2] [tasks=rope_fold,cloth_side_fold] [dim=40]
        [cloth_population=64] [cloth_elites=8] [cloth_iterations=15] [refine_elites=4]
        [refine_steps=5] [lr=0.05] [workers=null]

For each task and seed both planners run with the same population and iterations (the
rope 200 x 30; cloth: ``dim`` x ``dim`` (the sweep and small presets' 40) at the paper's
size, ``cloth_population`` x ``cloth_iterations``; ``refine_*`` and ``lr``: cem_grad's refinement). Reported per task:
- the rollouts ``cem_grad`` needed to reach ``cem_simple``'s final cost (each gradient
  step counted as 3 rollouts: its taped forward pass plus the backward pass counted as
  2; re-scoring refined samples counted as 1), as a fraction of ``cem_simple``'s budget;
- the wall time of each planner, backward passes included;
- what the tape's missing self-collision costs (:func:`tape_gap`): the tape's error on
  the elites the full simulator scored, and the gain the tape saw against the gain left
  once the refined samples are re-scored with self-collision on.
Ends with one line of JSON.
"""

from __future__ import annotations

import json
import time
from types import SimpleNamespace

import numpy as np


def run(task_name: str, planner: str, seed: int, dim: int, budget: dict, refine: dict, workers):
    from kp_warp.pipeline import PlannerSpec, run_pipeline
    from kp_warp.planners import CEMConfig
    from kp_warp.tasks import make_task

    task = make_task(task_name, dim=dim)
    cem = CEMConfig(population=budget["population"], elites=budget["elites"], iterations=budget["iterations"])
    spec = PlannerSpec(planner, "key", cem, refine=refine if planner == "cem_grad" else None)
    t0 = time.perf_counter()
    res = run_pipeline(task, spec, seed=seed, workers=workers)
    wall = time.perf_counter() - t0
    plan = res.subgoals[-1].plan
    out = {"cost_history": plan.cost_history, "rollout_history": plan.extra["rollout_history"],
           "final_cost": res.final_cost, "plan_cost": plan.cost, "wall_s": wall, "rollouts": plan.rollouts}
    out.update(tape_gap(plan.extra.get("refine_history", [])))
    return out


def tape_gap(history: list[dict]) -> dict:
    """What keeping self-collision off on the tape costs, over every refinement of a run:

    - ``tape_gap_m``: mean |tape loss - full cost| of the same elites (the simpler model's
      error on actions the full model scored);
    - ``tape_gain_m``: mean improvement the tape saw over the Adam steps (first - last loss);
    - ``full_gain_m``: mean improvement of the same samples once re-scored by the full
      simulator (cost before - after refinement), finite samples only.
    """
    if not history:
        return {}
    before = np.concatenate([h["full_cost_before"] for h in history])
    tape0 = np.concatenate([h["tape_loss_before"] for h in history])
    tape1 = np.concatenate([h["tape_loss_last_step"] for h in history])
    after = np.concatenate([h["full_cost_after"] for h in history])
    ok = np.isfinite(before) & np.isfinite(tape0) & np.isfinite(tape1) & np.isfinite(after)
    if not ok.any():
        return {"tape_gap_m": None, "tape_gain_m": None, "full_gain_m": None, "refined_samples": int(len(before))}
    return {"tape_gap_m": float(np.mean(np.abs(tape0[ok] - before[ok]))),
            "tape_gain_m": float(np.mean(tape0[ok] - tape1[ok])),
            "full_gain_m": float(np.mean(before[ok] - after[ok])),
            "refined_samples": int(len(before))}


def _m(x) -> str:
    return "n/a" if x is None else f"{x:.4f} m"


def rollouts_to_reach(history, rollouts, target):
    """First cumulative rollout count at which the best cost is <= target (None if never)."""
    for c, r in zip(history, rollouts):
        if c <= target + 1e-12:
            return int(r)
    return None


OPTIONS = {"seeds": "3", "tasks": "rope_fold,cloth_side_fold", "dim": 40, "cloth_population": 64, "cloth_elites": 8,
           "cloth_iterations": 15, "refine_elites": 4, "refine_steps": 5, "lr": 0.05, "workers": int}
"""The command's keys (the module docstring)."""


def main(argv=None) -> dict:
    from ..common import TASKS, names, parse_options, seed_list

    args = SimpleNamespace(**parse_options(argv, OPTIONS, __doc__))
    try:
        tasks, seeds = names(args.tasks, TASKS, "tasks"), seed_list(args.seeds)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    import warp as wp

    wp.config.quiet = True
    budgets = {"rope": dict(population=200, elites=20, iterations=30),
               "cloth": dict(population=args.cloth_population, elites=args.cloth_elites,
                             iterations=args.cloth_iterations)}
    refine = dict(elites=args.refine_elites, steps=args.refine_steps, lr=args.lr)
    out = {"refine": refine, "dim": args.dim, "budgets": budgets, "tasks": {}}
    print(f"{'task':18s} {'seed':>4s} {'simple cost':>12s} {'grad cost':>10s} {'grad rollouts to reach':>23s} "
          f"{'budget':>7s} {'simple s':>9s} {'grad s':>8s}")
    for name in tasks:
        budget = budgets[name.split("_")[0]]
        rows = []
        for seed in seeds:
            s = run(name, "cem_simple", seed, args.dim, budget, refine, args.workers)
            g = run(name, "cem_grad", seed, args.dim, budget, refine, args.workers)
            target = s["plan_cost"]
            reach = rollouts_to_reach(g["cost_history"], g["rollout_history"], target)
            budget_r = s["rollout_history"][-1]
            rows.append({"seed": seed, "simple_cost": s["plan_cost"], "grad_cost": g["plan_cost"],
                         "simple_final_cost": s["final_cost"], "grad_final_cost": g["final_cost"],
                         "grad_rollouts_to_reach": reach, "simple_rollouts": budget_r,
                         "grad_rollouts_total": g["rollouts"], "simple_wall_s": s["wall_s"], "grad_wall_s": g["wall_s"],
                         **{k: g.get(k) for k in ("tape_gap_m", "tape_gain_m", "full_gain_m", "refined_samples")}})
            print(f"{name:18s} {seed:4d} {s['plan_cost']:12.4f} {g['plan_cost']:10.4f} "
                  f"{str(reach):>23s} {budget_r:7d} {s['wall_s']:9.1f} {g['wall_s']:8.1f}  "
                  f"tape gap {_m(g.get('tape_gap_m'))}, gain on tape {_m(g.get('tape_gain_m'))}, "
                  f"re-scored {_m(g.get('full_gain_m'))}", flush=True)
        reached = [r["grad_rollouts_to_reach"] / r["simple_rollouts"] for r in rows
                   if r["grad_rollouts_to_reach"] is not None]
        out["tasks"][name] = {
            "rows": rows,
            "seeds_reached": len(reached),
            "mean_fraction_of_budget_to_reach": float(np.mean(reached)) if reached else None,
            "max_fraction_of_budget_to_reach": float(np.max(reached)) if reached else None,
            "mean_simple_wall_s": float(np.mean([r["simple_wall_s"] for r in rows])),
            "mean_grad_wall_s": float(np.mean([r["grad_wall_s"] for r in rows])),
        }
        t = out["tasks"][name]
        print(f"  -> {name}: cem_grad reached cem_simple's cost in {t['seeds_reached']}/{len(seeds)} seeds, "
              f"mean {t['mean_fraction_of_budget_to_reach']} of the budget; wall {t['mean_simple_wall_s']:.1f} s "
              f"vs {t['mean_grad_wall_s']:.1f} s")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
