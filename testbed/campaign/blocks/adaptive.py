"""Safe adaptive control kinds: the MRAC controller and the reference-level safety filter.

``kind = "mrac"`` builds :class:`testbed.adaptive.mrac.MRACBlock` from a
design table (plant class with its uncertainty, reference model, gains);
``kind = "reference_filter"`` builds one of the six filter forms of
:mod:`testbed.adaptive.reference_filters` on the *same* design: it names the
MRAC block (``mrac = "ctrl"``), which must come before it in ``[blocks]``.
Sweeping ``"filter.form"`` over the forms gives one run per form, and the
form's name is the value of that column in summary.csv.

Both kinds run on their C form by default (``compiled = "auto"``: the same
arithmetic as the Python blocks, the robust form's SOCP with the project's
interior-point solver instead of clarabel; ``compiled = false`` runs the Python
reference), and both take ``fmu = true`` to run as their exported FMU (the
estimates, the reference model and the EBSB rate are FMU states).
``testbed export-filter FILE --block filter --controller ctrl`` writes the two
as one FMU.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field, PrivateAttr

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.campaign.blocks.filters import FMU_DOC, filter_fmu_block
from testbed.campaign.strict import StrictConfig
from testbed.core.errors import ConfigurationError

_DESIGNS = "adaptive_designs"


class _Strict(StrictConfig):
    pass


@register
class MRACConfig(BlockConfigBase):
    """Direct model-reference adaptive controller (reference model, projection-based adaptive laws)."""

    kind: Literal["mrac"] = "mrac"
    plant: dict[str, Any] = Field(description="Plant class and its uncertainty: {class = 'point_mass' | 'missile' | "
                                              "'jsbsim_pitch' | 'linear', ...keyword arguments} "
                                              "(testbed.adaptive.design.PLANT_CLASSES), e.g. {class = 'missile', "
                                              "lam_range = [0.4, 1.1]}.")
    tracked: list[str] = Field(description="States the references command (one per input), e.g. ['alpha'].")
    method: Literal["lqr", "poles"] = Field("lqr", description="Reference model from LQR or pole placement "
                                                                "(python-control) on the nominal plant.")
    lqr_Q: list[list[float]] | None = Field(None, description="LQR state weight (default identity).")
    lqr_R: list[list[float]] | None = Field(None, description="LQR input weight (default identity).")
    poles: list[list[float]] | None = Field(None, description="Reference-model poles as [re, im] pairs [1/s] "
                                                              "(method = 'poles').")
    lyap_Q: list[list[float]] | None = Field(None, description="Q of A_m' P + P A_m = -Q (default identity).")
    gamma_x: float | list[float] = Field(1.0, description="Adaptation gains of theta_x (scalar or one per state).")
    gamma_r: float | list[float] = Field(1.0, description="Adaptation gains of theta_r (scalar or one per reference).")
    gamma_f: float | list[float] = Field(1.0, description="Adaptation gains of theta_f (regressor), if any.")
    bound_margin: float = Field(0.2, ge=0, description="Relative widening of the projection box beyond the hull "
                                                       "of the ideal gains over the uncertainty box.")
    projection: Literal["box", "none"] = Field("box", description="Projection of the estimates onto the box.")
    xm0: Literal["plant", "trim"] | list[float] = Field(
        "plant", description="Initial reference-model state: the plant's at the start, the trim point, or values.")
    record_estimates: bool = Field(False, description="Also output every estimate theta_x.*, theta_f.*.")
    adapt: bool = Field(True, description="Run the adaptive laws (false: fixed nominal gains, a baseline).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine (the C form an exported FMU contains): "
                                                                 "true, false or 'auto'.")
    fmu: bool | str = Field(False, description="Run the controller as an FMU with the same ports (true: this "
                                               "block's own C form, exported once and cached; a path: an FMU "
                                               "written by testbed export-filter --block).")

    _design: Any = PrivateAttr(default=None)

    def design(self):
        """The :class:`~testbed.adaptive.design.MRACDesign` of this config (built once)."""
        if self._design is None:
            from testbed.adaptive.design import build_design

            spec = {"plant": dict(self.plant), "tracked": list(self.tracked), "method": self.method,
                    "lqr_Q": self.lqr_Q, "lqr_R": self.lqr_R, "lyap_Q": self.lyap_Q, "gamma_x": self.gamma_x,
                    "gamma_r": self.gamma_r, "gamma_f": self.gamma_f, "bound_margin": self.bound_margin,
                    "projection": self.projection}
            if self.poles is not None:
                spec["poles"] = [tuple(p) if len(p) == 2 else (p[0], 0.0) for p in self.poles]
            self._design = build_design(spec)
        return self._design

    def build(self, name: str, ctx: BuildContext):
        from testbed.adaptive.mrac import MRACBlock

        try:
            design = self.design()
        except ConfigurationError as exc:
            raise ConfigurationError(f"block {name!r} (mrac): {exc}") from None
        ctx.extras.setdefault(_DESIGNS, {})[name] = design
        if self.fmu is not False:
            return filter_fmu_block(name, self.fmu, lambda: MRACBlock(
                name, design, xm0=self.xm0, record_estimates=self.record_estimates, adapt=self.adapt), ctx,
                step_size=self.step_size)
        return MRACBlock(name, design, xm0=self.xm0, record_estimates=self.record_estimates, adapt=self.adapt,
                         step_size=self.step_size, compiled=self.compiled)


class BufferParams(_Strict):
    """Parameters of form 'buffer'."""

    delta: float = Field(ge=0, description="Static buffer Delta (unit of H per second).")


class EBRParams(_Strict):
    """Parameters of form 'ebr': gamma(e_h) = gamma0 exp(-eps e_h) + gamma_min."""

    gamma0: float = Field(gt=0, description="gamma_0 [1/s].")
    eps: float = Field(ge=0, description="eps [1/unit of h].")
    gamma_min: float = Field(gt=0, description="gamma_min [1/s].")


class EBSBParams(_Strict):
    """Parameters of form 'ebsb': ``Delta_ebsb = kappa (gamma |e| + d|e|/dt) + delta`` (see EBSBFilter)."""

    kappa: float | None = Field(None, gt=0, description="Bound of |grad H| (default the barrier's L1): "
                                                        "requirement h(x_m) >= kappa |e_x| of the seed.")
    delta: float = Field(0.0, ge=0, description="The buffer's limit as the tracking error vanishes (unit of H per "
                                                "second).")
    rate_tau: float = Field(0.0, ge=0, description="Time constant of a low-pass on d|e|/dt [s]; 0 is the exact "
                                                   "form (see EBSBFilter for what a lag costs).")


class EBSFParams(_Strict):
    """Parameters of form 'ebsf'."""

    w0: float = Field(0.05, gt=0, description="Minimum interpolation window (unit of H).")
    kappa_w: float | None = Field(None, ge=0, description="Window growth per unit of |e_x| (default the barrier's "
                                                          "L1).")


class SOCPParams(_Strict):
    """Parameters of form 'socp' (defaults from the design and the barrier)."""

    L1: float | None = Field(None, ge=0, description="|H(x_p) - H(x_m)| <= L1 |e|.")
    L2: float | None = Field(None, ge=0, description="|H(x_p)' - H(x_m)'| <= L2 |e'| (state-only parts).")
    M: float | None = Field(None, ge=0, description="|grad H(x_p) - grad H(x_m)| <= M |e|.")
    rho_w: float = Field(1e-3, ge=0, lt=1, description="Weight of eta (|r|) in the cost.")
    slack_weight: float = Field(1e4, gt=0, description="Weight of the feasibility slack.")
    theta_bounds: dict[str, float] | None = Field(None, description="Estimation-error norm bounds {x, r, f} "
                                                                    "(default from the projection boxes).")
    structured: bool = Field(False, description="Structured error bounds from the MRAC's present estimates "
                                                "(needs the u_fb and theta_r connections).")


@register
class ReferenceFilterConfig(BlockConfigBase):
    """Reference-level safety filter between the command r* and the MRAC (six forms, see the form tables)."""

    kind: Literal["reference_filter"] = "reference_filter"
    is_filter: ClassVar[bool] = True
    mrac: str = Field(description="Name of the mrac block whose design (reference model, uncertainty) the filter "
                                  "uses; it must come before this block in [blocks].")
    form: Literal["standard", "buffer", "ebr", "ebsb", "ebsf", "socp"] = Field(
        description="Filter form: standard QP, static buffer, error-based relaxation, error-based safety buffer, "
                    "error-based safety filter, robust SOCP.")
    barrier: dict[str, Any] = Field(description="Barrier: {type = 'upper_limit' | 'lower_limit' | 'affine' | "
                                                "'pillar', ...} (see testbed.adaptive.reference_barriers), e.g."
                                                " {type = 'upper_limit', state = 'alpha', limit = 0.1745, "
                                                "relative_degree = 2, gamma1 = 4.0, decouple = 'q'}.")
    gamma: float = Field(1.0, gt=0, description="Class-K gain of the last chain level [1/s].")
    r_bounds: list[float] | list[list[float]] | None = Field(
        None, description="Admissible references R: [lo, hi] for one reference, [[lo, hi], ...] per reference.")
    buffer: BufferParams | None = Field(None, description="Form 'buffer' (used only by that form; each form reads "
                                                          "its own table): {delta} static buffer Delta.")
    ebr: EBRParams | None = Field(None, description="Form 'ebr': {gamma0, eps, gamma_min} of gamma(e_h) = gamma0 "
                                                    "exp(-eps e_h) + gamma_min.")
    ebsb: EBSBParams = Field(default_factory=EBSBParams, description="Form 'ebsb': {kappa, delta = 0, rate_tau = 0} "
                                                                     "(kappa defaults from the barrier).")
    ebsf: EBSFParams = Field(default_factory=EBSFParams, description="Form 'ebsf': {w0 = 0.05, kappa_w} of the "
                                                                     "interpolation window w = w0 + kappa_w |e_x|.")
    socp: SOCPParams = Field(default_factory=SOCPParams, description="Form 'socp': {L1, L2, M, rho_w = 1e-3, "
                                                                     "slack_weight = 1e4, theta_bounds, structured = "
                                                                     "false} (Lipschitz constants default from the "
                                                                     "barrier, bounds from the design).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine (the C form an exported FMU contains; "
                                                                 "the robust form with the project's interior-point "
                                                                 "SOCP solver): true, false (Python, clarabel) or "
                                                                 "'auto'.")
    fmu: bool | str = Field(False, description=FMU_DOC)

    _ports: Any = PrivateAttr(default=None)

    def build(self, name: str, ctx: BuildContext):
        from testbed.adaptive.reference_barriers import barrier_from_spec
        from testbed.adaptive.reference_filters import make_reference_filter

        design = ctx.extras.get(_DESIGNS, {}).get(self.mrac)
        if design is None:
            raise ConfigurationError(f"block {name!r} (reference_filter): mrac = {self.mrac!r} must name a block of "
                                     "kind 'mrac' defined before it in [blocks]")
        params = getattr(self, self.form, None) if self.form != "standard" else None
        if self.form in ("buffer", "ebr") and params is None:
            raise ConfigurationError(f"block {name!r} (reference_filter): form {self.form!r} needs its table "
                                     f"[blocks.{name}.{self.form}]")
        kw = params.model_dump() if params is not None else {}
        try:
            barrier = barrier_from_spec(design, dict(self.barrier))
            blk = make_reference_filter(name, self.form, design, barrier, gamma=self.gamma, r_bounds=self.r_bounds,
                                        step_size=self.step_size, compiled=self.compiled if self.fmu is False
                                        else False, **kw)
        except ConfigurationError as exc:
            raise ConfigurationError(f"block {name!r} (reference_filter): {exc}") from None
        p = design.p
        u = ["u"] if p == 1 else [f"u.{r}" for r in design.reference_names]
        self._ports = ([f"{name}.{c}" for c in u], [f"{name}.{c.replace('u', 'u_nom', 1)}" for c in u])
        if self.fmu is not False:
            return filter_fmu_block(name, self.fmu, lambda: blk, ctx, step_size=self.step_size)
        return blk

    def filter_signals(self, name: str) -> dict | None:
        u, u_nom = self._ports if self._ports is not None else ([f"{name}.u"], [f"{name}.u_nom"])
        return {"status": f"{name}.status", "u": u, "u_nom": u_nom, "h": f"{name}.h",
                "solve_time": f"{name}.solve_time"}
