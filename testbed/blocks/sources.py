"""Command sources: blocks with no input and one output ``y``, a pure function of time.

Every source evaluates its signal exactly at the time it is asked for: there
is no accumulated state, so the value at ``t`` does not depend on the step
size, on how many times it was evaluated, or on what happened before.
Parameters are checked and turned into plain floats when the block is built;
the per-step code is a closure over local variables.

Conventions
-----------
Times are in seconds, frequencies in Hz; amplitudes, offsets and slopes are
in the output unit (``unit``) and the output unit per second.  Each source
has an ``offset`` (the value outside its active interval, for example a trim
deflection), default 0.

Switching edges.  Every piecewise signal uses half-open intervals
``[t_a, t_b)``: a step with ``time = 1.0`` is at its new level *at*
``t = 1.0``.  To make a switch land on the communication point that is meant
to be the switching time, whatever the floating-point rounding of
``t0 + k h``, a signal switches when ``t >= t_switch - TIME_TOL`` with
``TIME_TOL = 1e-9`` s.  So a step at 1.0 s is on at ``t = 1.0`` and at
``t = 1.0 - 1e-10``, and off at ``t = 1.0 - 1e-6``.  Continuous signals
(ramp, chirp, linear CSV interpolation) need no such rule.

The playback of recorded inputs from a file is :class:`testbed.blocks.csv_source.CsvSource`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence

import numpy as np

from testbed.core.block import Getter, Port, PythonBlock
from testbed.core.errors import ConfigurationError

#: Time tolerance of switching edges, in seconds (see the module docstring).
TIME_TOL = 1e-9

__all__ = [
    "TIME_TOL", "Chirp", "Constant", "Doublet", "Multistep", "Ramp", "Source", "Step", "SumSource", "ThreeTwoOneOne",
]


def _finite(block: str, what: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"source {block!r}: {what} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigurationError(f"source {block!r}: {what} must be finite, got {v}")
    return v


def _positive(block: str, what: str, value: float) -> float:
    v = _finite(block, what, value)
    if v <= 0.0:
        raise ConfigurationError(f"source {block!r}: {what} must be positive, got {v}")
    return v


class Source(PythonBlock):
    """Base class of the command sources: no input, one output ``y``.

    Subclasses build a closure ``fn(t) -> float`` once and pass it to
    :meth:`_set_function`; :meth:`value` and the block's output getter call it
    directly.

    Parameters
    ----------
    name : str
        Block name.
    unit : str
        Unit of the output ``y`` (for example ``"deg"``, ``"rad"``, ``"m/s"``).
    description : str
        Text attached to the output port.
    step_size : float, optional
        The block's own step in seconds (``None``: the communication step).
    """

    def __init__(self, name: str, unit: str = "", *, description: str = "",
                 step_size: float | None = None) -> None:
        super().__init__(name, (), (Port("y", unit, 0.0, description),), feedthrough=False,
                         step_size=step_size)
        self.unit = unit
        self._fn: Callable[[float], float] = lambda t: 0.0

    def _set_function(self, fn: Callable[[float], float]) -> None:
        self._fn = fn

    # -- evaluation --------------------------------------------------------
    def value(self, t: float) -> float:
        """Return the signal at time ``t`` (seconds), in :attr:`unit`.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        float
        """
        return self._fn(t)

    def sample(self, t: Sequence[float] | np.ndarray) -> np.ndarray:
        """Return the signal at each time of ``t`` (shape ``(n,)``), for plots and checks.

        Parameters
        ----------
        t : sequence of float or ndarray, shape (n,)
            Times [s].

        Returns
        -------
        ndarray, shape (n,)
        """
        fn = self._fn
        return np.fromiter((fn(float(x)) for x in np.asarray(t, dtype=float).ravel()), dtype=float)

    __call__ = value

    # -- block interface ---------------------------------------------------
    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        return (self._fn(t),)

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        if which != (0,):
            raise ConfigurationError(f"source {self.name!r} has one output (index 0), asked for {which}")
        fn = self._fn
        return lambda t: (fn(t),)


class Constant(Source):
    """A constant ``y(t) = value``.

    Parameters
    ----------
    name : str
        Block name.
    value : float
        The output, in ``unit``.
    unit : str
        Output unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, value: float, unit: str = "", **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.constant = c = _finite(name, "value", value)
        self._set_function(lambda t: c)


