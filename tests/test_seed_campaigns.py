"""The campaigns of the Maiani et al. seed and of the Xiao-Cassandras-Belta survey: each run, each claim checked.

acc_feasibility, acc_event_driven, robot3r_energy, kuka_obstacles, merging_ocbf, robot_feasibility.
"""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from testbed.campaign.runner import run_campaign
from testbed.core import SimulationResult

ROOT = Path(__file__).resolve().parents[1]


def _rows(out: Path) -> list[dict]:
    with (out / "summary.csv").open() as fh:
        return list(csv.DictReader(fh))


def _series(out: Path, row: dict) -> SimulationResult:
    run = out / "runs" / row["run_id"]
    f = next(p for p in run.iterdir() if p.name.startswith("timeseries"))
    return SimulationResult.from_csv(f) if f.suffix == ".csv" else SimulationResult.from_parquet(f)


def _run(name: str, out: Path, **overrides):
    path = ROOT / "campaigns" / f"{name}.toml"
    if overrides:
        raw = tomllib.loads(path.read_text())
        for key, val in overrides.items():
            d = raw
            *head, last = key.split("/")
            for h in head:
                d = d[h]
            d[last] = val
        path = out.parent / f"{name}_variant.json"
        path.write_text(json.dumps(raw))
    return run_campaign(path, out, workers=2, report=False)


def _all_passed(res, n):
    assert res.counts["passed"] == n and sum(v for k, v in res.counts.items() if k != "passed") == 0, res.counts


# -- acc_feasibility (survey Sec. 3.2, eq. 10) -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def feasibility(tmp_path_factory):
    out = tmp_path_factory.mktemp("accf") / "out"
    return out, _run("acc_feasibility", out)


def test_feasibility_constraint_removes_the_infeasibility(feasibility):
    out, res = feasibility
    _all_passed(res, 2)
    rows = {r["cbf.feasibility"] == "[]": r for r in _rows(out)}
    plain, feas = rows[True], rows[False]
    assert int(plain["cbf.infeasible_steps"]) > 300 and float(plain["cbf.min_h"]) < -4.0
    assert int(feas["cbf.infeasible_steps"]) == 0 and float(feas["cbf.min_h"]) >= 0.0
    ts = _series(out, feas)
    assert ts["cbf.u"].min() >= -0.12 * 1650 * 9.81 - 1e-9


def test_feasibility_claim_can_fail(tmp_path):
    # with alpha = 1 the feasibility CBF itself conflicts with the bounds (the survey's point (ii))
    res = _run("acc_feasibility", tmp_path / "out",
               **{"blocks/cbf/barriers": [{"name": "h", "h": "z - Th * v", "alpha": 1.0}]})
    rows = {r["cbf.feasibility"] == "[]": r for r in _rows(tmp_path / "out")}
    assert rows[False]["status"] == "failed" and int(rows[False]["cbf.infeasible_steps"]) > 100
    assert res.counts["failed"] == 1


# -- acc_event_driven (survey Sec. 3.4) ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def event_driven(tmp_path_factory):
    out = tmp_path_factory.mktemp("aced") / "out"
    return out, _run("acc_event_driven", out)


def test_event_driven_safe_with_fewer_solves_than_time_driven(event_driven):
    out, res = event_driven
    _all_passed(res, 3)
    rows = {(r["cbf.trigger"], float(r["cbf.period"])): r for r in _rows(out)}
    ev, td, fast = rows[("event", 0.28)], rows[("periodic", 0.28)], rows[("periodic", 0.01)]
    assert float(ev["min_b"]) > 1.0 and float(ev["min_row_margin"]) > 0.0
    assert float(td["min_b"]) < 0.0 and float(fast["min_b"]) < 0.0
    assert float(ev["solves_per_s"]) <= float(td["solves_per_s"]) < 1.05 * float(ev["solves_per_s"])
    assert float(fast["solves_per_s"]) == pytest.approx(100.0, rel=1e-3)
    s = _series(out, ev)
    # the command changes only at events
    du = np.flatnonzero(np.diff(s["cbf.u"]) != 0.0) + 1
    assert set(du) <= set(np.flatnonzero(s["cbf.event"] == 1.0))


