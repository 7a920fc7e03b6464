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
