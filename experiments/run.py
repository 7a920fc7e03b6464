"""Plan one task with one planner: ``python -m experiments.run task=rope_fold planner=cem_simple``.

Writes into the Hydra run directory: ``config.yaml`` (resolved), ``results.json``,
``plan.npz``, ``cost.png``, ``snapshots.png``, ``plan.gif``; with ``robot=panda`` also the
Panda joint trajectory (see ``experiments.panda``). Every file is written atomically.
"""

from __future__ import annotations

import functools
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import instantiate as hydra_instantiate
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("kp_warp.run")


def instantiate(config, *args, **kwargs):
    """``hydra.utils.instantiate``, re-raising the library's own ``ValueError`` (e.g.
    ``PlannerSpec``'s "mode must be ...") instead of Hydra's wrapper around it, whose
    generic "Error in call to target" would otherwise be all that ``cli`` prints."""
    try:
        return hydra_instantiate(config, *args, **kwargs)
    except InstantiationException as e:
        cause = e.__cause__
        while isinstance(cause, InstantiationException):    # nested targets wrap once per level
            cause = cause.__cause__
        if isinstance(cause, ValueError):
            raise cause from None
        raise


def resolve_device(name: str) -> str:
    """'cpu' or 'cuda[:k]', checked against what Warp sees."""
    import warp as wp

    wp.config.quiet = True
    if name == "cpu":
        return "cpu"
    if name.startswith("cuda"):
        wp.init()
        if not wp.is_cuda_available():
            raise ValueError(f"device={name} was asked for, but Warp finds no CUDA device; use device=cpu")
        return name if ":" in name else "cuda:0"
    raise ValueError(f"device must be 'cpu' or 'cuda', got {name!r}")


def read_custom_goal(cfg: DictConfig):
    """For ``task=custom``: the checked goal (and start) file, with ``task.kind`` set from it.

    Runs before the planner is built and before the config is hashed: the planner budget
    interpolates ``${task.kind}``, so a cloth goal file must have made the kind "cloth"
    (rope without faces, cloth with) before the budget resolves.

    Returns:
        (GoalSpec, start_q (N, 3) or None), or None for the six named tasks.
    """
    if cfg.task.name != "custom":
        return None
    from kp_warp.simplify import load_goal_file
    from kp_warp.tasks.validate import check_custom_object

    if not cfg.goal_file:
        raise ValueError("task=custom needs goal_file=PATH (npz with rest_q, goal_q or a cloth's goal_points, "
                         "and, for a cloth, faces)")
    spec = load_goal_file(cfg.goal_file)
    if spec.cloud_fit is not None:
        log.info("fitted the goal cloud in %.2f s: residual %.2f mm (mean cloud-to-fit distance), fold prior %s",
                 spec.cloud_fit.seconds, 1e3 * spec.cloud_fit.residual, spec.cloud_fit.prior)
        if spec.cloud_fit.prior.get("ambiguous"):
            alt = spec.cloud_fit.prior["alternative"]
            log.warning("the goal cloud fits two folds alike (scores within %.1f%%): the line at %.1f deg was kept, "
                        "the one at %.1f deg explains the cloud as well; results.json records both under cloud_fit",
                        100 * (alt["score_ratio"] - 1), spec.cloud_fit.prior["angle_deg"], alt["angle_deg"])
    start, key = None, "start_q"
    if cfg.start_file:
        if not Path(cfg.start_file).is_file():
            raise ValueError(f"start_file {cfg.start_file!r} does not exist")
        with np.load(cfg.start_file) as f:
            key = "start_q" if "start_q" in f else ("q" if "q" in f else None)
            if key is None:
                raise ValueError(f"start_file {cfg.start_file} needs an array 'start_q' (N, 3)")
            start = f[key]
    check_custom_object(spec.rest_q, spec.goal_q, spec.faces, start, start_name=f"start_file's {key}")
    OmegaConf.update(cfg, "task.kind", "rope" if spec.faces is None else "cloth", force_add=True)
    return spec, start


