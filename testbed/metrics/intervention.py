"""How much, how often and how hard a safety filter intervened: per run, and over a Monte Carlo campaign.

A filter that keeps the limits by taking the aircraft away from the pilot is not a good filter, and its
verdict alone does not say so.  Two views of the same recorded run, built on the same primitives
(:func:`episodes`, the held time of each sample, the derivative of the deviation ``d = u - u_nom``):

:func:`intervention_stats` (envelope protection, issue 13), from one nominal and one filtered command, the
modification being ``|u - u_nom| > tol``:

* ``fraction_modified``: the fraction of the run's time with the command modified;
* ``max_deviation``, ``rms_deviation``: ``max |u - u_nom|`` and its RMS over the run (command unit);
* ``episodes``: activation episodes (:func:`episodes`, gaps shorter than ``merge_gap`` s joined);
  ``episodes_per_manoeuvre`` divides by the number of sustained manoeuvres the caller says the run holds (one
  held pull is one manoeuvre: a filter that activates once per manoeuvre is smooth, one that activates ten
  times is chattering);
* ``jerk_rms``, ``jerk_max``: RMS and largest magnitude of the filter's added command jerk, the
  ``jerk_order``-th time derivative of ``d`` (default 2: for a rate command the third derivative of an angle;
  1 for a load-factor command), by backward differences (command unit / s^order);
* ``closest_approach``: per limit, ``1 - min_t h(t) / h(t0)``, the closest approach to the limit as a
  fraction of the margin available at the start (0: never moved towards it, 1: reached it, above 1:
  beyond it), from the barrier values ``h`` the filter logs (``h >= 0`` inside) (:func:`closest_approach`).

:func:`acceptance_stats` (run-time assurance, issue 14; what summary.csv and the report's "Pilot acceptance"
section show for every filter block), from the filter's status code (``!= 0``: the filter modified the command,
:class:`~testbed.metrics.status.FilterStatus`) and a command of ``m`` components:

* ``time_modified_s``: time the command was modified, each sample held until the next (the last one for the
  step before it);
* ``episode_max_s``, ``episode_mean_s``: durations of the episodes (:func:`episodes` of the status, not
  merged), from the first modified sample to the first unmodified one (the hand-back), an episode still open at
  the end counted to the end of the run;
* ``handback_lag_max_s``: with a *demand* signal (the filter's own measure of whether it still needs to act,
  e.g. the RTA filter's blending weight ``lam < 1``), the longest time from the sample at which an episode stops
  demanding (for good) to its hand-back: how long the pilot waits for his aircraft once the threat is over (NaN
  without a demand signal or without episodes);
* ``max_dev.<u_j>``: ``max_k |u_j - u*_j|``, the largest deviation from the pilot's command (command unit);
* ``jerk_max.<u_j>``: the largest first derivative of the deviation, ``max_k |d_j(t_k) - d_j(t_{k-1})| / h``:
  the fastest change the filter adds to the pilot's command (for a load-factor command the g-onset rate, g/s;
  the same derivative as ``intervention_stats(..., jerk_order=1)``).

Over the runs of a campaign (:func:`activation_rate`): the fraction of runs in which the filter acted at least
once, with its Wilson score interval (:meth:`scipy.stats.binomtest` ``.proportion_ci(method="wilson")``).  Over
normal-operations runs (pilot inputs that never threaten the constraint) it is the *nuisance rate*.

All per-run figures are plain functions of arrays (NumPy), so that they run on any recorded run, the unfiltered
twin included.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["INTERVENTION_STATS", "ActivationRate", "InterventionStats", "acceptance_stats", "activation_rate",
           "closest_approach", "component_names", "deviation_derivative", "episodes", "intervention_columns",
           "intervention_stats", "pilot_acceptance"]

#: statistics of every filter, whatever its command (then per command component: max_dev.<u>, jerk_max.<u>)
INTERVENTION_STATS = ("time_modified_s", "episode_max_s", "episode_mean_s", "handback_lag_max_s")


# -- primitives ---------------------------------------------------------------------------------------------------
def _times(t) -> np.ndarray:
    t = np.asarray(t, float).reshape(-1)
    if t.size < 1 or np.any(np.diff(t) <= 0):
        raise ConfigurationError("intervention statistics need strictly increasing sample times")
    return t


def _held(t: np.ndarray) -> np.ndarray:
    """How long each sample holds: until the next one, the last one for the step before it [s]."""
    h = np.diff(t)
    return np.append(h, h[-1] if h.size else 0.0)


def _runs(on: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last index of each maximal run of True."""
    before = np.concatenate(([False], on[:-1]))
    after = np.concatenate((on[1:], [False]))
    return np.flatnonzero(on & ~before), np.flatnonzero(on & ~after)


