"""Block kinds of the Breeden-Panagou comparisons (issue 17): the NMPC filter, the timing table, the satellites.

* ``intersection_nmpc``: NMPC safety filter of the intersection with the PCBF's horizon
  (:mod:`testbed.predictive.nmpc`), a filter kind like ``intersection_pcbf`` and ``intersection_ecbf``;
* ``intersection_timing``: times ECBF, PCBF and NMPC on the same states in the run
  (:class:`testbed.predictive.comparison.FilterTimingBlock`);
* satellites (:mod:`testbed.predictive.satellites`): ``satellite_pcbf``, ``satellite_ecbf`` (filters),
  ``closest_approach`` (the continuous minimum distance between samples).
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.campaign.blocks.predictive import _GEOMETRY_DOC, _VCMD_DOC

_CAR_UNITS = (["m", "m", "m/s", "m/s"], ["m/s2", "m/s2"])


@register
class IntersectionNMPCConfig(BlockConfigBase):
    """NMPC safety filter of the intersection (IPOPT, multiple shooting) with the PCBF's horizon."""

    kind: Literal["intersection_nmpc"] = "intersection_nmpc"
    is_filter: ClassVar[bool] = True
    horizon: float = Field(10.0, gt=0, description="Prediction horizon T [s] (the PCBF's).")
    dt_pred: float = Field(0.1, gt=0, description="Node spacing [s]; N = T / dt_pred intervals.")
    max_iter: int = Field(100, ge=1, description="IPOPT iteration limit per solve.")
    geometry: Literal["straight", "left_turn"] = Field("straight", description=_GEOMETRY_DOC)
    v_cmd: tuple[float, float] | None = Field(None, description=_VCMD_DOC)
    rho: float = Field(5.0, gt=0, description="Safety distance [m].")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.comparison import NMPCFilterBlock
        from testbed.predictive.intersection import geometry, nmpc_filter

        geo = geometry(self.geometry)
        f = nmpc_filter(horizon=self.horizon, dt=self.dt_pred, v_cmd=geo.v_cmd if self.v_cmd is None else self.v_cmd,
                        geo=geo, rho=self.rho, max_iter=self.max_iter, name=name)
        return NMPCFilterBlock(name, f, state_units=_CAR_UNITS[0], input_units=_CAR_UNITS[1], h_unit="m",
                               step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return {"status": f"{name}.status", "u": [f"{name}.a1", f"{name}.a2"],
                "u_nom": [f"{name}.a1_nom", f"{name}.a2_nom"], "h": f"{name}.h", "solve_time": f"{name}.solve_time"}


@register
class IntersectionTimingConfig(BlockConfigBase):
    """Times the ECBF, PCBF and NMPC of the intersection on the same states in the run (none is applied)."""

    kind: Literal["intersection_timing"] = "intersection_timing"
    geometry: Literal["straight", "left_turn"] = Field("straight", description=_GEOMETRY_DOC)
    v_cmd: tuple[float, float] | None = Field(None, description=_VCMD_DOC)
    rho: float = Field(5.0, gt=0, description="Safety distance [m].")
    every: int = Field(1, ge=1, description="Time the three filters at every every-th step.")
    horizon: float = Field(10.0, gt=0, description="Horizon of the PCBF and the NMPC [s].")
    pcbf_gamma: float = Field(0.5, gt=0, description="PCBF gain of m(lambda) (as intersection_pcbf).")
    pcbf_dt: float = Field(0.05, gt=0, description="PCBF RK4 step [s].")
    pcbf_subsamples: int = Field(2, ge=1, description="PCBF samples per step.")
    nmpc_dt: float = Field(0.1, gt=0, description="NMPC node spacing [s].")
    ecbf_poles: tuple[float, float] = Field((1.0, 2.0), description="ECBF poles [1/s].")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.comparison import FilterTimingBlock
        from testbed.predictive.intersection import (
            INPUT_NAMES,
            STATE_NAMES,
            ecbf_filter,
            geometry,
            nmpc_filter,
            pcbf_filter,
        )

        geo = geometry(self.geometry)
        v = geo.v_cmd if self.v_cmd is None else self.v_cmd
        ecbf = ecbf_filter(poles=self.ecbf_poles, compiled=True, name=f"{name}_ecbf", geo=geo, rho=self.rho)
        pcbf = pcbf_filter(gamma=self.pcbf_gamma, horizon=self.horizon, dt=self.pcbf_dt,
                           subsamples=self.pcbf_subsamples, v_cmd=v, compiled=True, name=f"{name}_pcbf", geo=geo,
                           rho=self.rho)
        nmpc = nmpc_filter(horizon=self.horizon, dt=self.nmpc_dt, v_cmd=v, geo=geo, rho=self.rho,
                           name=f"{name}_nmpc")
        return FilterTimingBlock(name, ecbf, pcbf, nmpc, state_names=STATE_NAMES, input_names=INPUT_NAMES,
                                 state_units=_CAR_UNITS[0], input_units=_CAR_UNITS[1], every=self.every,
                                 step_size=self.step_size)




# ---------------------------------------------------------------------------------------------
# two satellites in intersecting orbits (testbed.predictive.satellites)
# ---------------------------------------------------------------------------------------------
def _sat_units():
    from testbed.predictive.satellites import STATE_UNITS

    return list(STATE_UNITS), ["m/s2"] * 6


@register
class SatellitePCBFConfig(BlockConfigBase):
    """Predictive CBF of two satellites on the continuous closest approach of the coasting prediction."""

    kind: Literal["satellite_pcbf"] = "satellite_pcbf"
    is_filter: ClassVar[bool] = True
    rho: float = Field(1000.0, gt=0, description="Keep-out radius [m] (seed: 1 km).")
    gamma: float = Field(6e-4, gt=0, description="Gain of m(lambda) = gamma lambda^2 [m/s^2]; gamma horizon^2 > rho.")
    alpha: float = Field(20.0, gt=0, description="Class-K gain [1/s]; above v_rel / (gamma horizon^2).")
    horizon: float = Field(1400.0, gt=0, description="Prediction horizon T [s] (9800 x 0.143 s in the seed).")
    dt_pred: float = Field(10.0, gt=0, description="RK4 step of the prediction [s].")
    compiled: bool | Literal["auto"] = Field("auto", description="Generate the rollout to C: true, false or 'auto'.")
    bypass: bool = Field(False, description="Pass the nominal command (coasting) through; H still evaluated.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import PredictiveFilterBlock
        from testbed.predictive.satellites import satellite_pcbf

        eng = satellite_pcbf(rho=self.rho, gamma=self.gamma, alpha=self.alpha, horizon=self.horizon, dt=self.dt_pred,
                             compiled=self.compiled, name=name)
        su, iu = _sat_units()
        return PredictiveFilterBlock(name, eng, state_units=su, input_units=iu, h_unit="m", step_size=self.step_size,
                                     bypass=self.bypass)

    def filter_signals(self, name: str) -> dict:
        from testbed.campaign.blocks.predictive import _stats
        from testbed.predictive.satellites import INPUT_NAMES

        return _stats(name, INPUT_NAMES, "h")


@register
class SatelliteECBFConfig(BlockConfigBase):
    """Exponential CBF of the satellites' separation (relative degree 2): the CBF that reacts late."""

    kind: Literal["satellite_ecbf"] = "satellite_ecbf"
    is_filter: ClassVar[bool] = True
    rho: float = Field(1000.0, gt=0, description="Keep-out radius [m].")
    poles: tuple[float, float] = Field((0.5, 1.0), description="Poles p_i > 0 [1/s].")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    bypass: bool = Field(False, description="Pass the nominal command through (barrier still evaluated).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.filters import SafetyFilterBlock
        from testbed.predictive.satellites import satellite_ecbf

        f = satellite_ecbf(poles=self.poles, rho=self.rho, compiled=self.compiled, name=name)
        return SafetyFilterBlock(name, filter=f, step_size=self.step_size, bypass=self.bypass)

    def filter_signals(self, name: str) -> dict:
        from testbed.campaign.blocks.predictive import _stats
        from testbed.predictive.satellites import INPUT_NAMES

        return _stats(name, INPUT_NAMES, "sep.h")


@register
class ClosestApproachConfig(BlockConfigBase):
    """Continuous closest approach, time inside the keep-out ball, delta-v and the samples a sampled prediction
    needs (inputs: the 12 satellite states and 6 thrust accelerations)."""

    kind: Literal["closest_approach"] = "closest_approach"
    rho: float = Field(1000.0, gt=0, description="Keep-out radius [m].")
    horizon: float = Field(1400.0, gt=0, description="Horizon the samples are counted for [s] (the PCBF's).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.satellites import ClosestApproachMonitor

        return ClosestApproachMonitor(name, self.rho, self.horizon, step_size=self.step_size)


__all__ = ["ClosestApproachConfig", "IntersectionNMPCConfig", "IntersectionTimingConfig", "SatelliteECBFConfig",
           "SatellitePCBFConfig"]
