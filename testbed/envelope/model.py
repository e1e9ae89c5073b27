"""Nonlinear design models of a JSBSim aircraft for envelope protection, from its measured aerodynamics.

:func:`pitch_model` returns a control-affine :class:`~testbed.barriers.DesignModel`
of the longitudinal rigid-body motion with the aircraft's own aerodynamics
(:class:`~testbed.envelope.aero.AeroModel`):

states ``x = (alpha [rad], q [rad/s], V [ft/s, true], theta [rad], h [ft])``,
input ``u`` = the pitch command (``fcs/elevator-cmd-norm``, -1 .. 1), and
measured parameters ``p`` (frozen over a step; ports of the filter):
``mach``, ``elevator`` (surface position [rad]), ``pitch_trim`` (the trim
command added to the pilot's by the FCS), ``q_meas`` (pitch rate, see nz
below), ``phi``, ``p``, ``r`` (bank [rad], roll and yaw rate [rad/s]),
``thrust_x``, ``thrust_z`` [lbf], ``thrust_m`` [lbf ft] (propulsion force and
moment in body axes), ``weight`` [lbf], ``rho`` [slug/ft^3] and the calibrated
and equivalent airspeeds ``vc_kts``, ``ve_kts``.

Equations (body axes; the side slip ``beta`` is measured, and matters in a rolling pull, where the
kinematic coupling ``p tan(beta)`` moves alpha by a tenth of a radian per second)::

    Fx = qbar S CX + thrust_x,     Fz = qbar S CZ + thrust_z,     m = weight / g
    V'     = cos(beta) [cos(alpha) (Fx/m - g sin(theta)) + sin(alpha) (Fz/m + g cos(theta) cos(phi))]
    alpha' = q - tan(beta) (p cos(alpha) + r sin(alpha))
             + [cos(alpha) (Fz/m + g cos(theta) cos(phi)) - sin(alpha) (Fx/m - g sin(theta))] / (V cos(beta))
    q'     = [qbar S c Cm + thrust_m + (Izz - Ixx) p r + Ixz (r^2 - p^2)] / Iyy
    theta' = q cos(phi) - r sin(phi)
    h'     = V (cos(alpha) sin(theta) - sin(alpha) cos(theta) cos(phi))
    nz     = -Fz / weight                                   (accelerations/Nz, +1 in level flight)

with ``qbar = rho V^2 / 2`` (``rho`` measured, ``atmosphere/rho-slugs_ft3``),
``qh = q c / (2V)``, and the coefficients of :class:`AeroModel` at the
measured Mach number.  The calibrated airspeed of the airspeed barriers is
``V sqrt(rho / rho0)`` (the equivalent airspeed) times the measured ratio
``vc_kts / ve_kts`` (the compressibility correction).

How the command enters.  The elevator surface follows ``d = F(u + trim)``
(the measured static map of the FCS, piecewise linear).  Around the measured
surface position ``d_m`` the moment is linearized exactly in ``d``::

    Cm(alpha, d) = Cm(alpha, d_m) + dCm/dd(alpha, d_m) (d - d_m),   d - d_m = F'(d_m) (u - u_m),

``u_m = F^-1(d_m) - trim`` the command that holds the surface where it is.
The elevator's direct lift and drag (``CZ``, ``CX`` at ``d``) are taken at
the measured position ``d_m``: the input then reaches ``alpha`` only through
the pitch rate, so every barrier of the angle of attack and the load factor
has relative degree 2 (keeping the direct lift gives relative degree 1 with
an input coefficient too small to act on; the autenrieb slides design the
missile's alpha HOCBF on the same structure).  The load factor of the
barriers uses the measured pitch rate ``q_meas`` in its (small) pitch-rate
term for the same reason.

What the model leaves out (each is a model error the robustness margins of
:mod:`testbed.envelope.protection` cover): actuator dynamics (the surface is
taken to follow the command at once), the FCS's dynamics, the side force and the effect of side slip on the
aerodynamic coefficients (the tables are probed at zero side slip), the
alpha-rate terms of the aerodynamics (probed at the alpha rate the state
has), the change of Mach number, thrust and the yaw/roll rates over one step,
a non-standard atmosphere, and the centre-of-gravity shift (the tables are
about the centre of gravity as loaded).

:func:`roll_model` is the roll axis for bank protection: states
``(phi [rad], p [rad/s])``, input the roll command (``fcs/aileron-cmd-norm``),
``p' = [qbar S b Cl(alpha, a, ph) + (Iyy - Izz) q r + Ixz p q] / Ixx`` and
``phi' = p + tan(theta) (q sin(phi) + r cos(phi))`` with ``alpha``, ``q``,
``r``, ``theta``, ``V``, ``rho``, ``mach`` and the elevator position measured.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from testbed.barriers import DesignModel
from testbed.envelope.aero import G_FPS2, AeroModel

KT_FPS = 1.6878098571011957
RHO0 = 0.0023768922
P0_PSF = 2116.2166
A0_FPS = 1116.4505

#: measured parameters of :func:`pitch_model`: name -> (JSBSim property, unit, default)
PITCH_PARAMS = {
    "mach": ("velocities/mach", "", 0.5),
    "elevator": ("fcs/elevator-pos-rad", "rad", 0.0),
    "pitch_trim": ("fcs/pitch-trim-cmd-norm", "", 0.0),
    "q_meas": ("velocities/q-rad_sec", "rad/s", 0.0),
    "alpha_meas": ("aero/alpha-rad", "rad", 0.0),
    "phi": ("attitude/phi-rad", "rad", 0.0),
    "p": ("velocities/p-rad_sec", "rad/s", 0.0),
    "r": ("velocities/r-rad_sec", "rad/s", 0.0),
    "beta": ("aero/beta-rad", "rad", 0.0),
    "aileron": ("fcs/aileron-cmd-norm", "", 0.0),
    "thrust_x": ("forces/fbx-prop-lbs", "lbf", 0.0),
    "thrust_z": ("forces/fbz-prop-lbs", "lbf", 0.0),
    "thrust_m": ("moments/m-prop-lbsft", "lbf*ft", 0.0),
    "weight": ("inertia/weight-lbs", "lbf", 1.0),
    "rho": ("atmosphere/rho-slugs_ft3", "slug/ft^3", RHO0),
    "vc_kts": ("velocities/vc-kts", "kt", 300.0),
    "ve_kts": ("velocities/ve-kts", "kt", 300.0),
}
#: states of :func:`pitch_model`: name -> (JSBSim property, unit)
PITCH_STATES = {
    "alpha": ("aero/alpha-rad", "rad"),
    "q": ("velocities/q-rad_sec", "rad/s"),
    "V": ("velocities/vt-fps", "ft/s"),
    "theta": ("attitude/theta-rad", "rad"),
    "h": ("position/h-sl-ft", "ft"),
}
ROLL_STATES = {"phi": ("attitude/phi-rad", "rad"), "p": ("velocities/p-rad_sec", "rad/s")}
ROLL_PARAMS = {
    "alpha": ("aero/alpha-rad", "rad", 0.0),
    "q": ("velocities/q-rad_sec", "rad/s", 0.0),
    "r": ("velocities/r-rad_sec", "rad/s", 0.0),
    "theta": ("attitude/theta-rad", "rad", 0.0),
    "V": ("velocities/vt-fps", "ft/s", 500.0),
    "rho": ("atmosphere/rho-slugs_ft3", "slug/ft^3", RHO0),
    "mach": ("velocities/mach", "", 0.5),
    "elevator": ("fcs/elevator-pos-rad", "rad", 0.0),
    "thrust_z": ("forces/fbz-prop-lbs", "lbf", 0.0),
    "weight": ("inertia/weight-lbs", "lbf", 1.0),
}


def pitch_states(aero: AeroModel) -> dict:
    """The states of :func:`pitch_model` for ``aero``: :data:`PITCH_STATES`, plus, with the aircraft's own
    flight-control laws engaged, the elevator surface position ``de`` (``fcs/elevator-pos-rad``): the FCS's
    inner loop is faster than its actuator, so the actuator is part of the design model."""
    if not aero.fcs:
        return dict(PITCH_STATES)
    return {**PITCH_STATES, "de": (aero.fcs.get("surface", "fcs/elevator-pos-rad"), "rad")}


def pitch_params(aero: AeroModel) -> dict:
    """The measured parameters of :func:`pitch_model` for ``aero``: :data:`PITCH_PARAMS`, plus, with the
    aircraft's own flight-control laws engaged (``aero.fcs``), ``fcs_cmd`` (the FCS's surface command,
    e.g. ``fcs/pitch-scheduler``) and ``stick`` (the stick command as applied, ``fcs/elevator-cmd-norm``)."""
    if not aero.fcs:
        return dict(PITCH_PARAMS)
    out = {**PITCH_PARAMS, "fcs_cmd": (aero.fcs["command"], "", 0.0), "stick": (aero.fcs["stick"], "", 0.0)}
    if aero.fcs.get("aileron"):
        # the FCS's roll law moves the aileron (and the F-16's flaperons with it): its position, not the stick
        out["aileron"] = (aero.fcs["aileron"], "", 0.0)
    return out


# -- ISA ----------------------------------------------------------------------------------------
def isa(h):
    """``(rho [slug/ft^3], p [psf], a [ft/s])`` of the ISA at geometric height ``h`` [ft] (SX or float).

    Troposphere (lapse 0.00356616 R/ft) up to 36 089 ft, isothermal above; ``h`` is clamped to
    [-2000, 65000] ft.
    """
    hc = ca.fmin(ca.fmax(h, -2000.0), 65000.0)
    trop = hc < 36089.24
    theta = ca.if_else(trop, 1.0 - 6.8755856e-6 * hc, 0.7519118)
    strat = ca.exp(-(hc - 36089.24) / 20805.8)
    ratio_p = ca.if_else(trop, theta ** 5.2558797, 0.2233609 * strat)
    ratio_rho = ca.if_else(trop, theta ** 4.2558797, 0.2970756 * strat)
    return RHO0 * ratio_rho, P0_PSF * ratio_p, A0_FPS * ca.sqrt(theta)


def calibrated_airspeed_kt(V, h):
    """Calibrated airspeed [kt] from true airspeed ``V`` [ft/s] and height ``h`` [ft] (ISA, subsonic pitot formula)."""
    _, p, a = isa(h)
    M2 = (V / a) ** 2
    qc = p * ((1.0 + 0.2 * M2) ** 3.5 - 1.0)
    return A0_FPS * ca.sqrt(5.0 * ((qc / P0_PSF + 1.0) ** (2.0 / 7.0) - 1.0)) / KT_FPS


# -- interpolation in SX --------------------------------------------------------------------------
def _hat(nodes: np.ndarray, x) -> list:
    """Piecewise-linear interpolation weights at ``x`` (clamped), as SX expressions."""
    n = len(nodes)
    if n == 1:
        return [ca.SX(1.0)]
    xc = ca.fmin(ca.fmax(x, float(nodes[0])), float(nodes[-1]))
    w = []
    for i in range(n):
        parts = []
        if i > 0:
            parts.append((xc - nodes[i - 1]) / (nodes[i] - nodes[i - 1]))
        if i < n - 1:
            parts.append((nodes[i + 1] - xc) / (nodes[i + 1] - nodes[i]))
        up = parts[0] if len(parts) == 1 else ca.fmin(parts[0], parts[1])
        w.append(ca.fmax(0.0, ca.fmin(1.0, up)))
    return w


def _hat_slope(nodes: np.ndarray, x) -> list:
    """d(weights)/dx at ``x`` (the slope of the segment holding ``x``; zero beyond the ends)."""
    n = len(nodes)
    s = [ca.SX(0.0) for _ in range(n)]
    for k in range(n - 1):
        inside = ca.logic_and(x >= nodes[k], x < nodes[k + 1]) if k < n - 2 else \
            ca.logic_and(x >= nodes[k], x <= nodes[k + 1])
        inv = 1.0 / (nodes[k + 1] - nodes[k])
        s[k] = s[k] - ca.if_else(inside, inv, 0.0)
        s[k + 1] = s[k + 1] + ca.if_else(inside, inv, 0.0)
    return s


def simplify_map(cmd: np.ndarray, pos: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Drop the interior nodes of a piecewise-linear map that lie on a straight segment (within ``tol``)."""
    keep = [0]
    for i in range(1, len(cmd) - 1):
        a = keep[-1]
        s1 = (pos[i] - pos[a]) / (cmd[i] - cmd[a])
        s2 = (pos[i + 1] - pos[i]) / (cmd[i + 1] - cmd[i])
        if abs(s1 - s2) > tol * max(1.0, abs(s1)):
            keep.append(i)
    keep.append(len(cmd) - 1)
    return np.asarray(cmd)[keep], np.asarray(pos)[keep]


