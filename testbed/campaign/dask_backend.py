"""Running a campaign on a Dask distributed cluster (``testbed run --scheduler ADDRESS``).

No shared file system is assumed: the workers may be other machines, started
with ``dask scheduler`` and ``dask worker``.  The client sends each task what
its run needs and nothing else, and writes what comes back:

* to the worker: the run's spec, and the bytes of every file it reads — the
  built-in FMUs, each FMU a block names by path, each CSV a source plays —
  with the spec's paths pointed at the worker's copies;
* on the worker: ``python -m testbed.campaign.worker`` runs the spec in a
  process of its own (a crash or a hang stays in it, as in a local run) in
  a temporary folder, with the run's timeout;
* back to the client: the run's record and the files of its folder
  (``timeseries.csv`` or ``.parquet``, ``timings.csv``, ``console.log``), which
  the client writes into the output folder, with the record's spec restored
  to the client's own: the results are those of a local run.

A custom aircraft folder (``aircraft_path``) must exist on the workers.
"""

from __future__ import annotations

import copy
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from testbed.campaign.spec import RunSpec
from testbed.core.errors import ConfigurationError

#: files of a run folder that travel back to the client (run.json is rebuilt from the record)
RETURNED = ("timeseries.csv", "timeseries.parquet", "timings.csv", "timings.parquet", "console.log")


def _file_fields(spec: RunSpec) -> list[tuple[str, str]]:
    """``(block, field)`` of every config entry that names a file the run reads."""
    out = []
    for name, b in spec.config.get("blocks", {}).items():
        if b.get("kind") == "fmu" and not str(b.get("path", "")).startswith("builtin:"):
            out.append((name, "path"))
        elif b.get("kind") == "csv":
            out.append((name, "path"))
    return out


def task_payload(spec: RunSpec, builtin: dict, timeout: float) -> dict:
    """What a worker needs for one run, with no path of the client in it.

    Every file the run reads (an FMU named by path, a CSV a source plays) travels as bytes, its config entry
    pointed at a relative name resolved in the worker's folder.

    Parameters
    ----------
    spec : RunSpec
        The run.
    builtin : dict
        The built-in FMUs, key -> path (:func:`~testbed.campaign.fmu_cache.builtin_fmus_for`).
    timeout : float
        The run's wall-clock limit [s].

    Returns
    -------
    dict
        ``{"spec": run spec as JSON, "files": {name: bytes}, "builtin": {JSON key: bytes}, "timeout": s}``.

    Raises
    ------
    ConfigurationError
        When a file the run names does not exist.
    """
    cfg = copy.deepcopy(spec.config)
    files = {}
    for k, (block, fld) in enumerate(_file_fields(spec)):
        p = Path(cfg["blocks"][block][fld]).expanduser()
        p = p if p.is_absolute() else Path(spec.base_dir) / p
        if not p.is_file():
            raise ConfigurationError(f"run {spec.run_id}: block {block!r} names {str(p)!r}, which does not exist")
        local = f"file{k}{p.suffix}"
        files[local] = p.read_bytes()
        cfg["blocks"][block][fld] = local  # relative: resolved against the worker's folder
    fmus = {json.dumps(list(key)): Path(path).read_bytes() for key, path in builtin.items()}
    job = spec.to_json()
    job.update(config=cfg, base_dir="")
    return {"spec": job, "files": files, "builtin": fmus, "timeout": timeout}


def run_remote(payload: dict) -> dict:
    """On a worker: run one payload of :func:`task_payload` in a child interpreter, in a temporary folder.

    Parameters
    ----------
    payload : dict
        The task (:func:`task_payload`).

    Returns
    -------
    dict
        ``{"record": the run's record, "files": {name: bytes}}``, the files of :data:`RETURNED` that the run
        wrote; a timeout or a crash of the child gives an error record.
    """
    with tempfile.TemporaryDirectory(prefix="testbed-task-") as tmp:
        root = Path(tmp)
        for name, data in payload["files"].items():
            (root / name).write_bytes(data)
        builtin = {}
        for k, (key, data) in enumerate(payload["builtin"].items()):
            p = root / f"builtin{k}.fmu"
            p.write_bytes(data)
            builtin[key] = str(p)
        spec_json = dict(payload["spec"], base_dir=str(root))
        rec = _run_isolated(spec_json, root / "out", builtin, payload["timeout"])
        run_dir = root / "out" / "runs" / spec_json["run_id"]
        files = {n: (run_dir / n).read_bytes() for n in RETURNED if (run_dir / n).is_file()}
    return {"record": rec, "files": files}


