"""Co-simulation blocks of the run-time assurance cases.

* :class:`RTAFilterBlock`: an :class:`~testbed.rta.engine.RTAFilter` with ports (C engine through its
  C form, :func:`testbed.native.cform.attach_c_engine`; exportable as an FMU);
* :class:`DEMTerrainBlock`: the elevation grid under the aircraft, fed to JSBSim
  (``position/terrain-elevation-asl-ft``), and the measured clearance;
* :class:`GuidedPilotBlock`: the pilot's load-factor and roll-rate commands from a guidance law (heading,
  altitude or flight-path targets, a scripted push-over), smoothed as a pilot's stick is;
* :class:`LowLevelPilotBlock`: normal low-level operations: terrain following with a look-ahead and heading
  changes drawn from a seed (the nuisance campaigns);
* :class:`RateMonitorBlock`: the rate of a signal (the load-factor onset rate) and its running extreme;
* :class:`FenceMonitorBlock`: the exact distance to a geofence (positive inside the allowed airspace).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.native.cform import attach_c_engine
from testbed.rta.cforms import guided_pilot_form, start_clock
from testbed.rta.engine import STATE_INPUTS, RTAConfig, RTAFilter
from testbed.rta.model import G_FT, Shaper, shaper_step, wrap
from testbed.rta.terrain import ElevationGrid, map_constants

__all__ = ["DEMTerrainBlock", "FenceMonitorBlock", "GuidedPilotBlock", "LowLevelPilotBlock", "RTAFilterBlock",
           "PassThroughMonitorBlock", "ProfilePilotBlock", "RateMonitorBlock"]

_STATE_PORTS = [(s, u) for s, u, _ in STATE_INPUTS]
#: the pilots' stick smoothing
_PILOT_STICK = Shaper()


class RTAFilterBlock(PythonBlock):
    """A run-time assurance filter (:class:`~testbed.rta.engine.RTAFilter`) as a block.

    Inputs: the state (:data:`~testbed.rta.engine.STATE_INPUTS`), ``n_cmd_nom``, ``p_cmd_nom`` (the pilot's
    command) and, per other aircraft, ``t<j>_<field>`` (:data:`~testbed.rta.engine.TRAFFIC_FIELDS`).  Outputs:
    :meth:`RTAConfig.output_names`.  Direct feedthrough; the internal state (deviation from the pilot, the
    locked backup, the episode count) advances in :meth:`update`.

    Parameters
    ----------
    name : str
    config : RTAConfig
        Its ``step`` must be the block's step.
    compiled : {"auto", True, False}
    step_size : float, optional
    """

    #: on the C engine its Python methods only memoize the C step: the master may step it from C
    native_in_master = True

    def __init__(self, name: str, config: RTAConfig, *, compiled: bool | str = "auto",
                 step_size: float | None = None) -> None:
        # the Python reference (the C engine attached below replaces its step)
        self.reference = RTAFilter(config, compiled=False)
        f = self.reference
        self.name, self.config = name, config
        ins = self._input_ports([Port(n, u) for n, u in zip(f.input_names, f.input_units)])
        outs = [Port(n, u) for n, u in zip(f.output_names, f.output_units)]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self._state = f.initial_state()
        self._next = self._state
        self.engine = attach_c_engine(self, self.c_form, compiled, f"RTA filter {name!r}")
        # the outputs are read in several groups per step: evaluate once per (time, inputs)
        evaluate, memo = self.outputs_at, [None, None, None]

        def outputs_once(t, u):
            if memo[0] != t or memo[1] != u:
                memo[0], memo[1], memo[2] = t, list(u), evaluate(t, u)
            return memo[2]
        self.outputs_at = outputs_once
        self._memo = memo

    def _input_ports(self, ports: list) -> list:
        """The input ports, in the filter's flat input order (a subclass may group them into vector ports)."""
        return ports

    def c_form(self, *, step_size: float | None = None):
        """The filter's :class:`~testbed.native.cform.CForm` (:meth:`RTAFilter.c_form`).

        Parameters
        ----------
        step_size : float, optional
            The step the form will be advanced with [s]; it must equal the configuration's ``step``.

        Returns
        -------
        CForm
        """
        return self.reference.c_form(step_size=step_size)

    def initialize(self, t0: float) -> None:
        self._state = self.reference.initial_state()
        self._memo[:] = [None, None, None]
        if hasattr(self, "_c_reset"):
            self._c_reset()

    def outputs_at(self, t, u):
        out, self._next = self.reference.python_step(u, self._state)
        return out

    def update(self, t, h, u):
        self._state = self._next

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """Bounds of the filtered command (the parked-filter health check)."""
        m = self.config.model
        return [m.n_min, -m.p_max], [m.n_max, m.p_max]

    def describe(self) -> str:
        c = self.config
        return (f"RTAFilterBlock {self.name!r} ({len(c.backups)} backups, horizon {c.horizon:g} s, engine "
                f"{self.engine.engine})")