def _episode_bounds(t: np.ndarray, on: np.ndarray, merge_gap: float) -> list[tuple[int, int, float, float]]:
    """``(k_first, k_last, t_start, t_handback)`` per episode; the hand-back is the first unmodified sample's time
    (the end of the run for an episode still open); episodes whose gap is shorter than ``merge_gap`` are joined."""
    hk = _held(t)
    out: list[tuple[int, int, float, float]] = []
    for k0, k1 in zip(*_runs(on)):
        te = float(t[k1] + hk[k1])
        if out and t[k0] - out[-1][3] < merge_gap:
            out[-1] = (out[-1][0], int(k1), out[-1][2], te)
        else:
            out.append((int(k0), int(k1), float(t[k0]), te))
    return out


def episodes(t, active, merge_gap: float = 0.5) -> list[tuple[float, float]]:
    """Activation episodes ``(t_start, t_handback)``: the maximal intervals where ``active`` holds.

    Each sample holds until the next one (the last one for the step before it); episodes separated by a gap
    shorter than ``merge_gap`` are joined into one.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], strictly increasing.
    active : array_like, shape (n,)
        Activity flag per sample (true where the value exceeds 0.5).
    merge_gap : float
        Gaps between episodes shorter than this are joined [s].

    Returns
    -------
    list of tuple of float
        ``(t_start, t_handback)`` per episode [s]; the hand-back is the time of the first inactive sample (the
        end of the run for an episode still open).

    Raises
    ------
    ConfigurationError
        When the times are not strictly increasing or ``active`` has another length.
    """
    t = _times(t)
    a = np.asarray(active, float).reshape(-1)
    if a.size != t.size:
        raise ConfigurationError(f"intervention statistics: 'active' has {a.size} samples, times {t.size}")
    return [(ts, te) for _, _, ts, te in _episode_bounds(t, a > 0.5, merge_gap)]


def deviation_derivative(t, d, order: int = 1) -> np.ndarray:
    """The ``order``-th time derivative of a deviation ``d`` by backward differences.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], strictly increasing.
    d : array_like, shape (n,) or (n, m)
        Deviation of the command from the nominal one (command unit), one row per sample.
    order : int
        Order of the derivative, >= 1.

    Returns
    -------
    numpy.ndarray, shape (n - order,) or (n - order, m)
        The derivative (command unit / s^order); empty when the run has fewer than ``order + 1`` samples.

    Raises
    ------
    ConfigurationError
        When the times are not strictly increasing or ``order < 1``.
    """
    t = _times(t)
    if order < 1:
        raise ConfigurationError(f"intervention statistics: derivative order must be >= 1, got {order}")
    d = np.asarray(d, float)
    tt = t
    for _ in range(order):
        if d.shape[0] < 2:
            return d[:0]
        h = np.diff(tt)
        d = np.diff(d, axis=0) / (h[:, None] if d.ndim == 2 else h)
        tt = tt[1:]
    return d


def closest_approach(h, h0: float | None = None) -> float:
    """The closest approach ``1 - min h / h0`` of a margin signal to its limit.

    Parameters
    ----------
    h : array_like, shape (n,)
        Margin (barrier) values, ``>= 0`` inside the limit, in any unit; NaN samples are ignored.
    h0 : float, optional
        The margin available at the start, in the unit of ``h``; defaults to ``h[0]``.

    Returns
    -------
    float
        0 when the margin never shrank, 1 when it reached the limit, above 1 beyond it; NaN when ``h`` is empty
        or the start is not inside (``h0 <= 0``: no margin was available to use up).
    """
    h = np.asarray(h, float)
    if h.size == 0:
        return math.nan
    h0 = float(h[0]) if h0 is None else float(h0)
    if not h0 > 0:
        return math.nan
    return float(1.0 - np.nanmin(h) / h0)


# -- one command, modification by its size (envelope protection) --------------------------------------------------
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


