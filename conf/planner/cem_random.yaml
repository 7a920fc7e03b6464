# CEM over random particles. Paper numbers: rope 200 samples / 20 elites, cloth 333 / 33, 30 iterations.
_target_: kp_warp.pipeline.PlannerSpec
name: cem_random
candidates: random
budget:
  rope: {population: 200, elites: 20}
  cloth: {population: 333, elites: 33}
cem:
  _target_: kp_warp.planners.CEMConfig
  population: ${planner.budget.${task.kind}.population}
  elites: ${planner.budget.${task.kind}.elites}
  iterations: 30
  init_var: 0.5
  elitism: true
  cost_mode: final   # final (Eq. 2) | best_step (authors' code)
simplify: {}         # reduce_action_space overrides, e.g. {threshold: 0.01}
mode: open_loop     # open_loop (the paper) | mpc: replan every replan_every actions from the state reached
replan_every: null  # K, actions executed between replans (mode=mpc)
model: full         # full: plan on the task's object | coarse: on a coarse_dim x coarse_dim cloth of the same size (cloth tasks)
coarse_dim: null    # M, the coarse cloth's side in particles (model=coarse; >= 4, below the task's)
