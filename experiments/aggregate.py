"""One tidy CSV from a sweep directory: ``python -m experiments.aggregate dir=SWEEP_DIR [out=CSV] [keep=CSV]``.

``out``: the CSV (default SWEEP_DIR/results.csv); ``keep``: an earlier sweep table (e.g.
docs/results/sweep.csv) whose finished runs are carried over where SWEEP_DIR has no run of
the same task, planner and seed.

One row per run directory found under ``SWEEP_DIR`` (a directory holding ``results.json``,
or a Hydra job directory ``.hydra/`` whose run has not finished). List-valued fields are
serialised as ``;``-joined numbers, and per-subgoal lists as ``|``-joined groups, so the
CSV opens in any spreadsheet and :func:`floats` reads them back.

The statistics used by the plots and ``RESULTS.md`` live here too, so that both read the
same numbers: :func:`mean_ci` (Student-t interval of a mean) and :func:`welch_ci`
(Welch's interval of a difference of means).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from kp_warp.tasks.metrics import SUCCESS_COST_FRACTION

COLUMNS = [
    "task", "planner", "seed", "status", "preset", "kind", "device", "particles", "object_size_m", "population",
    "elites", "iterations", "warm_start", "horizon", "n_subgoals", "n_key_particles", "key_particles", "key_particles_per_subgoal",
    "n_candidates", "n_elements", "final_cost", "plan_cost", "layer_order", "subgoal_final_costs", "rollouts",
    "rollouts_to_fold",
    "wall_seconds", "mean_iteration_seconds", "simplify_seconds", "cost_history", "error_history",
    "element_counts", "error", "config_hash", "commit", "run_dir",
]
"""CSV columns, in order. ``status`` is ``ok`` (results.json), ``failed`` (failed.json) or
``unfinished`` (a started Hydra job with neither). Costs are metres (the task metric),
``layer_order`` the final state's :func:`kp_warp.tasks.metrics.final_layer_order` (empty
for a rope, or a run that predates it),
``rollouts_to_fold`` the rollouts after which the best plan first cost at most 5% of the
object's size (:func:`rollouts_to_fold`; empty where it never did, or for the scripted
policy), times seconds; ``cost_history`` is the best cost after each CEM iteration of the last
subgoal, ``error_history`` the simplification error of each model Alg. 1 tried for the
last subgoal, at the N_S listed in ``element_counts`` (empty where the run did not record
them); ``commit`` the code version the run imported (results.json's, read at its first
plan)."""


def _num(x, fmt: str = ".6g") -> str:
    if x is None:
        return ""
    x = float(x)
    return "inf" if x == math.inf else ("-inf" if x == -math.inf else ("nan" if x != x else format(x, fmt)))


def _join(xs, fmt: str = ".6g") -> str:
    return ";".join(_num(x, fmt) for x in xs)


def _ints(xs) -> str:
    return ";".join(str(int(x)) for x in xs)


def floats(cell: str) -> np.ndarray:
    """A ``;``-joined CSV cell back as a float array (empty cell: empty array)."""
    cell = (cell or "").strip()
    return np.array([float(v) for v in cell.split(";")], dtype=float) if cell else np.zeros(0)


def ints(cell: str) -> list[int]:
    cell = (cell or "").strip()
    return [int(v) for v in cell.split(";")] if cell else []


def _config(run_dir: Path) -> dict:
    """The run's resolved ``config.yaml`` (written by experiments.run), else Hydra's copy."""
    import yaml

    for p in (run_dir / "config.yaml", run_dir / ".hydra" / "config.yaml"):
        if p.exists():
            try:
                return yaml.safe_load(p.read_text()) or {}
            except (OSError, yaml.YAMLError):
                pass
    return {}


def _get(d: dict, dotted: str):
    for k in dotted.split("."):
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def rollout_curve(results: dict) -> tuple[np.ndarray, np.ndarray]:
    """(rollouts, best plan cost) after each CEM iteration of the last subgoal, the
    rollouts counted from the run's start (earlier subgoals included)."""
    subs = results["subgoals"]
    before = sum(s["rollouts"] for s in subs[:-1])
    last = subs[-1]
    hist = last.get("rollout_history") or list(np.cumsum([results["population"]] * len(last["cost_history"])))
    return before + np.asarray(hist, dtype=float), np.asarray(last["cost_history"], dtype=float)


def rollouts_to_fold(results: dict, fraction: float = SUCCESS_COST_FRACTION) -> float | None:
    """The first rollout count at which the best plan's cost is at most ``fraction`` of the
    object's size; None where it never is."""
    x, cost = rollout_curve(results)
    hit = np.flatnonzero(cost <= fraction * results["object_size_m"])
    return float(x[hit[0]]) if len(hit) else None


