"""Multi-aircraft collision avoidance (issue 14, item 3): testbed.rta.traffic and campaigns/f16_collision.toml.

1. the C step equals the Python reference with the time-to-collision barrier, per-aircraft cooperation and intents;
2. the time-to-collision barrier lies below the distance barrier while the aircraft close, equals it as they part;
3. the traffic link delivers each sample ``latency`` late with its age, and the intents one step later at least;
4. the separation monitor, and the encounter draws meet at the drawn closest point;
5. the campaign file is what the generators of :mod:`testbed.rta.traffic` give;
6. shortened campaign: filtered encounters (cooperative and not, both barriers) keep the radius with no infeasible
   step; the same encounter unprotected does not.
"""

from __future__ import annotations

import copy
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
from testbed.rta import Backup, RTAConfig, RTAFilter
from testbed.rta.engine import TRAFFIC_FIELDS
from testbed.rta.terrain import map_constants
from testbed.rta.traffic import (
    KT,
    SeparationMonitorBlock,
    TrafficLinkBlock,
    collision_blocks,
    encounter_ics,
    lat_lon_of,
    ring_draws,
)

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "campaigns" / "f16_collision.toml"
RING = ROOT / "campaigns" / "f16_collision_ring.toml"
TURNS = (Backup("right", 60.0, 3.0, hold_altitude=True), Backup("left", -60.0, 3.0, hold_altitude=True),
         Backup("climb", 0.0, 3.0, 15.0))
FT = 0.3048


def _state(north_ft: float, east_ft: float, h: float, kts: float, psi_deg: float) -> list[float]:
    lat, lon = lat_lon_of(north_ft * FT, east_ft * FT)
    return [lat, lon, h, kts * KT, 0.0, math.radians(psi_deg), 0.0, 1.0, 0.0]


# -- 1. C = Python ------------------------------------------------------------------------------------------------
def test_c_step_equals_python_reference_ttc_and_intents():
    rng = np.random.default_rng(5)
    cfg = RTAConfig(TURNS, n_traffic=2, radius_ft=500.0, cooperative=(True, False), barrier="ttc", ttc_s=0.5,
                    horizon=8.0, dt=0.25, subsamples=2, h_on=500.0, h_full=250.0)
    f = RTAFilter(cfg, compiled=True)
    assert f.engine == "c", f.engine_reason
    state, active, intents = f.initial_state(), 0, set()
    for _ in range(60):
        # two intruders converging from ahead, with noise, their intents drawn
        own = _state(0.0, 0.0, 10000.0, 450.0, 0.0)
        u = own + [rng.uniform(0.5, 1.5), rng.uniform(-0.3, 0.3)]
        for _ in range(2):
            d = rng.uniform(2000.0, 9000.0)
            v = _state(d, rng.uniform(-600.0, 600.0), 10000.0 + rng.uniform(-200, 200), 450.0,
                       180.0 + rng.uniform(-20, 20))
            intent = float(rng.integers(-1, 3))
            intents.add(intent)
            u += v + [rng.uniform(0.0, 0.2), intent]
        ref, state = f.python_step(u, state)
        out = f.step(u)
        assert out[:-1] == ref[:-1]  # to the last bit, solve_time aside
        active += ref[f.idx["status"]] != 0
    assert active > 0 and intents == {-1.0, 0.0, 1.0, 2.0}