def build_task(cfg: DictConfig, device: str, custom=None):
    """The task object; ``task=custom`` builds from :func:`read_custom_goal`'s result
    (read here when not given).

    Both calls pass ``_convert_="all"``: without it Hydra wraps the solver overrides back
    into a DictConfig, and the library takes plain arguments.
    """
    if cfg.task.name == "custom":
        spec, start = custom if custom is not None else read_custom_goal(cfg)
        t = cfg.task
        return instantiate({"_target_": t._target_}, rest_q=spec.rest_q, goal_q=spec.goal_q, faces=spec.faces,
                           start_q=start, horizon=t.horizon, action_repeat=t.action_repeat,
                           solver=OmegaConf.to_container(t.solver, resolve=True), device=device,
                           material=t.get("material", "jacobi"),
                           _convert_="all")
    args = OmegaConf.to_container(cfg.task, resolve=True)
    return instantiate(args, device=device, solver=args.pop("solver"), _convert_="all")


def check_cloud(cfg: DictConfig, spec) -> str | None:
    """``cfg.cloud.cost`` checked before anything is built: None, "fitted" or "chamfer".

    Raises:
        ValueError: another cost or generator, a rope, a coarse planning model, points < 1 or
            noise < 0.
    """
    c = cfg.get("cloud") or {}
    cost = c.get("cost")
    if cost is None:
        return None
    from kp_warp.tasks.cloud_goals import CLOUD_COSTS, CLOUD_GENERATORS

    if cost not in CLOUD_COSTS:
        raise ValueError(f"cloud.cost must be null or one of {list(CLOUD_COSTS)}, got {cost!r}")
    if c.get("generator", "top") not in CLOUD_GENERATORS:
        raise ValueError(f"cloud.generator must be one of {list(CLOUD_GENERATORS)}, got {c.get('generator')!r}")
    if cfg.task.kind != "cloth":
        raise ValueError(f"cloud.cost={cost} plans toward a cloth's point cloud; task {cfg.task.name!r} is a rope")
    if spec.model == "coarse":
        raise ValueError("cloud.cost with planner.model=coarse is not supported: the coarse cloth has no "
                         "cloud goals; plan on the task's cloth (planner.model=full)")
    if int(c.get("points", 2000)) < 1 or float(c.get("noise", 0.002)) < 0:
        raise ValueError(f"cloud.points must be >= 1 and cloud.noise >= 0 metres, got {c.get('points')} "
                         f"and {c.get('noise')}")
    return cost


def cloud_goals(cfg: DictConfig, task, custom=None):
    """``cfg.cloud`` (checked by :func:`check_cloud`): the task planned toward a top-view
    cloud of its goals (:mod:`kp_warp.tasks.cloud_goals`), or the task unchanged where
    ``cloud.cost`` is null. A ``task=custom`` file with ``goal_points`` is planned toward its
    own cloud: by its fitted goal already, or, with ``chamfer``, by the Chamfer distance."""
    c = cfg.get("cloud") or {}
    cost = c.get("cost")
    if cost is None:
        return task
    from kp_warp.tasks.cloud_goals import chamfer_toward, toward_clouds

    if custom is not None and custom[0].goal_points is not None:
        return chamfer_toward(task, custom[0].goal_points) if cost == "chamfer" else task
    task, records = toward_clouds(task, cost, int(c.get("points", 2000)), float(c.get("noise", 0.002)),
                                  int(c.get("seed", 0)), str(c.get("generator", "top")))
    for r in records:
        log.info("[%s] goal cloud of %d points fitted in %.2f s: residual %.2f mm, error against the true "
                 "goal %.2f mm mean, %.1f mm max", r["name"], r["points"], r["fit"]["seconds"],
                 1e3 * r["fit"]["residual_m"], 1e3 * r["fit_error_mean_m"], 1e3 * r["fit_error_max_m"])
    return task