def _grid(nodes: np.ndarray) -> list[float]:
    """A strictly increasing interpolation grid (a single node becomes a flat two-node grid)."""
    nodes = [float(v) for v in nodes]
    return nodes if len(nodes) > 1 else [nodes[0] - 1.0, nodes[0] + 1.0]


class _Coefficients:
    """SX evaluation of the measured coefficients at the measured Mach number and surface position.

    Evaluation order (it sets the cost of the generated C step): the Chebyshev coefficients of every
    coefficient are interpolated over the Mach and elevator nodes at the measured parameters by
    casadi's linear interpolant (generated to C: a bracket search and the four neighbour nodes per
    step; parameters only, so no Lie derivative differentiates it), then every coefficient is
    ``sum_k c_k T_k(alpha)`` over one shared set of Chebyshev polynomials ``T_k``, whose derivatives
    are all that the barriers' Lie derivatives need.  The surface slope ``dC/dd`` is the same
    interpolation on the segments' difference quotients (piecewise constant in ``d``).
    """

    def __init__(self, aero: AeroModel, mach, d_m, alpha, *, pitch: bool = True, roll: bool = False) -> None:
        self.aero = aero
        #: derived parameters: (symbol, expression in the measured parameters) of every interpolated
        #: coefficient; the design model substitutes them after its Lie derivatives
        self.derived: list[tuple[ca.SX, ca.SX]] = []
        K1 = aero.degree + 1 + len(aero.steps)  # Chebyshev polynomials, then the steps
        mg = _grid(aero.mach)
        # casadi's interpolant extrapolates; the tables hold their end values (as JSBSim's do)
        mach = ca.fmin(ca.fmax(mach, float(aero.mach.min())), float(aero.mach.max()))

        def one_m(tab):  # a single Mach node: a flat two-node grid
            return np.concatenate([tab, tab], axis=0) if len(aero.mach) == 1 else tab

        self.c, self.s, self.cq, self.cl, self.ca = {}, {}, {}, [], {}
        if pitch:
            names = ("CX", "CZ", "Cm")
            dn = np.asarray(aero.elevator_nodes, float)
            d_m = ca.fmin(ca.fmax(d_m, float(dn[0])), float(dn[-1]))
            stack = np.concatenate([one_m(aero.pitch[n]) for n in names], axis=2)  # (nM, nD, 3 K1)
            F = ca.interpolant("tb_aero_md", "linear", [mg, _grid(dn)],
                               np.transpose(stack, (2, 0, 1)).reshape(-1, order="F"))  # output index fastest
            b = F(ca.vertcat(mach, d_m))
            self.c = {n: [self._derive(f"c_{n}_{k}", b[i * K1 + k]) for k in range(K1)] for i, n in enumerate(names)}
            # the moment's surface slope: per segment, held flat across it (grid nodes just inside its ends)
            cm = one_m(aero.pitch["Cm"])
            eps = 1e-7 * max(1e-9, float(np.ptp(dn)))
            sg, sv = [], []
            for j in range(len(dn) - 1):
                slope = (cm[:, j + 1] - cm[:, j]) / (dn[j + 1] - dn[j])  # (nM, K1)
                for dd in (dn[j] + (eps if j > 0 else 0.0), dn[j + 1] - (eps if j < len(dn) - 2 else 0.0)):
                    sg.append(dd)
                    sv.append(slope)
            Fs = ca.interpolant("tb_aero_md_slope", "linear", [mg, sg],
                                np.transpose(np.stack(sv, axis=1), (2, 0, 1)).reshape(-1, order="F"))
            sl = Fs(ca.vertcat(mach, d_m))
            self.s = {"Cm": [self._derive(f"s_Cm_{k}", sl[k]) for k in range(K1)]}
            mt = np.concatenate([one_m(aero.pitch_q[n]) for n in names]
                                + [one_m(aero.pitch_a[n]) for n in names], axis=1)  # (nM, 6 K1)
            mb = ca.interpolant("tb_aero_m", "linear", [mg], mt.T.reshape(-1, order="F"))(mach)
            self.cq = {n: [self._derive(f"q_{n}_{k}", mb[i * K1 + k]) for k in range(K1)] for i, n in enumerate(names)}
            self.ca = {n: [self._derive(f"a_{n}_{k}", mb[(3 + i) * K1 + k]) for k in range(K1)]
                       for i, n in enumerate(names) if np.any(aero.pitch_a[n])}
            self.cadot = {}
            if aero.pitch_adot is not None and np.any(aero.pitch_adot["Cm"]):
                ad = ca.interpolant("tb_aero_adot", "linear", [mg],
                                    one_m(aero.pitch_adot["Cm"]).T.reshape(-1, order="F"))
                mad = ad(mach)
                self.cadot = {"Cm": [self._derive(f"ad_Cm_{k}", mad[k]) for k in range(K1)]}
        if roll:
            dn = np.asarray(aero.elevator_nodes, float)
            d_m = ca.fmin(ca.fmax(d_m, float(dn[0])), float(dn[-1]))
            la = one_m(aero.roll_a)  # (nM, nD, K1)
            Fa = ca.interpolant("tb_aero_roll_a", "linear", [mg, _grid(dn)],
                                np.transpose(la, (2, 0, 1)).reshape(-1, order="F"))
            ra = Fa(ca.vertcat(mach, d_m))
            rp = ca.interpolant("tb_aero_roll_p", "linear", [mg],
                                one_m(aero.roll[:, 1, :]).T.reshape(-1, order="F"))(mach)
            self.cl = [[self._derive(f"l_0_{k}", ra[k]) for k in range(K1)],
                       [self._derive(f"l_1_{k}", rp[k]) for k in range(K1)]]
        self.T = self.basis(alpha)

    def _derive(self, name: str, expr) -> ca.SX:
        sym = ca.SX.sym(name)
        self.derived.append((sym, expr))
        return sym

    def used(self, *exprs) -> list[tuple[ca.SX, ca.SX]]:
        """The derived parameters that ``exprs`` depend on."""
        dep = [s for s, _ in self.derived if any(ca.depends_on(ca.SX(e), s) for e in exprs)]
        return [(s, e) for s, e in self.derived if any(ca.is_equal(s, d) for d in dep)]

    def _series(self, c: list, T: list | None = None):
        return sum(ck * Tk for ck, Tk in zip(c, T or self.T))

    def basis(self, alpha) -> list:
        """The basis at an angle of attack: Chebyshev polynomials ``T_0 .. T_K``, then the smoothed steps."""
        from testbed.envelope.aero import step_function

        aero = self.aero
        lo, hi = aero.alpha_lo, aero.alpha_hi
        a = ca.fmin(ca.fmax(alpha, lo), hi)
        t = (2.0 * a - (lo + hi)) / (hi - lo)
        T = [ca.SX(1.0), t]
        for _ in range(2, aero.degree + 1):
            T.append(2.0 * t * T[-1] - T[-2])
        T = T[: aero.degree + 1]
        return T + [step_function(a, c, aero.step_width) for c in aero.steps]

    def value_at(self, name: str, T: list):
        """``C(alpha_T, d_m)`` on the basis ``T`` of :meth:`basis`."""
        return self._series(self.c[name], T)

    def value(self, name: str, *, slope: bool = False):
        """``C(alpha, d_m)`` or, with ``slope``, ``dC/dd (alpha, d_m)`` at the measured Mach number."""
        return self._series((self.s if slope else self.c)[name])

    def aileron(self, name: str, T: list | None = None):
        """The aileron command's effect on ``name`` per unit command (0 when the probes saw none)."""
        return self._series(self.ca[name], T) if name in self.ca else 0.0

    def rate(self, name: str):
        return self._series(self.cq[name])

    def alpha_rate(self, name: str):
        """The alpha-rate derivative (per unit ``alpha' c / (2 V)``), 0 when the design has none."""
        return self._series(self.cadot[name]) if name in getattr(self, "cadot", {}) else 0.0

    def roll(self, which: int):
        return self._series(self.cl[which])


