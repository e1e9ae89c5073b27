"""The C form of a block: one interface between the blocks that have a C implementation and their users.

A block kind that can run in C (a safety filter, an adaptive controller)
implements ``c_form(step_size=...) -> CForm``.  The :class:`CForm` holds a
complete C source and the layout of its one double buffer ``io``; it is all
that :mod:`testbed.export` needs to write an FMU (it knows nothing else of
the block), and all that :class:`CFormEngine` needs to run the same source in
this process.  A new kind becomes exportable by implementing ``c_form``.

C contract of :attr:`CForm.source` (every function is ``TB_EXPORT``:
visible in the in-process library, hidden inside an FMU)::

    void tbx_reset(double* io);                     internal state at the start (inputs and parameters
                                                    already hold their start values)
    int  tbx_prepare(double* io, char* msg, int n); after a parameter change: derive data, check values;
                                                    0, or nonzero with a message naming the parameter
    int  tbx_eval(double* io);                      outputs from inputs, parameters and internal state
                                                    (0; nonzero: evaluation failed)
    int  tbx_advance(double* io);                   advance the internal state over the step h written at
                                                    io[h_offset], inputs held (after tbx_eval at the step's
                                                    start); 0, or nonzero: the step failed

The buffer holds everything that defines the future of an instance, so an
FMU state is a copy of it (and of the time).
"""

from __future__ import annotations

import ctypes
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from testbed.core.errors import ConfigurationError, SimulationError
from testbed.native import fastcall
from testbed.native.compiler import CompileError, compile_shared

__all__ = ["CForm", "CFormEngine", "CVariable", "ExportError", "NativeIO", "OUT_PREFIX", "TB_EXPORT_PREAMBLE",
           "c_double", "has_c_form"]

#: FMU name prefix of an output that has an input's name in the block
OUT_PREFIX = "out."


class ExportError(ConfigurationError):
    """A block cannot be given a C form (or exported as an FMU); the message says why."""


#: first lines of a C form's source: TB_EXPORT (visible in-process, hidden in an FMU built with -DTB_HIDDEN)
TB_EXPORT_PREAMBLE = """#include <math.h>
#ifndef TB_EXPORT
#if defined(TB_HIDDEN)
#define TB_EXPORT
#elif defined(_WIN32)
#define TB_EXPORT __declspec(dllexport)
#elif defined(__GNUC__)
#define TB_EXPORT __attribute__((visibility("default")))
#else
#define TB_EXPORT
#endif
#endif
"""


def c_double(v: float) -> str:
    """A C literal of ``v`` (``INFINITY`` / ``-INFINITY``, round-trip precision otherwise).

    Parameters
    ----------
    v : float
        The value.
    """
    v = float(v)
    if v == float("inf"):
        return "INFINITY"
    if v == float("-inf"):
        return "-INFINITY"
    if v != v:
        return "NAN"
    return repr(v)


@dataclass
class CVariable:
    """One scalar of a C form: an input, a tunable parameter or an output.

    Attributes
    ----------
    name : str
        The port / FMU variable name.
    offset : int
        Position in the buffer ``io``.
    unit : str
    start : float
        Start value (inputs, parameters).
    description : str
    positive : bool
        Parameters: the value must be > 0.
    deps : tuple of int or None
        Outputs: positions (in :attr:`CForm.inputs`) of the inputs it depends on at the same instant;
        None: every input.
    init_deps : tuple of int or None
        Outputs: positions (in :attr:`CForm.parameters`) of the parameters it depends on; None: every one.
    bounds : (float, float) or None
        Outputs: the hard bounds of a filtered command (written as ``min`` / ``max`` where finite; the
        FMU block reads them back as the command bounds of the parked-filter health check).
    type : {"Float64", "Int32"}
        Outputs: ``"Int32"`` for a code (status, policy, an active-set mask): an Integer (FMI 2.0) / Int32
        (FMI 3.0) variable of discrete variability, its value integral.
    """

    name: str
    offset: int
    unit: str = ""
    start: float = 0.0
    description: str = ""
    positive: bool = False
    deps: tuple[int, ...] | None = None
    init_deps: tuple[int, ...] | None = None
    bounds: tuple[float, float] | None = None
    type: str = "Float64"


