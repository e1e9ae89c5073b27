"""Safety-filter QP: backends, engines, policies, properties, and the filter block."""

from __future__ import annotations

import os
import warnings

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from testbed.barriers import CLF, DesignModel, EnergyCBF, EnergyReciprocalCBF, FeasibilityCBF, Linear, ZeroingCBF
from testbed.core import Diagram, FunctionBlock, Simulator
from testbed.core.errors import ConfigurationError
from testbed.filters import (
    Backup,
    ClipNominal,
    CompileError,
    SafetyFilter,
    SafetyFilterBlock,
    Slack,
    Status,
)
from testbed.filters.cases import acc

# TESTBED_HYPOTHESIS_EXAMPLES=2000 for a stress run
HYP = settings(max_examples=int(os.environ.get("TESTBED_HYPOTHESIS_EXAMPLES", "40")), deadline=None, database=None,
               suppress_health_check=[HealthCheck.filter_too_much])
MG = acc.M * acc.G


# -- a coupled two-input problem: planar double integrator, three barriers, box bounds, full H
def planar_model() -> DesignModel:
    x = ca.SX.sym("x", 4)
    return DesignModel(x, ca.vertcat(x[2], x[3], 0, 0), ca.vertcat(ca.horzcat(0, 0), ca.horzcat(0, 0),
                                                                  ca.horzcat(1, 0), ca.horzcat(0, 1)),
                       state_names=["px", "py", "vx", "vy"], input_names=["ax", "ay"], u_min=[-2, -2],
                       u_max=[2, 2], sample_box=([-3, -3, -2, -2], [3, 3, 2, 2]), name="planar")


def planar_barriers():
    return [
        ZeroingCBF(lambda m: 4.0 - m["px"], [1.0, 2.0], name="wall"),
        ZeroingCBF(lambda m: (m["px"] - 2.0) ** 2 + (m["py"] - 1.0) ** 2 - 0.25, [2.0, 2.0], name="obst"),
        ZeroingCBF(lambda m: 9.0 - m["vx"] ** 2 - m["vy"] ** 2, 1.0, name="speed"),
    ]


H_PLANAR = [[2.0, 0.5], [0.5, 1.0]]


@pytest.fixture(scope="module")
def planar_filters():
    m = planar_model()
    return {
        "c": SafetyFilter(m, planar_barriers(), weight=H_PLANAR, backend="active_set", compiled=True),
        "py": SafetyFilter(m, planar_barriers(), weight=H_PLANAR, backend="active_set", compiled=False),
        "clarabel": SafetyFilter(m, planar_barriers(), weight=H_PLANAR, backend="clarabel"),
    }


def _in_safe_set(f: SafetyFilter, x) -> bool:
    r = f.solve(x, np.zeros(f.model.m), engine="python")
    return all(v >= 0.0 for v in r.logs.values())


def _cost(u, u_nom, H):
    e = np.asarray(u) - np.asarray(u_nom)
    return float(e @ np.asarray(H) @ e)


@HYP
@given(st.lists(st.floats(-3, 3), min_size=4, max_size=4), st.lists(st.floats(-4, 4), min_size=2, max_size=2))
def test_planar_properties_and_backend_agreement(planar_filters, x, u_nom):
    fc, fp, fk = planar_filters["c"], planar_filters["py"], planar_filters["clarabel"]
    assume(_in_safe_set(fp, x))
    rc, rp, rk = fc.solve(x, u_nom), fp.solve(x, u_nom), fk.solve(x, u_nom)
    assert rc.status == rp.status
    np.testing.assert_allclose(rc.u, rp.u, rtol=1e-9, atol=1e-9)
    for r in (rc, rk):
        if r.status in (Status.INACTIVE, Status.ACTIVE):
            # every CBF row and bound holds
            for name, margin in r.margins.items():
                assert margin >= -1e-7 * (1 + abs(margin)), (name, margin)
            assert np.all(r.u >= -2 - 1e-7) and np.all(r.u <= 2 + 1e-7)
        if r.status == Status.INACTIVE:
            np.testing.assert_array_equal(r.u, np.asarray(u_nom, float))
            assert r.active == ()
    if rc.status == Status.ACTIVE and rk.status == Status.ACTIVE:
        np.testing.assert_allclose(rc.u, rk.u, rtol=1e-4, atol=1e-4)  # interior-point accuracy
        assert _cost(rc.u, u_nom, H_PLANAR) <= _cost(rk.u, u_nom, H_PLANAR) + 1e-7
    if rc.status == Status.INACTIVE:
        assert rk.status == Status.INACTIVE


