"""Running one run spec: build the diagram, step it, evaluate criteria, write the run's files.

This is what a worker process does; it never raises for a failing run: a
failure becomes the run's status (``error``) with its reason, and whatever
was recorded up to the failure is still written.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import time
import traceback
from pathlib import Path

from testbed.campaign.blocks.base import BuildContext
from testbed.campaign.spec import RunSpec
from testbed.core import Diagram, SimulationError, Simulator
from testbed.core.errors import ConfigurationError, NonFiniteValueError, TestbedError


def versions() -> dict[str, str]:
    import fmpy
    import jsbsim

    import testbed
    from testbed.native import fastcall

    return {"testbed": testbed.__version__, "jsbsim": jsbsim.__version__, "fmpy": fmpy.__version__,
            "python": platform.python_version(), "step_loop_calls": fastcall.status()}


def build_diagram(spec: RunSpec, model=None, builtin_fmus: dict | None = None):
    """Return ``(diagram, simulation_section, block_configs)`` of a run spec."""
    from testbed.campaign.schema import CampaignFile

    model = model or CampaignFile.model_validate(spec.config, context={"base_dir": spec.base_dir})
    # the communication step is known here: a block whose discretisation depends on it may read it at build time
    ctx = BuildContext(Path(spec.base_dir), seed=spec.seed,
                       extras={"builtin_fmus": builtin_fmus or {}, "step_size": model.simulation.h})
    d = Diagram()
    for name, cfg in model.blocks.items():
        blk = d.add(cfg.build(name, ctx))
        for port, value in cfg.input_values().items():
            if port not in blk._in_index:
                raise ConfigurationError(f"block {name!r}: inputs names {port!r}, which is not an input port; inputs "
                                         f"are {[p.name for p in blk.inputs]}")
            blk.set_input_default(port, value)
    convert = model.simulation.unit_conversion == "convert"
    for src, dst in model.connection_pairs():
        d.connect(src, dst, convert=convert)
    open_inputs = unconnected_inputs(d, model)
    if open_inputs:
        raise ConfigurationError(
            "inputs left unconnected without a value (an open input would read its default silently): "
            + ", ".join(open_inputs) + "; connect each one or give it a value, e.g. [blocks.NAME] "
            "inputs = { port = 0.0 }, or a constant block")
    return d, model


def unconnected_inputs(diagram: Diagram, model) -> list[str]:
    """Every input address that no connection feeds and the block's config gives no value."""
    fed = set(diagram.source_of())
    out = []
    for name, blk in diagram.blocks.items():
        explicit = model.blocks[name].explicit_inputs() if name in model.blocks else set()
        for i, p in enumerate(blk.inputs):
            if (name, i) not in fed and p.name not in explicit:
                out.append(f"{name}.{p.name}")
    return out


def recorded_ports(diagram: Diagram, model) -> list[str]:
    """The ports a run records: ``simulation.record`` (default every output port), then every column the
    filter statistics read that is not in it (an exported filter FMU has no output echoing its nominal-command
    input, so that input's signal is recorded by the input's address)."""
    rec = model.simulation.record
    ports = list(rec) if rec is not None else [f"{n}.{p.name}" for n, b in diagram.blocks.items() for p in b.outputs]
    have = set(ports)
    for name, cfg in model.blocks.items():
        cols = cfg.filter_signals(name) or {}
        for v in cols.values():
            for c in [v] if isinstance(v, str) else v:
                if c not in have:
                    ports.append(c)
                    have.add(c)
    return ports


#: points of the profile of a signal kept in run.json (the Monte Carlo envelopes of the report are built from
#: these, without reading every run's time series)
PROFILE_POINTS = 200


def profiles(model, result) -> dict:
    """The signals the report shows (its plots' and the criteria's), on a grid of :data:`PROFILE_POINTS` times.

    Returns ``{"time": [t0, t1], "signals": {column: [values]}}``; linear interpolation of the samples, NaN
    past the last one (a run that ended early).
    """
    import numpy as np

    cols = []
    for pc in model.report.plots:
        cols += pc.signals
    for c in model.criteria:
        cols += c.columns()
    t = np.asarray(result.time, float)
    sim = model.simulation
    grid = np.linspace(sim.start_time, sim.stop_time, PROFILE_POINTS)
    out = {}
    for col in dict.fromkeys(cols):
        if col in result.columns and t.size:
            y = np.interp(grid, t, np.asarray(result[col], float), right=np.nan)
            out[col] = [_finite_or_none(float(v)) for v in y]
    return {"time": [sim.start_time, sim.stop_time], "signals": out}


def _finite_or_none(x):
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


def write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=str))
    os.replace(tmp, path)


