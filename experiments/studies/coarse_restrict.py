"""Can the coarse planning cloth hold an executed state (why MPC on a coarse cloth misses)?

    python -m experiments.studies.coarse_restrict run_dir=RUN_DIR [coarse_dim=15] [states=0,5,10,15]

Reads ``RUN_DIR/plan.npz`` and ``RUN_DIR/config.yaml`` of a cloth run of
``experiments.run`` (its task is rebuilt as the run built it, overrides included), restricts the executed states after the
given numbers of actions to the M x M cloth that ``planner.model=coarse`` plans on
(:class:`kp_warp.planners.coarse.CoarseMap`, as an MPC replan starts), and simulates one idle
action (nothing held) from rest on both cloths. It prints, per state, how far the particles
move (mean and max, mm) on the task's cloth and on the coarse one. A model a replan can trust
moves about as little as the cloth it stands for; where the coarse cloth moves far more, its
replans start from a state it cannot hold.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def idle_motion(run_dir: Path, coarse_dim: int, states: list[int]) -> list[dict]:
    """Per state index k: {"state", "fine_mean_mm", "fine_max_mm", "coarse_mean_mm",
    "coarse_max_mm"}, the displacement over one idle action from rest."""
    from omegaconf import OmegaConf

    from ..run import build_task
    from kp_warp.pipeline import make_coarse_task
    from kp_warp.planners.coarse import CoarseMap
    from kp_warp.sim.actions import encode_pick

    plan = np.load(run_dir / "plan.npz")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    if cfg.task.kind != "cloth":
        raise ValueError(f"{run_dir}: a cloth run is needed, got kind {cfg.task.kind!r}")
    task = build_task(cfg, "cpu")
    coarse = make_coarse_task(task, coarse_dim)   # as experiments.run builds the coarse planning task
    cmap = CoarseMap.between(task.rest_q, coarse.rest_q, task.faces)
    fine_sim, coarse_sim = task.simulator(1), coarse.simulator(1)
    idle = np.zeros((1, 1, 4))
    idle[..., 0] = encode_pick(np.array([1]), 1)   # slot 1 of 1 candidate: nothing held
    out = []
    try:
        for k in states:
            if not 0 <= k < len(plan["states"]):
                raise ValueError(f"state {k} is not among the run's 0..{len(plan['states']) - 1}")
            q = plan["states"][k].astype(np.float64)
            cq = cmap.restrict(q)
            f = np.linalg.norm(fine_sim.rollout(q, idle, np.array([0])).final_q[0] - q, axis=1) * 1e3
            c = np.linalg.norm(coarse_sim.rollout(cq, idle, np.array([0])).final_q[0] - cq, axis=1) * 1e3
            out.append({"state": k, "fine_mean_mm": float(f.mean()), "fine_max_mm": float(f.max()),
                        "coarse_mean_mm": float(c.mean()), "coarse_max_mm": float(c.max())})
    finally:
        fine_sim.close()
        coarse_sim.close()
    return out


def main(argv: list[str] | None = None) -> int:
    from ..common import parse_options

    opts = parse_options(argv, {"run_dir": Path, "coarse_dim": 15, "states": [0, 5, 10, 15]}, __doc__,
                         required=("run_dir",))
    try:
        rows = idle_motion(opts["run_dir"], opts["coarse_dim"], opts["states"])
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print("| after actions | task's cloth: mean / max (mm) | coarse cloth from the restricted state: mean / max (mm) |")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['state']} | {r['fine_mean_mm']:.1f} / {r['fine_max_mm']:.1f} | "
              f"{r['coarse_mean_mm']:.1f} / {r['coarse_max_mm']:.1f} |")
    print(json.dumps({"study": "coarse_restrict", "run_dir": str(opts["run_dir"]), "coarse_dim": opts["coarse_dim"],
                      "rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
