"""kp-warp: goal-conditioned action space reduction for rope and cloth manipulation,
planned over batched NVIDIA Warp rollouts.

Stages, each a subpackage that imports only from the ones before it:

    kp_warp.kernels      Warp kernels by domain, each with its launcher
    kp_warp.sim          the object: Model / State / Control, solver, batched rollouts, gradients
    kp_warp.simplify     goal -> simplified model -> key particles (paper Sec. III, Alg. 1)
    kp_warp.tasks        the six tasks: start states, subgoals, and the one metric module
    kp_warp.planners     CEM (Simple / Original / Random), scripted, gradient refinement
    kp_warp.pipeline     per subgoal: simplify -> plan -> execute (paper Sec. III-D)
    kp_warp.robot        plan -> Franka Panda joint trajectory (pytorch-kinematics)
    kp_warp.experiments  entry points (Hydra apps, sweeps, studies, benchmarks)

The main API is importable from here; each name is loaded on first use, so that
``import kp_warp`` stays cheap (Warp and torch are imported by the stages that need them)::

    from kp_warp import make_task, PlannerSpec, CEMConfig, run_pipeline

    task = make_task("rope_fold")
    result = run_pipeline(task, PlannerSpec("cem_simple", cem=CEMConfig(population=200, elites=20)))
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    # tasks
    "make_task": "kp_warp.tasks",
    "make_custom_task": "kp_warp.tasks",
    "Task": "kp_warp.tasks",
    "TASK_NAMES": "kp_warp.tasks",
    # simplification (Alg. 1)
    "reduce_action_space": "kp_warp.simplify",
    "ReductionResult": "kp_warp.simplify",
    "load_goal_file": "kp_warp.simplify",
    # planners and the pipeline
    "CEMConfig": "kp_warp.planners",
    "PlannerSpec": "kp_warp.pipeline",
    "RunResult": "kp_warp.pipeline",
    "run_pipeline": "kp_warp.pipeline",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'kp_warp' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
