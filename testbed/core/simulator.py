"""The master algorithm: a fixed-step co-simulation of a diagram.

At each communication point ``t_k = t0 + k h``:

1. ports are evaluated in the order of :meth:`Diagram.port_order`
   (``"gauss-seidel"``, the default): an input is set as soon as its source
   output is read, and an output is read once the inputs it depends on are
   set.  A chain controller -> filter -> plant therefore has no artificial
   one-step delay, as in Simulink.  With ``"jacobi"`` every output is read
   first with the inputs of the previous point, then every input is set: each
   connection through a feedthrough block adds one step of delay (the
   behaviour of fmpy's container FMU);
2. every signal is recorded, and checked to be finite;
3. every block active at ``k`` advances over its own step.

A block's step may be an integer multiple ``n h`` (it is evaluated and
stepped at every ``n``-th point; its outputs hold in between) or an integer
divisor ``h / n`` (it takes ``n`` steps with its inputs held).

Everything that can be resolved before the loop is: the loop only calls
prepared accessors on a flat list of floats (a vector port takes one slot per
element; integer and Boolean ports carry their values as floats, exact).

A block may ask to end the run (:class:`~testbed.core.errors.TerminationRequested`,
e.g. an FMU's ``terminateSimulation``).  The run then ends as
``completed_early``: the other blocks complete the step in progress, the
sample at the next point is taken when the stopping block reached it (without
setting inputs of a block that stopped), and every earlier sample is kept.
"""

from __future__ import annotations

import math
import tempfile
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from testbed.core import native_plan
from testbed.core.block import Block, RunContext
from testbed.core.diagram import Diagram, split_address
from testbed.core.errors import ConfigurationError, NonFiniteValueError, SimulationError, TerminationRequested
from testbed.core.recorder import FileRecorder, MemoryRecorder
from testbed.core.result import SimulationResult

_REL = 1e-9


def _integer_ratio(a: float, b: float) -> int | None:
    r = a / b
    n = round(r)
    if n >= 1 and abs(r - n) <= _REL * max(1.0, r):
        return n
    return None


@dataclass
class _Rate:
    every: int  # evaluated at every `every`-th communication point
    substeps: int  # steps per active point
    h: float  # the block's own step


