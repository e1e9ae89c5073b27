"""Write the C form of a block as an FMI 2.0 or 3.0 Co-Simulation FMU (C only: no Python in the binary).

The exporter consumes one interface, :class:`testbed.native.cform.CForm`
(``c_form()`` of a safety filter, a predictive or adaptive filter, an MRAC
controller): it knows the variables and the buffer layout, not the block.

Contents of ``NAME.fmu``:

* ``binaries/<platform>/NAME.so``: compiled here with gcc (``-O2 -fPIC
  -fvisibility=hidden``, linked against libm only);
* ``sources/``: everything needed to build it elsewhere (Windows, macOS):
  ``tbx.c`` (the block's C form: for a QP filter the casadi rows and
  ``tb_qp.c``, the same source as its in-process C engine), ``filter_model.c``
  (the block on the shared FMU core), ``filter_config.h`` (variables and their
  place in the buffer), ``tb_core.c`` with ``tb_model.h`` (the core shared with
  the plant FMUs: value references, lazy evaluation, FMU state),
  ``fmu_variant.c``, the model-independent FMI wrapper of the project's FMUs
  (``fmi2_wrapper.c`` or ``fmi3_wrapper.c`` with ``plant_api.h``,
  ``plant_state.h``), the FMI headers shipped with fmpy, and
  ``buildDescription.xml`` (read by ``fmpy.build.build_platform_binary``; by
  hand: ``cc -O2 -shared -fPIC -Isources sources/*.c -o NAME.so -lm``);
* ``resources/``: files of the form (for example the terrain table it was built with);
* ``modelDescription.xml``: the block's kind and the engine that runs in the
  binary, every variable with its unit and a description (status and policy
  codes, what a barrier value means), and the output dependencies of the form
  (direct feedthrough exactly where it is).

Value references: ``time`` 0 (FMI 3 only), then the inputs, the tunable
parameters, the outputs (``filter_model.c``).
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import casadi as ca

from testbed import __version__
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
from testbed.native.cform import CForm, ExportError, has_c_form

_TOKEN_NS = uuid.UUID("0b8f2a4e-7c1d-4e55-9b1a-5d7e0c3a9f21")
_WRAPPER = {2: "fmi2_wrapper.c", 3: "fmi3_wrapper.c"}
_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
            3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
_CORE_H = ("plant_api.h", "plant_state.h", "tb_model.h")
_CFLAGS = ["-O2", "-fPIC", "-fvisibility=hidden", "-fno-math-errno", "-ffp-contract=off"]


@dataclass
class ExportedFilter:
    """What :func:`export_fmu` wrote.

    Attributes
    ----------
    path : Path
        The ``.fmu`` file.
    model_identifier : str
    fmi_version : int
    form : CForm
        The C form inside.
    filter : object
        What was exported (the object whose ``c_form`` was called, or the form).
    inputs, parameters, outputs : list of str
        Variable names by causality.
    engine : str
        What runs in the binary (as written in the model description).
    info : dict
        More about the build: the FMU's instantiation ``token`` and ``n_theta``, the number of tunable
        parameters.
    """

    path: Path
    model_identifier: str
    fmi_version: int
    form: CForm
    filter: object
    inputs: list[str]
    parameters: list[str]
    outputs: list[str]
    engine: str
    info: dict = field(default_factory=dict)

    @property
    def backend(self) -> str:
        """The engine line (kept for the CLI and older callers)."""
        return self.engine


def model_identifier(name: str) -> str:
    """A C identifier from a file or filter name (``"acc-cbf"`` -> ``"acc_cbf"``).

    Parameters
    ----------
    name : str
        The name.

    Returns
    -------
    str
        Non-word characters replaced by ``_``; prefixed with ``f_`` when empty or starting with a digit.
    """
    ident = re.sub(r"\W", "_", name)
    if not ident or ident[0].isdigit():
        ident = "f_" + ident
    return ident


def form_of(obj, step_size: float) -> CForm:
    """The :class:`CForm` of ``obj`` (a form, or anything with ``c_form``); refuses the rest with the reason.

    Parameters
    ----------
    obj : object with ``c_form(step_size=...)``, or CForm
        The block, filter or form.
    step_size : float
        The communication step the block is designed for [s].

    Returns
    -------
    CForm
        The C form.

    Raises
    ------
    ExportError
        When ``obj`` has no C form.
    """
    if isinstance(obj, CForm):
        return obj
    if not has_c_form(obj):
        raise ExportError(f"{type(obj).__name__} has no C form (it implements no c_form()); it cannot be exported")
    return obj.c_form(step_size=step_size)


def _c_files(fmi_version: int) -> list[str]:
    """The C files of an exported block's ``sources/`` (build description / FMI 2.0 SourceFiles)."""
    return ["tbx.c", "filter_model.c", "tb_core.c", _WRAPPER[fmi_version], "fmu_variant.c"]


