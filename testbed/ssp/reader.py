"""Reading SSP 1.0 (System Structure and Parameterization): an ``.ssp`` archive or an unpacked folder.

What is read (SSP 1.0, ``SystemStructure.ssd``):

* the system's components (FMUs named by ``source``, relative to the SSP root), with their connectors (kind,
  type, unit);
* the system's own connectors (``input`` / ``output``: the ports of the system as one block);
* connections, with an optional ``ssc:LinearTransformation`` (``end = factor * start + offset``), and the
  unit conversion implied by the ``ssd:Units`` definitions when the two ends name different units of the
  same dimension;
* parameter bindings of a component or of the system: inline ``ssv:ParameterSet`` and ``.ssv`` files named
  by ``source``; in a system-level binding the names are ``<component>.<variable>`` (``prefix`` honoured);
* ``ssd:DefaultExperiment`` (start and stop time), and the step size and master method of this project's
  annotation ``org.testbed.simulation`` (written by ``testbed export-ssp``), else none.

Refused with the reason: nested systems, signal dictionaries, parameter mappings (``.ssm``), components that
are not FMUs, connections of non-numeric types.

Every XML document is parsed with entity resolution, DTD loading and network access off, and a document that
declares a DOCTYPE is refused (as :func:`testbed.fmi.archive.check_model_description_xml` does for model
descriptions).  The parsed tree is then validated against the SSP 1.0 XML schemas that fmpy ships
(``fmpy.ssp.ssd.validate_tree``) and parameter sets are decoded by fmpy's own ``ssv`` reader; what fmpy's
``read_ssd`` does not do (unpacked folders, connector types and units, the default experiment, safe parsing)
is done here.
"""

from __future__ import annotations

import hashlib
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from testbed.core.errors import ConfigurationError

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
#: annotation type of this project's simulation settings in an SSD
ANNOTATION = "org.testbed.simulation"
TB_NS = "https://testbed.invalid/ssp/simulation"

_TYPES = ("Real", "Integer", "Boolean", "Enumeration", "String", "Binary")


@dataclass(frozen=True)
class Unit:
    """An ``ssc:Unit``: SI base-unit exponents and ``value_SI = factor * value + offset``.

    Parameters
    ----------
    name : str
        The unit's name.
    exponents : tuple of (str, int)
        Exponent of each SI base unit (``("m", 1), ("s", -1)``).
    factor, offset : float
        The conversion to SI.
    """

    name: str
    exponents: tuple[tuple[str, int], ...]
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Connector:
    """A connector of the system or of a component.

    Parameters
    ----------
    name : str
        The connector's name (an FMU variable for a component).
    kind : str
        ``input``, ``output``, ``parameter`` ...
    type : str
        The value type (``Real``, ``Integer``, ``Boolean`` ...).
    unit : str, optional
        Its unit (a name of the SSP's units).
    """

    name: str
    kind: str
    type: str = "Real"
    unit: str | None = None


