"""Pass/fail criteria on the recorded signals of one run.

Each criterion is a small frozen dataclass built from plain parameters (a
signal name such as ``"plant.alpha"``, a limit, a tolerance, an optional time
window ``(t0, t1)``) so that a campaign file can describe it, and
:func:`criterion_from_dict` builds it from ``{"kind": ..., ...}``.

``criterion.evaluate(result)`` (or ``criterion(result)``) returns a
:class:`CriterionResult` ``(passed, value, margin)``:

* ``value`` is the measured quantity (a maximum, a time, an error, ...), in
  the unit stated by the criterion;
* ``margin`` is the room left, in the same unit: ``margin > 0`` passed with
  that much room, ``margin == 0`` exactly at the limit (passes), ``margin < 0``
  failed by ``-margin``;
* ``passed`` is ``margin >= 0``; a NaN anywhere in the evaluated data gives
  ``passed = False`` and a NaN value and margin.

Between samples the signals are taken as linear in time.  A window edge that
falls between two samples is interpolated, so extrema, times outside a limit,
RMS values and settling times are those of the piecewise-linear signal on
exactly ``[t0, t1]``.  A window reaching beyond the recorded data is clipped to
it (a run that stopped early is judged on what it recorded; check
``result.status`` separately).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import ClassVar, NamedTuple

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.core.result import SimulationResult

__all__ = [
    "CRITERIA", "Criterion", "CriterionResult", "MaxBelow", "MinAbove", "Overshoot", "SettlingTime",
    "TimeOutside", "TrackingError", "criterion_from_dict", "evaluate_all",
]


class CriterionResult(NamedTuple):
    """Outcome of one criterion on one run.

    Attributes
    ----------
    passed : bool
        Whether the criterion holds (``margin >= 0``).
    value : float
        The measured quantity, in the criterion's unit.
    margin : float
        Room left before failing (negative: by how much it failed), same unit.
    """

    passed: bool
    value: float
    margin: float


def _outcome(value: float, margin: float) -> CriterionResult:
    value, margin = float(value), float(margin)
    if math.isnan(value) or math.isnan(margin):
        return CriterionResult(False, value, math.nan)
    return CriterionResult(bool(margin >= 0.0), value, margin)


Window = tuple[float | None, float | None]


def _norm_window(owner: str, window) -> Window | None:
    if window is None:
        return None
    try:
        t0, t1 = window
    except (TypeError, ValueError):
        raise ConfigurationError(f"{owner}: window must be (t0, t1), got {window!r}") from None
    t0 = None if t0 is None else float(t0)
    t1 = None if t1 is None else float(t1)
    if t0 is not None and t1 is not None and not t1 > t0:
        raise ConfigurationError(f"{owner}: window end {t1} s must be after its start {t0} s")
    return (t0, t1)


@dataclass(frozen=True)
class Criterion:
    """Base class: a named check on one signal of a :class:`SimulationResult`.

    Attributes
    ----------
    signal : str
        Recorded column, ``"block.port"``.
    window : (float or None, float or None) or None
        Time window in s; ``None`` (or a ``None`` edge) means the whole run.
    unit : str or None
        When given, the recorded unit of ``signal`` must be this (so that a
        limit in degrees is not compared with a signal in radians).
    """

    kind: ClassVar[str] = ""
    _numbers: ClassVar[tuple[str, ...]] = ()  # float parameters (checked, converted)
    _nonneg: ClassVar[tuple[str, ...]] = ()  # of those, the ones that must be >= 0

    signal: str

    def __post_init__(self) -> None:
        if not isinstance(self.signal, str) or "." not in self.signal:
            raise ConfigurationError(f"{self.kind} criterion: signal must look like 'block.port', got {self.signal!r}")
        object.__setattr__(self, "window", _norm_window(self._owner(), getattr(self, "window", None)))
        for name in self._numbers:
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                raise ConfigurationError(f"{self._owner()}: {name} must be a number, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in self._nonneg:
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ConfigurationError(f"{self._owner()}: {name} must be >= 0, got {v}")

    def _owner(self) -> str:
        return f"{self.kind} criterion on {self.signal!r}"

    # -- data access -------------------------------------------------------
    def _column(self, result: SimulationResult, name: str) -> np.ndarray:
        if name not in result.columns:
            raise ConfigurationError(
                f"{self._owner()}: {name!r} was not recorded; columns are {result.columns}"
            )
        unit = getattr(self, "unit", None)
        if unit is not None:
            rec = result.units[result.columns.index(name)]
            if rec != unit:
                raise ConfigurationError(
                    f"{self._owner()}: {name!r} is recorded in {rec!r}, the criterion is written in {unit!r}"
                )
        return np.asarray(result[name], dtype=float)

    def _span(self, result: SimulationResult) -> tuple[float, float]:
        t = np.asarray(result.time, dtype=float)
        if t.size == 0:
            raise ConfigurationError(f"{self._owner()}: the result has no samples")
        a, b = float(t[0]), float(t[-1])
        w = getattr(self, "window", None)
        if w is not None:
            a = a if w[0] is None else max(a, w[0])
            b = b if w[1] is None else min(b, w[1])
        if b < a:
            raise ConfigurationError(
                f"{self._owner()}: window {w} does not overlap the recorded time [{t[0]}, {t[-1]}] s"
            )
        return a, b

    def _windowed(self, result: SimulationResult, *series: np.ndarray,
                  span: tuple[float, float] | None = None) -> tuple[np.ndarray, ...]:
        """Time and each series restricted to the window, edges interpolated."""
        t = np.asarray(result.time, dtype=float)
        a, b = self._span(result) if span is None else span
        inside = (t > a) & (t < b)
        tw = np.concatenate(([a], t[inside], [b])) if b > a else np.array([a])
        out = [tw]
        for x in series:
            out.append(np.concatenate(([_interp(a, t, x)], x[inside], [_interp(b, t, x)])) if b > a
                       else np.array([_interp(a, t, x)]))
        return tuple(out)

    def evaluate(self, result: SimulationResult) -> CriterionResult:
        """Check the criterion on ``result``; returns ``(passed, value, margin)``.

        Parameters
        ----------
        result : SimulationResult
            The run's recorded signals.

        Returns
        -------
        CriterionResult
            Whether it held, the criterion's value (in the signal's unit, or seconds for a time) and the margin
            to its limit (positive when it held).
        """
        raise NotImplementedError

    def beyond_limit(self, result: SimulationResult) -> tuple[float, float]:
        """How far and how long the signal went beyond the limit itself, tolerance not counted.

        Parameters
        ----------
        result : SimulationResult
            The run's recorded signals.

        Returns
        -------
        (violation, time) : (float, float)
            The largest excursion beyond the limit (0 when it held, signal
            unit) and the time spent beyond it (s).  NaN for criteria
            without a tolerance, where the margin already says it.  A
            criterion that passes only through its tolerance has
            ``violation > 0``.
        """
        return (math.nan, math.nan)

    def __call__(self, result: SimulationResult) -> CriterionResult:
        return self.evaluate(result)

    def to_dict(self) -> dict:
        """Plain parameters with ``"kind"``, the inverse of :func:`criterion_from_dict`."""
        d = {"kind": self.kind, **asdict(self)}
        if d.get("window") is not None:
            d["window"] = list(d["window"])
        return d

    def describe(self) -> str:
        """The criterion's kind and settings, as a call."""
        return f"{self.kind}({', '.join(f'{k}={v!r}' for k, v in asdict(self).items() if v is not None)})"


