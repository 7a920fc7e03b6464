"""Position-based solver (small-step XPBD, Jacobi) for the batched rope and cloth.

Why this solver (measurements in docs/sim.md and docs/performance.md): FleX, which the paper used, is position
based; a position-based step stays stable at the 0.01 s control step with a few substeps,
where semi-implicit Euler on stiff springs needs many tiny ones. Jacobi iterations keep
every kernel a per-particle gather: deterministic, no atomics, differentiable under
``wp.Tape``, and the same kernels run on CPU and CUDA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from kp_warp.kernels import contact, integration, springs, springs_soa, step_fused
from kp_warp.geometry import CLOTH_SPACING
from kp_warp.sim.model import XPBD_CLOTH_COMPLIANCE, Model, cloth_material_parameters, cloth_resolution_parameters
from kp_warp.sim.state import Control, State


@dataclass
class SolverConfig:
    """Solver settings.

    Attributes:
        substeps: substeps per sim step.
        iterations: Jacobi constraint iterations per substep.
        relaxation: over-relaxation omega of the averaged Jacobi update (1 to 2).
        damping: velocity damping, 1/s.
        friction: ground friction coefficient.
        self_collision: particle-particle contacts on or off.
        collision_distance: minimum distance between non-neighbouring particles, metres.
        collision_exclusion: rest distance below which two particles never collide, metres.
        collision_margin: extra query radius, as a fraction of the distance (the grid is
            rebuilt from the current positions before every self-collision pass).
        collision_relaxation: scale of the self-collision push, (0, 1].
        fused_springs: on the CPU, run a grid model's spring iterations in one launch
            per substep (:func:`kernels.springs.solve_grid_springs_fused`); same result.
        soa_springs: on the CPU, run a cloth grid's spring iterations over flat x / y / z
            arrays that the compiler vectorises (:mod:`kernels.springs_soa`,
            :func:`uses_soa_springs`); bit-identical to the fused kernel, 5-6x faster
            (docs/sim.md, "The vectorised spring path"). Takes precedence over
            ``fused_springs``.
        fused_step: on the CPU, run a whole step of a small grid object (at most
            ``kernels.contact.ALL_PAIRS_MAX`` particles: the rope) in one launch, one
            thread per instance (:mod:`kernels.step_fused`, :func:`uses_fused_step`);
            bit-identical to the per-substep launches.
        particle_friction: Coulomb friction between colliding particles (FleX's
            "particle friction"; 1.0 in the authors' cloth scenes).
        collision_every: run self-collision every k-th substep (and always on the last).
        tethers: long-range attachments to the held and pinned particles after the spring
            iterations of every substep (:func:`kernels.springs.solve_tethers`).
    """

    substeps: int = 4
    iterations: int = 4
    relaxation: float = 1.5
    damping: float = 1.0
    friction: float = 0.75
    self_collision: bool = True
    collision_distance: float = 0.006
    collision_exclusion: float = 0.015
    collision_margin: float = 0.05
    collision_relaxation: float = 0.5
    particle_friction: float = 0.0
    fused_springs: bool = True
    soa_springs: bool = True
    fused_step: bool = True
    collision_every: int = 1
    tethers: bool = True

    def __post_init__(self):
        if self.substeps < 1 or self.iterations < 1:
            raise ValueError(f"substeps and iterations must be >= 1, got {self.substeps}, {self.iterations}")


def uses_soa_springs(model: Model, config: SolverConfig) -> bool:
    """Whether forward steps of ``model`` run the vectorised flat-array springs
    (:mod:`kernels.springs_soa`): on the CPU, for a cloth grid (more than one row), when
    ``config.soa_springs``. A rope (a 1 x n grid) keeps the fused kernel: its launches hold
    a few thousand particles, the rope iteration measured no faster on the flat path (0.18 s
    both ways, docs/sim.md), and its cold start then skips that module's compile."""
    g = model.grid_springs
    return (config.soa_springs and g is not None and g.rows > 1 and str(model.device).startswith("cpu"))


def uses_fused_step(model: Model, config: SolverConfig) -> bool:
    """Whether forward steps of ``model`` run as one launch (:mod:`kernels.step_fused`): on
    the CPU, for a grid model (``model.grid_springs``, a rope is a 1 x n grid) of at most
    ``kernels.contact.ALL_PAIRS_MAX`` particles, when ``config.fused_step``. Such an object
    is too small for its (B, N) launches to pay for themselves: the rope's step took 15 of
    them (docs/sim.md, "The rope's step in one launch")."""
    return (config.fused_step and model.grid_springs is not None and model.particle_count <= contact.ALL_PAIRS_MAX
            and str(model.device).startswith("cpu"))


def rope_solver_config(**overrides) -> SolverConfig:
    """Recommended rope settings (docs/sim.md): FleX's 2 substeps x 4 iterations, friction
    1.0, all-pairs self-collision at 0.015 m once per sim step, tethers to the held end."""
    values = dict(substeps=2, iterations=4, relaxation=1.5, damping=1.0, friction=1.0,
                  self_collision=True, collision_distance=0.015, collision_exclusion=0.015,
                  collision_relaxation=1.0, collision_every=2, tethers=True)
    values.update(overrides)
    return SolverConfig(**values)


COARSE_CLOTH_SOLVE = {
    # spacing from (m) -> Jacobi solve per 0.01 s step (docs/sim.md, "Coarser cloths")
    0.010: dict(substeps=12, iterations=1, relaxation=1.8, collision_every=4),
    0.019: dict(substeps=8, iterations=1, relaxation=1.65, collision_every=4),
}
"""The spring solve of a cloth coarser than the paper's grid, by spacing band.

A Jacobi solve does not converge across a fine grid within a step, and the cloth the
fidelity scenarios pass at 6.25 mm is that solve: 16 x 4 iterations on 90 particles a side
give it its few per cent of stretch under the picker. The same solve on a 40 x 40 grid of
the same size converges, the cloth is then near inextensible, a carried flap is pulled
taut in the air instead of draping onto the cloth, and it overshoots where it is put down
(released corner 38 mm, one-pick fold 0.057 m). Fewer iterations per step give the coarse
grid the fine one's stretch back; the counts were measured with the fidelity scenarios at
36, 40 and 44 particles a side (12.6-15.9 mm) and 25 (23 mm): tests/test_sim_fidelity.py.
Contacts every 4th substep, as on the fine grid, since the contact distance comes from the
spacing (:func:`cloth_contact_distance`): every 3rd, measured when the 8 mm distance let the
flap fall through the cloth, then left the 40 x 40 carry's released corner moving 13.5 mm
(7.7 mm at every 4th; docs/sim.md, "Layers on coarse grids")."""


CLOTH_THICKNESS = 0.008
"""The cloth's contact distance on the paper's grid, metres: the least distance between two
non-neighbouring particles, so two resting layers lie this far apart."""

CONTACT_CLEARANCE = math.sqrt(CLOTH_THICKNESS**2 - 0.5 * CLOTH_SPACING**2)
"""How far above the layer below a particle rests over the middle of one of that layer's
cells on the paper's grid, metres (6.7 mm): :func:`cloth_contact_distance` keeps it."""


def cloth_contact_distance(spacing: float | None, clearance: float | None = None) -> float:
    """Contact distance, metres, of a cloth grid of ``spacing`` metres (None: the paper's):
    max(:data:`CLOTH_THICKNESS`, sqrt(spacing^2 / 2 + clearance^2)), the clearance
    :data:`CONTACT_CLEARANCE` unless given (``experiments.bench.layers distance=cell:H``).

    The contacts are between particles, so a layer is a lattice with holes: a particle above
    the middle of a square cell is s / sqrt(2) from its four corners. With the paper's 8 mm
    on a 40 x 40 grid at the paper's size (14-16 mm spacing) a folded layer fell through
    the one beneath it: on the settled side fold every particle ended in the lower layer's
    plane. At this distance a particle over a cell's centre rests as high above the lower
    layer as on the paper's grid, 6.7 mm, so the rule gives 8 mm at 6.25 mm and keeps 8 mm
    on finer grids (docs/sim.md, "Layers on coarse grids")."""
    if clearance is not None:
        s = CLOTH_SPACING if spacing is None else spacing
        return max(CLOTH_THICKNESS, math.sqrt(0.5 * s * s + clearance * clearance))
    if spacing is None or spacing <= CLOTH_SPACING:
        return CLOTH_THICKNESS
    return math.sqrt(0.5 * spacing * spacing + CONTACT_CLEARANCE**2)


XPBD_SOFTNESS = 16.0
"""The ``"xpbd"`` cloth's substep rule: the least ratio alpha / (h^2 w) of a spring's
compliance over the substep h to a particle's inverse mass w. Above about 8 (the springs a
particle has) the Jacobi average no longer dilutes the corrections
(:func:`kernels.springs.compliant_count`), so the step integrates the springs' forces and more
substeps change the answer less and less: on the 20 x 20 carry with contacts off, 9 / 18 / 36
/ 72 substeps stretched it 2.45 / 2.39 / 2.35 / 2.32% on average, where the rigid Jacobi
springs' 8 / 16 / 32 gave 1.83 / 0.93 / 0.55% (docs/sim.md, "One material at every grid")."""

XPBD_CONTACT_INTERVAL = 0.00075
"""Time that sets the self-collision cadence of the ``"xpbd"`` cloth, seconds: a pass every
k-th substep, the largest k (at least 1) with k substeps within it, so passes are this far
apart or one substep apart where a substep is longer (20-30 particles a side). A
contact pass moves the particles it separates within one substep, and the next velocity
update turns that push into a velocity. On the compliant 40 x 40 carry, passes 24 or 32
substeps apart (2.5 ms) blew it up (mean strain 17-59%); its released corner moved 4-6 mm
with a pass every substep and 14-31 mm with one every 2nd to 12th substep. At the paper's
40 substeps the released corner's motion is not monotone in the cadence (100 x 100: 31.5,
11.5, 2.7 and 1.5 mm with a pass every 1st, 2nd, 3rd and 4th substep; 90 x 90: 6.1, 9.6 and
13.4 mm every 2nd, 3rd and 4th), so this interval is fitted to the grid sweep
(docs/sim.md): a pass every substep up to 40 x 40, every 2nd at 60 x 60 (mean strain 2.04%
every substep, 1.94% every 2nd) and every 3rd at 90 and 100 particles a side."""


def xpbd_cloth_substeps(spacing: float | None = None, dt: float = 0.01) -> tuple[int, int]:
    """Substeps per ``dt`` s step and the self-collision cadence of the ``"xpbd"`` cloth of
    grid ``spacing`` metres (None: the paper's 6.25 mm): the fewest substeps with
    alpha / (h^2 w) >= :data:`XPBD_SOFTNESS` (w the inverse mass of
    :func:`kp_warp.sim.model.cloth_resolution_parameters`, alpha
    :data:`kp_warp.sim.model.XPBD_CLOTH_COMPLIANCE`), and contacts every k-th substep, the
    largest k (at least 1) with k h <= :data:`XPBD_CONTACT_INTERVAL`.

    With mass per area kept, w grows as 1 / s^2, so the substeps grow as 1 / s: 9 at 20 x 20
    on the paper's diagonal cloth, 18 at 40 x 40, 40 at 90 x 90.

    Returns:
        (substeps, collision_every).
    """
    w = cloth_resolution_parameters(CLOTH_SPACING if spacing is None else spacing)["inv_mass"]
    h_max = math.sqrt(XPBD_CLOTH_COMPLIANCE / (w * XPBD_SOFTNESS))
    substeps = max(1, math.ceil(dt / h_max - 1e-9))
    every = max(1, int(XPBD_CONTACT_INTERVAL / (dt / substeps) + 1e-9))
    return substeps, every


def cloth_solver_config(spacing: float | None = None, material: str = "jacobi", **overrides) -> SolverConfig:
    """Recommended cloth settings (docs/sim.md) for a grid of ``spacing`` metres (None: the
    paper's 6.25 mm); coarser grids take :data:`COARSE_CLOTH_SOLVE`'s solve for their band,
    and every grid the contact distance of its spacing (:func:`cloth_contact_distance`:
    8 mm up to 6.25 mm, 12-13 mm at 40 x 40 on the paper's cloth).

    At the paper's spacing: small steps, 16 substeps x 4 Jacobi
    iterations per 0.01 s step (relaxation 1.65), self-collision every 4th substep with
    Coulomb particle friction 1.0 (FleX's), ground friction 0.75 (FleX's), velocity damping
    4/s, tethers off.

    Chosen by the fidelity scenarios (``kp_warp.sim.fidelity``, ``tests/test_sim_fidelity.py``):
    a corner carried at full picker speed across the 90 x 90 cloth stretches its edges by
    1.9% on average (99th percentile 20%) and the released corner moves 9 mm, where 2 x 4
    stretched them 19-fold and the corner snapped back 0.39 m. Small steps are what carries
    the picker's pull across the cloth: each substep's velocity update moves the tension on
    where more iterations of one step only redistribute it. The damping of 4/s stands for
    air drag on a light cloth (about 3.6/s for 0.2 kg/m^2 at 1 m/s, face on); with 1/s a
    flap carried at 1.4 m/s overshoots the place it was put down by 2-5 cm.

    Friction and contacts every few substeps are what keep a three-layer z-fold (the
    reflective and underneath goals) folded while it settles. Tethers stay off: they hold
    every particle within its rest distance of the held one, which with self-collision on
    pulled particles through the layer below and blew the carried cloth apart (mean strain
    169%).

    ``material="xpbd"`` (:data:`kp_warp.sim.model.CLOTH_MATERIALS`, the cloth of
    ``build_cloth(..., material="xpbd")``) takes the solve of :func:`xpbd_cloth_substeps`
    at every spacing, one iteration a substep, unrelaxed, and no band table: its stretch is
    the material's."""
    cloth_material_parameters(material)     # checks the name
    values = dict(substeps=16, iterations=4, relaxation=1.65, damping=4.0, friction=0.75,
                  self_collision=True, collision_distance=cloth_contact_distance(spacing), collision_exclusion=0.015,
                  collision_margin=0.05, collision_relaxation=0.5, collision_every=4, tethers=False,
                  particle_friction=1.0)
    if material == "xpbd":
        substeps, every = xpbd_cloth_substeps(spacing)
        values.update(substeps=substeps, iterations=1, relaxation=1.0, collision_every=every)
    elif spacing is not None:
        for lower in sorted(COARSE_CLOTH_SOLVE):
            if spacing >= lower:
                values.update(COARSE_CLOTH_SOLVE[lower])
    values.update(overrides)
    return SolverConfig(**values)


class Solver:
    """Steps a population: ``step(state_in, state_out, control, dt)`` holds no trajectory.

    Forward-only rollouts reuse internal scratch buffers; with ``requires_grad=True`` every
    intermediate is a fresh array so that ``wp.Tape`` can replay the step backwards
    (self-collision is skipped there: its neighbour search is not differentiable).
    """

    def __init__(self, model: Model, config: SolverConfig | None = None):
        self.model = model
        self.config = config or SolverConfig()
        self._scratch: dict = {}

    def _buffers(self, batch: int):
        key = batch
        if key not in self._scratch:
            n, dev = self.model.particle_count, self.model.device
            # two ping-pong buffers, plus the fused spring kernel's scratch
            bufs = [wp.zeros((batch, n), dtype=wp.vec3, device=dev) for _ in range(3)]
            rest = self.model.rest_q_np
            # slot size: the rest shape's diagonal (its largest possible extent) plus 20% drift
            extent = 1.2 * float(np.linalg.norm(rest.max(0) - rest.min(0))) + 0.05
            # grid height: the picker's ceiling plus 5 cm of swing (a held particle stays
            # below it, the rest hangs from it); an unbounded picker gets the slot's extent
            top = float(self.model.picker_bounds[1][1])
            height = top + 0.05 if top < 1.0e5 else extent
            collider = (contact.SelfCollision(batch, n, dev, extent, height) if self.config.self_collision
                        else None)
            self._scratch[key] = (bufs, collider)
        return self._scratch[key]

    def _fused_step_buffers(self, batch: int) -> step_fused.FusedStepBuffers:
        key = ("step", batch)
        if key not in self._scratch:
            anchors = [-1] + [int(a) for a in self.model.tether_anchors_np] if self.config.tethers else []
            self._scratch[key] = step_fused.FusedStepBuffers(batch, self.model.particle_count, anchors,
                                                             self.model.device)
        return self._scratch[key]

    def _soa_buffers(self, batch: int) -> springs_soa.SoaSpringBuffers:
        key = ("soa", batch)
        if key not in self._scratch:
            g = self.model.grid_springs
            self._scratch[key] = springs_soa.SoaSpringBuffers(batch, g.rows, g.cols, self.model.device)
        return self._scratch[key]

    def step(self, state_in: State, state_out: State, control: Control, dt: float,
             requires_grad: bool = False) -> None:
        """Advance ``state_in`` by ``dt`` seconds into ``state_out`` (may not alias)."""
        model, c = self.model, self.config
        if not requires_grad and uses_fused_step(model, c):
            step_fused.launch_step_fused(model, self, state_in, state_out, control,
                                         self._fused_step_buffers(state_in.particle_q.shape[0]), dt)
            return
        batch, n = state_in.particle_q.shape
        h = dt / c.substeps
        use_collision = c.self_collision and not requires_grad
        if requires_grad:
            def other(_):
                return wp.zeros((batch, n), dtype=wp.vec3, device=model.device, requires_grad=True)
            collider = None
        else:
            pair, collider = self._buffers(batch)

            def other(q):
                return pair[1] if q is pair[0] else pair[0]
        # On the CPU, grid models run the spring iterations of a substep over flat arrays the
        # compiler vectorises (soa) or in one launch (fused); both bit-identical to the
        # per-iteration launches. CUDA keeps one thread per particle and iteration.
        soa = not requires_grad and uses_soa_springs(model, c)
        fused = (not soa and not requires_grad and model.grid_springs is not None and c.fused_springs
                 and str(model.device).startswith("cpu"))
        soa_bufs = self._soa_buffers(batch) if soa else None
        cur = state_in
        contact_q = state_in  # positions after the last contact pass: the push directions
        for sub in range(c.substeps):
            nxt = state_out if sub == c.substeps - 1 else (
                State.zeros(batch, n, model.device, True) if requires_grad else state_out)
            q = other(None)
            integration.launch_integrate(model, self, cur, control, q, h, 1.0 / c.substeps)
            if soa:
                q2 = other(q)
                springs_soa.launch_solve_springs_soa(model, self, q, control, soa_bufs, q2, h, c.iterations)
                q = q2
            elif fused:
                q2 = other(q)
                springs.launch_solve_springs_fused(model, self, q, control, pair[2], q2, h, c.iterations)
                q = q2
            for _ in range(0 if soa or fused else c.iterations):
                q2 = other(q)
                if requires_grad and model.grid_springs is None:
                    springs.launch_solve_springs_scatter(model, self, q, control, q2, h)
                else:
                    springs.launch_solve_springs(model, self, q, control, q2, h)
                q = q2
            if c.tethers:
                q = springs.launch_solve_tethers(model, q, control, other(q), fresh=requires_grad)
            collide = use_collision and ((sub + 1) % c.collision_every == 0 or sub == c.substeps - 1)
            if collide:
                q2 = other(q)
                contact.launch_self_collision(model, self, collider, q, contact_q.particle_q, control, q2)
                q = q2
            integration.launch_update_velocities(model, self, cur, q, nxt, h)
            cur = nxt
            if collide:
                contact_q = nxt
