"""Multi-aircraft collision avoidance: the traffic data link, the separation monitor, encounter geometries.

Every aircraft of a collision-avoidance diagram carries its own run-time
assurance filter (:class:`~testbed.rta.engine.RTAFilter` with ``n_traffic``
others); it receives the others' states through a shared data link
(:class:`TrafficLinkBlock`) that samples each aircraft every ``period``
seconds and delivers the sample ``latency`` seconds later, with its age.  The
filter extrapolates each received state over its age (straight on at the
turn rate it had) before it predicts the encounter.

Separation barriers (:class:`~testbed.rta.engine.RTAConfig` ``barrier``),
evaluated along every predicted escape against every other aircraft's
predicted path (cooperative: the other flies the backup it broadcasts as its
intent, the one its own filter flies, or straight on while its filter is
inactive; non-cooperative: straight on at constant velocity):

* ``"distance"``: ``h_d = |r| - D``, ``r`` the relative position [ft], ``D``
  the separation radius (the collision-avoidance barrier of Molnar et al.
  2024, arXiv 2403.02508, on the predicted path instead of the present
  state: the prediction-based barrier ``h_P`` of the RTA filter);
* ``"ttc"``: ``h_t = |r| - D - T_c max(0, v_c)``, ``v_c = -r . r' / |r|`` the
  closing speed [ft/s]: the constraint "the time to collision
  ``(|r| - D) / v_c`` is at least ``T_c``" written in distance units (the
  time-headway form of the ACC barriers); it equals ``h_d`` when the aircraft
  separate and lies below it by ``T_c v_c`` when they close, so it acts
  earlier on a fast closure and not at all on a slow one.  ``r'`` is the
  relative displacement of the predicted segment over the prediction step.

Cooperation (``cooperative``, per other aircraft): a right-of-way protocol.
The aircraft are ranked (the order of their names); each yields to those
ranked before it, predicting them straight on (it escapes alone, as from a
non-cooperative intruder), and relies on those ranked after it, predicting
them on the escape they broadcast (their intent, straight on while their
filter is inactive).  So in every pair one aircraft escapes as if alone and
the other acts only if that broadcast escape does not suffice, choosing an
escape compatible with it (as TCAS coordinates the senses of its resolution
advisories).  Two filters that each relied on the other's escape would hand
back together and leave the conflict to neither (measured: the switch from
the other's escape to straight on drops the predicted margin by 1000 ft in
one step); two that each predicted the other straight on could choose the
same vertical escape (measured: both climbing, 211 ft at the closest point).

The roundabout (``protocol = "roundabout"`` of :func:`collision_blocks`, :data:`ROUNDABOUT`): the rules of the
air instead of a ranking.  Every filter has one escape, a turn to the right climbing at 3 deg, and predicts every
other aircraft straight on (no intent is used); so when many aircraft converge at once, every one that has to act
turns the same way, and the converging tracks become a circulation round the point of conflict (as two aircraft
meeting head-on both alter heading to the right), which rises slowly out of the level of an aircraft that does not
take part.  The pairwise right-of-way protocol cannot do this: with eight aircraft
converging at once an aircraft's three escapes (either turn, a climb) all lead into some third aircraft's path
(measured on the draws of ``campaigns/f16_collision_ring.toml``: infeasible steps in every draw, 2 of 4 below the
radius, 444 and 473 ft).  Acting from a predicted margin of 1500 ft (escape alone under 750 ft) is what keeps the
straight-on predictions of aircraft that are already turning feasible: with 500 / 250 ft, 4 of 8 draws had
infeasible steps (5-131 per run, a filter whose right turn ran into the straight-on extrapolation of its turning
neighbours), with 1000 / 500 ft one of 8.  It needs every aircraft to fly the same manoeuvre: a second escape (a
climb) for every filter broke the circulation (6 of 8 draws below the radius).  The climb in the turn is what
lets the circulation get out of the way of an intruder that ignores the others and flies straight through it: with
a level turn, 3 of 16 draws went below the radius (340 ft); climbing at 3 deg, none of 32 (least 541 ft), and the
cooperative draws keep 0 infeasible steps; climbing at 5 or 7 deg, the cooperative draws had infeasible steps
(1 and 3 of 16).

Assumptions: the design model predicts each aircraft well enough for the
blending margins (``h_full``); a cooperative aircraft flies the backup it
broadcasts (all filters share the backup table) and flies straight on until
its filter acts; a non-cooperative intruder flies straight on; the link's age
is known (it is an output).
None of these holds exactly on JSBSim: ``campaigns/f16_collision.toml``
measures the separation that results.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.native.cform import attach_c_engine
from testbed.rta.blocks import RTAFilterBlock
from testbed.rta.cforms import link_form, separation_form, start_clock
from testbed.rta.engine import STATE_INPUTS, TRAFFIC_FIELDS
from testbed.rta.terrain import map_constants

__all__ = ["ENCOUNTERS", "ROUNDABOUT", "CollisionFilterBlock", "SeparationMonitorBlock", "TrafficLinkBlock",
           "collision_blocks", "encounter_ics", "lat_lon_of", "ring_draws", "ring_ics", "traffic_ports"]

FT = 0.3048
KT = 1.6878098571  #: ft/s per knot
_FIELDS = [(s, u) for s, u, _ in STATE_INPUTS]


class TrafficLinkBlock(PythonBlock):
    """A shared traffic data link: each aircraft's state and intent, sampled every ``period`` s, delivered
    ``latency`` s later.

    Inputs per aircraft ``a`` (``aircraft``): ``<a>_<field>`` for the fields of
    :data:`~testbed.rta.engine.STATE_INPUTS`, and ``<a>_status``, ``<a>_backup`` (its filter's outputs).  Outputs
    per aircraft: the vector ``<a>`` of :data:`~testbed.rta.engine.TRAFFIC_FIELDS` (a filter's ``t<j>`` input,
    :class:`CollisionFilterBlock`: one connection per pair instead of eleven, which the master's step loop sets in
    one call), holding the state of the newest delivered sample, its age [s] (the time since that sample was taken)
    and the intent (the backup its filter flies, -1 while that filter passes its pilot through: ``backup`` if
    ``status != 0``); and ``<a>_age`` again as a scalar (for records and criteria). Samples are taken at the
    communication points ``t >= t0 + m period``; one taken at ``t_s`` is delivered from the first point ``t >= t_s +
    latency`` on (the latency is rounded up to the communication step; the ``age`` output is the exact figure).
    Before the first delivery the outputs are the sample of ``t0`` (the traffic picture at the start is known), with
    its age.  The states pass with direct feedthrough (with ``latency = 0`` a sample is delivered at once; they are
    plant outputs, so they close no algebraic loop); the intents, outputs of the filters that read this link, never
    do: an intent sampled at ``t_s`` is delivered at the first point after ``t_s`` that is at least ``t_s +
    latency``.

    Parameters
    ----------
    name : str
    aircraft : sequence of str
        Names of the aircraft (prefixes of the ports), at least 2.
    period : float
        Sampling period [s] (> 0).
    latency : float
        Delivery delay [s] (>= 0).
    compiled : {"auto", True, False}
        Run the C form (:func:`testbed.rta.cforms.link_form`, the same numbers) when a compiler is found; its clock
        is ``t0 + k h``, the master's time for a block stepped at every communication point.
    """

    native_in_master = True

    def __init__(self, name: str, aircraft: Sequence[str], period: float = 0.1, latency: float = 0.1,
                 compiled: bool | str = "auto", step_size: float | None = None) -> None:
        aircraft = list(aircraft)
        if len(aircraft) < 2 or len(set(aircraft)) != len(aircraft):
            raise ConfigurationError(f"traffic link {name!r}: need at least 2 distinct aircraft names, got "
                                     f"{aircraft}")
        if not period > 0 or not latency >= 0:
            raise ConfigurationError(f"traffic link {name!r}: need period > 0 and latency >= 0, got {period}, "
                                     f"{latency}")
        nf = len(_FIELDS)
        ins = [p for a in aircraft for p in [(f"{a}_{f}", u) for f, u in _FIELDS]
               + [(f"{a}_status", ""), (f"{a}_backup", "")]]
        ntf = len(TRAFFIC_FIELDS)
        outs = [p for a in aircraft for p in (Port(a, "", shape=(ntf,), description="the delivered traffic record: "
                                                   + ", ".join(TRAFFIC_FIELDS)), Port(f"{a}_age", "s"))]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.aircraft, self.period, self.latency = aircraft, float(period), float(latency)
        self._nf = nf
        self._state_in = [i * (nf + 2) + k for i in range(len(aircraft)) for k in range(nf)]
        self._step_h = step_size or 0.0
        self.engine = attach_c_engine(self, lambda: link_form(self), compiled, f"traffic link {name!r}")

    def setup(self, ctx) -> None:
        self._step_h = ctx.step_size

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        # the record's state and age follow the state inputs at once; its intent element is always an earlier sample
        nf, deps = self._nf, {}
        for i in range(len(self.aircraft)):
            own = tuple(i * (nf + 2) + k for k in range(nf))
            deps[2 * i] = own
            deps[2 * i + 1] = own
        return deps

    def initialize(self, t0: float) -> None:
        self._t0, self._next_sample = t0, 0
        self._queue: deque = deque()
        self._held: tuple[float, list[float]] | None = None
        self._intents: deque = deque()
        self._intent = [-1.0] * len(self.aircraft)
        self._sampled_at: float | None = None
        self._last: tuple[float, list[float]] | None = None
        if self.engine.engine == "c":
            start_clock(self, t0, self._step_h)

    def outputs_at(self, t, u):
        if self._last is not None and self._last[0] == t:
            return self._last[1]
        eps = 1e-9 * max(1.0, abs(t))
        if t + eps >= self._t0 + self._next_sample * self.period:
            self._queue.append((t, [u[i] for i in self._state_in]))
            self._sampled_at = t
            self._next_sample = int(math.floor((t - self._t0) / self.period + 1e-6)) + 1
        while self._queue and self._queue[0][0] + self.latency <= t + eps:
            self._held = self._queue.popleft()
        if self._held is None:
            self._held = self._queue[0]  # before the first delivery: the picture of t0
        while self._intents and self._intents[0][0] < t - eps and self._intents[0][0] + self.latency <= t + eps:
            self._intent = self._intents.popleft()[1]
        ts, vals = self._held
        nf, out, age = self._nf, [], t - ts
        for i in range(len(self.aircraft)):
            out += vals[i * nf: (i + 1) * nf]
            out += [age, self._intent[i], age]
        self._last = (t, out)
        return out

    def update(self, t, h, u):
        if self._sampled_at == t:
            nf = self._nf
            self._intents.append((t, [u[i * (nf + 2) + nf + 1] if u[i * (nf + 2) + nf] != 0.0 else -1.0
                                      for i in range(len(self.aircraft))]))


def traffic_ports(ports: Sequence, n_traffic: int, owner: str) -> list:
    """Regroup the scalar traffic inputs ``t<j>_<field>`` at the end of ``ports`` into one vector port ``t<j>``
    per other aircraft.

    The flat input order is unchanged (a vector port takes its elements' places): only the ports that address it
    differ.

    Parameters
    ----------
    ports : sequence of Port or (name, unit)
        The block's inputs; the last ``n_traffic * len(TRAFFIC_FIELDS)`` must be ``t<j>_<field>``
        (:data:`~testbed.rta.engine.TRAFFIC_FIELDS`, in that order).
    n_traffic : int
        Number of other aircraft.
    owner : str
        The block's name (messages).

    Returns
    -------
    list of Port
        The inputs with the traffic fields grouped.

    Raises
    ------
    ConfigurationError
        When the last inputs are not the traffic fields.
    """
    ports = [p if isinstance(p, Port) else Port(*p) for p in ports]
    ntf = len(TRAFFIC_FIELDS)
    k = len(ports) - n_traffic * ntf
    if [p.name for p in ports[k:]] != [f"t{j + 1}_{f}" for j in range(n_traffic) for f in TRAFFIC_FIELDS]:
        raise ConfigurationError(f"block {owner!r}: its last inputs are not the traffic fields t<j>_<field>")
    return ports[:k] + [Port(f"t{j + 1}", "", shape=(ntf,), description="traffic record of other aircraft "
                             f"{j + 1}: " + ", ".join(TRAFFIC_FIELDS)) for j in range(n_traffic)]


class CollisionFilterBlock(RTAFilterBlock):
    """An :class:`~testbed.rta.blocks.RTAFilterBlock` whose traffic inputs are one vector port ``t<j>`` per other
    aircraft (the record of :class:`TrafficLinkBlock`, in :data:`~testbed.rta.engine.TRAFFIC_FIELDS` order); the
    same filter, the same C step, fewer connections."""

    def _input_ports(self, ports: list) -> list:
        return traffic_ports(ports, self.config.n_traffic, self.name)


class SeparationMonitorBlock(PythonBlock):
    """The separation between every pair of aircraft: 3-D and horizontal distances [ft], the least of each.

    Inputs per aircraft ``a``: ``<a>_lat``, ``<a>_lon`` [deg], ``<a>_h`` [ft].  Outputs ``min`` (the least 3-D
    distance over the pairs), ``horizontal`` (the least horizontal one), ``vertical`` (the altitude difference of
    the closest 3-D pair) and per pair ``d_<a>_<b>`` [ft].  Positions on the flat-earth map of
    :mod:`testbed.rta.terrain` (the filters' map).

    Parameters
    ----------
    name : str
    aircraft : sequence of str
    lat0, lon0 : float
        Map origin [deg].
    compiled : {"auto", True, False}
        Run the C form (:func:`testbed.rta.cforms.separation_form`, the same numbers) when a compiler is found.
    """

    native_in_master = True

    def __init__(self, name: str, aircraft: Sequence[str], lat0: float = 0.0, lon0: float = 0.0,
                 compiled: bool | str = "auto", step_size: float | None = None) -> None:
        aircraft = list(aircraft)
        if len(aircraft) < 2 or len(set(aircraft)) != len(aircraft):
            raise ConfigurationError(f"separation monitor {name!r}: need at least 2 distinct aircraft names, got "
                                     f"{aircraft}")
        ins = [(f"{a}_{f}", u) for a in aircraft for f, u in (("lat", "deg"), ("lon", "deg"), ("h", "ft"))]
        self.pairs = [(i, j) for i in range(len(aircraft)) for j in range(i + 1, len(aircraft))]
        outs = [("min", "ft"), ("horizontal", "ft"), ("vertical", "ft")]
        outs += [(f"d_{aircraft[i]}_{aircraft[j]}", "ft") for i, j in self.pairs]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.aircraft = aircraft
        self._map = map_constants(lat0, lon0)
        self.engine = attach_c_engine(self, lambda: separation_form(self), compiled, f"separation monitor {name!r}")

    def outputs_at(self, t, u):
        lat0, lon0, kn, ke = self._map
        pos = [((u[3 * i] - lat0) * kn / FT, (u[3 * i + 1] - lon0) * ke / FT, u[3 * i + 2])
               for i in range(len(self.aircraft))]
        ds, dmin, hmin, vmin = [], math.inf, math.inf, 0.0
        sqrt = math.sqrt  # not math.hypot: its rounding differs from C's, and the C form must give the same numbers
        for i, j in self.pairs:
            a, b = pos[i], pos[j]
            dn, de, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
            dh = sqrt(dn * dn + de * de)
            d = sqrt(dn * dn + de * de + dz * dz)
            ds.append(d)
            if d < dmin:
                dmin, vmin = d, abs(dz)
            hmin = min(hmin, dh)
        return [dmin, hmin, vmin] + ds


# -- encounter geometries ----------------------------------------------------------------------------------------

#: encounter kinds: (own speed range [kt], intruder speed range [kt], intruder track relative to own [deg] range)
ENCOUNTERS = {
    "head_on": ((400.0, 500.0), (400.0, 500.0), (170.0, 190.0)),
    "crossing": ((400.0, 500.0), (400.0, 500.0), (60.0, 120.0)),
    "overtaking": ((300.0, 340.0), (480.0, 520.0), (-10.0, 10.0)),
}


def lat_lon_of(north_m: float, east_m: float, lat0: float = 0.0, lon0: float = 0.0) -> tuple[float, float]:
    """Geodetic latitude and longitude of a point of the flat-earth map (:mod:`testbed.rta.terrain`).

    Parameters
    ----------
    north_m, east_m : float
        Position relative to the origin [m].
    lat0, lon0 : float
        Origin of the map [deg].

    Returns
    -------
    lat, lon : float
        Geodetic latitude and longitude [deg].
    """
    _, _, kn, ke = map_constants(lat0, lon0)
    return lat0 + north_m / kn, lon0 + east_m / ke


def encounter_ics(kind: str, runs: int, seed: int, t_cpa: tuple[float, float] = (24.0, 30.0),
                  miss_ft: tuple[float, float] = (-300.0, 300.0), dh_ft: tuple[float, float] = (-200.0, 200.0),
                  altitude_ft: float = 10000.0) -> list[dict]:
    """Monte Carlo draws of a two-aircraft encounter: the initial conditions that make it happen.

    The own aircraft flies north from the origin; the intruder is placed so that, both flying straight on at
    constant speed, it passes the own aircraft at the time ``t_cpa`` (drawn) with a horizontal miss distance
    ``miss_ft`` (drawn, perpendicular to the relative velocity) and an altitude offset ``dh_ft`` (drawn): a
    conflict inside any separation radius larger than ``hypot(miss, dh)``.  Speeds and the intruder's track
    relative to the own come from :data:`ENCOUNTERS` (``kind``: head-on, crossing from either side, or
    overtaking from behind).  For ``overtaking`` the intruder is the faster aircraft behind.

    Parameters
    ----------
    kind : {"head_on", "crossing", "overtaking"}
        Encounter geometry (:data:`ENCOUNTERS`).
    runs : int
        Number of draws.
    seed : int
        Seed of the draws (same seed, same draws).
    t_cpa : (float, float)
        Range of the time to the closest point of approach [s].
    miss_ft : (float, float)
        Range of the horizontal miss distance [ft] (signed: the side of the pass).
    dh_ft : (float, float)
        Range of the intruder's altitude offset [ft].
    altitude_ft : float
        Altitude of the own aircraft [ft].

    Returns
    -------
    list of dict
        Per draw: ``own_kts``, ``own_lat``, ``own_lon``, ``own_h``, ``own_psi`` and the same for ``intruder_``,
        plus the drawn ``t_cpa``, ``miss_ft``, ``dh_ft``, ``track_deg`` (rounded to 1e-9 deg or 1e-3 of the
        unit so that a campaign file can carry them).
    """
    if kind not in ENCOUNTERS:
        raise ConfigurationError(f"encounter kind {kind!r} is not one of {sorted(ENCOUNTERS)}")
    v_own, v_int, track = ENCOUNTERS[kind]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        vo, vi = rng.uniform(*v_own), rng.uniform(*v_int)
        tr = rng.uniform(*track)
        if kind == "crossing" and rng.random() < 0.5:
            tr = -tr
        tc, miss, dh = rng.uniform(*t_cpa), rng.uniform(*miss_ft), rng.uniform(*dh_ft)
        # velocities in (north, east) [ft/s]; the own aircraft at the origin heading north
        uo = np.array([vo * KT, 0.0])
        ui = vi * KT * np.array([math.cos(math.radians(tr)), math.sin(math.radians(tr))])
        w = ui - uo
        perp = np.array([-w[1], w[0]]) / np.linalg.norm(w)
        # intruder relative position at the closest point: miss * perp; back by t_cpa along the relative velocity
        r0 = miss * perp - w * tc
        lat_o, lon_o = lat_lon_of(0.0, 0.0)
        lat_i, lon_i = lat_lon_of(float(r0[0]) * FT, float(r0[1]) * FT)
        out.append({"own_kts": round(vo, 3), "own_lat": round(lat_o, 9), "own_lon": round(lon_o, 9),
                    "own_h": altitude_ft, "own_psi": 0.0, "intruder_kts": round(vi, 3),
                    "intruder_lat": round(lat_i, 9), "intruder_lon": round(lon_i, 9),
                    "intruder_h": round(altitude_ft + dh, 3), "intruder_psi": round(tr % 360.0, 3),
                    "t_cpa": round(tc, 3), "miss_ft": round(miss, 3), "dh_ft": round(dh, 3),
                    "track_deg": round(tr, 3)})
    return out


# -- the campaign of N aircraft --------------------------------------------------------------------------------

_PROPS = [(f, p) for f, _, p in STATE_INPUTS]
_JSBSIM_OUTPUTS = [p for _, p in _PROPS] + ["velocities/vc-kts"]


#: the filter fields of the roundabout protocol (module docstring): one escape, a turn to the right climbing at 3 deg,
#: every other aircraft predicted straight on, the escape blended in from 1500 ft of predicted margin and alone under
#: 750 ft
ROUNDABOUT = {"cooperative": False, "h_on": 1500.0, "h_full": 750.0,
              "backups": [{"name": "right", "bank_deg": 60.0, "n_pull": 3.0, "gamma_deg": 3.0}]}


def collision_blocks(names: Sequence[str], *, latency: float = 0.1, period: float = 0.1,
                     filter_fields: dict | None = None, pilot_fields: dict | None = None,
                     protocol: str = "right_of_way", jsbsim_dt: float | None = None) -> tuple[dict, list[str]]:
    """The blocks and connections of a diagram of F-16s that avoid each other.

    Per aircraft ``a`` (``names``): the JSBSim F-16 ``a`` (trimmed, flown through the inner loops), its pilot
    ``pilot_<a>`` (kind ``guided_pilot``: the heading and altitude of the start), its filter ``ca_<a>`` (kind
    ``rta_collision`` with the others as traffic, in the order of ``names``, and the right-of-way protocol of the
    module docstring by that order, or the roundabout protocol, :data:`ROUNDABOUT`), its inner loops ``loops_<a>``;
    and
    one ``link`` (kind ``traffic_link``) and one ``sep`` (kind ``separation_monitor``).  ICs are left to the
    caller (``blocks[a]["ic"]``).

    Parameters
    ----------
    names : sequence of str
        The aircraft, in right-of-way order.
    latency : float
        Delay of the traffic data link [s].
    period : float
        Sample period of the traffic data link [s].
    filter_fields : dict, optional
        More fields of every filter's table (kind ``rta_collision``), e.g. its backups or radius.
    pilot_fields : dict, optional
        More fields of every pilot's table (kind ``guided_pilot``).
    protocol : {"right_of_way", "roundabout"}
        How the filters coordinate (module docstring); ``filter_fields`` override the protocol's fields.
    jsbsim_dt : float, optional
        JSBSim's integration step of every aircraft [s] (default: the block kind's, 1/120 s).

    Returns
    -------
    (dict, list of str)
        ``[blocks]`` tables and the connection strings of a campaign file.
    """
    if protocol not in ("right_of_way", "roundabout"):
        raise ConfigurationError(f"collision protocol must be 'right_of_way' or 'roundabout', got {protocol!r}")
    names = list(names)
    blocks: dict = {}
    conns: list[str] = []
    n = len(names)
    for i, a in enumerate(names):
        others = names[:i] + names[i + 1:]
        # airborne throughout: JSBSim's take-off, landing and crash reports cannot occur (run_reports, ~15 % of a
        # step)
        blocks[a] = {"kind": "jsbsim", "aircraft": "f16", "trim": "full", "run_reports": False,
                     "ic": {"ic/h-sl-ft": 10000.0, "ic/vt-kts": 450.0, "ic/psi-true-deg": 0.0,
                            "ic/lat-geod-deg": 0.0, "ic/long-gc-deg": 0.0},
                     "inputs": ["fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm"], "outputs": list(_JSBSIM_OUTPUTS)}
        if jsbsim_dt is not None:
            blocks[a]["dt"] = float(jsbsim_dt)
        blocks[f"pilot_{a}"] = {"kind": "guided_pilot", **(pilot_fields or {})}
        # right of way by order: the aircraft yields to those before it (predicts them straight on, escapes
        # alone) and relies on the broadcast escapes of those after it
        rules = ({"cooperative": [names.index(o) > i for o in others]} if protocol == "right_of_way"
                 else copy.deepcopy(ROUNDABOUT))
        blocks[f"ca_{a}"] = {"kind": "rta_collision", "n_traffic": n - 1, **rules, **(filter_fields or {})}
        blocks[f"loops_{a}"] = {"kind": "f16_inner_loop", "k_ff": 0.318, "k_r": 0.3}
        for f, p in _PROPS:
            conns += [f"{a}.{p} -> pilot_{a}.{f}", f"{a}.{p} -> ca_{a}.{f}", f"{a}.{p} -> link.{a}_{f}"]
        conns += [f"{a}.{p} -> sep.{a}_{f}" for f, p in _PROPS[:3]]
        conns += [f"pilot_{a}.n_cmd -> ca_{a}.n_cmd_nom", f"pilot_{a}.p_cmd -> ca_{a}.p_cmd_nom",
                  f"ca_{a}.n_cmd -> loops_{a}.n_cmd", f"ca_{a}.p_cmd -> loops_{a}.p_cmd",
                  f"{a}.accelerations/Nz -> loops_{a}.nz", f"{a}.velocities/p-rad_sec -> loops_{a}.p",
                  f"loops_{a}.elevator -> {a}.fcs/elevator-cmd-norm", f"loops_{a}.aileron -> {a}.fcs/aileron-cmd-norm"]
        conns += [f"ca_{a}.status -> link.{a}_status", f"ca_{a}.backup -> link.{a}_backup"]
        conns += [f"link.{o} -> ca_{a}.t{j + 1}" for j, o in enumerate(others)]
    blocks["link"] = {"kind": "traffic_link", "aircraft": names, "period": period, "latency": latency}
    blocks["sep"] = {"kind": "separation_monitor", "aircraft": names}
    return blocks, conns


def ring_ics(names: Sequence[str], radius_ft: float = 30000.0, kts: float = 450.0, altitude_ft: float = 10000.0,
             offset_deg: float = 2.0) -> dict[str, dict]:
    """Initial conditions of ``len(names)`` aircraft on a circle, each flying towards the centre.

    A converging encounter of all of them at once, ``radius / V`` later; the tracks are turned by ``offset_deg``
    so that no two are exactly opposite (the symmetric head-on of two identical filters), and the altitudes are
    staggered by 0, 50 and 100 ft in turn.

    Parameters
    ----------
    names : sequence of str
        The aircraft, placed at equal bearings from north around the map origin.
    radius_ft : float
        Radius of the circle [ft].
    kts : float
        True airspeed of every aircraft [kt].
    altitude_ft : float
        Altitude of the first aircraft [ft].
    offset_deg : float
        Offset of every track from the centre [deg].

    Returns
    -------
    dict of str to dict
        Per aircraft name, its JSBSim ``ic/...`` values.
    """
    out = {}
    for i, a in enumerate(names):
        bearing = 360.0 * i / len(names)
        lat, lon = lat_lon_of(radius_ft * FT * math.cos(math.radians(bearing)),
                              radius_ft * FT * math.sin(math.radians(bearing)))
        out[a] = {"ic/h-sl-ft": altitude_ft + 50.0 * (i % 3), "ic/vt-kts": kts,
                  "ic/psi-true-deg": (bearing + 180.0 + offset_deg) % 360.0, "ic/lat-geod-deg": lat,
                  "ic/long-gc-deg": lon}
    return out


def ring_draws(names: Sequence[str], runs: int, seed: int, radius_ft: tuple[float, float] = (14000.0, 18000.0),
               kts: tuple[float, float] = (420.0, 480.0), track_deg: tuple[float, float] = (-4.0, 4.0),
               dh_ft: tuple[float, float] = (-150.0, 150.0), altitude_ft: float = 10000.0) -> list[dict[str, dict]]:
    """Monte Carlo draws of a converging encounter of all ``names`` at once: per draw the ring's radius and
    rotation, and per aircraft its speed, its track's offset from the centre and its altitude offset (drawn);
    every aircraft starts on the ring and flies towards its centre.  Values rounded as :func:`encounter_ics`'s.

    Parameters
    ----------
    names : sequence of str
        The aircraft.
    runs : int
        Number of draws.
    seed : int
        Seed of the draws (same seed, same draws).
    radius_ft : (float, float)
        Range of the ring's radius [ft].
    kts : (float, float)
        Range of each aircraft's true airspeed [kt].
    track_deg : (float, float)
        Range of each track's offset from the centre [deg].
    dh_ft : (float, float)
        Range of each aircraft's altitude offset from ``altitude_ft`` [ft].
    altitude_ft : float
        Nominal altitude [ft].

    Returns
    -------
    list of dict
        Per draw, per aircraft name, its JSBSim ``ic/...`` values.
    """
    rng = np.random.default_rng(seed)
    n, out = len(names), []
    for _ in range(runs):
        radius, rot = rng.uniform(*radius_ft), rng.uniform(0.0, 360.0 / n)
        draw = {}
        for i, a in enumerate(names):
            bearing = rot + 360.0 * i / n
            lat, lon = lat_lon_of(radius * FT * math.cos(math.radians(bearing)),
                                  radius * FT * math.sin(math.radians(bearing)))
            draw[a] = {"ic/h-sl-ft": round(altitude_ft + rng.uniform(*dh_ft), 3),
                       "ic/vt-kts": round(rng.uniform(*kts), 3),
                       "ic/psi-true-deg": round((bearing + 180.0 + rng.uniform(*track_deg)) % 360.0, 3),
                       "ic/lat-geod-deg": round(lat, 9), "ic/long-gc-deg": round(lon, 9)}
        out.append(draw)
    return out