def _check_ref(c: Criterion, name: str) -> None:
    """A reference is a column name or a finite number."""
    v = getattr(c, name)
    if isinstance(v, str):
        if "." not in v:
            raise ConfigurationError(f"{c._owner()}: {name} column must look like 'block.port', got {v!r}")
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigurationError(f"{c._owner()}: {name} must be a column name or a finite number, got {v!r}")
    object.__setattr__(c, name, float(v))


def _interp(t_q: float, t: np.ndarray, x: np.ndarray) -> float:
    """Linear interpolation that keeps an exact sample value (and NaNs) at sample times."""
    i = int(np.searchsorted(t, t_q))
    if i < t.size and t[i] == t_q:
        return float(x[i])
    if i == 0:
        return float(x[0])
    if i >= t.size:
        return float(x[-1])
    t0, t1 = t[i - 1], t[i]
    return float(x[i - 1] + (x[i] - x[i - 1]) * (t_q - t0) / (t1 - t0))


@dataclass(frozen=True, kw_only=True)
class MaxBelow(Criterion):
    """``max x(t) <= limit + tolerance`` over the window (``max |x|`` with ``absolute=True``).

    ``value`` is the maximum, ``margin = limit + tolerance - value`` (signal unit).

    Parameters
    ----------
    signal : str
        Column, ``"block.port"``.
    limit : float
        Upper limit, signal unit.
    tolerance : float
        Extra room accepted above ``limit`` (``>= 0``).
    window : (t0, t1), optional
        Time window, s.
    absolute : bool
        Bound ``|x|`` instead of ``x``.
    unit : str, optional
        Expected unit of the signal.
    """

    kind: ClassVar[str] = "max"
    _numbers: ClassVar[tuple[str, ...]] = ("limit", "tolerance")
    _nonneg: ClassVar[tuple[str, ...]] = ("tolerance",)

    limit: float
    tolerance: float = 0.0
    window: Window | None = None
    absolute: bool = False
    unit: str | None = None

    def evaluate(self, result: SimulationResult) -> CriterionResult:
        x = self._column(result, self.signal)
        _, xw = self._windowed(result, x)
        if self.absolute:
            xw = np.abs(xw)
        v = float(np.max(xw)) if not np.isnan(xw).any() else math.nan
        return _outcome(v, self.limit + self.tolerance - v)

    def beyond_limit(self, result: SimulationResult) -> tuple[float, float]:
        tw, xw = self._windowed(result, self._column(result, self.signal))
        if self.absolute:
            xw = np.abs(xw)
        e = xw - self.limit
        return (max(0.0, float(np.max(e))), _time_above(tw, e))


