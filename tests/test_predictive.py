"""Predictive safety filters: sensitivities against finite differences, reductions, QP, engines, blocks."""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from testbed.core import Diagram, FunctionBlock, Simulator
from testbed.core.errors import ConfigurationError
from testbed.predictive import PBCBF, PCBF, Rollout, box_row_qp, escape_minimum, first_violation
from testbed.predictive.acc import acc_design, acc_pacbf, acc_racbf
from testbed.predictive.blocks import AdaptiveFilterBlock, PredictiveFilterBlock
from testbed.predictive.intersection import X0, pcbf_filter
from testbed.predictive.uam import CruiseController, uam_design, uam_escape, uam_pbcbf

# a nonlinear closed loop: damped pendulum on a cart-like state with a saturating controller
_x = ca.SX.sym("x", 3)
_F = ca.vertcat(_x[1], -ca.sin(_x[0]) - 0.3 * _x[1] + ca.tanh(_x[2] - _x[0]), -0.5 * _x[2] + 0.2 * _x[0] * _x[1])
_G = ca.vertcat(0.0, ca.cos(_x[0]), 1.0)
_H = 1.5 - _x[0] ** 2 - 0.2 * _x[1]


def _fd_path(ro: Rollout, x0, eps=1e-6):
    base = ro.run(x0)
    n = len(x0)
    J = np.zeros(base.X.shape + (n,))
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        J[..., i] = (ro.run(x0 + e).X - ro.run(x0 - e).X) / (2 * eps)
    return base, J


def test_rk4_forward_sensitivities_match_finite_differences_of_the_discrete_path():
    ro = Rollout(_x, _F, 0.05, 40, values=_H, grads=_H, subsamples=3, name="t1")
    x0 = np.array([0.4, -0.2, 0.7])
    base, J = _fd_path(ro, x0)
    nodes = base.S[:: ro.M]
    assert np.max(np.abs(nodes - J[:: ro.M])) < 1e-7
    # grad h . S at every sample (nodes and dense-output points) against FD of the sampled h
    hs = np.stack([(ro.run(x0 + e).values[:, 0] - ro.run(x0 - e).values[:, 0]) / 2e-6 for e in np.eye(3) * 1e-6],
                  axis=1)
    assert np.max(np.abs(base.gS[:, 0, :] - hs)) < 1e-6
    assert base.t[-1] == pytest.approx(2.0)


def test_seeded_sensitivities_are_the_jacobian_times_the_seed():
    full = Rollout(_x, _F, 0.05, 30, values=_H, grads=_H, name="t2")
    seeded = Rollout(_x, _F, 0.05, 30, seed=_G, values=_H, grads=_H, name="t3")
    x0 = np.array([-0.3, 0.5, 0.1])
    g0 = np.array(ca.Function("g", [_x], [_G])(x0)).ravel()
    a, b = full.run(x0), seeded.run(x0)
    assert np.max(np.abs(a.gS[:, 0, :] @ g0 - b.gS[:, 0, 0])) < 1e-12


def test_rk4_sensitivity_converges_to_the_variational_equation():
    """Phi' = dF/dx Phi, Phi(0) = I (Mesbah et al. eq. 6), integrated to 1e-11 by scipy."""
    Ffun = ca.Function("F", [_x], [_F, ca.jacobian(_F, _x)])

    def rhs(t, y):
        xx, Phi = y[:3], y[3:].reshape(3, 3)
        f, A = (np.array(v, float) for v in Ffun(xx))
        return np.concatenate([f.ravel(), (A @ Phi).ravel()])

    x0 = np.array([0.4, -0.2, 0.7])
    sol = solve_ivp(rhs, (0, 2.0), np.concatenate([x0, np.eye(3).ravel()]), rtol=1e-12, atol=1e-12)
    exact = sol.y[3:, -1].reshape(3, 3)
    errs = []
    for dt in (0.1, 0.05):
        ro = Rollout(_x, _F, dt, int(round(2.0 / dt)), name=f"t4_{int(1 / dt)}")
        errs.append(np.max(np.abs(ro.run(x0).S[-1] - exact)))
    assert errs[1] < 1e-6
    assert errs[0] / errs[1] > 10.0  # fourth order: about 16