def _model_description(form: CForm, fmi_version: int, ident: str, token: str, step: float) -> bytes:
    root = ET.Element("fmiModelDescription")
    root.set("fmiVersion", "2.0" if fmi_version == 2 else "3.0")
    root.set("modelName", ident)
    root.set("guid" if fmi_version == 2 else "instantiationToken", token)
    root.set("description", f"{form.kind}; exported by testbed; engine: {form.engine}")
    root.set("generationTool", f"testbed {__version__} export-filter (casadi {ca.__version__})")
    root.set("variableNamingConvention", "flat")
    if fmi_version == 2:
        root.set("numberOfEventIndicators", "0")
    el = ET.SubElement(root, "CoSimulation", modelIdentifier=ident)
    el.set("canHandleVariableCommunicationStepSize", "true")
    if fmi_version == 3:
        el.set("hasEventMode", "false")
        el.set("providesIntermediateUpdate", "false")
        el.set("canGetAndSetFMUState", "true")
        el.set("canSerializeFMUState", "true")
    else:
        el.set("canGetAndSetFMUstate", "true")
        el.set("canSerializeFMUstate", "true")
        add_source_files(el, _c_files(fmi_version))
    variables = [("input", v) for v in form.inputs] + [("parameter", v) for v in form.parameters] + \
                [("output", v) for v in form.outputs]
    add_unit_definitions(root, [v.unit for _, v in variables])
    lc = ET.SubElement(root, "LogCategories")
    ET.SubElement(lc, "Category", name="logStatusError", description="errors")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0", stepSize=real_literal(step))
    mv = ET.SubElement(root, "ModelVariables")
    if fmi_version == 3:
        add_float_variable(mv, 3, {"name": "time", "valueReference": "0", "description": "simulation time",
                                   "causality": "independent", "variability": "continuous"}, {"unit": "s"})
    refs: list[str] = []
    for k, (causality, v) in enumerate(variables):
        vr = k + 1
        refs.append(str(k + 1) if fmi_version == 2 else str(vr))
        attrs = {"name": v.name, "valueReference": str(vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = causality
        if causality == "input":
            attrs["variability"] = "continuous"
        elif causality == "parameter":
            attrs["variability"], attrs["initial"] = "tunable", "exact"
        else:
            attrs["variability"] = "discrete" if v.type == "Int32" else "continuous"
            attrs["initial"] = "calculated"
        t = {}
        if v.unit:
            t["unit"] = v.unit
        if causality != "output":
            t["start"] = real_literal(v.start)
        elif v.bounds is not None:
            import math

            lo, hi = v.bounds
            if math.isfinite(lo):
                t["min"] = real_literal(lo)
            if math.isfinite(hi):
                t["max"] = real_literal(hi)
        if v.type == "Int32":  # a code: Integer (FMI 2.0) / Int32 (FMI 3.0), no unit
            t.pop("unit", None)
            if fmi_version == 2:
                ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrs), "Integer", t)
            else:
                ET.SubElement(mv, "Int32", {**attrs, **t})
        else:
            add_float_variable(mv, fmi_version, attrs, t)
    if fmi_version == 3:
        refs = [str(k + 1) for k in range(len(variables))]
    n_in, n_par = len(form.inputs), len(form.parameters)
    ms = ET.SubElement(root, "ModelStructure")

    def deps(v, initial: bool) -> str:
        ins = range(n_in) if v.deps is None else v.deps
        ds = [refs[i] for i in ins]
        if initial:
            pars = range(n_par) if v.init_deps is None else v.init_deps
            ds += [refs[n_in + k] for k in pars]
        return " ".join(sorted(ds, key=int))

    outs = [(refs[n_in + n_par + j], v) for j, v in enumerate(form.outputs)]
    if fmi_version == 2:
        g = ET.SubElement(ms, "Outputs")
        for r, v in outs:
            ET.SubElement(g, "Unknown", index=r, dependencies=deps(v, False))
        g = ET.SubElement(ms, "InitialUnknowns")
        for r, v in outs:
            ET.SubElement(g, "Unknown", index=r, dependencies=deps(v, True))
    else:
        for r, v in outs:
            ET.SubElement(ms, "Output", valueReference=r, dependencies=deps(v, False))
        for r, v in outs:
            ET.SubElement(ms, "InitialUnknown", valueReference=r, dependencies=deps(v, True))
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _config_header(form: CForm, ident: str) -> str:
    ins, pars, outs = form.inputs, form.parameters, form.outputs
    lines = [
        f"/* filter_config.h of {ident}, generated by testbed.export; do not edit */\n",
        "#ifndef FILTER_CONFIG_H\n#define FILTER_CONFIG_H\n",
        f"#define FLT_NAME {c_string(ident)}\n",
        f"#define FLT_NIO {form.n_io}\n#define FLT_NIN {len(ins)}\n#define FLT_NPAR {len(pars)}\n"
        f"#define FLT_NOUT {len(outs)}\n#define FLT_H {form.h_offset}\n#define FLT_STATEFUL {int(form.stateful)}\n",
        c_array("unsigned", "flt_in_off", [str(v.offset) for v in ins]),
        c_array("unsigned", "flt_par_off", [str(v.offset) for v in pars]),
        c_array("unsigned", "flt_out_off", [str(v.offset) for v in outs]),
        c_array("double", "flt_in_start", [real_literal(v.start) for v in ins]),
        c_array("double", "flt_par_start", [real_literal(v.start) for v in pars]),
        c_array("unsigned char", "flt_par_pos", [str(int(v.positive)) for v in pars]),
        c_array("unsigned char", "flt_out_integer", ["1" if v.type == "Int32" else "0" for v in outs]),
        c_array("char*", "flt_in_names", [c_string(v.name) for v in ins]),
        c_array("char*", "flt_par_names", [c_string(v.name) for v in pars]),
        c_array("char*", "flt_out_names", [c_string(v.name) for v in outs]),
        "#endif\n",
    ]
    return "".join(lines)


