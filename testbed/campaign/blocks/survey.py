"""Block kinds of the Xiao-Cassandras-Belta survey's methods on any design model (sections 3.2-3.4).

* ``cbf_feasibility_filter``: a ``cbf_filter`` plus the survey's feasibility constraint (Sec. 3.2, eq. 10;
  :class:`testbed.barriers.FeasibilityCBF`) for some of its barriers;
* ``pacbf_filter``: the parameter-adaptive CBF (Sec. 3.3, :class:`testbed.predictive.pacbf.PACBF`) of one
  relative-degree-2 constraint on a named design model;
* ``event_cbf_filter``: the event-driven CBF for dynamics with an unknown term (Sec. 3.4,
  :mod:`testbed.filters.event_driven`), or its time-driven counterpart (``trigger = "periodic"``).

The design models are those of ``cbf_filter`` (``acc``, ``missile_sp``, ``linear``; see
:mod:`testbed.campaign.blocks.filters`).
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.campaign.blocks.filters import FMU_DOC, CBFFilterConfig, _signals_of, design_model, filter_fmu_block
from testbed.core.errors import ConfigurationError


class FeasibilitySpec(BaseModel):
    """The feasibility constraint ``b_F >= 0`` of one barrier (survey eq. 10), enforced by its own CBF."""

    model_config = ConfigDict(extra="forbid")

    barrier: str = Field(description="Name of a 'cbf' barrier of this filter.")
    corner: Literal["min", "max"] | list[float] = Field(
        "min", description="u_F of eq. 10: the filter's lower ('min') or upper ('max') input bounds, or values "
                           "(one per input): the input corner the barrier's row relies on (braking: 'min').")
    alpha: float | list[float] = Field(1.0, description="Class-K gain(s) of the CBF that enforces b_F >= 0 [1/s].")


@register
class CBFFeasibilityFilterConfig(CBFFilterConfig):
    """A cbf_filter with the survey's feasibility constraint (Sec. 3.2, eq. 10) added for some barriers."""

    kind: Literal["cbf_feasibility_filter"] = "cbf_feasibility_filter"  # type: ignore[assignment]
    feasibility: list[FeasibilitySpec] = Field(
        default_factory=list, description="Feasibility constraints; an empty list gives the plain cbf_filter "
                                          "(the comparison run of a sweep).")

    @model_validator(mode="after")
    def _feasible_names(self):
        names = {b.name: b for b in self.barriers}
        for f in self.feasibility:
            if f.barrier not in names:
                raise ValueError(f"feasibility names barrier {f.barrier!r}, which is not one of {sorted(names)}")
            if names[f.barrier].type != "cbf":
                raise ValueError(f"feasibility of barrier {f.barrier!r}: only 'cbf' barriers have one")
        return self

    def make_filter(self, name: str):
        from testbed.barriers import FeasibilityCBF, Linear
        from testbed.filters import SafetyFilter

        # the parent builds the barrier objects; a Python-only build is enough to read them back
        plain = CBFFilterConfig.make_filter(self.model_copy(update={"compiled": False}), name)
        d = plain.definition
        if not self.feasibility:
            return SafetyFilter(plain.model, d["barriers"], clf=d["clf"] or None, weight=d["weight"],
                                backend=d["backend"], policy=d["policy"], compiled=self.compiled,
                                u_min=d["u_min"], u_max=d["u_max"], name=name)
        by_name = {b.name: b for b in d["barriers"]}
        extra = []
        for f in self.feasibility:
            if isinstance(f.corner, list):
                corner = f.corner
            else:
                corner = list(plain.u_min if f.corner == "min" else plain.u_max)
            alpha = [Linear(a) for a in f.alpha] if isinstance(f.alpha, list) else Linear(f.alpha)
            extra.append(FeasibilityCBF(by_name[f.barrier], corner, alpha))
        return SafetyFilter(plain.model, list(d["barriers"]) + extra, clf=d["clf"] or None, weight=d["weight"],
                            backend=d["backend"], policy=d["policy"], compiled=self.compiled, u_min=d["u_min"],
                            u_max=d["u_max"], name=name)

    def filter_signals(self, name: str) -> dict:
        # the safety claim is on the barriers themselves; b_F is a device to keep the QP feasible
        return _signals_of(name, self.design(), [b.name for b in self.barriers])