def test_parabolic_refinement_is_exact_for_a_quadratic_and_its_gradient_matches_fd():
    t = np.arange(11) * 0.1
    g = np.stack([np.ones(11), t], axis=1)  # pretend d h/d(c0, c1) for h = c0 + c1 t + (t - 0.43)^2

    def hseq(c):
        return c[0] + c[1] * t + (t - 0.43) ** 2

    r = escape_minimum(hseq([0.0, 0.0]), np.ones(11), g)
    assert r.h_min == pytest.approx(0.0, abs=1e-12)
    assert (r.k + r.s) * 0.1 == pytest.approx(0.43, abs=1e-12)
    c = np.array([0.2, -0.1])
    rr = escape_minimum(hseq(c), np.ones(11), g)
    fd = [(escape_minimum(hseq(c + e), np.ones(11), g).h_min - escape_minimum(hseq(c - e), np.ones(11), g).h_min)
          / 2e-7 for e in np.eye(2) * 1e-7]
    assert rr.grad == pytest.approx(fd, abs=1e-6)
    # the escape event stops the search: a later, lower minimum is ignored
    h = np.array([3.0, 2.0, 1.0, 1.5, 2.0, 0.5, -1.0])
    ev = np.array([1, 1, 1, 1, -1, 1, 1.0])
    r = escape_minimum(h, ev, np.zeros((7, 1)))
    assert r.reached and r.k_end == 4 and r.k == 2 and r.h_min <= 1.0


def test_first_violation_times_and_gradients():
    dt = 0.1
    t = np.arange(41) * dt
    g = np.stack([np.ones(41), t], axis=1)

    def H(c, gamma=2.0):
        h = c[0] + c[1] * t + 0.5 * (t - 2.0) ** 2 - 1.0  # unsafe between two crossings, deepest at t ~ 2
        r = first_violation(h, g, dt)
        return r, r.h_tau + gamma * r.r

    c = np.array([0.1, 0.05])
    r, val = H(c)
    assert r.unsafe
    root = 2.0 - 0.05 - math.sqrt((2.0 - 0.05) ** 2 - 2 * (2.0 + 0.1 - 1.0) + 0.0 * 4)  # of 0.5t^2-1.95t+1.1=0
    assert r.r == pytest.approx(root, abs=2e-3)  # linear interpolation between samples
    fd = [(H(c + e)[1] - H(c - e)[1]) / 2e-7 for e in np.eye(2) * 1e-7]
    assert r.grad_h + 2.0 * r.grad_r == pytest.approx(fd, abs=1e-6)
    # a safe path: tau_1 is the least-safe time and R(tau_1) = tau_1
    hs = 5.0 + (t - 1.234) ** 2
    rs = first_violation(hs, g, dt)
    assert not rs.unsafe and rs.tau == pytest.approx(1.234, abs=1e-9) and rs.r == rs.tau
    # unsafe now: R = t
    r0 = first_violation(-1.0 + t, g, dt)
    assert r0.unsafe and r0.r == 0.0 and np.all(r0.grad_r == 0.0)


@pytest.mark.parametrize("seed", range(12))
def test_box_row_qp_matches_a_general_solver(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 4))
    un = rng.normal(0, 2, m)
    a = rng.normal(0, 1, m)
    if seed % 4 == 0:
        a[0] = 0.0
    lo, hi = -np.abs(rng.normal(1, 0.5, m)), np.abs(rng.normal(1, 0.5, m))
    w = rng.uniform(0.5, 3.0, m)
    b = float(rng.normal(0, 2))
    status, u = box_row_qp(un, a, b, lo, hi, w)
    gmax = float(np.sum(np.where(a > 0, a * hi, a * lo)))
    if gmax < b:
        assert status == 2
        assert float(a @ u) == pytest.approx(gmax)
        return
    assert status in (0, 1) and a @ u >= b - 1e-9 and np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
    ref = minimize(lambda v: float(w @ (v - un) ** 2), np.clip(un, lo, hi), method="SLSQP",
                   bounds=list(zip(lo, hi)), constraints=[{"type": "ineq", "fun": lambda v: a @ v - b}],
                   options={"ftol": 1e-14, "maxiter": 500})
    assert float(w @ (u - un) ** 2) <= ref.fun + 1e-7
    if status == 0:
        assert np.array_equal(u, un)