def _fold_at(results: dict) -> float | None:
    """:func:`rollouts_to_fold` of a CEM run's results.json (None for the scripted policy or
    a run without a cost history)."""
    subs = results.get("subgoals") or []
    if results.get("planner") == "scripted" or not subs or not subs[-1].get("cost_history") \
            or not results.get("object_size_m"):
        return None
    return rollouts_to_fold(results)


def run_row(run_dir: Path, sweep_dir: Path) -> dict:
    """The CSV row of one run directory."""
    cfg = _config(run_dir)
    elites = _get(cfg, "planner.cem.elites")
    row = {k: "" for k in COLUMNS}
    row.update(run_dir=str(run_dir.relative_to(sweep_dir)), horizon=_get(cfg, "task.horizon") or "",
               elites=elites if isinstance(elites, int) else "")
    res_path = run_dir / "results.json"
    if not res_path.exists():
        failed = run_dir / "failed.json"
        err = ""
        if failed.exists():
            try:
                err = json.loads(failed.read_text()).get("error", "")
            except (OSError, ValueError):
                err = "unreadable failed.json"
        row.update(task=_get(cfg, "task.name") or "", planner=_get(cfg, "planner.name") or "",
                   seed=_get(cfg, "seed") if _get(cfg, "seed") is not None else "",
                   preset=_get(cfg, "preset_name") or "", status="failed" if failed.exists() else "unfinished",
                   error=err.strip().splitlines()[-1][:300] if err.strip() else "")
        return row
    r = json.loads(res_path.read_text())
    subs = r.get("subgoals") or [{}]
    last = subs[-1]
    its = r.get("iteration_seconds") or []
    row.update(
        task=r["task"], planner=r["planner"], seed=int(r["seed"]), status="ok", preset=r.get("preset", ""),
        kind=r.get("kind", ""), device=r.get("device", ""), particles=r.get("particles", ""),
        object_size_m=_num(r.get("object_size_m")), population=r.get("population", ""),
        iterations=r.get("iterations", ""), n_subgoals=len(subs),
        warm_start=r.get("warm_start", "none") if r.get("planner") != "scripted" else "",
        n_key_particles=len(r.get("key_particles", [])), key_particles=_ints(r.get("key_particles", [])),
        key_particles_per_subgoal="|".join(_ints(k) for k in r.get("key_particles_per_subgoal", [])),
        n_candidates=last.get("n_candidates", ""), n_elements=last.get("n_elements", ""),
        final_cost=_num(r["final_cost"], ".8g"), plan_cost=_num(last.get("plan_cost"), ".8g"),
        layer_order=_num(r.get("layer_order"), ".4f"),
        subgoal_final_costs=_join([s.get("final_cost") for s in subs], ".8g"), rollouts=r.get("rollouts", ""),
        rollouts_to_fold=_num(_fold_at(r)),
        wall_seconds=_num(r.get("wall_seconds"), ".4f"),
        mean_iteration_seconds=_num(float(np.mean(its)) if its else None, ".5g"),
        simplify_seconds=_join([s.get("simplify_seconds") for s in subs], ".5g"),
        cost_history=_join(r.get("cost_history", []), ".8g"),
        error_history=_join(last.get("error_history", []), ".6g"),
        element_counts=_ints(last.get("element_counts", [])),
        config_hash=r.get("config_hash", ""), commit=r.get("commit", ""),
    )
    return row


def find_runs(sweep_dir: Path) -> list[Path]:
    """Run directories under ``sweep_dir``: those with results.json, failed.json or a Hydra job dir."""
    dirs = set()
    for pattern in ("results.json", "failed.json", ".hydra/overrides.yaml"):
        for p in sweep_dir.rglob(pattern):
            d = p.parent.parent if p.parent.name == ".hydra" else p.parent
            if d != sweep_dir:
                dirs.add(d)
    return sorted(dirs)


def _sort_key(row: dict):
    seed = row["seed"]
    return (str(row["task"]), str(row["planner"]), int(seed) if str(seed).lstrip("-").isdigit() else 1 << 30,
            row["run_dir"])


def _run_key(row: dict) -> tuple[str, str, str]:
    return str(row["task"]), str(row["planner"]), str(row["seed"])