def intervention_stats(t, u_nom, u, *, h: Mapping[str, Sequence[float]] | None = None, tol: float = 1e-6,
                       merge_gap: float = 0.5, manoeuvres: int = 1, jerk_order: int = 2) -> InterventionStats:
    """Intervention figures of one run with one command (see the module docstring).

    Parameters
    ----------
    t : array_like, shape (n,)
        Times, s, strictly increasing, n >= 2.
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
    jerk_order : int
        Derivative of the deviation reported as jerk (2 for a rate command, 1 for an acceleration command).
    """
    t = _times(t)
    un, uf = np.asarray(u_nom, float).reshape(-1), np.asarray(u, float).reshape(-1)
    if t.size < 2 or un.shape != t.shape or uf.shape != t.shape:
        raise ConfigurationError(f"intervention statistics need >= 2 samples of times {t.shape}, nominal {un.shape} "
                                 f"and filtered command {uf.shape} alike")
    if manoeuvres < 1:
        raise ConfigurationError(f"intervention statistics: manoeuvres must be >= 1, got {manoeuvres}")
    d = uf - un
    mod = np.abs(d) > tol
    hk = _held(t)
    T = float(np.sum(hk))
    rms = float(math.sqrt(np.sum(hk * d ** 2) / T))
    eps = _episode_bounds(t, mod, merge_gap)
    jerk = deviation_derivative(t, d, jerk_order)
    jrms, jmax = (float(math.sqrt(np.mean(jerk ** 2))), float(np.max(np.abs(jerk)))) if jerk.size else (0.0, 0.0)
    ca = {k: closest_approach(v) for k, v in (h or {}).items()}
    return InterventionStats(duration=T, fraction_modified=float(np.sum(hk[mod])) / T,
                             max_deviation=float(np.max(np.abs(d))), rms_deviation=rms, episodes=len(eps),
                             episodes_per_manoeuvre=len(eps) / manoeuvres, jerk_rms=jrms, jerk_max=jmax,
                             closest_approach=ca)


# -- a filter block's status and its command components (run-time assurance) -------------------------------------
def component_names(u_columns: Sequence[str]) -> list[str]:
    """Names of the command components: the port of each ``block.port`` column.

    Parameters
    ----------
    u_columns : sequence of str
        Recorded command columns, ``block.port`` (a name without a dot is kept whole).

    Returns
    -------
    list of str
        One name per column.
    """
    return [c.split(".", 1)[1] if "." in c else c for c in u_columns]


def intervention_columns(u_columns: Sequence[str]) -> list[str]:
    """The statistic names of a filter with these command columns (summary.csv: ``<filter>.<name>``).

    Parameters
    ----------
    u_columns : sequence of str
        Recorded command columns of the filter, ``block.port``.

    Returns
    -------
    list of str
        :data:`INTERVENTION_STATS`, then ``max_dev.<u>`` and ``jerk_max.<u>`` per command component.
    """
    comps = component_names(u_columns)
    return list(INTERVENTION_STATS) + [f"max_dev.{c}" for c in comps] + [f"jerk_max.{c}" for c in comps]


def acceptance_stats(time, status, u, u_nom, demand=None, names: Sequence[str] | None = None) -> dict:
    """The per-run pilot-acceptance statistics of the module docstring.

    Parameters
    ----------
    time : array_like, shape (n,)
        Sample times [s], increasing.
    status : array_like, shape (n,)
        Filter status codes (0: the command passed through).
    u, u_nom : array_like, shape (n,) or (n, m)
        Applied and nominal commands.
    demand : array_like, shape (n,), optional
        Truthy where the filter still demands to act.
    names : sequence of str, optional
        Names of the ``m`` components (default ``u1 .. um``).

    Returns
    -------
    dict
        Statistic name -> value (floats; NaN where undefined).
    """
    t = _times(time)
    s = np.asarray(status, float).reshape(-1)
    n = t.size
    if s.size != n:
        raise ConfigurationError(f"intervention stats: time has {n} samples, status {s.size}")
    a, b = np.asarray(u, float), np.asarray(u_nom, float)
    a = a[:, None] if a.ndim == 1 else a
    b = b[:, None] if b.ndim == 1 else b
    if a.shape != b.shape or a.shape[0] != n:
        raise ConfigurationError(f"intervention stats: u {a.shape} and u_nom {b.shape} must be ({n}, m)")
    m = a.shape[1]
    names = list(names) if names is not None else [f"u{j + 1}" for j in range(m)]
    if len(names) != m:
        raise ConfigurationError(f"intervention stats: {len(names)} names for {m} command components")
    act = s != 0.0
    out: dict = {"time_modified_s": float(np.sum(_held(t)[act]))}
    eps = _episode_bounds(t, act, 0.0)
    dur = np.array([te - ts for _, _, ts, te in eps])
    out["episode_max_s"] = float(np.max(dur)) if dur.size else 0.0
    out["episode_mean_s"] = float(np.mean(dur)) if dur.size else 0.0
    lag = math.nan
    if demand is not None and eps:
        dm = np.asarray(demand, bool).reshape(-1)
        if dm.size != n:
            raise ConfigurationError(f"intervention stats: demand has {dm.size} samples, status {n}")
        lags = []
        for k0, k1, _, te in eps:
            idx = np.flatnonzero(dm[k0:k1 + 1])
            # the first sample at which the filter no longer demands (for good, within the episode)
            k = k0 + (idx[-1] + 1 if idx.size else 0)
            lags.append(te - t[k] if k <= k1 else 0.0)
        lag = float(max(lags))
    out["handback_lag_max_s"] = lag
    d = a - b
    rate = np.abs(deviation_derivative(t, d, 1))
    for j, c in enumerate(names):
        out[f"max_dev.{c}"] = float(np.max(np.abs(d[:, j])))
    for j, c in enumerate(names):
        out[f"jerk_max.{c}"] = float(np.max(rate[:, j])) if rate.size else 0.0
    return out