@HYP
@given(st.floats(0, 30), st.floats(0, 150), st.floats(-1.5, 1.5))
def test_acc_case1_properties(v, z, un_frac):
    """States in the safe set B >= 0: rows and bounds hold, nominal returned when inactive, engines agree."""
    fc, fk = _acc_filters()
    x = [0.0, v, z]
    b = z - acc.TH * v - (acc.V0 - v) ** 2 / (2 * acc.CD * acc.G)
    assume(b >= 0)
    u_nom = [un_frac * MG]
    rc, rp, rk = fc.solve(x, u_nom), fc.solve(x, u_nom, engine="python"), fk.solve(x, u_nom)
    for r in (rc, rp, rk):
        assert r.status in (Status.ACTIVE, Status.INACTIVE)
        if r.status == Status.INACTIVE:  # the nominal (with delta = 0) already satisfies every row
            assert r.u[0] == u_nom[0] and r.delta[0] == 0.0
        assert r.margins["B"] >= -1e-6 * MG
        assert r.margins["V"] >= -1e-6 * abs(r.delta[0]) - 1e-6
        assert -0.3 * MG - 1e-6 <= r.u[0] <= 0.3 * MG + 1e-6
    np.testing.assert_allclose(rc.u, rp.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rc.u, rk.u, rtol=1e-5, atol=1e-4)


_ACC = {}


def _acc_filters():
    if not _ACC:
        _ACC["c"] = acc.case1_filter(backend="active_set", compiled=True)
        _ACC["k"] = acc.case1_filter(backend="clarabel")
    return _ACC["c"], _ACC["k"]


# -- closed form ----------------------------------------------------------------------
def short_period(zde: float = 0.0) -> DesignModel:
    return DesignModel.linear([[-1.01887, 0.90506], [0.82225, -1.07741]], [[zde], [-0.17555]],
                              state_names=["alpha", "q"], input_names=["de"], u_min=-25.0, u_max=25.0,
                              sample_box=([-20, -60], [20, 60]))


@HYP
@given(st.floats(-10, 8), st.floats(-30, 30), st.floats(-40, 40))
def test_closed_form_interval_equals_active_set(alpha, q, de_nom):
    cbf = ZeroingCBF(lambda m: 8.0 - m["alpha"], [2.0, 4.0], name="alim")
    m = short_period()
    fcf = SafetyFilter(m, [cbf], backend="closed_form", compiled=True)
    fas = _alpha_as()
    assert fcf.backend.mode == "interval"
    for eng in ("c", "python"):
        r1, r2 = fcf.solve([alpha, q], [de_nom], engine=eng), fas.solve([alpha, q], [de_nom], engine=eng)
        assert r1.status == r2.status
        np.testing.assert_allclose(r1.u, r2.u, rtol=1e-9, atol=1e-9)
        if r1.status == Status.INACTIVE:
            assert r1.u[0] == de_nom


_ALPHA = {}


def _alpha_as():
    if not _ALPHA:
        cbf = ZeroingCBF(lambda m: 8.0 - m["alpha"], [2.0, 4.0], name="alim")
        _ALPHA["f"] = SafetyFilter(short_period(), [cbf], backend="active_set", compiled=True)
    return _ALPHA["f"]


def test_closed_form_eligibility():
    m = planar_model()
    with pytest.raises(ConfigurationError, match="exactly one CBF row"):
        SafetyFilter(m, planar_barriers(), backend="closed_form", compiled=False)
    with pytest.raises(ConfigurationError, match="involves inputs"):
        SafetyFilter(m, [planar_barriers()[1]], backend="closed_form", compiled=False)
    with pytest.raises(ConfigurationError, match="CLF"):
        acc.case1_filter(backend="closed_form", compiled=False)
    # separable: the wall row involves ax only, H diagonal
    sep = SafetyFilter(m, [planar_barriers()[0]], weight=[1.0, 3.0], backend="closed_form", compiled=True)
    ref = SafetyFilter(m, [planar_barriers()[0]], weight=[1.0, 3.0], backend="active_set", compiled=True)
    assert sep.backend.mode == "separable"
    rng = np.random.default_rng(5)
    for _ in range(200):
        x = rng.uniform(-3, 3, 4)
        un = rng.uniform(-4, 4, 2)
        for eng in ("c", "python"):
            a, b = sep.solve(x, un, engine=eng), ref.solve(x, un, engine=eng)
            assert a.status == b.status
            np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)


