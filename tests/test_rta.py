"""Run-time assurance as flown on real aircraft (issue 14): the filter's arithmetic, its geometry, and the shipped
campaigns run shortened with their claims checked on the numbers.

1. the C step equals the Python reference (terrain, geofence, traffic, the skidding turn);
2. terrain grids, fence zones, smooth extrema, the skidding-turn model, the command box as activity;
3. Auto-GCAS encounters (campaigns/f16_gcas.toml, 3 of its 13 runs) and normal operations
   (campaigns/f16_gcas_nuisance.toml, 3 of its 100 runs), and the unprotected dive that hits the ridge;
4. pilot-acceptance statistics (testbed.metrics.intervention) on synthetic signals;
5. the geofence (campaigns/f16_geofence.toml, two entries near the walls and the ceiling, 40 s) and the guardrails
   with the FLCS on (campaigns/f16_guardrails.toml, its three profiles, and the floor pilot unprotected, 70 s).
"""

from __future__ import annotations

import csv
import json
import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from testbed.campaign.runner import run_campaign
from testbed.core.errors import ConfigurationError
from testbed.core.result import SimulationResult
from testbed.metrics.intervention import acceptance_stats, activation_rate
from testbed.rta import Backup, ElevationGrid, Fence, RTAConfig, RTAFilter, Zone, make_terrain
from testbed.rta.fence import smooth_max, smooth_min
from testbed.rta.model import G_FT, AircraftModel, Shaper, rhs
from testbed.rta.terrain import north_east_to_lat_lon

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGNS = ROOT / "campaigns"
GCAS_BACKUPS = (Backup("pull", 0.0, 4.0, 30.0), Backup("left", -60.0, 4.0, 15.0), Backup("right", 60.0, 4.0, 15.0))


