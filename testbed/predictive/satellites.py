"""Two satellites in intersecting orbits: predictive CBF on the continuous closest approach (Breeden-Panagou).

Source: the seed ``predictive-cbf-breeden-panagou``, "Simulation Results -
Satellites": two satellites at 7.5 km/s in intersecting orbits, a keep-out
radius of 1 km; "Predictive CBF thrusts a quarter orbit in advance when less
control effort is required"; "The minimum sample time to guarantee detection
of an unsafe state is 0.143 s"; "At this discretization interval, NMPC with
the same horizon as the PCBF would require 9800 samples, which is
impractical"; and, in the conclusions, the PCBF "evaluates safety over a
continuous predicted trajectory without fixed sampling (important for
satellite simulations or other rapidly evolving systems)".

Dynamics: two-body (Keplerian) motion of each satellite about a point Earth
(``mu = 3.986004418e14 m^3/s^2``), in an Earth-centred inertial frame, with a
thrust acceleration ``a_i`` [m/s^2] on each, ::

    r_i'' = -mu r_i / |r_i|^3 + a_i,     x = (r_1, v_1, r_2, v_2)  (12 states),  u = (a_1, a_2)  (6 inputs),

the same equations in the plant FMU (:class:`testbed.models.TwoSatellitesModel`)
and in the filters' design model.  No Hill/Clohessy-Wiltshire linearisation:
the orbits cross at a large angle, far outside the relative-motion range where
it holds.

Reading of the seed's numbers (the slides give no orbits).  A sampled
prediction can only guarantee to see an unsafe state if it samples at least
once while the path is inside the keep-out ball; on a pass through its centre
at the relative speed ``v_rel`` that lasts ``2 rho / v_rel``.  With
``rho = 1 km``, 0.143 s means ``v_rel = 14.0 km/s``: two circular orbits of
7.5 km/s (radius ``mu / v^2 = 7086 km``, period 5937 s) crossing at
``2 asin(v_rel / (2 v)) = 137.9 deg``.  9800 samples at 0.143 s means a
horizon ``T = 1400 s`` (0.236 orbits, "about a quarter orbit").  This module
builds that geometry: both satellites reach the line of nodes at the same
instant ``t_c = 1500 s`` after the start (a collision on the nominal, coasting
paths), so the conjunction enters the PCBF's horizon at ``t = 100 s``.  The
campaign measures the unsafe interval of the nominal path (0.1429 s) and the
samples an NMPC would need (``T / 0.1429 = 9800``,
:func:`testbed.predictive.nmpc.samples_needed`).

Predictive CBF on the continuous path (:class:`ClosestApproachPCBF`).  The
path function (coasting, ``u_nom = 0``) is integrated by RK4 with forward
sensitivities (:class:`~testbed.predictive.sensitivity.Rollout`, seeds
``[f(x), g(x)]``) with a 10 s step: 140 steps over the horizon, each moving
the satellites 140 km apart relative to each other, so that sampling ``h``
would miss the 0.14 s unsafe interval entirely.  Instead the relative
position between the RK4 nodes is the cubic Hermite interpolant of the
nodes' relative positions and velocities (the velocities are states, so this
is the rollout's own dense output; its error over a 10 s step is below a
millimetre here), and the times of interest are found on it:

* local minima of the distance where ``dr . dv`` changes sign from ``-`` to
  ``+`` inside a step (Newton's method on ``d/dtheta |P(theta)|^2 = 0``), and
  the two ends of the horizon;
* unsafe path: ``tau_1`` the first local minimum with ``|P| < rho``, ``R``
  the first crossing of ``|P| = rho`` before it (bisection and Newton);
  safe path: ``tau_1`` the least-safe time and ``R = tau_1``;
* ``h(tau_1) = |P(tau_1)| - rho`` with ``grad h = (P/|P|)' dP/dx0`` (at a
  minimum the derivative through ``tau_1`` vanishes; within ``1e-3 rho`` of an
  exact collision, where ``|P|`` has no gradient, ``P/|P|`` is replaced by the
  radial direction made perpendicular to the relative velocity), ``dR/dx0 =
  -(dh/dx0)/(dh/dtau)`` at the crossing, and on a safe path ``dtau_1/dx0 =
  -(d/dx0 D')/D''`` for ``D = |P|^2``.

``H_1 = h(tau_1) + gamma (R - t)^2`` and the one-row QP are those of
:class:`~testbed.predictive.pcbf.PCBF` (the ``h >= 0`` convention of this
project).  ``gamma`` must satisfy ``gamma T^2 > rho`` so that ``H_1 >= 0``
when the collision enters the horizon (default ``6e-4 m/s^2``:
``gamma T^2 = 1176 m``).  ``alpha`` must exceed ``v_rel / (gamma T^2)`` (about
12 /s): while the path is safe and least safe at the horizon's end, ``h(T)``
falls at the closing speed and ``H_1 >= gamma T^2``, so a smaller ``alpha``
makes the filter fight the approach of the horizon's end itself (with
``alpha = 0.01 /s`` it deflects the satellites by 400 km for 1.9 km/s of
delta-v); the default is 20 /s.  The filter then acts once ``gamma R^2``
no longer covers the predicted violation, at ``R = sqrt(rho / gamma) = 1291 s``
before the conjunction.  The rollout is generated to C and called through
casadi (about 0.4 ms); the reduction runs in Python (a few hundred operations
per step).

The "CBF that reacts late" (:func:`satellite_ecbf`) is the exponential CBF of
the same ``h`` (relative degree 2), the seed's comparison in its other cases.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.core.block import PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.filters.codegen import CompileError, compile_source
from testbed.predictive.engine import PredictiveEngine
from testbed.predictive.sensitivity import Rollout

__all__ = [
    "MU", "RHO", "V_ORBIT", "ClosestApproachMonitor", "ClosestApproachPCBF", "closest_approach", "crossing_angle",
    "initial_state", "orbit_radius", "orbital_period", "satellite_ecbf", "satellite_pcbf", "two_body",
]

MU = 3.986004418e14
V_ORBIT = 7500.0
RHO = 1000.0
STATE_NAMES = ("x1", "y1", "z1", "vx1", "vy1", "vz1", "x2", "y2", "z2", "vx2", "vy2", "vz2")
INPUT_NAMES = ("ax1", "ay1", "az1", "ax2", "ay2", "az2")
STATE_UNITS = ("m",) * 3 + ("m/s",) * 3 + ("m",) * 3 + ("m/s",) * 3


def orbit_radius(v: float = V_ORBIT, mu: float = MU) -> float:
    """Radius of the circular orbit of speed ``v``: ``mu / v^2``.

    Parameters
    ----------
    v : float
        Orbital speed [m/s].
    mu : float
        Gravitational parameter [m^3/s^2].

    Returns
    -------
    float
        Radius [m].
    """
    return mu / (v * v)


def orbital_period(v: float = V_ORBIT, mu: float = MU) -> float:
    """Period of the circular orbit of speed ``v``: ``2 pi R / v``.

    Parameters
    ----------
    v : float
        Orbital speed [m/s].
    mu : float
        Gravitational parameter [m^3/s^2].

    Returns
    -------
    float
        Period [s].
    """
    return 2.0 * math.pi * orbit_radius(v, mu) / v


def crossing_angle(sample_time: float = 0.143, rho: float = RHO, v: float = V_ORBIT) -> float:
    """Orbit-plane angle [rad] whose head-on pass lasts ``sample_time`` inside the keep-out ball.

    ``2 rho / v_rel = sample_time`` with ``v_rel = 2 v sin(angle / 2)``.

    Parameters
    ----------
    sample_time : float
        Time the pass through the centre of the ball lasts [s].
    rho : float
        Keep-out radius [m].
    v : float
        Orbital speed of both satellites [m/s].

    Returns
    -------
    float
        Crossing angle [rad].

    Raises
    ------
    ConfigurationError
        When no angle gives that time (``rho / (v sample_time)`` not in (0, 1]).
    """
    s = rho / (v * sample_time)
    if not 0.0 < s <= 1.0:
        raise ConfigurationError(f"no crossing angle gives {sample_time} s inside {rho} m at {v} m/s")
    return 2.0 * math.asin(s)


def initial_state(*, angle_deg: float = 137.9, t_c: float = 1500.0, v: float = V_ORBIT, mu: float = MU,
                  offset: float = 0.0) -> np.ndarray:
    """``(r1, v1, r2, v2)`` [m, m/s] of two circular orbits that meet on the line of nodes at ``t_c`` [s].

    Satellite 1 orbits in the x-y plane, satellite 2 in a plane tilted by
    ``angle_deg`` about the x axis; both are ``n t_c`` behind the node
    ``(R, 0, 0)`` (``n = v / R``).

    Parameters
    ----------
    angle_deg : float
        Angle between the orbit planes [deg].
    t_c : float
        Time at which both reach the node [s].
    v : float
        Orbital speed of both [m/s].
    mu : float
        Gravitational parameter [m^3/s^2].
    offset : float
        Arc length by which satellite 2 is moved forward along its orbit [m] (a nonzero miss distance).

    Returns
    -------
    numpy.ndarray, shape (12,)
        ``(r1 [m], v1 [m/s], r2 [m], v2 [m/s])``, 3 components each, Earth-centred inertial frame.
    """
    R = orbit_radius(v, mu)
    n = v / R
    th = math.radians(angle_deg)
    out = []
    for k, tilt in enumerate((0.0, th)):
        nu = -n * t_c + (offset / R if k == 1 else 0.0)
        p = np.array([R * math.cos(nu), R * math.sin(nu), 0.0])
        w = np.array([-v * math.sin(nu), v * math.cos(nu), 0.0])
        rot = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(tilt), -math.sin(tilt)],
                        [0.0, math.sin(tilt), math.cos(tilt)]])
        out += [rot @ p, rot @ w]
    return np.concatenate(out)


def two_body(mu: float = MU):
    """The two-body dynamics ``x' = f(x) + g u`` of the two satellites as casadi expressions.

    The gravity term is softened by 1 m^2 (``|r|^2 + 1`` in place of ``|r|^2``), as in the plant FMU.

    Parameters
    ----------
    mu : float
        Gravitational parameter [m^3/s^2].

    Returns
    -------
    x : casadi.SX, shape (12, 1)
        State ``(r1 [m], v1 [m/s], r2 [m], v2 [m/s])``.
    f : casadi.SX, shape (12, 1)
        Drift.
    g : casadi.SX, shape (12, 6)
        Input matrix of the thrust accelerations ``(a1, a2)`` [m/s^2].
    """
    x = ca.SX.sym("x", 12)
    parts = []
    for k in (0, 6):
        r, w = x[k:k + 3], x[k + 3:k + 6]
        parts += [w, -mu * r / ca.power(ca.dot(r, r) + 1.0, 1.5)]  # softened by 1 m^2, as the FMU
    f = ca.vertcat(*parts)
    g = ca.SX.zeros(12, 6)
    for i in range(3):
        g[3 + i, i] = 1.0
        g[9 + i, 3 + i] = 1.0
    return x, f, g


# -- the continuous closest approach on the Hermite interpolant ---------------------------------------------
def _basis(th: float):
    t2, t3 = th * th, th * th * th
    b = (2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + th, -2 * t3 + 3 * t2, t3 - t2)
    d = (6 * t2 - 6 * th, 3 * t2 - 4 * th + 1, -6 * t2 + 6 * th, 3 * t2 - 2 * th)
    dd = (12 * th - 6, 6 * th - 4, -12 * th + 6, 6 * th - 2)
    return b, d, dd


class _Segment:
    """Relative position on one RK4 step: ``P(theta) = h00 P0 + h10 dt V0 + h01 P1 + h11 dt V1``."""

    __slots__ = ("c", "dt")

    def __init__(self, P0, V0, P1, V1, dt):
        self.c = np.array([P0, dt * V0, P1, dt * V1])  # (4, 3)
        self.dt = dt

    def at(self, th: float):
        b, d, dd = _basis(th)
        M = np.array([b, d, dd]) @ self.c
        return M[0], M[1], M[2]

    def minimise(self, th: float) -> float:
        """Newton's method on ``P . P' = 0`` from ``th`` in [0, 1] (a bracketed sign change of ``P . P'``)."""
        lo, hi = 0.0, 1.0
        for _ in range(40):
            P, Pd, Pdd = self.at(th)
            g = float(P @ Pd)
            if g < 0.0:
                lo = th
            else:
                hi = th
            hess = float(Pd @ Pd + P @ Pdd)
            nxt = th - g / hess if hess > 0.0 else 0.5 * (lo + hi)
            if not lo < nxt < hi:
                nxt = 0.5 * (lo + hi)
            if abs(nxt - th) < 1e-13:
                return nxt
            th = nxt
        return th

    def crossing(self, rho: float, lo: float, hi: float) -> float:
        """The root of ``|P| = rho`` in ``[lo, hi]`` with ``|P(lo)| >= rho > |P(hi)|`` (bisection + Newton)."""
        th = 0.5 * (lo + hi)
        r2 = rho * rho
        for _ in range(60):
            P, Pd, _ = self.at(th)
            f = float(P @ P) - r2
            if f >= 0.0:
                lo = th
            else:
                hi = th
            fd = 2.0 * float(P @ Pd)
            nxt = th - f / fd if fd < 0.0 else 0.5 * (lo + hi)
            if not lo < nxt < hi:
                nxt = 0.5 * (lo + hi)
            if abs(nxt - th) < 1e-14:
                return nxt
            th = nxt
        return th


def closest_approach(P: np.ndarray, V: np.ndarray, dt: float) -> tuple[float, float]:
    """Least distance and its time on the Hermite interpolant of sampled relative positions and velocities.

    Parameters
    ----------
    P, V : ndarray, shape (N + 1, 3)
        Relative positions [m] and velocities [m/s] at times ``k dt``.
    dt : float
        Sample spacing [s].

    Returns
    -------
    (d_min, t_min) : (float, float)
        [m], [s] from the first sample.
    """
    best = (float(np.linalg.norm(P[0])), 0.0)
    last = float(np.linalg.norm(P[-1]))
    if last < best[0]:
        best = (last, (len(P) - 1) * dt)
    s = np.einsum("ij,ij->i", P, V)
    for k in np.flatnonzero((s[:-1] < 0.0) & (s[1:] >= 0.0)):
        seg = _Segment(P[k], V[k], P[k + 1], V[k + 1], dt)
        th = seg.minimise(float(s[k] / (s[k] - s[k + 1])))
        d = float(np.linalg.norm(seg.at(th)[0]))
        if d < best[0]:
            best = (d, (k + th) * dt)
    return best


class ClosestApproachPCBF(PredictiveEngine):
    """Predictive CBF of the two satellites on the continuous closest approach (module docstring).

    Parameters
    ----------
    rho : float
        Keep-out radius [m].
    gamma : float
        Gain of ``m(lambda) = gamma lambda^2`` [m/s^2].
    alpha : float
        Class-K gain [1/s].
    horizon : float
        ``T`` [s].
    dt : float
        RK4 step of the prediction [s].
    mu : float
        Gravitational parameter [m^3/s^2].
    name : str
    """

    def __init__(self, *, rho: float = RHO, gamma: float = 6e-4, alpha: float = 20.0, horizon: float = 1400.0,
                 dt: float = 10.0, mu: float = MU, compiled: bool | str = "auto", name: str = "pcbf") -> None:
        if not rho > 0:
            raise ConfigurationError(f"satellite PCBF {name!r}: rho must be positive, got {rho}")
        x, f, g = two_body(mu)
        rel = x[0:3] - x[6:9]
        h = ca.sqrt(ca.dot(rel, rel)) - rho
        ro = Rollout(x, f, dt, int(round(horizon / dt)), seed=ca.horzcat(f, g), values=h, grads=h, name="tbp")
        self.rho, self.horizon = float(rho), float(horizon)
        self.tie_radius = 1e-3 * self.rho
        super().__init__("nominal", ro, ca.SX.zeros(6, 1), state_names=STATE_NAMES, input_names=INPUT_NAMES,
                         weight=1.0, u_min=np.full(6, -np.inf), u_max=np.full(6, np.inf), alpha=alpha, gamma=gamma,
                         m_power=2.0, value_name="H", compiled=False, name=name)
        self.engine_reason = "the closest-approach reduction runs in Python"
        if compiled not in (True, False, "auto"):
            raise ConfigurationError(f"satellite PCBF {name!r}: compiled must be True, False or 'auto'")
        if compiled:
            try:
                self._compile_rollout()
                self.engine = "python (rollout in C)"
            except CompileError as exc:
                if compiled is True:
                    raise
                self.engine_reason += f"; rollout on casadi's virtual machine: {exc}"
                warnings.warn(f"satellite PCBF {name!r}: rollout on casadi's virtual machine: {exc}", RuntimeWarning,
                              stacklevel=2)
        self.rollout._trajectory_function()
        self._bind()

    def c_form_refusal(self) -> str:
        """This filter has no C form: its closest-approach reduction runs in Python."""
        return ("its continuous closest-approach reduction (Hermite minimisation and crossing) runs in Python; the "
                "engine's C code (tb_pred.c) implements the sampled reduction, a different filter")

    def c_form(self, **kw):
        """Refuse the export: this filter has no C form (:meth:`c_form_refusal`).

        Parameters
        ----------
        **kw
            The keywords of :meth:`PredictiveEngine.c_form <testbed.predictive.engine.PredictiveEngine.c_form>`
            (not used).

        Raises
        ------
        ExportError
            Always.
        """
        from testbed.native.cform import ExportError

        raise ExportError(f"satellite PCBF {self.name!r} cannot be exported: {self.c_form_refusal()}")

    def _bind(self) -> None:
        """numpy buffers for the rollout function's arguments and results (no casadi-to-numpy conversion)."""
        traj = self.rollout._traj
        buf, trigger = traj.buffer()
        self._x_in = np.zeros(self.n)
        buf.set_arg(0, memoryview(self._x_in))
        self._res = []
        for i in range(traj.n_out()):
            r, c = traj.size_out(i)
            a = np.zeros((r, c), order="F")
            buf.set_res(i, memoryview(a.reshape(-1, order="F")))
            self._res.append(a)
        self._buf, self._trigger = buf, trigger

    def _run(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(X (N+1, n), S (N+1, n, q), h(x))`` of the prediction from ``x``."""
        self._x_in[:] = x
        self._trigger()
        x0, S0, v0, _, Xs, Ss, _, _ = self._res
        n, q, N = self.n, self.rollout.q, self.rollout.n_steps
        X = np.vstack([x0.reshape(1, n), Xs.T])
        S = np.concatenate([S0.reshape(1, n, q), Ss.reshape(n, q, N, order="F").transpose(2, 0, 1)])
        return X, S, float(v0[0, 0])

    def _compile_rollout(self) -> None:
        """Generate the rollout (``mapaccum`` of the RK4 step with sensitivities) to C and load it (0.4 ms a call
        against about 5 ms on casadi's virtual machine)."""
        traj = self.rollout._trajectory_function()
        cg = ca.CodeGenerator("tbsat.c", {"with_header": False, "casadi_real": "double",
                                          "casadi_int": "long long int"})
        cg.add(traj)
        self.library = compile_source(cg.dump())
        self.rollout._traj = ca.external(traj.name(), str(self.library))

    def _direction(self, P: np.ndarray, Pd: np.ndarray, r1: np.ndarray) -> np.ndarray:
        """Gradient of ``|P|`` with respect to ``P``: ``P / |P|``, or, within ``tie_radius`` of an exact collision
        (where ``|P|`` has no gradient and the direction of ``P`` is rounding), the radial direction of satellite 1
        made perpendicular to the relative velocity ``Pd`` (separate the orbits radially), so that the correction
        does not depend on the last bits of the prediction."""
        dn = float(np.linalg.norm(P))
        if dn >= self.tie_radius:
            return P / dn
        w = Pd / max(float(np.linalg.norm(Pd)), 1e-300)
        e = r1 / float(np.linalg.norm(r1))
        e = e - float(e @ w) * w
        return e / float(np.linalg.norm(e))

    def _times_of_interest(self, X: np.ndarray, S: np.ndarray):
        """``(unsafe, h_tau, grad_h, tau, r, grad_r, k)`` of the continuous path (seed directions, shape (q,))."""
        dt, rho = self.rollout.dt, self.rho
        P, V = X[:, 0:3] - X[:, 6:9], X[:, 3:6] - X[:, 9:12]
        SP, SV = S[:, 0:3, :] - S[:, 6:9, :], S[:, 3:6, :] - S[:, 9:12, :]
        N = P.shape[0] - 1
        s = np.einsum("ij,ij->i", P, V)
        cands = []  # (time, k, theta, interior)
        if s[0] >= 0.0:
            cands.append((0.0, 0, 0.0, False))
        for k in np.flatnonzero((s[:-1] < 0.0) & (s[1:] >= 0.0)):
            seg = _Segment(P[k], V[k], P[k + 1], V[k + 1], dt)
            th = seg.minimise(float(s[k] / (s[k] - s[k + 1])))
            cands.append(((k + th) * dt, int(k), th, True))
        if s[N] < 0.0:
            cands.append((N * dt, N - 1, 1.0, False))
        if not cands:  # a path that only recedes and approaches at the ends: the ends
            cands = [(0.0, 0, 0.0, False), (N * dt, N - 1, 1.0, False)]

        def seg_of(k):
            return _Segment(P[k], V[k], P[k + 1], V[k + 1], dt)

        def sens(k, th):
            b, d, dd = _basis(th)
            dP = b[0] * SP[k] + b[1] * dt * SV[k] + b[2] * SP[k + 1] + b[3] * dt * SV[k + 1]
            dPd = d[0] * SP[k] + d[1] * dt * SV[k] + d[2] * SP[k + 1] + d[3] * dt * SV[k + 1]
            return dP, dPd

        def dist(c):
            return float(np.linalg.norm(seg_of(c[1]).at(c[2])[0]))

        first_unsafe = next((c for c in cands if dist(c) < rho), None)
        if first_unsafe is None:
            c = min(cands, key=dist)
            _, k, th, interior = c
            seg = seg_of(k)
            Pt, Pd, Pdd = seg.at(th)
            dn = float(np.linalg.norm(Pt))
            dP, dPd = sens(k, th)
            grad_h = self._direction(Pt, Pd, X[k, 0:3]) @ dP
            tau = (k + th) * dt
            if interior:
                hess = float(Pd @ Pd + Pt @ Pdd)
                grad_th = -2.0 * (Pd @ dP + Pt @ dPd) / (2.0 * hess) if hess > 0.0 else np.zeros_like(grad_h)
                grad_r = dt * grad_th
            else:
                grad_r = np.zeros_like(grad_h)
            return False, dn - rho, grad_h, tau, tau, grad_r, k
        _, k, th, _ = first_unsafe
        seg = seg_of(k)
        Pt = seg.at(th)[0]
        dn = float(np.linalg.norm(Pt))
        dP, _ = sens(k, th)
        grad_h = self._direction(Pt, seg.at(th)[1], X[k, 0:3]) @ dP
        tau = (k + th) * dt
        # the crossing: the last node at or before tau_1 that is outside, then the root after it
        j, hi = k, th
        while j >= 0 and float(np.linalg.norm(P[j])) < rho:
            j, hi = j - 1, 1.0
        if j < 0:  # unsafe now: R = t
            return True, dn - rho, grad_h, tau, 0.0, np.zeros_like(grad_h), k
        segj = seg_of(j)
        thr = segj.crossing(rho, 0.0, hi)
        Pr, Pdr, _ = segj.at(thr)
        dr = float(np.linalg.norm(Pr))
        dPr, _ = sens(j, thr)
        dh_dx = (Pr / dr) @ dPr
        dh_dtau = float(Pr @ Pdr) / (dr * dt)
        grad_r = -dh_dx / dh_dtau if dh_dtau < 0.0 else np.zeros_like(dh_dx)
        return True, dn - rho, grad_h, tau, (j + thr) * dt, grad_r, k

    def evaluate(self, x) -> dict:
        """Prediction and reduction at ``x`` (see :meth:`PredictiveEngine.evaluate`; continuous times of interest)."""
        x = np.asarray(x, float).reshape(self.n)
        X, S, h_now = self._run(x)
        unsafe, h_tau, grad_h, tau, r, grad_r, k = self._times_of_interest(X, S)
        mdot = 2.0 * self.gamma * r
        grad = grad_h + mdot * grad_r
        drift, a = float(grad[0]), grad[1:].copy()
        value = h_tau + self.gamma * r * r
        b = -self.alpha * value - drift
        return {"value": float(value), "a": a, "drift": drift, "b": float(b), "u_ref": np.zeros(self.m),
                "h": h_now, "t_crit": float(tau), "t_end": float(r), "flag": float(unsafe),
                "k": int(k), "k_end": int(k), "x_crit": X[min(k + 1, X.shape[0] - 1)].copy(), "X": X, "S": S}


def satellite_pcbf(**kw) -> ClosestApproachPCBF:
    """The predictive CBF of the satellites.

    Parameters
    ----------
    **kw
        Keywords of :class:`ClosestApproachPCBF` (``rho``, ``gamma``, ``alpha``, ``horizon``, ``dt``, ``mu``,
        ``compiled``, ``name``).

    Returns
    -------
    ClosestApproachPCBF
    """
    return ClosestApproachPCBF(**kw)


def satellite_ecbf(*, poles: Sequence[float] = (0.5, 1.0), rho: float = RHO, mu: float = MU,
                   compiled: bool | str = "auto", name: str = "ecbf"):
    """Exponential CBF of ``h = |r1 - r2| - rho`` on the two-body model (relative degree 2).

    Parameters
    ----------
    poles : sequence of float
        Poles of the exponential CBF [1/s].
    rho : float
        Keep-out radius [m].
    mu : float
        Gravitational parameter [m^3/s^2].
    compiled : {"auto", True, False}
        Build the QP's C engine.
    name : str
        Name of the filter.

    Returns
    -------
    SafetyFilter
        Inputs the thrust accelerations [m/s^2], unbounded; barrier ``sep`` [m].
    """
    from testbed.barriers import DesignModel, ExponentialCBF
    from testbed.filters import SafetyFilter

    x, f, g = two_body(mu)
    big = 2.0 * orbit_radius()
    dm = DesignModel(x, f, g, state_names=STATE_NAMES, input_names=INPUT_NAMES, state_units=list(STATE_UNITS),
                     input_units=["m/s2"] * 6,
                     sample_box=([-big] * 3 + [-1e4] * 3 + [-big] * 3 + [-1e4] * 3,
                                 [big] * 3 + [1e4] * 3 + [big] * 3 + [1e4] * 3), name="two_satellites")

    def h(m):
        dx, dy, dz = m["x1"] - m["x2"], m["y1"] - m["y2"], m["z1"] - m["z2"]
        return ca.sqrt(dx * dx + dy * dy + dz * dz) - rho
    cbf = ExponentialCBF(h, poles=list(poles), name="sep", relative_degree=2)
    return SafetyFilter(dm, [cbf], compiled=compiled, name=name)


class ClosestApproachMonitor(PythonBlock):
    """Continuous closest approach, time inside the keep-out ball and delta-v of the two satellites.

    Between two samples the relative position is the cubic Hermite
    interpolant of the sampled relative positions and velocities (exact to
    well below a millimetre over a 1 s step here), so the minimum distance and
    the time spent inside ``rho`` are measured, not sampled: a pass through the
    1 km ball at 14 km/s lasts 0.14 s, far less than a step.

    Inputs: the 12 states (``x1 .. vz2``, the plant's outputs) and the 6 thrust
    accelerations (``ax1 .. az2``).  Outputs (including the step that ends at
    the current sample): ``d_min`` [m] and ``t_d_min`` [s] (the least distance
    so far and when), ``t_inside`` [s] (total time with ``d < rho``),
    ``delta_v`` [m/s] (``int |a_1| + |a_2| dt``, the thrust held over each step),
    and ``samples_needed``: ``ceil(horizon / t_inside)`` once ``t_inside > 0``
    (0 before), the samples a sampled prediction over ``horizon`` needs to be
    sure to land one inside the unsafe interval this run has shown
    (:func:`testbed.predictive.nmpc.samples_needed`).

    Parameters
    ----------
    name : str
        Block name.
    rho : float
        Keep-out radius [m].
    horizon : float
        The horizon ``samples_needed`` is counted for [s] (the PCBF's).
    """

    def __init__(self, name: str, rho: float = RHO, horizon: float = 1400.0, *, step_size: float | None = None
                 ) -> None:
        if not (rho > 0 and horizon > 0):
            raise ConfigurationError(f"block {name!r}: rho and horizon must be positive, got {rho}, {horizon}")
        ins = [(s, u) for s, u in zip(STATE_NAMES, STATE_UNITS)] + [(a, "m/s2") for a in INPUT_NAMES]
        outs = [("d_min", "m"), ("t_d_min", "s"), ("t_inside", "s"), ("delta_v", "m/s"), ("samples_needed", "")]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.rho, self.horizon = float(rho), float(horizon)
        self._reset()

    def _reset(self) -> None:
        self._prev = None  # (t, P, V)
        self._d_min, self._t_min, self._inside, self._dv = math.inf, 0.0, 0.0, 0.0

    def initialize(self, t0: float) -> None:
        self._reset()

    def _segment(self, t: float, u) -> tuple[float, float, float]:
        """``(d_min, t_min, inside)`` of the step ending at ``t`` (or of the sample itself at the start)."""
        P = np.array([u[0] - u[6], u[1] - u[7], u[2] - u[8]])
        V = np.array([u[3] - u[9], u[4] - u[10], u[5] - u[11]])
        if self._prev is None:
            return float(np.linalg.norm(P)), t, 0.0
        t0, P0, V0 = self._prev
        dt = t - t0
        if dt <= 0.0:
            return float(np.linalg.norm(P)), t, 0.0
        seg = _Segment(P0, V0, P, V, dt)
        d, tm = closest_approach(np.array([P0, P]), np.array([V0, V]), dt)
        inside = 0.0
        if d < self.rho:
            r2 = self.rho * self.rho
            thm = tm / dt

            def f(th):
                p = seg.at(th)[0]
                return float(p @ p) - r2
            a = 0.0 if f(0.0) < 0.0 else _bisect(f, 0.0, thm)
            b = 1.0 if f(1.0) < 0.0 else _bisect(f, 1.0, thm)
            inside = (b - a) * dt
        return d, t0 + tm, inside

    def outputs_at(self, t, u):
        d, tm, inside = self._segment(t, u)
        dmin, tmin = (d, tm) if d < self._d_min else (self._d_min, self._t_min)
        tin = self._inside + inside
        from testbed.predictive.nmpc import samples_needed

        n = float(samples_needed(self.horizon, tin)) if tin > 0.0 else 0.0
        return (dmin, tmin, tin, self._dv, n)

    def update(self, t, h, u):
        d, tm, inside = self._segment(t, u)
        if d < self._d_min:
            self._d_min, self._t_min = d, tm
        self._inside += inside
        self._dv += h * (math.sqrt(u[12] ** 2 + u[13] ** 2 + u[14] ** 2) + math.sqrt(u[15] ** 2 + u[16] ** 2
                                                                                      + u[17] ** 2))
        self._prev = (t, np.array([u[0] - u[6], u[1] - u[7], u[2] - u[8]]),
                      np.array([u[3] - u[9], u[4] - u[10], u[5] - u[11]]))


def _bisect(f, outside: float, inside: float) -> float:
    """The root of ``f`` between a point where ``f >= 0`` and one where ``f < 0`` (to 1e-14)."""
    a, b = outside, inside
    for _ in range(60):
        m = 0.5 * (a + b)
        if f(m) >= 0.0:
            a = m
        else:
            b = m
        if abs(b - a) < 1e-14:
            break
    return 0.5 * (a + b)
