"""The simulation Model: what never changes during a rollout.

Batch layout (used by every kernel in ``kernels/``): a population of B instances of one
object is stored as ``wp.array2d`` of shape (B, N), instances x particles, over the one
shared topology held here. Every instance sits at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from kp_warp.geometry import CLOTH_SPACING, ROPE_SPACING, cloth_rest_positions, picker_box, rope_rest_positions


UNBOUNDED = ((-1.0e6, -1.0e6, -1.0e6), (1.0e6, 1.0e6, 1.0e6))
"""Picker bounds that never bind, metres."""


@dataclass(frozen=True)
class GridSprings:
    """The springs of a rows x cols grid (a :func:`build_cloth` cloth, or a
    :func:`build_rope` chain as a 1 x n grid), one value per spring family, so the grid
    kernels find every spring from grid offsets instead of reading a topology.

    Attributes:
        rows, cols: grid shape; particle index = row * cols + col.
        rest_length: (stretch, shear, bend) rest lengths, metres: neighbours, diagonals,
            two apart.
        stiffness: (stretch, shear, bend) position-based stiffness in [0, 1].
        compliance: (stretch, shear, bend) XPBD compliance, m/N (0 is rigid).
    """

    rows: int
    cols: int
    rest_length: tuple[float, float, float]
    stiffness: tuple[float, float, float]
    compliance: tuple[float, float, float]


@dataclass
class Model:
    """Topology and parameters of one rope or cloth, on one device.

    Attributes:
        kind: "rope" or "cloth".
        device: Warp device name, "cpu" or "cuda:0".
        rest_q: (N,) vec3, metres. The rest configuration (also the start of a fresh object).
        inv_mass: (N,) float, 1/kg.
        spring_indices: (S, 2) int32 on the host, particle pairs.
        spring_kind: (S,) int8 on the host: 0 stretch, 1 shear, 2 bend.
        spring_rest_length: (S,) float, metres.
        spring_stiffness: (S,) float in [0, 1], position-based stiffness.
        spring_compliance: (S,) float, m/N (XPBD compliance; 0 is rigid).
        adj_offset: (N + 1,) int, CSR offsets of the springs at each particle.
        adj_spring: (2 S,) int, spring index of each CSR entry.
        adj_other: (2 S,) int, the other particle of each CSR entry.
        adj_rest_length: (2 S,) float, metres, the rest length of each CSR entry's spring.
        adj_stiffness: (2 S,) float, its stiffness.
        adj_compliance: (2 S,) float, m/N, its compliance.
        inv_mass_np: (N,) float32 on the host, 1/kg.
        tether_anchors: (A,) int, the pinned particles (inverse mass 0), anchors of the
            long-range attachments.
        spring_i, spring_j: (S,) int, the two particles of each spring (gradient path).
        grid_springs: the :class:`GridSprings` of a :func:`build_cloth` grid or a
            :func:`build_rope` chain, solved by the topology-free grid kernels; None for
            other topologies.
        particle_radius: float, metres; the ground holds particles at y >= radius.
        gravity: (3,) m/s^2.
        grid_shape: (rows, cols) for a cloth, None for a rope.
        picker_bounds: ((3,), (3,)) metres, the box the held particle stays in
            (:meth:`bound_picker`); :data:`UNBOUNDED` by default.
    """

    kind: str
    device: str
    rest_q: wp.array
    inv_mass: wp.array
    spring_indices: np.ndarray
    spring_kind: np.ndarray
    spring_rest_length: wp.array
    spring_stiffness: wp.array
    spring_compliance: wp.array
    adj_offset: wp.array
    adj_spring: wp.array
    adj_other: wp.array
    particle_radius: float
    gravity: tuple = (0.0, -9.8, 0.0)
    grid_shape: tuple | None = None
    rest_q_np: np.ndarray = field(default=None, repr=False)
    adj_rest_length: wp.array = field(default=None, repr=False)
    adj_stiffness: wp.array = field(default=None, repr=False)
    adj_compliance: wp.array = field(default=None, repr=False)
    inv_mass_np: np.ndarray = field(default=None, repr=False)
    tether_anchors: wp.array = field(default=None, repr=False)
    grid_springs: GridSprings | None = None
    tether_anchors_np: np.ndarray = field(default=None, repr=False)
    spring_i: wp.array = field(default=None, repr=False)
    spring_j: wp.array = field(default=None, repr=False)
    picker_bounds: tuple = UNBOUNDED

    def bound_picker(self, margin: float, height: float) -> "Model":
        """Keep the held particle inside a box around the rest shape (the picker's
        workspace): x and z within the rest extent's centre +- (half the larger x-z extent
        + ``margin``), y within [particle radius (the ground), ``height``], metres. Returns
        ``self``."""
        lo, hi = picker_box(self.rest_q_np, float(margin), float(height))
        self.picker_bounds = ((float(lo[0]), self.particle_radius, float(lo[2])), tuple(float(x) for x in hi))
        return self

    @property
    def particle_count(self) -> int:
        return int(self.rest_q.shape[0])

    @property
    def spring_count(self) -> int:
        return int(self.spring_indices.shape[0])

    def faces(self) -> np.ndarray | None:
        """Rest-grid triangles (F, 3) for a cloth, None for a rope."""
        if self.grid_shape is None:
            return None
        from kp_warp.geometry import grid_faces

        return grid_faces(*self.grid_shape)


def build_model(
    kind: str,
    rest_q: np.ndarray,
    springs: np.ndarray,
    spring_kind: np.ndarray,
    stiffness: dict,
    compliance: dict,
    inv_mass: np.ndarray,
    particle_radius: float,
    device: str = "cpu",
    grid_shape: tuple | None = None,
) -> Model:
    """Assemble a :class:`Model` from host arrays.

    Args:
        kind: "rope" or "cloth".
        rest_q: (N, 3) rest positions, metres.
        springs: (S, 2) int particle pairs.
        spring_kind: (S,) int, 0 stretch, 1 shear, 2 bend.
        stiffness: {kind: k in [0, 1]} for kinds 0, 1, 2.
        compliance: {kind: alpha in m/N} for kinds 0, 1, 2.
        inv_mass: (N,) 1/kg.
        particle_radius: metres.
        device: Warp device.
        grid_shape: (rows, cols) for a cloth.
    """
    rest_q = np.asarray(rest_q, dtype=np.float64)
    n = rest_q.shape[0]
    springs = np.asarray(springs, dtype=np.int32).reshape(-1, 2)
    spring_kind = np.asarray(spring_kind, dtype=np.int8)
    if springs.size and (springs.min() < 0 or springs.max() >= n):
        raise ValueError(f"spring indices must lie in [0, {n}), got [{springs.min()}, {springs.max()}]")
    rest_len = np.linalg.norm(rest_q[springs[:, 0]] - rest_q[springs[:, 1]], axis=1)
    k = np.array([stiffness[int(t)] for t in spring_kind], dtype=np.float32)
    a = np.array([compliance[int(t)] for t in spring_kind], dtype=np.float32)
    # CSR adjacency: every spring appears once at each of its two particles.
    ends = np.concatenate([springs[:, 0], springs[:, 1]])
    others = np.concatenate([springs[:, 1], springs[:, 0]])
    ids = np.concatenate([np.arange(len(springs)), np.arange(len(springs))])
    order = np.argsort(ends, kind="stable")
    adj_ids = ids[order]
    anchors = np.flatnonzero(np.asarray(inv_mass) == 0).astype(np.int32)
    offset = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(ends, minlength=n), out=offset[1:])
    with wp.ScopedDevice(device):
        return Model(
            kind=kind,
            device=device,
            rest_q=wp.array(rest_q.astype(np.float32), dtype=wp.vec3),
            inv_mass=wp.array(np.asarray(inv_mass, dtype=np.float32)),
            spring_indices=springs,
            spring_kind=spring_kind,
            spring_rest_length=wp.array(rest_len.astype(np.float32)),
            spring_stiffness=wp.array(k),
            spring_compliance=wp.array(a),
            adj_offset=wp.array(offset),
            adj_spring=wp.array(adj_ids.astype(np.int32)),
            adj_other=wp.array(others[order].astype(np.int32)),
            particle_radius=float(particle_radius),
            grid_shape=grid_shape,
            rest_q_np=rest_q,
            adj_rest_length=wp.array(rest_len[adj_ids].astype(np.float32)),
            adj_stiffness=wp.array(k[adj_ids]),
            adj_compliance=wp.array(a[adj_ids]),
            inv_mass_np=np.asarray(inv_mass, dtype=np.float32).copy(),
            tether_anchors=wp.array(anchors, dtype=int),
            tether_anchors_np=anchors,
            spring_i=wp.array(springs[:, 0].copy()),
            spring_j=wp.array(springs[:, 1].copy()),
        )


def _pin(inv_mass: np.ndarray, pinned) -> np.ndarray:
    """``inv_mass`` with the ``pinned`` particles set to 0 (kinematic); checks the indices."""
    if pinned is None:
        return inv_mass
    idx = np.asarray(pinned, dtype=np.int64).ravel()
    if idx.size and (idx.min() < 0 or idx.max() >= inv_mass.size):
        raise ValueError(f"pinned particle out of range [0, {inv_mass.size}): {idx.tolist()}")
    inv_mass[idx] = 0.0
    return inv_mass


def build_rope(
    n: int = 41,
    spacing: float = ROPE_SPACING,
    stretch: float = 0.9,
    bend: float = 0.8,
    mass: float = 0.5,
    radius: float = 0.0125,
    bend_compliance: float = 0.0,
    device: str = "cpu",
    pinned=None,
) -> Model:
    """A rope of ``n`` particles: stretch springs (i, i+1), bend springs (i, i+2).

    Defaults are docs/paper.md's straightening config (stretch 0.9, bend 0.8, mass 0.5);
    folding uses stretch 0.95, bend 0.95, mass 0.8. ``mass`` is the per-particle mass, kg.
    ``radius`` is the ground clearance of a particle, metres. ``pinned``: particle indices
    given inverse mass 0 (fixed in space), e.g. ``[0, n - 1]`` for a rope hung by its ends.
    """
    if mass <= 0:
        raise ValueError(f"rope particle mass must be positive, got {mass}")
    q = rope_rest_positions(n, spacing, height=radius)
    i = np.arange(n)
    stretch_s = np.stack([i[:-1], i[1:]], 1)
    bend_s = np.stack([i[:-2], i[2:]], 1)
    springs = np.concatenate([stretch_s, bend_s])
    kinds = np.concatenate([np.zeros(len(stretch_s)), np.full(len(bend_s), 2)])
    model = build_model(
        "rope", q, springs, kinds, {0: stretch, 1: stretch, 2: bend}, {0: 0.0, 1: 0.0, 2: bend_compliance},
        _pin(np.full(n, 1.0 / mass), pinned), radius, device,
    )
    # a chain is a 1 x n grid: stretch to c +- 1, bend to c +- 2, no shear neighbours
    model.grid_springs = GridSprings(1, n, (spacing, spacing, 2.0 * spacing), (stretch, stretch, bend),
                                     (0.0, 0.0, bend_compliance))
    return model


def cloth_resolution_parameters(spacing: float) -> dict:
    """The cloth's per-particle parameters at grid ``spacing`` (metres), chosen so that the
    cloth is the same material at any resolution (docs/sim.md, "Coarser cloths").

    The reference is the paper's 6.25 mm grid with 1 kg per particle and bend compliance
    1e-4 m/N (docs/paper.md). At spacing s:

    - mass per area is kept: a particle weighs (s / 6.25 mm)^2 kg (inverse mass the inverse);
    - bending energy per area is kept: a two-apart spring's length change under a curvature
      k is about k^2 s^3 / 3, so its energy C^2 / (2 alpha) per area s^2 stays put when the
      compliance alpha grows as s^4.

    With a kinematic picker only mass ratios and compliance x mass enter the position-based
    solve, so the absolute mass (25.6 kg/m^2, the reference's 1 kg per particle) does not
    show; what the two rules keep is the ratio of bending to weight.

    Returns:
        {"inv_mass": 1/kg per particle, "bend_compliance": m/N}.
    """
    if not spacing > 0.0:
        raise ValueError(f"cloth spacing must be positive, got {spacing}")
    r = float(spacing) / CLOTH_SPACING
    return {"inv_mass": 1.0 / (r * r), "bend_compliance": 1.0e-4 * r**4}


CLOTH_MATERIALS = ("jacobi", "xpbd")
"""The cloth materials (docs/sim.md, "One material at every grid"):

- ``"jacobi"`` (the default, what every result so far ran): rigid stretch and shear springs
  (PBD stiffness 0.8 / 0.9, docs/paper.md); the cloth's stretch is what the Jacobi solve
  leaves unconverged, so each grid needs its own solve (``kp_warp.sim.solver.COARSE_CLOTH_SOLVE``);
- ``"xpbd"``: stretch and shear springs of a physical compliance,
  :data:`XPBD_CLOTH_COMPLIANCE` at every spacing; the solve is a convergence setting
  (``kp_warp.sim.solver.xpbd_cloth_substeps``)."""

XPBD_CLOTH_COMPLIANCE = 1.0e-6
"""Stretch and shear compliance of the ``"xpbd"`` cloth, m/N, the same at every spacing.

A square lattice's axis spring of stiffness k carries a tension k * strain per unit width,
whatever its length, so a membrane of one stiffness (N/m) has the same spring stiffness on
every grid, and with mass per area kept (:func:`cloth_resolution_parameters`) the same
compliance. 1e-6 m/N at the reference's 1 kg per 6.25 mm particle (a stiffness of 1e6 N/m
against a weight of 25 600 kg/m^2, so the ratio a real 0.2 kg/m^2 cloth of 8 N/m would have)
was picked from 1.4e-7 to 2e-6 by the corner carry at 40 x 40: 1.4e-7 carried the flap taut
and overshot (released corner 34-50 mm, fold 0.05-0.08 m), 1.2e-6 stretched 2.3% on average
(docs/sim.md)."""


def cloth_material_parameters(material: str) -> dict:
    """:func:`build_cloth`'s stretch and shear arguments of ``material`` (one of
    :data:`CLOTH_MATERIALS`): {} for ``"jacobi"`` (its defaults), full-strength springs of
    :data:`XPBD_CLOTH_COMPLIANCE` for ``"xpbd"``.

    Raises:
        ValueError: an unknown material.
    """
    if material == "jacobi":
        return {}
    if material == "xpbd":
        return {"stretch": 1.0, "shear": 1.0, "stretch_compliance": XPBD_CLOTH_COMPLIANCE,
                "shear_compliance": XPBD_CLOTH_COMPLIANCE}
    raise ValueError(f"unknown cloth material {material!r}; expected one of {list(CLOTH_MATERIALS)}")


def build_cloth(
    rows: int,
    cols: int,
    spacing: float = CLOTH_SPACING,
    stretch: float = 0.8,
    shear: float = 0.9,
    bend: float = 1.0,
    bend_compliance: float | None = None,
    inv_mass: float | None = None,
    radius: float = 0.005,
    device: str = "cpu",
    pinned=None,
    stretch_compliance: float = 0.0,
    shear_compliance: float = 0.0,
    material: str = "jacobi",
) -> Model:
    """A rows x cols grid cloth (docs/paper.md): neighbour (stretch 0.8), diagonal (shear 0.9)
    and two-apart (bend 1.0) springs; flat at y = 0.005 m.

    ``bend_compliance`` (m/N) softens the two-apart springs so the cloth can crease; with 0
    they are as rigid as the stretch springs. ``inv_mass`` is a scalar or an (N,) array;
    None for both takes :func:`cloth_resolution_parameters` of ``spacing`` (at the paper's
    6.25 mm: inverse mass 1 per particle, bend compliance 1e-4 m/N). ``pinned``: particle
    indices given inverse mass 0 (fixed in space). ``material="xpbd"``
    (:data:`CLOTH_MATERIALS`) replaces the stretch and shear arguments with
    :func:`cloth_material_parameters`'s.
    """
    mat = cloth_material_parameters(material)
    stretch, shear = mat.get("stretch", stretch), mat.get("shear", shear)
    stretch_compliance = mat.get("stretch_compliance", stretch_compliance)
    shear_compliance = mat.get("shear_compliance", shear_compliance)
    scaled = cloth_resolution_parameters(spacing)
    inv_mass = scaled["inv_mass"] if inv_mass is None else inv_mass
    bend_compliance = scaled["bend_compliance"] if bend_compliance is None else bend_compliance
    q = cloth_rest_positions(rows, cols, spacing, height=radius)
    idx = np.arange(rows * cols).reshape(rows, cols)
    pairs = [
        (0, idx[:, :-1], idx[:, 1:]), (0, idx[:-1, :], idx[1:, :]),
        (1, idx[:-1, :-1], idx[1:, 1:]), (1, idx[:-1, 1:], idx[1:, :-1]),
        (2, idx[:, :-2], idx[:, 2:]), (2, idx[:-2, :], idx[2:, :]),
    ]
    springs = np.concatenate([np.stack([a.ravel(), b.ravel()], 1) for _, a, b in pairs])
    kinds = np.concatenate([np.full(a.size, t) for t, a, _ in pairs])
    model = build_model(
        "cloth", q, springs, kinds, {0: stretch, 1: shear, 2: bend},
        {0: stretch_compliance, 1: shear_compliance, 2: bend_compliance},
        _pin(np.broadcast_to(np.asarray(inv_mass, dtype=np.float64), (rows * cols,)).copy(), pinned),
        radius, device, grid_shape=(rows, cols),
    )
    model.grid_springs = GridSprings(rows, cols, (spacing, spacing * np.sqrt(2.0), 2.0 * spacing),
                                     (stretch, shear, bend), (stretch_compliance, shear_compliance, bend_compliance))
    return model