def _run(path: Path, out: Path, edit=None) -> tuple[list[dict], dict, object]:
    cfg = tomllib.loads(path.read_text())
    if edit is not None:
        edit(cfg)
    p = out.parent / f"{path.stem}_variant.json"
    p.write_text(json.dumps(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = run_campaign(p, out, workers=2, report=False)
    rows = list(csv.DictReader((out / "summary.csv").open()))
    series = {r["run_id"]: SimulationResult.from_csv(out / "runs" / r["run_id"] / "timeseries.csv") for r in rows}
    return rows, series, res


def _states(rng, n: int, north=(0.0, 8000.0), east=(-800.0, 800.0), h=(300.0, 4000.0)):
    out = []
    for _ in range(n):
        lat, lon = north_east_to_lat_lon(rng.uniform(*north), rng.uniform(*east))
        out.append([float(lat), float(lon), rng.uniform(*h), rng.uniform(600.0, 950.0), rng.uniform(-0.6, 0.2),
                    rng.uniform(-3.0, 3.0), rng.uniform(-1.2, 1.2), rng.uniform(0.0, 4.0), rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 4.0), rng.uniform(-1.0, 1.0)])
    return out


# -- 1. the C step is the Python reference ---------------------------------------------------------------------
def _compare(cfg: RTAConfig, inputs: list[list[float]]) -> None:
    f = RTAFilter(cfg, compiled=True)
    assert f.engine == "c", f.engine_reason
    state = f.initial_state()
    active = 0
    for u in inputs:
        ref, state = f.python_step(u, state)
        out = f.step(u)
        # the same arithmetic in the same order: equal to the last bit (solve_time aside)
        assert out[:-1] == ref[:-1]
        active += ref[f.idx["status"]] != 0
    assert active > 0  # the comparison covered steps where the filter acts


def test_c_step_equals_python_reference_terrain():
    rng = np.random.default_rng(1)
    cfg = RTAConfig(GCAS_BACKUPS, terrain=make_terrain("ridge"), floor_ft=150.0, horizon=8.0)
    _compare(cfg, _states(rng, 40))


def test_c_step_equals_python_reference_fence_and_traffic():
    rng = np.random.default_rng(2)
    fence = Fence((Zone("keep_in", ((-2000.0, -3000.0), (9000.0, -3000.0), (9000.0, 3000.0), (-2000.0, 3000.0)),
                        500.0, 9000.0), Zone("keep_out", ((4000.0, -500.0), (6000.0, -500.0), (5000.0, 1000.0)))))
    orbits = (Backup("left", -70.0, 4.0, hold_altitude=True), Backup("right", 70.0, 4.0, hold_altitude=True))
    cfg = RTAConfig(orbits, fence=fence, orbit=True, n_traffic=2, radius_ft=2000.0, horizon=6.0)
    ins = []
    for u in _states(rng, 30, h=(1000.0, 8000.0)):
        for _ in range(2):
            v = _states(rng, 1, h=(1000.0, 8000.0))[0][:9]
            u = u + v + [rng.uniform(0.0, 0.5), float(rng.integers(-1, 2))]  # age, intent
        ins.append(u)
    _compare(cfg, ins)
    _compare(RTAConfig(orbits, n_traffic=2, radius_ft=2000.0, cooperative=False, horizon=6.0), ins)
    # the skidding turn, the widened orbit circle and the weighted altitude bands
    skid = Fence(fence.zones, band_scale=5.0)
    mid = Backup("mid", 60.0, 4.0, altitude_ft=4000.0)
    _compare(RTAConfig(orbits + (mid,), fence=skid, orbit=True, orbit_radius_factor=1.1, horizon=6.0,
                       model=AircraftModel(c_y=3.0e-4), terminal_weight=0.2), [u[:11] for u in ins])


def test_c_form_refuses_another_step():
    cfg = RTAConfig(GCAS_BACKUPS[:1], terrain=make_terrain("flat"), step=1 / 120)
    from testbed.native.cform import ExportError

    with pytest.raises(ExportError, match="step"):
        RTAFilter(cfg, compiled=False).c_form(step_size=1 / 60)


# -- 2. geometry ---------------------------------------------------------------------------------------------
def test_terrain_grid_is_bilinear_and_flat_beyond_its_edges():
    g = ElevationGrid(0.0, 0.0, 100.0, np.array([[0.0, 100.0], [200.0, 400.0]]))
    assert g.scalar(0.0, 0.0) == 0.0 and g.scalar(100.0, 100.0) == 400.0
    assert g.scalar(50.0, 50.0) == pytest.approx(175.0)  # the mean of the corners
    assert g.scalar(-500.0, 50.0) == g.scalar(0.0, 50.0) and g.scalar(900.0, 900.0) == 400.0
    assert np.allclose(g(np.array([50.0, 0.0]), np.array([50.0, 100.0])), [175.0, 100.0])
    with pytest.raises(ConfigurationError, match="unknown parameters"):
        make_terrain("ridge", wdith=3.0)
    box = make_terrain("box_canyon", length=6000.0)
    assert box.scalar(3000.0, 0.0) == 0.0 and box.scalar(8000.0, 0.0) == pytest.approx(4000.0)  # the dead end
    assert box.scalar(3000.0, 5000.0) == pytest.approx(4000.0)  # the walls


def test_smooth_extrema_bound_the_extrema():
    rng = np.random.default_rng(3)
    for _ in range(50):
        v = list(rng.uniform(-100, 100, size=int(rng.integers(1, 6))))
        k = float(rng.uniform(0.01, 1.0))
        lo, hi = smooth_min(v, k), smooth_max(v, k)
        assert min(v) - math.log(len(v)) / k - 1e-9 <= lo <= min(v) + 1e-12
        assert max(v) - math.log(len(v)) / k - 1e-9 <= hi <= max(v) + 1e-12


def test_fence_zones_and_their_composition():
    square = ((0.0, 0.0), (0.0, 3048.0), (3048.0, 3048.0), (3048.0, 0.0))  # clockwise seen from above: reordered
    z = Zone("keep_in", square, 1000.0, 5000.0)
    f = Fence((z,), kappa=1.0)
    assert f.distance(1524.0, 1524.0, 3000.0) == pytest.approx(2000.0)  # the altitude band is nearer than the edges
    assert f.distance(1524.0, 1524.0, None) == pytest.approx(5000.0)  # 1524 m = 5000 ft to every edge
    assert f.margin(1524.0, 1524.0, 3000.0) <= f.distance(1524.0, 1524.0, 3000.0)
    assert f.margin(-30.48, 1524.0, 3000.0) < 0.0 < f.margin(30.48, 1524.0, 3000.0)  # 100 ft outside / inside
    # an orbit of 1000 ft radius centred 1500 ft from an edge fits; one of 2000 ft does not
    assert f.margin(457.2, 1524.0, 3000.0, radius=1000.0) > 0.0 > f.margin(457.2, 1524.0, 3000.0, radius=2000.0)
    out = Fence((Zone("keep_out", square, 1000.0, 5000.0),), kappa=1.0)
    assert out.margin(1524.0, 1524.0, 3000.0) < 0.0
    assert out.margin(1524.0, 1524.0, 6000.0) > 0.0 and out.margin(-500.0, 1524.0, 3000.0) > 0.0
    with pytest.raises(ConfigurationError, match="not convex"):
        Zone("keep_in", ((0.0, 0.0), (0.0, 10.0), (2.0, 2.0), (10.0, 0.0)))


def test_skidding_turn_model():
    """A level turn of the skidding model: n from the vertical balance, the turn wider by cos(g)/(cos(g) - c_y V)."""
    V, phi, c = 1000.0, math.radians(-70.0), 3.0e-4
    sy = c * V * math.sin(phi)
    n = (1.0 - sy * math.sin(phi)) / math.cos(phi)
    row = Backup("left", -70.0, 4.0, hold_altitude=True).constants()
    for cy, nn in ((c, n), (0.0, 1.0 / math.cos(phi))):
        dx, _ = rhs([0.0, 0.0, 8000.0, V, 0.0, 0.0, phi, nn], [nn, 0.0, 0.0, 0.0], row, 8000.0,
                    AircraftModel(c_y=cy), Shaper())
        assert dx[4] == pytest.approx(0.0, abs=1e-12)  # level
        assert dx[5] == pytest.approx(G_FT * math.tan(phi) * (1.0 - cy * V) / V)
    assert n < 1.0 / math.cos(phi)  # the side force carries part of the weight
    with pytest.raises(ConfigurationError, match="orbit_radius_factor"):
        RTAConfig((Backup("left", -70.0, 4.0, hold_altitude=True),),
                  fence=Fence((Zone("keep_in", ((0.0, 0.0), (0.0, 1e4), (1e4, 1e4), (1e4, 0.0))),)), orbit=True,
                  orbit_radius_factor=0.9)


def test_band_scale_weighs_the_band_not_the_edges():
    z = Zone("keep_in", ((0.0, 0.0), (0.0, 30480.0), (30480.0, 30480.0), (30480.0, 0.0)), 1000.0, 20000.0)
    one, five = Fence((z,), kappa=1.0), Fence((z,), kappa=1.0, band_scale=5.0)
    assert five.margin(15240.0, 15240.0, 1500.0) == pytest.approx(5.0 * one.margin(15240.0, 15240.0, 1500.0),
                                                                   rel=1e-6)
    assert five.margin(15240.0, 15240.0, 900.0) < 0.0 < five.margin(15240.0, 15240.0, 1100.0)  # the same floor
    assert five.margin(152.4, 15240.0, 10000.0) == pytest.approx(one.margin(152.4, 15240.0, 10000.0))  # an edge
    assert five.distance(15240.0, 15240.0, 1500.0) == one.distance(15240.0, 15240.0, 1500.0) == 500.0


def test_the_command_box_counts_as_activity():
    """A pilot command beyond the load-factor box is clipped, and the step says so (status 1)."""
    fence = Fence((Zone("keep_in", ((-1e5, -1e5), (-1e5, 1e5), (1e5, 1e5), (1e5, -1e5))),))
    f = RTAFilter(RTAConfig((Backup("left", -70.0, 4.0, hold_altitude=True),), fence=fence, orbit=True,
                            model=AircraftModel(n_max=6.0)), compiled=False)
    x = [0.0, 0.0, 10000.0, 800.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    out = f.step(x + [5.0, 0.1])
    assert out[f.idx["status"]] == 0.0 and out[0] == 5.0 and out[1] == 0.1  # within the box: the pilot's exactly
    out = f.step(x + [7.0, 0.1])
    assert out[f.idx["status"]] == 1.0 and out[0] == 6.0 and out[f.idx["clip"]] == pytest.approx(1.0)


# -- 3. Auto-GCAS on JSBSim ------------------------------------------------------------------------------------
_KEEP = (4, 9, 11)  # ridge 450 KCAS / 30 deg dive, box canyon at 1500 ft, sloping valley holding 2000 ft


def _three_encounters(cfg):
    cfg["sweep"]["zip"] = {k: [v[i] for i in _KEEP] for k, v in cfg["sweep"]["zip"].items()}
    cfg["simulation"]["stop_time"] = 38.0
    cfg["campaign"]["name"] = "f16_gcas_short"


@pytest.fixture(scope="module")
def encounters(tmp_path_factory):
    return _run(CAMPAIGNS / "f16_gcas.toml", tmp_path_factory.mktemp("gcas") / "out", _three_encounters)


def test_gcas_encounters_meet_the_acceptance_figures(encounters):
    rows, series, _ = encounters
    assert len(rows) == 3 and all(r["status"] == "passed" for r in rows), [r["message"] for r in rows]
    for r in rows:
        s = series[r["run_id"]]
        c = s["terrain.clearance"]
        assert 150.0 <= c.min() <= 300.0  # the closest point within [floor, floor + 150 ft]
        assert s["gcas.episodes"][-1] == 1.0  # one activation episode
        assert np.max(s["f16.accelerations/Nz"]) <= 9.0 and np.max(np.abs(s["onset.rate"])) <= 10.0
        assert int(r["gcas.infeasible_steps"]) == 0 and r["gcas.engine"] == "c"
        # the activation came at the last moment: while the filter passed the pilot through, the best escape's
        # predicted clearance was above floor + 150 ft, and it acted only after that fell below
        st, h = s["gcas.status"], s["gcas.h"]
        k = int(np.argmax(st != 0))
        assert np.all(h[:k] >= 150.0) and h[k] < 150.0
        # inactive: the output is the pilot's command bit for bit (the hand-back is exact)
        off = st == 0
        assert np.array_equal(s["gcas.n_cmd"][off], s["pilot.n_cmd"][off])
        assert np.array_equal(s["gcas.p_cmd"][off], s["pilot.p_cmd"][off])
        assert off[-1]  # handed back before the end
        assert float(r["gcas.jerk_max.n_cmd"]) <= 5.0 + 1e-6  # the shaper's 5 g/s bound on the added command


def test_gcas_chooses_its_escape(encounters):
    rows, series, _ = encounters
    s = series[rows[1]["run_id"]]  # the box canyon: the climbing turns meet its walls, the pull clears its end
    act = s["gcas.status"] != 0
    assert set(np.unique(s["gcas.backup"][act])) == {0.0}
    assert np.min(s["gcas.h_left"][act]) < -500.0 and np.min(s["gcas.h_right"][act]) < -500.0
    for r in rows:  # while inactive the best escape is the one watched; active, the locked one
        s = series[r["run_id"]]
        off = s["gcas.status"] == 0
        best = np.max(np.column_stack([s["gcas.h_pull"], s["gcas.h_left"], s["gcas.h_right"]]), axis=1)
        assert np.array_equal(s["gcas.h"][off], best[off])


def test_unprotected_dive_hits_the_ridge(tmp_path):
    def no_filter(cfg):
        _three_encounters(cfg)
        cfg["sweep"]["zip"] = {k: v[:1] for k, v in cfg["sweep"]["zip"].items() if not k.startswith("gcas.")}
        del cfg["blocks"]["gcas"]
        cfg["blocks"]["pilot"]["aware"] = False
        cfg["connections"] = [c for c in cfg["connections"] if "gcas." not in c] + [
            "pilot.n_cmd -> loops.n_cmd", "pilot.p_cmd -> loops.p_cmd"]
        cfg["criteria"], cfg["metrics"] = [], []
        cfg["report"].pop("plots", None)

    _, _, res = _run(CAMPAIGNS / "f16_gcas.toml", tmp_path / "out", no_filter)
    rec = res.records[0]
    assert rec["status"] == "error" and ("floor" in rec["message"] or "ground" in rec["message"]), rec["message"]


def test_gcas_normal_operations_have_no_nuisance(tmp_path):
    def short(cfg):
        cfg["sweep"]["monte_carlo"]["runs"] = 3
        cfg["simulation"]["stop_time"] = 25.0

    rows, series, res = _run(CAMPAIGNS / "f16_gcas_nuisance.toml", tmp_path / "out", short)
    assert len(rows) == 3 and all(r["status"] == "passed" for r in rows), [r["message"] for r in rows]
    for r in rows:
        s = series[r["run_id"]]
        assert np.all(s["gcas.status"] == 0) and np.array_equal(s["gcas.n_cmd"], s["pilot.n_cmd"])
        assert float(r["min_predicted"]) > 150.0  # never within the filter's reach
        assert s["terrain.clearance"].min() < 1200.0  # low level: the pilot really followed the terrain
    rate = activation_rate(res.records, "gcas")
    assert rate.activated == 0 and rate.runs == 3 and rate.low == 0.0 and 0.4 < rate.high < 0.6


# -- 4. pilot-acceptance statistics ------------------------------------------------------------------------------
def test_intervention_stats_on_synthetic_signals():
    t = np.arange(0.0, 10.0, 0.1)
    st = np.zeros_like(t)
    st[20:40] = 1.0  # 2.0 ... 3.9 s, handed back at 4.0 s
    st[70:] = 1.0  # 7.0 s to the end (10.0 s)
    un = np.column_stack([np.ones_like(t), np.zeros_like(t)])
    u = un.copy()
    u[20:40, 0] += np.linspace(0.0, 3.0, 20)
    u[70:, 1] -= 0.5
    demand = np.zeros_like(t, bool)
    demand[20:30] = True  # the filter stopped demanding at 3.0 s: 1.0 s of hand-back lag
    demand[70:] = True
    out = acceptance_stats(t, st, u, un, demand, ["n_cmd", "p_cmd"])
    assert out["time_modified_s"] == pytest.approx(5.0)
    assert out["episode_max_s"] == pytest.approx(3.0) and out["episode_mean_s"] == pytest.approx(2.5)
    assert out["handback_lag_max_s"] == pytest.approx(1.0)
    assert out["max_dev.n_cmd"] == pytest.approx(3.0) and out["max_dev.p_cmd"] == pytest.approx(0.5)
    assert out["jerk_max.n_cmd"] == pytest.approx(30.0)  # the 3.0 deviation dropped to 0 within one 0.1 s step
    assert out["jerk_max.p_cmd"] == pytest.approx(5.0)
    assert math.isnan(acceptance_stats(t, st, u, un)["handback_lag_max_s"])
    from scipy.stats import binomtest

    recs = [{"filters": {"f": {"activation_episodes": e}}} for e in (0, 2, 0, 0, 1)]
    r = activation_rate(recs, "f")
    ci = binomtest(2, 5).proportion_ci(method="wilson")
    assert (r.runs, r.activated, r.rate, r.low, r.high) == (5, 2, 0.4, ci.low, ci.high)
    assert activation_rate(recs, "other") is None


# -- 5. geofence and guardrails on JSBSim --------------------------------------------------------------------------
def test_geofence_keeps_out_of_the_walls_and_under_the_ceiling(tmp_path):
    def near(cfg):
        del cfg["sweep"]["monte_carlo"]
        # 22 km north (8 km from the north wall) heading for it at 8000 ft; and from 17 000 ft climbing for
        # 23 000 ft (ceiling 20 000 ft) heading north-east
        cfg["sweep"]["zip"] = {"f16.ic.ic/lat-geod-deg": [0.2, 0.0], "pilot.heading_deg": [0.0, 45.0],
                               "pilot.altitude_ft": [8000.0, 23000.0], "f16.ic.ic/vc-kts": [500.0, 450.0],
                               "f16.ic.ic/h-sl-ft": [8000.0, 17000.0]}
        cfg["simulation"]["stop_time"] = 40.0
        cfg["campaign"]["name"] = "f16_geofence_short"

    rows, series, _ = _run(CAMPAIGNS / "f16_geofence.toml", tmp_path / "out", near)
    assert len(rows) == 2 and all(r["status"] == "passed" for r in rows), [r["message"] for r in rows]
    for r in rows:
        s = series[r["run_id"]]
        assert int(r["fence.infeasible_steps"]) == 0 and r["fence.engine"] == "c"
        assert s["distance.distance"].min() >= 0.0  # kept
        st = s["fence.status"]
        assert np.any(st != 0)  # the filter acted ...
        off = st == 0  # ... and passed the pilot through exactly otherwise
        assert np.array_equal(s["fence.n_cmd"][off], s["pilot.n_cmd"][off])
    wall, ceiling = (series[r["run_id"]] for r in rows)
    # the wall, 26 000 ft ahead at the start, was approached to within 10 000 ft (the escape orbit of a fighter at
    # 500 KCAS is 4 km wide) and the ceiling to within 1000 ft, the pilot wanting 23 000 ft
    assert 0.0 <= wall["distance.horizontal"].min() < 10000.0
    assert 19000.0 < np.max(ceiling["f16.position/h-sl-ft"]) <= 20000.0


def test_guardrails_with_the_flcs_on(tmp_path):
    rows, series, _ = _run(CAMPAIGNS / "f16_guardrails.toml", tmp_path / "out")
    assert len(rows) == 3 and all(r["status"] == "passed" for r in rows), [r["message"] for r in rows]
    nominal, careless, floor = (series[r["run_id"]] for r in rows)
    for s in (nominal, careless, floor):
        assert np.max(s["f16.accelerations/Nz"]) <= 9.1 and s["f16.position/h-sl-ft"].min() >= 4950.0
        assert np.max(s["passthrough.error"]) == 0.0
        off = s["guard.status"] == 0
        assert np.array_equal(s["guard.n_cmd"][off], s["pilot.n_cmd"][off])
    assert np.all(nominal["guard.status"] == 0)  # the nominal profile stays inside the guardrails
    assert np.any(careless["guard.status"] != 0) and np.max(careless["pilot.n_cmd"]) > 9.0
    assert np.max(careless["guard.n_cmd"]) == 9.0  # the command box, reached
    assert 24000.0 < np.max(careless["f16.position/h-sl-ft"]) <= 25000.0  # he asked for 27000 ft
    # the floor profile: held near the floor (not far above it), by the filter, in one episode, then handed back
    h, t, on = floor["f16.position/h-sl-ft"], floor.time, floor["guard.status"] != 0
    assert 4950.0 <= h.min() < 6000.0 and float(rows[2]["floor_clearance"]) == pytest.approx(h.min() - 5000.0)
    assert on[np.argmin(h)] and np.min(floor["pilot.n_cmd"][on]) < 0.0  # acting while he pushes
    assert int(rows[2]["guard.activation_episodes"]) == 1 and not np.any(on[t >= 110.0])


def test_the_floor_pilot_unprotected_goes_through_the_floor(tmp_path):
    def unprotected(cfg):
        cfg["sweep"]["zip"] = {k: v[2:] for k, v in cfg["sweep"]["zip"].items()}  # the floor profile alone
        cfg["connections"] = [c.replace("guard.", "pilot.") if c.endswith(("-> loops.n_cmd", "-> loops.p_cmd"))
                              else c for c in cfg["connections"]]
        cfg["criteria"] = [c for c in cfg["criteria"] if c["name"] in ("floor", "g_limit")]
        cfg["simulation"]["stop_time"] = 70.0
        cfg["campaign"]["name"] = "f16_guardrails_unprotected"

    rows, series, _ = _run(CAMPAIGNS / "f16_guardrails.toml", tmp_path / "out", unprotected)
    assert len(rows) == 1 and rows[0]["status"] == "failed" and rows[0]["floor.passed"] == "false"
    s = series[rows[0]["run_id"]]
    assert np.any(s["guard.status"] != 0)  # the filter wanted to act; its output went nowhere
    assert s["f16.position/h-sl-ft"].min() < 4000.0  # through the floor, 1000 ft and more