def planner_spec(cfg: DictConfig):
    args = OmegaConf.to_container(cfg.planner, resolve=True)
    args.pop("budget", None)
    return instantiate(args, _convert_="all")


def mismatch_spec(cfg: DictConfig):
    """The :class:`~kp_warp.sim.mismatch.Mismatch` of ``cfg.execute`` (none where the
    config has no ``execute`` block)."""
    from kp_warp.sim.mismatch import Mismatch

    if cfg.get("execute") is None:
        return Mismatch()
    return instantiate(OmegaConf.to_container(cfg.execute, resolve=True), _convert_="all")


def execution_simulator(cfg: DictConfig, task, mismatch):
    """The simulator plans are executed on: None without a mismatch (the planning one),
    else a ``BatchedSimulator`` of :func:`kp_warp.sim.mismatch.execution_model`."""
    if not mismatch.active:
        return None
    from kp_warp.sim.mismatch import execution_model
    from kp_warp.sim.rollout import BatchedSimulator

    model, solver = execution_model(task.model, task.solver, mismatch)
    return BatchedSimulator(model, solver, task.action_repeat, workers=cfg.workers)


def tqdm_progress(enabled: bool):
    def factory(name: str, iterations: int):
        if not enabled:
            return None, lambda: None
        from tqdm import tqdm

        bar = tqdm(total=iterations, desc=f"CEM [{name}]", unit="it", file=sys.stderr, dynamic_ncols=True)

        def cb(it, best):
            bar.set_postfix(best_cost=f"{best:.4f} m")
            bar.update(1)

        return cb, bar.close

    return factory


@dataclass
class Run:
    """What :func:`plan_run` built and produced for one config.

    Attributes:
        task: the task, on which plans are executed and scored.
        spec: the planner.
        result: the pipeline's :class:`~kp_warp.pipeline.RunResult`.
        mismatch: the execution model's :class:`~kp_warp.sim.mismatch.Mismatch`.
        coarse_task: the task plans were made on with ``planner.model=coarse``, else None.
        device: the Warp device.
    """

    task: object
    spec: object
    result: object
    mismatch: object
    coarse_task: object
    device: str


@functools.lru_cache(maxsize=1)
def _code_version() -> str:
    """The commit of the code this process imported: read once, at its first plan
    (:func:`plan_run`), so that a long study records the code it ran, not the HEAD that
    the checkout had moved to by the time a run ended."""
    from .common import code_version

    return code_version()