class Step(Source):
    """A step: ``y = offset`` for ``t < time``, ``y = offset + amplitude`` for ``t >= time``.

    The switch happens at ``t >= time - TIME_TOL`` (see the module docstring).

    Parameters
    ----------
    name : str
        Block name.
    time : float
        Switching time, s.
    amplitude : float
        Height of the step, in ``unit``.
    offset : float
        Value before the step, in ``unit``.
    unit : str
        Output unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, time: float, amplitude: float, offset: float = 0.0, unit: str = "",
                 **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.time = _finite(name, "time", time)
        self.amplitude = _finite(name, "amplitude", amplitude)
        self.offset = _finite(name, "offset", offset)
        ts, lo, hi = self.time - TIME_TOL, self.offset, self.offset + self.amplitude
        self._set_function(lambda t: hi if t >= ts else lo)


class Multistep(Source):
    """A sequence of contiguous pulses (the general form of doublets and 3-2-1-1 inputs).

    ``y = offset + amplitudes[i]`` for ``edges[i] <= t < edges[i+1]`` with
    ``edges = start + cumsum([0] + widths)``, and ``y = offset`` before
    ``start`` and from the last edge on.  Edges use the ``TIME_TOL`` rule.

    Parameters
    ----------
    name : str
        Block name.
    start : float
        Time the first pulse begins, s.
    widths : sequence of float
        Pulse durations, s, each positive.
    amplitudes : sequence of float
        Pulse levels relative to ``offset``, in ``unit``; same length as ``widths``.
    offset : float
        Value outside the pulses, in ``unit``.
    unit : str
        Output unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, start: float, widths: Sequence[float], amplitudes: Sequence[float],
                 offset: float = 0.0, unit: str = "", **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.start = _finite(name, "start", start)
        self.widths = tuple(_positive(name, f"widths[{i}]", w) for i, w in enumerate(widths))
        self.amplitudes = tuple(_finite(name, f"amplitudes[{i}]", a) for i, a in enumerate(amplitudes))
        if not self.widths:
            raise ConfigurationError(f"source {name!r}: at least one pulse is needed")
        if len(self.widths) != len(self.amplitudes):
            raise ConfigurationError(
                f"source {name!r}: {len(self.widths)} widths but {len(self.amplitudes)} amplitudes"
            )
        self.offset = _finite(name, "offset", offset)
        edges = [self.start]
        for w in self.widths:
            edges.append(edges[-1] + w)
        #: pulse edges in s, ``len(widths) + 1`` values
        self.edges = tuple(edges)
        shifted = [e - TIME_TOL for e in edges]
        levels = [self.offset] + [self.offset + a for a in self.amplitudes] + [self.offset]
        first, last = shifted[0], shifted[-1]
        off = self.offset
        br = bisect.bisect_right

        def fn(t: float) -> float:
            if t < first or t >= last:
                return off
            return levels[br(shifted, t)]

        self._set_function(fn)

    @property
    def end(self) -> float:
        """Time the last pulse ends, s."""
        return self.edges[-1]


class Doublet(Multistep):
    """A doublet: ``+amplitude`` on ``[start, start + width)``, ``-amplitude`` on ``[start + width, start + 2 width)``.

    Parameters
    ----------
    name : str
        Block name.
    start : float
        Time the first half begins, s.
    width : float
        Duration of each half, s.
    amplitude : float
        Level of the first half relative to ``offset``, in ``unit`` (negative: starts downward).
    offset : float
        Value outside the doublet.
    unit : str
        Output unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, start: float, width: float, amplitude: float, offset: float = 0.0,
                 unit: str = "", **kwargs) -> None:
        super().__init__(name, start, (width, width), (amplitude, -amplitude), offset, unit, **kwargs)
        self.width = self.widths[0]
        self.amplitude = self.amplitudes[0]


class ThreeTwoOneOne(Multistep):
    """A 3-2-1-1 input: pulses of ``3 dt, 2 dt, dt, dt`` with signs ``+, -, +, -``.

    ``y = offset + amplitude`` on ``[s, s + 3dt)``, ``offset - amplitude`` on
    ``[s + 3dt, s + 5dt)``, ``offset + amplitude`` on ``[s + 5dt, s + 6dt)``,
    ``offset - amplitude`` on ``[s + 6dt, s + 7dt)`` and ``offset`` elsewhere.

    Parameters
    ----------
    name : str
        Block name.
    start : float
        Time the first pulse begins, s.
    dt : float
        Base pulse width, s.
    amplitude : float
        Level of the first pulse relative to ``offset``, in ``unit``.
    offset : float
        Value outside the manoeuvre.
    unit : str
        Output unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, start: float, dt: float, amplitude: float, offset: float = 0.0,
                 unit: str = "", **kwargs) -> None:
        dt_ = _positive(name, "dt", dt)
        super().__init__(name, start, (3 * dt_, 2 * dt_, dt_, dt_),
                         (amplitude, -amplitude, amplitude, -amplitude), offset, unit, **kwargs)
        self.dt = dt_
        self.amplitude = self.amplitudes[0]


