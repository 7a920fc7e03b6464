"""The simulator: a population of B instances of one rope or cloth, stepped by Warp kernels.

    from kp_warp.sim import build_cloth, cloth_solver_config, BatchedSimulator
    sim = BatchedSimulator(build_cloth(30, 30), cloth_solver_config(), action_repeat=8)
    res = sim.rollout(start_q, actions)          # actions (B, T, 4) in the paper's form
"""

from kp_warp.sim.model import Model, build_cloth, build_model, build_rope
from kp_warp.sim.rollout import DT, BatchedSimulator, RolloutResult
from kp_warp.sim.solver import Solver, SolverConfig, cloth_solver_config, rope_solver_config
from kp_warp.sim.state import Control, State

__all__ = ["DT", "BatchedSimulator", "Control", "Model", "RolloutResult", "Solver", "SolverConfig", "State",
           "build_cloth", "build_model", "build_rope", "cloth_solver_config", "rope_solver_config"]
