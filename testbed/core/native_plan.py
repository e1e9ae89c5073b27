"""Runs of C-form blocks stepped from C by the master, in one call instead of one Python operation per port.

A block whose C engine is attached (:func:`testbed.native.cform.attach_c_engine`) holds its inputs, state and
outputs in one double buffer.  When several such blocks follow each other in the master's evaluation order, the
operations of the run (set these inputs from the bus, evaluate, write these outputs to the bus) become one
:class:`BusProgram` of the step-loop extension (:mod:`testbed.native.fastcall`), which reads and writes the bus,
the master's flat list of floats, directly; the steps of those blocks become one more program.  The operations
and their order are the Python master's: the values are the same to the last bit (tested against
``Simulator(native=False)``); only the Python calls between them are gone.

A block takes part when all of these hold, and runs on the Python path otherwise:

* its class says its Python methods add nothing to the C form (``native_in_master = True``);
* its ``update`` is still the one installed with the engine;
* it is stepped once per active point (no sub-steps) and none of its inputs is unit-converted;
* the extension is built and ``TESTBED_NATIVE_MASTER`` is not ``0``.

On this path the block's Python copy of its inputs (``block.u``) is not kept up to date: the buffer is the block's
only state.  A block's evaluation runs once per point unless one of its inputs was set since (its outputs are a
function of the buffer, so evaluating it again with the same inputs gives the same values).
"""

from __future__ import annotations

import os

from testbed.core.block import PythonBlock, _positions
from testbed.core.errors import SimulationError

# instruction codes of the extension's BusProgram
P_SET, P_GET, P_CALL, P_STEP = 0, 1, 2, 3


def enabled() -> bool:
    """Whether runs of C-form blocks may be stepped from C (``TESTBED_NATIVE_MASTER=0`` turns it off)."""
    return os.environ.get("TESTBED_NATIVE_MASTER", "1") != "0"


def native_blocks(sim) -> dict:
    """``name -> NativeIO`` of the blocks of ``sim``'s diagram that can run on the C path (module docstring).

    Parameters
    ----------
    sim : Simulator
        The simulator (its diagram, rates and unit conversions).
    """
    from testbed.native import fastcall

    if fastcall.load() is None or not enabled():
        return {}
    conv = sim.diagram.conversions()
    out = {}
    for name, blk in sim.diagram.blocks.items():
        nat = getattr(blk, "_native", None)
        if nat is None or not getattr(type(blk), "native_in_master", False) or blk.update is not nat.update:
            continue
        cls = type(blk)
        if (cls.do_step is not PythonBlock.do_step or cls.input_setter is not PythonBlock.input_setter
                or cls.output_getter is not PythonBlock.output_getter):
            continue
        if sim.rates[name].substeps != 1 or any((name, i) in conv for i in range(len(blk.inputs))):
            continue
        if sum(p.size for p in blk.inputs) != nat.n_in or sum(p.size for p in blk.outputs) != nat.n_out:
            continue
        out[name] = nat
    return out


