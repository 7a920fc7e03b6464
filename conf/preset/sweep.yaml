# @package _global_
# Sweep scale: the full 6 tasks x 4 planners x 10 seeds in about 45 minutes on 2 CPU
# cores (python -m experiments.sweep, n_jobs=2, workers=1 per run).
# Rope: the paper's own budget (41 particles, 200 samples, 20 elites, 30 iterations).
# Cloth: a 16 x 16 grid (256 particles instead of 8100 / 10 000) and a smaller CEM budget;
# every CEM planner of a task gets the same population x iterations rollouts.
preset_name: sweep
task:
  dim: 16          # cloth side (ignored by rope tasks)
planner:
  budget:
    rope: {population: 200, elites: 20, iterations: 30}
    cloth: {population: 24, elites: 3, iterations: 10}
  cem:
    iterations: ${planner.budget.${task.kind}.iterations}
