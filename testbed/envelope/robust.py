"""How often the limits held over a Monte Carlo campaign, with its confidence interval and the worst draws.

``python -m testbed.envelope.robust RESULTS [--criteria alpha_max,nz_max,...] [--worst 10]`` reads a
campaign's ``summary.csv`` (``campaigns/f16_envelope_robust.toml``) and prints:

* ``held``: the runs whose limit criteria all held within their tolerances (status ``passed`` or
  ``passed_within_tolerance``, or ``inconclusive`` with every limit criterion held: a filter that was
  infeasible on a few steps but kept the limits is counted as holding them, and counted separately);
* the rate ``held / n`` over the runs that completed (``error`` runs are excluded and listed) and its 95 %
  Wilson score interval, ``scipy.stats.binomtest(held, n).proportion_ci(method="wilson")``;
* the runs with the smallest normalized margin ``margin / tolerance`` over the criteria (a negative value:
  beyond the limit by more than the tolerance), each with its swept and drawn values.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from testbed.core.errors import ConfigurationError

#: the limit criteria of campaigns/f16_envelope_robust.toml and their tolerances
DEFAULT_CRITERIA = {"alpha_max": 0.5, "alpha_min": 0.5, "nz_max": 0.3, "nz_min": 0.3}


@dataclass
class RobustnessSummary:
    """How often the limits held over a campaign's runs (see the module docstring).

    Attributes
    ----------
    n : int
        The runs that completed (``error`` runs excluded).
    held : int
        The completed runs whose limit criteria all held within their tolerances.
    rate : float
        ``held / n`` [fraction of runs].
    ci_low, ci_high : float
        The Wilson score interval of ``rate`` [fraction of runs].
    inconclusive_held : int
        The runs among ``held`` whose status is ``inconclusive``.
    errors : list of str
        The indices of the runs that ended in error.
    worst : list of dict
        The runs with the smallest normalized margin, smallest first: ``index``, ``status``, ``criterion``,
        ``value`` [the criterion's unit], ``normalized`` (margin / tolerance) and ``draw`` (swept name -> value).
    """
    n: int
    held: int
    rate: float
    ci_low: float
    ci_high: float
    inconclusive_held: int
    errors: list = field(default_factory=list)
    worst: list = field(default_factory=list)

    def lines(self) -> list[str]:
        """The summary as text, one line per item.

        Returns
        -------
        list of str
            The rate with its interval (in %), the inconclusive and error counts, and the worst runs.
        """
        out = [f"limits held within their tolerances in {self.held} of {self.n} runs: {100 * self.rate:.2f} % "
               f"(95 % Wilson interval {100 * self.ci_low:.2f} - {100 * self.ci_high:.2f} %)"]
        if self.inconclusive_held:
            out.append(f"  of which {self.inconclusive_held} inconclusive (the filter was infeasible on some steps, "
                       "the limits held)")
        if self.errors:
            out.append(f"  {len(self.errors)} runs ended in error and are not counted: " +
                       ", ".join(self.errors[:10]))
        out.append("worst runs (normalized margin = margin / tolerance; below 0: beyond the tolerance):")
        for w in self.worst:
            out.append(f"  run {w['index']} {w['status']}: {w['criterion']} {w['value']:.3f} "
                       f"(normalized margin {w['normalized']:.2f}); draw: " +
                       ", ".join(f"{k} = {v}" for k, v in w["draw"].items()))
        return out


def summarize(results: str | Path, criteria: dict[str, float] | None = None, worst: int = 10,
              confidence: float = 0.95) -> RobustnessSummary:
    """Read ``results/summary.csv`` and compute the summary (see the module docstring).

    Parameters
    ----------
    results : str or pathlib.Path
        A campaign's results folder.
    criteria : dict of str to float, optional
        The limit criteria and their tolerances [each criterion's unit], the normalizers of the margins (a
        tolerance of 0 leaves the margin as it is); default :data:`DEFAULT_CRITERIA`.
    worst : int, optional
        How many of the worst runs are listed.
    confidence : float, optional
        The confidence level of the interval, in (0, 1).

    Returns
    -------
    RobustnessSummary
        The summary.

    Raises
    ------
    ConfigurationError
        When ``summary.csv`` is missing or empty, lacks a criterion, or every run ended in error.
    """
    from scipy.stats import binomtest

    crit = dict(criteria or DEFAULT_CRITERIA)
    path = Path(results) / "summary.csv"
    if not path.is_file():
        raise ConfigurationError(f"no summary.csv in {results}")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ConfigurationError(f"{path} is empty")
    missing = [c for c in crit if f"{c}.passed" not in rows[0]]
    if missing:
        raise ConfigurationError(f"{path}: no criteria {missing}; the campaign's criteria are "
                                 f"{sorted(k[:-7] for k in rows[0] if k.endswith('.passed'))}")
    meta = {"run_id", "index", "status", "message"}
    swept = [k for k in rows[0] if "." in k and not any(k.startswith(c + ".") for c in crit)
             and k.split(".")[0] in {kk.split(".")[0] for kk in rows[0]} and k not in meta
             and not k.endswith((".passed", ".value", ".margin", ".violation", ".time_beyond", ".baseline",
                                 ".ratio"))]
    n = held = inc = 0
    errors, scored = [], []
    for r in rows:
        if r["status"] == "error":
            errors.append(r["index"])
            continue
        n += 1
        ok = all(r[f"{c}.passed"] == "true" for c in crit)
        held += ok
        inc += ok and r["status"] == "inconclusive"
        for c, tol in crit.items():
            m = r.get(f"{c}.margin", "")
            if m not in ("", "nan"):
                scored.append((float(m) / tol if tol > 0 else float(m), r, c))
    if n == 0:
        raise ConfigurationError(f"{path}: every run ended in error")
    ci = binomtest(held, n).proportion_ci(confidence_level=confidence, method="wilson")
    scored.sort(key=lambda s: s[0])
    out, seen = [], set()
    for norm, r, c in scored:
        if r["index"] in seen:
            continue
        seen.add(r["index"])
        out.append({"index": r["index"], "status": r["status"], "criterion": c, "value": float(r[f"{c}.value"]),
                    "normalized": norm, "draw": {k: r[k] for k in swept if r.get(k, "") != ""}})
        if len(out) >= worst:
            break
    return RobustnessSummary(n=n, held=held, rate=held / n, ci_low=float(ci.low), ci_high=float(ci.high),
                             inconclusive_held=inc, errors=errors, worst=out)


def main(argv: list[str] | None = None) -> int:
    """``python -m testbed.envelope.robust RESULTS [--criteria ...] [--worst N]``: print the summary.

    Parameters
    ----------
    argv : list of str, optional
        The command-line arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status: 0, or 2 on bad input.
    """
    p = argparse.ArgumentParser(prog="python -m testbed.envelope.robust", description=__doc__.splitlines()[0])
    p.add_argument("results", help="a campaign's results folder (with summary.csv)")
    p.add_argument("--criteria", default=None,
                   help="NAME=TOLERANCE,... (default alpha_max=0.5,alpha_min=0.5,nz_max=0.3,nz_min=0.3)")
    p.add_argument("--worst", type=int, default=10)
    a = p.parse_args(argv)
    crit = None
    if a.criteria:
        crit = {}
        for item in a.criteria.split(","):
            k, _, v = item.partition("=")
            crit[k.strip()] = float(v) if v else math.inf
    try:
        s = summarize(a.results, crit, a.worst)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(s.lines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
