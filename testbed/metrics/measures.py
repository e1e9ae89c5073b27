"""Figures of a run that are not claims: a minimum, an RMS, a final value.

A campaign lists them under ``[[metrics]]``; each becomes a column of
summary.csv and is never judged.  (A figure with a limit is a criterion,
:mod:`testbed.metrics.criteria`.)  Signals are taken as linear between
samples, as for the criteria, and a window edge between two samples is
interpolated.

Measures of ``e = x - reference`` (``reference`` a column or a number, 0 by
default) over the window ``[t0, t1]``:

* ``min``, ``max``, ``max_abs``: extrema of ``e`` (``max |e|``);
* ``mean``: ``1/(t1 - t0) int e dt``;
* ``rms``: ``sqrt(1/(t1 - t0) int e^2 dt)``, exact for piecewise-linear ``e``;
* ``initial``, ``final``: ``e(t0)``, ``e(t1)``;
* ``integral``: ``int e dt`` (signal unit times s);
* ``attitude_bandwidth``, ``phase_delay`` and their standard deviations
  ``attitude_bandwidth_sigma``, ``phase_delay_sigma``: the MIL-STD-1797A
  pitch-attitude bandwidth [rad/s] and phase delay [s] of ``signal`` (the
  attitude, any angle unit) in response to ``input`` (the stick) over a
  frequency sweep, estimated on the samples inside the window
  (:mod:`testbed.metrics.handling`; ``band`` the analysed band in Hz,
  ``input_sign`` -1 for a stick whose negative is nose-up).  With the
  campaign's ``[health] baseline`` the twin's value lands beside it, so a
  filter's effect on the handling qualities is read against the estimate's
  own scatter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.core.result import SimulationResult
from testbed.metrics.criteria import Criterion, Window, _check_ref

__all__ = ["MEASURES", "Measure"]

#: the measures a ``[[metrics]]`` entry can name
MEASURES = ("min", "max", "max_abs", "mean", "rms", "initial", "final", "integral", "attitude_bandwidth",
            "attitude_bandwidth_sigma", "phase_delay", "phase_delay_sigma")
_HANDLING = {"attitude_bandwidth": "omega_bw", "attitude_bandwidth_sigma": "sigma_omega_bw",
             "phase_delay": "tau_p", "phase_delay_sigma": "sigma_tau_p"}


@dataclass(frozen=True, kw_only=True)
class Measure(Criterion):
    """One figure of one signal over a window (see the module docstring).

    Parameters
    ----------
    signal : str
        Column, ``"block.port"``.
    measure : str
        One of :data:`MEASURES`.
    reference : str or float
        Column or constant subtracted from the signal first (signal unit).
    window : (t0, t1), optional
        Time window, s.
    unit : str, optional
        Expected unit of the signal.
    input : str, optional
        The sweep's input column (the handling-qualities measures only).
    input_sign : float
        Sign applied to ``input`` (-1: negative stick is nose-up).
    band : (f_lo, f_hi)
        Analysed frequency band, Hz (the handling-qualities measures).
    """

    kind: ClassVar[str] = "metric"

    measure: str
    reference: str | float = 0.0
    window: Window | None = None
    unit: str | None = None
    input: str | None = None
    input_sign: float = 1.0
    band: tuple[float, float] = (0.1, 10.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.measure not in MEASURES:
            raise ConfigurationError(f"{self._owner()}: measure must be one of {list(MEASURES)}, got {self.measure!r}")
        _check_ref(self, "reference")
        if (self.measure in _HANDLING) != (self.input is not None):
            raise ConfigurationError(f"{self._owner()}: 'input' (the sweep's stick column) is needed by the "
                                     f"measures {sorted(_HANDLING)} and only by them")
        if not 0.0 < self.band[0] < self.band[1]:
            raise ConfigurationError(f"{self._owner()}: band must be (f_lo, f_hi) with 0 < f_lo < f_hi Hz, got "
                                     f"{self.band}")

    def _handling(self, result: SimulationResult) -> float:
        from testbed.metrics.handling import attitude_bandwidth, frequency_response

        t = np.asarray(result.time, dtype=float)
        a, b = self._span(result)
        sel = (t >= a) & (t <= b)
        u = self._column(result, self.input)[sel]
        y = self._column(result, self.signal)[sel]
        if np.isnan(u).any() or np.isnan(y).any():
            return math.nan
        fr = frequency_response(t[sel], u, y, f_lo=self.band[0], f_hi=self.band[1], input_sign=self.input_sign)
        return float(getattr(attitude_bandwidth(fr), _HANDLING[self.measure]))

    def value(self, result: SimulationResult) -> float:
        """The figure (NaN when the windowed data holds a NaN)."""
        if self.measure in _HANDLING:
            return self._handling(result)
        x = self._column(result, self.signal)
        r = self._column(result, self.reference) if isinstance(self.reference, str) \
            else np.full_like(x, float(self.reference))
        tw, ew = self._windowed(result, x - r)
        if np.isnan(ew).any():
            return math.nan
        m = self.measure
        if m == "min":
            return float(np.min(ew))
        if m == "max":
            return float(np.max(ew))
        if m == "max_abs":
            return float(np.max(np.abs(ew)))
        if m == "initial":
            return float(ew[0])
        if m == "final":
            return float(ew[-1])
        dt = np.diff(tw)
        T = float(tw[-1] - tw[0])
        if m == "integral":
            return float(np.sum(dt * (ew[:-1] + ew[1:]) / 2.0))
        if T <= 0.0:
            return float(abs(ew[0]) if m == "rms" else ew[0])
        if m == "mean":
            return float(np.sum(dt * (ew[:-1] + ew[1:]) / 2.0)) / T
        e0, e1 = ew[:-1], ew[1:]
        return math.sqrt(float(np.sum(dt * (e0 * e0 + e0 * e1 + e1 * e1))) / (3.0 * T))

    def evaluate(self, result: SimulationResult):  # pragma: no cover - a measure is never judged
        raise ConfigurationError(f"{self._owner()}: a metric has no pass/fail; use value()")
