"""The shipped filter campaigns (campaigns/acc_cbf.toml, campaigns/missile_alpha_hocbf.toml) and their block kinds."""

from __future__ import annotations

import csv
import json
import math
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from testbed.barriers.expr import parse_expression
from testbed.campaign.runner import run_campaign
from testbed.campaign.spec import CampaignValidationError, load_campaign
from testbed.core import ConfigurationError, SimulationResult
from testbed.examples import acc

ROOT = Path(__file__).resolve().parents[1]
ACC = ROOT / "campaigns" / "acc_cbf.toml"
MISSILE = ROOT / "campaigns" / "missile_alpha_hocbf.toml"


def _summary(out: Path) -> list[dict]:
    with (out / "summary.csv").open() as fh:
        return list(csv.DictReader(fh))


def _record(out: Path, row: dict) -> dict:
    return json.loads((out / "runs" / row["run_id"] / "run.json").read_text())


# -- ACC ------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def acc_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("acc")
    res = run_campaign(ACC, out, workers=2, report=False)
    return out, res


def test_acc_campaign_reproduces_both_oracles(acc_results):
    out, res = acc_results
    assert res.counts == {"passed": 2, "passed_within_tolerance": 0, "failed": 0, "inconclusive": 0, "error": 0}
    rows = {r["nominal.law"]: r for r in _summary(out)}
    c1, c2 = rows["hold"], rows["speed"]
    assert float(c1["c1_v_peak.value"]) <= 0.01 * 22.99  # |v_peak - 22.99| within 1 %
    assert float(c1["c1_t_peak.value"]) <= 0.01 * 5.18
    assert float(c1["c1_u_min.value"]) <= 0.01 * 0.162 * acc.M * acc.G
    assert float(c1["c1_v_final.value"]) <= 0.01 * 14.015 and float(c1["c1_z_final.value"]) <= 0.01 * 25.23
    assert float(c2["c2_v_peak.value"]) <= 0.01 * 23.82 and float(c2["c2_t_peak.value"]) <= 0.01 * 5.12
    assert float(c2["c2_v_final.value"]) <= 0.01 * 13.89 and float(c2["c2_z_final.value"]) <= 0.01 * 25.003
    for row, prefix in ((c1, "c1"), (c2, "c2")):
        crit = [k for k in row if k.startswith(prefix) and k.endswith(".passed")]
        assert crit and all(row[k] == "true" for k in crit), {k: row[k] for k in crit}
        other = "c2" if prefix == "c1" else "c1"
        assert all(row[k] == "" for k in row if k.startswith(other))  # criteria of the other case do not apply
        assert row["cbf.infeasible_steps"] == "0" and row["cbf.solver_failure_steps"] == "0"
        assert float(row["cbf.min_h"]) >= 0.0
    assert float(c1["cbf.min_h"]) == pytest.approx(1.8e-5, abs=0.05e-5)
    assert 0.0 <= float(c2["cbf.min_h"]) < 1e-6


def test_acc_case1_run_is_the_python_api_run(acc_results):
    out, _ = acc_results
    row = next(r for r in _summary(out) if r["nominal.law"] == "hold")
    ts = SimulationResult.from_csv(out / "runs" / row["run_id"] / "timeseries.csv")
    ref = acc.run_case1()
    np.testing.assert_allclose(ts["plant.v"], ref["v"], rtol=1e-12)
    np.testing.assert_allclose(ts["cbf.u"], ref["u"], rtol=1e-12, atol=1e-9)
    rec = _record(out, row)
    assert rec["filters"]["cbf"]["infeasible_steps"] == 0
    assert rec["filters"]["cbf"]["fraction_active"] == pytest.approx(1.0)  # the CLF row shapes u at every step


def test_acc_criteria_can_fail(tmp_path):
    raw = tomllib.loads(ACC.read_text())
    raw["sweep"]["zip"]["cbf.barriers"][0][0]["alpha"] = 0.5  # a slower barrier: a later, lower speed peak
    raw["sweep"]["zip"] = {k: v[:1] for k, v in raw["sweep"]["zip"].items()}
    raw["simulation"]["stop_time"] = 8.0
    for k in ("simulation.stop_time",):
        raw["sweep"]["zip"].pop(k)
    # only case 1 is left: drop the criteria that apply to case 2 (a criterion that applies to no run is an error)
    first = {k: v[0] for k, v in raw["sweep"]["zip"].items()}
    raw["criteria"] = [c for c in raw["criteria"] if all(first.get(k) == v for k, v in c.get("when", {}).items())]
    path = tmp_path / "acc_slow.json"
    path.write_text(json.dumps(raw))
    res = run_campaign(path, tmp_path / "out", workers=1, report=False)
    assert res.counts["failed"] == 1
    row = _summary(tmp_path / "out")[0]
    assert row["c1_v_peak.passed"] == "false" or row["c1_t_peak.passed"] == "false"


# -- missile ----------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def missile_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("missile")
    res = run_campaign(MISSILE, out, workers=2, report=False)
    return out, res


