"""How much, how often and how hard a safety filter intervened in one run.

A filter that keeps the limits by taking the aircraft away from the pilot is not a good filter, and its
verdict alone does not say so.  :func:`intervention_stats` measures, from the recorded nominal and filtered
commands (and, when given, the barriers' values):

* ``fraction_modified``: the fraction of the run's time with ``|u - u_nom| > tol``;
* ``max_deviation``, ``rms_deviation``: ``max |u - u_nom|`` and its RMS over the run (command unit);
* ``episodes``: activation episodes, maximal intervals with ``|u - u_nom| > tol`` (gaps shorter than
  ``merge_gap`` s joined); ``episodes_per_manoeuvre`` divides by the number of sustained manoeuvres the
  caller says the run holds (one held pull is one manoeuvre: a filter that activates once per manoeuvre is
  smooth, one that activates ten times is chattering);
* ``jerk_rms``, ``jerk_max``: RMS and largest magnitude of the filter's added command jerk, the second time
  derivative of ``u - u_nom`` (command unit / s^2; the third derivative of a position for a rate
  command, the usual measure of how abrupt a correction feels), by central differences on the samples;
* ``closest_approach``: per limit, ``1 - min_t h(t) / h(t0)``, the closest approach to the limit as a
  fraction of the margin available at the start (0: never moved towards it, 1: reached it, above 1:
  beyond it), from the barrier values ``h`` the filter logs (``h >= 0`` inside), or from a signal and its
  limit (:func:`closest_approach`).

All are plain functions of arrays (NumPy), so that they can run on any recorded run, the unfiltered twin
included.  The campaign's summary.csv does not call them yet (see the module's wiring note in the report of
issue 13).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["InterventionStats", "closest_approach", "episodes", "intervention_stats"]


@dataclass(frozen=True)
class InterventionStats:
    """Result of :func:`intervention_stats` (see the module docstring for each figure).

    Parameters
    ----------
    duration : float
        Length of the run [s].
    fraction_modified : float
        Fraction of the run's time with the command modified, in [0, 1].
    max_deviation, rms_deviation : float
        ``max |u - u_nom|`` and its RMS, in the command's unit.
    episodes : int
        Activation episodes.
    episodes_per_manoeuvre : float
        ``episodes`` per sustained manoeuvre.
    jerk_rms, jerk_max : float
        RMS and largest magnitude of the added command jerk (command unit / s^2).
    closest_approach : dict of str to float
        Per limit, ``1 - min h / h(t0)``.
    """

    duration: float
    fraction_modified: float
    max_deviation: float
    rms_deviation: float
    episodes: int
    episodes_per_manoeuvre: float
    jerk_rms: float
    jerk_max: float
    closest_approach: dict = field(default_factory=dict)

    def as_dict(self, prefix: str = "") -> dict[str, float]:
        """Flat ``{prefix + name: value}`` (``closest_approach.<limit>`` for each limit).

        Parameters
        ----------
        prefix : str
            Prefixed to every name.

        Returns
        -------
        dict of str to float
        """
        out = {f"{prefix}{k}": float(getattr(self, k)) for k in
               ("fraction_modified", "max_deviation", "rms_deviation", "episodes", "episodes_per_manoeuvre",
                "jerk_rms", "jerk_max")}
        out.update({f"{prefix}closest_approach.{k}": float(v) for k, v in self.closest_approach.items()})
        return out


def _check(t, *arrays) -> tuple[np.ndarray, ...]:
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
        raise ConfigurationError("intervention statistics need at least two strictly increasing times")
    out = [t]
    for a in arrays:
        a = np.asarray(a, float)
        if a.shape != t.shape:
            raise ConfigurationError(f"intervention statistics: a signal has shape {a.shape}, times {t.shape}")
        out.append(a)
    return tuple(out)


def episodes(t, active, merge_gap: float = 0.5) -> list[tuple[float, float]]:
    """Maximal intervals ``(t_start, t_end)`` where ``active`` holds, gaps shorter than ``merge_gap`` joined.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], strictly increasing.
    active : array_like, shape (n,)
        Whether the filter modifies the command (truthy above 0.5).
    merge_gap : float
        Gaps shorter than this [s] are joined.
    """
    t, a = _check(t, np.asarray(active, float))
    on = a > 0.5
    out: list[tuple[float, float]] = []
    i, n = 0, t.size
    while i < n:
        if not on[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and on[j + 1]:
            j += 1
        if out and t[i] - out[-1][1] < merge_gap:
            out[-1] = (out[-1][0], float(t[j]))
        else:
            out.append((float(t[i]), float(t[j])))
        i = j + 1
    return out


def closest_approach(h, h0: float | None = None) -> float:
    """``1 - min h / h0`` of a margin signal ``h`` (``>= 0`` inside the limit); ``h0`` defaults to ``h[0]``.

    nan when the start is not inside (``h0 <= 0``): no margin was available to use up.

    Parameters
    ----------
    h : array_like, shape (n,)
        The margin over the run, in the limit's unit.
    h0 : float, optional
        The margin available at the start.

    Returns
    -------
    float
    """
    h = np.asarray(h, float)
    if h.size == 0:
        return math.nan
    h0 = float(h[0]) if h0 is None else float(h0)
    if not h0 > 0:
        return math.nan
    return float(1.0 - np.nanmin(h) / h0)


def intervention_stats(t, u_nom, u, *, h: Mapping[str, Sequence[float]] | None = None, tol: float = 1e-6,
                       merge_gap: float = 0.5, manoeuvres: int = 1) -> InterventionStats:
    """Intervention figures of one run (see the module docstring).

    Parameters
    ----------
    t : array_like, shape (n,)
        Times, s, strictly increasing.
    u_nom, u : array_like, shape (n,)
        Nominal (pilot / autopilot) and filtered command.
    h : mapping of str -> array_like, optional
        Barrier (margin) values per limit, ``>= 0`` inside.
    tol : float
        Deviation below which the command counts as unmodified (command unit).
    merge_gap : float
        Activation episodes closer than this (s) count as one.
    manoeuvres : int
        Sustained manoeuvres in the run (for ``episodes_per_manoeuvre``).
    """
    t, un, uf = _check(t, u_nom, u)
    if manoeuvres < 1:
        raise ConfigurationError(f"intervention statistics: manoeuvres must be >= 1, got {manoeuvres}")
    d = uf - un
    mod = np.abs(d) > tol
    dt = np.diff(t)
    T = float(t[-1] - t[0])
    # time-weighted: each sample holds until the next
    frac = float(np.sum(dt[mod[:-1]]) / T)
    rms = float(math.sqrt(np.sum(0.5 * (d[1:] ** 2 + d[:-1] ** 2) * dt) / T))
    eps = episodes(t, mod, merge_gap)
    if t.size >= 3:
        jerk = np.gradient(np.gradient(d, t), t)
        jrms, jmax = float(math.sqrt(np.mean(jerk ** 2))), float(np.max(np.abs(jerk)))
    else:
        jrms = jmax = 0.0
    ca = {k: closest_approach(v) for k, v in (h or {}).items()}
    return InterventionStats(duration=T, fraction_modified=frac, max_deviation=float(np.max(np.abs(d))),
                             rms_deviation=rms, episodes=len(eps), episodes_per_manoeuvre=len(eps) / manoeuvres,
                             jerk_rms=jrms, jerk_max=jmax, closest_approach=ca)