@dataclass
class CForm:
    """A block's C implementation and the layout of its buffer (module docstring).

    Attributes
    ----------
    name : str
        Block name (the default model identifier).
    kind : str
        What the block is, one line (model description ``description``).
    engine : str
        What runs in C, one line (written into the model description: the engine that actually runs).
    source : str
        The complete C source (module docstring for its functions).
    n_io : int
        Doubles in ``io``.
    h_offset : int
        Where :func:`tbx_advance` reads the step [s].
    inputs, parameters, outputs : list of CVariable
    stateful : bool
        Whether ``tbx_advance`` changes the buffer (adaptive laws, auxiliary states, budgets).
    resources : dict of str to bytes
        Files for the FMU's ``resources/`` folder (documentation of tables compiled into the source).
    """

    name: str
    kind: str
    engine: str
    source: str
    n_io: int
    h_offset: int
    inputs: list[CVariable]
    parameters: list[CVariable]
    outputs: list[CVariable]
    stateful: bool = False
    resources: dict[str, bytes] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # a block may have an input and an output of the same name (the GCAS state h and the safety function h);
        # an FMU may not: the output is named "out.<name>" there (FMUBlock(echo_inputs=True) gives it its port
        # name back)
        ins = {v.name for v in self.inputs}
        for v in self.outputs:
            if v.name in ins:
                v.name = OUT_PREFIX + v.name
        names = [v.name for v in (*self.inputs, *self.parameters, *self.outputs)]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ExportError(f"C form of {self.name!r}: variable names {dup} are not unique (an output may not "
                              "have an input's name)")
        for v in (*self.inputs, *self.parameters, *self.outputs):
            if not 0 <= v.offset < self.n_io:
                raise ExportError(f"C form of {self.name!r}: {v.name!r} at offset {v.offset} outside the buffer "
                                  f"of {self.n_io}")
        bad = [v.name for v in (*self.inputs, *self.parameters, *self.outputs) if v.type not in ("Float64", "Int32")
               or (v.type == "Int32" and v in (*self.inputs, *self.parameters))]
        if bad:
            raise ExportError(f"C form of {self.name!r}: {bad} must be Float64 (Int32 is for outputs)")
        if not 0 <= self.h_offset < self.n_io:
            raise ExportError(f"C form of {self.name!r}: h_offset {self.h_offset} outside the buffer")

    def key(self) -> str:
        """Everything that defines the FMU of this form (for caches)."""
        parts = [self.source, self.kind, self.engine, str(self.n_io), str(self.h_offset), str(self.stateful)]
        for group in (self.inputs, self.parameters, self.outputs):
            parts += [f"{v.name}|{v.offset}|{v.unit}|{v.start!r}|{v.positive}|{v.deps}|{v.init_deps}|{v.description}"
                      f"|{v.bounds}|{v.type}" for v in group]
        parts += [f"{k}:{len(b)}:{hash(b)}" for k, b in sorted(self.resources.items())]
        return "\n".join(parts)


def has_c_form(obj) -> bool:
    """Whether ``obj`` implements the C-form interface (a ``c_form`` method).

    Parameters
    ----------
    obj : object
        A block or a filter.
    """
    return callable(getattr(obj, "c_form", None))