class DEMTerrainBlock(PythonBlock):
    """The elevation grid under the aircraft: ``elevation`` [ft] for JSBSim, ``clearance = h - elevation`` [ft].

    Inputs ``lat``, ``lon`` [deg] (JSBSim ``position/lat-geod-deg``, ``position/long-gc-deg``) and ``h`` [ft];
    outputs ``elevation``, ``clearance``, ``north``, ``east`` [m] (the flat-earth map of
    :mod:`testbed.rta.terrain`).

    Parameters
    ----------
    name : str
    grid : ElevationGrid
    lat0, lon0 : float
        Map origin [deg].
    """

    def __init__(self, name: str, grid: ElevationGrid, lat0: float = 0.0, lon0: float = 0.0,
                 step_size: float | None = None) -> None:
        super().__init__(name, [("lat", "deg"), ("lon", "deg"), ("h", "ft")],
                         [("elevation", "ft"), ("clearance", "ft"), ("north", "m"), ("east", "m")],
                         feedthrough=True, step_size=step_size)
        self.grid = grid
        self._map = map_constants(lat0, lon0)

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return {0: (0, 1), 1: (0, 1, 2), 2: (0,), 3: (1,)}

    def outputs_at(self, t, u):
        lat0, lon0, kn, ke = self._map
        n, e = (u[0] - lat0) * kn, (u[1] - lon0) * ke
        z = self.grid.scalar(n, e)
        return (z, u[2] - z, n, e)


class _Smoothed:
    """The pilot's stick: both commands through a :class:`~testbed.rta.model.Shaper` (continuous slope)."""

    def __init__(self, shaper: Shaper, n0: float = 1.0) -> None:
        self.sh, self.n0 = shaper, n0
        self.reset()

    def reset(self) -> None:
        self.s = [self.n0, 0.0, 0.0, 0.0]
        self.next = list(self.s)

    def propose(self, n_t: float, p_t: float, h: float) -> tuple[float, float]:
        sh = self.sh
        cn, vn = shaper_step(self.s[0], self.s[1], n_t, sh.n_rate, sh, h)
        cp, vp = shaper_step(self.s[2], self.s[3], p_t, sh.p_rate, sh, h)
        self.next = [cn, vn, cp, vp]
        return cn, cp

    def commit(self) -> None:
        self.s = self.next


def _guidance(V, gam, chi, phi, chi_ref, gam_ref, k_chi, k_phi, bank_max, p_max, bank_ref=None,
              n_limits=(-1.0, 6.0), k_gam: float = 1.5) -> tuple[float, float]:
    """Coordinated turn to a heading (or a fixed bank) and a flight-path angle: targets ``(n, p)``."""
    if bank_ref is None:
        bank_ref = max(-bank_max, min(bank_max, k_chi * wrap(chi_ref - chi) * V / G_FT))
    p_t = max(-p_max, min(p_max, k_phi * wrap(bank_ref - phi)))
    n = math.cos(gam) / max(math.cos(phi), 0.3) + k_gam * (gam_ref - gam) * V / G_FT
    return max(n_limits[0], min(n_limits[1], n)), p_t