def results_record(cfg: DictConfig, run: Run, wall: float) -> dict:
    """The run's results.json content."""
    task, spec, result, mismatch = run.task, run.spec, run.result, run.mismatch
    subs = []
    for sg in result.subgoals:
        subs.append({
            "name": sg.name, "key_particles": sg.key_particles.tolist(), "n_candidates": int(len(sg.candidates)),
            "n_elements": int(sg.reduction.n_elements), "error_history": list(map(float, sg.reduction.error_history)),
            "element_counts": [int(c) for c in sg.reduction.element_counts],
            "simplified_ids": np.asarray(sg.reduction.simplified_ids, dtype=int).tolist(),
            "simplified_faces": (None if sg.reduction.simplified_faces is None
                                 else np.asarray(sg.reduction.simplified_faces, dtype=int).tolist()),
            "simplify_seconds": sg.simplify_seconds, "cost_history": sg.plan.cost_history,
            "iteration_seconds": sg.plan.iteration_seconds, "plan_cost": sg.plan.cost,
            "final_cost": sg.final_cost, "rollouts": sg.plan.rollouts,
            "rollout_history": [int(v) for v in sg.plan.extra.get("rollout_history", [])], "executed_actions": int(len(sg.states) - 1),
            "replans": int(sg.plan.extra.get("replans", 1)),
            "rollouts_per_action": sg.plan.rollouts / max(1, len(sg.states) - 1),
            "candidates": np.asarray(sg.candidates, dtype=int).tolist(),
            "coarse_candidates": (np.asarray(sg.plan.extra["coarse_candidates"], dtype=int).tolist()
                                  if "coarse_candidates" in sg.plan.extra else None),
            "candidates_per_plan": ([np.asarray(c, dtype=int).tolist() for c in sg.plan.extra["candidates_per_plan"]]
                                    if "candidates_per_plan" in sg.plan.extra else None),
        })
    from kp_warp.tasks.metrics import fold_success, final_layer_order

    last = result.subgoals[-1]
    layer_order = final_layer_order(task.subgoals[-1].score_metric(last.start_q), result.states[-1])
    return {
        "task": task.name, "planner": spec.name, "seed": int(cfg.seed), "device": run.device,
        "preset": cfg.get("preset_name", "paper"), "kind": task.kind,
        "particles": int(task.model.particle_count),
        "object_size_m": task.object_size_m,
        "material": task.info.get("material"),
        "chain": task.info.get("chain"),
        "population": int(spec.cem.population) if spec.name != "scripted" else 1,
        "elites": int(spec.cem.elites) if spec.name != "scripted" else 1,
        "iterations": int(spec.cem.iterations) if spec.name != "scripted" else 1,
        "cem": spec.cem.record() if spec.name != "scripted" else None,
        "mode": spec.mode, "replan_every": spec.replan_every,
        "planner_model": spec.model, "coarse_dim": spec.coarse_dim, "warm_start": spec.warm_start,
        "reextract": spec.reextract, "fine_iterations": spec.fine_iterations,
        "planning_particles": int((run.coarse_task or task).model.particle_count),
        "mismatch": mismatch.active, "execute": mismatch.record(),
        "key_particles": subs[-1]["key_particles"],
        "key_particles_per_subgoal": [s["key_particles"] for s in subs],
        "cost_history": subs[-1]["cost_history"],
        "final_cost": result.final_cost,
        "final_fraction": result.final_cost / task.object_size_m,
        "layer_order": layer_order,
        "success": fold_success(result.final_cost, task.object_size_m, layer_order),
        # the executed plan, replayable on the task (kp_warp.planners.replay_actions): the
        # normalised actions (T, 4) and the particle each one held (-1 none)
        "actions": result.actions.astype(float).tolist(),
        "pick_particles": result.pick_particles.astype(int).tolist(),
        "iteration_seconds": [t for s in subs for t in s["iteration_seconds"]],
        "planning_seconds": float(sum(t for s in subs for t in s["iteration_seconds"])),
        "rollouts": int(sum(s["rollouts"] for s in subs)),
        "wall_seconds": wall,
        "subgoals": subs,
        "cloud": task.info.get("cloud"),
        "config_hash": config_hash(cfg),
        "commit": _code_version(),
    }



def write_outputs(out: Path, cfg: DictConfig, run: Run, wall: float, gif: bool, extra: dict | None = None) -> dict:
    """Write the run's files into ``out``, results.json last (with ``extra``'s entries);
    returns its content."""
    from kp_warp.io import atomic_save_npz, atomic_write_bytes, atomic_write_json
    from kp_warp import viz

    task, spec, result = run.task, run.spec, run.result
    atomic_write_bytes(out / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True).encode())
    goal = task.subgoals[-1].goal_q
    atomic_save_npz(out / "plan.npz", actions=result.actions, pick_particles=result.pick_particles,
                    deltas=result.deltas, action_repeat=np.int64(task.action_repeat), dt=np.float64(0.01),
                    states=result.states.astype(np.float32), rest_q=task.rest_q.astype(np.float32),
                    goal_q=goal.astype(np.float32), start_q=task.start_q.astype(np.float32),
                    kind=np.array(task.kind), subgoal_steps=np.array([len(s.states) - 1 for s in result.subgoals]),
                    subgoal_goals=np.stack([s.goal_q for s in task.subgoals]).astype(np.float32))
    results = {**results_record(cfg, run, wall), **(extra or {})}
    viz.plot_cost_curves({s["name"]: s["cost_history"] for s in results["subgoals"]}, out / "cost.png",
                         f"{task.name} / {spec.name} (seed {cfg.seed})")
    viz.plot_snapshots(task.start_q, goal, result.states[-1], task.kind, out / "snapshots.png",
                       key=result.subgoals[-1].key_particles,
                       title=f"{task.name} / {spec.name}: final cost {result.final_cost:.4f} m")
    if gif:
        viz.write_gif(result.states, task.kind, out / "plan.gif", goal=goal,
                      picks=np.append(result.pick_particles, -1))
    # results.json last: its presence marks a finished run (the sweep resumes on it).
    atomic_write_json(out / "results.json", results)
    return results


