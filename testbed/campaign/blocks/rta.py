"""Block kinds of the run-time assurance cases (:mod:`testbed.rta`, issue 14).

* ``rta_gcas``: nuisance-free automatic ground-collision avoidance: escape predictions (a wings-level pull
  and left and right climbing turns) over a terrain grid, the best one kept, the pilot's command blended with
  it at the last moment and handed back when the prediction clears;
* ``dem_terrain``: the terrain grid under the aircraft (elevation for JSBSim, measured clearance);
* ``guided_pilot``: a pilot flying a heading and an altitude, then a scripted dive or descent;
* ``low_level_pilot``: normal low-level operations (terrain following, legs drawn from the run's seed);
* ``rate_monitor``: the rate of a signal (the load-factor onset rate) and its running maximum.

Terrains are written ``terrain = { kind = "ridge", height = 3000.0 }`` (:func:`testbed.rta.terrain.make_terrain`;
optional ``north = [lo, hi]``, ``east = [lo, hi]`` [m], ``step`` [m]); the filter and the terrain block of a run
must name the same terrain (sweep both keys together, with ``[sweep.zip]``).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field, field_validator

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.campaign.blocks.filters import FMU_DOC, filter_fmu_block
from testbed.campaign.strict import StrictConfig
from testbed.core.errors import ConfigurationError

_TERRAIN_DOC = ("Terrain grid: {kind = 'flat' | 'ridge' | 'box_canyon' | 'sloping_valley' | 'rolling', its "
                "generator's parameters (ft, m, deg), optional north = [lo, hi], east = [lo, hi] [m], step [m]}.")


def _grid(spec: dict):
    from testbed.rta.terrain import make_terrain

    spec = dict(spec)
    kind = spec.pop("kind", None)
    if kind is None:
        raise ConfigurationError(f"terrain {spec}: 'kind' is missing")
    kw = {k: (tuple(spec.pop(k)) if k in ("north", "east") else spec.pop(k)) for k in ("north", "east", "step")
          if k in spec}
    return make_terrain(kind, **kw, **spec)


_GRIDS: dict[str, Any] = {}


def terrain_grid(spec: dict):
    """The grid of a terrain spec, built once per process (the filter and the terrain block share it).

    Parameters
    ----------
    spec : dict
        The terrain table: ``kind``, the generator's parameters, optional ``north``, ``east`` ranges [m] and
        ``step`` [m] (:func:`testbed.rta.terrain.make_terrain`).

    Returns
    -------
    testbed.rta.terrain.ElevationGrid
        The grid (the same object for an equal spec).

    Raises
    ------
    ConfigurationError
        When ``kind`` is missing.
    """
    import json

    key = json.dumps(spec, sort_keys=True)
    if key not in _GRIDS:
        _GRIDS[key] = _grid(spec)
    return _GRIDS[key]


class BackupSpec(StrictConfig):
    """One escape manoeuvre (:class:`testbed.rta.model.Backup`)."""

    name: str = Field(description="Name (the filter's output h_<name>).")
    bank_deg: float = Field(0.0, description="Target bank [deg] (0 wings level, negative left).")
    n_pull: float = Field(5.0, gt=1, description="Largest load factor of the pull [-].")
    gamma_deg: float = Field(20.0, description="Flight-path angle held once rolled [deg].")
    hold_altitude: bool = Field(False, description="Hold the altitude of the start instead (a level turn).")
    p_max: float = Field(1.5, gt=0, description="Roll-rate bound of the manoeuvre [rad/s].")
    altitude_ft: float | None = Field(None, description="Capture this altitude [ft] and hold it (an orbit that "
                                                        "climbs or descends back into an altitude band).")

    def backup(self):
        from testbed.rta.model import Backup

        return Backup(self.name, self.bank_deg, self.n_pull, self.gamma_deg, self.hold_altitude, p_max=self.p_max,
                      altitude_ft=self.altitude_ft)


def _gcas_backups() -> list[BackupSpec]:
    return [BackupSpec(name="pull", bank_deg=0.0, n_pull=4.0, gamma_deg=30.0),
            BackupSpec(name="left", bank_deg=-60.0, n_pull=4.0, gamma_deg=15.0),
            BackupSpec(name="right", bank_deg=60.0, n_pull=4.0, gamma_deg=15.0)]


class _RTACommon(BlockConfigBase):
    """Fields every RTA filter kind has."""

    is_filter: ClassVar[bool] = True
    h_on: float = Field(150.0, description="Predicted clearance [ft] under which the filter starts to act.")
    h_full: float = Field(50.0, description="Predicted clearance [ft] under which the escape is applied alone (the "
                                            "design model's error over an escape is to stay within it).")
    switch_margin: float = Field(100.0, ge=0, description="Extra clearance [ft] for which an active filter changes "
                                                          "its escape.")
    terminal_weight: float = Field(0.0, ge=0, description="Weight of the margin where a prediction ends in the "
                                                          "choice of the escape (0: the predicted clearance "
                                                          "alone; > 0: next to a limit the escape that moves away "
                                                          "wins, testbed.rta.engine).")
    dt_pred: float = Field(0.2, gt=0, description="RK4 step of the predictions [s].")
    handback_s: float = Field(0.0, ge=0, description="Hand-back time constant [s]: 0, the output follows the "
                                                   "pilot's command through the command shaper until within the "
                                                   "snap distance; > 0, its deviation from his command decays with "
                                                   "this time constant on top of his command (testbed.rta.engine).")
    predict_every: int = Field(1, ge=1, description="Predict every n-th step and hold the clearances in between "
                                                    "(the blending, the escape's command and the hand-back still "
                                                    "run every step; with a traffic link, its period over the "
                                                    "step predicts once per delivery).")
    subsamples: int = Field(4, ge=1, description="Margin samples per prediction step (positions interpolated).")
    horizon: float = Field(14.0, gt=0, description="Prediction horizon [s].")
    n_rate: float = Field(5.0, gt=0, description="Largest load-factor command rate of the filter [g/s].")
    p_rate: float = Field(3.0, gt=0, description="Largest roll-rate command rate of the filter [rad/s^2].")
    n_max: float = Field(7.0, gt=1, description="Load-factor command bound [-].")
    n_min: float = Field(-2.0, lt=1, description="Lower load-factor command bound [-].")
    tau_n: float = Field(0.35, gt=0, description="Load-factor response time constant of the design model [s].")
    k_i: float = Field(0.35, ge=0, description="Induced-drag deceleration per n^2 - 1 of the design model "
                                               "[ft/s^2].")
    c_y: float = Field(0.0, ge=0, lt=1e-3, description="Side force of a skidding turn per speed [g s/ft] (0: "
                                                       "coordinated; 3.0e-4 measured on the JSBSim F-16 with its "
                                                       "yaw damper, testbed.rta.model).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _step(self, ctx: BuildContext) -> float:
        h = self.step_size or ctx.extras.get("step_size")
        if h is None:
            raise ConfigurationError("RTA filter: the communication step is not known at build time")
        return float(h)

    def _common(self, name: str, ctx: BuildContext) -> dict:
        from testbed.rta.model import AircraftModel, Shaper

        return dict(model=AircraftModel(tau_n=self.tau_n, k_i=self.k_i, n_min=self.n_min, n_max=self.n_max,
                                           c_y=self.c_y),
                    shaper=Shaper(n_rate=self.n_rate, p_rate=self.p_rate), dt=self.dt_pred,
                    subsamples=self.subsamples, horizon=self.horizon,
                    h_on=self.h_on, h_full=self.h_full, switch_margin=self.switch_margin,
                    predict_every=self.predict_every, handback_s=self.handback_s,
                    terminal_weight=self.terminal_weight, step=self._step(ctx),
                    name=name)

    def filter_signals(self, name: str) -> dict:
        return {"status": f"{name}.status", "u": [f"{name}.n_cmd", f"{name}.p_cmd"],
                "u_nom": [f"{name}.n_cmd_nom", f"{name}.p_cmd_nom"], "h": f"{name}.h",
                "solve_time": f"{name}.solve_time", "policy": f"{name}.policy", "clip": f"{name}.clip",
                "authority": f"{name}.lam"}


@register
class RTAGCASConfig(_RTACommon):
    """Nuisance-free Auto-GCAS: escape predictions over a terrain grid, the best kept, blended at the last moment."""

    kind: Literal["rta_gcas"] = "rta_gcas"
    terrain: dict[str, Any] = Field(description=_TERRAIN_DOC)
    floor_ft: float = Field(150.0, ge=0, description="Clearance kept above the terrain [ft].")
    backups: list[BackupSpec] = Field(default_factory=_gcas_backups,
                                      description="Escape manoeuvres (default: a 4 g wings-level pull to a 30 deg "
                                                  "climb, 4 g climbing turns at 60 deg bank to a 15 deg climb, "
                                                  "left and right; the F-16 FLCS delivers 4.3 g for a 4.5 g "
                                                  "command at 400 KCAS near the ground, 4.75 g for 5 g).")

    @field_validator("backups")
    @classmethod
    def _some(cls, v):
        if not v:
            raise ValueError("at least one backup manoeuvre is needed")
        return v

    def _block(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import RTAFilterBlock
        from testbed.rta.engine import RTAConfig

        cfg = RTAConfig(tuple(b.backup() for b in self.backups), terrain=terrain_grid(self.terrain),
                        floor_ft=self.floor_ft, **self._common(name, ctx))
        return RTAFilterBlock(name, cfg, compiled=self.compiled, step_size=self.step_size)


@register
class DEMTerrainConfig(BlockConfigBase):
    """Terrain grid under the aircraft: inputs lat, lon [deg], h [ft]; outputs elevation, clearance [ft], north,
    east [m]."""

    kind: Literal["dem_terrain"] = "dem_terrain"
    terrain: dict[str, Any] = Field(description=_TERRAIN_DOC)

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import DEMTerrainBlock

        return DEMTerrainBlock(name, terrain_grid(self.terrain), step_size=self.step_size)


@register
class GuidedPilotConfig(BlockConfigBase):
    """A pilot flying a heading and an altitude, then a scripted dive or descent (outputs n_cmd, p_cmd)."""

    kind: Literal["guided_pilot"] = "guided_pilot"
    heading_deg: float = Field(0.0, description="Heading held [deg true].")
    altitude_ft: float | None = Field(None, description="Altitude held before the push [ft] (default: the start).")
    t_push: float | None = Field(None, ge=0, description="Start of the dive or descent [s] (none: never).")
    gamma_deg: float = Field(-30.0, description="Flight-path angle of the dive or descent [deg].")
    bank_deg: float = Field(0.0, description="Bank held from t_push with hold_bank [deg].")
    hold_bank: bool = Field(False, description="Hold bank_deg from t_push instead of the heading.")
    rate_deg: float = Field(10.0, gt=0, description="Rate of the flight-path reference [deg/s].")
    bank_max_deg: float = Field(60.0, gt=0, lt=85, description="Largest bank of the heading hold [deg].")
    p_max: float = Field(1.0, gt=0, description="Largest roll rate [rad/s].")
    k_gam: float = Field(1.5, gt=0, description="Flight-path gain [1/s]: n = cos(gamma)/cos(phi) + k_gam "
                                                "(gamma_ref - gamma) V/g.")
    aware: bool = Field(False, description="Add the input rta_status: once the filter has flown the aircraft out and "
                                           "handed it back, the pilot flies on wings level holding the flight-path "
                                           "angle he got back, level at least (the awake pilot after an "
                                           "Auto-GCAS fly-up, climbing out).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine (the same numbers as the Python one): "
                                                               "true, false or 'auto'.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import GuidedPilotBlock

        return GuidedPilotBlock(name, self.heading_deg, self.altitude_ft, self.t_push, self.gamma_deg,
                                self.bank_deg if self.hold_bank else None,
                                self.rate_deg, self.bank_max_deg, self.p_max, aware=self.aware,
                                k_gam=self.k_gam, compiled=self.compiled, step_size=self.step_size)


@register
class PassThroughMonitorConfig(BlockConfigBase):
    """``|filter output - pilot command|`` on the steps the filter reports inactive (0 when it acts)."""

    kind: Literal["passthrough_monitor"] = "passthrough_monitor"

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import PassThroughMonitorBlock

        return PassThroughMonitorBlock(name, step_size=self.step_size)


@register
class ProfilePilotConfig(BlockConfigBase):
    """A manoeuvring profile: legs of heading, altitude and bank limit (outputs n_cmd, p_cmd, leg)."""

    kind: Literal["profile_pilot"] = "profile_pilot"
    legs: list[tuple[float, float, float, float]] = Field(description="[[t_start s, heading deg, altitude ft, "
                                                                      "bank limit deg], ...], start times "
                                                                      "increasing.")
    p_max: float = Field(1.5, gt=0, description="Largest roll rate [rad/s].")
    k_gam: float = Field(0.6, gt=0, description="Flight-path gain [1/s].")
    gamma_lim_deg: float = Field(15.0, gt=0, description="Largest flight-path angle of the altitude captures [deg].")
    n_min: float = Field(-1.0, description="Lowest load factor asked for [-].")
    n_max: float = Field(9.5, description="Highest load factor asked for [-].")

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import ProfilePilotBlock

        return ProfilePilotBlock(name, self.legs, p_max=self.p_max, k_gam=self.k_gam,
                                 gamma_lim_deg=self.gamma_lim_deg, n_min=self.n_min, n_max=self.n_max,
                                 step_size=self.step_size)


@register
class LowLevelPilotConfig(BlockConfigBase):
    """Normal low-level operations: terrain following with a look-ahead, legs drawn from the run's seed."""

    kind: Literal["low_level_pilot"] = "low_level_pilot"
    terrain: dict[str, Any] = Field(description=_TERRAIN_DOC)
    heading_deg: float | None = Field(None, description="Heading of the first leg [deg true] (default: the track at "
                                                        "the start).")
    agl_ft: float = Field(800.0, gt=0, description="Height above the terrain ahead [ft].")
    lookahead_s: float = Field(10.0, gt=0, description="Look-ahead time of the terrain following [s].")
    gamma_up_deg: float = Field(15.0, gt=0, description="Largest climb angle [deg].")
    gamma_down_deg: float = Field(8.0, gt=0, description="Largest descent angle [deg].")
    leg_range_s: tuple[float, float] = Field((12.0, 25.0), description="Leg durations drawn in [lo, hi] [s].")
    turn_range_deg: tuple[float, float] = Field((20.0, 90.0), description="Heading changes drawn in [lo, hi] [deg].")
    bank_range_deg: tuple[float, float] = Field((30.0, 60.0), description="Turn banks drawn in [lo, hi] [deg].")
    seed: int | None = Field(None, description="Seed of the legs (default: the run's seed, so every Monte Carlo "
                                               "draw flies its own legs).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import LowLevelPilotBlock

        seed = self.seed if self.seed is not None else ctx.block_seed(name)
        return LowLevelPilotBlock(name, terrain_grid(self.terrain), self.heading_deg, self.agl_ft, self.lookahead_s,
                                  self.gamma_up_deg, self.gamma_down_deg, self.leg_range_s, self.turn_range_deg,
                                  self.bank_range_deg, seed, step_size=self.step_size)


@register
class RateMonitorConfig(BlockConfigBase):
    """Rate of a signal and its running max ``|rate|`` (input x; outputs rate, max_abs)."""

    kind: Literal["rate_monitor"] = "rate_monitor"
    unit: str = Field("", description="Unit of the signal.")
    tau: float = Field(0.0, ge=0, description="Low-pass time constant of the rate [s] (0: the raw difference).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import RateMonitorBlock

        return RateMonitorBlock(name, self.unit, self.tau, step_size=self.step_size)


# ---------------------------------------------------------------------------------------------
# geofence: keep-in and keep-out zones with altitude bands
# ---------------------------------------------------------------------------------------------
class ZoneSpec(StrictConfig):
    """A convex zone (:class:`testbed.rta.fence.Zone`)."""

    kind: Literal["keep_in", "keep_out"] = Field(description="Stay inside (keep_in) or outside (keep_out).")
    vertices: list[tuple[float, float]] = Field(description="Corners [[north, east], ...] [m], convex, >= 3.")
    floor_ft: float | None = Field(None, description="Lower end of the zone's altitude band [ft] (none: no floor).")
    ceiling_ft: float | None = Field(None, description="Upper end of the altitude band [ft] (none: no ceiling).")
    name: str = Field("zone", description="Name (messages).")

    def zone(self):
        import math

        from testbed.rta.fence import Zone

        return Zone(self.kind, tuple(tuple(v) for v in self.vertices),
                    -math.inf if self.floor_ft is None else self.floor_ft,
                    math.inf if self.ceiling_ft is None else self.ceiling_ft, self.name)


def _fence(zones: list[ZoneSpec], kappa: float, margin_ft: float, band_scale: float = 1.0):
    from testbed.rta.fence import Fence

    return Fence(tuple(z.zone() for z in zones), kappa=kappa, margin_ft=margin_ft, band_scale=band_scale)


def _orbit_backups() -> list[BackupSpec]:
    return [BackupSpec(name="left", bank_deg=-70.0, n_pull=4.0, hold_altitude=True),
            BackupSpec(name="right", bank_deg=70.0, n_pull=4.0, hold_altitude=True)]


@register
class RTAGeofenceConfig(_RTACommon):
    """Geofence RTA: keep-in / keep-out zones with altitude bands; escapes are level orbits checked to the circle."""

    kind: Literal["rta_geofence"] = "rta_geofence"
    zones: list[ZoneSpec] = Field(description="The zones (convex polygons with altitude bands).")
    kappa: float = Field(0.02, gt=0, description="Sharpness of the smooth extrema composing the zones [1/ft].")
    margin_ft: float = Field(0.0, ge=0, description="Distance kept from the fence [ft].")
    band_scale: float = Field(1.0, gt=0, description="Weight of the altitude-band terms in the barrier (3: 1000 ft "
                                                     "of vertical clearance counts as 3000 ft of predicted "
                                                     "clearance; the safe set is unchanged).")
    backups: list[BackupSpec] = Field(default_factory=_orbit_backups,
                                      description="Escape manoeuvres (default: level orbits at 70 deg bank, left and "
                                                  "right, holding the altitude; each is checked to the end of its "
                                                  "circle).")
    h_on: float = Field(2000.0, description="Predicted distance [ft] under which the filter starts to act.")
    h_full: float = Field(300.0, description="Predicted distance [ft] under which the escape is applied alone.")
    horizon: float = Field(8.0, gt=0, description="Prediction horizon [s] (the roll into the orbit; the orbit "
                                                  "itself is checked as a circle).")
    orbit_radius_factor: float = Field(1.0, ge=1.0, description="Ratio of the aircraft's steady-turn radius to "
                                                                "the coordinated turn's at the same bank (the "
                                                                "orbit is checked on the larger circle).")

    def _block(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import RTAFilterBlock
        from testbed.rta.engine import RTAConfig

        cfg = RTAConfig(tuple(b.backup() for b in self.backups), fence=_fence(self.zones, self.kappa, self.margin_ft,
                                                                       self.band_scale),
                        orbit=True, orbit_radius_factor=self.orbit_radius_factor, kappa=self.kappa,
                        **self._common(name, ctx))
        return RTAFilterBlock(name, cfg, compiled=self.compiled, step_size=self.step_size)


@register
class FenceMonitorConfig(BlockConfigBase):
    """Distance to a geofence [ft], exact (inputs lat, lon [deg], h [ft]; outputs distance, horizontal, north, east)."""

    kind: Literal["fence_monitor"] = "fence_monitor"
    zones: list[ZoneSpec] = Field(description="The zones (as the filter's).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.blocks import FenceMonitorBlock

        return FenceMonitorBlock(name, _fence(self.zones, 0.02, 0.0), step_size=self.step_size)
