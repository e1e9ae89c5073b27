"""Statistics of a safety filter's activity over one run.

Inputs are the per-step signals a filter records: the nominal command
``u*`` (``u_nom``), the filtered command ``u``, the status code
(:class:`~testbed.metrics.status.FilterStatus`), the barrier values ``h``
and the solve time.  Definitions (``n`` samples, one per communication point):

* *intervening* step: ``status != INACTIVE`` (the filter did something other
  than pass the command through: ``ACTIVE``, ``INFEASIBLE``,
  ``SOLVER_FAILURE`` or ``FALLBACK``); ``fraction_active`` is their number
  over ``n``;
* *activation episode*: a maximal run of consecutive intervening steps; the
  count is the number of inactive-to-intervening transitions, plus one if the
  first step intervenes;
* deviation ``d_k = ||u_k - u*_k||_2`` (the absolute value for a scalar
  command); ``max_deviation`` and ``mean_deviation`` (over all ``n`` steps)
  and ``mean_deviation_active`` (over intervening steps);
* ``min_h``: the smallest of all barrier values over all steps (``< 0`` means
  a constraint was violated at a sample);
* *parked* step: an intervening step on which a component of ``u`` sits at
  one of its finite bounds (within ``1e-6`` of the bound range) that the
  nominal command does not sit at: the filter pins the command at a bound
  or a box corner on its own.  A filter that does so on more than a set
  fraction of the run is *parked* (:mod:`testbed.campaign.health`), and its
  parked steps then count as fallback steps (``fallback_or_parked_steps``);
  a short saturation on the way to a safe state is the filter's job;
* ``fallback_steps``: steps with status ``FALLBACK`` or a fallback policy
  (clipped nominal, backup controller);
* ``infeasible_fraction``: the fraction of steps that are infeasible, solver
  failures or fallback steps: the steps on which the filter could not do
  its job;
* ``clipped_steps``: steps on which the final clip to the hard input bounds
  moved the solver's command by more than round-off (the ``clip`` output);
* solve-time percentiles ``p50``, ``p99`` (linear interpolation between order
  statistics, numpy's default) and the maximum, over steps with a finite
  solve time, in the recorded unit (s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.core.result import SimulationResult
from testbed.metrics.status import FilterStatus

__all__ = ["FilterStats", "compute_filter_stats", "filter_stats"]

_CODES = np.array([int(s) for s in FilterStatus])


@dataclass(frozen=True)
class FilterStats:
    """Summary of a filter's activity (see the module docstring for definitions).

    Attributes
    ----------
    n_steps : int
        Number of samples.
    active_steps : int
        Steps with ``status != INACTIVE``.
    fraction_active : float
        ``active_steps / n_steps``.
    activation_episodes : int
        Maximal runs of consecutive intervening steps.
    longest_episode_steps : int
        Length of the longest episode, in steps.
    longest_episode_s : float
        Its duration ``steps * h`` in s (nan without a time vector).
    infeasible_steps, solver_failure_steps : int
        Steps with status ``INFEASIBLE``, ``SOLVER_FAILURE``.
    fallback_steps : int
        Steps with status ``FALLBACK`` or a fallback policy.
    parked_steps : int
        Intervening steps with the command pinned at a bound the nominal does not ask for.
    fallback_or_parked_steps : int
        Steps that are fallback steps, parked steps or both.
    clipped_steps : int
        Steps whose command the final clip to the input bounds moved by more than round-off.
    infeasible_fraction : float
        Fraction of steps infeasible, solver failures or fallbacks.
    min_h : float
        Smallest barrier value (nan when no ``h`` was given).
    max_deviation, mean_deviation, mean_deviation_active : float
        Statistics of ``||u - u*||`` in the command unit (nan when not given).
    solve_time_p50, solve_time_p99, solve_time_max : float
        Solve-time statistics in the recorded unit (nan when not given).
    """

    n_steps: int
    active_steps: int
    fraction_active: float
    activation_episodes: int
    longest_episode_steps: int
    longest_episode_s: float
    infeasible_steps: int
    solver_failure_steps: int
    fallback_steps: int
    parked_steps: int
    fallback_or_parked_steps: int
    clipped_steps: int
    infeasible_fraction: float
    min_h: float
    max_deviation: float
    mean_deviation: float
    mean_deviation_active: float
    solve_time_p50: float
    solve_time_p99: float
    solve_time_max: float

    def as_dict(self) -> dict:
        """Every field by name (the filter-statistics columns of summary.csv)."""
        return asdict(self)


def _as_2d(name: str, x, n: int) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != n:
        raise ConfigurationError(f"filter stats: {name} must have {n} rows (one per step), got shape {a.shape}")
    return a


#: a clip that moved the command by more than this (relative to max(1, |bound|)) is counted
CLIP_ROUNDOFF = 64 * np.finfo(float).eps


def parked_mask(active: np.ndarray, u: np.ndarray, u_nom: np.ndarray, lo, hi) -> np.ndarray:
    """Steps on which an intervening filter pins a command component at a bound the nominal does not sit at.

    Parameters
    ----------
    active : ndarray of bool, shape (n,)
        Intervening steps.
    u, u_nom : ndarray, shape (n, m)
        Filtered and nominal commands.
    lo, hi : array_like, shape (m,)
        Bounds (infinite entries are ignored).
    """
    m = u.shape[1]
    lo = np.broadcast_to(np.asarray(lo, float), (m,))
    hi = np.broadcast_to(np.asarray(hi, float), (m,))
    span = np.where(np.isfinite(lo) & np.isfinite(hi), hi - lo, 1.0)
    tol = 1e-6 * np.where(span > 0, span, 1.0)
    mask = np.zeros(u.shape[0], bool)
    for j in range(m):
        if np.isfinite(lo[j]):
            mask |= (u[:, j] <= lo[j] + tol[j]) & (u_nom[:, j] > lo[j] + tol[j])
        if np.isfinite(hi[j]):
            mask |= (u[:, j] >= hi[j] - tol[j]) & (u_nom[:, j] < hi[j] - tol[j])
    return mask & active


def compute_filter_stats(status, u_nom=None, u=None, h=None, solve_time=None,
                         time=None, policy=None, bounds=None, clip=None) -> FilterStats:
    """Compute :class:`FilterStats` from arrays.

    Parameters
    ----------
    status : array-like, shape (n,)
        Status codes (:class:`FilterStatus` values; floats holding integers are accepted).
    u_nom, u : array-like, shape (n,) or (n, m), optional
        Nominal and filtered commands; both or neither.
    h : array-like, shape (n,) or (n, k), optional
        Barrier values (several constraints as columns).
    solve_time : array-like, shape (n,), optional
        Solve time per step (s); NaN entries (no solve) are ignored.
    time : array-like, shape (n,), optional
        Sample times in s, for the episode duration.
    policy : array-like, shape (n,), optional
        The infeasibility policy applied per step (0 none, 1 slack, 2 clipped
        nominal, 3 backup controller).  A step with policy 2 or 3 counts as a
        fallback step even when its status says ``INFEASIBLE``.
    bounds : (array_like, array_like), optional
        Lower and upper bounds of the command, shape (m,) each, for the
        parked-step count (needs ``u`` and ``u_nom``).
    clip : array_like, shape (n,), optional
        Per step, how far the final clip to the input bounds moved the command.

    Raises
    ------
    ConfigurationError
        On an unknown status code (naming the step and the value) or
        inconsistent shapes.
    """
    s = np.asarray(status, dtype=float).reshape(-1)
    n = s.size
    if n == 0:
        raise ConfigurationError("filter stats: the status sequence is empty")
    codes = np.rint(s)
    bad = np.flatnonzero(~np.isin(codes, _CODES) | (codes != s))
    if bad.size:
        k = int(bad[0])
        raise ConfigurationError(
            f"filter stats: status at step {k} is {float(s[k])!r}, not one of the FilterStatus codes "
            f"{[f'{c.name}={int(c)}' for c in FilterStatus]}"
        )
    codes = codes.astype(int)
    act = codes != FilterStatus.INACTIVE
    n_act = int(act.sum())
    starts = np.flatnonzero(act & ~np.concatenate(([False], act[:-1])))
    ends = np.flatnonzero(act & ~np.concatenate((act[1:], [False])))
    longest = int(np.max(ends - starts + 1)) if starts.size else 0
    step = math.nan
    if time is not None:
        t = np.asarray(time, dtype=float).reshape(-1)
        if t.size != n:
            raise ConfigurationError(f"filter stats: time has {t.size} samples, status has {n}")
        step = float(np.median(np.diff(t))) if n > 1 else math.nan

    max_d = mean_d = mean_d_act = math.nan
    parked = np.zeros(n, bool)
    if (u_nom is None) != (u is None):
        raise ConfigurationError("filter stats: give both u_nom and u, or neither")
    if u_nom is not None:
        a, b = _as_2d("u_nom", u_nom, n), _as_2d("u", u, n)
        if a.shape != b.shape:
            raise ConfigurationError(f"filter stats: u_nom has shape {a.shape} but u has {b.shape}")
        d = np.sqrt(np.sum((b - a) ** 2, axis=1))
        max_d, mean_d = float(np.max(d)), float(np.mean(d))
        mean_d_act = float(np.mean(d[act])) if n_act else 0.0
        if bounds is not None:
            parked = parked_mask(act, b, a, *bounds)
    clipped = 0
    if clip is not None:
        c = np.abs(np.asarray(clip, float).reshape(-1))
        if c.size != n:
            raise ConfigurationError(f"filter stats: clip has {c.size} samples, status has {n}")
        clipped = int(np.sum(c > CLIP_ROUNDOFF))
    min_h = math.nan
    if h is not None:
        min_h = float(np.min(_as_2d("h", h, n)))
    p50 = p99 = t_max = math.nan
    if solve_time is not None:
        st = _as_2d("solve_time", solve_time, n).reshape(-1)
        st = st[np.isfinite(st)]
        if st.size:
            p50, p99 = (float(v) for v in np.percentile(st, [50.0, 99.0]))
            t_max = float(np.max(st))
    pol = np.rint(np.asarray(policy, float).reshape(-1)) if policy is not None else np.zeros(n)
    fallback = (codes == FilterStatus.FALLBACK) | np.isin(pol, (2, 3))
    bad = fallback | (codes == FilterStatus.INFEASIBLE) | (codes == FilterStatus.SOLVER_FAILURE)
    return FilterStats(
        n_steps=n,
        active_steps=n_act,
        fraction_active=n_act / n,
        activation_episodes=int(starts.size),
        longest_episode_steps=longest,
        longest_episode_s=longest * step,
        infeasible_steps=int(np.sum(codes == FilterStatus.INFEASIBLE)),
        solver_failure_steps=int(np.sum(codes == FilterStatus.SOLVER_FAILURE)),
        fallback_steps=int(np.sum(fallback)),
        parked_steps=int(np.sum(parked)),
        fallback_or_parked_steps=int(np.sum(fallback | parked)),
        clipped_steps=clipped,
        infeasible_fraction=float(np.sum(bad)) / n,
        min_h=min_h,
        max_deviation=max_d,
        mean_deviation=mean_d,
        mean_deviation_active=mean_d_act,
        solve_time_p50=p50,
        solve_time_p99=p99,
        solve_time_max=t_max,
    )


def _cols(result: SimulationResult, spec: str | Sequence[str] | None, what: str, required: bool):
    if spec is None:
        return None
    names = [spec] if isinstance(spec, str) else list(spec)
    missing = [c for c in names if c not in result.columns]
    if missing:
        if not required:
            return None
        raise ConfigurationError(
            f"filter stats: {what} column {missing[0]!r} was not recorded; columns are {result.columns}"
        )
    return np.column_stack([result[c] for c in names])


def filter_stats(result: SimulationResult, prefix: str | None = None, *,
                 status: str | None = None, u_nom: str | Sequence[str] | None = None,
                 u: str | Sequence[str] | None = None, h: str | Sequence[str] | None = None,
                 solve_time: str | None = None, policy: str | None = None, clip: str | None = None,
                 bounds=None) -> FilterStats:
    """Compute :class:`FilterStats` from the recorded columns of a run.

    Column names are given explicitly, or derived from ``prefix`` (the filter
    block's name) as ``prefix.status``, ``prefix.u_nom``, ``prefix.u``,
    ``prefix.h`` and ``prefix.solve_time``.  A derived column that was not
    recorded is skipped (its statistics are NaN), except ``status``; an
    explicitly named column must exist.  Vector commands or several barriers
    are given as lists of columns.

    Note that recording an *input* port of the filter stores the signal under
    its source's name: if the filter does not output ``u_nom`` itself, pass the
    nominal controller's output column, ``u_nom="ctrl.u"``.

    Parameters
    ----------
    result : SimulationResult
        The run's recorded signals.
    prefix : str, optional
        The filter block's name.
    status, solve_time, policy, clip : str, optional
        Columns of the status code, the solve time [s], the policy code and the clip distance.
    u_nom, u, h : str or sequence of str, optional
        Columns of the nominal and filtered commands and of the barrier values.
    bounds : tuple of array_like, optional
        Command bounds ``(lo, hi)``, shape (m,) each, for the parked-at-a-bound statistics.

    Returns
    -------
    FilterStats
    """
    explicit = {"status": status, "u_nom": u_nom, "u": u, "h": h, "solve_time": solve_time, "policy": policy,
                "clip": clip}
    if prefix is None and status is None:
        raise ConfigurationError("filter stats: give the filter's block name (prefix) or the status column")
    spec: dict[str, tuple[object, bool]] = {}
    for key, val in explicit.items():
        if val is not None:
            spec[key] = (val, True)
        elif prefix is not None:
            spec[key] = (f"{prefix}.{key}", key == "status")
        else:
            spec[key] = (None, False)
    arrays = {k: _cols(result, v, k, req) for k, (v, req) in spec.items()}
    if (arrays["u_nom"] is None) != (arrays["u"] is None):
        arrays["u_nom"] = arrays["u"] = None  # a deviation needs both
        if explicit["u_nom"] is not None or explicit["u"] is not None:
            raise ConfigurationError("filter stats: the deviation needs both u_nom and u columns")
    pol = arrays["policy"][:, 0] if arrays["policy"] is not None else None
    clp = arrays["clip"][:, 0] if arrays["clip"] is not None else None
    return compute_filter_stats(arrays["status"][:, 0], arrays["u_nom"], arrays["u"], arrays["h"],
                                arrays["solve_time"], time=result.time, policy=pol, bounds=bounds, clip=clp)