class Simulator:
    """Steps a :class:`Diagram` at a fixed communication step.

    Parameters
    ----------
    diagram : Diagram
        The wired system.
    step_size : float
        Communication step in seconds.
    method : {"gauss-seidel", "jacobi"}
        Evaluation order at a communication point (see the module docstring).
    record : sequence of str, optional
        Ports to record as ``"block.port"``.  Default: every output port.
        An input address records the signal that feeds it, in a column named by that input address.
    workdir : path, optional
        Directory for files the blocks write (JSBSim output, unpacked FMUs).
        A fresh temporary directory when omitted.
    check_finite : bool
        Stop with :class:`NonFiniteValueError` when any signal is NaN or
        infinite (default True).
    native : bool
        Step the runs of C-form blocks from C (:mod:`testbed.core.native_plan`; default True): the same values,
        fewer Python calls.  ``False`` keeps every block on its Python accessors.

    Attributes
    ----------
    native_blocks : list of str
        After :meth:`run`: the blocks that ran on the C path.
    """

    def __init__(
        self,
        diagram: Diagram,
        step_size: float,
        *,
        method: str = "gauss-seidel",
        record: Sequence[str] | None = None,
        workdir: str | Path | None = None,
        check_finite: bool = True,
        native: bool = True,
    ) -> None:
        if not (step_size > 0 and math.isfinite(step_size)):
            raise ConfigurationError(f"communication step must be positive, got {step_size}")
        if method not in ("gauss-seidel", "jacobi"):
            raise ConfigurationError(f"method must be 'gauss-seidel' or 'jacobi', got {method!r}")
        self.diagram = diagram
        self.h = float(step_size)
        self.method = method
        self.check_finite = check_finite
        self.native = bool(native)
        self.native_blocks: list[str] = []
        self._tmp = None
        if workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="testbed-run-")
            workdir = self._tmp.name
        self.workdir = Path(workdir).resolve()  # blocks hand it to libraries that resolve paths on their own
        self.rates = {n: self._rate(b) for n, b in diagram.blocks.items()}
        self._layout()
        self.record = self._record_slots(record)
        self.timings: dict[str, float] = {}
        self.recorder = MemoryRecorder()

    def stream_to(self, parts, *, fmt: str = "csv", chunk: int = 4096, every: int = 1) -> None:
        """Write the samples to files as the run goes instead of keeping them (bounded memory).

        Parameters
        ----------
        parts : sequence of (path, predicate)
            Output files and which recorded columns each takes (:class:`~testbed.core.recorder.FileRecorder`).
        fmt : {"csv", "parquet"}
            File format.
        chunk : int
            Rows held in memory before each write.
        every : int
            Write every ``every``-th sample (and the last one).

        Notes
        -----
        The result of :meth:`run` is then a :class:`~testbed.core.recorder.FileResult` reading the files.
        """
        self.recorder = FileRecorder(parts, self.record_labels, self.record_units, fmt=fmt, chunk=chunk,
                                     every=every)

    # -- build -------------------------------------------------------------
    def _rate(self, blk: Block) -> _Rate:
        if blk.step_size is None:
            return _Rate(1, 1, self.h)
        n = _integer_ratio(blk.step_size, self.h)
        if n is not None:
            return _Rate(n, 1, n * self.h)
        n = _integer_ratio(self.h, blk.step_size)
        if n is not None:
            return _Rate(1, n, self.h / n)
        raise ConfigurationError(
            f"block {blk.name!r}: step {blk.step_size} s is neither an integer multiple nor an "
            f"integer divisor of the communication step {self.h} s"
        )

    def _layout(self) -> None:
        # every port value has a slot on the bus: outputs first (a vector port takes one slot per element,
        # consecutive), then the start values of the unconnected inputs; a connected input reads its source's
        d = self.diagram
        self.slot: dict[tuple[str, int], int] = {}
        cols, units, bus = [], [], []
        for name, blk in d.blocks.items():
            for j, p in enumerate(blk.outputs):
                self.slot[(name, j)] = len(bus)
                for e in p.element_names():
                    cols.append(f"{name}.{e}")
                    units.append(p.unit)
                    bus.append(0.0)
        self.n_outputs = len(bus)
        src_of = d.source_of()
        self.in_slot: dict[tuple[str, int], int] = {}
        for name, blk in d.blocks.items():
            for i, p in enumerate(blk.inputs):
                s = src_of.get((name, i))
                if s is None:
                    self.in_slot[(name, i)] = len(bus)
                    bus.extend(p.starts())
                else:
                    self.in_slot[(name, i)] = self.slot[s]
        self.columns, self.units, self._bus0 = cols, units, bus

    def _slots(self, name: str, which, kind: str) -> list[int]:
        """Bus slots of every value of the ports ``which`` of block ``name`` (inputs or outputs)."""
        blk = self.diagram.blocks[name]
        ports, first = (blk.inputs, self.in_slot) if kind == "in" else (blk.outputs, self.slot)
        return [first[(name, i)] + k for i in which for k in range(ports[i].size)]

    def _record_slots(self, record: Sequence[str] | None) -> list[int]:
        if record is None:
            self.record_labels, self.record_units = list(self.columns), list(self.units)
            return list(range(self.n_outputs))
        slots, labels, units = [], [], []
        for addr in record:
            b, p = split_address(addr)
            blk = self.diagram.block(b)
            element = None
            if p not in blk._out_index and p not in blk._in_index and p.endswith("]") and "[" in p:
                p, _, element = p[:-1].partition("[")  # one element of a vector port: "x[2]"
            if p in blk._out_index:
                j = blk._out_index[p]
                port, first = blk.outputs[j], self.slot[(b, j)]
            elif p in blk._in_index:
                # an input's column keeps the input's address, whichever output feeds it
                i = blk._in_index[p]
                port, first = blk.inputs[i], self.in_slot[(b, i)]
            else:
                raise ConfigurationError(
                    f"cannot record {addr!r}: block {b!r} has no port {p!r}"
                )
            names = port.element_names()
            if element is not None:
                label = f"{p}[{element}]"
                if label not in names:
                    raise ConfigurationError(f"cannot record {addr!r}: port {p!r} has shape {port.shape}; "
                                             f"its elements are {names}")
                k = names.index(label)
                slots.append(first + k)
                units.append(port.unit)
                labels.append(f"{b}.{label}")
                continue
            for k, e in enumerate(names):
                slots.append(first + k)
                units.append(port.unit)
                labels.append(f"{b}.{e}")
        self.record_labels, self.record_units = labels, units
        return slots

    def _groups(self) -> list[tuple[str, str, tuple[int, ...]]]:
        d = self.diagram
        if self.method == "jacobi":
            order = [("out", n, j) for n, b in d.blocks.items() for j in range(len(b.outputs))]
            order += [("in", n, i) for n, b in d.blocks.items() for i in range(len(b.inputs))]
        else:
            order = d.port_order()
        groups: list[tuple[str, str, list[int]]] = []
        for kind, b, i in order:
            if groups and groups[-1][0] == kind and groups[-1][1] == b:
                groups[-1][2].append(i)
            else:
                groups.append((kind, b, [i]))
        return [(k, b, tuple(ix)) for k, b, ix in groups]

    def _make_op(self, kind: str, name: str, which: tuple[int, ...], bus: list[float]):
        blk = self.diagram.blocks[name]
        if kind == "in":
            setter = blk.input_setter(which)
            src = self._slots(name, which, "in")
            conv = self.diagram.conversions()
            if any((name, i) in conv for i in which):
                # unit conversion on some of these connections: y = scale x + offset per value
                maps = [conv.get((name, i), (1.0, 0.0)) for i in which for _ in range(blk.inputs[i].size)]
                pairs = list(zip(src, maps))

                def op(t: float) -> None:
                    setter([bus[s] * k + c for s, (k, c) in pairs])
                return op
            if len(src) == 1:
                s0 = src[0]

                def op(t: float) -> None:
                    setter((bus[s0],))
            else:
                from operator import itemgetter

                pick = itemgetter(*src)

                def op(t: float) -> None:
                    setter(pick(bus))
            return op
        getter = blk.output_getter(which)
        dst = self._slots(name, which, "out")
        self._op_slots.append((name, dst))
        a, b = dst[0], dst[-1] + 1
        if dst == list(range(a, b)):
            def op(t: float) -> None:
                bus[a:b] = getter(t)
        else:
            def op(t: float) -> None:
                for k, v in zip(dst, getter(t)):
                    bus[k] = v
        return op

    # -- run ---------------------------------------------------------------
    def run(self, stop_time: float, start_time: float = 0.0) -> SimulationResult:
        """Simulate from ``start_time`` to ``stop_time``.

        Parameters
        ----------
        stop_time : float
            End of the run [s]; the run length must be an integer multiple of the communication step.
        start_time : float
            Start of the run [s].

        Returns
        -------
        SimulationResult
            Samples at ``start_time + k h`` for ``k = 0 .. n`` (both ends), status
            ``"completed"``; or, when a block asked to end the run, the samples up to
            that time, status ``"completed_early"``.

        Raises
        ------
        SimulationError
            When a block fails; ``exc.result`` holds what was recorded.
        """
        h, t0 = self.h, float(start_time)
        n_steps = self.n_steps(stop_time, start_time)
        bus = list(self._bus0)
        blocks = self.diagram.blocks
        names = list(blocks)
        owner: dict[int, str] = {}
        started: list[Block] = []
        current = names[0] if names else "?"
        wall0 = _time.perf_counter()
        try:
            for name, blk in blocks.items():
                current = name
                wd = self.workdir / name
                wd.mkdir(parents=True, exist_ok=True)
                started.append(blk)  # terminated on any failure from here on, even a failing setup
                blk.setup(RunContext(t0, float(stop_time), self.rates[name].h, wd))
            groups = self._groups()
            self._op_slots: list[tuple[str, list[int]]] = []  # output slots in evaluation order (NaN blame)
            natives = native_plan.native_blocks(self) if self.native else {}
            self.native_blocks = sorted(natives)
            ops_all = []
            op_kind: dict[int, str] = {}
            for kind, name, which in groups:
                if name in natives:
                    slots = self._slots(name, which, kind)
                    if kind == "out":
                        self._op_slots.append((name, slots))
                    ops_all.append((name, (kind, which, slots)))
                    continue
                op = self._make_op(kind, name, which, bus)
                owner[id(op)] = name
                op_kind[id(op)] = kind
                ops_all.append((name, op))
            period = math.lcm(*(r.every for r in self.rates.values())) if self.rates else 1
            builder = native_plan.Builder(natives, {n: blocks[n] for n in natives})
            plans = []
            for p in range(period):
                active = [(name, op) for name, op in ops_all if p % self.rates[name].every == 0]
                ops = builder.merge(active, bus, owner, op_kind)
                steps, native_steps = [], []
                for name in names:
                    r = self.rates[name]
                    if p % r.every == 0:
                        if name in natives:
                            native_steps.append((name, r.h))
                            continue
                        do_step = blocks[name].do_step
                        steps.append((do_step, r.h, r.substeps))
                        owner[id(do_step)] = name
                steps += builder.steps(native_steps, bus, owner)
                plans.append((ops, steps))
            stopped: dict[str, TerminationRequested] = {}  # blocks that asked to end the run
            for name, blk in blocks.items():
                current = name
                ins = tuple(range(len(blk.inputs)))
                if ins:
                    blk.input_setter(ins)([bus[k] for k in self._slots(name, ins, "in")])
                try:
                    blk.initialize(t0)
                except TerminationRequested as req:
                    stopped[name] = req
            # the C-form blocks' buffers take every input value the Python copies just took
            builder.inputs({n: self._slots(n, tuple(range(len(blocks[n].inputs))), "in") for n in natives}, bus)
        except SimulationError:
            self._terminate(started)
            raise
        except Exception as exc:
            self._terminate(started)
            if isinstance(exc, ConfigurationError):
                raise
            raise SimulationError(f"setup failed: {exc}", block=current, time=t0) from exc
        self.timings["setup_s"] = _time.perf_counter() - wall0

        rows: list[list[float]] = []
        rec = self.record
        whole = rec == list(range(self.n_outputs))
        nout = self.n_outputs
        check = self.check_finite
        recorder = self.recorder
        recorder_start = getattr(recorder, "start", None)
        if recorder_start is not None:
            recorder_start(t0, h)
        chunk = recorder.chunk or (n_steps + 2)  # a memory recorder is never flushed
        self._first = 0
        k = 0
        t = t0
        op = step = None
        wall0 = _time.perf_counter()
        # a termination request ends the run after the point (or the step) in progress: the remaining
        # operations of that point run, without setting inputs of the blocks that stopped
        finish = None  # (point of the last sample, operations still to run for it)
        try:
            if stopped:
                finish = ([], 0, plans[0][0])
            for k in range(0 if finish is None else n_steps + 1, n_steps + 1):
                t = t0 + k * h
                ops, steps = plans[k % period]
                step = None
                for op in ops:
                    op(t)
                op = None
                if check:
                    s = sum(bus)
                    if s - s != 0.0:
                        self._raise_nonfinite(bus, t)
                rows.append(bus[:nout] if whole else [bus[i] for i in rec])
                if len(rows) >= chunk:
                    recorder.flush(rows, self._first)
                    self._first += len(rows)
                    rows.clear()
                if k == n_steps:
                    break
                for step, hb, sub in steps:
                    if sub == 1:
                        step(t, hb)
                    else:
                        for j in range(sub):
                            step(t + j * hb, hb)
                step = None
        except TerminationRequested as req:
            finish = self._stopped_at(req, k, t, op, step, plans, period, n_steps, owner, stopped, rows)
        except Exception as exc:
            result = self._result(rows, t0, "error", str(exc))
            self._terminate(started)
            if isinstance(exc, SimulationError):
                exc.result = result
                raise
            culprit = owner.get(id(op)) if op is not None else owner.get(id(step), "?")
            if culprit is None:
                culprit = "?"
            raise SimulationError(f"{type(exc).__name__}: {exc}", block=culprit, time=t, result=result) from exc
        if stopped:
            self.timings["loop_s"] = _time.perf_counter() - wall0
            return self._finish_early(finish, stopped, rows, bus, t0, op_kind, owner, started, rec, whole, nout)
        self.timings["loop_s"] = _time.perf_counter() - wall0
        self._terminate(started)
        return self._result(rows, t0, "completed", "")

    def _stopped_at(self, req, k, t, op, step, plans, period, n_steps, owner, stopped, rows):
        """A block asked to stop in the loop at point ``k``: what remains to be run.

        Returns ``(steps, k_last, ops)``: the other blocks' steps of point ``k`` still to run (when
        the request came from a step), then the point whose sample is taken last and its operations
        still to run (the rest of point ``k`` after an operation; all of point ``k + 1`` after a step
        when the stopping block reached it; None when it stopped inside the step).
        """
        ops, steps = plans[k % period]
        if op is not None:
            stopped[owner[id(op)]] = req
            return ([], k, ops[ops.index(op) + 1:])
        stopped[owner.get(id(step), "?")] = req
        later = steps[[s[0] for s in steps].index(step) + 1:]
        t_next = t + self.h
        if k < n_steps and abs(req.time - t_next) <= _REL * max(1.0, abs(t_next)):
            return ([(st, hb, sub, t) for st, hb, sub in later], k + 1, plans[(k + 1) % period][0])
        return ([(st, hb, sub, t) for st, hb, sub in later], None, [])

    def _finish_early(self, finish, stopped, rows, bus, t0, op_kind, owner, started, rec, whole, nout):
        """Run what remains of the last point, record it, and end the run as ``completed_early``."""
        steps, k, ops = finish if finish is not None else ([], None, [])
        first = next(iter(stopped))
        req = stopped[first]
        blk = self.diagram.blocks.get(first)
        what = blk.describe() if blk is not None else f"block {first!r}"
        t = req.time
        op = st = None
        try:
            for st, hb, sub, ts in steps:  # the other blocks complete the step
                try:
                    for j in range(sub):
                        st(ts + j * hb, hb)
                except TerminationRequested as other:
                    stopped.setdefault(owner.get(id(st), "?"), other)
            st = None
            if k is not None:
                t = t0 + k * self.h
                for op in ops:
                    if op_kind[id(op)] == "in" and owner[id(op)] in stopped:
                        continue  # a block that stopped takes no more inputs
                    try:
                        op(t)
                    except TerminationRequested as other:
                        stopped.setdefault(owner[id(op)], other)
                op = None
                if self.check_finite:
                    s = sum(bus)
                    if s - s != 0.0:
                        self._raise_nonfinite(bus, t)
                if self._first + len(rows) == k:  # rows before self._first are already on disk
                    rows.append(bus[:nout] if whole else [bus[i] for i in rec])
        except Exception as exc:
            result = self._result(rows, t0, "error", str(exc))
            self._terminate(started)
            if isinstance(exc, SimulationError):
                exc.result = result
                raise
            culprit = owner.get(id(op), "?") if op is not None else owner.get(id(st), first)
            raise SimulationError(f"{type(exc).__name__}: {exc}", block=culprit, time=t, result=result) from exc
        message = f"{what} requested termination at t = {req.time:.6g} s ({req.reason})"
        if len(stopped) > 1:
            message += "; also " + ", ".join(f"{n!r} at t = {r.time:.6g} s" for n, r in list(stopped.items())[1:])
        self._terminate(started)
        return self._result(rows, t0, "completed_early", message)

    def n_steps(self, stop_time: float, start_time: float = 0.0) -> int:
        """Number of communication steps of a run, after checking that every block's step divides it.

        Parameters
        ----------
        stop_time, start_time : float
            The run's interval [s].

        Returns
        -------
        int
            ``(stop_time - start_time) / h``.

        Raises
        ------
        ConfigurationError
            When the run length is not a positive integer multiple of the
            communication step, or of a multi-rate block's own step.
        """
        t0 = float(start_time)
        length = stop_time - t0
        n = _integer_ratio(length, self.h) if math.isfinite(length) and length > 0 else None
        if n is None:
            raise ConfigurationError(f"run length {length} s is not a positive integer multiple of the step {self.h} s")
        for name, r in self.rates.items():
            if r.every > 1 and n % r.every:
                raise ConfigurationError(
                    f"block {name!r}: its step {r.h:g} s does not divide the run length {length:g} s, so its "
                    "last step would end after the stop time")
        return n

    def _raise_nonfinite(self, bus: list[float], t: float) -> None:
        # blame the block that produced the value first in evaluation order: the blocks downstream of it
        # read the NaN and pass it on within the same instant
        for name, slots in self._op_slots:
            for i in slots:
                v = bus[i]
                if not math.isfinite(v):
                    p = self.columns[i].partition(".")[2]
                    raise NonFiniteValueError(f"output {p!r} is {v} (first non-finite value in evaluation order)",
                                              block=name, time=t)
        for i in range(self.n_outputs):
            v = bus[i]
            if not math.isfinite(v):
                b, _, p = self.columns[i].partition(".")
                raise NonFiniteValueError(f"output {p!r} is {v}", block=b, time=t)

    def _result(self, rows, t0, status, message) -> SimulationResult:
        kw = {"status": status, "message": message, "info": {"step_size": self.h, "method": self.method}}
        if isinstance(self.recorder, MemoryRecorder):
            return self.recorder.result(rows, t0, self.h, self.record_labels, self.record_units, **kw)
        return self.recorder.result(rows, t0, self.h, self.record_labels, self.record_units,
                                    first=getattr(self, "_first", 0), **kw)

    @staticmethod
    def _terminate(blocks: list[Block]) -> None:
        for blk in reversed(blocks):
            try:
                blk.terminate()
            except Exception:  # noqa: BLE001 - a failing terminate must not hide the run's own error
                pass


def simulate(diagram: Diagram, stop_time: float, step_size: float, **kwargs) -> SimulationResult:
    """Build a :class:`Simulator` and run it from 0 to ``stop_time``.

    Parameters
    ----------
    diagram : Diagram
        The blocks and their connections.
    stop_time : float
        End of the run [s].
    step_size : float
        Communication step [s].
    **kwargs
        Further keyword arguments of :class:`Simulator` (``record``, ``method``, ...).

    Returns
    -------
    SimulationResult
    """
    return Simulator(diagram, step_size, **kwargs).run(stop_time)