class Ramp(Source):
    """A ramp: ``y = offset`` before ``start``, then ``offset + slope (t - start)``, optionally held.

    The ramp stops and holds its value at ``end`` (a time) or when it reaches
    ``final_value``, whichever comes first; without either it goes on.

    Parameters
    ----------
    name : str
        Block name.
    start : float
        Time the ramp begins, s.
    slope : float
        Rate, ``unit``/s.
    offset : float
        Value before the ramp, in ``unit``.
    end : float, optional
        Time after which the value is held, s (``> start``).
    final_value : float, optional
        Value at which the ramp is held, in ``unit``; must lie in the direction of ``slope``.
    unit : str
        Output unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, start: float, slope: float, offset: float = 0.0, *,
                 end: float | None = None, final_value: float | None = None, unit: str = "",
                 **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.start = s = _finite(name, "start", start)
        self.slope = k = _finite(name, "slope", slope)
        self.offset = c = _finite(name, "offset", offset)
        t_hold, y_hold = math.inf, math.nan
        if end is not None:
            end = _finite(name, "end", end)
            if end <= s:
                raise ConfigurationError(f"source {name!r}: end ({end} s) must be after start ({s} s)")
            t_hold, y_hold = end, c + k * (end - s)
        if final_value is not None:
            final_value = _finite(name, "final_value", final_value)
            if k == 0.0 or (final_value - c) * k <= 0.0:
                raise ConfigurationError(
                    f"source {name!r}: a ramp from {c} with slope {k} never reaches final_value {final_value}"
                )
            t_reach = s + (final_value - c) / k
            if t_reach < t_hold:
                t_hold, y_hold = t_reach, final_value
        self.end, self.final_value = end, final_value
        #: time from which the value is held, s (inf when never)
        self.hold_time = t_hold
        #: value held from :attr:`hold_time` on (nan when never)
        self.hold_value = y_hold
        if math.isinf(t_hold):
            self._set_function(lambda t: c + k * (t - s) if t > s else c)
            return

        def fn(t: float) -> float:
            if t <= s:
                return c
            if t >= t_hold:
                return y_hold
            return c + k * (t - s)

        self._set_function(fn)


class Chirp(Source):
    """A frequency sweep ``y = offset + amplitude sin(phi(t - start))`` on ``[start, start + duration)``.

    With ``tau = t - start`` and ``T = duration``:

    * linear: ``f(tau) = f0 + (f1 - f0) tau / T`` and
      ``phi = 2 pi (f0 tau + (f1 - f0) tau^2 / (2 T))``;
    * logarithmic: ``f(tau) = f0 (f1/f0)^(tau/T)`` and
      ``phi = 2 pi f0 T ((f1/f0)^(tau/T) - 1) / ln(f1/f0)``.

    The phase starts at 0, so the signal starts at ``offset`` without a jump.
    Outside the sweep ``y = offset``.

    Parameters
    ----------
    name : str
        Block name.
    f0, f1 : float
        Start and end frequency, Hz (positive; ``f1 < f0`` sweeps downward).
    duration : float
        Sweep length, s.
    amplitude : float
        Sine amplitude, in ``unit``.
    start : float
        Time the sweep begins, s.
    method : {"linear", "logarithmic"}
        Frequency law.
    offset : float
        Value outside and centre value of the sweep.
    unit : str
        Output unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, f0: float, f1: float, duration: float, amplitude: float, *,
                 start: float = 0.0, method: str = "linear", offset: float = 0.0, unit: str = "",
                 **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.f0 = f0 = _positive(name, "f0", f0)
        self.f1 = f1 = _positive(name, "f1", f1)
        self.duration = T = _positive(name, "duration", duration)
        self.amplitude = a = _finite(name, "amplitude", amplitude)
        self.start = s = _finite(name, "start", start)
        self.offset = c = _finite(name, "offset", offset)
        if method in ("log", "logarithmic"):
            method = "logarithmic"
        if method not in ("linear", "logarithmic"):
            raise ConfigurationError(f"source {name!r}: method must be 'linear' or 'logarithmic', got {method!r}")
        if method == "logarithmic" and f0 == f1:
            method = "linear"  # the logarithmic law degenerates to a constant frequency
        self.method = method
        two_pi, sin = 2.0 * math.pi, math.sin
        e = s + T
        if method == "linear":
            w0, q = two_pi * f0, math.pi * (f1 - f0) / T

            def fn(t: float) -> float:
                if t < s or t >= e:
                    return c
                tau = t - s
                return c + a * sin(tau * (w0 + q * tau))
        else:
            r = math.log(f1 / f0) / T
            g = two_pi * f0 / r
            expm1 = math.expm1

            def fn(t: float) -> float:
                if t < s or t >= e:
                    return c
                return c + a * sin(g * expm1(r * (t - s)))

        self._set_function(fn)

    def phase(self, t: float) -> float:
        """Phase ``phi`` in rad at time ``t`` (``tau`` clamped to ``[0, duration]``).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        float
        """
        tau = min(max(t - self.start, 0.0), self.duration)
        if self.method == "linear":
            return 2.0 * math.pi * (self.f0 * tau + (self.f1 - self.f0) * tau * tau / (2.0 * self.duration))
        r = math.log(self.f1 / self.f0) / self.duration
        return 2.0 * math.pi * self.f0 * math.expm1(r * tau) / r

    def frequency(self, t: float) -> float:
        """Instantaneous frequency ``f = (1 / 2 pi) d phi / dt`` in Hz at time ``t`` within the sweep.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        float
        """
        tau = min(max(t - self.start, 0.0), self.duration)
        if self.method == "linear":
            return self.f0 + (self.f1 - self.f0) * tau / self.duration
        return self.f0 * (self.f1 / self.f0) ** (tau / self.duration)


