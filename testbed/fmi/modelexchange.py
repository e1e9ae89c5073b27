"""Integration of a Model Exchange FMU over the master's steps, with the FMI event handling.

:class:`ModelExchange` advances one ME instance from ``t`` to ``t + h`` (the
block's step; inputs held) with one of two solvers:

``"rk4"`` (default)
    classical fixed-step RK4 at the block's step.  The step itself is one
    call of the step-loop extension (or its ctypes twin :class:`Rk4Step`,
    which does the same arithmetic), which also reads the event indicators
    after the step and compares their domains.
``"cvode"``
    the variable-step BDF solver of SUNDIALS that fmpy ships
    (``fmpy.sundials.CVodeSolver``), with its own root finding on the event
    indicators; stopped exactly at the end of each step (inputs are held over
    a step and may jump between steps, where the solver is restarted).

Events (FMI 2.0 section 3.1 / FMI 3.0 section 3.1), handled the same way for both solvers:

* **state events**: an event indicator ``z_j`` changes its domain between
  ``z_j > 0`` and ``z_j <= 0`` over a step.  With RK4 the crossing is located
  on the cubic Hermite interpolant of the step (``x`` and ``dx/dt`` at both
  ends, the accuracy of RK4 itself) by the Illinois variant of regula falsi,
  taking the earliest indicator, to a time tolerance of ``100 eps (|t| + h)``
  (the rule CVODE uses); the event is handled at the right end of the final
  bracket, where the domain *has* changed.  The rest of the step is then
  integrated from there.
* **time events**: ``nextEventTime``; the integration stops exactly at it.
* **step events**: ``completedIntegratorStep`` asks for event mode.
* **event iteration**: ``newDiscreteStates`` / ``updateDiscreteStates``
  until no new iteration is needed (at most :data:`MAX_ITERATIONS`); the
  continuous states are read again when the FMU says they changed.
* **termination**: ``terminateSimulation`` from the event update or from
  ``completedIntegratorStep`` raises
  :class:`~testbed.core.errors.TerminationRequested` with the time reached.
* **discrete inputs** (Integer, Boolean, discrete Real inputs) may only change
  in event mode: :meth:`ModelExchange.input_event` wraps their setting in an
  event at the current time.

Everything but the RK4 step itself is Python calling the FMU through ctypes
on both paths, so the step-loop extension and ``TESTBED_FASTCALL=0`` give
identical numbers.  An FMU without event indicators pays nothing for this:
the step is still the one call of before, and a step without an event adds
only the check of its returned flags.
"""

from __future__ import annotations

import math
from ctypes import c_double, c_int, c_size_t, c_void_p

from testbed.core.errors import ConfigurationError, TerminationRequested
from testbed.fmi.base import FmiCallError

__all__ = ["MAX_EVENTS_PER_STEP", "MAX_ITERATIONS", "ModelExchange", "Rk4Step", "SOLVERS"]

#: event iterations (``newDiscreteStates`` calls) allowed at one event instant
MAX_ITERATIONS = 100
#: events allowed within one block step (more is chattering, e.g. a Zeno bouncing ball)
MAX_EVENTS_PER_STEP = 1000
SOLVERS = ("rk4", "cvode")

STATE_EVENT, STEP_EVENT, TERMINATE = 1, 2, 4  # the flags of an RK4 step (as in csrc/fastcall.c)
_EPS = 2.220446049250313e-16