class Builder:
    """Builds the programs of one run; every program shares its tables of functions, buffers and call tags.

    Parameters
    ----------
    natives : dict
        ``name -> NativeIO`` of the blocks on the C path (:func:`native_blocks`).
    blocks : dict
        ``name -> Block`` of the same blocks.
    """

    def __init__(self, natives: dict, blocks: dict) -> None:
        self.natives, self.blocks = natives, blocks
        self._fns: list[int] = []
        self._ios: list[int] = []
        self._tags: list[tuple[str, str]] = []

    def _fn(self, addr: int) -> int:
        if addr not in self._fns:
            self._fns.append(addr)
        return self._fns.index(addr)

    def _io(self, name: str) -> int:
        addr = self.natives[name].io
        if addr not in self._ios:
            self._ios.append(addr)
        return self._ios.index(addr)

    def _tag(self, name: str, what: str) -> int:
        self._tags.append((name, what))
        return len(self._tags) - 1

    def _program(self, bus: list, code: list[int]):
        from testbed.native import fastcall

        keep = tuple(n.keep for n in self.natives.values())
        return fastcall.load().BusProgram(bus, tuple(self._fns), tuple(self._ios), code, keep)

    def _set(self, name: str, which, slots) -> list[int]:
        """SET instructions: the inputs ``which`` of ``name`` from the bus ``slots``."""
        blk, io = self.blocks[name], self._io(name)
        code = []
        for pos, slot in zip(_positions(blk.inputs, blk.input_offsets, which), slots):
            code += [P_SET, io, pos, slot]
        return code

    def _get(self, name: str, which, slots, evaluate: bool) -> list[int]:
        """(A CALL of ``tbx_eval`` when ``evaluate``, then) GET instructions: the outputs ``which`` to ``slots``."""
        blk, nat, io = self.blocks[name], self.natives[name], self._io(name)
        code = [P_CALL, self._fn(nat.eval_fn), io, self._tag(name, "tbx_eval")] if evaluate else []
        for pos, slot in zip(_positions(blk.outputs, blk.output_offsets, which), slots):
            code += [P_GET, io, nat.out_offset + pos, slot]
        return code

    def _step(self, name: str) -> list[int]:
        """A STEP of ``tbx_advance`` (the step written first) and its tag; nothing for a stateless form."""
        nat = self.natives[name]
        if not nat.stateful:
            return []
        return [P_STEP, self._fn(nat.advance_fn), self._io(name), nat.h_offset, 0, 0, 0,
                self._tag(name, "tbx_advance")]

    def _fail(self, r: int, t: float):
        name, what = self._tags[r]
        return SimulationError(f"the C step ({what}) of block {name!r} failed", block=name, time=t)

    def merge(self, active: list, bus: list, owner: dict, op_kind: dict) -> list:
        """The operations of one point: the Python ones as they are, each run of C-form ones as one program.

        Parameters
        ----------
        active : list of (name, op)
            The point's operations in evaluation order; a C-form block's is ``(kind, which, bus slots)``.
        bus : list of float
            The master's bus.
        owner, op_kind : dict
            The master's tables (``id(op) -> block name / "in" | "out"``), extended with the programs.
        """
        ops, code, first, dirty = [], [], None, set(self.natives)  # every output is stale at a new point
        for name, op in active:
            if name not in self.natives:
                if code:
                    ops.append(self._op(code, bus, first, owner, op_kind))
                    code, first = [], None
                ops.append(op)
                continue
            kind, which, slots = op
            first = first or name
            if kind == "in":
                code += self._set(name, which, slots)
                dirty.add(name)
            else:
                code += self._get(name, which, slots, name in dirty)
                dirty.discard(name)
        if code:
            ops.append(self._op(code, bus, first, owner, op_kind))
        return ops

    def _op(self, code, bus, first, owner, op_kind):
        program, fail = self._program(bus, code), self._fail

        def op(t: float) -> None:
            r = program()
            if r >= 0:
                raise fail(r, t)
        owner[id(op)] = first
        op_kind[id(op)] = "native"
        return op

    def steps(self, native_steps: list, bus: list, owner: dict) -> list:
        """The steps of the C-form blocks of one point as one program per step length: ``[(step, h, 1)]``.

        Parameters
        ----------
        native_steps : list of (name, h)
            The blocks and their steps [s].
        bus : list of float
            The master's bus (not read by steps; the program is bound to it).
        owner : dict
            The master's table ``id(step) -> block name``, extended.
        """
        out = []
        for h in dict.fromkeys(h for _, h in native_steps):
            code = [c for name, hb in native_steps if hb == h for c in self._step(name)]
            if not code:
                continue
            program = self._program(bus, code)

            def step(t: float, h: float, program=program, fail=self._fail) -> None:
                r = program(h)
                if r >= 0:
                    raise fail(r, t)
            owner[id(step)] = next(name for name, hb in native_steps if hb == h)
            out.append((step, h, 1))
        return out

    def inputs(self, slots: dict, bus: list) -> None:
        """Write every input of the C-path blocks from the bus into their buffers (after their ``initialize``).

        Parameters
        ----------
        slots : dict
            ``name -> bus slots`` of every input value of each block, in input-value order.
        bus : list of float
            The master's bus.
        """
        code = []
        for name, blk in self.blocks.items():
            code += self._set(name, tuple(range(len(blk.inputs))), slots[name])
        if code:
            self._program(bus, code)()
