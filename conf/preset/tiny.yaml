# @package _global_
# Smoke tests: seconds per run. Not for results.
preset_name: tiny
task:
  dim: 12          # a 0.56-0.62 m cloth of 12 x 12 particles: smoke tests only, not a calibrated resolution
  horizon: 6
  settle_steps: 30
planner:
  budget:
    rope: {population: 8, elites: 2}
    cloth: {population: 8, elites: 2}
  cem:
    # 2 for both kinds; ++planner.budget.<kind>.iterations sets one kind's (base/cem.yaml)
    iterations: ${oc.select:planner.budget.${task.kind}.iterations,2}