def pilot_acceptance(result, cols: dict, authority: str | None = None) -> dict:
    """:func:`acceptance_stats` of a recorded run from a filter's signal names (its ``filter_signals``).

    Parameters
    ----------
    result : simulation result
        The recorded run: ``result.columns``, ``result.time`` [s] and ``result[column]`` arrays of n samples.
    cols : dict
        ``status``: the status column; ``u`` and ``u_nom``: the filtered and nominal command columns (a name or
        a list of names, of equal length).
    authority : str, optional
        Column of the pilot's authority in [0, 1]; the filter still demands to act where it is below 1.

    Returns
    -------
    dict
        Statistic name (:func:`intervention_columns` of ``cols["u"]``) -> value; all NaN when a needed column was
        not recorded.
    """
    u = cols.get("u")
    u = [u] if isinstance(u, str) else list(u or [])
    un = cols.get("u_nom")
    un = [un] if isinstance(un, str) else list(un or [])
    names = intervention_columns(u)
    have = set(result.columns)
    st = cols.get("status")
    if not u or len(un) != len(u) or st not in have or any(c not in have for c in u + un):
        return {k: math.nan for k in names}
    dem = None
    if authority is not None and authority in have:
        dem = np.asarray(result[authority], float) < 1.0
    return acceptance_stats(result.time, result[st], np.column_stack([result[c] for c in u]),
                            np.column_stack([result[c] for c in un]), dem, component_names(u))


# -- over the runs of a campaign ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ActivationRate:
    """Runs in which a filter acted, over the runs judged (the nuisance rate over normal operations).

    Attributes
    ----------
    filter : str
    runs : int
        Runs with the filter's statistics.
    activated : int
        Runs with at least one activation episode.
    rate : float
        ``activated / runs``.
    low, high : float
        Wilson score interval of the rate at ``confidence``.
    confidence : float
    """

    filter: str
    runs: int
    activated: int
    rate: float
    low: float
    high: float
    confidence: float = 0.95


def activation_rate(records: Sequence[dict], filter: str, confidence: float = 0.95) -> ActivationRate | None:
    """The activation rate of ``filter`` over the run records of a campaign, with its Wilson score interval.

    Parameters
    ----------
    records : sequence of dict
        Run records (run.json dicts); a run counts when ``record["filters"][filter]["activation_episodes"]``
        is present, and as activated when it is above 0.
    filter : str
        Name of the filter block.
    confidence : float
        Confidence level of the interval, in (0, 1).

    Returns
    -------
    ActivationRate or None
        None when no run has the filter's statistics.
    """
    from scipy.stats import binomtest

    eps = [r.get("filters", {}).get(filter, {}).get("activation_episodes") for r in records]
    eps = [e for e in eps if e is not None]
    if not eps:
        return None
    k = int(sum(1 for e in eps if e > 0))
    ci = binomtest(k, len(eps)).proportion_ci(confidence_level=confidence, method="wilson")
    return ActivationRate(filter, len(eps), k, k / len(eps), float(ci.low), float(ci.high), confidence)
