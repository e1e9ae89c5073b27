"""summary.csv: one row per run.

Columns, in order: ``run_id``, ``index``, ``status`` (passed, failed or
error), the swept parameters by path, for each criterion ``NAME.passed``,
``NAME.value`` and ``NAME.margin`` (empty where the criterion does not apply
to the run), for each safety filter block ``BLOCK.STAT`` for the statistics
of :data:`FILTER_STATS`, then ``wall_s`` and ``message``.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

#: safety-filter statistics reported per filter block
FILTER_STATS = ("fraction_active", "activation_episodes", "min_h", "max_deviation", "mean_deviation",
                "infeasible_steps", "solver_failure_steps", "fallback_steps", "solve_time_p50", "solve_time_p99")
#: what ran each filter (``c``, ``python``, ``fmu (<file>, ...)``), after the statistics in summary.csv
FILTER_INFO = ("engine",)


def filter_blocks(model) -> list[str]:
    return [n for n, b in model.blocks.items() if b.filter_signals(n) is not None]


def summary_columns(campaign) -> list[str]:
    cols = ["run_id", "index", "status"] + campaign.swept
    for c in campaign.model.criteria:
        cols += [f"{c.name}.passed", f"{c.name}.value", f"{c.name}.margin"]
    for f in filter_blocks(campaign.model):
        cols += [f"{f}.{s}" for s in FILTER_STATS + FILTER_INFO]
    return cols + ["wall_s", "message"]


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def row_values(rec: dict, columns: list[str]) -> list[str]:
    flat = {"run_id": rec["run_id"], "index": rec["index"], "status": rec["status"],
            "wall_s": round(rec.get("timings", {}).get("wall_s", 0.0), 4), "message": rec.get("message", "")}
    flat.update(rec.get("params", {}))
    for c in rec.get("criteria", []):
        if c.get("applied", True):
            flat[f"{c['name']}.passed"] = c["passed"]
            flat[f"{c['name']}.value"] = c["value"]
            flat[f"{c['name']}.margin"] = c["margin"]
    for f, stats in rec.get("filters", {}).items():
        for s, v in stats.items():
            flat[f"{f}.{s}"] = v
    return [_fmt(flat.get(c)) for c in columns]


def summary_row(rec: dict, columns: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(row_values(rec, columns))
    return buf.getvalue()


def write_summary(path: Path, records: list[dict], columns: list[str]) -> None:
    """Rewrite summary.csv from run records, sorted by run index (atomic)."""
    tmp = Path(str(path) + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for rec in sorted(records, key=lambda r: r["index"]):
            w.writerow(row_values(rec, columns))
    os.replace(tmp, path)