def test_held_predictions_and_turn_model_c_equals_python():
    """predict_every = 4 with the constant-turn-rate traffic model: C and Python agree to the last bit, the
    clearances change only on prediction steps, while the command still moves at every step."""
    rng = np.random.default_rng(9)
    cfg = RTAConfig(TURNS, n_traffic=2, radius_ft=500.0, cooperative=False, traffic_model="turn", horizon=8.0,
                    dt=0.25, subsamples=2, h_on=1500.0, h_full=750.0, predict_every=4)
    f = RTAFilter(cfg, compiled=True)
    assert f.engine == "c", f.engine_reason
    state, hs, cmds = f.initial_state(), [], []
    for k in range(40):
        own = _state(0.0, 0.0, 10000.0, 450.0, 0.0)
        u = own + [1.0 + 0.3 * math.sin(0.3 * k), 0.0]
        for j in range(2):
            v = _state(7000.0 - 120.0 * k, (-1) ** j * 800.0, 10000.0, 450.0, 180.0)
            v[6], v[7] = math.radians(30.0 + rng.uniform(-5, 5)), 1.15  # banked: turning intruders
            u += v + [0.05, -1.0]
        ref, state = f.python_step(u, state)
        out = f.step(u)
        assert out[:-1] == ref[:-1]
        hs.append(ref[f.idx["h_right"]])
        cmds.append(ref[f.idx["n_cmd"]])
    for k in range(40):
        if k % 4:
            assert hs[k] == hs[k - 1], k  # held between predictions
    assert len(set(hs[::4])) > 5 and len(set(cmds)) > 20  # predictions move, the command moves every step
    # the turn model predicts a different path from straight on for a banked intruder
    straight = RTAFilter(RTAConfig(TURNS, n_traffic=2, radius_ft=500.0, cooperative=False, horizon=8.0, dt=0.25,
                                   subsamples=2), compiled=False)
    turn = RTAFilter(RTAConfig(TURNS, n_traffic=2, radius_ft=500.0, cooperative=False, traffic_model="turn",
                               horizon=8.0, dt=0.25, subsamples=2), compiled=False)
    a = straight.python_step(u, straight.initial_state())[0]
    b = turn.python_step(u, turn.initial_state())[0]
    assert a[straight.idx["h_right"]] != b[turn.idx["h_right"]]
    with pytest.raises(ConfigurationError, match="predict_every"):
        RTAConfig(TURNS, n_traffic=1, radius_ft=500.0, predict_every=0)
    with pytest.raises(ConfigurationError, match="traffic_model"):
        RTAConfig(TURNS, n_traffic=1, radius_ft=500.0, traffic_model="curved")


def _handback_run(handback_s: float):
    """A head-on intruder makes the filter act; at 3 s it is gone (far behind, parting) and the pilot, who keeps
    rolling left and right, gets the aircraft back.  Returns (C outputs, Python outputs, filter)."""
    cfg = RTAConfig(TURNS, n_traffic=1, radius_ft=500.0, cooperative=False, horizon=8.0, dt=0.25, subsamples=2,
                    h_on=1500.0, h_full=750.0, handback_s=handback_s)
    f = RTAFilter(cfg, compiled=True)
    assert f.engine == "c", f.engine_reason
    state, outs, refs = f.initial_state(), [], []
    for k in range(int(8.0 * 120)):
        t = k / 120.0
        u = _state(0.0, 0.0, 10000.0, 450.0, 0.0) + [1.0 + 0.5 * math.sin(1.3 * t), 0.4 * math.sin(2.0 * t)]
        north = 6000.0 - 1500.0 * t if t < 3.0 else -40000.0
        u += _state(north, 100.0, 10000.0, 450.0, 180.0) + [0.05, -1.0]
        ref, state = f.python_step(u, state)
        refs.append(ref)
        outs.append(f.step(u))
    return outs, refs, f


def test_handback_decays_on_the_pilots_command_in_bounded_time():
    out0, _, f = _handback_run(0.0)
    out1, ref1, _ = _handback_run(0.5)
    for a, b in zip(out1, ref1):
        assert a[:-1] == b[:-1]  # C = Python to the last bit, solve_time aside
    ist, ilam, inn, ipn = f.idx["status"], f.idx["lam"], f.idx["n_cmd_nom"], f.idx["p_cmd_nom"]

    def handback(outs):
        """(the step the weight is back at 1, the first step after it with the pilot's command exactly, or the end)"""
        k1 = next(k for k, o in enumerate(outs) if k > 360 and o[ilam] == 1.0)
        k2 = next((k for k, o in enumerate(outs) if k > k1 and o[ist] == 0.0), len(outs))
        return k1, k2
    assert any(o[ist] != 0.0 for o in out1[:360])  # the filter acted on the intruder
    k1, k2 = handback(out1)
    dev = [max(abs(o[0] - o[inn]), abs(o[1] - o[ipn])) for o in out1[k1:k2]]
    bound = 0.5 * math.log(dev[0] / 0.005) + 2.0 / 120.0
    assert (k2 - k1) / 120.0 <= bound, ((k2 - k1) / 120.0, bound)
    assert all(b <= a * 1.0001 for a, b in zip(dev, dev[1:])) and out1[k2][0] == out1[k2][inn]
    # the shaper chasing a pilot who keeps moving the stick hands back later, or not at all within the run
    k1s, k2s = handback(out0)
    assert k2s - k1s > k2 - k1
    with pytest.raises(ConfigurationError, match="handback_s"):
        RTAConfig(TURNS, n_traffic=1, radius_ft=500.0, handback_s=-1.0)


