"""One interface for FMI 2.0 and FMI 3.0 instances (Co-Simulation and Model Exchange).

Accessors are *prepared*: :meth:`FmiInstance.float_setter`,
:meth:`FmiInstance.float_getter`, :meth:`FmiInstance.stepper` and
:meth:`FmiInstance.me_rk4` bind the raw C function, the component and
preallocated value-reference and value buffers once.  A call in the step loop
is then one call of the step-loop extension (:mod:`testbed.native.fastcall`:
the FMI function is called from C, the status checked there), or, without
the extension, one ctypes call and one status check.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from ctypes import byref, c_void_p

from testbed.core.errors import TestbedError

STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class FmiCallError(TestbedError):
    """An FMI function returned Discard, Error or Fatal (or the FMU asked to terminate)."""

    def __init__(self, function: str, status: int, log: Sequence[str] = ()) -> None:
        self.function = function
        self.status = status
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        msg = f"{function} returned {label}"
        if log:
            msg += "; FMU log: " + " | ".join(log[-5:])
        super().__init__(msg)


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
    #: C function names of the version (set by the subclass)
    F_SET_TIME = F_SET_X = F_GET_X = F_GET_DX = F_COMPLETED = ""
    F_ENTER_CT = F_GET_STATE = F_SET_STATE = F_FREE_STATE = F_TERMINATE = ""
    F_SET_FLOAT = F_GET_FLOAT = F_DO_STEP = ""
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
        from ctypes import PyDLL, c_int

        lib = getattr(self, "_pydll", None)
        if lib is None:
            lib = self._pydll = PyDLL(self.fmu.dll._name)
        fn = lib[name]
        fn.restype = c_int
        return fn, c_void_p(self.c)

    def _fast(self, name: str):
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

        def on_error(status: int, value: float) -> None:
            if status == -1:
                raise FmiCallError(f"{name} (the FMU requested termination)", 3, log)
            if status == -2:
                raise FmiCallError(f"{name} (returned early at t = {value})", 3, log)
            raise FmiCallError(name, status, log)
        return ext, cast(fn, c_void_p).value, comp.value or 0, on_error

    def _check(self, name: str, status: int) -> None:
        if status > 1:
            raise FmiCallError(name, status, self.log)

    def instantiate(self, logging: bool = False) -> None:
        raise NotImplementedError

    def enter_initialization(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        raise NotImplementedError

    def exit_initialization(self) -> None:
        raise NotImplementedError

    def set_start(self, variable, value) -> None:
        """Set a variable of any supported type (before or during initialization)."""
        raise NotImplementedError

    def float_setter(self, vrs: Sequence[int]) -> Callable[[Sequence[float]], None]:
        """``set(values)``: set the float variables ``vrs`` (raises :class:`FmiCallError` on failure)."""
        fast = self._fast(self.F_SET_FLOAT)
        if fast is None:
            return self._ctypes_setter(vrs)
        ext, fn, comp, on_error = fast
        return ext.RealSetter(self.FMI_MAJOR, fn, comp, list(vrs), on_error, self)

    def float_getter(self, vrs: Sequence[int]) -> Callable[..., Sequence[float]]:
        """``get(t=None)``: the float variables ``vrs`` (the time argument of the master is ignored)."""
        fast = self._fast(self.F_GET_FLOAT)
        if fast is None:
            return self._ctypes_getter(vrs)
        ext, fn, comp, on_error = fast
        return ext.RealGetter(self.FMI_MAJOR, fn, comp, list(vrs), on_error, self)

    def stepper(self) -> Callable[[float, float], None]:
        """Co-Simulation: return ``do_step(t, h)`` that raises :class:`FmiCallError` on failure."""
        fast = self._fast(self.F_DO_STEP)
        if fast is None:
            return self._ctypes_stepper()
        ext, fn, comp, on_error = fast
        return ext.Stepper(self.FMI_MAJOR, fn, comp, on_error, self)

    # the same through ctypes, where the step-loop extension is not available (one file per FMI version)
    def _ctypes_setter(self, vrs: Sequence[int]) -> Callable[[Sequence[float]], None]:
        raise NotImplementedError

    def _ctypes_getter(self, vrs: Sequence[int]) -> Callable[..., Sequence[float]]:
        raise NotImplementedError

    def _ctypes_stepper(self) -> Callable[[float, float], None]:
        raise NotImplementedError

    def update_discrete_states(self) -> None:
        raise NotImplementedError

    # -- Model Exchange ------------------------------------------------------
    def me_functions(self):
        """Return ``(set_time, get_x, set_x, get_dx, completed_step)`` prepared for ctypes buffers."""
        f, c, log, n = self._f, self.c, self.log, self.n_states

        def call(name):
            fn = f[name]

            def g(*args):
                s = fn(c, *args)
                if s > 1:
                    raise FmiCallError(name, s, log)
            return g

        set_time = call(self.F_SET_TIME)
        set_x_raw, get_x_raw, get_dx_raw = call(self.F_SET_X), call(self.F_GET_X), call(self.F_GET_DX)
        enter_event, term = self.BOOL(0), self.BOOL(0)
        cis, name = f[self.F_COMPLETED], self.F_COMPLETED

        def completed():
            s = cis(c, self.BOOL(1), byref(enter_event), byref(term))
            if s > 1:
                raise FmiCallError(name, s, log)
            if enter_event.value or term.value:
                raise FmiCallError(f"{name} (event or termination requested: events are not supported by the "
                                   "fixed-step ME integrator)", 3, log)
        return (set_time, lambda x: get_x_raw(x, n), lambda x: set_x_raw(x, n),
                lambda dx: get_dx_raw(dx, n), completed)

    def me_rk4(self, x):
        """``step(t, h)``: one RK4 step of the states in ``x`` (ctypes array of n doubles), or None.

        The same arithmetic as the Python integrator of
        :class:`~testbed.blocks.fmu_block.FMUBlock`, in the step-loop
        extension; None when the extension is not available.
        """
        from ctypes import addressof, cast

        from testbed.native import fastcall

        ext = fastcall.load()
        if ext is None:
            return None
        names = (self.F_SET_TIME, self.F_SET_X, self.F_GET_DX, self.F_COMPLETED)
        fns = tuple(cast(self._raw(nm)[0], c_void_p).value for nm in names)
        log = self.log

        def on_error(status: int, which: float) -> None:
            name = names[int(which)]
            if status == -3:
                raise FmiCallError(f"{name} (event or termination requested: events are not supported by the "
                                   "fixed-step ME integrator)", 3, log)
            raise FmiCallError(name, status, log)
        return ext.Rk4(self.FMI_MAJOR, fns, self.c or 0, addressof(x), len(x), on_error, (self, x))

    def enter_continuous_time_mode(self) -> None:
        self._check(self.F_ENTER_CT, self._f[self.F_ENTER_CT](self.c))

    # -- FMU state -----------------------------------------------------------
    def get_state(self):
        state = c_void_p()
        self._check(self.F_GET_STATE, self._f[self.F_GET_STATE](self.c, byref(state)))
        return state

    def set_state(self, state) -> None:
        self._check(self.F_SET_STATE, self._f[self.F_SET_STATE](self.c, state))

    def free_state(self, state) -> None:
        self._check(self.F_FREE_STATE, self._f[self.F_FREE_STATE](self.c, byref(state)))

    def terminate(self) -> None:
        self._check(self.F_TERMINATE, self._f[self.F_TERMINATE](self.c))

    def free(self) -> None:
        self.fmu.freeInstance()


def make_instance(archive, kind: str, instance_name: str) -> FmiInstance:
    """Return the :class:`FmiInstance` for the FMU's FMI version."""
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
