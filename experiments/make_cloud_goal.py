"""An example goal cloud: what a depth camera straight above the table sees of a settled
fold, written as a goal file with ``goal_points`` in place of ``goal_q``.

    python -m experiments.make_cloud_goal [task=side|diagonal] [dim=40] [points=2000]
                                          [noise=0.002] [seed=0] [out=cloud_goal.npz]

``dim``: particles a side, at the paper's cloth size; ``noise``: Gaussian, metres.

The file holds ``rest_q`` (N, 3) and ``faces`` (F, 3) of the task's cloth, ``goal_points``
(M, 3): the top surface of its settled goal (``kp_warp.tasks.make_task``), sampled on a
2 mm depth image plus Gaussian noise (``kp_warp.simplify.cloud.top_view_cloud``), and, for
checking a fit only, ``true_goal_q`` (N, 3), the indexed goal the cloud was made from.
``experiments.simplify goal_file=...`` and ``experiments.run task=custom goal_file=...`` take
the file; they read ``goal_points`` and never ``true_goal_q``.
"""

from __future__ import annotations


def make_cloud_goal(task: str = "side", dim: int = 40, points: int = 2000, noise: float = 0.002,
                    seed: int = 0) -> dict:
    """The example goal file's arrays (see the module docstring)."""
    from kp_warp.simplify.cloud import top_view_cloud
    from kp_warp.tasks import make_task

    t = make_task(f"cloth_{task}_fold", dim=dim)
    goal = t.subgoals[-1].goal_q
    return {"rest_q": t.rest_q, "faces": t.faces,
            "goal_points": top_view_cloud(goal, t.faces, points, noise, seed), "true_goal_q": goal}


OPTIONS = {"task": "side", "dim": 40, "points": 2000, "noise": 0.002, "seed": 0, "out": "cloud_goal.npz"}


def main(argv=None) -> None:
    from .common import parse_options
    from kp_warp.io import atomic_save_npz

    a = parse_options(argv, OPTIONS, __doc__, choices={"task": ("side", "diagonal")})
    arrays = make_cloud_goal(a["task"], a["dim"], a["points"], a["noise"], a["seed"])
    atomic_save_npz(a["out"], **arrays)
    print(f"wrote {a['out']}: {len(arrays['goal_points'])} points of the settled {a['task']} fold "
          f"({a['dim']} x {a['dim']}), noise {a['noise'] * 1e3:g} mm")


if __name__ == "__main__":
    main()
