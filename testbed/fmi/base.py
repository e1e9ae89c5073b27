"""One interface for FMI 2.0 and FMI 3.0 instances (Co-Simulation and Model Exchange).

Accessors are *prepared*: :meth:`FmiInstance.value_setter`,
:meth:`FmiInstance.value_getter`, :meth:`FmiInstance.stepper` and
:meth:`FmiInstance.me_rk4` bind the raw C function, the component and
preallocated value-reference and value buffers once.  A call in the step loop
is then one call of the step-loop extension (:mod:`testbed.native.fastcall`:
the FMI function is called from C, the status checked there), or, without
the extension, one ctypes call and one status check.

Values of every numeric FMI type travel as Python floats (the signal bus is
float64): integers and Booleans are exact there up to 2**53, and both paths
check each conversion the same way (:func:`to_fmi`, :func:`from_fmi`): a
value that the variable's type cannot hold exactly is an error naming the
variable, never a silent rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from ctypes import (
    byref,
    c_bool,
    c_double,
    c_float,
    c_int,
    c_int8,
    c_int16,
    c_int32,
    c_int64,
    c_size_t,
    c_uint,
    c_uint8,
    c_uint16,
    c_uint32,
    c_uint64,
    c_void_p,
)

from testbed.core.errors import TerminationRequested, TestbedError

STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]

#: (FMI major version, fmpy type name) -> (type code of the step-loop extension, FMI function suffix, ctypes type)
VALUE_TYPES: dict[tuple[int, str], tuple[int, str, type]] = {
    (2, "Real"): (0, "Real", c_double), (2, "Integer"): (11, "Integer", c_int),
    (2, "Enumeration"): (11, "Integer", c_int), (2, "Boolean"): (12, "Boolean", c_int),
    (3, "Float64"): (0, "Float64", c_double), (3, "Float32"): (1, "Float32", c_float),
    (3, "Int8"): (2, "Int8", c_int8), (3, "UInt8"): (3, "UInt8", c_uint8),
    (3, "Int16"): (4, "Int16", c_int16), (3, "UInt16"): (5, "UInt16", c_uint16),
    (3, "Int32"): (6, "Int32", c_int32), (3, "UInt32"): (7, "UInt32", c_uint32),
    (3, "Int64"): (8, "Int64", c_int64), (3, "UInt64"): (9, "UInt64", c_uint64),
    (3, "Boolean"): (10, "Boolean", c_bool), (3, "Enumeration"): (8, "Int64", c_int64),
}
_LABEL = ["Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
          "Boolean", "Integer", "Boolean"]
_RANGE = {2: (-128.0, 127.0), 3: (0.0, 255.0), 4: (-32768.0, 32767.0), 5: (0.0, 65535.0),
          6: (-2147483648.0, 2147483647.0), 7: (0.0, 4294967295.0), 11: (-2147483648.0, 2147483647.0)}
_EXACT = 9007199254740992  # 2**53


def _value_error(code: int, x, name: str, why: str) -> ValueError:
    text = str(x) if isinstance(x, int) else f"{x:.17g}"
    return ValueError(f"{_LABEL[code]} variable {name!r}: {text} {why}")


def to_fmi(code: int, x: float, name: str):
    """``x`` (a float of the signal bus) as a value of the FMI type ``code``; ValueError when not exact.

    The same checks as the step-loop extension's typed setters, with the same message.

    Parameters
    ----------
    code : int
        The FMI type code of the variable (0 Float64, 1 Float32, 2-9 the integer types, 10/12 Boolean).
    x : float
        The value.
    name : str
        The variable's name, for the message.

    Returns
    -------
    float, int or bool
    """
    if code == 0:
        return x
    if code == 1:
        f = c_float(x).value
        if f != x and x == x:
            raise _value_error(code, x, name, "is not exactly representable as a Float32 (insert a conversion block)")
        return f
    if code in (10, 12):
        if x != 0.0 and x != 1.0:
            raise _value_error(code, x, name, "is not a Boolean (0 or 1)")
        return x != 0.0
    if code == 8:
        ok = -9223372036854775808.0 <= x < 9223372036854775808.0
    elif code == 9:
        ok = 0.0 <= x < 18446744073709551616.0
    else:
        lo, hi = _RANGE[code]
        ok = lo <= x <= hi
    if not ok or (x < 9223372036854775808.0 and x != int(x)):
        raise _value_error(code, x, name, "is not an integer in the range of the type (insert a conversion block)")
    return int(x)


def from_fmi(code: int, v, name: str) -> float:
    """An FMI value as a float of the signal bus; ValueError for an integer beyond 2**53.

    Parameters
    ----------
    code : int
        The FMI type code of the variable (0 Float64, 1 Float32, 2-9 the integer types, 10/12 Boolean).
    v : float, int or bool
        The value read from the FMU.
    name : str
        The variable's name, for the message.

    Returns
    -------
    float
    """
    if code in (8, 9) and not -_EXACT <= v <= _EXACT:
        raise _value_error(code, int(v), name, "is beyond 2^53: not exact on the float64 signal bus")
    return float(v)


class FmiCallError(TestbedError):
    """An FMI function returned Discard, Error or Fatal.

    Parameters
    ----------
    function : str
        The C function's name (``fmi2DoStep``).
    status : int
        The status it returned (2 Discard, 3 Error, 4 Fatal).
    log : sequence of str
        The FMU's log; its last five messages are quoted.
    """

    def __init__(self, function: str, status: int, log: Sequence[str] = ()) -> None:
        self.function = function
        self.status = status
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        msg = f"{function} returned {label}"
        if log:
            msg += "; FMU log: " + " | ".join(log[-5:])
        super().__init__(msg)


class MeCalls:
    """The Model Exchange functions of one instance, through ctypes, for event handling (not per step).

    Each method checks the status (raising :class:`FmiCallError`); buffers are ctypes arrays of doubles, one
    value per continuous state (``x``, ``dx``, nominals) or per event indicator (``z``).

    Parameters
    ----------
    inst : FmiInstance
        An instantiated Model Exchange FMU.
    """

    def __init__(self, inst: FmiInstance) -> None:
        self._inst = inst
        raw = inst._raw
        self._c = c_void_p(inst.c)
        self._log = inst.log
        names = {"set_time": inst.F_SET_TIME, "set_x": inst.F_SET_X, "get_x": inst.F_GET_X,
                 "get_dx": inst.F_GET_DX, "get_z": inst.F_GET_Z, "completed": inst.F_COMPLETED,
                 "enter_event": inst.F_ENTER_EVENT, "enter_ct": inst.F_ENTER_CT, "nominals": inst.F_NOMINALS}
        self._fn = {k: raw(v)[0] for k, v in names.items()}
        self._names = names
        self._b = inst.BOOL
        self._flag1, self._flag2 = inst.BOOL(0), inst.BOOL(0)

    def _call(self, key: str, *args) -> None:
        s = self._fn[key](self._c, *args)
        if s > 1:
            raise FmiCallError(self._names[key], s, self._log)

    def set_time(self, t: float) -> None:
        """``fmiXSetTime`` to ``t`` [s].

        Parameters
        ----------
        t : float
            Time [s].
        """
        self._call("set_time", c_double(t))

    def set_x(self, x) -> None:
        """``fmiXSetContinuousStates`` from the buffer ``x``.

        Parameters
        ----------
        x : ctypes array of double
            Buffer of the n continuous states.
        """
        self._call("set_x", x, c_size_t(len(x)))

    def get_x(self, x) -> None:
        """``fmiXGetContinuousStates`` into the buffer ``x``.

        Parameters
        ----------
        x : ctypes array of double
            Buffer of the n continuous states.
        """
        self._call("get_x", x, c_size_t(len(x)))

    def get_dx(self, dx) -> None:
        """``fmiXGetDerivatives`` into the buffer ``dx``.

        Parameters
        ----------
        dx : ctypes array of double
            Buffer of the n state derivatives.
        """
        self._call("get_dx", dx, c_size_t(len(dx)))

    def get_z(self, z) -> None:
        """``fmiXGetEventIndicators`` into the buffer ``z``.

        Parameters
        ----------
        z : ctypes array of double
            Buffer of the event indicators.
        """
        self._call("get_z", z, c_size_t(len(z)))

    def nominals(self, x) -> None:
        """``fmiXGetNominalsOfContinuousStates`` into the buffer ``x``.

        Parameters
        ----------
        x : ctypes array of double
            Buffer of the n nominal values.
        """
        self._call("nominals", x, c_size_t(len(x)))

    def completed(self) -> tuple[bool, bool]:
        """``completedIntegratorStep``: ``(enter_event_mode, terminate_simulation)``."""
        self._call("completed", self._b(1), byref(self._flag1), byref(self._flag2))
        return bool(self._flag1.value), bool(self._flag2.value)

    def enter_event_mode(self) -> None:
        """``fmiXEnterEventMode``."""
        self._inst.enter_event_mode()

    def update_discrete_states(self):
        """One event iteration (see :meth:`FmiInstance.update_discrete_states`)."""
        return self._inst.update_discrete_states()

    def enter_continuous_time_mode(self) -> None:
        """``fmiXEnterContinuousTimeMode``."""
        self._call("enter_ct")


class FmiInstance:
    """Version-independent handle of one FMU instance.

    Subclasses (one per FMI version) name their C functions in the class
    attributes below and implement what differs in signature; everything
    else is shared here.

    Parameters
    ----------
    archive : FmuArchive
        The unpacked FMU.
    kind : {"cs", "me"}
        Co-Simulation or Model Exchange.
    instance_name : str
        Name passed to the FMU (shows in its log).
    """

    kind: str
    log: list[str]
    n_states: int = 0
    n_indicators: int = 0
    #: C function names of the version (set by the subclass)
    F_SET_TIME = F_SET_X = F_GET_X = F_GET_DX = F_COMPLETED = F_GET_Z = F_NOMINALS = ""
    F_ENTER_CT = F_ENTER_EVENT = F_GET_STATE = F_SET_STATE = F_FREE_STATE = F_TERMINATE = ""
    F_SET_FLOAT = F_GET_FLOAT = F_DO_STEP = F_PREFIX = ""
    BOOL: type = bool
    FMI_MAJOR: int = 0

    def _open(self, archive, kind: str, instance_name: str, cs_class, me_class) -> None:
        from testbed.core.errors import ConfigurationError

        md = archive.md
        self.kind, self.log = kind, []
        iface = md.coSimulation if kind == "cs" else md.modelExchange
        if iface is None:
            raise ConfigurationError(f"FMU {archive.path.name!r} has no "
                                     f"{'Co-Simulation' if kind == 'cs' else 'Model Exchange'} interface")
        self.iface = iface
        self.fmu = (cs_class if kind == "cs" else me_class)(
            guid=md.guid, unzipDirectory=str(archive.unzipdir), modelIdentifier=iface.modelIdentifier,
            instanceName=instance_name)
        self.n_states = md.numberOfContinuousStates
        self.n_indicators = md.numberOfEventIndicators if kind == "me" else 0
        self._f = self.fmu._functions

    def _raw(self, name: str):
        """``(function, component)`` for calls in the step loop.

        fmpy's function objects carry ``argtypes``, so ctypes converts every
        argument on every call, and they release and re-take the interpreter
        lock around each call.  The step loop instead passes arguments that are
        ctypes objects already (value-reference and value buffers built once)
        to a pointer of the same C function obtained through ``ctypes.PyDLL``
        (the library is loaded once; dlopen returns the same handle), which
        keeps the lock: a run is single-threaded, and the FMU's log callback
        re-enters Python on the same thread.
        """
        from ctypes import PyDLL

        lib = getattr(self, "_pydll", None)
        if lib is None:
            lib = self._pydll = PyDLL(self.fmu.dll._name)
        fn = lib[name]
        fn.restype = c_int
        return fn, c_void_p(self.c)

    def _step_error(self, name: str) -> Callable[[int, float], None]:
        """What a failed ``doStep`` raises: :class:`TerminationRequested` when the FMU asks to stop."""
        log = self.log

        def on_error(status: int, value: float) -> None:
            if status == -1:
                raise TerminationRequested(f"{name}: terminateSimulation", value)
            if status == -2:
                raise FmiCallError(f"{name} (returned early at t = {value})", 3, log)
            if status == 2:
                stopped = self.terminated_status()
                if stopped is not None:
                    raise TerminationRequested(f"{name} returned Discard with fmi2Terminated", stopped)
                raise FmiCallError(f"{name} (the FMU discarded the step; the master does not repeat steps)",
                                   status, log)
            raise FmiCallError(name, status, log)
        return on_error

    def terminated_status(self) -> float | None:
        """After a discarded Co-Simulation step: the time reached when the FMU asks to terminate, else None."""
        return None

    def _fast(self, name: str, on_error: Callable | None = None):
        """``(extension, address of the C function, address of the component, on_error)``, or None.

        The step-loop extension (:mod:`testbed.native.fastcall`) calls the FMU's
        function directly, without ctypes' per-call conversion; ``on_error`` is
        what it calls on a failed status (it raises :class:`FmiCallError`).
        """
        from ctypes import cast

        from testbed.native import fastcall

        ext = fastcall.load()
        if ext is None:
            return None
        fn, comp = self._raw(name)
        log = self.log
        if on_error is None:
            def on_error(status: int, value: float) -> None:
                raise FmiCallError(name, status, log)
        return ext, cast(fn, c_void_p).value, comp.value or 0, on_error

    def _check(self, name: str, status: int) -> None:
        if status > 1:
            raise FmiCallError(name, status, self.log)

    def instantiate(self, logging: bool = False) -> None:
        """Instantiate the FMU (``fmi2Instantiate`` / ``fmi3InstantiateCoSimulation`` or ``...ModelExchange``).

        Parameters
        ----------
        logging : bool
            Whether the FMU's log is collected in :attr:`log`.
        """
        raise NotImplementedError

    def enter_initialization(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        """Set up the experiment and enter initialization mode.

        Parameters
        ----------
        start_time : float
            Start time [s].
        stop_time : float or None
            Stop time [s], None when not defined.
        tolerance : float or None
            Relative tolerance of the FMU's own solver, None when not defined.
        """
        raise NotImplementedError

    def exit_initialization(self) -> None:
        """Leave initialization mode (into step mode, or event mode for Model Exchange)."""
        raise NotImplementedError

    def set_start(self, variable, value) -> None:
        """Set a variable of any supported type (before or during initialization).

        Parameters
        ----------
        variable : fmpy ScalarVariable
            The variable of the model description.
        value : float, int, bool, str or sequence
            Its value (a sequence for an FMI 3.0 array).
        """
        raise NotImplementedError

    # -- typed access ----------------------------------------------------------
    def _value_type(self, fmi_type: str) -> tuple[int, str, type]:
        try:
            return VALUE_TYPES[(self.FMI_MAJOR, fmi_type)]
        except KeyError:
            from testbed.core.errors import ConfigurationError

            raise ConfigurationError(f"FMI {self.FMI_MAJOR}.0 variables of type {fmi_type} cannot carry signals"
                                     ) from None

    def value_setter(self, fmi_type: str, vrs: Sequence[int], n_values: int | None = None,
                     names: Sequence[str] | None = None) -> Callable[[Sequence[float]], None]:
        """``set(values)``: set the variables ``vrs`` of type ``fmi_type`` from floats (one per array element).

        Parameters
        ----------
        fmi_type : str
            fmpy's type name (``"Real"``, ``"Integer"``, ``"Boolean"``, ``"Enumeration"``; FMI 3.0
            ``"Float64"``, ``"Int8"`` ... ``"UInt64"``, ``"Boolean"``, ``"Enumeration"``).
        vrs : sequence of int
            Value references.
        n_values : int, optional
            Number of values (array elements); default ``len(vrs)``.
        names : sequence of str, optional
            One variable name per value, for the messages of failed conversions.
        """
        code, suffix, ctype = self._value_type(fmi_type)
        n_values = len(vrs) if n_values is None else n_values
        names = tuple(names) if names is not None else tuple(f"vr {v}" for v in vrs)
        fname = f"fmi{self.FMI_MAJOR}Set{suffix}"
        fast = self._fast(fname)
        if fast is None:
            return self._ctypes_rw(fname, code, ctype, vrs, n_values, names, setter=True)
        ext, fn, comp, on_error = fast
        if code == 0 and n_values == len(vrs):
            return ext.RealSetter(self.FMI_MAJOR, fn, comp, list(vrs), on_error, self)
        return ext.TypedSetter(self.FMI_MAJOR, code, fn, comp, list(vrs), n_values, names, on_error, self)

    def value_getter(self, fmi_type: str, vrs: Sequence[int], n_values: int | None = None,
                     names: Sequence[str] | None = None) -> Callable[..., Sequence[float]]:
        """``get(t=None)``: the variables ``vrs`` as floats (see :meth:`value_setter`; the time is ignored).

        Parameters
        ----------
        fmi_type : str
            The variables' type (``Real``, ``Integer``, ``Float32``, ``Int64``, ``Boolean`` ...).
        vrs : sequence of int
            Value references.
        n_values : int, optional
            Number of values (default one per reference; more for FMI 3.0 arrays).
        names : sequence of str, optional
            Variable names, for messages.

        Returns
        -------
        callable
        """
        code, suffix, ctype = self._value_type(fmi_type)
        n_values = len(vrs) if n_values is None else n_values
        names = tuple(names) if names is not None else tuple(f"vr {v}" for v in vrs)
        fname = f"fmi{self.FMI_MAJOR}Get{suffix}"
        fast = self._fast(fname)
        if fast is None:
            return self._ctypes_rw(fname, code, ctype, vrs, n_values, names, setter=False)
        ext, fn, comp, on_error = fast
        if code == 0 and n_values == len(vrs):
            return ext.RealGetter(self.FMI_MAJOR, fn, comp, list(vrs), on_error, self)
        return ext.TypedGetter(self.FMI_MAJOR, code, fn, comp, list(vrs), n_values, names, on_error, self)

    def _ctypes_rw(self, fname: str, code: int, ctype: type, vrs: Sequence[int], n_values: int,
                   names: tuple[str, ...], *, setter: bool):
        """The typed accessor through ctypes: the same conversions and checks as the extension."""
        n = len(vrs)
        vr, buf = (c_uint * n)(*vrs), (ctype * n_values)()
        (fn, c), log = self._raw(fname), self.log
        args = (c, vr, c_size_t(n), buf) + ((c_size_t(n_values),) if self.FMI_MAJOR == 3 else ())
        if setter:
            if code == 0:
                def set_values(values):
                    buf[:] = values
                    s = fn(*args)
                    if s > 1:
                        raise FmiCallError(fname, s, log)
            else:
                def set_values(values):
                    if len(values) != n_values:
                        raise ValueError(f"expected {n_values} values, got {len(values)}")
                    buf[:] = [to_fmi(code, float(x), nm) for x, nm in zip(values, names)]
                    s = fn(*args)
                    if s > 1:
                        raise FmiCallError(fname, s, log)
            return set_values
        if code == 0:
            def get_values(_t: float = 0.0):
                s = fn(*args)
                if s > 1:
                    raise FmiCallError(fname, s, log)
                return buf
        else:
            def get_values(_t: float = 0.0):
                s = fn(*args)
                if s > 1:
                    raise FmiCallError(fname, s, log)
                return tuple([from_fmi(code, v, nm) for v, nm in zip(buf, names)])
        return get_values

    def float_setter(self, vrs: Sequence[int]) -> Callable[[Sequence[float]], None]:
        """``set(values)``: set the float variables ``vrs`` (raises :class:`FmiCallError` on failure).

        Parameters
        ----------
        vrs : sequence of int
            Value references of ``Real`` (FMI 2.0) or ``Float64`` (FMI 3.0) variables.

        Returns
        -------
        callable
        """
        return self.value_setter("Real" if self.FMI_MAJOR == 2 else "Float64", vrs)

    def float_getter(self, vrs: Sequence[int]) -> Callable[..., Sequence[float]]:
        """``get(t=None)``: the float variables ``vrs`` (the time argument of the master is ignored).

        Parameters
        ----------
        vrs : sequence of int
            Value references of ``Real`` (FMI 2.0) or ``Float64`` (FMI 3.0) variables.

        Returns
        -------
        callable
        """
        return self.value_getter("Real" if self.FMI_MAJOR == 2 else "Float64", vrs)

    def stepper(self) -> Callable[[float, float], None]:
        """Co-Simulation: ``do_step(t, h)``; raises :class:`FmiCallError` on failure and
        :class:`~testbed.core.errors.TerminationRequested` when the FMU asks to stop."""
        on_error = self._step_error(self.F_DO_STEP)
        fast = self._fast(self.F_DO_STEP, on_error)
        if fast is None:
            return self._ctypes_stepper(on_error)
        ext, fn, comp, on_error = fast
        return ext.Stepper(self.FMI_MAJOR, fn, comp, on_error, self)

    def _ctypes_stepper(self, on_error) -> Callable[[float, float], None]:
        raise NotImplementedError

    def update_discrete_states(self) -> tuple[bool, bool, bool, bool, bool, float]:
        """One event iteration: ``(again, terminate, nominals_changed, values_changed, next_defined, next_time)``."""
        raise NotImplementedError

    # -- Model Exchange ------------------------------------------------------
    def me_calls(self) -> MeCalls:
        """The Model Exchange functions for event handling (ctypes; see :class:`MeCalls`)."""
        return MeCalls(self)

    def me_rk4(self, x, events=None):
        """``step(t, h) -> flags``: one RK4 step of the states in ``x`` in the step-loop extension, or None.

        ``x`` is a ctypes array of the n states; ``events``, when the FMU has event
        indicators, ``(z, z_prev, start)``: ctypes arrays of nz, nz and 2n doubles
        (the indicators after the step, before it, and x and its derivative at the
        step's start).  The flags are those of
        :class:`~testbed.fmi.modelexchange.Rk4Step`, which does the same
        arithmetic in Python; None when the extension is not available.

        Parameters
        ----------
        x : ctypes array of double
            The n states, updated in place.
        events : tuple of ctypes arrays, optional
            ``(z, z_prev, start)`` as above.

        Returns
        -------
        callable or None
        """
        from ctypes import addressof, cast

        from testbed.native import fastcall

        ext = fastcall.load()
        if ext is None:
            return None
        names = (self.F_SET_TIME, self.F_SET_X, self.F_GET_DX, self.F_COMPLETED, self.F_GET_Z)
        fns = tuple(cast(self._raw(nm)[0], c_void_p).value for nm in names[:4])
        log = self.log

        def on_error(status: int, which: float) -> None:
            raise FmiCallError(names[int(which)], status, log)
        ev = None
        if events is not None:
            z, z_prev, start = events
            ev = (cast(self._raw(self.F_GET_Z)[0], c_void_p).value, addressof(z), addressof(z_prev),
                  addressof(start), len(z))
        return ext.Rk4(self.FMI_MAJOR, fns, self.c or 0, addressof(x), len(x), on_error, (self, x, events), ev)

    def enter_event_mode(self) -> None:
        """Enter event mode (Model Exchange)."""
        self._check(self.F_ENTER_EVENT, self._f[self.F_ENTER_EVENT](self.c))

    def enter_continuous_time_mode(self) -> None:
        """Enter continuous-time mode (Model Exchange)."""
        self._check(self.F_ENTER_CT, self._f[self.F_ENTER_CT](self.c))

    # -- FMU state -----------------------------------------------------------
    def get_state(self):
        """A copy of the FMU's full state (``fmiXGetFMUState``), to pass to :meth:`set_state`."""
        state = c_void_p()
        self._check(self.F_GET_STATE, self._f[self.F_GET_STATE](self.c, byref(state)))
        return state

    def set_state(self, state) -> None:
        """Restore a state from :meth:`get_state`.

        Parameters
        ----------
        state : ctypes.c_void_p
            The FMU state handle.
        """
        self._check(self.F_SET_STATE, self._f[self.F_SET_STATE](self.c, state))

    def free_state(self, state) -> None:
        """Free a state from :meth:`get_state`.

        Parameters
        ----------
        state : ctypes.c_void_p
            The FMU state handle.
        """
        self._check(self.F_FREE_STATE, self._f[self.F_FREE_STATE](self.c, byref(state)))

    def terminate(self) -> None:
        """End the simulation (``fmiXTerminate``); the instance can still be freed."""
        self._check(self.F_TERMINATE, self._f[self.F_TERMINATE](self.c))

    def free(self) -> None:
        """Free the instance."""
        self.fmu.freeInstance()


def make_instance(archive, kind: str, instance_name: str) -> FmiInstance:
    """Return the :class:`FmiInstance` for the FMU's FMI version.

    Parameters
    ----------
    archive : FmuArchive
        The unpacked FMU.
    kind : {"cs", "me"}
        Co-Simulation or Model Exchange.
    instance_name : str
        Name passed to the FMU.

    Returns
    -------
    FmiInstance
    """
    from testbed.core.errors import ConfigurationError

    major = archive.fmi_major
    if major == 2:
        from testbed.fmi.fmi2 import Fmi2Instance

        return Fmi2Instance(archive, kind, instance_name)
    if major == 3:
        from testbed.fmi.fmi3 import Fmi3Instance

        return Fmi3Instance(archive, kind, instance_name)
    raise ConfigurationError(
        f"FMU {archive.path.name!r} is FMI {archive.md.fmiVersion}; supported are FMI 2.0 and 3.0"
    )


__all__ = ["FmiCallError", "FmiInstance", "MeCalls", "VALUE_TYPES", "from_fmi", "make_instance", "to_fmi"]
