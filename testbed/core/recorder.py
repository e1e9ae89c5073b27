"""Where the master puts the samples of a run: in memory, or streamed to files in fixed-size chunks.

:class:`MemoryRecorder` keeps every sample (the default of :class:`~testbed.core.Simulator`, what an
interactive user wants).  :class:`FileRecorder` writes them to CSV or Parquet as the run goes, ``chunk``
rows at a time, so that the memory of a run does not grow with its length: an hour of F-16 at 120 Hz is
432 000 rows, which stay on disk.  Its result, :class:`FileResult`, reads a column from the file when a
criterion asks for it.

Both CSV and Parquet files hold ``time [s]`` first and then one column per recorded signal, named
``"block.port [unit]"`` (the unit omitted when empty); CSV numbers have 17 significant digits, so a
value read back is the value recorded, bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.core.result import SimulationResult

#: result formats a campaign can write
FORMATS = ("csv", "parquet")


def header(columns: Sequence[str], units: Sequence[str]) -> list[str]:
    return ["time [s]"] + [f"{c} [{u}]" if u else c for c, u in zip(columns, units)]


def split_header(names: Sequence[str]) -> tuple[list[str], list[str]]:
    cols, units = [], []
    for h in names:
        name, _, unit = h.partition(" [")
        cols.append(name)
        units.append(unit[:-1] if unit else "")
    return cols, units


class MemoryRecorder:
    """Keeps every sample in a list; :meth:`result` is a :class:`SimulationResult` in memory."""

    chunk = 0  # never flushed

    def __init__(self) -> None:
        self.rows: list[list[float]] = []

    def flush(self, rows: list[list[float]], first: int) -> None:  # pragma: no cover - chunk 0
        raise AssertionError("a memory recorder is never flushed")

    def result(self, rows, t0: float, h: float, columns, units, **kw) -> SimulationResult:
        data = np.array(rows, dtype=float).reshape(len(rows), len(columns))
        return SimulationResult(t0 + h * np.arange(len(rows)), data, list(columns), list(units), **kw)


class _Part:
    """One output file of a :class:`FileRecorder`: a subset of the recorded columns."""

    def __init__(self, path: Path, fmt: str, index: list[int], columns: list[str], units: list[str]) -> None:
        self.path, self.fmt, self.index = path, fmt, index
        self.columns, self.units = columns, units
        self.names = header(columns, units)
        self.writer = None
        self.rows = 0
        path.parent.mkdir(parents=True, exist_ok=True)
        if fmt == "csv":
            self.fh = path.open("w", newline="")
            self.fh.write(",".join(self.names) + "\n")
        else:
            import pyarrow as pa

            self.schema = pa.schema([(n, pa.float64()) for n in self.names])
            self.fh = None

    def write(self, table: np.ndarray) -> None:
        sub = table[:, [0] + [1 + i for i in self.index]]
        if self.fmt == "csv":
            np.savetxt(self.fh, sub, delimiter=",", fmt="%.17g")
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            if self.writer is None:
                self.writer = pq.ParquetWriter(str(self.path), self.schema)
            self.writer.write_table(pa.Table.from_arrays([pa.array(sub[:, j]) for j in range(sub.shape[1])],
                                                         schema=self.schema))
        self.rows += sub.shape[0]

    def close(self) -> None:
        if self.fmt == "csv":
            self.fh.close()
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            if self.writer is None:  # no row at all: still a valid, empty file with the columns
                pq.write_table(pa.Table.from_arrays([pa.array([], pa.float64()) for _ in self.names],
                                                    schema=self.schema), str(self.path))
            else:
                self.writer.close()


class FileRecorder:
    """Streams the samples of a run to files, ``chunk`` rows at a time.

    Parameters
    ----------
    parts : sequence of (path, column predicate)
        One output file per entry: ``path`` (``.csv`` or ``.parquet``) and a function of the column name
        that says whether the column goes there.  A column goes to the first part that takes it.
    columns, units : sequence of str
        The recorded columns (the simulator's record list) and their units.
    fmt : {"csv", "parquet"}
    chunk : int
        Rows held in memory before a write.
    every : int
        Keep every ``every``-th communication point (and the last one of the run): a run at 10 kHz recorded at
        1 kHz.  The criteria then see only the kept samples.
    """

    def __init__(self, parts, columns: Sequence[str], units: Sequence[str], *, fmt: str = "csv",
                 chunk: int = 4096, every: int = 1) -> None:
        if fmt not in FORMATS:
            raise ConfigurationError(f"result format must be one of {list(FORMATS)}, got {fmt!r}")
        if fmt == "parquet":
            try:
                import pyarrow  # noqa: F401
            except ImportError:
                raise ConfigurationError("result_format = 'parquet' needs pyarrow: pip install 'testbed[parquet]'") \
                    from None
        if chunk < 1:
            raise ConfigurationError(f"recorder chunk must be >= 1 row, got {chunk}")
        if int(every) != every or every < 1:
            raise ConfigurationError(f"record every must be a whole number >= 1, got {every}")
        self.chunk, self.fmt, self.every = int(chunk), fmt, int(every)
        self.columns, self.units = list(columns), list(units)
        taken: set[int] = set()
        self.parts: list[_Part] = []
        for path, wants in parts:
            idx = [i for i, c in enumerate(self.columns) if i not in taken and wants(c)]
            taken.update(idx)
            if idx or not self.parts:  # the first part is written even without columns (it has the time)
                self.parts.append(_Part(Path(path), fmt, idx, [self.columns[i] for i in idx],
                                        [self.units[i] for i in idx]))
        self._t0 = self._h = 0.0
        self._closed = False

    def start(self, t0: float, h: float) -> None:
        self._t0, self._h = float(t0), float(h)

    def flush(self, rows: list[list[float]], first: int, *, last: bool = False) -> None:
        """Write ``rows`` (sample ``first`` onwards; with ``last``, the run's final sample is among them)."""
        if not rows:
            return
        k = np.arange(first, first + len(rows))
        keep = k % self.every == 0
        if last:
            keep[-1] = True
        data = np.array(rows, dtype=float).reshape(len(rows), len(self.columns))[keep]
        table = np.column_stack([self._t0 + self._h * k[keep], data])
        for p in self.parts:
            p.write(table)

    def result(self, rows, t0: float, h: float, columns, units, *, first: int = 0, **kw) -> FileResult:
        self.flush(rows, first, last=True)
        for p in self.parts:
            p.close()
        self._closed = True
        return FileResult([p.path for p in self.parts], self.fmt, **kw)


class FileResult:
    """A :class:`SimulationResult` whose samples stay in the files a :class:`FileRecorder` wrote.

    A column is read (and kept) when it is first asked for; :attr:`data` reads them all.
    """

    def __init__(self, paths: Sequence[Path], fmt: str, *, status: str = "completed", message: str = "",
                 info: dict | None = None) -> None:
        self.paths, self.fmt = [Path(p) for p in paths], fmt
        self.status, self.message, self.info = status, message, dict(info or {})
        self._where: dict[str, tuple[int, int]] = {}
        self.columns: list[str] = []
        self.units: list[str] = []
        for k, p in enumerate(self.paths):
            cols, units = split_header(_names(p, fmt)[1:])
            for j, c in enumerate(cols):
                self._where[c] = (k, j + 1)
            self.columns += cols
            self.units += units
        self._cache: dict[tuple[int, int], np.ndarray] = {}

    def _column(self, part: int, j: int) -> np.ndarray:
        key = (part, j)
        if key not in self._cache:
            self._cache[key] = _read_column(self.paths[part], self.fmt, j)
        return self._cache[key]

    @property
    def time(self) -> np.ndarray:
        return self._column(0, 0)

    def __getitem__(self, column: str) -> np.ndarray:
        try:
            return self._column(*self._where[column])
        except KeyError:
            raise KeyError(f"{column!r} was not recorded; columns are {self.columns}") from None

    def __contains__(self, column: str) -> bool:
        return column in self._where

    @property
    def data(self) -> np.ndarray:
        return np.column_stack([self[c] for c in self.columns]) if self.columns else np.empty((len(self.time), 0))

    def header(self) -> list[str]:
        return header(self.columns, self.units)

    def in_memory(self) -> SimulationResult:
        """Every column read into a :class:`SimulationResult`."""
        return SimulationResult(self.time, self.data, list(self.columns), list(self.units), status=self.status,
                                message=self.message, info=dict(self.info))

    def to_dataframe(self):
        return self.in_memory().to_dataframe()


def _names(path: Path, fmt: str) -> list[str]:
    if fmt == "csv":
        with path.open() as fh:
            return fh.readline().rstrip("\n").split(",")
    import pyarrow.parquet as pq

    return list(pq.read_schema(str(path)).names)


def _read_column(path: Path, fmt: str, j: int) -> np.ndarray:
    if fmt == "csv":
        return np.loadtxt(path, delimiter=",", skiprows=1, usecols=(j,), ndmin=1, dtype=float)
    import pyarrow.parquet as pq

    name = pq.read_schema(str(path)).names[j]
    return pq.read_table(str(path), columns=[name]).column(0).to_numpy()


def read_result(path: str | Path) -> SimulationResult:
    """Read a time-series file written by the testbed (``.csv`` or ``.parquet``) into memory."""
    path = Path(path)
    fmt = "parquet" if path.suffix == ".parquet" else "csv"
    if fmt == "csv":
        return SimulationResult.from_csv(path)
    return FileResult([path], fmt).in_memory()
