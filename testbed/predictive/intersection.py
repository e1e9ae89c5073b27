"""Two cars at a straight intersection: predictive CBF against an exponential CBF.

The "Cars Straight Intersection" case of the Breeden-Panagou seed: car 1 on
the x axis, car 2 on the y axis, path coordinates ``z1``, ``z2`` (positions
``l1 = (z1, 0)``, ``l2 = (0, z2)``), double integrators ``z_i'' = u_i``,
state ``x = (z1, z2, z1', z2')``; safety requirement (seed: ``rho - |l1 - l2|
<= 0``; testbed sign) ``h = |l1 - l2| - rho >= 0``; nominal controller
``u_nom = -k ((z1', z2') - v_cmd)`` (speed hold), and ::

    u = argmin |u - u_nom|^2  s.t.  phi' >= -alpha(phi),   phi in {H_ecbf, H_1}.

The exponential CBF (Nguyen and Sreenath, the seed's comparison) is built
with the filter helper's :class:`~testbed.barriers.ExponentialCBF` (relative
degree 2); the predictive CBF with :class:`~testbed.predictive.pcbf.PCBF`.

Numbers (the seed gives none): ``rho = 5 m``, ``v_cmd = 10 m/s`` for both,
``k = 1 1/s``, car 1 at ``-40 m`` and car 2 at ``-42 m`` (on the nominal
paths they meet 1.4 m apart at ``t = 4.1 s``); PCBF horizon 10 s,
``m(lambda) = 0.5 lambda^2`` (``gamma = 0.5 m/s^2``, so ``H_1 >= 0`` at the start),
``alpha = 1 1/s``; ECBF poles ``(1, 2) 1/s``.

Left turn ("Cars Left Turn Intersection"; :class:`LeftTurn`).  The seed shows
this case as a figure and a table of computation times only; the geometry
here is this project's reading of an unprotected left turn: car 1 drives north
in its lane ``l1(z1) = (w, z1)``; car 2 comes from the north in the opposite
lane ``x = -w`` and turns left (east) on a quarter circle of radius ``R``
centred at ``(R - w, R - w)`` into the eastbound lane ``y = -w``::

    l2(z2) = (-w, R - w - z2)                                   z2 < 0,
             (R - w - R cos(z2/R), R - w - R sin(z2/R))          0 <= z2 <= pi R / 2,
             (R - w + z2 - pi R / 2, -w)                          z2 > pi R / 2,

continuously differentiable (the tangent is continuous, the curvature jumps
at the ends of the arc).  ``w = 3 m``, ``R = 10 m``: the paths cross at
``(3, -2.17) m`` (``z1 = -2.17 m``, ``z2 = 11.59 m``); the lanes are ``2 w = 6 m``
apart, more than ``rho``, so that the cars may pass each other in opposite
lanes (with ``2 w < rho`` a car waiting to turn is already unsafe and both
filters reverse it).  Car 1 at ``-42.2 m`` holds 10 m/s, car 2 at ``-18.5 m``
holds 7 m/s (4.9 m/s^2 lateral in the turn); on the nominal paths car 1
reaches the crossing 0.3 s before car 2 (closest approach 1.28 m, at
``t = 4.11 s``): the turning car has to yield.  The seed's timing comparison (ECBF, PCBF,
NMPC with the same horizon; MATLAB: 1.1 ms, 6.1 ms, 0.40 s) is reproduced by
:class:`~testbed.predictive.nmpc.NMPCFilter` and
:class:`~testbed.predictive.blocks.FilterTimingBlock`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.predictive.pcbf import PCBF

__all__ = ["GEOMETRIES", "LeftTurn", "Straight", "cars_model", "ecbf_filter", "geometry", "nmpc_filter", "nominal",
           "pcbf_filter", "simulate"]

RHO = 5.0
V_CMD = (10.0, 10.0)
K_NOM = 1.0
X0 = (-40.0, -42.0, 10.0, 10.0)
STATE_NAMES = ("z1", "z2", "v1", "v2")
INPUT_NAMES = ("a1", "a2")


@dataclass(frozen=True)
class Straight:
    """Straight crossing roads: ``l1 = (z1, 0)``, ``l2 = (0, z2)`` (the seed's first case)."""

    name = "straight"
    x0 = X0
    v_cmd = V_CMD

    def positions(self, z1, z2):
        """The cars' positions ``l1 = (z1, 0)`` and ``l2 = (0, z2)`` from their path coordinates.

        Parameters
        ----------
        z1, z2 : float or casadi.SX
            Path coordinates of car 1 and car 2 [m].

        Returns
        -------
        l1, l2 : tuple of (float or casadi.SX)
            ``(x, y)`` of each car [m], numbers for numbers, casadi expressions for symbols.
        """
        return (z1, 0.0 * z1), (0.0 * z2, z2)


@dataclass(frozen=True)
class LeftTurn:
    """Unprotected left turn (module docstring).

    Parameters
    ----------
    w : float
        Lane offset from the road's centre line [m], > 0.
    R : float
        Radius of car 2's turn [m], > ``w``.
    """

    w: float = 3.0
    R: float = 10.0
    name = "left_turn"
    x0 = (-42.2, -18.5, 10.0, 7.0)
    v_cmd = (10.0, 7.0)

    def __post_init__(self) -> None:
        if not (self.w > 0 and self.R > self.w):
            raise ConfigurationError(f"left turn: need R > w > 0, got w = {self.w}, R = {self.R}")

    def positions(self, z1, z2):
        """The cars' positions ``l1 = (w, z1)`` and ``l2(z2)`` (the turning path of the module docstring).

        Parameters
        ----------
        z1, z2 : float or casadi.SX
            Path coordinates of car 1 and car 2 [m].

        Returns
        -------
        l1, l2 : tuple of (float or casadi.SX)
            ``(x, y)`` of each car [m], numbers for numbers, casadi expressions for symbols.
        """
        w, R = self.w, self.R
        c = R - w
        arc = 0.5 * math.pi * R
        if isinstance(z2, (ca.SX, ca.MX)):
            ph = ca.fmin(ca.fmax(z2, 0.0), arc) / R
            x2 = ca.if_else(z2 < 0.0, -w, ca.if_else(z2 <= arc, c - R * ca.cos(ph), c + z2 - arc))
            y2 = ca.if_else(z2 < 0.0, c - z2, ca.if_else(z2 <= arc, c - R * ca.sin(ph), -w))
        elif z2 < 0.0:
            x2, y2 = -w, c - z2
        elif z2 <= arc:
            x2, y2 = c - R * math.cos(z2 / R), c - R * math.sin(z2 / R)
        else:
            x2, y2 = c + z2 - arc, -w
        return (w + 0.0 * z1, z1), (x2, y2)


#: geometries by name
GEOMETRIES = {"straight": Straight, "left_turn": LeftTurn}


def geometry(name: str):
    """The geometry ``name`` with its default dimensions.

    Parameters
    ----------
    name : {"straight", "left_turn"}
        A key of :data:`GEOMETRIES`.

    Returns
    -------
    Straight or LeftTurn

    Raises
    ------
    ConfigurationError
        On an unknown name.
    """
    try:
        return GEOMETRIES[name]()
    except KeyError:
        raise ConfigurationError(f"intersection geometry must be one of {sorted(GEOMETRIES)}, got {name!r}") \
            from None


def separation(geo, z1, z2):
    """Distance between the cars ``|l1(z1) - l2(z2)|``.

    Parameters
    ----------
    geo : Straight or LeftTurn
        The geometry.
    z1, z2 : float or casadi.SX
        Path coordinates [m].

    Returns
    -------
    float or casadi.SX
        Distance [m] (a casadi expression when either coordinate is symbolic).
    """
    (a, b), (c, d) = geo.positions(z1, z2)
    if isinstance(z1, (ca.SX, ca.MX)) or isinstance(z2, (ca.SX, ca.MX)):
        return ca.sqrt((a - c) ** 2 + (b - d) ** 2)
    return math.hypot(a - c, b - d)


def cars_model(geo=None, rho: float = RHO):
    """The two double integrators ``x' = f + g u`` and their safety function, as casadi expressions.

    Parameters
    ----------
    geo : Straight or LeftTurn, optional
        The geometry (default :class:`Straight`).
    rho : float
        Separation kept [m].

    Returns
    -------
    x : casadi.SX, shape (4, 1)
        State ``(z1, z2 [m], v1, v2 [m/s])``.
    f : casadi.SX, shape (4, 1)
        Drift.
    g : casadi.SX, shape (4, 2)
        Input matrix of the accelerations ``(a1, a2)`` [m/s^2].
    h : casadi.SX
        ``|l1 - l2| - rho`` [m], ``>= 0`` safe.
    """
    geo = Straight() if geo is None else geo
    x = ca.SX.sym("x", 4)
    f = ca.vertcat(x[2], x[3], 0.0, 0.0)
    g = ca.vertcat(ca.SX.zeros(2, 2), ca.SX.eye(2))
    h = separation(geo, x[0], x[1]) - rho
    return x, f, g, h


def nominal_expr(x: ca.SX, v_cmd: Sequence[float] = V_CMD, k: float = K_NOM) -> ca.SX:
    """The nominal speed hold ``u_nom(x) = -k ((v1, v2) - v_cmd)`` as a casadi expression.

    Parameters
    ----------
    x : casadi.SX, shape (4, 1)
        State ``(z1, z2 [m], v1, v2 [m/s])``.
    v_cmd : (float, float)
        Commanded speeds [m/s].
    k : float
        Speed gain [1/s].

    Returns
    -------
    casadi.SX, shape (2, 1)
        Accelerations [m/s^2].
    """
    return ca.vertcat(-k * (x[2] - v_cmd[0]), -k * (x[3] - v_cmd[1]))


def nominal(x, v_cmd: Sequence[float] = V_CMD, k: float = K_NOM) -> tuple[float, float]:
    """The nominal speed hold ``u_nom(x) = -k ((v1, v2) - v_cmd)`` on numbers.

    Parameters
    ----------
    x : sequence of float, length 4
        State ``(z1, z2 [m], v1, v2 [m/s])``.
    v_cmd : (float, float)
        Commanded speeds [m/s].
    k : float
        Speed gain [1/s].

    Returns
    -------
    a1, a2 : float
        Accelerations [m/s^2].
    """
    return -k * (x[2] - v_cmd[0]), -k * (x[3] - v_cmd[1])


def pcbf_filter(*, gamma: float = 0.5, alpha: float = 1.0, m_power: float = 2.0, horizon: float = 10.0,
                dt: float = 0.05,
                subsamples: int = 2, v_cmd: Sequence[float] = V_CMD, k: float = K_NOM,
                compiled: bool | str = "auto", name: str = "pcbf", geo=None, rho: float = RHO) -> PCBF:
    """The predictive CBF of the intersection (module docstring).

    Parameters
    ----------
    gamma : float
        Gain of ``m(lambda) = gamma lambda^p`` [m / s^p].
    alpha : float
        Linear class-K gain [1/s].
    m_power : float
        ``p >= 1``.
    horizon : float
        Prediction horizon [s].
    dt : float
        Prediction step [s].
    subsamples : int
        Samples of ``h`` per step.
    v_cmd : (float, float)
        Commanded speeds of the path function's nominal controller [m/s].
    k : float
        Its speed gain [1/s].
    compiled : {"auto", True, False}
        Build the C engine.
    name : str
        Name of the filter.
    geo : Straight or LeftTurn, optional
        The geometry (default :class:`Straight`).
    rho : float
        Separation kept [m].

    Returns
    -------
    PCBF
    """
    x, f, g, h = cars_model(geo, rho)
    return PCBF(x, f, g, h, nominal_expr(x, v_cmd, k), alpha=alpha, gamma=gamma, m_power=m_power, dt=dt,
                horizon=horizon,
                subsamples=subsamples, state_names=STATE_NAMES, input_names=INPUT_NAMES, compiled=compiled,
                name=name)


def ecbf_filter(*, poles: Sequence[float] = (1.0, 2.0), compiled: bool | str = "auto", name: str = "ecbf",
                geo=None, rho: float = RHO):
    """The exponential CBF comparison (relative degree 2), a :class:`~testbed.filters.SafetyFilter`.

    Parameters
    ----------
    poles : sequence of float
        Poles of the exponential CBF [1/s].
    compiled : {"auto", True, False}
        Build the QP's C engine.
    name : str
        Name of the filter.
    geo : Straight or LeftTurn, optional
        The geometry (default :class:`Straight`).
    rho : float
        Separation kept [m].

    Returns
    -------
    SafetyFilter
        Inputs unbounded; barrier ``sep`` [m].
    """
    from testbed.barriers import DesignModel, ExponentialCBF
    from testbed.filters import SafetyFilter

    geo = Straight() if geo is None else geo
    x, f, g, _ = cars_model(geo, rho)
    dm = DesignModel(x, f, g, state_names=STATE_NAMES, input_names=INPUT_NAMES, state_units=["m", "m", "m/s", "m/s"],
                     input_units=["m/s2", "m/s2"], sample_box=([-50.0, -50.0, 0.0, 0.0], [50.0, 50.0, 20.0, 20.0]),
                     name="cars")
    cbf = ExponentialCBF(lambda m: separation(geo, m["z1"], m["z2"]) - rho, poles=list(poles), name="sep",
                         relative_degree=2)
    return SafetyFilter(dm, [cbf], compiled=compiled, name=name, h_units={"sep": "m"})


def nmpc_filter(*, horizon: float = 10.0, dt: float = 0.1, v_cmd: Sequence[float] = V_CMD, k: float = K_NOM,
                geo=None, rho: float = RHO, max_iter: int = 100, name: str = "nmpc"):
    """The NMPC comparison with the PCBF's horizon (:class:`~testbed.predictive.nmpc.NMPCFilter`).

    Parameters
    ----------
    horizon : float
        Horizon [s].
    dt : float
        Node spacing [s].
    v_cmd : (float, float)
        Commanded speeds of the nominal controller the cost tracks [m/s].
    k : float
        Its speed gain [1/s].
    geo : Straight or LeftTurn, optional
        The geometry (default :class:`Straight`).
    rho : float
        Separation kept [m].
    max_iter : int
        IPOPT iteration limit per solve.
    name : str
        Name of the filter.

    Returns
    -------
    NMPCFilter
    """
    from testbed.predictive.nmpc import NMPCFilter

    x, f, g, h = cars_model(geo, rho)
    return NMPCFilter(x, f, g, h, nominal_expr(x, v_cmd, k), horizon=horizon, dt=dt, state_names=STATE_NAMES,
                      input_names=INPUT_NAMES, max_iter=max_iter, name=name)


def simulate(filt, *, t_end: float = 10.0, dt: float = 0.02, x0: Sequence[float] | None = None, geo=None,
             rho: float = RHO) -> dict[str, np.ndarray]:
    """Closed loop (exact double-integrator step with the input held) without the co-simulation core.

    ``geo`` (default straight) gives the paths, its ``x0`` and ``v_cmd`` the start and the nominal speeds.  The
    filter's acceleration is applied as it comes (no bound).

    Parameters
    ----------
    filt : PCBF, NMPCFilter or SafetyFilter
        The filter (:func:`pcbf_filter`, :func:`nmpc_filter`, :func:`ecbf_filter`).
    t_end : float
        Duration [s].
    dt : float
        Sample time [s].
    x0 : sequence of float, length 4, optional
        Initial state ``(z1, z2 [m], v1, v2 [m/s])`` (default the geometry's).
    geo : Straight or LeftTurn, optional
        The geometry (default :class:`Straight`).
    rho : float
        Separation of the recorded ``h`` [m].

    Returns
    -------
    dict of str to ndarray
        ``t`` (n,), ``x`` (n, 4), ``u``, ``u_nom`` (n, 2), ``h``, ``status`` (n,).
    """
    geo = Straight() if geo is None else geo
    x = np.asarray(geo.x0 if x0 is None else x0, float).copy()
    n = int(round(t_end / dt))
    T, X, U, UN, Hs, ST = [], [], [], [], [], []
    from testbed.predictive.nmpc import NMPCFilter

    pcbf = isinstance(filt, (PCBF, NMPCFilter))  # both step on (x, u_nom) lists
    for kk in range(n + 1):
        un = np.array(nominal(x, geo.v_cmd))
        if pcbf:
            out = filt.step(list(x) + list(un))
            u, st = np.array(out[:2]), int(out[filt.idx["status"]])
        else:
            r = filt.solve(x, un)
            u, st = r.u, int(r.status)
        T.append(kk * dt)
        X.append(x.copy())
        U.append(u)
        UN.append(un)
        Hs.append(separation(geo, float(x[0]), float(x[1])) - rho)
        ST.append(st)
        x = np.array([x[0] + dt * x[2] + 0.5 * dt * dt * u[0], x[1] + dt * x[3] + 0.5 * dt * dt * u[1],
                      x[2] + dt * u[0], x[3] + dt * u[1]])
    return {"t": np.array(T), "x": np.array(X), "u": np.array(U), "u_nom": np.array(UN), "h": np.array(Hs),
            "status": np.array(ST)}