# -- robot3r_energy (Maiani et al. Sec. IV) --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def robot3r(tmp_path_factory):
    out = tmp_path_factory.mktemp("r3") / "out"
    return out, _run("robot3r_energy", out)


def test_robot3r_cases_a_and_b(robot3r):
    out, res = robot3r
    _all_passed(res, 8)
    rows = {(r["cbf.case"], r["cbf.cbf"]): r for r in _rows(out)}
    s = {k: _series(out, r) for k, r in rows.items()}
    for case in "AB":
        assert s[(case, "none")]["cbf.b.phi"].min() < -0.1  # the nominal goes through the obstacle
        assert s[(case, "III")]["pd.e_max"][-1] < 0.02  # CBF-III completes the task ...
        assert s[(case, "III")]["cbf.b.phi"].min() > 0.0
        assert s[(case, "III")]["cbf.b.power"].max() > 100.0  # ... injecting power
        for k in ("I", "II"):
            assert s[(case, k)]["cbf.b.power"].max() <= 1e-9  # stability preserving (Properties 4, 5)
    assert s[("A", "I")]["pd.e_max"][-1] < 0.02 and s[("A", "I")]["cbf.b.phi"].min() > 0.1
    assert s[("B", "I")]["pd.e_max"][-1] > 2.0 and s[("B", "II")]["pd.e_max"][-1] > 2.0  # halted in front
    assert s[("B", "III")]["pd.S_rise"][-1] > 10.0  # the closed-loop energy peak of Case B
    assert s[("A", "III")]["cbf.b.phi"].min() == pytest.approx(4.75, abs=1e-3)  # gamma = 100: never closer


# -- kuka_obstacles (Maiani et al. Sec. V) ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def kuka(tmp_path_factory):
    out = tmp_path_factory.mktemp("kuka") / "out"
    return out, _run("kuka_obstacles", out)


def test_kuka_only_cbf_iii_passes_over(kuka):
    out, res = kuka
    _all_passed(res, 5)
    rows = {(r["cbf.case"], r["cbf.cbf"]): r for r in _rows(out)}
    s = {k: _series(out, r) for k, r in rows.items()}
    nominal_top = s[("one", "none")]["plant.ee_z"].max()
    over = s[("one", "III")]
    assert over["plant.ee_z"].max() > nominal_top + 0.05  # over the sphere, not around it
    assert over["clearance.distance"].min() > -1e-6 and over["pd.e_max"][-1] < 0.01
    assert float(rows[("one", "III")]["max_power"]) > 10.0 and float(rows[("one", "III")]["energy_rise"]) > 1.0
    assert s[("one", "I")]["clearance.distance"].min() < -0.01  # chatters into the obstacle
    assert s[("one", "II")]["clearance.distance"].min() > 0.1 and s[("one", "II")]["pd.e_max"][-1] > 1.0
    two = s[("two", "III")]
    assert two["clearance.distance"].min() > -1e-6 and two["pd.e_max"][-1] < 0.01


# -- robot_feasibility (survey Sec. 3.2, Fig. 1) ---------------------------------------------------------------------
def test_robot_feasibility_constraint_keeps_the_hocbf_qp_feasible(tmp_path):
    out = tmp_path / "out"
    res = _run("robot_feasibility", out)
    _all_passed(res, 2)
    rows = {r["cbf.feasibility"] == "[]": r for r in _rows(out)}
    assert int(rows[True]["cbf.infeasible_steps"]) > 100 and int(rows[False]["cbf.infeasible_steps"]) == 0
    assert float(rows[False]["min_b"]) > 0.0 and float(rows[True]["min_b"]) > 0.0
    assert float(rows[False]["reaches_goal.value"]) < 0.3


