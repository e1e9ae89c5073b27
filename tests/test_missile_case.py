"""Missile case study 1 (seed): design model, HOCBF rows, dynamic-inversion controller, closed loop on the FMU."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from testbed.barriers import relative_degree
from testbed.core import ConfigurationError
from testbed.filters.cases import missile as ms
from testbed.models import MissileModel

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def plant_sp():
    return MissileModel(actuator=False)


def _states(n=20, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.2, -1.0, -0.3], [0.2, 1.0, 0.3], (n, 3))  # alpha, q, delta


@pytest.mark.parametrize("fin_lift, r", [("measured", 2), ("neglect", 2), ("full", 1)])
def test_relative_degree_of_alpha_limit(fin_lift, r):
    m = ms.missile_design_model(fin_lift=fin_lift)
    assert relative_degree(m, 0.17 - m["alpha"]) == r


def test_measured_fin_lift_reproduces_the_plant_and_neglect_does_not(plant_sp):
    meas = ms.missile_design_model(fin_lift="measured")
    negl = ms.missile_design_model(fin_lift="neglect")
    u = ca.SX.sym("u")
    f_meas = ca.Function("f", [meas.x, meas.p, u], [meas.f + meas.g * u])
    f_negl = ca.Function("f", [negl.x, negl.p, u], [negl.f + negl.g * u])
    p = plant_sp.default_parameters()
    coeff = [float(c) for c in plant_sp.aero_fun(p)]
    za = coeff[5] * p[5] / (p[3] * p[0])
    for a, q, d in _states():
        truth = plant_sp.xdot([a, q], [d], p)
        got = np.array(f_meas([a, q], [p[0], p[1], d], d)).ravel()  # delta_m = delta: exact
        np.testing.assert_allclose(got, truth, rtol=1e-12, atol=1e-12)
        got_n = np.array(f_negl([a, q], [p[0], p[1]], d)).ravel()
        assert got_n[1] == pytest.approx(truth[1], rel=1e-12, abs=1e-12)
        assert got_n[0] - truth[0] == pytest.approx(-za * coeff[1] * d, rel=1e-9, abs=1e-15)


def test_hocbf_rows_are_the_seed_psi_chain(plant_sp):
    """psi_1 = -alpha' + g1 h, psi_2 = -alpha'' - (g1 + g2) alpha' + g1 g2 h with the model's derivatives."""
    g1, g2, amax = 3.0, 5.0, 10.0
    f = ms.alpha_filter(g1, g2, alpha_max_deg=amax, fin_lift="measured", compiled=False)
    model = f.model
    u = ca.SX.sym("u")
    xdot = ca.Function("xd", [model.x, model.p, u], [model.f + model.g * u])
    J = ca.Function("J", [model.x, model.p, u], [ca.jacobian(model.f + model.g * u, model.x)])
    for a, q, d in _states(seed=1):
        p = [238.0, 0.0, d]
        dn = -0.05
        out = f.decode(f.python_step([a, q, *p, dn]))
        xd = np.array(xdot([a, q], p, out.u[0])).ravel()
        h = amax * DEG - a
        psi1 = -xd[0] + g1 * h
        assert out.logs["alpha_max.h"] == pytest.approx(h, abs=1e-15)
        assert out.logs["alpha_max.psi1"] == pytest.approx(psi1, rel=1e-12, abs=1e-12)
        # alpha'' = d(alpha')/dx . x' (alpha' depends on the state only: no direct lift from the command)
        a_dd = float((np.array(J([a, q], p, out.u[0])) @ xd)[0])
        psi2 = -a_dd - (g1 + g2) * xd[0] + g1 * g2 * h
        assert out.margins["alpha_max"] == pytest.approx(psi2, rel=1e-9, abs=1e-9)
        assert psi2 >= -1e-9 or out.status.name != "ACTIVE"


def test_controller_inverts_the_pitch_dynamics(plant_sp):
    ctrl = ms.AttitudeController("c", K_alpha=4.0, K_q=25.0)
    c = ctrl.coefficients
    p = plant_sp.default_parameters()
    for a, q, d in _states(seed=2):
        ar_deg = 12.0
        dstar = ctrl.outputs_at(0.0, [ar_deg, a, q, d])[0]
        qc = 4.0 * (ar_deg * DEG - a) - c["z_a"] * (c["CZ_alpha"] * a + c["CZ_delta"] * d)
        qdot = plant_sp.xdot([a, q], [dstar], p)[1]
        assert qdot == pytest.approx(25.0 * (qc - q), rel=1e-10, abs=1e-10)


def test_controller_rejects_bad_gains():
    with pytest.raises(ConfigurationError, match="K_q"):
        ms.AttitudeController("c", K_q=0.0)
    with pytest.raises(ConfigurationError, match="fin_lift"):
        ms.missile_design_model(fin_lift="ignore")


@pytest.fixture(scope="module")
def missile_fmu():
    from testbed.campaign.fmu_cache import builtin_fmu

    return builtin_fmu("missile", 2, "cs")


def test_unfiltered_manoeuvre_exceeds_the_limit(missile_fmu):
    r = ms.run_case(1.0, 1.0, fmu_path=missile_fmu, filtered=False, times=(0.5, 3.0), t_end=3.0)
    assert r["alpha"].max() > 13.0 * DEG  # the 15 deg command, fin saturated at 20 deg
    assert np.abs(r["delta_cmd"]).max() <= 20.0 * DEG + 1e-12


@pytest.mark.parametrize("gammas", ms.GAMMA_PAIRS)
def test_each_gamma_pair_keeps_alpha_below_the_limit(missile_fmu, gammas):
    r = ms.run_case(*gammas, fmu_path=missile_fmu, times=(0.5, 3.0), t_end=3.0)
    assert r["engine"] == "c"
    assert r["alpha"].max() <= 10.0 * DEG + 3.5e-4
    assert np.abs(r["delta_cmd"]).max() <= 20.0 * DEG + 1e-12
    assert r["counts"]["infeasible"] == 0 and r["counts"]["solver_failure"] == 0
    assert r["alpha"].max() > 0.5 * DEG  # the filter lets the missile pitch up


def test_faster_gains_get_closer_to_the_limit(missile_fmu):
    peaks = {g: ms.run_case(*g, fmu_path=missile_fmu, times=(0.5, 3.0), t_end=3.0)["alpha"].max()
             for g in ((1.0, 0.5), (3.0, 5.0))}
    assert peaks[(3.0, 5.0)] > 9.0 * DEG > 3.0 * DEG > peaks[(1.0, 0.5)]


def test_neglected_fin_lift_lets_alpha_overshoot_unnoticed(missile_fmu):
    """The seed's design assumption with the real fin lift: the filter is satisfied, the plant is not."""
    r = ms.run_case(3.0, 5.0, fmu_path=missile_fmu, fin_lift="neglect", times=(0.5, 4.0), t_end=4.0)
    assert r["alpha"].max() > 12.0 * DEG
    assert r["counts"]["infeasible"] == 0


def test_python_and_c_engines_give_the_same_closed_loop(missile_fmu):
    kw = dict(fmu_path=missile_fmu, times=(0.2, 1.0), t_end=1.0)
    c = ms.run_case(2.0, 1.0, compiled="auto", **kw)
    py = ms.run_case(2.0, 1.0, compiled=False, **kw)
    assert py["engine"] == "python"
    np.testing.assert_allclose(c["delta_cmd"], py["delta_cmd"], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(c["status"], py["status"])