def test_missile_campaign_keeps_alpha_for_every_gamma_pair(missile_results):
    out, res = missile_results
    # the actuator-aware design holds the fastest pair at the limit itself: 2e-6 deg above it (the sampled loop),
    # within the 0.02 deg tolerance and said so
    assert res.counts == {"passed": 7, "passed_within_tolerance": 1, "failed": 0, "inconclusive": 0, "error": 0}
    rows = _summary(out)
    pairs = {(float(r["cbf.gamma1"]), float(r["cbf.gamma2"])) for r in rows}
    assert pairs == {(1.0, 0.5), (2.0, 1.0), (3.0, 5.0), (0.5, 10.0)}
    by = {(r["cbf.design"], float(r["cbf.gamma1"])): r for r in rows}
    # the seed design stays far below what its gains allow; the actuator-aware one reaches its ideal trace
    assert float(by[("seed", 1.0)]["alpha_within_limit.value"]) < 3.0
    for g in (1.0, 2.0, 3.0, 0.5):
        assert float(by[("actuator", g)]["reaches_its_ideal_trace.value"]) < 0.5
    for r in rows:
        assert r["status"] in ("passed", "passed_within_tolerance")
        assert float(r["alpha_within_limit.value"]) <= 10.02
        assert float(r["fin_command_within_limit.value"]) <= 20.0 * math.pi / 180.0 + 1e-9
        assert r["cbf.infeasible_steps"] == "0"  # the fin limit never made the HOCBF row infeasible here
        rec = _record(out, r)
        assert rec["samples"] == 3001
        assert rec["filters"]["cbf"]["min_h"] >= -3.5e-4


def test_missile_campaign_fails_where_the_design_model_is_wrong(tmp_path):
    raw = tomllib.loads(MISSILE.read_text())
    raw["blocks"]["cbf"]["fin_lift"] = "neglect"  # the seed's literal assumption
    raw["connections"] = [c for c in raw["connections"] if "delta_m" not in c]
    raw["sweep"]["zip"] = {"cbf.gamma1": [3.0, 1.0], "cbf.gamma2": [5.0, 0.5], "ideal.gamma1": [3.0, 1.0],
                           "ideal.gamma2": [5.0, 0.5]}
    raw["sweep"]["grid"] = {"cbf.design": ["seed"]}
    raw["criteria"] = [c for c in raw["criteria"] if "ideal" not in c["name"]]
    path = tmp_path / "neglect.json"
    path.write_text(json.dumps(raw))
    run_campaign(path, tmp_path / "out", workers=2, report=False)
    rows = {float(r["cbf.gamma1"]): r for r in _summary(tmp_path / "out")}
    assert rows[3.0]["alpha_within_limit.passed"] == "false" and float(rows[3.0]["alpha_within_limit.value"]) > 12
    assert rows[3.0]["no_infeasible_step.passed"] == "true"  # ... and the filter never noticed
    assert rows[1.0]["status"] == "passed"


# -- kinds ------------------------------------------------------------------------------------------------------------
def test_filter_kinds_are_listed():
    from testbed.campaign.catalog import catalog

    c = catalog()
    assert {"cbf_filter", "missile_alpha_hocbf"} <= set(c["safety filters"])
    assert {"acc_plant", "acc_nominal", "missile_controller", "extremum"} <= set(c["block kinds"])


def _acc_with(tmp_path, **cbf):
    raw = tomllib.loads(ACC.read_text())
    raw.pop("sweep")
    raw["criteria"] = [c for c in raw.get("criteria", []) if not c.get("when")]  # no sweep: nothing to select
    raw["blocks"]["cbf"].update(cbf)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(raw))
    return path


@pytest.mark.parametrize("h, msg", [("z - Th * w", "unknown name 'w'"), ("z - v^2", "write '\\*\\*'"),
                                    ("__import__('os')", "function '__import__'"), ("z.real", "Attribute")])
def test_bad_barrier_expressions_are_reported(tmp_path, h, msg):
    path = _acc_with(tmp_path, barriers=[{"name": "B", "h": h, "alpha": 5.0}])
    with pytest.raises(CampaignValidationError, match=msg):
        load_campaign(path)


def test_schema_errors_name_the_key(tmp_path):
    path = _acc_with(tmp_path, barriers=[{"name": "B", "h": "z", "alpha": 5.0, "gamma": 1.0}])
    with pytest.raises(CampaignValidationError, match="gamma"):
        load_campaign(path)
    path = _acc_with(tmp_path, model="boat")
    with pytest.raises(CampaignValidationError, match="unknown design model 'boat'"):
        load_campaign(path)


def test_bypass_passes_the_nominal_and_keeps_logging(tmp_path):
    path = _acc_with(tmp_path, bypass=True)
    raw = json.loads(path.read_text())
    raw["simulation"]["stop_time"] = 12.0
    path.write_text(json.dumps(raw))
    run_campaign(path, tmp_path / "out", workers=1, report=False)
    row = _summary(tmp_path / "out")[0]
    ts = SimulationResult.from_csv(tmp_path / "out" / "runs" / row["run_id"] / "timeseries.csv")
    np.testing.assert_array_equal(ts["cbf.u"], ts["cbf.u_nom"])
    assert np.all(ts["cbf.status"] == 0)
    assert ts["cbf.B.h"].min() < 0  # unprotected: the gap closes past the barrier


def test_expression_parser():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    e = parse_expression("sqrt(x**2 + y**2) - max(x, 2) + pi * c", {"x": x, "y": y}, {"c": 0.5})
    f = ca.Function("f", [x, y], [e])
    assert float(f(3.0, 4.0)) == pytest.approx(5.0 - 3.0 + math.pi * 0.5)
    with pytest.raises(ConfigurationError, match="takes 2"):
        parse_expression("atan2(x)", {"x": x})
    with pytest.raises(ConfigurationError, match="names of model symbols"):
        parse_expression("x", {"x": x}, {"x": 1.0})
    with pytest.raises(ConfigurationError, match="syntax error"):
        parse_expression("x +", {"x": x})