def config_hash(cfg: DictConfig) -> str:
    """Hash of the resolved config, less the run-only keys, to match a finished run to its config."""
    import hashlib
    import json

    c = OmegaConf.to_container(cfg, resolve=True)
    for k in ("progress", "gif", "workers", "resume", "hydra"):
        c.pop(k, None)
    # options at their defaults that runs made before them did not have: left out, so that
    # those runs keep their hash (a sweep resumes on it)
    if (c.get("cloud") or {}).get("cost") is None:
        c.pop("cloud", None)
    cem = (c.get("planner") or {}).get("cem") or {}
    if "stop_cost" in cem and cem["stop_cost"] is None:
        cem.pop("stop_cost")
    if (c.get("planner") or {}).get("warm_start") == "none":
        c["planner"].pop("warm_start")
    if (c.get("planner") or {}).get("reextract") is False:
        c["planner"].pop("reextract")
    if (c.get("planner") or {}).get("fine_iterations") == 0:
        c["planner"].pop("fine_iterations")
    if (c.get("task") or {}).get("material") == "jacobi":
        c["task"].pop("material")
    if (c.get("task") or {}).get("chain") == "paper":
        c["task"].pop("chain")
    # a preset's per-kind warm start acts through planner.warm_start, hashed above
    for kind_budget in ((c.get("planner") or {}).get("budget") or {}).values():
        if isinstance(kind_budget, dict):
            kind_budget.pop("warm_start", None)
    return hashlib.sha256(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()[:16]


def finished(out: Path, cfg: DictConfig) -> dict | None:
    """The results of an earlier run in ``out`` made with this same config, if any."""
    import json

    path = out / "results.json"
    if not path.exists():
        return None
    try:
        results = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return results if results.get("config_hash") == config_hash(cfg) else None


def check_seed(seed) -> int:
    """The seed, refused unless it is an integer >= 0 (``seed=abc`` would fail deep in the run)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return seed


LONG_RUN_S = 600.0
"""Runs estimated above this many seconds get a warning that names a faster preset."""


def log_estimate(task, spec, cfg: DictConfig, rollouts: int, seconds: float, per_iteration: float) -> None:
    """Say how long the run will take before it starts; above :data:`LONG_RUN_S`, name a
    faster preset."""
    what = ("the scripted rollout" if spec.name == "scripted"
            else f"per CEM iteration of {spec.cem.population} rollouts")
    msg = (f"estimate: {rollouts} rollouts, about {per_iteration:.2f} s {what} "
           f"(on {cfg.workers or 'all'} workers): about {seconds / 60:.1f} min in all")
    if seconds <= LONG_RUN_S:
        log.info(msg)
        return
    preset = cfg.get("preset_name", "paper")
    faster = {"paper": "preset=small", "sweep": "preset=small", "small": "preset=tiny"}.get(preset)
    hint = f"; {faster} runs the same task at laptop scale" if faster else ""
    if task.kind == "cloth" and faster:
        hint += " (a smaller cloth at the paper's spacing: see docs/sim.md for how it behaves)"
    log.warning(msg + hint)


def plan_run(cfg: DictConfig, custom=None, progress: bool = False) -> Run:
    """Build what ``cfg`` names and run the pipeline: the task, the planner, the execution
    model and, with ``planner.model=coarse``, the coarse task. Bad settings fail before
    any simulation.

    Args:
        cfg: the composed config (``seed`` checked by the caller).
        custom: :func:`read_custom_goal`'s result for ``task=custom``, read if None.
        progress: a tqdm bar per CEM iteration.
    """
    from kp_warp.pipeline import (check_planning_model, coarse_map, estimate_seconds, make_coarse_task,
                                  planned_rollouts, run_pipeline)

    _code_version()                   # the commit of the code imported, before any run moves HEAD on
    device = resolve_device(str(cfg.device))
    spec = planner_spec(cfg)          # bad planner settings fail before any simulation
    mismatch = mismatch_spec(cfg)     # and so do bad execution settings
    check_planning_model(spec, cfg.task.kind, cfg.task.name)
    check_cloud(cfg, spec)
    task = build_task(cfg, device, custom)
    check_planning_model(spec, task.kind, task.name, task.model.grid_shape)
    task = cloud_goals(cfg, task, custom)
    coarse = None
    if spec.model == "coarse":
        coarse = make_coarse_task(task, spec.coarse_dim)
        coarse_map(task, spec, coarse)    # a coarse cloth of another size fails here, before the estimate
    log.info("task %s (%s, %d particles), planner %s, seed %d, device %s", task.name, task.kind,
             task.model.particle_count, spec.name, cfg.seed, device)
    if coarse is not None:
        log.info("planning on a %d x %d cloth, executing on the task's", spec.coarse_dim, spec.coarse_dim)
        if task.info.get("material", "jacobi") == "jacobi":
            log.warning("the jacobi cloth's stretch comes from its solve, so a coarse grid is another material: "
                        "15 x 15 plans folded the 40 x 40 diagonal cloth in 2 of 10 seeds, against 10 of 10 with "
                        "task.material=xpbd (one material at every grid; docs/performance.md, 'Time to fold')")
    if mismatch.active:
        log.info("executing on a mismatched model: %s", mismatch.record())
    log_estimate(task, spec, cfg, planned_rollouts(task, spec),
                 *estimate_seconds(task, spec, cfg.workers, plan_task=coarse))
    exec_sim = execution_simulator(cfg, task, mismatch)
    try:
        result = run_pipeline(task, spec, seed=cfg.seed, workers=cfg.workers,
                              progress_factory=tqdm_progress(progress), log=log.info,
                              exec_sim=exec_sim, coarse_task=coarse)
    finally:
        if exec_sim is not None:
            exec_sim.close()
    return Run(task, spec, result, mismatch, coarse, device)


def main(cfg: DictConfig) -> dict:
    t0 = time.perf_counter()
    out = Path(HydraConfig.get().runtime.output_dir)
    check_seed(cfg.seed)
    custom = read_custom_goal(cfg)    # sets task.kind, on which the budget and the config hash depend
    if cfg.get("resume", True):
        done = finished(out, cfg)
        if done is not None:
            log.info("skipping: %s/results.json already holds this config's finished run", out)
            return done
    run = plan_run(cfg, custom, progress=bool(cfg.progress))
    fit = custom[0].cloud_fit if custom is not None else None
    results = write_outputs(out, cfg, run, time.perf_counter() - t0, bool(cfg.gif),
                            None if fit is None else {"cloud_fit": fit.to_json()})
    log.info("final cost %.4f m; wrote %s", run.result.final_cost, out)
    if cfg.robot.get("enabled", False):
        from .panda import run_panda

        run_panda(out, cfg.robot)
    return results


@hydra.main(config_path="../conf", config_name="config", version_base=None)
def cli(cfg: DictConfig) -> float:
    try:
        return main(cfg)["final_cost"]
    except ValueError as e:
        log.error("%s", e)
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    cli()