@dataclass(frozen=True, kw_only=True)
class MinAbove(Criterion):
    """``min x(t) >= limit - tolerance`` over the window.

    ``value`` is the minimum, ``margin = value - (limit - tolerance)`` (signal unit).

    Parameters
    ----------
    signal : str
        Column, ``"block.port"``.
    limit : float
        Lower limit, signal unit.
    tolerance : float
        Extra room accepted below ``limit`` (``>= 0``).
    window : (t0, t1), optional
        Time window, s.
    unit : str, optional
        Expected unit of the signal.
    """

    kind: ClassVar[str] = "min"
    _numbers: ClassVar[tuple[str, ...]] = ("limit", "tolerance")
    _nonneg: ClassVar[tuple[str, ...]] = ("tolerance",)

    limit: float
    tolerance: float = 0.0
    window: Window | None = None
    unit: str | None = None

    def evaluate(self, result: SimulationResult) -> CriterionResult:
        x = self._column(result, self.signal)
        _, xw = self._windowed(result, x)
        v = float(np.min(xw)) if not np.isnan(xw).any() else math.nan
        return _outcome(v, v - (self.limit - self.tolerance))

    def beyond_limit(self, result: SimulationResult) -> tuple[float, float]:
        tw, xw = self._windowed(result, self._column(result, self.signal))
        e = self.limit - xw
        return (max(0.0, float(np.max(e))), _time_above(tw, e))


def _time_above(t: np.ndarray, e: np.ndarray) -> float:
    """Measure of ``{t : e(t) > 0}`` for ``e`` linear between samples, s."""
    if t.size < 2:
        return 0.0
    dt = np.diff(t)
    ea, eb = e[:-1], e[1:]
    pa, pb = ea > 0.0, eb > 0.0
    both = pa & pb
    one = pa ^ pb
    total = float(np.sum(dt[both]))
    if one.any():
        num = np.where(pa, ea, eb)[one]
        den = np.abs(ea[one]) + np.abs(eb[one])
        total += float(np.sum(dt[one] * num / den))
    return total