def carried_rows(keep_csv, rows: list[dict]) -> list[dict]:
    """The finished runs of an earlier sweep table that ``rows`` does not hold.

    A run is one (task, planner, seed); a run directory found under the sweep wins over the
    earlier table's row of the same run. This is how a sweep whose early run directories
    are gone (a fresh clone keeps only ``docs/results/sweep.csv``) is finished: its new runs
    go into the sweep directory and the earlier rows come from the table. A carried row
    keeps its ``run_dir``, ``commit`` and ``config_hash``; its run directory does not exist
    under the sweep, so the figures that need ``plan.npz`` leave it out.

    Raises:
        FileNotFoundError: no file at ``keep_csv``.
        ValueError: the file is not a sweep table (its header lacks COLUMNS).
    """
    keep_csv = Path(keep_csv)
    if not keep_csv.is_file():
        raise FileNotFoundError(f"keep={keep_csv}: no such sweep table")
    old = read_csv(keep_csv)
    missing = [c for c in COLUMNS if old and c not in old[0]]
    if not old or missing:
        raise ValueError(f"keep={keep_csv} is not a sweep table (python -m experiments.aggregate writes one): "
                         + (f"it lacks the columns {missing}" if old else "it holds no row"))
    have = {_run_key(r) for r in rows}
    return [{c: r[c] for c in COLUMNS} for r in ok_rows(old) if _run_key(r) not in have]


def aggregate(sweep_dir, out=None, keep=None) -> Path:
    """Write the sweep's CSV (atomically) and return its path (default ``SWEEP_DIR/results.csv``).

    ``keep``: an earlier sweep table whose finished runs are carried into this one where the
    sweep directory has no run of the same task, planner and seed (:func:`carried_rows`).
    """
    from kp_warp.io import atomic_write_bytes

    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"sweep dir {sweep_dir} does not exist")
    rows = [run_row(d, sweep_dir) for d in find_runs(sweep_dir)]
    if keep is not None:
        rows += carried_rows(keep, rows)
    rows = sorted(rows, key=_sort_key)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    out = Path(out) if out else sweep_dir / "results.csv"
    atomic_write_bytes(out, buf.getvalue().encode())
    return out


def read_csv(path) -> list[dict]:
    """Rows of a sweep CSV, as dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def ok_rows(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r.get("status", "ok") == "ok"]


# --- statistics ---------------------------------------------------------------------

def mean_ci(x, level: float = 0.95, axis: int = 0):
    """Mean and two-sided Student-t confidence interval of the mean along ``axis``.

    ``mean +- t_{(1+level)/2, n-1} * s / sqrt(n)``, with ``s`` the sample standard
    deviation (ddof=1) and ``n`` the number of finite samples; non-finite samples are
    dropped. With fewer than two samples the bounds are NaN.

    Returns:
        (mean, lo, hi, n), arrays shaped like ``x`` without ``axis``.
    """
    from scipy import stats

    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    n = finite.sum(axis=axis)
    xs = np.where(finite, x, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = xs.sum(axis=axis) / n
        dev = np.where(finite, x - np.expand_dims(mean, axis), 0.0)
        sd = np.sqrt((dev ** 2).sum(axis=axis) / (n - 1))
        half = stats.t.ppf(0.5 + level / 2, np.maximum(n - 1, 1)) * sd / np.sqrt(n)
    half = np.where(n >= 2, half, np.nan)
    return mean, mean - half, mean + half, n


def welch_ci(a, b, level: float = 0.95):
    """Welch's two-sided interval for ``mean(a) - mean(b)`` (unequal variances).

    Returns:
        (difference, lo, hi, p_value); NaN where either side has fewer than two finite
        samples. Zero variance on both sides gives a zero-width interval.
    """
    from scipy import stats

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) < 2 or len(b) < 2:
        return (float(a.mean() - b.mean()) if len(a) and len(b) else math.nan), math.nan, math.nan, math.nan
    d = float(a.mean() - b.mean())
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = math.sqrt(va + vb)
    if se == 0.0:
        return d, d, d, (1.0 if d == 0 else 0.0)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = float(stats.t.ppf(0.5 + level / 2, df)) * se
    p = float(2 * stats.t.sf(abs(d) / se, df))
    return d, d - half, d + half, p


OPTIONS = {"dir": str, "out": str, "keep": str}
"""The command's keys (the module docstring)."""


def main(argv=None) -> None:
    from .common import parse_options

    a = parse_options(argv, OPTIONS, __doc__, required=("dir",))
    out = aggregate(a["dir"], a["out"], keep=a["keep"])
    rows = read_csv(out)
    n_ok = len(ok_rows(rows))
    n_dirs = len(find_runs(Path(a["dir"])))
    carried = f", {len(rows) - n_dirs} carried from {a['keep']}" if a["keep"] else ""
    print(f"wrote {out}: {len(rows)} runs, {n_ok} finished, {len(rows) - n_ok} failed or unfinished{carried}")


if __name__ == "__main__":
    main()