class Rk4Step:
    """One classical RK4 step through ctypes: the twin of the step-loop extension's ``Rk4``.

    ``step(t, h)`` returns the flags :data:`STATE_EVENT` (an indicator changed
    its domain; ``completedIntegratorStep`` was not called), :data:`STEP_EVENT`
    and :data:`TERMINATE` (what ``completedIntegratorStep`` returned).

    Parameters
    ----------
    inst : FmiInstance
        The Model Exchange instance.
    x : ctypes array of double
        The n states, updated in place.
    events : tuple of ctypes arrays, optional
        ``(z, z_prev, start)`` as for :meth:`FmiInstance.me_rk4`.
    """

    def __init__(self, inst, x, events=None) -> None:
        from ctypes import byref

        raw, log, n = inst._raw, inst.log, len(x)

        def call(name):
            fn, c = raw(name)

            def g(*args):
                s = fn(c, *args)
                if s > 1:
                    raise FmiCallError(name, s, log)
            return g

        set_time, set_x, get_dx = call(inst.F_SET_TIME), call(inst.F_SET_X), call(inst.F_GET_DX)
        get_z = call(inst.F_GET_Z)
        done = call(inst.F_COMPLETED)
        ev, term, true = inst.BOOL(0), inst.BOOL(0), inst.BOOL(1)
        nn = c_size_t(n)
        xs = (c_double * n)()
        k1, k2, k3, k4 = ((c_double * n)() for _ in range(4))
        rn = range(n)
        z, z_prev, start = events if events is not None else (None, None, None)
        nz = len(z) if z is not None else 0
        nzc = c_size_t(nz)

        def step(t: float, h: float) -> int:
            if n == 0:
                set_time(c_double(t + h))
            else:
                set_time(c_double(t))
                set_x(x, nn)
                get_dx(k1, nn)
                if nz:
                    start[:n] = x
                    start[n:] = k1
                for i in rn:
                    xs[i] = x[i] + 0.5 * h * k1[i]
                set_time(c_double(t + 0.5 * h))
                set_x(xs, nn)
                get_dx(k2, nn)
                for i in rn:
                    xs[i] = x[i] + 0.5 * h * k2[i]
                set_x(xs, nn)
                get_dx(k3, nn)
                for i in rn:
                    xs[i] = x[i] + h * k3[i]
                set_time(c_double(t + h))
                set_x(xs, nn)
                get_dx(k4, nn)
                for i in rn:
                    x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                set_x(x, nn)
            if nz:
                get_z(z, nzc)
                for i in range(nz):
                    if (z[i] > 0.0) != (z_prev[i] > 0.0):
                        return STATE_EVENT
                z_prev[:] = z
            done(true, byref(ev), byref(term))
            return (STEP_EVENT if ev.value else 0) | (TERMINATE if term.value else 0)
        self.step = step

    def __call__(self, t: float, h: float) -> int:
        return self.step(t, h)


def _crossed(za, zb) -> list[int]:
    return [j for j in range(len(za)) if (za[j] > 0.0) != (zb[j] > 0.0)]


