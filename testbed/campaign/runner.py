"""Running a campaign: isolated worker processes (or a Dask cluster), resume, summary.

Isolation.  Every run executes in a process of its own, forked for that run:
JSBSim and fmpy handles are neither picklable nor thread-safe, an FMU may
segfault, and a fresh process per run also guarantees that no state leaks
from one run into the next (so results do not depend on the worker count or
the order of runs).  The parent watches each child with the run's timeout; a
child that dies (signal, exit) or hangs fails *that* run with the reason,
and the campaign goes on.

Resume.  ``runs/<run_id>/run.json`` is written atomically at the end of each
run and is the source of truth: with ``resume=True`` a run whose run.json
exists with the same spec hash is not run again.  ``summary.csv`` is appended
as runs finish and rewritten, sorted by run index, from all run.json files
at the end, so no row is lost or duplicated whatever point a previous
campaign was killed at.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from pathlib import Path

from testbed.campaign.evaluate import STATUSES
from testbed.campaign.execute import error_record, execute_run, write_json_atomic
from testbed.campaign.fmu_cache import builtin_fmus_for
from testbed.campaign.spec import Campaign, RunSpec, load_campaign
from testbed.campaign.summary import summary_columns, summary_row, timing_columns, write_summary, write_timings
from testbed.core.errors import ConfigurationError


@dataclass
class CampaignResult:
    """Outcome of :func:`run_campaign`.

    Parameters
    ----------
    out_dir : Path
        The results folder.
    records : list of dict
        One record per run (as in each run's ``run.json``): its id, parameters, status, message, criteria and
        statistics.
    ran, skipped : int
        Runs executed now, and runs kept from a previous invocation (``resume``).
    wall_s : float
        Wall-clock time of the call [s].
    counts : dict of str to int
        Runs per status (``passed``, ``passed_within_tolerance``, ``failed``, ``inconclusive``, ``error``).
    """

    out_dir: Path
    records: list[dict]
    ran: int
    skipped: int
    wall_s: float
    counts: dict[str, int] = field(default_factory=dict)


_CONSOLE = None


def _child(spec_json: dict, out_dir: str, builtin: dict, conn) -> None:
    # in the forked child: console output of the run (FMU logs, a crash
    # trace) goes to the run's folder, then run, send the record, and leave
    # without running the parent's atexit handlers
    run_dir = Path(out_dir) / "runs" / spec_json["run_id"]
    run_dir.mkdir(parents=True, exist_ok=True)
    # every temporary file of the run lives in its folder, which the parent removes whatever happens
    tmp = run_dir / "tmp"
    tmp.mkdir(exist_ok=True)
    import tempfile

    tempfile.tempdir = str(tmp)
    os.environ["TMPDIR"] = str(tmp)
    log = os.open(run_dir / "console.log", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(log, 1)
    os.dup2(log, 2)
    import faulthandler

    global _CONSOLE
    _CONSOLE = os.fdopen(log, "w")
    faulthandler.enable(file=_CONSOLE)  # a crash trace lands in console.log, not in the parent's terminal
    try:
        rec = execute_run(RunSpec.from_json(spec_json), Path(out_dir), builtin)
        conn.send({"status": rec["status"], "run_id": rec["run_id"]})
    except BaseException as exc:  # noqa: BLE001 - report whatever happened to the parent
        try:
            conn.send({"crash": f"{type(exc).__name__}: {exc}"})
        except Exception:  # noqa: BLE001
            pass
    finally:
        conn.close()
        os._exit(0)


def _describe_exit(code: int | None) -> str:
    if code is None:
        return "worker did not exit"
    if code < 0:
        try:
            return f"worker process died with signal {signal.Signals(-code).name}"
        except ValueError:
            return f"worker process died with signal {-code}"
    return f"worker process exited with code {code} before reporting"


def _existing(out_dir: Path, runs: list[tuple[str, str]]) -> set[str]:
    """Run ids (of ``(run_id, spec_hash)`` pairs) whose run.json is complete and of the same spec."""
    done = set()
    for run_id, spec_hash in runs:
        p = out_dir / "runs" / run_id / "run.json"
        if p.is_file():
            try:
                rec = json.loads(p.read_text())
            except json.JSONDecodeError:
                continue  # torn write of an older version: run again
            if rec.get("spec_hash") == spec_hash:
                done.add(run_id)
    return done


class _Todo:
    """The runs still to do, as indices; each spec is expanded when its run starts (a 10 000-run campaign
    never holds 10 000 configs)."""

    def __init__(self, campaign: Campaign, indices: list[int]) -> None:
        self.campaign, self.indices = campaign, indices

    def __len__(self) -> int:
        return len(self.indices)

    def __bool__(self) -> bool:
        return bool(self.indices)

    def __iter__(self):
        return (self.campaign.runs[i] for i in self.indices)


def run_campaign(
    path_or_campaign,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    resume: bool = False,
    scheduler: str | None = None,
    progress: bool = False,
    only: list[str] | None = None,
    report: bool = True,
) -> CampaignResult:
    """Run every run of a campaign and write its results.

    Parameters
    ----------
    path_or_campaign : path or Campaign
        The campaign file (or an already loaded campaign).
    out : path, optional
        Output folder; default ``results/<campaign name>/``.
    workers : int, optional
        Parallel worker processes (default: number of CPUs).
    resume : bool
        Keep finished runs of a previous invocation and run only the rest.
    scheduler : str, optional
        Address of a Dask distributed scheduler; runs are sent there instead
        of to local processes (``DASK_SCHEDULER_ADDRESS`` is used when set).
    only : list of str, optional
        Run ids (or indices as strings) to run; the others are left alone.
    progress : bool
        Show a progress bar on the terminal.
    report : bool
        Write report.html at the end.

    Returns
    -------
    CampaignResult
    """
    t0 = time.perf_counter()
    campaign = path_or_campaign if isinstance(path_or_campaign, Campaign) else load_campaign(path_or_campaign)
    out_dir = Path(out) if out is not None else Path("results") / campaign.name
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigurationError(f"--out {str(out_dir)!r} is a file; the results of a campaign go into a folder")
    if workers is not None and workers < 1:
        raise ConfigurationError(f"--workers must be at least 1, got {workers}")
    # one pass over the (lazily expanded) runs: their ids and parameters, no config kept in memory
    index = [(s.index, s.run_id, s.spec_hash, s.params) for s in campaign.runs]
    selected = index
    if only:
        wanted = set(only)
        selected = [e for e in index if e[1] in wanted or str(e[0]) in wanted]
        unknown = sorted(wanted - {e[1] for e in index} - {str(e[0]) for e in index})
        if unknown:
            raise ConfigurationError(f"--only: no run {', '.join(map(repr, unknown))} in campaign {campaign.name!r}; "
                                     f"runs are {[e[1] for e in index][:20]} (or their indices)")
    if not resume and not only and (out_dir / "runs").exists():
        shutil.rmtree(out_dir / "runs")
        (out_dir / "summary.csv").unlink(missing_ok=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "campaign.json", {
        "name": campaign.name, "file": str(campaign.path), "source": campaign.raw,
        "runs": [{"run_id": rid, "index": i, "params": params} for i, rid, _, params in index],
        "swept": campaign.swept})
    done = _existing(out_dir, [(rid, h) for _, rid, h, _ in selected]) if resume else {}
    todo = _Todo(campaign, [i for i, rid, _, _ in selected if rid not in done])
    builtin = builtin_fmus_for(campaign) if todo else {}
    columns = summary_columns(campaign)
    summary_path = out_dir / "summary.csv"
    scheduler = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    timeout = campaign.model.simulation.timeout_s

    bar = _Progress(len(selected), len(done), enabled=progress)

    worker_wall: dict[str, float] = {}

    def finished(rec: dict, wall: float | None = None) -> None:
        if wall is not None:
            worker_wall[rec["run_id"]] = wall
        with summary_path.open("a") as fh:
            if fh.tell() == 0:
                fh.write(",".join(columns) + "\n")
            fh.write(summary_row(rec, columns) + "\n")
        bar.advance(rec["status"])

    if scheduler:
        from testbed.campaign.dask_backend import run_on_dask

        run_on_dask(scheduler, todo, out_dir, builtin, timeout, finished)
    else:
        _run_local(todo, out_dir, builtin, timeout, workers or os.cpu_count() or 1, finished)
    bar.close()

    records = []
    for _, rid, _, _ in index:
        p = out_dir / "runs" / rid / "run.json"
        if p.is_file():
            rec = json.loads(p.read_text())
            rec.pop("spec", None)  # the summary needs the outcome, not the resolved config of every run
            records.append(rec)
    write_summary(summary_path, records, columns, campaign.model.health.baseline)
    write_timings(out_dir / "timings.csv", records, timing_columns(campaign), worker_wall)
    counts = {k: sum(1 for r in records if r["status"] == k) for k in STATUSES}
    if report:
        from testbed.campaign.report import write_report

        write_report(out_dir, campaign=campaign)
    return CampaignResult(out_dir, records, len(todo), len(done), time.perf_counter() - t0, counts)


def _warm_up(todo) -> None:
    """Import, in the parent, what every run imports, so that each forked run starts warm.

    A run is a fork of the parent: importing jsbsim, fmpy, casadi and the filter code once here instead of in
    every child removes most of the per-run overhead while each run keeps its own process.
    """
    import importlib

    for mod in ("numpy", "scipy.linalg", "casadi", "fmpy", "jsbsim", "testbed.blocks.jsbsim_block",
                "testbed.blocks.fmu_block", "testbed.filters", "testbed.campaign.evaluate", "testbed.core.result"):
        try:
            importlib.import_module(mod)
        except ImportError:  # an optional part missing: the run that needs it reports it
            pass


def _run_local(todo, out_dir: Path, builtin: dict, timeout: float, workers: int, finished) -> None:
    ctx = mp.get_context("fork" if sys.platform != "win32" else "spawn")
    if todo:
        _warm_up(todo)
    queue = iter(todo)
    nxt = next(queue, None)
    active: dict = {}  # sentinel -> (proc, conn, spec, t_start)

    def done(sentinel) -> tuple:
        proc, conn, spec, started = active.pop(sentinel)
        conn.close()
        # whatever the child left in its temporary folder (an unpacked FMU, JSBSim output) goes with it, also
        # after a crash, a kill or a timeout
        shutil.rmtree(out_dir / "runs" / spec.run_id / "tmp", ignore_errors=True)
        return proc, spec, started

    while nxt is not None or active:
        while nxt is not None and len(active) < workers:
            parent, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child, args=(nxt.to_json(), str(out_dir), builtin, child), daemon=True)
            proc.start()
            child.close()
            active[proc.sentinel] = (proc, parent, nxt, time.monotonic())
            nxt = next(queue, None)
        now = time.monotonic()
        deadline = min(t + timeout for (_, _, _, t) in active.values())
        ready = wait(list(active), timeout=max(0.0, deadline - now))
        now = time.monotonic()
        for sentinel in list(active):
            proc, conn, spec, started = active[sentinel]
            if sentinel in ready:
                proc.join()
                msg = None
                try:
                    if conn.poll():
                        msg = conn.recv()
                except (EOFError, OSError):
                    msg = None
                done(sentinel)
                if msg and "status" in msg:
                    rec = json.loads((out_dir / "runs" / spec.run_id / "run.json").read_text())
                else:
                    reason = msg["crash"] if msg and "crash" in msg else _describe_exit(proc.exitcode)
                    rec = error_record(spec, out_dir, reason, now - started)
                finished(rec, now - started)
            elif now - started >= timeout:
                proc.kill()
                proc.join()
                done(sentinel)
                finished(error_record(spec, out_dir, f"timeout: run exceeded {timeout:g} s wall-clock",
                                      now - started), now - started)


class _Progress:
    """A rich progress bar (runs done, failed, time left), refreshed from the main loop (no thread)."""

    def __init__(self, total: int, already: int, enabled: bool) -> None:
        self.enabled = enabled and total > 0
        self.failed = 0
        if not self.enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.p = Progress(TextColumn("[bold]runs"), BarColumn(), MofNCompleteColumn(),
                          TextColumn("{task.fields[failed]} failed/inconclusive/error"), TimeRemainingColumn(),
                          auto_refresh=False, transient=False)
        self.p.start()
        self.task = self.p.add_task("runs", total=total, completed=already, failed=0)
        self.p.refresh()

    def advance(self, status: str) -> None:
        if status not in ("passed", "passed_within_tolerance"):
            self.failed += 1
        if self.enabled:
            self.p.update(self.task, advance=1, failed=self.failed)
            self.p.refresh()

    def close(self) -> None:
        if self.enabled:
            self.p.stop()
