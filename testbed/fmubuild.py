"""Build FMI 2.0 / 3.0 FMUs (Co-Simulation and Model Exchange) of the plant models.

Each FMU of a model in :mod:`testbed.models` contains

* C code that casadi generates from the model (``<model>_model.c/.h``):
  ``pre(p)`` for the subexpressions that depend only on the parameters, and
  ``fe``/``he`` for ``f`` and ``h`` (:meth:`PlantModel.parametric_split`),
* ``fmus/common/plant_model.c`` (the RK4 stepping of ``f`` and ``h``) on the
  core shared by every FMU of the project, ``fmus/common/tb_core.c`` (variable
  access, lazy evaluation, FMU state), together with the FMI wrapper
  ``fmus/common/fmi2_wrapper.c`` or ``fmi3_wrapper.c``,
* the generated ``plant_config.h`` (sizes, start values, names) and
  ``fmu_variant.c`` (instantiation token, interface type),
* a ``modelDescription.xml`` whose output and derivative dependencies are
  computed from the casadi expressions.  An output that depends on no input
  declares ``dependencies=""``, so masters see no false algebraic loop.

gcc compiles these (``-O2 -fPIC``, shared) into ``binaries/<platform>/``.
They are zipped together with ``sources/``, which holds all the C, the FMI
headers that fmpy ships and ``buildDescription.xml``, so the FMU can be
rebuilt elsewhere, e.g. with ``fmpy.build.build_platform_binary``.

Variables of every FMU, in value-reference order (see
``fmus/common/plant_api.h``):

* ``time`` (vr 0, FMI 3 only),
* ``state.<name>``: continuous states, whose start values can be set,
* ``der(state.<name>)``: Model Exchange only,
* the inputs,
* the tunable parameters,
* ``rk4_max_step``: Co-Simulation only, the largest internal RK4 step in s,
* the outputs.

Command line: ``testbed build-fmus [--out DIR] [--fmi 2|3] [--kind cs|me] [--model NAME]``
(:func:`main`).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from testbed import __version__
from testbed.core.errors import TestbedError
from testbed.fmi.packaging import (
    add_float_variable,
    add_source_files,
    add_unit_definitions,
    build_description,
    c_array,
    c_string,
    fmi_headers,
    platform_dirs,
    real_literal,
)
from testbed.models import MODELS, PlantModel, get_model
from testbed.resources import data_root, in_checkout

__all__ = ["FMUBuildError", "FMUVariable", "build_fmus", "fmu_variables", "main"]

#: folder with the hand-written C sources (``common/``); ``$TESTBED_FMU_SOURCES`` overrides it
FMU_SOURCES = data_root() / "fmus"
#: ``fmus/build`` in a checkout; an installed package builds into ``./fmus-build``
DEFAULT_OUT = FMU_SOURCES / "build" if in_checkout() else Path("fmus-build")

_COMMON_C = {2: "fmi2_wrapper.c", 3: "fmi3_wrapper.c"}
#: the plant model on the shared FMU core (fmus/common), and the headers they include
_CORE_C = ("plant_model.c", "tb_core.c")
_CORE_H = ("plant_api.h", "plant_state.h", "tb_model.h")
_FMI_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
                3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
_TOKEN_NS = uuid.UUID("6a0f3c52-3f1e-4b0e-9a55-2b1d0c6e7f11")


class FMUBuildError(TestbedError):
    """An FMU could not be generated or compiled (names the model and shows the compiler output)."""


# ---------------------------------------------------------------------------
# variables
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class FMUVariable:
    """One scalar variable of a generated FMU.

    Attributes
    ----------
    name : str
        FMU variable name.
    vr : int
        Value reference.
    causality, variability, initial : str
        FMI attributes (``initial`` may be None).
    kind : str
        ``"time"``, ``"state"``, ``"derivative"``, ``"input"``, ``"parameter"``,
        ``"max_step"`` or ``"output"``.
    index : int
        Index into the model's vector of that kind (-1 for time and max_step).
    unit : str
    start, lower, upper : float or None
    description : str
    """

    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    kind: str
    index: int
    unit: str = ""
    start: float | None = None
    lower: float | None = None
    upper: float | None = None
    description: str = ""


def _per_second(unit: str) -> str:
    if not unit:
        return "1/s"
    m = re.fullmatch(r"(.*)/s(\d*)", unit)
    if m:
        return f"{m.group(1)}/s{int(m.group(2) or 1) + 1}"
    return unit + "/s"


def fmu_variables(model: PlantModel, fmi_version: int, kind: str) -> list[FMUVariable]:
    """Variables of the FMU of ``model``, in the order of ``modelDescription.xml``.

    Value references follow ``fmus/common/plant_api.h``: time 0, states from
    1, derivatives, inputs, parameters, ``rk4_max_step``, outputs.

    Parameters
    ----------
    model : PlantModel
        The plant model.
    fmi_version : {2, 3}
        The FMI version (3 lists ``time`` as a variable).
    kind : {"cs", "me"}
        Co-Simulation (adds the ``rk4_max_step`` parameter [s]) or Model Exchange (adds the derivatives, in the
        state's unit per second).

    Returns
    -------
    list of FMUVariable
        The variables.
    """
    nx, nu, npar = model.nx, model.nu, model.npar
    vr_x, vr_dx = 1, 1 + nx
    vr_u = vr_dx + nx
    vr_p = vr_u + nu
    vr_ms = vr_p + npar
    vr_y = vr_ms + 1
    out: list[FMUVariable] = []
    if fmi_version == 3:
        out.append(FMUVariable("time", 0, "independent", "continuous", None, "time", -1, "s",
                               description="simulation time"))
    for i, v in enumerate(model.states):
        out.append(FMUVariable(f"state.{v.name}", vr_x + i, "local", "continuous", "exact", "state", i, v.unit,
                               start=v.start, description=v.description))
    if kind == "me":
        for i, v in enumerate(model.states):
            out.append(FMUVariable(f"der(state.{v.name})", vr_dx + i, "local", "continuous", "calculated",
                                   "derivative", i, _per_second(v.unit),
                                   description=f"derivative of state.{v.name}"))
    for i, v in enumerate(model.inputs):
        out.append(FMUVariable(v.name, vr_u + i, "input", "continuous", None, "input", i, v.unit, start=v.start,
                               lower=v.lower if math.isfinite(v.lower) else None,
                               upper=v.upper if math.isfinite(v.upper) else None,
                               description=v.description))
    for i, v in enumerate(model.parameters):
        out.append(FMUVariable(v.name, vr_p + i, "parameter", "tunable", "exact", "parameter", i, v.unit,
                               start=v.start, description=v.description))
    if kind == "cs":
        out.append(FMUVariable("rk4_max_step", vr_ms, "parameter", "tunable", "exact", "max_step", -1, "s",
                               start=model.default_max_step, lower=None,
                               description="largest internal RK4 step; a communication step H is split "
                                           "into ceil(H / rk4_max_step) equal sub-steps"))
    for i, v in enumerate(model.outputs):
        # an output's min/max is its plausible range: beyond it the model's numbers mean nothing
        out.append(FMUVariable(v.name, vr_y + i, "output", "continuous", "calculated", "output", i, v.unit,
                               lower=v.lower if math.isfinite(v.lower) else None,
                               upper=v.upper if math.isfinite(v.upper) else None,
                               description=v.description))
    return out


# ---------------------------------------------------------------------------
# model description
# ---------------------------------------------------------------------------
def _dependencies(model: PlantModel, var: FMUVariable, *, initial: bool, kind: str,
                  by_kind: dict[tuple[str, int], FMUVariable]) -> list[FMUVariable]:
    """Knowns an unknown depends on, from the casadi sparsity patterns."""
    if var.kind == "output":
        xs = model.output_state_dependencies()[var.index]
        us = model.output_dependencies()[var.index]
        ps = model.output_parameter_dependencies()[var.index]
    elif var.kind == "derivative":
        xs, us, ps = model.derivative_dependencies()[var.index]
    else:
        raise FMUBuildError(f"model {model.name!r}: {var.name} is not an unknown")
    deps = [by_kind[("input", j)] for j in us]
    if kind == "me" or initial:
        deps += [by_kind[("state", j)] for j in xs]
    if initial:
        deps += [by_kind[("parameter", j)] for j in ps]
    return deps


def _c_sources(c_file: str, fmi_version: int) -> list[str]:
    """The C files of a plant FMU's ``sources/`` (listed in its build description / FMI 2.0 SourceFiles)."""
    return [c_file, *_CORE_C, _COMMON_C[fmi_version], "fmu_variant.c"]


def _model_description(model: PlantModel, fmi_version: int, kind: str, token: str, c_file: str) -> bytes:
    variables = fmu_variables(model, fmi_version, kind)
    by_kind = {(v.kind, v.index): v for v in variables}
    # FMI 2 references variables by their 1-based position, FMI 3 by value reference
    ref = ({v.vr: str(i + 1) for i, v in enumerate(variables)} if fmi_version == 2
           else {v.vr: str(v.vr) for v in variables})

    root = ET.Element("fmiModelDescription")
    root.set("fmiVersion", "2.0" if fmi_version == 2 else "3.0")
    root.set("modelName", model.name)
    root.set("guid" if fmi_version == 2 else "instantiationToken", token)
    root.set("description", model.description)
    root.set("generationTool", f"testbed {__version__} (casadi {ca.__version__})")
    root.set("variableNamingConvention", "structured")
    if fmi_version == 2:
        root.set("numberOfEventIndicators", "0")
    get_set = "canGetAndSetFMUstate" if fmi_version == 2 else "canGetAndSetFMUState"
    serialize = "canSerializeFMUstate" if fmi_version == 2 else "canSerializeFMUState"
    if kind == "me":
        el = ET.SubElement(root, "ModelExchange", modelIdentifier=model.name)
        if fmi_version == 2:
            el.set("completedIntegratorStepNotNeeded", "true")
        else:
            el.set("needsCompletedIntegratorStep", "false")
    else:
        el = ET.SubElement(root, "CoSimulation", modelIdentifier=model.name)
        el.set("canHandleVariableCommunicationStepSize", "true")
        if fmi_version == 3:
            el.set("hasEventMode", "false")
            el.set("providesIntermediateUpdate", "false")
    el.set(get_set, "true")
    el.set(serialize, "true")
    if fmi_version == 2:
        add_source_files(el, _c_sources(c_file, fmi_version))

    add_unit_definitions(root, [v.unit for v in variables])
    lc = ET.SubElement(root, "LogCategories")
    ET.SubElement(lc, "Category", name="logStatusError", description="errors")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0",
                  stepSize=real_literal(model.default_step))

    mv = ET.SubElement(root, "ModelVariables")
    for v in variables:
        attrs = {"name": v.name, "valueReference": str(v.vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.initial is not None and v.kind not in ("time",):
            attrs["initial"] = v.initial
        type_attrs: dict[str, str] = {}
        if v.unit:
            type_attrs["unit"] = v.unit
        if v.kind == "derivative":
            state = by_kind[("state", v.index)]
            type_attrs["derivative"] = ref[state.vr]
        if v.lower is not None:
            type_attrs["min"] = real_literal(v.lower)
        if v.upper is not None:
            type_attrs["max"] = real_literal(v.upper)
        if v.start is not None:
            type_attrs["start"] = real_literal(v.start)
        add_float_variable(mv, fmi_version, attrs, type_attrs)

    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.kind == "output"]
    derivs = [v for v in variables if v.kind == "derivative"]
    initial_unknowns = sorted(outputs + derivs, key=lambda v: int(ref[v.vr]))

    def deps_attr(v: FMUVariable, initial: bool) -> str:
        ds = _dependencies(model, v, initial=initial, kind=kind, by_kind=by_kind)
        return " ".join(sorted((ref[d.vr] for d in ds), key=int))

    if fmi_version == 2:
        groups = [("Outputs", outputs, False), ("Derivatives", derivs, False),
                  ("InitialUnknowns", initial_unknowns, True)]
        for tag, vs, initial in groups:
            if not vs:
                continue
            g = ET.SubElement(ms, tag)
            for v in vs:
                ET.SubElement(g, "Unknown", index=ref[v.vr], dependencies=deps_attr(v, initial))
    else:
        for tag, vs, initial in (("Output", outputs, False), ("ContinuousStateDerivative", derivs, False),
                                 ("InitialUnknown", initial_unknowns, True)):
            for v in vs:
                ET.SubElement(ms, tag, valueReference=ref[v.vr], dependencies=deps_attr(v, initial))
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _generate_model_code(model: PlantModel, directory: Path) -> tuple[str, str, dict[str, int]]:
    """casadi C code of ``pre``, ``fe``, ``he`` (:meth:`PlantModel.parametric_split`).

    Returns the C file name, the header name and the work sizes (maxima over
    the three functions) plus ``ne``, the number of parameter expressions.
    """
    base = f"{model.name}_model"
    funcs = model.parametric_split()
    cg = ca.CodeGenerator(f"{base}.c", {"with_header": True})
    for fn in funcs:
        cg.add(fn)
    cg.generate(str(directory) + os.sep)
    sizes = {
        "arg": max(fn.sz_arg() for fn in funcs),
        "res": max(fn.sz_res() for fn in funcs),
        "iw": max(fn.sz_iw() for fn in funcs),
        "w": max(fn.sz_w() for fn in funcs),
        "ne": funcs[0].size1_out(0),
    }
    return f"{base}.c", f"{base}.h", sizes


def _config_header(model: PlantModel, model_header: str, sizes: dict[str, int]) -> str:
    def flt(values: Iterable[float]) -> list[str]:
        return [repr(float(v)) for v in values]

    lines = [
        f"/* plant_config.h for model {model.name}, generated by testbed.fmubuild */\n",
        "#ifndef PLANT_CONFIG_H\n#define PLANT_CONFIG_H\n",
        f'#include "{model_header}"\n',
        f"#define PLANT_NAME {c_string(model.name)}\n",
        f"#define PLANT_NX {model.nx}\n#define PLANT_NU {model.nu}\n",
        f"#define PLANT_NP {model.npar}\n#define PLANT_NY {model.ny}\n",
        f"#define PLANT_NE {sizes['ne']}\n",
        f"#define PLANT_SZ_ARG {max(sizes['arg'], 4)}\n#define PLANT_SZ_RES {max(sizes['res'], 1)}\n",
        f"#define PLANT_SZ_IW {max(sizes['iw'], 1)}\n#define PLANT_SZ_W {max(sizes['w'], 1)}\n",
        f"#define PLANT_PRE {model.name}_pre\n#define PLANT_F {model.name}_fe\n#define PLANT_H {model.name}_he\n",
        f"#define PLANT_DEFAULT_MAX_STEP {model.default_max_step!r}\n",
        c_array("double", "plant_x_start", flt(v.start for v in model.states), model.nx),
        c_array("double", "plant_u_start", flt(v.start for v in model.inputs), model.nu),
        c_array("double", "plant_p_start", flt(v.start for v in model.parameters), model.npar),
        c_array("char*", "plant_xs_names", [c_string(f"state.{n}") for n in model.state_names], model.nx),
        c_array("char*", "plant_dx_names", [c_string(f"der(state.{n})") for n in model.state_names], model.nx),
        c_array("char*", "plant_u_names", [c_string(n) for n in model.input_names], model.nu),
        c_array("char*", "plant_p_names", [c_string(n) for n in model.parameter_names], model.npar),
        c_array("char*", "plant_y_names", [c_string(n) for n in model.output_names], model.ny),
        "#endif\n",
    ]
    return "".join(lines)


def _variant_source(model: PlantModel, kind: str, token: str) -> str:
    return (f"/* fmu_variant.c for model {model.name} ({kind.upper()}), generated by testbed.fmubuild */\n"
            '#include "plant_api.h"\n'
            f"const char plant_token[] = {c_string(token)};\n"
            f"const int plant_kind_cs = {1 if kind == 'cs' else 0};\n")


def _compiler(cc: str | None) -> str:
    name = cc or os.environ.get("CC") or "gcc"
    path = shutil.which(name)
    if path is None:
        raise FMUBuildError(f"C compiler {name!r} not found on PATH; install gcc or pass cc=/set CC")
    return path


_CFLAGS = ["-O2", "-fPIC", "-fvisibility=hidden", "-DCASADI_SYMBOL_EXPORT="]


def _run_cc(label: str, cmd: list[str]) -> None:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except OSError as exc:
        raise FMUBuildError(f"{label}: cannot run the C compiler {cmd[0]!r}: {exc}") from exc
    except subprocess.TimeoutExpired:
        raise FMUBuildError(f"{label}: the C compiler did not finish within 300 s; command: "
                            f"{' '.join(cmd)}") from None
    if proc.returncode != 0:
        raise FMUBuildError(f"{label}: compilation failed (exit code {proc.returncode})\ncommand: "
                            f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")


def _sources_dir(sources: str | Path | None) -> Path:
    if sources is not None:
        return Path(sources)
    env = os.environ.get("TESTBED_FMU_SOURCES")
    return Path(env) if env else FMU_SOURCES


def _common_file(name: str, label: str, sources: Path) -> Path:
    f = sources / "common" / name
    if not f.is_file():
        raise FMUBuildError(f"{label}: C source {f} not found (pass sources= or set TESTBED_FMU_SOURCES "
                            "to the fmus/ folder)")
    return f


@dataclass
class _Prepared:
    """Generated and compiled per-model parts (shared by the model's FMUs)."""

    model: PlantModel
    code_hash: str
    src_dir: Path  # model C code, plant_config.h, the core sources and headers
    c_file: str
    h_file: str
    objects: list[Path]


def _prepare_model(model: PlantModel, root: Path, sources: Path) -> _Prepared:
    label = f"model {model.name!r}"
    src = root / model.name
    src.mkdir(parents=True, exist_ok=True)
    try:
        c_file, h_file, sizes = _generate_model_code(model, src)
    except Exception as exc:  # casadi raises RuntimeError with its own message
        raise FMUBuildError(f"{label}: casadi code generation failed: {exc}") from exc
    (src / "plant_config.h").write_text(_config_header(model, h_file, sizes))
    for name in (*_CORE_H, *_CORE_C):
        shutil.copy2(_common_file(name, label, sources), src / name)
    digest = hashlib.sha256()
    for name in (c_file, "plant_config.h", *_CORE_H, *_CORE_C):
        digest.update((src / name).read_bytes())
    return _Prepared(model, digest.hexdigest(), src, c_file, h_file, [])


def _compile_objects(label: str, cc: str, src: Path, names: Sequence[str], includes: Sequence[Path]) -> list[Path]:
    objs = []
    for name in names:
        obj = src / (name + ".o")
        cmd = [cc, *_CFLAGS, *[f"-I{d}" for d in includes], "-c", str(src / name), "-o", str(obj)]
        _run_cc(f"{label}: {name}", cmd)
        objs.append(obj)
    return objs


def _describe(prep: _Prepared, fmi_version: int, kind: str) -> tuple[str, bytes]:
    """Instantiation token and modelDescription.xml (casadi calls: main thread only)."""
    token = "{" + str(uuid.uuid5(_TOKEN_NS, f"{prep.code_hash}|{fmi_version}|{kind}|{__version__}")) + "}"
    return token, _model_description(prep.model, fmi_version, kind, token, prep.c_file)


def _build_one(prep: _Prepared, fmi_version: int, kind: str, token: str, model_description: bytes,
               wrapper_src: Path, wrapper_obj: Path, work: Path, out_path: Path, cc: str, headers: Path) -> Path:
    """Assemble, link and zip one FMU.  Runs in a worker thread: no casadi calls here."""
    model = prep.model
    label = f"model {model.name!r} (FMI {fmi_version}, {kind.upper()})"
    src = work / "sources"
    src.mkdir(parents=True)
    wrapper = _COMMON_C[fmi_version]
    for name in (prep.c_file, prep.h_file, "plant_config.h", *_CORE_H, *_CORE_C):
        shutil.copy2(prep.src_dir / name, src / name)
    shutil.copy2(wrapper_src, src / wrapper)
    for name in _FMI_HEADERS[fmi_version]:
        shutil.copy2(headers / name, src / name)
    (src / "fmu_variant.c").write_text(_variant_source(model, kind, token))
    c_sources = _c_sources(prep.c_file, fmi_version)
    (src / "buildDescription.xml").write_bytes(build_description(model.name, c_sources))
    (work / "modelDescription.xml").write_bytes(model_description)

    plat, ext = platform_dirs(fmi_version, FMUBuildError)
    bin_dir = work / "binaries" / plat
    bin_dir.mkdir(parents=True)
    lib = bin_dir / f"{model.name}{ext}"
    cmd = [cc, *_CFLAGS, "-shared", f"-I{src}", str(src / "fmu_variant.c"), *map(str, prep.objects),
           str(wrapper_obj), "-o", str(lib), "-lm"]
    _run_cc(label, cmd)
    if not lib.is_file():
        raise FMUBuildError(f"{label}: the compiler reported success but wrote no {lib.name}")

    tmp = out_path.with_suffix(".fmu.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(p for p in work.rglob("*") if p.is_file()):
            zf.write(f, f.relative_to(work).as_posix())
    os.replace(tmp, out_path)
    return out_path


def build_fmus(out_dir: str | Path | None = None, models: Iterable[str] | None = None,
               fmi_versions: Iterable[int] = (2, 3), kinds: Iterable[str] = ("cs", "me"), *,
               cc: str | None = None, jobs: int | None = None, sources: str | Path | None = None
               ) -> dict[tuple[str, int, str], Path]:
    """Generate, compile and zip the plant FMUs.

    Parameters
    ----------
    out_dir : path, optional
        Where the ``.fmu`` files go (created); default ``fmus/build/`` of the repository.
    models : iterable of str, optional
        Model names: plants (:data:`testbed.models.MODELS`, or ``"missile_sp"``) and the conformance test
        models with events and every variable type (:data:`testbed.hybridbuild.HYBRID_MODELS`); default all
        of both.
    fmi_versions : iterable of {2, 3}
    kinds : iterable of {"cs", "me"}
        Co-Simulation (internal fixed-step RK4) and/or Model Exchange.
    cc : str, optional
        C compiler (default ``$CC`` or ``gcc``).
    jobs : int, optional
        Parallel compiler processes (default: number of CPUs).
    sources : path, optional
        Folder holding ``common/`` with the hand-written C files; default
        ``$TESTBED_FMU_SOURCES`` or the repository's ``fmus/``.

    Returns
    -------
    dict
        ``(model, fmi_version, kind) -> Path`` of each FMU, named
        ``<model>_fmi<version>_<kind>.fmu``.

    Raises
    ------
    FMUBuildError
        Unknown model/version/kind, missing compiler, or a compile failure
        (the message names the model and shows the compiler output).

    Notes
    -----
    Each model's casadi code and the core are compiled once, each
    FMI wrapper once; an FMU then only compiles its small
    ``fmu_variant.c`` (token, interface type) and links.  Compilers run in
    parallel threads; everything that touches casadi (code generation,
    sparsity patterns) stays in the calling thread, as casadi's symbolic
    core is not thread-safe.
    """
    from testbed.hybridbuild import HYBRID_MODELS, build_hybrid_fmu

    names = list(dict.fromkeys([*MODELS, *HYBRID_MODELS] if models is None else models))
    hybrid = [HYBRID_MODELS[n] for n in names if n in HYBRID_MODELS]
    names = [n for n in names if n not in HYBRID_MODELS]
    versions = sorted({int(v) for v in fmi_versions})
    kind_list = list(dict.fromkeys(str(k).lower() for k in kinds))
    for v in versions:
        if v not in (2, 3):
            raise FMUBuildError(f"FMI version must be 2 or 3, got {v!r}")
    for k in kind_list:
        if k not in ("cs", "me"):
            raise FMUBuildError(f"FMU kind must be 'cs' or 'me', got {k!r}")
    if not (names or hybrid) or not versions or not kind_list:
        return {}
    try:
        model_objs = [get_model(n) for n in names]
    except TestbedError as exc:
        raise FMUBuildError(str(exc)) from None
    compiler = _compiler(cc)
    headers = fmi_headers(FMUBuildError)
    for v in versions:
        platform_dirs(v, FMUBuildError)
    src_root = _sources_dir(sources)
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    n_jobs = max(1, jobs or os.cpu_count() or 1)
    results: dict[tuple[str, int, str], Path] = {}
    with tempfile.TemporaryDirectory(prefix="testbed-fmubuild-") as tmpd:
        tmp = Path(tmpd)
        # all casadi work first, in this thread: code generation and model descriptions
        prepared = [_prepare_model(m, tmp / "models", src_root) for m in model_objs]
        descriptions = {(p.model.name, v, k): _describe(p, v, k)
                        for p in prepared for v in versions for k in kind_list}
        wdir = tmp / "wrappers"
        wdir.mkdir()
        shutil.copy2(_common_file("plant_api.h", "FMI wrappers", src_root), wdir / "plant_api.h")
        for v in versions:
            shutil.copy2(_common_file(_COMMON_C[v], "FMI wrappers", src_root), wdir / _COMMON_C[v])
        with ThreadPoolExecutor(n_jobs) as pool:
            # stage 1: objects shared between FMUs
            wrapper_jobs = {v: pool.submit(_compile_objects, f"FMI {v} wrapper", compiler, wdir,
                                           [_COMMON_C[v]], [wdir, headers]) for v in versions}
            model_jobs = [pool.submit(_compile_objects, f"model {p.model.name!r}", compiler, p.src_dir,
                                      [p.c_file, *_CORE_C], [p.src_dir]) for p in prepared]
            for p, job in zip(prepared, model_jobs):
                p.objects = job.result()
            wrapper_obj = {v: job.result()[0] for v, job in wrapper_jobs.items()}
            # stage 2: one FMU per (model, version, kind)
            futures = {}
            for p in prepared:
                for v in versions:
                    for k in kind_list:
                        key = (p.model.name, v, k)
                        stem = f"{p.model.name}_fmi{v}_{k}"
                        token, md = descriptions[key]
                        futures[key] = pool.submit(_build_one, p, v, k, token, md, wdir / _COMMON_C[v],
                                                   wrapper_obj[v], tmp / "fmu" / stem, out / f"{stem}.fmu",
                                                   compiler, headers)
            for m in hybrid:
                for v in versions:
                    for k in kind_list:
                        stem = f"{m.name}_fmi{v}_{k}"
                        futures[(m.name, v, k)] = pool.submit(build_hybrid_fmu, m, v, k, out / f"{stem}.fmu",
                                                              tmp / "hybrid" / stem, compiler, sources)
            for key, fut in futures.items():
                results[key] = fut.result()
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """``testbed build-fmus``: build the plant and conformance FMUs.

    Parameters
    ----------
    argv : sequence of str, optional
        The command-line arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit code: 0, or 1 when a build failed.
    """
    parser = argparse.ArgumentParser(prog="testbed build-fmus", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--fmi", type=int, choices=(2, 3), action="append",
                        help="FMI version (repeatable; default 2 and 3)")
    parser.add_argument("--kind", choices=("cs", "me"), action="append",
                        help="cs = Co-Simulation, me = Model Exchange (repeatable; default both)")
    from testbed.hybridbuild import HYBRID_MODELS

    parser.add_argument("--model", action="append",
                        help=f"model name (repeatable; default {sorted(MODELS)} and {sorted(HYBRID_MODELS)})")
    parser.add_argument("--cc", default=None, help="C compiler (default $CC or gcc)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        built = build_fmus(args.out, args.model, args.fmi or (2, 3), args.kind or ("cs", "me"), cc=args.cc)
    except FMUBuildError as exc:
        print(f"testbed build-fmus: error: {exc}", file=sys.stderr)
        return 1
    for (name, v, k), path in sorted(built.items()):
        print(f"{name:12s} FMI {v} {k.upper()}  {path}")
    print(f"built {len(built)} FMUs in {time.perf_counter() - t0:.2f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