@dataclass(frozen=True, kw_only=True)
class TimeOutside(Criterion):
    """Time spent outside ``[lower - tolerance, upper + tolerance]`` ``<= allowed`` (seconds).

    ``value`` is the measure of ``{t in window : x(t) > upper + tol or
    x(t) < lower - tol}`` for the piecewise-linear signal (exactly on the
    limit counts as inside); ``margin = allowed - value`` in s.

    Parameters
    ----------
    signal : str
        Column, ``"block.port"``.
    lower, upper : float, optional
        Limits, signal unit; at least one.
    allowed : float
        Allowed time outside, s.
    tolerance : float
        Widening of the limits, signal unit.
    window : (t0, t1), optional
        Time window, s.
    unit : str, optional
        Expected unit of the signal.
    """

    kind: ClassVar[str] = "time_outside"
    _numbers: ClassVar[tuple[str, ...]] = ("lower", "upper", "allowed", "tolerance")
    _nonneg: ClassVar[tuple[str, ...]] = ("allowed", "tolerance")

    lower: float | None = None
    upper: float | None = None
    allowed: float = 0.0
    tolerance: float = 0.0
    window: Window | None = None
    unit: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.lower is None and self.upper is None:
            raise ConfigurationError(f"{self._owner()}: give lower, upper or both")
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise ConfigurationError(f"{self._owner()}: lower {self.lower} is above upper {self.upper}")

    def evaluate(self, result: SimulationResult) -> CriterionResult:
        x = self._column(result, self.signal)
        tw, xw = self._windowed(result, x)
        if np.isnan(xw).any():
            return _outcome(math.nan, math.nan)
        v = 0.0
        if self.upper is not None:
            v += _time_above(tw, xw - (self.upper + self.tolerance))
        if self.lower is not None:
            v += _time_above(tw, (self.lower - self.tolerance) - xw)
        return _outcome(v, self.allowed - v)

    def beyond_limit(self, result: SimulationResult) -> tuple[float, float]:
        # "the limit" of this criterion is the allowed time outside the untolerated band
        tw, xw = self._windowed(result, self._column(result, self.signal))
        t_out = 0.0
        if self.upper is not None:
            t_out += _time_above(tw, xw - self.upper)
        if self.lower is not None:
            t_out += _time_above(tw, self.lower - xw)
        return (max(0.0, t_out - self.allowed), t_out)


@dataclass(frozen=True, kw_only=True)
class TrackingError(Criterion):
    """Tracking error ``e = x - r`` of ``signal`` against ``reference`` ``<= threshold``.

    ``mode``:

    * ``"final"``: ``value = |e(t1)|`` at the end of the window (or of the run);
    * ``"rms"``: ``value = sqrt(1/(t1 - t0) int e^2 dt)`` over the window, the
      integral exact for ``e`` linear between samples;
    * ``"max"``: ``value = max |e|`` over the window.

    ``margin = threshold - value`` (signal unit).

    Parameters
    ----------
    signal : str
        Column of the tracked signal.
    reference : str or float
        Column of the reference, or a constant in the signal's unit.
    threshold : float
        Largest accepted error.
    mode : {"final", "rms", "max"}
        Error measure.
    window : (t0, t1), optional
        Time window, s.
    unit : str, optional
        Expected unit of both columns.
    """

    kind: ClassVar[str] = "tracking"
    _numbers: ClassVar[tuple[str, ...]] = ("threshold",)
    _nonneg: ClassVar[tuple[str, ...]] = ("threshold",)

    reference: str | float
    threshold: float
    mode: str = "final"
    window: Window | None = None
    unit: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_ref(self, "reference")
        if self.mode not in ("final", "rms", "max"):
            raise ConfigurationError(f"{self._owner()}: mode must be 'final', 'rms' or 'max', got {self.mode!r}")

    def evaluate(self, result: SimulationResult) -> CriterionResult:
        x = self._column(result, self.signal)
        r = self._column(result, self.reference) if isinstance(self.reference, str) \
            else np.full_like(x, float(self.reference))
        tw, ew = self._windowed(result, x - r)
        if np.isnan(ew).any():
            return _outcome(math.nan, math.nan)
        if self.mode == "final":
            v = abs(float(ew[-1]))
        elif self.mode == "max":
            v = float(np.max(np.abs(ew)))
        else:
            T = float(tw[-1] - tw[0])
            if T <= 0.0:
                v = abs(float(ew[0]))
            else:
                e0, e1 = ew[:-1], ew[1:]
                v = math.sqrt(float(np.sum(np.diff(tw) * (e0 * e0 + e0 * e1 + e1 * e1))) / (3.0 * T))
        return _outcome(v, self.threshold - v)


