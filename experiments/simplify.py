"""Alg. 1 on a goal file, or on the six task goals (paper Fig. 4).

    python -m experiments.simplify goal_file=PATH [threshold=...]
    python -m experiments.simplify goal=all          # or goal=side, goal=rope_fold, ...

Writes into the Hydra run directory, per goal: ``key_particles.json`` (or
``<goal>_key_particles.json``) and a PNG with the goal, the simplified model with its key
particles, and the error curve. A malformed goal file is reported and nothing is written.
A goal file with ``goal_points`` (a cloud) in place of ``goal_q`` is fitted first: the JSON
then holds the fit under ``cloud_fit`` (its residual, fold prior and seconds) and
``fitted_goal.npz`` the indexed goal (``rest_q``, ``goal_q``, ``faces``), which
``goal_file=`` takes as it is.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from kp_warp.io import atomic_save_npz, atomic_savefig, atomic_write_json

TASK_GOALS = ("rope_straight", "rope_fold", "diagonal", "side", "reflective", "underneath")


def task_goal(name: str):
    """(rest_q, goal_q, faces or None) of one of the six task goals (index-copy goals)."""
    from kp_warp.geometry import cloth_rest_positions, grid_faces, rope_rest_positions
    from kp_warp.tasks import goals

    if name == "rope_straight":
        return rope_rest_positions(41), goals.rope_straight_goal(41), None
    if name == "rope_fold":
        return rope_rest_positions(41), goals.rope_fold_goal(41), None
    if name in goals.CLOTH_GOALS:
        dim = goals.CLOTH_DIMS[name]
        return cloth_rest_positions(dim, dim), goals.CLOTH_GOALS[name](dim).goal_q, grid_faces(dim, dim)
    raise ValueError(f"unknown goal {name!r}; expected one of {TASK_GOALS} or 'all'")


def plot_reduction(path: Path, goal_q: np.ndarray, faces, res, title: str, y_scale: float = 4.0) -> None:
    """Fig. 2-4 style figure: goal, simplified model + key particles, error curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 4))
    keys = res.key_particles
    if res.kind == "rope":
        ax0, ax1 = fig.add_subplot(1, 3, 1), fig.add_subplot(1, 3, 2)
        ax0.plot(goal_q[:, 0], goal_q[:, 2], "o-", color="goldenrod", ms=3)
        ax0.set_title("goal")
        ax1.plot(goal_q[:, 0], goal_q[:, 2], "-", color="goldenrod", alpha=0.5, label="goal")
        ax1.plot(res.simplified_q[:, 0], res.simplified_q[:, 2], "o-", color="tab:blue", label=f"N_S = {res.n_elements}")
        ax1.plot(goal_q[keys, 0], goal_q[keys, 2], "^", color="navy", ms=10, label="key particles")
        for k in keys:
            ax1.annotate(str(k), goal_q[k, [0, 2]], textcoords="offset points", xytext=(4, 4))
        for ax in (ax0, ax1):
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("z (m)")
        ax1.legend(fontsize=7)
        ax1.set_title("simplified model, key particles")
        ylab = "Eq. 3 error (m)"
    else:
        scale = np.array([1.0, y_scale, 1.0])
        g = goal_q * scale
        ax0 = fig.add_subplot(1, 3, 1, projection="3d")
        ax0.plot_trisurf(g[:, 0], g[:, 2], g[:, 1], triangles=faces, color="goldenrod", alpha=0.6, linewidth=0)
        ax0.set_title(f"goal (y x{y_scale:g})")
        ax1 = fig.add_subplot(1, 3, 2, projection="3d")
        s = res.simplified_q * scale
        ax1.plot_trisurf(s[:, 0], s[:, 2], s[:, 1], triangles=res.simplified_faces, color="tab:blue", alpha=0.35,
                         edgecolor="navy", linewidth=0.8)
        ax1.scatter(g[keys, 0], g[keys, 2], g[keys, 1], marker="^", color="navy", s=60, depthshade=False)
        ax1.set_title(f"{res.n_elements} triangles, {len(keys)} key particles")
        for ax in (ax0, ax1):
            ax.set_xlabel("x")
            ax.set_ylabel("z")
            ax.set_zlabel("y")
            lim = np.ptp(g[:, [0, 2]]) / 2
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_zlim(0, lim)
            ax.view_init(elev=25, azim=-60)
        ylab = "Hausdorff error (% of size)"
    ax2 = fig.add_subplot(1, 3, 3)
    err = np.asarray(res.error_history)
    if res.kind == "cloth":
        err = 100 * err / res.size
        thr = 100 * res.threshold / res.size
    else:
        thr = res.threshold
    ax2.plot(res.element_counts, err, "o-")
    ax2.axhline(thr, ls="--", color="gray", label="threshold")
    ax2.axvline(res.n_elements, ls=":", color="navy", label="chosen")
    ax2.set_xlabel("N_S (corners)" if res.kind == "rope" else "N_S (triangles)")
    ax2.set_ylabel(ylab)
    ax2.legend(fontsize=7)
    ax2.set_title("error history")
    fig.suptitle(f"{title}: {res.seconds * 1e3:.1f} ms")
    fig.tight_layout()
    atomic_savefig(path, fig, dpi=110)
    plt.close(fig)


