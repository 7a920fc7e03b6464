"""Model mismatch: the model a plan is executed on, when it is not the one it was made on.

A plan is made on the task's :class:`~kp_warp.sim.model.Model` and
:class:`~kp_warp.sim.solver.SolverConfig`; :func:`execution_model` builds the pair it is
executed on from a :class:`Mismatch`, so that one can ask how much a plan relies on the
planning model being exact.

What a scale means in this solver. A spring family is either position based (XPBD
compliance 0; stiffness k in [0, 1], the fraction of the violation removed per
iteration) or compliant (compliance alpha > 0 in m/N, the inverse of a physical stiffness;
its k is then a switch, 1). Scaling a family's stiffness by s is therefore
:func:`scale_springs`:

- compliant (alpha > 0): alpha -> alpha / s, k kept: the physical stiffness 1 / alpha
  scales by s exactly. The cloth's bend springs are of this kind;
- position based (alpha = 0): k -> min(k s, 1): k cannot exceed 1 (a full projection), so
  a scale above 1 saturates there (the cloth's stretch 0.8 at s >= 1.25). The cloth's
  stretch and shear springs and all the rope's springs are of this kind.

Masses: every inverse mass is divided by ``mass_scale``; pinned particles (inverse mass 0)
stay pinned. With a kinematic picker only mass ratios and compliance x mass enter the
position-based solve, so a uniform mass scale acts only through the compliant springs:
on a cloth it softens the bend springs against gravity; on the rope (no compliant
springs) it changes nothing.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from kp_warp.sim.model import Model
from kp_warp.sim.solver import SolverConfig

PERTURBED = ("stretch", "bend", "mass", "friction")
"""What ``Mismatch.perturb`` scales, in the order the seeded draws are taken."""


@dataclass(frozen=True)
class Mismatch:
    """How the execution model differs from the planning one. The defaults are no mismatch.

    Attributes:
        solver: SolverConfig field overrides for execution, e.g. ``{"friction": 0.5}``
            (ground friction coefficient). They replace the planning solver's values.
        stretch_scale: multiplies the stiffness of the stretch and shear springs (> 0;
            :func:`scale_springs`).
        bend_scale: multiplies the stiffness of the bend springs (> 0).
        mass_scale: multiplies every particle's mass (> 0).
        perturb: sigma of a seeded log-normal perturbation for sweeps (>= 0; 0 for none).
            Stretch, bend, mass and ground friction are each further multiplied by
            exp(z), z ~ N(0, perturb), four draws in :data:`PERTURBED` order from
            ``numpy.random.default_rng(perturb_seed)``. Friction is perturbed after the
            ``solver`` overrides.
        perturb_seed: seed of those draws.
    """

    solver: dict = field(default_factory=dict)
    stretch_scale: float = 1.0
    bend_scale: float = 1.0
    mass_scale: float = 1.0
    perturb: float = 0.0
    perturb_seed: int = 0

    def __post_init__(self):
        known = {f.name for f in dataclasses.fields(SolverConfig)}
        unknown = sorted(set(self.solver) - known)
        if unknown:
            raise ValueError(f"execute.solver has unknown SolverConfig fields {unknown}; expected some of "
                             f"{sorted(known)}")
        for name in ("stretch_scale", "bend_scale", "mass_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"execute.{name} must be a finite number > 0, got {v!r}")
        p = self.perturb
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not np.isfinite(p) or p < 0:
            raise ValueError(f"execute.perturb must be a finite number >= 0 (a log-normal sigma), got {p!r}")
        s = self.perturb_seed
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ValueError(f"execute.perturb_seed must be an integer >= 0, got {s!r}")

    @property
    def active(self) -> bool:
        """Whether execution differs from planning at all."""
        return bool(self.solver) or self.perturb > 0 or any(
            getattr(self, n) != 1.0 for n in ("stretch_scale", "bend_scale", "mass_scale"))

    def factors(self) -> dict[str, float]:
        """The multipliers applied, perturbation included: {"stretch", "bend", "mass",
        "friction"} (friction multiplies the ground friction after the overrides)."""
        z = np.zeros(len(PERTURBED))
        if self.perturb > 0:
            z = np.random.default_rng(self.perturb_seed).normal(0.0, self.perturb, len(PERTURBED))
        base = (self.stretch_scale, self.bend_scale, self.mass_scale, 1.0)
        return {name: float(b * np.exp(dz)) for name, b, dz in zip(PERTURBED, base, z)}

    def record(self) -> dict:
        """The settings and the factors they come to, for results.json."""
        return {"active": self.active, "solver": dict(self.solver), "stretch_scale": self.stretch_scale,
                "bend_scale": self.bend_scale, "mass_scale": self.mass_scale, "perturb": self.perturb,
                "perturb_seed": self.perturb_seed, "factors": self.factors()}


def scale_springs(stiffness, compliance, scale) -> tuple[np.ndarray, np.ndarray]:
    """Spring stiffness scaled by ``scale`` (the module docstring's rule), elementwise.

    Args:
        stiffness: (...) position-based stiffness in [0, 1].
        compliance: (...) XPBD compliance, m/N.
        scale: (...) or scalar, > 0.

    Returns:
        (stiffness, compliance), float64: compliant springs get compliance / scale, the
        others stiffness x scale clipped to 1.
    """
    k = np.asarray(stiffness, dtype=np.float64)
    a = np.asarray(compliance, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)
    soft = a > 0.0
    return np.where(soft, k, np.minimum(k * s, 1.0)), np.where(soft, a / s, a)


def perturbed_model(model: Model, stretch_scale: float = 1.0, bend_scale: float = 1.0,
                    mass_scale: float = 1.0) -> Model:
    """A copy of ``model`` with its springs stiffened by ``stretch_scale`` (stretch and
    shear) and ``bend_scale`` (bend), and its masses multiplied by ``mass_scale``.

    Every view is rebuilt from one set of values, so they agree: the per-spring arrays
    (``spring_stiffness``, ``spring_compliance``), their CSR copies (``adj_stiffness``,
    ``adj_compliance``, through ``adj_spring`` as :func:`~kp_warp.sim.model.build_model`
    makes them), the grid record (``grid_springs``), and both inverse-mass arrays. A grid
    model's family values come from its grid record (float64, as ``build_cloth`` and
    ``build_rope`` were given them), so a scaled grid model equals the one those builders
    make from the scaled parameters. Topology arrays are shared with ``model``.

    Raises:
        ValueError: a scale that is not > 0, or a model whose grid record and spring
            arrays disagree.
    """
    for name, v in (("stretch_scale", stretch_scale), ("bend_scale", bend_scale), ("mass_scale", mass_scale)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    family = np.array([stretch_scale, stretch_scale, bend_scale])   # spring kinds 0 stretch, 1 shear, 2 bend
    kinds = model.spring_kind.astype(np.int64)
    k_old, a_old = model.spring_stiffness.numpy(), model.spring_compliance.numpy()
    grid = model.grid_springs
    if grid is not None:
        gk, ga = np.asarray(grid.stiffness, np.float64), np.asarray(grid.compliance, np.float64)
        if not (np.array_equal(gk[kinds].astype(np.float32), k_old)
                and np.array_equal(ga[kinds].astype(np.float32), a_old)):
            raise ValueError("the model's grid_springs and spring arrays disagree; cannot scale it consistently")
        gk, ga = scale_springs(gk, ga, family)
        grid = dataclasses.replace(grid, stiffness=tuple(map(float, gk)), compliance=tuple(map(float, ga)))
        k, a = gk[kinds], ga[kinds]
    else:
        k, a = scale_springs(k_old, a_old, family[kinds])
    k, a = k.astype(np.float32), a.astype(np.float32)
    adj = model.adj_spring.numpy()
    inv_mass = (model.inv_mass_np.astype(np.float64) / mass_scale).astype(np.float32)
    with wp.ScopedDevice(model.device):
        return dataclasses.replace(
            model,
            spring_stiffness=wp.array(k), spring_compliance=wp.array(a),
            adj_stiffness=wp.array(k[adj]), adj_compliance=wp.array(a[adj]),
            inv_mass=wp.array(inv_mass), inv_mass_np=inv_mass,
            grid_springs=grid,
        )


def execution_model(model: Model, solver: SolverConfig, mismatch: Mismatch) -> tuple[Model, SolverConfig]:
    """The model and solver settings a plan made on (``model``, ``solver``) is executed on.

    Without a mismatch (``mismatch.active`` False) these are ``model`` and ``solver``
    themselves, so execution is bit for bit the planning model's.
    """
    if not mismatch.active:
        return model, solver
    f = mismatch.factors()
    out_model = perturbed_model(model, f["stretch"], f["bend"], f["mass"])
    out_solver = dataclasses.replace(solver, **mismatch.solver)
    out_solver = dataclasses.replace(out_solver, friction=out_solver.friction * f["friction"])
    return out_model, out_solver