class CFormEngine:
    """A C form compiled into this process: the same source an exported FMU contains.

    Parameters
    ----------
    form : CForm
    purpose : str
        For the compile error message.

    Attributes
    ----------
    io : ctypes array of double
        The buffer (start values written, :func:`tbx_reset` and :func:`tbx_prepare` run).
    """

    def __init__(self, form: CForm, purpose: str = "") -> None:
        self.form = form
        self.path = compile_shared(form.source, subdir="cforms", filename="libtbx.so", source_name="tbx.c",
                                   flags=["-ffp-contract=off"], purpose=purpose or f"the C engine of {form.name!r}")
        self._lib = ctypes.PyDLL(str(self.path))
        for fn in ("tbx_eval", "tbx_advance"):
            f = getattr(self._lib, fn)
            f.restype = ctypes.c_int
            f.argtypes = None
        self._lib.tbx_prepare.restype = ctypes.c_int
        self._lib.tbx_prepare.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]
        self._lib.tbx_reset.restype = None
        self._eval, self._advance = self._lib.tbx_eval, self._lib.tbx_advance
        self.io = self.new_buffer()

    def new_buffer(self):
        """A buffer with the start values of the inputs and parameters, reset and prepared."""
        f = self.form
        io = (ctypes.c_double * f.n_io)()
        for v in (*f.inputs, *f.parameters):
            io[v.offset] = v.start
        self.reset(io)
        return io

    def reset(self, io) -> None:
        """The internal state of ``io`` at the start, then :meth:`prepare`.

        Parameters
        ----------
        io : ctypes array of double
            A buffer of the form's layout (:meth:`new_buffer`).
        """
        self._lib.tbx_reset(io)
        self.prepare(io)

    def prepare(self, io) -> None:
        """Run ``tbx_prepare`` on ``io``; a refused parameter raises :class:`ConfigurationError`.

        Parameters
        ----------
        io : ctypes array of double
            A buffer of the form's layout (:meth:`new_buffer`).
        """
        msg = ctypes.create_string_buffer(512)
        rc = self._lib.tbx_prepare(ctypes.addressof(io), msg, 512)
        if rc != 0:
            raise ConfigurationError(f"{self.form.name}: {msg.value.decode(errors='replace')}")

    def evaluator(self, io):
        """``run() -> int``: one ``tbx_eval`` on ``io`` (through the step-loop extension when available).

        Parameters
        ----------
        io : ctypes array of double
            A buffer of the form's layout (:meth:`new_buffer`).
        """
        ext = fastcall.load()
        fn = self._eval
        if ext is None:
            return lambda: fn(io)
        return ext.IoCall(ctypes.cast(fn, ctypes.c_void_p).value, ctypes.addressof(io), len(io), 0, 0, 0,
                          (self._lib, io))

    def advancer(self, io):
        """``advance(h) -> int``: write ``h`` and run ``tbx_advance`` on ``io``.

        Parameters
        ----------
        io : ctypes array of double
            A buffer of the form's layout (:meth:`new_buffer`).
        """
        ext = fastcall.load()
        fn, k = self._advance, self.form.h_offset
        if ext is None:
            def advance(h):
                io[k] = h
                return fn(io)
            return advance
        call = ext.IoCall(ctypes.cast(fn, ctypes.c_void_p).value, ctypes.addressof(io), len(io), 0, 0, 0,
                          (self._lib, io))

        def advance_fast(h):
            io[k] = h
            return call()
        return advance_fast


def compile_form(form: CForm, *, compiled, owner: str) -> tuple[CFormEngine | None, str]:
    """Build the in-process engine of ``form`` for ``compiled`` in {True, False, "auto"}.

    Returns ``(engine or None, reason)``; ``compiled=True`` raises when it cannot be built.

    Parameters
    ----------
    form : CForm
        The C form.
    compiled : bool or "auto"
        True requires the engine, False declines it, "auto" builds it when a compiler is found.
    owner : str
        Who asks, for messages.
    """
    if compiled not in (True, False, "auto"):
        raise ConfigurationError(f"{owner}: compiled must be True, False or 'auto', got {compiled!r}")
    if not compiled:
        return None, "compiled=False"
    try:
        return CFormEngine(form, purpose=f"the C engine of {owner}"), ""
    except CompileError as exc:
        if compiled is True:
            raise
        import warnings

        warnings.warn(f"{owner} runs on the Python path: {exc}", RuntimeWarning, stacklevel=3)
        return None, f"C engine unavailable: {exc}"


def names_array(name: str, values: Sequence[str]) -> str:
    """``static const char* name[] = {...};`` of C string literals (at least one element).

    Parameters
    ----------
    name : str
        The C array's name.
    values : sequence of str
        The strings.
    """
    from testbed.fmi.packaging import c_string

    vals = [c_string(v) for v in values] or ['""']
    return f"static const char* {name}[{len(vals)}] = {{{', '.join(vals)}}};\n"


@dataclass
class EngineInfo:
    """Which engine a block runs (``"c"`` or ``"python"``) and why not C (the campaign records both).

    Parameters
    ----------
    engine : {"c", "python"}
        The engine.
    engine_reason : str
        Why not C (empty on the C engine).
    """

    engine: str
    engine_reason: str = ""


