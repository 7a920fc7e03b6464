# @package _global_
# Laptop scale: a 30 x 30 cloth and smaller populations; rope tasks keep their size.
preset_name: small
task:
  dim: 30          # cloth side (ignored by rope tasks)
planner:
  budget:
    rope: {population: 100, elites: 10}
    cloth: {population: 64, elites: 8}
  cem:
    iterations: 15
