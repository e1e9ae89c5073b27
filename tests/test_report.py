"""report.html read as an engineer would: each finding of the report review checked (issue "Reports an engineer reads
at a glance"), the size and the time to open in a real browser, and the static figures."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from test_cli import _chromium, render_in_chromium

from testbed.campaign import report
from testbed.campaign.report import (
    _numeric_grid,
    continuous,
    decimate,
    embedded_data,
    failure_interval,
    short_names,
    sweep_labels,
    vehicles,
)
from testbed.campaign.spec import load_campaign

ROOT = Path(__file__).resolve().parents[1]


def _records(path: Path) -> list[dict]:
    c = load_campaign(path, check_build=False)
    return [{"run_id": r.run_id, "index": r.index, "params": r.params} for r in c.runs]


@pytest.fixture(scope="module")
def quickstart(tmp_path_factory):
    from testbed.campaign.runner import run_campaign

    out = tmp_path_factory.mktemp("quickstart")
    run_campaign(ROOT / "campaigns" / "quickstart.toml", out, workers=2)
    text = (out / "report.html").read_text()
    return out, text, embedded_data(text)


def _resolve(data: dict, v):
    return data["arrays"][v[1:]] if isinstance(v, str) and v.startswith("@") else v


# -- labels -------------------------------------------------------------------------------------------------------

def test_point_mass_pillar_labels_are_distinct_and_name_the_keys_apart():
    recs = _records(ROOT / "campaigns" / "point_mass_pillar.toml")
    labels, keys, names = sweep_labels(recs)
    assert len(set(labels.values())) == len(recs) == 24
    # the two effectiveness keys end alike: a label never shows a bare "effectiveness" twice
    assert not any(lab.count("effectiveness=") > 1 for lab in labels.values())
    assert names["faultx.effectiveness"] == "faultx.effectiveness"
    assert names["faulty.effectiveness"] == "faulty.effectiveness"
    # only what tells the runs apart: the form, the fault, the mass model; not the nine zipped keys
    assert keys == ["filter.form", "faultx.effectiveness", "ctrl.plant.m_nominal"]


def test_monte_carlo_labels_are_short():
    recs = _records(ROOT / "campaigns" / "c172x_autopilot_gust.toml")
    labels, _, _ = sweep_labels(recs)
    assert all("properties." not in lab and "atmosphere/" not in lab for lab in labels.values())
    assert all(re.fullmatch(r"randomseed=\d, severity=\d( #\d+)?", lab) for lab in labels.values()), labels
    assert len(set(labels.values())) == len(recs)


def test_short_names_keep_a_tail_no_other_key_ends_with():
    assert short_names(["a.b.tau", "c.tau", "x.gain"]) == {"a.b.tau": "b.tau", "c.tau": "c.tau", "x.gain": "gain"}
    # a tail is whole segments: "ic/vc-kts" does not end with "kts" of another key
    assert short_names(["f16.ic.ic/vc-kts", "pilot.kts"]) == {"f16.ic.ic/vc-kts": "vc-kts", "pilot.kts": "kts"}


def test_values_get_the_digits_that_tell_them_apart():
    recs = [{"run_id": f"r{i}", "index": i, "params": {"k.gain": v}} for i, v in enumerate([1.00001, 1.00002])]
    labels, _, _ = sweep_labels(recs)
    assert labels["r0"] != labels["r1"] and labels["r0"] == "gain=1.00001"


# -- angles, decimation, Wilson -------------------------------------------------------------------------------------

def test_angles_are_unwrapped_and_other_signals_kept():
    true = np.linspace(0.0, 720.0, 200)                    # two full turns
    wrapped = (true + 180.0) % 360.0 - 180.0
    un = continuous(wrapped, "deg")
    assert np.max(np.abs(np.diff(un))) < 10 and np.allclose(un - un[0], true - true[0])
    assert np.allclose(continuous(np.radians(wrapped), "rad"), np.radians(un))
    jump = np.array([0.0, 300.0, 0.0])
    assert continuous(jump, "ft").tolist() == jump.tolist()  # not an angle: unchanged


def test_decimation_keeps_every_peak():
    t = np.linspace(0, 100, 100_001)
    y = np.sin(t)
    y[54_321] = 7.0
    td, yd = decimate(t, y, buckets=500)
    assert len(td) <= 3 * 500 + 1 and yd.max() == 7.0 and yd.min() == y.min()
    assert np.all(np.diff(td) > 0)


def test_failure_rate_interval_is_scipys_wilson():
    from scipy.stats import binomtest

    for k, n in [(0, 10), (3, 17), (25, 1000), (10, 10)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert failure_interval(k, n) == (ci.low, ci.high)
    assert failure_interval(0, 0) == (0.0, 1.0)


# -- the quickstart report ------------------------------------------------------------------------------------------

def test_quickstart_report_overview_comes_first_and_links_every_run(quickstart):
    out, text, _ = quickstart
    body = text.split("<body>", 1)[1]
    assert body.index('id="statusmatrix"') < body.index('id="passfail"') < body.index('id="histories"')
    runs = [p.name for p in (out / "runs").iterdir()]
    matrix = body.split('id="statusmatrix"', 1)[1].split("</table>", 1)[0]
    for rid in runs:
        assert f'href="#run-{rid}"' in matrix and f'<section class="run" id="run-{rid}">' in body
        section = body.split(f'id="run-{rid}">', 1)[1].split("</section>", 1)[0]
        for href in re.findall(r'href="(runs/[^"]+)"', section):
            assert (out / href).is_file(), href  # the links to timeseries.csv and run.json open the files
        assert "timeseries.csv" in section and "run.json" in section
    # five statuses, each counted in the overview
    for word in ("passed", "passed within tolerance", "failed", "inconclusive", "error"):
        assert f"</b> {word}</span>" in body


def test_quickstart_report_angles_units_and_labels(quickstart):
    _, text, data = quickstart
    figs = data["figs"]
    alpha = figs["hist0"]
    assert alpha["layout"]["yaxis"]["title"]["text"] == "f16.aero/alpha-deg [deg]"
    for tr in alpha["data"]:
        if not tr.get("name"):   # the base line of a violation fill
            continue
        y = np.array([np.nan if v is None else v for v in _resolve(data, tr["y"])], float)
        assert np.nanmax(np.abs(np.diff(y))) < 90, tr["name"]  # continuous: no wrap at +-180 deg
    tumbling = [tr for tr in alpha["data"] if "bypass=true" in tr.get("name", "")
                and max(abs(v) for v in _resolve(data, tr["y"]) if v is not None) > 180]
    assert tumbling  # the unprotected runs do go past 180 deg: drawn on, not wrapped
    # the barrier panel: the alpha barrier and the load-factor barrier on axes of their own
    bar = figs["hist3"]
    axes = {(tr["yaxis"], tr["name"].rsplit(" · ", 1)[-1]) for tr in bar["data"] if tr.get("name")}
    assert {a for a, n in axes if n == "protection.alpha_max.h"} == {"y"}
    assert {a for a, n in axes if n == "protection.nz_max.h"} == {"y2"}
    # labels say what differs, briefly
    names = {tr["name"] for f in figs.values() for tr in f["data"] if tr.get("name")}
    assert "amplitude=0.6, bypass=true" in names and not any("stick.amplitude=" in n for n in names)
    # one meaning per line style: in a panel, a style names a signal that shares its axis, stated under it
    cmd = figs["hist2"]
    dash = {tr["name"].rsplit(" · ", 1)[-1]: tr["line"]["dash"] for tr in cmd["data"] if "line" in tr}
    assert dash == {"protection.elevator_nom": "solid", "protection.elevator": "dash"}
    assert "solid: protection.elevator_nom" in cmd["caption"] and "dash: protection.elevator" in cmd["caption"]


def test_quickstart_table_headers_have_units(quickstart):
    _, text, _ = quickstart
    heads = text.split('id="filterstats"', 1)[1].split("</tr>", 1)[0]
    for h in ("share of steps active [%]", "solve time, median [µs]", "solve time, 99th percentile [µs]",
              "activations [count]", "infeasible [steps]"):
        assert f"<th>{h}</th>" in heads
    assert "solve p50" not in text
    crit = text.split('id="passfail"', 1)[1].split("</tr>", 1)[0]
    assert "value / margin [deg]" in crit and "value / margin [s]" in crit  # alpha and the time outside


def test_quickstart_shades_only_the_claims_that_did_not_hold(quickstart, tmp_path):
    from testbed.campaign.runner import run_campaign

    _, _, data = quickstart
    for fid in ("hist0", "hist1"):
        f = data["figs"][fid]
        # no shading of whole time intervals across the panel
        assert not [s for s in f["layout"]["shapes"] if s["type"] == "rect" and s.get("yref", "").endswith("domain")]
        # every protected run holds its limits, and the unprotected runs leave the envelope by their claim
        # (expect = "fail"): nothing is shaded
        assert not [tr for tr in f["data"] if tr.get("fill") == "tonexty"]
    # the push-over against a -4 deg alpha claim (it holds -4.53 deg): only that run is shaded, on the alpha panel
    text = (ROOT / "campaigns" / "quickstart.toml").read_text()
    text = text.replace('"stick.amplitude" = [-1.0, -0.5, 0.6]', '"stick.amplitude" = [-1.0, 0.6]')
    text = text.replace('signal = "f16.aero/alpha-deg"\nlimit = -5.0', 'signal = "f16.aero/alpha-deg"\nlimit = -4.0')
    assert "limit = -4.0" in text
    camp = tmp_path / "quickstart_tight.toml"
    camp.write_text(text)
    run_campaign(camp, tmp_path / "out", workers=2)
    data = embedded_data((tmp_path / "out" / "report.html").read_text())
    fills = [tr for tr in data["figs"]["hist0"]["data"] if tr.get("fill") == "tonexty"]
    assert fills and {tr["legendgroup"] for tr in fills} == {_run(data, "amplitude=0.6, bypass=false", "hist0")}
    assert not [tr for tr in data["figs"]["hist1"]["data"] if tr.get("fill") == "tonexty"]


def _run(data, label, fid):
    return next(tr["legendgroup"] for tr in data["figs"][fid]["data"] if tr.get("name") == label)


def test_quickstart_pairs_each_protected_run_with_its_bypassed_twin(quickstart):
    _, text, data = quickstart
    twins = [f for k, f in data["figs"].items() if k.startswith("twin")]
    assert len(twins) == 3 and "Filtered vs unfiltered" in text
    for f in twins:
        names = [tr["name"] for tr in f["data"] if tr.get("name")]
        prot = {n.split(" · ")[0] for n in names if not n.startswith("twin: ")}
        tw = {n[len("twin: "):] for n in names if n.startswith("twin: ")}
        assert len(prot) == len(tw) == 1
        assert prot.pop().replace("bypass=false", "bypass=true") == tw.pop()  # the same draw, bypassed


def test_quickstart_run_sections_plot_their_criteria_and_filter(quickstart):
    _, _, data = quickstart
    figs = data["figs"]
    crit = [k for k in figs if re.fullmatch(r"run\d+c", k)]
    filt = [k for k in figs if re.fullmatch(r"run\d+fprotection", k)]
    assert len(crit) == 6 and len(filt) == 3  # every run's criteria; the filter of each protected run
    f = figs[filt[0]]
    ytitles = [v["title"]["text"] for k, v in f["layout"].items() if k.startswith("yaxis")]
    assert ytitles[0] == "status" and ytitles[1].startswith("|u - u*|")
    # the failing run's section plots the signal of its failing criterion with limit and tolerance band
    push = next(k for k in crit if "amplitude=0.6, bypass=false" in figs[k]["layout"]["title"]["text"])
    shapes = figs[push]["layout"]["shapes"]
    assert any(s["type"] == "line" and s["y0"] == -5.0 for s in shapes)
    assert any(s["type"] == "rect" and {s["y0"], s["y1"]} == {-5.5, -5.0} for s in shapes)


def test_quickstart_report_is_small_and_opens_fast_in_chromium(quickstart, tmp_path):
    if _chromium() is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    out, _, data = quickstart
    size = (out / "report.html").stat().st_size
    assert size <= 3_000_000, size
    payload = _open(out / "report.html", tmp_path)
    dom = payload["dom"]
    assert payload["errors"] == []
    assert payload["plots"] == len(data["figs"])  # every figure drawn
    assert payload["open_ms"] < 3000, payload
    assert "Pass/fail matrix" in dom and "Safety-filter interventions" in dom


def _open(path: Path, tmp_path: Path) -> dict:
    """The fastest of up to three opens (the machine is shared: one open may wait for another process); each
    open draws every plot and counts them."""
    best = None
    for i in range(3):
        payload, dom = render_in_chromium(path, tmp_path / f"open{i}")
        payload["dom"] = dom
        payload["open_ms"] = max(payload.get("ready_ms", 1e9), payload.get("plotly_ms", 1e9))
        if best is None or payload["open_ms"] < best["open_ms"]:
            best = payload
        if best["open_ms"] < 3000 or payload["errors"]:
            break
    return best


# -- criterion signals are always plotted ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["c172x_autopilot_gust", "quickstart", "f16_gcas", "point_mass_pillar"])
def test_every_criterion_signal_has_a_panel(name):
    c = load_campaign(ROOT / "campaigns" / f"{name}.toml", check_build=False)
    panels = report.Report._panels(SimpleNamespace(model=c.model))
    shown = {s for p in panels for s in p.signals}
    for crit in c.model.criteria:
        if getattr(crit, "signal", None) and crit.kind not in ("filter_health", "plausible"):
            assert crit.signal in shown, crit.name
    if name == "c172x_autopilot_gust":
        nz = next(p for p in panels if "c172.accelerations/Nz" in p.signals)
        assert nz.auto and nz.limits["c172.accelerations/Nz"].upper  # with its limit


# -- envelope map and flight paths ------------------------------------------------------------------------------------

def test_envelope_grid_is_found_in_separate_and_in_dict_valued_keys():
    recs = [{"params": {"a.speed": v, "b.h": h, "c.x": "s"}} for v in (1.0, 2.0, 3.0) for h in (10.0, 20.0)]
    assert _numeric_grid(recs) == ("a.speed", "b.h")
    # a grid over one dict-valued key (the envelope map: "f16.ic" = {h, vc} per point), altitude on y
    recs = [{"params": {"f16.ic": {"ic/h-sl-ft": h, "ic/vc-kts": v}, "stick.amplitude": s}}
            for h in (5000.0, 15000.0, 30000.0) for v in (250.0, 400.0, 550.0) for s in (-1.0, 1.0)]
    assert _numeric_grid(recs) == ("f16.ic.ic/vc-kts", "f16.ic.ic/h-sl-ft")
    # Monte Carlo draws are not a grid
    rng = np.random.default_rng(0)
    assert _numeric_grid([{"params": {"a": float(x), "b": float(y)}} for x, y in rng.random((100, 2))]) is None


MAP = """
connections = ["cmd.y -> act.u"]
[campaign]
name = "map"
[simulation]
stop_time = 1.0
step_size = 0.05
[blocks.cmd]
kind = "step"
time = 0.1
amplitude = 1.0
[blocks.act]
kind = "first_order"
tau = 0.2
[sweep.grid]
"cmd.amplitude" = [0.5, 1.0, 1.5]
"act.tau" = [0.05, 0.2, 0.5]
"cmd.time" = [0.1, 0.3]
[[criteria]]
name = "y_max"
kind = "max"
signal = "act.y"
limit = 1.2
[[metrics]]
name = "y_final"
signal = "act.y"
measure = "final"
"""


def test_envelope_map_shows_the_worst_value_per_grid_point(tmp_path):
    from testbed.campaign.runner import run_campaign

    f = tmp_path / "map.toml"
    f.write_text(MAP)
    res = run_campaign(f, tmp_path / "out", workers=2)
    data = embedded_data((tmp_path / "out" / "report.html").read_text())
    m = data["figs"]["map0"]
    hm = m["data"][0]
    assert hm["type"] == "heatmap" and hm["x"] == [0.5, 1.0, 1.5] and hm["y"] == [0.05, 0.2, 0.5]
    for r in res.records:   # worst over cmd.time: the highest maximum of each (amplitude, tau)
        p = r["params"]
        z = hm["z"][hm["y"].index(p["act.tau"])][hm["x"].index(p["cmd.amplitude"])]
        assert z >= r["criteria"][0]["value"] - 1e-12
    assert "✗" in "".join(sum(hm["text"], [])) and "y_final" in data["figs"]["map1"]["layout"]["title"]["text"]


def test_positions_are_found_for_gcas_uam_and_encounters():
    units = {"f16.position/distance-from-start-mag-mt": "m", "f16.position/h-sl-ft": "ft", "terrain.elevation": "ft"}
    v = vehicles(list(units), units)
    assert v == [{"block": "f16", "dims": 2, "x": "f16.position/distance-from-start-mag-mt",
                  "y": "f16.position/h-sl-ft", "terrain": "terrain.elevation"}]
    units = {"uam.x": "m", "uam.y": "m", "clearance.terrain": "m", "clearance.h": "m"}
    v = vehicles(list(units), units)
    assert [(x["block"], x["dims"], x["terrain"]) for x in v] == [("uam", 2, "clearance.terrain")]
    cols = [f"{b}.position/{p}" for b in ("own", "intruder") for p in ("lat-geod-deg", "long-gc-deg", "h-sl-ft")]
    v = vehicles(cols, {c: "" for c in cols})
    assert [(x["block"], x["dims"]) for x in v] == [("own", 3), ("intruder", 3)]  # every aircraft of an encounter


def test_gcas_report_draws_the_path_over_the_terrain(tmp_path):
    from testbed.campaign.runner import run_campaign

    c = load_campaign(ROOT / "campaigns" / "f16_gcas_qp.toml", overrides={"simulation.stop_time": 4.0})
    run_campaign(c, tmp_path, workers=1, only=[c.runs[0].run_id])
    data = embedded_data((tmp_path / "report.html").read_text())
    path = data["figs"]["path2d"]
    assert path["layout"]["title"]["text"] == "Flight path over the terrain"
    assert [tr for tr in path["data"] if tr.get("fill") == "tozeroy" and "terrain" in tr["name"]]
    assert path["layout"]["yaxis"]["title"]["text"] == "f16.position/h-sl-ft [ft]"


def test_recorded_latitude_and_longitude_give_a_3d_view_and_a_static_figure(tmp_path):
    pytest.importorskip("matplotlib")
    from testbed.campaign.figures import write_figures
    from testbed.campaign.runner import run_campaign

    c = load_campaign(ROOT / "campaigns" / "quickstart.toml")
    outs = list(c.model.blocks["f16"].outputs) + ["position/lat-geod-deg", "position/long-gc-deg"]
    c = load_campaign(ROOT / "campaigns" / "quickstart.toml",
                      overrides={"simulation.stop_time": 3.0, "f16.outputs": outs})
    run_campaign(c, tmp_path, workers=1, only=[c.runs[0].run_id])
    fig = embedded_data((tmp_path / "report.html").read_text())["figs"]["path3d"]
    tr = fig["data"][0]
    assert tr["type"] == "scatter3d" and fig["layout"]["scene"]["zaxis"]["title"]["text"] == "altitude [m]"
    # 350 kt for 3 s: about 540 m flown, from the origin of the run, at the 10 000 ft trim altitude
    dist = math.hypot(tr["x"][-1] - tr["x"][0], tr["y"][-1] - tr["y"][0])
    assert 450 < dist < 650 and abs(tr["z"][0] - 3048.0) < 5
    paths = write_figures(tmp_path, formats=("png",))
    assert any(p.name.startswith("path3d") and p.stat().st_size > 5000 for p in paths)


# -- a 1000-run Monte Carlo ------------------------------------------------------------------------------------------

MC = """
connections = ["cmd.y -> act.u"]
[campaign]
name = "mc"
[simulation]
stop_time = 3.0
step_size = 0.01
[blocks.cmd]
kind = "step"
time = 0.2
amplitude = 1.0
[blocks.act]
kind = "first_order"
tau = 0.2
[sweep.monte_carlo]
runs = 40
[sweep.monte_carlo.draws]
"act.tau" = { dist = "uniform", low = 0.05, high = 0.5 }
"cmd.amplitude" = { dist = "normal", mean = 1.0, std = 0.05 }
[[criteria]]
name = "y_max"
kind = "max"
signal = "act.y"
limit = 1.08
tolerance = 0.02
[[report.plots]]
title = "Actuator"
signals = ["act.y", "cmd.y"]
"""


@pytest.fixture(scope="module")
def mc1000(tmp_path_factory):
    """A 1000-run Monte Carlo results folder: 40 real runs, and 960 more records made from them (each a run.json
    with its own draw and value, as the runner writes them; time series only for the 40)."""
    from testbed.campaign.runner import run_campaign

    out = tmp_path_factory.mktemp("mc1000")
    f = out / "mc.toml"
    f.write_text(MC)
    run_campaign(f, out / "res", workers=2, report=False)
    res = out / "res"
    info = json.loads((res / "campaign.json").read_text())
    base = [json.loads((res / "runs" / r["run_id"] / "run.json").read_text()) for r in info["runs"]]
    rng = np.random.default_rng(1)
    runs = list(info["runs"])
    for i in range(40, 1000):
        rec = json.loads(json.dumps(base[i % 40]))
        rid = f"r{i:04d}-{i:06x}"
        amp = float(rng.normal(1.0, 0.05))
        rec.update(run_id=rid, index=i, params={"act.tau": float(rng.uniform(0.05, 0.5)), "cmd.amplitude": amp})
        c = rec["criteria"][0]
        c["value"] = amp
        c["margin"] = 1.1 - amp
        c["passed"] = c["margin"] >= 0
        c["within_tolerance"] = 1.08 < amp <= 1.1
        rec["status"] = ("passed_within_tolerance" if c["within_tolerance"] else "passed") if c["passed"] \
            else "failed"
        rec["profiles"]["signals"] = {k: [None if v is None else v * amp for v in vs]
                                      for k, vs in rec["profiles"]["signals"].items()}
        (res / "runs" / rid).mkdir()
        (res / "runs" / rid / "run.json").write_text(json.dumps(rec))
        runs.append({"run_id": rid, "index": i})
    info["runs"] = runs
    (res / "campaign.json").write_text(json.dumps(info))
    return res


def test_mc_report_reads_only_the_drawn_series_and_shows_distributions(mc1000, monkeypatch):
    read = []
    real = report.read_result
    monkeypatch.setattr(report, "read_result", lambda p: (read.append(p), real(p))[1])
    path = report.write_report(mc1000)
    recs = [json.loads(p.read_text()) for p in mc1000.glob("runs/*/run.json")]
    worst = sorted(recs, key=lambda r: (report._worst_margin(r), r["index"]))[:60]  # max_overlay_runs
    drawn = {mc1000 / "runs" / r["run_id"] / "timeseries.csv" for r in worst}
    assert read and set(read) == {p for p in drawn if p.is_file()}  # the drawn runs' series, no other
    text = path.read_text()
    data = embedded_data(text)
    figs = data["figs"]
    assert "Monte Carlo envelope: act.y (1000 runs)" in figs["env0"]["layout"]["title"]["text"]
    hist = figs["mch0"]
    assert sum(len(tr["x"]) for tr in hist["data"]) == 1000
    sc = figs["mcs0"]
    assert {sc["layout"]["xaxis"]["title"]["text"], sc["layout"]["xaxis2"]["title"]["text"]} == {"tau", "amplitude"}
    assert sum(len(tr["x"]) for tr in sc["data"]) == 2000  # every run against both drawn parameters
    # the failure rate and its interval (scipy's Wilson), in the page
    k = sum(r["status"] not in ("passed", "passed_within_tolerance") for r in recs)
    lo, hi = failure_interval(k, 1000)
    assert f"{100 * lo:.2f} – {100 * hi:.2f}" in text.split('id="mcrates"', 1)[1].split("</table>", 1)[0]
    assert text.count('<a class="sq sq-') == 1000  # one square per run in the status matrix


def test_mc_report_is_under_10_mb_and_opens_fast_in_chromium(mc1000, tmp_path):
    if _chromium() is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    path = report.write_report(mc1000)
    assert path.stat().st_size <= 10_000_000, path.stat().st_size
    payload = _open(path, tmp_path)
    # opened: the first screen drawn and plotly.js ready for every other plot, in under 3 s
    assert payload["errors"] == [] and payload["open_ms"] < 3000, payload
    assert payload["plots"] == len(embedded_data(path.read_text())["figs"])


# -- static figures ---------------------------------------------------------------------------------------------------

def test_figures_are_written_as_png_and_svg(quickstart, capsys):
    pytest.importorskip("matplotlib")
    from testbed.cli import main

    out, _, data = quickstart
    shutil.rmtree(out / "figures", ignore_errors=True)
    assert main(["report", str(out), "--figures"]) == 0
    files = sorted((out / "figures").iterdir())
    exported = [k for k in data["figs"] if not k.startswith("run")]
    assert len(files) == 2 * len(exported)
    for p in files:
        assert p.stat().st_size > 5000
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        else:
            assert p.suffix == ".svg" and "<svg" in p.read_text()[:2000]
    assert any(p.name.startswith("hist0_angle_of_attack") for p in files)


def test_error_runs_are_reported_with_their_reason(tmp_path):
    from test_campaign import ISOLATION, write

    from testbed.campaign.runner import run_campaign

    f = write(tmp_path, ISOLATION.replace('{ mode = "segfault" }, { mode = "hang" }, ', ""))
    res = run_campaign(f, tmp_path / "out", workers=1)
    assert res.counts["error"] == 2 and res.counts["passed"] == 1
    text = (tmp_path / "out" / "report.html").read_text()
    errors = text.split('<h2 id="errors">', 1)[1].split("<h2", 1)[0]
    assert "deliberate failure" in errors and "nan" in errors.lower()
    assert text.count('class="cell error"') == 2  # in the status matrix, each linking to its run
    data = embedded_data(text)
    # the data recorded up to the failure is drawn in the error run's section
    assert any(k.startswith("run") for k in data["figs"])