# -- merging_ocbf (survey Secs. 4-5) ---------------------------------------------------------------------------------
def test_merging_ocbf_safe_and_near_optimal(tmp_path):
    out = tmp_path / "out"
    res = _run("merging_ocbf", out)
    _all_passed(res, 3)
    rows = {r["traffic.controller"]: r for r in _rows(out)}
    ocbf, oc, qp = rows["ocbf"], rows["oc"], rows["cbf_qp"]
    for r in rows.values():
        assert float(r["vehicles_through"]) >= 50
        assert r["cost_optimum"] == ocbf["cost_optimum"]  # the same vehicles in every run
    assert float(ocbf["min_rear_margin"]) > 0 and float(ocbf["min_merge_margin"]) > 0
    assert float(oc["min_rear_margin"]) < 0 and float(oc["min_merge_margin"]) < 0
    assert float(ocbf["cost"]) < 1.05 * float(ocbf["cost_optimum"]) < float(qp["cost"])
    assert int(ocbf["traffic.infeasible_steps"]) == 0


def test_merging_unconstrained_optimum_solves_the_boundary_value_problem():
    from testbed.examples.merging import unconstrained_optimum

    for v0 in (15.0, 17.5, 20.0):
        r = unconstrained_optimum(3.0, v0, 400.0, 1.0)
        x, v, u = r.at(3.0 + r.T)
        assert x == pytest.approx(400.0, abs=1e-9) and u == pytest.approx(0.0, abs=1e-12)
        # H(t_m) = beta + lambda_x v(t_m) = 0 with lambda_x = a
        assert 1.0 + r.a * v == pytest.approx(0.0, abs=1e-9)
        # a slower optimum costs more travel time and less energy: cost(T') > cost(T) for T' near T
        for dT in (-0.5, 0.5):
            T = r.T + dT  # the cheapest control reaching L in T with u(T) = 0 is no better
            a = (v0 * T - 400.0) * 3.0 / T ** 3
            assert 1.0 * T + a * a * T ** 3 / 6.0 > r.cost


def test_manipulator_filter_runs_as_its_exported_fmu(tmp_path):
    """The manipulator CBFs are QP filters: fmu = true swaps in their exported FMU, with the same numbers."""
    out = tmp_path / "out"
    crit = [{"name": "safe", "kind": "min", "signal": "cbf.b.phi", "limit": 0.0}]
    res = _run("robot3r_energy", out, **{"simulation/stop_time": 0.3, "criteria": crit,
                                         "sweep/grid": {"cbf.cbf": ["I", "III"], "cbf.fmu": [False, True]}})
    assert res.counts["passed"] == 8, res.counts
    rows = _rows(out)
    by = {(r["cbf.case"], r["cbf.cbf"], r["cbf.fmu"].lower()): _series(out, r) for r in rows}
    for case in "AB":
        for k in ("I", "III"):
            py, fm = by[(case, k, "false")], by[(case, k, "true")]
            for col in ("cbf.tau1", "cbf.b.power", "pd.S_cl"):
                np.testing.assert_allclose(fm[col], py[col], rtol=1e-9, atol=1e-9, err_msg=f"{case} {k} {col}")


def test_pacbf_filter_kind_keeps_the_gap_and_exports(tmp_path):
    """pacbf_filter on the ACC design model (0.3 g brakes: the plant of acc_feasibility given the brakes its design
    model has): feasible, gap >= 10 m, and the same run through its exported FMU."""
    blk = {"kind": "pacbf_filter", "model": "acc", "model_options": {"with_position": False, "bounds": True,
                                                                      "v0": 13.89},
           "b": "z - 10.0", "weight_u": 1.0 / (1650 * 9.81) ** 2, "weight_nu": 100.0, "weight_p2": 100.0}
    crit = [{"name": "gap", "kind": "min", "signal": "plant.z", "limit": 10.0, "tolerance": 1e-6},
            {"name": "healthy", "kind": "filter_health", "filter": "cbf"}]
    out = tmp_path / "out"
    res = _run("acc_feasibility", out, **{"blocks/cbf": blk, "blocks/plant/start_values/cd": 0.3, "criteria": crit,
                                          "report": {}, "sweep": {"grid": {"cbf.fmu": [False, True]}}})
    _all_passed(res, 2)
    rows = {r["cbf.fmu"].lower(): _series(out, r) for r in _rows(out)}
    np.testing.assert_allclose(rows["true"]["cbf.u"], rows["false"]["cbf.u"], rtol=1e-9, atol=1e-6)
