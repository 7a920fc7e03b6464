"""The settled-goal cache key: the same inputs give the same path; a changed model
parameter, solver setting or kernel source gives another."""

import numpy as np
import warp as wp

from kp_warp.sim.model import build_cloth, build_rope
from kp_warp.sim.solver import SolverConfig
from kp_warp.tasks import tasks as T

wp.config.quiet = True
KEY = {"task": "rope_fold", "what": "goal"}


def _path(model, solver=None, code="c0", q=None):
    q = model.rest_q_np if q is None else q
    return T.goal_cache_path(KEY, model, solver or SolverConfig(), q, 100, code=code)


def test_same_inputs_same_path():
    assert _path(build_rope(11)) == _path(build_rope(11))
    assert _path(build_cloth(4, 4)) == _path(build_cloth(4, 4))


def test_model_parameters_change_the_path():
    base = _path(build_rope(11))
    assert _path(build_rope(11, stretch=0.5)) != base            # through the builder
    m = build_rope(11)
    k = m.spring_stiffness.numpy()
    k[3] *= 0.5
    m.spring_stiffness = wp.array(k, device=m.device)             # one spring, directly
    assert _path(m) != base
    m = build_rope(11)
    m.gravity = (0.0, -9.81, 0.0)
    assert _path(m) != base
    m = build_rope(11)
    m.particle_radius *= 2
    assert _path(m) != base


def test_solver_steps_and_start_change_the_path():
    m = build_rope(11)
    base = _path(m)
    assert _path(m, SolverConfig(iterations=7)) != base
    assert _path(m, q=m.rest_q_np + [0.0, 0.01, 0.0]) != base


def test_kernel_source_changes_the_path(tmp_path):
    m = build_rope(11)
    assert _path(m, code="c0") != _path(m, code="c1")
    # the default digest reads the kernels package and the solver
    names = {p.name for p in T.code_files()}
    assert {"springs.py", "contact.py", "integration.py", "solver.py"} <= names
    a, b = tmp_path / "springs.py", tmp_path / "solver.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    before = T.code_digest([a, b])
    assert T.code_digest([a, b]) == before
    a.write_text("x = 2\n")
    assert T.code_digest([a, b]) != before
    assert T.goal_cache_path(KEY, m, SolverConfig(), m.rest_q_np, 100) == _path(m, code=T.code_digest())
