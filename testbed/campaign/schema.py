"""The campaign file: pydantic models, validated strictly (an unknown key is an error).

A campaign file is TOML (or JSON, the form in which each run's resolved spec
is saved).  Top-level tables:

``[campaign]``
    name, description, seed.
``[simulation]``
    stop time, communication step (or rate), master method, per-run timeout.
``[blocks.NAME]``
    one table per block; ``kind`` selects the block type (see
    :mod:`testbed.campaign.blocks`).
``connections``
    a list of ``"src_block.port -> dst_block.port"`` strings.
``[sweep]``
    ``grid`` (Cartesian product), ``zip`` (lists taken together) and
    ``[sweep.monte_carlo]`` (random draws), over parameter paths
    ``"block.field"`` or ``"block.field.key"``.
``[[criteria]]``
    the claims: pass/fail checks on the recorded signals of each run
    (:mod:`testbed.campaign.criteria`), including ``kind = "filter_health"``
    to state that a safety filter is meant to fail in some runs.
``[[metrics]]``
    figures that are not claims (a minimum, an RMS, a final value): reported
    per run, never judged.
``[health]``
    the health checks run on every run (filter feasibility, a parked filter,
    divergence) and their thresholds (:mod:`testbed.campaign.health`).
``[[report.plots]]``
    time histories to show in report.html.

The Markdown reference of every key (``testbed schema``) is generated from
these models, so it cannot drift from the code.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from testbed.campaign.blocks import BlockConfig
from testbed.campaign.criteria import CriterionConfig, MetricConfig
from testbed.campaign.health import HealthSection
from testbed.campaign.strict import StrictConfig
from testbed.core.errors import ConfigurationError

NAME_RE = r"^[A-Za-z][A-Za-z0-9_\-]*$"


class Strict(StrictConfig):
    pass


class CampaignSection(Strict):
    """Identity of the campaign."""

    name: str = Field(pattern=NAME_RE, description="Campaign name; the default output folder is results/<name>/.")
    description: str = Field("", description="Free text shown at the top of the report.")
    seed: int = Field(0, ge=0, description="Campaign seed. Per-run seeds are derived from it (numpy "
                                           "SeedSequence.spawn), so the same file and seed give the same results.")


class SimulationSection(Strict):
    """How each run is stepped."""

    stop_time: float = Field(gt=0, allow_inf_nan=False, description="End time of each run [s]; the run length "
                                                                     "stop_time - start_time must be a positive "
                                                                     "integer multiple of the step.")
    start_time: float = Field(0.0, allow_inf_nan=False, description="Start time [s].")
    step_size: float | None = Field(None, gt=0, allow_inf_nan=False,
                                    description="Communication step [s]. Give this or rate_hz.")
    rate_hz: float | None = Field(None, gt=0, allow_inf_nan=False,
                                  description="Communication rate [Hz] (step = 1/rate_hz).")
    method: Literal["gauss-seidel", "jacobi"] = Field(
        "gauss-seidel", description="Evaluation order at a communication point (see testbed.core.simulator).")
    timeout_s: float = Field(600.0, gt=0, description="Wall-clock limit per run [s]; a run past it fails as 'error'.")
    record: list[str] | None = Field(
        None, description="Ports to record as 'block.port'. Default: every output port of every block.")
    max_steps: int = Field(100_000_000, ge=1, description="Largest number of communication steps of one run; a "
                                                          "longer run is refused (raise it on purpose).")
    unit_conversion: Literal["refuse", "convert"] = Field(
        "refuse", description="A connection between ports in different units of the same dimension (deg into rad, "
                              "ft into m): 'refuse' names the factor and stops; 'convert' applies it (pint).")
    record_every: int = Field(1, ge=1, description="Record every n-th communication point (and the last): a run at "
                                                   "a small step recorded at a coarser rate. Criteria, metrics and "
                                                   "filter statistics then see the recorded samples only.")
    result_format: Literal["csv", "parquet"] = Field(
        "csv", description="Format of each run's time series (runs/<id>/timeseries.csv or .parquet), written in "
                           "chunks as the run goes; Parquet (pyarrow, the 'parquet' extra) for large campaigns.")

    @model_validator(mode="after")
    def _one_step(self):
        if (self.step_size is None) == (self.rate_hz is None):
            raise ValueError("give exactly one of step_size [s] or rate_hz [Hz]")
        length = self.stop_time - self.start_time
        if not length > 0:
            raise ValueError(f"stop_time {self.stop_time:g} s must be after start_time {self.start_time:g} s "
                             f"(the run length is {length:g} s)")
        n = length / self.h
        if not math.isfinite(n) or n > self.max_steps:
            raise ValueError(f"the run length {length:g} s at a step of {self.h:g} s is {n:.4g} steps, more than "
                             f"max_steps = {self.max_steps}")
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ValueError(f"the step {self.h:g} s does not divide the run length {length:g} s "
                             f"(stop_time - start_time): {n:.6g} steps")
        return self

    @property
    def h(self) -> float:
        return self.step_size if self.step_size is not None else 1.0 / self.rate_hz


class Uniform(Strict):
    dist: Literal["uniform"]
    low: float = Field(allow_inf_nan=False)
    high: float = Field(allow_inf_nan=False)

    @model_validator(mode="after")
    def _ordered(self):
        if self.high < self.low:
            raise ValueError(f"uniform: low {self.low:g} must not be above high {self.high:g}")
        return self


class Normal(Strict):
    dist: Literal["normal"]
    mean: float = Field(allow_inf_nan=False)
    std: float = Field(gt=0, allow_inf_nan=False)
    low: float | None = Field(None, description="Optional clip (the draw is clipped, not redrawn).")
    high: float | None = None

    @model_validator(mode="after")
    def _ordered(self):
        if self.low is not None and self.high is not None and self.high < self.low:
            raise ValueError(f"normal: the clip low {self.low:g} must not be above high {self.high:g}")
        return self


class Choice(Strict):
    dist: Literal["choice"]
    values: list[Any] = Field(min_length=1)


Distribution = Annotated[Uniform | Normal | Choice, Field(discriminator="dist")]

PATH_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*\.[^.]+(\..+)?$")


def _check_paths(d: dict) -> dict:
    for p in d:
        if not PATH_RE.match(p):
            raise ValueError(f"parameter path {p!r} must look like 'block.field' or 'block.field.key'")
    return d


class MonteCarlo(Strict):
    """Random draws: ``runs`` runs per grid/zip point, one draw per path and run."""

    runs: int = Field(ge=1, description="Number of draws (the campaign's run count is capped by sweep.max_runs).")
    draws: dict[str, Distribution] = Field(description="Parameter path -> distribution.")

    _paths = field_validator("draws")(_check_paths)


class SweepSection(Strict):
    """Scenario matrix. The runs are the Cartesian product of grid axes, the zip axis and the Monte Carlo draws."""

    grid: dict[str, list[Any]] = Field(default_factory=dict,
                                       description="Parameter path -> values; all combinations are run.")
    zip: dict[str, list[Any]] = Field(default_factory=dict,
                                      description="Parameter path -> values; lists of equal length taken together.")
    monte_carlo: MonteCarlo | None = None
    max_runs: int = Field(100_000, ge=1, description="Largest number of runs the sweep may produce; a larger "
                                                     "campaign is refused (raise it on purpose).")

    _g = field_validator("grid")(_check_paths)
    _z = field_validator("zip")(_check_paths)

    @field_validator("grid", "zip")
    @classmethod
    def _nonempty(cls, d):
        for k, v in d.items():
            if not v:
                raise ValueError(f"{k!r} has no values")
        return d

    @model_validator(mode="after")
    def _zip_lengths(self):
        lens = {len(v) for v in self.zip.values()}
        if len(lens) > 1:
            raise ValueError(f"zip lists must have equal lengths, got {sorted(lens)}")
        n = self.n_runs
        if n > self.max_runs:
            raise ValueError(f"the sweep produces {n} runs, more than max_runs = {self.max_runs} (set "
                             "sweep.max_runs to run more)")
        return self

    @property
    def n_runs(self) -> int:
        """Number of runs: grid points x zip length x Monte Carlo draws (computed, not expanded)."""
        n = math.prod(len(v) for v in self.grid.values())
        if self.zip:
            n *= len(next(iter(self.zip.values())))
        return n * (self.monte_carlo.runs if self.monte_carlo else 1)


class PlotConfig(Strict):
    """One time-history panel of the report."""

    title: str
    signals: list[str] = Field(min_length=1, description="Recorded columns 'block.port'.")
    upper: list[float] = Field(default_factory=list, description="Upper limits drawn as long-dashed black lines, in "
                                                                 "the signal's unit (only a criterion's limit, when "
                                                                 "a run meant to hold it goes beyond, is hatched).")
    lower: list[float] = Field(default_factory=list, description="Lower limits, drawn as the upper ones.")
    overlay: bool = Field(True, description="Overlay all runs (sweep) in one panel.")
    y_range: tuple[float, float] | None = Field(None, description="Fixed y-axis range [lo, hi].")


class ReportSection(Strict):
    """What report.html shows besides the standard sections."""

    plots: list[PlotConfig] = Field(default_factory=list, description="Time-history panels; default: one per "
                                                                      "criterion signal with its limits.")
    colour_by: str | None = Field(None, description="Swept parameter path that sets the line colour (default: "
                                                    "the first swept one); the next swept one sets the shade within "
                                                    "a colour (a line style tells apart signals sharing an axis).")
    max_overlay_runs: int = Field(60, ge=1, description="At most this many runs drawn per overlay panel.")


CONNECTION_RE = re.compile(r"^\s*([^\s]+)\s*->\s*([^\s]+)\s*$")


class CampaignFile(Strict):
    """A whole campaign file."""

    campaign: CampaignSection
    simulation: SimulationSection
    blocks: dict[str, BlockConfig] = Field(min_length=1)
    connections: list[str] = Field(default_factory=list, description="'src.port -> dst.port' strings.")
    sweep: SweepSection = Field(default_factory=SweepSection)
    criteria: list[CriterionConfig] = Field(default_factory=list, description="The claims checked on each run.")
    metrics: list[MetricConfig] = Field(default_factory=list, description="Figures reported per run that are not "
                                                                          "claims (never judged).")
    health: HealthSection = Field(default_factory=HealthSection, description="Health checks of every run.")
    report: ReportSection = Field(default_factory=ReportSection)

    @field_validator("blocks")
    @classmethod
    def _block_names(cls, blocks):
        for n in blocks:
            if not re.match(NAME_RE, n):
                raise ValueError(f"block name {n!r} must start with a letter and use letters, digits, '_' or '-'")
        return blocks

    @field_validator("connections")
    @classmethod
    def _conn_syntax(cls, conns):
        for c in conns:
            if not CONNECTION_RE.match(c):
                raise ValueError(f"connection {c!r} must look like 'src_block.port -> dst_block.port'")
        return conns

    @model_validator(mode="after")
    def _references(self):
        problems = []
        for c in self.connections:
            for addr in CONNECTION_RE.match(c).groups():
                b = addr.partition(".")[0]
                if b not in self.blocks:
                    problems.append(f"connection {c!r} names block {b!r}, which is not defined in [blocks]")
        paths = list(self.sweep.grid) + list(self.sweep.zip)
        if self.sweep.monte_carlo:
            paths += list(self.sweep.monte_carlo.draws)
        for p in paths:
            b = p.partition(".")[0]
            if b not in self.blocks and b != "simulation":
                problems.append(f"sweep path {p!r} names block {b!r}, which is not defined in [blocks]")
        names = [c.name for c in self.criteria] + [m.name for m in self.metrics]
        for n in sorted({n for n in names if names.count(n) > 1}):
            problems.append(f"criteria and metrics: the name {n!r} is used more than once (names are summary.csv "
                            "columns)")
        for i, c in enumerate(self.criteria):
            if c.kind == "filter_health":
                blk = self.blocks.get(c.filter)
                if blk is None:
                    problems.append(f"criteria.{i} ({c.name!r}): filter {c.filter!r} is not defined in [blocks]")
                elif not getattr(type(blk), "is_filter", False) and blk.filter_signals(c.filter) is None:
                    problems.append(f"criteria.{i} ({c.name!r}): block {c.filter!r} (kind {blk.kind!r}) is not a "
                                    "safety filter")
                continue
            if c.kind == "plausible":
                continue
            try:
                c.criterion()  # the checks of the evaluating object: a reversed window, a NaN limit, ...
            except ConfigurationError as exc:
                problems.append(f"criteria.{i} ({c.name!r}): {exc}")
                continue
            problems += self._window_problem(f"criteria.{i} ({c.name!r})", getattr(c, "window", None))
        for i, m in enumerate(self.metrics):
            try:
                m.measure_object()
            except ConfigurationError as exc:
                problems.append(f"metrics.{i} ({m.name!r}): {exc}")
                continue
            problems += self._window_problem(f"metrics.{i} ({m.name!r})", m.window)
        for key in self.health.baseline:
            b = key.partition(".")[0]
            if b not in self.blocks:
                problems.append(f"health.baseline: {key!r} names block {b!r}, which is not defined in [blocks]")

        if problems:
            raise ValueError("; ".join(problems))
        return self

    def _window_problem(self, owner: str, window) -> list[str]:
        """A window that does not overlap the run would leave nothing to judge."""
        if window is None:
            return []
        t0, t1 = window
        a, b = self.simulation.start_time, self.simulation.stop_time
        if (t0 is not None and t0 >= b) or (t1 is not None and t1 <= a):
            return [f"{owner}: window [{t0}, {t1}] s does not overlap the run [{a:g}, {b:g}] s"]
        return []

    def connection_pairs(self) -> list[tuple[str, str]]:
        return [CONNECTION_RE.match(c).groups() for c in self.connections]
