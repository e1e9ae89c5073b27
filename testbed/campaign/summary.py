"""summary.csv: one row per run.

Columns, in order:

* ``run_id``, ``index``, ``status`` (``passed``, ``passed_within_tolerance``,
  ``failed``, ``inconclusive`` or ``error``; see :mod:`testbed.campaign.evaluate`);
* the swept parameters by path;
* per criterion ``NAME.passed``, ``NAME.value``, ``NAME.margin``, and
  ``NAME.violation`` / ``NAME.time_beyond`` (how far and how long the signal
  went beyond the limit itself, tolerance not counted; empty for criteria
  without a tolerance), all empty where the criterion does not apply;
* per metric ``NAME`` (and ``NAME.baseline``, ``NAME.ratio`` against the
  unfiltered twin of the same draw when ``[health] baseline`` is set);
* per safety-filter block ``BLOCK.STAT`` for the statistics of
  :data:`FILTER_STATS`, the pilot-acceptance statistics of
  :mod:`testbed.metrics.intervention` (time modified, episode durations,
  hand-back lag, per command component the largest deviation and jerk), its
  ``engine`` and its ``health`` (``ok``, or why it could not do its job);
* ``diverged`` (the first signal that left its plausible range), ``nonfinite``
  (the block that first produced a NaN or infinite value) and ``message``
  (why the run is not ``passed``).

summary.csv holds no wall-clock figure, so the same campaign run again writes
it byte for byte.  Those go to ``timings.csv``: per run :data:`RUN_TIMINGS`
and each filter's solve-time percentiles.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

#: safety-filter statistics reported per filter block
FILTER_STATS = ("fraction_active", "activation_episodes", "min_h", "max_deviation", "mean_deviation",
                "infeasible_steps", "solver_failure_steps", "fallback_steps", "parked_steps", "infeasible_fraction",
                "clipped_steps")
#: wall-clock statistics of each filter: in run.json and timings.csv, never in summary.csv (which is byte-identical
#: when a campaign runs again)
FILTER_TIMINGS = ("solve_time_p50", "solve_time_p99")
#: per-run wall-clock figures of timings.csv: the parent's view of the worker, then the run's own parts
#: (loop_s includes writing the time series, which is streamed as the run goes; evaluate_s is judging the run and
#: writing run.json)
RUN_TIMINGS = ("worker_wall_s", "wall_s", "build_s", "setup_s", "loop_s", "evaluate_s")
#: what ran each filter (``c``, ``python``, ``fmu (<file>, ...)``) and its health check, after the statistics
FILTER_INFO = ("engine", "health")
#: per-criterion columns
CRITERION_COLUMNS = ("passed", "value", "margin", "violation", "time_beyond")


def filter_blocks(model) -> list[str]:
    """The blocks of a campaign file that are safety filters (they report filter statistics).

    Parameters
    ----------
    model : CampaignFile
        The validated campaign file.

    Returns
    -------
    list of str
        Block names.
    """
    return [n for n, b in model.blocks.items() if b.filter_signals(n) is not None]


def summary_columns(campaign) -> list[str]:
    """The columns of summary.csv: run, status, swept values, criteria, metrics, filter statistics, messages.

    Parameters
    ----------
    campaign : Campaign
        The loaded campaign.

    Returns
    -------
    list of str
    """
    cols = ["run_id", "index", "status"] + campaign.swept
    for c in campaign.model.criteria:
        cols += [f"{c.name}.{k}" for k in CRITERION_COLUMNS]
    twin = bool(campaign.model.health.baseline)
    for m in campaign.model.metrics:
        cols += [m.name] + ([f"{m.name}.baseline", f"{m.name}.ratio"] if twin else [])
    for f in filter_blocks(campaign.model):
        cols += [f"{f}.{s}" for s in FILTER_STATS]
        cols += [f"{f}.{s}" for s in _acceptance_columns(campaign.model.blocks[f], f)]
        cols += [f"{f}.{s}" for s in FILTER_INFO]
    return cols + ["diverged", "nonfinite", "message"]


def _acceptance_columns(cfg, name: str) -> list[str]:
    """The pilot-acceptance statistics of a filter block (:func:`testbed.metrics.intervention.intervention_columns`)."""
    from testbed.metrics.intervention import intervention_columns

    u = (cfg.filter_signals(name) or {}).get("u")
    return intervention_columns([u] if isinstance(u, str) else list(u or []))


def timing_columns(campaign) -> list[str]:
    """The columns of timings.csv: the run's wall-clock parts and each filter's solve times.

    Parameters
    ----------
    campaign : Campaign
        The loaded campaign.

    Returns
    -------
    list of str
    """
    cols = ["run_id", "index", *RUN_TIMINGS]
    for f in filter_blocks(campaign.model):
        cols += [f"{f}.{s}" for s in FILTER_TIMINGS]
    return cols


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def twin_of(rec: dict, baseline: dict) -> tuple:
    """The key of a run's unfiltered twin: its swept parameters with the baseline values put in.

    Parameters
    ----------
    rec : dict
        A run's record (``run.json``).
    baseline : dict
        The swept values of the unfiltered twins (``[health] baseline``).
    """
    p = dict(rec.get("params", {}))
    p.update(baseline)
    return tuple(sorted((k, repr(v)) for k, v in p.items()))


def twin_index(records: list[dict], baseline: dict) -> dict[tuple, dict]:
    """Records that are baseline runs, by the key :func:`twin_of` gives their twins.

    Parameters
    ----------
    records : list of dict
        The runs' records.
    baseline : dict
        The swept values of the unfiltered twins (``[health] baseline``).
    """
    if not baseline:
        return {}
    out = {}
    for r in records:
        p = r.get("params", {})
        if all(k in p and p[k] == v for k, v in baseline.items()):
            out[tuple(sorted((k, repr(v)) for k, v in p.items()))] = r
    return out


def row_values(rec: dict, columns: list[str], twin: dict | None = None) -> list[str]:
    """One summary.csv row of a run, as text, in ``columns`` order (empty where the run has no value).

    Parameters
    ----------
    rec : dict
        The run's record (``run.json``).
    columns : list of str
        The columns (:func:`summary_columns`).
    twin : dict, optional
        The record of the run's unfiltered twin: its metrics fill the ``.baseline`` and ``.ratio`` columns.

    Returns
    -------
    list of str
    """
    flat = {"run_id": rec["run_id"], "index": rec["index"], "status": rec["status"], "message": rec.get("message", ""),
            "diverged": (rec.get("diverged") or [{}])[0].get("signal"), "nonfinite": rec.get("nonfinite")}
    flat.update(rec.get("params", {}))
    for c in rec.get("criteria", []):
        if c.get("applied", True):
            for k in CRITERION_COLUMNS:
                flat[f"{c['name']}.{k}"] = c.get(k)
    for name, v in rec.get("metrics", {}).items():
        flat[name] = v
        if twin is not None:
            b = twin.get("metrics", {}).get(name)
            flat[f"{name}.baseline"] = b
            # a ratio against a twin that diverged, or one that is 0, means nothing: left blank
            ok = v is not None and b not in (None, 0.0) and not twin.get("diverged")
            flat[f"{name}.ratio"] = (v / b) if ok else None
    for f, stats in rec.get("filters", {}).items():
        for s, v in stats.items():
            flat[f"{f}.{s}"] = v
    return [_fmt(flat.get(c)) for c in columns]


def summary_row(rec: dict, columns: list[str]) -> str:
    """:func:`row_values` as one CSV line (no line end).

    Parameters
    ----------
    rec : dict
        The run's record.
    columns : list of str
        The columns.

    Returns
    -------
    str
    """
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(row_values(rec, columns))
    return buf.getvalue()


def write_timings(path: Path, records: list[dict], columns: list[str], worker_wall: dict[str, float]) -> None:
    """timings.csv: the wall-clock figures of every run (``worker_wall`` by run id: the parent's view).

    Parameters
    ----------
    path : Path
        timings.csv.
    records : list of dict
        The runs' records.
    columns : list of str
        The columns (:func:`timing_columns`).
    worker_wall : dict of str to float
        Wall-clock time of each run seen by the parent [s], by run id.
    """
    tmp = Path(str(path) + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for rec in sorted(records, key=lambda r: r["index"]):
            flat = {"run_id": rec["run_id"], "index": rec["index"], **rec.get("timings", {}),
                    "worker_wall_s": worker_wall.get(rec["run_id"])}
            for f, st in rec.get("filters", {}).items():
                for s in FILTER_TIMINGS:
                    flat[f"{f}.{s}"] = st.get(s)
            w.writerow([_fmt(flat.get(c)) for c in columns])
    os.replace(tmp, path)


def write_summary(path: Path, records: list[dict], columns: list[str], baseline: dict | None = None) -> None:
    """Rewrite summary.csv from run records, sorted by run index (atomic); twins are matched here.

    Parameters
    ----------
    path : Path
        summary.csv.
    records : list of dict
        The runs' records.
    columns : list of str
        The columns (:func:`summary_columns`).
    baseline : dict, optional
        The swept values of the unfiltered twins.
    """
    twins = twin_index(records, baseline or {})
    tmp = Path(str(path) + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for rec in sorted(records, key=lambda r: r["index"]):
            twin = twins.get(twin_of(rec, baseline)) if baseline else None
            w.writerow(row_values(rec, columns, twin if twin is not rec else None))
    os.replace(tmp, path)
