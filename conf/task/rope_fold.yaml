# docs/paper.md task: rope_fold. Object: 41-particle rope, 0.5 m.
_target_: kp_warp.tasks.make_task
name: rope_fold
kind: rope
dim: null
horizon: 20          # actions T
action_repeat: 2     # sim steps per action
settle_steps: 100    # sim steps to settle the goal / crumpled start
rope_metric: index   # index (Eq. 2) | bipartite (Hungarian)
start_seed: 0
solver: {}           # SolverConfig overrides