def test_bad_traffic_configurations_are_refused():
    with pytest.raises(ConfigurationError, match="barrier"):
        RTAConfig(TURNS, n_traffic=1, radius_ft=500.0, barrier="ttc")  # no ttc_s
    with pytest.raises(ConfigurationError, match="cooperative"):
        RTAConfig(TURNS, n_traffic=2, radius_ft=500.0, cooperative=(True,))
    with pytest.raises(ConfigurationError, match="at least 2"):
        TrafficLinkBlock("link", ["a1"])


# -- 2. the two barriers ------------------------------------------------------------------------------------------
def _h(barrier: str, intruder: list[float]) -> list[float]:
    cfg = RTAConfig(TURNS, n_traffic=1, radius_ft=500.0, cooperative=False, barrier=barrier,
                    ttc_s=0.5 if barrier == "ttc" else 0.0, horizon=12.0, dt=0.25, subsamples=2)
    f = RTAFilter(cfg, compiled=False)
    u = _state(0.0, 0.0, 10000.0, 450.0, 0.0) + [1.0, 0.0] + intruder + [0.0, -1.0]
    out, _ = f.python_step(u, f.initial_state())
    return [out[f.idx[f"h_{b.name}"]] for b in TURNS]


def test_ttc_barrier_is_below_distance_barrier_when_closing_and_equal_when_parting():
    head_on = _state(30000.0, 300.0, 10000.0, 450.0, 180.0)
    hd, ht = _h("distance", head_on), _h("ttc", head_on)
    # closing at about 1500 ft/s: the 0.5 s term takes hundreds of feet off every escape's margin
    assert all(t < d - 100.0 for d, t in zip(hd, ht)), (hd, ht)
    parting = _state(-20000.0, 0.0, 10000.0, 450.0, 180.0)
    assert _h("distance", parting) == _h("ttc", parting)


# -- 3. the traffic link ------------------------------------------------------------------------------------------
def _link_run(latency: float, h: float = 0.025, t_end: float = 0.6):
    link = TrafficLinkBlock("link", ["a", "b"], period=0.1, latency=latency)
    ntf = len(TRAFFIC_FIELDS)
    link.initialize(0.0)
    rows = []
    for k in range(int(round(t_end / h)) + 1):
        t = k * h
        u = []
        for i in range(2):
            # the state field "lat" carries the sampling time; aircraft b's filter acts from 0.2 s on, backup 2
            u += [t + 100.0 * i] + [0.0] * 8 + ([1.0, 2.0] if (i == 1 and t >= 0.2 - 1e-9) else [0.0, 0.0])
        y = link.outputs_at(t, u)
        # outputs: the record of a (ntf values), a_age, the record of b, b_age
        rows.append((t, y[0], y[ntf - 2], y[ntf], y[ntf + 1] - 100.0, y[2 * ntf]))
        link.update(t, h, u)
    return rows


