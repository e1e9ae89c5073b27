"""Block kinds of the predictive safety filters (issue 7) and of their cases.

* UAM terrain avoidance (Mesbah et al. seed): ``uam_pbcbf`` (prediction-based
  CBF), ``uam_hocbf`` (the high-order CBF comparison), ``uam_cruise``
  (nominal controller), ``uam_clearance`` (measured terrain clearance); the
  plant is the built-in FMU (``kind = "fmu"``, ``path = "builtin:uam"``).
* ACC with a dropping braking limit (survey Section 3.3): ``acc_pacbf``,
  ``acc_racbf``, ``acc_hocbf`` (filters), ``acc_brake_plant``, ``acc_cruise``.
* Intersection (Breeden-Panagou): ``intersection_pcbf``, ``intersection_ecbf``
  (filters), ``intersection_cars``, ``intersection_nominal``, and
  ``intervention_monitor`` (first activation time and effort of any filter).
* F-16 GCAS on JSBSim: ``f16_gcas`` (filter), ``gcas_terrain``,
  ``dive_pilot``, ``f16_inner_loop``.

Filter kinds declare ``is_filter`` (listed by ``testbed list``) and
:meth:`filter_signals`, so summary.csv gets their statistics.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.campaign.blocks.filters import FMU_DOC, filter_fmu_block

_UAM_STATES = (("x", "m"), ("y", "m"), ("vx", "m/s"), ("vy", "m/s"), ("theta", "rad"), ("omega", "rad/s"))


def _stats(name: str, inputs: tuple[str, ...], h: str) -> dict:
    return {"status": f"{name}.status", "u": [f"{name}.{u}" for u in inputs],
            "u_nom": [f"{name}.{u}_nom" for u in inputs], "h": f"{name}.{h}", "solve_time": f"{name}.solve_time",
            "policy": f"{name}.policy", "clip": f"{name}.clip"}


@register
class UAMPBCBFConfig(BlockConfigBase):
    """Prediction-based CBF terrain filter of the UAM (Mesbah et al., Sections 2 and 4, Table 3)."""

    kind: Literal["uam_pbcbf"] = "uam_pbcbf"
    is_filter: ClassVar[bool] = True
    alpha: float = Field(1.0, gt=0, description="alpha_c of alpha(h_P) = alpha_c h_P [1/s] (Table 3: 1).")
    dt_pred: float = Field(0.05, gt=0, description="RK4 step of the escape-path prediction [s].")
    subsamples: int = Field(5, ge=1, description="Samples of h per prediction step (dense output).")
    horizon: float = Field(10.0, gt=0, description="Largest prediction time T_max [s].")
    weight: tuple[float, float] = Field((1.0, 1.0), description="Diagonal QP weight on (u1, u2).")
    k_s: float = Field(2.0, gt=0, description="Sliding gain of the escape pitch-rate loop [rad/s^2] (not in the "
                                              "seed).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import PredictiveFilterBlock
        from testbed.predictive.uam import EscapeParameters, uam_pbcbf

        eng = uam_pbcbf(params=EscapeParameters(alpha_c=self.alpha, k_s=self.k_s), dt=self.dt_pred,
                        horizon=self.horizon, subsamples=self.subsamples, weight=self.weight,
                        compiled=self.compiled, name=name)
        return PredictiveFilterBlock(name, eng, state_units=[u for _, u in _UAM_STATES],
                                     input_units=["m/s2", "m/s2"], h_unit="m", step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("u1", "u2"), "h")


@register
class UAMHOCBFConfig(BlockConfigBase):
    """High-order CBF of the UAM terrain clearance on the same inputs and bounds (the comparison)."""

    kind: Literal["uam_hocbf"] = "uam_hocbf"
    is_filter: ClassVar[bool] = True
    alpha1: float = Field(1.0, gt=0, description="alpha_1 of psi1 = h' + alpha_1 h [1/s].")
    alpha2: float = Field(1.0, gt=0, description="alpha_2 of psi1' + alpha_2 psi1 >= 0 [1/s].")
    weight: tuple[float, float] = Field((1.0, 1.0), description="Diagonal QP weight on (u1, u2).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.filters import SafetyFilterBlock
        from testbed.predictive.uam import uam_hocbf

        f = uam_hocbf(alpha1=self.alpha1, alpha2=self.alpha2, weight=self.weight, compiled=self.compiled,
                      name=name)
        return SafetyFilterBlock(name, filter=f, step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("u1", "u2"), "terrain.h")


@register
class UAMCruiseConfig(BlockConfigBase):
    """Nominal UAM controller: altitude and speed hold by thrust vectoring (outputs u1, u2)."""

    kind: Literal["uam_cruise"] = "uam_cruise"
    y_ref: float = Field(5.0, description="Altitude to hold [m] (seed: 5 m).")
    v_ref: float = Field(120.0 / 3.6, gt=0, description="Horizontal speed to hold [m/s] (seed: 120 km/h).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import UAMCruiseBlock

        return UAMCruiseBlock(name, self.y_ref, self.v_ref, step_size=self.step_size)


@register
class UAMClearanceConfig(BlockConfigBase):
    """Measured terrain clearance h = y - y_T(x) of the UAM case (inputs x, y; outputs h, terrain)."""

    kind: Literal["uam_clearance"] = "uam_clearance"

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import UAMClearanceBlock

        return UAMClearanceBlock(name, step_size=self.step_size)


# ---------------------------------------------------------------------------------------------
# ACC with a braking limit that drops in time: PACBF / RACBF against a fixed-parameter HOCBF
# ---------------------------------------------------------------------------------------------
@register
class ACCBrakePlantConfig(BlockConfigBase):
    """ACC plant (p, v, z) with a time-varying braking limit; outputs p, v, z, v0, u_min, u_applied."""

    kind: Literal["acc_brake_plant"] = "acc_brake_plant"
    x0: tuple[float, float, float] = Field((0.0, 20.0, 100.0), description="Initial (p [m], v [m/s], z [m]).")
    v0: float = Field(13.89, description="Lead speed [m/s].")
    brake_times: list[float] = Field([6.9, 13.5], description="Breakpoints of the braking-limit table [s].")
    brake_values: list[float] = Field([0.37, 0.2], description="Braking limit at the breakpoints [g] (linear in "
                                                              "between, held outside).")
    accel_limit: float = Field(0.4, gt=0, description="Acceleration limit [g].")
    substeps: int = Field(10, ge=1, description="RK4 steps per block step.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import ACCPlantBlock

        return ACCPlantBlock(name, self.x0, self.v0, self.brake_times, self.brake_values, self.accel_limit,
                             self.substeps, step_size=self.step_size)


@register
class ACCCruiseConfig(BlockConfigBase):
    """Nominal ACC cruise force Fr(v) + m k (v_d - v), clipped (input v, output u [N])."""

    kind: Literal["acc_cruise"] = "acc_cruise"
    k: float = Field(0.5, gt=0, description="Speed gain [1/s].")
    v_des: float = Field(24.0, gt=0, description="Desired speed [m/s].")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import ACCCruiseBlock

        return ACCCruiseBlock(name, self.k, self.v_des, step_size=self.step_size)


@register
class ACCPACBFConfig(BlockConfigBase):
    """Parameter-adaptive CBF of the ACC gap z >= 10 m (survey Section 3.3, Def. 3.4): penalties p1, p2 adapt."""

    kind: Literal["acc_pacbf"] = "acc_pacbf"
    is_filter: ClassVar[bool] = True
    p1_star: float = Field(1.0, gt=0, description="Nominal and initial p1 [1/s].")
    p2_star: float = Field(1.0, gt=0, description="Nominal p2 [1/s].")
    weight_nu: float = Field(100.0, gt=0, description="Cost weight of nu1^2 (a 1 g force deviation costs 1).")
    weight_p2: float = Field(100.0, gt=0, description="Cost weight of (p2 - p2_star)^2.")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.predictive.acc import acc_pacbf
        from testbed.predictive.blocks import AdaptiveFilterBlock

        f = acc_pacbf(p1_star=self.p1_star, p2_star=self.p2_star, weight_nu=self.weight_nu,
                      weight_p2=self.weight_p2, compiled=self.compiled, name=name)
        return AdaptiveFilterBlock(name, f, step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("u",), "h")


@register
class ACCRACBFConfig(BlockConfigBase):
    """Relaxation-adaptive CBF of the ACC gap (reservoir r >= 0 subtracted in psi1; see testbed.predictive.pacbf)."""

    kind: Literal["acc_racbf"] = "acc_racbf"
    is_filter: ClassVar[bool] = True
    k1: float = Field(1.0, gt=0, description="Gain of psi1 = b' + k1 b - r [1/s].")
    k2: float = Field(1.0, gt=0, description="Gain of psi1' + k2 psi1 >= 0 [1/s].")
    r_star: float = Field(2.0, gt=0, description="Nominal and initial reservoir r [m/s].")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.predictive.acc import acc_racbf
        from testbed.predictive.blocks import AdaptiveFilterBlock

        f = acc_racbf(k1=self.k1, k2=self.k2, r_star=self.r_star, compiled=self.compiled, name=name)
        return AdaptiveFilterBlock(name, f, step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("u",), "h")


@register
class ACCHOCBFConfig(BlockConfigBase):
    """Fixed-parameter HOCBF of the ACC gap with the same time-varying braking row (brakes at the limit when
    infeasible)."""

    kind: Literal["acc_hocbf"] = "acc_hocbf"
    is_filter: ClassVar[bool] = True
    k1: float = Field(1.0, gt=0, description="Gain of psi1 = b' + k1 b [1/s].")
    k2: float = Field(1.0, gt=0, description="Gain of psi1' + k2 psi1 >= 0 [1/s].")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.filters import SafetyFilterBlock
        from testbed.predictive.acc import acc_hocbf

        return SafetyFilterBlock(name, filter=acc_hocbf(k1=self.k1, k2=self.k2, compiled=self.compiled, name=name),
                                 step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("u",), "hocbf.h")


# ---------------------------------------------------------------------------------------------
# two cars at an intersection: predictive CBF against an exponential CBF
# ---------------------------------------------------------------------------------------------
_GEOMETRY_DOC = ("Paths of the cars: 'straight' (crossing roads, l1 = (z1, 0), l2 = (0, z2)) or 'left_turn' (car 2 "
                 "turns left across car 1's lane; see testbed.predictive.intersection).")
_VCMD_DOC = "Commanded speeds of the path function's nominal controller [m/s] (default the geometry's)."


@register
class IntersectionCarsConfig(BlockConfigBase):
    """Two cars on crossing roads (double integrators): inputs a1, a2; outputs z1, z2, v1, v2, d, h."""

    kind: Literal["intersection_cars"] = "intersection_cars"
    x0: tuple[float, float, float, float] | None = Field(
        None, description="Initial (z1 [m], z2 [m], v1 [m/s], v2 [m/s]); default the geometry's (straight: (-40, "
                          "-42, 10, 10), left_turn: (-42.2, -18.5, 10, 7)).")
    rho: float = Field(5.0, gt=0, description="Safety distance [m].")
    geometry: Literal["straight", "left_turn"] = Field("straight", description=_GEOMETRY_DOC)

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import IntersectionCarsBlock

        return IntersectionCarsBlock(name, self.x0, self.rho, self.geometry, step_size=self.step_size)


@register
class IntersectionNominalConfig(BlockConfigBase):
    """Nominal speed hold of both cars a_i = -k (v_i - v_cmd_i) (inputs v1, v2; outputs a1, a2)."""

    kind: Literal["intersection_nominal"] = "intersection_nominal"
    v_cmd: tuple[float, float] = Field((10.0, 10.0), description="Commanded speeds [m/s].")
    k: float = Field(1.0, gt=0, description="Gain [1/s].")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import IntersectionNominalBlock

        return IntersectionNominalBlock(name, self.v_cmd, self.k, step_size=self.step_size)


@register
class IntersectionPCBFConfig(BlockConfigBase):
    """Predictive CBF of the intersection (Breeden-Panagou): H = h(tau_1) + gamma (R - t)^p on the nominal path."""

    kind: Literal["intersection_pcbf"] = "intersection_pcbf"
    is_filter: ClassVar[bool] = True
    gamma: float = Field(0.5, gt=0, description="Gain of m(lambda) = gamma lambda^p [m/s^p].")
    m_power: float = Field(2.0, ge=1, description="Exponent p of m.")
    alpha: float = Field(1.0, gt=0, description="Linear class-K gain [1/s].")
    horizon: float = Field(10.0, gt=0, description="Prediction horizon T [s].")
    dt_pred: float = Field(0.05, gt=0, description="RK4 step of the prediction [s].")
    subsamples: int = Field(2, ge=1, description="Samples of h per prediction step.")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    geometry: Literal["straight", "left_turn"] = Field("straight", description=_GEOMETRY_DOC)
    v_cmd: tuple[float, float] | None = Field(None, description=_VCMD_DOC)
    rho: float = Field(5.0, gt=0, description="Safety distance [m].")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import PredictiveFilterBlock
        from testbed.predictive.intersection import geometry, pcbf_filter

        geo = geometry(self.geometry)
        eng = pcbf_filter(gamma=self.gamma, alpha=self.alpha, m_power=self.m_power, horizon=self.horizon,
                          dt=self.dt_pred, subsamples=self.subsamples, compiled=self.compiled, name=name, geo=geo,
                          v_cmd=geo.v_cmd if self.v_cmd is None else self.v_cmd, rho=self.rho)
        return PredictiveFilterBlock(name, eng, state_units=["m", "m", "m/s", "m/s"], input_units=["m/s2", "m/s2"],
                                     h_unit="m", step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("a1", "a2"), "h")


@register
class IntersectionECBFConfig(BlockConfigBase):
    """Exponential CBF of the intersection separation (the Breeden-Panagou comparison; relative degree 2)."""

    kind: Literal["intersection_ecbf"] = "intersection_ecbf"
    is_filter: ClassVar[bool] = True
    poles: tuple[float, float] = Field((1.0, 2.0), description="Poles p_i > 0 (roots -p_i) [1/s].")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    geometry: Literal["straight", "left_turn"] = Field("straight", description=_GEOMETRY_DOC)
    v_cmd: tuple[float, float] | None = Field(None, description="Not used by the ECBF (it filters the nominal "
                                                                "command it receives); accepted so that one table "
                                                                "serves a sweep over the filter kinds.")
    rho: float = Field(5.0, gt=0, description="Safety distance [m].")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.filters import SafetyFilterBlock
        from testbed.predictive.intersection import ecbf_filter, geometry

        f = ecbf_filter(poles=self.poles, compiled=self.compiled, name=name, geo=geometry(self.geometry),
                        rho=self.rho)
        return SafetyFilterBlock(name, filter=f, step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("a1", "a2"), "sep.h")


@register
class InterventionMonitorConfig(BlockConfigBase):
    """First activation time, running ``max |u - u_nom|`` and ``int |u - u_nom|^2 dt`` of a filter.

    Inputs status, u1..um, u1_nom..um_nom; outputs t_first [s], dev_max, effort.
    """

    kind: Literal["intervention_monitor"] = "intervention_monitor"
    m: int = Field(2, ge=1, description="Number of command components (inputs u1..um, u1_nom..um_nom).")
    unit: str = Field("", description="Unit of the commands.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import InterventionMonitor

        return InterventionMonitor(name, self.m, self.unit, step_size=self.step_size)


# ---------------------------------------------------------------------------------------------
# F-16 ground-collision avoidance on JSBSim (prediction-based CBF on a point-mass design model)
# ---------------------------------------------------------------------------------------------
@register
class GCASFilterConfig(BlockConfigBase):
    """F-16 GCAS prediction-based CBF: escape = roll wings level, then pull at a fixed load factor."""

    kind: Literal["f16_gcas"] = "f16_gcas"
    is_filter: ClassVar[bool] = True
    floor_ft: float = Field(300.0, ge=0, description="Terrain floor the filter keeps [ft].")
    n_pull: float = Field(5.0, gt=1, description="Load factor of the escape pull [g].")
    alpha: float = Field(1.0, gt=0, description="alpha(h_P) = alpha h_P [1/s].")
    dt_pred: float = Field(0.05, gt=0, description="RK4 step of the escape prediction [s].")
    horizon: float = Field(15.0, gt=0, description="Largest prediction time [s].")
    terrain_s0: float = Field(3000.0, description="Terrain ramp start [m] (must match the terrain block).")
    terrain_slope_deg: float = Field(8.0, description="Terrain ramp angle [deg].")
    terrain_height: float = Field(4000.0, description="Terrain plateau height [ft].")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: self.model_copy(update={"compiled": False})._block(
                name, ctx), ctx, step_size=self.step_size)
        return self._block(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import _GCAS_STATES, PredictiveFilterBlock
        from testbed.predictive.gcas import EscapeManoeuvre, TerrainRamp, gcas_pbcbf

        terrain = TerrainRamp(0.0, self.terrain_s0, self.terrain_slope_deg, self.terrain_height)
        eng = gcas_pbcbf(terrain=terrain, floor_ft=self.floor_ft, escape=EscapeManoeuvre(n_pull=self.n_pull),
                         alpha=self.alpha, dt=self.dt_pred, horizon=self.horizon, compiled=self.compiled, name=name)
        return PredictiveFilterBlock(name, eng, state_units=[u for _, u in _GCAS_STATES], input_units=["", "rad/s"],
                                     h_unit="ft", step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return _stats(name, ("n_cmd", "p_cmd"), "h")


@register
class GCASTerrainConfig(BlockConfigBase):
    """Terrain ramp of the GCAS case: inputs s [m], h [ft]; outputs elevation [ft] (to JSBSim), clearance [ft]."""

    kind: Literal["gcas_terrain"] = "gcas_terrain"
    s0: float = Field(3000.0, description="Ramp start [m].")
    slope_deg: float = Field(8.0, description="Ramp angle [deg].")
    height: float = Field(4000.0, description="Plateau height [ft].")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import GCASTerrainBlock

        return GCASTerrainBlock(name, 0.0, self.s0, self.slope_deg, self.height, step_size=self.step_size)


@register
class DivePilotConfig(BlockConfigBase):
    """Nominal F-16 command: push over into a banked dive (outputs n_cmd, p_cmd)."""

    kind: Literal["dive_pilot"] = "dive_pilot"
    gamma_dive_deg: float = Field(-30.0, lt=0, description="Dive angle [deg].")
    phi_dive_deg: float = Field(30.0, description="Bank angle held in the dive [deg].")
    t_push: float = Field(1.0, ge=0, description="Start of the push-over [s].")
    rate_deg: float = Field(10.0, gt=0, description="Rate of the flight-path reference [deg/s].")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import DivePilotBlock

        return DivePilotBlock(name, self.gamma_dive_deg, self.phi_dive_deg, self.t_push, self.rate_deg,
                              step_size=self.step_size)


@register
class F16InnerLoopConfig(BlockConfigBase):
    """Load-factor (PI) and roll-rate (P) inner loops of the JSBSim F-16: outputs elevator, aileron."""

    kind: Literal["f16_inner_loop"] = "f16_inner_loop"
    k_p: float = Field(0.08, description="Proportional gain of the load-factor loop [1/g].")
    k_i: float = Field(0.25, description="Integral gain of the load-factor loop [1/(g s)].")
    k_r: float = Field(1.0, description="Roll-rate gain [s/rad].")
    k_ff: float = Field(0.0, description="Roll-rate feedforward [s/rad] (0.318: the F-16 FLCS's stick scaling, so "
                                         "that the roll rate follows p_cmd).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine (the same numbers as the Python one): "
                                                               "true, false or 'auto'.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import F16InnerLoopBlock

        return F16InnerLoopBlock(name, self.k_p, self.k_i, self.k_r, self.k_ff, compiled=self.compiled,
                                 step_size=self.step_size)
