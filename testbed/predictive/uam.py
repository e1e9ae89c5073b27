"""UAM terrain avoidance with a prediction-based CBF: the case of Mesbah, Roshanian and Ginchev.

Seed ``pb-cbf-uam-obstacle-avoidance-mesbah-roshanian-ginchev-2026``:

* plant: the planar quadrotor air taxi of Section 3 (:class:`testbed.models.UAMModel`,
  eq. 20, Table 1), whose FMU is ``builtin:uam``;
* terrain (Section 3.3, eqs. 22-24, Table 2): a hill plus a building,

      y_T = y_H + y_B,
      y_H = a_H [sech((x1 - b_H - d_H)/c_H) + sech((x1 + b_H - d_H)/c_H)],
      y_B = a_B [tanh((x1 + b_B - d_B)/c_B) - tanh((x1 - b_B - d_B)/c_B)],

  with ``a_H = 6.5 m, b_H = 2.8 m, c_H = 3.7 m, d_H = 75 m`` and
  ``a_B = 10.2 m, b_B = 16.5 m, c_B = 0.5 m, d_B = 250 m`` (the seed's text
  lost the signs; these are the ones that give a hill of about 10 m at 75 m
  and a 20.4 m high, 33 m wide building centred at 250 m);
* safe set ``h(x) = x2 - y_T(x1) >= 0`` (eqs. 25-26), for which ``L_G h = 0``;
* approximate escape set (eqs. 29-30): ``eps(x) <= eps0`` and ``x4 >= 0``,
  ``eps = (x3/v_n)^2 + (x5/theta_n)^2 + (x6/omega_n)^2``: horizontal
  velocity, pitch and pitch rate nulled, climbing;
* escape controller (Section 4.2, eqs. 31-37) with ``a(x) = 2 u_bar``
  (full thrust): pitch reference ``x5d = -theta0 tanh(x3/v0)`` (eq. 32:
  tilt against the horizontal velocity), pitch-rate reference ::

      x6d = -(theta0/v0) sech^2(x3/v0) (a sin x5 - c x3 v) - omega0 tanh(e_theta/theta1),

  ``e_theta = x5 - x5d`` (eq. 34), and the dynamic-inversion law (eq. 35)
  ``u1 = a``, ``u2 = l (dx6d/dx . f_hat(x) - k_S sgn(e_omega))``,
  ``f_hat = f(x, [a, 0])``, ``e_omega = x6 - x6d``, saturated into the box
  (eq. 36); parameters of Table 3: ``theta0 = 20 deg``, ``theta1 = 5 deg``,
  ``omega0 = 30 deg/s``, ``v0 = 1 m/s``, ``v_n = 0.1 m/s``,
  ``theta_n = 0.5 deg``, ``omega_n = 1.5 deg/s``, ``eps0 = 0.15``,
  ``alpha_c = 1``.

Choices not given by the seed (stated here so they can be changed): the
sliding gain ``k_S = 2 rad/s^2`` and the sign function replaced by
``sat(e_omega/phi)`` with boundary layer ``phi = 0.1 rad/s`` (the sign of
eq. 35 chatters in a sampled prediction); the nominal cruise controller
(:class:`CruiseController`: altitude and speed hold by thrust vectoring,
the seed only says "regulated by a nonlinear control system"); the
prediction step ``dt = 0.05 s`` with ``h`` sampled 5 times per step on the
RK4 dense output (every 0.01 s, 0.33 m at cruise: the building edges are
0.5 m wide; sampling only at the RK4 nodes let the minimum slip past the
edge by up to 0.1 m and the filter went infeasible), and ``T_max = 10 s``.
Against a 0.01 s / 4-sample reference the default prediction's ``h_P`` is
within 1.1 cm along the closed-loop run.

Numerics: the casadi terrain and escape law write ``tanh``, ``sech`` and
``sech^2`` with one ``exp`` each (:mod:`testbed.predictive.hyperbolic`; the
same functions to a few roundoffs, derivatives included), because the
prediction evaluates them thousands of times per filter step; the numpy
terrain keeps libm's.

The C engine's skip of dense samples uses :meth:`Terrain.upper`, an
exp-free upper bound of ``y_T`` over an interval (proved in its docstring):
on the closed-loop run of ``campaigns/uam_terrain.toml`` it spares the inner
samples of 93 % of the prediction steps.

Comparison: :func:`uam_hocbf` builds the high-order CBF (relative degree 2
in ``u1``; Xiao-Cassandras-Belta survey eqs. 6, 8) of the same ``h`` with
the same input box, with the filter helper's :class:`~testbed.filters.SafetyFilter`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.models.uam import UAMModel
from testbed.predictive import hyperbolic
from testbed.predictive.pbcbf import PBCBF

__all__ = ["CruiseController", "EscapeParameters", "Terrain", "uam_design", "uam_escape", "uam_hocbf",
           "uam_pbcbf"]

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Terrain:
    """Hill plus building terrain of Table 2 (eqs. 22-24, module docstring).

    Parameters
    ----------
    a_h, b_h, c_h, d_h : float
        Hill: height of each hump, half the spacing of the humps, width, centre [m].
    a_b, b_b, c_b, d_b : float
        Building: half its height, half its width, edge width, centre [m].
    """

    a_h: float = 6.5
    b_h: float = 2.8
    c_h: float = 3.7
    d_h: float = 75.0
    a_b: float = 10.2
    b_b: float = 16.5
    c_b: float = 0.5
    d_b: float = 250.0

    def expr(self, x1):
        """The terrain height ``y_T(x1)`` (eqs. 22-24) on casadi symbols or numpy arrays.

        Parameters
        ----------
        x1 : numpy.ndarray or casadi.SX
            Horizontal position [m].

        Returns
        -------
        numpy.ndarray or casadi.SX
            Terrain height [m], of the type and shape of ``x1``.
        """
        if isinstance(x1, (ca.SX, ca.MX, ca.DM)):
            # one exp per function (testbed.predictive.hyperbolic): the prediction samples the terrain
            # hundreds of times per step
            sech, tanh = hyperbolic.sech, hyperbolic.tanh
        else:
            sech, tanh = (lambda z: 1.0 / np.cosh(z)), np.tanh
        yh = self.a_h * (sech((x1 - self.b_h - self.d_h) / self.c_h) + sech((x1 + self.b_h - self.d_h) / self.c_h))
        yb = self.a_b * (tanh((x1 + self.b_b - self.d_b) / self.c_b) - tanh((x1 - self.b_b - self.d_b) / self.c_b))
        return yh + yb

    def __call__(self, x1):
        return self.expr(np.asarray(x1, float))

    def upper(self, lo, hi):
        """An upper bound of ``y_T`` over ``lo <= x1 <= hi`` [m] (casadi SX; no exp, see below).

        Each hump ``a sech((x1 - c) / c_h)`` decreases with the distance ``d`` of ``x1`` to its centre
        ``c = d_h -+ b_h``, and ``cosh t >= 1 + t^2 / 2``, so over the interval it is at most
        ``max(a_h, 0) / (1 + t^2 / 2)``, ``t = d / |c_h|`` with ``d`` the interval's distance to ``c``.
        The building term is even about ``d_b`` and decreases with the distance ``d`` to it (for
        ``b_b >= 0``), so it is at most its value at the interval's nearest point,
        ``a_b [tanh((b_b + d) / c_b) + tanh(v)] <= a_b (1 + tanh v)``, ``v = (b_b - d) / |c_b|``, and for
        ``v < 0``, ``1 + tanh v = 2 / (1 + e^{2|v|}) <= 1 / (1 + |v| + v^2)`` (``e^y >= 1 + y + y^2 / 2``);
        for ``a_b < 0`` or ``b_b < 0`` the bound is ``2 |a_b|``.  A zero width gives NaN (no bound).

        Parameters
        ----------
        lo, hi : casadi.SX or float
            The interval of ``x1`` [m].
        """
        T = {k: ca.SX(getattr(self, k)) for k in ("a_h", "b_h", "c_h", "d_h", "a_b", "b_b", "c_b", "d_b")}

        def pos(z):  # max(z, 0) as a select (fmax is a libm call in the generated C)
            return ca.if_else(z > 0.0, z, 0.0)

        def dist(c):
            return pos(ca.if_else(lo - c >= c - hi, lo - c, c - hi))

        ah = pos(T["a_h"])
        yh = 0.0
        for c in (T["d_h"] - T["b_h"], T["d_h"] + T["b_h"]):
            t = dist(c) / ca.fabs(T["c_h"])
            yh = yh + ah / (1.0 + 0.5 * t * t)
        a_b, b_b = T["a_b"], T["b_b"]
        v = (b_b - dist(T["d_b"])) / ca.fabs(T["c_b"])
        yb = ca.if_else(v >= 0.0, 2.0 * a_b, a_b / (1.0 + ca.fabs(v) + v * v))
        yb = ca.if_else(ca.logic_and(a_b >= 0.0, b_b >= 0.0), yb, 2.0 * ca.fabs(a_b))
        # a zero width makes the terrain itself NaN; say so in the bound too (NaN: nothing skipped)
        bad = ca.logic_or(T["c_h"] == 0.0, T["c_b"] == 0.0)
        return ca.if_else(bad, np.nan, yh + yb)


@dataclass(frozen=True)
class EscapeParameters:
    """Escape controller and escape set parameters (Table 3, SI units), plus ``k_S`` and ``phi`` (not in the seed).

    Parameters
    ----------
    theta0 : float
        Largest pitch reference, ``x5d = -theta0 tanh(x3 / v0)`` [rad].
    theta1 : float
        Pitch-error scale of the pitch-rate reference [rad].
    omega0 : float
        Largest pitch-rate correction [rad/s].
    v0 : float
        Horizontal-speed scale of the pitch reference [m/s].
    v_n, theta_n, omega_n : float
        Normalising horizontal speed [m/s], pitch [rad] and pitch rate [rad/s] of the escape measure ``eps``.
    eps0 : float
        Escape-set threshold of ``eps`` [-].
    alpha_c : float
        Class-K gain of the filter, ``alpha(z) = alpha_c z`` [1/s].
    k_s : float
        Sliding gain of the pitch-rate loop [rad/s^2].
    phi : float
        Boundary layer of the sliding term, ``sat(e_omega / phi)`` [rad/s].
    """

    theta0: float = 20.0 * DEG
    theta1: float = 5.0 * DEG
    omega0: float = 30.0 * DEG
    v0: float = 1.0
    v_n: float = 0.1
    theta_n: float = 0.5 * DEG
    omega_n: float = 1.5 * DEG
    eps0: float = 0.15
    alpha_c: float = 1.0
    k_s: float = 2.0
    phi: float = 0.1


def uam_design(model: UAMModel | None = None, p=None):
    """Numeric design model of the UAM: the plant model's equations at fixed parameters.

    Parameters
    ----------
    model : UAMModel, optional
        The plant model (default :class:`~testbed.models.UAMModel` with Table 1).
    p : array_like, optional
        Its parameter values (default ``model.default_parameters()``).

    Returns
    -------
    x : casadi.SX, shape (6, 1)
        State ``(x, y [m], vx, vy [m/s], theta [rad], omega [rad/s])``.
    f0 : casadi.SX, shape (6, 1)
        Drift.
    G : casadi.SX, shape (6, 2)
        Input matrix of ``(u1, u2)`` [m/s^2].
    consts : (float, float, float)
        ``(c [1/m], l [m], u_bar [m/s^2])``: drag constant, ``2 I_y / (m L)``, input scale.
    model : UAMModel
        The plant model used.
    """
    model = model or UAMModel()
    pv = model.default_parameters() if p is None else np.asarray(p, float)
    f0 = ca.substitute(model.f0, model.p, ca.DM(pv))
    G = ca.substitute(model.g, model.p, ca.DM(pv))
    c, ell, ubar = (float(v) for v in model.constants_fun(pv))
    return model.x, f0, G, (c, ell, ubar), model


def uam_escape(x: ca.SX, f0: ca.SX, G: ca.SX, consts, params: EscapeParameters = EscapeParameters()):
    """Escape controller ``u0(x)`` (eqs. 32-37) and escape event ``max(eps - eps0, -x4)`` as casadi expressions.

    Parameters
    ----------
    x : casadi.SX, shape (6, 1)
        State symbols (:func:`uam_design`).
    f0 : casadi.SX, shape (6, 1)
        Drift.
    G : casadi.SX, shape (6, 2)
        Input matrix.
    consts : (float, float, float)
        ``(c [1/m], l [m], u_bar [m/s^2])`` (:func:`uam_design`).
    params : EscapeParameters
        Gains and escape-set thresholds.

    Returns
    -------
    u0 : casadi.SX, shape (2, 1)
        Escape command ``(u1, u2)`` [m/s^2], within the input box (``u1 = 2 u_bar``: full thrust).
    event : casadi.SX
        Escape event, ``<= 0`` in the escape set.
    """
    c, ell, ubar = consts
    P = params
    a = 2.0 * ubar
    x3, x5, x6 = x[2], x[4], x[5]
    fhat = f0 + ca.mtimes(G, ca.vertcat(a, 0.0))
    # tanh and sech^2 of x3 / v0 from one exp, and their derivatives (dx6d) with no further call
    th3, sech2 = hyperbolic.tanh_sech2(x3 / P.v0)
    x5d = -P.theta0 * th3
    e_theta = x5 - x5d
    x6d = -(P.theta0 / P.v0) * sech2 * fhat[2] - P.omega0 * hyperbolic.tanh(e_theta / P.theta1)
    dx6d = ca.mtimes(ca.jacobian(x6d, x), fhat)
    e_omega = x6 - x6d
    u2 = ell * (dx6d - P.k_s * ca.fmin(ca.fmax(e_omega / P.phi, -1.0), 1.0))
    u0 = ca.vertcat(ca.fmin(ca.fmax(a, 0.0), 2.0 * ubar), ca.fmin(ca.fmax(u2, -ubar), ubar))
    eps = (x3 / P.v_n) ** 2 + (x5 / P.theta_n) ** 2 + (x6 / P.omega_n) ** 2
    event = ca.fmax(eps - P.eps0, -x[3])
    return u0, event


def uam_pbcbf(*, terrain: Terrain = Terrain(), params: EscapeParameters = EscapeParameters(), dt: float = 0.05,
              horizon: float = 10.0, subsamples: int = 5, weight=(1.0, 1.0), compiled: bool | str = "auto",
              name: str = "pbcbf", terrain_parameters: bool = True) -> PBCBF:
    """The PB-CBF terrain filter of Section 4 on the UAM design model (eq. 38 with ``alpha = alpha_c z``).

    Parameters
    ----------
    terrain : Terrain
    params : EscapeParameters
    dt : float
        Prediction step [s].
    horizon : float
        Largest prediction time [s].
    subsamples : int
        Samples of ``h`` per prediction step (the building edges are 0.5 m
        wide; at 33 m/s one 0.05 s step covers 1.7 m).
    weight : sequence of float, shape (2,)
        Diagonal QP weight on ``(u1, u2)`` [(m/s^2)^-2].
    compiled : {"auto", True, False}
    name : str
    terrain_parameters : bool
        Make the eight numbers of the terrain (Table 2) parameters of the filter, ``terrain.a_h`` ..
        ``terrain.d_b`` [m] (tunable in its FMU: the terrain comes as a parameter table); False folds them
        into the expressions.
    """
    x, f0, G, consts, model = uam_design()
    c, ell, ubar = consts
    table = []
    if terrain_parameters:
        fields = ("a_h", "b_h", "c_h", "d_h", "a_b", "b_b", "c_b", "d_b")
        syms = {k: ca.SX.sym(f"terrain.{k}") for k in fields}
        table = [(f"terrain.{k}", syms[k], float(getattr(terrain, k)), "m") for k in fields]
        terrain = type(terrain)(**syms)
    h = x[1] - terrain.expr(x[0])
    u0, event = uam_escape(x, f0, G, consts, params)
    # h = y - y_T(x) >= lo_y - sup y_T over the box: lets the C engine skip the dense samples of the steps that
    # stay clear above the minimum so far (the same outputs)
    return PBCBF(x, f0, G, h, u0, event, u_min=[0.0, -ubar], u_max=[2.0 * ubar, ubar], alpha=params.alpha_c,
                 dt=dt, horizon=horizon, subsamples=subsamples, weight=weight, state_names=model.state_names,
                 input_names=model.input_names, compiled=compiled, name=name, params=table,
                 h_lower=lambda lo, hi: lo[1] - terrain.upper(lo[0], hi[0]))


def uam_hocbf(*, terrain: Terrain = Terrain(), alpha1: float = 1.0, alpha2: float = 1.0, weight=(1.0, 1.0),
              compiled: bool | str = "auto", name: str = "hocbf"):
    """High-order CBF of ``h = y - y_T(x)`` on the same model and input box (survey eqs. 6, 8).

    ``h`` has relative degree 2 (in ``u1`` only: ``L_G L_f h = [cos x5 - y_T' sin x5, 0]``);
    ``psi1 = h' + alpha1 h``, row ``psi1' + alpha2 psi1 >= 0``.  Built with
    :class:`testbed.filters.SafetyFilter` (default slack policy on infeasible steps).

    Parameters
    ----------
    terrain : Terrain
        The terrain.
    alpha1, alpha2 : float
        Class-K gains [1/s].
    weight : sequence of float, shape (2,)
        Diagonal QP weight on ``(u1, u2)``.
    compiled : {"auto", True, False}
        Build the QP's C engine.
    name : str
        Name of the filter.

    Returns
    -------
    SafetyFilter
        Barrier ``terrain`` [m].
    """
    from testbed.barriers import DesignModel, Linear, ZeroingCBF
    from testbed.filters import SafetyFilter

    x, f0, G, consts, model = uam_design()
    _, _, ubar = consts
    dm = DesignModel(x, f0, G, state_names=model.state_names, input_names=model.input_names,
                     state_units=[v.unit for v in model.states], input_units=[v.unit for v in model.inputs],
                     u_min=[0.0, -ubar], u_max=[2.0 * ubar, ubar],
                     sample_box=([0.0, 0.0, -40.0, -20.0, -1.0, -2.0], [300.0, 50.0, 40.0, 20.0, 1.0, 2.0]),
                     name="uam")
    cbf = ZeroingCBF(lambda m: m["y"] - terrain.expr(m["x"]), [Linear(alpha1), Linear(alpha2)], name="terrain",
                     relative_degree=2)
    return SafetyFilter(dm, [cbf], weight=np.asarray(weight, float), compiled=compiled, name=name,
                        h_units={"terrain": "m"})


class CruiseController:
    """Nominal altitude and speed hold of the UAM by thrust vectoring (not from the seed; see module docstring).

    Desired accelerations ``ax = k_v (v_ref - vx)``,
    ``ay = w_n^2 (y_ref - y) - 2 zeta w_n vy``; the thrust vector that
    produces them against gravity and drag gives ``u1 = |T|`` and the pitch
    reference ``theta_ref = atan2(Tx, Ty)`` (limited to ``theta_max``);
    a pitch loop ``u2 = l k_q (k_theta (theta_ref - theta) - omega)``.  Both
    commands are clipped to the input box.

    Parameters
    ----------
    y_ref : float
        Altitude [m] (the seed: 5 m).
    v_ref : float
        Horizontal speed [m/s] (the seed: 120 km/h).
    k_v, w_n, zeta, k_theta, k_q : float
        Gains [1/s, rad/s, -, 1/s, 1/s].
    theta_max : float
        Pitch reference limit [rad].
    a_max : float
        Limit of each desired acceleration [m/s^2] (below g, so the thrust
        always points up).
    """

    def __init__(self, y_ref: float = 5.0, v_ref: float = 120.0 / 3.6, *, k_v: float = 0.5, w_n: float = 1.0,
                 zeta: float = 0.8, k_theta: float = 4.0, k_q: float = 8.0, theta_max: float = 40.0 * DEG,
                 a_max: float = 4.0) -> None:
        c, ell, ubar = uam_design()[3]
        self.c, self.ell, self.ubar = c, ell, ubar
        self.y_ref, self.v_ref = float(y_ref), float(v_ref)
        self.k_v, self.w_n, self.zeta, self.k_theta, self.k_q = k_v, w_n, zeta, k_theta, k_q
        self.theta_max, self.a_max = float(theta_max), float(a_max)

    def trim_pitch(self) -> float:
        """Pitch angle of level cruise at ``v_ref`` [rad]."""
        return math.atan2(self.c * self.v_ref ** 2, 9.81)

    def __call__(self, x) -> tuple[float, float]:
        _, y, vx, vy, th, om = x
        v = math.sqrt(vx * vx + vy * vy)
        ax = min(max(self.k_v * (self.v_ref - vx), -self.a_max), self.a_max)
        ay = min(max(self.w_n ** 2 * (self.y_ref - y) - 2.0 * self.zeta * self.w_n * vy, -self.a_max), self.a_max)
        tx = ax + self.c * vx * v
        ty = ay + 9.81 + self.c * vy * v
        u1 = min(max(math.hypot(tx, ty), 0.0), 2.0 * self.ubar)
        th_ref = min(max(math.atan2(tx, ty), -self.theta_max), self.theta_max)
        u2 = self.ell * self.k_q * (self.k_theta * (th_ref - th) - om)
        return u1, min(max(u2, -self.ubar), self.ubar)
