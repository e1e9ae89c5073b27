"""Pieces shared by the two FMU writers (the plant FMUs of :mod:`testbed.fmubuild` and the filter FMUs of
:mod:`testbed.export`): C literals for generated config headers, SI base units for model descriptions,
and the build description that lets users rebuild an FMU from its ``sources/``."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from testbed.core.errors import TestbedError

_BASE = {
    "m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "rad": {"rad": 1}, "K": {"K": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2}, "1": {},
}


def base_unit(unit: str) -> dict[str, int] | None:
    """SI base-unit exponents of units like ``"rad/s2"``, ``"kg.m2"``, ``"N.s/m"``; None if unknown."""
    num, _, den = unit.partition("/")
    exps: dict[str, int] = {}
    for sign, part in ((1, num), (-1, den)):
        if not part:
            continue
        for tok in part.split("."):
            m = re.fullmatch(r"([A-Za-z]+|1)(-?\d+)?", tok)
            if not m or m.group(1) not in _BASE:
                return None
            e = int(m.group(2) or 1) * sign
            for k, v in _BASE[m.group(1)].items():
                exps[k] = exps.get(k, 0) + v * e
    return {k: v for k, v in exps.items() if v != 0}


def real_literal(x: float) -> str:
    """A float as written in XML and C: round-trips exactly."""
    return repr(float(x))


def c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_array(ctype: str, name: str, values: Sequence[str], n: int | None = None) -> str:
    """``static const ctype name[n] = {...};`` (size at least 1: C has no empty arrays)."""
    n = len(values) if n is None else n
    return f"static const {ctype} {name}[{max(n, 1)}] = {{{', '.join(values) if values else '0'}}};\n"


def add_unit_definitions(root: ET.Element, units: Sequence[str]) -> None:
    """``<UnitDefinitions>``: each unit with its SI base-unit exponents, angles with a degree display unit."""
    units = sorted(set(u for u in units if u))
    if not units:
        return
    ud = ET.SubElement(root, "UnitDefinitions")
    for u in units:
        ue = ET.SubElement(ud, "Unit", name=u)
        base = base_unit(u)
        if base:
            ET.SubElement(ue, "BaseUnit", {k: str(e) for k, e in base.items()})
        if u in ("rad", "rad/s"):
            ET.SubElement(ue, "DisplayUnit", name=u.replace("rad", "deg"), factor=real_literal(180.0 / math.pi))


def add_float_variable(model_variables: ET.Element, fmi_version: int, attrs: dict[str, str],
                       type_attrs: dict[str, str]) -> None:
    """A float variable: ``<ScalarVariable ...><Real .../>`` (FMI 2.0) or ``<Float64 .../>`` (FMI 3.0)."""
    if fmi_version == 2:
        ET.SubElement(ET.SubElement(model_variables, "ScalarVariable", attrs), "Real", type_attrs)
    else:
        ET.SubElement(model_variables, "Float64", {**attrs, **type_attrs})


def add_source_files(interface: ET.Element, sources: Sequence[str]) -> None:
    """FMI 2.0: ``<SourceFiles>`` of the ``<CoSimulation>`` / ``<ModelExchange>`` element (where FMI 2.0 tools,
    fmpy's ``build_platform_binary`` among them, find the C files; FMI 3.0 uses the build description)."""
    sf = ET.SubElement(interface, "SourceFiles")
    for s in sources:
        ET.SubElement(sf, "File", name=s)


def build_description(ident: str, sources: Sequence[str]) -> bytes:
    """``sources/buildDescription.xml`` (FMI 3.0 format, also read by fmpy for FMI 2.0 FMUs)."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=ident)
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for s in sources:
        ET.SubElement(sfs, "SourceFile", name=s)
    ET.SubElement(bc, "Library", name="m", external="true", description="C math library (libm; not on Windows)")
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def fmi_headers(error: type[TestbedError] = TestbedError) -> Path:
    """fmpy's folder of the FMI 2 and 3 headers (``error`` is raised, naming the folder, when it is not there)."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file() or not (d / "fmi3Functions.h").is_file():
        raise error(f"FMI headers not found in {d} (expected fmpy's c-code folder)")
    return d


def platform_dirs(fmi_version: int, error: type[TestbedError] = TestbedError) -> tuple[str, str]:
    """``(binaries/ subfolder, shared-library extension)`` of this platform for an FMI version."""
    import fmpy

    if fmpy.system not in ("linux", "darwin"):
        raise error(f"building FMU binaries with gcc is supported on Linux and macOS, not {fmpy.system!r}; "
                    "the sources/ folder builds with fmpy.build.build_platform_binary")
    return (fmpy.platform if fmi_version == 2 else fmpy.platform_tuple), fmpy.sharedLibraryExtension