def test_box_row_qp_unbounded_and_inactive():
    assert box_row_qp([1.0, 2.0], [1.0, 1.0], 0.0, [-np.inf] * 2, [np.inf] * 2, [1.0, 1.0])[0] == 0
    st, u = box_row_qp([0.0, 0.0], [1.0, 2.0], 5.0, [-np.inf] * 2, [np.inf] * 2, [1.0, 1.0])
    assert st == 1 and u == pytest.approx([1.0, 2.0])  # projection onto the half-space


# -- the UAM prediction-based CBF ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def uam():
    return uam_pbcbf(compiled=True)


def _cruise_state(x=33.66, y=6.03, vx=33.9, vy=2.6, th=0.3, om=0.1):
    return np.array([x, y, vx, vy, th, om])


def test_pbcbf_gradient_eq8_matches_finite_differences(uam):
    x = _cruise_state()
    hp, grad = uam.gradient(x)
    fd = np.array([(uam.value(x + e) - uam.value(x - e)) / 2e-6 for e in np.eye(6) * 1e-6])
    assert hp == pytest.approx(uam.value(x))
    assert np.max(np.abs(grad - fd)) < 1e-5 * (1 + np.max(np.abs(fd)))
    # the row entries (H3 sin x5 + H4 cos x5, H6 / l) of eq. 38 are the gradient along G's columns
    Gx = np.array(ca.Function("G", [uam.rollout.x], [uam.G_expr])(x))
    ev = uam.evaluate(x)
    assert ev["a"] == pytest.approx(grad @ Gx, rel=1e-8, abs=1e-10)
    assert ev["value"] <= ev["h"]  # h_P <= h (eq. 7: dh <= 0)


def test_pbcbf_value_is_invariant_along_the_escape_flow(uam):
    """(dh/dx + dh_x) f0 = 0 before the critical state: why eq. 11 reduces to eq. 13."""
    x = _cruise_state()
    ev = uam.evaluate(x)
    assert ev["t_crit"] > 0.2
    _, grad = uam.gradient(x)
    f0 = np.array(ca.Function("F", [uam.rollout.x], [uam.rollout.F])(x)).ravel()
    rate = float(grad @ f0)
    assert abs(rate) < 0.02 * np.linalg.norm(grad) * np.linalg.norm(f0)


def test_escape_controller_reaches_the_escape_set(uam):
    x = np.array([0.0, 5.0, 120 / 3.6, 0.0, 0.508, 0.0])
    ev = uam.evaluate(x)
    assert ev["flag"] == 1.0 and 4.0 < ev["t_end"] < 10.0
    xe = ev["path"].X[ev["k_end"]]
    assert abs(xe[2]) < 0.1 * 0.4 and xe[3] > 0  # |vx| < v_n sqrt(eps0) and climbing
    # Definition 1: h0' >= 0 on the escape set (terrain flat there): vy > 0


def test_c_engine_equals_python_engine(uam):
    cc = CruiseController()
    rng = np.random.default_rng(3)
    idx = [i for i, n in enumerate(uam.output_names) if n != "solve_time"]
    for _ in range(6):
        x = _cruise_state(x=rng.uniform(0, 240), y=rng.uniform(2, 25), vx=rng.uniform(25, 35),
                          vy=rng.uniform(-3, 6), th=rng.uniform(-0.2, 0.5), om=rng.uniform(-0.3, 0.3))
        inp = list(x) + list(cc(x))
        a, b = np.array(uam.step(inp, engine="python")), np.array(uam.step(inp, engine="c"))
        assert np.max(np.abs(a[idx] - b[idx]) / (1 + np.abs(a[idx]))) < 1e-8


