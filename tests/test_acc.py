"""ACC benchmark oracles (Ames et al. 2014/2017, as public re-implementations agree) reproduced within 1 %."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.filters.cases import acc

MG = acc.M * acc.G


def _close(value, expected, rel=0.01):
    assert value == pytest.approx(expected, rel=rel), f"{value} not within {rel:.0%} of {expected}"


def _check_case1(r):
    t, v, z, u, B = r["t"], r["v"], r["z"], r["u"], r["B"]
    assert len(t) == 1001 and t[-1] == pytest.approx(20.0)
    i = int(np.argmax(v))
    _close(v[i], 22.99)
    _close(t[i], 5.18)
    _close(u.min() / MG, -0.162)
    # saturated at +0.3 m g for t <= 0.18 s, not after
    sat = u >= 0.3 * MG * (1 - 1e-6)  # interior-point solutions sit within ~1e-8 of the bound
    assert np.all(sat[t <= 0.18 + 1e-9])
    assert not np.any(sat[t > 0.2])
    _close(v[-1], 14.015)
    _close(z[-1], 25.23)
    assert B.min() >= -1e-6
    assert B.min() == pytest.approx(1.8e-5, abs=2e-6)
    # the CBF row becomes active near the speed peak: before it the filter tracks the CLF only
    active_B = r["B_margin"] < 1e-6 * MG
    assert not np.any(active_B[t < 4.5]) and np.any(active_B[(t > 5.0) & (t < 6.0)])
    # the input bounds hold, every step was solved without a policy
    assert np.all(u <= 0.3 * MG + 1e-6) and np.all(u >= -0.3 * MG - 1e-6)
    assert r["counts"]["infeasible"] == 0 and r["counts"]["solver_failure"] == 0
    assert np.all(r["policy"] == 0)


def test_case1_fast_path():
    r = acc.run_case1(backend="active_set", compiled="auto")
    _check_case1(r)


def test_case1_clarabel():
    r = acc.run_case1(backend="clarabel")
    assert r["engine"] == "python"
    _check_case1(r)


def test_case1_engines_agree():
    fast = acc.run_case1(backend="active_set", compiled="auto", t_end=6.0)
    ref = acc.run_case1(backend="clarabel", t_end=6.0)
    np.testing.assert_allclose(fast["u"], ref["u"], rtol=1e-6, atol=1e-6 * MG)
    np.testing.assert_allclose(fast["v"], ref["v"], rtol=1e-7)


def test_case2_closed_form():
    r = acc.run_case2()
    t, v, z, h = r["t"], r["v"], r["z"], r["h"]
    i = int(np.argmax(v))
    _close(v[i], 23.82)
    _close(t[i], 5.12)
    _close(v[-1], 13.890)
    _close(z[-1], 25.003)
    assert h.min() >= -1e-6
    assert h.min() < 1e-6  # the barrier is reached (min h about 2e-8)
    # converges to the headway equilibrium z = 1.8 v0
    assert abs(z[-1] - acc.TH * acc.V0_CASE2) < 0.01


def test_case2_closed_form_is_the_benchmark_formula():
    f = acc.case2_filter()
    rng = np.random.default_rng(3)
    for _ in range(50):
        v, zz = rng.uniform(5, 30), rng.uniform(10, 120)
        k = -acc.M * (v - acc.VD)
        lf = (acc.V0_CASE2 - v) + acc.TH * acc.rolling_resistance(v) / acc.M
        lg = -acc.TH / acc.M
        hh = zz - acc.TH * v
        expected = k + max(0.0, -(lf + lg * k + hh)) * lg / lg**2
        got = f.solve([v, zz], [k]).u[0]
        assert got == pytest.approx(expected, rel=1e-10, abs=1e-8)
