"""The one-exp hyperbolic forms of the generated predictions: error bounds against libm, derivatives, and the
UAM PB-CBF's outputs against the same filter written with libm's tanh / cosh."""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from testbed.predictive import PBCBF, hyperbolic
from testbed.predictive.uam import CruiseController, EscapeParameters, Terrain, uam_design, uam_pbcbf

U = 2.0 ** -53  # unit roundoff of IEEE double

_z = ca.SX.sym("z")
_th, _s2 = hyperbolic.tanh_sech2(_z)
_se = hyperbolic.sech(_z)
_FUN = ca.Function("hyp", [_z], [_th, _s2, _se, ca.jacobian(_th, _z), ca.jacobian(_s2, _z), ca.jacobian(_se, _z),
                                 hyperbolic.tanh(_z)])


def _eval(z: np.ndarray):
    out = _FUN(ca.DM(z).T)
    return [np.array(o, float).ravel() for o in out]


@functools.cache
def _on_grid():
    return _eval(_grid())


@functools.cache
def _grid() -> np.ndarray:
    special = [0.0, -0.0, 5e-324, 1e-300, 1e-16, 1e-8, 1e-3, 0.5 * math.log(3.0), 1.0, 18.7, 19.1, 22.0, 354.0,
               355.0, 709.0, 710.0, 745.0, 746.0]
    dense = np.linspace(-800.0, 800.0, 160001)
    fine = np.linspace(-3.0, 3.0, 60001)
    return np.concatenate([dense, fine, special, -np.array(special)])


def test_tanh_within_five_roundoffs_of_libm_everywhere():
    z = _grid()
    th, *_ , th_alone = _on_grid()
    # exp within 1.02 u, then 1 - e, 1 + e and the division: <= 3.6 u absolutely; libm's tanh within 1 u
    assert np.max(np.abs(th - np.tanh(z))) <= 5 * U
    assert np.array_equal(th, th_alone)
    assert np.all(np.abs(th) <= 1.0)
    assert np.all(th * z >= 0.0) and np.all(th[np.abs(z) >= 1e-15] != 0.0)  # never the wrong sign
    assert _eval(np.array([np.inf, -np.inf]))[0].tolist() == [1.0, -1.0]


def test_sech_and_sech2_within_a_few_roundoffs_relatively():
    z = _grid()
    _, s2, se, *_ = _on_grid()
    with np.errstate(over="ignore"):
        ref1 = 1.0 / np.cosh(z)
    ref2 = ref1 * ref1
    normal1 = ref1 > 1e-290
    normal2 = ref2 > 1e-290
    assert np.max(np.abs(se - ref1)[normal1] / ref1[normal1]) <= 8 * U
    assert np.max(np.abs(s2 - ref2)[normal2] / ref2[normal2]) <= 10 * U
    # past the normal range both are (sub)normal dust or zero
    assert np.max(np.abs(se - ref1)[~normal1]) <= 1e-290 and np.max(np.abs(s2 - ref2)[~normal2]) <= 1e-290
    assert se[z == 0.0].tolist() == [1.0] * int(np.sum(z == 0.0))


def test_derivatives_are_those_of_the_functions_zero_included():
    z = _grid()
    th, s2, se, dth, ds2, dse, _ = _on_grid()
    t = np.tanh(z)
    with np.errstate(over="ignore"):
        c = 1.0 / np.cosh(z)
    assert np.max(np.abs(dth - c * c)) <= 12 * U
    assert np.max(np.abs(dse + c * t)) <= 12 * U
    assert np.max(np.abs(ds2 + 2.0 * c * c * t)) <= 24 * U
    at0 = _eval(np.array([0.0]))
    assert (at0[3][0], at0[4][0], at0[5][0]) == (1.0, 0.0, 0.0)  # not the zero slope of sign(z)
    assert all(np.all(np.isfinite(v)) for v in (dth, ds2, dse))  # nothing overflows
    assert all(math.isnan(v[0]) for v in _eval(np.array([np.nan])))


