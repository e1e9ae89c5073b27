"""The run-time assurance filter: predicted escapes, the best one kept, the pilot's command blended with it.

One step of :class:`RTAFilter` (the same arithmetic in :meth:`RTAFilter.python_step`
and in the generated C, ``csrc/tb_rta.c``):

1. the measured state ``x`` (JSBSim's geodetic position mapped to north and
   east, :func:`testbed.rta.terrain.lat_lon_to_north_east`) and the command
   being applied now with its rate (the pilot's, while the filter passes it
   through; the filter's shaped command while it acts) start one prediction per backup
   manoeuvre ``b`` (:class:`~testbed.rta.model.Backup`) on the design model
   with the command shaper (:mod:`testbed.rta.model`), RK4 with step ``dt``
   over ``horizon``;
2. along each predicted path the safety margin ``m(x(tau))`` [ft] is sampled
   at every node: the smooth minimum (log-sum-exp, :func:`testbed.rta.fence.smooth_min`)
   of the active terms, terrain clearance above the floor ``h - T(N, E) -
   floor`` from the elevation grid (:class:`~testbed.rta.terrain.ElevationGrid`),
   the composed geofence barrier (:class:`~testbed.rta.fence.Fence`) and the
   separation from every other aircraft ``|r_j(tau)| - D`` (their states are
   inputs; a cooperative aircraft is predicted flying the backup it
   broadcasts as its intent, ``t<j>_intent``, the index of the backup its own
   filter flies, or straight on while its filter is inactive (intent -1); a
   non-cooperative one always straight on; both from its state extrapolated
   over the age of the data; with ``traffic_model = "turn"`` "straight on"
   is replaced by the present turn rate held, a circular arc), or with ``barrier = "ttc"`` the time-to-collision form
   ``|r_j| - D - T_c max(0, -r_j . r_j' / |r_j|)`` (the time the closing speed
   needs to eat the separation kept at least ``T_c``; the relative velocity is
   that of the predicted segment, so at the present state the term is the
   distance; :mod:`testbed.rta.traffic`); with ``orbit`` the fence term also checks the steady
   turn the backup ends in (its circle, :class:`~testbed.rta.fence.Fence`);
   ``h_b = min_tau m(x_b(tau))`` is the prediction-based barrier of the
   backup (Mesbah et al.'s ``h_P`` with the escape set replaced by the
   horizon, or by the orbit);
3. the backup with the largest ``h_b`` (plus ``terminal_weight`` times its
   margin where the prediction ends) is chosen while the filter is inactive;
   once active it is kept (locked) unless another one scores more than
   ``switch_margin`` ft better;
4. the blending weight is ``lambda = s^2 (3 - 2 s)``, ``s = clip((h - h_full) /
   (h_on - h_full), 0, 1)`` of the chosen ``h``: 1 (the pilot's command
   unchanged) above ``h_on``, 0 (the escape command alone) below ``h_full``,
   C1 in between; this is the blending of Gurriet et al. and of Singletary et
   al. ("Guardrails"), with ``h_on`` the clearance at which the filter starts
   to act: the activation comes at the last moment the predicted escape allows,
   not at a fixed altitude or distance;
5. while ``lambda = 1`` the pilot's command passes through unchanged; once
   the filter acts, its output follows the blend ``lambda u_nom + (1 - lambda)
   u_b(x)`` through the command shaper over the block step (rate- and
   acceleration-limited, :class:`~testbed.rta.model.Shaper`: the same motion the
   prediction assumed), clipped to the command box; when ``lambda = 1`` again
   and the output has come within the snap thresholds of the pilot's command
   (and its rate of his), it is the pilot's command exactly: the hand-back.
   With ``handback_s > 0`` the output no longer goes through the shaper once
   ``lambda = 1``: its deviation from the pilot's command decays by
   ``exp(-step / handback_s)`` per step on top of that command, so the
   hand-back time is bounded even while the pilot keeps moving the stick.

Statuses (:class:`~testbed.metrics.status.FilterStatus`): 0 inactive (``u ==
u_nom`` exactly), 1 active (blending, or the command box clipping the pilot's
command: the load-factor limit), 2 infeasible: the chosen backup's own prediction
breaches the margin (``h < 0``: no escape in the design model keeps the
constraint, the backup is applied anyway and the step is counted, policy 3).
Outputs include ``episodes``, the running count of activation episodes (an
inactive-to-active transition), for criteria on nuisance and chattering.

Assumptions under which ``h >= 0`` is kept: the design model predicts the
aircraft (the campaigns measure how well: the margins ``h_full`` and the
floors absorb its error), the escape can be blended in before ``h`` reaches
``h_full`` (the shaper's limits are part of the prediction), other aircraft
fly as predicted (cooperative: the backups they broadcast, or straight on), and the horizon covers the
threat (terrain ahead, the encounter).  None is guaranteed on JSBSim; every
campaign measures the result.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources

from testbed.core.errors import ConfigurationError
from testbed.rta.fence import Fence, smooth_min
from testbed.rta.model import FT, G_FT, AircraftModel, Backup, Shaper, backup_command, rk4, shaper_step, start_altitude
from testbed.rta.terrain import ElevationGrid, map_constants

__all__ = ["RTAConfig", "RTAFilter", "STATE_INPUTS", "TRAFFIC_FIELDS"]

#: the state inputs, their units and the JSBSim properties that feed them
STATE_INPUTS = (("lat", "deg", "position/lat-geod-deg"), ("lon", "deg", "position/long-gc-deg"),
                ("h", "ft", "position/h-sl-ft"), ("V", "ft/s", "velocities/vt-fps"),
                ("gamma", "rad", "flight-path/gamma-rad"), ("chi", "rad", "flight-path/psi-gt-rad"),
                ("phi", "rad", "attitude/phi-rad"), ("nz", "", "accelerations/Nz"),
                ("p", "rad/s", "velocities/p-rad_sec"))
#: per other aircraft: its state (as :data:`STATE_INPUTS`), the age of the data [s] and its intent (the index of
#: the backup its own filter flies, -1 while that filter is inactive or absent)
TRAFFIC_FIELDS = tuple(s for s, _, _ in STATE_INPUTS) + ("age", "intent")
_TRAFFIC_UNITS = tuple(u for _, u, _ in STATE_INPUTS) + ("s", "")
_NTF = len(TRAFFIC_FIELDS)
#: internal state slots of the step (after inputs, outputs and parameters in the C buffer)


@dataclass(frozen=True)
class RTAConfig:
    """Everything that defines an RTA filter (module docstring).

    Parameters
    ----------
    backups : sequence of Backup
        Escape manoeuvres, at least one.
    model : AircraftModel
    shaper : Shaper
    dt : float
        Prediction step [s].
    subsamples : int
        Margin samples per prediction step (positions interpolated between the nodes).
    horizon : float
        Prediction horizon [s].
    terrain : ElevationGrid, optional
        Terrain term.
    floor_ft : float
        Clearance kept above the terrain [ft].
    fence : Fence, optional
        Geofence term.
    orbit : bool
        Add to the fence term the check of the steady turn each backup ends in (its circle at the end of the
        prediction, for a bank above 5 deg).
    orbit_radius_factor : float
        Ratio of the aircraft's steady-turn radius to the coordinated level turn's ``V^2 cos^2(gamma) / (g
        tan|phi|)`` at the same bank (>= 1; the orbit's circle is checked at the larger radius, tangent to the
        path at the end of the prediction, so that it contains the real, wider circle).
    n_traffic : int
        Other aircraft whose states are inputs (0: no separation term).
    radius_ft : float
        Separation kept from each of them [ft].
    cooperative : bool or sequence of bool
        Predict the others flying the backup of their intent, straight on without one (True), or always straight
        on (False); one flag for all, or one per other aircraft (a right-of-way protocol:
        :mod:`testbed.rta.traffic`).
    traffic_model : {"straight", "turn"}
        How another aircraft without an intent is predicted over the horizon: at constant velocity
        (``"straight"``), or at its present turn rate ``g n_z sin(phi) / (V cos(gamma))`` and climb angle held
        (``"turn"``: the constant-turn-rate intruder model; a circular arc, exact at the nodes).  The turn model
        is what a roundabout needs, where every aircraft of a converging encounter turns the same way
        (:mod:`testbed.rta.traffic`); it predicts a turning intruder that rolls out too far round its circle.
    barrier : {"distance", "ttc"}
        Separation term: the distance ``|r| - D``, or the time-to-collision form (module docstring).
    ttc_s : float
        Time to collision ``T_c`` kept with ``barrier = "ttc"`` [s] (> 0 then, 0 with ``"distance"``).
    h_on, h_full : float
        Blending ramp [ft]: the filter acts below ``h_on`` and applies the escape alone below ``h_full``.
    switch_margin : float
        Extra predicted clearance [ft] for which an active filter changes its backup.
    predict_every : int
        Predict every ``predict_every``-th step (>= 1) and hold the backups' clearances in between: the blending,
        the backup's command from the present state, the shaper and the hand-back still run at every step.
        With a traffic data link that delivers every ``period`` s, ``predict_every = period / step`` predicts
        once per delivery (the traffic picture changes no more often); the cost is a clearance up to
        ``predict_every - 1`` steps old, which the blending margins must absorb (the separation closes by up to
        the closing speed times that age).
    terminal_weight : float
        Weight ``w`` of the margin where a prediction ends in the choice of the backup: the one with the largest
        ``h_b + w h_end`` is chosen (0: by ``h_b`` alone).  ``h_b`` is a minimum over the prediction, so it never
        exceeds the present margin: next to a limit every backup has the same ``h_b`` and the first one would be
        kept for ever (a level orbit 500 ft under a ceiling); with ``w > 0`` the one that moves away (a descending
        orbit) wins, the present margin grows, and the pilot gets the aircraft back.
    kappa : float
        Sharpness of the smooth minimum of the terms [1/ft].
    step : float
        The block's step [s] (the shaper of the deviation is integrated over it).
    snap : (float, float)
        Distance from the pilot's command under which the hand-back happens: load factor [-], roll rate [rad/s].
    handback_s : float
        How the output returns to the pilot once the blending weight is back at 1 (the escape no longer asked
        for).  0: it follows his command through the command shaper until within ``snap`` (a pilot who keeps
        moving the stick is chased at the shaper's rates, and the hand-back waits until he settles); > 0: its
        deviation from his command decays by ``exp(-step / handback_s)`` per step, riding on his command and his
        rate, so the hand-back comes ``handback_s ln(deviation / snap)`` seconds later whatever he does.
    lat0, lon0 : float
        Origin of the flat-earth map [deg].
    name : str
        Name of the filter (error messages, the C form).
    extra : dict
        Free annotations carried with the configuration; the filter does not read them.
    """

    backups: tuple[Backup, ...]
    model: AircraftModel = AircraftModel()
    shaper: Shaper = Shaper()
    dt: float = 0.2
    subsamples: int = 4
    horizon: float = 10.0
    terrain: ElevationGrid | None = None
    floor_ft: float = 0.0
    fence: Fence | None = None
    orbit: bool = False
    orbit_radius_factor: float = 1.0
    n_traffic: int = 0
    radius_ft: float = 0.0
    cooperative: bool | tuple[bool, ...] = True
    traffic_model: str = "straight"
    barrier: str = "distance"
    ttc_s: float = 0.0
    h_on: float = 150.0
    h_full: float = 30.0
    switch_margin: float = 100.0
    predict_every: int = 1
    terminal_weight: float = 0.0
    kappa: float = 0.02
    step: float = 1.0 / 120.0
    snap: tuple[float, float] = (0.01, 0.005)
    handback_s: float = 0.0
    lat0: float = 0.0
    lon0: float = 0.0
    name: str = "rta"
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "backups", tuple(self.backups))
        if not self.backups:
            raise ConfigurationError(f"RTA filter {self.name!r}: at least one backup manoeuvre is needed")
        names = [b.name for b in self.backups]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"RTA filter {self.name!r}: backup names {names} are not unique")
        if not (self.dt > 0 and self.horizon >= self.dt and self.subsamples >= 1):
            raise ConfigurationError(f"RTA filter {self.name!r}: need dt > 0 and horizon >= dt, got {self.dt}, "
                                     f"{self.horizon}")
        if self.terrain is None and self.fence is None and self.n_traffic == 0:
            raise ConfigurationError(f"RTA filter {self.name!r}: no safety term (terrain, fence or traffic)")
        if self.n_traffic < 0 or (self.n_traffic and not self.radius_ft > 0):
            raise ConfigurationError(f"RTA filter {self.name!r}: traffic needs n_traffic >= 0 and radius_ft > 0")
        coop = self.cooperative
        coop = (bool(coop),) * self.n_traffic if isinstance(coop, bool) else tuple(bool(c) for c in coop)
        if len(coop) != self.n_traffic:
            raise ConfigurationError(f"RTA filter {self.name!r}: cooperative has {len(coop)} flags for "
                                     f"{self.n_traffic} other aircraft")
        object.__setattr__(self, "cooperative", coop)
        if self.traffic_model not in ("straight", "turn"):
            raise ConfigurationError(f"RTA filter {self.name!r}: traffic_model must be 'straight' or 'turn', got "
                                     f"{self.traffic_model!r}")
        if self.barrier not in ("distance", "ttc") or (self.barrier == "ttc") != (self.ttc_s > 0):
            raise ConfigurationError(f"RTA filter {self.name!r}: barrier must be 'distance' (ttc_s = 0) or 'ttc' "
                                     f"(ttc_s > 0), got {self.barrier!r} with ttc_s = {self.ttc_s}")
        if not self.orbit_radius_factor >= 1.0:
            raise ConfigurationError(f"RTA filter {self.name!r}: orbit_radius_factor must be >= 1 (a smaller circle "
                                     f"does not contain the real one), got {self.orbit_radius_factor}")
        if not self.h_on > self.h_full:
            raise ConfigurationError(f"RTA filter {self.name!r}: h_on {self.h_on} must exceed h_full {self.h_full}")
        if not (self.handback_s >= 0.0 and math.isfinite(self.handback_s)):
            raise ConfigurationError(f"RTA filter {self.name!r}: handback_s must be >= 0, got {self.handback_s!r}")
        if not (isinstance(self.predict_every, int) and self.predict_every >= 1):
            raise ConfigurationError(f"RTA filter {self.name!r}: predict_every must be an integer >= 1, got "
                                     f"{self.predict_every!r}")
        if not (self.step > 0 and self.kappa > 0 and self.switch_margin >= 0):
            raise ConfigurationError(f"RTA filter {self.name!r}: step and kappa must be positive, switch_margin "
                                     ">= 0")

    @property
    def n_steps(self) -> int:
        """Prediction steps over the horizon: ``round(horizon / dt)``."""
        return int(round(self.horizon / self.dt))

    def input_names(self) -> list[tuple[str, str]]:
        """The filter's inputs in order, with their units.

        Returns
        -------
        list of (str, str)
            ``(name, unit)``: the state (:data:`STATE_INPUTS`), the pilot's command ``n_cmd_nom`` [-] and
            ``p_cmd_nom`` [rad/s], then ``t<j>_<field>`` (:data:`TRAFFIC_FIELDS`) per other aircraft.
        """
        ins = [(s, u) for s, u, _ in STATE_INPUTS] + [("n_cmd_nom", ""), ("p_cmd_nom", "rad/s")]
        for j in range(self.n_traffic):
            ins += [(f"t{j + 1}_{f}", u) for f, u in zip(TRAFFIC_FIELDS, _TRAFFIC_UNITS)]
        return ins

    def output_names(self) -> list[tuple[str, str]]:
        """The filter's outputs in order, with their units.

        Returns
        -------
        list of (str, str)
            ``(name, unit)``: the command ``n_cmd`` [-] and ``p_cmd`` [rad/s], the pilot's command echoed,
            ``status``, ``policy``, the chosen clearance ``h`` [ft], the blending weight ``lam``, the chosen
            ``backup`` index, ``h_<backup>`` [ft] per backup, the present ``margin`` [ft], ``t_crit`` [s],
            ``episodes``, ``clip`` and ``solve_time`` [s].
        """
        outs = [("n_cmd", ""), ("p_cmd", "rad/s"), ("n_cmd_nom", ""), ("p_cmd_nom", "rad/s"), ("status", ""),
                ("policy", ""), ("h", "ft"), ("lam", ""), ("backup", "")]
        outs += [(f"h_{b.name}", "ft") for b in self.backups]
        outs += [("margin", "ft"), ("t_crit", "s"), ("episodes", ""), ("clip", ""), ("solve_time", "s")]
        return outs


class _Terms:
    """The safety margin at a predicted position (Python reference of ``tbr_value`` in C)."""

    def __init__(self, cfg: RTAConfig) -> None:
        self.cfg = cfg

    def value(self, n: float, e: float, h: float, qs, ws=None) -> float:
        """Margin [ft] at north ``n``, east ``e`` [m], altitude ``h`` [ft]; ``qs``: the other aircraft there;
        ``ws``: their displacements relative to this aircraft over the prediction step (north, east [m], up [ft];
        the time-to-collision barrier)."""
        cfg = self.cfg
        terms = []
        if cfg.terrain is not None:
            terms.append(h - cfg.terrain.scalar(n, e) - cfg.floor_ft)
        if cfg.fence is not None:
            terms.append(cfg.fence.margin(n, e, h))
        if cfg.n_traffic:
            seps = []
            for i, q in enumerate(qs):
                dn, de, dh = (n - q[0]) / FT, (e - q[1]) / FT, h - q[2]
                d = math.sqrt(dn * dn + de * de + dh * dh)
                sep = d - cfg.radius_ft
                if ws is not None and d > 1e-9:
                    w = ws[i]
                    closing = -((dn * (w[0] / FT) + de * (w[1] / FT) + dh * w[2]) / cfg.dt) / d
                    if closing > 0.0:
                        sep -= cfg.ttc_s * closing
                seps.append(sep)
            terms.append(smooth_min(seps, cfg.kappa))
        return terms[0] if len(terms) == 1 else smooth_min(terms, cfg.kappa)


def _turn_rate(x: Sequence[float], cg: float) -> float:
    """Turn rate [rad/s] of an aircraft in state ``x`` (:data:`STATE_INPUTS` order, mapped) at ``cg = cos(gamma)``:
    ``g n_z sin(phi) / (V cos(gamma))``, ``cos(gamma)`` kept above 0.1."""
    return G_FT / x[3] * x[7] * math.sin(x[6]) / max(cg, 0.1)


def _ramp(h: float, h_full: float, h_on: float) -> float:
    s = (h - h_full) / (h_on - h_full)
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return s * s * (3.0 - 2.0 * s)


def _sat(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


class RTAFilter:
    """A run-time assurance filter (module docstring) on the Python path or compiled to C.

    Parameters
    ----------
    config : RTAConfig
    compiled : {"auto", True, False}
        Build the C step (:meth:`c_source`) into this process.
    """

    def __init__(self, config: RTAConfig, compiled: bool | str = "auto") -> None:
        self.cfg = config
        self._terms = _Terms(config)
        self._rows = [b.constants() for b in config.backups]
        self._map = map_constants(config.lat0, config.lon0)
        self._handback_decay = math.exp(-config.step / config.handback_s) if config.handback_s > 0.0 else 0.0
        ins, outs = config.input_names(), config.output_names()
        self.input_names = [n for n, _ in ins]
        self.input_units = [u for _, u in ins]
        self.output_names = [n for n, _ in outs]
        self.output_units = [u for _, u in outs]
        self.n_in, self.n_out = len(ins), len(outs)
        self.idx = {n: i for i, n in enumerate(self.output_names)}
        self.state = self.initial_state()
        self.engine, self.engine_reason, self._c = "python", "", None
        if compiled not in (True, False, "auto"):
            raise ConfigurationError(f"RTA filter {config.name!r}: compiled must be True, False or 'auto'")
        if compiled:
            from testbed.native.cform import compile_form

            eng, reason = compile_form(self.c_form(), compiled=compiled, owner=f"RTA filter {config.name!r}")
            if eng is not None:
                self._c, self.engine = eng, "c"
            else:
                self.engine_reason = reason
        else:
            self.engine_reason = "compiled=False"

    # -- Python reference ---------------------------------------------------------------------------
    def initial_state(self) -> list[float]:
        """The filter's state before its first step: inactive, no backup locked, no previous pilot command.

        Returns
        -------
        list of float
            ``(c_n, v_n, c_p, v_p, lock, status, episodes, un_prev, up_prev, has_prev, phase)`` (``phase``: steps
            since the last prediction), then the held ``h_b``, ``t_crit`` and scores per backup:
            ``11 + 3 NB`` values.
        """
        return [0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] + [0.0] * (3 * len(self.cfg.backups))

    def _state_of(self, u: Sequence[float], off: int) -> list[float]:
        lat0, lon0, kn, ke = self._map
        x = [(u[off] - lat0) * kn, (u[off + 1] - lon0) * ke] + [float(v) for v in u[off + 2: off + 8]]
        x[3] = max(x[3], 100.0)
        return x

    def _traffic_paths(self, u: Sequence[float], full: bool = True) -> list[list[tuple[float, float, float]]]:
        """Every other aircraft's predicted path, or (``full = False``, between predictions) its present position
        alone."""
        cfg, m, sh = self.cfg, self.cfg.model, self.cfg.shaper
        n = cfg.n_steps
        turn = cfg.traffic_model == "turn"
        paths = []
        for j in range(cfg.n_traffic):
            off = 11 + _NTF * j
            x = self._state_of(u, off)
            age = max(0.0, float(u[off + 9]))
            # extrapolate over the age of the data: straight on at the present turn rate
            k_age = int(math.ceil(age / 0.1 - 1e-9))
            if k_age:
                hh = age / k_age
                for _ in range(k_age):
                    cg = math.cos(x[4])
                    chid = _turn_rate(x, cg)
                    x[0] += hh * FT * x[3] * cg * math.cos(x[5])
                    x[1] += hh * FT * x[3] * cg * math.sin(x[5])
                    x[2] += hh * x[3] * math.sin(x[4])
                    x[5] += hh * chid
            path = [(x[0], x[1], x[2])]
            if not full:
                paths.append(path)
                continue
            intent = int(u[off + 10]) if cfg.cooperative[j] and 0.0 <= u[off + 10] < len(self._rows) else -1
            if intent >= 0:
                s = [x[7], 0.0, float(u[off + 8]), 0.0]
                row = self._rows[intent]
                h0 = start_altitude(row, x[2])
                for _ in range(n):
                    x, s = rk4(x, s, row, h0, m, sh, cfg.dt)
                    path.append((x[0], x[1], x[2]))
            else:
                cg = math.cos(x[4])
                vh = x[3] * math.sin(x[4])
                w = _turn_rate(x, cg) if turn else 0.0
                if abs(w) > 1e-6:
                    # the present turn rate held: a circular arc of radius V cos(gamma) / w
                    r, c0, s0 = FT * x[3] * cg / w, math.cos(x[5]), math.sin(x[5])
                    for k in range(1, n + 1):
                        t = k * cfg.dt
                        path.append((x[0] + r * (math.sin(x[5] + w * t) - s0),
                                     x[1] - r * (math.cos(x[5] + w * t) - c0), x[2] + vh * t))
                else:
                    vn, ve = FT * x[3] * cg * math.cos(x[5]), FT * x[3] * cg * math.sin(x[5])
                    for k in range(1, n + 1):
                        t = k * cfg.dt
                        path.append((x[0] + vn * t, x[1] + ve * t, x[2] + vh * t))
            paths.append(path)
        return paths

    def _predict(self, x0, s0, b: int, paths) -> tuple[float, float, float]:
        cfg, m, sh = self.cfg, self.cfg.model, self.cfg.shaper
        row, M = self._rows[b], cfg.subsamples
        h0 = start_altitude(row, x0[2])
        x, s = list(x0), list(s0)
        hmin = self._terms.value(x[0], x[1], x[2], [p[0] for p in paths])
        tmin = 0.0
        ttc = cfg.barrier == "ttc"
        ws = None
        for k in range(1, cfg.n_steps + 1):
            xp = x
            x, s = rk4(x, s, row, h0, m, sh, cfg.dt)
            if ttc:
                on, oe, oh = x[0] - xp[0], x[1] - xp[1], x[2] - xp[2]
                ws = [(on - (p[k][0] - p[k - 1][0]), oe - (p[k][1] - p[k - 1][1]), oh - (p[k][2] - p[k - 1][2]))
                      for p in paths]
            for j in range(1, M + 1):
                # positions between the nodes on straight segments: the terrain and the fence are sampled at
                # dt / M (a steep wall changes by hundreds of feet over one node step)
                f = j / M
                qs = [(p[k - 1][0] + f * (p[k][0] - p[k - 1][0]), p[k - 1][1] + f * (p[k][1] - p[k - 1][1]),
                       p[k - 1][2] + f * (p[k][2] - p[k - 1][2])) for p in paths]
                v = self._terms.value(xp[0] + f * (x[0] - xp[0]), xp[1] + f * (x[1] - xp[1]),
                                      xp[2] + f * (x[2] - xp[2]), qs, ws)
                if v < hmin:
                    hmin, tmin = v, (k - 1 + f) * cfg.dt
        hend = v  # the margin where the prediction ends (and, below, on the orbit's circle)
        if cfg.orbit and cfg.fence is not None and abs(x[6]) > math.radians(5.0):
            cgm = math.cos(x[4])
            sk = cgm - m.c_y * x[3]  # the skid widens the turn by cos(gamma) / (cos(gamma) - c_y V) (model docstring)
            R = (cfg.orbit_radius_factor * x[3] * x[3] * (cgm * cgm) / (G_FT * math.tan(abs(x[6])))
                 * (cgm / (sk if sk > 0.05 else 0.05)))  # ft
            sg = 1.0 if x[6] > 0 else -1.0
            cn, ce = x[0] - sg * R * FT * math.sin(x[5]), x[1] + sg * R * FT * math.cos(x[5])
            v = cfg.fence.margin(cn, ce, x[2], radius=R)
            if v < hmin:
                hmin, tmin = v, cfg.n_steps * cfg.dt
            if v < hend:
                hend = v
        return hmin, tmin, hend

    def python_step(self, u: Sequence[float], state: list[float]) -> tuple[list[float], list[float]]:
        """One step of the filter in Python (the reference for the C step), the state not committed.

        Parameters
        ----------
        u : sequence of float
            Inputs in :meth:`RTAConfig.input_names` order, in their units.
        state : list of float
            The state before the step (:meth:`initial_state`).

        Returns
        -------
        outputs : list of float
            In :attr:`output_names` order (:meth:`RTAConfig.output_names`).
        state : list of float
            The state after the step.
        """
        t0 = time.perf_counter()
        cfg, m, sh = self.cfg, self.cfg.model, self.cfg.shaper
        c_n, v_n, c_p, v_p, lock, st_prev, episodes, un_prev, up_prev, has_prev, phase = state[:11]
        nb = len(cfg.backups)
        x0 = self._state_of(u, 0)
        un, up = float(u[9]), float(u[10])
        rate_n = (un - un_prev) / cfg.step if has_prev else 0.0
        rate_p = (up - up_prev) / cfg.step if has_prev else 0.0
        if st_prev == 0.0:
            # passing the pilot's command through: the command being applied is the pilot's, moving at his rate
            c_n, v_n, c_p, v_p = un, rate_n, up, rate_p
        paths = self._traffic_paths(u, phase == 0.0) if cfg.n_traffic else []
        if phase == 0.0:
            hb, tb, jb = [], [], []
            for b in range(nb):
                h, t, he = self._predict(x0, [c_n, v_n, c_p, v_p], b, paths)
                hb.append(h)
                tb.append(t)
                jb.append(h + cfg.terminal_weight * he)
        else:  # between predictions: the clearances of the last one
            hb, tb, jb = list(state[11:11 + nb]), list(state[11 + nb:11 + 2 * nb]), list(state[11 + 2 * nb:])
        best = max(range(len(jb)), key=lambda i: (jb[i], -i))
        if st_prev != 0.0 and lock >= 0:
            b = int(lock)
            if jb[best] > jb[b] + cfg.switch_margin:
                b = best
        else:
            b = best
        lam = _ramp(hb[b], cfg.h_full, cfg.h_on)
        if lam == 1.0 and st_prev == 0.0:
            yn_raw, yp_raw, status = un, up, 0
        else:
            if lam == 1.0 and cfg.handback_s > 0.0:
                # handing back: the deviation from the pilot's command decays on top of his command
                a = self._handback_decay
                cn_new, cp_new = un + a * (c_n - un_prev), up + a * (c_p - up_prev)
                v_n, v_p = (cn_new - c_n) / cfg.step, (cp_new - c_p) / cfg.step
                c_n, c_p = cn_new, cp_new
            else:
                nt, pt = backup_command(self._rows[b], x0, start_altitude(self._rows[b], x0[2]), m)
                c_n, v_n = shaper_step(c_n, v_n, lam * un + (1.0 - lam) * nt, sh.n_rate, sh, cfg.step)
                c_p, v_p = shaper_step(c_p, v_p, lam * up + (1.0 - lam) * pt, sh.p_rate, sh, cfg.step)
            eps_n, eps_p = cfg.snap
            if (lam == 1.0 and abs(c_n - un) < eps_n and abs(c_p - up) < eps_p and abs(v_n - rate_n) < 10 * eps_n
                    and abs(v_p - rate_p) < 10 * eps_p):
                yn_raw, yp_raw, status = un, up, 0  # the hand-back: the pilot's command again, exactly
            else:
                yn_raw, yp_raw, status = c_n, c_p, (2 if hb[b] < 0.0 else 1)
        yn, yp = _sat(yn_raw, m.n_min, m.n_max), _sat(yp_raw, -m.p_max, m.p_max)
        clip = max(abs(yn - yn_raw), abs(yp - yp_raw))
        if status == 0 and clip > 0.0:
            status = 1  # the command box changed the pilot's command: the filter acts
        if status != 0 and st_prev == 0.0:
            episodes += 1.0
        margin = self._terms.value(x0[0], x0[1], x0[2], [p[0] for p in paths])
        out = [yn, yp, un, up, float(status), 3.0 if status == 2 else 0.0, hb[b], lam, float(b)] + hb
        out += [margin, tb[b], episodes, clip, time.perf_counter() - t0]
        new = [c_n, v_n, c_p, v_p, float(b) if status != 0 else -1.0, float(status), episodes, un, up, 1.0,
               float((int(phase) + 1) % cfg.predict_every)] + hb + tb + jb
        return out, new

    # -- C ------------------------------------------------------------------------------------------
    def c_source(self) -> str:
        """The complete C source of the step (constants, tables, ``csrc/tb_rta.c``, the C-form functions)."""
        from testbed.native.cform import TB_EXPORT_PREAMBLE, c_double

        cfg, m, sh = self.cfg, self.cfg.model, self.cfg.shaper
        lat0, lon0, kn, ke = self._map
        d = {"NB": len(cfg.backups), "NT": cfg.n_traffic, "N": cfg.n_steps, "SUB": cfg.subsamples, "NIN": self.n_in,
             "EVERY": cfg.predict_every,
             "NOUT": self.n_out,
             "TERRAIN": int(cfg.terrain is not None), "FENCE": int(cfg.fence is not None), "ORBIT": int(cfg.orbit),
             "NTF": _NTF, "TTC": int(cfg.barrier == "ttc"), "TURN": int(cfg.traffic_model == "turn"),
             "HANDBACK": int(cfg.handback_s > 0.0)}
        f = {"DT": cfg.dt, "STEP": cfg.step, "FLOOR": cfg.floor_ft, "RADIUS": cfg.radius_ft, "TTCS": cfg.ttc_s,
             "HON": cfg.h_on, "HFULL": cfg.h_full, "RFAC": cfg.orbit_radius_factor, "SWITCH": cfg.switch_margin,
             "EPS": cfg.terminal_weight, "KAPPA": cfg.kappa, "SNAPN": cfg.snap[0], "SNAPP": cfg.snap[1],
             "LAT0": lat0, "LON0": lon0, "HBA": self._handback_decay, "KN": kn, "KE": ke, "TAUN": m.tau_n,
             "KI": m.k_i, "CY": m.c_y,
             "NMIN": m.n_min, "NMAX": m.n_max, "PMAX": m.p_max, "KC": sh.k_c,
             "KV": sh.k_v, "NRATE": sh.n_rate, "PRATE": sh.p_rate}
        lines = ["/* generated by testbed.rta.engine; do not edit */\n", TB_EXPORT_PREAMBLE]
        lines += [f"#define TBR_{k} {int(v)}\n" for k, v in d.items()]
        lines += [f"#define TBR_{k} {c_double(v)}\n" for k, v in f.items()]
        if cfg.n_traffic:
            lines.append(f"static const int tbr_coop[{cfg.n_traffic}] = {{"
                         f"{', '.join(str(int(c)) for c in cfg.cooperative)}}};\n")
        rows = ", ".join(c_double(v) for r in self._rows for v in r)
        lines.append(f"static const double tbr_backups[{len(self._rows) * len(self._rows[0])}] = {{{rows}}};\n")
        if cfg.terrain is not None:
            lines.append(cfg.terrain.c_table("tbr_dem"))
        if cfg.fence is not None:
            src, nz, ne = cfg.fence.c_tables()
            lines += [f"#define TBR_NZ {nz}\n#define TBR_NE {ne}\n#define TBR_FKAPPA {c_double(cfg.fence.kappa)}\n"
                      f"#define TBR_FMARGIN {c_double(cfg.fence.margin_ft)}\n"
                      f"#define TBR_FBAND {c_double(cfg.fence.band_scale)}\n", src]
        lines.append(resources.files("testbed.rta").joinpath("csrc/tb_rta.c").read_text())
        return "".join(lines)

    def c_form(self, *, step_size: float | None = None):
        """The :class:`~testbed.native.cform.CForm` of the filter.

        It is stateful: the shaped command, its rate, the locked backup, the episode count and the pilot's last
        command live in the buffer.

        Parameters
        ----------
        step_size : float, optional
            The step the form will be advanced with [s]; it must equal the configured ``step``.

        Returns
        -------
        CForm

        Raises
        ------
        ExportError
            When ``step_size`` differs from the configured step (the command shaper is integrated over it).
        """
        from testbed.native.cform import CForm, CVariable, ExportError

        cfg = self.cfg
        if step_size is not None and abs(step_size - cfg.step) > 1e-12:
            raise ExportError(f"RTA filter {cfg.name!r} was built for a step of {cfg.step:g} s, not {step_size:g} s "
                              "(its command shaper is integrated over the step)")
        ni, no = self.n_in, self.n_out
        inputs = [CVariable(n, i, u, 0.0, "state" if i < 9 else ("pilot command" if i < 11 else "traffic"))
                  for i, (n, u) in enumerate(zip(self.input_names, self.input_units))]
        outputs = []
        bounds = {"n_cmd": (cfg.model.n_min, cfg.model.n_max), "p_cmd": (-cfg.model.p_max, cfg.model.p_max)}
        text = {"status": "0 inactive (output = pilot command exactly), 1 active, 2 infeasible (the chosen backup "
                          "breaches the margin)", "policy": "0 the blended command, 3 the backup applied without "
                                                            "a safe prediction",
                "h": "predicted clearance of the chosen backup (>= 0 safe)", "lam": "weight of the pilot's command",
                "backup": "index of the chosen backup", "margin": "safety margin at the present state",
                "t_crit": "prediction time of the least clearance", "episodes": "activation episodes so far",
                "clip": "how far the clip to the command box moved the command", "solve_time": "wall-clock time "
                                                                                             "of the step"}
        for j, (n, u) in enumerate(zip(self.output_names, self.output_units)):
            # the echo of the pilot's command has the input's name: the C form calls it "out.<name>"
            outputs.append(CVariable(n, ni + j, u, 0.0, text.get(n, f"predicted clearance of backup {n[2:]}"
                                                                      if n.startswith("h_") else n),
                                     bounds=bounds.get(n), type="Int32" if n in ("status", "policy", "backup")
                                     else "Float64"))
        n_io = ni + no + len(self.initial_state()) * 2 + 1
        return CForm(name=cfg.name, kind=f"run-time assurance filter {cfg.name!r}: {len(cfg.backups)} backups "
                                         f"({', '.join(b.name for b in cfg.backups)}), horizon {cfg.horizon:g} s",
                     engine="C: RK4 escape predictions on a point-mass model, terrain grid / geofence / traffic "
                            "margins, blending and command shaping",
                     source=self.c_source(), n_io=n_io, h_offset=n_io - 1, inputs=inputs, parameters=[],
                     outputs=outputs, stateful=True)

    # -- stepping ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Return to :meth:`initial_state`, on the Python path and in the C engine's buffer."""
        self.state = self.initial_state()
        if self._c is not None:
            self._c.reset(self._c.io)

    def step(self, u: Sequence[float], engine: str | None = None) -> list[float]:
        """One step of the filter, its state committed.

        Parameters
        ----------
        u : sequence of float
            Inputs in :meth:`RTAConfig.input_names` order, in their units.
        engine : {"python", "c"}, optional
            Force an engine; by default the C one when it was built.

        Returns
        -------
        list of float
            Outputs in :attr:`output_names` order.

        Raises
        ------
        ConfigurationError
            When ``engine = "c"`` and the C engine was not built.
        """
        if engine == "python" or (engine is None and self._c is None):
            out, self.state = self.python_step(u, self.state)
            return out
        if self._c is None:
            raise ConfigurationError(f"RTA filter {self.cfg.name!r} has no C engine ({self.engine_reason})")
        io = self._c.io
        io[0:self.n_in] = list(u)
        self._c._eval(io)
        out = list(io[self.n_in:self.n_in + self.n_out])
        io[len(io) - 1] = self.cfg.step
        self._c._advance(io)
        return out

