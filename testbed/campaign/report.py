"""report.html: one self-contained file an engineer reads at a glance (plotly.js inlined, no network needed).

Sections, in reading order:

* **Overview**: the counts of the five statuses, the share of runs not passed with its Wilson 95 % interval, and
  the status matrix (one square per run, laid out by the swept parameters; each links to the run's section);
* **Pass/fail matrix**: runs by criteria, worst first, with value and margin in the criterion's unit;
* **Time histories**: one panel per configured plot and per criterion signal (the signal of a failing
  criterion is always drawn), split into one axis per unit, with limits, tolerance bands and the intervals where
  a claim that should hold did not;
* **Filtered vs unfiltered**: each filtered run beside its unfiltered (bypassed) twin of the same draw;
* **Envelope map**: a heat map of the worst value per grid point where two numeric swept parameters form a grid;
* **Flight paths**: the recorded positions (over the terrain where one is recorded; every vehicle of a run
  together);
* **Monte Carlo**: per criterion a histogram of its values with the limit, a scatter against every swept
  parameter, and the failure rate with its Wilson interval (``scipy.stats.binomtest``); envelopes of the signals
  from the per-run profiles of run.json;
* **Safety filters**: the intervention statistics, in plain words with units;
* **Runs**: per run its parameters, its criteria, its filters' statistics, links to its files, and for the runs
  whose time series are drawn: every criterion signal with its limit and tolerance band (and its twin), and the
  filter's status, activity and command deviation over time.

Size and speed: plotly.js and the figure data are gzip-compressed and base64-embedded, inflated in the browser
(``DecompressionStream``); time series are decimated for display (min/max per bucket, so that no peak is lost)
and shared between the figures that show them; a plot is drawn when it scrolls into view.  Only the time series
of the drawn runs (``[report] max_overlay_runs``, worst first) are read: a large Monte Carlo campaign shows the
statistics of every run and the traces of a few.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import math
import re
from functools import lru_cache
from pathlib import Path

import numpy as np

from testbed.core.recorder import read_result
from testbed.core.result import SimulationResult

#: buckets of the min/max decimation of a displayed trace (at most twice as many points)
DISPLAY_BUCKETS = 700
#: at most this many filtered/unfiltered pairs are drawn in the comparison section
MAX_PAIRS = 8
STATUS_COLOURS = {"passed": "#3a9e46", "passed_within_tolerance": "#d9a400", "failed": "#d62728",
                  "inconclusive": "#5a78b4", "error": "#8c5a1e"}
STATUS_WORDS = {"passed": "passed", "passed_within_tolerance": "passed within tolerance", "failed": "failed",
                "inconclusive": "inconclusive", "error": "error"}
#: line styles of the signals of one panel, in order (the meaning of a style: which signal)
DASHES = ("solid", "dash", "dot", "dashdot")
_HUES = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2")
TWIN_COLOUR = "#8a8a8a"
LIMIT_COLOUR = "#000000"


# ------------------------------------------------------------------------------------------------------------
# numbers
# ------------------------------------------------------------------------------------------------------------

def failure_interval(failures: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a failure rate (``scipy.stats.binomtest(...).proportion_ci``).

    Parameters
    ----------
    failures : int
        The number of runs that did not pass.
    n : int
        The number of runs; ``n <= 0`` gives ``(0, 1)``.
    confidence : float, optional
        The confidence level of the interval, in (0, 1).

    Returns
    -------
    tuple of float
        ``(low, high)``: the bounds of the failure rate [fraction of runs, 0 to 1].
    """
    if n <= 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    ci = binomtest(int(failures), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def decimate(t: np.ndarray, *ys: np.ndarray, buckets: int = DISPLAY_BUCKETS):
    """Keep, per bucket of samples, the first sample and those of the minimum and maximum of every series.

    A displayed trace of a long run then has at most ``3 * buckets`` points and still shows every peak (a
    uniform thinning would cut the very maxima the criteria are about).  Non-finite samples are all kept, so that
    gaps stay gaps.  Series of at most ``2 * buckets`` samples are returned unchanged.

    Parameters
    ----------
    t : numpy.ndarray, shape (n,)
        The sample times [s].
    *ys : numpy.ndarray, shape (n,)
        The series sampled at ``t`` (any unit).
    buckets : int, optional
        The number of buckets.

    Returns
    -------
    tuple of numpy.ndarray
        ``(t, *ys)`` at the kept samples, each of shape (m,) with m <= n.
    """
    n = len(t)
    if n <= 2 * buckets:
        return (t, *ys)
    edges = np.linspace(0, n, buckets + 1).astype(int)
    keep = [edges[:-1], [n - 1]]
    for y in ys:
        y = np.asarray(y, float)
        yy = np.where(np.isfinite(y), y, 0.0)
        for fn in (np.argmax, np.argmin):
            idx = [a + int(fn(yy[a:b])) for a, b in zip(edges[:-1], edges[1:]) if b > a]
            keep.append(idx)
        keep.append(np.flatnonzero(~np.isfinite(y)))  # gaps stay gaps
    idx = np.unique(np.concatenate([np.asarray(k, int) for k in keep]))
    return (t[idx], *(np.asarray(y)[idx] for y in ys))


def continuous(y: np.ndarray, unit: str) -> np.ndarray:
    """Unwrap an angle where it jumps by about a full turn between samples.

    A wrap at +-180 deg would draw a vertical line across the panel; a jump of more than 0.75 turn between two
    samples is taken for a wrap.  Any signal whose unit is neither ``deg`` nor ``rad`` is returned unchanged.

    Parameters
    ----------
    y : numpy.ndarray, shape (n,)
        The samples [``unit``].
    unit : str
        The unit of ``y``: ``"deg"`` (a turn is 360) or ``"rad"`` (2 pi) are unwrapped.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The samples as floats, unwrapped [``unit``].
    """
    period = {"deg": 360.0, "rad": 2 * math.pi}.get(unit)
    y = np.asarray(y, float)
    if period is None or len(y) < 2:
        return y
    d = np.diff(y)
    wraps = np.abs(d) > 0.75 * period
    wraps &= np.isfinite(d)
    if not wraps.any():
        return y
    step = np.where(wraps, np.round(d / period) * period, 0.0)
    return y - np.concatenate([[0.0], np.cumsum(step)])


def _round(y: np.ndarray, digits: int = 5) -> list:
    """A list for JSON: about ``digits`` significant digits of the series' scale, None for NaN / inf."""
    y = np.asarray(y, float)
    fin = np.isfinite(y)
    if not fin.any():
        return [None] * len(y)
    scale = float(np.max(np.abs(y[fin]))) or 1.0
    dec = max(0, digits - 1 - int(math.floor(math.log10(scale))))
    r = np.round(y, min(dec, 12))
    return [float(v) if f else None for v, f in zip(r.tolist(), fin.tolist())]


def fmt(v, digits: int = 4) -> str:
    """Format a value for a table cell.

    Parameters
    ----------
    v : float, int, bool, str or None
        The value; a float gets ``digits`` significant digits, a bool ``true``/``false``, None an empty cell.
    digits : int, optional
        The significant digits of a float.

    Returns
    -------
    str
        The cell text.
    """
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.{digits}g}"
    return str(v)


# ------------------------------------------------------------------------------------------------------------
# labels
# ------------------------------------------------------------------------------------------------------------

def flat_params(params: dict) -> dict:
    """Flatten the dict values of swept parameters (``f16.ic = {"ic/h-sl-ft": 5000}`` -> ``f16.ic.ic/h-sl-ft``).

    Parameters
    ----------
    params : dict
        The parameters of a run, name -> value (nested dicts allowed).

    Returns
    -------
    dict
        Dotted name -> value, no dict values left (an empty dict stays a value).
    """
    out = {}
    for k, v in params.items():
        if isinstance(v, dict) and v:
            for kk, vv in flat_params(v).items():
                out[f"{k}.{kk}"] = vv
        else:
            out[k] = v
    return out


def _value_text(v, digits: int = 4) -> str:
    if isinstance(v, bool) or v is None:
        return json.dumps(v)
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value_text(x, digits) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_value_text(x, digits)}" for k, x in v.items()) + "}"
    return str(v)


def short_names(keys: list[str]) -> dict[str, str]:
    """Shorten each key to its shortest tail of path segments that no other key ends with.

    Segments are split after ``.`` and ``/``: ``faultx.effectiveness`` and ``faulty.effectiveness`` stay apart,
    ``c172.properties.atmosphere/randomseed`` becomes ``randomseed``.

    Parameters
    ----------
    keys : list of str
        The keys (dotted parameter names).

    Returns
    -------
    dict of str to str
        The short name of each key.
    """
    parts = {k: re.split(r"(?<=[./])", k) for k in keys}
    out = {}
    for k in keys:
        p = parts[k]
        for n in range(1, len(p) + 1):
            tail = "".join(p[-n:])
            if not any(o != k and o.endswith(tail) and (len(o) == len(tail) or o[-len(tail) - 1] in "./")
                       for o in keys):
                out[k] = tail
                break
        else:
            out[k] = k
    return out


def sweep_labels(records: list[dict]) -> tuple[dict[str, str], list[str], dict[str, str]]:
    """Short labels of the runs, from the swept parameters that tell runs apart.

    Each parameter is shown by its shortest unambiguous name (:func:`short_names`), its values with as many digits as
    needed to differ; a run that still shares its label with another gets ``#index``.

    Parameters
    ----------
    records : list of dict
        The runs' records (``run.json``), with ``run_id``, ``index`` and ``params``.

    Returns
    -------
    tuple
        ``(labels, keys, names)``: label by run id, the parameter keys used in the labels, short name by key.
    """
    flat = {r["run_id"]: flat_params(r.get("params") or {}) for r in records}
    keys: list[str] = []
    for f in flat.values():
        for k in f:
            if k not in keys:
                keys.append(k)
    varying = [k for k in keys if len({json.dumps(f.get(k), sort_keys=True, default=str) for f in flat.values()}) > 1]
    # greedy: a key joins the label when it tells more runs apart than the keys before it
    chosen, classes = [], 1
    for k in varying:
        n = len({tuple(json.dumps(flat[r].get(c), sort_keys=True, default=str) for c in chosen + [k]) for r in flat})
        if n > classes:
            chosen.append(k)
            classes = n
        if classes == len(flat):
            break
    names = short_names(varying)
    texts = {}
    for k in chosen:
        vals = {json.dumps(f.get(k), sort_keys=True, default=str): f.get(k) for f in flat.values()}
        for digits in (4, 6, 8, 12, 17):
            shown = {s: _value_text(v, digits) for s, v in vals.items()}
            if len(set(shown.values())) == len(shown):
                break
        texts[k] = shown
    labels = {}
    for r in records:
        f = flat[r["run_id"]]
        parts = [f"{names[k]}={texts[k][json.dumps(f.get(k), sort_keys=True, default=str)]}" for k in chosen]
        labels[r["run_id"]] = ", ".join(parts) if parts else r["run_id"]
    seen: dict[str, int] = {}
    for lab in labels.values():
        seen[lab] = seen.get(lab, 0) + 1
    for r in records:
        if seen[labels[r["run_id"]]] > 1:
            labels[r["run_id"]] += f" #{r['index']}"
    return labels, chosen, names


