"""experiments.bench.roofline: its launch counts are the solver's, and it runs end to end."""

import math

import numpy as np
import pytest


@pytest.mark.parametrize("soa", [True, False])
def test_roofline_counts_the_launches_the_solver_makes(monkeypatch, soa):
    """The roofline's launches per substep against a counted Solver.step of the paper's
    cloth settings, on the default vectorised spring path and on the fused one, so that a
    change of schedule (contacts every k-th substep, another spring path) cannot leave the
    roofline's sums behind."""
    import warp as wp

    from experiments.bench.roofline import step_counts
    from kp_warp.kernels import contact, integration, springs, springs_soa
    from kp_warp.sim.model import build_cloth
    from kp_warp.sim.solver import Solver, cloth_solver_config
    from kp_warp.sim.state import Control, State

    model = build_cloth(12, 12)  # above ALL_PAIRS_MAX: the solver launches, not the one-launch step
    config = cloth_solver_config(soa_springs=soa)
    seen = {}
    for module, name, key in ((integration, "launch_integrate", "integrate_particles"),
                              (springs, "launch_solve_springs_fused", "solve_grid_springs_fused"),
                              (springs_soa, "launch_solve_springs_soa", "springs_soa"),
                              (contact, "launch_self_collision", "self_collision"),
                              (integration, "launch_update_velocities", "update_velocities")):
        def counted(*args, _f=getattr(module, name), _k=key, **kwargs):
            seen[_k] = seen.get(_k, 0) + 1
            return _f(*args, **kwargs)
        monkeypatch.setattr(module, name, counted)
    s0 = State.from_numpy(model.rest_q_np[None], "cpu")
    s1 = State.zeros(1, model.particle_count, "cpu")
    Solver(model, config).step(s0, s1, Control.zeros(1, "cpu"), 0.01)
    wp.synchronize()
    counts = step_counts(model, config)["kernels"]
    assert ("springs_soa" in seen) == soa and ("solve_grid_springs_fused" in seen) != soa
    assert {k: r["launches"] * config.substeps for k, r in counts.items()} == seen


def test_roofline_runs_quick():
    """The quick run prints its JSON with every limit and the paper iteration at each."""
    from experiments.bench.roofline import main

    out = main(["quick=true"])
    assert out["dim"] == 12 and set(out["achieved"]) == {"1", "2"}
    sub = out["counts"]["substep"]
    assert sub["flops"] > 0 and sub["bytes"] > 0
    limits = out["limits_particle_substeps_per_s"]
    assert "memory" in limits and all(v > 0 and math.isfinite(v) for v in limits.values())
    assert set(out["paper_iteration_s_on_2_cores"]) == set(limits) | {"achieved"}
    assert np.isfinite(out["step_s"]["median"]) and out["machine"]["load_average"] is not None