def pitch_model(aero: AeroModel, *, u_range: tuple[float, float] = (-1.0, 1.0), name: str | None = None):
    """The longitudinal design model (see the module docstring).

    Returns
    -------
    (DesignModel, dict)
        The model, and named SX expressions on it: ``nz`` (the load factor of the barriers),
        ``nz_full`` (with the state's pitch rate), ``kcas`` (calibrated airspeed [kt]), ``qbar``,
        ``rate_errors`` (the per-unit model-error scales of :mod:`testbed.envelope.protection`)
        and ``surface_limits`` (the commands beyond which the surface is saturated, as
        ``(lo, hi)`` expressions in the measured trim).
    """
    states = pitch_states(aero)
    x_names = list(states)
    xs = [ca.SX.sym(n) for n in x_names]
    alpha, q, V, theta, h = xs[:5]
    params = pitch_params(aero)
    pn = list(params)
    P = {n: ca.SX.sym(n) for n in pn}
    g = G_FPS2
    W = ca.fmax(P["weight"], 1.0)
    m = W / g
    Vs = ca.fmax(V, 1.0)
    rho = ca.fmax(P["rho"], 1e-6)
    qbar = 0.5 * rho * Vs * Vs
    S, c, Iyy, Ixx, Izz, Ixz = aero.S, aero.cbar, aero.iyy, aero.ixx, aero.izz, aero.ixz
    co = _Coefficients(aero, P["mach"], P["elevator"], alpha)
    qh = q * c / (2.0 * Vs)
    qh_m = P["q_meas"] * c / (2.0 * Vs)
    # the forces' (small) pitch-rate terms at the measured rate: V' and nz then do not depend on the
    # state q, and the airspeed and load-factor barriers keep the relative degree of the physical path
    # (q -> alpha -> force) instead of a degree-1 path through a tiny input coefficient
    ail = P["aileron"]
    CX = co.value("CX") + co.rate("CX") * qh_m + co.aileron("CX") * ail
    CZ0 = co.value("CZ")
    CZq = co.rate("CZ")
    CZ = CZ0 + CZq * qh_m + co.aileron("CZ") * ail
    Cm = co.value("Cm") + co.rate("Cm") * qh + co.aileron("Cm") * ail
    Cm_d = co.value("Cm", slope=True)
    # the FCS's static map around the measured surface position: slope and holding command
    cmd, pos = simplify_map(aero.elevator_cmd, aero.elevator_pos)
    moving = np.flatnonzero(np.diff(pos) > 1e-9 * max(1e-9, float(np.ptp(pos))))
    seg_c = np.concatenate([[cmd[moving[0]]], cmd[moving + 1]])
    seg_p = np.concatenate([[pos[moving[0]]], pos[moving + 1]])
    wk = _hat(seg_p, P["elevator"])
    u_hold = sum(wk[i] * float(seg_c[i]) for i in range(len(seg_c))) - P["pitch_trim"]
    ks = _hat_slope(seg_p, ca.fmin(ca.fmax(P["elevator"], float(seg_p[0])), float(seg_p[-1]) - 1e-12))
    inv_slope = sum(ks[i] * float(seg_c[i]) for i in range(len(seg_c)))  # d(cmd)/d(pos) on the segment
    k_map = 1.0 / ca.fmax(inv_slope, 1e-9)
    fcs_terms = None
    if aero.fcs:
        fcs_terms = _fcs_law(aero.fcs, P, alpha, q)
        # the surface follows the FCS's command v (its own static map), not the stick
        u_hold, k_map = fcs_terms["v_hold_and_slope"](P["elevator"])
    Fz = qbar * S * CZ + P["thrust_z"]
    cphi, sphi = ca.cos(P["phi"]), ca.sin(P["phi"])
    ca_, sa = ca.cos(alpha), ca.sin(alpha)
    st, ct = ca.sin(theta), ca.cos(theta)
    # wind axes: the lift at the state's alpha, the drag and the thrust's projections at the measured alpha.
    # The drag's (weak) alpha path would give the airspeed barriers relative degree 3 with a control direction
    # set by the drag polar alone (wrong at negative alpha, where pulling reduces drag); frozen over the step,
    # the speed reaches the input through the lift and the flight path (relative degree 4)
    am = P["alpha_meas"]
    Tm = co.basis(am)
    CXm = co.value_at("CX", Tm) + co.rate("CX") * qh_m + co.aileron("CX", Tm) * ail
    CZm = co.value_at("CZ", Tm) + CZq * qh_m + co.aileron("CZ", Tm) * ail
    drag = -(CXm * ca.cos(am) + CZm * ca.sin(am)) * qbar * S
    lift = (CX * sa - CZ * ca_) * qbar * S
    pr, rr = P["p"], P["r"]
    cb, tb = ca.cos(P["beta"]), ca.tan(P["beta"])
    thrust_v = P["thrust_x"] * ca.cos(am) + P["thrust_z"] * ca.sin(am)
    thrust_l = P["thrust_z"] * ca_ - P["thrust_x"] * sa
    kq = qbar * S * c / Iyy
    # the pitching moment's alpha-rate term at the model's own alpha rate (its lift at the state, as below)
    Cm_ad = co.alpha_rate("Cm")
    if not isinstance(Cm_ad, float):
        lift0 = (CX * sa - CZ * ca_) * qbar * S
        adot0 = (q - ca.tan(P["beta"]) * (P["p"] * ca_ + P["r"] * sa)
                 + ((-lift0 + P["thrust_z"] * ca_ - P["thrust_x"] * sa) / m
                    + g * (ca.cos(theta) * ca.cos(P["phi"]) * ca_ + ca.sin(theta) * sa)) / (Vs * ca.cos(P["beta"])))
        Cm = Cm + Cm_ad * adot0 * c / (2.0 * Vs)
    if fcs_terms is None:
        # the command is the surface command: d - d_m = F'(d_m) (u - u_hold)
        cmd0, cmd_u = -u_hold, 1.0
    else:
        # v = v_m + K_u (u - u_m) + K_alpha (alpha - alpha_m) + K_q (q - q_m): the FCS linearized at the
        # measured state, its feedback paths in the drift
        cmd0, cmd_u = fcs_terms["v0"] - u_hold, fcs_terms["K_u"]
    slip = 1.0
    if aero.slipstream and aero.probe_thrust is not None:
        # the elevator works in the slipstream: its moment scales with qbar + kappa T; the part of Cm(alpha, d_m)
        # due to d_m scales the same way
        # (the tables hold it without the slipstream, relative to the neutral probe node d_0)
        d0 = float(aero.elevator_nodes[int(np.argmin(np.abs(aero.elevator_nodes)))])
        slip = 1.0 + float(aero.slipstream) * P["thrust_x"] / ca.fmax(qbar, 1e-6)
        Cm = Cm + (slip - 1.0) * Cm_d * (P["elevator"] - d0)
        Cm_d = slip * Cm_d
    if fcs_terms is None:
        moment = Cm + Cm_d * k_map * cmd0
    else:
        # the actuator as a first-order lag (time constant measured, identify_fcs) towards the surface
        # position the FCS commands: de' = (d_m + F'(d_m) (v - v_hold) - de) / tau
        de = xs[5]
        tau = max(float(aero.fcs.get("actuator_tau", 0.03)), 1e-3)
        moment = Cm + Cm_d * (de - P["elevator"])
    q_dot0 = (kq * moment + P["thrust_m"] / Iyy
              + ((Izz - Ixx) * pr * rr + Ixz * (rr * rr - pr * pr)) / Iyy)
    f = ca.vertcat(
        q - tb * (pr * ca_ + rr * sa) + ((-lift + thrust_l) / m + g * (ct * cphi * ca_ + st * sa)) / (Vs * cb),
        q_dot0,
        cb * ((-drag + thrust_v) / m + g * (ct * cphi * sa - st * ca_)),
        q * cphi - rr * sphi,
        Vs * (ca_ * st - sa * ct * cphi),
    )
    if fcs_terms is None:
        gv = ca.vertcat(0.0, kq * Cm_d * k_map * cmd_u, 0.0, 0.0, 0.0)
    else:
        f = ca.vertcat(f, (P["elevator"] + k_map * cmd0 - de) / tau)
        gv = ca.vertcat(0.0, 0.0, 0.0, 0.0, 0.0, k_map * cmd_u / tau)
    x = ca.vertcat(*xs)
    nz_barrier = -Fz / W
    # the aileron's direct lift (flaperons): a roll filter may always take the aileron back to neutral, so the
    # upper load-factor limit counts the aileron's lift only where it adds to nz, the lower only where it takes
    # away (measured: a rolling pull at 9 g on the F-16 jumped to 9.2 g when the lateral stick was released)
    # (measured parameters only: the equivalent airspeed's dynamic pressure, the aileron effect at the
    # measured alpha; the limits take it as a bound offset and share one Lie chain)
    qbar_e = 0.5 * RHO0 * (P["ve_kts"] * KT_FPS) ** 2
    nz_ail = -qbar_e * S * co.aileron("CZ", Tm) * ail / W
    dparams = co.used(f, gv, nz_barrier, nz_ail)
    if fcs_terms is not None:
        dparams += fcs_terms["derived"]
    p = ca.vertcat(*[P[n] for n in pn], *[sym for sym, _ in dparams])
    v_lo = 0.3 * float(np.min(aero.mach)) * A0_FPS
    model = DesignModel(
        x, f, gv, state_names=x_names, input_names=["elevator"], state_units=[states[n][1] for n in x_names],
        input_units=[""], u_min=[u_range[0]], u_max=[u_range[1]], p=p,
        param_names=pn + [sym.name() for sym, _ in dparams],
        param_values=[params[n][2] if n != "weight" else aero.weight for n in pn] + [0.0] * len(dparams),
        param_units=[params[n][1] for n in pn] + [""] * len(dparams),
        derived={sym.name(): e for sym, e in dparams},
        sample_box=([aero.alpha_lo, -1.0, v_lo, -1.0, 1000.0] + [-0.3] * (len(xs) - 5),
                    [aero.alpha_hi, 1.0, 2.5 * v_lo + 300.0, 1.0, 30000.0] + [0.3] * (len(xs) - 5)),
        name=name or f"{aero.aircraft}/pitch")
    lo_eff, hi_eff = aero.elevator_range
    exprs = {
        "nz": nz_barrier, "nz_aileron": nz_ail, "qbar": qbar, "V": Vs,
        # calibrated airspeed: the equivalent airspeed of the state times the measured ratio CAS / EAS
        # (the compressibility correction, frozen over the step like the density)
        "kcas": Vs * ca.sqrt(rho / RHO0) / KT_FPS * (P["vc_kts"] / ca.fmax(P["ve_kts"], 1.0)),
        "surface_limits": (lo_eff - P["pitch_trim"], hi_eff - P["pitch_trim"]) if fcs_terms is None
        else fcs_terms["stick_limits"],
        # per unit coefficient error: how a coefficient error of one moves alpha', q', V'
        "rate_errors": {"CZ": qbar * S / (m * Vs), "Cm": kq, "CX": qbar * S / m},
        "qh": qh,
        # flight-path angle: sin(gamma) = h' / V
        "gamma": ca.asin(ca.fmin(ca.fmax(ca_ * ca.sin(theta) - sa * ca.cos(theta) * cphi, -1.0), 1.0)),
    }
    return model, exprs


