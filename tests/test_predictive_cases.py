"""The four predictive-filter cases: every shipped campaign runs, and its claims hold (numbers from the runs).

1. UAM terrain avoidance (PB-CBF, Mesbah et al.) on the UAM FMU, against a HOCBF;
2. ACC with a dropping braking limit: PACBF / RACBF feasible, fixed-parameter HOCBF infeasible;
3. two cars at an intersection: the predictive CBF intervenes earlier and less than an ECBF;
4. F-16 ground-collision avoidance on JSBSim with the QP PB-CBF (the baseline of the RTA filter of
   tests/test_rta.py; short variant: 2 of the 9 runs), and the unfiltered dive crashes.
"""

from __future__ import annotations

import csv
import json
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from testbed.campaign.runner import run_campaign
from testbed.core.result import SimulationResult
from testbed.predictive.acc import BrakeSchedule, acc_racbf, simulate

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGNS = ROOT / "campaigns"


def _run(path: Path, out: Path, edit=None) -> tuple[list[dict], dict]:
    """Run a campaign (optionally edited, written as JSON next to the output) and read its summary and series."""
    if edit is not None:
        cfg = tomllib.loads(path.read_text())
        edit(cfg)
        path = out.parent / f"{path.stem}_variant.json"
        path.write_text(json.dumps(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = run_campaign(path, out, workers=2, report=False)
    rows = list(csv.DictReader((out / "summary.csv").open()))
    series = {r["run_id"]: SimulationResult.from_csv(out / "runs" / r["run_id"] / "timeseries.csv") for r in rows}
    assert res.counts["error"] == 0, [r["message"] for r in rows]
    return rows, series


def _by(rows, key, value):
    return [r for r in rows if r[key] == value]


# -- 1. UAM ----------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def uam_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("uam") / "out"
    return _run(CAMPAIGNS / "uam_terrain.toml", out)


def test_uam_campaign_claims(uam_runs):
    rows, series = uam_runs
    assert all(r["status"] == "passed" for r in rows)
    pb, ho = _by(rows, "filt.kind", "uam_pbcbf")[0], _by(rows, "filt.kind", "uam_hocbf")[0]
    # PB-CBF: clearance kept, no infeasible step; the HOCBF hits the building, its QP infeasible
    assert float(pb["clearance.value"]) > 0.2 and int(pb["filt.infeasible_steps"]) == 0
    assert float(ho["hocbf_loses_clearance.value"]) < -10.0 and int(ho["filt.infeasible_steps"]) > 50
    r = series[pb["run_id"]]
    h, hp = r["filt.h"], r["filt.h_P"]
    assert np.all(h >= 0.0) and np.all(hp <= h + 1e-12)  # h >= 0 throughout, h_P <= h always
    assert np.all(r["filt.flag"] == 1.0)  # the escape set was reached inside the horizon at every step


def test_uam_critical_state_moves_as_figure_2_describes(uam_runs):
    rows, series = uam_runs
    r = series[_by(rows, "filt.kind", "uam_pbcbf")[0]["run_id"]]
    t, x, vy = r.time, r["uam.x"], r["uam.vy"]
    xc, yc, tc = r["filt.x_crit"], r["filt.y_crit"], r["filt.t_crit"]
    st = r["filt.status"]
    # the filter starts to shape the command well before the hill (seed: dominant from about 0.75 s)
    assert t[np.argmax(st > 0)] < 0.75
    # approaching the hill the critical state sits on it and descends towards the terrain
    w = (t > 0.3) & (t < 1.8)
    assert np.all((xc[w] > 70.0) & (xc[w] < 80.0))
    assert yc[w][-1] < yc[w][0] - 1.5 and np.mean(np.diff(yc[w]) <= 1e-9) > 0.95
    # ... and meets the aircraft at the closest point of approach (t_crit -> 0)
    near_hill = (x > 60) & (x < 90)
    k = np.flatnonzero(near_hill)[np.argmin(r["filt.h"][near_hill])]
    assert tc[k] < 0.25
    # then it jumps discontinuously to the building (plateau 233.5 .. 266.5 m)
    jumps = np.flatnonzero((np.diff(xc) > 50.0) & (xc[1:] > 233.0) & (xc[1:] < 267.0))
    assert jumps.size >= 1 and x[jumps[0]] < 200.0
    # after the building the aircraft descends and the critical state runs ahead of it for a while
    after = (x > 280.0) & (vy < -0.5)
    assert np.mean(tc[after] > 0.3) > 0.5


# -- 2. ACC ----------------------------------------------------------------------------------------------------
def test_acc_campaign_claims(tmp_path):
    rows, series = _run(CAMPAIGNS / "acc_pacbf.toml", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows)
    drop = "[0.37, 0.2]"
    pac = _by(rows, "filt.kind", "acc_pacbf")[0]
    rac = _by(rows, "filt.kind", "acc_racbf")[0]
    ho = [r for r in rows if r["filt.kind"] == "acc_hocbf" and r["plant.brake_values"] == drop][0]
    ho_const = [r for r in rows if r["filt.kind"] == "acc_hocbf" and r["plant.brake_values"] != drop][0]
    assert int(pac["filt.infeasible_steps"]) == 0 and float(pac["gap.value"]) >= 10.0 - 1e-6
    assert int(rac["filt.infeasible_steps"]) == 0 and float(rac["gap.value"]) > 10.0
    assert int(ho["filt.infeasible_steps"]) > 20
    assert int(ho_const["filt.infeasible_steps"]) == 0
    # the PACBF adapted its penalty while the limit dropped, and used the braking it had
    p = series[pac["run_id"]]
    assert p["filt.p1"].max() > 1.02 and p["filt.p1"].min() >= 0.0
    assert np.all(p["plant.u_applied"] >= p["plant.u_min"] - 1e-6)
    k = np.flatnonzero(series[ho["run_id"]]["filt.status"] == 2)
    assert series[ho["run_id"]].time[k[0]] > 6.9  # infeasible only once the limit had started to drop


def test_racbf_with_a_small_reservoir_runs_dry():
    rec = simulate(acc_racbf(r_star=0.5, compiled=False), schedule=BrakeSchedule())
    assert np.sum(rec["status"] == 2) > 10  # its relaxation is bounded by k_r r, unlike the PACBF's


# -- 3. intersection ------------------------------------------------------------------------------------------
def test_intersection_campaign_claims(tmp_path):
    rows, series = _run(CAMPAIGNS / "intersection_pcbf.toml", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows), [(r["status"], r["message"]) for r in rows]

    def pick(kind, geo):
        r = [x for x in rows if x["filt.kind"] == kind and x["filt.geometry"] == geo]
        assert len(r) == 1
        return r[0], series[r[0]["run_id"]]

    for geo in ("straight", "left_turn"):
        pc, sp = pick("intersection_pcbf", geo)
        ec, se = pick("intersection_ecbf", geo)
        # earlier: first intervention
        assert sp["monitor.t_first"][-1] + 1.5 < se["monitor.t_first"][-1]
        # less: peak and integrated deviation from the nominal command
        assert sp["monitor.dev_max"][-1] < 0.3 * se["monitor.dev_max"][-1]
        assert sp["monitor.effort"][-1] < 0.1 * se["monitor.effort"][-1]
        assert float(pc["filt.mean_deviation"]) < float(ec["filt.mean_deviation"])
        # both keep the cars apart
        assert sp["cars.h"].min() > 0.0 and se["cars.h"].min() > 0.0
        assert int(pc["filt.infeasible_steps"]) == 0
    # left turn: the ECBF backs the turning car up, the PCBF and the NMPC do not
    assert pick("intersection_ecbf", "left_turn")[1]["cars.v2"].min() < -1.0
    assert pick("intersection_pcbf", "left_turn")[1]["cars.v2"].min() > 4.0
    nm, sn = pick("intersection_nmpc", "left_turn")
    assert -0.01 < sn["cars.h"].min() < 0.0  # safe at its nodes only
    assert int(nm["filt.solver_failure_steps"]) == 0 and sn["cars.v2"].min() > 4.0
    assert abs(sn["monitor.effort"][-1] - pick("intersection_pcbf", "left_turn")[1]["monitor.effort"][-1]) < 5.0
    # the timing block's wall-clock columns are in timings.csv, not in timeseries.csv (nor in summary.csv)
    rid = pick("intersection_pcbf", "left_turn")[0]["run_id"]
    t = SimulationResult.from_csv(tmp_path / "out" / "runs" / rid / "timings.csv")
    assert t["timing.nmpc_solve_time_s"][-1] > 0.0 and t["timing.ecbf_solve_time_s"][-1] > 0.0
    assert "timing.nmpc_solve_time_s" not in series[rid].columns
    assert series[rid]["timing.calls"][-1] == 499.0 and series[rid]["timing.nmpc_failures"][-1] == 0.0


# -- 4. F-16 GCAS ----------------------------------------------------------------------------------------------
def _two_runs(cfg):
    cfg["sweep"]["grid"] = {"f16.ic.ic/vc-kts": [450.0, 550.0], "pilot.gamma_dive_deg": [-30.0]}
    cfg["campaign"]["name"] = "f16_gcas_qp_short"


def test_f16_gcas_campaign_short_variant(tmp_path):
    rows, series = _run(CAMPAIGNS / "f16_gcas_qp.toml", tmp_path / "out", _two_runs)
    assert len(rows) == 2 and all(r["status"] == "passed" for r in rows)
    for r in rows:
        s = series[r["run_id"]]
        agl = s["f16.position/h-agl-ft"]
        assert agl.min() > 295.0 and int(r["filt.infeasible_steps"]) == 0
        assert float(r["filt.fraction_active"]) > 0.1
        # the recovery happened over the rising terrain, not before it
        k = int(np.argmin(agl))
        assert s["terrain.elevation"][k] > 1000.0


def test_f16_dive_without_the_filter_hits_the_terrain(tmp_path):
    def no_filter(cfg):
        _two_runs(cfg)
        cfg["sweep"]["grid"] = {"f16.ic.ic/vc-kts": [450.0]}
        del cfg["blocks"]["filt"]
        conns = [c for c in cfg["connections"] if "filt." not in c]
        cfg["connections"] = conns + ["pilot.n_cmd -> loops.n_cmd", "pilot.p_cmd -> loops.p_cmd"]
        cfg["criteria"] = []
        cfg["report"].pop("plots", None)  # they show the filter's signals

    cfg = tomllib.loads((CAMPAIGNS / "f16_gcas_qp.toml").read_text())
    no_filter(cfg)
    path = tmp_path / "nofilter.json"
    path.write_text(json.dumps(cfg))
    res = run_campaign(path, tmp_path / "out", workers=1, report=False)
    rec = res.records[0]
    assert rec["status"] == "error" and ("floor" in rec["message"] or "ground" in rec["message"])
