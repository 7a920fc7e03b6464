"""The best plan found for each task, by any run: ``python -m experiments.studies.reference_plans dirs=DIR[,DIR ...]``.

    python -m experiments.studies.reference_plans dirs=sweeps/sampler,outputs [out=docs/reference] [preset=sweep]

``preset``: only runs of this preset (``any`` for all).

It reads every finished run under the directories (``results.json`` of an
``experiments.run`` directory with its ``.hydra``/``config.yaml``, or a study cell
``cells/NAME.json`` with its overrides), keeps per task the lowest final cost among the
runs of one preset that recorded their executed actions, and **replays** that plan on the
task rebuilt from the run's own config: one rollout of all its actions, picks re-encoded
over every particle (:func:`kp_warp.sim.actions.over_all_particles`). The replayed cost
must equal the recorded one (to 1e-6 m), or the plan is refused.

For each task it writes ``OUT/<task>.npz`` (actions, pick_particles, states, cost),
``OUT/<task>.png`` (start, goal and final, from above and from the side) and one line in
``OUT/reference_plans.json``: the cost, its share of the object's size, the layer order of
the folded particles, the planner, sampler and budget that found it, and the source run.
RESULTS.md shows it as the task's reachable bound: what a 15-action plan with one picker
has been seen to reach, not what is reachable at best.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np


def find_records(dirs: list[Path]) -> list[dict]:
    """Every finished run under ``dirs`` that recorded its executed actions, as
    {"results", "overrides" | "config_path", "source"}."""
    out = []
    for d in dirs:
        for path in sorted(Path(d).rglob("*.json")):
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if path.name == "results.json" and "actions" in data:
                cfg = path.parent / ".hydra" / "config.yaml"
                cfg = cfg if cfg.exists() else path.parent / "config.yaml"
                if cfg.exists():
                    out.append({"results": data, "config_path": cfg, "source": str(path)})
            elif path.parent.name == "cells" and "actions" in data.get("results", {}):
                out.append({"results": data["results"], "overrides": data["overrides"], "source": str(path)})
    return out


def _config(record: dict):
    from omegaconf import OmegaConf

    from ..common import CONF
    from .cells import compose

    if "config_path" in record:
        return OmegaConf.load(record["config_path"])
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(record["overrides"])


def replay(record: dict, tol: float = 1e-6) -> dict:
    """Rebuild the run's task from its config, roll its executed actions out in one go,
    and score the last subgoal as the pipeline did.

    Raises:
        ValueError: the replayed cost differs from the recorded one by more than ``tol``
            metres.
    """
    from ..run import build_task, read_custom_goal
    from kp_warp.sim.actions import over_all_particles
    from kp_warp.tasks.metrics import final_layer_order

    cfg = _config(record)
    r = record["results"]
    task = build_task(cfg, "cpu", read_custom_goal(cfg))
    acts = over_all_particles(np.asarray(r["actions"]), np.asarray(r["pick_particles"]), task.model.particle_count)
    sim = task.simulator(1)
    try:
        ex = sim.rollout(task.start_q, acts[None], None, record=True)
    finally:
        sim.close()
    states = ex.states[0]
    steps = np.cumsum([0] + [s["executed_actions"] for s in r["subgoals"]])
    metric = task.subgoals[-1].make_metric(states[steps[-2]].astype(np.float64))
    cost = float(metric(states[-1:])[0])
    if abs(cost - r["final_cost"]) > tol:
        raise ValueError(f"{record['source']}: replayed cost {cost:.6f} m differs from the recorded "
                         f"{r['final_cost']:.6f} m")
    order = final_layer_order(metric, states[-1])
    return {"task": task, "states": states, "actions": acts, "picks": np.asarray(r["pick_particles"]),
            "cost": cost, "layer_order": order}


def best_per_task(records: list[dict], preset: str | None) -> dict[str, dict]:
    best: dict[str, dict] = {}
    for rec in records:
        r = rec["results"]
        if preset is not None and r.get("preset") != preset:
            continue
        if r["task"] not in best or r["final_cost"] < best[r["task"]]["results"]["final_cost"]:
            best[r["task"]] = rec
    return best


def write_reference(name: str, rec: dict, rep: dict, out: Path) -> dict:
    from kp_warp import viz
    from kp_warp.io import atomic_save_npz

    task, r = rep["task"], rec["results"]
    atomic_save_npz(out / f"{name}.npz", actions=rep["actions"], pick_particles=rep["picks"],
                    states=rep["states"].astype(np.float32), cost=np.float64(rep["cost"]),
                    goal_q=task.subgoals[-1].goal_q.astype(np.float32))
    viz.plot_snapshots(task.start_q, task.subgoals[-1].goal_q, rep["states"][-1], task.kind, out / f"{name}.png",
                       title=f"{name}: reference plan, cost {rep['cost']:.4f} m "
                             f"({100 * rep['cost'] / r['object_size_m']:.1f}% of the side)")
    cem = r.get("cem") or {}
    return {"task": name, "cost_m": rep["cost"], "fraction_of_side": rep["cost"] / r["object_size_m"],
            "layer_order": rep["layer_order"], "planner": r["planner"], "sampler": cem.get("sampler"),
            "population": r["population"], "iterations": r["iterations"], "rollouts": r["rollouts"],
            "horizon": len(r["actions"]), "preset": r.get("preset"), "chain": r.get("chain") or "paper",
            "seed": r["seed"], "source": rec["source"]}


def main(argv: list[str] | None = None) -> int:
    from kp_warp.io import atomic_write_json

    from ..common import parse_options

    a = parse_options(argv, {"dirs": [], "out": Path("docs/reference"), "preset": "sweep"}, __doc__)
    args = SimpleNamespace(**{**a, "dirs": [Path(d) for d in a["dirs"]]})
    if not args.dirs:
        print("error: dirs=DIR[,DIR ...] is needed", file=sys.stderr)
        return 2
    missing = [d for d in args.dirs if not d.is_dir()]
    if missing:
        print(f"error: not a directory: {', '.join(map(str, missing))}", file=sys.stderr)
        return 2
    best = best_per_task(find_records(args.dirs), None if args.preset == "any" else args.preset)
    if not best:
        print("error: no finished run with recorded actions under those directories", file=sys.stderr)
        return 1
    index_path = args.out / "reference_plans.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {}
    for name, rec in sorted(best.items()):
        old = index.get(name)
        if old is not None and old["cost_m"] <= rec["results"]["final_cost"]:
            print(f"{name}: kept {old['cost_m']:.4f} m ({old['source']})")
            continue
        index[name] = write_reference(name, rec, replay(rec), args.out)
        print(f"{name}: {index[name]['cost_m']:.4f} m ({100 * index[name]['fraction_of_side']:.1f}% of the side), "
              f"layer order {index[name]['layer_order']}, from {rec['source']}")
    atomic_write_json(index_path, index)
    return 0


if __name__ == "__main__":
    sys.exit(main())
