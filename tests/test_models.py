"""Plant models in casadi: equations against independent numpy transcriptions of the seeds."""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from testbed.core.errors import ConfigurationError
from testbed.models import (
    MODELS,
    MissileModel,
    PointMassModel,
    UAMModel,
    get_model,
    n_substeps,
    piecewise_linear,
)
from testbed.models.missile import DATA_FILE

RNG = np.random.default_rng(1234)


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def test_piecewise_linear_matches_np_interp_and_holds_outside():
    xs, ys = [0.2, 0.3, 0.5, 0.7], [1.0, -2.0, 4.0, 4.5]
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [piecewise_linear(x, xs, ys)])
    q = np.concatenate([np.linspace(-1.0, 2.0, 301), xs])
    got = np.array([float(f(v)) for v in q])
    np.testing.assert_allclose(got, np.interp(q, xs, ys), rtol=0, atol=1e-14)
    assert float(f(-5.0)) == ys[0] and float(f(5.0)) == ys[-1]
    with pytest.raises(ConfigurationError, match="increase"):
        piecewise_linear(x, [0.0, 0.0], [1.0, 2.0])


def test_n_substeps_rule():
    assert n_substeps(0.01, 1e-3) == 10  # 0.01/0.001 = 10.000000000000002 must not give 11
    assert n_substeps(0.0105, 1e-3) == 11
    assert n_substeps(1e-4, 1e-3) == 1
    assert n_substeps(0.01, 0.003) == 4


# ---------------------------------------------------------------------------
# missile
# ---------------------------------------------------------------------------
def _missile_numpy(x, u, p, tables):
    """Case study 1 dynamics of the seed, transcribed independently with numpy."""
    alpha, q, delta, ddelta = x
    V, alt, Lam, m, Iyy, S, d, wa, za, g = p
    a = np.interp(alt, tables["alt"], tables["a"])
    mach = V / a
    rho = 1.225 * (1 - 0.0065 * alt / 288.15) ** 4.2559
    Q = 0.5 * rho * V**2
    c = {k: np.interp(mach, tables["mach"], tables[k]) for k in ("CZa", "CZd", "CMa", "CMq", "CMd")}
    cz = c["CZa"] * alpha + c["CZd"] * Lam * delta
    alpha_dot = Q * S / (m * V) * cz + q
    q_dot = Q * S * d / Iyy * (c["CMa"] * alpha + c["CMq"] * d / (2 * V) * q + c["CMd"] * Lam * delta)
    dd_dot = wa**2 * (u[0] - delta) - 2 * za * wa * ddelta
    nz = Q * S / (m * g) * cz
    return np.array([alpha_dot, q_dot, ddelta, dd_dot]), np.array([alpha, q, delta, nz, mach])


@pytest.fixture(scope="module")
def raw_tables():
    d = json.loads(DATA_FILE.read_text())
    al = np.deg2rad(d["breakpoints"]["total_alpha_deg"])
    cz0 = np.array(d["tables_2d_mach_by_alpha"]["CZ_0"])
    cm0 = np.array(d["tables_2d_mach_by_alpha"]["CM_0"])
    t1 = d["tables_1d_by_mach"]
    return {
        "mach": np.array(d["breakpoints"]["mach"]),
        # least-squares slope through the origin, one Mach row at a time
        "CZa": np.array([np.linalg.lstsq(al[:, None], row, rcond=None)[0][0] for row in cz0]),
        "CMa": np.array([np.linalg.lstsq(al[:, None], row, rcond=None)[0][0] for row in cm0]),
        "CZd": np.array(t1["CZ_DEL_P_per_rad"]),
        "CMd": np.array(t1["CM_DEL_P_per_rad"]),
        "CMq": np.array(t1["CM_Q_per_rad"]),
        "alt": np.array(d["speed_of_sound"]["altitude_m"]),
        "a": np.array(d["speed_of_sound"]["a_m_s"]),
    }