@dataclass
class Component:
    """A component of the system: an FMU and the start values its parameter bindings give.

    Parameters
    ----------
    name : str
        The component's name.
    source : str
        Its ``source`` attribute (the FMU inside the SSP).
    path : Path
        The FMU file.
    connectors : list of Connector
        Its connectors.
    parameters : dict
        Start values by variable name, from the parameter bindings.
    """

    name: str
    source: str
    path: Path
    connectors: list[Connector]
    parameters: dict[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """``start -> end``; an element of None is the system itself. ``end = factor * start + offset``.

    Parameters
    ----------
    start_element, end_element : str or None
        The components (None: the system's own connector).
    start_connector, end_connector : str
        The connectors.
    factor, offset : float
        The linear transformation (unit conversion) of the connection.
    """

    start_element: str | None
    start_connector: str
    end_element: str | None
    end_connector: str
    factor: float = 1.0
    offset: float = 0.0

    def label(self) -> str:
        """``element.connector -> element.connector`` for messages."""
        a = f"{self.start_element}.{self.start_connector}" if self.start_element else self.start_connector
        b = f"{self.end_element}.{self.end_connector}" if self.end_element else self.end_connector
        return f"{a} -> {b}"


@dataclass
class SystemStructure:
    """A parsed SSP: its root folder (unpacked), the system and its settings.

    Parameters
    ----------
    name : str
        The SSP's file or folder name.
    root : Path
        The unpacked folder.
    system_name : str
        The system's name.
    components : list of Component
        Its components.
    connectors : list of Connector
        The system's own connectors.
    connections : list of Connection
        Its connections.
    units : dict of str to Unit
        The units the SSP defines.
    start_time, stop_time, step_size : float, optional
        The default experiment and the communication step [s], when given.
    method : str, optional
        The master algorithm the SSP's annotation names (``gauss-seidel``, ``jacobi``).
    """

    name: str
    root: Path
    system_name: str
    components: list[Component]
    connectors: list[Connector]
    connections: list[Connection]
    units: dict[str, Unit]
    start_time: float | None = None
    stop_time: float | None = None
    step_size: float | None = None
    method: str | None = None

    def component(self, name: str) -> Component:
        """The component called ``name``.

        Parameters
        ----------
        name : str
            Component name.

        Returns
        -------
        Component
        """
        for c in self.components:
            if c.name == name:
                return c
        raise ConfigurationError(f"SSP {self.name!r}: no component {name!r}; components are "
                                 f"{[c.name for c in self.components]}")


def _parser():
    from lxml import etree

    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                           huge_tree=False)


def parse_xml(data: bytes, what: str):
    """Parse an SSP document safely (see the module docstring); a DOCTYPE is refused.

    Parameters
    ----------
    data : bytes
        The document.
    what : str
        What it is, for messages.
    """
    from lxml import etree

    try:
        root = etree.fromstring(data, _parser())
    except etree.XMLSyntaxError as exc:
        raise ConfigurationError(f"{what} is not well-formed XML: {exc}") from None
    doc = root.getroottree().docinfo
    if doc.doctype or doc.internalDTD is not None or doc.externalDTD is not None:
        raise ConfigurationError(f"{what} declares a DOCTYPE; an SSP document has none (refused: entity expansion "
                                 "and external references)")
    return root


def _validate(root, schema: str, what: str) -> None:
    from fmpy.ssp.ssd import validate_tree

    try:
        validate_tree(root, schema)
    except Exception as exc:  # noqa: BLE001 - fmpy raises a plain Exception with the schema messages
        raise ConfigurationError(f"{what} is not valid SSP 1.0: {exc}") from None


def is_ssp(path: str | Path) -> bool:
    """Whether ``path`` is an ``.ssp`` file or a folder holding ``SystemStructure.ssd``.

    Parameters
    ----------
    path : str or Path
        A file or folder.
    """
    p = Path(path)
    return (p.is_file() and p.suffix.lower() == ".ssp") or (p.is_dir() and (p / "SystemStructure.ssd").is_file())


