"""FMI 3.0 instances through fmpy's FMU3Slave / FMU3Model."""

from __future__ import annotations

from ctypes import byref, c_bool, c_double, c_size_t, c_uint

from testbed.core.errors import ConfigurationError
from testbed.fmi.base import FmiCallError, FmiInstance

_SETTERS = {
    "Float64": "setFloat64", "Float32": "setFloat32", "Int8": "setInt8", "UInt8": "setUInt8",
    "Int16": "setInt16", "UInt16": "setUInt16", "Int32": "setInt32", "UInt32": "setUInt32",
    "Int64": "setInt64", "UInt64": "setUInt64", "Boolean": "setBoolean", "String": "setString",
    "Enumeration": "setInt64",
}


class Fmi3Instance(FmiInstance):
    """FMI 3.0 Co-Simulation or Model Exchange instance (see :class:`FmiInstance`)."""

    F_SET_TIME, F_SET_X, F_GET_X = "fmi3SetTime", "fmi3SetContinuousStates", "fmi3GetContinuousStates"
    F_GET_DX, F_COMPLETED, F_ENTER_CT = "fmi3GetContinuousStateDerivatives", "fmi3CompletedIntegratorStep", \
        "fmi3EnterContinuousTimeMode"
    F_GET_STATE, F_SET_STATE, F_FREE_STATE = "fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState"
    F_TERMINATE = "fmi3Terminate"
    BOOL = c_bool
    FMI_MAJOR = 3
    F_SET_FLOAT, F_GET_FLOAT, F_DO_STEP = "fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep"

    def __init__(self, archive, kind: str, instance_name: str) -> None:
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        self._open(archive, kind, instance_name, FMU3Slave, FMU3Model)

    def instantiate(self, logging: bool = False) -> None:
        log = self.log

        def logger(env, status, category, message):
            log.append(f"[{status}] {message.decode('utf-8', 'replace')}")

        try:
            self.fmu.instantiate(loggingOn=logging, logMessage=logger)
        except Exception as exc:
            raise FmiCallError("fmi3Instantiate", 3, log) from exc
        self.c = self.fmu.component

    def enter_initialization(self, start_time, stop_time, tolerance) -> None:
        self._check("fmi3EnterInitializationMode", self._f["fmi3EnterInitializationMode"](
            self.c, tolerance is not None, tolerance or 0.0, start_time, stop_time is not None, stop_time or 0.0))

    def exit_initialization(self) -> None:
        self._check("fmi3ExitInitializationMode", self._f["fmi3ExitInitializationMode"](self.c))

    def set_start(self, variable, value) -> None:
        t = variable.type
        name = _SETTERS.get(t)
        if name is None:
            raise ConfigurationError(f"variable {variable.name!r} has unsupported type {t}")
        conv = float if t.startswith("Float") else bool if t == "Boolean" else str if t == "String" else int
        try:
            getattr(self.fmu, name)([variable.valueReference], [conv(value)])
        except Exception as exc:
            raise FmiCallError(f"fmi3{name[0].upper()}{name[1:]}({variable.name}={value!r})", 3, self.log) from exc

    def _ctypes_setter(self, vrs):
        n = len(vrs)
        vr, buf = (c_uint * n)(*vrs), (c_double * n)()
        (fn, c), log, n_ = self._raw("fmi3SetFloat64"), self.log, c_size_t(n)

        def set_float64(values):
            buf[:] = values
            s = fn(c, vr, n_, buf, n_)
            if s > 1:
                raise FmiCallError("fmi3SetFloat64", s, log)
        return set_float64

    def _ctypes_getter(self, vrs):
        n = len(vrs)
        vr, buf = (c_uint * n)(*vrs), (c_double * n)()
        (fn, c), log, n_ = self._raw("fmi3GetFloat64"), self.log, c_size_t(n)

        def get_float64(_t: float = 0.0):
            s = fn(c, vr, n_, buf, n_)
            if s > 1:
                raise FmiCallError("fmi3GetFloat64", s, log)
            return buf
        return get_float64

    def _ctypes_stepper(self):
        (fn, c), log, true = self._raw("fmi3DoStep"), self.log, c_bool(True)
        ev, term, early, last = c_bool(), c_bool(), c_bool(), c_double()
        refs = (byref(ev), byref(term), byref(early), byref(last))

        def do_step(t, h):
            s = fn(c, c_double(t), c_double(h), true, *refs)
            if s > 1:
                raise FmiCallError("fmi3DoStep", s, log)
            if term.value:
                raise FmiCallError("fmi3DoStep (the FMU requested termination)", 3, log)
            if early.value:
                raise FmiCallError(f"fmi3DoStep (returned early at t = {last.value})", 3, log)
        return do_step

    def update_discrete_states(self) -> None:
        for _ in range(100):
            need, terminate, _, _, next_defined, next_time = self.fmu.updateDiscreteStates()
            if terminate:
                raise FmiCallError("fmi3UpdateDiscreteStates (terminateSimulation)", 3, self.log)
            if not need:
                if next_defined:
                    raise FmiCallError(f"the FMU schedules a time event at t = {next_time}; the fixed-step Model "
                                       "Exchange integrator does not handle events (use the Co-Simulation interface)",
                                       3, self.log)
                return
        raise FmiCallError("fmi3UpdateDiscreteStates (no fixed point after 100 iterations)", 3, self.log)
