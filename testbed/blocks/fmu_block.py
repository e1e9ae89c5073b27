"""FMU blocks: FMI 2.0 / 3.0 Co-Simulation and Model Exchange FMUs as diagram blocks.

Where inputs are applied and outputs sampled (the usual source of one-step
lags in FMI tools): at a communication point ``t_k`` the master first sets
the block's inputs, then reads its outputs, then calls ``doStep(t_k, h)``.
An output that the model description declares as depending on an input is
therefore read *after* that input is set at the same ``t_k``; an output with
no such dependency is read before, which is what lets plant -> controller ->
plant loops close without an algebraic loop.

Variables of every numeric type are ports: FMI 2.0 ``Real``, ``Integer``,
``Boolean`` and ``Enumeration``; FMI 3.0 ``Float32``/``Float64``, ``Int8`` ...
``UInt64``, ``Boolean`` and ``Enumeration``, scalars and arrays (an array is
one vector port with the variable's shape, set and read in one FMI call,
recorded one column per element).  Each port declares its value type, which
connections check (:mod:`testbed.core.valuetypes`); values travel as floats
and are converted exactly at the FMI call (an integer beyond 2**53, or a value
its type cannot hold, is an error naming the variable).  ``String`` and
``Binary`` variables can be given start values but are no ports; FMUs with
clocks are refused.

Model Exchange FMUs are integrated by the block itself at the block's own
step (inputs held over the step), with fixed-step RK4 (default) or CVode
(``solver="cvode"``), and their events handled as the standard says: state
events located within the step, time events, step events, event iteration,
discrete inputs changed in event mode (:mod:`testbed.fmi.modelexchange`).

An FMU that asks to terminate (``terminateSimulation`` of an ME event update
or of ``completedIntegratorStep``, FMI 3.0 ``doStep``'s
``terminateSimulation``, FMI 2.0 ``fmi2DoStep`` returning ``fmi2Discard``
with ``fmi2Terminated``) ends the run as ``completed_early``
(:class:`~testbed.core.errors.TerminationRequested`), keeping every sample up
to that time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from testbed.core.block import Block, Port, RunContext
from testbed.core.errors import ConfigurationError
from testbed.fmi import FmiCallError, make_instance, open_fmu, read_fmu
from testbed.fmi.archive import FmuArchive

#: fmpy type names that can be ports, and the port's value type
_PORT_TYPES = {
    "Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Enumeration",
    "Float64": "Float64", "Float32": "Float32", "Int8": "Int8", "UInt8": "UInt8", "Int16": "Int16",
    "UInt16": "UInt16", "Int32": "Int32", "UInt32": "UInt32", "Int64": "Int64", "UInt64": "UInt64",
}
_NOT_PORTS = {
    "String": "String variables carry text, which the float64 signal bus cannot hold; set them with start_values",
    "Binary": "Binary variables carry byte strings, which the float64 signal bus cannot hold; set them with "
              "start_values (bytes or hexadecimal digits)",
    "Clock": "FMI 3.0 clocks are not supported",
}


def _unit(v) -> str:
    # the variable's own unit overrides its declared type's (FMI 2.0 section 2.2.7, FMI 3.0 2.4.7)
    declared = getattr(v, "declaredType", None)
    return v.unit or (getattr(declared, "unit", None) if declared is not None else None) or ""


def _is_port_type(v) -> bool:
    return v.type in _PORT_TYPES


def _shape(v) -> tuple[int, ...]:
    return tuple(getattr(v, "shape", ()) or ())


def _size(v) -> int:
    n = 1
    for d in _shape(v):
        n *= d
    return n


def _number(v, text) -> float:
    """A start value (fmpy keeps them as the model description's text) as a float of the bus."""
    if isinstance(text, bool):
        return 1.0 if text else 0.0
    if isinstance(text, str) and text.strip().lower() in ("true", "false"):
        return 1.0 if text.strip().lower() == "true" else 0.0
    return float(text)


def _starts(v, override=None) -> float | tuple[float, ...]:
    """The start value(s) of a variable as floats: a tuple for an array."""
    value = override if override is not None else v.start
    n, shape = _size(v), _shape(v)
    if value is None:
        return tuple([0.0] * n) if shape else 0.0
    if not shape:
        return _number(v, value)
    items = value.split() if isinstance(value, str) else list(value)
    if len(items) == 1 and n > 1:
        items = items * n
    if len(items) != n:
        raise ConfigurationError(f"variable {v.name!r} has shape {shape} ({n} elements), its start value has "
                                 f"{len(items)}")
    return tuple(_number(v, x) for x in items)


def exported_filter_signals(md, block: str, inputs: Sequence[str] | None = None,
                            outputs: Sequence[str] | None = None) -> dict | None:
    """The recorded columns the filter statistics read, when the FMU is an exported safety filter; else None.

    An exported filter is recognised by its model description's
    ``generationTool`` (``testbed export-filter``) and its ``status`` output.
    The nominal commands are the inputs named ``<u>_nom`` whose filtered
    command ``<u>`` is an output; every output named ``<barrier>.h`` is a
    barrier value.  ``inputs`` / ``outputs`` are the exposed variables
    (default: every input / output that can be a port; ``status``, ``policy``
    and ``active_set`` are Integer outputs of the FMU, read as exact floats).

    Parameters
    ----------
    md : fmpy ModelDescription
        The FMU's model description.
    block : str
        The block's name (the prefix of the recorded columns).
    inputs, outputs : sequence of str, optional
        The exposed variables.

    Returns
    -------
    dict or None
        The column of each signal the filter statistics read (nominal and filtered commands, status, policy,
        barrier values).
    """
    if "export-filter" not in (md.generationTool or ""):
        return None
    if inputs is None:
        inputs = [v.name for v in md.modelVariables if v.causality == "input" and _is_port_type(v)]
    if outputs is None:
        outputs = [v.name for v in md.modelVariables if v.causality == "output" and _is_port_type(v)]
    if "status" not in outputs:
        return None
    noms = [u for u in inputs if u.endswith("_nom") and u[:-4] in outputs]
    cols: dict = {"status": f"{block}.status"}
    h = [f"{block}.{o}" for o in outputs if o.endswith(".h")]
    if h:
        cols["h"] = h
    if noms:
        cols["u_nom"] = [f"{block}.{u}" for u in noms]
        cols["u"] = [f"{block}.{u[:-4]}" for u in noms]
    for key in ("solve_time", "policy", "clip"):
        if key in outputs:
            cols[key] = f"{block}.{key}"
    return cols


class FMUBlock(Block):
    """An FMU as a block.

    Parameters
    ----------
    name : str
        Block name.
    path : str or Path
        The ``.fmu`` file.
    inputs, outputs : sequence of str, optional
        Variable names to expose as ports.  Default: every variable of a port
        type (see the module docstring) with causality ``input`` (resp.
        ``output``).  Outputs may name any readable variable (locals, states)
        to record it.
    start_values : mapping, optional
        Values set before initialization, by variable name (parameters,
        start values of states and inputs).  Types follow the model
        description (a list for an array, bytes or hexadecimal digits for a
        Binary).
    kind : {"cs", "me"}, optional
        Interface to use; default Co-Simulation when the FMU has it.
    step_size : float, optional
        The block's own step (see :class:`~testbed.core.block.Block`).  For
        Model Exchange with RK4 this is the integration step.
    solver : {"rk4", "cvode"}
        Model Exchange only: fixed-step RK4 at the block's step (default), or
        the variable-step CVode of SUNDIALS shipped with fmpy.  Both handle
        events (:mod:`testbed.fmi.modelexchange`).
    tolerance : float, optional
        Relative tolerance of CVode (default 1e-5, fmpy's); also passed to the
        FMU at initialization when given.
    logging : bool
        Ask the FMU for debug logging; messages are kept in ``block.log``.
    echo_inputs : bool
        For an exported safety filter: add an output ``<u>_nom`` that echoes each input ``<u>_nom`` whose
        filtered command ``<u>`` is an output (the Python filter blocks have that echo; an FMU cannot, since
        its output would have the input's name), and give an output that the export renamed ``out.<x>``
        (its block has an input ``<x>`` too) its port name ``<x>`` back, so the block has the Python block's
        ports exactly.

    Attributes
    ----------
    events : int
        Model Exchange: events handled in the last run (state, time, step and
        discrete-input events).
    """

    def __init__(
        self,
        name: str,
        path: str | Path,
        *,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        start_values: Mapping[str, object] | None = None,
        kind: str | None = None,
        step_size: float | None = None,
        solver: str = "rk4",
        tolerance: float | None = None,
        logging: bool = False,
        echo_inputs: bool = False,
    ) -> None:
        from testbed.fmi.modelexchange import SOLVERS

        self.path = Path(path)
        archive = read_fmu(self.path)  # the model description, read from the zip: unpacked once, at setup
        md = archive.md
        if kind is None:
            kind = "cs" if md.coSimulation is not None else "me"
        if kind not in ("cs", "me"):
            raise ConfigurationError(f"block {name!r}: kind must be 'cs' or 'me', got {kind!r}")
        if (kind == "cs" and md.coSimulation is None) or (kind == "me" and md.modelExchange is None):
            raise ConfigurationError(
                f"block {name!r}: FMU {self.path.name!r} has no {'Co-Simulation' if kind == 'cs' else 'Model Exchange'}"
                " interface"
            )
        if solver not in SOLVERS:
            raise ConfigurationError(f"block {name!r}: solver must be one of {list(SOLVERS)}, got {solver!r}")
        if solver != "rk4" and kind != "me":
            raise ConfigurationError(f"block {name!r}: solver {solver!r} integrates Model Exchange FMUs; a "
                                     "Co-Simulation FMU brings its own solver")
        clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
        if clocks:
            raise ConfigurationError(
                f"block {name!r}: FMU {self.path.name!r} declares clocks ({', '.join(clocks)}); FMI 3.0 clocks "
                "(clocked partitions, Scheduled Execution) are not supported by the testbed master")
        self.kind, self.solver, self.tolerance = kind, solver, tolerance
        self.fmi_version = archive.fmi_major
        self.logging = logging
        self.md = md
        by_name = {v.name: v for v in md.modelVariables}
        if inputs is None:
            inputs = [v.name for v in md.modelVariables if v.causality == "input" and _is_port_type(v)]
        if outputs is None:
            outputs = [v.name for v in md.modelVariables if v.causality == "output" and _is_port_type(v)]
        self._in_vars = [self._port_var(archive, name, n, writable=True) for n in inputs]
        self._out_vars = [self._port_var(archive, name, n, writable=False) for n in outputs]
        self.start_values = dict(start_values or {})
        for n in self.start_values:
            v = by_name.get(n) or archive.variable(n)
            if v.causality in ("output", "independent") or (v.variability == "constant"):
                raise ConfigurationError(
                    f"block {name!r}: variable {n!r} of {self.path.name!r} has causality {v.causality!r} and "
                    f"variability {v.variability!r}; only parameters, inputs and state start values can be set"
                )

        def port(v, is_input: bool) -> Port:
            start = 0.0
            if is_input:  # an unconnected input holds its start value, the user's override first
                given = self.start_values.get(v.name)
                try:
                    start = _starts(v, given)
                except (TypeError, ValueError) as exc:
                    raise ConfigurationError(f"block {name!r}: start value of {v.name!r}: {exc}") from None
                if isinstance(given, int) and not isinstance(given, bool) and float(given) != given:
                    raise ConfigurationError(
                        f"block {name!r}: start value {given} of {v.name!r} is not exact on the float64 signal "
                        "bus (beyond 2^53); set it without a port (leave the variable out of inputs)")
            return Port(v.name, _unit(v), start, v.description or "", type=_PORT_TYPES[v.type], shape=_shape(v))

        in_ports = [port(v, True) for v in self._in_vars]
        out_ports = [port(v, False) for v in self._out_vars]
        outs = {v.name for v in self._out_vars}
        in_names = {v.name for v in self._in_vars}
        #: (input position, name) of the echo outputs, after the FMU's own outputs
        self._echo = [(i, v.name) for i, v in enumerate(self._in_vars)
                      if echo_inputs and v.name.endswith("_nom") and v.name[:-4] in outs and v.name not in outs
                      and not _shape(v)]
        self._echo_vals = [float(in_ports[i].start) for i, _ in self._echo]
        if echo_inputs:
            import dataclasses

            out_ports = [dataclasses.replace(p, name=p.name[4:]) if p.name.startswith("out.") and p.name[4:] in
                         in_names else p for p in out_ports]
        out_ports += [Port(n, _unit(self._in_vars[i]), description="the nominal command (echo of the input)")
                      for i, n in self._echo]
        super().__init__(name, in_ports, out_ports, step_size=step_size)
        self.supports_state = bool(
            (md.coSimulation if kind == "cs" else md.modelExchange).canGetAndSetFMUstate
        )
        # ME: inputs of discrete variability can only change in event mode
        self._discrete_in = {i for i, v in enumerate(self._in_vars) if v.variability in ("discrete", "tunable")}
        self._deps = self._dependencies(md)
        self.instance = None
        self._me = None
        self.events = 0

    @staticmethod
    def _port_var(archive: FmuArchive, block: str, name: str, writable: bool):
        try:
            v = archive.variable(name)
        except ConfigurationError as exc:
            raise ConfigurationError(f"block {block!r}: {exc}") from None
        if not _is_port_type(v):
            why = _NOT_PORTS.get(v.type, f"type {v.type} is not supported")
            raise ConfigurationError(f"block {block!r}: variable {name!r} is {v.type}: {why}")
        if writable and v.causality not in ("input", "parameter"):
            raise ConfigurationError(
                f"block {block!r}: variable {name!r} has causality {v.causality!r}; an input port needs an"
                " input (or tunable parameter)"
            )
        return v

    def _dependencies(self, md) -> dict[int, tuple[int, ...]]:
        declared = {u.variable.name: u for u in md.outputs}
        in_pos = {v.name: i for i, v in enumerate(self._in_vars)}
        all_in = tuple(range(len(self._in_vars)))
        deps = {}
        for j, v in enumerate(self._out_vars):
            u = declared.get(v.name)
            if u is None or u.dependencies is None:
                # not an output, or dependencies not declared: conservative
                deps[j] = all_in if v.causality != "parameter" else ()
            else:
                deps[j] = tuple(sorted(in_pos[d.name] for d in u.dependencies if d.name in in_pos))
        for k, (i, _) in enumerate(getattr(self, "_echo", ())):
            deps[len(self._out_vars) + k] = (i,)
        return deps

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return self._deps

    def filter_signals(self) -> dict | None:
        """The columns of the filter statistics, for an FMU written by ``testbed export-filter``; else None."""
        return exported_filter_signals(self.md, self.name, [p.name for p in self.inputs],
                                       [p.name for p in self.outputs])

    def plausible_ranges(self) -> dict[str, tuple[float, float]]:
        """The ``min`` / ``max`` the model description declares for each output (unbounded sides are infinite)."""
        out = {}
        for v in self._out_vars:
            lo = float(v.min) if getattr(v, "min", None) is not None else -math.inf
            hi = float(v.max) if getattr(v, "max", None) is not None else math.inf
            if math.isfinite(lo) or math.isfinite(hi):
                out[v.name] = (lo, hi)
        return out

    def command_bounds(self) -> tuple[list[float], list[float]] | None:
        """For an exported safety filter, the bounds of its filtered commands: its ``<u>_min`` / ``<u>_max``
        parameters where it has them (the QP filters), else the ``min`` / ``max`` the export declared on the
        command outputs (the predictive and adaptive filters), infinite where neither; None for other FMUs."""
        declared = [v for v in self._out_vars if v.min is not None or v.max is not None]
        cols = self.filter_signals()
        by_name = {v.name: v for v in self.md.modelVariables}

        def value(n: str, default: float) -> float:
            if n in self.start_values:
                return float(self.start_values[n])
            v = by_name.get(n)
            return float(v.start) if v is not None and v.start is not None else default

        def attr(v, key: str, default: float) -> float:
            x = getattr(v, key, None) if v is not None else None
            return float(x) if x is not None else default

        if cols and "u" in cols:
            us = [c.partition(".")[2] for c in cols["u"]]
            return ([value(f"{u}_min", attr(by_name.get(u), "min", -math.inf)) for u in us],
                    [value(f"{u}_max", attr(by_name.get(u), "max", math.inf)) for u in us])
        if declared:
            return [attr(v, "min", -math.inf) for v in declared], [attr(v, "max", math.inf) for v in declared]
        return None

    def describe(self) -> str:
        return f"FMU {self.name!r} ({self.path.name}, FMI {self.fmi_version} {self.kind.upper()})"

    @property
    def log(self) -> list[str]:
        """The FMU's log messages of the current (or last) run."""
        if self.instance is not None:
            return self.instance.log
        return getattr(self, "_last_log", [])

    # -- lifecycle ---------------------------------------------------------
    def setup(self, ctx: RunContext) -> None:
        archive = open_fmu(self.path, Path(ctx.workdir) / "fmu")
        self._ctx = ctx
        inst = make_instance(archive, self.kind, self.name)
        inst.instantiate(logging=self.logging)
        self.instance = inst
        by_name = {v.name: v for v in archive.md.modelVariables}
        for n, value in self.start_values.items():
            inst.set_start(by_name[n], value)
        inst.enter_initialization(ctx.start_time, ctx.stop_time, self.tolerance)
        self.events = 0
        if self.kind == "cs":
            self.do_step = inst.stepper()
            return
        from testbed.fmi.modelexchange import ModelExchange

        me = self._me = ModelExchange(inst, self.solver, tolerance=self.tolerance, start_time=ctx.start_time,
                                      stop_time=ctx.stop_time)
        self.do_step = me.stepper(plain=not self._discrete_in)
        raw, c = inst._raw(inst.F_SET_TIME)
        from ctypes import c_double

        def set_time(t: float) -> None:
            s = raw(c, c_double(t))
            if s > 1:
                raise FmiCallError(inst.F_SET_TIME, s, inst.log)
        self._set_time = set_time

    def initialize(self, t0: float) -> None:
        inst = self.instance
        inst.exit_initialization()
        if self.kind == "me":
            self._me.initialize(t0)

    def _groups(self, variables, which):
        """Runs of consecutive ports of one FMI type: ``(type, vrs, n_values, names)`` in port order."""
        groups: list[list] = []
        for i in which:
            v = variables[i]
            names = [v.name] if not _shape(v) else [f"{v.name}[{k + 1}]" for k in range(_size(v))]
            if groups and groups[-1][0] == v.type:
                g = groups[-1]
                g[1].append(v.valueReference)
                g[2] += _size(v)
                g[3] += names
            else:
                groups.append([v.type, [v.valueReference], _size(v), names])
        return groups

    def _setter(self, which):
        inst = self.instance
        parts = [(inst.value_setter(t, vrs, n, names), n) for t, vrs, n, names in self._groups(self._in_vars, which)]
        if len(parts) == 1:
            return parts[0][0]
        bounds, k = [], 0
        for s, n in parts:
            bounds.append((s, k, k + n))
            k += n

        def setter(values):
            for s, a, b in bounds:
                s(values[a:b])
        return setter

    def input_setter(self, which: tuple[int, ...]):
        setter = self._input_setter(which)
        echo = {i: k for k, (i, _) in enumerate(self._echo)}
        keep = [(pos, echo[i]) for pos, i in enumerate(which) if i in echo]
        if not keep:
            return setter
        vals = self._echo_vals

        def set_and_echo(values) -> None:
            setter(values)
            for pos, k in keep:
                vals[k] = values[pos]
        return set_and_echo

    def _input_setter(self, which: tuple[int, ...]):
        setter = self._setter(which)
        if self.kind == "me" and self.solver == "cvode":  # an input that jumps restarts the solver
            plain_setter, me, seen = setter, self._me, [None]

            def setter(values):
                if values != seen[0]:
                    seen[0] = list(values)
                    me.inputs_changed = True
                plain_setter(values)
        discrete = [i for i in which if i in self._discrete_in]
        if self.kind != "me" or not discrete:
            return setter
        # Model Exchange: discrete inputs can only be set in event mode (FMI 2.0 section 3.2.3, FMI 3.0
        # section 3.2.2): a change is an event; unchanged, only the continuous inputs are set
        me = self._me
        cont = [i for i in which if i not in self._discrete_in]
        cont_setter = self._setter(cont) if cont else None
        d_pos, c_pos, k = [], [], 0
        for i in which:
            n = self.inputs[i].size
            (d_pos if i in self._discrete_in else c_pos).extend(range(k, k + n))
            k += n
        last = [None]

        def set_inputs(values):
            now = [values[j] for j in d_pos]
            if now != last[0]:
                last[0] = now
                me.input_event(lambda: setter(values))
            elif cont_setter is not None:
                cont_setter([values[j] for j in c_pos])
        return set_inputs

    def output_getter(self, which: tuple[int, ...]):
        n_fmu = len(self._out_vars)
        if any(j >= n_fmu for j in which):
            own = [j for j in which if j < n_fmu]
            get_own = self.output_getter(tuple(own)) if own else None
            vals = self._echo_vals
            plan = [(j >= n_fmu, j - n_fmu if j >= n_fmu else own.index(j)) for j in which]

            def get_with_echo(t: float = 0.0):
                got = get_own(t) if get_own is not None else ()
                return [vals[k] if is_echo else got[k] for is_echo, k in plan]
            return get_with_echo
        inst = self.instance
        parts = [inst.value_getter(t, vrs, n, names) for t, vrs, n, names in self._groups(self._out_vars, which)]
        if len(parts) == 1:
            get = parts[0]
        else:
            def get(_t: float = 0.0):
                out: list[float] = []
                for p in parts:
                    out.extend(p())
                return out
        if self.kind == "cs":
            return get  # takes (and ignores) the time
        set_time = self._set_time

        def get_me(t: float):
            set_time(t)
            return get()
        return get_me

    def do_step(self, t: float, h: float) -> None:  # replaced in setup by the FMU's own step
        raise ConfigurationError(f"block {self.name!r}: do_step before setup")

    # -- FMU state ---------------------------------------------------------
    def get_state(self):
        """Return an opaque FMU state (only where the FMU declares canGetAndSetFMUstate)."""
        if not self.supports_state:
            raise ConfigurationError(f"block {self.name!r}: FMU {self.path.name!r} cannot get/set its state")
        state = self.instance.get_state()
        if self.kind == "me":
            return state, self._me.snapshot()
        return state

    def set_state(self, state) -> None:
        """Restore a state from :meth:`get_state`.

        Parameters
        ----------
        state : object
            What :meth:`get_state` returned (for Model Exchange, the FMU state with the integrator's).
        """
        if not self.supports_state:
            raise ConfigurationError(f"block {self.name!r}: FMU {self.path.name!r} cannot get/set its state")
        if self.kind == "me":
            state, snap = state
            self.instance.set_state(state)
            self._me.restore(snap)
            return
        self.instance.set_state(state)

    def free_state(self, state) -> None:
        """Free a state from :meth:`get_state`.

        Parameters
        ----------
        state : object
            What :meth:`get_state` returned.
        """
        self.instance.free_state(state[0] if self.kind == "me" else state)

    def terminate(self) -> None:
        inst, self.instance = self.instance, None
        if self._me is not None:
            self.events = self._me.events
            self._me = None
        if inst is None:
            return
        try:
            inst.terminate()
        except FmiCallError:
            pass
        finally:
            self._last_log = inst.log
            inst.free()
