"""Reading a campaign's results folder into pandas, for notebooks: :func:`load_results`.

>>> res = load_results("results/quickstart")                       # doctest: +SKIP
>>> res.summary.groupby("protection.bypass")["alpha_max.value"].max()  # doctest: +SKIP
>>> res.wide(["f16.aero/alpha-deg"]).groupby("stick.amplitude")        # doctest: +SKIP
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from testbed.core.errors import ConfigurationError


@dataclass
class CampaignResults:
    """A campaign's results folder.

    Attributes
    ----------
    path : Path
        The folder.
    summary : pandas.DataFrame
        summary.csv, one row per run, indexed by ``run_id``; the swept parameters, statuses, criterion values
        and margins, metrics and filter statistics as columns.
    swept : list of str
        The swept parameter paths (columns of :attr:`summary`).
    """

    path: Path
    summary: object
    swept: list[str]

    @property
    def run_ids(self) -> list[str]:
        """Every run's id, in summary order."""
        return list(self.summary.index)

    def series(self, run_id: str):
        """One run's time series as a DataFrame indexed by time (s); units in ``df.attrs["units"]``.

        Parameters
        ----------
        run_id : str
            A run id (an index of :attr:`summary`).

        Returns
        -------
        pandas.DataFrame
        """
        from testbed.core.recorder import read_result

        d = self.path / "runs" / run_id
        for name in ("timeseries.csv", "timeseries.parquet"):
            if (d / name).is_file():
                return read_result(d / name).to_dataframe()
        raise ConfigurationError(f"run {run_id!r} of {str(self.path)!r} has no time series")

    def wide(self, signals: list[str] | None = None, runs: list[str] | None = None):
        """The time series of several runs stacked: columns ``run_id``, ``time``, the swept parameters, then one
        column per signal (default every signal).

        Parameters
        ----------
        signals : list of str, optional
            Recorded signals (``"block.port"``); every run must have them.  Default every signal.
        runs : list of str, optional
            Run ids; default every run.

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        frames = []
        for rid in runs or self.run_ids:
            df = self.series(rid)
            if signals is not None:
                missing = [s for s in signals if s not in df.columns]
                if missing:
                    raise ConfigurationError(f"run {rid!r} did not record {missing}; it has {list(df.columns)}")
                df = df[signals]
            df = df.reset_index()
            df.insert(0, "run_id", rid)
            for k in self.swept:
                df[k] = self.summary.at[rid, k]
            frames.append(df)
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()

    def long(self, signals: list[str] | None = None, runs: list[str] | None = None):
        """Tidy form: one row per run, time and signal, with columns ``run_id``, ``time``, the swept parameters,
        ``signal`` and ``value``.

        Parameters
        ----------
        signals, runs : list of str, optional
            As for :meth:`wide`.

        Returns
        -------
        pandas.DataFrame
        """
        w = self.wide(signals, runs)
        ids = ["run_id", "time", *self.swept]
        return w.melt(id_vars=ids, var_name="signal", value_name="value")


def load_results(path: str | Path) -> CampaignResults:
    """Read a results folder written by ``testbed run`` (its summary.csv, campaign.json and runs/).

    Parameters
    ----------
    path : str or Path
        The results folder (``results/<campaign>/`` by default).

    Raises
    ------
    ConfigurationError
        When the folder has no summary.csv or campaign.json.
    """
    import pandas as pd

    path = Path(path)
    if not (path / "summary.csv").is_file() or not (path / "campaign.json").is_file():
        raise ConfigurationError(f"{str(path)!r} is not a campaign results folder (no summary.csv or campaign.json)")
    info = json.loads((path / "campaign.json").read_text())
    summary = pd.read_csv(path / "summary.csv", index_col="run_id", keep_default_na=False, na_values=[""])
    return CampaignResults(path, summary, list(info.get("swept", [])))
