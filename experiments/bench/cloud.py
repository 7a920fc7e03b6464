"""Goals from top-view clouds of the settled side and diagonal folds: the fit's error
against the true indexed goal, its residual, the key particles against the true goal's,
and the time of fit + Alg. 1; ends with one line of JSON.

    python -m experiments.bench.cloud [dim=40] [seeds=3|0,2] [points=1000,2000,3000] [noise=0.002]
    python -m experiments.bench.cloud generator=camera [dim=40] [seeds=1]

``generator=camera`` fits the clouds of :func:`kp_warp.simplify.cloud.camera_cloud`, a
generator unlike the fit's own renderer, in the cases of :data:`CAMERA_CASES` (columns,
point counts and noise, outliers, a hole, a tilted camera), seed by seed; its JSON holds
``{fold}_{case}_err_mean_mm``, the mean over seeds.

Per cloud: ``err_mean_mm`` / ``err_max_mm`` = mean / max over particles of |fit_i - goal_i|;
``residual_mm`` = mean distance from a cloud point to the fit's visible surface (the fit
knows only this); ``keys_true`` / ``keys_fit`` = Alg. 1's key particles on the true and the
fitted goal; ``key_rows_cols`` = for each true key, the rows-or-columns apart of the nearest
fitted key (and ``extra_rows_cols`` the other way round); ``fit_s`` + ``simplify_s``.
"""

from __future__ import annotations

import time

import numpy as np

from .timing import emit

CAMERA_CASES = {
    "columns_5mm": {"column": 0.005, "n_points": 2000, "noise": 0.002},
    "columns_3mm_1000_points": {"column": 0.003, "n_points": 1000, "noise": 0.001},
    "columns_4mm_5000_points": {"column": 0.004, "n_points": 5000, "noise": 0.003},
    "outliers_5pct": {"outliers": 0.05},
    "hole_6cm": {"hole": 0.03},
    "tilt_3deg": {"tilt_deg": 3.0},
    "tilt_5deg": {"tilt_deg": 5.0},
}
"""``camera_cloud`` keywords per case (the others at its defaults: 2000 points, 2 mm noise,
4 mm columns)."""


def cloud_report(dim: int, seeds: list[int], points: list[int], noise: float, generator: str = "top_view") -> list[dict]:
    from kp_warp.simplify import reduce_action_space
    from kp_warp.simplify.cloud import camera_cloud, fit_cloud, key_particle_offsets, top_view_cloud
    from kp_warp.tasks import make_task

    if generator == "camera":
        clouds = [(case, seed, lambda g, f, kw=kw, seed=seed: camera_cloud(g, f, seed=seed, **kw))
                  for case, kw in CAMERA_CASES.items() for seed in seeds]
    else:
        clouds = [(m, seed, lambda g, f, m=m, seed=seed: top_view_cloud(g, f, m, noise, seed))
                  for m in points for seed in seeds]
    rows = []
    for fold in ("side", "diagonal"):
        t = make_task(f"cloth_{fold}_fold", dim=dim)
        rest, goal, faces = t.rest_q, t.subgoals[-1].goal_q, t.faces
        spacing = float(np.linalg.norm(rest[1] - rest[0]))
        keys_true = reduce_action_space(rest, goal, faces).key_particles
        for m, seed, make in clouds:
            cloud = make(goal, faces)
            fit = fit_cloud(rest, faces, cloud)
            t0 = time.perf_counter()
            keys_fit = reduce_action_space(rest, fit.goal_q, faces).key_particles
            simplify_s = time.perf_counter() - t0
            err = np.linalg.norm(fit.goal_q - goal, axis=1)
            rows.append({
                "fold": fold, "points": m if generator != "camera" else len(cloud), "seed": seed,
                "case": m if generator == "camera" else None, "err_mean_mm": 1e3 * err.mean(),
                "err_max_mm": 1e3 * err.max(), "residual_mm": 1e3 * fit.residual, "refined": fit.refined,
                "keys_true": len(keys_true), "keys_fit": len(keys_fit),
                "key_rows_cols": np.round(key_particle_offsets(rest, keys_true, keys_fit)[1] / spacing, 2).tolist(),
                "extra_rows_cols": float(np.round(key_particle_offsets(rest, keys_fit, keys_true)[1].max() / spacing, 2)),
                "fit_s": fit.seconds, "simplify_s": simplify_s,
            })
            r = rows[-1]
            print(f"{fold:8s} {m} seed {seed}: error {r['err_mean_mm']:.2f} mm mean, {r['err_max_mm']:.1f} max; "
                  f"residual {r['residual_mm']:.2f} mm; refined {fit.refined}; keys {r['keys_true']} -> "
                  f"{r['keys_fit']}, nearest {r['key_rows_cols']} rows/cols (extra up to {r['extra_rows_cols']}); "
                  f"fit {r['fit_s']:.2f} s + simplify {simplify_s:.2f} s", flush=True)
    return rows


def main(argv=None) -> None:
    from ..common import parse_options, seed_list

    opts = parse_options(argv, {"dim": 40, "seeds": "3", "points": [1000, 2000, 3000], "noise": 0.002,
                                "generator": "top_view"}, __doc__, choices={"generator": ("top_view", "camera")})
    try:
        seeds = seed_list(opts["seeds"])
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    rows = cloud_report(opts["dim"], seeds, opts["points"], opts["noise"], opts["generator"])
    if opts["generator"] == "camera":
        out = {"bench": "cloud", "generator": "camera", "dim": opts["dim"], "cases": CAMERA_CASES, "rows": rows}
        for fold in ("side", "diagonal"):
            for case in CAMERA_CASES:
                r = [x for x in rows if x["fold"] == fold and x["case"] == case]
                out[f"{fold}_{case}_err_mean_mm"] = float(np.mean([x["err_mean_mm"] for x in r]))
                out[f"{fold}_{case}_keys_fit"] = float(np.mean([x["keys_fit"] for x in r]))
        emit(out)
        return
    out = {"bench": "cloud", "dim": opts["dim"], "noise_m": opts["noise"], "rows": rows}
    for fold in ("side", "diagonal"):
        r = [x for x in rows if x["fold"] == fold]
        out[f"{fold}_err_mean_mm"] = float(np.mean([x["err_mean_mm"] for x in r]))
        out[f"{fold}_err_mean_worst_mm"] = float(np.max([x["err_mean_mm"] for x in r]))
    two = [x["fit_s"] + x["simplify_s"] for x in rows if x["points"] == 2000]
    if two:
        out["fit_simplify_2000_s_max"] = float(np.max(two))
    emit(out)


if __name__ == "__main__":
    main()
