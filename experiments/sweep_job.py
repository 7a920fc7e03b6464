"""One sweep job: ``experiments.run`` with its failures kept inside the job.

``python -m experiments.sweep`` launches this entry point in Hydra multirun mode. It runs
exactly :func:`experiments.run.main` (same config, same outputs, same resume check), with
one difference: a run that fails writes ``failed.json`` (the error and its traceback)
into its run directory and returns NaN instead of raising. ``experiments.run`` turns a
``ValueError`` into ``SystemExit``, which is not an ``Exception`` and would otherwise
escape Hydra's per-job error handling and stop every other job of a joblib batch. A
failed run has no ``results.json``, so the next sweep retries it.
"""

from __future__ import annotations

import logging
import math
import traceback
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

log = logging.getLogger("kp_warp.sweep")


@hydra.main(config_path="../conf", config_name="config", version_base=None)
def job(cfg: DictConfig) -> float:
    from .run import main
    from kp_warp.io import atomic_write_json

    out = Path(HydraConfig.get().runtime.output_dir)
    try:
        (out / "failed.json").unlink(missing_ok=True)
        return float(main(cfg)["final_cost"])
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # noqa: BLE001 - SystemExit from experiments.run included, see above
        msg = str(e) or type(e).__name__
        log.error("run failed: %s", msg)
        atomic_write_json(out / "failed.json", {"error": f"{type(e).__name__}: {msg}",
                                                "traceback": traceback.format_exc()})
        return math.nan


if __name__ == "__main__":
    job()