class SumSource(Source):
    """The weighted sum of other sources: ``y = sum_i w_i s_i(t)``.

    The components are used as functions of time: they are not blocks of the
    diagram and need not be added to it.

    Parameters
    ----------
    name : str
        Block name.
    sources : sequence of Source
        Components; their units must all equal ``unit`` (empty units are accepted).
    weights : sequence of float, optional
        One weight per component (default all 1).
    unit : str, optional
        Output unit; default the components' common unit.
    **kwargs
        Passed to :class:`Source` (``description``, ``step_size``).
    """

    def __init__(self, name: str, sources: Sequence[Source], weights: Sequence[float] | None = None,
                 unit: str | None = None, **kwargs) -> None:
        sources = tuple(sources)
        if not sources:
            raise ConfigurationError(f"source {name!r}: a sum needs at least one component")
        for s in sources:
            if not isinstance(s, Source):
                raise ConfigurationError(f"source {name!r}: component {s!r} is not a Source")
        units = {s.unit for s in sources if s.unit}
        if unit is None:
            if len(units) > 1:
                raise ConfigurationError(f"source {name!r}: components have different units {sorted(units)}")
            unit = units.pop() if units else ""
        else:
            wrong = [f"{s.name} [{s.unit}]" for s in sources if s.unit and s.unit != unit]
            if wrong:
                raise ConfigurationError(f"source {name!r}: output in {unit!r} but components {wrong} are not")
        super().__init__(name, unit, **kwargs)
        w = [1.0] * len(sources) if weights is None else [_finite(name, "weight", x) for x in weights]
        if len(w) != len(sources):
            raise ConfigurationError(f"source {name!r}: {len(sources)} components but {len(w)} weights")
        self.sources, self.weights = sources, tuple(w)
        fns = [s._fn for s in sources]
        if all(x == 1.0 for x in w):
            if len(fns) == 2:
                f, g = fns
                self._set_function(lambda t: f(t) + g(t))
            else:
                self._set_function(lambda t: sum([f(t) for f in fns]))
        else:
            pairs = list(zip(w, fns))
            self._set_function(lambda t: sum([wi * f(t) for wi, f in pairs]))
