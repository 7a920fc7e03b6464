# @package _global_
# Laptop scale at the paper's cloth size, with a planner that folds.
# Rope: the paper's own budget and sampler (41 particles, 200 samples, 20 elites, 30
# iterations): every CEM planner straightens and folds it there.
# Cloth: the paper's cloth (0.556 m diagonal task, 0.619 m the others) on a 40 x 40 grid
# instead of 90 x 90 / 100 x 100: 14-16 mm spacing, with the masses, bending, spring solve
# and contact distance of that resolution (make_task; docs/sim.md "Coarser cloths" and
# "Layers on coarse grids"). At 40 x 40 these meet every fidelity bound but the mean
# strain, 2.4% against 2% (a known failure in tests/test_sim_fidelity.py), and the folded
# layers lie on, not in, the layers below (tests/test_sim_folds.py).
# The cloth is planned with iCEM's sampler (coloured noise + elite memory; docs/planners.md)
# at 100 samples x 10 iterations per subgoal, 10 elites: 1000 rollouts, a few minutes per
# subgoal on 2 cores. The paper's sampler folded no diagonal cloth at this budget
# (RESULTS.md, docs/results/sampler.md): `planner.budget.cloth.sampler=paper` brings it back.
# Each cloth CEM plan starts from the scripted policy over its own candidates
# (planner.budget.cloth.warm_start=scripted, docs/planners.md "Warm start"): from mean 0
# every planner failed the side fold at this budget. `planner.budget.cloth.warm_start=none`
# starts from mean 0, as the paper.
# A full 240-run sweep at this budget takes many hours: docs/sweep.md says how to cut it.
preset_name: sweep
task:
  dim: 40          # cloth side in particles (ignored by rope tasks); the side in metres is kept
planner:
  budget:
    rope: {population: 200, elites: 20, iterations: 30}
    cloth: {population: 100, elites: 10, iterations: 10, sampler: icem, warm_start: scripted}
