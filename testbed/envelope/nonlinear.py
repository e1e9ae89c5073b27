"""Envelope protection valid across the flight envelope: HOCBF limits on the aircraft's measured nonlinear model.

The filter sits on a command connection (pilot or autopilot -> ``fcs/elevator-cmd-norm`` for the pitch axis,
-> ``fcs/aileron-cmd-norm`` for the roll axis) and solves at every step the CBF quadratic program of
:class:`testbed.filters.SafetyFilter` on the design model of :mod:`testbed.envelope.model`: the rigid-body
equations with the aerodynamics measured through JSBSim (:mod:`testbed.envelope.aero`), interpolated at the
measured Mach number and elevator position inside the generated C step.  The speed, the pitch attitude and
the altitude are states, so a push-over that gains speed, or a pull that bleeds it, stays inside the
model's validity.

Why a nonlinear model rather than linear models scheduled over a trim grid: the limits are reached far
from any 1-g trim (alpha 25 deg against 1 deg at the 350 kt trim of the F-16), where the lift curve and
the pitching moment are nonlinear in alpha.  A trim grid in calibrated airspeed and altitude schedules the
dynamic pressure and the Mach number, which the nonlinear model has exactly (the speed and the density
are in ``qbar``), but not the angle of attack, which it does not cover at all.  On the same F-16 full-aft
pull (30 s, 10 000 ft, 350 KCAS, limiter off) the short-period model frozen at trim reached alpha 27.3 deg
against the 25 deg limit as the speed bled to 100 KCAS; this design holds 25.26 deg (measured, JSBSim 1.3.3).
The trim grid of the design (``[[envelope.<name>.trim]]``) is kept: it sets the Mach nodes of the tables,
the validation runs of the robustness margins and, with the FLCS engaged, the scheduled closed-loop models.

Limits (``limits``; names of ``aircraft/<name>/aircraft.toml`` or a mapping name -> value), each a
:class:`~testbed.barriers.LimitCBF` HOCBF whose relative degree is found on the design model:

=================  =============  ==========================================  ====  ====
limit              unit           quantity                                    r     tier
=================  =============  ==========================================  ====  ====
alpha_max / _min   deg            angle of attack                             2     0
nz_max / _min      g              load factor ``-Fz / W``                     2     0
airspeed_max/_min  kt             airspeed back in level flight (energy)      3     1
altitude_min/_max  ft             altitude after a recovery, sea level        3     2
pitch_max / _min   deg            pitch attitude theta                        2     3
bank_max           deg            ``|phi|`` (roll axis)                       2     0
=================  =============  ==========================================  ====  ====

Priorities.  When limits conflict, the lower tier wins (:mod:`testbed.filters.priority`, a lexicographic
projection): structure (Nz) and stall (alpha) are hard, then airspeed, then the altitude floor and ceiling,
then the pitch attitude.  A relaxed tier is reported in the filter's ``relaxed`` output (bit ``t`` for tier
``t``); a hard tier that cannot be met is reported ``infeasible`` and counted as today.  The elevator's
travel (the command range over which the surface moves, from the measured static map and the measured trim)
is a hard row too: beyond it a command has no effect that the model could count on.

Robustness margin.  Each HOCBF level ``k`` carries a margin ``m_k``: ``psi_k = psi_{k-1}' + gamma_k
psi_{k-1} - m_k`` (the constant buffer of the robust form ``h' >= -gamma h + Delta`` of the
Autenrieb/Fisher/Annaswamy slides, "robust CBF"; :class:`~testbed.barriers.LimitCBF`).  With ``margins =
"measured"`` (the default) ``m_k`` is the ``margin_quantile`` quantile, over the validation samples of the
design (JSBSim runs over the trim grid, :mod:`testbed.envelope.validation`), of ``max(0, -grad psi_{k-1} .
(f_JSBSim - f_model))``: the measured error of the design model in the very quantity the barrier level needs,
in the direction that endangers the limit, where the samples lie near that limit.  The errors are averaged
over a quarter of a second first: the actuator's lag makes the model's pitch acceleration wrong by up to a few
rad/s^2 for a tenth of a second after each command step, a transient the tolerances of the campaigns absorb
and a worst-case margin would turn into a permanent loss of several degrees of alpha.  ``margin_scale``
multiplies every margin.  The margins apply in full within the band of the limit that their samples come
from and fade out over one more band (:class:`~testbed.barriers.LimitCBF` ``margin_band``): far from a limit
the chain's own slack ``gamma_1 .. gamma_k psi_0`` is larger than any measured error, and a constant margin
there would only make the filter act, or be infeasible, far from the limit (measured: the C172P's Vne
barrier with a level-3 margin of 43 kt/s^3 was infeasible in trimmed flight 60 kt below Vne).

Assumptions under which the barrier conditions imply safety: the design model's error at each level is
below its margin (measured, not proven: the Monte Carlo campaign ``f16_envelope_robust`` measures how often
it holds), the states are measured without delay, the command is held over the step, and the QP is
feasible within the stick range (else the hard tier is relaxed evenly and the step reported infeasible).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from testbed.barriers import LieChain, LimitCBF
from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.core.errors import ConfigurationError
from testbed.envelope.design import EnvelopeDesign, load_envelope_design
from testbed.envelope.model import ROLL_PARAMS, ROLL_STATES, pitch_model, pitch_params, pitch_states, roll_model
from testbed.filters.block import SafetyFilterBlock

_DEG = math.pi / 180.0

#: limit name -> (quantity, side, factor to model units, axis)
LIMITS = {
    "alpha_max": ("alpha", "upper", _DEG, "pitch"),
    "alpha_min": ("alpha", "lower", _DEG, "pitch"),
    "nz_max": ("nz", "upper", 1.0, "pitch"),
    "nz_min": ("nz", "lower", 1.0, "pitch"),
    "airspeed_max": ("airspeed", "upper", 1.0, "pitch"),
    "airspeed_min": ("airspeed", "lower", 1.0, "pitch"),
    "altitude_max": ("altitude", "upper", 1.0, "pitch"),
    "altitude_min": ("altitude", "lower", 1.0, "pitch"),
    "pitch_max": ("pitch", "upper", _DEG, "pitch"),
    "pitch_min": ("pitch", "lower", _DEG, "pitch"),
    "bank_max": ("bank", "abs", _DEG, "roll"),
}
#: limits of the pitch axis that a roll-axis filter also keeps, through the aileron's direct effect on them
COUPLED = {"nz_max": "upper", "nz_min": "lower"}
#: documented priority tiers (0 = hard; see the module docstring)
TIERS = {"alpha": 0, "nz": 0, "airspeed": 1, "altitude": 2, "pitch": 3, "bank": 0}
#: default class-K gains per quantity [1/s]; one value per HOCBF level (the relative degree)
GAINS = {"alpha": (3.0, 3.0), "nz": (3.0, 3.0), "airspeed": (0.2, 0.8, 3.0), "airspeed_min": (0.6, 2.0, 4.0),
         "altitude": (0.2, 0.8, 5.0), "pitch": (1.5, 3.0), "bank": (2.0, 4.0)}


def recovery_altitude(model, ex: dict, n_rec: float, kind: str) -> ca.SX:
    """The altitude at the end of a recovery from the present flight path, the quantity of the altitude limits.

    ``floor``: ``h - V^2 (1 - cos(gamma)) / (g (n_rec - 1))`` while descending (``gamma < 0``), the height
    lost in a wings-level pull-up at load factor ``n_rec`` (a circular arc of radius ``V^2 / (g (n - 1))``);
    ``ceiling``: ``h + V^2 (1 - cos(gamma)) / (g (1 - n_rec))`` while climbing, a push-over at ``n_rec < 1``.
    A barrier on the altitude itself has relative degree 4 and a linear HOCBF on it starts a recovery from a
    steep dive far too late (measured: F-16 pushes from 15 000 ft into the ground); this one sees the dive's
    energy coming.  The switch at level flight is smoothed over 0.05 rad.
    """
    V, h, gamma = model["V"], model["h"], ex["gamma"]
    g = 32.174
    k = 1.0 / (g * max(abs(n_rec - 1.0), 0.1))
    loss = V * V * (1.0 - ca.cos(gamma)) * k
    if kind == "floor":
        return h - loss * 0.5 * (1.0 - ca.tanh(gamma / 0.05))
    return h + loss * 0.5 * (1.0 + ca.tanh(gamma / 0.05))


def level_airspeed(ex: dict, n_rec: float) -> ca.SX:
    """The calibrated airspeed the aircraft will have back in level flight, the quantity of the airspeed limits.

    Energy argument, no drag or thrust: along a recovery at load factor ``n``, ``dV/dgamma = -V sin(gamma) /
    (n - cos(gamma))``, so the speed at level flight is ``V (n - cos(gamma)) / (n - 1)``.  Climbing
    (``gamma > 0``), the recovery is a push-over at zero g: ``V cos(gamma)``, the horizontal speed that
    ballistic flight conserves; diving, a pull-out at ``n_rec``: ``V (1 + (1 - cos(gamma)) / (n_rec - 1))``,
    more than now (the dive goes on while the nose comes up).  The two branches meet at level flight (the
    switch is smoothed over 0.05 rad) where the quantity is the present calibrated airspeed.

    ``airspeed_min`` on this quantity starts a push-over while the kinetic energy of a zoom still suffices (on
    the airspeed itself, the F-16 at 30 000 ft and 400 KCAS zoomed to 60 deg of pitch and fell to 168 KCAS
    against a 175 KCAS limit, measured); ``airspeed_max`` starts the pull-out of a dive early enough.  The
    present speed can exceed a limit only where the prediction says it is about to come back (a climb
    entered above ``airspeed_max``, a dive below ``airspeed_min``): from level flight, where the quantity is the
    speed itself, neither happens.  Drag makes the pull-out branch conservative; the altitude a zoom gains
    is counted through the density (an exponential atmosphere); thrust is not.  One quantity for both
    limits: one Lie chain in the generated step instead of two (about 0.7 us of the 2 us budget).
    """
    gamma = ex["gamma"]
    up = 0.5 * (1.0 + ca.tanh(gamma / 0.05))
    w = 1.0 - (1.0 - ca.cos(gamma)) * (up - (1.0 - up) / max(n_rec - 1.0, 0.1))
    # the zoom's altitude gain (V sin(gamma))^2 / (2 g) thins the air: the calibrated airspeed falls as
    # sqrt(rho), about exp(-dh / (2 H)) with the density scale height H = 30 000 ft (3 % for the F-16's
    # 30 deg zoom at 400 KTAS, the overshoot measured without it)
    vs = ex["V"] * ca.sin(gamma)
    thin = ca.exp(-up * vs * vs / (2.0 * 32.174 * 2.0 * 30000.0))
    return ex["kcas"] * w * thin


#: the pitch bandwidth [rad/s] of the design the default gains were tuned on (F-16, fbw_off, 400 KCAS / 15 000 ft)
BANDWIDTH_REF = 2.06


def pitch_bandwidth(ed: EnvelopeDesign) -> float:
    """A pitch bandwidth of the design [rad/s]: ``sqrt(|M_alpha| + |M_q Z_alpha|)`` at its middle trim point.

    The short-period frequency for a stable airframe (``-M_alpha - M_q Z_alpha > 0``); for a relaxed-stability
    one (the F-16, ``M_alpha > 0``) the same magnitude, the rate at which the pitch responds at all.  Measured:
    F-16 2.06, C172P 4.87, 737 1.55 rad/s.
    """
    a = ed.aero
    ok = [t for t in ed.trims if t.get("trimmed")]
    if not ok:
        return BANDWIDTH_REF
    t = sorted(ok, key=lambda t: (t["altitude"], t["kcas"]))[len(ok) // 2]
    M, al, h = float(t["mach"]), math.radians(float(t["alpha_deg"])), float(t["altitude"])
    theta = 1.0 - 6.8755856e-6 * min(h, 36089.0)
    rho = 0.0023768922 * theta ** 4.2558797
    V = M * 1116.4505 * math.sqrt(theta)
    qb = 0.5 * rho * V * V
    e = 1e-3
    cma = float(a.coefficient("Cm", al + e, M) - a.coefficient("Cm", al - e, M)) / (2 * e)
    cmq = float(a.evaluate(a.series(a.pitch_q["Cm"], M), al))
    cla = float(a.lift(al + e, M) - a.lift(al - e, M)) / (2 * e)
    Ma = qb * a.S * a.cbar * cma / a.iyy
    Mq = qb * a.S * a.cbar * cmq * a.cbar / (2 * V) / a.iyy
    Za = qb * a.S * cla / (a.weight / 32.174 * V)
    return math.sqrt(abs(Ma) + abs(Mq * Za))


#: the recoveries that the altitude and airspeed limits plan for use this fraction of the load-factor range
#: (measured: at 0.4 the F-16 pulled out of a 60 deg dive from 15 000 ft 240 ft below the planned floor; the
#: HOCBF reaches the planned load factor only gradually)
RECOVERY = 0.3

#: filters built in this process, by their definition
_BUILT: dict[tuple, tuple] = {}


class InputTravel(Barrier):
    """Hard rows ``lo(p) <= u <= hi(p)``: the command range in which the surface still moves.

    The range depends on the measured trim (the FCS adds the trim command to the pilot's before the
    surface saturates), so it is a row of the QP rather than a fixed input bound.  Relative degree 0.
    """

    kind = "input_travel"

    def __init__(self, lo, hi, name: str = "travel") -> None:
        super().__init__(name)
        self.lo, self.hi = lo, hi

    def build(self, model) -> BuiltBarrier:
        lo, hi = model.expr(self.lo, "travel lower end"), model.expr(self.hi, "travel upper end")
        A = ca.vertcat(1.0, -1.0)
        b = ca.vertcat(lo, -hi)
        return self._finish_rows(model, A, b)

    def _finish_rows(self, model, A, b) -> BuiltBarrier:
        A = ca.densify(ca.SX(A)).reshape((2, model.m))
        fn = ca.Function(f"barrier_{self.name}", [model.x, model.p], [A, b, ca.SX(0, 1)], ["x", "p"],
                         ["A", "b", "logs"])
        return BuiltBarrier(self.name, self.kind, 0, A, ca.densify(b), False, 0.0, (), ca.SX(0, 1), None, fn, {})


class CoupledLimit(Barrier):
    """A pitch-axis limit kept on the roll command: ``y0(p) + y_a(p) u <= c`` (or ``>=``), relative degree 0.

    For an aircraft whose flaperons deflect symmetrically with the aileron (the JSBSim F-16: a roll
    reversal at 9 g changes the load factor by up to 3 g within the actuator's 0.3 s), the pitch filter
    cannot counter the aileron's direct lift in time; the roll filter then limits the aileron command so
    that the load factor it causes, ``nz0 + nz_a u`` with everything else measured, stays within the limit,
    or (when ``nz0`` is already beyond it) no further beyond than ``nz0``: ``u = 0`` is always allowed.
    Hard (tier 0): structure first.
    """

    kind = "coupled_limit"

    def __init__(self, y0, ya, bound: float, side: str, name: str) -> None:
        super().__init__(name)
        self.y0, self.ya, self.bound, self.side = y0, ya, float(bound), side

    def build(self, model) -> BuiltBarrier:
        y0, ya = model.expr(self.y0, f"{self.name} (value)"), model.expr(self.ya, f"{self.name} (slope)")
        s = -1.0 if self.side == "upper" else 1.0
        A = ca.reshape(s * ya, 1, model.m)
        # the bound never excludes u = 0: the aileron may not make the load factor worse than the limit (or
        # than it already is), but it is not used to correct it (that is the pitch filter's job; measured: a
        # roll filter that corrected a -2.9 g push with the aileron rolled the F-16 inverted)
        bound = ca.fmax(self.bound, y0) if self.side == "upper" else ca.fmin(self.bound, y0)
        b = -s * (y0 - bound)
        h = s * (y0 - self.bound)
        fn = ca.Function(f"barrier_{self.name}", [model.x, model.p], [A, b, h], ["x", "p"], ["A", "b", "logs"])
        return BuiltBarrier(self.name, self.kind, 0, ca.densify(A), ca.densify(ca.SX(b)), False, 0.0, ("h",),
                            ca.densify(ca.SX(h)), None, fn, {})


def resolve_limits(name: str, aircraft: str, limits, data) -> dict[str, float]:
    """Limit name -> value (deg, g, kt, ft) from a list of ``aircraft.toml`` names or a mapping."""
    table = dict(getattr(data, "limits", {}) or {}) if data is not None else {}
    if isinstance(limits, Mapping):
        values = {k: float(v) for k, v in limits.items()}
    else:
        values = {}
        for k in limits:
            if k not in table:
                raise ConfigurationError(f"block {name!r}: aircraft {aircraft!r} has no limit {k!r} in "
                                         f"aircraft.toml; limits are {sorted(table)}")
            values[k] = float(table[k].value)
    unknown = sorted(set(values) - set(LIMITS))
    if unknown:
        raise ConfigurationError(f"block {name!r}: unknown limits {unknown}; known: {sorted(LIMITS)}")
    if not values:
        raise ConfigurationError(f"block {name!r}: no limits given")
    return values


class EnvelopeProtection(SafetyFilterBlock):
    """Envelope protection of one axis of a JSBSim aircraft (see the module docstring).

    Ports (pitch axis): inputs the states ``alpha`` [rad], ``q`` [rad/s], ``V`` [ft/s], ``theta`` [rad],
    ``h`` [ft], the measured parameters of :func:`testbed.envelope.model.pitch_params` (``mach``,
    ``elevator``, ``pitch_trim``, ``q_meas``, ``phi``, ``p``, ``r``, ``thrust_x``, ``thrust_z``,
    ``thrust_m``, ``weight``, ``rho``, ``vc_kts``, ``ve_kts``) and ``elevator_nom``; outputs ``elevator`` and
    the filter signals (``status``, ``<limit>.h``, ``<limit>.margin``, ``relaxed``, ...).  Roll axis:
    states ``phi``, ``p``, parameters of :data:`~testbed.envelope.model.ROLL_PARAMS`, ``aileron_nom`` ->
    ``aileron``.  :attr:`jsbsim_ports` maps every input to its JSBSim property.

    Parameters
    ----------
    name : str
        Block name.
    aircraft : str
        Aircraft (a folder of ``aircraft/`` under ``aircraft_path``, or a JSBSim model name).
    design : str
        Name of the ``[envelope.<design>]`` design in the aircraft's ``design_models.toml``.
    limits : sequence of str or mapping
        Limit names of ``aircraft.toml`` or name -> value (deg, g, kt, ft); see the module docstring.
    axis : {"pitch", "roll"}
        The command the filter sits on.
    gains : mapping, optional
        Quantity (``alpha``, ``nz``, ``airspeed``, ``altitude``, ``pitch``, ``bank``) or limit name
        (``airspeed_min``, ``nz_max``, ...) -> class-K gains [1/s], one per HOCBF level or one for all;
        defaults :data:`GAINS`.
    margins : {"measured", "none"}
        Robustness margins from the design's validation samples, or none.
    margin_quantile : float
        Quantile of the measured error used as margin (0 < q <= 1).  The default 0.9 is the lowest at which
        every protected run of ``campaigns/f16_envelope_map.toml`` holds its limits without tolerance
        (measured: at 0.75 three transonic rolling pulls reached 9.01 - 9.10 g).
    margin_scale : float
        Factor on every margin.
    gain_scale : float or "auto"
        Factor on the default gains (not on ``gains`` given here); ``"auto"``: the design's
        :func:`pitch_bandwidth` over the F-16's the defaults were tuned on, at most 1.
    aircraft_path : path, optional
        Root folder holding ``aircraft/<aircraft>/`` (``aircraft.toml``, ``design_models.toml``).
    design_path : path, optional
        The design file (or its folder), when it is not in the aircraft's folder.
    bypass, compiled, step_size
        As for :class:`~testbed.filters.block.SafetyFilterBlock`.
    """

    def __init__(self, name: str, aircraft: str, design: str, limits: Sequence[str] | Mapping = ("alpha_max",),
                 *, axis: str = "pitch", gains: Mapping | None = None, margins: str = "measured",
                 margin_quantile: float = 0.9, margin_scale: float = 1.0, gain_scale: float | str = "auto",
                 aircraft_path: str | Path | None = None, design_path: str | Path | None = None,
                 bypass: bool = False, compiled: bool | str = "auto", step_size: float | None = None) -> None:
        from testbed.blocks.jsbsim_block import load_aircraft_data

        key = (aircraft, design, str(aircraft_path), str(design_path), repr(limits), axis,
               repr(sorted((gains or {}).items())), margins, margin_quantile, margin_scale, compiled, gain_scale)
        cached = _BUILT.get(key)
        if cached is not None:
            filt, ed, values, ports, names, info = cached
            super().__init__(name, filter=filt, step_size=step_size, bypass=bypass)
            self.envelope_design, self.limit_values, self.axis = ed, values, axis
            self.jsbsim_ports, self.limit_names, self.margin_info = dict(ports), list(names), dict(info)
            self._echo_command()
            return
        if axis not in ("pitch", "roll"):
            raise ConfigurationError(f"block {name!r}: axis must be 'pitch' or 'roll', got {axis!r}")
        if margins not in ("measured", "none"):
            raise ConfigurationError(f"block {name!r}: margins must be 'measured' or 'none', got {margins!r}")
        if not (0.0 < margin_quantile <= 1.0) or not (margin_scale >= 0.0):
            raise ConfigurationError(f"block {name!r}: margin_quantile must be in (0, 1] and margin_scale >= 0")
        ed = load_envelope_design(aircraft, design, aircraft_path, design_path)
        data = load_aircraft_data(aircraft, aircraft_path)
        values = resolve_limits(name, aircraft, limits, data)
        wrong = sorted(k for k in values if LIMITS[k][3] != axis and not (axis == "roll" and k in COUPLED))
        if wrong:
            raise ConfigurationError(f"block {name!r}: limits {wrong} do not belong to the {axis} axis")
        g = dict(GAINS)
        if gain_scale == "auto":
            # tuned on the F-16: an aircraft whose pitch responds more slowly gets them scaled down with its
            # bandwidth (measured: the 737, 1.55 against 2.06 rad/s, chattered between full nose-down and the
            # elevator's travel at its minimum airspeed with the F-16's gains, and held it at 0.75 of them);
            # a faster one keeps them
            scale = min(1.0, round(pitch_bandwidth(ed) / BANDWIDTH_REF, 2)) if axis == "pitch" else 1.0
        else:
            scale = float(gain_scale)
            if not (scale > 0 and math.isfinite(scale)):
                raise ConfigurationError(f"block {name!r}: gain_scale must be positive or 'auto', got {gain_scale!r}")
        g = {k: tuple(x * scale for x in v) for k, v in g.items()}
        self.gain_scale = scale
        if ed.aero.fcs and axis == "pitch":
            # the actuator state adds one level to every chain: its gain at half the actuator's bandwidth, at
            # most 15 /s (a sampled filter at 60 Hz keeps gain x step well below 1)
            extra = min(15.0, 0.5 / max(float(ed.aero.fcs.get("actuator_tau", 0.03)), 1e-3))
            g = {k: tuple(v) + (extra,) for k, v in g.items()}
        for k, v in (gains or {}).items():
            if k not in GAINS:
                raise ConfigurationError(f"block {name!r}: gains for unknown quantity {k!r}; known: {sorted(GAINS)}")
            g[k] = tuple(float(x) for x in (v if isinstance(v, (list, tuple)) else [v]))
        if axis == "pitch":
            model, ex = pitch_model(ed.aero)
            ports = {**{k: v[0] for k, v in pitch_states(ed.aero).items()},
                     **{k: v[0] for k, v in pitch_params(ed.aero).items()}}
            n_up = 1.0 + RECOVERY * (values.get("nz_max", 2.5) - 1.0)
            n_dn = 1.0 + RECOVERY * (min(values.get("nz_min", -1.0), 0.0) - 1.0)
            chains = {"alpha": LieChain(model["alpha"], "alpha"), "nz": LieChain(ex["nz"], "nz"),
                      "airspeed": LieChain(level_airspeed(ex, n_up), "airspeed_level"),
                      "altitude_min": LieChain(recovery_altitude(model, ex, n_up, "floor"), "altitude_floor"),
                      "altitude_max": LieChain(recovery_altitude(model, ex, n_dn, "ceiling"), "altitude_ceiling"),
                      "pitch": LieChain(model["theta"], "pitch")}
        else:
            model, ex = roll_model(ed.aero)
            ports = {**{k: v[0] for k, v in ROLL_STATES.items()}, **{k: v[0] for k, v in ROLL_PARAMS.items()}}
            chains = {"bank": LieChain(model["phi"], "bank")}
        barriers: list[Barrier] = []
        for lname, value in values.items():
            if axis == "roll" and lname in COUPLED:
                barriers.append(CoupledLimit(ex["nz0"], ex["nz_a"], value, COUPLED[lname], name=lname))
                continue
            qty, side, factor, _ = LIMITS[lname]
            sides = [("upper", value), ("lower", -value)] if side == "abs" else [(side, value)]
            for s, v in sides:
                bname = lname if side != "abs" else f"{lname}_{'pos' if s == 'upper' else 'neg'}"
                chain = chains.get(lname, chains.get(qty))
                offset = None
                if axis == "pitch" and qty == "nz":
                    # a roll filter may take the aileron back to neutral at any time: its direct lift counts
                    # only where it relieves the limit (measured: a 9 g rolling pull of the F-16 jumped to
                    # 9.2 g when the lateral stick was released)
                    a = ex["nz_aileron"]
                    offset = -ca.fmax(0.0, -a) if s == "upper" else ca.fmax(0.0, a)
                b = LimitCBF(chain, v * factor, s, list(g[lname] if lname in g else g[qty]), name=bname,
                             offset=offset)
                b.priority = TIERS[qty]
                b.quantity = qty
                barriers.append(b)
        if axis == "pitch":
            lo, hi = ex["surface_limits"]
            barriers.append(InputTravel(lo, hi, name="elevator_travel"))
        self.margin_info: dict[str, list[float]] = {}
        if margins == "measured":
            samples = _load_samples(ed, axis)
            for b in barriers:
                if isinstance(b, LimitCBF):
                    b.margins, b.margin_band = measured_margins(model, b, samples, quantile=margin_quantile,
                                                                scale=margin_scale)
                    self.margin_info[b.name] = list(b.margins)
        super().__init__(name, model, barriers, backend="priority", compiled=compiled, step_size=step_size,
                         bypass=bypass)
        self.envelope_design, self.limit_values, self.axis = ed, values, axis
        #: input port -> the JSBSim property to connect it to (``stick`` of an FCS design is the filter's own
        #: previous command, fed back inside the block: reading it from JSBSim would be an algebraic loop)
        self.jsbsim_ports = {p: ports[p] for p in self.filter.input_names if p in ports and p != "stick"}
        self._echo_command()
        #: names of the limit barriers (for statistics and reports)
        self.limit_names = [b.name for b in barriers if isinstance(b, (LimitCBF, CoupledLimit))]
        # a campaign builds the same filter for every run (and its workers are forked from the process that
        # validated the campaign): build once per process
        _BUILT[key] = (self.filter, ed, values, self.jsbsim_ports, self.limit_names, self.margin_info)

    def _echo_command(self) -> None:
        """With an FCS design, feed the command of the last step (still in the buffer) to the ``stick`` input.

        The FCS's surface command ``v_m`` was computed from the stick the filter sent at the last step; the
        linearization ``v = v_m + K_u (u - u_m)`` needs that very ``u_m``.
        """
        f = self.filter
        if "stick" not in f.input_names:
            return
        i_in = f.input_names.index("stick")
        i_out = self.n_in + f.idx["u"]
        io, run = self._io, self._compute

        def compute() -> None:
            io[i_in] = io[i_out]
            run()
        self._compute = compute

    def describe(self) -> str:
        ed = self.envelope_design
        return (f"EnvelopeProtection {self.name!r} ({ed.aircraft}/{ed.name}, {self.axis} axis, "
                f"{', '.join(self.limit_values)}{', bypassed' if self.bypass else ''})")


# -- robustness margins from measured model errors --------------------------------------------------
def _load_samples(ed: EnvelopeDesign, axis: str) -> dict:
    from testbed.envelope.validation import read_samples

    if ed.validation is None or not Path(ed.validation).is_file():
        raise ConfigurationError(f"design {ed.aircraft}/{ed.name} has no validation samples "
                                 f"({ed.validation or 'none recorded'}); run `testbed design-models {ed.aircraft}` "
                                 "(it measures them), or use margins = \"none\"")
    return {"cols": read_samples(Path(ed.validation)), "axis": axis}


def measured_margins(model, barrier: LimitCBF, samples: dict, *, quantile: float,
                     scale: float) -> tuple[list[float], float]:
    """Margins ``m_1 .. m_r`` of one limit from the validation samples, and the band they apply in.

    The samples (:mod:`testbed.envelope.validation`) hold the states ``x.<state>``, the measured
    parameters ``p.<param>`` and the design model's error ``e.<state> = dx_JSBSim - f - g u``, averaged
    over a short window.  For each level ``k`` the error of ``psi_{k-1}'`` is ``grad psi_{k-1} . e``; its
    harmful part ``max(0, -grad psi_{k-1} . e)`` (the true ``psi_{k-1}`` falling faster than the model says)
    has, over the samples where the limit is near (``psi_0`` within a fifth of its range over the samples,
    or, when fewer than 50 are, the fifth of the samples closest to the limit), the ``quantile`` that is the
    margin.
    """
    cols = samples["cols"]
    n = cols["t"].size
    X = np.stack([cols[f"x.{s}"] for s in model.state_names], axis=1)
    ports = [model.param_names[i] for i in model.port_params]
    P = np.stack([cols[f"p.{s}"] for s in ports], axis=1)
    # the actuator state's own error (a first-order lag standing for a rate limit: up to several rad/s while
    # the surface slews) is left out: it is a transient of a tenth of a second that the levels below absorb,
    # and as a constant margin it would ask for thousands of g/s^3 (measured on the F-16 flcs_on design)
    E = np.stack([cols[f"e.{s}"] if s != "de" else np.zeros(n) for s in model.state_names], axis=1)
    built = barrier.build(model)
    psi = built.info["psi"]
    p_port = ca.vertcat(*[model.p[i] for i in model.port_params])
    grads = [model.resolve(ca.jacobian(ps, model.x)) for ps in psi]
    fn = ca.Function("margin_terms", [model.x, p_port], [ca.vertcat(*grads).T, model.resolve(psi[0])])
    G, h = (np.array(v, float) for v in fn.map(n)(X.T, P.T))
    r = len(psi)
    G = G.reshape(model.n, n, r)  # map() puts sample j's r columns at j*r .. j*r + r - 1
    h = h.ravel()
    span = float(np.ptp(h)) if n else 0.0
    near = h <= h.min() + 0.2 * span if span > 0 else np.ones(n, bool)
    if near.sum() < 50:
        # the validation never came near this limit (a C172's dives stay far below its Vne): the fifth of
        # the samples closest to it, not all of them (the violent manoeuvres far away would set the margin)
        near = h <= np.quantile(h, 0.2) if n else near
    out = []
    for k in range(r):
        # only an error that makes psi_{k-1} fall faster than modelled endangers the limit: one-sided
        e = np.maximum(0.0, -np.einsum("in,ni->n", G[:, :, k], E))
        ok = near & np.isfinite(e)
        out.append(float(scale * np.quantile(e[ok], quantile)) if np.any(ok) else 0.0)
    # the band within which the margins apply in full (LimitCBF.margin_band): as far as the samples they come
    # from reach, at least a twentieth of the samples' range
    band = float(max(np.max(h[near]) if np.any(near) else 0.0, 0.05 * span, 1e-9))
    return out, band