@dataclass(frozen=True, kw_only=True)
class SettlingTime(Criterion):
    """Settling time into a band around ``target`` ``<= limit`` (seconds).

    The settling time is ``t_s - t_start``, with ``t_s`` the last time the
    error ``e = x - target`` leaves the band ``|e| <= band`` in the window
    (interpolated between samples); 0 when it never leaves after
    ``t_start``; ``inf`` when it is outside the band at the end (not settled,
    fails with ``margin = -inf``).  The band is ``band`` (signal unit) or
    ``band_fraction |target - x(t_start)|`` (for example 0.02 for 2 %).

    Parameters
    ----------
    signal : str
        Column, ``"block.port"``.
    target : float or str
        Final value, signal unit, or the column of a reference.
    limit : float
        Largest accepted settling time, s.
    band : float, optional
        Half-width of the band, signal unit.
    band_fraction : float, optional
        Half-width relative to the step size (exactly one of ``band`` and ``band_fraction``).
    t_start : float, optional
        Time of the step the settling time is measured from, s (default: the window start).
    window : (t0, t1), optional
        Time window, s.
    unit : str, optional
        Expected unit of the signal.
    """

    kind: ClassVar[str] = "settling"
    _numbers: ClassVar[tuple[str, ...]] = ("limit", "band", "band_fraction", "t_start")
    _nonneg: ClassVar[tuple[str, ...]] = ("limit",)

    target: float | str
    limit: float
    band: float | None = None
    band_fraction: float | None = None
    t_start: float | None = None
    window: Window | None = None
    unit: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_ref(self, "target")
        if (self.band is None) == (self.band_fraction is None):
            raise ConfigurationError(f"{self._owner()}: give exactly one of band and band_fraction")
        b = self.band if self.band is not None else self.band_fraction
        if not b > 0:
            raise ConfigurationError(f"{self._owner()}: the band must be positive, got {b}")

    def evaluate(self, result: SimulationResult) -> CriterionResult:
        x = self._column(result, self.signal)
        r = self._column(result, self.target) if isinstance(self.target, str) \
            else np.full_like(x, float(self.target))
        a, b = self._span(result)
        if self.t_start is not None:
            a = max(a, float(self.t_start))
            if a > b:
                raise ConfigurationError(f"{self._owner()}: t_start {self.t_start} s is after the window end {b} s")
        tw, xw, rw = self._windowed(result, x, r, span=(a, b))
        e = xw - rw
        if np.isnan(e).any():
            return _outcome(math.nan, math.nan)
        band = self.band if self.band is not None else self.band_fraction * abs(float(rw[-1] - xw[0]))
        if band <= 0.0:
            raise ConfigurationError(f"{self._owner()}: band_fraction of a zero step (target equals x(t_start))")
        out = np.flatnonzero(np.abs(e) > band)
        if out.size == 0:
            return _outcome(0.0, self.limit)
        k = int(out[-1])
        if k == e.size - 1:
            return CriterionResult(False, math.inf, -math.inf)
        ek, ek1 = float(e[k]), float(e[k + 1])
        edge = band if ek > 0 else -band
        theta = (ek - edge) / (ek - ek1)
        ts = float(tw[k] + theta * (tw[k + 1] - tw[k])) - a
        return _outcome(ts, self.limit - ts)


