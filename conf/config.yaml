# python -m experiments.run task=<task> planner=<planner> [preset=small] [seed=0] [device=cpu]
defaults:
  - task: rope_fold
  - planner: cem_simple
  - robot: none
  - preset: paper
  - _self_

seed: 0
device: cpu          # cpu | cuda
workers: null        # CPU threads for rollouts; null = all cores
goal_file: null      # task=custom: npz with rest_q (N,3), goal_q (N,3) or a cloth's goal_points (M,3) cloud, optional faces (F,3)
start_file: null     # task=custom: optional npz with start_q (N,3); default rest_q
gif: true            # write plan.gif
progress: true       # tqdm bar per CEM iteration
resume: true         # skip if the run dir already holds results.json of this same config

# Plan toward a depth camera's top view of the goal instead of the indexed goal.
# cost: null plans to the indexed goal (the paper). fitted | chamfer: each subgoal's goal is
# rendered as a top-view cloud (points, Gaussian noise in metres, seed), the cloth's mesh is
# fitted to it, and Alg. 1 runs on the fit; `fitted` plans by the mean distance to the fitted
# goal, `chamfer` by the visible-surface Chamfer distance to the cloud; the run is still
# scored on the indexed goal (kp_warp/tasks/cloud_goals.py). task=custom with goal_points:
# chamfer plans by the Chamfer distance to the file's own cloud (default: the fitted goal).
cloud:
  cost: null
  points: 2000
  noise: 0.002
  seed: 0
  generator: top

# The model plans are executed (and scored) on; planning always uses the task's. The defaults
# are no mismatch. A stiffness scale s divides a compliant spring family's compliance by s and
# multiplies a position-based family's stiffness by s, clipped at 1 (kp_warp/sim/mismatch.py).
execute:
  _target_: kp_warp.sim.mismatch.Mismatch
  solver: {}           # SolverConfig overrides for execution, e.g. +execute.solver.friction=0.5
  stretch_scale: 1.0   # x stretch and shear stiffness
  bend_scale: 1.0      # x bend stiffness
  mass_scale: 1.0      # x every particle's mass
  perturb: 0.0         # sigma: stretch, bend, mass, friction each further x exp(N(0, perturb))
  perturb_seed: 0      # seed of those four draws

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${task.name}/${planner.name}/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${task.name}/${planner.name}/seed${seed}
