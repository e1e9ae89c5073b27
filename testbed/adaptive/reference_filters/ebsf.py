"""Form ``ebsf``: the error-based safety filter (worst-case / nominal interpolation on the plant state)."""

from __future__ import annotations

import math

import numpy as np

from testbed.adaptive.reference_filters.base import ReferenceFilter, positive

__all__ = ["EBSFFilter"]


class EBSFFilter(ReferenceFilter):
    """Error-based safety filter (seed, "Formal Safety Guarantees with an Error-Based Safety Filter").

    The seed's idea: near the boundary choose ``r`` so that the *plant's*
    barrier does not decrease for the worst-case uncertainty; far from it
    choose ``r`` as though adaptation were complete; interpolate in between,
    with a window whose width shrinks with ``e_x``.  (The slide's formula is
    not legible; the construction below is this project's.)  With the MRAC's
    present control ``v(r) = u_fb + theta_r_hat' (r - r_trim)`` (inputs from the
    MRAC block) and the plant class ``z' = A0 z + B (lam v - W(x) theta)``:

    * nominal ("adaptation complete": the plant moves as the reference model)::

          C_nom(r) = grad H(x_p) . (A_m z_p + B_m (r - r_trim)) + gamma H(x_p)

    * worst case over ``lam in [lam_lo, lam_hi]`` and ``theta`` in its box::

          C_wc(r, lam) = grad H(x_p) . A0 z_p + lam g . v(r) + min_theta (-g . W(x_p) theta) + gamma H(x_p),
          g = B' grad H(x_p)

      (the minimum over the box is explicit, interval arithmetic);

    * the constraint, for ``lam = lam_lo`` and ``lam = lam_hi`` (it is affine in
      ``lam``, so the two ends cover the interval)::

          (1 - beta) C_nom(r) + beta C_wc(r, lam) >= 0,
          beta = clip((2 w - H(x_p)) / w, 0, 1),   w = w0 + kappa_w |e_x| .

    Two affine rows in ``r``, solved in closed form (KKT cases).

    Guarantee: ``h(x_p(t)) >= 0`` if the plant is in the stated class with the
    stated bounds, the chain starts safe (``psi_k(x_p(0)) >= 0``), the
    worst-case rows are feasible whenever ``H(x_p) <= w`` and the control
    ``v(r)`` is applied as computed (no saturation, no actuator lag): there
    ``beta = 1`` and the true plant satisfies ``H(x_p)' >= -gamma H(x_p)``, so
    ``H(x_p)`` cannot cross zero.  Away from the boundary the filter is
    nominal; as ``e_x -> 0`` the window shrinks to ``w0``.  Only a scalar
    effectiveness ``Lambda = lam I`` (or one input) is handled.

    Parameters
    ----------
    w0 : float
        Minimum window width, unit of ``H``.
    kappa_w : float, optional
        Window growth per unit of ``|e_x|`` (default the barrier's ``L1``).
    **kw
        Passed to :class:`~testbed.adaptive.reference_filters.base.ReferenceFilter` (``gamma``, ``r_bounds``,
        ``step_size``).
    """

    form = "ebsf"
    extra_outputs = ("beta", "window")

    def __init__(self, name, design, barrier, *, w0: float = 0.05, kappa_w: float | None = None, **kw) -> None:
        super().__init__(name, design, barrier, **kw)
        owner = f"filter {name!r}"
        self.w0 = positive(owner, "w0", w0)
        self.kappa_w = positive(owner, "kappa_w", barrier.L1 if kappa_w is None else kappa_w, zero_ok=True)
        pc = design.plant
        self.lam_lo, self.lam_hi = pc.lam_range
        self._pc = pc
        self._A0_l = pc.A0.tolist()
        self._BT_l = pc.B.T.tolist()
        self._xbar_l = pc.x_trim.tolist()
        self._rbar_l = design.r_trim.tolist()
        self._th_lo, self._th_hi = pc.theta_lo.tolist(), pc.theta_hi.tolist()

    def rows(self, u):
        rs, xm, xp = self.split(u)
        p, n, m = self.p, self.n, self.m
        k0 = p + 2 * n
        ufb = u[k0:k0 + m]
        thr = u[k0 + m:k0 + m + p * m]
        hm, Hm = self.barrier.value(xm)
        hp, Hp, a_n, drift_p, g = self.barrier.terms_full(xp)
        gam = self.gamma0
        c_n = drift_p + gam * Hp
        gB = [sum(bj * gj for bj, gj in zip(brow, g)) for brow in self._BT_l]
        a_q = [sum(thr[k * m + i] * gB[i] for i in range(m)) for k in range(p)]
        q0 = sum(gi * ui for gi, ui in zip(gB, ufb)) - sum(aq * rb for aq, rb in zip(a_q, self._rbar_l))
        xb = self._xbar_l
        z = [xp[k] - xb[k] for k in range(n)]
        c_w = gam * Hp
        for j in range(n):
            gj = g[j]
            if gj != 0.0:
                row = self._A0_l[j]
                c_w += gj * sum(row[k] * z[k] for k in range(n))
        if self._pc.q:
            rho = (self._pc.W(np.asarray(xp, float)).T @ np.asarray(gB)).tolist()
            c_w -= sum(max(ri * lo, ri * hi) for ri, lo, hi in zip(rho, self._th_lo, self._th_hi))
        ne = math.sqrt(sum((a - b) ** 2 for a, b in zip(xp, xm)))
        w = self.w0 + self.kappa_w * ne
        beta = min(1.0, max(0.0, (2.0 * w - Hp) / w))
        nb = 1.0 - beta
        rows = []
        for lam in (self.lam_lo, self.lam_hi):
            a = [nb * an + beta * lam * aq for an, aq in zip(a_n, a_q)]
            rows.append((a, -nb * c_n - beta * (lam * q0 + c_w)))
        return rows, (hm, Hm, hp, Hp), 0.0, gam, (beta, w)
