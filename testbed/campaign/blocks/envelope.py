"""Envelope-protection kind: the HOCBF envelope filter of :mod:`testbed.envelope.nonlinear` on a JSBSim aircraft.

A design named in ``[envelope.*]`` of the aircraft's ``design_models.toml`` is
the nonlinear design valid across the envelope; a design named in ``[pitch.*]``
is the older linear short-period design of one trim point
(:mod:`testbed.envelope.protection`), kept for comparison.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.campaign.blocks.filters import FMU_DOC, filter_fmu_block


@register
class EnvelopeProtectionConfig(BlockConfigBase):
    """Envelope protection (alpha, load-factor, airspeed, altitude, pitch, bank HOCBF limits) of a JSBSim aircraft.

    Pitch axis (the ``[envelope.*]`` designs): inputs ``alpha``, ``q``, ``V``, ``theta``, ``h`` and the measured
    parameters ``mach``, ``elevator``, ``pitch_trim``, ``q_meas``, ``phi``, ``p``, ``r``, ``thrust_x``,
    ``thrust_z``, ``thrust_m``, ``weight``, ``rho``, ``vc_kts``, ``ve_kts`` (connect the JSBSim properties of
    ``testbed.envelope.model.PITCH_STATES`` / ``PITCH_PARAMS``), and ``elevator_nom``; output ``elevator``.
    Roll axis (``axis = "roll"``): inputs ``phi``, ``p`` and ``alpha``, ``q``, ``r``, ``theta``, ``V``, ``rho``,
    ``mach``, ``elevator``, ``thrust_z``, ``weight``, ``aileron_nom``; output ``aileron``; limits ``bank_max``
    and, through the aileron's direct lift, ``nz_max`` / ``nz_min``.  Plus the filter signals (status, each limit's h
    margin, relaxed, solve_time).  The older ``[pitch.*]`` designs take ``alpha``, ``q``, ``qbar`` (or ``V``,
    ``theta`` with ``speed_state``).
    """

    kind: Literal["envelope_protection"] = "envelope_protection"
    is_filter: ClassVar[bool] = True
    aircraft: str = Field(description="Aircraft: a folder of aircraft/ (under aircraft_path) or a JSBSim model.")
    design: str = Field(description="Design in the aircraft's design_models.toml: an [envelope.*] design "
                                    "(nonlinear, valid across the envelope) or a [pitch.*] one (linear, one trim).")
    limits: list[str] | dict[str, float] = Field(
        ["alpha_max", "nz_max"], description="Limit names of aircraft.toml, or name -> value to override: "
                                             "alpha_max/min [deg], nz_max/min [g], airspeed_max/min [kt CAS], "
                                             "altitude_min/max [ft], pitch_max/min [deg], bank_max [deg, roll axis].")
    axis: Literal["pitch", "roll"] = Field("pitch", description="The command the filter sits on ([envelope.*] "
                                                                "designs): pitch (elevator) or roll (aileron).")
    gains: dict[str, list[float]] | None = Field(
        None, description="Class-K gains [1/s] per quantity (alpha, nz, airspeed, altitude, pitch, bank), one per "
                          "HOCBF level or one for all; defaults in testbed.envelope.nonlinear.GAINS.")
    margins: Literal["measured", "none"] = Field("measured", description="Robustness margins from the design's "
                                                                         "measured model errors, or none.")
    margin_quantile: float = Field(0.9, gt=0, le=1, description="Quantile of the measured model error used as margin.")
    gain_scale: float | Literal["auto"] = Field("auto", description="Factor on the default class-K gains; 'auto': "
                                                "the design's pitch bandwidth over the F-16's, at most 1.")
    margin_scale: float = Field(1.0, ge=0, description="Factor on every margin.")
    aircraft_path: str | None = Field(None, description="Root folder holding aircraft/<aircraft>/ (relative to the "
                                                        "campaign file); default the project's.")
    design_path: str | None = Field(None, description="The design file (or its folder), when it is not in the "
                                                      "aircraft's folder (relative to the campaign file).")
    gamma_alpha: tuple[float, float] = Field((3.0, 3.0), description="[pitch.*] designs: HOCBF gains of alpha [1/s].")
    gamma_nz: float = Field(3.0, gt=0, description="[pitch.*] designs: HOCBF gain of the load factor [1/s].")
    neglect_direct_lift: bool = Field(True, description="[pitch.*] designs: drop the elevator's direct lift.")
    speed_state: bool = Field(False, description="[pitch.*] designs: speed and attitude states (inputs V, theta).")
    bypass: bool = Field(False, description="Pass the nominal command through (barriers still computed and "
                                            "recorded): the unprotected reference run.")
    compiled: bool | Literal["auto"] = Field("auto", description="Use the generated C fast path (auto: when a C "
                                                                 "compiler works; the fallback is reported).")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def _paths(self, ctx: BuildContext | None):
        ap = str(ctx.resolve(self.aircraft_path)) if (ctx is not None and self.aircraft_path) else self.aircraft_path
        dp = str(ctx.resolve(self.design_path)) if (ctx is not None and self.design_path) else self.design_path
        return ap, dp

    def _is_linear(self, ap, dp) -> bool:
        from testbed.envelope.design import design_names

        names = design_names(self.aircraft, ap, dp)
        return self.design in names["pitch"] and self.design not in names["envelope"]

    def _protection(self, name: str, bypass: bool, ctx: BuildContext | None = None):
        ap, dp = self._paths(ctx)
        if self._is_linear(ap, dp):
            from testbed.envelope.protection import LinearEnvelopeProtection

            return LinearEnvelopeProtection(name, self.aircraft, self.design, self.limits,
                                            gamma_alpha=self.gamma_alpha, gamma_nz=self.gamma_nz,
                                            neglect_direct_lift=self.neglect_direct_lift,
                                            speed_state=self.speed_state, aircraft_path=ap, bypass=bypass,
                                            compiled=self.compiled, step_size=self.step_size)
        from testbed.envelope.nonlinear import EnvelopeProtection

        return EnvelopeProtection(name, self.aircraft, self.design, self.limits, axis=self.axis, gains=self.gains,
                                  margins=self.margins, margin_quantile=self.margin_quantile,
                                  margin_scale=self.margin_scale, gain_scale=self.gain_scale,
                                  aircraft_path=ap, design_path=dp, bypass=bypass, compiled=self.compiled,
                                  step_size=self.step_size)

    def build(self, name: str, ctx: BuildContext):
        if self.fmu is False:
            return self._protection(name, self.bypass, ctx)
        return filter_fmu_block(name, self.fmu, lambda: self._protection(name, False, ctx).filter, ctx,
                                step_size=self.step_size, bypass=self.bypass)

    def explicit_inputs(self) -> set[str]:
        # an FCS design's ``stick`` input is fed inside the block (its own previous command)
        return super().explicit_inputs() | {"stick"}

    def limit_names(self) -> list[str]:
        out = []
        for n in self.limits:
            out += [f"{n}_pos", f"{n}_neg"] if n == "bank_max" else [n]
        return out

    def filter_signals(self, name: str) -> dict | None:
        if self.bypass:
            return None
        u = "aileron" if self.axis == "roll" else "elevator"
        return {"status": f"{name}.status", "u_nom": f"{name}.{u}_nom", "u": f"{name}.{u}",
                "h": [f"{name}.{n}.h" for n in self.limit_names()], "solve_time": f"{name}.solve_time",
                "policy": f"{name}.policy", "clip": f"{name}.clip"}
