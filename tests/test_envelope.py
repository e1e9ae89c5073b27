"""Envelope protection on JSBSim aircraft: design models, filter behaviour, shipped campaigns."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from testbed.barriers import DesignModel, LieChain, LimitCBF
from testbed.blocks.jsbsim_block import JSBSimBlock
from testbed.blocks.sources import Multistep, Step
from testbed.campaign.runner import run_campaign
from testbed.campaign.spec import load_campaign
from testbed.core import ConfigurationError, Diagram, Simulator
from testbed.envelope.campaigns import jsbsim_outputs
from testbed.envelope.design import linearize_pitch, load_design, load_envelope_design
from testbed.envelope.model import PITCH_PARAMS, PITCH_STATES, pitch_model
from testbed.envelope.nonlinear import EnvelopeProtection
from testbed.envelope.protection import LinearEnvelopeProtection
from testbed.filters import SafetyFilter

ROOT = Path(__file__).resolve().parents[1]
MAP_LIMITS = {"alpha_max": 25.0, "alpha_min": -5.0, "nz_max": 9.0, "nz_min": -3.0, "airspeed_min": 175.0,
              "airspeed_max": 780.0, "altitude_min": 1700.0, "pitch_max": 60.0, "pitch_min": -60.0}


# -- the linear (single trim point) designs, kept for comparison --------------------------------------
@pytest.mark.parametrize("aircraft, name", [("f16", "cruise_350kt_10kft"), ("c172x", "cruise_100kt_5kft")])
def test_stored_design_models_match_a_fresh_linearization(aircraft, name):
    stored = load_design(aircraft, name)
    fresh = linearize_pitch(aircraft, name, stored.ic, stored.properties, stored.trim)
    np.testing.assert_allclose(fresh.A, stored.A, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(fresh.B, stored.B, rtol=1e-6, atol=1e-9)
    assert math.isclose(fresh.qbar0_psf, stored.qbar0_psf, rel_tol=1e-9)
    ev = np.linalg.eigvals(stored.A)
    assert np.all(ev.real < 0)


def test_linear_design_errors():
    with pytest.raises(ConfigurationError, match="no limit 'alpha_maxx'.*alpha_max"):
        LinearEnvelopeProtection("p", "f16", "cruise_350kt_10kft", ["alpha_maxx"])
    with pytest.raises(ConfigurationError, match="no pitch design 'nope'"):
        LinearEnvelopeProtection("p", "f16", "nope", ["alpha_max"])


# -- the nonlinear design model -----------------------------------------------------------------------
def _trimmed(vc: float, h: float) -> JSBSimBlock:
    return JSBSimBlock("plane", "f16", inputs=["fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm"],
                       outputs=sorted(set(jsbsim_outputs()) | {"aero/alpha-deg", "accelerations/Nz"}),
                       ic={"ic/h-sl-ft": h, "ic/vc-kts": vc}, trim="longitudinal",
                       properties={"fcs/fbw-override": 1.0})


@pytest.mark.parametrize("vc, h", [(250.0, 5000.0), (400.0, 15000.0), (550.0, 30000.0)])
def test_f16_design_model_is_in_equilibrium_at_jsbsim_trims(vc, h):
    """At a JSBSim trim (not one of the design's own probes) the model's rates vanish and nz reads 1."""
    ed = load_envelope_design("f16", "fbw_off")
    model, ex = pitch_model(ed.aero)
    r = Simulator(Diagram([_trimmed(vc, h)]), 1.0 / 60.0).run(1.0 / 60.0)
    x = [float(r[f"plane.{PITCH_STATES[s][0]}"][0]) for s in model.state_names]
    p = [float(r[f"plane.{PITCH_PARAMS[model.param_names[i]][0]}"][0]) for i in model.port_params]
    pp = ca.vertcat(*[model.p[i] for i in model.port_params])
    u_hold = 0.0  # the trim lives in fcs/pitch-trim-cmd-norm: the pilot command is zero
    F = ca.Function("F", [model.x, pp], [model.resolve(model.f + model.g * u_hold), model.resolve(ex["nz"])])
    xdot, nz = (np.array(v, float).ravel() for v in F(x, p))
    assert abs(xdot[0]) < 0.01   # alpha' [rad/s]
    assert abs(xdot[1]) < 0.03   # q' [rad/s^2]
    assert abs(xdot[2]) < 3.0    # V' [ft/s^2]: thrust is held at trim
    assert abs(nz[0] - 1.0) < 0.05


# -- Lie chains, offsets, priorities ------------------------------------------------------------------
def _double_integrator() -> DesignModel:
    return DesignModel.linear([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], state_names=["x", "v"],
                              input_names=["u"], u_min=-1.0, u_max=1.0, name="di")


def test_lie_chain_directional_derivatives_match_the_gradient_form():
    m = pitch_model(load_envelope_design("f16", "fbw_off").aero)[0]
    phi = ca.sin(m["theta"]) * m["V"] ** 2 + m["alpha"] * m["q"]
    ch = LieChain(phi, "t").build(m)
    ref = [phi]
    for _ in range(ch["r"]):
        ref.append(ca.mtimes(ca.jacobian(ref[-1], m.x), m.f))
    pp = ca.vertcat(*[m.p[i] for i in m.port_params])
    rng = np.random.default_rng(1)
    lo, hi = (np.array(b) for b in m.sample_box)
    F = ca.Function("F", [m.x, pp], [m.resolve(ca.vertcat(*ch["phi"], ch["lf"])), m.resolve(ca.vertcat(*ref))])
    p = [PITCH_PARAMS[m.param_names[i]][2] for i in m.port_params]
    for _ in range(5):
        a, b = F(lo + (hi - lo) * rng.random(m.n), p)
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-9, atol=1e-9)


def test_limit_offset_shifts_the_bound_and_must_not_depend_on_the_state():
    m = _double_integrator()
    c = LieChain(m["x"], "x")
    off = ca.SX.sym("off")
    m2 = DesignModel(m.x, m.f, m.g, state_names=["x", "v"], input_names=["u"], u_min=[-1.0], u_max=[1.0],
                     p=off, param_names=["off"], param_values=[0.0])
    b = LimitCBF(LieChain(m2["x"], "x"), 1.0, "upper", [1.0, 2.0], offset=-off, name="x_max").build(m2)
    h = ca.Function("h", [m2.x, m2.p], [b.info["h"]])
    assert float(h([0.5, 0.0], [0.2])) == pytest.approx(0.3)   # 1 - 0.2 - 0.5
    with pytest.raises(ConfigurationError, match="depends on the state"):
        LimitCBF(c, 1.0, "upper", [1.0, 2.0], offset=m["v"], name="bad").build(m)


@pytest.mark.parametrize("compiled", [False, "auto"])
def test_priority_tiers_keep_the_hard_limit_and_report_the_relaxed_one(compiled):
    """x <= 1 (tier 0) against x >= 1.5 (tier 1): the filter keeps tier 0 and says tier 1 was given up."""
    m = _double_integrator()
    ch = LieChain(m["x"], "x")
    hard = LimitCBF(ch, 1.0, "upper", [2.0, 2.0], name="x_max")
    soft = LimitCBF(ch, 1.5, "lower", [2.0, 2.0], name="x_min")
    hard.priority, soft.priority = 0, 1
    f = SafetyFilter(m, [hard, soft], backend="priority", compiled=compiled)
    out = f.step([0.9, 0.0, 1.0])  # x, v, nominal u
    u = out[f.idx["u"]]
    # tier 0 alone: u <= -(2+2) v - 4 (x - 1) = 0.4; tier 1 wants u >= 4 (1.5 - 0.9) = 2.4 (beyond u_max)
    assert u == pytest.approx(0.4)
    assert int(out[f.idx["relaxed"]]) == 2 and int(out[f.idx["status"]]) != 2


# -- closed loop on the JSBSim F-16 -------------------------------------------------------------------
def _fly(stick: float, *, bypass: bool, t_end: float, roll=None, vc=400.0, h=15000.0, limits=None):
    plane = _trimmed(vc, h)
    prot = EnvelopeProtection("prot", "f16", "fbw_off", limits or MAP_LIMITS, bypass=bypass)
    blocks = [plane, Step("stick", time=1.0, amplitude=stick), prot]
    if roll is not None:
        blocks.append(Multistep("roll", start=1.0, widths=[1.0, 1.0], amplitudes=[roll, -roll]))
    d = Diagram(blocks)
    for port, prop in prot.jsbsim_ports.items():
        d.connect(f"plane.{prop}", f"prot.{port}")
    d.connect("stick.y", "prot.elevator_nom")
    d.connect("prot.elevator", "plane.fcs/elevator-cmd-norm")
    if roll is not None:
        d.connect("roll.y", "plane.fcs/aileron-cmd-norm")
    return Simulator(d, 1.0 / 60.0).run(t_end), prot


def test_full_aft_stick_is_held_within_alpha_and_g_limits_and_bypass_is_not():
    prot, blk = _fly(-1.0, bypass=False, t_end=8.0, roll=0.6, vc=550.0)
    free, _ = _fly(-1.0, bypass=True, t_end=3.0, vc=550.0)
    assert prot["plane.aero/alpha-deg"].max() <= 25.0
    # the lateral stick is not filtered here (the map campaign filters it too and holds 8.98 g): the aileron's
    # direct lift in the doublet's reversal takes Nz 0.02 g past the limit, inside the campaigns' 0.3 g tolerance
    assert prot["plane.accelerations/Nz"].max() <= 9.0 + 0.05
    assert prot["plane.accelerations/Nz"].max() > 8.5  # and it does pull to the limit
    assert free["plane.accelerations/Nz"].max() > 15.0  # limiter off: far beyond the structure
    np.testing.assert_array_equal(free["prot.elevator"], free["prot.elevator_nom"])
    assert free["prot.nz_max.h"].min() < 0 and np.all(free["prot.status"] == 0)
    st = prot["prot.status"]
    assert st[prot.time < 1.0].max() == 0 and np.all(st != 2)
    # the measured margins are on record, one per HOCBF level
    assert len(blk.margin_info["nz_max"]) == 2 and all(m >= 0 for m in blk.margin_info["nz_max"])


def test_envelope_protection_errors():
    with pytest.raises(ConfigurationError, match="no limit 'alpha_maxx'"):
        EnvelopeProtection("p", "f16", "fbw_off", ["alpha_maxx"])
    with pytest.raises(ConfigurationError, match="unknown limits"):
        EnvelopeProtection("p", "f16", "fbw_off", {"alpha_maxx": 3.0})
    with pytest.raises(ConfigurationError, match="do not belong to the roll axis"):
        EnvelopeProtection("p", "f16", "fbw_off", {"alpha_max": 25.0}, axis="roll")
    with pytest.raises(ConfigurationError, match="nope"):
        EnvelopeProtection("p", "f16", "nope", {"alpha_max": 25.0})
    with pytest.raises(ConfigurationError, match="gains for unknown quantity"):
        EnvelopeProtection("p", "f16", "fbw_off", {"alpha_max": 25.0}, gains={"mach": 1.0})


# -- shipped campaigns --------------------------------------------------------------------------------
def _summary(out):
    with open(out / "summary.csv") as fh:
        return list(csv.DictReader(fh))


def test_quickstart_campaign(tmp_path):
    res = run_campaign(ROOT / "campaigns" / "quickstart.toml", tmp_path, workers=2)
    rows = _summary(tmp_path)
    assert res.counts["passed"] == 6, [(r["run_id"], r["status"], r["message"]) for r in rows]
    prot = [r for r in rows if r["protection.bypass"] == "false"]
    # no protected run needs its tolerance: the limits themselves hold
    assert all(float(r["alpha_max.value"]) <= 25.0 and float(r["nz_max.value"]) <= 9.0 for r in prot)
    assert all(float(r["alpha_min.value"]) >= -5.0 and float(r["nz_min.value"]) >= -3.0 for r in prot)
    assert all(int(r["protection.infeasible_steps"]) == 0 for r in prot)
    import json

    rec = json.loads((tmp_path / "runs" / prot[0]["run_id"] / "run.json").read_text())
    assert rec["filters"]["protection"]["engine"] in ("c", "python")
    assert (tmp_path / "report.html").stat().st_size > 100_000


def test_f16_envelope_map_shortened(tmp_path):
    """Five protected corners of the map (30 s each) and two unprotected twins (6 s)."""
    c = load_campaign(ROOT / "campaigns" / "f16_envelope_map.toml")
    # rolling pull 550 KCAS / 15 000 ft, zoom 400 KCAS / 30 000 ft, dive 400 KCAS / 15 000 ft (the floor),
    # push 550 KCAS / 30 000 ft (airspeed_max), pull 250 KCAS / 30 000 ft (airspeed_min)
    picks = [32, 42, 25, 49, 36]
    res = run_campaign(c, tmp_path / "p", workers=2, only=[c.runs[i].run_id for i in picks], report=False)
    rows = _summary(tmp_path / "p")
    assert res.counts["passed"] == len(picks), [(r["index"], r["status"], r["message"]) for r in rows]
    for r in rows:
        assert float(r["nz_max.value"]) <= 9.0 and float(r["alpha_max.value"]) <= 25.0
        assert float(r["airspeed_min.value"]) >= 170.0 and float(r["altitude_floor.value"]) >= 1500.0
    c6 = load_campaign(ROOT / "campaigns" / "f16_envelope_map.toml", overrides={"simulation.stop_time": 6.0})
    res = run_campaign(c6, tmp_path / "u", workers=2, only=[c6.runs[i].run_id for i in (33, 15)], report=False)
    rows = {int(r["index"]): r for r in _summary(tmp_path / "u")}
    # the expected failures happened (".passed" says the expectation held): alpha outside its limits for
    # seconds, and at 550 KCAS / 5000 ft beyond 30 g within a second (the stated divergence)
    assert rows[33]["status"] == "passed" and float(rows[33]["unprotected_leaves_alpha_limits.value"]) > 2.0
    assert rows[15]["status"] == "passed" and rows[15]["unprotected_diverges_low_fast.passed"] == "true"
    assert float(rows[15]["unprotected_diverges_low_fast.value"]) < 2.0  # the time it left its range [s]


def test_f16_flcs_design_and_campaign_shortened(tmp_path):
    """With the FLCS engaged the filter sits on the stick: the FLCS's gains are in the design, the actuator a state."""
    ed = load_envelope_design("f16", "flcs_on")
    fcs = ed.aero.fcs
    assert fcs["command"] == "fcs/pitch-scheduler" and 0.01 < fcs["actuator_tau"] < 0.1
    Ku = np.array(fcs["K_u"])
    # the stick gain: about 1.3 (1 + the PI loop's kp 0.3) at small alpha, faded by the alpha schedule at 25 deg
    i0 = int(np.argmin(np.abs(np.array(fcs["alpha"]))))
    assert np.all(np.abs(Ku[:, :, i0] - 1.3) < 0.1) and np.all(Ku[:, :, -2] < 0.5)
    assert np.allclose(np.array(fcs["K_q"]), 0.3 * 6.2, atol=0.1)  # kp x the pitch-rate gain of the law
    prot = EnvelopeProtection("p", "f16", "flcs_on", {"alpha_max": 25.0, "nz_max": 9.0})
    assert "stick" not in prot.jsbsim_ports and prot.jsbsim_ports["de"] == "fcs/elevator-pos-rad"
    assert [b.relative_degree for b in prot.filter.barriers[:2]] == [3, 3]  # one level for the actuator
    c = load_campaign(ROOT / "campaigns" / "f16_flcs_envelope.toml")
    # protected rolling pull 550 KCAS / 15 000 ft and push 400 KCAS / 30 000 ft; the FLCS alone in the same push
    picks = [14, 25, 28]
    res = run_campaign(c, tmp_path, workers=2, only=[c.runs[i].run_id for i in picks], report=False)
    rows = {int(r["index"]): r for r in _summary(tmp_path)}
    assert res.counts["passed"] == 3, [(i, r["status"], r["message"]) for i, r in rows.items()]
    assert float(rows[14]["nz_max.value"]) <= 9.0 and float(rows[25]["nz_min.value"]) >= -3.0
    assert float(rows[28]["flcs_alone_push_below_nz_min.value"]) < -3.0  # the FLCS alone does not hold it


def test_design_models_for_an_unshipped_aircraft(tmp_path, monkeypatch, capsys):
    """`testbed design-models` on a wheel model with no folder here: limits derived, design, calibrated campaign."""
    from testbed.envelope.tool import main

    monkeypatch.chdir(tmp_path)
    rc = main(["A320", "--grid", "kcas=250", "--grid", "altitude=15000", "--nz-max", "2.5", "--nz-min", "-1.0",
               "--vne", "350", "--alpha-step", "2", "--degree", "8", "--mach-step", "0.2", "--campaign"])
    out = capsys.readouterr().out
    assert rc == 0 and "NOT PASSED" not in out
    ac = tmp_path / "aircraft" / "A320"
    text = (ac / "aircraft.toml").read_text()
    # the stall alpha from the model's own lift curve; what is not measured is flagged for review
    assert "Measured lift curve of the model" in text and "REVIEW" in text and "review these values" in out
    assert (ac / "design_models.toml").is_file() and (ac / "envelope_validation_default.csv.gz").is_file()
    res = run_campaign(tmp_path / "campaigns" / "A320_protected.toml", tmp_path / "res", workers=2, report=False)
    assert res.counts["passed"] == 6
    rows = {r["protection.bypass"] + r["stick.amplitude"] + r["roll.amplitudes"]: r for r in _summary(tmp_path / "res")}
    alpha_max = float(next(ln for ln in text.splitlines()[text.splitlines().index("[limits.alpha_max]"):]
                           if ln.startswith("value")).split("=")[1])
    assert float(rows["false-1.0[0.0, 0.0]"]["alpha_max.value"]) <= alpha_max
    # the unprotected twins' failures were measured by the generator and are stated (and happen: all passed)
    camp = (tmp_path / "campaigns" / "A320_protected.toml").read_text()
    assert camp.count('expect = "fail"') >= 2 and "calibration run" in camp


def test_design_models_refuses_the_jsbsim_package(tmp_path):
    import jsbsim

    from testbed.envelope.tool import main

    assert main(["A320", "--out", str(jsbsim.get_default_root_dir()), "--no-validation"]) == 2


# -- intervention quality and handling qualities ------------------------------------------------------
def test_intervention_stats_on_a_known_signal():
    from testbed.metrics.intervention import closest_approach, intervention_stats

    t = np.linspace(0.0, 10.0, 1001)
    un = -np.ones_like(t)
    u = un.copy()
    u[(t >= 2.0) & (t < 4.0)] += 0.5   # one episode of 2 s ...
    u[(t >= 4.2) & (t < 5.0)] += 0.25  # ... joined by the 0.2 s gap; then a separate one
    u[(t >= 8.0) & (t < 9.0)] += 0.1
    h = {"alpha_max": np.concatenate([np.linspace(1.0, 0.2, 501), np.linspace(0.2, 1.0, 500)])}
    st = intervention_stats(t, un, u, h=h, manoeuvres=2)
    assert st.fraction_modified == pytest.approx(0.38, abs=0.002)
    assert st.max_deviation == pytest.approx(0.5) and st.episodes == 2 and st.episodes_per_manoeuvre == 1.0
    assert st.closest_approach["alpha_max"] == pytest.approx(0.8)
    assert st.jerk_max > 100.0  # steps of the command: large added jerk
    assert closest_approach([-1.0, 0.5]) != closest_approach([-1.0, 0.5])  # nan: no margin at the start
    smooth = intervention_stats(t, un, un + 0.1 * np.sin(0.5 * t) ** 2)
    assert smooth.jerk_max < 0.1 and smooth.episodes == 1


def test_attitude_bandwidth_of_a_known_system():
    """theta / delta = K e^{-tau s} / (s (s / w1 + 1)): phase -135 deg at w1 (tau small), phase delay = tau."""
    from scipy import signal

    from testbed.metrics.handling import agree, attitude_bandwidth, frequency_response

    dt, tau, w1 = 1.0 / 200.0, 0.02, 4.0
    t = np.arange(0.0, 80.0, dt)
    f0, f1, T = 0.05, 15.0, 80.0
    u = 0.1 * np.sin(2 * np.pi * f0 * T / np.log(f1 / f0) * np.expm1(np.log(f1 / f0) * t / T))
    sys = signal.lti([1.0], [1.0 / w1, 1.0, 0.0])
    _, y, _ = signal.lsim(sys, u, t)
    y = np.interp(t - tau, t, y, left=0.0)  # the pure delay
    b = attitude_bandwidth(frequency_response(t, u, y, f_lo=0.1, f_hi=12.0, n_avg=9))
    # -90 - atan(w / w1) - w tau = -135 deg  ->  w a little below w1
    w135 = b.omega_bw_phase
    assert abs(-90 - np.degrees(np.arctan(w135 / w1)) - np.degrees(w135 * tau) + 135.0) < 1.5
    w2 = 2 * b.omega_180  # tau_p = -(phi(2 w_180) + pi) / (2 w_180) of this system
    assert b.tau_p == pytest.approx(tau - (np.pi / 2 - np.arctan(w2 / w1)) / w2, abs=0.002)
    assert agree(b, b) == {"omega_bw": True, "tau_p": True}


def test_handling_metric_needs_its_input_and_a_band():
    """The handling-qualities measures of [[metrics]] refuse a missing stick column or a reversed band, and the
    plain measures refuse an input they would ignore."""
    from testbed.core.errors import ConfigurationError
    from testbed.metrics.measures import Measure

    with pytest.raises(ConfigurationError, match="'input'"):
        Measure("f16.attitude/theta-rad", measure="attitude_bandwidth")
    with pytest.raises(ConfigurationError, match="'input'"):
        Measure("f16.attitude/theta-rad", measure="rms", input="stick.y")
    with pytest.raises(ConfigurationError, match="band"):
        Measure("f16.attitude/theta-rad", measure="phase_delay", input="stick.y", band=(5.0, 1.0))


def test_transparency_chirp(tmp_path):
    """Inside the envelope the filter does not act: the same bandwidth and phase delay with and without it."""
    import json

    import pandas as pd

    from testbed.metrics.handling import agree, attitude_bandwidth, frequency_response

    res = run_campaign(ROOT / "campaigns" / "f16_envelope_transparency.toml", tmp_path, workers=2, report=False)
    assert res.counts["passed"] == 2
    est = {}
    for d in sorted((tmp_path / "runs").iterdir()):
        rec = json.loads((d / "run.json").read_text())
        df = pd.read_csv(d / "timeseries.csv")
        df.columns = [c.split(" [")[0] for c in df.columns]
        sel = (df.time >= 2.0) & (df.time <= 62.0)
        fr = frequency_response(df.time[sel].values, df["protection.elevator_nom"][sel].values,
                                df["f16.attitude/theta-rad"][sel].values, f_lo=0.1, f_hi=10.0, input_sign=-1.0)
        est[rec["params"]["protection.bypass"]] = attitude_bandwidth(fr)
    a, b = est[False], est[True]
    assert 5.0 < a.omega_bw < 30.0 and 0.0 < a.tau_p < 0.1 and a.sigma_omega_bw > 0
    assert agree(a, b) == {"omega_bw": True, "tau_p": True}
    # the campaign's own [[metrics]] carry the same figures, each beside its bypassed twin's
    summ = pd.read_csv(tmp_path / "summary.csv").set_index("protection.bypass")
    prot = summ.loc[False]
    # (from the CSV's 6 significant digits here, the in-memory result there: equal to 1 % of the scatter)
    assert abs(prot["attitude_bandwidth"] - a.omega_bw) <= 0.01 * a.sigma_omega_bw
    assert abs(prot["phase_delay"] - a.tau_p) <= 0.01 * a.sigma_tau_p
    assert prot["attitude_bandwidth_sigma"] == pytest.approx(a.sigma_omega_bw, rel=0.01)
    assert abs(prot["attitude_bandwidth"] - prot["attitude_bandwidth.baseline"]) \
        <= 2.0 * np.hypot(prot["attitude_bandwidth_sigma"], prot["attitude_bandwidth_sigma.baseline"])
    assert abs(prot["phase_delay"] - prot["phase_delay.baseline"]) \
        <= 2.0 * np.hypot(prot["phase_delay_sigma"], prot["phase_delay_sigma.baseline"])


def test_f16_envelope_robust_shortened(tmp_path):
    """Two draws of the Monte Carlo campaign (6 runs), and the rate / Wilson interval / worst-case summary."""
    from testbed.envelope.robust import main, summarize

    c = load_campaign(ROOT / "campaigns" / "f16_envelope_robust.toml", overrides={"sweep.monte_carlo.runs": 2})
    assert len(c.runs) == 6
    run_campaign(c, tmp_path, workers=2, report=False)
    s = summarize(tmp_path, worst=3)
    assert s.n == 6 and s.held == 6 and s.ci_low <= s.rate <= s.ci_high  # these two draws hold (measured)
    from scipy.stats import binomtest

    ci = binomtest(s.held, s.n).proportion_ci(method="wilson")
    assert (s.ci_low, s.ci_high) == pytest.approx((ci.low, ci.high))
    assert len(s.worst) == 3 and "actuator_rate.rate" in s.worst[0]["draw"]
    rows = _summary(tmp_path)
    # the draws differ between runs of a manoeuvre, and each run's draw is on record
    assert len({r["alpha_delay.delay"] for r in rows}) == 2
    assert main([str(tmp_path), "--worst", "2"]) == 0


def test_transport_delay_block():
    from testbed.blocks.basic import TransportDelay
    from testbed.blocks.sources import Ramp

    for T in (0.0, 0.005, 0.04):
        d = Diagram([Ramp("r", start=0.0, slope=1.0), TransportDelay("d", T)])
        d.connect("r.y", "d.u")
        r = Simulator(d, 1 / 60).run(1.0)
        np.testing.assert_allclose((r["r.y"] - r["d.y"])[10:], T, atol=1e-12)
    with pytest.raises(ConfigurationError, match="delay must be >= 0"):
        TransportDelay("d", -0.1)


def test_autopilot_commands_filtered(tmp_path):
    """The c172x autopilot's roll command through the protection: the severe draw holds bank and Nz only protected."""
    c = load_campaign(ROOT / "campaigns" / "c172x_autopilot_protected.toml")
    severe = [i for i, r in enumerate(c.runs) if r.params["c172.properties.atmosphere/randomseed"] == 8.0
              and r.params["c172.properties.atmosphere/turbulence/milspec/severity"] == 5.0]
    assert len(severe) == 2
    res = run_campaign(c, tmp_path, workers=2, only=[c.runs[i].run_id for i in severe], report=False)
    assert res.counts["passed"] == 2
    rows = {r["roll_protection.bypass"]: r for r in _summary(tmp_path)}
    assert float(rows["false"]["bank_peak"]) < 60.0 and float(rows["false"]["nz_peak"]) < 3.8
    assert float(rows["true"]["bank_peak"]) > 80.0 and float(rows["true"]["nz_peak"]) > 6.0
    # the filter's correction reaches the FCS: the applied roll command differs from the autopilot's
    assert float(rows["false"]["roll_protection.max_deviation"]) > 0.05
