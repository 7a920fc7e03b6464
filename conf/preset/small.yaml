# @package _global_
# Laptop scale: the paper's cloth size on a 40 x 40 grid (as preset=sweep), 64 samples x 15
# iterations with iCEM's sampler for the cloth; rope tasks keep their size.
preset_name: small
task:
  dim: 40          # cloth side in particles (ignored by rope tasks); the side in metres is kept
planner:
  budget:
    rope: {population: 100, elites: 10}
    cloth: {population: 64, elites: 8, sampler: icem}
  cem:
    # 15 for both kinds; ++planner.budget.<kind>.iterations sets one kind's (base/cem.yaml)
    iterations: ${oc.select:planner.budget.${task.kind}.iterations,15}
