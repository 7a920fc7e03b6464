# @package _global_
# Smoke tests: seconds per run. Not for results.
preset_name: tiny
task:
  dim: 12
  horizon: 6
  settle_steps: 30
planner:
  budget:
    rope: {population: 8, elites: 2}
    cloth: {population: 8, elites: 2}
  cem:
    iterations: 2
