"""Piece-wise line fitting of a rope goal (paper Sec. III-B).

The simplified model of a rope with N_S corners is a polyline whose corners are
attached to rope particles ``i_0 = 0 < i_1 < ... < i_{N_S-1} = N-1``. Its error is Eq. 3:
the mean distance between N_E samples evenly spaced by arc length on each model.

How a fit is found for one N_S:
1. **Dynamic programming over breakpoints** picks the corner indices. With corners pinned
   to their particles' goal positions, the Eq.-3 residual of a segment only
   depends on its two end indices, so the sum over segments is separable and the DP
   finds the best index choice of all C(N-2, N_S-2) *for that pinned surrogate* (and,
   tried too, for free least-squares lines). Neither surrogate is the literal Eq. 3 with
   free corners, so the result is not its global optimum: at N_S = 5 on one crumpled
   rope, random-start SLSQP finds a lower basin (a strict xfail in the tests).
2. **One convex QP (OSQP)** then frees the corner positions for those indices: the
   samples of the simplified model are linear in the corners once the indices are fixed
   (each sample interpolates the two corners of its segment at its arc-length fraction),
   so least squares with a ground constraint (y >= 0) is a convex QP.
3. A **local index search** moves each breakpoint by +-1 and re-solves the QP while Eq. 3
   improves, which repairs the rare cases where pinning made the DP choose differently.
4. Optionally (:meth:`RopeFitter.polish`, used by Alg. 1 on the chosen model) a warm-started
   SLSQP on the literal Eq. 3, whose mean of distances the squared QP only approximates.
The returned model is the best by the literal Eq. 3 error of what was tried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_ROPE_SAMPLES = 40
"""N_E of Eq. 3: the authors compare 40 evenly spaced arc-length samples."""


def arc_fractions(q: np.ndarray) -> np.ndarray:
    """Arc-length fraction of each polyline vertex.

    Args:
        q: (M, 3) polyline vertices, metres.

    Returns:
        (M,) float64 in [0, 1], non-decreasing.
    """
    seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(q))


def sample_polyline(q: np.ndarray, n_samples: int) -> np.ndarray:
    """Points evenly spaced by arc length along a polyline (Eq. 3's q_i).

    Args:
        q: (M, 3) polyline vertices, metres.
        n_samples: N_E.

    Returns:
        (N_E, 3) float64, metres.
    """
    u = arc_fractions(q)
    t = np.linspace(0.0, 1.0, n_samples)
    return np.stack([np.interp(t, u, q[:, d]) for d in range(3)], axis=1)


def rope_error(goal_q: np.ndarray, corners_q: np.ndarray, n_samples: int = DEFAULT_ROPE_SAMPLES) -> float:
    """Eq. 3: mean distance between N_E arc-length samples of the goal and of the fit.

    Args:
        goal_q: (N, 3) goal rope, metres.
        corners_q: (N_S, 3) simplified polyline, metres.
        n_samples: N_E.

    Returns:
        the mean distance, metres.
    """
    a = sample_polyline(goal_q, n_samples)
    b = sample_polyline(corners_q, n_samples)
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


@dataclass
class RopeFit:
    """One piece-wise line fit.

    Attributes:
        corner_idx: (N_S,) int64 particle indices of the corners, ascending, 0 and N-1 included.
        corners_q: (N_S, 3) float64 corner positions at the goal, metres.
        error: Eq. 3 error, metres.
    """

    corner_idx: np.ndarray
    corners_q: np.ndarray
    error: float


class RopeFitter:
    """Fits piece-wise lines with every corner count to one rope goal.

    The segment-cost table and the DP over breakpoints are computed once, for every N_S up
    to ``max_corners``; :meth:`fit` then only backtracks and solves one small QP.

    Args:
        goal_q: (N, 3) goal positions, metres, in rope order.
        n_samples: N_E of Eq. 3.
        max_corners: largest N_S that will be asked for.
    """

    def __init__(self, goal_q: np.ndarray, n_samples: int = DEFAULT_ROPE_SAMPLES, max_corners: int = 32):
        self.goal_q = np.asarray(goal_q, dtype=np.float64)
        n = len(self.goal_q)
        self.n = n
        self.n_samples = n_samples
        self.u = arc_fractions(self.goal_q)
        self.t = np.linspace(0.0, 1.0, n_samples)
        self.samples = sample_polyline(self.goal_q, n_samples)
        self.max_corners = int(min(max_corners, n))
        self._segment_costs()
        self._dp()

    def _segment_costs(self) -> None:
        # cost[i, j]: summed residual of the samples with u_i <= t < u_j (t <= 1 for the
        # last segment) against the chord p_i -> p_j at the same arc-length fraction.
        n, u, t, p, s = self.n, self.u, self.t, self.goal_q, self.samples
        i, j = np.triu_indices(n, k=1)
        span = np.maximum(u[j] - u[i], 1e-15)
        w = (t[None, :] - u[i, None]) / span[:, None]  # (pairs, N_E)
        inside = (t[None, :] >= u[i, None]) & ((t[None, :] < u[j, None]) | ((j[:, None] == n - 1) & (t[None, :] <= 1.0)))
        interp = p[i, None, :] * (1.0 - w[..., None]) + p[j, None, :] * w[..., None]
        # Distances, not squared: Eq. 3 is a mean of distances, and the DP is then optimal
        # for it with pinned corners.
        r2 = np.linalg.norm(interp - s[None], axis=2)
        cost = np.full((n, n), np.inf)
        cost[i, j] = np.sum(np.where(inside, r2, 0.0), axis=1)
        self.cost = cost
        # free_cost[i, j]: least-squares residual of the same samples against their own
        # best line x(t) = alpha + beta t (segment ends not shared), from prefix sums. The
        # DP over it is the classic optimal segmentation and finds breakpoints the
        # pinned-corner cost can miss; both DPs are tried.
        k_lo = np.searchsorted(t, u, side="left")
        k_hi = np.where(np.arange(n) == n - 1, len(t), np.searchsorted(t, u, side="left"))
        pre = lambda a: np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])
        c1, ct, ctt = pre(np.ones_like(t)), pre(t), pre(t * t)
        cs, cts, css = pre(s), pre(t[:, None] * s), pre(np.sum(s * s, axis=1))
        lo, hi = k_lo[i], k_hi[j]
        m0, m1, m2 = c1[hi] - c1[lo], ct[hi] - ct[lo], ctt[hi] - ctt[lo]
        b0, b1 = cs[hi] - cs[lo], cts[hi] - cts[lo]
        det = m0 * m2 - m1 * m1
        ok = det > 1e-18
        safe = np.where(ok, det, 1.0)
        # residual = sum|s|^2 - b^T M^-1 b, per coordinate, summed
        quad = (m2[:, None] * b0 * b0 - 2 * m1[:, None] * b0 * b1 + m0[:, None] * b1 * b1) / safe[:, None]
        res = (css[hi] - css[lo]) - np.sum(quad, axis=1)
        few = np.where(m0 > 0, (css[hi] - css[lo]) - np.sum(b0 * b0, axis=1) / np.maximum(m0, 1), 0.0)
        free = np.full((n, n), np.inf)
        free[i, j] = np.maximum(np.where(ok, res, np.where(m0 >= 2, res, few)), 0.0)
        self.free_cost = free

    def _dp(self) -> None:
        # best[m, j]: least cost of a polyline 0 -> j with m segments; arg = last breakpoint.
        n, m_max = self.n, self.max_corners - 1
        self.args = []
        for cost in (self.cost, self.free_cost):
            best = np.full((m_max + 1, n), np.inf)
            arg = np.zeros((m_max + 1, n), dtype=np.int64)
            best[0, 0] = 0.0
            for m in range(1, m_max + 1):
                total = best[m - 1][:, None] + cost  # (i, j)
                arg[m] = np.argmin(total, axis=0)
                best[m] = total[arg[m], np.arange(n)]
            self.args.append(arg)

    def dp_indices(self, n_corners: int, table: int = 0) -> np.ndarray:
        """DP-optimal corner indices for ``n_corners``: table 0 = corners pinned to
        particles, table 1 = free (unshared) segment lines."""
        arg = self.args[table]
        idx = [self.n - 1]
        for k in range(n_corners - 1, 0, -1):
            idx.append(int(arg[k, idx[-1]]))
        return np.array(idx[::-1], dtype=np.int64)

    def interpolation_matrix(self, corner_idx: np.ndarray) -> np.ndarray:
        """(N_E, N_S) weights: sample k of the fit = row k @ corners (indices fixed)."""
        uc = self.u[corner_idx]
        seg = np.clip(np.searchsorted(uc, self.t, side="right") - 1, 0, len(uc) - 2)
        w = (self.t - uc[seg]) / np.maximum(uc[seg + 1] - uc[seg], 1e-15)
        a = np.zeros((self.n_samples, len(uc)))
        rows = np.arange(self.n_samples)
        a[rows, seg] = 1.0 - w
        a[rows, seg + 1] = w
        return a

    def solve_positions(self, corner_idx: np.ndarray) -> np.ndarray:
        """The convex QP for fixed corner indices, solved with OSQP.

        minimise ||A C - S||^2 over the corners C (N_S, 3), subject to C_y >= 0 (the
        ground), with A from :meth:`interpolation_matrix` and S the goal samples.

        Returns:
            (N_S, 3) float64 corner positions, metres.
        """
        import osqp
        import scipy.sparse as sp

        a = self.interpolation_matrix(corner_idx)
        m = a.shape[1]
        ata = a.T @ a
        # The unconstrained optimum is exact whenever it already satisfies the ground
        # constraint (the usual case); OSQP handles the rest.
        x0 = np.linalg.lstsq(a, self.samples, rcond=None)[0]
        if np.all(x0[:, 1] >= 0.0):
            return x0
        p = sp.csc_matrix(np.triu(np.kron(ata, np.eye(3))))
        q = -(a.T @ self.samples).ravel()
        lower = np.full(3 * m, -np.inf)
        lower[1::3] = 0.0
        solver = osqp.OSQP()
        solver.setup(p, q, sp.identity(3 * m, format="csc"), lower, np.full(3 * m, np.inf),
                     verbose=False, eps_abs=1e-10, eps_rel=1e-10, polish=True)
        res = solver.solve()
        return np.asarray(res.x).reshape(m, 3)

    def polish(self, fit: RopeFit, n_starts: int = 3) -> RopeFit:
        """Refine corner positions on the literal Eq. 3 (a mean of distances, not the QP's
        squared surrogate) with SLSQP, warm-started from ``fit`` and from the next-best
        index sets the last :meth:`fit` evaluated; the best result is kept."""
        from scipy.optimize import minimize

        m = len(fit.corners_q)
        starts = [fit] + [c for c in getattr(self, "_tried", {}).get(m, []) if c is not fit][: n_starts - 1]
        best = fit
        for start in starts:
            res = minimize(lambda x: rope_error(self.goal_q, x.reshape(m, 3), self.n_samples),
                           start.corners_q.ravel(), method="SLSQP", options={"maxiter": 60, "ftol": 1e-9})
            if np.all(np.isfinite(res.x)) and res.fun < best.error:
                best = RopeFit(start.corner_idx, res.x.reshape(m, 3), float(res.fun))
        return best

    def fit(self, n_corners: int, local_search: bool = True) -> RopeFit:
        """Best piece-wise line fit with ``n_corners`` corners (Alg. 1 line 3, rope).

        Args:
            n_corners: N_S >= 2.
            local_search: try moving each breakpoint by +-1 after the DP.

        Returns:
            the fit with the lowest Eq. 3 error found.
        """
        n_corners = int(min(max(n_corners, 2), self.n))
        if n_corners - 1 > self.max_corners - 1:
            raise ValueError(f"n_corners={n_corners} is above max_corners={self.max_corners}")

        tried: dict[tuple, RopeFit] = {}

        def evaluate(ix: np.ndarray) -> RopeFit:
            pinned = self.goal_q[ix]
            free = self.solve_positions(ix)
            e_pin = rope_error(self.goal_q, pinned, self.n_samples)
            e_free = rope_error(self.goal_q, free, self.n_samples)
            out = RopeFit(ix, free, e_free) if e_free <= e_pin else RopeFit(ix, pinned, e_pin)
            tried[tuple(ix)] = out
            return out

        if not hasattr(self, "_tried"):
            self._tried = {}
        self._tried[n_corners] = []

        best = min((evaluate(self.dp_indices(n_corners, t)) for t in (0, 1)), key=lambda f: f.error)
        if not local_search or best.error < 1e-12:
            self._tried[n_corners] = sorted(tried.values(), key=lambda f: f.error)
            return best
        improved = True
        while improved:
            improved = False
            for k in range(1, n_corners - 1):
                for step in (-1, 1):
                    ix = best.corner_idx.copy()
                    ix[k] += step
                    if ix[k] <= ix[k - 1] or ix[k] >= ix[k + 1]:
                        continue
                    cand = evaluate(ix)
                    if cand.error < best.error - 1e-12:
                        best, improved = cand, True
        self._tried[n_corners] = sorted(tried.values(), key=lambda f: f.error)
        return best
