"""Blocks: the unit of a diagram.

A block owns named input and output ports, each with a unit, a value type
(:mod:`testbed.core.valuetypes`; float64 unless declared otherwise) and a
shape (scalar unless declared otherwise: a vector port carries several
values, set and read together, recorded one column per element).
The master never looks inside a block; it only

1. asks it, once at build time, for *prepared* accessors
   (:meth:`Block.input_setter`, :meth:`Block.output_getter`) bound to fixed
   subsets of its ports, so that value references and index arrays are
   resolved before the step loop starts, and
2. calls those accessors and :meth:`Block.do_step` inside the loop.

Semantics at a communication point ``t_k`` (the same as FMI co-simulation):
inputs set through a setter hold (zero-order hold) over the following
``do_step(t_k, h)``; outputs read through a getter are the block's outputs
at ``t_k`` given the inputs set so far.  Which outputs depend on which inputs
within the same instant (direct feedthrough) is declared by
:meth:`Block.output_dependencies`; the diagram orders evaluation from it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from testbed.core.errors import ConfigurationError

Setter = Callable[[Sequence[float]], None]
Getter = Callable[[float], Sequence[float]]


@dataclass(frozen=True)
class Port:
    """A signal port.

    Parameters
    ----------
    name : str
        Port name, unique among the block's inputs (or outputs).
    unit : str
        Unit string, for example ``"rad"``, ``"deg"``, ``"m/s"``; empty when
        dimensionless.  Connections check that units agree.
    start : float or tuple of float
        Value an *input* takes while it is not connected (one per element of
        a vector port; a single number is repeated).
    description : str
        Free text shown in listings and reports.
    type : str
        Value type (:data:`testbed.core.valuetypes.VALUE_TYPES`): ``"Float64"``
        by default, or an integer type, ``"Boolean"``, ``"Enumeration"``.
        Connections check that the output's values fit the input's type.
    shape : tuple of int
        ``()`` for a scalar; the dimensions of a vector (array) port.  The
        port's values are the elements in row-major order; a connection
        needs equal shapes.
    """

    name: str
    unit: str = ""
    start: float | tuple[float, ...] = 0.0
    description: str = ""
    type: str = "Float64"
    shape: tuple[int, ...] = ()

    @property
    def size(self) -> int:
        """Number of values (1 for a scalar)."""
        n = 1
        for d in self.shape:
            n *= d
        return n

    def starts(self) -> list[float]:
        """The start value of every element."""
        if isinstance(self.start, (tuple, list)):
            return [float(v) for v in self.start]
        return [float(self.start)] * self.size

    def element_names(self) -> list[str]:
        """``name`` for a scalar; ``name[1]``, ``name[2]`` ... (1-based, FMI style) for the elements of a vector."""
        if not self.shape:
            return [self.name]
        import itertools

        return [f"{self.name}[{','.join(str(i + 1) for i in ix)}]"
                for ix in itertools.product(*(range(d) for d in self.shape))]


def _offsets(ports: Sequence[Port]) -> tuple[int, ...]:
    out, k = [], 0
    for p in ports:
        out.append(k)
        k += p.size
    return tuple(out)


def _ports(specs: Sequence[Port | str | tuple]) -> tuple[Port, ...]:
    ports = []
    for s in specs:
        if isinstance(s, Port):
            ports.append(s)
        elif isinstance(s, str):
            ports.append(Port(s))
        else:
            ports.append(Port(*s))
    names = [p.name for p in ports]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConfigurationError(f"duplicate port names {sorted(dup)}")
    from testbed.core.valuetypes import normalize_type

    out = []
    for p in ports:
        t = normalize_type(p.type)
        if t != p.type:
            p = replace(p, type=t)
        if any(not isinstance(d, int) or d < 1 for d in p.shape):
            raise ConfigurationError(f"port {p.name!r}: shape {p.shape} must be positive integers")
        if isinstance(p.start, (tuple, list)) and len(p.start) != p.size:
            raise ConfigurationError(f"port {p.name!r}: {len(p.start)} start values for {p.size} elements")
        out.append(p)
    return tuple(out)


@dataclass
class RunContext:
    """What a block gets from the simulator at setup.

    Attributes
    ----------
    start_time, stop_time : float
        Simulation interval in seconds.
    step_size : float
        The block's own step in seconds (a multiple or divisor of the
        communication step).
    workdir : Path
        A directory that belongs to this run; blocks write files only there.
    """

    start_time: float
    stop_time: float
    step_size: float
    workdir: Path


class Block:
    """Base class of every block (plant, controller, source, filter, recorder).

    Parameters
    ----------
    name : str
        Block name, unique in a diagram; ports are addressed as
        ``"name.port"``.
    inputs, outputs : sequence of Port or str
        Port declarations, in the order used by setters and getters.
    step_size : float, optional
        The block's own step in seconds.  ``None`` means the communication
        step.  It must be an integer multiple or an integer divisor of it.
    """

    #: whether the block can save and restore its full state
    supports_state: bool = False

    def __init__(
        self,
        name: str,
        inputs: Sequence[Port | str] = (),
        outputs: Sequence[Port | str] = (),
        *,
        step_size: float | None = None,
    ) -> None:
        if not name or "." in name:
            raise ConfigurationError(f"block name {name!r} must be non-empty and contain no '.'")
        self.name = name
        try:
            self.inputs = _ports(inputs)
            self.outputs = _ports(outputs)
        except ConfigurationError as exc:
            raise ConfigurationError(f"block {name!r}: {exc}") from None
        if step_size is not None and not (step_size > 0 and math.isfinite(step_size)):
            raise ConfigurationError(f"block {name!r}: step_size must be positive, got {step_size}")
        self.step_size = step_size
        self._in_index = {p.name: i for i, p in enumerate(self.inputs)}
        self._out_index = {p.name: i for i, p in enumerate(self.outputs)}
        # position of each port's first value among all the block's input (output) values
        self.input_offsets = _offsets(self.inputs)
        self.output_offsets = _offsets(self.outputs)

    # -- structure ---------------------------------------------------------
    def input_index(self, port: str) -> int:
        """The position of input ``port`` among the block's input ports.

        Parameters
        ----------
        port : str
            Port name.

        Returns
        -------
        int
            Index into :attr:`inputs`; a :class:`ConfigurationError` naming the ports when there is no such input.
        """
        try:
            return self._in_index[port]
        except KeyError:
            raise ConfigurationError(
                f"block {self.name!r} has no input {port!r}; inputs are {list(self._in_index)}"
            ) from None

    def output_index(self, port: str) -> int:
        """The position of output ``port`` among the block's output ports.

        Parameters
        ----------
        port : str
            Port name.

        Returns
        -------
        int
            Index into :attr:`outputs`; a :class:`ConfigurationError` naming the ports when there is no such output.
        """
        try:
            return self._out_index[port]
        except KeyError:
            raise ConfigurationError(
                f"block {self.name!r} has no output {port!r}; outputs are {list(self._out_index)}"
            ) from None

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        """Map each output index to the input indices it depends on at the same instant.

        The default says every output depends on every input (conservative).
        Plants with no direct feedthrough return empty tuples, so that the
        diagram sees no false algebraic loop.
        """
        all_in = tuple(range(len(self.inputs)))
        return {j: all_in for j in range(len(self.outputs))}

    # -- lifecycle ---------------------------------------------------------
    def setup(self, ctx: RunContext) -> None:
        """Allocate resources for one run (load models, open files).

        Parameters
        ----------
        ctx : RunContext
            The run's interval, the block's step [s] and its working directory.
        """

    def initialize(self, t0: float) -> None:
        """Bring the block to its initial state at ``t0``; inputs are set first.

        Parameters
        ----------
        t0 : float
            Start time [s].
        """

    def input_setter(self, which: tuple[int, ...]) -> Setter:
        """Return a function that sets the inputs ``which`` from a value sequence.

        The sequence holds every value of those ports in order (one per
        element of a vector port).

        Parameters
        ----------
        which : tuple of int
            Input port indices, in the order of the values the setter receives.

        Returns
        -------
        callable
            ``setter(values)`` with ``values`` a sequence of floats, one per element of those ports.
        """
        raise NotImplementedError

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        """Return a function of time that returns the outputs ``which`` (every element, in order).

        Parameters
        ----------
        which : tuple of int
            Output port indices.

        Returns
        -------
        callable
            ``getter(t)`` with ``t`` in seconds, returning a sequence of floats, one per element of those ports.
        """
        raise NotImplementedError

    def do_step(self, t: float, h: float) -> None:
        """Advance the block from ``t`` to ``t + h`` with inputs held.

        Parameters
        ----------
        t : float
            Time at the start of the step [s].
        h : float
            Step length [s].
        """

    def terminate(self) -> None:
        """Release resources; called once, also after an error."""

    def plausible_ranges(self) -> dict[str, tuple[float, float]]:
        """Output port -> ``(lo, hi)``: the values beyond which the block's numbers mean nothing.

        Used by the divergence health check of a campaign run: a recorded
        signal outside its plausible range fails the run (a blow-up must
        never pass a criterion with a wide limit).  These are ranges of
        validity of the model (an aerodynamic table's span, a physical
        bound), not operating limits: leaving an envelope is a criterion's
        business.  Default: none.
        """
        return {}

    def set_input_default(self, port: str, value: float) -> None:
        """Give input ``port`` the value it holds while unconnected (its :attr:`Port.start`).

        Parameters
        ----------
        port : str
            Input port name.
        value : float
            The value, in the port's unit.
        """
        import dataclasses

        i = self.input_index(port)
        ports = list(self.inputs)
        ports[i] = dataclasses.replace(ports[i], start=float(value))
        self.inputs = tuple(ports)

    def describe(self) -> str:
        """One line naming the block and its type, for error messages and listings."""
        return f"{type(self).__name__} {self.name!r}"


class PythonBlock(Block):
    """A block written in Python: override :meth:`outputs_at` and :meth:`update`.

    Inputs are kept in ``self.u`` (a list in input-port order), so subclasses
    never deal with setters and getters.

    Parameters
    ----------
    name : str
        Block name, unique in a diagram.
    inputs, outputs : sequence of Port or str
        Port declarations, in the order of ``u`` and of the values :meth:`outputs_at` returns.
    step_size : float, optional
        The block's own step [s]; ``None`` means the communication step.
    feedthrough : bool
        Whether outputs depend on inputs at the same instant.  A controller
        or filter usually does; a source or a discrete state-space block with
        ``D = 0`` does not.
    """

    def __init__(
        self,
        name: str,
        inputs: Sequence[Port | str] = (),
        outputs: Sequence[Port | str] = (),
        *,
        feedthrough: bool = True,
        step_size: float | None = None,
    ) -> None:
        super().__init__(name, inputs, outputs, step_size=step_size)
        self.feedthrough = feedthrough
        self.u = [v for p in self.inputs for v in (p.starts() if p.shape else [p.start])]

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        deps = tuple(range(len(self.inputs))) if self.feedthrough else ()
        return {j: deps for j in range(len(self.outputs))}

    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        """Return all outputs at ``t`` given inputs ``u``.

        Parameters
        ----------
        t : float
            Time [s].
        u : list of float
            Every input value, in input-port order (one per element of a vector port).

        Returns
        -------
        sequence of float
            Every output value, in output-port order.
        """
        raise NotImplementedError

    def update(self, t: float, h: float, u: list[float]) -> None:
        """Advance internal state from ``t`` to ``t + h`` (inputs held at ``u``).

        Parameters
        ----------
        t : float
            Time at the start of the step [s].
        h : float
            Step length [s].
        u : list of float
            The inputs, held over the step.
        """

    def input_setter(self, which: tuple[int, ...]) -> Setter:
        u = self.u
        pos = _positions(self.inputs, self.input_offsets, which)
        if pos == list(range(len(u))):
            def set_all(values: Sequence[float]) -> None:
                u[:] = values
            return set_all
        if len(pos) == 1:
            i0 = pos[0]

            def set_one(values: Sequence[float]) -> None:
                u[i0] = values[0]
            return set_one
        if pos == list(range(pos[0], pos[0] + len(pos))):
            a, b = pos[0], pos[0] + len(pos)

            def set_run(values: Sequence[float]) -> None:
                u[a:b] = values
            return set_run

        def set_some(values: Sequence[float]) -> None:
            for i, v in zip(pos, values):
                u[i] = v
        return set_some

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        outputs_at, u = self.outputs_at, self.u
        pos = _positions(self.outputs, self.output_offsets, which)
        if pos == list(range(sum(p.size for p in self.outputs))):
            return lambda t: outputs_at(t, u)

        def get_some(t: float) -> Sequence[float]:
            y = outputs_at(t, u)
            return [y[j] for j in pos]
        return get_some

    def do_step(self, t: float, h: float) -> None:
        self.update(t, h, self.u)


def _positions(ports: Sequence[Port], offsets: Sequence[int], which: Sequence[int]) -> list[int]:
    """The value positions of the ports ``which`` (every element of a vector port)."""
    return [offsets[i] + k for i in which for k in range(ports[i].size)]


class FunctionBlock(PythonBlock):
    """A stateless map ``y = fn(t, u)`` as a block (gains, sums, saturations).

    Parameters
    ----------
    fn : callable
        ``fn(t, u) -> sequence of outputs``, with ``u`` in input order.
    """

    def __init__(self, name: str, inputs, outputs, fn: Callable[[float, list[float]], Sequence[float]],
                 *, step_size: float | None = None) -> None:
        super().__init__(name, inputs, outputs, feedthrough=bool(inputs), step_size=step_size)
        self.outputs_at = fn  # type: ignore[method-assign]


class BufferedBlock(Block):
    """A block whose inputs and outputs live in one flat buffer, computed lazily.

    Subclasses set ``self._io`` (a list or ctypes array: ``n_in`` inputs,
    then the outputs, then anything the computation keeps), ``self.n_in``,
    ``self._dirty = [True]`` and ``self._compute()`` (fills the outputs from
    the inputs and clears the flag).  Setters write into the buffer and mark
    it dirty; getters compute at most once per new set of inputs, so reading
    several output groups at one instant costs one evaluation.  This is the
    shape of a compiled safety filter: one C call on the block's own buffer.
    """

    def input_setter(self, which: tuple[int, ...]) -> Setter:
        io, dirty = self._io, self._dirty
        a, b = which[0], which[-1] + 1
        if which == tuple(range(a, b)):
            def set_range(values: Sequence[float]) -> None:
                io[a:b] = values
                dirty[0] = True
            return set_range

        def set_some(values: Sequence[float]) -> None:
            for i, v in zip(which, values):
                io[i] = v
            dirty[0] = True
        return set_some

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        from operator import itemgetter

        io, dirty, compute, o = self._io, self._dirty, self._compute, self.n_in
        idx = [o + j for j in which]
        a, b = idx[0], idx[-1] + 1
        if idx == list(range(a, b)):
            def get_range(t: float) -> Sequence[float]:
                if dirty[0]:
                    compute()
                return io[a:b]
            return get_range
        pick = itemgetter(*idx)
        if len(idx) == 1:
            def get_one(t: float) -> Sequence[float]:
                if dirty[0]:
                    compute()
                return (pick(io),)
            return get_one

        def get_some(t: float) -> Sequence[float]:
            if dirty[0]:
                compute()
            return pick(io)
        return get_some
