"""Playback of recorded inputs: columns of a CSV file as functions of time (``kind = "csv"``).

A pilot's recorded stick, a flight-test input or a run's own ``timeseries.csv`` plays back into a diagram as a
source; its switching edges follow the rule of :mod:`testbed.blocks.sources` (``TIME_TOL``).
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from testbed.blocks.sources import TIME_TOL, Source, _finite
from testbed.core.block import Getter, Port, PythonBlock
from testbed.core.errors import ConfigurationError


def _split_header(name: str) -> tuple[str, str]:
    """``"alpha [deg]"`` -> ``("alpha", "deg")``; ``"alpha"`` -> ``("alpha", "")``."""
    name = name.strip()
    if name.endswith("]") and " [" in name:
        base, _, unit = name.rpartition(" [")
        return base.strip(), unit[:-1].strip()
    return name, ""


class CsvSource(Source):
    """Play back columns of a CSV file as functions of time.

    The file has a header row and one row per sample; column names may carry a
    unit in brackets, ``"elevator [deg]"`` (the format written by
    :meth:`SimulationResult.to_csv`).  Times must not decrease.  A time that
    repeats is a jump (the FMI convention for a discontinuity): the value
    before it is the left limit, and the last row of that time holds from that
    time on (reached at ``t >= t_jump - TIME_TOL``, the rule of every switching
    edge).  Before the first sample the first value is held, after the last
    sample the last value.

    Interpolation between samples ``t_i <= t < t_{i+1}``:

    * ``"linear"``: ``y = y_i + (y_{i+1} - y_i) (t - t_i) / (t_{i+1} - t_i)``;
    * ``"zoh"`` (zero-order hold): ``y = y_i``, switching to ``y_{i+1}`` at
      ``t >= t_{i+1} - TIME_TOL``.

    Parameters
    ----------
    name : str
        Block name.
    path : str or Path
        The CSV file (comma separated).
    column : str or sequence of str, optional
        A single column name: the block has the usual one output ``y``.  A
        sequence of names, or ``None`` for every column but the time column:
        one output per column, named after it.  Names are matched without the
        bracketed unit.
    time_column : str
        Name of the time column (in seconds).
    unit : str or mapping, optional
        Output unit (one string for all, or per column name).  Default: the
        unit in the header, or ``""``.  A given unit that contradicts the
        header's is an error.
    interpolation : {"linear", "zoh"}
        Interpolation between samples.
    time_offset : float
        Shift in s: output at ``t`` is the file's value at ``t - time_offset``.
    quote_contents : bool
        Whether error messages may quote the file's header and cells (a campaign sets it false for a file
        outside its folder: it may be anything its user can read).

    Notes
    -----
    With several columns, :meth:`value` and :meth:`sample` give the first
    one; :meth:`column_value` any of them.  Interpolation finds the interval
    by bisection (``O(log n)`` per evaluation, no state).
    """

    def __init__(self, name: str, path: str | Path, column: str | Sequence[str] | None = None, *,
                 time_column: str = "time", unit: str | Mapping[str, str] | None = None,
                 interpolation: str = "linear", time_offset: float = 0.0,
                 step_size: float | None = None, quote_contents: bool = True) -> None:
        self.path = Path(path)
        self._quote = bool(quote_contents)
        if interpolation not in ("linear", "zoh"):
            raise ConfigurationError(
                f"source {name!r}: interpolation must be 'linear' or 'zoh', got {interpolation!r}"
            )
        self.interpolation = interpolation
        self.time_offset = _finite(name, "time_offset", time_offset)
        header, rows = self._read(name)
        names = [_split_header(h) for h in header]
        index = {n: i for i, (n, _) in enumerate(names)}
        if len(index) != len(names):
            dup = sorted({n for n, _ in names if [m for m, _ in names].count(n) > 1})
            raise ConfigurationError(f"CSV file {self.path}: duplicate column names {self._q(dup)}")
        if time_column not in index:
            raise ConfigurationError(
                f"CSV file {self.path}: no time column {time_column!r}; columns are {self._q([n for n, _ in names])}"
            )
        it = index[time_column]
        single = isinstance(column, str)
        wanted = [column] if single else ([n for n, _ in names if n != time_column] if column is None
                                          else list(column))
        if not wanted:
            raise ConfigurationError(f"CSV file {self.path}: no value column besides {time_column!r}")
        missing = [c for c in wanted if c not in index]
        if missing:
            raise ConfigurationError(
                f"CSV file {self.path}: no column {missing[0]!r}; columns are {self._q([n for n, _ in names])}"
            )
        units = []
        for c in wanted:
            file_unit = names[index[c]][1]
            given = unit.get(c) if isinstance(unit, Mapping) else unit
            if given is not None and file_unit and given != file_unit:
                raise ConfigurationError(
                    f"CSV file {self.path}: column {c!r} is in {file_unit!r} but unit {given!r} was given"
                )
            units.append(given if given is not None else file_unit)

        table = self._numbers(rows, [it] + [index[c] for c in wanted], [time_column] + wanted)
        t = table[:, 0]
        bad = np.flatnonzero(np.diff(t) < 0.0)
        if bad.size:
            i = int(bad[0])
            raise ConfigurationError(
                f"CSV file {self.path}: time column {time_column!r} decreases at data rows "
                f"{i + 1} and {i + 2} (t = {t[i]!r} then {t[i + 1]!r}); times must not decrease (a repeated "
                "time is a jump)"
            )
        self.columns = tuple(wanted)
        self.times = t + self.time_offset
        self.values = table[:, 1:]
        if single:
            super().__init__(name, units[0], step_size=step_size)
        else:
            PythonBlock.__init__(self, name, (), [Port(c, u) for c, u in zip(wanted, units)],
                                 feedthrough=False, step_size=step_size)
            self.unit = units[0] if len(set(units)) == 1 else ""
        self._fns = [self._column_function(j) for j in range(len(wanted))]
        self._vector = self._vector_function()
        self._set_function(self._fns[0])

    # -- reading -----------------------------------------------------------
    def _q(self, content) -> str:
        """File content for a message, unless the file is not the user's own (``quote_contents=False``)."""
        if self._quote:
            return repr(content)
        n = len(content) if isinstance(content, list) else 1
        return f"<{n} item(s), not shown: the file lies outside the campaign folder>"

    def _read(self, name: str) -> tuple[list[str], list[list[str]]]:
        if not self.path.is_file():
            raise ConfigurationError(f"source {name!r}: CSV file {self.path} does not exist")
        with self.path.open(newline="") as fh:
            reader = csv.reader(fh)
            try:
                header = next(reader)
            except StopIteration:
                raise ConfigurationError(f"CSV file {self.path} is empty (no header row)") from None
            rows = [r for r in reader if r and any(x.strip() for x in r)]
        if not rows:
            raise ConfigurationError(f"CSV file {self.path} has a header but no data rows")
        return header, rows

    def _numbers(self, rows: list[list[str]], cols: list[int], labels: list[str]) -> np.ndarray:
        out = np.empty((len(rows), len(cols)))
        for i, r in enumerate(rows):
            for j, (c, lab) in enumerate(zip(cols, labels)):
                try:
                    v = float(r[c])
                except IndexError:
                    raise ConfigurationError(
                        f"CSV file {self.path}: data row {i + 1} has {len(r)} fields, no value for {lab!r}"
                    ) from None
                except ValueError:
                    raise ConfigurationError(
                        f"CSV file {self.path}: column {lab!r}, data row {i + 1}: {self._q(r[c])} is not a number"
                    ) from None
                if not math.isfinite(v):
                    raise ConfigurationError(f"CSV file {self.path}: column {lab!r}, data row {i + 1} is {v}")
                out[i, j] = v
        return out

    # -- evaluation --------------------------------------------------------
    def _jumps(self) -> list[int]:
        """``jump[i + 1]``, for the gap after row ``i`` (``i = -1``: before the first row): the last row of the
        next time when that time repeats (a jump), else -1."""
        ts = self.times.tolist()
        n = len(ts)
        last = list(range(n))  # the last row with the same time
        for i in range(n - 2, -1, -1):
            if ts[i + 1] == ts[i]:
                last[i] = last[i + 1]
        return [last[i + 1] if i + 1 < n and last[i + 1] != i + 1 else -1 for i in range(-1, n)]

    def _column_function(self, j: int) -> Callable[[float], float]:
        ts = self.times.tolist()
        ys = self.values[:, j].tolist()
        t_first, t_last, y_first, y_last = ts[0], ts[-1], ys[0], ys[-1]
        br = bisect.bisect_right
        if self.interpolation == "zoh" or len(ts) == 1:
            # bisect_right lands on the last row of a repeated time: the value after the jump
            tz = [x - TIME_TOL for x in ts]
            tz_first, tz_last = tz[0], tz[-1]

            def fn(t: float) -> float:
                if t < tz_first:
                    return y_first
                if t >= tz_last:
                    return y_last
                return ys[br(tz, t) - 1]
            return fn
        slopes = [(ys[i + 1] - ys[i]) / (ts[i + 1] - ts[i]) if ts[i + 1] > ts[i] else 0.0
                  for i in range(len(ts) - 1)]
        jump = self._jumps()  # jump[i + 1]: after row i (jump[0]: before the first row)
        if max(jump) < 0:
            def fn(t: float) -> float:
                if t <= t_first:
                    return y_first
                if t >= t_last:
                    return y_last
                i = br(ts, t) - 1
                return ys[i] + slopes[i] * (t - ts[i])
            return fn
        n = len(ts)

        def fn(t: float) -> float:
            i = br(ts, t) - 1
            k = jump[i + 1]
            if k >= 0 and t >= ts[k] - TIME_TOL:
                return ys[k]  # a jump within TIME_TOL ahead: its value after
            if i < 0:
                return y_first
            if i >= n - 1:
                return y_last
            return ys[i] + slopes[i] * (t - ts[i])
        return fn

    def _vector_function(self) -> Callable[[float], list[float]]:
        """All columns at once (one search for the interval)."""
        ts = self.times.tolist()
        rows = self.values.tolist()
        first, last = rows[0], rows[-1]
        br = bisect.bisect_right
        if self.interpolation == "zoh" or len(ts) == 1:
            tz = [x - TIME_TOL for x in ts]
            tz_first, tz_last = tz[0], tz[-1]

            def vec(t: float) -> list[float]:
                if t < tz_first:
                    return first
                if t >= tz_last:
                    return last
                return rows[br(tz, t) - 1]
            return vec
        n = len(ts)
        dt = [ts[i + 1] - ts[i] for i in range(n - 1)]
        jump = self._jumps()

        def vec(t: float) -> list[float]:
            i = br(ts, t) - 1
            k = jump[i + 1]
            if k >= 0 and t >= ts[k] - TIME_TOL:
                return rows[k]
            if i < 0 or t <= ts[0]:
                return first
            if i >= n - 1:
                return last
            a = (t - ts[i]) / dt[i]
            r0, r1 = rows[i], rows[i + 1]
            return [y0 + a * (y1 - y0) for y0, y1 in zip(r0, r1)]
        return vec

    def column_value(self, column: str, t: float) -> float:
        """Value of ``column`` at time ``t``.

        Parameters
        ----------
        column : str
            A column of the file.
        t : float
            Time [s].

        Returns
        -------
        float
            In the column's unit.
        """
        try:
            j = self.columns.index(column)
        except ValueError:
            raise ConfigurationError(f"source {self.name!r} plays {list(self.columns)}, not {column!r}") from None
        return self._fns[j](t)

    def outputs_at(self, t: float, u: list[float]) -> Sequence[float]:
        return self._vector(t)

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        n = len(self.columns)
        if which == tuple(range(n)):
            if n == 1:
                fn = self._fns[0]
                return lambda t: (fn(t),)
            vec = self._vector
            return lambda t: vec(t)
        fns = [self._fns[j] for j in which]
        return lambda t: [f(t) for f in fns]
