"""Judging one run: criteria, metrics, filter statistics, health checks, and the run's status.

The status of a run (:data:`STATUSES`) means what it says:

``passed``
    every applicable criterion held within its limit, and every safety
    filter could do its job (or an applicable ``filter_health`` criterion
    with ``expect = "fail"`` says it was meant not to);
``passed_within_tolerance``
    as ``passed``, but at least one criterion held only through its
    tolerance (the raw violation and the time beyond the limit are in
    summary.csv: ``NAME.violation``, ``NAME.time_beyond``);
``failed``
    a criterion failed, or a signal left its plausible range (diverged);
``inconclusive``
    no criterion applied to the run, or a safety filter could not do its job
    (infeasible, fell back or parked beyond the ``[health]`` thresholds) and
    no ``filter_health`` criterion says so: nothing safe was shown;
``error``
    the run did not complete (a block raised, a NaN, a crash, a timeout) or
    a criterion could not be evaluated; the reason is in ``message``.  The
    criteria of an error run are reported but never judged.

A run whose FMU asked to terminate (``completed_early``) is judged on what it
recorded, and ``message`` says so.
"""

from __future__ import annotations

import math

from testbed.campaign.health import assess_filter, describe_divergence, divergence, health_margin
from testbed.campaign.summary import FILTER_STATS, FILTER_TIMINGS
from testbed.core.errors import ConfigurationError
from testbed.metrics.filter_stats import filter_stats
from testbed.metrics.intervention import pilot_acceptance

#: run statuses, best first
STATUSES = ("passed", "passed_within_tolerance", "failed", "inconclusive", "error")


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else (None if math.isnan(x) else x)


def _criterion(c, result, filters: dict, health, diverged: list) -> dict:
    """Evaluate one criterion config on a result: the entry of run.json (raises ConfigurationError)."""
    entry = {"name": c.name, "kind": c.kind, "signal": getattr(c, "signal", getattr(c, "filter", "")),
             "applied": True, "passed": None, "value": None, "margin": None, "violation": None,
             "time_beyond": None, "expect": c.expect}
    if c.kind == "plausible":
        d = [x for x in diverged if c.signal is None or x["signal"] == c.signal]
        end = float(result.time[-1]) if len(result.time) else 0.0
        entry.update(value=d[0]["time"] if d else None, margin=(end - d[0]["time"]) if d else None)
        entry["passed"] = bool(d) if c.expect == "fail" else not d
        if d:
            entry["reasons"] = [describe_divergence(d[0])]
        return entry
    if c.kind == "filter_health":
        st = filters.get(c.filter)
        if st is None or "error" in st:
            why = st["error"] if st else "it recorded no filter statistics"
            raise ConfigurationError(f"criterion {c.name!r}: the health of filter {c.filter!r} cannot be judged: {why}")
        ok, reasons = assess_filter(st, health, c.checks)
        value, margin = health_margin(st, health, c.checks)
        entry.update(value=_num(value), margin=_num(margin), reasons=reasons)
        entry["passed"] = (not ok) if c.expect == "fail" else ok
        if c.expect == "fail":
            entry["margin"] = _num(-margin)
        return entry
    crit = c.criterion()
    r = crit.evaluate(result)
    if c.expect == "fail":
        # the claim is that the check fails; a NaN outcome proves nothing
        entry.update(passed=(not r.passed) and not math.isnan(float(r.margin)), value=_num(r.value),
                     margin=_num(-r.margin))
        return entry
    entry.update(passed=bool(r.passed), value=_num(r.value), margin=_num(r.margin))
    violation, t_beyond = crit.beyond_limit(result)
    entry.update(violation=_num(violation), time_beyond=_num(t_beyond))
    entry["within_tolerance"] = bool(r.passed and violation is not None and violation > 0.0)
    return entry


