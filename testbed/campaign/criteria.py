"""Criterion entries of a campaign file (``[[criteria]]``) and metric entries (``[[metrics]]``).

A criterion with ``expect = "fail"`` turns a check into the claim that it
fails (for example: without protection the aircraft leaves the envelope).
``kind = "filter_health"`` is the criterion on a safety filter itself: that
it could do its job (not infeasible, falling back or parked beyond the
thresholds of ``[health]``), or, with ``expect = "fail"``, the stated claim
that it could not (a method that fails in some regime says so, and the run is
then judged on its other criteria instead of being ``inconclusive``).

A metric is a figure that is not a claim: reported in summary.csv, never
judged.

The config models are generated from the criterion classes of
:mod:`testbed.metrics.criteria` (their fields, types, defaults and the
numpydoc parameter descriptions), so the file format cannot drift from the
code that evaluates it.  Each entry also has a ``name`` (its column in
summary.csv) and an optional ``when`` that restricts it to the runs whose
swept parameters have the given values (for example a limit that only the
protected runs must keep).
"""

from __future__ import annotations

import dataclasses
import re
import typing
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, Field, create_model

from testbed.campaign.strict import StrictConfig
from testbed.metrics import criteria as _crit


def _param_docs(cls) -> dict[str, str]:
    doc = cls.__doc__ or ""
    m = re.search(r"Parameters\n\s*-+\n(.*?)(\n\s*\n\s*[A-Z][a-z]+\n\s*-+|\Z)", doc, re.S)
    out: dict[str, str] = {}
    if not m:
        return out
    cur: list[str] = []
    names: list[str] = []
    for line in m.group(1).splitlines():
        if re.match(r"^    \S", line) and " : " in line or re.match(r"^    [a-z_, ]+$", line):
            for n in names:
                out[n] = " ".join(cur)
            names = [n.strip() for n in line.split(":")[0].split(",")]
            cur = []
        elif line.strip():
            cur.append(line.strip())
    for n in names:
        out[n] = " ".join(cur)
    return out


class _CriterionBase(StrictConfig):

    def criterion(self) -> _crit.Criterion:
        """The evaluating object (:mod:`testbed.metrics.criteria`)."""
        kw = self.model_dump(exclude={"kind", "name", "when", "expect"})
        if kw.get("window") is not None:
            kw["window"] = tuple(kw["window"])
        return _crit.CRITERIA[self.kind](**kw)

    def applies(self, params: dict[str, Any]) -> bool:
        return all(params.get(k) == v for k, v in self.when.items())

    def columns(self) -> list[str]:
        """The recorded columns the criterion reads."""
        return [v for k in ("signal", "reference", "target") if isinstance(v := getattr(self, k, None), str)]


def _model_for(cls) -> type[BaseModel]:
    hints = typing.get_type_hints(cls, globalns=vars(_crit))
    docs = _param_docs(cls)
    fields: dict[str, Any] = {
        "kind": (Literal[cls.kind], Field(description=f"'{cls.kind}': {(cls.__doc__ or '').strip().splitlines()[0]}")),
        "name": (str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_\-]*$", description="Criterion name (summary.csv column).")),
        "when": (dict[str, Any], Field(default_factory=dict, description="Apply only to runs whose swept parameters "
                                                                          "have these values, e.g. {'filter.enabled' "
                                                                          "= true}.")),
        "expect": (Literal["pass", "fail"], Field("pass", description="'fail' states that the check is expected to "
                                                                      "fail (an unprotected reference run must leave "
                                                                      "the envelope): the criterion passes when the "
                                                                      "check fails; the margin is then the amount "
                                                                      "by which it failed.")),
    }
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if f.name == "window":
            tp = tuple[float | None, float | None] | None
        default = f.default if f.default is not dataclasses.MISSING else ...
        fields[f.name] = (tp, Field(default, description=docs.get(f.name, "")))
    model = create_model(f"{cls.__name__}Criterion", __base__=_CriterionBase, **fields)
    model.__doc__ = (cls.__doc__ or "").strip().split("\n\n")[0]
    return model


CRITERION_MODELS = {k: _model_for(c) for k, c in _crit.CRITERIA.items()}


class FilterHealthCriterion(_CriterionBase):
    """The safety filter could do its job: feasible, no fallback, not parked (thresholds of [health]).

    ``value`` is the filter's ``infeasible_fraction`` (infeasible, solver
    failure and fallback steps, parked steps included, over all steps) and
    ``margin`` the room left to the threshold ``[health]
    max_infeasible_fraction`` (and, with the parked check, to
    ``max_parked_fraction``: the smaller room).  ``expect = "fail"`` states
    that the filter is meant to fail in the runs it applies to, with the
    measured cause in the campaign file's comment.
    """

    kind: Literal["filter_health"] = Field(description="'filter_health': the safety filter could do its job.")
    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_\-]*$", description="Criterion name (summary.csv column).")
    when: dict[str, Any] = Field(default_factory=dict, description="Apply only to runs whose swept parameters have "
                                                                   "these values.")
    expect: Literal["pass", "fail"] = Field("pass", description="'fail': the filter is meant to fail (be infeasible, "
                                                                "fall back or park) in these runs.")
    filter: str = Field(description="Name of the safety-filter block.")
    checks: list[Literal["feasibility", "parked"]] = Field(
        default_factory=lambda: ["feasibility", "parked"],
        description="Which health checks the criterion covers: 'feasibility' (infeasible, solver-failure and "
                    "fallback steps) and 'parked' (command pinned at a bound).")