def execute_run(spec: RunSpec, out_dir: Path, builtin_fmus: dict | None = None) -> dict:
    """Run one spec and write ``runs/<run_id>/timeseries.csv`` (or ``.parquet``), ``timings.csv`` and ``run.json``.

    Returns
    -------
    dict
        The run record (the content of run.json).
    """
    from testbed.campaign.evaluate import evaluate_run, verdict
    from testbed.campaign.health import assess_filter

    run_dir = Path(out_dir) / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    work = run_dir / "work"
    t_start = time.perf_counter()
    record = {"run_id": spec.run_id, "index": spec.index, "params": spec.params, "seed": spec.seed,
              "spec_hash": spec.spec_hash, "status": "error", "message": "", "criteria": [], "metrics": {},
              "filters": {}, "diverged": [], "nonfinite": None, "timings": {}, "versions": versions()}
    result, model = None, None
    failed = False
    try:
        diagram, model = build_diagram(spec, builtin_fmus=builtin_fmus)
        record["timings"]["build_s"] = time.perf_counter() - t_start
        sim_cfg = model.simulation
        sim = Simulator(diagram, sim_cfg.h, method=sim_cfg.method, record=recorded_ports(diagram, model),
                        workdir=work)
        ext = sim_cfg.result_format
        # streamed as the run goes: its memory does not grow with its length (see testbed.core.recorder)
        sim.stream_to([(run_dir / f"timeseries.{ext}", lambda c: not _is_timing(c)),
                       (run_dir / f"timings.{ext}", _is_timing)], fmt=ext, every=sim_cfg.record_every)
        try:
            result = sim.run(sim_cfg.stop_time, sim_cfg.start_time)
        except SimulationError as exc:
            result, failed = exc.result, True
            record["message"] = str(exc)
            if isinstance(exc, NonFiniteValueError):
                record["nonfinite"] = exc.block
        record["timings"].update(sim.timings)
    except TestbedError as exc:
        record["message"] = str(exc)
        failed = True
    except Exception as exc:  # noqa: BLE001 - any failure is the run's status, never the campaign's crash
        record["message"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc(limit=8)
        failed = True
    t_eval = time.perf_counter()
    if result is not None:
        record["samples"] = int(len(result.time))
        if model is not None:
            record["profiles"] = profiles(model, result)
        if model is not None:
            from testbed.blocks.fmu_block import FMUBlock

            ev = evaluate_run(model, result, spec.params, diagram.blocks, judge=not failed)
            record.update(criteria=ev["criteria"], metrics=ev["metrics"], filters=ev["filters"],
                          diverged=ev["diverged"])
            filters = ev["filters"]
            for st in filters.values():
                if "error" not in st:
                    ok, why = assess_filter(st, model.health)
                    st["health"] = "ok" if ok else "; ".join(why)
                    if st["n_steps"] and st["parked_steps"] / st["n_steps"] > model.health.max_parked_fraction:
                        st["fallback_steps"] = st["fallback_or_parked_steps"]  # a parked filter's steps are fallbacks
            if not failed:
                record["status"], record["message"] = verdict(model, spec.params, ev)
                if result.status == "completed_early":
                    record["message"] = "; ".join(m for m in (f"ended early: {result.message}", record["message"])
                                                  if m)
            for name, blk in diagram.blocks.items():
                # the object that chose the C or the Python engine: a SafetyFilter (filter blocks) or a
                # predictive engine (predictive blocks)
                owner = next((o for o in (getattr(blk, "filter", None), getattr(blk, "engine", None))
                              if isinstance(getattr(o, "engine", None), str)), None)
                if owner is not None and name in filters:
                    filters[name]["engine"] = owner.engine
                    if getattr(owner, "engine_reason", ""):
                        filters[name]["engine_reason"] = owner.engine_reason
                elif name in filters and isinstance(blk, FMUBlock):
                    filters[name]["engine"] = f"fmu ({blk.path.name}, FMI {blk.fmi_version} {blk.kind.upper()})"
    if failed:
        record["status"] = "error"
    record["spec"] = spec.to_json()
    now = time.perf_counter()
    record["timings"]["evaluate_s"] = now - t_eval
    record["timings"]["wall_s"] = now - t_start
    write_json_atomic(run_dir / "run.json", record)
    shutil.rmtree(work, ignore_errors=True)
    return record


def _is_timing(column: str) -> bool:
    """Wall-clock columns (filter solve times) go to timings.csv, so that timeseries.csv is reproducible bit for
    bit and the determinism promise covers every file but that one."""
    return column.endswith(".solve_time") or column.endswith("solve_time_s")


def error_record(spec: RunSpec, out_dir: Path, message: str, wall_s: float) -> dict:
    """Write the run.json of a run whose worker died or timed out."""
    run_dir = Path(out_dir) / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    record = {"run_id": spec.run_id, "index": spec.index, "params": spec.params, "seed": spec.seed,
              "spec_hash": spec.spec_hash, "status": "error", "message": message, "criteria": [],
              "filters": {}, "timings": {"wall_s": wall_s}, "versions": versions(), "spec": spec.to_json()}
    write_json_atomic(run_dir / "run.json", record)
    shutil.rmtree(run_dir / "work", ignore_errors=True)
    return record