@register
class PACBFFilterConfig(BlockConfigBase):
    """Parameter-adaptive CBF (survey Sec. 3.3) of a relative-degree-2 constraint on a named design model."""

    kind: Literal["pacbf_filter"] = "pacbf_filter"
    is_filter: ClassVar[bool] = True
    model: str = Field(description="Design model (as for cbf_filter).")
    model_options: dict = Field(default_factory=dict, description="Keyword arguments of the design model.")
    constants: dict[str, float] = Field(default_factory=dict, description="Named numbers usable in b.")
    b: str = Field(description="The constraint b(x) >= 0, relative degree 2, as an expression.")
    p1_star: float = Field(1.0, gt=0, description="Nominal and initial p1 [1/s].")
    p2_star: float = Field(1.0, gt=0, description="Nominal p2 [1/s].")
    k_p: float = Field(1.0, gt=0, description="Gain of the CBF nu1 + k_p p1 >= 0 [1/s].")
    clf_rate: float = Field(1.0, gt=0, description="Rate of the CLF (p1 - p1_star)^2 [1/s].")
    weight_u: float | list[float] = Field(1.0, description="Cost weight of (u - u_nom)^2, per input.")
    weight_nu: float = Field(1.0, gt=0, description="Cost weight of nu1^2.")
    weight_p2: float = Field(1.0, gt=0, description="Cost weight of (p2 - p2_star)^2.")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def _base(self):
        return design_model(self.model, self.model_options)

    def make(self, name: str):
        from testbed.barriers.expr import model_expression
        from testbed.predictive.pacbf import PACBF

        base = self._base()
        b = model_expression(base, self.b, self.constants, what=f"block {name!r}: b")
        return PACBF(base, b, p1_star=self.p1_star, p2_star=self.p2_star, k_p=self.k_p, clf_rate=self.clf_rate,
                     weight_u=self.weight_u, weight_nu=self.weight_nu, weight_p2=self.weight_p2,
                     compiled=self.compiled, name=name)

    def build(self, name: str, ctx: BuildContext):
        from testbed.predictive.blocks import AdaptiveFilterBlock

        if self.fmu is not False:
            # the FMU needs the block's C form only, not its in-process engine
            return filter_fmu_block(name, self.fmu, lambda: AdaptiveFilterBlock(
                name, self.model_copy(update={"compiled": False}).make(name), step_size=self.step_size), ctx,
                step_size=self.step_size)
        return AdaptiveFilterBlock(name, self.make(name), step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        base = self._base()
        return {"status": f"{name}.status", "u": [f"{name}.{u}" for u in base.input_names],
                "u_nom": [f"{name}.{u}_nom" for u in base.input_names], "h": f"{name}.h",
                "solve_time": f"{name}.solve_time", "policy": f"{name}.policy"}


@register
class EventCBFFilterConfig(BlockConfigBase):
    """Event-driven CBF for dynamics with an unknown term (survey Sec. 3.4), or its time-driven counterpart."""

    kind: Literal["event_cbf_filter"] = "event_cbf_filter"
    is_filter: ClassVar[bool] = True
    model: str = Field(description="Design model (the adaptive affine dynamics; as for cbf_filter).")
    model_options: dict = Field(default_factory=dict, description="Keyword arguments of the design model.")
    constants: dict[str, float] = Field(default_factory=dict, description="Named numbers usable in h.")
    h: str = Field(description="The constraint b(x) >= 0, relative degree 1, as an expression.")
    alpha: float = Field(1.0, gt=0, description="Linear class-K gain [1/s].")
    state_bounds: dict[str, float] = Field(description="Half-widths s_i of the state bound set by state name "
                                                       "(units of the state).")
    disturbance_bounds: dict[str, float] = Field(
        default_factory=dict, description="Half-widths eps_j of the unknown-term bound set, by the state whose "
                                          "derivative it acts on (units of that derivative).")
    trigger: Literal["event", "periodic"] = Field("event", description="Solve at events, or every 'period'.")
    period: float = Field(0.1, gt=0, description="Solve period of trigger = 'periodic' [s].")
    robust: bool | None = Field(None, description="Enclose the row over the bound sets (default: true for "
                                                  "events, false for periodic: the plain sampled-data CBF-QP).")
    weight: float | list[float] = Field(1.0, description="Cost weight H (diagonal).")
    u_min: list[float] | None = Field(None, description="Override the model's lower input bounds.")
    u_max: list[float] | None = Field(None, description="Override the model's upper input bounds.")
    compiled: bool | Literal["auto"] = Field("auto", description="Engine of the inner QP.")

    def make(self, name: str):
        from testbed.barriers.expr import model_expression
        from testbed.filters.event_driven import EventDrivenCBF

        model = design_model(self.model, self.model_options)
        h = model_expression(model, self.h, self.constants, what=f"block {name!r}: h")
        try:
            return EventDrivenCBF(model, h, self.alpha, state_bounds=self.state_bounds,
                                  disturbance_bounds=self.disturbance_bounds, weight=self.weight,
                                  u_min=self.u_min, u_max=self.u_max, trigger=self.trigger, period=self.period,
                                  robust=self.robust, compiled=self.compiled, name=name)
        except ConfigurationError as exc:
            raise ConfigurationError(f"block {name!r}: {exc}") from None

    def build(self, name: str, ctx: BuildContext):
        from testbed.filters.event_driven import EventDrivenCBFBlock

        return EventDrivenCBFBlock(name, self.make(name), step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        model = design_model(self.model, self.model_options)
        return {"status": f"{name}.status", "u": [f"{name}.{u}" for u in model.input_names],
                "u_nom": [f"{name}.{u}_nom" for u in model.input_names], "h": f"{name}.b.h",
                "solve_time": f"{name}.solve_time", "policy": f"{name}.policy"}


__all__ = ["CBFFeasibilityFilterConfig", "EventCBFFilterConfig", "FeasibilitySpec", "PACBFFilterConfig"]


def _register_cases() -> None:
    from testbed.campaign.blocks.base import config_from_init
    from testbed.examples.mobile_robot import GoToGoal

    config_from_init("go_to_goal", GoToGoal,
                     summary="PD of a point robot towards a goal: F = m (kp (goal - p) - kd v) per axis [N] (the "
                             "nominal of the survey's robot example, Fig. 1).")


_register_cases()


@register
class MergingTrafficConfig(BlockConfigBase):
    """The survey's traffic merging (Secs. 4-5): two lanes, FIFO coordinator, Poisson arrivals, one cav FMU per
    vehicle, under the OCBF controller, the unconstrained optimum or a plain CBF-QP."""

    kind: Literal["merging_traffic"] = "merging_traffic"
    is_filter: ClassVar[bool] = True
    controller: Literal["ocbf", "oc", "cbf_qp"] = Field(
        "ocbf", description="'ocbf' (optimal reference tracked by the CBF-CLF QP), 'oc' (the unconstrained optimum, "
                            "no safety), 'cbf_qp' (eq. 5: the same CBFs, cost u^2, CLF to v_max).")
    rate: float = Field(0.15, gt=0, description="Poisson arrival rate of each lane [1/s].")
    n_vehicles: int = Field(60, ge=1, description="Number of arrivals drawn (both lanes).")
    speed_range: tuple[float, float] = Field((15.0, 20.0), description="Initial speeds, uniform [m/s].")
    entry_gap: float = Field(20.0, ge=0, description="Distance the FIFO predecessor in the other lane must have "
                                                     "covered before a vehicle may enter [m].")
    noise: bool = Field(True, description="Uniform noise of eq. 33 with the bounds W1, W2.")
    parameters: dict[str, float] = Field(default_factory=dict, description="Overrides of the survey's parameters "
                                                                           "(testbed.examples.merging."
                                                                           "MergingParameters: L, phi, delta0, "
                                                                           "u_min, u_max, v_min, v_max, beta, c3, "
                                                                           "W1, W2, k1, k2, k3, p_clf).")
    compiled: bool | Literal["auto"] = Field("auto", description="Engine of the QP.")

    @classmethod
    def builtin_fmus_needed(cls) -> set[tuple[str, int, str]]:
        return {("cav", 2, "cs")}

    def build(self, name: str, ctx: BuildContext):
        from testbed.campaign.fmu_cache import builtin_fmu
        from testbed.examples.merging import MergingTraffic

        key = ("cav", 2, "cs")
        path = ctx.extras.get("builtin_fmus", {}).get(key) or str(builtin_fmu(*key))
        return MergingTraffic(name, path, controller=self.controller, rate=self.rate, n_vehicles=self.n_vehicles,
                              speed_range=self.speed_range, entry_gap=self.entry_gap, noise=self.noise,
                              seed=ctx.block_seed(name), parameters=self.parameters, compiled=self.compiled,
                              step_size=self.step_size)

    def filter_signals(self, name: str) -> dict | None:
        if self.controller == "oc":
            return None
        return {"status": f"{name}.status", "h": [f"{name}.rear_margin"], "solve_time": f"{name}.solve_time",
                "policy": f"{name}.policy"}
