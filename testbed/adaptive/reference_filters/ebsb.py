"""Form ``ebsb``: the error-based safety buffer (a buffer that follows the tracking error and vanishes with it)."""

from __future__ import annotations

import math

from testbed.adaptive.reference_filters.base import ReferenceFilter, positive

__all__ = ["EBSBFilter"]


class EBSBFilter(ReferenceFilter):
    """Error-based safety buffer (seed, "Formal Safety Guarantees with an Error-Based Safety Buffer (EBSB)";
    Fisher, Autenrieb and Annaswamy, *An Error-Based Safety Buffer for Safe Adaptive Control*, arXiv 2510.23491).

    What the seed states.  If ``|grad h| <= kappa`` everywhere, the plant is safe
    whenever ``h(x_m) >= kappa |e_x|`` (``e_x = x_p - x_m``): the reference model is
    farther from the boundary than the plant is from the reference model.  The
    static buffer of Theorem 2 is replaced by ``Delta_ebsb(x_m, e_x)`` in::

        h(x_m, r)' >= -gamma h(x_m) + Delta_ebsb(x_m, e_x),

    designed so that (1) ``h(x_m(t)) >= kappa |e_x(t)|`` for all ``t`` and (2)
    ``Delta_ebsb -> delta`` as ``e_x -> 0``, for a small ``delta > 0``.  It assumes
    the input effectiveness ``Lambda`` known (no input uncertainty).  The slide
    gives no formula for ``Delta_ebsb``, and the construction of the extended
    paper was not available to us; the one below is this project's, built to
    meet (1) and (2) exactly as stated.

    Construction.  On the last level ``H = psi_{d-1}`` of the barrier's chain
    (``H = h`` for relative degree 1; :mod:`testbed.adaptive.reference_barriers`)
    with ``|grad H| <= kappa`` (default the barrier's ``L1``), requirement (1) is
    the barrier ``b(t) = H(x_m) - kappa |e|`` (Euclidean ``|e|``, the state's own
    units) staying non-negative.  Its CBF condition ``b' >= -gamma b + delta`` is::

        grad H(x_m) . (A_m z_m + B_m (r - r_trim)) >= -gamma H(x_m) + Delta_ebsb,
        Delta_ebsb = kappa (gamma |e| + d|e|/dt) + delta .

    One affine row in ``r`` (closed form, like the static buffer).  Then
    ``b(t) >= min(b(0), delta / gamma) >= 0`` from ``b(0) >= 0`` (``e(0) = 0`` with the
    MRAC's ``xm0 = "plant"``), so ``H(x_p) >= H(x_m) - kappa |e| >= 0`` and, with the
    chain's lower levels non-negative at the start, ``h(x_p(t)) >= 0``.  The MRAC
    gives ``e -> 0`` and, its signals being bounded, ``e' -> 0`` (Barbalat), hence
    ``Delta_ebsb -> delta`` (requirement 2): the conservatism vanishes with the
    tracking error, and no bound on the parameter error enters.

    Why ``Lambda`` must be known (this project's reading of the slide's note).
    The rate ``d|e|/dt = e . e' / |e|`` is a measured signal, and the filter
    treats it as independent of the reference it chooses.  With ``Lambda`` known
    the ideal reference gain ``theta_r* = K_r' / lam`` is known, and the error
    dynamics ``e' = A_m e + B lam (theta~_x' z_p + theta~_f' Phi)`` do not contain
    ``r``.  With an unknown ``Lambda``, ``e'`` contains
    ``B lam theta~_r' (r - r_trim)``: the buffer depends on the decision through an
    unknown gain, the measured rate lags the decision, and neither (1) nor the
    feasibility of the row is guaranteed.  The campaigns measure what happens
    then (``campaigns/point_mass_pillar.toml``, ``campaigns/missile_adaptive.toml``).

    Assumptions of the guarantee: the plant is in the class of
    :mod:`testbed.adaptive.design` with ``lam`` known (``lam_range`` a point; the
    estimate of ``theta_r`` then stays at its ideal value when its projection box
    is the point, ``bound_margin = 0``, and drifts within the box otherwise),
    ``|grad H| <= kappa`` along the segments between ``x_p`` and ``x_m``
    (exact for affine barriers, ``kappa = |c_H|``; on the stated region for the
    pillar), ``b(0) >= 0`` and a safe start of the chain, and the row feasible
    within ``r_bounds`` (an infeasible step is reported, never hidden).

    Discrete implementation.  ``d|e|/dt`` is measured: the backward difference
    of the block's own samples, ``(|e_k| - |e_{k-1}|) / h`` (zero at the first
    step), optionally passed through a first-order low-pass of time constant
    ``rate_tau`` (``rate_k = rate_{k-1} + h / (rate_tau + h) (diff_k - rate_{k-1})``).
    With the default ``rate_tau = 0`` the rate is the raw difference (a one-step
    lag, an ``O(h)`` error, covered by ``delta``).  It must not respond to the
    reference the filter chooses at the step before, or the one-step loop
    ``r_k -> e_{k+1} -> rate_{k+1} -> r_{k+1}`` closes.  In the class it does
    only at ``O(h^2)`` (over a held step the plant moves with its open-loop
    matrix, the reference model with ``A_m``), felt on a plant with a large
    ``B K`` such as the missile at 1 kHz on a few steps after a command step.
    Through fast dynamics the design model does not have (an unmodelled fin
    actuator, which does not move within a step) the reference model's own
    response ``h B_m (r - r_trim)`` appears in ``e`` at ``O(h)``; the rate term
    then answers the reference with a gain of about
    ``kappa |e'B_m| / (|e| |grad H . B_m|)``, 1 or more when ``e`` lies along
    ``B_m`` (as that response does, since ``kappa >= |grad H|``), and the
    reference alternates between the bounds of ``R`` on every step (a
    period-two cycle; measured on the missile from the command step to its end).
    ``rate_tau`` of the order of the reference model's fastest time constant
    ``1 / max |eig(A_m)|`` removes the cycle, at the price of a lagged rate:
    requirement (1) then holds only up to ``kappa`` times the rate's lag error
    (measured on the missile through the actuator: ``margin`` down to -0.8
    while ``h(x_p)`` stays positive).  ``tests/test_adaptive.py`` measures all
    three.  Requirement (1) is therefore not assumed but measured: output
    ``margin`` (``b = H(x_m) - kappa |e|``) is to be kept ``>= 0`` by a campaign
    criterion.  Per step: one norm, one difference, one low-pass update, the
    closed-form projection; the state is the previous ``|e|`` and the previous
    rate (deterministic, C-generatable).  Outputs ``e_norm`` (``|e|``),
    ``e_rate`` (the ``d|e|/dt`` used) and ``margin``.

    Parameters
    ----------
    kappa : float, optional
        Bound of ``|grad H|`` (unit of ``H`` per unit of ``|e|``); default the barrier's ``L1``.
    delta : float
        ``delta >= 0``, the buffer's value once the error has vanished (unit of ``H`` per second).
    rate_tau : float
        Time constant of the rate's low-pass, s (``0``: the raw difference).
    **kw
        Passed to :class:`~testbed.adaptive.reference_filters.base.ReferenceFilter` (``gamma``, ``r_bounds``,
        ``step_size``).
    """

    form = "ebsb"
    extra_outputs = ("e_norm", "e_rate", "margin")

    def __init__(self, name, design, barrier, *, kappa: float | None = None, delta: float = 0.0,
                 rate_tau: float = 0.0, **kw) -> None:
        super().__init__(name, design, barrier, **kw)
        owner = f"filter {name!r}"
        self.kappa = positive(owner, "kappa", barrier.L1 if kappa is None else kappa)
        self.delta = positive(owner, "delta", delta, zero_ok=True)
        self.rate_tau = positive(owner, "rate_tau", rate_tau, zero_ok=True)
        self._e_prev = -1.0  # |e| at the previous step; < 0: no previous step
        self._dt = 0.0
        self._rate = 0.0  # filtered rate of the previous step

    def initialize(self, t0: float) -> None:
        self._e_prev, self._dt, self._rate = -1.0, 0.0, 0.0
        super().initialize(t0)  # the C engine's state too

    def c_ebsb(self) -> str:
        """The C of this form (``rf_ebsb_*`` of :mod:`testbed.adaptive.cform`): the same arithmetic as
        :meth:`rows`, :meth:`_rate_at` and :meth:`update`; the state (previous ``|e|``, its step, the previous
        rate) is three doubles of the filter's buffer."""
        from testbed.native.cform import c_double

        return "".join([
            f"#define RF_KAPPA ({c_double(self.kappa)})\n#define RF_EDELTA ({c_double(self.delta)})\n",
            f"#define RF_TAU ({c_double(self.rate_tau)})\n",
            """static double rf_ebsb_norm(const double* io) {
    double s = 0.0, d;
    int i;
    for (i = 0; i < RF_N; ++i) {
        d = io[RF_IN_XP + i] - io[RF_IN_XM + i];
        s += d * d;
    }
    return sqrt(s);
}

/* the filtered d|e|/dt at this step from |e| = ne (state: previous |e| (< 0: none), its step, previous rate) */
static double rf_ebsb_rate(const double* io, double ne) {
    double ep = io[RF_ST], dt = io[RF_ST + 1], rp = io[RF_ST + 2];
    if (ep < 0.0 || dt <= 0.0) return 0.0;
    return rp + dt / (RF_TAU + dt) * ((ne - ep) / dt - rp);
}

/* Delta_ebsb = kappa (gamma |e| + d|e|/dt) + delta; extra: |e|, the rate (the margin is set by the caller) */
static double rf_ebsb_buffer(const double* io, double* extra) {
    double ne = rf_ebsb_norm(io), rate = rf_ebsb_rate(io, ne);
    extra[0] = ne;
    extra[1] = rate;
    return RF_KAPPA * (RF_GAMMA0 * ne + rate) + RF_EDELTA;
}

static void rf_ebsb_advance(double* io) {
    double ne = rf_ebsb_norm(io);
    io[RF_ST + 2] = rf_ebsb_rate(io, ne);
    io[RF_ST] = ne;
    io[RF_ST + 1] = io[RF_H];
}

static void rf_ebsb_reset(double* io) {
    io[RF_ST] = -1.0;
    io[RF_ST + 1] = 0.0;
    io[RF_ST + 2] = 0.0;
}
"""])

    def _e_norm(self, xm, xp) -> float:
        s = 0.0
        for a, b in zip(xp, xm):
            d = a - b
            s += d * d
        return math.sqrt(s)

    def rows(self, u):
        rs, xm, xp = self.split(u)
        g = self.gamma0
        ne = self._e_norm(xm, xp)
        rate = self._rate_at(ne)
        delta = self.kappa * (g * ne + rate) + self.delta
        hm, Hm, a, b = self.model_row(xm, g, delta)
        hp, Hp = self.barrier.value(xp)
        return ((a, b),), (hm, Hm, hp, Hp), delta, g, (ne, rate, Hm - self.kappa * ne)

    def _rate_at(self, ne: float) -> float:
        """The filtered ``d|e|/dt`` at this step, from ``|e| = ne`` (no state change)."""
        if self._e_prev < 0.0 or self._dt <= 0.0:
            return 0.0
        dt = self._dt
        return self._rate + dt / (self.rate_tau + dt) * ((ne - self._e_prev) / dt - self._rate)

    def update(self, t: float, h: float, u: list[float]) -> None:
        rs, xm, xp = self.split(u)
        ne = self._e_norm(xm, xp)
        self._rate = self._rate_at(ne)
        self._e_prev = ne
        self._dt = h
