"""Bad input never crashes: each case a tester found is a clear error (exit 2, the key or file named, nothing
written, no traceback), and the resources a run uses are bounded and cleaned up."""

from __future__ import annotations

import json
import os
import shutil
import stat
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from testbed.campaign.spec import CampaignValidationError, load_campaign, parse_overrides
from testbed.cli import main
from testbed.core.errors import ConfigurationError

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
connections = ["cmd.y -> act.u"]
[campaign]
name = "h"
[simulation]
stop_time = 1.0
step_size = 0.1
[blocks.cmd]
kind = "step"
time = 0.2
amplitude = 1.0
[blocks.act]
kind = "first_order"
tau = 0.2
[[criteria]]
name = "y_max"
kind = "max"
signal = "act.y"
limit = 2.0
"""


def run_cli(args, capsys) -> tuple[int, str]:
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out + cap.err


@pytest.mark.parametrize("content, expected", [
    (b"x = 1 # caf\xe9\n", "not UTF-8 text: byte 0xe9 at offset 11 (line 1)"),
    (bytes(range(256)) * 8, "not UTF-8 text"),
    (b"a" + b".a" * 100_000 + b" = 1\n", "nested 100001 levels deep; at most 64 are allowed"),
    (b"a = " + b"[" * 100_000 + b"]" * 100_000 + b"\n", "nested 100000 levels deep"),
])
def test_unreadable_campaign_files_are_one_clear_message(tmp_path, capsys, content, expected):
    f = tmp_path / "bad.toml"
    f.write_bytes(content)
    t0 = time.perf_counter()
    code, out = run_cli(["validate", str(f)], capsys)
    assert code == 2 and expected in out and "Traceback" not in out
    assert len(out) < 2000 and time.perf_counter() - t0 < 20


def test_a_json_file_holding_a_list_is_refused_even_with_set(tmp_path, capsys):
    f = tmp_path / "list.json"
    f.write_text("[1, 2, 3]")
    code, out = run_cli(["validate", str(f), "--set", "simulation.stop_time=2"], capsys)
    assert code == 2 and "the top level must be a table (TOML) or an object (JSON), got list" in out


@pytest.mark.parametrize("edit, expected", [
    (("tau = 0.2", "tau = true"), "blocks.act: tau: expected a number, got the boolean true"),
    (("tau = 0.2", 'tau = "2.0"'), "tau: expected a number, got the string '2.0'"),
    (("limit = 2.0", "limit = false"), "limit: expected a number, got the boolean false"),
    (("stop_time = 1.0", "stop_time = inf"), "simulation.stop_time: Input should be a finite number"),
    (("stop_time = 1.0", "stop_time = 1e300"), "is 1e+301 steps, more than max_steps = 100000000"),
])
def test_strict_types_and_bounded_runs(tmp_path, capsys, edit, expected):
    f = tmp_path / "c.toml"
    f.write_text(GOOD.replace(*edit))
    code, out = run_cli(["validate", str(f)], capsys)
    assert code == 2 and expected in out, out


def test_monte_carlo_distributions_and_run_count(tmp_path):
    f = tmp_path / "mc.toml"
    f.write_text(GOOD + '\n[sweep.monte_carlo]\nruns = 4\n'
                        'draws = { "act.tau" = { dist = "uniform", low = 2.0, high = 1.0 } }\n')
    with pytest.raises(CampaignValidationError) as e:
        load_campaign(f)
    assert any("uniform: low 2 must not be above high 1" in p for p in e.value.problems)
    f.write_text(GOOD + '\n[sweep.monte_carlo]\nruns = 1000000000\n'
                        'draws = { "act.tau" = { dist = "uniform", low = 0.1, high = 1.0 } }\n')
    t0 = time.perf_counter()
    with pytest.raises(CampaignValidationError) as e:
        load_campaign(f)
    assert time.perf_counter() - t0 < 10
    assert any("the sweep produces 1000000000 runs, more than max_runs = 100000" in p for p in e.value.problems)


def test_a_large_monte_carlo_campaign_is_expanded_lazily(tmp_path):
    f = tmp_path / "mc.toml"
    f.write_text(GOOD + '\n[sweep.monte_carlo]\nruns = 20000\n'
                        'draws = { "act.tau" = { dist = "uniform", low = 0.1, high = 1.0 } }\n')
    t0 = time.perf_counter()
    c = load_campaign(f)
    assert time.perf_counter() - t0 < 15
    assert len(c.runs) == 20000
    r = c.runs[12345]
    assert r.index == 12345 and 0.1 <= r.params["act.tau"] <= 1.0
    assert c.runs[12345].run_id == r.run_id  # the same draw every time it is expanded


def test_messages_are_capped(tmp_path):
    f = tmp_path / "many.toml"
    f.write_text(GOOD.replace("tau = 0.2", "tau = 0.2\n" + "\n".join(f"k{i} = 1" for i in range(5000))))
    with pytest.raises(CampaignValidationError) as e:
        load_campaign(f)
    assert len(e.value.problems) == 5000
    text = str(e.value)
    assert "... and 4950 more problem(s)" in text and len(text) < 20_000


def test_out_naming_a_file_is_a_clear_error(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text(GOOD)
    taken = tmp_path / "taken"
    taken.write_text("not a folder")
    code, out = run_cli(["run", str(f), "--out", str(taken)], capsys)
    assert code == 2 and "is a file; the results of a campaign go into a folder" in out
    assert taken.read_text() == "not a folder"


def test_a_python_block_that_is_not_a_block_class_is_never_called(tmp_path, capsys):
    f = tmp_path / "sec.toml"
    f.write_text(GOOD.replace('kind = "first_order"\ntau = 0.2',
                              'kind = "python"\nclass = "os:system"\nparams = { command = "touch pwned" }'))
    os.chdir(tmp_path)
    code, out = run_cli(["validate", str(f)], capsys)
    assert code == 2 and "'os:system' is not a testbed Block subclass" in out and "was not called" in out
    assert not (tmp_path / "pwned").exists()


def test_a_csv_outside_the_campaign_folder_is_never_quoted(tmp_path, capsys):
    secret = tmp_path / "elsewhere" / "secret.csv"
    secret.parent.mkdir()
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n1\n")
    camp = tmp_path / "camp"
    camp.mkdir()
    f = camp / "c.toml"
    f.write_text(GOOD.replace('kind = "step"\ntime = 0.2\namplitude = 1.0', f'kind = "csv"\npath = "{secret}"'))
    code, out = run_cli(["validate", str(f)], capsys)
    assert code == 2 and "no time column 'time'" in out and "bin/bash" not in out


# --- FMUs ----------------------------------------------------------------------------------------------------------
def _fmu_with(tmp_path, base: Path, extra: dict[str, bytes] | None = None, link: str | None = None,
              md: bytes | None = None) -> Path:
    out = tmp_path / "bad.fmu"
    with zipfile.ZipFile(base) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if md is not None and info.filename == "modelDescription.xml":
                data = md
            dst.writestr(info, data)
        for name, data in (extra or {}).items():
            dst.writestr(name, data)
        if link:
            zi = zipfile.ZipInfo(link)
            zi.external_attr = (stat.S_IFLNK | 0o777) << 16
            dst.writestr(zi, "/etc")
    return out


def test_fmu_archives_that_could_harm_are_refused(plant_fmus, tmp_path, monkeypatch):
    from testbed.blocks.fmu_block import FMUBlock

    base = plant_fmus[("point_mass", 2, "cs")]
    with pytest.raises(ConfigurationError, match="is a symbolic link"):
        FMUBlock("p", _fmu_with(tmp_path, base, link="resources/etc"))
    with pytest.raises(ConfigurationError, match="is a folder; an FMU is a .fmu file"):
        FMUBlock("p", tmp_path)
    bomb = _fmu_with(tmp_path, base, extra={"resources/zeros.bin": bytes(64 * 2**20)})
    with pytest.raises(ConfigurationError, match="unpacks to [0-9]+ times its compressed size.*TESTBED_FMU_MAX_RATIO"):
        FMUBlock("p", bomb)
    monkeypatch.setenv("TESTBED_FMU_MAX_RATIO", "100000")
    monkeypatch.setenv("TESTBED_FMU_MAX_UNPACKED_MB", "4")
    with pytest.raises(ConfigurationError, match="would unpack to 64.*more than the limit of 4 MiB"):
        FMUBlock("p", bomb)
    monkeypatch.setenv("TESTBED_FMU_MAX_UNPACKED_MB", "128")
    assert FMUBlock("p", bomb).md is not None  # the override lets it through


def test_a_model_description_with_a_doctype_is_refused(plant_fmus, tmp_path):
    from testbed.blocks.fmu_block import FMUBlock

    base = plant_fmus[("point_mass", 2, "cs")]
    with zipfile.ZipFile(base) as z:
        md = z.read("modelDescription.xml").decode()
    head, _, rest = md.partition("?>")
    evil = head + '?>\n<!DOCTYPE fmiModelDescription [<!ENTITY x SYSTEM "file:///etc/passwd">]>' + rest
    with pytest.raises(ConfigurationError, match="declares a DOCTYPE"):
        FMUBlock("p", _fmu_with(tmp_path, base, md=evil.encode()))


def test_an_fmu_block_unpacks_its_fmu_once_per_run(plant_fmus, tmp_path, monkeypatch):
    from testbed.blocks.fmu_block import FMUBlock
    from testbed.core import Diagram, Simulator
    from testbed.fmi import archive

    calls = []
    real = archive.safe_extract
    monkeypatch.setattr(archive, "safe_extract", lambda p, d: (calls.append(d), real(p, d))[1])
    blk = FMUBlock("p", plant_fmus[("point_mass", 2, "cs")], start_values={"ux": 0.0, "uy": 0.0})
    assert calls == []  # reading the model description unpacks nothing
    Simulator(Diagram([blk]), 0.1, workdir=tmp_path / "w").run(0.2)
    assert len(calls) == 1


# --- temporary folders and the build cache -------------------------------------------------------------------------
def test_a_crashed_runs_temporary_files_are_removed_by_the_parent(tmp_path):
    from testbed.campaign.runner import run_campaign

    f = tmp_path / "c.toml"
    f.write_text("""
