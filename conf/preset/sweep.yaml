# @package _global_
# Sweep scale: the full 6 tasks x 4 planners x 10 seeds in under 45 minutes on 2 CPU
# cores (python -m experiments.sweep, n_jobs=2, workers=1 per run).
# Rope: the paper's own budget (41 particles, 200 samples, 20 elites, 30 iterations).
# Cloth: a 24 x 24 grid (576 particles instead of 8100 / 10 000; below 24 the three-layer
# reflective / underneath z-folds no longer hold when settled, tests/test_sim_folds.py)
# and a small CEM budget, 12 samples x 5 iterations per subgoal. Sized while a cloth
# rollout (15 actions x 8 steps) took ~0.4 s on one thread (tethers on); with tethers off
# (c8bb33d) it takes ~0.09 s and the whole sweep took 14.2 min at 7ba94ca (RESULTS.md), so
# population 24 / elites 3 / iterations 10 would fill the 45 minutes.
# Every CEM planner of a task gets the same population x iterations rollouts.
preset_name: sweep
task:
  dim: 24          # cloth side (ignored by rope tasks)
planner:
  budget:
    rope: {population: 200, elites: 20, iterations: 30}
    cloth: {population: 12, elites: 2, iterations: 5}
  cem:
    iterations: ${planner.budget.${task.kind}.iterations}