class GuidedPilotBlock(PythonBlock):
    """A pilot flying a heading and an altitude, then (optionally) pushing over into a scripted dive or descent.

    Inputs: the state (:data:`~testbed.rta.engine.STATE_INPUTS`); outputs ``n_cmd``, ``p_cmd`` [rad/s].
    Until ``t_push`` the pilot holds ``altitude_ft`` (or the initial altitude) and ``heading_deg``; from
    ``t_push`` the flight-path reference moves to ``gamma_deg`` at ``rate_deg`` per second and, with
    ``bank_deg``, the bank is held there instead of the heading.  Commands: coordinated turn
    ``phi_ref = sat(k_chi wrap(chi_ref - chi) V/g, +-bank_max)``, ``p = sat(k_phi (phi_ref - phi), +-p_max)``,
    ``n = cos(gamma)/max(cos(phi), 0.3) + k_gam (gamma_ref - gamma) V/g``, altitude hold by
    ``gamma_ref = sat(k_h (h_ref - h)/V, +-gamma_lim)``, both through the pilot's stick smoothing
    (:class:`~testbed.rta.model.Shaper`).

    Parameters
    ----------
    name : str
    heading_deg : float
        Heading held [deg true].
    altitude_ft : float, optional
        Altitude held before the push [ft] (default: the altitude at the start).
    t_push : float, optional
        Start of the scripted dive or descent [s] (None: never).
    gamma_deg : float
        Flight-path angle of the dive or descent [deg].
    bank_deg : float, optional
        Bank held from ``t_push`` [deg] (None: keep flying the heading).
    rate_deg : float
        Rate of the flight-path reference [deg/s].
    bank_max_deg, p_max, k_chi, k_phi, k_h, gamma_lim_deg : float
        Guidance limits and gains: bank limit [deg], roll-rate limit [rad/s], heading, bank and altitude gains
        [1/s], flight-path limit of the altitude hold [deg].
    k_gam : float
        Flight-path gain of the load-factor command [1/s].
    shaper : Shaper
        The pilot's stick smoothing.
    aware : bool
        Add the input ``rta_status`` (a run-time assurance filter's status): once the filter has taken the
        aircraft and handed it back (its status back at 0 after an episode), the pilot stops his script and flies
        on wings level at the heading, holding the flight-path angle he was given back (level if it was a
        descent): the pilot of an Auto-GCAS recovery, awake again when the fly-up ends, climbing out.
    compiled : {"auto", True, False}
        Run the C form (:func:`testbed.rta.cforms.guided_pilot_form`, the same numbers) when a compiler is found.
    """

    native_in_master = True

    def __init__(self, name: str, heading_deg: float = 0.0, altitude_ft: float | None = None,
                 t_push: float | None = None, gamma_deg: float = -30.0, bank_deg: float | None = None,
                 rate_deg: float = 10.0, bank_max_deg: float = 60.0, p_max: float = 1.0, k_chi: float = 0.3,
                 k_phi: float = 1.5, k_h: float = 0.8, gamma_lim_deg: float = 10.0, shaper: Shaper = _PILOT_STICK,
                 aware: bool = False, k_gam: float = 1.5, compiled: bool | str = "auto",
                 step_size: float | None = None) -> None:
        ins = _STATE_PORTS + ([("rta_status", "")] if aware else [])
        super().__init__(name, ins, [("n_cmd", ""), ("p_cmd", "rad/s")], feedthrough=True,
                         step_size=step_size)
        self.aware = bool(aware)
        self.heading = math.radians(heading_deg)
        self.altitude = altitude_ft
        self.t_push, self.gamma = t_push, math.radians(gamma_deg)
        self.bank = None if bank_deg is None else math.radians(bank_deg)
        self.rate, self.bank_max = math.radians(rate_deg), math.radians(bank_max_deg)
        self.p_max, self.k_chi, self.k_phi, self.k_h = float(p_max), float(k_chi), float(k_phi), float(k_h)
        self.gamma_lim = math.radians(gamma_lim_deg)
        self.k_gam = float(k_gam)
        self.stick = _Smoothed(shaper)
        self._h0 = None
        self._step_h = step_size or 0.0
        self.engine = attach_c_engine(self, lambda: guided_pilot_form(self), compiled, f"pilot {name!r}")

    def initialize(self, t0: float) -> None:
        self.stick.reset()
        self._h0 = None
        self._seen = False      # the filter has acted
        self._back = None       # (flight-path angle, heading) handed back
        if self.engine.engine == "c":
            start_clock(self, t0, self._step_h)

    def outputs_at(self, t, u):
        h, V, gam, chi, phi = u[2], max(u[3], 100.0), u[4], u[5], u[6]
        if self._h0 is None:
            self._h0 = self.altitude if self.altitude is not None else h
        back = self._back
        bank_ref = None
        if back is not None:
            n_t, p_t = _guidance(V, gam, chi, phi, back[1], back[0], self.k_chi, self.k_phi, self.bank_max,
                                 self.p_max, 0.0, k_gam=self.k_gam)
            return self.stick.propose(n_t, p_t, self._step_h)
        if self.t_push is not None and t >= self.t_push:
            g = self.gamma
            g_ref = max(g, -self.rate * (t - self.t_push)) if g < 0 else min(g, self.rate * (t - self.t_push))
            bank_ref = self.bank
        else:
            g_ref = max(-self.gamma_lim, min(self.gamma_lim, self.k_h * (self._h0 - h) / V))
        n_t, p_t = _guidance(V, gam, chi, phi, self.heading, g_ref, self.k_chi, self.k_phi, self.bank_max,
                             self.p_max, bank_ref, k_gam=self.k_gam)
        return self.stick.propose(n_t, p_t, self._step_h)

    def setup(self, ctx) -> None:
        self._step_h = ctx.step_size

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        # the pilot reacts to the filter's status one step later (no algebraic loop through the filter)
        return {0: tuple(range(9)), 1: tuple(range(9))}

    def update(self, t, h, u):
        self.stick.commit()
        if self.aware:
            if u[9] != 0.0:
                self._seen = True
            elif self._seen and self._back is None:
                self._back = (max(0.0, u[4]), u[5])


