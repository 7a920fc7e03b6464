"""Warp kernels of kp-warp, grouped by domain, each with a Python launcher beside it.

Layout: a population of B instances of one object is stored as ``wp.array2d`` of shape
(B, N) (instances x particles) over one shared topology; kernels launch with
``dim=(B, N)`` (per particle) or ``dim=B`` (per instance).

Modules:
    springs: stretch / shear / bend distance constraints (position-based, Jacobi).
    springs_soa: the grid springs over flat x / y / z arrays, the CPU's vectorised path
        (bit-identical to springs' fused kernel; launched with dim = B * N).
    integration: prediction under gravity and damping, velocity update.
    contact: ground plane with friction, particle self-collision over a hash grid.
    picking: the held (kinematic) particle of each instance.
    costs: differentiable per-instance reductions used by gradient planners.
    geometry: closest points on a triangle mesh (the Hausdorff error of Alg. 1).
    step_fused: a whole sim step of a small grid object (the rope) in one dim = B launch,
        bit-identical to the solver's per-substep launches (CPU, forward only).
"""
