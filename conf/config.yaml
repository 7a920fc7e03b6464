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
goal_file: null      # task=custom: npz with rest_q (N,3), goal_q (N,3), optional faces (F,3)
start_file: null     # task=custom: optional npz with start_q (N,3); default rest_q
gif: true            # write plan.gif
progress: true       # tqdm bar per CEM iteration
resume: true         # skip if the run dir already holds results.json of this same config

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${task.name}/${planner.name}/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${task.name}/${planner.name}/seed${seed}