def unpacked_root(path: str | Path) -> Path:
    """The folder of an SSP: the folder itself, or an ``.ssp`` archive unpacked once into the build cache.

    The archive is checked as an FMU is (no member outside the folder, no links, size and ratio limits:
    :func:`testbed.fmi.archive.check_members`) and unpacked under a key that hashes its content.

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` archive or folder.
    """
    from testbed.fmi.archive import check_members
    from testbed.native.compiler import cache_root

    p = Path(path)
    if p.is_dir():
        if not (p / "SystemStructure.ssd").is_file():
            raise ConfigurationError(f"SSP folder {str(p)!r} has no SystemStructure.ssd")
        return p.resolve()
    if not p.is_file():
        raise ConfigurationError(f"SSP {str(p)!r} does not exist")
    if not zipfile.is_zipfile(p):
        raise ConfigurationError(f"SSP {str(p)!r} is not a zip archive (an .ssp file is one)")
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:20]
    dest = cache_root() / "ssp" / f"{p.stem}_{digest}"
    if (dest / "SystemStructure.ssd").is_file():
        from testbed.native import cache

        cache.touch(dest)
        return dest
    import tempfile

    dest.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(p) as zf:
        check_members(p, zf)
        if "SystemStructure.ssd" not in zf.namelist():
            raise ConfigurationError(f"SSP {str(p)!r} has no SystemStructure.ssd")
        with tempfile.TemporaryDirectory(dir=dest.parent) as tmp:
            zf.extractall(tmp)
            try:
                os.replace(tmp, dest)  # atomic: a concurrent reader sees the whole folder or none
            except OSError:
                if not (dest / "SystemStructure.ssd").is_file():
                    raise
            os.makedirs(tmp, exist_ok=True)  # TemporaryDirectory removes its own folder
    from testbed.native import cache

    cache.added(dest)
    return dest


def _inside(root: Path, rel: str, what: str) -> Path:
    if not rel or "\\" in rel or rel.startswith("/") or ":" in rel.split("/")[0] or ".." in Path(rel).parts:
        raise ConfigurationError(f"{what}: source {rel!r} must be a path inside the SSP (no '..', no URI)")
    p = (root / rel).resolve()
    if not p.is_relative_to(root.resolve()):
        raise ConfigurationError(f"{what}: source {rel!r} leaves the SSP folder")
    if not p.is_file():
        raise ConfigurationError(f"{what}: {rel!r} is not in the SSP")
    return p