def test_traffic_link_delivers_late_with_the_age_and_intents_never_at_once():
    for t, lat_a, age_a, age_scalar, lat_b, intent_b in _link_run(0.1):
        ts = 0.0 if t < 0.1 - 1e-9 else math.floor((t - 0.1) / 0.1 + 1e-9) * 0.1
        assert lat_a == pytest.approx(ts, abs=1e-12) and lat_b == pytest.approx(ts, abs=1e-12)
        assert age_a == pytest.approx(t - ts, abs=1e-12) and age_scalar == age_a
        # b's intent sampled at 0.2 s (status 1, backup 2), delivered with the state of that sample
        assert intent_b == (2.0 if t >= 0.3 - 1e-9 else -1.0)
    for t, lat_a, age_a, _, _, intent_b in _link_run(0.0):
        ts = math.floor(t / 0.1 + 1e-9) * 0.1
        assert lat_a == pytest.approx(ts, abs=1e-12) and age_a == pytest.approx(t - ts, abs=1e-12)
        # with no latency the state of 0.2 s is out at 0.2 s, its intent one step later (no algebraic loop)
        assert intent_b == (2.0 if t >= 0.225 - 1e-9 else -1.0)
    deps = TrafficLinkBlock("link", ["a", "b"]).output_dependencies()
    # the records follow the aircraft states only, never the filters' status and backup
    assert deps[0] == deps[1] == tuple(range(9)) and deps[2] == tuple(range(11, 20))


# -- 4. separation and geometry -----------------------------------------------------------------------------------
def test_separation_monitor():
    sep = SeparationMonitorBlock("sep", ["a", "b", "c"])
    pos = [(0.0, 0.0, 10000.0), (3000.0, 4000.0, 10000.0), (0.0, 600.0, 10800.0)]
    u = [v for n, e, h in pos for v in (*lat_lon_of(n * FT, e * FT), h)]
    y = sep.outputs_at(0.0, u)
    assert [p.name for p in sep.outputs][3:] == ["d_a_b", "d_a_c", "d_b_c"]
    assert y[3] == pytest.approx(5000.0, rel=1e-9) and y[4] == pytest.approx(1000.0, rel=1e-9)
    assert y[0] == pytest.approx(1000.0, rel=1e-9) and y[1] == pytest.approx(600.0, rel=1e-9)
    assert y[2] == pytest.approx(800.0, rel=1e-9)


@pytest.mark.parametrize("kind", ["head_on", "crossing", "overtaking"])
def test_encounter_draws_meet_at_the_drawn_closest_point(kind):
    _, _, kn, ke = map_constants()
    for g in encounter_ics(kind, 6, seed=11):
        r = np.array([g["intruder_lat"] * kn, g["intruder_lon"] * ke]) / FT
        vo = g["own_kts"] * KT * np.array([1.0, 0.0])
        psi = math.radians(g["intruder_psi"])
        vi = g["intruder_kts"] * KT * np.array([math.cos(psi), math.sin(psi)])
        w = vi - vo
        t_cpa = -float(r @ w) / float(w @ w)
        assert t_cpa == pytest.approx(g["t_cpa"], abs=0.01)
        assert float(np.linalg.norm(r + w * t_cpa)) == pytest.approx(abs(g["miss_ft"]), abs=1.0)
        assert g["intruder_h"] - g["own_h"] == pytest.approx(g["dh_ft"], abs=1e-3)
        assert math.hypot(g["miss_ft"], g["dh_ft"]) < 500.0  # a conflict for the campaign's radius
        tr = g["track_deg"]
        assert g["intruder_psi"] == pytest.approx(tr % 360.0, abs=1e-9)
        lo, hi = {"head_on": (170, 190), "crossing": (60, 120), "overtaking": (-10, 10)}[kind]
        assert lo <= (abs(tr) if kind == "crossing" else tr) <= hi