class ModelExchange:
    """Integrates one Model Exchange instance step by step, handling its events (see the module docstring).

    Parameters
    ----------
    inst : FmiInstance
        An instantiated ME instance in initialization mode.
    solver : {"rk4", "cvode"}
    tolerance : float, optional
        Relative tolerance of CVode (default 1e-5, fmpy's); unused by RK4.
    stop_time, start_time : float
        The run's interval (CVode's largest step is a fiftieth of it, as in fmpy).
    """

    def __init__(self, inst, solver: str = "rk4", *, tolerance: float | None = None, start_time: float = 0.0,
                 stop_time: float = 1.0) -> None:
        if solver not in SOLVERS:
            raise ConfigurationError(f"solver must be one of {list(SOLVERS)}, got {solver!r}")
        self.inst, self.solver = inst, solver
        self.n, self.nz = inst.n_states, inst.n_indicators
        self.tolerance = 1e-5 if tolerance is None else float(tolerance)
        self.start_time, self.stop_time = float(start_time), float(stop_time)
        n, nz = self.n, self.nz
        self.x = (c_double * n)()
        self.z, self.z_prev, self.start = (c_double * nz)(), (c_double * nz)(), (c_double * (2 * n))()
        self._f1 = (c_double * n)()
        self._zm = (c_double * nz)()
        self.calls = inst.me_calls()
        self.next_time = math.inf
        self.time = self.start_time
        self.mode = "init"  # "init" -> "continuous" (-> "terminated")
        #: events handled so far (state, time, step and input events; the initial one not counted)
        self.events = 0
        self._cvode = None
        self._to_full = None
        #: CVode: set when an input changed since the last step (the solver restarts there)
        self.inputs_changed = False
        self._step = None
        if solver == "rk4":
            events = (self.z, self.z_prev, self.start) if nz else None
            self._step = inst.me_rk4(self.x, events) or Rk4Step(inst, self.x, events)

    # -- set-up ---------------------------------------------------------------
    def initialize(self, t0: float) -> None:
        """After ``exitInitializationMode``: the initial event iteration, then continuous-time mode.

        Parameters
        ----------
        t0 : float
            Start time [s].
        """
        self.time = t0
        self._iterate(t0, "at the end of initialization")
        self.calls.enter_continuous_time_mode()
        self.mode = "continuous"
        self.calls.set_time(t0)
        if self.n:
            self.calls.get_x(self.x)
        if self.nz:
            self.calls.get_z(self.z_prev)
        if self.solver == "cvode":
            self._cvode_setup(t0)
        if self._to_full is not None and self.next_time != math.inf:
            self._to_full()

    # -- events ---------------------------------------------------------------
    def _iterate(self, t: float, where: str) -> bool:
        inst = self.inst
        changed = False
        for _ in range(MAX_ITERATIONS):
            again, term, _, values_changed, defined, nxt = inst.update_discrete_states()
            changed = changed or values_changed
            if term:
                self.mode = "terminated"
                name = "fmi2NewDiscreteStates" if inst.FMI_MAJOR == 2 else "fmi3UpdateDiscreteStates"
                raise TerminationRequested(f"{name}: terminateSimulation {where}", t)
            if not again:
                break
        else:
            raise FmiCallError(f"the event iteration {where} (t = {t}) found no fixed point after "
                               f"{MAX_ITERATIONS} iterations", 3, inst.log)
        if defined and nxt < t - 1e-12 * max(1.0, abs(t)):
            raise FmiCallError(f"the FMU schedules a time event at t = {nxt!r}, before the current time {t!r}",
                               3, inst.log)
        self.next_time = nxt if defined else math.inf
        return changed

    def _event(self, t: float, where: str) -> None:
        """Event mode at ``t`` (the FMU is at ``(t, x)``), the event iteration, back to continuous time."""
        calls = self.calls
        calls.enter_event_mode()
        changed = self._iterate(t, where)
        calls.enter_continuous_time_mode()
        self._after_event(t, changed)

    def _after_event(self, t: float, changed: bool) -> None:
        if changed and self.n:
            self.calls.get_x(self.x)
        if self.nz:
            self.calls.get_z(self.z_prev)
        self.events += 1
        if self._cvode is not None:
            self._cvode.reset(t)

    def input_event(self, set_values, t: float | None = None) -> None:
        """Set discrete inputs (``set_values()`` does it) in event mode at the current time, then iterate.

        Parameters
        ----------
        set_values : callable
            ``set_values()`` writes the new inputs.
        t : float, optional
            Time [s] (default the current time).
        """
        if self.mode != "continuous":
            set_values()  # initialization mode: any input may be set
            return
        t = self.time if t is None else t
        calls = self.calls
        calls.enter_event_mode()
        set_values()
        changed = self._iterate(t, "after a change of a discrete input")
        calls.enter_continuous_time_mode()
        self._after_event(t, changed)

    # -- RK4 --------------------------------------------------------------------
    def _hermite(self, theta: float, h: float, out) -> None:
        """The cubic Hermite interpolant of the last step at ``t + theta h`` into ``out``."""
        n, x1, f1, s = self.n, self.x, self._f1, self.start
        t2, t3 = theta * theta, theta * theta * theta
        h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + theta, -2 * t3 + 3 * t2, t3 - t2
        for i in range(n):
            out[i] = h00 * s[i] + h10 * h * s[n + i] + h01 * x1[i] + h11 * h * f1[i]

    def _locate(self, ta: float, h: float) -> float:
        """The earliest domain change of an indicator in ``(ta, ta + h]``; leaves the FMU there.

        The FMU is at ``(ta + h, x1)``; ``self.start`` holds ``x`` and ``dx/dt`` at ``ta``,
        ``self.z_prev`` / ``self.z`` the indicators at both ends.
        """
        calls, n = self.calls, self.n
        if n:
            calls.get_dx(self._f1)
        xm = (c_double * n)()
        zlo, zhi = list(self.z_prev), list(self.z)
        lo, hi = 0.0, h
        ttol = 100.0 * _EPS * (abs(ta) + abs(h))
        alpha, side_prev = 1.0, 0
        for _ in range(200):
            if hi - lo <= ttol:
                break
            frac = None
            for j in _crossed(zlo, zhi):  # the secant root of each crossing indicator; the earliest wins
                d = zhi[j] - alpha * zlo[j]
                f = zhi[j] / d if d != 0.0 else 0.5
                if frac is None or f > frac:
                    frac = f
            mid = hi - (hi - lo) * min(max(0.5 if frac is None else frac, 0.0), 1.0)
            if mid - lo < 0.5 * ttol:
                mid = lo + 0.5 * ttol
            if hi - mid < 0.5 * ttol:
                mid = hi - 0.5 * ttol
            if not lo < mid < hi:
                mid = 0.5 * (lo + hi)
            calls.set_time(ta + mid)
            if n:
                self._hermite(mid / h, h, xm)
                calls.set_x(xm)
            calls.get_z(self._zm)
            zm = list(self._zm)
            if _crossed(zlo, zm):
                hi, zhi, side = mid, zm, 1
            else:
                lo, zlo, side = mid, zm, 2
            if side == side_prev:
                alpha = alpha * 2.0 if side == 2 else alpha * 0.5
            else:
                alpha = 1.0
            side_prev = side
        te = ta + hi
        if hi < h:
            if n:
                self._hermite(hi / h, h, xm)
                self.x[:] = xm
                calls.set_x(self.x)
            calls.set_time(te)
        else:
            calls.set_time(te)
        self.z[:] = zhi
        return te

    def _rk4(self, t: float, h: float, first: int | None = None) -> None:
        """The step with events; ``first``: the flags of its first sub-step, already taken (untimed, all of h)."""
        t_end = t + h
        eps = 1e-12 * max(1.0, abs(t_end))
        tc, step, calls = t, self._step, self.calls
        for _ in range(MAX_EVENTS_PER_STEP):
            te = self.next_time
            if first is not None:
                timed, hs, flags, first = False, h, first, None
            else:
                if te <= tc + eps:  # an event due now
                    calls.set_time(te)
                    self._event(te, f"(time event at t = {te!r})")
                    continue
                timed = te < t_end - eps
                hs = (te if timed else t_end) - tc
                flags = step(tc, hs)
            if flags == 0:
                tc = tc + hs
                if timed:
                    calls.set_time(te)
                    self._event(te, f"(time event at t = {te!r})")
                    tc = te
                    continue
                if abs(te - t_end) <= eps:  # a time event at the end of the step
                    calls.set_time(te)
                    self._event(te, f"(time event at t = {te!r})")
                return
            if flags & STATE_EVENT:
                t_ev = self._locate(tc, hs)
                enter, term = calls.completed()
                if term:
                    self.mode = "terminated"
                    raise TerminationRequested("completedIntegratorStep: terminateSimulation", t_ev)
                self._event(t_ev, f"(state event at t = {t_ev!r})")
                tc = t_ev
                if tc >= t_end - eps:
                    return
                continue
            t_new = tc + hs
            if flags & TERMINATE:
                self.mode = "terminated"
                raise TerminationRequested("completedIntegratorStep: terminateSimulation", t_new)
            if timed or abs(te - t_end) <= eps:
                calls.set_time(te)
                self._event(te, f"(time event at t = {te!r})")
                tc = te
            else:
                self._event(t_new, f"(step event at t = {t_new!r})")
                tc = t_new
            if tc >= t_end - eps:
                return
        raise FmiCallError(f"more than {MAX_EVENTS_PER_STEP} events in the step from t = {t!r} to {t_end!r} "
                           "(chattering: events closer than the step can resolve)", 3, self.inst.log)

    # -- CVode -------------------------------------------------------------------
    def _cvode_setup(self, t0: float) -> None:
        from fmpy.sundials import CVodeSolver
        from fmpy.sundials.libraries import sundials_cvode
        from fmpy.sundials.sundials_types import sunrealtype

        calls = self.calls

        def via(key):
            fn = calls._fn[key]
            c, log, name = calls._c, calls._log, calls._names[key]

            def g(p, k):
                s = fn(c, p, c_size_t(k))
                if s > 1:
                    raise FmiCallError(name, s, log)
            return g

        class _Held:
            """Inputs are held over a step: nothing to apply between the master's points."""

            @staticmethod
            def apply(*_a, **_k):
                return None

        self._cvode = CVodeSolver(
            nx=self.n, nz=self.nz, get_x=via("get_x"), set_x=via("set_x"), get_dx=via("get_dx"), get_z=via("get_z"),
            get_nominals=via("nominals"), set_time=calls.set_time, input=_Held(), startTime=t0,
            maxStep=(self.stop_time - self.start_time) / 50.0, relativeTolerance=self.tolerance)
        stop = sundials_cvode.CVodeSetStopTime  # not bound by fmpy: stop exactly at the end of each step
        stop.argtypes, stop.restype = [c_void_p, sunrealtype], c_int
        self._cvode_stop = stop
        self._cvode_io = (via("get_x"), via("set_x"))

    def _cvode_advance(self, target: float) -> tuple[bool, float]:
        """CVode from the current point to ``target`` or to the first root: ``(state_event, t_reached)``.

        fmpy's ``CVodeSolver.step`` counts a return at the stop time as an event; this reads CVode's flag.
        """
        from ctypes import byref

        from fmpy.sundials.cvode import CV_NORMAL, CV_ROOT_RETURN, CVode
        from fmpy.sundials.sundials_types import realtype

        solver = self._cvode
        get_x, set_x = self._cvode_io
        if self.n:
            get_x(solver.px, solver.nx)
        self._cvode_stop(solver.cvode_mem, target)
        tret = realtype(0.0)
        flag = CVode(solver.cvode_mem, target, solver.x, byref(tret), CV_NORMAL)
        if self.n:
            set_x(solver.px, solver.nx)
        if flag < 0:
            info = solver.error_info or ("?", "?", "?", "")
            raise FmiCallError(f"CVode failed (flag {flag}) at t = {tret.value!r} on the way to {target!r}: "
                               f"{info[3]}", 3, self.inst.log)
        return flag == CV_ROOT_RETURN, tret.value

    def _cvode_step(self, t: float, h: float) -> None:
        t_end = t + h
        eps = 1e-12 * max(1.0, abs(t_end))
        solver, calls = self._cvode, self.calls
        if self.inputs_changed:  # the right-hand side jumped at t: restart the solver there
            calls.set_time(t)
            if self.n:
                calls.set_x(self.x)
            solver.reset(t)
            self.inputs_changed = False
        tc = t
        for _ in range(MAX_EVENTS_PER_STEP):
            if tc >= t_end - eps:
                return
            te = self.next_time
            if te <= tc + eps:
                calls.set_time(te)
                self._event(te, f"(time event at t = {te!r})")
                continue
            target = te if te < t_end - eps else t_end
            state_event, t_ret = self._cvode_advance(target)
            if abs(t_ret - target) <= eps and not state_event:
                t_ret = target
            calls.set_time(t_ret)
            if self.n:
                calls.get_x(self.x)
            enter, term = calls.completed()
            if term:
                self.mode = "terminated"
                raise TerminationRequested("completedIntegratorStep: terminateSimulation", t_ret)
            timed = abs(t_ret - te) <= eps
            if state_event or timed or enter:
                kind = "state" if state_event else "time" if timed else "step"
                self._event(t_ret, f"({kind} event at t = {t_ret!r})")
            tc = t_ret
        raise FmiCallError(f"more than {MAX_EVENTS_PER_STEP} events in the step from t = {t!r} to {t_end!r}",
                           3, self.inst.log)

    # -- the step ---------------------------------------------------------------
    def step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h`` with the inputs held, handling every event on the way.

        Parameters
        ----------
        t : float
            Start of the step [s].
        h : float
            Step [s].
        """
        if self.solver == "rk4":
            self._rk4(t, h)
        else:
            self._cvode_step(t, h)
        self.time = t + h

    def stepper(self, plain: bool):
        """``do_step(t, h)`` for the block: :meth:`step`, or the bare RK4 step while nothing is scheduled.

        ``plain``: the block has no discrete inputs.  Then, for as long as no time
        event is scheduled, a block step is the one call of the RK4 step, and
        Python looks at its flags only when they are set (an indicator changed its
        domain, a step event, a termination request): a step without an event
        costs what it cost before event handling existed.  From the first time
        event on (at initialization, or scheduled by an event) every step is
        :meth:`step`.  Called before :meth:`initialize` (the master binds the step
        at set-up).

        Parameters
        ----------
        plain : bool
            The block has no discrete inputs (see above).
        """
        full = self.step
        if not (plain and self.solver == "rk4"):
            return full
        me, step = self, self._step

        def do_step(t: float, h: float) -> None:
            flags = step(t, h)
            if flags:
                after(t, h, flags)

        def after(t: float, h: float, flags: int) -> None:
            me._rk4(t, h, flags)
            me.time = t + h
            if me.next_time != math.inf:
                to_full()

        def to_full() -> None:
            nonlocal step

            def step(t: float, h: float) -> int:
                full(t, h)
                return 0
        self._to_full = to_full
        return do_step

    # -- FMU state ----------------------------------------------------------------
    def snapshot(self) -> tuple:
        """What the integrator keeps besides the FMU state (for the block's get_state)."""
        return (list(self.x), list(self.z_prev), self.next_time, self.time, self.mode)

    def restore(self, snap: tuple) -> None:
        """Restore what :meth:`snapshot` kept (after the FMU state itself was set).

        Parameters
        ----------
        snap : tuple
            Output of :meth:`snapshot`.
        """
        x, z_prev, self.next_time, self.time, self.mode = snap
        self.x[:] = x
        self.z_prev[:] = z_prev
        if self.next_time != math.inf and self._to_full is not None:
            self._to_full()
        if self._cvode is not None:
            self.calls.set_time(self.time)
            if self.n:
                self.calls.set_x(self.x)
            self._cvode.reset(self.time)
