"""Health checks run on every campaign run, and their ``[health]`` configuration.

A run's criteria say whether its claims held; the health checks say whether
the run could test them at all.  Each check is a column of summary.csv:

* **filter feasibility** (``<filter>.infeasible_fraction``): the fraction of
  steps on which a safety filter was infeasible, failed to solve or fell
  back (clipped nominal, backup law).  Above ``max_infeasible_fraction``
  (default 0) the filter could not do its job;
* **parked filter** (``<filter>.parked_steps``): steps on which the filter
  pins its command at a bound (or a corner of its reference box) that the
  nominal command does not ask for.  On more than ``max_parked_fraction`` of
  the run the filter is parked and its parked steps count as fallback steps:
  a filter that keeps the state safe by doing nothing useful is not a
  success (a short saturation on the way to a safe state is its job);
* **divergence** (``diverged``): every recorded signal against its plausible
  range (the ranges blocks declare: FMU ``min``/``max``, JSBSim's generic
  ranges and the aircraft data's ``[plausible]`` table, and a block table's
  ``plausible`` key).  A signal that leaves it fails the run, whatever the
  criteria say: a blow-up must never pass a criterion with a wide limit;
* **non-finite values** (``nonfinite``): a NaN or infinite signal ends the
  run as ``error``, blamed on the block that first produced it (in
  evaluation order).

An unhealthy filter makes the run ``inconclusive`` unless a
``kind = "filter_health"`` criterion applies to that filter in the run: with
``expect = "fail"`` the failure is the stated outcome (the run is judged on
its other criteria), with ``expect = "pass"`` it fails the run.

``baseline`` names the swept values that make a run the unfiltered twin of
the others (``{"protection.bypass" = true}``): every ``[[metrics]]`` entry
then also reports the twin's value and the ratio, the performance figure
beside the safety figure.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field

from testbed.campaign.strict import StrictConfig


class HealthSection(StrictConfig):
    """Health checks run on every run (each a column of summary.csv) and their thresholds."""

    max_infeasible_fraction: float = Field(
        0.0, ge=0.0, le=1.0,
        description="Largest fraction of steps on which a safety filter may be infeasible, fail to solve or fall "
                    "back (clipped nominal, backup law) and still count as having done its job; above it the run "
                    "is 'inconclusive' unless a filter_health criterion applies.")
    max_parked_fraction: float = Field(
        0.1, ge=0.0, le=1.0,
        description="Largest fraction of steps on which a safety filter may pin its command at a bound (or its "
                    "reference at a box corner) that the nominal command does not ask for; above it the filter is "
                    "parked.")
    divergence: bool = Field(True, description="Check every recorded signal against its plausible range (declared "
                                               "by the blocks and by their 'plausible' keys); a signal outside fails "
                                               "the run as diverged.")
    baseline: dict[str, Any] = Field(
        default_factory=dict,
        description="Swept values that make a run the unfiltered twin of the others, e.g. {'protection.bypass' = "
                    "true}: each metric then also reports NAME.baseline (the twin's value, same draw) and "
                    "NAME.ratio.")


def assess_filter(stats: dict, health: HealthSection, checks=("feasibility", "parked")) -> tuple[bool, list[str]]:
    """Whether a filter could do its job in a run, and why not.

    Parameters
    ----------
    stats : dict
        The filter's statistics (:class:`testbed.metrics.filter_stats.FilterStats` as a dict).
    health : HealthSection
        The thresholds.
    checks : sequence of {"feasibility", "parked"}
        The checks to apply.

    Returns
    -------
    (ok, reasons) : (bool, list of str)
    """
    n = int(stats.get("n_steps") or 0)
    reasons = []
    if n == 0:
        return True, reasons
    frac = float(stats.get("infeasible_fraction") or 0.0)
    if "feasibility" in checks and frac > health.max_infeasible_fraction:
        reasons.append(
            f"could not do its job on {frac:.1%} of the steps ({stats.get('infeasible_steps', 0)} infeasible, "
            f"{stats.get('solver_failure_steps', 0)} solver failures, {stats.get('fallback_steps', 0)} fallbacks "
            f"of {n}; max_infeasible_fraction = {health.max_infeasible_fraction:g})")
    parked = int(stats.get("parked_steps") or 0)
    if "parked" in checks and parked / n > health.max_parked_fraction:
        reasons.append(f"parked its command at a bound on {parked / n:.1%} of the steps ({parked} of {n}; "
                       f"max_parked_fraction = {health.max_parked_fraction:g})")
    return not reasons, reasons


def health_margin(stats: dict, health: HealthSection, checks=("feasibility", "parked")) -> tuple[float, float]:
    """``(value, margin)`` of a filter_health criterion: the infeasible fraction and the room to the thresholds.

    Parameters
    ----------
    stats : dict
        The filter's statistics of the run (``n_steps``, ``infeasible_fraction``, ``parked_steps``).
    health : HealthSection
        The campaign's thresholds.
    checks : sequence of str
        ``feasibility`` and/or ``parked``.
    """
    n = int(stats.get("n_steps") or 0)
    frac = float(stats.get("infeasible_fraction") or 0.0)
    margins = []
    if "feasibility" in checks:
        margins.append(health.max_infeasible_fraction - frac)
    if "parked" in checks and n:
        margins.append(health.max_parked_fraction - int(stats.get("parked_steps") or 0) / n)
    return frac, (min(margins) if margins else math.inf)


def divergence(result, ranges: dict[str, tuple[float, float]]) -> list[dict]:
    """Recorded signals that leave their plausible range, earliest first.

    Parameters
    ----------
    result : SimulationResult
    ranges : dict
        Column ``"block.port"`` -> ``(lo, hi)``.

    Returns
    -------
    list of dict
        ``{"signal", "lo", "hi", "time", "value"}`` at the first sample outside, per signal.
    """
    out = []
    t = np.asarray(result.time, float)
    for col, (lo, hi) in ranges.items():
        if col not in result.columns:
            continue
        x = np.asarray(result[col], float)
        bad = np.flatnonzero((x < lo) | (x > hi))
        if bad.size:
            k = int(bad[0])
            out.append({"signal": col, "lo": float(lo), "hi": float(hi), "time": float(t[k]), "value": float(x[k])})
    return sorted(out, key=lambda d: (d["time"], d["signal"]))


def describe_divergence(d: dict) -> str:
    """A divergence in words: the signal, its value and time, and the plausible range it left.

    Parameters
    ----------
    d : dict
        ``signal``, ``value``, ``time`` [s], ``lo`` and ``hi``.

    Returns
    -------
    str
    """
    return (f"{d['signal']} = {d['value']:.6g} at t = {d['time']:g} s, outside its plausible range "
            f"[{d['lo']:g}, {d['hi']:g}]")