# ------------------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------------------

def _series_path(out_dir: Path, run_id: str) -> Path | None:
    d = out_dir / "runs" / run_id
    for name in ("timeseries.csv", "timeseries.parquet"):
        if (d / name).is_file():
            return d / name
    return None


def _load(out_dir: Path, records: list[dict]) -> dict[str, SimulationResult]:
    data = {}
    for r in records:
        p = _series_path(out_dir, r["run_id"])
        if p is not None:
            try:
                data[r["run_id"]] = read_result(p)
            except Exception:  # noqa: BLE001 - a torn CSV is shown as missing data, never hides the report
                pass
    return data


def _recorded_units(out_dir: Path, records: list[dict], data: dict) -> dict[str, str]:
    """Column -> unit, from the headers of the time series (every drawn run, and one more header at most)."""
    units: dict[str, str] = {}
    for res in data.values():
        for c, u in zip(res.columns, res.units):
            units.setdefault(c, u)
    if not data:
        from testbed.core.recorder import _names, split_header

        for r in records:
            p = _series_path(out_dir, r["run_id"])
            if p is not None:
                try:
                    cols, us = split_header(_names(p, "parquet" if p.suffix == ".parquet" else "csv")[1:])
                except Exception:  # noqa: BLE001 - a torn file: no units from it
                    continue
                units.update(zip(cols, us))
                break
    return units


def with_unit(text: str, unit: str) -> str:
    """Append a unit in brackets to an axis title (``"alpha [deg]"``).

    Parameters
    ----------
    text : str
        The title.
    unit : str
        The unit; an empty string leaves the title as it is.

    Returns
    -------
    str
        The title with its unit.
    """
    return f"{text} [{unit}]" if unit else text


# ------------------------------------------------------------------------------------------------------------
# figures: plotly specs (the same specs feed the static export of testbed.campaign.figures)
# ------------------------------------------------------------------------------------------------------------

class Store:
    """The arrays of the figures, each stored once and referenced as ``"@key"`` from the traces that show it."""

    def __init__(self) -> None:
        self.arrays: dict[str, list] = {}

    def put(self, key: str, values) -> str:
        """Store an array once under ``key`` and return its reference.

        Parameters
        ----------
        key : str
            The array's key; an array already stored under it is kept.
        values : list or numpy.ndarray, shape (n,)
            The values; an array is rounded to about 5 significant digits of its scale (NaN becomes None).

        Returns
        -------
        str
            ``"@" + key``, the reference a trace uses instead of the values.
        """
        if key not in self.arrays:
            self.arrays[key] = values if isinstance(values, list) else _round(values)
        return "@" + key


class Fig:
    """A plotly figure of ``rows`` x ``cols`` cells, each with its own axes.

    Parameters
    ----------
    title : str
        The figure's title (HTML-escaped in the spec).
    rows, cols : int, optional
        The grid of cells; cell ``k`` (1-based, row-major) has axes ``x{k}``/``y{k}``.
    height : int, optional
        The height [px]; by default from the number of rows (520 for a figure not ``"2d"``).
    share_x : bool, optional
        Tie the x axes of stacked cells (``cols == 1``) to the first (``matches``), as time panels need.
    kind : str, optional
        ``"2d"`` for cartesian cells; anything else (a 3-D figure) skips the cell axes.
    """

    def __init__(self, title: str, rows: int = 1, cols: int = 1, height: int | None = None, share_x: bool = True,
                 kind: str = "2d") -> None:
        self.title, self.rows, self.cols, self.kind = title, rows, cols, kind
        self.traces: list[dict] = []
        self.shapes: list[dict] = []
        self.layout: dict = {}
        self.height = height or (max(260, 70 + (230 if rows <= 2 else 160) * rows) if kind == "2d" else 520)
        gap_y, gap_x = (0.08 if rows > 1 else 0.0), (0.07 if cols > 1 else 0.0)
        h = (1 - gap_y * (rows - 1)) / rows
        w = (1 - gap_x * (cols - 1)) / cols
        for r in range(rows):
            for c in range(cols):
                k = r * cols + c + 1
                top = 1 - r * (h + gap_y)
                xa = {"domain": [c * (w + gap_x), c * (w + gap_x) + w], "anchor": self.ax(k)[1]}
                if share_x and k > 1 and cols == 1:
                    xa["matches"] = "x"
                self.layout["xaxis" if k == 1 else f"xaxis{k}"] = xa
                self.layout["yaxis" if k == 1 else f"yaxis{k}"] = {"domain": [max(0.0, top - h), top],
                                                                   "anchor": self.ax(k)[0]}

    @staticmethod
    def ax(k: int) -> tuple[str, str]:
        """The plotly axis names of cell ``k``.

        Parameters
        ----------
        k : int
            The cell, 1-based.

        Returns
        -------
        tuple of str
            ``(x axis, y axis)``: ``("x", "y")`` for cell 1, ``("x{k}", "y{k}")`` otherwise.
        """
        return ("x", "y") if k == 1 else (f"x{k}", f"y{k}")

    def axis(self, k: int, which: str) -> dict:
        """The layout dict of one axis of cell ``k`` (edited in place to set a title or range).

        Parameters
        ----------
        k : int
            The cell, 1-based.
        which : {"x", "y"}
            The axis.

        Returns
        -------
        dict
            The axis' layout entry.
        """
        return self.layout[(which + "axis") if k == 1 else f"{which}axis{k}"]

    def add(self, trace: dict, k: int = 1) -> None:
        """Add a trace to cell ``k`` (a ``"2d"`` figure sets the trace's axes).

        Parameters
        ----------
        trace : dict
            A plotly trace.
        k : int, optional
            The cell, 1-based.
        """
        if self.kind == "2d":
            trace["xaxis"], trace["yaxis"] = self.ax(k)
        self.traces.append(trace)

    def hline(self, k: int, y: float, colour: str = LIMIT_COLOUR, dash: str = "longdash") -> None:
        """Draw a horizontal line across cell ``k`` (a limit).

        Parameters
        ----------
        k : int
            The cell, 1-based.
        y : float
            The height of the line [unit of the cell's y axis].
        colour : str, optional
            The line colour (CSS).
        dash : str, optional
            The plotly dash style.
        """
        xr, yr = self.ax(k)
        self.shapes.append({"type": "line", "xref": f"{xr} domain", "x0": 0, "x1": 1, "yref": yr, "y0": y, "y1": y,
                            "line": {"color": colour, "width": 1.2, "dash": dash}})

    def band(self, k: int, y0: float, y1: float, fill: str = "rgba(0,0,0,0.10)") -> None:
        """Shade a horizontal band across cell ``k`` (a tolerance band), below the traces.

        Parameters
        ----------
        k : int
            The cell, 1-based.
        y0, y1 : float
            The band's bounds [unit of the cell's y axis].
        fill : str, optional
            The fill colour (CSS).
        """
        xr, yr = self.ax(k)
        self.shapes.append({"type": "rect", "xref": f"{xr} domain", "x0": 0, "x1": 1, "yref": yr, "y0": y0,
                            "y1": y1, "fillcolor": fill, "line": {"width": 0}, "layer": "below"})

    def spec(self) -> dict:
        """The plotly figure: ``{"data": traces, "layout": layout}``.

        Returns
        -------
        dict
            The figure, JSON-serialisable (arrays may be ``"@key"`` references into a :class:`Store`).
        """
        layout = {"title": {"text": html.escape(self.title), "font": {"size": 14}}, "height": self.height,
                  "margin": {"l": 70, "r": 20, "t": 40, "b": 45}, "legend": {"font": {"size": 10}},
                  "shapes": self.shapes, "meta": {"rows": self.rows, "cols": self.cols, "kind": self.kind},
                  "hovermode": "closest"}
        if self.kind == "2d":
            layout.update(self.layout)
        else:
            layout.update(self.layout3d if hasattr(self, "layout3d") else {})
        return {"data": self.traces, "layout": layout}


def _shade(colour: str, i: int, n: int) -> str:
    """The i-th of n shades of a hue (dark to light), so that the runs of one colour group stay apart."""
    r, g, b = (int(colour[j:j + 2], 16) for j in (1, 3, 5))
    f = 0.0 if n <= 1 else 0.55 * i / (n - 1)
    r, g, b = (round(c + (255 - c) * f) if f > 0 else round(c * (1 - 0.25 * (n > 1))) for c in (r, g, b))
    return f"#{r:02x}{g:02x}{b:02x}"