# -- 5. the campaign file -----------------------------------------------------------------------------------------
def test_campaign_file_is_what_the_generators_give():
    cfg = tomllib.loads(CAMPAIGN.read_text())
    blocks, conns = collision_blocks(["a1", "a2"], filter_fields={"ttc_s": 0.5, "handback_s": 0.5, "c_y": 3.0e-4})
    assert cfg["connections"] == conns
    for name, b in blocks.items():
        got = {k: v for k, v in cfg["blocks"][name].items() if k not in ("ic", "encounter")}
        assert got == {k: v for k, v in b.items() if k != "ic"}, name
    z = cfg["sweep"]["zip"]
    rows = [(b, v, k, g) for b in ("distance", "ttc") for v in (False, True)
            for k, seed in (("head_on", 1), ("crossing", 2), ("overtaking", 3)) for g in encounter_ics(k, 4, seed)]
    assert z["sep.encounter"] == [k for _, _, k, _ in rows]
    assert z["ca_a1.barrier"] == z["ca_a2.barrier"] == [b for b, *_ in rows]
    assert z["ca_a2.bypass"] == [v for _, v, _, _ in rows]
    assert z["ca_a1.cooperative"] == [[not v] for _, v, _, _ in rows]
    for key, field in (("a1.ic.ic/vt-kts", "own_kts"), ("a2.ic.ic/vt-kts", "intruder_kts"),
                       ("a2.ic.ic/lat-geod-deg", "intruder_lat"), ("a2.ic.ic/long-gc-deg", "intruder_lon"),
                       ("a2.ic.ic/h-sl-ft", "intruder_h"), ("a2.ic.ic/psi-true-deg", "intruder_psi"),
                       ("pilot_a2.heading_deg", "intruder_psi")):
        assert z[key] == [g[field] for *_, g in rows], key


def test_ring_campaign_file_is_what_the_generators_give():
    cfg = tomllib.loads(RING.read_text())
    names = [f"a{i + 1}" for i in range(8)]
    blocks, conns = collision_blocks(names, protocol="roundabout", filter_fields={"predict_every": 6},
                                     jsbsim_dt=1.0 / 60.0)
    assert cfg["connections"] == conns
    assert cfg["simulation"]["rate_hz"] == 60
    assert {k: {f: v for f, v in b.items() if f not in ("ic", "heading_deg")} for k, b in cfg["blocks"].items()} == {
        k: {f: v for f, v in b.items() if f != "ic"} for k, b in blocks.items()}
    # the roundabout: one escape (a right turn, climbing at 3 deg) and every other aircraft predicted straight on,
    # in every filter
    for a in names:
        ca = cfg["blocks"][f"ca_{a}"]
        assert ca["cooperative"] is False and [(b["bank_deg"], b["gamma_deg"]) for b in ca["backups"]] == [(60.0, 3.0)]
    # every draw twice: all eight cooperating, then with a1 ignoring the others (its filter bypassed)
    z, draws = cfg["sweep"]["zip"], ring_draws(names, 16, 4) * 2
    assert z["ca_a1.bypass"] == [False] * 16 + [True] * 16
    for a in names:
        for f in ("ic/vt-kts", "ic/lat-geod-deg", "ic/long-gc-deg", "ic/h-sl-ft", "ic/psi-true-deg"):
            assert z[f"{a}.ic.{f}"] == [d[a][f] for d in draws], (a, f)
        assert z[f"pilot_{a}.heading_deg"] == [d[a]["ic/psi-true-deg"] for d in draws]
    assert {c["filter"] for c in cfg["criteria"] if c["kind"] == "filter_health"} == {f"ca_{a}" for a in names}