def _fcs_law(fcs: dict, P: dict, alpha, q) -> dict:
    """SX terms of the FCS's pitch law linearized at the measured state (:func:`~testbed.envelope.aero.identify_fcs`).

    The gains are interpolated (linear, clamped) over the grid of calibrated airspeed, density and the
    measured alpha: parameters only, derived parameters of the design model.  Returns ``v0`` (the
    command's value without the stick term: ``v_m - K_u u_m + K_alpha (alpha - alpha_m) + K_q (q - q_m)``),
    ``K_u``, the derived parameters, the surface's static map at the measured position
    (``v_hold_and_slope(d_m) -> (v holding d_m, dd/dv)``) and ``stick_limits`` (the stick range in which
    the FCS's command responds and stays within its own travel).
    """
    kc, rho, al = (np.asarray(fcs[k], float) for k in ("kcas", "rho", "alpha"))
    grids = [_grid(kc), _grid(rho), _grid(al)]

    def pad(t):
        t = np.asarray(t, float)
        for ax, g in enumerate((kc, rho, al)):
            if len(g) == 1:
                t = np.concatenate([t, t], axis=ax)
        return t

    tab = np.stack([pad(fcs[k]) for k in ("K_u", "K_alpha", "K_q")], axis=0)  # (3, nk, nr, na)
    F = ca.interpolant("tb_fcs", "linear", grids, tab.reshape(-1, order="F"))  # output index fastest
    clamp = [ca.fmin(ca.fmax(x, float(g.min())), float(g.max())) for x, g in
             ((P["vc_kts"], kc), (P["rho"], rho), (P["alpha_meas"], al))]
    k = F(ca.vertcat(*clamp))
    syms = [ca.SX.sym(n) for n in ("fcs_K_u", "fcs_K_alpha", "fcs_K_q")]
    derived = [(syms[i], k[i]) for i in range(3)]
    Ku, Ka, Kq = syms
    v0 = P["fcs_cmd"] - Ku * P["stick"] + Ka * (alpha - P["alpha_meas"]) + Kq * (q - P["q_meas"])
    cmd, pos = simplify_map(np.asarray(fcs["map_cmd"], float), np.asarray(fcs["map_pos"], float))
    moving = np.flatnonzero(np.diff(pos) > 1e-9 * max(1e-9, float(np.ptp(pos))))
    seg_c = np.concatenate([[cmd[moving[0]]], cmd[moving + 1]])
    seg_p = np.concatenate([[pos[moving[0]]], pos[moving + 1]])

    def hold(d_m):
        wk = _hat(seg_p, d_m)
        v_hold = sum(wk[i] * float(seg_c[i]) for i in range(len(seg_c)))
        ks = _hat_slope(seg_p, ca.fmin(ca.fmax(d_m, float(seg_p[0])), float(seg_p[-1]) - 1e-12))
        inv = sum(ks[i] * float(seg_c[i]) for i in range(len(seg_c)))
        return v_hold, 1.0 / ca.fmax(inv, 1e-9)

    # the stick's own range (the FCS clips stick + trim) and the range keeping v within the surface's travel
    s_lo, s_hi = (float(v) for v in fcs["stick_range"])
    v_lo, v_hi = float(seg_c[0]), float(seg_c[-1])
    kpos = ca.fmax(Ku, 1e-3)
    lo = ca.fmax(s_lo - P["pitch_trim"], P["stick"] + (v_lo - P["fcs_cmd"]) / kpos)
    hi = ca.fmin(s_hi - P["pitch_trim"], P["stick"] + (v_hi - P["fcs_cmd"]) / kpos)
    return {"v0": v0, "K_u": Ku, "derived": derived, "v_hold_and_slope": hold, "stick_limits": (lo, ca.fmax(lo, hi))}


