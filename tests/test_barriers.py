"""Barrier definitions: relative degree, exact Lie derivatives, HOCBF chains, class-K, composition."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from testbed.barriers import (
    CLF,
    DesignModel,
    EnergyCBF,
    EnergyReciprocalCBF,
    ExponentialCBF,
    ExtendedClassK,
    FeasibilityCBF,
    Linear,
    Power,
    ReciprocalCBF,
    ZeroingCBF,
    lie_f,
    lie_g,
    relative_degree,
    smooth_min,
)
from testbed.core.errors import ConfigurationError
from testbed.filters.cases import acc

# missile-style pitch model (Autenrieb slides, case study 1) at one flight condition:
#   alpha' = (QS/mV) (CZa alpha + CZd delta) + q
#   q'     = (QSd/Iyy) (CMa alpha + CMq d/(2V) q + CMd delta)
QS_MV, QSD_I, D_2V = 2.1, 180.0, 0.15 / (2 * 238.0)
CZA, CMA, CMQ, CMD = -25.0, -12.0, -800.0, -30.0
ALPHA_MAX = 0.3


def missile_model(czd: float = 0.0) -> DesignModel:
    al, q, de = ca.SX.sym("alpha"), ca.SX.sym("q"), ca.SX.sym("delta")
    xdot = ca.vertcat(QS_MV * (CZA * al + czd * de) + q, QSD_I * (CMA * al + CMQ * D_2V * q + CMD * de))
    return DesignModel.from_dynamics(ca.vertcat(al, q), de, xdot, u_min=-0.4, u_max=0.4,
                                     sample_box=([-0.5, -3.0], [0.5, 3.0]), name="missile")


def test_relative_degree_missile_alpha_limit():
    m = missile_model()
    h = ALPHA_MAX - m["alpha"]
    assert relative_degree(m, h) == 2
    # with elevator lift the input reaches alpha' directly
    m1 = missile_model(czd=-5.0)
    assert relative_degree(m1, ALPHA_MAX - m1["alpha"]) == 1
    with pytest.raises(ConfigurationError, match="neither states"):
        relative_degree(m1, ALPHA_MAX - m["alpha"])  # a symbol of another model


def test_relative_degree_acc():
    m = acc.acc_model()
    assert relative_degree(m, m["z"] - 1.8 * m["v"]) == 1
    assert relative_degree(m, 100.0 - m["p"]) == 2  # position limit: u reaches p'' only
    with pytest.raises(ConfigurationError, match="never reach"):
        relative_degree(m, m["v0"] + 1.0)


def test_hocbf_missile_against_hand_derivation():
    m = missile_model()
    g1, g2 = 2.0, 5.0
    built = ZeroingCBF(lambda mm: ALPHA_MAX - mm["alpha"], [g1, g2], name="alpha_max").build(m)
    assert built.kind == "hocbf" and built.relative_degree == 2
    assert built.log_names == ("h", "psi1")
    rng = np.random.default_rng(0)
    for _ in range(20):
        al, q, de = rng.uniform(-0.5, 0.5), rng.uniform(-3, 3), rng.uniform(-0.4, 0.4)
        ad = QS_MV * CZA * al + q  # alpha'
        qd = QSD_I * (CMA * al + CMQ * D_2V * q + CMD * de)  # q'
        add = QS_MV * CZA * ad + qd  # alpha''
        A, b, logs = built.evaluate([al, q])
        # psi1 = -alpha' + g1 (alpha_max - alpha)  (slides, "can be used in QP")
        assert logs[1] == pytest.approx(-ad + g1 * (ALPHA_MAX - al), rel=1e-12, abs=1e-12)
        # psi2 = -alpha'' - (g1 + g2) alpha' + g1 g2 (alpha_max - alpha) = A u - b
        psi2 = -add - (g1 + g2) * ad + g1 * g2 * (ALPHA_MAX - al)
        assert A[0, 0] * de - b[0] == pytest.approx(psi2, rel=1e-10, abs=1e-9)
        assert A[0, 0] == pytest.approx(-QSD_I * CMD)  # L_g L_f h = -(QSd/Iyy) CMd


def test_lie_derivatives_exact():
    m = acc.acc_model()
    h = m["z"] - 1.8 * m["v"] - (m["v0"] - m["v"]) ** 2 / (2 * 0.3 * 9.81)
    f = ca.Function("f", [m.x, m.p], [lie_f(m, h), lie_g(m, h)])
    for v in (5.0, 14.0, 25.0):
        lf, lg = (float(e) for e in f([0.0, v, 60.0], [14.0]))
        fr = acc.rolling_resistance(v)
        dh_dv = -1.8 + (14.0 - v) / (0.3 * 9.81)
        assert lf == pytest.approx(dh_dv * (-fr / acc.M) + (14.0 - v), rel=1e-12)
        assert lg == pytest.approx(dh_dv / acc.M, rel=1e-12)


def triple_integrator() -> DesignModel:
    x = ca.SX.sym("x", 3)
    return DesignModel(x, ca.vertcat(x[1], x[2], 0), ca.vertcat(0, 0, 1), state_names=["p", "v", "a"],
                       name="triple")


def test_hocbf_degree3_equals_exponential_cbf_with_poles():
    m = triple_integrator()
    poles = [1.0, 2.0, 3.0]
    hocbf = ZeroingCBF(lambda mm: 5.0 - mm["p"], [Linear(p) for p in poles], name="h").build(m)
    ecbf = ExponentialCBF(lambda mm: 5.0 - mm["p"], poles=poles, name="e").build(m)
    assert hocbf.relative_degree == ecbf.relative_degree == 3
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = rng.uniform(-3, 3, 3)
        A1, b1, _ = hocbf.evaluate(x)
        A2, b2, _ = ecbf.evaluate(x)
        np.testing.assert_allclose(A1, A2, rtol=1e-12)
        np.testing.assert_allclose(b1, b2, rtol=1e-12)
        # by hand: psi3 = -(u + 6 a + 11 v) + 6 (5 - p)  (coefficients of (s+1)(s+2)(s+3))
        assert A1[0, 0] == -1.0
        assert -b1[0] == pytest.approx(-(6 * x[2] + 11 * x[1]) + 6 * (5 - x[0]))


def test_forced_relative_degree_is_checked():
    m = missile_model()
    with pytest.raises(ConfigurationError, match="relative degree is 2|identically zero"):
        ZeroingCBF(lambda mm: ALPHA_MAX - mm["alpha"], 1.0, relative_degree=1).build(m)
    b = ZeroingCBF(lambda mm: ALPHA_MAX - mm["alpha"], 1.0, relative_degree=2).build(m)
    assert b.relative_degree == 2


def test_class_k_functions():
    p3 = Power(2.0, 3)
    assert p3.smoothness == math.inf
    assert p3(-2.0) == pytest.approx(-16.0)
    ph = Power(1.0, 0.5)
    assert ph(-4.0) == pytest.approx(-2.0) and ph(4.0) == pytest.approx(2.0)  # odd extension
    assert ph.smoothness == 0
    s = ca.SX.sym("s")
    fn = ca.Function("a", [s], [ph(s)])
    assert float(fn(-9.0)) == pytest.approx(-3.0)
    with pytest.raises(ConfigurationError, match="needs 1"):
        ZeroingCBF(lambda mm: ALPHA_MAX - mm["alpha"], [Power(1.0, 0.5), Linear(1.0)]).build(missile_model())
    # p = 1.5 has one continuous derivative: fine as alpha_1 of a relative-degree-2 HOCBF
    ZeroingCBF(lambda mm: ALPHA_MAX - mm["alpha"], [Power(1.0, 1.5), Linear(1.0)]).build(missile_model())
    atan = ExtendedClassK(lambda x: 2 * ca.atan(x), name="atan")
    assert float(atan(1.0)) == pytest.approx(math.pi / 2)
    with pytest.raises(ConfigurationError, match="not strictly increasing"):
        ExtendedClassK(lambda x: x * x * x - x, name="bad")
    with pytest.raises(ConfigurationError, match="alpha\\(0\\)"):
        ExtendedClassK(lambda x: x + 1, name="offset")
    with pytest.raises(ConfigurationError):
        Linear(-1.0)


def test_reciprocal_cbf_rows():
    m = acc.acc_model()
    g = 2.0
    for form in ("inverse", "log"):
        built = ReciprocalCBF(lambda mm: mm["z"] - 1.8 * mm["v"], g, form=form).build(m)
        for v, z in ((15.0, 60.0), (20.0, 40.0)):
            A, b, logs = built.evaluate([0.0, v, z], [14.0])
            h = z - 1.8 * v
            lfh = (14.0 - v) + 1.8 * acc.rolling_resistance(v) / acc.M
            lgh = -1.8 / acc.M
            if form == "inverse":
                B, dB = 1 / h, -1 / h**2
            else:
                B, dB = -math.log(h / (1 + h)), -1 / (h * (1 + h))
            assert logs[1] == pytest.approx(B)
            # row: -L_g B u >= L_f B - g / B
            assert A[0, 0] == pytest.approx(-dB * lgh, rel=1e-10)
            assert b[0] == pytest.approx(dB * lfh - g / B, rel=1e-10)
    with pytest.raises(ConfigurationError, match="relative degree 1"):
        ReciprocalCBF(lambda mm: 100.0 - mm["p"]).build(m)


def test_clf_row():
    m = acc.acc_model()
    built = CLF(lambda mm: (mm["v"] - 24.0) ** 2, 5.0, penalty=0.02).build(m)
    assert built.slack and built.penalty == 0.02
    A, b, logs = built.evaluate([0.0, 20.0, 80.0], [14.0])
    fr = acc.rolling_resistance(20.0)
    assert A[0, 0] == pytest.approx(-2 * (20 - 24) / acc.M)
    assert b[0] == pytest.approx(2 * (20 - 24) * (-fr / acc.M) + 5 * 16)


def point_mass(mass=2.0) -> DesignModel:
    q, qd = ca.SX.sym("q"), ca.SX.sym("qd")
    return DesignModel(ca.vertcat(q, qd), ca.vertcat(qd, 0), ca.vertcat(0, 1 / mass), input_names=["F"],
                       sample_box=([-1.0, -3.0], [1.0, 3.0]), name="mass")


def test_energy_cbf_rows():
    m = point_mass()
    beta = 3.0
    built = EnergyCBF(lambda mm: 1.0 - mm["q"], lambda mm: 0.5 * 2.0 * mm["qd"] ** 2, ["qd"], beta=beta,
                      alpha=2.0).build(m)
    assert built.relative_degree == 1 and built.velocity is not None
    A, b, logs = built.evaluate([0.2, 1.5])
    # h = beta (1 - q) - m qd^2 / 2: L_g h = -qd, L_f h = -beta qd
    assert A[0, 0] == pytest.approx(-1.5)
    h = beta * 0.8 - 1.5**2
    assert b[0] == pytest.approx(beta * 1.5 - 2.0 * h)
    assert logs[0] == pytest.approx(h)
    rb = EnergyReciprocalCBF(lambda mm: 1.0 - mm["q"], lambda mm: mm["qd"] ** 2, ["qd"], alpha=1.0).build(m)
    assert rb.log_names == ("phi", "B")


@settings(max_examples=40, deadline=None, database=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.5, 50.0))
def test_smooth_min_bounds(h1, h2, kappa):
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    e = smooth_min([a, b], kappa)
    f = ca.Function("f", [a, b], [e, ca.gradient(e, ca.vertcat(a, b))])
    val, grad = f(h1, h2)
    val = float(val)
    grad = np.array(grad).ravel()
    assert val <= min(h1, h2) + 1e-12
    assert val >= min(h1, h2) - math.log(2) / kappa - 1e-12
    w = np.exp(-kappa * (np.array([h1, h2]) - min(h1, h2)))
    np.testing.assert_allclose(grad, w / w.sum(), rtol=1e-9, atol=1e-12)


def test_smooth_min_composition_in_a_barrier():
    m = triple_integrator()
    built = ZeroingCBF([lambda mm: 5.0 - mm["p"], lambda mm: mm["p"] + 5.0], [1.0, 2.0, 3.0], kappa=10.0,
                       name="box").build(m)
    assert built.relative_degree == 3
    A, b, logs = built.evaluate([0.0, 1.0, 0.0])
    assert logs[0] == pytest.approx(5.0 - math.log(2.0) / 10.0, rel=1e-9)
    with pytest.raises(ConfigurationError, match="kappa"):
        ZeroingCBF([lambda mm: 5.0 - mm["p"], lambda mm: mm["p"]]).build(m)


def test_feasibility_function_acc():
    """Survey eq. (10) for h = z - 1.8 v, corner u_min: b_F = L_f h + alpha(h) + L_g h u_min."""
    m = acc.acc_model(with_position=False)
    base = ZeroingCBF(lambda mm: mm["z"] - 1.8 * mm["v"], 0.5, name="h")
    fc = FeasibilityCBF(base, "min", 0.5)
    bf = ca.Function("bf", [m.x, m.p], [fc.feasibility_function(m)])
    umin = -0.3 * acc.M * acc.G
    for v, z in ((18.0, 70.0), (25.0, 40.0)):
        lf = (14.0 - v) + 1.8 * acc.rolling_resistance(v) / acc.M
        expected = lf + 0.5 * (z - 1.8 * v) + (-1.8 / acc.M) * umin
        assert float(bf([v, z], [14.0])) == pytest.approx(expected, rel=1e-12)
    built = fc.build(m)
    assert built.kind == "feasibility" and built.relative_degree == 1 and built.info["sign_changes"] == []
    with pytest.raises(ConfigurationError, match="finite"):
        FeasibilityCBF(base, "min").build(acc.acc_model(with_position=False, bounds=False))


def test_design_model_checks():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    with pytest.raises(ConfigurationError, match="not control-affine"):
        DesignModel.from_dynamics(x, u, -x + u**2)
    with pytest.raises(ConfigurationError, match="neither states"):
        DesignModel(x, -x + ca.SX.sym("k"), 1.0)
    with pytest.raises(ConfigurationError, match="u_min"):
        DesignModel(x, -x, 1.0, u_min=1.0, u_max=0.0)
    m = DesignModel.from_dynamics(x, u, -x + 2 * u)
    assert m.n == 1 and m.m == 1 and m.input_names == ("u",)
    assert float(ca.Function("g", [m.x], [m.g])(0.0)) == 2.0
    with pytest.raises(ConfigurationError, match="no state or parameter"):
        m["nope"]