def _run_rows(cfg: dict, out: Path, workers: int) -> list[dict]:
    """Run the campaign ``cfg`` (written next to ``out``) into ``out``; its summary rows."""
    p = out.with_suffix(".json")
    p.write_text(json.dumps(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run_campaign(p, out, workers=workers, report=False)
    return list(csv.DictReader((out / "summary.csv").open()))


def test_roundabout_keeps_eight_aircraft_apart(tmp_path):
    """Two runs of the eight-aircraft ring campaign, as shipped: a cooperative draw and the draw whose
    non-cooperative intruder a level-turn escape could not avoid; every pair above the radius, every active filter
    feasible.  The same intruder draw with level turns goes below the radius, and so does the unprotected ring
    (every filter bypassed): the criterion can fail."""
    cfg = tomllib.loads(RING.read_text())
    z = cfg["sweep"]["zip"]
    for k in list(z):
        z[k] = [z[k][0], z[k][19]]
    assert z["ca_a1.bypass"] == [False, True]
    rows = _run_rows(cfg, tmp_path / "ring_short", workers=2)
    assert [r["status"] for r in rows] == ["passed", "passed"], rows
    assert float(rows[0]["min_separation"]) > 1000.0 and float(rows[1]["min_separation"]) > 500.0
    assert all(float(r[f"ca_a{i}.infeasible_fraction"]) == 0.0 for r in rows for i in range(2, 9))
    level = copy.deepcopy(cfg)
    for i in range(1, 9):
        level["blocks"][f"ca_a{i}"]["backups"] = [{"name": "right", "bank_deg": 60.0, "n_pull": 3.0,
                                                   "hold_altitude": True}]
    level["sweep"]["zip"] = {k: v[1:] for k, v in z.items()}
    level["criteria"] = [c for c in level["criteria"] if c.get("filter") != "ca_a1"]
    level["metrics"] = [m for m in level["metrics"] if m["name"] != "a1_episodes"]
    level["report"]["plots"] = level["report"]["plots"][:1]  # a bypassed filter's margin is not an output
    row = _run_rows(level, tmp_path / "level_turns", workers=1)[0]
    assert row["status"] == "failed" and float(row["min_separation"]) < 500.0, row
    for i in range(1, 9):
        cfg["blocks"][f"ca_a{i}"]["bypass"] = True
    cfg["criteria"] = [c for c in cfg["criteria"] if c["kind"] != "filter_health"]
    cfg["metrics"] = [m for m in cfg["metrics"] if not m["name"].endswith("_episodes")]
    cfg["report"]["plots"] = cfg["report"]["plots"][:1]  # the filters' margins are not outputs of a bypassed one
    cfg["sweep"]["zip"] = {k: v[:1] for k, v in z.items() if k != "ca_a1.bypass"}
    row = _run_rows(cfg, tmp_path / "unprotected", workers=1)[0]
    assert row["status"] == "failed" and float(row["min_separation"]) < 500.0, row


def test_unknown_collision_protocol_is_refused():
    with pytest.raises(ConfigurationError, match="roundabout"):
        collision_blocks(["a1", "a2"], protocol="tcas")


# -- 6. shortened campaign ----------------------------------------------------------------------------------------
def test_collision_campaign_keeps_the_radius_and_unprotected_does_not(tmp_path):
    cfg = tomllib.loads(CAMPAIGN.read_text())
    z = cfg["sweep"]["zip"]
    enc = z["sep.encounter"]
    # head-on cooperative distance, crossing non-cooperative ttc, overtaking cooperative ttc, and the head-on again
    # with both filters bypassed
    pick = [enc.index("head_on"), 36 + enc[36:].index("crossing"), 24 + enc[24:].index("overtaking"), 0]
    assert (z["ca_a1.barrier"][pick[1]], z["ca_a2.bypass"][pick[1]]) == ("ttc", True)
    assert (z["ca_a1.barrier"][pick[2]], z["ca_a2.bypass"][pick[2]]) == ("ttc", False)
    for k in list(z):
        z[k] = [z[k][i] for i in pick]
    z["ca_a1.bypass"] = [False, False, False, True]
    z["ca_a2.bypass"][3] = True
    for c in cfg["criteria"] + cfg["metrics"]:
        if c["name"] in ("a1_filter_feasible", "a1_episodes"):
            c["when"] = {"ca_a1.bypass": False}
    cfg["simulation"]["stop_time"] = 34.0  # every closest point is before 31 s
    rows = _run_rows(cfg, tmp_path / "f16_collision_short", workers=2)
    assert len(rows) == 4
    for r in rows[:3]:
        assert r["status"] == "passed", r
        assert float(r["min_separation"]) >= 500.0 and r["separation_radius.passed"].lower() == "true"
        assert int(float(r["ca_a1.infeasible_steps"])) == 0 and float(r["a1_episodes"]) >= 1.0
        assert float(r["max_link_age"]) == pytest.approx(0.2 - 1.0 / 120.0, abs=1e-9)
    assert float(rows[0]["a2_episodes"]) >= 1.0 and int(float(rows[0]["ca_a2.infeasible_steps"])) == 0
    # the same encounter with nobody avoiding: inside the radius
    assert rows[3]["status"] == "failed" and rows[3]["separation_radius.passed"].lower() == "false"
    assert float(rows[3]["min_separation"]) < 500.0