class LowLevelPilotBlock(PythonBlock):
    """Normal low-level operations: terrain following with a look-ahead, legs on headings drawn from a seed.

    The pilot flies ``agl_ft`` above the highest terrain of the grid along his track over the next
    ``lookahead_s`` (sampled every ``grid.step``), climbing at up to ``gamma_up_deg`` and descending at up to
    ``gamma_down_deg``; every ``leg_s`` (drawn in ``leg_range_s``) he turns to a new heading drawn within
    ``turn_range_deg`` of the present one (left or right), at a bank drawn in ``bank_range_deg``.  Inputs: the
    state; outputs ``n_cmd``, ``p_cmd``, ``h_ref`` [ft] (the altitude he aims at), ``heading_ref`` [rad].

    Parameters
    ----------
    name : str
    grid : ElevationGrid
    heading_deg : float, optional
        Heading of the first leg [deg] (default: the track at the start).
    agl_ft : float
        Height above the terrain ahead [ft].
    lookahead_s : float
        Look-ahead time [s].
    gamma_up_deg, gamma_down_deg : float
        Largest climb and descent angles of the terrain following [deg].
    leg_range_s : (float, float)
        Range of the leg durations [s] (drawn uniformly).
    turn_range_deg : (float, float)
        Range of the heading change at the end of a leg [deg] (drawn uniformly, left or right at even odds).
    bank_range_deg : (float, float)
        Range of the bank limit of a leg [deg] (drawn uniformly; the first leg uses the upper end).
    seed : int
        Seed of the legs (headings, banks, durations).
    k_h : float
        Altitude gain [1/s] (``gamma_ref = sat(k_h (h_ref - h) / V, -gamma_down, gamma_up)``).
    lat0, lon0 : float
        Map origin [deg].
    shaper : Shaper
        The pilot's stick smoothing.
    """

    def __init__(self, name: str, grid: ElevationGrid, heading_deg: float | None = None, agl_ft: float = 800.0,
                 lookahead_s: float = 10.0, gamma_up_deg: float = 15.0, gamma_down_deg: float = 8.0,
                 leg_range_s: Sequence[float] = (12.0, 25.0), turn_range_deg: Sequence[float] = (20.0, 90.0),
                 bank_range_deg: Sequence[float] = (30.0, 60.0), seed: int = 0, k_h: float = 0.5,
                 lat0: float = 0.0, lon0: float = 0.0, shaper: Shaper = _PILOT_STICK,
                 step_size: float | None = None) -> None:
        super().__init__(name, _STATE_PORTS, [("n_cmd", ""), ("p_cmd", "rad/s"), ("h_ref", "ft"),
                                              ("heading_ref", "rad")], feedthrough=True, step_size=step_size)
        if not agl_ft > 0 or not lookahead_s > 0:
            raise ConfigurationError(f"block {name!r}: agl_ft and lookahead_s must be positive")
        self.grid, self.agl, self.lookahead = grid, float(agl_ft), float(lookahead_s)
        self.gamma_up, self.gamma_down = math.radians(gamma_up_deg), math.radians(gamma_down_deg)
        self.legs, self.turns, self.banks = tuple(leg_range_s), tuple(turn_range_deg), tuple(bank_range_deg)
        self.heading_deg, self.seed, self.k_h = heading_deg, int(seed), float(k_h)
        self._map = map_constants(lat0, lon0)
        self.stick = _Smoothed(shaper)

    def setup(self, ctx) -> None:
        self._step_h = ctx.step_size

    def initialize(self, t0: float) -> None:
        self.stick.reset()
        self.plan = None  # drawn at the first step, from the track then

    def _draw_plan(self, chi0: float) -> None:
        import numpy as np

        rng = np.random.default_rng(self.seed)
        chi = math.radians(self.heading_deg) if self.heading_deg is not None else chi0
        self.heading0 = chi
        t, plan = 0.0, []
        while t < 3600.0:
            t += float(rng.uniform(*self.legs))
            chi += math.radians(float(rng.uniform(*self.turns))) * (1 if rng.random() < 0.5 else -1)
            plan.append((t, chi, math.radians(float(rng.uniform(*self.banks)))))
        self.plan = plan

    def _terrain_ahead(self, n, e, chi, V) -> float:
        g = self.grid
        dist = 0.3048 * V * self.lookahead
        k = max(1, int(dist / g.step))
        c, s = math.cos(chi), math.sin(chi)
        return max(g.scalar(n + c * dist * i / k, e + s * dist * i / k) for i in range(k + 1))

    def outputs_at(self, t, u):
        lat0, lon0, kn, ke = self._map
        n, e = (u[0] - lat0) * kn, (u[1] - lon0) * ke
        h, V, gam, chi, phi = u[2], max(u[3], 100.0), u[4], u[5], u[6]
        if self.plan is None:
            self._draw_plan(chi)
        chi_ref, bank_max = self.heading0, math.radians(self.banks[1])
        for t_leg, c, b in self.plan:
            if t < t_leg:
                break
            chi_ref, bank_max = c, b
        h_ref = self._terrain_ahead(n, e, chi, V) + self.agl
        g_ref = max(-self.gamma_down, min(self.gamma_up, self.k_h * (h_ref - h) / V))
        n_t, p_t = _guidance(V, gam, chi, phi, chi_ref, g_ref, 0.3, 1.5, bank_max, 1.0)
        nc, pc = self.stick.propose(n_t, p_t, self._step_h)
        return (nc, pc, h_ref, wrap(chi_ref))

    def update(self, t, h, u):
        self.stick.commit()