def _intervals(t, mask) -> list[tuple[float, float]]:
    m = np.asarray(mask, bool)
    if not m.any():
        return []
    d = np.diff(np.concatenate([[0], m.astype(int), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


# ------------------------------------------------------------------------------------------------------------
# the report's content
# ------------------------------------------------------------------------------------------------------------

class Limits:
    """The limits of a signal drawn in a panel, from the criteria (with their tolerances) and the plot config."""

    def __init__(self) -> None:
        self.upper: dict[float, float] = {}   # limit -> tolerance
        self.lower: dict[float, float] = {}

    def add(self, side: str, value, tol: float = 0.0) -> None:
        """Add a limit (a non-finite or missing value is ignored; the same limit keeps its widest tolerance).

        Parameters
        ----------
        side : {"upper", "lower"}
            Which side of the signal the limit bounds.
        value : float or None
            The limit [the signal's unit].
        tol : float, optional
            The criterion's tolerance beyond the limit [the signal's unit].
        """
        if value is None or not math.isfinite(float(value)):
            return
        d = self.upper if side == "upper" else self.lower
        d[float(value)] = max(d.get(float(value), 0.0), float(tol or 0.0))


def criterion_limits(c) -> list[tuple[str, float, float]]:
    """The limits a criterion draws on its signal, in the signal's unit.

    Parameters
    ----------
    c : criterion config
        A criterion of the campaign file (``kind`` ``max``, ``min``, ``time_outside`` and ``settling`` with a numeric
        target have limits in signal units; other kinds none).

    Returns
    -------
    list of tuple
        ``(side, limit, tolerance)`` with side ``"upper"`` or ``"lower"`` [signal unit]; empty where the criterion's
        value is not in signal units.
    """
    tol = float(getattr(c, "tolerance", 0.0) or 0.0)
    if c.kind == "max":
        out = [("upper", c.limit, tol)]
        if getattr(c, "absolute", False):
            out.append(("lower", -c.limit, tol))
        return out
    if c.kind == "min":
        return [("lower", c.limit, tol)]
    if c.kind == "time_outside":
        return ([("upper", c.upper, tol)] if c.upper is not None else []) + (
            [("lower", c.lower, tol)] if c.lower is not None else [])
    if c.kind == "settling" and isinstance(c.target, (int, float)) and c.band is not None:
        return [("upper", c.target + c.band, 0.0), ("lower", c.target - c.band, 0.0)]
    return []


def value_unit(kind: str, signal_unit: str) -> str:
    """The unit of a criterion's value and margin.

    Parameters
    ----------
    kind : str
        The criterion kind.
    signal_unit : str
        The unit of the criterion's signal.

    Returns
    -------
    str
        ``"s"`` for time-valued kinds (``time_outside``, ``settling``, ``plausible``), ``"fraction of steps"`` for
        ``filter_health``, ``""`` for ``overshoot``, else ``signal_unit``.
    """
    if kind in ("time_outside", "settling", "plausible"):
        return "s"
    if kind == "filter_health":
        return "fraction of steps"
    if kind == "overshoot":
        return ""
    return signal_unit


class Panel:
    """A time-history panel of the report: signals drawn together, with their limits.

    Parameters
    ----------
    title : str
        The panel's title.
    signals : list of str
        The columns drawn (``block.port``).
    max_runs : int
        At most this many runs are drawn.
    y_range : sequence of float, optional
        ``(low, high)`` of the y axis [signal unit] when the panel has one axis; automatic by default.
    auto : bool, optional
        True for a panel the report added on its own (a criterion signal), False for a configured plot.
    """
    def __init__(self, title: str, signals: list[str], max_runs: int, y_range=None, auto: bool = False) -> None:
        self.title, self.signals, self.max_runs, self.y_range, self.auto = title, list(signals), max_runs, y_range, auto
        self.limits: dict[str, Limits] = {s: Limits() for s in signals}


def _axis_groups(signals: list[str], units: dict[str, str], pairs: dict[str, str]) -> list[list[str]]:
    """Signals grouped so that each axis carries one unit.

    Recorded units decide; among signals without a recorded unit, a filter's nominal and applied command share an
    axis, and each barrier value (``.h``, ``h_...``) has its own (the barriers of one filter are in different
    units: an angle-of-attack barrier in rad, a load-factor one in g).
    """
    groups: dict[str, list[str]] = {}
    for s in signals:
        u = units.get(s, "")
        if u:
            key = "unit:" + u
        elif s in pairs:
            key = "pair:" + pairs[s]
        elif re.search(r"(^|[./])h(_[A-Za-z0-9]+)?$", s) or s.endswith(".h"):
            key = "barrier:" + s
        else:
            key = "none"
        groups.setdefault(key, []).append(s)
    return list(groups.values())


class Report:
    """Everything the page shows, computed from a results folder (see :func:`build_report`).

    Only the time series of the drawn runs (``[report] max_overlay_runs``, worst margin first) are read.

    Parameters
    ----------
    out_dir : pathlib.Path
        The results folder (``campaign.json``, ``runs/<run_id>/``).
    info : dict
        The contents of ``campaign.json``.
    model : testbed.campaign.schema.CampaignFile
        The campaign's validated model.
    records : list of dict
        The runs' records (``run.json`` of each run).
    """

    def __init__(self, out_dir: Path, info: dict, model, records: list[dict]) -> None:
        from testbed.campaign.evaluate import STATUSES
        from testbed.campaign.summary import filter_blocks

        self.out_dir, self.info, self.model, self.records = Path(out_dir), info, model, records
        self.swept = list(info.get("swept", []))
        self.mc = model.sweep.monte_carlo is not None
        self.order = sorted(records, key=lambda r: (_worst_margin(r), r["index"]))
        self.by_id = {r["run_id"]: r for r in records}
        self.labels, self.label_keys, self.short = sweep_labels(sorted(records, key=lambda r: r["index"]))
        mr = model.report.max_overlay_runs
        # time series only of the runs drawn (the worst first): a 10 000-run campaign reads at most max_overlay_runs
        self.drawn = [r for r in self.order[:mr]]
        self.data = _load(self.out_dir, self.drawn)
        self.units = _recorded_units(self.out_dir, records, self.data)
        self.counts = {k: sum(1 for r in records if r["status"] == k) for k in STATUSES}
        self.n = len(records)
        self.not_passed = self.counts["failed"] + self.counts["error"] + self.counts["inconclusive"]
        self.fail_lo, self.fail_hi = failure_interval(self.not_passed, self.n)
        self.filters = filter_blocks(model)
        self.filter_cols = {f: model.blocks[f].filter_signals(f) or {} for f in self.filters}
        self.pairs: dict[str, str] = {}
        for cols in self.filter_cols.values():
            u, un = _as_list(cols.get("u")), _as_list(cols.get("u_nom"))
            for a, b in zip(u, un):
                self.pairs[a] = self.pairs[b] = a
        self.store = Store()
        self.time_key: dict[str, str] = {}
        self.figs: dict[str, dict] = {}
        self._colours()
        self.twins, self.twin_rule = self._twins()
        self.panels = self._panels()

    # -- styles
    def _colours(self) -> None:
        key = self.model.report.colour_by
        if key is None and self.swept:
            # the first swept parameter, when its values are few enough to be told apart by hue (a Monte Carlo
            # draw is not: then each run has its own colour)
            key = self.swept[0]
            if len({json.dumps((r.get("params") or {}).get(key), default=str) for r in self.records}) > len(_HUES):
                key = None
        self.colour_key = key
        groups: dict[str, list[dict]] = {}
        for r in sorted(self.records, key=lambda r: r["index"]):
            groups.setdefault(json.dumps((r.get("params") or {}).get(key), sort_keys=True, default=str)
                              if key else "", []).append(r)
        self.colour, self.group_colour = {}, {}
        for gi, (gk, rs) in enumerate(groups.items()):
            hue = _HUES[gi % len(_HUES)]
            self.group_colour[gk] = hue
            for i, r in enumerate(rs):
                self.colour[r["run_id"]] = _shade(hue, i, len(rs)) if key else _HUES[i % len(_HUES)]
        self.colour_legend = [(_value_text(json.loads(k)) if k else "", c)
                              for k, c in self.group_colour.items()] if key else []

    # -- twins
    def _twins(self) -> tuple[dict[str, str], str]:
        """Filtered run id -> the run id of its unfiltered twin of the same draw."""
        from testbed.campaign.summary import twin_index, twin_of

        baseline = dict(self.model.health.baseline or {})
        rule = "[health] baseline " + ", ".join(f"{k} = {_value_text(v)}" for k, v in baseline.items())
        if not baseline:
            for k in self.swept:
                vals = {json.dumps((r.get("params") or {}).get(k)) for r in self.records}
                if k.rsplit(".", 1)[-1] == "bypass" and vals <= {"true", "false"} and len(vals) == 2:
                    baseline, rule = {k: True}, f"the swept {k} = true (bypassed)"
                    break
        self.twin_title = ""
        if not baseline:
            for k in self.swept:
                blk = k.split(".", 1)[0]
                if k == f"{blk}.kind" and blk in self.model.blocks:
                    vals = []
                    for r in sorted(self.records, key=lambda r: r["index"]):
                        v = (r.get("params") or {}).get(k)
                        if v not in vals:
                            vals.append(v)
                    ref = next((v for v in vals if str(v).lower() in ("none", "passthrough", "bypass", "off")),
                               vals[0] if vals else None)
                    if ref is not None and len(vals) > 1:
                        baseline, rule = {k: ref}, f"the swept filter kind {k} = {ref} (the reference)"
                        self.twin_title = "Compared with the reference filter"
                        break
        bypass = all(k.rsplit(".", 1)[-1] in ("bypass", "bypassed") and v is True for k, v in baseline.items())
        self.twin_title = self.twin_title or ("Filtered vs unfiltered" if bypass else "Compared with the baseline")
        if not baseline:
            return {}, ""
        idx = twin_index(self.records, baseline)
        out = {}
        for r in self.records:
            t = idx.get(twin_of(r, baseline))
            if t is not None and t is not r:
                out[r["run_id"]] = t["run_id"]
        return out, rule

    # -- panels
    def _panels(self) -> list[Panel]:
        m = self.model
        mr = m.report.max_overlay_runs
        panels = [Panel(p.title, p.signals, mr if p.overlay else 1, p.y_range) for p in m.report.plots]
        for pn, p in zip(panels, m.report.plots):
            for s in p.signals:
                for u in p.upper:
                    pn.limits[s].add("upper", u)
                for lo in p.lower:
                    pn.limits[s].add("lower", lo)
        covered = {s for p in panels for s in p.signals}
        for c in m.criteria:
            sig = getattr(c, "signal", None)
            if not sig or c.kind in ("filter_health", "plausible"):
                continue
            if sig not in covered:
                # every criterion's signal is drawn, with its limits (a failing criterion's above all)
                panels.append(Panel(sig, [sig], mr, auto=True))
                covered.add(sig)
            for pn in panels:
                if sig in pn.limits:
                    for side, lim, tol in criterion_limits(c):
                        pn.limits[sig].add(side, lim, tol)
        return panels

    # -- the run's own series, once in the store
    def series_ref(self, run_id: str, col: str) -> tuple[str, str] | None:
        """Store a run's series once (unwrapped, decimated) and return its references.

        Parameters
        ----------
        run_id : str
            The run.
        col : str
            The column (``block.port``).

        Returns
        -------
        tuple of str or None
            ``("@time key", "@series key")`` for a trace's ``x`` and ``y``; None when the run's data or the column is
            missing.
        """
        res = self.data.get(run_id)
        if res is None or col not in res.columns:
            return None
        key = f"{run_id}|{col}"
        if key not in self.store.arrays:
            y = continuous(res[col], self.units.get(col, ""))
            t, yd = decimate(np.asarray(res.time, float), y)
            # a series short enough to be shown whole shares the run's time array
            tk = f"{run_id}|t" if len(t) == len(res.time) else f"{run_id}|t|{col}"
            self.store.arrays.setdefault(tk, _round(t, 7))
            self.store.arrays[key] = _round(yd)
            self.time_key[key] = tk
        return "@" + self.time_key[key], "@" + key

    def display_series(self, run_id: str, col: str):
        """A run's series as displayed (unwrapped), full resolution, for the violation fills.

        Parameters
        ----------
        run_id : str
            The run (its time series must be loaded).
        col : str
            The column (``block.port``).

        Returns
        -------
        tuple of numpy.ndarray
            ``(t, y)``, each of shape (n,): time [s] and the values [the column's unit].
        """
        res = self.data[run_id]
        return np.asarray(res.time, float), continuous(res[col], self.units.get(col, ""))

    def _claims_on(self, rec: dict, sig: str) -> list[dict]:
        """The applied criteria of a run on a signal, as config and entry."""
        entries = {c["name"]: c for c in rec.get("criteria", []) if c.get("applied")}
        return [(c, entries[c.name]) for c in self.model.criteria
                if getattr(c, "signal", None) == sig and c.name in entries]

    def _violation_fills(self, fig: Fig, k: int, rec: dict, sig: str, colour: str) -> None:
        """Shade what tells something: where a claim meant to hold (expect = "pass") went beyond its limit,
        the area between the limit and the signal, in the run's colour.  Expected violations (expect = "fail",
        an unprotected run leaving the envelope) are their claim and are not shaded."""
        claims = [(c, e) for c, e in self._claims_on(rec, sig) if c.expect == "pass"]
        if not claims or rec["run_id"] not in self.data:
            return
        t, y = self.display_series(rec["run_id"], sig)
        for c, _e in claims:
            for side, lim, _tol in criterion_limits(c):
                beyond = (y > lim) if side == "upper" else (y < lim)
                beyond &= np.isfinite(y)
                if not beyond.any():
                    continue
                sel = np.flatnonzero(beyond)
                lo, hi = max(0, sel[0] - 1), min(len(t), sel[-1] + 2)
                tt, yy = decimate(t[lo:hi], np.where(beyond[lo:hi], y[lo:hi], lim))
                fig.add({"type": "scatter", "mode": "lines", "x": _round(tt, 7), "y": [lim] * len(tt),
                         "line": {"width": 0}, "hoverinfo": "skip", "showlegend": False}, k)
                fig.add({"type": "scatter", "mode": "lines", "x": _round(tt, 7), "y": _round(yy),
                         "fill": "tonexty", "fillcolor": _rgba(colour, 0.25), "line": {"width": 0},
                         "fillpattern": {"shape": "/", "fgcolor": colour, "solidity": 0.35},
                         "hoverinfo": "skip", "showlegend": False, "legendgroup": rec["run_id"]}, k)

    def _limit_shapes(self, fig: Fig, k: int, lims: Limits) -> None:
        for lim, tol in lims.upper.items():
            fig.hline(k, lim)
            if tol > 0:
                fig.band(k, lim, lim + tol)
        for lim, tol in lims.lower.items():
            fig.hline(k, lim)
            if tol > 0:
                fig.band(k, lim - tol, lim)

    def time_figure(self, title: str, signals: list[str], runs: list[dict], limits: dict[str, Limits] | None = None,
                    y_range=None, twin_of: dict | None = None, shade: bool = True) -> Fig | None:
        """One panel: the signals of ``runs`` split into one axis per unit; colour: run; line style: signal.

        Parameters
        ----------
        title : str
            The panel's title.
        signals : list of str
            The columns to draw; those no run recorded are left out.
        runs : list of dict
            The runs' records to draw.
        limits : dict of str to Limits, optional
            The limits drawn per signal.
        y_range : sequence of float, optional
            ``(low, high)`` of the y axis [signal unit], used when the panel has a single axis.
        twin_of : dict of str to str, optional
            Run id -> the run id of its twin (the unfiltered run of the same draw), drawn in grey.
        shade : bool, optional
            Shade where a claim meant to hold went beyond its limit.

        Returns
        -------
        Fig or None
            The figure, or None when no run recorded any of the signals.
        """
        present = [s for s in signals if any(s in self.data.get(r["run_id"], _EMPTY).columns for r in runs)]
        if not present:
            return None
        groups = _axis_groups(present, self.units, self.pairs)
        fig = Fig(title, rows=len(groups))
        # a line style tells apart the signals that share an axis (and says nothing else)
        style = {s: DASHES[i % len(DASHES)] for g in groups for i, s in enumerate(g)}
        for k, group in enumerate(groups, start=1):
            unit = self.units.get(group[0], "")
            name = group[0] if len(group) == 1 else ", ".join(_short_col(s) for s in group)
            fig.axis(k, "y")["title"] = {"text": with_unit(name if len(groups) > 1 or len(group) == 1 else "",
                                                           unit or ("no unit recorded" if len(group) == 1 else ""))}
            if y_range and len(groups) == 1:
                fig.axis(k, "y")["range"] = list(y_range)
            for rec in runs:
                rid = rec["run_id"]
                for s in group:
                    ref = self.series_ref(rid, s)
                    if ref is None:
                        continue
                    fig.add({"type": "scatter", "mode": "lines", "x": ref[0], "y": ref[1],
                             "name": self.labels[rid] + (f" · {_short_col(s)}" if len(present) > 1 else ""),
                             "legendgroup": rid, "line": {"width": 1.5, "color": self.colour[rid], "dash": style[s]},
                             "meta": rid}, k)
                    if twin_of and rid in twin_of:
                        tw = twin_of[rid]
                        tref = self.series_ref(tw, s)
                        if tref is not None:
                            fig.add({"type": "scatter", "mode": "lines", "x": tref[0], "y": tref[1],
                                     "name": "twin: " + self.labels[tw], "legendgroup": tw, "meta": tw,
                                     "line": {"width": 1.3, "color": TWIN_COLOUR, "dash": style[s]}}, k)
                    if shade:
                        self._violation_fills(fig, k, rec, s, self.colour[rid])
                if limits:
                    for s in group:
                        if s in limits:
                            self._limit_shapes(fig, k, limits[s])
        fig.axis(len(groups), "x")["title"] = {"text": "time [s]"}
        fig.styles = {s: style[s] for g in groups if len(g) > 1 for s in g}
        return fig

    def add_fig(self, fid: str, fig: Fig | None) -> str | None:
        """Register a figure's spec under ``fid`` in ``figs``, with its caption.

        Parameters
        ----------
        fid : str
            The figure's id in the page.
        fig : Fig or None
            The figure; None registers nothing.

        Returns
        -------
        str or None
            ``fid``, or None when ``fig`` is None.
        """
        if fig is None:
            return None
        self.figs[fid] = fig.spec()
        self.figs[fid]["caption"] = getattr(fig, "caption", "")
        return fid


def _rgba(hex_colour: str, a: float) -> str:
    r, g, b = (int(hex_colour[j:j + 2], 16) for j in (1, 3, 5))
    return f"rgba({r},{g},{b},{a})"


class _Empty:
    columns: list = []


_EMPTY = _Empty()


def _as_list(v) -> list[str]:
    return [] if v is None else ([v] if isinstance(v, str) else list(v))


def _short_col(col: str) -> str:
    return col


def _worst_margin(rec: dict) -> float:
    if rec["status"] == "error":
        return -math.inf
    ms = [c["margin"] for c in rec.get("criteria", []) if c.get("applied") and c.get("margin") is not None]
    fails = [c for c in rec.get("criteria", []) if c.get("applied") and c.get("passed") is False]
    if fails and not ms:
        return -1e300
    return min(ms) if ms else math.inf


# ------------------------------------------------------------------------------------------------------------
# sections
# ------------------------------------------------------------------------------------------------------------

_ALTITUDE = re.compile(r"(^|[./_-])(h|alt|altitude|h-sl-ft|h-sl-meters|height)([./_-]|$)|h-sl|altitude", re.I)


def _numeric_grid(records: list[dict]) -> tuple[str, str] | None:
    """Two numeric swept parameters (dict values flattened) that lay the runs on a grid of at least 2 x 2 points,
    x first; the altitude-like one on y."""
    flat = [flat_params(r.get("params") or {}) for r in records]
    keys: dict[str, set] = {}
    for f in flat:
        for k, v in f.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                keys.setdefault(k, set()).add(float(v))
    cand = [k for k, vs in keys.items() if 2 <= len(vs) <= 40 and all(k in f for f in flat)]
    best, score = None, 0
    for i, a in enumerate(cand):
        for b in cand[i + 1:]:
            combos = {(f[a], f[b]) for f in flat}
            full = len(keys[a]) * len(keys[b])
            if len(combos) < 0.5 * full or len(combos) < 4:
                continue
            if full > score:
                best, score = (a, b), full
    if best is None:
        return None
    a, b = best
    if _ALTITUDE.search(a.rsplit(".", 1)[-1]) and not _ALTITUDE.search(b.rsplit(".", 1)[-1]):
        a, b = b, a
    return a, b


def _length_to_m(unit: str) -> float | None:
    return {"m": 1.0, "ft": 0.3048, "km": 1000.0}.get(unit)


def vehicles(columns: list[str], units: dict[str, str]) -> list[dict]:
    """The recorded positions, per block.

    3-D: JSBSim latitude, longitude and altitude (``position/lat-geod-deg`` or ``lat-gc-deg``,
    ``position/long-gc-deg``, ``position/h-sl-ft`` or ``h-sl-meters``), or ports ``x``, ``y``, ``z`` in a length
    unit.  2-D (a vertical profile): JSBSim ``position/distance-from-start-mag-mt`` with the altitude, or ports ``x``
    and ``y``.  A recorded terrain elevation (a column with ``terrain`` or ``elevation`` in its name, in a length unit)
    is drawn under the path.

    Parameters
    ----------
    columns : list of str
        The recorded columns (``block.port``).
    units : dict of str to str
        Column -> recorded unit (a length unit is one of ``m``, ``ft``, ``km``).

    Returns
    -------
    list of dict
        Per block with a position ``{"block", "dims": 2 or 3, "x", "y"[, "z", "geo"], "terrain"}``: the column
        names of the coordinates and of the terrain (or None).
    """
    cols = set(columns)
    blocks = list(dict.fromkeys(c.split(".", 1)[0] for c in columns))
    terrain = next((c for c in columns if re.search(r"terrain|elevation", c.split(".", 1)[-1], re.I)
                    and _length_to_m(units.get(c, "")) is not None and "agl" not in c), None)
    out = []
    for b in blocks:
        def has(*names, b=b):
            return next((f"{b}.{n}" for n in names if f"{b}.{n}" in cols), None)
        lat, lon = has("position/lat-geod-deg", "position/lat-gc-deg"), has("position/long-gc-deg")
        alt = has("position/h-sl-ft", "position/h-sl-meters")
        x, y, z = has("x", "position.x", "pos.x"), has("y", "position.y", "pos.y"), has("z", "position.z", "pos.z")
        lengths = all(_length_to_m(units.get(c, "")) is not None for c in (x, y) if c)
        if lat and lon and alt:
            out.append({"block": b, "dims": 3, "geo": True, "x": lon, "y": lat, "z": alt})
        elif x and y and z and lengths and _length_to_m(units.get(z, "")) is not None:
            out.append({"block": b, "dims": 3, "geo": False, "x": x, "y": y, "z": z})
        elif alt and has("position/distance-from-start-mag-mt"):
            out.append({"block": b, "dims": 2, "x": f"{b}.position/distance-from-start-mag-mt", "y": alt})
        elif x and y and lengths:
            out.append({"block": b, "dims": 2, "x": x, "y": y})
    for v in out:
        v["terrain"] = terrain if terrain and terrain.split(".", 1)[0] != v["block"] or (
            terrain and v["dims"] == 2) else None
    return out


def build_sections(rep: Report) -> dict:
    """Compute every figure (into ``rep.figs``) and the tables the template shows.

    Parameters
    ----------
    rep : Report
        The report's content.

    Returns
    -------
    dict
        The sections by name, as the template ``report.html.j2`` reads them.
    """
    m = rep.model
    out: dict = {}
    # -- time histories
    cap = _style_caption(rep)
    hist = []
    for i, p in enumerate(rep.panels):
        runs = [r for r in rep.drawn if r["run_id"] in rep.data][:p.max_runs]
        fig = rep.time_figure(p.title, p.signals, runs, p.limits, p.y_range)
        if fig is None:
            continue
        fig.caption = _signal_caption(fig) + (" (not configured in [report]: drawn because a criterion reads it)"
                                              if p.auto else "")
        hist.append(rep.add_fig(f"hist{i}", fig))
    out["histories"], out["style_caption"] = hist, cap
    # -- filtered vs unfiltered twins
    pairs = [(r["run_id"], rep.twins[r["run_id"]]) for r in rep.order if r["run_id"] in rep.twins]
    pairs = [(a, b) for a, b in pairs if a in rep.data][:MAX_PAIRS]
    missing = [r for _, tw in pairs if tw not in rep.data for r in [rep.by_id[tw]]]
    rep.data.update(_load(rep.out_dir, missing))  # at most MAX_PAIRS more series
    comp = []
    for a, b in pairs:
        rec = rep.by_id[a]
        sigs = _run_signals(rep, rec) or [s for p in rep.panels for s in p.signals]
        fig = rep.time_figure(f"{rep.labels[a]}  vs  twin {rep.labels[b]}", sigs, [rec],
                              _run_limits(rep, rec), twin_of={a: b})
        if fig is not None:
            fig.caption = _signal_caption(fig) + f" Colour: the run; grey: its twin ({rep.labels[b]})."
            comp.append(rep.add_fig(f"twin{len(comp)}", fig))
    out["comparisons"], out["twin_rule"] = comp, rep.twin_rule
    # -- envelope map
    out["maps"] = _maps(rep)
    # -- flight paths
    out["paths"] = _paths(rep)
    # -- Monte Carlo
    out["mc"] = _monte_carlo(rep) if (rep.mc or rep.n >= 30) else None
    # -- filters
    out["filter_table"] = _filter_table(rep)
    out["acceptance"] = _acceptance(rep)
    # -- runs
    out["runs"] = _run_sections(rep)
    out["matrix"] = _status_matrix(rep)
    out["criteria_table"] = _criteria_table(rep)
    out["m"] = m
    return out


def _style_caption(rep: Report) -> str:
    parts = []
    if rep.colour_key:
        parts.append(f"Colour: {rep.colour_key} (hue per value; shades tell the runs of one value apart)")
    else:
        parts.append("Colour: run")
    parts.append("line style: the signal (named under each panel); black long-dashed lines: limits; grey bands: "
                 "tolerances beyond the limits; filled areas in a run's colour: where a claim meant to hold "
                 "(expect = \"pass\") went beyond its limit (hatched, between the limit and the signal)."
                 " Expected violations (expect = \"fail\", e.g. an "
                 "unprotected run leaving its envelope) are their claim and are not shaded. Angles are unwrapped "
                 "(no jump at +-180 deg).")
    return "; ".join(parts)


def _signal_caption(fig: Fig) -> str:
    st = getattr(fig, "styles", {})
    if not st:
        return ""
    return "Line style: " + "; ".join(f"{d}: {s}" for s, d in st.items()) + "."


def _run_signals(rep: Report, rec: dict) -> list[str]:
    """The signals of a run's criteria (applied, signal-valued), failing ones first."""
    crit = {c.name: c for c in rep.model.criteria}
    entries = [e for e in rec.get("criteria", []) if e.get("applied") and e["name"] in crit]
    entries.sort(key=lambda e: (e.get("passed") is not False, e["name"]))
    out = []
    for e in entries:
        c = crit[e["name"]]
        for s in c.columns() if c.kind not in ("filter_health",) else []:
            if s not in out:
                out.append(s)
        if c.kind == "plausible" and rec.get("diverged"):
            s = rec["diverged"][0].get("signal")
            if s and s not in out:
                out.append(s)
    return out


def _run_limits(rep: Report, rec: dict) -> dict[str, Limits]:
    lims: dict[str, Limits] = {}
    for c, _e in [(c, e) for c in rep.model.criteria for e in rec.get("criteria", [])
                  if e["name"] == c.name and e.get("applied")]:
        sig = getattr(c, "signal", None)
        if sig:
            for side, lim, tol in criterion_limits(c):
                lims.setdefault(sig, Limits()).add(side, lim, tol)
    return lims


def _maps(rep: Report) -> list[dict]:
    grid = _numeric_grid(rep.records)
    if grid is None:
        return []
    xa, ya = grid
    flat = {r["run_id"]: flat_params(r.get("params") or {}) for r in rep.records}
    xs = sorted({flat[r][xa] for r in flat})
    ys = sorted({flat[r][ya] for r in flat})
    out = []
    items = [("criterion", c.name, c.kind) for c in rep.model.criteria if c.kind not in ("filter_health",)]
    items += [("metric", mm.name, mm.measure) for mm in rep.model.metrics]
    for what, name, kind in items:
        cells: dict[tuple, tuple] = {}
        for r in rep.records:
            if r["status"] == "error":
                continue
            key = (flat[r["run_id"]][xa], flat[r["run_id"]][ya])
            if what == "criterion":
                e = next((e for e in r.get("criteria", []) if e["name"] == name and e.get("applied")), None)
                if e is None or e.get("value") is None:
                    continue
                worse = (e.get("margin") if e.get("margin") is not None else math.inf)
                cand = (worse, e["value"], r["run_id"], e.get("passed"))
                if key not in cells or cand[0] < cells[key][0]:
                    cells[key] = cand
            else:
                v = (r.get("metrics") or {}).get(name)
                if v is None:
                    continue
                sgn = 1.0 if kind == "min" else -1.0   # the worst of a minimum is the lowest, else the highest
                cand = (sgn * v, v, r["run_id"], None)
                if key not in cells or cand[0] < cells[key][0]:
                    cells[key] = cand
        if len(cells) < 4:
            continue
        z = [[cells[(x, y)][1] if (x, y) in cells else None for x in xs] for y in ys]
        ids = [[cells[(x, y)][2] if (x, y) in cells else None for x in xs] for y in ys]
        txt = [[(fmt(cells[(x, y)][1], 3) + ("" if cells[(x, y)][3] is not False else " ✗")) if (x, y) in cells
                else "" for x in xs] for y in ys]
        sig = next((getattr(c, "signal", None) for c in rep.model.criteria if c.name == name), None) \
            if what == "criterion" else next(mm.signal for mm in rep.model.metrics if mm.name == name)
        unit = value_unit(kind, rep.units.get(sig or "", "")) if what == "criterion" else rep.units.get(sig, "")
        title = (f"{name}: worst value per grid point" + (" (✗: the claim failed there)" if what == "criterion"
                                                          else f" ({'lowest' if kind == 'min' else 'highest'})"))
        fig = Fig(title, height=420)
        fig.add({"type": "heatmap", "x": xs, "y": ys, "z": z, "text": txt, "texttemplate": "%{text}",
                 "customdata": ids, "colorscale": "Viridis", "colorbar": {"title": {"text": with_unit("", unit)}},
                 "hovertemplate": f"{rep.short.get(xa, xa)}=%{{x}}<br>{rep.short.get(ya, ya)}=%{{y}}<br>"
                                  "%{z}<extra>%{customdata}</extra>"})
        fig.axis(1, "x")["title"] = {"text": xa}
        fig.axis(1, "y")["title"] = {"text": ya}
        out.append(rep.add_fig(f"map{len(out)}", fig))
    return [{"id": f, "x": xa, "y": ya} for f in out]


def _paths(rep: Report) -> list[str]:
    runs = [r for r in rep.drawn if r["run_id"] in rep.data]
    if not runs:
        return []
    cols = list(rep.data[runs[0]["run_id"]].columns)
    vs = vehicles(cols, rep.units)
    if not vs:
        return []
    out = []
    v3 = [v for v in vs if v["dims"] == 3]
    v2 = [v for v in vs if v["dims"] == 2]
    if v3:
        fig = Fig("Flight paths (3-D): every vehicle of each drawn run", kind="3d")
        for r in runs:
            res = rep.data[r["run_id"]]
            origin = None
            for vi, v in enumerate(v3):
                e, n, u = _enu(res, v, rep.units, origin)
                origin = origin or (e.origin if hasattr(e, "origin") else None)
                t, e, n, u = decimate(np.asarray(res.time, float), e, n, u, buckets=300)
                fig.add({"type": "scatter3d", "mode": "lines", "x": _round(e), "y": _round(n), "z": _round(u),
                         "name": f"{rep.labels[r['run_id']]} · {v['block']}", "legendgroup": r["run_id"],
                         "line": {"width": 4, "color": rep.colour[r["run_id"]], "dash": DASHES[vi % len(DASHES)]}})
                if v.get("terrain") and v["terrain"] in res.columns:
                    ter = np.asarray(res[v["terrain"]], float)[:: max(1, len(res.time) // 300)]
                    ee, nn = e[: len(ter)], n[: len(ter)]
                    k = min(len(ee), len(ter))
                    ter = ter[:k] * (_length_to_m(rep.units.get(v["terrain"], "")) or 1.0)
                    fig.add({"type": "surface", "x": [_round(ee[:k]), _round(ee[:k])],
                             "y": [_round(nn[:k]), _round(nn[:k])], "z": [[0.0] * k, _round(ter)],
                             "showscale": False, "opacity": 0.6, "colorscale": [[0, "#8c6d46"], [1, "#c2a878"]],
                             "name": "terrain", "hoverinfo": "skip"})
        fig.layout3d = {"scene": {"xaxis": {"title": {"text": "east [m]"}}, "yaxis": {"title": {"text": "north [m]"}},
                                  "zaxis": {"title": {"text": "altitude [m]"}}, "aspectmode": "auto"}}
        fig.caption = ("Colour: run; line style: vehicle (" + ", ".join(
            f"{DASHES[i % len(DASHES)]}: {v['block']}" for i, v in enumerate(v3)) + ")." +
            (" Brown: the terrain under the path." if any(v.get("terrain") for v in v3) else ""))
        out.append(rep.add_fig("path3d", fig))
    if v2:
        v0 = v2[0]
        fig = Fig("Flight path over the terrain" if v0.get("terrain") else "Paths", height=460)
        xu, yu = rep.units.get(v0["x"], ""), rep.units.get(v0["y"], "")
        for r in runs:
            res = rep.data[r["run_id"]]
            for vi, v in enumerate(v2):
                if v["x"] not in res.columns:
                    continue
                t, x, y = decimate(np.asarray(res.time, float), res[v["x"]], res[v["y"]])
                fig.add({"type": "scatter", "mode": "lines", "x": _round(x), "y": _round(y),
                         "name": f"{rep.labels[r['run_id']]}" + (f" · {v['block']}" if len(v2) > 1 else ""),
                         "legendgroup": r["run_id"], "meta": r["run_id"],
                         "line": {"width": 1.6, "color": rep.colour[r["run_id"]], "dash": DASHES[vi % len(DASHES)]}})
        ter = v0.get("terrain")
        if ter and rep.units.get(ter) == yu:
            xs_all, zs_all = [], []
            for r in runs:
                res = rep.data[r["run_id"]]
                if ter in res.columns and v0["x"] in res.columns:
                    xs_all.append(np.asarray(res[v0["x"]], float))
                    zs_all.append(np.asarray(res[ter], float))
            if xs_all:
                xx, zz = np.concatenate(xs_all), np.concatenate(zs_all)
                o = np.argsort(xx, kind="stable")
                _, xd, zd = decimate(np.arange(len(o), dtype=float), xx[o], zz[o])
                fig.add({"type": "scatter", "mode": "lines", "x": _round(xd), "y": _round(zd), "fill": "tozeroy",
                         "fillcolor": "rgba(140,109,70,0.45)", "line": {"color": "#8c6d46", "width": 1},
                         "name": f"terrain ({ter})"})
        fig.axis(1, "x")["title"] = {"text": with_unit(v0["x"], xu)}
        fig.axis(1, "y")["title"] = {"text": with_unit(v0["y"], yu)}
        if xu == yu and not ter:
            fig.axis(1, "y")["scaleanchor"] = "x"
        fig.caption = "Colour: run." + (f" Brown: the terrain ({ter}) along the path." if ter else "") + (
            " Line style: vehicle (" + ", ".join(f"{DASHES[i % len(DASHES)]}: {v['block']}" for i, v in enumerate(v2))
            + ")." if len(v2) > 1 else "")
        out.append(rep.add_fig("path2d", fig))
    return out


def _enu(res, v: dict, units: dict, origin):
    """East, north, up in m of a 3-D vehicle (latitude/longitude about the first sample of the run)."""
    if v.get("geo"):
        lat, lon = np.asarray(res[v["y"]], float), np.asarray(res[v["x"]], float)
        lat0, lon0 = origin if origin else (float(lat[0]), float(lon[0]))
        r_e = 6_371_000.0
        n = np.radians(lat - lat0) * r_e
        e = np.radians(lon - lon0) * r_e * math.cos(math.radians(lat0))
        u = np.asarray(res[v["z"]], float) * (0.3048 if v["z"].endswith("-ft") else 1.0)
        return e, n, u
    f = [(_length_to_m(units.get(v[k], "")) or 1.0) for k in ("x", "y", "z")]
    return tuple(np.asarray(res[v[k]], float) * fk for k, fk in zip(("x", "y", "z"), f))


def _swept_numeric(rep: Report) -> list[str]:
    flat = [flat_params(r.get("params") or {}) for r in rep.records]
    keys: list[str] = []
    for f in flat:
        for k, v in f.items():
            if k not in keys and isinstance(v, (int, float)) and not isinstance(v, bool):
                keys.append(k)
    return [k for k in keys if len({f.get(k) for f in flat}) > 1]


def _monte_carlo(rep: Report) -> dict:
    m = rep.model
    rows = []
    hists, scatters = [], []
    params = _swept_numeric(rep)
    flat = {r["run_id"]: flat_params(r.get("params") or {}) for r in rep.records}
    for c in m.criteria:
        entries = [(r, e) for r in rep.records for e in r.get("criteria", [])
                   if e["name"] == c.name and e.get("applied") and r["status"] != "error"]
        judged = [(r, e) for r, e in entries if e.get("passed") is not None]
        fails = sum(1 for _, e in judged if e.get("passed") is False)
        lo, hi = failure_interval(fails, len(judged))
        rows.append({"name": c.name, "n": len(judged), "fails": fails, "rate": fails / len(judged) if judged else None,
                     "lo": lo if judged else None, "hi": hi if judged else None})
        vals = [(r, e) for r, e in judged if e.get("value") is not None]
        if len(vals) < 3:
            continue
        unit = value_unit(c.kind, rep.units.get(getattr(c, "signal", None) or "", ""))
        fig = Fig(f"{c.name}: distribution of the value over {len(vals)} runs", height=320)
        kinds = (("held", STATUS_COLOURS["passed"], lambda e: e.get("passed") and not e.get("within_tolerance")),
                 ("held within tolerance", STATUS_COLOURS["passed_within_tolerance"],
                  lambda e: e.get("passed") and e.get("within_tolerance")),
                 ("failed", STATUS_COLOURS["failed"], lambda e: e.get("passed") is False))
        for word, colour, pick in kinds:
            v = [e["value"] for _, e in vals if pick(e)]
            if v:
                fig.add({"type": "histogram", "x": _round(np.asarray(v, float)), "name": f"claim {word}",
                         "marker": {"color": colour}, "opacity": 0.85, "nbinsx": min(60, max(10, len(vals) // 8))})
        fig.layout["barmode"] = "stack"
        _vlines(fig, c)
        fig.axis(1, "x")["title"] = {"text": with_unit(f"{c.name} value", unit)}
        fig.axis(1, "y")["title"] = {"text": "runs [count]"}
        tol = float(getattr(c, "tolerance", 0.0) or 0.0) if c.kind in ("max", "min") else 0.0
        fig.caption = (("Black long-dashed: the limit" + ("; grey band: its tolerance." if tol else "."))
                       if criterion_limits(c) or c.kind == "time_outside" else "")
        hists.append(rep.add_fig(f"mch{len(hists)}", fig))
        if params:
            fig = Fig(f"{c.name} against the swept parameters", cols=len(params), share_x=False, height=320)
            for k, p in enumerate(params, start=1):
                for st in STATUS_COLOURS:
                    pts = [(flat[r["run_id"]].get(p), e["value"], r["run_id"]) for r, e in vals if r["status"] == st]
                    if not pts:
                        continue
                    fig.add({"type": "scattergl" if len(vals) > 400 else "scatter", "mode": "markers",
                             "x": [p_[0] for p_ in pts], "y": _round(np.asarray([p_[1] for p_ in pts], float)),
                             "customdata": [p_[2] for p_ in pts], "name": STATUS_WORDS[st], "legendgroup": st,
                             "showlegend": k == 1, "marker": {"color": STATUS_COLOURS[st], "size": 5},
                             "hovertemplate": "%{x}, %{y}<extra>%{customdata}</extra>"}, k)
                fig.axis(k, "x")["title"] = {"text": rep.short.get(p, p) if p in rep.short else p}
            fig.axis(1, "y")["title"] = {"text": with_unit(c.name, unit)}
            fig.caption = "Colour: the run's status; a point links to its run."
            scatters.append(rep.add_fig(f"mcs{len(scatters)}", fig))
    envs = []
    sigs = list(dict.fromkeys([s for p in rep.panels for s in p.signals]))
    for s in sigs:
        fig = _envelope(rep, s)
        if fig is not None:
            envs.append(rep.add_fig(f"env{len(envs)}", fig))
    return {"rows": rows, "hists": hists, "scatters": scatters, "envelopes": envs}


def _vlines(fig: Fig, c) -> None:
    """The limit of a criterion's value (and its tolerance band) on a histogram of the values."""
    # the value of a max criterion is the maximum (of |x| with absolute = true): only its upper limit applies
    lims = [(lim, tol if side == "upper" else -tol) for side, lim, tol in criterion_limits(c)[:1]] \
        if c.kind in ("max", "min") else ([(c.allowed, 0.0)] if c.kind == "time_outside" else [])
    for lim, tol in lims:
        fig.shapes.append({"type": "line", "yref": "y domain", "y0": 0, "y1": 1, "xref": "x", "x0": lim, "x1": lim,
                           "line": {"color": LIMIT_COLOUR, "dash": "longdash", "width": 1.2}})
        if tol:
            fig.shapes.append({"type": "rect", "yref": "y domain", "y0": 0, "y1": 1, "xref": "x", "x0": lim,
                               "x1": lim + tol, "fillcolor": "rgba(0,0,0,0.10)", "line": {"width": 0},
                               "layer": "below"})


def _envelope(rep: Report, sig: str) -> Fig | None:
    """Monte Carlo envelope of a signal from the profiles every run keeps in run.json (no time series read)."""
    prof = [r["profiles"] for r in rep.records
            if r["status"] != "error" and sig in (r.get("profiles") or {}).get("signals", {})]
    if len(prof) < 3:
        return None
    unit = rep.units.get(sig, "")
    t = np.linspace(*prof[0]["time"], len(prof[0]["signals"][sig]))
    Y = np.array([continuous(np.array([np.nan if v is None else v for v in p["signals"][sig]], float), unit)
                  for p in prof if len(p["signals"][sig]) == len(t)], float)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, med, hi = np.nanmin(Y, 0), np.nanmedian(Y, 0), np.nanmax(Y, 0)
            p5, p95 = np.nanpercentile(Y, 5, 0), np.nanpercentile(Y, 95, 0)
    fig = Fig(f"Monte Carlo envelope: {sig} ({len(Y)} runs)", height=340)
    tt = _round(t, 7)
    for a, b, name, alpha in ((lo, hi, "min-max", 0.15), (p5, p95, "5-95 %", 0.3)):
        fig.add({"type": "scatter", "x": tt, "y": _round(a), "mode": "lines", "line": {"width": 0},
                 "showlegend": False, "hoverinfo": "skip"})
        fig.add({"type": "scatter", "x": tt, "y": _round(b), "mode": "lines", "line": {"width": 0},
                 "fill": "tonexty", "fillcolor": f"rgba(31,119,180,{alpha})", "name": name})
    fig.add({"type": "scatter", "x": tt, "y": _round(med), "mode": "lines", "name": "median",
             "line": {"color": "#1f77b4"}})
    for p in rep.panels:
        if sig in p.limits:
            rep._limit_shapes(fig, 1, p.limits[sig])
            break
    fig.axis(1, "x")["title"] = {"text": "time [s]"}
    fig.axis(1, "y")["title"] = {"text": with_unit(sig, unit)}
    fig.caption = ("Blue: median line, 5-95 % band (darker) and min-max band (lighter) over the runs, from the "
                   "profiles of run.json (200 points per run); black long-dashed: limits.")
    return fig


FILTER_HEADERS = (
    ("fraction_active", "share of steps active", "%", 100.0),
    ("activation_episodes", "activations", "count", 1.0),
    ("min_h", "lowest barrier value h", None, 1.0),
    ("max_deviation", "largest command change |u - u*|", "u", 1.0),
    ("mean_deviation", "mean command change |u - u*|", "u", 1.0),
    ("infeasible_steps", "infeasible", "steps", 1.0),
    ("solver_failure_steps", "solver failures", "steps", 1.0),
    ("fallback_steps", "fallback", "steps", 1.0),
    ("parked_steps", "parked at a bound", "steps", 1.0),
    ("clipped_steps", "clipped to the bounds", "steps", 1.0),
    ("solve_time_p50", "solve time, median", "µs", 1e6),
    ("solve_time_p99", "solve time, 99th percentile", "µs", 1e6),
)


def _filter_units(rep: Report, f: str) -> dict[str, str]:
    cols = rep.filter_cols.get(f, {})
    hu = {rep.units.get(c, "") for c in _as_list(cols.get("h"))}
    uu = {rep.units.get(c, "") for c in _as_list(cols.get("u"))}
    return {"h": hu.pop() if len(hu) == 1 else "", "u": uu.pop() if len(uu) == 1 else ""}


def _filter_table(rep: Report) -> dict | None:
    rows = [(r, f, st) for r in rep.order for f, st in sorted((r.get("filters") or {}).items())]
    if not rows:
        return None
    fnames = sorted({f for _, f, _ in rows})
    fu = {f: _filter_units(rep, f) for f in fnames}
    one = len(fnames) == 1
    headers = []
    for _key, words, unit, _ in FILTER_HEADERS:
        if unit is None or unit == "u":
            u = fu[fnames[0]]["h" if unit is None else "u"] if one else ""
            headers.append(with_unit(words, u or ("signal unit" if not one else "")))
        else:
            headers.append(with_unit(words, unit))
    body = []
    for r, f, st in rows:
        if st.get("error"):
            body.append({"rec": r, "filter": f, "error": st["error"]})
            continue
        cells = []
        for key, _w, _u, scale in FILTER_HEADERS:
            v = st.get(key)
            bad = key in ("infeasible_steps", "solver_failure_steps", "fallback_steps") and bool(v)
            cells.append((fmt(v * scale if isinstance(v, (int, float)) and scale != 1.0 else v), bad))
        body.append({"rec": r, "filter": f, "cells": cells, "engine": st.get("engine") or "",
                     "reason": st.get("engine_reason") or "", "health": st.get("health") or ""})
    return {"headers": headers, "rows": body}


def _acceptance(rep: Report) -> dict | None:
    """The pilot-acceptance section (issue 14, :mod:`testbed.metrics.intervention`): per filter its activation rate
    over the runs with its Wilson interval (the nuisance rate over normal operations), and the per-run columns."""
    from testbed.metrics.intervention import INTERVENTION_STATS, activation_rate

    rows = [(r, f, st) for r in rep.order for f, st in sorted((r.get("filters") or {}).items())
            if not st.get("error")]
    names = sorted({f for _, f, _ in rows})
    rates = [a for a in (activation_rate(rep.records, f) for f in names) if a is not None]
    if not rates:
        return None
    comp = sorted({k for _, _, st in rows for k in st if k.startswith(("max_dev.", "jerk_max."))},
                  key=lambda k: (not k.startswith("max_dev."), k))
    return {"rates": rates, "columns": list(INTERVENTION_STATS) + comp, "rows": rows}


def _criteria_table(rep: Report) -> dict:
    crit = rep.model.criteria
    heads = []
    for c in crit:
        sig = getattr(c, "signal", None) or ""
        unit = value_unit(c.kind, rep.units.get(sig, ""))
        heads.append({"name": c.name, "unit": unit, "what": _criterion_words(c, rep.units.get(sig, ""))})
    rows = []
    for r in rep.order:
        cells = {e["name"]: e for e in r.get("criteria", [])}
        rows.append({"rec": r, "label": rep.labels[r["run_id"]], "cells": [cells.get(c.name) for c in crit]})
    return {"heads": heads, "rows": rows}


def _criterion_words(c, unit: str) -> str:
    """A criterion in plain words with its unit (the column header's tooltip and the run sections)."""
    sig = getattr(c, "signal", None)
    tol = getattr(c, "tolerance", 0.0) or 0.0
    t = f" (tolerance {fmt(tol)} {unit})".replace(" )", ")") if tol else ""
    exp = "; expected to fail" if c.expect == "fail" else ""
    if c.kind == "max":
        return f"max{' |x|' if getattr(c, 'absolute', False) else ''} of {sig} <= {fmt(c.limit)} {unit}{t}{exp}"
    if c.kind == "min":
        return f"min of {sig} >= {fmt(c.limit)} {unit}{t}{exp}"
    if c.kind == "time_outside":
        return (f"time of {sig} outside [{fmt(c.lower)}, {fmt(c.upper)}] {unit}{t} <= {fmt(c.allowed)} s{exp}")
    if c.kind == "filter_health":
        return f"filter {c.filter} feasible, no fallback, not parked{exp}"
    if c.kind == "plausible":
        return f"{sig or 'every signal'} within its plausible range{exp}"
    return f"{c.kind} of {sig}{exp}"


def _status_matrix(rep: Report) -> dict:
    """Runs laid out by the swept parameters that label them: rows by the first, columns by the others (grid and
    zip keys); Monte Carlo draws of one point share a cell, one square each."""
    keys = [k for k in rep.label_keys]
    flat = {r["run_id"]: flat_params(r.get("params") or {}) for r in rep.records}
    drawn_keys = set()
    if rep.model.sweep.monte_carlo is not None:
        drawn_keys = {k for k in rep.model.sweep.monte_carlo.draws}
    keys = [k for k in keys if not any(k == d or k.startswith(d + ".") for d in drawn_keys)]
    row_key = keys[0] if keys else None
    col_keys = keys[1:]

    def val(r, k):
        return _value_text(flat[r["run_id"]].get(k))

    recs = sorted(rep.records, key=lambda r: r["index"])
    row_vals = list(dict.fromkeys(val(r, row_key) for r in recs)) if row_key else [""]
    col_vals = list(dict.fromkeys(", ".join(f"{rep.short[k]}={val(r, k)}" for k in col_keys) for r in recs)) \
        if col_keys else [""]
    cells: dict[tuple, list] = {}
    for r in recs:
        rv = val(r, row_key) if row_key else ""
        cv = ", ".join(f"{rep.short[k]}={val(r, k)}" for k in col_keys) if col_keys else ""
        cells.setdefault((rv, cv), []).append(r)
    return {"row_key": rep.short.get(row_key, "") if row_key else "", "rows": row_vals, "cols": col_vals,
            "cells": cells, "many": max((len(v) for v in cells.values()), default=0) > 1}


def _run_sections(rep: Report) -> list[dict]:
    out = []
    fig_runs = {r["run_id"] for r in rep.drawn if r["run_id"] in rep.data}
    for r in sorted(rep.records, key=lambda r: r["index"]):
        rid = r["run_id"]
        sec = {"rec": r, "label": rep.labels[rid], "figs": [], "twin": rep.twins.get(rid),
               "params": [(k, _value_text(v, 10)) for k, v in (r.get("params") or {}).items()],
               "series": _series_path(rep.out_dir, rid), "drawn": rid in fig_runs}
        crit = {c.name: c for c in rep.model.criteria}
        sec["criteria"] = []
        for e in r.get("criteria", []):
            c = crit.get(e["name"])
            sig = e.get("signal") or ""
            unit = value_unit(e.get("kind", ""), rep.units.get(sig, ""))
            what = _criterion_words(c, rep.units.get(sig, "")) if c is not None else e["name"]
            sec["criteria"].append({"e": e, "unit": unit, "sunit": rep.units.get(sig, ""), "what": what})
        sec["filters"] = []
        for f, st in sorted((r.get("filters") or {}).items()):
            sec["filters"].append((f, st))
        if rid in fig_runs:
            sigs = _run_signals(rep, r)
            tw = rep.twins.get(rid)
            twins = {rid: tw} if tw and tw in rep.data else None
            fig = rep.time_figure(f"{rep.labels[rid]}: the signals of its criteria", sigs, [r], _run_limits(rep, r),
                                  twin_of=twins)
            if fig is not None:
                fig.caption = _signal_caption(fig) + (f" Grey: the twin {rep.labels[tw]}." if twins else "")
                sec["figs"].append(rep.add_fig(f"run{r['index']}c", fig))
            for f in sorted(r.get("filters") or {}):
                ff = _filter_figure(rep, r, f)
                if ff is not None:
                    sec["figs"].append(rep.add_fig(f"run{r['index']}f{f}", ff))
        out.append(sec)
    return out


_STATUS_TICKS = {"tickvals": [0, 1, 2, 3], "ticktext": ["inactive", "active", "infeasible", "solver failure"],
                 "range": [-0.3, 3.3]}


def _filter_figure(rep: Report, rec: dict, f: str) -> Fig | None:
    """The filter's status over time, the command change |u - u*| per command, and its barrier values."""
    cols = rep.filter_cols.get(f) or {}
    res = rep.data.get(rec["run_id"])
    if res is None:
        return None
    status = cols.get("status") if cols.get("status") in res.columns else None
    u, un = _as_list(cols.get("u")), _as_list(cols.get("u_nom"))
    dev = [(a, b) for a, b in zip(u, un) if a in res.columns and b in res.columns]
    hs = [h for h in _as_list(cols.get("h")) if h in res.columns]
    hgroups = _axis_groups(hs, rep.units, {})
    nrows = (1 if status else 0) + (1 if dev else 0) + len(hgroups)
    if nrows == 0:
        return None
    fig = Fig(f"{rep.labels[rec['run_id']]}: filter {f}", rows=nrows)
    k = 1
    t = np.asarray(res.time, float)
    colour = rep.colour[rec["run_id"]]
    if status:
        tt, ss = decimate(t, res[status])
        fig.add({"type": "scatter", "mode": "lines", "x": _round(tt, 7), "y": _round(ss), "name": "status",
                 "line": {"shape": "hv", "color": colour, "width": 1.5}}, k)
        fig.axis(k, "y").update(_STATUS_TICKS, title={"text": "status"})
        act = np.asarray(res[status], float) > 0.5
        for a, b in _intervals(t, act)[:200]:
            xr, _ = fig.ax(k)
            fig.shapes.append({"type": "rect", "xref": xr, "x0": a, "x1": b, "yref": f"y{'' if k == 1 else k} domain",
                               "y0": 0, "y1": 1, "fillcolor": _rgba(colour, 0.12), "line": {"width": 0},
                               "layer": "below"})
        k += 1
    if dev:
        unit = {rep.units.get(a, "") for a, _ in dev}
        for i, (a, b) in enumerate(dev):
            d = np.abs(np.asarray(res[a], float) - np.asarray(res[b], float))
            tt, dd = decimate(t, d)
            fig.add({"type": "scatter", "mode": "lines", "x": _round(tt, 7), "y": _round(dd),
                     "name": f"|{a} - {b}|", "line": {"color": colour, "width": 1.4, "dash": DASHES[i % 4]}}, k)
        fig.axis(k, "y")["title"] = {"text": with_unit("|u - u*|", unit.pop() if len(unit) == 1 else "")}
        k += 1
    for g in hgroups:
        for i, h in enumerate(g):
            ref = rep.series_ref(rec["run_id"], h)
            fig.add({"type": "scatter", "mode": "lines", "x": ref[0], "y": ref[1], "name": h,
                     "line": {"color": colour, "width": 1.4, "dash": DASHES[i % 4]}}, k)
        fig.hline(k, 0.0)
        fig.axis(k, "y")["title"] = {"text": with_unit(g[0].split(".", 1)[-1] if len(g) == 1 else "h",
                                                       rep.units.get(g[0], ""))}
        k += 1
    fig.axis(nrows, "x")["title"] = {"text": "time [s]"}
    fig.caption = ("Status: 0 inactive (u = u*), 1 active (u changed), 2 infeasible, 3 solver failure; shaded: the "
                   "steps the filter was active. |u - u*|: how far the applied command is from the nominal one. "
                   "Barrier values h: safe where h >= 0 (black long-dashed: 0); in the unit of the barrier's "
                   "expression (recorded without one where the axis names none).")
    return fig


# ------------------------------------------------------------------------------------------------------------
# the page
# ------------------------------------------------------------------------------------------------------------

def _js(obj) -> str:
    """JSON for a <script> element: <, > and & escaped, so that no value (a swept label "<!--<script>", a
    "</script>") can end the element, open a comment or an entity; the parsed data are unchanged."""
    return json.dumps(obj).replace("&", "\\u0026").replace("<", "\\u003c").replace(">", "\\u003e")


def _packed(text: str) -> str:
    """gzip + base64 of a text, inflated in the browser by DecompressionStream."""
    return base64.b64encode(gzip.compress(text.encode(), 9, mtime=0)).decode("ascii")


@lru_cache(maxsize=1)
def _plotly_packed() -> tuple[str, str]:
    import plotly
    from plotly.offline import get_plotlyjs

    return _packed(get_plotlyjs()), plotly.__version__


def payload(rep: Report) -> dict:
    """The data the page's script reads: every figure and the arrays they share.

    Parameters
    ----------
    rep : Report
        The report, its sections built.

    Returns
    -------
    dict
        ``{"figs": {id: plotly figure}, "arrays": {key: list}}``.
    """
    return {"figs": rep.figs, "arrays": rep.store.arrays}


def embedded_data(text: str) -> dict:
    """Read back the figures and arrays embedded in a report.html.

    Parameters
    ----------
    text : str
        The page's HTML.

    Returns
    -------
    dict
        ``{"figs": {id: plotly figure}, "arrays": {key: list}}``; a trace's ``"@key"`` stands for ``arrays[key]``.
    """
    b64 = text.split('<script id="data-gz" type="application/octet-stream">', 1)[1].split("</script>", 1)[0]
    return json.loads(gzip.decompress(base64.b64decode(b64)))


def build_report(out_dir: Path, info: dict, model, records: list[dict]) -> tuple[Report, dict]:
    """Compute the report's content and sections.

    Parameters
    ----------
    out_dir : pathlib.Path
        The results folder.
    info : dict
        The contents of ``campaign.json``.
    model : testbed.campaign.schema.CampaignFile
        The campaign's validated model.
    records : list of dict
        The runs' records.

    Returns
    -------
    tuple
        ``(Report, sections)``, the sections as :func:`build_sections` returns them.
    """
    rep = Report(out_dir, info, model, records)
    return rep, build_sections(rep)


def build_report_html(out_dir: Path, campaign_info: dict, model, records: list[dict]) -> str:
    """Render the self-contained report page (plotly.js and the data inlined, gzip + base64).

    Parameters
    ----------
    out_dir : pathlib.Path or str
        The results folder.
    campaign_info : dict
        The contents of ``campaign.json``.
    model : testbed.campaign.schema.CampaignFile
        The campaign's validated model.
    records : list of dict
        The runs' records.

    Returns
    -------
    str
        The HTML of ``report.html``.
    """
    from jinja2 import Environment, PackageLoader

    rep, sec = build_report(Path(out_dir), campaign_info, model, records)
    env = Environment(loader=PackageLoader("testbed.campaign", "templates"), autoescape=True)
    env.filters["num"] = fmt
    plotly_b64, plotly_version = _plotly_packed()
    text = env.get_template("report.html.j2").render(
        info=campaign_info, model=model, rep=rep, sec=sec, words=STATUS_WORDS, colours=STATUS_COLOURS,
        data_b64=_packed(_js(payload(rep))), plotly_b64=plotly_b64, plotly_version=plotly_version,
        errors=[r for r in rep.order if r["status"] == "error"])
    # the blank lines the template's tags leave (a large campaign's run sections are most of the page)
    return re.sub(r"\n[ \t]*(?:\n[ \t]*)+", "\n", text)


def load_records(out_dir: Path) -> tuple[dict, list[dict]]:
    """Read a results folder's ``campaign.json`` and the ``run.json`` of each run (without its resolved ``spec``).

    Parameters
    ----------
    out_dir : pathlib.Path
        The results folder.

    Returns
    -------
    tuple
        ``(info, records)``: the campaign's info and the records of the runs whose ``run.json`` exists.

    Raises
    ------
    ConfigurationError
        When the folder has no ``campaign.json``.
    """
    from testbed.core.errors import ConfigurationError

    info_path = out_dir / "campaign.json"
    if not info_path.is_file():
        raise ConfigurationError(f"{str(out_dir)!r} is not a campaign results folder (no campaign.json)")
    info = json.loads(info_path.read_text())
    records = []
    for r in info["runs"]:
        p = out_dir / "runs" / r["run_id"] / "run.json"
        if p.is_file():
            rec = json.loads(p.read_text())
            rec.pop("spec", None)  # the resolved config of every run is not needed, and costs memory
            records.append(rec)
    return info, records


def load_model(info: dict, campaign=None):
    """The campaign model of a results folder.

    Parameters
    ----------
    info : dict
        The contents of ``campaign.json``; its ``source`` is validated again, relative paths against the folder of
        its ``file``.
    campaign : Campaign, optional
        A loaded campaign: its model is used as it is.

    Returns
    -------
    testbed.campaign.schema.CampaignFile
        The validated model.
    """
    from testbed.campaign.schema import CampaignFile

    if campaign is not None:
        return campaign.model
    base_dir = str(Path(info.get("file", ".")).resolve().parent)
    return CampaignFile.model_validate(info["source"], context={"base_dir": base_dir})


def write_report(out_dir: str | Path, campaign=None) -> Path:
    """(Re)build ``report.html`` from the files in a results folder.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The results folder.
    campaign : Campaign, optional
        The loaded campaign; by default its model is read back from ``campaign.json``.

    Returns
    -------
    pathlib.Path
        The path of the written ``report.html``.
    """
    out_dir = Path(out_dir)
    info, records = load_records(out_dir)
    model = load_model(info, campaign)
    text = build_report_html(out_dir, info, model, records)
    path = out_dir / "report.html"
    path.write_text(text)
    return path
