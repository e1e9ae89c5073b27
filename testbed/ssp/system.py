"""An SSP system as a block: its components as FMU blocks, its connections, its connectors as ports."""

from __future__ import annotations

from pathlib import Path

from testbed.blocks.basic import SisoBlock
from testbed.blocks.diagram_block import DiagramBlock, Exposed
from testbed.core.diagram import Diagram
from testbed.core.errors import ConfigurationError
from testbed.ssp.reader import SystemStructure, conversion, read_ssp


class Affine(SisoBlock):
    """``y = factor * u + offset``: a connection's linear transformation or unit conversion.

    Parameters
    ----------
    factor : float
        The gain [unit of ``y`` per unit of ``u``].
    offset : float
        The offset [unit of ``y``].
    """

    def __init__(self, name: str, factor: float, offset: float, unit: str = "", out_unit: str | None = None) -> None:
        super().__init__(name, unit, out_unit=out_unit)
        self.factor, self.offset = float(factor), float(offset)
        f, o = self.factor, self.offset
        self.output = lambda t, u: f * u + o  # type: ignore[method-assign]


def _fmu_block(comp, overrides: dict, name: str):
    from testbed.blocks.fmu_block import FMUBlock
    from testbed.fmi.archive import read_fmu

    md = read_fmu(comp.path).md
    by_name = {v.name: v for v in md.modelVariables}
    start = {**comp.parameters, **overrides}
    unknown = sorted(k for k in start if k not in by_name)
    if unknown:
        raise ConfigurationError(f"SSP {name!r}: component {comp.name!r}: parameters {unknown} are not variables of "
                                 f"{comp.path.name!r}")
    for c in comp.connectors:
        if c.name not in by_name:
            raise ConfigurationError(f"SSP {name!r}: component {comp.name!r}: connector {c.name!r} is not a variable "
                                     f"of {comp.path.name!r}")
    from testbed.blocks.fmu_block import _is_port_type

    inputs = [v.name for v in md.modelVariables if v.causality == "input" and _is_port_type(v)]
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and _is_port_type(v)]
    for c in comp.connectors:
        if c.kind == "output" and c.name not in outputs:
            outputs.append(c.name)  # a local or state variable made visible by the SSP
        if c.kind in ("input", "parameter") and c.name not in inputs and c.kind == "input":
            inputs.append(c.name)
    return FMUBlock(comp.name, comp.path, inputs=inputs, outputs=outputs, start_values=start)


def _unit_of(ssp: SystemStructure, element: str | None, connector: str, blocks: dict, kind: str) -> str | None:
    pool = ssp.connectors if element is None else ssp.component(element).connectors
    for c in pool:
        if c.name == connector and c.unit:
            return c.unit
    if element is None:
        return None
    blk = blocks[element]
    ports = blk.outputs if kind == "out" else blk.inputs
    for p in ports:
        if p.name == connector:
            return p.unit or None
    return None


def system_block(name: str, ssp: SystemStructure | str | Path, *, method: str | None = None,
                 parameters: dict | None = None, record_inner: bool = True,
                 step_size: float | None = None) -> DiagramBlock:
    """The :class:`~testbed.blocks.diagram_block.DiagramBlock` of an SSP.

    Parameters
    ----------
    name : str
        Block name.
    ssp : SystemStructure or path
        A parsed SSP or the path of one (``.ssp`` or an unpacked folder).
    method : {"gauss-seidel", "jacobi"}, optional
        Inner evaluation order; default the SSP's own annotation, else Gauss-Seidel.
    parameters : dict, optional
        ``{"<component>.<variable>": value}``: start values over the SSP's parameter bindings.
    record_inner : bool
        Expose every component output as ``<component>.<port>``.
    step_size : float, optional
        The block's step.

    Raises
    ------
    ConfigurationError
        A parameter or connector naming no variable of its FMU, units that cannot be converted, a connection
        from a system input straight to a system output.
    """
    if not isinstance(ssp, SystemStructure):
        ssp = read_ssp(ssp)
    over: dict[str, dict] = {}
    for k, v in (parameters or {}).items():
        comp, sep, var = k.partition(".")
        if not sep:
            raise ConfigurationError(f"block {name!r}: parameter {k!r} must be named '<component>.<variable>'")
        ssp.component(comp)
        over.setdefault(comp, {})[var] = v
    d = Diagram()
    blocks = {}
    for comp in ssp.components:
        if comp.name.startswith("_") or "." in comp.name:
            raise ConfigurationError(f"SSP {ssp.name!r}: component name {comp.name!r} must not start with '_' or hold "
                                     "a '.'")
        blocks[comp.name] = d.add(_fmu_block(comp, over.get(comp.name, {}), ssp.name))
    ins: dict[str, list[str]] = {}
    outs: dict[str, str] = {}
    k = 0
    for conn in ssp.connections:
        what = f"SSP {ssp.name!r}: connection {conn.label()}"
        if conn.start_element is None and conn.end_element is None:
            raise ConfigurationError(f"{what}: a system input wired straight to a system output is not supported")
        if conn.start_element is None:
            ins.setdefault(conn.start_connector, [])
        src_unit = _unit_of(ssp, conn.start_element, conn.start_connector, blocks, "out")
        dst_unit = _unit_of(ssp, conn.end_element, conn.end_connector, blocks, "in")
        conv = conversion(ssp.units, src_unit, dst_unit, what)
        factor, offset = conn.factor, conn.offset
        if conv is not None:
            # SSP: the linear transformation maps the start value to the end connector's unit
            if (factor, offset) == (1.0, 0.0):
                factor, offset = conv
        needs = (factor, offset) != (1.0, 0.0) or (src_unit and dst_unit and src_unit != dst_unit)
        if conn.start_element is None:
            if needs:
                k += 1
                a = d.add(Affine(f"_conv{k}", factor, offset, unit=src_unit or "", out_unit=dst_unit or ""))
                ins[conn.start_connector].append(f"{a.name}.u")
                d.connect(f"{a.name}.y", f"{conn.end_element}.{conn.end_connector}", check_units=False)
            else:
                ins[conn.start_connector].append(f"{conn.end_element}.{conn.end_connector}")
            continue
        src = f"{conn.start_element}.{conn.start_connector}"
        if needs:
            k += 1
            a = d.add(Affine(f"_conv{k}", factor, offset, unit=src_unit or "", out_unit=dst_unit or ""))
            d.connect(src, f"{a.name}.u", check_units=False)
            src = f"{a.name}.y"
        if conn.end_element is None:
            if conn.end_connector in outs:
                raise ConfigurationError(f"{what}: system output {conn.end_connector!r} has two sources")
            outs[conn.end_connector] = src
            continue
        d.connect(src, f"{conn.end_element}.{conn.end_connector}", check_units=not needs)
    units = {c.name: c.unit for c in ssp.connectors}
    exposed_in = [Exposed(c.name, tuple(ins.get(c.name, ())), units.get(c.name))
                  for c in ssp.connectors if c.kind == "input" and ins.get(c.name)]
    unfed = [c.name for c in ssp.connectors if c.kind == "output" and c.name not in outs]
    if unfed:
        raise ConfigurationError(f"SSP {ssp.name!r}: system outputs {unfed} are connected to nothing")
    exposed_out = [Exposed(c.name, (outs[c.name],), units.get(c.name)) for c in ssp.connectors if c.kind == "output"]
    m = method or ssp.method or "gauss-seidel"
    return DiagramBlock(name, d, exposed_in, exposed_out, record_inner=record_inner, method=m, step_size=step_size)
