"""The runner the studies share: a study is a list of :class:`Cell` (one
``experiments.run`` each, in this process), each written to ``DIR/cells/NAME.json``
atomically and skipped on a rerun when its file holds the same config's hash, so that a
long study resumes where it stopped.

    cells = make_cells(opts, overrides)              # inside Hydra's config dir
    cells, records, failed = compose_and_run(make_cells, opts, overrides, out_dir, "my study")
    write_csv(out_dir / "my.csv", rows, columns)
    return finish(records, cells, failed, out_dir)
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..common import CONF


@dataclass(frozen=True)
class Cell:
    """One run of the study.

    Attributes:
        study: "mpc", "coarse", "mismatch", or another study's name.
        task: task name.
        execution: "nominal" or "mismatched" (study "mpc"); "nominal" or a factor and its
            value, e.g. "stiffness0.5" (study "mismatch").
        arm: "open", "mpc" or "mpc_reextract" (studies "mpc" and "mismatch"); "full" or
            "coarse" (study "coarse").
        seed: planner seed.
        coarse_dim: M for the coarse arm, else None.
        overrides: the Hydra overrides that make its config.
    """

    study: str
    task: str
    execution: str
    arm: str
    seed: int
    coarse_dim: int | None = None
    overrides: tuple = field(default=(), compare=False)

    @property
    def name(self) -> str:
        arm = self.arm if self.coarse_dim is None else f"{self.arm}{self.coarse_dim}"
        return f"{self.study}__{self.task}__{self.execution}__{arm}__seed{self.seed}"


def compose(overrides: list[str]):
    from hydra import compose

    return compose(config_name="config", overrides=list(overrides))


def run_cell(cell: Cell, out_dir: Path) -> tuple[dict, bool]:
    """Run one cell, or read it back if its file holds this config's finished run.

    Returns:
        (the cell's record, whether it ran now).
    """
    from .. import run as R
    from kp_warp.io import atomic_write_json

    cfg = compose(list(cell.overrides))
    h = R.config_hash(cfg)
    path = out_dir / "cells" / f"{cell.name}.json"
    if path.exists():
        try:
            done = json.loads(path.read_text())
            if done.get("config_hash") == h:
                return done, False
        except (OSError, ValueError):
            pass
    t0 = time.perf_counter()
    run = R.plan_run(cfg)
    results = R.results_record(cfg, run, time.perf_counter() - t0)
    record = {**{k: v for k, v in asdict(cell).items() if k != "overrides"}, "overrides": list(cell.overrides),
              "config_hash": h, "results": results}
    atomic_write_json(path, record)
    return record, True


def run_cells(cells: list[Cell], out_dir: Path, desc: str) -> tuple[list[dict], list[tuple[str, str]]]:
    """Run (or read back) every cell under a progress bar; a failed cell is noted and the
    others go on. Must run inside ``hydra.initialize_config_dir``.

    Returns:
        (the finished cells' records, (name, error) of each failed one).
    """
    from tqdm import tqdm

    records, failed = [], []
    bar = tqdm(cells, desc=desc, unit="run", file=sys.stderr, dynamic_ncols=True)
    for cell in bar:
        bar.set_postfix_str(cell.name)
        try:
            record, _ = run_cell(cell, out_dir)
        except KeyboardInterrupt:
            raise
        except Exception as e:  # noqa: BLE001 - one failed cell must not stop the others
            failed.append((cell.name, f"{type(e).__name__}: {e}"))
            continue
        records.append(record)
    bar.close()
    return records, failed


def compose_and_run(make_cells, opts: dict, passthrough: list[str], out_dir: Path, desc: str):
    """A study's cells made by ``make_cells(opts, passthrough)`` inside Hydra's config
    directory, then run (:func:`run_cells`).

    Returns:
        (cells, records, failed), or None after printing the error of a bad option or
        override (before any run).
    """
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        try:
            cells = make_cells(opts, passthrough)
        except Exception as e:  # noqa: BLE001 - a bad option or override, before any run
            print(f"error: {e}", file=sys.stderr)
            return None
        return (cells, *run_cells(cells, out_dir, desc))


def run_or_read(make_cells, opts: dict, passthrough: list[str], out_dir: Path, desc: str, study: str):
    """:func:`compose_and_run`, or, with ``opts["report_only"]`` true, every finished
    cell file of ``study`` under ``out_dir/cells`` read back, whatever code made it.

    Returns:
        (cells, records, failed), or None after printing the error (a bad option, or no
        cell files to report).
    """
    if not opts.get("report_only", False):
        return compose_and_run(make_cells, opts, passthrough, out_dir, desc)
    records = [json.loads(p.read_text()) for p in sorted((out_dir / "cells").glob(f"{study}__*.json"))]
    if not records:
        print(f"error: no {study} cells under {out_dir / 'cells'}", file=sys.stderr)
        return None
    return records, records, []


def study_main(argv, defaults: dict, doc: str, make_cells, desc: str, study: str):
    """A study command's start: its options over ``defaults``
    (:func:`experiments.common.parse_options_and_overrides`: every other argument is a
    Hydra override of every run; ``-h`` prints ``doc``), its resolved ``dir``, and its cells
    run or read back (:func:`run_or_read`).

    Returns:
        (opts, out_dir, cells, records, failed), or None after printing the error.
    """
    from ..common import parse_options_and_overrides

    opts, passthrough = parse_options_and_overrides(argv, defaults, doc)
    out_dir = Path(opts["dir"]).resolve()
    done = run_or_read(make_cells, opts, passthrough, out_dir, desc, study)
    return None if done is None else (opts, out_dir, *done)


def write_csv(path: Path, rows: list[dict], columns: list[str]) -> Path:
    from kp_warp.io import atomic_write_bytes

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return atomic_write_bytes(path, buf.getvalue().encode())


def flag(value) -> bool:
    """A success flag as a study's record or CSV holds it: True, "True", "true" or "1"."""
    return str(value).strip().lower() in ("true", "1")


def stats(values) -> tuple[float, float, int]:
    """Mean, sample standard deviation (0 for one value) and count of the finite values."""
    x = np.asarray([float(v) for v in values], dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return math.nan, math.nan, 0
    return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else 0.0, len(x)


def fmt(values, digits: int = 4) -> str:
    m, s, n = stats(values)
    return "n/a" if n == 0 else f"{m:.{digits}f} ± {s:.{digits}f} ({n})"


def finish(records: list, cells: list, failed: list[tuple[str, str]], out_dir: Path) -> int:
    """Print how many cells finished and each failure; the study's exit code (1 if any failed)."""
    print(f"\n{len(records)}/{len(cells)} runs finished in {out_dir}", flush=True)
    for name, err in failed:
        print(f"  failed: {name}: {err}", flush=True)
    return 0 if not failed else 1