def evaluate_run(model, result, params: dict, blocks: dict | None = None, *, judge: bool = True) -> dict:
    """Criteria, metrics, filter statistics and health checks of one run.

    Parameters
    ----------
    model : CampaignFile
        The run's validated spec.
    result : SimulationResult
        What the run recorded.
    params : dict
        The run's swept parameters (select the criteria and metrics that apply).
    blocks : dict, optional
        The run's blocks by name (filter bounds for the parked check, plausible ranges).
    judge : bool
        False for a run that ended in error: everything is computed for the
        record, nothing is judged (``passed`` stays None).

    Returns
    -------
    dict
        ``criteria`` (list of entries), ``metrics`` (name -> value),
        ``filters`` (name -> statistics), ``diverged`` (list), ``problems``
        (reasons the run is an error: a criterion that cannot be evaluated).
    """
    blocks = blocks or {}
    health = model.health
    problems: list[str] = []
    filters = {}
    for name, b in model.blocks.items():
        cols = b.filter_signals(name)
        if cols is None:
            continue
        bounds = None
        blk = blocks.get(name)
        if blk is not None and hasattr(blk, "command_bounds"):
            bounds = blk.command_bounds()
        try:
            cols = dict(cols)
            authority = cols.pop("authority", None)  # pilot-acceptance only (testbed.metrics.intervention)
            st = filter_stats(result, **cols, bounds=bounds).as_dict()
            filters[name] = {k: (_num(v) if isinstance(v, float) else v) for k, v in st.items()}
            filters[name] = {k: filters[name][k] for k in ("n_steps", "fallback_or_parked_steps") + FILTER_STATS
                             + FILTER_TIMINGS}
            # pilot-acceptance statistics (issue 14): a separate module, merged into the filter's record
            filters[name].update({k: _num(v) for k, v in pilot_acceptance(result, cols, authority).items()})
        except ConfigurationError as exc:
            filters[name] = {"error": str(exc)}
            problems.append(f"filter statistics of {name!r}: {exc}")
    diverged = []
    if health.divergence:
        ranges = {}
        for name, blk in blocks.items():
            for port, rng in blk.plausible_ranges().items():
                ranges[f"{name}.{port}"] = rng
        for name, b in model.blocks.items():
            for port, rng in b.plausible.items():
                ranges[f"{name}.{port}"] = (float(rng[0]), float(rng[1]))
        diverged = divergence(result, ranges)
    crit = []
    for c in model.criteria:
        applied = c.applies(params)
        if not applied:
            crit.append({"name": c.name, "kind": c.kind, "applied": False, "passed": None, "value": None,
                         "margin": None})
            continue
        try:
            entry = _criterion(c, result, filters, health, diverged)
        except ConfigurationError as exc:
            entry = {"name": c.name, "kind": c.kind, "applied": True, "passed": None, "value": None, "margin": None,
                     "error": str(exc)}
            problems.append(f"criterion {c.name!r} cannot be evaluated: {exc}")
        if not judge:
            entry["passed"] = None
            entry.pop("within_tolerance", None)
        crit.append(entry)
    metrics = {}
    for m in model.metrics:
        if not m.applies(params):
            continue
        try:
            metrics[m.name] = _num(m.measure_object().value(result))
        except ConfigurationError as exc:
            metrics[m.name] = None
            problems.append(f"metric {m.name!r} cannot be evaluated: {exc}")
    return {"criteria": crit, "metrics": metrics, "filters": filters, "diverged": diverged, "problems": problems}


def verdict(model, params: dict, ev: dict) -> tuple[str, str]:
    """The status of a completed run (see the module docstring) and the reason, from :func:`evaluate_run`.

    Parameters
    ----------
    model : CampaignFile
        The run's validated config.
    params : dict
        The run's swept values.
    ev : dict
        Output of :func:`evaluate_run`.
    """
    if ev["problems"]:
        return "error", "; ".join(ev["problems"])
    crit = [c for c in ev["criteria"] if c.get("applied")]
    reasons = []
    # a divergence fails the run, unless an applicable plausible criterion with expect = "fail" states it
    expected = [c for c in crit if c["kind"] == "plausible" and c.get("expect") == "fail"]
    d = [x for x in ev["diverged"]
         if not any(c["signal"] in (None, "", x["signal"]) for c in expected)]
    if d:
        more = f" (and {len(d) - 1} more signal(s))" if len(d) > 1 else ""
        return "failed", f"diverged: {describe_divergence(d[0])}{more}"
    failed = [c for c in crit if c["passed"] is False]
    # a filter that could not do its job, unless an applicable filter_health criterion covers it
    covered = {c["signal"] for c in crit if c["kind"] == "filter_health"}
    unhealthy = []
    for name, st in ev["filters"].items():
        if name in covered or "error" in st:
            continue
        ok, why = assess_filter(st, model.health)
        if not ok:
            unhealthy.append(f"filter {name!r} {'; '.join(why)}")
    if failed:
        reasons.append("failed: " + ", ".join(_describe_failure(c) for c in failed))
        if unhealthy:
            reasons.append("; ".join(unhealthy))
        return "failed", "; ".join(reasons)
    if unhealthy:
        return "inconclusive", "; ".join(unhealthy) + ("" if crit else "; no criterion applies to this run")
    if not crit:
        return "inconclusive", "no criterion applies to this run: nothing was checked"
    within = [c["name"] for c in crit if c.get("within_tolerance")]
    if within:
        return "passed_within_tolerance", "held only through the tolerance: " + ", ".join(
            f"{c['name']} (beyond the limit by {c['violation']:.4g} for {c['time_beyond']:.4g} s)"
            for c in crit if c.get("within_tolerance"))
    return "passed", ""


def _describe_failure(c: dict) -> str:
    if c["kind"] == "plausible":
        if c.get("expect") == "fail":
            return f"{c['name']} (expected to diverge, stayed within its plausible ranges)"
        return f"{c['name']} ({'; '.join(c.get('reasons', []))})"
    if c["kind"] == "filter_health":
        if c.get("expect") == "fail":
            return f"{c['name']} (the filter was expected to fail but did its job)"
        return f"{c['name']} ({'; '.join(c.get('reasons', []))})"
    m = c.get("margin")
    if c.get("expect") == "fail":
        return f"{c['name']} (expected to fail, held with margin {-(m or 0.0):.4g})" if m is not None \
            else f"{c['name']} (expected to fail; no value)"
    return f"{c['name']} (value {c['value']!r}, margin {m!r})" if m is not None else f"{c['name']} (no value)"
