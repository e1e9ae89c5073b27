"""Elementary signal blocks: gain, sum, saturation, rate limiter, actuators, discrete LTI systems.

All blocks here are :class:`PythonBlock` subclasses with scalar ports.
:class:`Convert` changes a signal's value type (a float into an integer or
Boolean input), the one place where a value is rounded on purpose.
Single-input blocks have an input ``u`` and an output ``y`` in the same unit
(except :class:`Gain`, which may change it).  Their output getters are
closures over the input list, so one evaluation is one Python call.

Discrete-time blocks (rate limiter, actuators, :class:`LTIBlock`) advance at
the block's own step ``h`` with the input held over the step (zero-order
hold), which is the master's semantics; the actuators and continuous LTI
systems are discretized *exactly* for that held input.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from testbed.core.block import Getter, Port, PythonBlock, RunContext
from testbed.core.errors import ConfigurationError

__all__ = [
    "Convert", "FirstOrderActuator", "Gain", "LTIBlock", "RateLimiter", "Saturation", "SecondOrderActuator",
    "SisoBlock", "Sum",
]


def _num(block: str, what: str, value: float, *, positive: bool = False, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"block {block!r}: {what} must be a number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ConfigurationError(f"block {block!r}: {what} must be finite, got {v}")
    if positive and v <= 0.0:
        raise ConfigurationError(f"block {block!r}: {what} must be positive, got {v}")
    return v


class SisoBlock(PythonBlock):
    """Base of single-input single-output blocks: input ``u``, output ``y``.

    Subclasses implement :meth:`output` ``(t, u) -> y`` on floats; the block
    interface (``outputs_at``, the output getter) is derived from it.

    Parameters
    ----------
    name : str
        Block name.
    unit : str
        Unit of ``u`` and, unless ``out_unit`` is given, of ``y``.
    out_unit : str, optional
        Unit of ``y`` when it differs from the input's.
    feedthrough : bool
        Whether ``y`` depends on ``u`` at the same instant.
    u_start : float
        Value of ``u`` while it is not connected.
    """

    def __init__(self, name: str, unit: str = "", *, out_unit: str | None = None, feedthrough: bool = True,
                 u_start: float = 0.0, step_size: float | None = None) -> None:
        out_unit = unit if out_unit is None else out_unit
        super().__init__(name, (Port("u", unit, u_start),), (Port("y", out_unit),), feedthrough=feedthrough,
                         step_size=step_size)
        self.unit = unit

    def output(self, t: float, u: float) -> float:
        """Output ``y`` at time ``t`` (s) for input ``u``."""
        raise NotImplementedError

    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        return (self.output(t, u[0]),)

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        if which != (0,):
            raise ConfigurationError(f"block {self.name!r} has one output (index 0), asked for {which}")
        fn, u = self.output, self.u
        return lambda t: (fn(t, u[0]),)


class Gain(SisoBlock):
    """``y = k u``.

    Parameters
    ----------
    name : str
        Block name.
    k : float
        Gain, in ``out_unit`` per ``unit``.
    unit, out_unit : str
        Input and output units (``out_unit`` defaults to ``unit``); a gain
        of ``180/pi`` from ``"rad"`` to ``"deg"`` is the way to convert units.
    """

    def __init__(self, name: str, k: float, unit: str = "", out_unit: str | None = None, **kwargs) -> None:
        super().__init__(name, unit, out_unit=out_unit, **kwargs)
        self.k = k_ = _num(name, "k", k)
        self.output = lambda t, u: k_ * u  # type: ignore[method-assign]


class Sum(PythonBlock):
    """``y = sum_i s_i u_i`` with signs ``s_i`` in ``{+1, -1}``; inputs ``u1 .. un``.

    Parameters
    ----------
    name : str
        Block name.
    signs : str
        One character per input, ``"+"`` or ``"-"``; ``"+-"`` gives ``y = u1 - u2``.
    unit : str
        Unit of every input and of the output.
    """

    def __init__(self, name: str, signs: str = "++", unit: str = "", *, step_size: float | None = None) -> None:
        if not signs or any(c not in "+-" for c in signs):
            raise ConfigurationError(f"block {name!r}: signs must be a non-empty string of '+' and '-', got {signs!r}")
        super().__init__(name, [Port(f"u{i + 1}", unit) for i in range(len(signs))], (Port("y", unit),),
                         step_size=step_size)
        self.signs = signs
        self.unit = unit
        s = [1.0 if c == "+" else -1.0 for c in signs]
        u = self.u
        if signs == "+-":
            self._fn: Callable[[], float] = lambda: u[0] - u[1]
        elif signs == "++":
            self._fn = lambda: u[0] + u[1]
        elif all(x == 1.0 for x in s):
            self._fn = lambda: sum(u)
        else:
            self._fn = lambda: sum([a * b for a, b in zip(s, u)])

    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        return (sum(a * b for a, b in zip((1.0 if c == "+" else -1.0 for c in self.signs), u)),)

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        fn = self._fn
        return lambda t: (fn(),)


class Saturation(SisoBlock):
    """``y = min(max(u, lower), upper)``.

    Parameters
    ----------
    name : str
        Block name.
    lower, upper : float
        Limits in ``unit`` (``lower <= upper``; ``-inf``/``inf`` allowed).
    unit : str
        Unit of ``u`` and ``y``.
    """

    _t_on = -math.inf  # limits apply for t >= _t_on (set by the position-saturation fault)

    def __init__(self, name: str, lower: float, upper: float, unit: str = "", **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.lower = lo = _num(name, "lower", lower, allow_inf=True)
        self.upper = hi = _num(name, "upper", upper, allow_inf=True)
        if lo > hi:
            raise ConfigurationError(f"block {name!r}: lower limit {lo} is above upper limit {hi}")
        t_on = self._t_on
        if t_on == -math.inf:
            self.output = lambda t, u: hi if u > hi else (lo if u < lo else u)  # type: ignore[method-assign]
        else:
            self.output = (  # type: ignore[method-assign]
                lambda t, u: u if t < t_on else (hi if u > hi else (lo if u < lo else u))
            )


class Convert(PythonBlock):
    """``y = u`` converted to another value type: the block a typed connection needs.

    A ``Float64`` output cannot feed an ``Int32`` or ``Boolean`` input directly
    (:func:`testbed.core.valuetypes.connection_error`); this block says how the
    value is made one:

    * to an integer type: rounded by ``rounding`` (``"nearest"``, halves away
      from zero; ``"floor"``; ``"ceil"``; ``"trunc"``), then clipped to the
      type's range when ``saturate`` (else a value out of range is an error);
    * to ``Boolean``: ``1`` when ``u >= threshold``, else ``0``;
    * to ``Float32``: rounded to the nearest single-precision value;
    * to ``Float64``: unchanged (a widening, for an explicit conversion).

    A NaN input is an error.  The output is exact on the float64 signal bus
    (integers beyond 2**53 cannot be produced: the clip stops at 2**53).

    Parameters
    ----------
    name : str
        Block name.
    to : str
        Output value type (:data:`testbed.core.valuetypes.VALUE_TYPES`, FMI 2.0 names accepted).
    source : str
        Input value type (default ``"Float64"``).
    rounding : {"nearest", "floor", "ceil", "trunc"}
        Rounding to an integer type.
    saturate : bool
        Clip to the integer type's range (default) instead of failing.
    threshold : float
        Boolean output: ``u >= threshold`` is true.
    unit : str
        Unit of ``u`` and ``y``.
    """

    def __init__(self, name: str, to: str, source: str = "Float64", *, rounding: str = "nearest",
                 saturate: bool = True, threshold: float = 0.5, unit: str = "",
                 step_size: float | None = None) -> None:
        from testbed.core.valuetypes import INTEGER_RANGES, normalize_type

        try:
            to, source = normalize_type(to), normalize_type(source)
        except ConfigurationError as exc:
            raise ConfigurationError(f"block {name!r}: {exc}") from None
        if rounding not in ("nearest", "floor", "ceil", "trunc"):
            raise ConfigurationError(f"block {name!r}: rounding must be 'nearest', 'floor', 'ceil' or 'trunc', "
                                     f"got {rounding!r}")
        super().__init__(name, (Port("u", unit, type=source),), (Port("y", unit, type=to),), step_size=step_size)
        self.to, self.source, self.rounding, self.saturate = to, source, rounding, bool(saturate)
        self.threshold = thr = _num(name, "threshold", threshold)
        block = name

        def finite(u: float) -> float:
            if u != u:
                raise ValueError(f"block {block!r}: cannot convert NaN to {to}")
            return u
        if to == "Boolean":
            self.output = lambda t, u: 1.0 if finite(u) >= thr else 0.0  # type: ignore[method-assign]
        elif to == "Float32":
            import struct

            self.output = lambda t, u: struct.unpack("f", struct.pack("f", finite(u)))[0]  # type: ignore
        elif to == "Float64":
            self.output = lambda t, u: u  # type: ignore[method-assign]
        else:
            lo, hi = INTEGER_RANGES.get(to, (-2**31, 2**31 - 1))  # an Enumeration is an Int32 in FMI 2.0
            lo, hi = float(max(lo, -2**53)), float(min(hi, 2**53))
            rnd = {"nearest": lambda u: math.copysign(math.floor(abs(u) + 0.5), u), "floor": math.floor,
                   "ceil": math.ceil, "trunc": math.trunc}[rounding]
            sat = self.saturate

            def output(t: float, u: float) -> float:
                v = float(rnd(u)) if math.isfinite(finite(u)) else u
                if lo <= v <= hi:
                    return v
                if not sat:
                    raise ValueError(f"block {block!r}: {u!r} is outside the range [{lo:g}, {hi:g}] of {to}")
                return hi if v > hi else lo
            self.output = output  # type: ignore[method-assign]

    def output(self, t: float, u: float) -> float:  # replaced in __init__
        raise NotImplementedError

    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        return (self.output(t, u[0]),)

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        fn, u = self.output, self.u
        return lambda t: (fn(t, u[0]),)


class RateLimiter(SisoBlock):
    """A discrete rate limiter (feedthrough); its state is the last output.

    With ``(t_p, y_p)`` the previous evaluation and ``dt = t - t_p``::

        y(t) = y_p + min(max(u(t) - y_p, -F dt), R dt)

    so ``-F <= (y(t) - y_p) / dt <= R`` exactly, and ``y = u`` whenever
    ``u`` is reachable.  The state ``(t_p, y_p)`` is committed in ``do_step``
    (at the block's own rate).  At the first evaluation ``y = initial``, or
    ``y = u`` when ``initial`` is ``None``.

    Parameters
    ----------
    name : str
        Block name.
    rate : float
        Rising rate limit ``R``, ``unit``/s (positive; ``inf`` for none).
    unit : str
        Unit of ``u`` and ``y``.
    falling_rate : float, optional
        Falling rate limit ``F``, ``unit``/s (default ``rate``).
    initial : float, optional
        Output at the first evaluation.
    """

    _t_on = -math.inf  # the limit applies for t >= _t_on (set by the rate-limit fault)

    def __init__(self, name: str, rate: float, unit: str = "", *, falling_rate: float | None = None,
                 initial: float | None = None, **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.rate = _num(name, "rate", rate, positive=True, allow_inf=True)
        self.falling_rate = self.rate if falling_rate is None else _num(
            name, "falling_rate", falling_rate, positive=True, allow_inf=True)
        self.initial = None if initial is None else _num(name, "initial", initial)
        self._t_prev = math.nan
        self._y_prev: float | None = None

    def initialize(self, t0: float) -> None:
        self._t_prev, self._y_prev = math.nan, None

    def output(self, t: float, u: float) -> float:
        yp = self._y_prev
        if yp is None:
            return u if self.initial is None else self.initial
        if t < self._t_on:
            return u
        dt = t - self._t_prev
        d = u - yp
        up = self.rate * dt
        if d > up:
            return yp + up
        dn = self.falling_rate * dt
        if d < -dn:
            return yp - dn
        return u

    def update(self, t: float, h: float, u: list[float]) -> None:
        self._y_prev = self.output(t, u[0])
        self._t_prev = t


class TransportDelay(SisoBlock):
    """A pure delay ``y(t) = u(t - T)`` of the sampled input (a measurement or transmission delay).

    The inputs are recorded at every step (``update``); the output interpolates them linearly at
    ``t - T``, and holds the first recorded value before ``T`` has elapsed (``initial`` when given).  For
    ``T`` below one step the output mixes the present input with the last one, so the block has
    feedthrough.

    Parameters
    ----------
    name : str
        Block name.
    delay : float
        ``T`` in s, ``>= 0``.
    unit : str
        Unit of ``u`` and ``y``.
    initial : float, optional
        Output before the first input is older than ``T`` (default: the first input).
    """

    def __init__(self, name: str, delay: float, unit: str = "", *, initial: float | None = None,
                 **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.delay = _num(name, "delay", delay)
        if self.delay < 0:
            raise ConfigurationError(f"block {name!r}: delay must be >= 0, got {delay}")
        self.initial = None if initial is None else _num(name, "initial", initial)
        self._t: list[float] = []
        self._u: list[float] = []

    def initialize(self, t0: float) -> None:
        self._t, self._u = [], []

    def output(self, t: float, u: float) -> float:
        T = self.delay
        if T == 0.0:
            return u
        tq = t - T
        ts, us = self._t, self._u
        if not ts:
            return u if self.initial is None else self.initial
        if tq < ts[0]:
            return us[0] if self.initial is None else self.initial
        if tq >= ts[-1]:  # between the last recorded input and now
            dt = t - ts[-1]
            w = (tq - ts[-1]) / dt if dt > 0 else 0.0
            return us[-1] + w * (u - us[-1])
        # the recorded samples are uniform in practice: search from the end (T spans a few steps)
        k = len(ts) - 1
        while ts[k] > tq:
            k -= 1
        w = (tq - ts[k]) / (ts[k + 1] - ts[k])
        return us[k] + w * (us[k + 1] - us[k])

    def update(self, t: float, h: float, u: list[float]) -> None:
        self._t.append(t)
        self._u.append(u[0])
        # keep what a delay of T can still ask for
        while len(self._t) > 2 and self._t[1] < t - self.delay - h:
            del self._t[0], self._u[0]


class FirstOrderActuator(SisoBlock):
    """A first-order lag ``tau dy/dt = u - y``, discretized exactly for a held input (no feedthrough).

    ``y_{k+1} = a y_k + (1 - a) u_k`` with ``a = exp(-h / tau)``; the output
    is the state, so the block breaks algebraic loops.

    Parameters
    ----------
    name : str
        Block name.
    tau : float
        Time constant, s.
    unit : str
        Unit of ``u`` and ``y``.
    initial : float
        ``y`` at the start time.
    """

    def __init__(self, name: str, tau: float, unit: str = "", *, initial: float = 0.0, **kwargs) -> None:
        super().__init__(name, unit, feedthrough=False, **kwargs)
        self.tau = _num(name, "tau", tau, positive=True)
        self.initial = _num(name, "initial", initial)
        self._x = self.initial
        self._h = math.nan
        self._a = 0.0

    def initialize(self, t0: float) -> None:
        self._x = self.initial

    def output(self, t: float, u: float) -> float:
        return self._x

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        super().output_getter(which)
        return lambda t: (self._x,)

    def update(self, t: float, h: float, u: list[float]) -> None:
        if h != self._h:
            self._h, self._a = h, math.exp(-h / self.tau)
        a = self._a
        self._x = a * self._x + (1.0 - a) * u[0]


class SecondOrderActuator(PythonBlock):
    """A second-order actuator ``y'' = w^2 (u - y) - 2 zeta w y'``, exact for a held input (no feedthrough).

    With state ``x = [y, y']`` and ``A = [[0, 1], [-w^2, -2 zeta w]]``,
    ``B = [0, w^2]``, one step is ``x_{k+1} = Phi x_k + Gamma u_k`` with
    ``Phi = exp(A h)`` and ``Gamma = int_0^h exp(A s) ds B`` (computed once
    per step size with a matrix exponential).  Unit DC gain.

    Outputs: ``y`` (position, ``unit``) and ``rate`` (``unit``/s).  Position
    and rate limits are not part of this block: chain a :class:`Saturation`
    or :class:`RateLimiter` in front of it.

    Parameters
    ----------
    name : str
        Block name.
    omega : float
        Natural frequency ``w``, rad/s.
    zeta : float
        Damping ratio (``>= 0``).
    unit : str
        Unit of ``u`` and ``y``.
    initial : float
        ``y`` at the start time (the rate starts at 0).
    """

    def __init__(self, name: str, omega: float, zeta: float, unit: str = "", *, initial: float = 0.0,
                 step_size: float | None = None) -> None:
        rate_unit = f"{unit}/s" if unit else "1/s"
        super().__init__(name, (Port("u", unit),), (Port("y", unit), Port("rate", rate_unit)),
                         feedthrough=False, step_size=step_size)
        self.unit = unit
        self.omega = _num(name, "omega", omega, positive=True)
        self.zeta = _num(name, "zeta", zeta)
        if self.zeta < 0.0:
            raise ConfigurationError(f"block {name!r}: zeta must be >= 0, got {self.zeta}")
        self.initial = _num(name, "initial", initial)
        self._state = [self.initial, 0.0]
        self._h = math.nan
        self._m = (0.0,) * 6

    def _discretize(self, h: float) -> None:
        from scipy.linalg import expm

        w, z = self.omega, self.zeta
        m = np.zeros((3, 3))
        m[0, 1] = 1.0
        m[1, 0], m[1, 1], m[1, 2] = -w * w, -2.0 * z * w, w * w
        e = expm(m * h)
        self._h = h
        self._m = (e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2])

    def setup(self, ctx: RunContext) -> None:
        self._discretize(ctx.step_size)

    def initialize(self, t0: float) -> None:
        self._state[:] = [self.initial, 0.0]

    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        return tuple(self._state)

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        s = self._state
        if which == (0, 1):
            return lambda t: s
        return lambda t: [s[j] for j in which]

    def update(self, t: float, h: float, u: list[float]) -> None:
        if h != self._h:
            self._discretize(h)
        p00, p01, p10, p11, g0, g1 = self._m
        s = self._state
        y, v, uu = s[0], s[1], u[0]
        s[0] = p00 * y + p01 * v + g0 * uu
        s[1] = p10 * y + p11 * v + g1 * uu


class LTIBlock(PythonBlock):
    """A linear time-invariant system as a discrete state-space block.

    ``x_{k+1} = A_d x_k + B_d u_k``, ``y_k = C_d x_k + D_d u_k``.  A
    continuous system is discretized once per run at the block's step with
    :func:`scipy.signal.cont2discrete` (``method="zoh"`` is exact for the
    master's held inputs); a discrete one must have the block's step as its
    sample time.

    Output ``j`` depends on input ``i`` at the same instant only if
    ``D[j, i] != 0`` (for ``"zoh"``, ``D_d = D``; other methods are treated as
    full feedthrough).

    Parameters
    ----------
    name : str
        Block name.
    system : python-control system or tuple
        A ``control.StateSpace`` / ``control.TransferFunction`` (its ``dt``
        decides: ``0`` or ``None`` continuous, a positive number discrete),
        or a tuple ``(A, B, C, D)`` of array-likes with shapes ``(n, n)``,
        ``(n, m)``, ``(p, n)``, ``(p, m)``.
    dt : float, optional
        Only for a tuple: its sample time in s; ``None`` or 0 means continuous.
    inputs, outputs : sequence of str or Port, optional
        Port names (default ``u0 ..``, ``y0 ..``).
    x0 : array-like, shape (n,), optional
        Initial state (default zeros).
    method : str
        Discretization method for a continuous system (``"zoh"``, ``"foh"``,
        ``"bilinear"``, ...).
    """

    def __init__(self, name: str, system, *, dt: float | None = None,
                 inputs: Sequence[str | Port] | None = None, outputs: Sequence[str | Port] | None = None,
                 x0: Sequence[float] | None = None, method: str = "zoh", step_size: float | None = None) -> None:
        if isinstance(system, (tuple, list)):
            if len(system) != 4:
                raise ConfigurationError(f"block {name!r}: system tuple must be (A, B, C, D), got {len(system)} items")
            mats = [np.atleast_2d(np.asarray(x, dtype=float)) for x in system]
            sys_dt = 0.0 if dt is None else float(dt)
        else:
            import control

            ss = control.ss(system)
            mats = [np.atleast_2d(np.asarray(x, dtype=float)) for x in (ss.A, ss.B, ss.C, ss.D)]
            sys_dt = 0.0 if ss.dt is None or ss.dt is False else (math.nan if ss.dt is True else float(ss.dt))
        a, b, c, d = mats
        n = a.shape[0] if a.size else 0
        if a.size == 0:
            a = np.zeros((0, 0))
            m, p = d.shape[1], d.shape[0]
            b, c = np.zeros((0, m)), np.zeros((p, 0))
        else:
            m, p = b.shape[1], c.shape[0]
        if a.shape != (n, n) or b.shape != (n, m) or c.shape != (p, n) or d.shape != (p, m):
            raise ConfigurationError(
                f"block {name!r}: inconsistent shapes A{a.shape} B{b.shape} C{c.shape} D{d.shape}"
            )
        for lab, x in zip("ABCD", (a, b, c, d)):
            if not np.all(np.isfinite(x)):
                raise ConfigurationError(f"block {name!r}: matrix {lab} has non-finite entries")
        inputs = [f"u{i}" for i in range(m)] if inputs is None else list(inputs)
        outputs = [f"y{j}" for j in range(p)] if outputs is None else list(outputs)
        if len(inputs) != m or len(outputs) != p:
            raise ConfigurationError(
                f"block {name!r}: the system has {m} inputs and {p} outputs, got {len(inputs)} input and "
                f"{len(outputs)} output names"
            )
        super().__init__(name, inputs, outputs, feedthrough=True, step_size=step_size)
        self.continuous = sys_dt == 0.0
        self.sample_time = sys_dt
        self.method = method
        self.A, self.B, self.C, self.D = a, b, c, d
        self.x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
        if self.x0.shape != (n,):
            raise ConfigurationError(f"block {name!r}: x0 must have {n} entries, got {self.x0.size}")
        self._x = self.x0.copy()
        self._set_discrete(a, b, c, d)

    def _set_discrete(self, a, b, c, d) -> None:
        self.Ad, self.Bd, self.Cd, self.Dd = a, b, c, d
        self._has_d = bool(np.any(d != 0.0))

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        m = len(self.inputs)
        if self.continuous and self.method != "zoh":
            return {j: tuple(range(m)) for j in range(len(self.outputs))}
        return {j: tuple(int(i) for i in np.flatnonzero(self.D[j] != 0.0)) for j in range(len(self.outputs))}

    def setup(self, ctx: RunContext) -> None:
        h = ctx.step_size
        if self.continuous:
            if self.A.shape[0] == 0:
                self._set_discrete(self.A, self.B, self.C, self.D)
                return
            from scipy.signal import cont2discrete

            ad, bd, cd, dd, _ = cont2discrete((self.A, self.B, self.C, self.D), h, method=self.method)
            self._set_discrete(ad, bd, cd, dd)
        elif not math.isnan(self.sample_time) and abs(self.sample_time - h) > 1e-9 * max(1.0, h):
            raise ConfigurationError(
                f"block {self.name!r}: discrete system has sample time {self.sample_time} s but the block "
                f"steps at {h} s; set step_size={self.sample_time}"
            )

    def initialize(self, t0: float) -> None:
        self._x = self.x0.copy()

    @property
    def state(self) -> np.ndarray:
        """Current state ``x``, shape ``(n,)`` (a copy)."""
        return self._x.copy()

    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        y = self.Cd @ self._x
        if self._has_d:
            y = y + self.Dd @ np.asarray(u, dtype=float)
        return y.tolist()

    def update(self, t: float, h: float, u: list[float]) -> None:
        self._x = self.Ad @ self._x + self.Bd @ np.asarray(u, dtype=float)