def _common_dir() -> Path:
    from testbed.fmubuild import _sources_dir

    d = _sources_dir(None) / "common"
    for f in (*_CORE_H, "tb_core.c", *_WRAPPER.values()):
        if not (d / f).is_file():
            raise ExportError(f"FMU core source {d / f} not found (set TESTBED_FMU_SOURCES to the fmus/ folder)")
    return d


def _run(cmd: list[str], label: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise ExportError(f"{label}: compilation failed (exit {proc.returncode})\ncommand: {' '.join(cmd)}\n"
                          f"{proc.stdout}{proc.stderr[-4000:]}")


def export_fmu(obj, out: str | Path, *, fmi_version: int = 2, step_size: float = 0.01,
               cc: str | None = None) -> ExportedFilter:
    """Export ``obj`` (anything with ``c_form``, or a :class:`CForm`) to ``out`` as a Co-Simulation FMU.

    Parameters
    ----------
    obj : object with ``c_form(step_size=...)``, or CForm
        A :class:`~testbed.filters.SafetyFilter` (rebuilt with tunable gains), a filter block, an MRAC block.
    out : path
        The FMU file to write; its stem is the model identifier (made a C identifier).
    fmi_version : {2, 3}
    step_size : float
        The communication step the block is designed for [s]: default experiment, and the step of discrete
        laws that need one (an MRAC's reference-model discretization; other steps are handled in C).
    cc : str, optional
        C compiler (default ``$CC`` or ``gcc``).

    Raises
    ------
    ExportError
        When the block has no C form (with the reason), no compiler, or a compile failure.
    """
    if fmi_version not in (2, 3):
        raise ExportError(f"FMI version must be 2 or 3, got {fmi_version!r}")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ExportError(f"output {str(out)!r} must end in .fmu")
    ident = model_identifier(out.stem)
    form = form_of(obj, step_size)
    digest = hashlib.sha256((form.key() + ident + str(fmi_version)).encode()).hexdigest()
    token = "{" + str(uuid.uuid5(_TOKEN_NS, f"{digest}|{__version__}")) + "}"
    md = _model_description(form, fmi_version, ident, token, step_size)
    compiler = shutil.which(cc or os.environ.get("CC") or "gcc")
    if compiler is None:
        raise ExportError(f"C compiler {cc or os.environ.get('CC') or 'gcc'!r} not found on PATH")
    headers, common = fmi_headers(ExportError), _common_dir()
    plat, ext = platform_dirs(fmi_version, ExportError)
    with tempfile.TemporaryDirectory(prefix="testbed-export-") as tmpd:
        work = Path(tmpd) / "fmu"
        srcd = work / "sources"
        srcd.mkdir(parents=True)
        (srcd / "tbx.c").write_text("#define TB_HIDDEN /* symbols of the form stay inside the FMU */\n" + form.source)
        (srcd / "filter_model.c").write_text(resources.files("testbed.export").joinpath("csrc/filter_model.c")
                                             .read_text())
        (srcd / "filter_config.h").write_text(_config_header(form, ident))
        (srcd / "fmu_variant.c").write_text(
            f"/* fmu_variant.c of {ident}, generated by testbed.export */\n#include \"plant_api.h\"\n"
            f"const char plant_token[] = {c_string(token)};\nconst int plant_kind_cs = 1;\n")
        for h in (*_CORE_H, "tb_core.c", _WRAPPER[fmi_version]):
            shutil.copy2(common / h, srcd / h)
        for h in _HEADERS[fmi_version]:
            shutil.copy2(headers / h, srcd / h)
        c_files = _c_files(fmi_version)
        (srcd / "buildDescription.xml").write_bytes(build_description(ident, c_files))
        (work / "modelDescription.xml").write_bytes(md)
        for rel, data in form.resources.items():
            dst = work / "resources" / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_bytes(data)
        bindir = work / "binaries" / plat
        bindir.mkdir(parents=True)
        lib = bindir / f"{ident}{ext}"
        _run([compiler, *_CFLAGS, "-shared", f"-I{srcd}", *[str(srcd / c) for c in c_files], "-o", str(lib), "-lm"],
             f"{form.name!r} (FMI {fmi_version})")
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".fmu.part")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(p for p in work.rglob("*") if p.is_file()):
                zf.write(f, f.relative_to(work).as_posix())
        os.replace(tmp, out)
    return ExportedFilter(out, ident, fmi_version, form, obj, [v.name for v in form.inputs],
                          [v.name for v in form.parameters], [v.name for v in form.outputs], form.engine,
                          {"token": token, "n_theta": len(form.parameters)})


