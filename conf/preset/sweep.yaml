# @package _global_
# Sweep scale: the full 6 tasks x 4 planners x 10 seeds in about an hour on 2 CPU cores
# (python -m experiments.sweep, n_jobs=2, workers=1 per run).
# Rope: the paper's own budget (41 particles, 200 samples, 20 elites, 30 iterations).
# Cloth: the paper's cloth (0.556 m diagonal task, 0.619 m the others) on a 40 x 40 grid
# instead of 90 x 90 / 100 x 100: 14-16 mm spacing, with the masses, bending and spring
# solve of that resolution (make_task; docs/sim.md "Coarser cloths"). At 40 x 40 these
# meet every fidelity bound but two: mean strain 2.5% against 2%, and the fixed half moves
# 5.04 mm against 5 mm (a known failure in tests/test_sim_fidelity.py). A 15-action cloth rollout
# then takes about 0.5 s on one core, so the CEM budget is small: 20 samples x 4
# iterations per subgoal, the same for every CEM planner of a task.
preset_name: sweep
task:
  dim: 40          # cloth side in particles (ignored by rope tasks); the side in metres is kept
planner:
  budget:
    rope: {population: 200, elites: 20, iterations: 30}
    cloth: {population: 20, elites: 3, iterations: 4}
  cem:
    iterations: ${planner.budget.${task.kind}.iterations}