class RateMonitorBlock(PythonBlock):
    """The rate of a signal and the running maximum of its magnitude (the load-factor onset rate).

    ``rate_k = (x_k - x_{k-1}) / h`` (0 at the first sample), low-passed with time constant ``tau`` (0: none):
    outputs ``rate`` and ``max_abs`` (the largest ``|rate|`` so far).

    Parameters
    ----------
    name : str
    unit : str
        Unit of the signal (the rate is per second).
    tau : float
        Low-pass time constant [s].
    """

    def __init__(self, name: str, unit: str = "", tau: float = 0.0, step_size: float | None = None) -> None:
        ru = f"{unit}/s" if unit else "1/s"
        super().__init__(name, [("x", unit)], [("rate", ru), ("max_abs", ru)], feedthrough=True,
                         step_size=step_size)
        if tau < 0:
            raise ConfigurationError(f"block {name!r}: tau must be >= 0, got {tau}")
        self.tau = float(tau)

    def setup(self, ctx) -> None:
        self._h = ctx.step_size

    def initialize(self, t0: float) -> None:
        self._prev, self._rate, self._max = None, 0.0, 0.0
        self._next = (None, 0.0, 0.0)

    def outputs_at(self, t, u):
        x = u[0]
        raw = 0.0 if self._prev is None else (x - self._prev) / self._h
        r = raw if self.tau == 0.0 else self._rate + (raw - self._rate) * (self._h / (self.tau + self._h))
        m = max(self._max, abs(r))
        self._next = (x, r, m)
        return (r, m)

    def update(self, t, h, u):
        self._prev, self._rate, self._max = self._next