def attach_c_engine(block, form_fn, compiled, owner: str) -> EngineInfo:
    """Run a :class:`~testbed.core.block.PythonBlock` on its C form when ``compiled`` allows it.

    ``form_fn()`` gives the block's :class:`CForm` (inputs contiguous from offset 0 in port order, outputs
    contiguous in port order).  On the C engine the block's ``outputs_at`` and ``update`` are replaced by one
    ``tbx_eval`` / ``tbx_advance`` call on the form's buffer (kept as ``block._c_io``), and ``block._c_reset()``
    restores the buffer's start (call it from ``initialize``).  Returns the engine (Python when the compiler is
    missing and ``compiled = "auto"``, with the reason).

    Parameters
    ----------
    block : PythonBlock
        The block.
    form_fn : callable
        ``form_fn() -> CForm``, the block's C form.
    compiled : bool or "auto"
        As for :func:`compile_form`.
    owner : str
        Who asks, for messages.
    """
    if compiled not in (True, False, "auto"):
        raise ConfigurationError(f"{owner}: compiled must be True, False or 'auto', got {compiled!r}")
    if not compiled:
        return EngineInfo("python", "compiled=False")
    try:
        form = form_fn()
    except ExportError as exc:
        if compiled is True:
            raise
        return EngineInfo("python", f"no C form: {exc}")
    eng, reason = compile_form(form, compiled=compiled, owner=owner)
    if eng is None:
        return EngineInfo("python", reason)
    io = eng.io
    nin = len(form.inputs)
    if [v.offset for v in form.inputs] != list(range(nin)):
        raise ExportError(f"{owner}: the C form's inputs are not contiguous from 0")
    o = form.outputs[0].offset
    nout = len(form.outputs)
    if [v.offset for v in form.outputs] != list(range(o, o + nout)):
        raise ExportError(f"{owner}: the C form's outputs are not contiguous")
    ev, adv = eng.evaluator(io), eng.advancer(io)
    # struct packs the floats in one call; a ctypes slice assignment converts them one by one
    pack, unpack = struct.Struct(f"={nin}d").pack_into, struct.Struct(f"={nout}d").unpack_from
    o_bytes = o * ctypes.sizeof(ctypes.c_double)

    def outputs_at(t, u):
        pack(io, 0, *u)
        if ev():
            raise SimulationError(f"{owner}: its C step (tbx_eval) failed", block=block.name, time=t)
        return unpack(io, o_bytes)

    def update(t, h, u):
        pack(io, 0, *u)
        if adv(h):
            raise SimulationError(f"{owner}: its C step (tbx_advance) failed over h = {h:g} s", block=block.name,
                                  time=t)

    block.outputs_at, block.update = outputs_at, update
    block._c_io, block._c_engine = io, eng
    block._c_reset = lambda: eng.reset(io)
    block._native = NativeIO(ctypes.cast(eng._eval, ctypes.c_void_p).value,
                             ctypes.cast(eng._advance, ctypes.c_void_p).value, ctypes.addressof(io), nin, o, nout,
                             form.h_offset, form.stateful, update, (eng, io))
    return EngineInfo("c", "")


@dataclass(frozen=True)
class NativeIO:
    """What the master needs to run a block's C form from its own step loop (:mod:`testbed.core.native_plan`):
    the addresses of ``tbx_eval``, ``tbx_advance`` and the buffer, where inputs and outputs sit in it.

    Attributes
    ----------
    eval_fn, advance_fn, io : int
        Addresses.
    n_in : int
        Inputs at ``io[0:n_in]``, in input-value order.
    out_offset, n_out : int
        Outputs at ``io[out_offset:out_offset + n_out]``, in output-value order.
    h_offset : int
        Where ``tbx_advance`` reads the step.
    stateful : bool
        Whether ``tbx_advance`` changes the buffer (a stateless form is not advanced).
    update : callable
        The block's ``update`` installed with the engine (the master checks it is still the block's).
    keep : object
        What the addresses point into (kept alive).
    """

    eval_fn: int
    advance_fn: int
    io: int
    n_in: int
    out_offset: int
    n_out: int
    h_offset: int
    stateful: bool
    update: object
    keep: object
