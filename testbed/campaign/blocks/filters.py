"""Safety-filter kinds of the campaign file, with the plants and controllers of their benchmark cases.

Filter kinds (listed under "safety filters" by ``testbed list``):

* ``cbf_filter``: a generic CBF / HOCBF / CLF-CBF quadratic-program filter
  (:class:`testbed.filters.SafetyFilterBlock`) on a named design model,
  with barriers written as expressions, e.g.
  ``h = "z - Th * v - (v0 - v)**2 / (2 * cd * g)"``
  (grammar: :mod:`testbed.barriers.expr`); ``measured = {x_max = 3.0}``
  adds a measured quantity (a time-varying limit) as an input port that the
  expressions can use; like the design model's own measured parameters it is
  constant for the Lie derivatives, so a limit moving at rate ``c`` costs a
  lag of about ``c (1/gamma_1 + 1/gamma_2)`` for a linear HOCBF chain;
* ``missile_alpha_hocbf``: the angle-of-attack HOCBF of the missile case
  (:func:`testbed.examples.missile.alpha_filter`), with the two class-K
  gains as plain fields so that a sweep can vary them.

Case blocks: ``acc_plant``, ``acc_nominal`` (:mod:`testbed.examples.acc`),
``missile_controller`` (:class:`testbed.examples.missile.AttitudeController`), ``fin_rate_observer``
and ``missile_ideal`` (:class:`~testbed.examples.missile.FinRateObserver`,
:class:`~testbed.examples.missile.IdealAlphaLoop`)
and ``extremum`` (:class:`testbed.filters.monitor.ExtremumMonitor`, running
extremes and their times, for two-sided criteria on published figures).

Every filter kind (these, ``envelope_protection``, the predictive and adaptive kinds, the reference filter
and the MRAC controller) takes ``fmu = true`` to run the block's own C form as an
exported FMU (:func:`testbed.export.cached_fmu`, same ports; a sweep over
``"<block>.fmu" = [false, true]`` compares the two engines run by run), or
``fmu = "path.fmu"`` to use an FMU written by ``testbed export-filter``.

Each filter kind's :meth:`filter_signals` names the recorded columns that
:func:`testbed.metrics.filter_stats.filter_stats` needs (status, nominal and
filtered command, every barrier's ``h``, solve time), so summary.csv gets
the filter statistics of every run.

Design models a ``cbf_filter`` can name (:data:`DESIGN_MODELS`; add more
with :func:`register_design_model`):

* ``"acc"``: :func:`testbed.examples.acc.acc_model` (options ``with_position``,
  ``bounds``, ``v0``);
* ``"missile_sp"``: :func:`testbed.examples.missile.missile_design_model`
  (options ``V``, ``altitude``, ``fin_lift``, ``delta_max_deg``);
* ``"linear"``: ``x' = A x + B u + c`` (options ``A``, ``B``, ``c`` (the drift at a point that is not a
  trim), ``state_names``, ``input_names``, ``u_min``, ``u_max``, ``state_units``, ``input_units``);
* ``"expr"``: a control-affine model written in the campaign file, ``x' = f(x, p) + g(x, p) u`` (options
  ``states``, ``inputs``, ``parameters`` = {name = value}, ``f`` = one expression per state, ``g`` = one row
  of expressions per state, ``u_min``, ``u_max``, units), in the barrier grammar (:mod:`testbed.barriers.expr`);
* ``"point_mass"``, ``"uam"``, ``"missile"``: the project's plants (:mod:`testbed.models`, the same casadi
  equations as their FMUs), their parameters tunable (``parameters = {m = 2.0}``), their actuator bounds
  as input bounds.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar, Literal

from pydantic import Field, PrivateAttr, ValidationInfo, model_validator

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, config_from_init, register
from testbed.campaign.strict import StrictConfig
from testbed.core.errors import ConfigurationError

# ---------------------------------------------------------------------------------------------
# design models
# ---------------------------------------------------------------------------------------------


def _acc(**kw):
    from testbed.examples.acc import acc_model

    return acc_model(**kw)


def _missile(**kw):
    from testbed.examples.missile import missile_design_model

    return missile_design_model(**kw)


def _linear(*, A, B, state_names, input_names, c=None, u_min=None, u_max=None, state_units=None,
            input_units=None):
    from testbed.barriers import DesignModel

    return DesignModel.linear(A, B, state_names=state_names, input_names=input_names, c=c, u_min=u_min,
                              u_max=u_max, state_units=state_units, input_units=input_units, name="linear")


def _expr(*, states, inputs, f, g, parameters=None, u_min=None, u_max=None, state_units=None, input_units=None,
          sample_box=None):
    """``x' = f(x, p) + g(x, p) u`` written as expressions of the barrier grammar (:mod:`testbed.barriers.expr`).

    ``states``, ``inputs``: names; ``parameters``: name -> value (tunable constants of the model); ``f``: one
    expression per state; ``g``: one row per state, one expression per input.
    """
    import casadi as ca

    from testbed.barriers import DesignModel
    from testbed.barriers.expr import parse_expression

    states, inputs = list(states), list(inputs)
    params = dict(parameters or {})
    if len(f) != len(states):
        raise ConfigurationError(f"design model 'expr': f has {len(f)} expressions for {len(states)} states")
    if len(g) != len(states) or any(len(row) != len(inputs) for row in g):
        raise ConfigurationError(f"design model 'expr': g must have {len(states)} rows of {len(inputs)} expressions")
    clash = sorted(set(states) & set(params))
    if clash:
        raise ConfigurationError(f"design model 'expr': {clash} are both states and parameters")
    x = [ca.SX.sym(n) for n in states]
    p = [ca.SX.sym(n) for n in params]
    sym = dict(zip(states, x)) | dict(zip(params, p))
    fe = [parse_expression(str(e), sym, what=f"design model 'expr': f[{states[i]}]") for i, e in enumerate(f)]
    ge = [[parse_expression(str(e), sym, what=f"design model 'expr': g[{states[i]}][{inputs[j]}]")
           for j, e in enumerate(row)] for i, row in enumerate(g)]
    G = ca.vertcat(*[ca.horzcat(*row) for row in ge])
    return DesignModel(ca.vertcat(*x), ca.vertcat(*fe), G, state_names=states, input_names=inputs, u_min=u_min,
                       u_max=u_max, p=ca.vertcat(*p) if p else None, param_names=list(params) or None,
                       param_values=list(params.values()) or None, tunable=list(params),
                       state_units=state_units, input_units=input_units,
                       sample_box=sample_box, name="expr")


def _plant(model_name: str):
    """A project plant (:mod:`testbed.models`) as a design model: its own f split into f + g u, its parameters
    tunable (their defaults, or ``parameters = {...}``), its actuator bounds as input bounds."""

    def factory(*, parameters=None, u_min=None, u_max=None):
        from testbed.barriers import DesignModel
        from testbed.models import get_model

        pm = get_model(model_name)
        pv = pm.parameter_vector(parameters or {})
        lo, hi = pm.input_bounds(pv)
        return DesignModel.from_dynamics(pm.x, pm.u, pm.f, p=pm.p, param_names=list(pm.parameter_names),
                                         param_values=list(pv), tunable=list(pm.parameter_names),
                                         state_names=list(pm.state_names), input_names=list(pm.input_names),
                                         state_units=[v.unit for v in pm.states],
                                         input_units=[v.unit for v in pm.inputs],
                                         u_min=lo if u_min is None else u_min, u_max=hi if u_max is None else u_max,
                                         name=model_name)
    return factory


#: design models by name: factory(**model_options) -> DesignModel
DESIGN_MODELS: dict[str, Callable] = {"acc": _acc, "missile_sp": _missile, "linear": _linear, "expr": _expr,
                                      "point_mass": _plant("point_mass"), "uam": _plant("uam"),
                                      "missile": _plant("missile")}

_MODEL_CACHE: dict[str, object] = {}


def register_design_model(name: str, factory: Callable) -> None:
    """Make ``factory(**options) -> DesignModel`` available as ``model = "<name>"`` of a ``cbf_filter``."""
    if name in DESIGN_MODELS:
        raise ValueError(f"design model {name!r} registered twice")
    DESIGN_MODELS[name] = factory


def design_model(name: str, options: dict):
    """Build (and cache per process) the design model ``name`` with ``options``."""
    if name not in DESIGN_MODELS:
        raise ConfigurationError(f"unknown design model {name!r}; known: {sorted([*DESIGN_MODELS, 'fmu'])}")
    key = json.dumps([name, options], sort_keys=True, default=str)
    if key not in _MODEL_CACHE:
        try:
            _MODEL_CACHE[key] = DESIGN_MODELS[name](**options)
        except TypeError as exc:
            raise ConfigurationError(f"design model {name!r}: bad model_options {options}: {exc}") from None
    return _MODEL_CACHE[key]


# ---------------------------------------------------------------------------------------------
# the generic filter
# ---------------------------------------------------------------------------------------------


class _Spec(StrictConfig):
    pass


class BarrierSpec(_Spec):
    """One safety constraint ``h(x, p) >= 0`` of a ``cbf_filter``."""

    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$", description="Barrier name (ports '<block>.<name>.h').")
    type: Literal["cbf", "exponential", "reciprocal"] = Field(
        "cbf", description="'cbf': zeroing CBF, high order (HOCBF) when the relative degree of h is > 1 "
                           "(found automatically); 'exponential': exponential CBF with 'poles'; 'reciprocal': "
                           "reciprocal CBF B = 1/h (relative degree 1).")
    h: str = Field(description="Safety function as an expression of the model's states, parameters and the "
                               "filter's constants, e.g. 'z - Th * v'.")
    alpha: float | list[float] = Field(1.0, description="Linear class-K gains [1/s]: one value for every level, "
                                                        "or one per level (HOCBF: gamma_1 .. gamma_r).")
    relative_degree: int | None = Field(None, ge=1, description="Checked against the model when given.")
    poles: list[float] | None = Field(None, description="'exponential' only: the poles p_i > 0.")
    unit: str = Field("", description="Unit of h (outputs '<name>.h', and per second '<name>.psi<i>'), e.g. 'm'.")

    @model_validator(mode="after")
    def _poles(self):
        if self.type == "exponential" and not self.poles:
            raise ValueError(f"barrier {self.name!r}: an exponential CBF needs 'poles'")
        if self.type != "exponential" and self.poles:
            raise ValueError(f"barrier {self.name!r}: 'poles' only apply to type 'exponential'")
        return self


class CLFSpec(_Spec):
    """A control Lyapunov row ``L_f V + L_g V u + rate V <= delta`` with a penalised slack."""

    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$", description="CLF name (ports '<block>.<name>.V').")
    V: str = Field(description="Lyapunov function as an expression, e.g. '(v - 24)**2'.")
    rate: float = Field(gt=0, description="Decay rate c [1/s].")
    penalty: float = Field(1.0, gt=0, description="Weight p of p * delta**2 in the cost.")


def _policy(policy: str, penalty: float):
    from testbed.filters import ClipNominal, Slack

    return Slack(penalty) if policy == "slack" else ClipNominal()


def _signals_of(name: str, model, cbf_names: list[str]) -> dict:
    # "<u>_nom" is the Python block's echo output; on an FMU (no output may share the input's name) it is the
    # input's address, which records the same signal
    return {"status": f"{name}.status", "u_nom": [f"{name}.{u}_nom" for u in model.input_names],
            "u": [f"{name}.{u}" for u in model.input_names], "h": [f"{name}.{b}.h" for b in cbf_names],
            "solve_time": f"{name}.solve_time", "policy": f"{name}.policy", "clip": f"{name}.clip"}


FMU_DOC = ("Run the filter as an FMU with the same ports: true exports this block's own filter (cached by its C "
            "source; every run of a sweep gets its own), a path uses that exported FMU (testbed export-filter).")


def filter_fmu_block(name: str, fmu: bool | str, make_filter: Callable, ctx: BuildContext, *,
                     step_size: float | None, bypass: bool = False):
    """The FMU block that stands in for a filter block: ``fmu = true`` exports ``make_filter()`` (anything with a
    C form, :mod:`testbed.native.cform`: a filter or the Python block itself; cached), a path names an FMU
    written by ``testbed export-filter``."""
    from testbed.blocks.fmu_block import FMUBlock

    if bypass:
        raise ConfigurationError(f"block {name!r}: bypass = true cannot run as an FMU (fmu = {fmu!r})")
    if fmu is True:
        from testbed.export import cached_fmu

        path = cached_fmu(make_filter())
    else:
        path = ctx.resolve(fmu)
    return FMUBlock(name, path, step_size=step_size, echo_inputs=True)


def _fmu_dynamics(options: dict, base_dir: str | None):
    """The :class:`~testbed.filters.fmu_model.FMUDynamics` a ``model = "fmu"`` names (model_options)."""
    from testbed.filters.fmu_model import FMUDynamics

    known = {"path", "fmi", "inputs", "start_values", "fd_step", "linearize_at", "u_min", "u_max"}
    extra = sorted(set(options) - known)
    if extra:
        raise ConfigurationError(f"design model 'fmu': unknown model_options {extra}; allowed are {sorted(known)}")
    if "path" not in options:
        raise ConfigurationError("design model 'fmu': model_options needs the FMU's path (a file, or 'builtin:NAME')")
    path = str(options["path"])
    if path.startswith("builtin:"):
        from testbed.campaign.fmu_cache import builtin_fmu

        p = builtin_fmu(path.removeprefix("builtin:"), int(options.get("fmi", 2)), "me")
    else:
        p = Path(path).expanduser()
        if not p.is_absolute() and base_dir is not None:
            p = Path(base_dir) / p
    return FMUDynamics(p, inputs=options.get("inputs"), start_values=options.get("start_values"),
                       fd_step=float(options.get("fd_step", 1e-6)))


def _fmu_design(options: dict, base_dir: str | None):
    """The design model of ``model = "fmu"``: the local model refreshed per step, or a linearization."""
    import tempfile

    from testbed.filters.fmu_model import linearized_design_model, local_design_model

    dyn = _fmu_dynamics(options, base_dir)
    at = options.get("linearize_at")
    if at is None:
        return local_design_model(dyn, u_min=options.get("u_min"), u_max=options.get("u_max"))
    if not isinstance(at, dict) or set(at) - {"x", "u"}:
        raise ConfigurationError("design model 'fmu': linearize_at = {x = [...states], u = [...inputs]}")
    x = list(at.get("x", [0.0] * dyn.n))
    u = list(at.get("u", [0.0] * dyn.m))
    if len(x) != dyn.n or len(u) != dyn.m:
        raise ConfigurationError(f"design model 'fmu': linearize_at needs {dyn.n} states {dyn.state_names} and "
                                 f"{dyn.m} inputs {dyn.input_names}, got {len(x)} and {len(u)}")
    with tempfile.TemporaryDirectory(prefix="testbed-linearize-") as wd:
        return linearized_design_model(dyn, x, u, Path(wd), u_min=options.get("u_min"), u_max=options.get("u_max"))


def _build_filter_block(cfg, name: str, ctx: BuildContext):
    from testbed.filters import SafetyFilterBlock

    if getattr(cfg, "model", None) == "fmu" and "linearize_at" not in cfg.model_options:
        from testbed.filters.fmu_model import FMUModelFilterBlock

        if cfg.fmu is not False or cfg.bypass:
            raise ConfigurationError(f"block {name!r}: a filter whose design model is an FMU, refreshed every step, "
                                     "cannot run as an FMU itself or bypassed (linearize_at = {...} can)")
        return FMUModelFilterBlock(name, cfg.make_filter(name), _fmu_dynamics(cfg.model_options, str(ctx.base_dir)),
                                   step_size=cfg.step_size)
    if cfg.fmu is False:
        return SafetyFilterBlock(name, filter=cfg.make_filter(name), step_size=cfg.step_size, bypass=cfg.bypass)
    return filter_fmu_block(name, cfg.fmu, lambda: cfg.make_filter(name), ctx, step_size=cfg.step_size,
                            bypass=cfg.bypass)


@register
class CBFFilterConfig(BlockConfigBase):
    """A CBF / HOCBF / CLF-CBF-QP safety filter on a named design model (ports: states, parameters, <u>_nom)."""

    is_filter: ClassVar[bool] = True

    kind: Literal["cbf_filter"] = "cbf_filter"
    model: str = Field(description="Design model: 'acc', 'missile_sp', 'linear' (x' = A x + B u + c), 'expr' (f "
                                   "and g written as expressions: states, inputs, parameters, f, g), the project's "
                                   "plants 'point_mass', 'uam', 'missile' (see "
                                   "testbed.campaign.blocks.filters.DESIGN_MODELS), or 'fmu': a Model Exchange FMU "
                                   "(model_options: path, fmi, inputs, start_values, fd_step, linearize_at = {x, "
                                   "u}, u_min, u_max; see testbed.filters.fmu_model).")
    _base_dir: str | None = PrivateAttr(None)
    model_options: dict = Field(default_factory=dict, description="Keyword arguments of the design model, e.g. "
                                                                  "{with_position = true, bounds = false}.")
    constants: dict[str, float] = Field(default_factory=dict, description="Named numbers usable in h and V.")
    measured: dict[str, float] = Field(
        default_factory=dict,
        description="Measured quantities usable in h and V that become input ports of the filter (a time-varying "
                    "limit, a scheduled margin), treated as constant over a step; the value is the port's default "
                    "when unconnected. On an exported FMU they are inputs.")
    barriers: list[BarrierSpec] = Field(default_factory=list, description="Safety constraints.")
    clf: list[CLFSpec] = Field(default_factory=list, description="CLF rows with slack (CLF-CBF-QP).")
    weight: float | list[float] | list[list[float]] = Field(
        1.0, description="Cost weight H of (u - u*)' H (u - u*): a number, one per input, or a matrix.")
    backend: Literal["auto", "closed_form", "active_set", "clarabel"] = Field(
        "auto", description="QP backend; 'closed_form' is the explicit one-row filter.")
    policy: Literal["slack", "clip"] = Field("slack", description="On infeasibility: relax the CBF rows with "
                                                                  "penalised slacks, or clip the nominal.")
    slack_penalty: float = Field(1e4, gt=0, description="rho of the slack policy.")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true (required), false (Python), "
                                                                 "'auto' (C when a compiler works).")
    u_min: list[float] | None = Field(None, description="Override the model's lower input bounds.")
    u_max: list[float] | None = Field(None, description="Override the model's upper input bounds.")
    bypass: bool = Field(False, description="Pass the nominal command through (barriers still evaluated).")
    fmu: bool | str = Field(False, description=FMU_DOC)

    @model_validator(mode="after")
    def _something(self):
        if not self.barriers and not self.clf:
            raise ValueError("a cbf_filter needs at least one barrier or clf")
        names = [b.name for b in self.barriers] + [c.name for c in self.clf]
        if len(set(names)) != len(names):
            raise ValueError(f"barrier and clf names must be unique, got {names}")
        bad = [m for m in self.measured if not m.isidentifier()]
        if bad:
            raise ValueError(f"measured names must be identifiers (they appear in h and V), got {bad}")
        return self

    @model_validator(mode="after")
    def _remember_base_dir(self, info: ValidationInfo):
        self._base_dir = (info.context or {}).get("base_dir")  # an FMU design model's path is relative to it
        return self

    def design(self):
        if self.model == "fmu":
            key = json.dumps(["fmu", self.model_options, self._base_dir], sort_keys=True, default=str)
            if key not in _MODEL_CACHE:
                _MODEL_CACHE[key] = _fmu_design(self.model_options, self._base_dir)
            model = _MODEL_CACHE[key]
        else:
            model = design_model(self.model, self.model_options)
        if not self.measured:
            return model
        taken = set(model.state_names) | set(model.param_names) | set(model.input_names) | set(self.constants)
        clash = sorted(taken & set(self.measured))
        if clash:
            raise ConfigurationError(f"measured names {clash} are already states, parameters, inputs or constants "
                                     f"of design model {self.model!r}")
        return model.with_parameters(list(self.measured), list(self.measured.values()), tunable=False)

    def make_filter(self, name: str):
        """The :class:`~testbed.filters.SafetyFilter` of this config."""
        from testbed.barriers import CLF, ExponentialCBF, Linear, ReciprocalCBF, ZeroingCBF
        from testbed.barriers.expr import model_expression
        from testbed.filters import SafetyFilter

        model = self.design()
        consts = self.constants
        barriers = []
        for b in self.barriers:
            h = model_expression(model, b.h, consts, what=f"block {name!r}: barrier {b.name!r}: h")
            if b.type == "cbf":
                alpha = [Linear(a) for a in b.alpha] if isinstance(b.alpha, list) else Linear(b.alpha)
                barriers.append(ZeroingCBF(h, alpha, name=b.name, relative_degree=b.relative_degree))
            elif b.type == "exponential":
                barriers.append(ExponentialCBF(h, poles=b.poles, name=b.name, relative_degree=b.relative_degree))
            else:
                if isinstance(b.alpha, list):
                    raise ConfigurationError(f"block {name!r}: reciprocal barrier {b.name!r} takes one alpha")
                barriers.append(ReciprocalCBF(h, b.alpha, name=b.name))
        clfs = [CLF(model_expression(model, c.V, consts, what=f"block {name!r}: clf {c.name!r}: V"), c.rate,
                    penalty=c.penalty, name=c.name) for c in self.clf]
        weight = self.weight
        return SafetyFilter(model, barriers, clf=clfs or None, weight=weight, backend=self.backend,
                            policy=_policy(self.policy, self.slack_penalty), compiled=self.compiled,
                            u_min=self.u_min, u_max=self.u_max, name=name,
                            h_units={b.name: b.unit for b in self.barriers if b.unit})

    def build(self, name: str, ctx: BuildContext):
        return _build_filter_block(self, name, ctx)

    def filter_signals(self, name: str) -> dict:
        return _signals_of(name, self.design(), [b.name for b in self.barriers])

    def explicit_inputs(self) -> set[str]:
        return super().explicit_inputs() | set(self.measured)


# ---------------------------------------------------------------------------------------------
# missile case
# ---------------------------------------------------------------------------------------------


@register
class MissileAlphaHOCBFConfig(BlockConfigBase):
    """The missile angle-of-attack HOCBF (seed case study 1): ports alpha, q, V, altitude[, delta_m], delta_nom."""

    is_filter: ClassVar[bool] = True

    kind: Literal["missile_alpha_hocbf"] = "missile_alpha_hocbf"
    gamma1: float = Field(gt=0, description="Class-K gain of psi_1 = h' + gamma1 h [1/s].")
    gamma2: float = Field(gt=0, description="Class-K gain of psi_2 = psi_1' + gamma2 psi_1 [1/s].")
    alpha_max_deg: float = Field(10.0, description="Angle-of-attack limit [deg].")
    delta_max_deg: float = Field(20.0, gt=0, description="Fin deflection limit |delta| <= delta_max [deg].")
    V: float | None = Field(None, gt=0, description="Airspeed of the design model [m/s]: the value of the port V, "
                                                    "which may stay unconnected when this key is given.")
    altitude: float = Field(0.0, description="Altitude [m]: the value of the port altitude, which may stay "
                                             "unconnected when this key is given.")
    fin_lift: Literal["measured", "neglect", "full"] = Field(
        "measured", description="Fin direct lift in alpha': at the measured deflection (port delta_m), neglected "
                                "(the seed), or from the command (relative degree 1, gamma2 unused).")
    policy: Literal["slack", "clip"] = Field("slack", description="On infeasibility: slack or clipped nominal.")
    backend: Literal["auto", "closed_form", "active_set", "clarabel"] = Field("auto", description="QP backend.")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine (see cbf_filter).")
    bypass: bool = Field(False, description="Pass the nominal command through (barriers still evaluated).")
    fmu: bool | str = Field(False, description=FMU_DOC)
    design: Literal["seed", "actuator"] = Field(
        "seed", description="'seed': the design model without actuator (relative degree 2); 'actuator': the 25 Hz "
                            "fin actuator in the design model (relative degree 4; ports delta, delta_dot, "
                            "delta_m), gains (gamma1, gamma2, gamma3, gamma4).")
    gamma3: float = Field(157.08, gt=0, description="design = 'actuator': gain of the third level [1/s].")
    gamma4: float = Field(157.08, gt=0, description="design = 'actuator': gain of the fourth level [1/s].")

    def build(self, name: str, ctx: BuildContext):
        if self.design == "actuator" and self.fmu is False:
            from testbed.examples.missile import ActuatorAwareFilterBlock

            return ActuatorAwareFilterBlock(name, self.make_filter(name), step_size=self.step_size,
                                            bypass=self.bypass)
        return _build_filter_block(self, name, ctx)

    def make_filter(self, name: str):
        from testbed.examples.missile import alpha_filter

        return alpha_filter(self.gamma1, self.gamma2, alpha_max_deg=self.alpha_max_deg,
                            delta_max_deg=self.delta_max_deg, V=self.V, altitude=self.altitude,
                            fin_lift=self.fin_lift, policy=self.policy, backend=self.backend,
                            compiled=self.compiled, name=name, actuator=self.design == "actuator",
                            actuator_gains=(self.gamma3, self.gamma4))


    def explicit_inputs(self) -> set[str]:
        # the V and altitude ports hold the values given here (a constant-speed plant's own parameters)
        given = {"V", "altitude"} & self.model_fields_set
        internal = {"delta", "delta_dot"} if self.design == "actuator" else set()  # fed inside the block
        return super().explicit_inputs() | given | internal

    def filter_signals(self, name: str) -> dict:
        return {"status": f"{name}.status", "u_nom": [f"{name}.delta_nom"], "u": [f"{name}.delta"],
                "h": [f"{name}.alpha_max.h"], "solve_time": f"{name}.solve_time", "policy": f"{name}.policy",
                "clip": f"{name}.clip"}


def _controller(name, kw, ctx):
    from testbed.examples.missile import AttitudeController

    return AttitudeController(name, **kw)


def _fin_rate(name, kw, ctx):
    from testbed.examples.missile import FinRateObserver

    return FinRateObserver(name, **kw)


def _ideal(name, kw, ctx):
    from testbed.examples.missile import IdealAlphaLoop

    return IdealAlphaLoop(name, **kw)


def _acc_plant(name, kw, ctx):
    from testbed.examples.acc import ACCPlant

    return ACCPlant(name, **kw)


def _acc_nominal(name, kw, ctx):
    from testbed.examples.acc import ACCNominal

    return ACCNominal(name, **kw)


def _extremum(name, kw, ctx):
    from testbed.filters.monitor import ExtremumMonitor

    return ExtremumMonitor(name, **kw)


def _register_case_blocks() -> None:
    from testbed.examples.acc import ACCNominal, ACCPlant
    from testbed.examples.missile import AttitudeController, FinRateObserver, IdealAlphaLoop
    from testbed.filters.monitor import ExtremumMonitor

    config_from_init("acc_plant", ACCPlant, factory=_acc_plant,
                     summary="ACC benchmark plant: input u [N]; outputs p, v, z and the lead speed v0.")
    config_from_init("acc_nominal", ACCNominal, factory=_acc_nominal,
                     summary="ACC nominal controller: 'hold' u* = Fr(v) (case 1) or 'speed' u* = -m (v - vd).")
    config_from_init("missile_controller", AttitudeController, factory=_controller,
                     summary="Missile nonlinear attitude controller (outer alpha loop, inner q loop by dynamic "
                             "inversion); input alpha_ref [deg], output delta_cmd [rad].")
    config_from_init("fin_rate_observer", FinRateObserver, factory=_fin_rate,
                     summary="Missile fin rate from the measured deflection and the command (actuator model).")
    config_from_init("missile_ideal", IdealAlphaLoop, factory=_ideal,
                     summary="The ideal trace of an HOCBF gain pair: the seed's loop on the actuator-free missile; "
                             "input alpha_ref [deg], output alpha [deg].")
    config_from_init("extremum", ExtremumMonitor, factory=_extremum,
                     summary="Running max/min of u and their times (for two-sided criteria on final values).")


_register_case_blocks()


# =============================================================================================
# Envelope protection (testbed/envelope): the lead's kinds go in testbed/campaign/blocks/envelope.py
# =============================================================================================
