"""The solver's sim step in NumPy: the honest baseline of ``experiments.bench.sim`` and an
independent implementation that the tests hold the Warp kernels to.

Same algorithm and counts as :class:`kp_warp.sim.solver.Solver` on a :func:`build_cloth`
grid: per substep a prediction, ``iterations`` Jacobi spring iterations, tethers to the
held particle, and (every ``collision_every`` substeps) self-collision, then the velocity
update with ground friction. Everything is whole-batch float32 array arithmetic on
(B, rows, cols, 3) grid slices; self-collision finds pairs with scipy's ``cKDTree``, one
tree per instance (the only Python loop, over instances), with the same particle
friction. Pinned particles are not supported here (the benchmark has none).
"""

from __future__ import annotations

import numpy as np

from kp_warp.sim.model import Model
from kp_warp.sim.solver import SolverConfig

# (row offset, col offset, kind) of every spring family of the grid, as in build_cloth
FAMILIES = ((0, 1, 0), (1, 0, 0), (1, 1, 1), (1, -1, 1), (0, 2, 2), (2, 0, 2))


def _slices(dr: int, dc: int, rows: int, cols: int):
    """Index slices (a, b) of the grid such that spring (a -> b) has offset (dr, dc)."""
    ra, rb = slice(0, rows - dr), slice(dr, rows)
    if dc >= 0:
        ca, cb = slice(0, cols - dc), slice(dc, cols)
    else:
        ca, cb = slice(-dc, cols), slice(0, cols + dc)
    return (ra, ca), (rb, cb)