def test_missile_coefficient_tables(raw_tables):
    m = MissileModel()
    t = m.tables
    np.testing.assert_allclose(t["CZ_alpha"], raw_tables["CZa"], rtol=1e-12)
    np.testing.assert_allclose(t["CM_alpha"], raw_tables["CMa"], rtol=1e-12)
    np.testing.assert_array_equal(t["CZ_delta"], raw_tables["CZd"])
    # statically stable, tail control: C_M,alpha < 0, C_M,delta < 0, C_Z,alpha < 0
    assert np.all(t["CZ_alpha"] < 0) and np.all(t["CM_alpha"] < 0) and np.all(t["CM_delta"] < 0)
    # the fitted slope is close to the first-segment secant (0-4 deg), within 10 %
    secant = -2.84 / math.radians(4.0)  # CZ_0(M = 0.7, 4 deg)
    assert abs(t["CZ_alpha"][-1] / secant - 1) < 0.1
    # airframe from the data file's formulas
    assert m.parameter_vector()[m.parameter_names.index("Iyy")] == pytest.approx(30 * (1.618**2 / 12 + 0.075**2 / 4))
    assert m.parameter_vector()[m.parameter_names.index("omega_a")] == pytest.approx(50 * math.pi)


@pytest.mark.parametrize("alt,V", [(0.0, 238.0), (2500.0, 150.0), (0.0, 400.0)])
def test_missile_dynamics_match_seed_equations(raw_tables, alt, V):
    m = MissileModel()
    p = m.parameter_vector(V=V, altitude=alt, Lambda=0.7)
    for _ in range(5):
        x = RNG.uniform(-0.2, 0.2, 4)
        u = RNG.uniform(-0.1, 0.1, 1)
        fx, y = _missile_numpy(x, u, p, raw_tables)
        np.testing.assert_allclose(m.xdot(x, u, p), fx, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(m.output(x, u, p), y, rtol=1e-12, atol=1e-14)


def test_missile_structure_and_split():
    m = MissileModel()
    assert m.state_names == ("alpha", "q", "delta", "delta_dot")
    assert m.output_names == ("alpha", "q", "delta", "nz", "Mach")
    assert all(d == () for d in m.output_dependencies().values())
    sp = MissileModel(actuator=False)
    assert sp.name == "missile_sp" and sp.input_names == ("delta",)
    deps = sp.output_dependencies()
    assert deps[sp.output_names.index("nz")] == (0,)
    assert deps[sp.output_names.index("alpha")] == ()
    # g(x, p) carries delta_cmd into the actuator only
    g = np.asarray(m.g_fun(np.zeros(4), m.default_parameters()))
    np.testing.assert_allclose(g.ravel(), [0, 0, 0, (50 * math.pi) ** 2])


def test_missile_trim_sign():
    """A positive (trailing-edge down) tail deflection trims at negative alpha: nose down."""
    m = MissileModel()
    A, B, _, _ = m.linearize(np.zeros(4), [0.0])
    xs = -np.linalg.solve(A, B).ravel()
    assert xs[2] == pytest.approx(1.0)  # the actuator has unit static gain
    assert xs[0] < 0
    cz_a, cz_d, cm_a, _, cm_d, _, _ = (float(v) for v in m.aero_fun(m.default_parameters()))
    assert xs[0] == pytest.approx(-cm_d / cm_a, rel=0.05)  # moment balance dominates
    # short-period mode: lightly damped, ~25 rad/s; actuator ~157 rad/s
    ev = np.linalg.eigvals(A)
    assert np.all(ev.real < 0)
    assert min(abs(ev)) == pytest.approx(25.0, rel=0.1)


# ---------------------------------------------------------------------------
# UAM
# ---------------------------------------------------------------------------
def test_uam_constants_and_bounds():
    m = UAMModel()
    c, ell, ubar = (float(v) for v in m.constants_fun(m.default_parameters()))
    vmax = 170 / 3.6
    assert c == pytest.approx(9.81 / vmax**2 * math.sqrt(1.5**2 - 1), rel=1e-14)
    assert c == pytest.approx(4.9185e-3, rel=1e-4)
    assert ell == pytest.approx(2 * 23000 / (2915 * 11.67))
    assert ubar == pytest.approx(0.5 * 9.81 * 1.5)
    lo, hi = m.input_bounds()
    np.testing.assert_allclose(lo, [0.0, -ubar])
    np.testing.assert_allclose(hi, [2 * ubar, ubar])
    assert (m.inputs[0].lower, m.inputs[0].upper) == (0.0, pytest.approx(2 * ubar))
    # bounds follow the parameters
    lo2, hi2 = m.input_bounds(m.parameter_vector(T_max_over_W=2.0))
    assert hi2[0] == pytest.approx(2 * 0.5 * 9.81 * 2.0)
    # level flight at v_max with full thrust is an equilibrium of vx, vy (definition of c)
    theta = math.acos(1 / 1.5)
    xd = m.xdot([0, 0, vmax, 0, theta, 0], [2 * ubar, 0], None)
    np.testing.assert_allclose(xd[2:4], 0.0, atol=1e-12)


def test_uam_dynamics_match_eq20():
    m = UAMModel()
    p = m.default_parameters()
    g, mass, Iy, L, tw, vmax = p
    c = g / vmax**2 * np.sqrt(tw**2 - 1)
    ell = 2 * Iy / (mass * L)
    for _ in range(5):
        x = RNG.uniform(-20, 20, 6)
        u = RNG.uniform([0, -7], [14, 7])
        v = np.hypot(x[2], x[3])
        ref = [x[2], x[3], u[0] * np.sin(x[4]) - c * x[2] * v, u[0] * np.cos(x[4]) - c * x[3] * v - g,
               x[5], u[1] / ell]
        np.testing.assert_allclose(m.xdot(x, u), ref, rtol=1e-13, atol=1e-12)
    # hover at the input start values
    np.testing.assert_allclose(m.xdot(np.zeros(6), m.input_vector()), 0.0, atol=1e-15)


# ---------------------------------------------------------------------------
# point mass
# ---------------------------------------------------------------------------
def test_point_mass_matches_seed_form():
    m = PointMassModel()
    p = m.parameter_vector(m=2.0, k=3.0, b=0.5)
    mass, k, b = p
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    for _ in range(5):
        x = RNG.uniform(-2, 2, 4)
        u = RNG.uniform(-1, 1, 2)
        px, py, vx, vy = x
        r = (px * vx + py * vy) / (px**2 + py**2)
        F = np.array([[px, px * r], [py, py * r]])
        ref = A @ x + B @ (u / mass - F @ np.array([k / mass, b / mass]))
        np.testing.assert_allclose(m.xdot(x, u, p), ref, rtol=1e-13, atol=1e-14)
    # the origin is regular
    assert np.all(np.isfinite(m.xdot([0, 0, 1, 1], [0, 0], p)))


# ---------------------------------------------------------------------------
# all models
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", [*MODELS, "missile_sp"])
def test_control_affine_split(name):
    m = get_model(name)
    if name == "acc":  # the ACC plant saturates its force command: not affine in u (its design model is)
        assert not m.control_affine
        x, p = np.array([0.0, 20.0, 50.0]), m.default_parameters()
        rolling = 0.1 + 5.0 * 20.0 + 0.25 * 20.0**2
        assert m.xdot(x, [-1e6, 0.0], p)[1] == pytest.approx((-0.3 * 1650 * 9.81 - rolling) / 1650, rel=1e-12)
        assert m.xdot(x, [1e6, 0.0], p)[1] == pytest.approx((0.3 * 1650 * 9.81 - rolling) / 1650, rel=1e-12)
        return
    assert m.control_affine
    p = m.default_parameters()
    for _ in range(3):
        x = RNG.uniform(-1, 1, m.nx)
        u = RNG.uniform(-1, 1, m.nu)
        f0 = np.asarray(m.f0_fun(x, p)).ravel()
        g = np.asarray(m.g_fun(x, p))
        np.testing.assert_allclose(m.xdot(x, u, p), f0 + g @ u, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", [*MODELS, "missile_sp"])
def test_jacobians_finite_at_rest(name):
    """Design models for the filters: df/dx and df/du exist at zero velocity / the origin."""
    m = get_model(name)
    for x in (np.zeros(m.nx), m.initial_state()):
        A, B, C, D = m.linearize(x, m.input_vector())
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))


