"""The CLI and the shipped campaigns: every file validates, `testbed list` shows them, the report opens in a browser."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from testbed.campaign.spec import load_campaign
from testbed.cli import main

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGNS = sorted((ROOT / "campaigns").glob("*.toml"))


@pytest.mark.parametrize("path", CAMPAIGNS, ids=[p.stem for p in CAMPAIGNS])
def test_shipped_campaign_validates_and_builds(path):
    c = load_campaign(path)  # includes the dry build of every run's diagram
    assert c.runs


def test_list_shows_aircraft_kinds_and_campaigns(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for needle in ("f16", "c172x", "missile", "jsbsim", "envelope_protection", "quickstart.toml", "doublet"):
        assert needle in out


def test_bench_unknown_name_is_exit_2(capsys):
    assert main(["bench", "nope"]) == 2
    assert "available" in capsys.readouterr().err


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _devtools(browser: str, profile: Path, timeout: float):
    """A headless Chromium driven through the DevTools protocol over a pipe (``--remote-debugging-pipe``: JSON
    messages ending in NUL on fds 3 and 4), no extra package: yields ``call(method, params, session) -> result``."""
    import os

    r_in, w_in = os.pipe()    # the browser reads fd 3
    r_out, w_out = os.pipe()  # and writes fd 4

    def fds():
        os.dup2(r_in, 3)
        os.dup2(w_out, 4)

    proc = subprocess.Popen([browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                             "--disable-background-networking", "--disable-component-update", "--disable-sync",
                             "--window-size=1280,900", f"--user-data-dir={profile}", "--remote-debugging-pipe",
                             "about:blank"], pass_fds=(3, 4), preexec_fn=fds, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    os.close(r_in)
    os.close(w_out)
    out, inp = os.fdopen(w_in, "wb", buffering=0), os.fdopen(r_out, "rb", buffering=0)
    state = {"id": 0, "buf": b""}

    def call(method, params=None, session=None):
        state["id"] += 1
        msg = {"id": state["id"], "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        out.write(json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" in state["buf"]:
                m, state["buf"] = state["buf"].split(b"\0", 1)
                d = json.loads(m)
                if d.get("id") == state["id"]:
                    if "error" in d:
                        raise RuntimeError(f"{method}: {d['error']}")
                    return d["result"]
            chunk = inp.read(1 << 16)
            if not chunk:
                raise RuntimeError("the browser closed its DevTools pipe")
            state["buf"] += chunk

    try:
        yield call
    finally:
        try:
            call("Browser.close")
        except Exception:  # noqa: BLE001 - it may be gone already
            pass
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def render_in_chromium(report: Path, tmp_path: Path, render_all: bool = True) -> tuple[dict, str]:
    """Open a report in headless Chromium: ``({"errors", "plots", "first", "ready_ms", "plotly_ms", "all_ms"}, dom)``.

    The browser runs already (a blank page) when the report is opened, as a user's does. Times are the page's own
    wall clock (``performance.now()``, from navigation start): ``ready_ms`` when its first screen was drawn
    (parsed, data inflated, the plots on that screen drawn; ``first`` of them), ``plotly_ms`` when plotly.js was
    inflated and evaluated (every plot can be drawn from then on), ``all_ms`` and ``plots`` when every plot was
    drawn (``render_all``). ``errors``: uncaught script errors and rejected promises of the page.
    """
    browser = _chromium()
    if browser is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    from contextlib import contextmanager

    tmp_path.mkdir(parents=True, exist_ok=True)
    probe = tmp_path / "probe.html"
    probe.write_text(report.read_text().replace(
        "<head>", "<head><script>window.__errors=[];window.addEventListener('error',function(e){"
        "window.__errors.push(String(e.message));});window.addEventListener('unhandledrejection',function(e){"
        "window.__errors.push(String(e.reason));});</script>", 1))
    count = ("function(){return Array.prototype.filter.call(document.querySelectorAll('.plot'),function(e){"
             "return e.querySelector('.main-svg')}).length}")
    # a page whose promise never settles gives up after 90 s rather than hang the test
    expr = ("Promise.race([new Promise(function(res){setTimeout(function(){res({errors:['no answer in 90 s'],"
            "plots:-1})},90000);}),new Promise(function(res){(function w(){if(location.protocol==='file:'"
            "&&document.readyState!=='loading'"
            "&&(window.testbedReport||document.readyState==='complete'))res();else setTimeout(w,5);})();})"
            ".then(function(){var count=" + count + ",r=window.testbedReport;"
            "if(!r)return {errors:window.__errors.concat(['no report script']),plots:count()};"
            "return r.ready.then(function(){var first=count(),ms=+document.body.dataset.readyMs;"
            + ("return r.renderAll()" if render_all else "return Promise.resolve()") +
            ".then(function(){return {errors:window.__errors.concat(r.state.errors),plots:count(),first:first,"
            "ready_ms:ms,plotly_ms:+document.body.dataset.plotlyMs,all_ms:Math.round(performance.now()),"
            "marks:Object.assign({},document.body.dataset),"
            "dom:document.documentElement.outerHTML};});},"
            "function(e){return {errors:window.__errors.concat([String(e)]),plots:count()};});})])")
    with contextmanager(_devtools)(browser, tmp_path / "profile", 120) as call:
        page = next(t for t in call("Target.getTargets")["targetInfos"] if t["type"] == "page")
        sid = call("Target.attachToTarget", {"targetId": page["targetId"], "flatten": True})["sessionId"]
        call("Page.enable", session=sid)
        call("Page.navigate", {"url": probe.as_uri()}, sid)
        for _ in range(100):
            r = call("Runtime.evaluate", {"expression": expr, "awaitPromise": True, "returnByValue": True}, sid)
            if "exceptionDetails" not in r and r["result"].get("value") is not None:
                break
            time.sleep(0.05)  # the about:blank context was torn down by the navigation: again
        else:
            raise AssertionError(f"the report did not open: {r}")
    payload = r["result"]["value"]
    return payload, payload.pop("dom", "")


def test_report_opens_in_headless_chromium_with_plots_and_no_script_errors(tmp_path):
    if _chromium() is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    from testbed.campaign.runner import run_campaign

    run_campaign(ROOT / "campaigns" / "quickstart.toml", tmp_path, workers=2)
    report = tmp_path / "report.html"
    text = report.read_text()
    assert "http://" not in text.split("<script>", 1)[0] and "src=\"http" not in text  # self-contained
    payload, dom = render_in_chromium(report, tmp_path)
    assert payload["errors"] == []
    from testbed.campaign.report import embedded_data

    figs = embedded_data(text)["figs"]
    assert payload["plots"] == len(figs) >= 4 + 6  # the quickstart's four panels and its runs' plots, each rendered
    assert "Pass/fail matrix" in dom and "Safety-filter interventions" in dom


HOSTILE = """
connections = []
[campaign]
name = "hostile"
[simulation]
stop_time = 1.0
step_size = 0.1
[blocks.c]
kind = "constant"
value = 1.0
[sweep.grid]
"c.unit" = ["<!--<script>", "</script><b>&amp;"]
[[criteria]]
name = "c_max"
kind = "max"
signal = "c.y"
limit = 2.0
[[report.plots]]
title = "c"
signals = ["c.y"]
[[report.plots]]
title = "c again"
signals = ["c.y"]
"""


def test_a_hostile_swept_value_does_not_stop_the_report_plots(tmp_path):
    if _chromium() is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    from testbed.campaign.runner import run_campaign

    f = tmp_path / "hostile.toml"
    f.write_text(HOSTILE)
    run_campaign(f, tmp_path / "out", workers=1)
    text = (tmp_path / "out" / "report.html").read_text()
    for script in re.findall(r"<script[^>]*>(.*?)</script>", text, re.S):
        assert "<!--" not in script and "<b>" not in script  # nothing of the values inside a script element
    from testbed.campaign.report import embedded_data

    data = embedded_data(text)
    assert {tr["name"] for tr in data["figs"]["hist0"]["data"]} == {"unit=<!--<script>", "unit=</script><b>&amp;"}
    payload, _ = render_in_chromium(tmp_path / "out" / "report.html", tmp_path)
    assert payload["errors"] == [] and payload["plots"] == len(data["figs"]) >= 2


def test_committed_campaign_reference_is_the_generated_one(capsys):
    assert main(["schema"]) == 0
    generated = capsys.readouterr().out
    committed = (ROOT / "docs" / "campaign-reference.md").read_text()
    assert committed == generated, "stale docs: run `testbed schema > docs/campaign-reference.md`"


@pytest.mark.parametrize("path", CAMPAIGNS, ids=[p.stem for p in CAMPAIGNS])
def test_every_shipped_campaign_runs_its_first_run_short(path, tmp_path):
    """Smoke run of each shipped campaign (first run, first 2 s); the full runs are checked by the case tests."""
    from testbed.campaign.runner import run_campaign

    c = load_campaign(path, overrides=_short(path, 2.0))
    res = run_campaign(c, tmp_path, workers=1, only=[c.runs[0].run_id], report=False)
    assert res.ran == 1
    # a shortened run proves that the campaign runs, not its claims (its health checks may read otherwise)
    assert res.records[0]["status"] != "error", res.records[0]["message"]


def test_fmu_campaign_runs_into_the_default_relative_results_folder(tmp_path, monkeypatch, capsys):
    """`testbed run FILE` from any folder: results/<name> is relative, and the FMUs unpacked under it instantiate."""
    import csv

    monkeypatch.chdir(tmp_path)
    path = ROOT / "campaigns" / "uam_terrain.toml"
    assert main(["run", str(path), "--set", "simulation.stop_time=0.5", "--workers", "1"]) in (0, 1)
    rows = list(csv.DictReader((tmp_path / "results" / "uam_terrain" / "summary.csv").open()))
    assert rows and all(r["status"] != "error" for r in rows), [r["message"] for r in rows]


def _short(path, t_max: float) -> dict:
    """Overrides that end every run of a campaign file after at most ``t_max`` s (a swept stop time included)."""
    import tomllib

    raw = tomllib.loads(path.read_text())
    # the claims are about the whole run (windows may lie past t_max): a smoke run drops them
    out = {"criteria": [], "metrics": []}
    for part in ("grid", "zip"):
        vals = raw.get("sweep", {}).get(part, {}).get("simulation.stop_time")
        if vals is not None:
            return {**out, f'sweep.{part}."simulation.stop_time"': [min(t_max, float(v)) for v in vals]}
    sim = raw["simulation"]
    h = sim.get("step_size") or 1.0 / sim["rate_hz"]
    t = min(t_max, float(sim["stop_time"]))
    return {**out, "simulation.stop_time": round(t / h) * h}  # a whole number of steps (a script's dt: 0.0083333)


def test_set_overrides_a_key_and_rejects_bad_syntax(capsys):
    from testbed.campaign.spec import CampaignValidationError, parse_overrides

    assert parse_overrides(["simulation.stop_time=2", "stick.amplitude=-0.5", "f16.trim=full"]) == \
        {"simulation.stop_time": 2, "stick.amplitude": -0.5, "f16.trim": "full"}
    with pytest.raises(CampaignValidationError):
        parse_overrides(["nodot=1"])
    c = load_campaign(ROOT / "campaigns" / "quickstart.toml", overrides={"simulation.stop_time": 3.0})
    assert all(r.config["simulation"]["stop_time"] == 3.0 for r in c.runs)
