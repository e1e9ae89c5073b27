"""A diagram as one block (a subsystem): an SSP system in a campaign, a reusable group of FMUs.

The block's inputs feed inner input ports (an input may fan out), its outputs read inner output ports, and
(``record_inner``) every inner output is also an output of the block, named ``<inner block>.<port>``, so that
a campaign records the inside of the subsystem as ``<block>.<inner block>.<port>``.

Semantics at a communication point, the same as :class:`~testbed.core.simulator.Simulator` on the flat
diagram:

* ``"gauss-seidel"``: the inner ports are evaluated in :meth:`Diagram.port_order` whenever an output is read
  after the block's inputs (or the time) changed, so an inner chain with feedthrough adds no delay; the
  block's outputs depend at the same instant on the inputs that reach them through feedthrough (declared by
  :meth:`output_dependencies`, found on the inner graph);
* ``"jacobi"``: every inner output is read once per point with the inner inputs of the previous point, the
  inner inputs are set just before the inner blocks step; the block then has no direct feedthrough.

Inner blocks step at the block's own step (no inner multi-rate).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from testbed.core.block import Block, Port, RunContext
from testbed.core.diagram import Diagram, split_address
from testbed.core.errors import ConfigurationError


@dataclass(frozen=True)
class Exposed:
    """A port of the subsystem: ``name`` and the inner addresses it feeds (inputs) or reads (an output).

    Parameters
    ----------
    name : str
        The port's name on the block.
    targets : tuple of str
        Inner ``"block.port"`` addresses: every input it feeds, or the one output it reads.
    unit : str, optional
        The port's unit (default that of its targets).
    """

    name: str
    targets: tuple[str, ...]
    unit: str | None = None


class DiagramBlock(Block):
    """A :class:`Diagram` stepped as one block.

    Parameters
    ----------
    name : str
        Block name.
    diagram : Diagram
        The inner diagram (its blocks must not be used elsewhere).
    inputs : sequence of Exposed
        Each exposed input and the inner input addresses (``"blk.port"``) it feeds; those must not be
        connected inside.  The unit defaults to the first target's.
    outputs : sequence of Exposed
        Each exposed output and the one inner output address it reads.
    record_inner : bool
        Also expose every inner output as ``"<blk>.<port>"`` (blocks whose name starts with ``_`` excepted).
    method : {"gauss-seidel", "jacobi"}
        Inner evaluation order (see the module docstring).
    step_size : float, optional
        The block's step (also the inner blocks' step).
    """

    def __init__(self, name: str, diagram: Diagram, inputs: Sequence[Exposed] = (), outputs: Sequence[Exposed] = (),
                 *, record_inner: bool = True, method: str = "gauss-seidel", step_size: float | None = None) -> None:
        if method not in ("gauss-seidel", "jacobi"):
            raise ConfigurationError(f"block {name!r}: method must be 'gauss-seidel' or 'jacobi', got {method!r}")
        self.diagram, self.method = diagram, method
        fed = {(c.dst_block, c.dst_port) for c in diagram.connections}
        in_ports, self._in_targets = [], []
        for e in inputs:
            if not e.targets:
                raise ConfigurationError(f"block {name!r}: exposed input {e.name!r} feeds nothing")
            tg = []
            for addr in e.targets:
                b, p = split_address(addr)
                blk = diagram.block(b)
                port = blk.inputs[blk.input_index(p)]
                if (b, p) in fed:
                    raise ConfigurationError(f"block {name!r}: exposed input {e.name!r} feeds {addr}, which is "
                                             "already connected inside")
                tg.append((b, blk.input_index(p), port))
            first = tg[0][2]
            for _, _, port in tg[1:]:
                if port.shape != first.shape:
                    raise ConfigurationError(f"block {name!r}: exposed input {e.name!r} feeds ports of different "
                                             "shapes")
            in_ports.append(Port(e.name, e.unit if e.unit is not None else first.unit, first.start,
                                 first.description, type=first.type, shape=first.shape))
            self._in_targets.append(tg)
        out_ports, self._out_src = [], []
        for e in outputs:
            if len(e.targets) != 1:
                raise ConfigurationError(f"block {name!r}: exposed output {e.name!r} must read one inner output")
            b, p = split_address(e.targets[0])
            blk = diagram.block(b)
            j = blk.output_index(p)
            port = blk.outputs[j]
            out_ports.append(Port(e.name, e.unit if e.unit is not None else port.unit, 0.0, port.description,
                                  type=port.type, shape=port.shape))
            self._out_src.append((b, j))
        if record_inner:
            taken = {p.name for p in out_ports}
            for b, blk in diagram.blocks.items():
                if b.startswith("_"):
                    continue
                for j, port in enumerate(blk.outputs):
                    pname = f"{b}.{port.name}"
                    if pname in taken:
                        continue
                    out_ports.append(Port(pname, port.unit, 0.0, port.description, type=port.type, shape=port.shape))
                    self._out_src.append((b, j))
        super().__init__(name, in_ports, out_ports, step_size=step_size)
        self._layout()
        self._deps = self._find_dependencies()

    # -- layout --------------------------------------------------------------------------------
    def _layout(self) -> None:
        d = self.diagram
        self._slot: dict[tuple[str, int], int] = {}
        bus: list[float] = []
        for b, blk in d.blocks.items():
            for j, p in enumerate(blk.outputs):
                self._slot[(b, j)] = len(bus)
                bus.extend([0.0] * p.size)
        # the exposed inputs' values: one slot per element, read by the inner inputs they feed
        self._ext: list[int] = []
        ext_of: dict[tuple[str, int], int] = {}
        for i, tg in enumerate(self._in_targets):
            first = len(bus)
            bus.extend(self.inputs[i].starts())
            self._ext.extend(range(first, first + self.inputs[i].size))
            for b, k, _ in tg:
                ext_of[(b, k)] = first
        src_of = d.source_of()
        self._in_slot: dict[tuple[str, int], int] = {}
        for b, blk in d.blocks.items():
            for k, p in enumerate(blk.inputs):
                s = src_of.get((b, k))
                if s is not None:
                    self._in_slot[(b, k)] = self._slot[s]
                elif (b, k) in ext_of:
                    self._in_slot[(b, k)] = ext_of[(b, k)]
                else:
                    self._in_slot[(b, k)] = len(bus)
                    bus.extend(p.starts())
        self._bus0 = bus
        self._out_slots = []
        for b, j in self._out_src:
            s = self._slot[(b, j)]
            self._out_slots.extend(range(s, s + d.blocks[b].outputs[j].size))

    def _find_dependencies(self) -> dict[int, tuple[int, ...]]:
        if self.method == "jacobi":
            return {j: () for j in range(len(self.outputs))}
        d = self.diagram
        src_of = d.source_of()
        feeds: dict[tuple[str, int], list[tuple[str, int]]] = {}  # inner output -> inner inputs it feeds
        for (b, k), s in src_of.items():
            feeds.setdefault(s, []).append((b, k))
        deps_of = {b: blk.output_dependencies() for b, blk in d.blocks.items()}
        reach: list[set[tuple[str, int]]] = []
        for tg in self._in_targets:
            seen: set[tuple[str, int]] = set()  # inner outputs reached
            stack = [(b, k) for b, k, _ in tg]
            visited_in: set[tuple[str, int]] = set()
            while stack:
                b, k = stack.pop()
                if (b, k) in visited_in:
                    continue
                visited_in.add((b, k))
                for j, ins in deps_of[b].items():
                    if k in ins and (b, j) not in seen:
                        seen.add((b, j))
                        stack.extend(feeds.get((b, j), ()))
            reach.append(seen)
        return {j: tuple(i for i, r in enumerate(reach) if src in r) for j, src in enumerate(self._out_src)}

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return self._deps

    # -- lifecycle -----------------------------------------------------------------------------
    def setup(self, ctx: RunContext) -> None:
        d = self.diagram
        self._bus = bus = list(self._bus0)
        self._started: list[Block] = []
        for b, blk in d.blocks.items():
            wd = ctx.workdir / b
            wd.mkdir(parents=True, exist_ok=True)
            self._started.append(blk)
            blk.setup(RunContext(ctx.start_time, ctx.stop_time, ctx.step_size, wd))
        if self.method == "jacobi":
            order = [("out", b, j) for b, blk in d.blocks.items() for j in range(len(blk.outputs))]
            order += [("in", b, k) for b, blk in d.blocks.items() for k in range(len(blk.inputs))]
        else:
            order = d.port_order()
        groups: list[tuple[str, str, list[int]]] = []
        for kind, b, i in order:
            if groups and groups[-1][0] == kind and groups[-1][1] == b:
                groups[-1][2].append(i)
            else:
                groups.append((kind, b, [i]))
        outs, ins = [], []
        for kind, b, which in groups:
            op = self._op(kind, b, tuple(which), bus)
            # Jacobi: inner inputs are set just before the inner blocks step; Gauss-Seidel: in port order
            (ins if self.method == "jacobi" and kind == "in" else outs).append(op)
        self._ops, self._in_ops = outs, ins
        self._steps = [blk.do_step for blk in d.blocks.values()]
        self._dirty = True

    def _op(self, kind: str, b: str, which: tuple[int, ...], bus: list[float]):
        blk = self.diagram.blocks[b]
        if kind == "in":
            setter = blk.input_setter(which)
            src = [self._in_slot[(b, k)] + e for k in which for e in range(blk.inputs[k].size)]

            def op_in(t: float) -> None:
                setter([bus[s] for s in src])
            return op_in
        getter = blk.output_getter(which)
        dst = [self._slot[(b, j)] + e for j in which for e in range(blk.outputs[j].size)]
        a, z = dst[0], dst[-1] + 1
        contiguous = dst == list(range(a, z))

        def op_out(t: float) -> None:
            v = getter(t)
            if contiguous:
                bus[a:z] = v
            else:
                for s, x in zip(dst, v):
                    bus[s] = x
        return op_out

    def initialize(self, t0: float) -> None:
        bus = self._bus
        for b, blk in self.diagram.blocks.items():
            ins = tuple(range(len(blk.inputs)))
            if ins:
                blk.input_setter(ins)([bus[self._in_slot[(b, k)] + e] for k in ins
                                       for e in range(blk.inputs[k].size)])
            blk.initialize(t0)
        self._dirty = True
        self._t = math.nan

    def _evaluate(self, t: float) -> None:
        for op in self._ops:
            op(t)
        self._dirty = False
        self._t = t

    def input_setter(self, which: tuple[int, ...]):
        bus = self._bus  # setters are made after setup, on the run's bus
        slots = [self._ext[sum(self.inputs[q].size for q in range(i)) + e]
                 for i in which for e in range(self.inputs[i].size)]
        jacobi = self.method == "jacobi"

        def setter(values) -> None:
            for s, v in zip(slots, values):
                bus[s] = v
            if not jacobi:
                self._dirty = True
        return setter

    def output_getter(self, which: tuple[int, ...]):
        bus = self._bus
        slots = [self._out_slots[self.output_offsets[j] + e] for j in which for e in range(self.outputs[j].size)]

        def getter(t: float):
            if self._dirty or t != self._t:
                self._evaluate(t)
            return [bus[s] for s in slots]
        return getter

    def do_step(self, t: float, h: float) -> None:
        if self._dirty or t != self._t:
            self._evaluate(t)
        for op in self._in_ops:
            op(t)
        for step in self._steps:
            step(t, h)
        self._dirty = True

    def terminate(self) -> None:
        for blk in reversed(getattr(self, "_started", [])):
            try:
                blk.terminate()
            except Exception:  # noqa: BLE001 - a failing terminate must not hide the others
                pass

    def plausible_ranges(self) -> dict[str, tuple[float, float]]:
        out = {}
        names = {p.name for p in self.outputs}
        for b, blk in self.diagram.blocks.items():
            for port, rng in blk.plausible_ranges().items():
                if f"{b}.{port}" in names:
                    out[f"{b}.{port}"] = rng
        for e, (b, j) in zip(self.outputs, self._out_src):
            rng = self.diagram.blocks[b].plausible_ranges().get(self.diagram.blocks[b].outputs[j].name)
            if rng is not None:
                out.setdefault(e.name, rng)
        return out

    def describe(self) -> str:
        return f"DiagramBlock {self.name!r} ({len(self.diagram.blocks)} blocks, {self.method})"