def test_c_engine_second_pass_reads_the_right_samples(uam):
    """The C step differentiates only the samples around the minimum (its second pass); wherever they fall (the
    present state, an RK4 node whose right neighbour is in the next step, the sample after a node whose left
    neighbour is in the previous step, between nodes) the outputs equal the Python path's, which differentiates
    every sample."""
    cc = CruiseController()
    M, sdt = uam.rollout.M, uam.rollout.sample_dt
    it = uam.output_names.index("t_crit")
    idx = [i for i, n in enumerate(uam.output_names) if n != "solve_time"]
    rng = np.random.default_rng(16)
    picked: dict = {}
    for _ in range(200):
        x = np.array([rng.uniform(0, 300), rng.uniform(1, 30), rng.uniform(-10, 40), rng.uniform(-5, 8),
                      rng.uniform(-0.5, 0.6), rng.uniform(-0.5, 0.5)])
        inp = list(x) + list(cc(x))
        k = int(round(uam.step(inp, engine="c")[it] / sdt))
        case = "present" if k == 0 else ("node" if k % M == 0 else ("after node" if k % M == 1 else "between"))
        picked.setdefault(case, inp)
        if len(picked) == 4:
            break
    assert set(picked) == {"present", "node", "after node", "between"}
    for case, inp in picked.items():
        a, b = np.array(uam.step(inp, engine="python")), np.array(uam.step(inp, engine="c"))
        assert np.max(np.abs(a[idx] - b[idx]) / (1 + np.abs(a[idx]))) < 1e-8, case


def test_terrain_upper_bound_holds_over_every_interval():
    """The bound the C engine skips dense samples with: sup of y_T over an interval, for the paper's terrain and
    for parameters that flip its assumptions (a trench, a negative half-width, negative widths)."""
    from testbed.predictive.uam import Terrain

    lo_s, hi_s = ca.SX.sym("lo"), ca.SX.sym("hi")
    rng = np.random.default_rng(5)
    for T in (Terrain(), Terrain(a_b=-4.0), Terrain(b_b=-3.0), Terrain(c_h=-2.0, c_b=-0.7), Terrain(a_h=-1.0),
              Terrain(b_h=0.0, b_b=0.0)):
        ub = ca.Function("ub", [lo_s, hi_s], [T.upper(lo_s, hi_s)])
        for _ in range(300):
            a = rng.uniform(-50, 400)
            b = a + rng.exponential(5.0)
            pts = np.concatenate([[a, b], rng.uniform(a, b, 200), np.clip([T.d_h, T.d_b, T.d_h - T.b_h], a, b)])
            assert float(ub(a, b)) >= np.max(T(pts)) - 1e-12, (T, a, b)
    # within a few cm of the terrain's own sup away from the features, at the top near them
    T = Terrain()
    ub = ca.Function("ub", [lo_s, hi_s], [T.upper(lo_s, hi_s)])
    assert float(ub(170.0, 172.0)) - np.max(T(np.linspace(170, 172, 201))) < 0.05
    assert float(ub(240.0, 241.0)) - np.max(T(np.linspace(240, 241, 11))) < 0.05
    assert math.isnan(float(ca.Function("u0", [lo_s, hi_s], [Terrain(c_b=0.0).upper(lo_s, hi_s)])(0.0, 1.0)))


def test_c_engine_skips_dense_samples_with_identical_outputs(uam):
    """With the terrain bound the C engine skips the dense samples of the steps that stay clear above the minimum
    so far; built without it (TB_HBOUND 0) it evaluates every sample.  Both give the same outputs to the bit, and
    the bound skips most steps."""
    import ctypes

    from testbed.filters.codegen import compile_source

    src = uam.c_source_text()
    assert "#define TB_HBOUND 1\n" in src
    libs = [ctypes.PyDLL(str(compile_source(s))) for s in (src, src.replace("#define TB_HBOUND 1\n",
                                                                              "#define TB_HBOUND 0\n"))]
    bufs = [uam.new_buffer() for _ in libs]
    n_in, n_out = uam.n_in, uam.n_out
    keep = [i for i, n in enumerate(uam.output_names) if n != "solve_time"]
    cc = CruiseController()
    rng = np.random.default_rng(11)
    skipped = steps = 0
    for _ in range(150):
        x = np.array([rng.uniform(0, 300), rng.uniform(1, 30), rng.uniform(-10, 40), rng.uniform(-5, 8),
                      rng.uniform(-0.5, 0.6), rng.uniform(-0.5, 0.5)])
        outs = []
        for lib, buf in zip(libs, bufs):
            buf[0:n_in] = list(x) + list(cc(x))
            lib.tbp_filter_step(buf)
            outs.append(np.array(buf[n_in:n_in + n_out])[keep])
        assert np.array_equal(outs[0], outs[1]), x
        skipped += libs[0].tbp_skipped_steps()
        steps += int(outs[0][uam.output_names.index("n_pred")]) // uam.rollout.M
    assert skipped > 0.5 * steps, (skipped, steps)


