"""Figures of a run: cost curves, start / goal / final snapshots, and a GIF of the plan.

matplotlib is imported inside each function (Agg backend), so the library imports fast.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from kp_warp.io import atomic_savefig, atomic_write_bytes


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_top(ax, q: np.ndarray, kind: str, title: str, key: np.ndarray | None = None, lim=None):
    """Top view (x right, z down the page) coloured by height y."""
    if kind == "rope":
        ax.plot(q[:, 0], q[:, 2], "-", color="0.6", lw=1, zorder=1)
    sc = ax.scatter(q[:, 0], q[:, 2], c=q[:, 1], s=12 if kind == "rope" else 2, cmap="viridis",
                    vmin=0.0, vmax=max(0.03, float(np.nanmax(q[:, 1]))), zorder=2)
    if key is not None and len(key):
        ax.scatter(q[key, 0], q[key, 2], marker="^", s=60, facecolor="tab:blue", edgecolor="k", zorder=3,
                   label="key particles")
    ax.set_title(title)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    if lim is not None:
        ax.set_xlim(*lim[0])
        ax.set_ylim(*lim[1])
    return sc


def view_limits(*qs):
    q = np.concatenate([np.asarray(x).reshape(-1, 3) for x in qs])
    q = q[np.all(np.isfinite(q), axis=1)]
    lo, hi = q.min(0), q.max(0)
    pad = 0.05 * max(hi[0] - lo[0], hi[2] - lo[2]) + 0.01
    return ((lo[0] - pad, hi[0] + pad), (lo[2] - pad, hi[2] + pad))


def plot_cost_curves(histories: dict, path: Path, title: str) -> None:
    """Best cost per CEM iteration, one line per subgoal (metres)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, h in histories.items():
        h = np.asarray(h, dtype=float)
        if len(h) == 1:
            ax.axhline(h[0], ls="--", label=f"{name} (scripted)")
        else:
            ax.plot(np.arange(1, len(h) + 1), h, marker="o", ms=3, label=name)
    ax.set_xlabel("CEM iteration")
    ax.set_ylabel("best cost (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic_savefig(path, fig, dpi=120)
    plt.close(fig)


def draw_side(ax, q: np.ndarray, kind: str, title: str = "", xlim=None, top: float | None = None):
    """Side view (x right, height y up), the height stretched: a flap folded through the
    layer below, which looks right from above, shows here as particles under it."""
    q = np.asarray(q)
    ax.scatter(q[:, 0], q[:, 1] * 1000.0, s=8 if kind == "rope" else 1, c=q[:, 2], cmap="coolwarm", zorder=2)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("height y (mm)")
    if title:
        ax.set_title(title)
    if xlim is not None:
        ax.set_xlim(*xlim)
    ax.set_ylim(-2.0, 1000.0 * (top if top is not None else max(0.03, float(np.nanmax(q[:, 1])))) + 5.0)


def plot_snapshots(start: np.ndarray, goal: np.ndarray, final: np.ndarray, kind: str, path: Path,
                   key: np.ndarray | None = None, title: str = "") -> None:
    """Start, goal (with key particles) and final configurations: top views coloured by
    height, and under each a side view (height in mm, colour the depth z)."""
    plt = _plt()
    lim = view_limits(start, goal, final)
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.2), layout="constrained", height_ratios=[3, 1.3])
    draw_top(axes[0, 0], start, kind, "start", lim=lim)
    draw_top(axes[0, 1], goal, kind, "goal", key=key, lim=lim)
    sc = draw_top(axes[0, 2], final, kind, "final", lim=lim)
    top = max(0.03, float(np.nanmax(np.concatenate([start[:, 1], goal[:, 1], final[:, 1]]))))
    for ax, q, name in zip(axes[1], (start, goal, final), ("start", "goal", "final")):
        draw_side(ax, q, kind, f"{name}, from the side", xlim=lim[0], top=top)
    fig.colorbar(sc, ax=axes[0], label="height y (m)", shrink=0.9)
    if title:
        fig.suptitle(title)
    atomic_savefig(path, fig, dpi=110)
    plt.close(fig)


def write_gif(states: np.ndarray, kind: str, path: Path, goal: np.ndarray | None = None,
              picks: np.ndarray | None = None, fps: int = 6) -> None:
    """Animate the executed plan: one frame per action boundary (states (T+1, N, 3))."""
    import imageio.v2 as imageio

    plt = _plt()
    lim = view_limits(states, goal if goal is not None else states[0])
    frames = []
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    for t, q in enumerate(states):
        ax.clear()
        if goal is not None:
            ax.scatter(goal[:, 0], goal[:, 2], s=3 if kind == "rope" else 1, color="0.85", zorder=0)
        held = None
        if picks is not None and t < len(picks) and picks[t] >= 0:
            held = np.array([picks[t]])
        draw_top(ax, q, kind, f"action {t}/{len(states) - 1}", key=held, lim=lim)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    buf = io.BytesIO()
    imageio.mimsave(buf, frames, format="GIF", duration=1.0 / fps, loop=0)
    atomic_write_bytes(path, buf.getvalue())
