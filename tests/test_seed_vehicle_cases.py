"""The shipped campaigns of the Breeden-Panagou and Autenrieb et al. seed systems (issue 17, second half).

Each test runs a campaign (shortened where it says so), checks that every run ends as the campaign states, and
checks the seed's claim on the recorded signals and on summary.csv.
"""

from __future__ import annotations

import csv
import json
import tomllib
import warnings
from pathlib import Path

import numpy as np

from testbed.campaign.runner import run_campaign
from testbed.core.result import SimulationResult

CAMPAIGNS = Path(__file__).resolve().parents[1] / "campaigns"


def _run(name: str, out: Path, edit=None, only=None) -> tuple[list[dict], dict]:
    """Run a campaign (optionally edited, as JSON next to the output); its summary rows and series by run id."""
    path = CAMPAIGNS / f"{name}.toml"
    if edit is not None:
        cfg = tomllib.loads(path.read_text())
        edit(cfg)
        path = out.parent / f"{name}_variant.json"
        path.write_text(json.dumps(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = run_campaign(path, out, workers=2, report=False, only=only)
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert res.counts["error"] == 0, [r["message"] for r in rows]
    series = {r["run_id"]: SimulationResult.from_csv(out / "runs" / r["run_id"] / "timeseries.csv") for r in rows}
    return rows, series


def _one(rows, **match) -> dict:
    sel = [r for r in rows if all(r[k] == v for k, v in match.items())]
    assert len(sel) == 1, (match, len(sel))
    return sel[0]


# -- 1-D state limit (Autenrieb et al.) --------------------------------------------------------------------------
def test_state_limit_1d(tmp_path):
    rows, series = _run("state_limit_1d", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows), [(r["status"], r["message"]) for r in rows]
    f = series[_one(rows, **{"filt.bypass": "false"})["run_id"]]
    x, u = f["plant.x"], f["filt.u"]
    assert np.all(np.diff(x) <= 0.0) and x.min() >= -0.3 - 1e-12     # monotone, never crosses
    assert abs(x[-1] + 0.3) < 1e-9 and np.all(np.abs(u) <= 0.8 + 1e-12)
    # the row takes over from the clipped nominal where the seed's numbers say: -x - 0.8 = -20 (x + 0.3)
    k = int(np.argmax(u > -0.8 + 1e-9))
    assert -0.2737 - 0.02 < x[k] < -0.2737 + 1e-3
    b = series[_one(rows, **{"filt.bypass": "true"})["run_id"]]
    assert b["plant.x"].min() < -0.79


# -- satellites (Breeden-Panagou) ------------------------------------------------------------------------------
def test_satellites_campaign(tmp_path):
    rows, series = _run("satellites_pcbf", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows), [(r["status"], r["message"]) for r in rows]
    pc = _one(rows, **{"filt.kind": "satellite_pcbf", "filt.bypass": "false"})
    ec = _one(rows, **{"filt.kind": "satellite_ecbf"})
    co = _one(rows, **{"filt.bypass": "true"})
    # the seed's two numbers, from the coasting pair
    assert abs(float(co["t_inside"]) - 0.143) < 5e-4 and float(co["samples_needed"]) == 9800.0
    assert float(co["d_min"]) < 1.0
    # the PCBF thrusts about a quarter orbit ahead, for a fraction of the reactive CBF's effort
    from testbed.predictive.satellites import orbital_period

    lead = 1500.0 - float(pc["t_first_thrust"])
    assert 0.2 < lead / orbital_period() < 0.25
    assert float(pc["delta_v"]) < 1e-3 * float(ec["delta_v"])
    assert 1500.0 - float(ec["t_first_thrust"]) < 5.0
    assert float(pc["d_min"]) >= 1000.0 and float(ec["d_min"]) >= 1000.0
    s = series[pc["run_id"]]
    assert np.all(s["filt.status"] != 2) and s["approach.d_min"][-1] > 1000.0


def _coast(x0, T, h=1.0):
    import casadi as ca

    from testbed.predictive.satellites import two_body

    x, f, _ = two_body()
    F = ca.Function("F", [x], [f])
    for _ in range(int(round(T / h))):
        k1 = np.asarray(F(x0)).ravel()
        k2 = np.asarray(F(x0 + 0.5 * h * k1)).ravel()
        k3 = np.asarray(F(x0 + 0.5 * h * k2)).ravel()
        k4 = np.asarray(F(x0 + h * k3)).ravel()
        x0 = x0 + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x0


def test_satellite_pcbf_row_is_the_derivative_of_H():
    """L_f H and L_g H of the continuous closest-approach reduction against central differences of H itself, on an
    unsafe path (500 m miss, 1200 s ahead), a safe one (3 km miss) and with the horizon's end least safe."""
    import casadi as ca

    from testbed.predictive.satellites import initial_state, satellite_pcbf, two_body

    filt = satellite_pcbf(rho=1001.0)
    x, f, g = two_body()
    F, G = ca.Function("F", [x], [f]), ca.Function("G", [x], [g])
    for T, miss, unsafe in ((300.0, 500.0, 1.0), (300.0, 3000.0, 0.0), (50.0, 0.0, 0.0)):
        xs = _coast(initial_state(angle_deg=137.92, offset=miss), T)
        ev = filt.evaluate(xs)
        assert ev["flag"] == unsafe
        dirs = [np.asarray(F(xs)).ravel()] + [np.asarray(G(xs))[:, j] for j in range(6)]
        steps = [1e-2] + [1e-3] * 6  # seconds along the drift, m/s along each input
        fd = [(filt.evaluate(xs + e * d)["value"] - filt.evaluate(xs - e * d)["value"]) / (2 * e)
              for d, e in zip(dirs, steps)]
        an = np.concatenate([[ev["drift"]], ev["a"]])
        np.testing.assert_allclose(an, fd, rtol=2e-3, atol=2e-3 * np.abs(an).max())


def test_closest_approach_is_exact_on_straight_relative_motion():
    from testbed.predictive.satellites import closest_approach

    t = np.arange(0.0, 10.0 + 1e-9, 2.0)
    p0, v = np.array([-7000.0, 300.0, 40.0]), np.array([1400.0, 0.0, 0.0])
    P = p0 + t[:, None] * v
    V = np.tile(v, (t.size, 1))
    d, tm = closest_approach(P, V, 2.0)
    assert abs(d - np.hypot(300.0, 40.0)) < 1e-9 and abs(tm - 5.0) < 1e-12


# -- cooperative missiles (Autenrieb et al.) -------------------------------------------------------------------
def test_cooperative_missiles(tmp_path):
    rows, series = _run("cooperative_missiles", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows), [(r["status"], r["message"]) for r in rows]
    rec = _one(rows, **{"f1.bypass": "false", "f2.bypass": "false"})
    pri = _one(rows, **{"f1.bypass": "true", "f2.bypass": "false"})
    non = _one(rows, **{"f2.bypass": "true"})
    assert float(non["separation_min"]) < 100.0 <= min(float(rec["separation_min"]), float(pri["separation_min"]))
    assert int(rec["f1.infeasible_steps"]) == 0 and int(rec["f2.infeasible_steps"]) == 0
    assert int(pri["f2.infeasible_steps"]) == 0
    # the reciprocal pair locks side by side: both miss by kilometres; with a priority both hit
    assert min(float(rec["miss1"]), float(rec["miss2"])) > 1000.0
    assert max(float(pri["miss1"]), float(pri["miss2"]), float(non["miss1"]), float(non["miss2"])) < 5.0
    s = series[pri["run_id"]]
    assert np.max(np.abs(s["f2.a"])) <= 98.0665 + 1e-9 and np.max(np.abs(s["f2.a"] - s["f2.a_nom"])) > 10.0
    assert np.max(np.abs(s["m2.beta"])) < 0.2  # the airframe stays in its linear range (11.5 deg at 6.5 g)
    r = series[rec["run_id"]]
    assert abs(r["m1.chi"][-1] - r["m2.chi"][-1]) < 0.02  # parallel at the end


# -- unmanned helicopter in a bounding box (Autenrieb et al.; Spiller et al.) ---------------------------------
def test_helicopter_bounding_box(tmp_path):
    rows, series = _run("helicopter_bounding_box", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows), [(r["status"], r["message"]) for r in rows]
    cert = _one(rows, **{"filt.a2": "[1.0, 1.0, 1.0]", "filt.bypass": "false"})
    aggr = _one(rows, **{"filt.a2": "[2.0, 2.0, 2.0]"})
    free = _one(rows, **{"filt.bypass": "true"})
    assert int(cert["filt.infeasible_steps"]) == 0 and float(cert["h_min"]) > 0.0
    assert int(aggr["filt.infeasible_steps"]) > 100 and float(aggr["h_min"]) < 0.0 > float(free["h_min"])
    s = series[cert["run_id"]]
    for a, (lo, hi) in zip("xyz", [(0.0, 40.0), (-5.0, 5.0), (5.0, 15.0)]):
        assert lo < s[f"heli.{a}"].min() and s[f"heli.{a}"].max() < hi
    assert np.all(np.abs(s["filt.ay"]) <= 2.63 + 1e-12)


def test_box_certificate_is_tight_and_sufficient():
    """On the safe polytope of one axis the certified gains leave an admissible input for every state and
    disturbance sign; with margin (2) exactly zero the worst vertex needs exactly the authority; aggressive gains
    leave safe states with no admissible input."""
    from testbed.examples.helicopter import RobustBoxFilterBlock, certificate

    rng = np.random.default_rng(3)
    W, D, d, um = 10.0, 0.1, 0.5, 2.63

    def interval(a1, a2, x, v):
        p_lo, p_hi = v + a1 * x, -v + a1 * (W - x)
        U = a2 * p_hi + (D - a1) * v - d
        L = -a2 * p_lo + (D - a1) * v + d
        return max(L, -um), min(U, um)

    def safe_states(a1, n):
        x = rng.uniform(0.0, W, n)
        v = rng.uniform(-a1 * x, a1 * (W - x))
        return zip(x, v)

    a1, a2 = 0.5, 1.0
    assert min(certificate(W, a1, a2, d, um, D)) > 0.0
    assert all(lo <= hi for lo, hi in (interval(a1, a2, x, v) for x, v in safe_states(a1, 20000)))
    # margin (2) zero: a1 W (a1 - D) + d = u_max; at (x_lo, a1 W) the upper row asks for exactly -u_max
    a1z = 0.5 * (D + np.sqrt(D * D + 4.0 * (um - d) / W))
    assert abs(certificate(W, a1z, a2, d, um, D)[1]) < 1e-12
    p_hi = -a1z * W + a1z * W
    assert abs(a2 * p_hi + (D - a1z) * a1z * W - d + um) < 1e-12
    bad = [(x, v) for x, v in safe_states(1.0, 20000) if interval(1.0, 2.0, x, v)[0] > interval(1.0, 2.0, x, v)[1]]
    assert len(bad) > 100 and min(certificate(W, 1.0, 2.0, d, um, D)) < 0.0
    blk = RobustBoxFilterBlock("f", a1=(1.0, 1.0, 1.0), a2=(2.0, 2.0, 2.0))
    assert not blk.certified and RobustBoxFilterBlock("f").certified


# -- quadcopter under MRAC with reference filters (Autenrieb et al.) -------------------------------------------
def test_quadcopter_socp(tmp_path):
    rows, series = _run("quadcopter_socp", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows), [(r["status"], r["message"]) for r in rows]

    def row(form, eff):
        return _one(rows, **{"filter.form": form, "rotor1.effectiveness": eff})

    assert float(row("standard", "1.0")["h_min"]) < 0.0
    assert float(row("standard", "0.5")["h_min"]) < -0.3  # the damage drives the plant into the pillar
    for eff in ("1.0", "0.5"):
        b, s = row("buffer", eff), row("socp", eff)
        assert float(b["h_min"]) > 0.1 and abs(float(b["x_final"]) - 6.0) < 0.1
        assert float(s["h_min"]) > 0.1 and float(s["x_final"]) < 2.0 and int(s["filter.infeasible_steps"]) > 50
    # the damage: rotor 1 at half effectiveness from 8 s, a pitch transient the integrators take up
    d = series[row("buffer", "0.5")["run_id"]]
    k = d.time > 8.0
    assert np.max(np.abs(d["quad.theta"][k])) > 0.15 and abs(d["quad.theta"][-1]) < 0.05
    assert np.allclose(d["rotor1.y"][k], 0.5 * d["il.T1"][k])


# -- formation of agents under adaptive control with EBR (Autenrieb et al.) -------------------------------------
def test_formation_ebr(tmp_path):
    rows, series = _run("formation_ebr", tmp_path / "out")
    assert all(r["status"] == "passed" for r in rows), [(r["status"], r["message"]) for r in rows]
    ada = _one(rows, **{"f1.bypass": "true"})
    cbf = _one(rows, **{"f1.bypass": "false", "c1.adapt": "false"})
    ebr = _one(rows, **{"f1.bypass": "false", "c1.adapt": "true"})
    assert float(ada["separation_min"]) < 0.5 <= min(float(cbf["separation_min"]), float(ebr["separation_min"]))
    for i in range(1, 5):
        assert float(ada[f"track{i}_final"]) < 0.05 and float(ebr[f"track{i}_final"]) < 0.05
        assert float(cbf[f"track{i}_final"]) > 0.2
        assert int(ebr[f"f{i}.infeasible_steps"]) == 0 and float(ebr[f"f{i}.fraction_active"]) > 0.05
    # the EBR gain (2.2 /s at e_h = 0) tightened while a plant was closer to a neighbour than its reference model
    s = series[ebr["run_id"]]
    assert s["f1.gamma"].min() < 2.0 and s["f1.gamma"][0] == 2.2