def test_pbcbf_infeasible_outside_cp_returns_the_escape_command_and_says_so(uam):
    # heading into the hill face low and fast: h_P < 0
    x = np.array([68.0, 3.5, 34.0, -2.0, 0.5, 0.0])
    out = uam.step(list(x) + [11.0, 0.0], engine="c")
    assert out[uam.idx["h_P"]] < 0
    assert out[uam.idx["status"]] == 2 and out[uam.idx["policy"]] == 3
    ref = out[uam.output_names.index("u1_ref"):uam.output_names.index("u2_ref") + 1]
    assert out[0:2] == pytest.approx(ref)


def test_engine_reports_bad_configuration():
    x, f0, G, consts, _ = uam_design()
    u0, ev = uam_escape(x, f0, G, consts)
    with pytest.raises(ConfigurationError, match="escape controller must have 2"):
        PBCBF(x, f0, G, x[1], u0[0], ev, u_min=[0, -1], u_max=[1, 1], state_names="abcdef", input_names="uv")
    xx = ca.SX.sym("x", 2)
    with pytest.raises(ConfigurationError, match="gain of m"):
        PCBF(xx, ca.vertcat(xx[1], 0), ca.vertcat(0, 1), xx[0], -xx[1], gamma=0.0, state_names="ab",
             input_names="u", compiled=False)
    with pytest.raises(ConfigurationError, match="neither states nor parameters"):
        Rollout(xx, ca.vertcat(xx[1], ca.SX.sym("k")), 0.1, 10)


# -- the predictive CBF ---------------------------------------------------------------------------------------
def test_pcbf_lie_derivatives_match_finite_differences():
    p = pcbf_filter(compiled=False)
    x = np.array(X0, float)
    ev = p.evaluate(x)
    assert ev["flag"] == 1.0  # the nominal paths collide
    grad = p.gradient_fd(x)
    f = np.array([x[2], x[3], 0, 0])
    assert ev["drift"] == pytest.approx(grad @ f, rel=1e-6)  # L_f H_1
    assert ev["a"] == pytest.approx(grad[2:], rel=1e-6, abs=1e-8)  # L_g H_1
    # along the nominal flow H_1 decreases at the rate of m: -2 gamma (R - t)
    un = np.array([0.0, 0.0])
    assert ev["drift"] + ev["a"] @ un == pytest.approx(-2 * p.gamma * ev["t_end"], rel=1e-3)
    # S_H is inside S_h: an unsafe state has H_1 <= h < 0
    xin = np.array([1.0, -1.0, 10.0, 10.0])
    e2 = p.evaluate(xin)
    assert e2["h"] < 0 and e2["value"] <= e2["h"] + 1e-12


def test_pcbf_c_engine_equals_python():
    p = pcbf_filter(compiled=True)
    idx = [i for i, n in enumerate(p.output_names) if n != "solve_time"]
    for x in (X0, (-20.0, -25.0, 10.5, 9.0), (3.0, -6.0, 11.0, 8.0), (-30.0, -10.0, 10.0, 10.0)):
        inp = list(x) + [0.1, -0.2]
        a, b = np.array(p.step(inp, engine="python")), np.array(p.step(inp, engine="c"))
        assert np.max(np.abs(a[idx] - b[idx]) / (1 + np.abs(a[idx]))) < 1e-8


