# What every CEM planner shares (cem_simple, cem_original, cem_random, cem_grad pull it in
# through their defaults list; it sits in base/ so that it is not a planner of its own).
#
# Per-object budgets live in one place, `planner.budget.<kind>` (kind: rope or cloth, the
# task's): population, elites, iterations, sampler and warm_start. The planner reads
# `planner.cem.*` and `planner.warm_start`, which resolve from the budget of the task's kind;
# iterations, sampler and warm_start fall back to 30, paper and none where the budget does
# not name them. Presets (conf/preset/) set their budgets here too. On the command line use
# `++planner.budget.cloth.iterations=5` (`++` adds the key where a preset does not set it).
# Paper numbers: rope 200 samples / 20 elites, cloth 333 / 33, 30 iterations.
# docs/configuration.md has the table.
_target_: kp_warp.pipeline.PlannerSpec
name: ???          # each planner file names itself
candidates: key    # key | all | random: what CEM picks among
budget:
  rope: {population: 200, elites: 20}
  cloth: {population: 333, elites: 33}
cem:
  _target_: kp_warp.planners.CEMConfig
  population: ${planner.budget.${task.kind}.population}
  elites: ${planner.budget.${task.kind}.elites}
  iterations: ${oc.select:planner.budget.${task.kind}.iterations,30}
  init_var: 0.5
  elitism: true
  cost_mode: final   # final (Eq. 2) | best_step (authors' code)
  # sampler: paper (white noise: the authors' CEM) | icem (noise coloured along the horizon,
  # 1/f^beta, and elite memory; Pinneri et al. 2020). The four keys below, when null, take
  # the sampler's values.
  sampler: ${oc.select:planner.budget.${task.kind}.sampler,paper}
  noise_beta: null        # spectral exponent of the noise along the horizon (paper 0, icem 2.5)
  keep_elites: null       # fraction of the last elites carried into the next population (paper 0, icem 0.3)
  population_decay: null  # gamma: iteration i draws population / gamma^i samples (both 1)
  mean_last: null         # the last iteration also evaluates the mean (both false)
  pick_segment: 1         # S > 1: the pick value is redrawn once per S actions (1: noised like the deltas)
  stop_cost: null         # metres: stop planning after the first iteration whose best cost is at most this (null: all iterations)
simplify: {}         # reduce_action_space overrides, e.g. {threshold: 0.01}
mode: open_loop     # open_loop (the paper) | mpc: replan every replan_every actions from the state reached
replan_every: null  # K, actions executed between replans (mode=mpc)
model: full         # full: plan on the task's object | coarse: on a coarse_dim x coarse_dim cloth of the same size (cloth tasks)
coarse_dim: null    # M, the coarse cloth's side in particles (model=coarse; >= 4, below the task's)
fine_iterations: 0  # model=coarse: CEM iterations on the task's own cloth after each coarse plan, warm-started from it (0: none)
reextract: false    # mode=mpc over key particles: at each replan the reached state's own key particles join the candidates
warm_start: ${oc.select:planner.budget.${task.kind}.warm_start,none}   # none: the first CEM mean is 0 (the paper) | scripted: start from the scripted policy over these candidates