def _run_isolated(spec_json: dict, out: Path, builtin: dict, timeout: float) -> dict:
    from testbed.campaign.execute import error_record

    spec = RunSpec.from_json(spec_json)
    run_dir = out / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    sp, bp = out / "spec.json", out / "builtin.json"
    sp.write_text(json.dumps(spec_json))
    bp.write_text(json.dumps(builtin))
    with (run_dir / "console.log").open("w") as log:
        try:
            proc = subprocess.run([sys.executable, "-m", "testbed.campaign.worker", str(sp), str(out), str(bp)],
                                  stdout=log, stderr=subprocess.STDOUT, timeout=timeout)
        except subprocess.TimeoutExpired:
            return error_record(spec, out, f"timeout: run exceeded {timeout:g} s wall-clock", time.monotonic() - t0)
    rec_path = run_dir / "run.json"
    if proc.returncode == 0 and rec_path.is_file():
        return json.loads(rec_path.read_text())
    if proc.returncode < 0:
        try:
            why = f"worker process died with signal {signal.Signals(-proc.returncode).name}"
        except ValueError:
            why = f"worker process died with signal {-proc.returncode}"
    else:
        why = f"worker process exited with code {proc.returncode} before reporting"
    return error_record(spec, out, why, time.monotonic() - t0)


def store(result: dict, spec: RunSpec, out_dir: Path) -> dict:
    """On the client: write a worker's result into the output folder.

    Only the files of :data:`RETURNED` are written, whatever a worker sends.

    Parameters
    ----------
    result : dict
        What :func:`run_remote` returned.
    spec : RunSpec
        The run, as the client has it.
    out_dir : pathlib.Path
        The campaign's output folder.

    Returns
    -------
    dict
        The record, with the client's spec (also written as ``runs/<run_id>/run.json``).
    """
    from testbed.campaign.execute import write_json_atomic

    run_dir = Path(out_dir) / "runs" / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    for name, data in result["files"].items():
        if name in RETURNED:  # nothing else is written, whatever a worker sends
            (run_dir / name).write_bytes(data)
    rec = result["record"]
    rec["spec"] = spec.to_json()
    write_json_atomic(run_dir / "run.json", rec)
    return rec


def run_on_dask(address, specs, out_dir: Path, builtin: dict, timeout: float, finished) -> None:
    """Submit every spec to a Dask scheduler; call ``finished(record, wall)`` as each completes.

    Each distinct file is scattered once to the cluster, not once per run.

    Parameters
    ----------
    address : str or distributed.Client
        The scheduler's address, or a client (left open).
    specs : iterable of RunSpec
        The runs.
    out_dir : pathlib.Path
        The campaign's output folder.
    builtin : dict
        The built-in FMUs, key -> path.
    timeout : float
        Each run's wall-clock limit [s].
    finished : callable
        ``finished(record, wall)``, with the wall-clock time from submission to completion [s].

    Raises
    ------
    ConfigurationError
        When ``dask.distributed`` is not installed.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigurationError("--scheduler needs dask.distributed: pip install 'testbed[dask]'") from None
    import hashlib

    client = address if hasattr(address, "submit") else Client(address)
    try:
        futures, by_key, started = [], {}, {}
        blobs: dict[str, object] = {}  # content hash -> scattered bytes: each file travels once, not once per run

        def shared(data: bytes):
            h = hashlib.sha256(data).hexdigest()
            if h not in blobs:
                blobs[h] = client.scatter(data, broadcast=False)
            return blobs[h]

        for s in specs:
            key = f"testbed-run-{s.run_id}-{s.spec_hash}"
            payload = task_payload(s, builtin, timeout)
            payload["files"] = {n: shared(d) for n, d in payload["files"].items()}
            payload["builtin"] = {n: shared(d) for n, d in payload["builtin"].items()}
            futures.append(client.submit(run_remote, payload, key=key, pure=False))
            by_key[key], started[key] = s, time.monotonic()
        for fut in as_completed(futures):
            spec = by_key[fut.key]
            finished(store(fut.result(), spec, out_dir), time.monotonic() - started[fut.key])
    finally:
        if client is not address:
            client.close()