class FenceMonitorBlock(PythonBlock):
    """The exact distance to a geofence [ft] (positive inside the allowed airspace, :meth:`Fence.distance`).

    Inputs ``lat``, ``lon`` [deg], ``h`` [ft]; outputs ``distance`` [ft] and ``horizontal`` [ft] (the same
    without the altitude bands), ``north``, ``east`` [m].

    Parameters
    ----------
    name : str
    fence : Fence
        The geofence.
    lat0, lon0 : float
        Origin of the flat-earth map [deg] (:func:`~testbed.rta.terrain.lat_lon_to_north_east`).
    step_size : float, optional
    """

    def __init__(self, name: str, fence, lat0: float = 0.0, lon0: float = 0.0,
                 step_size: float | None = None) -> None:
        super().__init__(name, [("lat", "deg"), ("lon", "deg"), ("h", "ft")],
                         [("distance", "ft"), ("horizontal", "ft"), ("north", "m"), ("east", "m")], feedthrough=True,
                         step_size=step_size)
        self.fence = fence
        self._map = map_constants(lat0, lon0)

    def outputs_at(self, t, u):
        lat0, lon0, kn, ke = self._map
        n, e = (u[0] - lat0) * kn, (u[1] - lon0) * ke
        return (self.fence.distance(n, e, u[2]), self.fence.distance(n, e, None), n, e)