class NumpyClothSolver:
    """NumPy twin of :class:`~kp_warp.sim.solver.Solver` for a grid cloth.

    Args:
        model: a :func:`build_cloth` model (``grid_springs`` set).
        config: the same settings the Warp solver uses.
    """

    def __init__(self, model: Model, config: SolverConfig):
        if model.grid_springs is None or model.grid_shape is None:
            raise ValueError("NumpyClothSolver needs a build_cloth grid model")
        if np.any(model.inv_mass_np == 0):
            raise ValueError("NumpyClothSolver does not support pinned particles")
        self.model, self.config = model, config
        g = model.grid_springs
        self.rows, self.cols = g.rows, g.cols
        self.rest = np.asarray(g.rest_length, np.float32)
        self.k = np.asarray(g.stiffness, np.float32)
        self.alpha = np.asarray(g.compliance, np.float32)
        rows, cols = self.rows, self.cols
        self.inv_mass = model.inv_mass_np.reshape(rows, cols).astype(np.float32)
        self.rest_q = model.rest_q_np.astype(np.float32)

    def _scale(self, w: np.ndarray, h: np.float32) -> np.ndarray:
        """omega / n_i per particle, n_i the compliance-weighted spring count
        (``kernels.springs.compliant_count``): (B, rows, cols, 1)."""
        count = np.zeros(w.shape, np.float32)
        inv_h2 = np.float32(1.0 / (h * h))
        for dr, dc, kind in FAMILIES:
            if self.k[kind] > 0:
                a, b = _slices(dr, dc, self.rows, self.cols)
                alpha = self.alpha[kind] * inv_h2
                share = np.ones_like(w) if alpha <= 0 else 2.0 * w / (2.0 * w + alpha)
                count[:, a[0], a[1]] += share[:, a[0], a[1]]
                count[:, b[0], b[1]] += share[:, b[0], b[1]]
        return (self.config.relaxation / np.maximum(count, 1.0)).astype(np.float32)[..., None]

    def step(self, q: np.ndarray, qd: np.ndarray, pick: np.ndarray, delta: np.ndarray, dt: float):
        """One sim step of the population.

        Args:
            q, qd: (B, N, 3) float32 positions (m) and velocities (m/s).
            pick: (B,) int, held particle or -1.
            delta: (B, 3) float32, metres per sim step.

        Returns:
            New (q, qd), (B, N, 3) float32.
        """
        c = self.config
        B, n = q.shape[0], q.shape[1]
        rows, cols = self.rows, self.cols
        h = np.float32(dt / c.substeps)
        held = pick >= 0
        hb = np.flatnonzero(held)
        hp = pick[hb]
        w = np.broadcast_to(self.inv_mass, (B, rows, cols)).copy()
        w.reshape(B, n)[hb, hp] = 0.0
        w4 = w[..., None]
        contact_q = q
        scale = self._scale(w, h)
        g = np.asarray(self.model.gravity, np.float32)
        for sub in range(c.substeps):
            x0 = q
            v = (qd + g * h) * np.float32(max(0.0, 1.0 - c.damping * h))
            x = x0 + v * h
            pinned = (w.reshape(B, n) == 0)
            x = np.where(pinned[..., None], x0, x)
            lo, hi = (np.asarray(b, np.float32) for b in self.model.picker_bounds)
            x[hb, hp] = np.clip(x0[hb, hp] + delta[hb] * np.float32(1.0 / c.substeps), lo, hi)
            for _ in range(c.iterations):
                x = self._springs(x.reshape(B, rows, cols, 3), w, w4, h, scale).reshape(B, n, 3)
            if c.tethers and hb.size:
                x = self._tethers(x, hb, hp, pinned)
            collide = c.self_collision and ((sub + 1) % c.collision_every == 0 or sub == c.substeps - 1)
            if collide:
                x = self._collide(x, contact_q, w.reshape(B, n))
            q, qd = self._update(x0, x, h)
            if collide:
                contact_q = q
        return q, qd

    def _springs(self, x, w, w4, h, scale):
        dx = np.zeros_like(x)
        inv_h2 = np.float32(1.0 / (h * h))
        for dr, dc, kind in FAMILIES:
            if self.k[kind] == 0:
                continue
            a, b = _slices(dr, dc, self.rows, self.cols)
            xa, xb = x[:, a[0], a[1]], x[:, b[0], b[1]]
            wa, wb = w[:, a[0], a[1]], w[:, b[0], b[1]]
            d = xa - xb
            l = np.sqrt(np.einsum("...k,...k->...", d, d))
            lam = self.k[kind] * (l - self.rest[kind]) / ((wa + wb + self.alpha[kind] * inv_h2) * np.maximum(l, 1e-9))
            corr = d * lam[..., None]
            dx[:, a[0], a[1]] -= corr * wa[..., None]
            dx[:, b[0], b[1]] += corr * wb[..., None]
        return x + dx * scale * (w4 > 0)

    def _tethers(self, x, hb, hp, pinned):
        anchor = x[hb, hp][:, None, :]
        d = x[hb] - anchor
        l = np.linalg.norm(d, axis=-1)
        cap = np.linalg.norm(self.rest_q[None] - self.rest_q[hp][:, None, :], axis=-1)
        over = (l > cap) & (l > 1e-9) & ~pinned[hb]
        scale = np.where(over, cap / np.maximum(l, 1e-9), 1.0).astype(np.float32)
        x = x.copy()
        x[hb] = anchor + d * scale[..., None]
        return x

    def _collide(self, x, x_prev, w):
        from scipy.spatial import cKDTree

        c = self.config
        out = x.copy()
        dist = np.float32(c.collision_distance)
        for b in range(x.shape[0]):
            pairs = cKDTree(x[b]).query_pairs(c.collision_distance, output_type="ndarray")
            if pairs.size == 0:
                continue
            i, j = pairs[:, 0], pairs[:, 1]
            keep = np.linalg.norm(self.rest_q[i] - self.rest_q[j], axis=1) >= c.collision_exclusion
            i, j = i[keep], j[keep]
            wi, wj = w[b, i], w[b, j]
            ok = (wi + wj) > 0
            i, j, wi, wj = i[ok], j[ok], wi[ok], wj[ok]
            d = x[b, i] - x[b, j]
            dp = x_prev[b, i] - x_prev[b, j]
            lp = np.linalg.norm(dp, axis=1, keepdims=True)
            nrm = np.where(lp > 1e-9, dp / np.maximum(lp, 1e-9), d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9))
            s = np.einsum("pk,pk->p", d, nrm)
            pen = np.where(s < dist, dist - s, 0.0).astype(np.float32)
            share_i, share_j = (wi / (wi + wj))[:, None], (wj / (wi + wj))[:, None]
            acc = np.zeros_like(x[b])
            np.add.at(acc, i, nrm * pen[:, None] * share_i)
            np.add.at(acc, j, -nrm * pen[:, None] * share_j)
            mu = np.float32(c.particle_friction)
            if mu > 0:
                # Coulomb friction (kernels.contact): each particle's mean tangential slip
                # over its contacts since the last pass, cancelled up to mu times the sum of
                # its normal pushes
                rel = d - dp
                t = rel - nrm * np.einsum("pk,pk->p", rel, nrm)[:, None]
                active = (pen > 0)[:, None]
                s_i = np.where(active, t * share_i, 0.0)
                s_j = np.where(active, -t * share_j, 0.0)
                n_p = x.shape[1]
                slip = np.zeros_like(x[b])
                np.add.at(slip, i, s_i)
                np.add.at(slip, j, s_j)
                count = (np.bincount(i, np.linalg.norm(s_i, axis=1) > 0, minlength=n_p)
                         + np.bincount(j, np.linalg.norm(s_j, axis=1) > 0, minlength=n_p))
                normal = (np.bincount(i, pen * share_i[:, 0], minlength=n_p)
                          + np.bincount(j, pen * share_j[:, 0], minlength=n_p))
                slip /= np.maximum(count, 1)[:, None].astype(np.float32)
                lt = np.linalg.norm(slip, axis=1)
                lim = mu * normal
                fac = np.where(lt <= lim, 1.0, lim / np.maximum(lt, 1e-30)).astype(np.float32)[:, None]
                acc -= slip * fac
            out[b] += acc * np.float32(c.collision_relaxation)
        return out

    def _update(self, x0, x, h):
        c = self.config
        ground = np.float32(self.model.particle_radius)
        pen = ground - x[..., 1]
        touch = pen >= 0
        if touch.any():
            x = x.copy()
            x[..., 1] = np.where(touch, ground, x[..., 1])
            dt_ = x - x0
            dt_[..., 1] = 0.0
            lt = np.linalg.norm(dt_, axis=-1)
            lim = np.float32(c.friction) * pen
            stick = touch & (lt <= lim)
            slide = touch & ~stick
            x = np.where(stick[..., None], np.stack([x0[..., 0], np.full_like(lt, ground), x0[..., 2]], -1), x)
            x = np.where(slide[..., None], x - dt_ * (lim / np.maximum(lt, 1e-12))[..., None], x)
        return x, (x - x0) / h