@pytest.mark.parametrize("name", list(MODELS))
def test_rk4_converges_to_adaptive_solution(name):
    m = get_model(name)
    rng = np.random.default_rng(1)  # its own draws: independent of how many models the other tests visit
    x0 = m.initial_state() + rng.uniform(-0.05, 0.05, m.nx)
    u = m.input_vector() + rng.uniform(0.0, 0.05, m.nu)
    p = m.default_parameters()
    T = 1.0
    sol = solve_ivp(lambda t, x: m.xdot(x, u, p), (0, T), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    x_rk4 = m.rk4_step(x0, u, p, T, max_step=m.default_max_step)
    scale = 1.0 + np.abs(sol.y[:, -1])
    assert np.max(np.abs(x_rk4 - sol.y[:, -1]) / scale) < 1e-8


@pytest.mark.parametrize("name", [*MODELS, "missile_sp"])
def test_parametric_split_is_equivalent(name):
    """The FMUs evaluate fe(x, u, p, pre(p)); it must equal f(x, u, p) (and he likewise)."""
    m = get_model(name)
    pre, fe, he = m.parametric_split()
    for _ in range(3):
        p = m.default_parameters() * (1 + 0.1 * RNG.uniform(-1, 1, m.npar))
        x = RNG.uniform(-1, 1, m.nx)
        u = RNG.uniform(-1, 1, m.nu)
        e = pre(p)
        np.testing.assert_allclose(np.asarray(fe(x, u, p, e)).ravel(), m.xdot(x, u, p), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(np.asarray(he(x, u, p, e)).ravel(), m.output(x, u, p), rtol=1e-13,
                                   atol=1e-13)


def test_missile_step_loop_is_free_of_parameter_work():
    m = MissileModel()
    pre, fe, _ = m.parametric_split()
    assert pre.size1_out(0) >= 5  # Mach, Q, coefficient lookups ... are hoisted
    sym = [ca.SX.sym(n, fe.size1_in(i)) for i, n in enumerate(fe.name_in())]
    expr = fe(*sym)
    assert not ca.depends_on(expr, sym[2])  # no parameter left in the per-stage function


@pytest.mark.parametrize("name", list(MODELS))
def test_symbolic_rk4_matches_numeric(name):
    m = get_model(name)
    x0 = m.initial_state() + 0.01
    u = m.input_vector()
    p = m.default_parameters()
    F = m.rk4_function(0.02, 4)
    np.testing.assert_allclose(np.asarray(F(x0, u, p)).ravel(), m.rk4_step(x0, u, p, 0.02, max_step=0.005),
                               rtol=1e-12, atol=1e-13)


def test_simulate_trace_shapes_and_time_varying_input():
    m = PointMassModel()
    tr = m.simulate(None, lambda t: [math.sin(t), 0.0], None, 0.05, 40)
    assert tr.t.shape == (41,) and tr.x.shape == (41, 4) and tr.y.shape == (41, 4) and tr.u.shape == (41, 2)
    np.testing.assert_allclose(tr.u[:, 0], np.sin(tr.t))
    np.testing.assert_array_equal(tr.y, tr.x)


def test_errors_name_the_thing():
    m = MissileModel()
    with pytest.raises(ConfigurationError, match="no parameter 'Vel'"):
        m.parameter_vector(Vel=3.0)
    with pytest.raises(ConfigurationError, match="expected \\(10,\\)"):
        m.xdot(np.zeros(4), [0.0], np.zeros(3))
    with pytest.raises(ConfigurationError, match="unknown model 'plane'"):
        get_model("plane")
