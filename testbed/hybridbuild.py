"""Build the conformance test FMUs: hybrid models with events, every variable type and arrays.

The plant FMUs of :mod:`testbed.fmubuild` are continuous-time.  These models exercise the rest of the
FMI standard that a master has to get right, in FMI 2.0 and 3.0, Model Exchange and Co-Simulation:

``bouncing_ball``
    A ball falling on a floor: states ``h``, ``v``; a state event (event indicator ``h``) reverses
    the velocity (``v := -e v``) and counts ``bounces``; below ``v_min`` the ball rests.  A positive
    ``max_bounces`` asks the master to terminate at that bounce.
``thermostat``
    A relay with hysteresis: the temperature ``T`` (input ``T_amb``) is heated at ``P`` while
    ``heater`` is on; the heater switches on when ``T`` falls to ``T_low`` and off when it rises
    to ``T_high`` (one event indicator, the relevant threshold distance).  Boolean and Integer outputs.
``stair``
    No continuous state: time events every ``period`` raise ``counter`` (and ``level``); a positive
    ``max_steps`` terminates at that step; ``step_event_every = n`` asks for a step event after every
    ``n``-th completed integrator step (counted in ``step_events``).
``types``
    No state: an input and a matching output of every type (FMI 3.0: Float32, Float64, Int8 ... UInt64,
    Boolean, Enumeration, Binary, Float64 and Int32 arrays; FMI 2.0: Real, Integer, Boolean,
    Enumeration), ``f64_sum`` combining several of them, and a Boolean input ``stop`` that makes
    the FMU ask to terminate.

The equations are C in ``fmus/hybrid/models/<name>.c``, written against the ``Model`` struct that this
module generates (``hybrid_config.h``) from the variable lists below, which also give the model
descriptions; ``fmus/hybrid/hybrid_core.c`` and the FMI wrappers are shared by all of them (see
``fmus/hybrid/hybrid.h``).  Built by ``testbed build-fmus`` like the plants.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from testbed import __version__
from testbed.fmi.packaging import (
    add_source_files,
    add_unit_definitions,
    build_description,
    c_string,
    fmi_headers,
    platform_dirs,
    real_literal,
)
from testbed.fmubuild import _CFLAGS, FMUBuildError, _per_second, _run_cc
from testbed.fmubuild import _sources_dir as _fmu_sources

__all__ = ["HYBRID_MODELS", "HybridModel", "HVar", "build_hybrid_fmu"]

_TOKEN_NS = uuid.UUID("1d4c7b0e-52a3-4f7e-8e61-3b9f0a2c6d58")
_WRAPPER = {2: "hybrid_fmi2.c", 3: "hybrid_fmi3.c"}
_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
            3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}

#: FMI 3.0 type -> (C type, HyType, FMI 2.0 element or None)
_TYPES = {
    "Float64": ("double", "HY_F64", "Real"), "Float32": ("float", "HY_F32", None),
    "Int8": ("int8_t", "HY_I8", None), "UInt8": ("uint8_t", "HY_U8", None),
    "Int16": ("int16_t", "HY_I16", None), "UInt16": ("uint16_t", "HY_U16", None),
    "Int32": ("int32_t", "HY_I32", "Integer"), "UInt32": ("uint32_t", "HY_U32", None),
    "Int64": ("int64_t", "HY_I64", None), "UInt64": ("uint64_t", "HY_U64", None),
    "Boolean": ("bool", "HY_BOOL", "Boolean"), "Enumeration": ("int64_t", "HY_ENUM", "Enumeration"),
    "Binary": ("HyBinary", "HY_BIN", None),
}


@dataclass(frozen=True)
class HVar:
    """One variable of a conformance model.

    Attributes
    ----------
    name : str
        FMI name and C field name.
    type : str
        FMI 3.0 type name (``"Float64"``, ``"Int32"``, ``"Boolean"``, ``"Enumeration"``, ``"Binary"``...).
    causality, variability : str
        FMI attributes.
    start : float, int, bool, bytes or list, optional
        Start value (a list for an array).
    unit : str
        The unit (empty for none).
    description : str
        The FMI description.
    shape : tuple of int
        Array dimensions (FMI 3.0 only); ``()`` for a scalar.
    deps : tuple of str, optional
        Outputs: the inputs (and, in Model Exchange, states) the value depends on.
    declared_type : str, optional
        The enumeration type of an ``Enumeration``.
    initial : str, optional
        The FMI ``initial`` attribute (None: the standard's default).
    fmi3_only : bool
        Left out of the FMI 2.0 FMU (types FMI 2.0 does not have, arrays).
    role : {"plain", "state", "derivative", "indicator", "time"}
        What the variable is to the generated C code.
    index : int
        The state, derivative or event-indicator number (-1 for the other roles).
    """

    name: str
    type: str
    causality: str
    variability: str
    start: object = None
    unit: str = ""
    description: str = ""
    shape: tuple[int, ...] = ()
    initial: str | None = None
    deps: tuple[str, ...] = ()
    declared_type: str | None = None
    fmi3_only: bool = False
    role: str = "plain"  # "state", "derivative", "indicator", "time"
    index: int = -1  # state / derivative / indicator number

    @property
    def count(self) -> int:
        """The number of scalar elements (1 for a scalar, the product of ``shape`` for an array)."""
        n = 1
        for d in self.shape:
            n *= d
        return n


@dataclass(frozen=True)
class HybridModel:
    """A conformance model: its variables and where its equations are.

    Attributes
    ----------
    name : str
        The model's name: its C file ``models/<name>.c`` and the FMU's model identifier.
    description : str
        The FMU's description.
    states : list of HVar
        Continuous states (Float64), in the order of the state vector.
    variables : list of HVar
        Parameters, inputs, outputs and locals.
    indicators : list of str
        Description of each event indicator.
    fields : list of str
        Extra C members of ``Model`` (internal discrete states that are no FMI variables).
    cs_step : float
        Internal RK4 step of the Co-Simulation FMU [s].
    enums : dict
        Enumeration types: name -> list of ``(item, value, description)``.
    stop_time : float
        The default experiment's stop time [s].
    step : float
        The default experiment's step size [s].
    """

    name: str
    description: str
    states: list[HVar]
    variables: list[HVar]
    indicators: list[str] = field(default_factory=list)
    fields: list[str] = field(default_factory=list)
    cs_step: float = 1e-3
    enums: dict[str, list[tuple[str, int, str]]] = field(default_factory=dict)
    stop_time: float = 3.0
    step: float = 0.01


def _p(name, type_, start, unit="", descr="", variability="fixed", **kw) -> HVar:
    return HVar(name, type_, "parameter", variability, start, unit, descr, **kw)


_BALL = HybridModel(
    "bouncing_ball", "a ball bouncing on a floor (state events)",
    states=[HVar("h", "Float64", "output", "continuous", 1.0, "m", "height above the floor", initial="exact"),
            HVar("v", "Float64", "output", "continuous", 0.0, "m/s", "velocity (up)", initial="exact")],
    variables=[_p("g", "Float64", 9.81, "m/s2", "gravity"),
               _p("e", "Float64", 0.7, "1", "coefficient of restitution"),
               _p("v_min", "Float64", 0.1, "m/s", "bounce speed below which the ball rests"),
               _p("max_bounces", "Int32", 0, descr="terminate the simulation at this bounce (0: never)"),
               HVar("bounces", "Int32", "output", "discrete", description="number of bounces so far",
                    initial="calculated"),
               HVar("resting", "Boolean", "output", "discrete", description="the ball has come to rest",
                    initial="calculated")],
    indicators=["height h while the ball is not resting"], stop_time=3.0)

_THERMOSTAT = HybridModel(
    "thermostat", "a heater switched by a relay with hysteresis (state events, Boolean output)",
    states=[HVar("T", "Float64", "output", "continuous", 293.15, "K", "temperature", initial="exact")],
    variables=[HVar("T_amb", "Float64", "input", "continuous", 283.15, "K", "ambient temperature"),
               _p("T_low", "Float64", 292.15, "K", "the heater switches on at this temperature"),
               _p("T_high", "Float64", 294.15, "K", "the heater switches off at this temperature"),
               _p("P", "Float64", 2.0, "K/s", "heating rate"),
               _p("k", "Float64", 0.1, "1/s", "heat loss rate"),
               HVar("heater", "Boolean", "output", "discrete", description="heater on", initial="calculated"),
               HVar("switches", "Int32", "output", "discrete", description="number of relay switches",
                    initial="calculated")],
    indicators=["distance to the threshold of the current relay state"], stop_time=10.0)

_STAIR = HybridModel(
    "stair", "a counter raised by time events (no continuous state)",
    states=[],
    variables=[_p("period", "Float64", 1.0, "s", "time between steps"),
               _p("height", "Float64", 1.0, "m", "height of one step"),
               _p("max_steps", "Int32", 0, descr="terminate the simulation at this step (0: never)"),
               _p("step_event_every", "Int32", 0,
                  descr="ask for a step event after every n-th completed integrator step (0: never)"),
               HVar("counter", "Int32", "output", "discrete", description="steps so far", initial="calculated"),
               HVar("level", "Float64", "output", "discrete", unit="m", description="height * counter",
                    initial="calculated"),
               HVar("step_events", "Int32", "output", "discrete", description="step events handled",
                    initial="calculated")],
    fields=["double t_next;", "double t_start;", "int32_t completed;", "bool step_event_pending;"],
    stop_time=5.0)


def _io(name: str, type_: str, start, *, fmi3_only: bool = True, shape=(), **kw) -> list[HVar]:
    variability = "continuous" if type_.startswith("Float") else "discrete"
    inp = HVar(f"{name}_in", type_, "input", variability, start, shape=shape, fmi3_only=fmi3_only,
               description=f"{type_} input", **kw)
    out = HVar(f"{name}_out", type_, "output", variability, shape=shape, fmi3_only=fmi3_only, initial="calculated",
               deps=(f"{name}_in",), description=f"{type_} output: {'2 * ' if name == 'vec' else ''}{name}_in",
               **kw)
    return [inp, out]


_TYPES_MODEL = HybridModel(
    "types", "every variable type as input and output (feedthrough), arrays, termination on request",
    states=[],
    variables=[*_io("f64", "Float64", 0.5, fmi3_only=False), *_io("f32", "Float32", 0.25),
               *_io("i8", "Int8", -3), *_io("u8", "UInt8", 200), *_io("i16", "Int16", -300),
               *_io("u16", "UInt16", 60000), *_io("i32", "Int32", -7, fmi3_only=False),
               *_io("u32", "UInt32", 4000000000), *_io("i64", "Int64", -5), *_io("u64", "UInt64", 12345),
               *_io("bool", "Boolean", False, fmi3_only=False),
               *_io("enum", "Enumeration", 2, fmi3_only=False, declared_type="Mode"),
               *_io("vec", "Float64", [1.0, 2.0, 3.0], shape=(3,)), *_io("ivec", "Int32", [4, 5], shape=(2,)),
               *_io("bin", "Binary", b"\xca\xfe"),
               HVar("stop", "Boolean", "input", "discrete", False,
                    description="true: the FMU asks the master to terminate"),
               HVar("f64_sum", "Float64", "output", "continuous", initial="calculated",
                    deps=("f64_in", "i32_in", "bool_in"), description="f64_in + i32_in + bool_in")],
    enums={"Mode": [("off", 1, "switched off"), ("low", 2, "low"), ("high", 3, "high")]},
    stop_time=1.0)

#: model name -> model
HYBRID_MODELS: dict[str, HybridModel] = {m.name: m for m in (_BALL, _THERMOSTAT, _STAIR, _TYPES_MODEL)}


class HybridBuildError(FMUBuildError):
    """A conformance FMU could not be generated or compiled."""


# ---------------------------------------------------------------------------
def variables(model: HybridModel, fmi_version: int, kind: str) -> list[HVar]:
    """The FMU's variables in model-description order.

    Value references are not in the list: they come from the FMI 3.0 Model Exchange order, the same in every FMU
    of the model.

    Parameters
    ----------
    model : HybridModel
        The conformance model.
    fmi_version : {2, 3}
        The FMI version (3 adds ``time``; 2 leaves out the ``fmi3_only`` variables).
    kind : {"cs", "me"}
        Co-Simulation or Model Exchange (``me`` adds the derivatives and event indicators).

    Returns
    -------
    list of HVar
        The variables, with ``role`` and ``index`` set for states, derivatives and indicators.
    """
    out: list[HVar] = []
    if fmi_version == 3:
        out.append(HVar("time", "Float64", "independent", "continuous", unit="s", description="simulation time",
                        role="time"))
    for i, s in enumerate(model.states):
        out.append(replace(s, role="state", index=i))
    if kind == "me":
        for i, s in enumerate(model.states):
            out.append(HVar(f"der({s.name})", "Float64", "local", "continuous", unit=_per_second(s.unit),
                            description=f"derivative of {s.name}", initial="calculated", role="derivative",
                            index=i))
        for i, d in enumerate(model.indicators):
            out.append(HVar(f"z{i}", "Float64", "local", "continuous", description=f"event indicator: {d}",
                            initial="calculated", role="indicator", index=i))
    out += model.variables
    if fmi_version == 2:
        out = [v for v in out if not v.fmi3_only]
    return out


def _vrs(model: HybridModel) -> dict[str, int]:
    """Value references: the same in every FMU of the model (FMI 3 order with every variable)."""
    every = variables(model, 3, "me")
    return {v.name: i for i, v in enumerate(every)}


def _start_literal(v: HVar, value, fmi_version: int) -> str:
    def one(x) -> str:
        if v.type == "Boolean":
            return "true" if x else "false"
        if v.type.startswith("Float"):
            return real_literal(x)
        return str(int(x))
    if v.type == "Binary":
        return bytes(value).hex()
    if v.shape:
        return " ".join(one(x) for x in value)
    return one(value)


def _model_description(model: HybridModel, fmi_version: int, kind: str, token: str, c_files: Sequence[str]) -> bytes:
    vs = variables(model, fmi_version, kind)
    vr = _vrs(model)
    ref = ({v.name: str(i + 1) for i, v in enumerate(vs)} if fmi_version == 2
           else {v.name: str(vr[v.name]) for v in vs})
    root = ET.Element("fmiModelDescription")
    root.set("fmiVersion", "2.0" if fmi_version == 2 else "3.0")
    root.set("modelName", model.name)
    root.set("guid" if fmi_version == 2 else "instantiationToken", token)
    root.set("description", model.description)
    root.set("generationTool", f"testbed {__version__} (conformance test FMU)")
    root.set("variableNamingConvention", "structured")
    if fmi_version == 2:
        root.set("numberOfEventIndicators", str(len(model.indicators) if kind == "me" else 0))
    if kind == "me":
        el = ET.SubElement(root, "ModelExchange", modelIdentifier=model.name)
        el.set("needsCompletedIntegratorStep" if fmi_version == 3 else "completedIntegratorStepNotNeeded",
               "true" if fmi_version == 3 else "false")
    else:
        el = ET.SubElement(root, "CoSimulation", modelIdentifier=model.name)
        el.set("canHandleVariableCommunicationStepSize", "true")
        if fmi_version == 3:
            el.set("hasEventMode", "false")
    el.set("canGetAndSetFMUstate" if fmi_version == 2 else "canGetAndSetFMUState", "true")
    el.set("canSerializeFMUstate" if fmi_version == 2 else "canSerializeFMUState", "true")
    if fmi_version == 2:
        add_source_files(el, c_files)
    add_unit_definitions(root, [v.unit for v in vs])
    if model.enums:
        td = ET.SubElement(root, "TypeDefinitions")
        for name, items in model.enums.items():
            if fmi_version == 2:
                en = ET.SubElement(ET.SubElement(td, "SimpleType", name=name), "Enumeration")
            else:
                en = ET.SubElement(td, "EnumerationType", name=name)
            for item, value, descr in items:
                ET.SubElement(en, "Item", name=item, value=str(value), description=descr)
    lc = ET.SubElement(root, "LogCategories")
    ET.SubElement(lc, "Category", name="logStatusError", description="errors")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=real_literal(model.stop_time),
                  stepSize=real_literal(model.step))
    mv = ET.SubElement(root, "ModelVariables")
    for v in vs:
        attrs = {"name": v.name, "valueReference": str(vr[v.name])}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.initial is not None:
            attrs["initial"] = v.initial
        t: dict[str, str] = {}
        if v.declared_type:
            t["declaredType"] = v.declared_type
        if v.unit:
            t["unit"] = v.unit
        if v.role == "derivative":
            t["derivative"] = ref[model.states[v.index].name]
        binary_start = v.type == "Binary" and v.start is not None
        if v.start is not None and not binary_start:
            t["start"] = _start_literal(v, v.start, fmi_version)
        if fmi_version == 2:
            ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrs), _TYPES[v.type][2], t)
        else:
            e = ET.SubElement(mv, v.type, {**attrs, **t})
            for d in v.shape:
                ET.SubElement(e, "Dimension", start=str(d))
            if binary_start:  # FMI 3.0: a Binary start value is a child element
                ET.SubElement(e, "Start", value=_start_literal(v, v.start, fmi_version))
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in vs if v.causality == "output"]
    derivs = [v for v in vs if v.role == "derivative"]
    state_names = {s.name for s in model.states}

    def deps(v: HVar) -> str:
        names = [d for d in v.deps if kind == "me" or d not in state_names]
        return " ".join(sorted((ref[d] for d in names if d in ref), key=int))

    initial = [v for v in outputs + derivs if v.initial in ("calculated", "approx")]
    initial.sort(key=lambda v: int(ref[v.name]))
    if fmi_version == 2:
        for tag, group in (("Outputs", outputs), ("Derivatives", derivs), ("InitialUnknowns", initial)):
            if group:
                g = ET.SubElement(ms, tag)
                for v in group:
                    ET.SubElement(g, "Unknown", index=ref[v.name], **({"dependencies": deps(v)}
                                                                      if tag == "Outputs" else {}))
    else:
        for v in outputs:
            ET.SubElement(ms, "Output", valueReference=ref[v.name], dependencies=deps(v))
        for v in derivs:
            ET.SubElement(ms, "ContinuousStateDerivative", valueReference=ref[v.name])
        for v in initial:
            ET.SubElement(ms, "InitialUnknown", valueReference=ref[v.name])
        for v in vs:
            if v.role == "indicator":
                ET.SubElement(ms, "EventIndicator", valueReference=ref[v.name])
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _c_value(v: HVar, x) -> str:
    if v.type == "Boolean":
        return "true" if x else "false"
    if v.type.startswith("Float"):
        return real_literal(x)
    if v.type == "UInt64":
        return f"{int(x)}ULL"
    if v.type in ("Int64", "Enumeration"):
        return f"{int(x)}LL"
    return str(int(x))


def _config_header(model: HybridModel) -> str:
    every = variables(model, 3, "me")
    plain = [v for v in every if v.role == "plain"]
    lines = [f"/* hybrid_config.h of {model.name}, generated by testbed.hybridbuild; do not edit */\n",
             "#ifndef HYBRID_CONFIG_H\n#define HYBRID_CONFIG_H\n",
             f"#define HY_MODEL_NAME {c_string(model.name)}\n",
             f"#define HY_NX {len(model.states)}\n#define HY_NZ {len(model.indicators)}\n",
             f"#define HY_NVARS {len(every)}\n#define HY_CS_STEP {real_literal(model.cs_step)}\n",
             "typedef struct {\n", f"    double x[{max(1, len(model.states))}]; /* continuous states */\n"]
    for v in plain:
        ctype = _TYPES[v.type][0]
        dims = "".join(f"[{d}]" for d in v.shape)
        lines.append(f"    {ctype} {v.name}{dims}; /* {v.causality}: {v.description} */\n")
    lines += [f"    {f}\n" for f in model.fields]
    lines.append("} Model;\n")
    for i, s in enumerate(model.states):
        lines.append(f"#define X_{s.name} {i}\n")
    lines += ["extern const HyVar hy_vars[HY_NVARS];\n", "void hy_model_reset(Model* m);\n", "#endif\n"]
    return "".join(lines)


def _vars_source(model: HybridModel) -> str:
    every = variables(model, 3, "me")
    vr = _vrs(model)
    access = {"parameter": {"fixed": "HY_SETUP", "tunable": "HY_DISCRETE"},
              "input": {"continuous": "HY_CONTINUOUS", "discrete": "HY_DISCRETE"}}
    rows, reset = [], []
    for v in every:
        if v.role == "time":
            off, acc, role = "0", "HY_READ_ONLY", "HY_TIME"
        elif v.role == "state":
            off, acc, role = f"offsetof(Model, x) + {v.index} * sizeof(double)", "HY_SETUP", "HY_PLAIN"
        elif v.role in ("derivative", "indicator"):
            off, acc, role = str(v.index), "HY_READ_ONLY", f"HY_{v.role.upper()}"
        else:
            off, role = f"offsetof(Model, {v.name})", "HY_PLAIN"
            acc = access.get(v.causality, {}).get(v.variability, "HY_READ_ONLY")
        rows.append(f"    {{{vr[v.name]}u, {_TYPES[v.type][1]}, {off}, {v.count}, {acc}, {role}, "
                    f"{c_string(v.name)}}},\n")
        if v.start is None or v.role not in ("plain", "state"):
            continue
        target = f"m->x[{v.index}]" if v.role == "state" else f"m->{v.name}"
        if v.type == "Binary":
            data = bytes(v.start)
            reset.append(f"    m->{v.name}.size = {len(data)};\n")
            reset += [f"    m->{v.name}.data[{i}] = {b};\n" for i, b in enumerate(data)]
        elif v.shape:
            reset += [f"    {target}[{i}] = {_c_value(v, x)};\n" for i, x in enumerate(v.start)]
        else:
            reset.append(f"    {target} = {_c_value(v, v.start)};\n")
    return (f"/* hybrid_vars.c of {model.name}, generated by testbed.hybridbuild; do not edit */\n"
            '#include <string.h>\n#include "hybrid.h"\n'
            "const HyVar hy_vars[HY_NVARS] = {\n" + "".join(rows) + "};\n"
            "void hy_model_reset(Model* m) {\n    memset(m, 0, sizeof(*m));\n" + "".join(reset) + "}\n")


def _sources_dir(sources: str | Path | None) -> Path:
    return _fmu_sources(sources) / "hybrid"


def _c_files(model: HybridModel, fmi_version: int) -> list[str]:
    return [f"{model.name}.c", "hybrid_core.c", _WRAPPER[fmi_version], "hybrid_vars.c", "hybrid_variant.c"]


def build_hybrid_fmu(model: HybridModel, fmi_version: int, kind: str, out_path: Path, work: Path, cc: str,
                     sources: str | Path | None = None) -> Path:
    """Generate, compile and zip one conformance FMU into ``out_path``.

    Runs in a worker thread of :func:`testbed.fmubuild.build_fmus` (no casadi here).

    Parameters
    ----------
    model : HybridModel
        The conformance model.
    fmi_version : {2, 3}
        The FMI version.
    kind : {"cs", "me"}
        Co-Simulation or Model Exchange.
    out_path : pathlib.Path
        The FMU file written (through a ``.fmu.part`` file, replaced at the end).
    work : pathlib.Path
        An empty scratch folder (the FMU's tree is laid out in it).
    cc : str
        The C compiler.
    sources : str or pathlib.Path, optional
        The ``fmus/`` folder; default ``TESTBED_FMU_SOURCES`` or the project's.

    Returns
    -------
    pathlib.Path
        ``out_path``.

    Raises
    ------
    HybridBuildError
        When a C source is missing or the compilation fails.
    """
    label = f"conformance model {model.name!r} (FMI {fmi_version}, {kind.upper()})"
    root = _sources_dir(sources)
    files = {"hybrid.h": root / "hybrid.h", "hybrid_core.c": root / "hybrid_core.c",
             _WRAPPER[fmi_version]: root / _WRAPPER[fmi_version],
             f"{model.name}.c": root / "models" / f"{model.name}.c"}
    for path in files.values():
        if not path.is_file():
            raise HybridBuildError(f"{label}: C source {path} not found (set TESTBED_FMU_SOURCES to the fmus/ "
                                   "folder)")
    config = _config_header(model)
    vars_c = _vars_source(model)
    digest = hashlib.sha256("".join([config, vars_c, *(p.read_text() for p in files.values())]).encode())
    token = "{" + str(uuid.uuid5(_TOKEN_NS, f"{digest.hexdigest()}|{fmi_version}|{kind}|{__version__}")) + "}"
    src = work / "sources"
    src.mkdir(parents=True)
    for name, path in files.items():
        shutil.copy2(path, src / name)
    headers = fmi_headers(HybridBuildError)
    for h in _HEADERS[fmi_version]:
        shutil.copy2(headers / h, src / h)
    (src / "hybrid_config.h").write_text(config)
    (src / "hybrid_vars.c").write_text(vars_c)
    (src / "hybrid_variant.c").write_text(
        f"/* hybrid_variant.c of {model.name} ({kind.upper()}), generated by testbed.hybridbuild */\n"
        f'#include "hybrid.h"\nconst char hy_token[] = {c_string(token)};\n'
        f"const int hy_kind_cs = {1 if kind == 'cs' else 0};\n")
    c_files = _c_files(model, fmi_version)
    (src / "buildDescription.xml").write_bytes(build_description(model.name, c_files))
    (work / "modelDescription.xml").write_bytes(_model_description(model, fmi_version, kind, token, c_files))
    plat, ext = platform_dirs(fmi_version, HybridBuildError)
    bin_dir = work / "binaries" / plat
    bin_dir.mkdir(parents=True)
    lib = bin_dir / f"{model.name}{ext}"
    _run_cc(label, [cc, *_CFLAGS, "-std=c99", "-Wall", "-Werror", "-shared", f"-I{src}",
                    *[str(src / f) for f in c_files], "-o", str(lib), "-lm"])
    tmp = out_path.with_suffix(".fmu.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(p for p in work.rglob("*") if p.is_file()):
            zf.write(f, f.relative_to(work).as_posix())
    os.replace(tmp, out_path)
    return out_path