@dataclass(frozen=True, kw_only=True)
class Overshoot(Criterion):
    """Overshoot of a step response beyond ``target`` ``<= limit``.

    With ``x0 = x(t_start)`` and ``s = sign(target - x0)``, the overshoot is
    ``max(0, max_t s (x(t) - target))`` over ``[t_start, t1]``: in percent of
    the step ``|target - x0|`` when ``relative`` (default), else in the
    signal unit.  ``margin = limit - value`` in the same unit.

    Parameters
    ----------
    signal : str
        Column, ``"block.port"``.
    target : float
        Commanded final value, signal unit.
    limit : float
        Largest accepted overshoot (percent, or signal unit).
    t_start : float, optional
        Time of the step, s (default: the window start).
    relative : bool
        Percent of the step size (True) or signal unit (False).
    window : (t0, t1), optional
        Time window, s.
    unit : str, optional
        Expected unit of the signal.
    """

    kind: ClassVar[str] = "overshoot"
    _numbers: ClassVar[tuple[str, ...]] = ("target", "limit", "t_start")
    _nonneg: ClassVar[tuple[str, ...]] = ("limit",)

    target: float
    limit: float
    t_start: float | None = None
    relative: bool = True
    window: Window | None = None
    unit: str | None = None

    def evaluate(self, result: SimulationResult) -> CriterionResult:
        x = self._column(result, self.signal)
        a, b = self._span(result)
        if self.t_start is not None:
            a = max(a, float(self.t_start))
            if a > b:
                raise ConfigurationError(f"{self._owner()}: t_start {self.t_start} s is after the window end {b} s")
        _, xw = self._windowed(result, x, span=(a, b))
        if np.isnan(xw).any():
            return _outcome(math.nan, math.nan)
        step = float(self.target) - float(xw[0])
        if step == 0.0:
            if self.relative:
                raise ConfigurationError(
                    f"{self._owner()}: relative overshoot of a zero step (x(t_start) equals the target)"
                )
            s = 1.0
        else:
            s = math.copysign(1.0, step)
        v = max(0.0, float(np.max(s * (xw - float(self.target)))))
        if self.relative:
            v = 100.0 * v / abs(step)
        return _outcome(v, self.limit - v)


#: criterion classes by ``kind``
CRITERIA: dict[str, type[Criterion]] = {
    c.kind: c for c in (MaxBelow, MinAbove, TimeOutside, TrackingError, SettlingTime, Overshoot)
}


def criterion_from_dict(spec: Mapping) -> Criterion:
    """Build a criterion from ``{"kind": "max", "signal": "plant.alpha", "limit": 15.0, ...}``.

    Parameters
    ----------
    spec : mapping
        ``kind`` (a key of :data:`CRITERIA`) and the fields of that criterion class.

    Returns
    -------
    Criterion
    """
    spec = dict(spec)
    kind = spec.pop("kind", None)
    if kind not in CRITERIA:
        raise ConfigurationError(f"criterion kind must be one of {sorted(CRITERIA)}, got {kind!r}")
    cls = CRITERIA[kind]
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(spec) - names)
    if unknown:
        raise ConfigurationError(f"{kind} criterion: unknown parameters {unknown}; allowed are {sorted(names)}")
    if "signal" not in spec:
        raise ConfigurationError(f"{kind} criterion: 'signal' is required")
    if isinstance(spec.get("window"), list):
        spec["window"] = tuple(spec["window"])
    return cls(**spec)


def evaluate_all(criteria: Sequence[Criterion], result: SimulationResult) -> list[CriterionResult]:
    """Evaluate each criterion on ``result``, in order.

    Parameters
    ----------
    criteria : sequence of Criterion
        The checks.
    result : SimulationResult
        The run's recorded signals.

    Returns
    -------
    list of CriterionResult
        One per criterion.
    """
    return [c.evaluate(result) for c in criteria]