CRITERION_MODELS["filter_health"] = FilterHealthCriterion


class PlausibleCriterion(_CriterionBase):
    """Recorded signals stay within their plausible ranges (the divergence health check, as a claim).

    Every run is checked for divergence anyway, and a signal that leaves its
    plausible range fails the run.  This criterion exists for ``expect =
    "fail"``: the stated claim that a run diverges (an unprotected or unsafe
    variant blowing up), with the measured cause in the campaign file's
    comment.  Such a run is judged on its other criteria; if it does not
    diverge after all, this criterion fails.  ``value`` is the time of the
    first excursion (s), ``margin`` how long before the end it came.
    """

    kind: Literal["plausible"] = Field(description="'plausible': signals stay within their plausible ranges.")
    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_\-]*$", description="Criterion name (summary.csv column).")
    when: dict[str, Any] = Field(default_factory=dict, description="Apply only to runs whose swept parameters have "
                                                                   "these values.")
    expect: Literal["pass", "fail"] = Field("pass", description="'fail': the run is meant to diverge.")
    signal: str | None = Field(None, description="Only this recorded column 'block.port' (default: every signal "
                                                 "with a plausible range).")

    def columns(self) -> list[str]:
        return [self.signal] if self.signal else []


CRITERION_MODELS["plausible"] = PlausibleCriterion

CriterionConfig = Annotated[Union[tuple(CRITERION_MODELS.values())], Field(discriminator="kind")]  # noqa: UP007


def registered_criteria() -> dict[str, type[BaseModel]]:
    return dict(CRITERION_MODELS)


class MetricConfig(StrictConfig):
    """A figure of each run that is not a claim (a column of summary.csv, never judged).

    Measures of ``e = signal - reference`` over the window: ``min``, ``max``,
    ``max_abs``, ``mean``, ``rms``, ``initial``, ``final``, ``integral``
    (:mod:`testbed.metrics.measures`).  With ``[health] baseline`` set, each
    metric also gets ``NAME.baseline`` (the value of the unfiltered twin run
    of the same draw) and ``NAME.ratio`` (this run's value over the twin's).
    """

    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_\-]*$", description="Metric name (summary.csv column).")
    signal: str = Field(description="Recorded column 'block.port'.")
    measure: Literal["min", "max", "max_abs", "mean", "rms", "initial", "final", "integral", "attitude_bandwidth",
                     "attitude_bandwidth_sigma", "phase_delay", "phase_delay_sigma"] = Field(
        description="What is measured of e = signal - reference over the window; the handling-qualities measures "
                    "(MIL-STD-1797A attitude bandwidth [rad/s], phase delay [s] and their standard deviations) of "
                    "signal (the attitude) against input (the stick) over a frequency sweep.")
    reference: str | float = Field(0.0, description="Column or constant subtracted from the signal first.")
    window: tuple[float | None, float | None] | None = Field(None, description="Time window [t0, t1] in s.")
    unit: str | None = Field(None, description="Expected unit of the signal.")
    when: dict[str, Any] = Field(default_factory=dict, description="Measure only runs whose swept parameters have "
                                                                   "these values.")
    input: str | None = Field(None, description="The sweep's input column 'block.port' (handling-qualities "
                                                "measures only).")
    input_sign: float = Field(1.0, description="Sign applied to input (-1 for a stick whose negative is nose-up).")
    band: tuple[float, float] = Field((0.1, 10.0), description="Analysed frequency band [f_lo, f_hi] in Hz "
                                                               "(handling-qualities measures).")

    def measure_object(self):
        """The evaluating object (:class:`testbed.metrics.measures.Measure`)."""
        from testbed.metrics.measures import Measure

        return Measure(self.signal, measure=self.measure, reference=self.reference,
                       window=tuple(self.window) if self.window is not None else None, unit=self.unit,
                       input=self.input, input_sign=self.input_sign, band=tuple(self.band))

    def applies(self, params: dict[str, Any]) -> bool:
        return all(params.get(k) == v for k, v in self.when.items())

    def columns(self) -> list[str]:
        """The recorded columns the metric reads."""
        return ([self.signal] + ([self.reference] if isinstance(self.reference, str) else [])
                + ([self.input] if self.input else []))