def test_predictive_filter_block_in_a_diagram():
    p = pcbf_filter(compiled=True)
    blk = PredictiveFilterBlock("f", p, state_units=["m", "m", "m/s", "m/s"], input_units=["m/s2", "m/s2"],
                                h_unit="m")
    src = FunctionBlock("src", [], [("z1", "m"), ("z2", "m"), ("v1", "m/s"), ("v2", "m/s")],
                        lambda t, u: X0)
    d = Diagram([src, blk])
    for s in ("z1", "z2", "v1", "v2"):
        d.connect(f"src.{s}", f"f.{s}")
    res = Simulator(d, 0.1).run(0.3)
    assert res["f.H"][0] == pytest.approx(p.evaluate(X0)["value"])
    assert blk.counts["active"] + blk.counts["inactive"] == 3


# -- adaptive CBFs ---------------------------------------------------------------------------------------------
def test_pacbf_row_is_the_derived_affine_constraint():
    f = acc_pacbf(compiled=False)
    M, v0 = 1650.0, 13.89
    v, z, p1 = 21.0, 40.0, 1.3
    b = z - 10.0
    psi1 = (v0 - v) + p1 * b
    # the row in (u, nu1, p2): -u/M + b nu1 + psi1 p2 >= -(Fr(v)/M + p1 (v0 - v))
    fr = 0.1 + 5 * v + 0.25 * v * v
    r = f.filter.solve([v, z, p1], [-5000.0, 0.0, 1.0], [v0, -0.2 * M * 9.81])
    assert r.logs["pacbf.psi1"] == pytest.approx(psi1)
    A, bb, _ = f.filter.barriers[0].evaluate([v, z, p1], [v0, -0.2 * M * 9.81])
    assert A.ravel() == pytest.approx([-1 / M, b, psi1])
    assert bb[0] == pytest.approx(-(fr / M + p1 * (v0 - v)))


def test_pacbf_is_feasible_wherever_b_is_positive_but_racbf_is_not():
    pac = acc_pacbf(compiled=False)
    rac = acc_racbf(r_star=0.5, compiled=False)
    rng = np.random.default_rng(0)
    rac_infeasible = 0
    for _ in range(40):
        v, z = rng.uniform(15, 28), rng.uniform(10.5, 60)
        umin = -rng.uniform(0.05, 0.37) * 1650 * 9.81
        r = pac.filter.solve([v, z, rng.uniform(0.1, 3.0)], [4000.0, 0.0, 1.0], [13.89, umin])
        assert int(r.status) in (0, 1)
        rr = rac.filter.solve([v, z, rng.uniform(0.0, 0.5)], [4000.0, 0.0], [13.89, umin])
        rac_infeasible += int(r.status) == 2 or int(rr.status) == 2
    assert rac_infeasible > 0


def test_adaptive_block_integrates_the_penalty_state():
    f = acc_pacbf(compiled=False)
    blk = AdaptiveFilterBlock("pa", f)
    src = FunctionBlock("src", [], [("v", "m/s"), ("z", "m"), ("u_min", "N"), ("u", "N")],
                        lambda t, u: (24.0, 25.0, -0.15 * 1650 * 9.81, 3000.0))
    d = Diagram([src, blk])
    for s in ("v", "z", "u_min"):
        d.connect(f"src.{s}", f"pa.{s}")
    d.connect("src.u", "pa.u_nom")
    res = Simulator(d, 0.02).run(0.4)
    p1, nu1 = res["pa.p1"], res["pa.nu1"]
    assert p1[0] == pytest.approx(f.aux_init)
    assert np.allclose(np.diff(p1), nu1[:-1] * 0.02)
    assert np.all(res["pa.status"] <= 1) and np.all(res["pa.u"] >= -0.15 * 1650 * 9.81 - 1e-6)
    assert acc_design().param_names == ("v0", "u_min")


def test_python_fallback_without_compiler_is_announced(monkeypatch):
    monkeypatch.setenv("CC", "definitely-not-a-compiler")
    monkeypatch.setenv("TESTBED_CACHE", "/nonexistent-cache-for-test")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        p = pcbf_filter(compiled="auto", horizon=3.0)
    assert p.engine == "python" and "not found" in p.engine_reason
    assert any("Python path" in str(w.message) for w in rec)
    with pytest.raises(Exception, match="not found"):
        pcbf_filter(compiled=True, horizon=3.0)
