"""IK throughput on the waypoints of synthetic cloth folds, in waypoints per second.

    python -m experiments.bench.ik [repeats=3] [device=cpu] [chunks=32,128,512] [threads=1,2]
        [step_m=0.005]

Each measurement solves every densified waypoint of a fold (chunked, each chunk seeded
from the last solution; the IK stage of ``plan_to_trajectory``) and checks the result;
``step_m`` is the Cartesian waypoint spacing.
Prints a table, then one JSON line with all rows.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .timing import emit, timed


def _waypoints(fold: str, step_m: float):
    from kp_warp.robot import Q_READY, load_panda_chain
    from kp_warp.robot.ik import forward_kinematics
    from kp_warp.robot.synthetic import synthetic_cloth_plan
    from kp_warp.robot.waypoints import (GraspParams, SimToRobot, TablePose, densify,
                                         plan_to_waypoints)

    plan = synthetic_cloth_plan(fold)
    table = TablePose()
    frame = SimToRobot(table.resolve_scale(plan.rest_q), table.rotation(),
                       np.asarray(table.centre_m, np.float64))
    home, _ = forward_kinematics(load_panda_chain(), Q_READY[None])
    return densify(plan_to_waypoints(plan, frame, GraspParams(), home[0]), step_m)


def main(argv=None) -> None:
    from ..common import parse_options

    args = SimpleNamespace(**parse_options(argv, {"repeats": 3, "device": "cpu", "chunks": [32, 128, 512],
                                                  "threads": [1, 2], "step_m": 0.005}, __doc__))

    import torch

    from kp_warp.robot import Q_READY, load_panda_chain
    from kp_warp.robot.ik import IKParams, solve_sequence

    chain = load_panda_chain(device=args.device)
    rows = []
    print(f"{'fold':>9} {'W':>5} {'chunk':>6} {'thr':>4} {'best s':>8} {'wp/s':>9} "
          f"{'max err mm':>10}")
    for fold in ("diagonal", "side"):
        wp = _waypoints(fold, args.step_m)
        for chunk in args.chunks:
            for threads in args.threads:
                params = IKParams(chunk_size=chunk, device=args.device, torch_threads=threads)
                solved = []
                _, times = timed(lambda: solved.append(solve_sequence(chain, wp.pos, wp.rot, Q_READY, Q_READY,
                                                                      params)),
                                 args.repeats, torch.cuda.synchronize if args.device.startswith("cuda") else None)
                best = min(times)
                pe = solved[-1][1]
                row = {"fold": fold, "waypoints": len(wp), "chunk_size": chunk,
                       "torch_threads": threads, "best_s": best,
                       "waypoints_per_s": len(wp) / best, "max_pos_error_m": float(pe.max())}
                rows.append(row)
                print(f"{fold:>9} {len(wp):>5} {chunk:>6} {threads:>4} {best:>8.3f} "
                      f"{row['waypoints_per_s']:>9.0f} {pe.max() * 1e3:>10.4f}")
    default = [r for r in rows if r["chunk_size"] == IKParams().chunk_size
               and r["torch_threads"] == IKParams().torch_threads]
    emit({
        "bench": "ik", "device": args.device, "torch": torch.__version__,
        "default_waypoints_per_s": (min(r["waypoints_per_s"] for r in default)
                                    if default else None),
        "rows": rows,
    })


if __name__ == "__main__":
    main()
