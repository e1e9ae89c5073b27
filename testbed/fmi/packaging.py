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
    """SI base-unit exponents of a unit like ``"rad/s2"``, ``"kg.m2"``, ``"N.s/m"``.

    Parameters
    ----------
    unit : str
        The unit: factors of ``m``, ``s``, ``kg``, ``rad``, ``K``, ``N``, ``Pa`` or ``1``, each with an optional
        integer exponent, joined by ``.``, with at most one ``/``.

    Returns
    -------
    dict of str to int or None
        Base unit -> exponent (zero exponents dropped; ``{}`` for ``"1"``); None when a factor is unknown.
    """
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
    """A float as written in XML and C: round-trips exactly.

    Parameters
    ----------
    x : float
        The value.

    Returns
    -------
    str
        ``repr(float(x))``.
    """
    return repr(float(x))


def c_string(s: str) -> str:
    """A C string literal (backslashes and double quotes escaped).

    Parameters
    ----------
    s : str
        The text.

    Returns
    -------
    str
        The literal, with its quotes.
    """
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_array(ctype: str, name: str, values: Sequence[str], n: int | None = None) -> str:
    """``static const ctype name[n] = {...};`` (size at least 1: C has no empty arrays).

    Parameters
    ----------
    ctype : str
        The C element type.
    name : str
        The array's name.
    values : sequence of str
        The elements as C literals; none gives ``{0}``.
    n : int, optional
        The declared size; default ``len(values)``.

    Returns
    -------
    str
        The declaration, with a newline.
    """
    n = len(values) if n is None else n
    return f"static const {ctype} {name}[{max(n, 1)}] = {{{', '.join(values) if values else '0'}}};\n"


def add_unit_definitions(root: ET.Element, units: Sequence[str]) -> None:
    """Add ``<UnitDefinitions>``: each unit with its SI base-unit exponents, angles with a degree display unit.

    Parameters
    ----------
    root : xml.etree.ElementTree.Element
        The ``<fmiModelDescription>`` element.
    units : sequence of str
        The units of the variables; empty ones are skipped, and nothing is added when none is left.
    """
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
    """Add a float variable: ``<ScalarVariable ...><Real .../>`` (FMI 2.0) or ``<Float64 .../>`` (FMI 3.0).

    Parameters
    ----------
    model_variables : xml.etree.ElementTree.Element
        The ``<ModelVariables>`` element.
    fmi_version : {2, 3}
        The FMI version.
    attrs : dict of str to str
        The variable's attributes (``name``, ``valueReference``, ``causality``, ...).
    type_attrs : dict of str to str
        The attributes of the type element (``unit``, ``start``, ...), merged into ``attrs`` for FMI 3.0.
    """
    if fmi_version == 2:
        ET.SubElement(ET.SubElement(model_variables, "ScalarVariable", attrs), "Real", type_attrs)
    else:
        ET.SubElement(model_variables, "Float64", {**attrs, **type_attrs})


def add_source_files(interface: ET.Element, sources: Sequence[str]) -> None:
    """FMI 2.0: add ``<SourceFiles>`` to the ``<CoSimulation>`` / ``<ModelExchange>`` element.

    That is where FMI 2.0 tools, fmpy's ``build_platform_binary`` among them, find the C files; FMI 3.0 uses the
    build description.

    Parameters
    ----------
    interface : xml.etree.ElementTree.Element
        The ``<CoSimulation>`` or ``<ModelExchange>`` element.
    sources : sequence of str
        The C files, relative to ``sources/``.
    """
    sf = ET.SubElement(interface, "SourceFiles")
    for s in sources:
        ET.SubElement(sf, "File", name=s)


def build_description(ident: str, sources: Sequence[str]) -> bytes:
    """``sources/buildDescription.xml`` (FMI 3.0 format, also read by fmpy for FMI 2.0 FMUs).

    Parameters
    ----------
    ident : str
        The model identifier.
    sources : sequence of str
        The C files (C99), relative to ``sources/``; the C math library is linked.

    Returns
    -------
    bytes
        The XML document, UTF-8.
    """
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=ident)
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for s in sources:
        ET.SubElement(sfs, "SourceFile", name=s)
    ET.SubElement(bc, "Library", name="m", external="true", description="C math library (libm; not on Windows)")
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def fmi_headers(error: type[TestbedError] = TestbedError) -> Path:
    """fmpy's folder of the FMI 2 and 3 headers.

    Parameters
    ----------
    error : type, optional
        The :class:`TestbedError` subclass raised, naming the folder, when the headers are not there.

    Returns
    -------
    pathlib.Path
        The folder holding ``fmi2Functions.h`` and ``fmi3Functions.h``.
    """
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file() or not (d / "fmi3Functions.h").is_file():
        raise error(f"FMI headers not found in {d} (expected fmpy's c-code folder)")
    return d


def platform_dirs(fmi_version: int, error: type[TestbedError] = TestbedError) -> tuple[str, str]:
    """The ``binaries/`` subfolder and shared-library extension of this platform for an FMI version.

    Parameters
    ----------
    fmi_version : {2, 3}
        The FMI version (2: fmpy's platform, ``linux64``; 3: its platform tuple, ``x86_64-linux``).
    error : type, optional
        The :class:`TestbedError` subclass raised on a platform other than Linux or macOS.

    Returns
    -------
    tuple of str
        ``(subfolder, extension)``, e.g. ``("x86_64-linux", ".so")``.
    """
    import fmpy

    if fmpy.system not in ("linux", "darwin"):
        raise error(f"building FMU binaries with gcc is supported on Linux and macOS, not {fmpy.system!r}; "
                    "the sources/ folder builds with fmpy.build.build_platform_binary")
    return (fmpy.platform if fmi_version == 2 else fmpy.platform_tuple), fmpy.sharedLibraryExtension