def run_one(out: Path, stem: str, rest_q, goal_q, faces, cfg: DictConfig, cloud_fit=None) -> dict:
    from kp_warp.simplify import reduce_action_space

    res = reduce_action_space(
        rest_q, goal_q, faces,
        threshold=cfg.threshold, max_elements=int(cfg.max_elements), stop_on_flat=bool(cfg.stop_on_flat),
        geodesic_min_dist=float(cfg.geodesic_min_dist), seed=int(cfg.seed), n_samples=cfg.n_samples,
        one_sided=bool(cfg.one_sided), simplifier=str(cfg.simplifier),
    )
    data = res.to_json()
    if cloud_fit is not None:
        data["cloud_fit"] = cloud_fit.to_json()
        atomic_save_npz(out / f"{stem}fitted_goal.npz", rest_q=rest_q, goal_q=goal_q, faces=faces)
        print(f"{stem or 'goal '}: fitted the cloud in {cloud_fit.seconds:.2f} s, residual "
              f"{cloud_fit.residual * 1e3:.2f} mm (mean cloud-to-fit distance)")
    atomic_write_json(out / f"{stem}key_particles.json", data)
    plot_reduction(out / f"{stem}simplified.png", goal_q, faces, res, stem.rstrip("_") or "goal", float(cfg.y_scale))
    print(f"{stem or 'goal '}: N_S={res.n_elements} key_particles={data['key_particles']} "
          f"errors={[round(e, 5) for e in data['error_history']]} {res.seconds * 1e3:.1f} ms")
    return data


@hydra.main(config_path="../conf", config_name="simplify", version_base=None)
def main(cfg: DictConfig) -> None:
    from kp_warp.simplify import load_goal_file

    # Validate everything before anything is written.
    if (cfg.goal_file is None) == (cfg.goal is None):
        sys.exit("error: give exactly one of goal_file=PATH or goal=<name|all>")
    jobs = []
    try:
        if cfg.goal_file is not None:
            spec = load_goal_file(cfg.goal_file)
            jobs.append(("", spec.rest_q, spec.goal_q, spec.faces, spec.cloud_fit))
        else:
            names = TASK_GOALS if cfg.goal == "all" else (str(cfg.goal),)
            for name in names:
                jobs.append((f"{name}_", *task_goal(name), None))
    except ValueError as exc:
        sys.exit(f"error: {exc}")
    out = Path(HydraConfig.get().runtime.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    for stem, rest_q, goal_q, faces, cloud_fit in jobs:
        run_one(out, stem, rest_q, goal_q, faces, cfg, cloud_fit)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