def test_auto_backend_choice():
    assert acc.case2_filter().backend.name == "closed_form"
    assert SafetyFilter(acc.acc_model(), [acc.case1_barriers()[0]], backend="auto").backend.name == "closed_form"
    assert acc.case1_filter(backend="auto").backend.name == "active_set"


# -- engines -----------------------------------------------------------------------
def test_c_and_python_engines_give_identical_signals(planar_filters):
    fc = planar_filters["c"]
    rng = np.random.default_rng(11)
    ts = fc.idx["solve_time"]
    for _ in range(300):
        vals = fc.inputs(rng.uniform(-3, 3, 4), rng.uniform(-4, 4, 2))
        a, b = fc.step(vals), fc.python_step(vals)
        a[ts] = b[ts] = 0.0
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


def test_gcc_missing_falls_back_explicitly(monkeypatch, tmp_path):
    monkeypatch.setenv("TESTBED_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.warns(RuntimeWarning, match="Python path"):
        f = acc.case1_filter(compiled="auto")
    assert f.engine == "python" and "not found" in f.engine_reason
    assert f.solve([0.0, 20.0, 100.0], [200.0]).status == Status.ACTIVE
    with pytest.raises(CompileError, match="not found"):
        acc.case1_filter(compiled=True)
    with pytest.raises(ConfigurationError, match="Python only"):
        acc.case1_filter(backend="clarabel", compiled=True)


def test_compiled_library_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("TESTBED_CACHE", str(tmp_path))
    f1 = acc.case2_filter(compiled=True)
    f2 = acc.case2_filter(compiled=True)
    assert f1.compiled_step.path == f2.compiled_step.path
    assert f1.compiled_step.path.is_relative_to(tmp_path)
    assert (f1.compiled_step.path.parent / "tbfilter.c").read_text() == f1.c_source


# -- infeasibility ---------------------------------------------------------------------
INFEASIBLE_X = [0.0, 28.0, 30.0]  # fast and close: braking at -0.3 g cannot satisfy the CBF row
INFEASIBLE_UNOM = [acc.rolling_resistance(28.0)]


@pytest.mark.parametrize("engine", ["c", "python"])
def test_infeasible_slack_policy(engine):
    f = acc.case1_filter(compiled=True, policy=Slack(1e4))
    r = f.solve(INFEASIBLE_X, INFEASIBLE_UNOM, engine=engine)
    assert r.status == Status.INFEASIBLE and r.policy == "slack"
    assert r.u[0] == pytest.approx(-0.3 * MG, rel=1e-9)  # brakes as hard as allowed
    assert r.slack > 0 and r.margins["B"] == pytest.approx(-r.slack)
    assert f.counts["infeasible"] == 1 and f.counts["policy_slack"] == 1


@pytest.mark.parametrize("engine", ["c", "python"])
def test_infeasible_clip_policy(engine):
    f = acc.case1_filter(compiled=True, policy=ClipNominal())
    r = f.solve(INFEASIBLE_X, [1e5], engine=engine)
    assert r.status == Status.INFEASIBLE and r.policy == "clip"
    assert r.u[0] == pytest.approx(0.3 * MG)
    assert r.margins["V"] == pytest.approx(0.0, abs=1e-9)  # the CLF slack is set to hold its row
    assert f.counts["policy_clip"] == 1


@pytest.mark.parametrize("engine", ["c", "python"])
def test_infeasible_backup_policy(engine):
    calls = []

    def backup(x, p, u_nom):
        calls.append((x.copy(), p.copy(), u_nom.copy()))
        return [-1234.0]

    f = acc.case1_filter(compiled=True, policy=Backup(backup))
    r = f.solve(INFEASIBLE_X, INFEASIBLE_UNOM, engine=engine)
    assert r.status == Status.INFEASIBLE and r.policy == "backup"
    assert r.u[0] == -1234.0
    assert len(calls) == 1
    np.testing.assert_allclose(calls[0][0], INFEASIBLE_X)
    assert calls[0][1][0] == acc.V0
    # signals recomputed for the backup command
    ref = SafetyFilter(acc.acc_model(), [acc.case1_barriers()[0]], compiled=False)
    A, b, _ = ref.barriers[0].evaluate(INFEASIBLE_X, [acc.V0])
    assert r.margins["B"] == pytest.approx(A[0, 0] * -1234.0 - b[0], rel=1e-9)
    assert f.counts["policy_backup"] == 1
    # a feasible state does not call it
    f.solve([0.0, 20.0, 100.0], [200.0], engine=engine)
    assert len(calls) == 1


def test_non_finite_rows_are_a_solver_failure():
    m = acc.acc_model(with_position=False, bounds=True)
    cbf = ZeroingCBF(lambda mm: mm["z"] - 1.8 * mm["v"] + ca.log(mm["z"]), 1.0, name="logz")
    for compiled in (True, False):
        f = SafetyFilter(m, [cbf], backend="active_set", compiled=compiled, policy=Slack())
        r = f.solve([20.0, -1.0], [0.0])
        assert r.status == Status.SOLVER_FAILURE and r.policy == "clip"
        assert f.counts["solver_failure"] == 1


def test_feasibility_constraint_keeps_qp_feasible():
    """Survey eq. (10): with weak brakes (0.12 g) the plain CBF-QP runs into infeasibility; adding the
    feasibility CBF makes it brake earlier and stay feasible and safe."""
    def run(with_feas):
        model = acc.acc_model(with_position=False, bounds=True)
        model.u_min[:] = -0.12 * MG
        base = ZeroingCBF(lambda m: m["z"] - 1.8 * m["v"], 0.5, name="h")
        bars = [base] + ([FeasibilityCBF(base, "min", 0.5)] if with_feas else [])
        f = SafetyFilter(model, bars, weight=1.0, backend="active_set", policy=Slack())
        x, hmin, dt = np.array([20.0, 150.0]), np.inf, 0.02
        for _ in range(1500):
            u = f.step([x[0], x[1], acc.V0, -acc.M * (x[0] - acc.VD)])[0]
            for _ in range(10):
                x = x + dt / 10 * np.array([(u - acc.rolling_resistance(x[0])) / acc.M, acc.V0 - x[0]])
            hmin = min(hmin, x[1] - 1.8 * x[0])
        return hmin, f.counts
    h0, c0 = run(False)
    h1, c1 = run(True)
    assert c0["infeasible"] > 100 and h0 < -1.0
    assert c1["infeasible"] == 0 and h1 >= -1e-6


# -- energy-based barriers: stability preserving (Maiani et al., Properties 4 and 5) ------
def _mass_model():
    q, qd = ca.SX.sym("q"), ca.SX.sym("qd")
    return DesignModel(ca.vertcat(q, qd), ca.vertcat(qd, 0), ca.vertcat(0, 0.5), input_names=["F"],
                       sample_box=([-1.0, -3.0], [1.0, 3.0]), name="mass")


_ENERGY = {}


def _energy_filters():
    if not _ENERGY:
        m = _mass_model()
        ke = lambda mm: 0.5 * 2.0 * mm["qd"] ** 2
        _ENERGY["z"] = SafetyFilter(m, [EnergyCBF(lambda mm: 1.0 - mm["q"], ke, ["qd"], beta=3.0, alpha=2.0,
                                                  name="ez")], compiled=True)
        _ENERGY["r"] = SafetyFilter(m, [EnergyReciprocalCBF(lambda mm: 1.0 - mm["q"], ke, ["qd"], alpha=2.0,
                                                            name="er")], compiled=True)
    return _ENERGY


@HYP
@given(st.floats(-1, 0.99), st.floats(-3, 3), st.floats(-50, 50))
def test_energy_cbfs_never_inject_power(q, qd, f_nom):
    fz = _energy_filters()["z"]
    assume(3.0 * (1.0 - q) - qd**2 >= 0)
    r = fz.solve([q, qd], [f_nom])
    assert r.power["ez.power"] <= 1e-9
    assert r.power["ez.power"] == pytest.approx(qd * (r.u[0] - f_nom), abs=1e-9)
    rr = _energy_filters()["r"].solve([q, qd], [f_nom])
    assert rr.power["er.power"] <= 1e-9
    if r.status == Status.INACTIVE:
        assert r.power["ez.power"] == 0.0


# -- block -----------------------------------------------------------------------------
def test_block_ports_and_dependencies():
    blk = SafetyFilterBlock("cbf", filter=acc.case1_filter())
    ins = [p.name for p in blk.inputs]
    outs = [p.name for p in blk.outputs]
    assert ins == ["p", "v", "z", "v0", "u_nom"]
    assert outs[:3] == ["u", "u_nom", "V.delta"]
    for name in ("status", "active_set", "n_active", "policy", "solve_time", "slack", "B.h", "V.V",
                 "B.margin", "V.margin"):
        assert name in outs
    assert blk.inputs[3].start == acc.V0 and blk.inputs[1].unit == "m/s"
    deps = blk.output_dependencies()
    oi = {n: i for i, n in enumerate(outs)}
    assert deps[oi["u"]] == (0, 1, 2, 3, 4)  # direct feedthrough from everything
    assert deps[oi["u_nom"]] == (4,)
    assert deps[oi["B.h"]] == (1, 2, 3)  # v, z, v0: not p, not the nominal
    assert deps[oi["V.V"]] == (1,)


def test_block_in_diagram_same_instant_and_counts():
    """The filter sits between a feedthrough controller and the plant: no delay, no algebraic loop."""
    filt = acc.case1_filter(policy=Slack())
    blk = SafetyFilterBlock("cbf", filter=filt)
    plant = acc.ACCPlant(x0=INFEASIBLE_X)
    nominal = FunctionBlock("nominal", [("v", "m/s")], [("u", "N")], lambda t, u: (acc.rolling_resistance(u[0]),))
    d = Diagram([nominal, blk, plant])
    d.connect("nominal.u", "plant.u")
    d.insert(blk, on="plant.u", input="u_nom", output="u")
    d.connect("plant.v", "nominal.v")
    for s in ("p", "v", "z"):
        d.connect(f"plant.{s}", f"cbf.{s}")
    res = Simulator(d, 0.02, record=["plant.p", "plant.v", "plant.z", "cbf.u", "cbf.status"]).run(1.0)
    # the command at each instant is the filter applied to the state and nominal of that same instant
    ref = acc.case1_filter(compiled=False)
    for k in range(0, 51, 5):
        x = [res["plant.p"][k], res["plant.v"][k], res["plant.z"][k]]
        r = ref.solve(x, [acc.rolling_resistance(x[1])])
        assert res["cbf.u"][k] == pytest.approx(r.u[0], rel=1e-9)
        assert res["cbf.status"][k] == r.status
    assert res["cbf.status"][0] == Status.INFEASIBLE
    c = blk.counts
    assert c["infeasible"] >= 1 and c["policy_slack"] == c["infeasible"]
    assert sum(c[k] for k in ("inactive", "active", "infeasible", "solver_failure")) == 50


def test_block_python_engine_matches_c_engine():
    outs = []
    for compiled in (True, False):
        blk = SafetyFilterBlock("f", planar_model(), planar_barriers(), weight=H_PLANAR, compiled=compiled)
        set_all = blk.input_setter(tuple(range(len(blk.inputs))))
        get_all = blk.output_getter(tuple(range(len(blk.outputs))))
        get_u = blk.output_getter((0, 1))
        get_h = blk.output_getter((blk.output_index("wall.h"), blk.output_index("obst.psi1")))
        rng = np.random.default_rng(2)
        seq = []
        for _ in range(50):
            set_all(list(rng.uniform(-3, 3, 4)) + list(rng.uniform(-3, 3, 2)))
            y = list(get_all(0.0))
            assert list(get_u(0.0)) == y[:2]
            assert list(get_h(0.0)) == [y[blk.output_index("wall.h")], y[blk.output_index("obst.psi1")]]
            y[blk.output_index("solve_time")] = 0.0
            seq.append(y)
            blk.do_step(0.0, 0.01)
        outs.append(np.array(seq))
        assert sum(blk.counts[k] for k in ("inactive", "active", "infeasible", "solver_failure")) == 50
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-9, atol=1e-9)


def test_block_argument_checks():
    with pytest.raises(ConfigurationError, match="design_model and barriers"):
        SafetyFilterBlock("x")
    with pytest.raises(ConfigurationError, match="do not pass"):
        SafetyFilterBlock("x", acc.acc_model(), filter=acc.case2_filter())


def test_clf_given_as_barrier_and_penalty():
    m = acc.acc_model()
    cbf, clf = acc.case1_barriers()
    f = SafetyFilter(m, [cbf, clf], weight=2.0 / acc.M**2, compiled=False)
    g = acc.case1_filter(compiled=False)
    x, un = [0.0, 18.0, 60.0], [acc.rolling_resistance(18.0)]
    assert f.solve(x, un).u[0] == pytest.approx(g.solve(x, un).u[0])
    with pytest.raises(ConfigurationError, match="given as a CLF"):
        SafetyFilter(m, [cbf], clf=[ZeroingCBF(lambda mm: mm["z"], 1.0, name="zz")])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigurationError, match="positive"):
            CLF(lambda mm: mm["v"] ** 2, 1.0, penalty=0.0)
    with pytest.raises(ConfigurationError, match="positive definite"):
        SafetyFilter(m, [cbf], weight=-1.0)
    assert Linear(2.0).gamma == 2.0