@functools.cache
def _exporter_fingerprint() -> str:
    from testbed.fmi import packaging

    common = _common_dir()
    files = [Path(__file__), Path(__file__).parent / "csrc" / "filter_model.c", Path(packaging.__file__),
             *(common / f for f in (*_CORE_H, "tb_core.c", *_WRAPPER.values()))]
    return hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()


def cached_fmu(obj, *, fmi_version: int = 2, step_size: float = 0.01) -> Path:
    """The FMU of ``obj``, exported once into the cache (``$TESTBED_CACHE/filter-fmus/``) and reused.

    The key hashes the C form (source, variables, layout), the FMI version, the step, the testbed version
    and the exporter's own sources, so an edited block (or exporter) is exported again and an unchanged one
    is not.  Used by the filter kinds' ``fmu = true`` (run a campaign's filter as its FMU).

    Parameters
    ----------
    obj : object with ``c_form(step_size=...)``, or CForm
        The block, filter or form to export.
    fmi_version : {2, 3}, optional
        The FMI version.
    step_size : float, optional
        The communication step the block is designed for [s] (see :func:`export_fmu`).

    Returns
    -------
    pathlib.Path
        The cached ``.fmu`` file.

    Raises
    ------
    ExportError
        When ``obj`` has no C form, or the export fails.
    """
    from testbed.native.compiler import cache_root

    form = form_of(obj, step_size)
    key = "|".join([form.key(), str(fmi_version), repr(step_size), __version__, _exporter_fingerprint()])
    digest = hashlib.sha256(key.encode()).hexdigest()[:20]
    target = cache_root() / "filter-fmus" / f"{model_identifier(form.name)}_{digest}.fmu"
    from testbed.native import cache

    if not target.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            ex = export_fmu(form, Path(tmp) / target.name, fmi_version=fmi_version, step_size=step_size)
            os.replace(ex.path, target)  # atomic: concurrent exporters of the same block are harmless
        cache.added(target)
    else:
        cache.touch(target)
    return target


__all__ = ["ExportedFilter", "cached_fmu", "export_fmu", "form_of", "model_identifier"]
