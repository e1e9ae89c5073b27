"""Recorded signals of one run."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class SimulationResult:
    """Signals sampled at every communication point.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times in seconds.
    data : ndarray, shape (n, m)
        One column per recorded port.
    columns : list of str
        ``"block.port"`` of each column.
    units : list of str
        Unit of each column.
    status : str
        ``"completed"``; ``"completed_early"`` when a block asked to end the run
        (an FMU's ``terminateSimulation``): every sample up to that time is kept
        and ``message`` names the block and the time; or ``"error"``.
    message : str
        Error text when ``status == "error"``, the termination request when
        ``"completed_early"``.
    info : dict
        Run metadata (step size, block statistics) written beside the samples.

    A vector port is recorded one column per element, ``"block.port[1]"``,
    ``"block.port[2]"`` ...; ``result["block.port"]`` gives them together as an
    array of shape (n, size).
    """

    time: np.ndarray
    data: np.ndarray
    columns: list[str]
    units: list[str]
    status: str = "completed"
    message: str = ""
    info: dict = field(default_factory=dict)

    def __getitem__(self, column: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(column)]
        except ValueError:
            elements = self._elements(column)
            if elements:
                return self.data[:, elements]
            raise KeyError(f"{column!r} was not recorded; columns are {self.columns}") from None

    def _elements(self, column: str) -> list[int]:
        prefix, seen, out = column + "[", set(), []
        for i, c in enumerate(self.columns):
            if c.startswith(prefix) and c.endswith("]") and c not in seen:
                seen.add(c)
                out.append(i)
        return out

    def __contains__(self, column: str) -> bool:
        return column in self.columns or bool(self._elements(column))

    def header(self) -> list[str]:
        """Column names with units, ``"time [s]"`` first."""
        return ["time [s]"] + [f"{c} [{u}]" if u else c for c, u in zip(self.columns, self.units)]

    def to_dataframe(self):
        """A pandas DataFrame indexed by time (the index is named ``"time"``, in s), one column per signal.

        The units are in ``df.attrs["units"]`` (column -> unit string).
        """
        import pandas as pd

        df = pd.DataFrame(self.data, columns=self.columns, index=pd.Index(self.time, name="time"))
        df.attrs["units"] = dict(zip(self.columns, self.units))
        return df

    def to_csv(self, path: str | Path) -> Path:
        """Write ``time`` and every column, units in the header, full float precision.

        Parameters
        ----------
        path : str or Path
            The CSV file; its folder is created.

        Returns
        -------
        Path
            The written file.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        table = np.column_stack([self.time, self.data]) if len(self.time) else np.empty((0, 1 + len(self.columns)))
        with path.open("w", newline="") as fh:
            fh.write(",".join(self.header()) + "\n")
            np.savetxt(fh, table, delimiter=",", fmt="%.17g")
        return path

    @classmethod
    def from_csv(cls, path: str | Path) -> SimulationResult:
        """Read a file written by :meth:`to_csv`.

        Parameters
        ----------
        path : str or Path
            The CSV file.

        Returns
        -------
        SimulationResult
        """
        path = Path(path)
        with path.open() as fh:
            header = fh.readline().rstrip("\n").split(",")
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        cols, units = [], []
        for h in header[1:]:
            name, _, unit = h.partition(" [")
            cols.append(name)
            units.append(unit[:-1] if unit else "")
        if table.size == 0:
            table = np.empty((0, len(header)))
        return cls(time=table[:, 0], data=table[:, 1:], columns=cols, units=units)
