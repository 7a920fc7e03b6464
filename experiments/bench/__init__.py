"""Benchmarks: each prints its figures, then one line of JSON (the last line).

    python -m experiments.bench.sim        the cloth and rope steps, CEM iterations, cores, start-up
    python -m experiments.bench.roofline   the cloth step's flops and bytes against one core's peaks
    python -m experiments.bench.simplify   Alg. 1 on the six goals (and pymeshlab, if installed)
    python -m experiments.bench.layers     layer order of the settled goals and the one-pick fold per grid
    python -m experiments.bench.grad       CEM against CEM + gradient refinement
    python -m experiments.bench.ik         the Panda IK per waypoint
    python -m experiments.bench.newton     kp-warp against Newton's cloth solvers (the bench extra)

Speed figures are taken on a shared machine: compare ratios within one run only. Shared
timing and machine helpers are in :mod:`experiments.bench.timing`.
"""