def roll_model(aero: AeroModel, *, u_range: tuple[float, float] = (-1.0, 1.0), name: str | None = None):
    """The roll-axis design model (see the module docstring); returns ``(DesignModel, exprs)``."""
    phi, p = ca.SX.sym("phi"), ca.SX.sym("p")
    pn = list(ROLL_PARAMS)
    P = {n: ca.SX.sym(n) for n in pn}
    Vs = ca.fmax(P["V"], 1.0)
    qbar = 0.5 * ca.fmax(P["rho"], 1e-6) * Vs * Vs
    b = aero.span
    co = _Coefficients(aero, P["mach"], P["elevator"], P["alpha"], pitch=True, roll=True)
    La = co.roll(0)
    Lp = co.roll(1)
    kl = qbar * aero.S * b / aero.ixx
    ph = p * b / (2.0 * Vs)
    f = ca.vertcat(p + ca.tan(P["theta"]) * (P["q"] * ca.sin(phi) + P["r"] * ca.cos(phi)),
                   kl * Lp * ph + ((aero.iyy - aero.izz) * P["q"] * P["r"] + aero.ixz * p * P["q"]) / aero.ixx)
    gv = ca.vertcat(0.0, kl * La)
    # the load factor as the aileron command changes it (flaperons that also deflect symmetrically with the
    # aileron, as the F-16's do: 0.4 of lift coefficient per unit command): nz = nz0 + nz_a a, all measured
    W = ca.fmax(P["weight"], 1.0)
    qh_m = P["q"] * aero.cbar / (2.0 * Vs)
    cz0 = co.value("CZ") + co.rate("CZ") * qh_m
    nz0 = -(qbar * aero.S * cz0 + P["thrust_z"]) / W
    nz_a = -qbar * aero.S * co.aileron("CZ") / W
    dparams = co.used(f, gv, nz0, nz_a)
    model = DesignModel(ca.vertcat(phi, p), f, gv, state_names=["phi", "p"], input_names=["aileron"],
                        state_units=["rad", "rad/s"], input_units=[""], u_min=[u_range[0]], u_max=[u_range[1]],
                        p=ca.vertcat(*[P[n] for n in pn], *[sym for sym, _ in dparams]),
                        param_names=pn + [sym.name() for sym, _ in dparams],
                        param_values=[ROLL_PARAMS[n][2] for n in pn] + [0.0] * len(dparams),
                        param_units=[ROLL_PARAMS[n][1] for n in pn] + [""] * len(dparams),
                        derived={sym.name(): e for sym, e in dparams},
                        sample_box=([-2.0, -3.0], [2.0, 3.0]), name=name or f"{aero.aircraft}/roll")
    return model, {"rate_errors": {"Cl": kl}, "qbar": qbar, "nz0": nz0, "nz_a": nz_a}
