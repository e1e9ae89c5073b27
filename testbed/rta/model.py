"""Design model and backup manoeuvres of the run-time assurance filters (:mod:`testbed.rta`).

Design model: a point mass over a flat earth, flown by load-factor and
roll-rate commands through inner loops (:class:`testbed.predictive.gcas.InnerLoop`
on the JSBSim F-16), with the turn that a bank produces (bank-to-turn), state

    x = (N [m], E [m], h [ft], V [ft/s], gamma [rad], chi [rad], phi [rad], n [-])

and the command ``c = (n_c, p_c)``::

    N' = 0.3048 V cos(gamma) cos(chi),     E' = 0.3048 V cos(gamma) sin(chi),     h' = V sin(gamma),
    V' = -g sin(gamma) - k_i (n^2 - 1),
    gamma' = g/V (n cos(phi) - cos(gamma)),
    chi' = g n sin(phi) / (V cos(gamma)),
    phi' = p_c,        n' = (n_c - n) / tau_n.

With ``c_y > 0`` the turn skids: a side force ``s_y = c_y V sin(phi)`` [g] along the
body y axis adds ``s_y sin(phi)`` to the vertical and takes ``s_y cos(phi)`` from
the turn (``gamma' = g/V (n cos(phi) + s_y sin(phi) - cos(gamma))``, ``chi' = g
(n sin(phi) - s_y cos(phi)) / (V cos(gamma))``), so that a level turn at bank
``phi`` needs ``n = (cos(gamma) - s_y sin(phi)) / cos(phi)`` and has the radius
``V^2 cos^2(gamma) / (g |tan(phi)| (cos(gamma) - c_y V))``.  Measured on the JSBSim
F-16 with its FLCS (its yaw damper, ``fcs/yaw-rate-norm``, has no washout and
opposes the yaw rate of a steady turn): in a held 70 deg orbit 0.27 g of side
force at 1000 ft/s (1.5 deg of sideslip), turn radii 1.24 - 1.52 times the
coordinated ones from 550 to 1130 ft/s; ``c_y = 3.0e-4 g s/ft`` fits them
(1.20 - 1.51).

The load factor is limited by the command box ``n_min <= n_c <= n_max`` and
the turn it gives at a bank follows from ``n`` and ``phi`` (a level turn at
bank ``phi`` needs ``n = 1/cos(phi)``: the load-factor limit bounds the bank
and the turn rate of a sustained turn).  Assumptions: thrust balances the
zero-lift drag (``k_i`` is the induced-drag loss of a pull); no sideslip; no
wind (``V`` is the ground speed); ``cos(gamma)`` is kept above 0.1 in the
heading equation (no vertical flight); the roll rate follows its (shaped)
command without lag (measured on the F-16 with the inner loops: a lag of
about 0.12 s, small beside the shaper's).  Identified on the JSBSim F-16 (1.3.3
wheel) with the inner loops at 450 KCAS, 10 000 ft: ``tau_n = 0.35 s`` (a
1 -> 4 g command ramp at 6 g/s), ``k_i = 0.35 ft/s^2`` (8.6 ft/s^2 of
deceleration at 4 g, after gravity).

Command shaping (:class:`Shaper`): every command the filters apply moves
through a rate- and acceleration-limited second-order filter per channel,

    c' = v,      v' = k_v (sat(k_c (c_target - c), +-r) - v),

so that the command is continuous with a continuous slope.  The F-16 model's
roll stick moves its flaperons symmetrically (direct lift), and its roll-rate
PID has a derivative path: a kink in the roll command is a step in the load
factor (measured: a roll-rate command ramp at 3 rad/s^2 gave Nz steps of
1 g within 0.1 s, 23 g/s; the shaped command 2.8 g/s).  The same shaper is
part of the prediction, so the predicted escape starts from the command
being applied and moves as the filter would move it.

Backups (:class:`Backup`): a state feedback ``c_target = u_b(x)`` per escape
manoeuvre: roll towards a target bank (``p_t = sat(k_phi wrap(phi_t - phi),
+-p_max)``), unload to 1 g while the bank error is large and pull once it is
within ``roll_window`` (``w = sat(1 - |e_phi| / roll_window, 0, 1)``,
``n_t = (1 - w) + w sat(n_gamma, n_low, n_pull)``) towards a flight-path
angle held in the bank, ``n_gamma = (cos(gamma) + k_gamma V/g (gamma_t -
gamma)) / max(cos(phi), 0.25)``.  The flight-path target is a climb angle,
or with ``hold_altitude`` the capture of the altitude at the start of the
prediction (level turns: geofence and collision orbits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from testbed.core.errors import ConfigurationError

__all__ = ["G_FT", "AircraftModel", "Backup", "Shaper", "backup_command", "rhs", "rk4", "start_altitude", "wrap"]

G_FT = 32.174  #: gravity [ft/s^2]
FT = 0.3048  #: m per ft
NX = 8  #: aircraft states
NS = 4  #: shaper states (n_c, n_c', p_c, p_c')


@dataclass(frozen=True)
class AircraftModel:
    """Constants of the point-mass design model (module docstring).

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
    c_y : float
        Side force of a skidding turn per speed [g s/ft] (0: coordinated turns; module docstring).
    """

    tau_n: float = 0.35
    k_i: float = 0.35
    n_min: float = -2.0
    n_max: float = 7.0
    p_max: float = 3.0
    c_y: float = 0.0

    def __post_init__(self) -> None:
        for k in ("tau_n", "p_max"):
            if not getattr(self, k) > 0:
                raise ConfigurationError(f"aircraft model: {k} must be positive, got {getattr(self, k)}")
        if not 0.0 <= self.c_y < 1e-3:
            raise ConfigurationError(f"aircraft model: c_y must be within [0, 1e-3) g s/ft, got {self.c_y}")
        if not self.n_min < 1.0 < self.n_max:
            raise ConfigurationError(f"aircraft model: need n_min < 1 < n_max, got {self.n_min}, {self.n_max}")


@dataclass(frozen=True)
class Shaper:
    """Rate- and acceleration-limited command filter per channel (module docstring).

    Parameters
    ----------
    k_c, k_v : float
        Gains [1/s]; ``k_v = 4 k_c`` is critically damped (double pole at ``-k_v/2``).
    n_rate : float
        Largest load-factor command rate [g/s].
    p_rate : float
        Largest roll-rate command rate (roll acceleration) [rad/s^2].
    """

    k_c: float = 3.0
    k_v: float = 12.0
    n_rate: float = 5.0
    p_rate: float = 3.0

    def __post_init__(self) -> None:
        for k in ("k_c", "k_v", "n_rate", "p_rate"):
            if not getattr(self, k) > 0:
                raise ConfigurationError(f"command shaper: {k} must be positive, got {getattr(self, k)}")


@dataclass(frozen=True)
class Backup:
    """One escape (backup) manoeuvre: a state feedback on the design model (module docstring).

    Parameters
    ----------
    name : str
    bank_deg : float
        Target bank [deg] (0: wings level; negative: left).
    n_pull : float
        Largest load factor of the pull [-].
    gamma_deg : float
        Flight-path angle held once rolled [deg] (ignored with ``hold_altitude``).
    hold_altitude : bool
        Hold the altitude at the start of the prediction instead (level turn).
    k_phi : float
        Bank gain [1/s].
    p_max : float
        Roll-rate bound of the manoeuvre [rad/s].
    roll_window_deg : float
        Bank error under which the pull starts [deg].
    k_gamma : float
        Flight-path gain [1/s].
    k_h : float
        Altitude gain [1/s] (``gamma_t = sat(k_h (h_0 - h) / V, +-gamma_max)``).
    gamma_max_deg : float
        Largest flight-path angle of the altitude capture [deg].
    n_low : float
        Smallest load factor of the flight-path hold [-].
    altitude_ft : float, optional
        Capture this altitude [ft] instead of holding the one at the start (an orbit that climbs or descends to
        it and stays there: the escape from a floor or a ceiling).  Its row carries ``hold = 2`` and the altitude
        in the flight-path slot (:func:`start_altitude`).
    """

    name: str
    bank_deg: float = 0.0
    n_pull: float = 5.0
    gamma_deg: float = 20.0
    hold_altitude: bool = False
    k_phi: float = 2.5
    p_max: float = 1.5
    roll_window_deg: float = 45.0
    k_gamma: float = 1.5
    k_h: float = 0.5
    gamma_max_deg: float = 10.0
    n_low: float = 0.0
    altitude_ft: float | None = None

    def __post_init__(self) -> None:
        if not (1.0 < self.n_pull):
            raise ConfigurationError(f"backup {self.name!r}: n_pull must exceed 1, got {self.n_pull}")
        if not abs(self.bank_deg) < 85.0:
            raise ConfigurationError(f"backup {self.name!r}: |bank_deg| must be below 85, got {self.bank_deg}")
        for k in ("k_phi", "p_max", "roll_window_deg", "k_gamma", "k_h", "gamma_max_deg"):
            if not getattr(self, k) > 0:
                raise ConfigurationError(f"backup {self.name!r}: {k} must be positive, got {getattr(self, k)}")
        if self.altitude_ft is not None and not math.isfinite(self.altitude_ft):
            raise ConfigurationError(f"backup {self.name!r}: altitude_ft must be finite, got {self.altitude_ft}")
        level = self.hold_altitude or self.altitude_ft is not None
        if level and self.n_pull < 1.0 / math.cos(math.radians(self.bank_deg)):
            raise ConfigurationError(f"backup {self.name!r}: a level turn at {self.bank_deg} deg needs "
                                     f"{1.0 / math.cos(math.radians(self.bank_deg)):.2f} g, n_pull is {self.n_pull}")

    def constants(self) -> tuple[float, ...]:
        """The numbers of the C table row, in :data:`BACKUP_FIELDS` order."""
        if self.altitude_ft is not None:
            gam, hold = float(self.altitude_ft), 2.0
        else:
            gam, hold = math.radians(self.gamma_deg), float(self.hold_altitude)
        return (math.radians(self.bank_deg), self.n_pull, gam, hold,
                self.k_phi, self.p_max, math.radians(self.roll_window_deg), self.k_gamma, self.k_h,
                math.radians(self.gamma_max_deg), self.n_low)


BACKUP_FIELDS = ("bank", "n_pull", "gamma", "hold", "k_phi", "p_max", "window", "k_gamma", "k_h", "gamma_max",
                 "n_low")


def start_altitude(b: tuple[float, ...], h: float) -> float:
    """The altitude ``h_0`` that backup row ``b`` holds when it starts at altitude ``h``.

    Parameters
    ----------
    b : tuple of float
        Backup row (:meth:`Backup.constants`, :data:`BACKUP_FIELDS` order).
    h : float
        Altitude at the start of the prediction [ft].

    Returns
    -------
    float
        ``h`` itself, or the backup's capture altitude ``altitude_ft`` [ft] (a row with ``hold = 2``).
    """
    return b[2] if b[3] == 2.0 else h


def wrap(a: float) -> float:
    """Angle wrapped to ``[-pi, pi)``.

    Parameters
    ----------
    a : float
        Angle [rad].

    Returns
    -------
    float
        The same angle in ``[-pi, pi)`` [rad].
    """
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


def _sat(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def backup_command(b: tuple[float, ...], x, h0: float, m: AircraftModel, cg: float | None = None,
                   cphi: float | None = None) -> tuple[float, float]:
    """Target command ``(n_t, p_t)`` of a backup manoeuvre at a state of the design model (module docstring).

    Parameters
    ----------
    b : tuple of float
        Backup row (:meth:`Backup.constants`, :data:`BACKUP_FIELDS` order).
    x : sequence of float, length 8
        Aircraft state ``(N [m], E [m], h [ft], V [ft/s], gamma [rad], chi [rad], phi [rad], n [-])``.
    h0 : float
        Altitude held by a level backup [ft] (:func:`start_altitude`).
    m : AircraftModel
        The design model (command bounds, side force).
    cg, cphi : float, optional
        ``cos(gamma)`` and ``cos(phi)`` when the caller has them (computed from ``x`` when ``cg`` is None).

    Returns
    -------
    n_t, p_t : float
        Load-factor [-] and roll-rate [rad/s] targets, within the model's command bounds.
    """
    bank, n_pull, gam_t, hold, k_phi, p_max, window, k_gam, k_h, gam_max, n_low = b
    h, V, gam, phi = x[2], x[3], x[4], x[6]
    if cg is None:
        cg, cphi = math.cos(gam), math.cos(phi)
    e = wrap(bank - phi)
    p_t = _sat(k_phi * e, -p_max, p_max)
    if hold != 0.0:
        gam_t = _sat(k_h * (h0 - h) / V, -gam_max, gam_max)
    sy = m.c_y * V * math.sin(phi)
    n_g = (cg - sy * math.sin(phi) + k_gam * V / G_FT * (gam_t - gam)) / (cphi if cphi > 0.25 else 0.25)
    w = _sat(1.0 - abs(e) / window, 0.0, 1.0)
    n_t = (1.0 - w) + w * _sat(n_g, n_low, n_pull)
    return _sat(n_t, m.n_min, m.n_max), _sat(p_t, -m.p_max, m.p_max)


def rhs(x, s, b, h0: float, m: AircraftModel, sh: Shaper):
    """Time derivatives of the closed loop (design model and command shaper) under a backup manoeuvre.

    Parameters
    ----------
    x : sequence of float, length 8
        Aircraft state ``(N [m], E [m], h [ft], V [ft/s], gamma [rad], chi [rad], phi [rad], n [-])``.
    s : sequence of float, length 4
        Shaper state ``(n_c [-], n_c' [1/s], p_c [rad/s], p_c' [rad/s^2])``.
    b : tuple of float
        Backup row (:meth:`Backup.constants`).
    h0 : float
        Altitude held by a level backup [ft].
    m : AircraftModel
        The design model.
    sh : Shaper
        The command shaper.

    Returns
    -------
    dx : tuple of float, length 8
        Derivative of ``x`` (units of ``x`` per s).
    ds : tuple of float, length 4
        Derivative of ``s`` (units of ``s`` per s).
    """
    _, _, _, V, gam, chi, phi, n = x
    cn, vn, cp, vp = s
    sgam, cg = math.sin(gam), math.cos(gam)
    schi, cchi = math.sin(chi), math.cos(chi)
    sphi, cphi = math.sin(phi), math.cos(phi)
    n_t, p_t = backup_command(b, x, h0, m, cg, cphi)
    cgc = cg if cg > 0.1 else 0.1
    gv = G_FT / V
    sy = m.c_y * V * sphi
    dx = (FT * V * cg * cchi, FT * V * cg * schi, V * sgam, -G_FT * sgam - m.k_i * (n * n - 1.0),
          gv * (n * cphi + sy * sphi - cg), gv * (n * sphi - sy * cphi) / cgc, cp, (cn - n) / m.tau_n)
    ds = (vn, sh.k_v * (_sat(sh.k_c * (n_t - cn), -sh.n_rate, sh.n_rate) - vn),
          vp, sh.k_v * (_sat(sh.k_c * (p_t - cp), -sh.p_rate, sh.p_rate) - vp))
    return dx, ds


def rk4(x, s, b, h0: float, m: AircraftModel, sh: Shaper, dt: float):
    """One RK4 step of the closed loop (:func:`rhs`) under backup ``b``.

    Parameters
    ----------
    x : sequence of float, length 8
        Aircraft state (:func:`rhs`).
    s : sequence of float, length 4
        Shaper state (:func:`rhs`).
    b : tuple of float
        Backup row (:meth:`Backup.constants`).
    h0 : float
        Altitude held by a level backup [ft].
    m : AircraftModel
        The design model.
    sh : Shaper
        The command shaper.
    dt : float
        Step [s].

    Returns
    -------
    x, s : list of float
        The states after ``dt``.
    """
    k1x, k1s = rhs(x, s, b, h0, m, sh)
    x2 = [a + 0.5 * dt * d for a, d in zip(x, k1x)]
    s2 = [a + 0.5 * dt * d for a, d in zip(s, k1s)]
    k2x, k2s = rhs(x2, s2, b, h0, m, sh)
    x3 = [a + 0.5 * dt * d for a, d in zip(x, k2x)]
    s3 = [a + 0.5 * dt * d for a, d in zip(s, k2s)]
    k3x, k3s = rhs(x3, s3, b, h0, m, sh)
    x4 = [a + dt * d for a, d in zip(x, k3x)]
    s4 = [a + dt * d for a, d in zip(s, k3s)]
    k4x, k4s = rhs(x4, s4, b, h0, m, sh)
    c = dt / 6.0
    xn = [a + c * (p + 2.0 * q + 2.0 * r + w) for a, p, q, r, w in zip(x, k1x, k2x, k3x, k4x)]
    sn = [a + c * (p + 2.0 * q + 2.0 * r + w) for a, p, q, r, w in zip(s, k1s, k2s, k3s, k4s)]
    return xn, sn


def shaper_step(d: float, v: float, target: float, rate: float, sh: Shaper, h: float) -> tuple[float, float]:
    """One RK4 step of one shaper channel, its target held (module docstring).

    Parameters
    ----------
    d : float
        Shaped command (channel unit: g for load factor, rad/s for roll rate).
    v : float
        Its rate (channel unit / s).
    target : float
        Target command (channel unit).
    rate : float
        Largest command rate of the channel (channel unit / s; :attr:`Shaper.n_rate` or :attr:`Shaper.p_rate`).
    sh : Shaper
        The shaper (gains).
    h : float
        Step [s].

    Returns
    -------
    d, v : float
        Command and rate after ``h``.
    """
    # written out (no inner function, no calls): every pilot and filter block runs it at every step; the same
    # operations in the same order as tbr_shape in C, so both stay identical to the last bit
    kc, kv, lo = sh.k_c, sh.k_v, -rate
    a1 = v
    e = kc * (target - d)
    b1 = kv * ((lo if e < lo else (rate if e > rate else e)) - a1)
    a2 = v + 0.5 * h * b1
    e = kc * (target - (d + 0.5 * h * a1))
    b2 = kv * ((lo if e < lo else (rate if e > rate else e)) - a2)
    a3 = v + 0.5 * h * b2
    e = kc * (target - (d + 0.5 * h * a2))
    b3 = kv * ((lo if e < lo else (rate if e > rate else e)) - a3)
    a4 = v + h * b3
    e = kc * (target - (d + h * a3))
    b4 = kv * ((lo if e < lo else (rate if e > rate else e)) - a4)
    return d + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4), v + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
