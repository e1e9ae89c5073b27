"""F-16 ground-collision avoidance as a prediction-based CBF on a point-mass design model.

The plant is the JSBSim F-16 (fly-by-wire active); terrain is fed to it
through the writable property ``position/terrain-elevation-asl-ft`` (JSBSim
1.3.3 reads it at run time and detects no ground contact by itself).  The safety filter is the
prediction-based CBF of :mod:`testbed.predictive.pbcbf` (Mesbah et al.,
eqs. 7, 8, 13) with an Auto-GCAS style escape manoeuvre: roll wings level,
then pull at a fixed load factor.

Design model (point mass over a terrain profile, along the track; the
inner loops of :class:`InnerLoop` make the load factor follow its command
with a first-order lag), state ``x = (s, h, V, gamma, phi, n)``: ground
distance from the start [m], altitude [ft], true airspeed [ft/s], flight-path
angle [rad], bank [rad], normal load factor [-]; inputs ``u = (n_cmd, p_cmd)``
[-, rad/s]::

    s' = 0.3048 V cos(gamma),      h' = V sin(gamma),
    V' = -g sin(gamma) - k_i (n^2 - 1),
    gamma' = g/V (n cos(phi) - cos(gamma)),
    phi' = p_cmd,                  n' = (n_cmd - n) / tau_n,

control affine (``G[4, 1] = 1``, ``G[5, 0] = 1/tau_n``).  Assumptions: the
flight path stays in the vertical plane of the terrain profile (the heading
change of a banked turn is ignored, so the predicted ground distance grows
faster than the real one: conservative for rising terrain); thrust balances
zero-lift drag (``k_i`` models the induced-drag loss in a pull); the roll
response is instantaneous.  Identified on the JSBSim F-16 at 450 kt:
``tau_n = 0.35 s``, ``k_i = 0.33 ft/s^2`` (about 8 ft/s of speed lost per
3 s of a 5 g pull).

Safety function: ``h_c = h - T(s) - h_floor >= 0`` (clearance above the
terrain floor, ft).  Terrain (:class:`TerrainRamp`): a ramp rising at
``slope_deg`` from ``s0`` to the plateau height ``height``, smoothed with a
softplus of width ``w``.

Escape controller (roll wings level, then pull): ``p0 = sat(-k_phi phi,
+-p_max)`` and ``n0 = 1 + (n_pull - 1) sat(cos(phi), 0, 1)^2`` (full pull
once wings level, none inverted); escape set: climbing relative to the
terrain by at least ``gamma_m`` with the wings within ``phi_e`` of level,
event ``max(sin(gamma_m) - (sin(gamma) - 0.3048 T'(s) cos(gamma)), |phi| - phi_e)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.predictive.pbcbf import PBCBF

__all__ = ["EscapeManoeuvre", "InnerLoop", "PointMass", "TerrainRamp", "dive_pilot", "gcas_pbcbf"]

FT = 0.3048  #: m per ft
G_FT = 32.174  #: gravity [ft/s^2]
STATE_NAMES = ("s", "h", "V", "gamma", "phi", "n")
STATE_UNITS = ("m", "ft", "ft/s", "rad", "rad", "")
INPUT_NAMES = ("n_cmd", "p_cmd")
INPUT_UNITS = ("", "rad/s")


@dataclass(frozen=True)
class TerrainRamp:
    """Terrain elevation ``T(s)`` [ft] over the ground distance ``s`` [m]: flat, a ramp, a plateau.

    Parameters
    ----------
    base : float
        Elevation before the ramp [ft].
    s0 : float
        Start of the ramp [m].
    slope_deg : float
        Ramp angle [deg].
    height : float
        Rise of the plateau above ``base`` [ft].
    w : float
        Softplus smoothing width [m].
    """

    base: float = 0.0
    s0: float = 3000.0
    slope_deg: float = 8.0
    height: float = 4000.0
    w: float = 100.0

    def _parts(self):
        if isinstance(self.slope_deg, (ca.SX, ca.MX)):  # a parameter of the filter
            k = ca.tan(self.slope_deg * (math.pi / 180.0)) / FT
        else:
            k = math.tan(math.radians(self.slope_deg)) / FT  # ft per m
        s1 = self.s0 + self.height / k
        return k, s1

    def expr(self, s):
        """The terrain elevation ``T(s)`` on casadi symbols or numbers.

        Parameters
        ----------
        s : float, numpy.ndarray or casadi.SX
            Ground distance [m].

        Returns
        -------
        float, numpy.ndarray or casadi.SX
            Elevation [ft], of the type and shape of ``s``.
        """
        k, s1 = self._parts()
        if isinstance(s, (ca.SX, ca.MX, ca.DM)):
            sp = lambda z: ca.log1p(ca.exp(-ca.fabs(z))) + ca.fmax(z, 0)  # noqa: E731 - stable softplus
        else:
            sp = lambda z: np.log1p(np.exp(-np.abs(z))) + np.maximum(z, 0)  # noqa: E731
        return self.base + k * self.w * (sp((s - self.s0) / self.w) - sp((s - s1) / self.w))

    def __call__(self, s):
        return self.expr(np.asarray(s, float))


@dataclass(frozen=True)
class PointMass:
    """Point-mass design model constants (see the module docstring).

    Parameters
    ----------
    tau_n : float
        Load-factor response time constant [s].
    k_i : float
        Induced-drag deceleration per ``n^2 - 1`` [ft/s^2].
    n_min, n_max : float
        Load-factor command bounds [-].
    p_max : float
        Roll-rate command bound [rad/s].
    """

    tau_n: float = 0.35
    k_i: float = 0.33
    n_min: float = -2.0
    n_max: float = 7.0
    p_max: float = 3.0


@dataclass(frozen=True)
class EscapeManoeuvre:
    """Roll-wings-level-then-pull escape: gains and escape-set thresholds (SI angles).

    Parameters
    ----------
    n_pull : float
        Load factor of the pull once wings level [-].
    k_phi : float
        Roll gain, ``p0 = sat(-k_phi phi, +-p_max)`` [1/s].
    p_max : float
        Roll-rate bound of the escape [rad/s].
    gamma_m : float
        Climb angle relative to the terrain that ends the escape [rad].
    phi_e : float
        Bank within which the wings count as level for the escape set [rad].
    """

    n_pull: float = 5.0
    k_phi: float = 2.0
    p_max: float = 1.5
    gamma_m: float = math.radians(2.0)
    phi_e: float = math.radians(10.0)


def design_model(pm: PointMass = PointMass()):
    """The point-mass design model ``x' = f(x) + G(x) u`` as casadi expressions (module docstring).

    Parameters
    ----------
    pm : PointMass
        The constants (``tau_n`` and ``k_i`` enter the dynamics).

    Returns
    -------
    x : casadi.SX, shape (6, 1)
        State ``(s [m], h [ft], V [ft/s], gamma [rad], phi [rad], n [-])``.
    f : casadi.SX, shape (6, 1)
        Drift (units of ``x`` per s).
    G : casadi.SX, shape (6, 2)
        Input matrix of ``u = (n_cmd [-], p_cmd [rad/s])``.
    """
    x = ca.SX.sym("x", 6)
    _, _, V, gam, phi, n = ca.vertsplit(x)
    f = ca.vertcat(FT * V * ca.cos(gam), V * ca.sin(gam), -G_FT * ca.sin(gam) - pm.k_i * (n * n - 1.0),
                   G_FT / V * (n * ca.cos(phi) - ca.cos(gam)), 0.0, -n / pm.tau_n)
    G = ca.SX.zeros(6, 2)
    G[4, 1] = 1.0
    G[5, 0] = 1.0 / pm.tau_n
    return x, f, G


def gcas_pbcbf(*, terrain: TerrainRamp = TerrainRamp(), floor_ft: float = 300.0, escape: EscapeManoeuvre =
               EscapeManoeuvre(), pm: PointMass = PointMass(), alpha: float = 1.0, dt: float = 0.05,
               horizon: float = 15.0, subsamples: int = 2, weight=(1.0, 1.0), compiled: bool | str = "auto",
               name: str = "gcas", terrain_parameters: bool = True) -> PBCBF:
    """The GCAS prediction-based CBF (module docstring).

    Parameters
    ----------
    terrain : TerrainRamp
    floor_ft : float
        Terrain floor: the clearance the filter keeps [ft].
    escape : EscapeManoeuvre
    pm : PointMass
    alpha : float
        ``alpha(h_P) = alpha h_P`` [1/s].
    dt : float
        Prediction step [s].
    horizon : float
        Largest prediction time [s].
    subsamples : int
        Samples of ``h`` per step.
    weight : sequence of float, shape (2,)
        QP weight on ``(n_cmd, p_cmd)``.
    compiled : {"auto", True, False}
    name : str
    terrain_parameters : bool
        Make the terrain ramp's numbers parameters of the filter (``terrain.base`` [ft], ``terrain.s0`` [m],
        ``terrain.slope_deg`` [deg], ``terrain.height`` [ft], ``terrain.w`` [m]; tunable in its FMU: the
        terrain comes as a parameter table); False folds them into the expressions.
    """
    x, f, G = design_model(pm)
    s, h, _, gam, phi, _ = ca.vertsplit(x)
    table = []
    if terrain_parameters:
        units = {"base": "ft", "s0": "m", "slope_deg": "deg", "height": "ft", "w": "m"}
        syms = {k: ca.SX.sym(f"terrain.{k}") for k in units}
        table = [(f"terrain.{k}", syms[k], float(getattr(terrain, k)), u) for k, u in units.items()]
        terrain = type(terrain)(**syms)
    T = terrain.expr(s)
    hc = h - T - floor_ft
    E = escape
    p0 = ca.fmin(ca.fmax(-E.k_phi * phi, -E.p_max), E.p_max)
    c = ca.fmin(ca.fmax(ca.cos(phi), 0.0), 1.0)
    n0 = ca.fmin(ca.fmax(1.0 + (E.n_pull - 1.0) * c * c, pm.n_min), pm.n_max)
    slope = ca.jacobian(T, s)
    rel = ca.sin(gam) - FT * slope * ca.cos(gam)
    event = ca.fmax(math.sin(E.gamma_m) - rel, ca.fabs(phi) - E.phi_e)
    return PBCBF(x, f, G, hc, ca.vertcat(n0, p0), event, u_min=[pm.n_min, -pm.p_max], u_max=[pm.n_max, pm.p_max],
                 alpha=alpha, dt=dt, horizon=horizon, subsamples=subsamples, weight=weight,
                 state_names=STATE_NAMES, input_names=INPUT_NAMES, compiled=compiled, name=name, params=table)


def dive_pilot(t: float, x, *, gamma_dive: float, phi_dive: float, t_push: float = 1.0, rate: float = 0.2,
               k_gamma: float = 1.0, k_phi: float = 1.5, n_limits=(-2.0, 6.0), p_max: float = 1.5):
    """Nominal command of the dive: level until ``t_push``, then a banked dive at ``gamma_dive`` [rad].

    ``gamma_ref`` moves from 0 to ``gamma_dive`` at ``rate`` [rad/s], ``phi_ref = phi_dive``;
    ``n_cmd = cos(gamma)/cos(phi) + k_gamma (gamma_ref - gamma) V/g``, ``p_cmd = k_phi (phi_ref - phi)``,
    both clipped.

    Parameters
    ----------
    t : float
        Time [s].
    x : sequence of float, length 6
        State ``(s [m], h [ft], V [ft/s], gamma [rad], phi [rad], n [-])``.
    gamma_dive : float
        Flight-path angle of the dive [rad] (negative: down).
    phi_dive : float
        Bank of the dive [rad].
    t_push : float
        Start of the dive [s].
    rate : float
        Rate of the flight-path reference [rad/s].
    k_gamma : float
        Flight-path gain [1/s].
    k_phi : float
        Bank gain [1/s].
    n_limits : (float, float)
        Load-factor command limits [-].
    p_max : float
        Roll-rate command limit [rad/s].

    Returns
    -------
    n_cmd, p_cmd : float
        Load-factor [-] and roll-rate [rad/s] commands.
    """
    _, _, V, gam, phi, _ = x
    if t < t_push:
        g_ref, phi_ref = 0.0, 0.0
    else:
        g_ref = max(gamma_dive, -rate * (t - t_push)) if gamma_dive < 0 else min(gamma_dive, rate * (t - t_push))
        phi_ref = phi_dive
    n = math.cos(gam) / max(math.cos(phi), 0.2) + k_gamma * (g_ref - gam) * V / G_FT
    p = k_phi * (phi_ref - phi)
    return min(max(n, n_limits[0]), n_limits[1]), min(max(p, -p_max), p_max)


class InnerLoop:
    """Stick commands of the JSBSim F-16 from ``(n_cmd, p_cmd)``: PI on ``Nz``, P on the roll rate.

    ``elevator = clip(-(k_p e + k_i int e), -1, 1)`` with ``e = n_cmd - Nz``
    (negative elevator = nose up), ``aileron = clip(k_ff p_cmd + k_r (p_cmd - p), -1, 1)``;
    the integrator stops while the elevator is saturated (anti-windup).  With the F-16's FLCS engaged the
    roll stick is a roll-rate command (its roll-rate PID holds ``aileron-cmd-norm = 0.31821 p``), so
    ``k_ff = 0.318`` is the feedforward that makes the roll rate follow ``p_cmd`` (measured: 1.5 rad/s
    commanded, 1.50-1.55 rad/s flown); ``k_ff = 0`` with ``k_r = 1`` is the P loop of the GCAS case.

    Parameters
    ----------
    k_p, k_i : float
        Load-factor loop gains [1/g, 1/(g s)].
    k_r : float
        Roll-rate gain [s/rad].
    k_ff : float
        Roll-rate feedforward [s/rad].
    """

    def __init__(self, k_p: float = 0.08, k_i: float = 0.25, k_r: float = 1.0, k_ff: float = 0.0) -> None:
        self.k_p, self.k_i, self.k_r, self.k_ff = float(k_p), float(k_i), float(k_r), float(k_ff)
        self.integ = 0.0

    def reset(self) -> None:
        """Zero the load-factor integrator."""
        self.integ = 0.0

    def commands(self, n_cmd: float, p_cmd: float, nz: float, p: float) -> tuple[float, float]:
        """The stick commands at the present integrator state (the integrator does not move).

        Parameters
        ----------
        n_cmd : float
            Load-factor command [g].
        p_cmd : float
            Roll-rate command [rad/s].
        nz : float
            Measured normal load factor [g] (JSBSim ``accelerations/Nz``).
        p : float
            Measured roll rate [rad/s].

        Returns
        -------
        elevator, aileron : float
            Normalised stick commands in [-1, 1] (negative elevator: nose up).
        """
        e = n_cmd - nz
        de = -(self.k_p * e + self.k_i * self.integ)
        da = self.k_ff * p_cmd + self.k_r * (p_cmd - p)
        return min(max(de, -1.0), 1.0), min(max(da, -1.0), 1.0)

    def advance(self, n_cmd: float, nz: float, h: float) -> None:
        """Integrate the load-factor error over a step, with anti-windup.

        The integrator moves while the elevator is unsaturated, or while saturated when the error drives it back
        out of saturation.

        Parameters
        ----------
        n_cmd : float
            Load-factor command [g].
        nz : float
            Measured normal load factor [g].
        h : float
            Step [s].
        """
        e = n_cmd - nz
        de = -(self.k_p * e + self.k_i * self.integ)
        if -1.0 < de < 1.0 or (de >= 1.0 and e > 0) or (de <= -1.0 and e < 0):
            self.integ += e * h