class ProfilePilotBlock(PythonBlock):
    """A pilot flying a manoeuvring profile: legs of heading, altitude and bank limit, one after the other.

    Leg ``i`` starts at ``legs[i][0]`` [s] and holds heading ``legs[i][1]`` [deg true] and altitude
    ``legs[i][2]`` [ft] with at most ``legs[i][3]`` [deg] of bank; the guidance is the coordinated turn and
    flight-path law of :class:`GuidedPilotBlock` (``n = cos(gamma)/cos(phi) + k_gam (gamma_ref - gamma) V/g``,
    ``gamma_ref = sat(k_h (h_ref - h)/V, +-gamma_lim)``), its load factor within ``[n_min, n_max]``, through the
    pilot's stick smoothing.  A steep bank limit is a hard turn: at 80 deg a level turn takes 5.8 g, at 84 deg
    9.6 g, so a profile reaches the aircraft's g-limit by its bank limit.

    Inputs: the state (:data:`~testbed.rta.engine.STATE_INPUTS`); outputs ``n_cmd``, ``p_cmd`` [rad/s], ``leg``.

    Parameters
    ----------
    name : str
    legs : sequence of (float, float, float, float)
        Rows ``(t_start [s], heading [deg true], altitude [ft], bank limit [deg])``, at least one, start times
        increasing, bank limits within (0, 89) deg.
    p_max : float
        Roll-rate limit [rad/s].
    k_chi, k_phi : float
        Heading and bank gains [1/s].
    k_h : float
        Altitude gain [1/s].
    k_gam : float
        Flight-path gain of the load-factor command [1/s].
    gamma_lim_deg : float
        Flight-path limit of the altitude hold [deg].
    n_min, n_max : float
        Load-factor command limits [-].
    shaper : Shaper
        The pilot's stick smoothing.
    step_size : float, optional
    """

    def __init__(self, name: str, legs: Sequence[Sequence[float]], p_max: float = 1.5, k_chi: float = 0.3,
                 k_phi: float = 1.5, k_h: float = 0.8, k_gam: float = 0.6, gamma_lim_deg: float = 15.0,
                 n_min: float = -1.0, n_max: float = 9.5, shaper: Shaper = _PILOT_STICK,
                 step_size: float | None = None) -> None:
        super().__init__(name, _STATE_PORTS, [("n_cmd", ""), ("p_cmd", "rad/s"), ("leg", "")], feedthrough=True,
                         step_size=step_size)
        rows = [tuple(float(v) for v in leg) for leg in legs]
        if not rows or any(len(r) != 4 for r in rows):
            raise ConfigurationError(f"block {name!r}: legs must be [t_start, heading_deg, altitude_ft, "
                                     f"bank_max_deg] rows, at least one")
        if any(b[0] <= a[0] for a, b in zip(rows, rows[1:])):
            raise ConfigurationError(f"block {name!r}: leg start times must increase")
        if any(not 0.0 < r[3] < 89.0 for r in rows):
            raise ConfigurationError(f"block {name!r}: bank limits must be within (0, 89) deg")
        self.t0 = [r[0] for r in rows]
        self.legs = [(math.radians(r[1]), r[2], math.radians(r[3])) for r in rows]
        self.p_max, self.k_chi, self.k_phi, self.k_h, self.k_gam = p_max, k_chi, k_phi, k_h, k_gam
        self.gamma_lim, self.n_lim = math.radians(gamma_lim_deg), (n_min, n_max)
        self.stick = _Smoothed(shaper)
        self._step_h = step_size or 0.0

    def setup(self, ctx) -> None:
        self._step_h = ctx.step_size

    def initialize(self, t0: float) -> None:
        self.stick.reset()

    def outputs_at(self, t, u):
        h, V, gam, chi, phi = u[2], max(u[3], 100.0), u[4], u[5], u[6]
        i = max(0, sum(1 for s in self.t0 if t >= s) - 1)
        chi_ref, h_ref, bank_max = self.legs[i]
        g_ref = max(-self.gamma_lim, min(self.gamma_lim, self.k_h * (h_ref - h) / V))
        bank_ref = max(-bank_max, min(bank_max, self.k_chi * wrap(chi_ref - chi) * V / G_FT))
        n_t, p_t = _guidance(V, gam, chi, phi, chi_ref, g_ref, self.k_chi, self.k_phi, bank_max, self.p_max,
                             bank_ref, n_limits=self.n_lim, k_gam=self.k_gam)
        nc, pc = self.stick.propose(n_t, p_t, self._step_h)
        return (nc, pc, float(i))

    def update(self, t, h, u):
        self.stick.commit()


class PassThroughMonitorBlock(PythonBlock):
    """How far a filter's output is from the pilot's command while the filter says it is inactive.

    Inputs ``n_cmd``, ``p_cmd`` (the filter's outputs), ``n_pilot``, ``p_pilot`` (the pilot block's own outputs,
    not the filter's echo of them) and ``status`` (the filter's); output ``error`` = ``max(|n_cmd - n_pilot|,
    |p_cmd - p_pilot|)`` on the steps with ``status == 0``, 0 on the others.  A criterion ``max error <= 0``
    checks the hand-back claim of a run-time assurance filter: while inactive, the pilot's command exactly.
    """

    def __init__(self, name: str, step_size: float | None = None) -> None:
        super().__init__(name, [("n_cmd", ""), ("p_cmd", "rad/s"), ("n_pilot", ""), ("p_pilot", "rad/s"),
                                ("status", "")], [("error", "")], feedthrough=True, step_size=step_size)

    def outputs_at(self, t, u):
        if u[4] != 0.0:
            return (0.0,)
        return (max(abs(u[0] - u[2]), abs(u[1] - u[3])),)
