"""Form ``socp``: the robust safety filter for Lipschitz-bounded adaptive closed-loop systems (clarabel)."""

from __future__ import annotations

import math

import numpy as np

from testbed.adaptive.reference_filters.base import (
    ACTIVE,
    FALLBACK,
    INACTIVE,
    INFEASIBLE,
    SOLVER_FAILURE,
    ReferenceFilter,
    positive,
)
from testbed.core.errors import ConfigurationError

__all__ = ["RobustSOCPFilter"]


class RobustSOCPFilter(ReferenceFilter):
    """Robust safety filter for Lipschitz-bounded adaptive closed-loop systems (seed, "Robust Safety Filters").

    Assumptions (seed): known bounds ``|theta~_x| <= Th_x``, ``|theta~_r| <= Th_r``
    (and ``|theta~_f| <= Th_f`` with a regressor), ``|Lambda| <= Lam``; Lipschitz
    constants with ``|H(x_p) - H(x_m)| <= L1 |e_x|``, ``|H(x_p)' - H(x_m)'| <= L2 |e_x'|``
    for the state-only parts, and ``|grad H(x_p) - grad H(x_m)| <= M |e_x|``
    (``M = 0`` and ``L2 = L1`` for affine barriers).  With
    ``e' = A_m e + B Lambda (theta~_x' z_p + theta~_r' rho + theta~_f' Phi)``,
    ``rho = r - r_trim``, the plant keeps ``H(x_p) >= 0`` (hence ``h(x_p) >= 0``
    from a safe start of the chain) if::

        H(x_m)' >= -gamma H(x_m) + gamma L1 |e| + L2 |A_m| |e| + L2 |B| Lam (Th_x |z_p| + Th_r |rho| + Th_f |Phi|)
                   + M |e| (|A_m z_m| + |B_m| |rho|)

    (the seed's "Simplified Definition" applied to the last chain level, plus
    the curvature term of a non-affine ``H``).  As in the seed this is the SOCP::

        min  v + rho_w eta + s_w sigma
        s.t. |rho - rho*| <= v,   |rho| <= eta,   a' rho - c eta + sigma >= -beta,   sigma >= 0,
             (r_lo <= rho + r_trim <= r_hi with ``r_bounds``),
        a = B_m' grad H(x_m),   c = L2 |B| Lam Th_r + M |e| |B_m|,
        beta = grad H(x_m) . A_m z_m + gamma H(x_m) - Delta(x_p, e),
        Delta = gamma L1 |e| + L2 |A_m| |e| + L2 |B| Lam (Th_x |z_p| + Th_f |Phi|) + M |e| |A_m z_m| .

    (The slide writes the last row as ``-a'r - c eta <= -beta``; the sign that
    follows from the stated inequality is the one above.)  The slack ``sigma``
    (weighted by ``s_w``) keeps the program feasible; ``sigma > 0`` is reported
    as ``INFEASIBLE``.  When ``r*`` meets the robust condition it is the optimum
    (``rho_w < 1``) and no solver is called; when no reference can meet it
    (``c >= |a|`` and ``beta < 0``) the answer is ``rho = 0`` (the cone apex) in
    closed form.  When clarabel stalls (near the cone apex, where the feasible set
    shrinks to a small ball around ``rho = 0``) its last iterate is used if it
    is feasible, else ``rho = 0`` if that is (status ``FALLBACK``).  The clarabel solver is set up
    once; per solve only ``a``, ``c`` (entries of ``A``) and ``beta``, ``rho*``
    (entries of ``b``) are written and ``solver.update`` / ``solve`` called.  A solver
    failure without a feasible fallback passes ``r*`` through with ``SOLVER_FAILURE``
    (output ``slack`` = -1).

    Structured bounds (``structured = True``, this project's tightening under the
    same assumptions).  In the plant class of :mod:`testbed.adaptive.design`
    (``lam theta_x*' = -K + sum theta_i M_i``, ...) the error dynamics are exactly
    ``e' = A_m e + B (lam u_fb + K z_p - W(x_p) theta) + B (lam theta_r_hat' - K_r) rho``,
    affine in ``(lam, theta)`` for the present estimates (inputs ``u_fb`` and
    ``theta_r`` from the MRAC block).  Their norms are convex in ``(lam, theta)``,
    so the maxima over the uncertainty box are at its corners::

        |e'| <= |A_m| |e| + max_corners |B (lam u_fb + K z_p - W theta)| + max_lam |B (lam theta_r_hat' - K_r)|_F |rho|,

    which replaces ``|B| Lam (Th_x |z_p| + Th_f |Phi|)`` and ``|B| Lam Th_r``.

    Where it can do its job (measured in the shipped campaigns).  The guarantee
    needs the parameter terms to leave room for a reference: with ``c >= |a|``
    only the cone's apex ``rho = 0`` meets the row, and when ``Delta`` exceeds
    ``grad H . A_m z_m + gamma H(x_m)`` no reference does.  With the default
    bounds (the whole projection box) the point mass is infeasible on 11-28 %
    of the steps and held near ``r_trim``, the missile (fin moment
    ``|B| = 412 /s^2``) on 20-37 % with alpha at 0.03 deg: the expected failures
    of ``campaigns/point_mass_pillar.toml`` and ``campaigns/missile_adaptive.toml``.
    In the regime the seed claims, a small uncertainty box with the structured
    bounds, the point mass is feasible on every step, safe, and tracks as the
    standard form does; on the missile even a +-5 % box leaves it feasible and
    safe but useless (0.5 deg of alpha for 14 deg asked).

    Parameters
    ----------
    L1, L2, M : float, optional
        Lipschitz constants (default: the barrier's ``L1``, ``L1``, ``M``).
    rho_w : float
        Weight of ``eta`` in the cost, ``0 <= rho_w < 1``.
    slack_weight : float
        Weight ``s_w`` of the slack ``sigma``.
    theta_bounds : dict, optional
        ``{"x": Th_x, "r": Th_r, "f": Th_f}`` (default: Frobenius norms of the design's projection-box widths).
    structured : bool
        Use the structured bounds (needs the ``u_fb`` and ``theta_r`` inputs).
    tol, max_iter
        Clarabel tolerances (feasibility and gaps) and iteration limit.
    **kw
        Passed to :class:`~testbed.adaptive.reference_filters.base.ReferenceFilter` (``gamma``, ``r_bounds``,
        ``step_size``).
    """

    form = "socp"
    extra_outputs = ("slack", "iterations")

    def __init__(self, name, design, barrier, *, L1: float | None = None, L2: float | None = None,
                 M: float | None = None, rho_w: float = 1e-3, slack_weight: float = 1e4,
                 theta_bounds: dict | None = None, structured: bool = False, tol: float = 1e-8,
                 max_iter: int = 50, **kw) -> None:
        import clarabel
        import scipy.sparse as sp

        self.structured = bool(structured)
        self.tol, self.max_iter = float(tol), int(max_iter)
        super().__init__(name, design, barrier, **kw)
        owner = f"filter {name!r}"
        self.L1 = positive(owner, "L1", barrier.L1 if L1 is None else L1, zero_ok=True)
        self.L2 = positive(owner, "L2", barrier.L1 if L2 is None else L2, zero_ok=True)
        self.Mh = positive(owner, "M", barrier.M if M is None else M, zero_ok=True)
        self.rho_w = float(rho_w)
        if not 0.0 <= self.rho_w < 1.0:
            raise ConfigurationError(f"{owner}: rho_w must be in [0, 1), got {rho_w}")
        self.slack_weight = positive(owner, "slack_weight", slack_weight)
        tb = dict(design.error_norm_bounds())
        unknown = set(theta_bounds or {}) - {"x", "r", "f"}
        if unknown:
            raise ConfigurationError(f"{owner}: theta_bounds keys are 'x', 'r', 'f', got {sorted(unknown)}")
        tb.update({k: float(v) for k, v in (theta_bounds or {}).items()})
        self.Th = tb
        pc = design.plant
        self._pc = pc
        self._lam = pc.lam_range[1]
        self._nAm = float(np.linalg.norm(design.A_m, 2))
        self._nB = float(np.linalg.norm(pc.B, 2))
        self._nBm = float(np.linalg.norm(design.B_m, 2))
        self._phi = pc.phi()
        self._c0 = self.L2 * self._nB * self._lam * tb["r"]
        self._xbar, self._rbar = pc.x_trim.copy(), design.r_trim.copy()
        self._Am, self._BmT = design.A_m, design.B_m.T.copy()
        self._B, self._K, self._Kr = pc.B, design.K, design.K_r
        self._corners = pc.corners()
        self._lams = sorted({pc.lam_range[0], pc.lam_range[1]})
        # --- the SOCP, built once: variables [rho (p), v, eta, sigma]; rows: 0 robust row, 1 sigma >= 0,
        # [rho <= hi - r_trim, -rho <= r_trim - lo], SOC (v, rho - rho*), SOC (eta, rho)
        p = self.p
        nv = p + 3
        iv, ie, isg = p, p + 1, p + 2
        nb = 2 * p if self.r_bounds is not None else 0
        nn = 2 + nb
        soc1, soc2 = nn, nn + 1 + p
        cols: list[list[tuple[int, float]]] = [[] for _ in range(nv)]
        for i in range(p):
            cols[i] = [(0, -1.0), (soc1 + 1 + i, -1.0), (soc2 + 1 + i, -1.0)]
            if nb:
                cols[i] += [(2 + i, 1.0), (2 + p + i, -1.0)]
        cols[iv] = [(soc1, -1.0)]
        cols[ie] = [(0, 1.0), (soc2, -1.0)]
        cols[isg] = [(0, -1.0), (1, -1.0)]
        indptr, indices, data = [0], [], []
        for c in cols:
            for r, v in sorted(c):
                indices.append(r)
                data.append(v)
            indptr.append(len(indices))
        nrow = nn + 2 * (p + 1)
        A = sp.csc_matrix((np.array(data), np.array(indices), np.array(indptr)), shape=(nrow, nv))
        self._A_data = np.array(data)
        self._A_indices, self._A_indptr = np.array(indices), np.array(indptr)  # the fixed pattern
        self._ia = [indptr[i] for i in range(p)]  # the row-0 entry is the first of columns 0 .. p-1
        self._ic = indptr[ie]
        self._b = np.zeros(nrow)
        if nb:
            self._b[2:2 + p] = self.r_bounds[:, 1] - self._rbar
            self._b[2 + p:2 + 2 * p] = self._rbar - self.r_bounds[:, 0]
        self._ib_rs = list(range(soc1 + 1, soc1 + 1 + p))
        q = np.zeros(nv)
        q[iv], q[ie], q[isg] = 1.0, self.rho_w, self.slack_weight
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        settings.max_iter = int(max_iter)
        settings.tol_feas = settings.tol_gap_abs = settings.tol_gap_rel = float(tol)
        cones = [clarabel.NonnegativeConeT(nn), clarabel.SecondOrderConeT(p + 1), clarabel.SecondOrderConeT(p + 1)]
        self._solver = clarabel.DefaultSolver(sp.csc_matrix((nv, nv)), q, A, self._b, cones, settings)
        self.solves = 0
        self.last_failure = ""

    # -- the robust row ------------------------------------------------------------
    def _structured_terms(self, u, xp: np.ndarray, zp: np.ndarray) -> tuple[float, float]:
        p, n, m = self.p, self.n, self.m
        k0 = p + 2 * n
        ufb = np.asarray(u[k0:k0 + m], float)
        thr = np.asarray(u[k0 + m:k0 + m + p * m], float).reshape(p, m)
        base = self._K @ zp
        Wx = self._pc.W(xp) if self._pc.q else None
        dist = 0.0
        for lam, th in self._corners:
            w = lam * ufb + base
            if Wx is not None:
                w = w - Wx @ th
            bw = self._B @ w
            dist = max(dist, math.sqrt(float(bw @ bw)))
        cr = 0.0
        for lam in self._lams:
            G = self._B @ (lam * thr.T - self._Kr)
            cr = max(cr, math.sqrt(float(np.sum(G * G))))
        return dist, cr

    def terms(self, u) -> tuple[np.ndarray, float, float, float, tuple[float, float, float, float]]:
        """``(a, c, beta, Delta, (h_m, H_m, h_p, H_p))`` of the robust row ``a' rho - c |rho| >= -beta``.

        Parameters
        ----------
        u : sequence of float
            The block's inputs (see :meth:`ReferenceFilter.rows`).
        """
        p, n = self.p, self.n
        xm = np.asarray(u[p:p + n], float)
        xp = np.asarray(u[p + n:p + 2 * n], float)
        hm, Hm, gm = self.barrier.evaluate(xm)
        hp, Hp = self.barrier.value(xp)
        zm, zp = xm - self._xbar, xp - self._xbar
        e = zp - zm
        ne = math.sqrt(float(e @ e))
        Amzm = self._Am @ zm
        gam = self.gamma0
        if self.structured:
            dist, cr = self._structured_terms(u, xp, zp)
            c = self.L2 * cr
        else:
            dist = self._nB * self._lam * self.Th["x"] * math.sqrt(float(zp @ zp))
            if self._phi is not None and self.Th["f"] > 0.0:
                ph = self._phi(xp)
                dist += self._nB * self._lam * self.Th["f"] * math.sqrt(sum(v * v for v in ph))
            c = self._c0
        delta = (gam * self.L1 + self.L2 * self._nAm) * ne + self.L2 * dist
        if self.Mh:
            delta += self.Mh * ne * math.sqrt(float(Amzm @ Amzm))
            c += self.Mh * ne * self._nBm
        a = self._BmT @ gm
        beta = float(gm @ Amzm) + gam * Hm - delta
        return a, c, beta, delta, (hm, Hm, hp, Hp)

    def solve(self, t, u):
        a, c, beta, delta, hs = self.terms(u)
        p = self.p
        rs = u[:p]
        rhos = np.asarray(rs, float) - self._rbar
        inside = self.r_bounds is None or all(lo <= x <= hi for lo, x, hi in zip(self._lo, rs, self._hi))
        if inside and float(a @ rhos) - c * math.sqrt(float(rhos @ rhos)) + beta >= 0.0:
            return list(rs), INACTIVE, delta, self.gamma0, hs, (0.0, 0.0)
        if beta < 0.0 and c >= math.sqrt(float(a @ a)):
            # max_rho a'rho - c|rho| = 0 at rho = 0: no reference meets the row; the slack-optimal
            # point is the cone apex (where interior-point iterations stall), taken in closed form
            return self._rbar.tolist(), INFEASIBLE, delta, self.gamma0, hs, (-beta, 0.0)
        d = self._A_data
        for i, k in enumerate(self._ia):
            d[k] = -a[i]
        d[self._ic] = c
        b = self._b
        b[0] = beta
        for i, k in enumerate(self._ib_rs):
            b[k] = -rhos[i]
        s = self._solver
        s.update(A=d, b=b)
        sol = s.solve()
        self.solves += 1
        status = str(sol.status)
        x = sol.x
        its = float(sol.iterations)
        if status not in ("Solved", "AlmostSolved"):
            self.last_failure = status
            rho = np.asarray(x[:p], float) if len(x) else np.zeros(p)
            if np.all(np.isfinite(rho)) and self._feasible(a, c, beta, rho):
                # stalled near the cone apex (a tiny feasible set around rho = 0): the last iterate meets the
                # robust row, so it is used, but the step is a solver failure (counted), not a solution
                return (rho + self._rbar).tolist(), SOLVER_FAILURE, delta, self.gamma0, hs, (0.0, its)
            if beta >= 0.0:  # rho = 0 (r = r_trim) meets the robust row: the backup reference
                return self._rbar.tolist(), FALLBACK, delta, self.gamma0, hs, (0.0, its)
            return list(rs), SOLVER_FAILURE, delta, self.gamma0, hs, (-1.0, its)
        r = [x[i] + self._rbar[i] for i in range(p)]
        sigma = float(x[p + 2])
        st = INFEASIBLE if sigma > 1e-6 * (1.0 + abs(beta)) else ACTIVE
        return r, st, delta, self.gamma0, hs, (max(sigma, 0.0), its)

    def _feasible(self, a: np.ndarray, c: float, beta: float, rho: np.ndarray) -> bool:
        ok = float(a @ rho) - c * math.sqrt(float(rho @ rho)) + beta >= -1e-9 * (1.0 + abs(beta))
        if ok and self.r_bounds is not None:
            r = rho + self._rbar
            ok = bool(np.all(r >= self.r_bounds[:, 0] - 1e-12) and np.all(r <= self.r_bounds[:, 1] + 1e-12))
        return ok

    def constraint_residual(self, u, r) -> float:
        a, c, beta, _, _ = self.terms(list(u))
        rho = np.asarray(r, float) - self._rbar
        return float(a @ rho) - c * math.sqrt(float(rho @ rho)) + beta