connections = []
[campaign]
name = "tmpfiles"
[simulation]
stop_time = 1.0
step_size = 0.1
timeout_s = 5.0
[blocks.m]
kind = "python"
class = "campaign_blocks:LeaveTemp"
[sweep.grid]
"m.params" = [{ mode = "segfault" }, { mode = "hang" }]
[[criteria]]
name = "y"
kind = "max"
signal = "m.y"
limit = 10.0
""")
    res = run_campaign(f, tmp_path / "out", workers=2, report=False)
    assert [r["status"] for r in res.records] == ["error", "error"]
    for r in res.records:
        assert not (tmp_path / "out" / "runs" / r["run_id"] / "tmp").exists()
    assert "made a temporary folder in" in (tmp_path / "out" / "runs" / res.records[0]["run_id"] /
                                            "console.log").read_text()


def test_a_killed_command_leaves_its_scratch_folder_for_the_next_to_remove(tmp_path, monkeypatch):
    from testbed.native import scratch

    monkeypatch.setenv("TESTBED_CACHE", str(tmp_path / "cache"))
    root = tmp_path / "cache" / "tmp"
    dead = root / "999999999"
    dead.mkdir(parents=True)
    (dead / "testbed-jsbsim-check-x").mkdir()
    mine = root / str(os.getpid())
    old = scratch.tempfile.tempdir
    try:
        d = scratch.use_process_scratch()
        assert d == mine and not dead.exists()
    finally:
        scratch.tempfile.tempdir = old
        shutil.rmtree(mine, ignore_errors=True)


def test_the_build_cache_evicts_least_recently_used_entries_above_its_cap(tmp_path, monkeypatch, capsys):
    from testbed.native import cache

    monkeypatch.setenv("TESTBED_CACHE", str(tmp_path / "cache"))
    now = time.time()
    for i, age in enumerate((5000, 4000, 3000, 10)):
        d = tmp_path / "cache" / "filters" / f"e{i}"
        d.mkdir(parents=True)
        (d / "lib.so").write_bytes(b"x" * 2**20)
        os.utime(d, (now - age, now - age))
    removed = cache.evict(int(2.5 * 2**20), now=now)
    assert [e.path.name for e in removed] == ["e0", "e1"]  # the oldest first, until under the cap
    removed = cache.evict(0, now=now)
    assert [e.path.name for e in removed] == ["e2"]  # e3 was used 10 s ago: kept whatever the cap says
    assert main(["cache", "info"]) == 0 and "filters" in capsys.readouterr().out
    assert main(["cache", "clear"]) == 0 and "removed 1 entries" in capsys.readouterr().out
    assert cache.entries() == []


def test_set_on_a_sweep_key_and_a_list_index():
    assert parse_overrides(['sweep.grid."a.b"=[1, 2]', "criteria.0.limit=3"]) == \
        {'sweep.grid."a.b"': [1, 2], "criteria.0.limit": 3}
    with pytest.raises(CampaignValidationError):
        parse_overrides(["nothing"])


DASK = """
connections = ["cmd.y -> plant.ux"]
[campaign]
name = "remote"
[simulation]
stop_time = 1.0
step_size = 0.01
[blocks.cmd]
kind = "csv"
path = "data/force.csv"
column = "f"
[blocks.plant]
kind = "fmu"
path = "builtin:point_mass"
start_values = { uy = 0.0 }
[sweep.grid]
"plant.start_values" = [{ uy = 0.0, m = 1.0 }, { uy = 0.0, m = 2.0 }]
[[criteria]]
name = "x_max"
kind = "max"
signal = "plant.x"
limit = 10.0
"""


def test_dask_workers_need_no_shared_file_system(tmp_path):
    distributed = pytest.importorskip("distributed")
    import pickle

    from testbed.campaign import dask_backend
    from testbed.campaign.fmu_cache import builtin_fmus_for
    from testbed.campaign.runner import run_campaign

    camp = tmp_path / "client" / "campaign"
    (camp / "data").mkdir(parents=True)
    (camp / "data" / "force.csv").write_text("time,f\n0,0\n0.5,1\n1,0\n")
    f = camp / "remote.toml"
    f.write_text(DASK)
    c = load_campaign(f)
    # nothing a worker receives names a path of the client
    payload = dask_backend.task_payload(c.runs[0], builtin_fmus_for(c), 60.0)
    blob = pickle.dumps(payload)
    assert str(tmp_path).encode() not in blob and b"/.cache/" not in blob
    run_campaign(c, tmp_path / "client" / "local", workers=2, report=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  local_directory=str(tmp_path / "workers")) as cl:
        res = run_campaign(c, tmp_path / "client" / "dask", scheduler=cl.scheduler_address, report=False)
    assert res.counts["passed"] == 2
    loc, dsk = tmp_path / "client" / "local", tmp_path / "client" / "dask"
    assert (loc / "summary.csv").read_bytes() == (dsk / "summary.csv").read_bytes()
    for r in res.records:
        a, b = loc / "runs" / r["run_id"], dsk / "runs" / r["run_id"]
        assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
        assert json.loads((a / "run.json").read_text())["spec"] == json.loads((b / "run.json").read_text())["spec"]


def test_a_monte_carlo_report_reads_only_the_runs_it_draws(tmp_path, monkeypatch):
    from testbed.campaign import report
    from testbed.campaign.runner import run_campaign

    f = tmp_path / "mc.toml"
    f.write_text(GOOD + '\n[sweep.monte_carlo]\nruns = 30\n'
                        'draws = { "act.tau" = { dist = "uniform", low = 0.05, high = 0.5 } }\n'
                        '[report]\nmax_overlay_runs = 4\n')
    run_campaign(f, tmp_path / "out", workers=2, report=False)
    read = []
    real = report.read_result
    monkeypatch.setattr(report, "read_result", lambda p: (read.append(p), real(p))[1])
    path = report.write_report(tmp_path / "out")
    assert len(read) == 4  # the drawn runs only; the envelope comes from the profiles in run.json
    figs = report.embedded_data(path.read_text())["figs"]
    assert figs["env0"]["layout"]["title"]["text"] == "Monte Carlo envelope: act.y (30 runs)"


def test_parquet_results_are_judged_and_reported_like_csv(tmp_path):
    pytest.importorskip("pyarrow")
    from testbed.campaign import report
    from testbed.campaign.runner import run_campaign
    from testbed.core.recorder import read_result

    f = tmp_path / "c.toml"
    f.write_text(GOOD)
    a = run_campaign(f, tmp_path / "csv", workers=1, report=False)
    f.write_text(GOOD.replace("step_size = 0.1", "step_size = 0.1\nresult_format = \"parquet\""))
    b = run_campaign(f, tmp_path / "pq", workers=1, report=False)
    ra, rb = a.records[0], b.records[0]
    assert ra["criteria"] == rb["criteria"] and ra["status"] == rb["status"] == "passed"
    ta = read_result(tmp_path / "csv" / "runs" / ra["run_id"] / "timeseries.csv")
    tb = read_result(tmp_path / "pq" / "runs" / rb["run_id"] / "timeseries.parquet")
    assert ta.columns == tb.columns and (ta.data == tb.data).all() and (ta.time == tb.time).all()
    arrays = report.embedded_data(report.write_report(tmp_path / "pq").read_text())["arrays"]
    assert arrays[f"{rb['run_id']}|act.y"] == pytest.approx(list(tb["act.y"]), rel=1e-4)  # drawn from the parquet


def test_a_long_run_streams_its_samples_in_chunks(tmp_path):
    from testbed.blocks.sources import Step
    from testbed.core import Diagram, Simulator

    sim = Simulator(Diagram([Step("s", time=0.5, amplitude=2.0)]), 0.001, workdir=tmp_path / "w")
    sim.stream_to([(tmp_path / "ts.csv", lambda c: True)], chunk=64)
    flushed = []
    real = sim.recorder.flush
    sim.recorder.flush = lambda rows, first, **kw: (flushed.append(len(rows)), real(rows, first, **kw))[1]
    res = sim.run(2.0)
    assert max(flushed) <= 64 and sum(flushed) == 2001  # never more than one chunk in memory
    assert res.time[-1] == pytest.approx(2.0) and res["s.y"][-1] == 2.0 and res["s.y"][0] == 0.0


def test_record_every_keeps_every_nth_sample_and_the_last(tmp_path):
    from testbed.campaign.runner import run_campaign
    from testbed.core.recorder import read_result

    f = tmp_path / "c.toml"
    f.write_text(GOOD.replace("step_size = 0.1", "step_size = 0.01\nrecord_every = 7"))
    rec = run_campaign(f, tmp_path / "out", workers=1, report=False).records[0]
    ts = read_result(tmp_path / "out" / "runs" / rec["run_id"] / "timeseries.csv")
    np.testing.assert_allclose(ts.time[:-1], 0.07 * np.arange(len(ts.time) - 1), atol=1e-12)
    assert ts.time[-1] == pytest.approx(1.0) and len(ts.time) == 100 // 7 + 2