def _libm_pbcbf(terrain: Terrain, P: EscapeParameters, **kw) -> PBCBF:
    """The UAM PB-CBF with the terrain and the escape law written with casadi's tanh / cosh (libm in C)."""
    x, f0, G, (c, ell, ubar), model = uam_design()
    x1 = x[0]
    T = terrain
    yh = T.a_h * (1.0 / ca.cosh((x1 - T.b_h - T.d_h) / T.c_h) + 1.0 / ca.cosh((x1 + T.b_h - T.d_h) / T.c_h))
    yb = T.a_b * (ca.tanh((x1 + T.b_b - T.d_b) / T.c_b) - ca.tanh((x1 - T.b_b - T.d_b) / T.c_b))
    h = x[1] - (yh + yb)
    a = 2.0 * ubar
    x3, x5, x6 = x[2], x[4], x[5]
    fhat = f0 + ca.mtimes(G, ca.vertcat(a, 0.0))
    x5d = -P.theta0 * ca.tanh(x3 / P.v0)
    sech2 = 1.0 / ca.cosh(x3 / P.v0) ** 2
    x6d = -(P.theta0 / P.v0) * sech2 * fhat[2] - P.omega0 * ca.tanh((x5 - x5d) / P.theta1)
    dx6d = ca.mtimes(ca.jacobian(x6d, x), fhat)
    u2 = ell * (dx6d - P.k_s * ca.fmin(ca.fmax((x6 - x6d) / P.phi, -1.0), 1.0))
    u0 = ca.vertcat(ca.fmin(ca.fmax(a, 0.0), 2.0 * ubar), ca.fmin(ca.fmax(u2, -ubar), ubar))
    eps = (x3 / P.v_n) ** 2 + (x5 / P.theta_n) ** 2 + (x6 / P.omega_n) ** 2
    event = ca.fmax(eps - P.eps0, -x[3])
    return PBCBF(x, f0, G, h, u0, event, u_min=[0.0, -ubar], u_max=[2.0 * ubar, ubar], alpha=P.alpha_c,
                 state_names=model.state_names, input_names=model.input_names, compiled=False, **kw)


def test_uam_pbcbf_outputs_equal_the_libm_forms():
    """The filter's outputs with the one-exp forms equal those of the same filter on libm's functions (the
    prediction amplifies the roundoff differences to about 1e-13 relatively; 1e-9 is the sweep tolerance)."""
    kw = dict(dt=0.05, horizon=6.0, subsamples=5, weight=(1.0, 1.0))
    new = uam_pbcbf(compiled=False, terrain_parameters=False, **kw)
    old = _libm_pbcbf(Terrain(), EscapeParameters(), **kw)
    cc = CruiseController()
    rng = np.random.default_rng(16)
    idx = [i for i, n in enumerate(new.output_names) if n != "solve_time"]
    states = [np.array([rng.uniform(0, 300), rng.uniform(2, 25), rng.uniform(-5, 35), rng.uniform(-3, 6),
                        rng.uniform(-0.3, 0.5), rng.uniform(-0.3, 0.3)]) for _ in range(8)]
    states.append(np.array([240.0, 12.0, 0.0, 0.0, 0.0, 0.0]))  # vx = 0: tanh' and sech^2 at z = 0
    for x in states:
        inp = list(x) + list(cc(x))
        a, b = np.array(new.python_step(inp))[idx], np.array(old.python_step(inp))[idx]
        assert np.max(np.abs(a - b) / (1.0 + np.abs(b))) < 1e-9, x


def test_numpy_terrain_keeps_libm_and_the_casadi_terrain_is_within_roundoff():
    """The numpy terrain (the clearance block, reports) keeps libm's functions."""
    T = Terrain()
    xs = np.linspace(0.0, 400.0, 41)
    ref = T.a_h * (1 / np.cosh((xs - T.b_h - T.d_h) / T.c_h) + 1 / np.cosh((xs + T.b_h - T.d_h) / T.c_h)) \
        + T.a_b * (np.tanh((xs + T.b_b - T.d_b) / T.c_b) - np.tanh((xs - T.b_b - T.d_b) / T.c_b))
    assert np.array_equal(T(xs), ref)
    sym = ca.SX.sym("x1")
    fn = ca.Function("yT", [sym], [T.expr(sym)])
    assert np.max(np.abs(np.array(fn(ca.DM(xs).T)).ravel() - ref)) <= 64 * U * (T.a_h + T.a_b)