def _float(text, what: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ConfigurationError(f"{what}: {text!r} is not finite")
    return v


def _connectors(el, what: str) -> list[Connector]:
    out = []
    for c in el.findall("ssd:Connectors/ssd:Connector", NS):
        typ, unit = "Real", None
        for t in _TYPES:
            te = c.find(f"ssc:{t}", NS)
            if te is not None:
                typ, unit = t, te.get("unit")
                break
        out.append(Connector(c.get("name"), c.get("kind"), typ, unit))
    names = [c.name for c in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigurationError(f"{what}: connectors {dup} are declared twice")
    return out


def _parameter_value(p) -> object:
    """A decoded fmpy ``Parameter`` as a Python value for FMU start values."""
    what = f"parameter {p.name!r}"
    if p.value is None:
        raise ConfigurationError(f"{what}: no value")
    if p.type == "Real":
        return _float(p.value, what)
    if p.type in ("Integer", "Enumeration"):
        try:
            return int(p.value)
        except ValueError:
            raise ConfigurationError(f"{what}: {p.value!r} is not an integer") from None
    if p.type == "Boolean":
        if p.value not in ("true", "false", "1", "0"):
            raise ConfigurationError(f"{what}: {p.value!r} is not a Boolean (true/false)")
        return p.value in ("true", "1")
    return p.value  # String, Binary (hex digits)


def _parameter_set(el, what: str, units: dict[str, Unit]) -> dict[str, object]:
    from fmpy.ssp.ssd import _get_parameter_set

    ps = _get_parameter_set(el)
    out = {}
    for p in ps.parameters:
        if p.type is None:
            raise ConfigurationError(f"{what}: parameter {p.name!r} has no value of a known type")
        v = _parameter_value(p)
        if p.type == "Real" and p.unit:
            # a value given in another unit than the variable's is the SSP tool's to convert: state it
            u = units.get(p.unit)
            if u is not None and (u.factor != 1.0 or u.offset != 0.0):
                raise ConfigurationError(f"{what}: parameter {p.name!r} is given in {p.unit!r} (factor "
                                         f"{u.factor:g}); give parameter values in the variable's own unit")
        out[p.name] = v
    return out


def _bindings(el, root: Path, what: str, units: dict[str, Unit]) -> list[tuple[str, dict[str, object]]]:
    """``(prefix, {name: value})`` of each parameter binding of an element."""
    out = []
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        if b.findall("ssd:ParameterMapping", NS):
            raise ConfigurationError(f"{what}: parameter mappings (.ssm) are not supported; give the values "
                                     "under the variables' own names")
        typ = b.get("type", "application/x-ssp-parameter-set")
        if typ != "application/x-ssp-parameter-set":
            raise ConfigurationError(f"{what}: parameter binding of type {typ!r}; only SSP parameter sets "
                                     "(application/x-ssp-parameter-set) are read")
        prefix = b.get("prefix", "")
        values: dict[str, object] = {}
        src = b.get("source")
        if src is not None:
            f = _inside(root, src, f"{what}: parameter binding")
            ssv = parse_xml(f.read_bytes(), f"{what}: {src}")
            _validate(ssv, "SystemStructureParameterValues.xsd", f"{what}: {src}")
            values.update(_parameter_set(ssv, f"{what}: {src}", units))
        for s in b.findall("ssd:ParameterValues/ssv:ParameterSet", NS):
            values.update(_parameter_set(s, f"{what}: inline parameter set", units))
        out.append((prefix, values))
    return out


def _annotation(root) -> tuple[float | None, str | None]:
    for a in root.findall("ssd:Annotations/ssc:Annotation", NS) + root.findall(
            "ssd:System/ssd:Annotations/ssc:Annotation", NS):
        if a.get("type") == ANNOTATION:
            for s in a:
                if str(s.tag).endswith("Simulation"):
                    h = s.get("stepSize")
                    return (_float(h, f"annotation {ANNOTATION} stepSize") if h else None), s.get("method")
    return None, None


def read_ssp(path: str | Path) -> SystemStructure:
    """Parse an SSP (``.ssp`` archive or unpacked folder).

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` archive or folder.

    Raises
    ------
    ConfigurationError
        On unsafe or invalid XML, a missing FMU, a connection to an unknown connector, units of different
        dimensions on one connection, or a construct that is not supported (see the module docstring).
    """
    root_dir = unpacked_root(path)
    name = Path(path).name
    what = f"SSP {name!r}"
    doc = parse_xml((root_dir / "SystemStructure.ssd").read_bytes(), f"{what}: SystemStructure.ssd")
    _validate(doc, "SystemStructureDescription.xsd", f"{what}: SystemStructure.ssd")
    units: dict[str, Unit] = {}
    for u in doc.findall("ssd:Units/ssc:Unit", NS):
        bu = u.find("ssc:BaseUnit", NS)
        attrs = dict(bu.attrib) if bu is not None else {}
        exps = tuple(sorted((k, int(v)) for k, v in attrs.items() if k not in ("factor", "offset") and int(v)))
        units[u.get("name")] = Unit(u.get("name"), exps, _float(attrs.get("factor", 1.0), f"unit {u.get('name')}"),
                                    _float(attrs.get("offset", 0.0), f"unit {u.get('name')}"))
    system = doc.find("ssd:System", NS)
    sys_name = system.get("name")
    if system.findall("ssd:Elements/ssd:System", NS):
        raise ConfigurationError(f"{what}: nested systems are not supported; flatten the system")
    if system.findall("ssd:Elements/ssd:SignalDictionaryReference", NS) or system.findall(
            "ssd:SignalDictionaries", NS):
        raise ConfigurationError(f"{what}: signal dictionaries are not supported")
    components = []
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        cname = c.get("name")
        cwhat = f"{what}: component {cname!r}"
        typ = c.get("type", "application/x-fmu-sharedlibrary")
        if typ != "application/x-fmu-sharedlibrary":
            raise ConfigurationError(f"{cwhat}: type {typ!r}; only FMUs (application/x-fmu-sharedlibrary) run")
        if c.get("implementation") not in (None, "any", "CoSimulation", "ModelExchange"):
            raise ConfigurationError(f"{cwhat}: implementation {c.get('implementation')!r} is not known")
        src = c.get("source")
        comp = Component(cname, src, _inside(root_dir, src, cwhat), _connectors(c, cwhat))
        for prefix, values in _bindings(c, root_dir, cwhat, units):
            for k, v in values.items():
                comp.parameters[k.removeprefix(prefix) if prefix else k] = v
        components.append(comp)
    names = [c.name for c in components]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigurationError(f"{what}: components {dup} are declared twice")
    by_name = {c.name: c for c in components}
    for prefix, values in _bindings(system, root_dir, f"{what}: system {sys_name!r}", units):
        for k, v in values.items():
            full = f"{prefix}{k}" if prefix else k
            comp_name, sep, var = full.partition(".")
            if not sep or comp_name not in by_name:
                raise ConfigurationError(f"{what}: system parameter {full!r} must be named '<component>.<variable>' "
                                         f"with a component of {sorted(by_name)}")
            by_name[comp_name].parameters[var] = v
    sys_connectors = _connectors(system, f"{what}: system {sys_name!r}")
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        factor, offset = 1.0, 0.0
        lt = c.find("ssc:LinearTransformation", NS)
        if lt is not None:
            factor = _float(lt.get("factor", 1.0), f"{what}: linear transformation factor")
            offset = _float(lt.get("offset", 0.0), f"{what}: linear transformation offset")
        for t in ("BooleanMappingTransformation", "IntegerMappingTransformation",
                  "EnumerationMappingTransformation"):
            if c.find(f"ssc:{t}", NS) is not None:
                raise ConfigurationError(f"{what}: connection {c.get('startConnector')} -> {c.get('endConnector')}: "
                                         f"{t} is not supported")
        conn = Connection(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                          c.get("endConnector"), factor, offset)
        for el, cn in ((conn.start_element, conn.start_connector), (conn.end_element, conn.end_connector)):
            pool = sys_connectors if el is None else (by_name[el].connectors if el in by_name else None)
            if pool is None:
                raise ConfigurationError(f"{what}: connection {conn.label()} names element {el!r}, which is not a "
                                         f"component ({sorted(by_name)})")
            if pool and cn not in {x.name for x in pool}:
                raise ConfigurationError(f"{what}: connection {conn.label()}: {el or sys_name!r} declares no "
                                         f"connector {cn!r}")
        connections.append(conn)
    start = stop = None
    de = doc.find("ssd:DefaultExperiment", NS)
    if de is not None:
        if de.get("startTime") is not None:
            start = _float(de.get("startTime"), f"{what}: DefaultExperiment startTime")
        if de.get("stopTime") is not None:
            stop = _float(de.get("stopTime"), f"{what}: DefaultExperiment stopTime")
    h, method = _annotation(doc)
    return SystemStructure(doc.get("name"), root_dir, sys_name, components, sys_connectors, connections, units,
                           start, stop, h, method)


def conversion(units: dict[str, Unit], src: str | None, dst: str | None, what: str) -> tuple[float, float] | None:
    """``(factor, offset)`` with ``value_dst = factor * value_src + offset``, or None when no conversion is needed.

    Parameters
    ----------
    units : dict of str to Unit
        The SSP's units.
    src, dst : str or None
        The units of the start and of the end.
    what : str
        The connection, for messages.

    Raises
    ------
    ConfigurationError
        When both units are given, differ, and are not both defined with the same dimension.
    """
    if not src or not dst or src == dst:
        return None
    a, b = units.get(src), units.get(dst)
    if a is None or b is None:
        missing = [u for u, d in ((src, a), (dst, b)) if d is None]
        raise ConfigurationError(f"{what}: units {src!r} and {dst!r} differ and {missing} have no ssc:Unit "
                                 "definition to convert with")
    if a.exponents != b.exponents:
        raise ConfigurationError(f"{what}: unit {src!r} cannot be converted to {dst!r} (different dimensions)")
    # v_SI = fa va + oa = fb vb + ob
    return a.factor / b.factor, (a.offset - b.offset) / b.factor
