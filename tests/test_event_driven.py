"""Interval enclosures and the event-driven CBF (Xiao-Cassandras-Belta survey, Sec. 3.4)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from testbed.core import ConfigurationError
from testbed.examples import acc
from testbed.filters.event_driven import EventDrivenCBF, EventDrivenCBFBlock
from testbed.filters.intervals import IntervalFunction


def test_interval_enclosure_contains_every_sampled_value():
    x = ca.SX.sym("x", 2)
    e = ca.vertcat(x[0] * x[1] + ca.sin(x[0]) - 3, x[1] ** 2 / 2 - x[0] ** 3, ca.cos(x[1]) * x[0],
                   ca.fmax(x[0], x[1]), ca.sqrt(x[0] + 4), ca.exp(x[1]) / (x[0] + 5), ca.fabs(x[0]) * x[1] ** 4,
                   ca.tanh(x[0] - x[1]))
    f = ca.Function("f", [x], [e])
    iv = IntervalFunction(f)
    rng = np.random.default_rng(0)
    for _ in range(200):
        c, r = rng.uniform(-2, 2, 2), rng.uniform(0, 1.5, 2)
        lo, hi = iv((c - r, c + r))[0]
        v = np.array(f.map(300)((c + r * rng.uniform(-1, 1, (300, 2))).T)).T
        assert np.all(v >= lo - 1e-12) and np.all(v <= hi + 1e-12)
    # a point box gives the value itself
    lo, hi = iv(([0.3, -0.2], [0.3, -0.2]))[0]
    np.testing.assert_allclose(lo, np.array(f([0.3, -0.2])).ravel(), rtol=1e-14)
    np.testing.assert_allclose(hi, lo, rtol=1e-14)
    # sin over a box containing its maximum
    (slo, shi), = IntervalFunction(ca.Function("s", [x], [ca.sin(x[0])]))(([1.0, 0.0], [2.0, 0.0]))
    assert shi[0] == 1.0 and slo[0] == pytest.approx(math.sin(1.0))


def test_interval_refuses_what_it_cannot_enclose():
    x = ca.SX.sym("x")
    with pytest.raises(ConfigurationError, match="not supported"):
        IntervalFunction(ca.Function("f", [x], [ca.floor(x)]))
    with pytest.raises(ConfigurationError, match="log of the non-positive"):
        IntervalFunction(ca.Function("f", [x], [ca.log(x)]))(([-2.0], [-1.0]))
    with pytest.raises(ConfigurationError, match="lo <= hi"):
        IntervalFunction(ca.Function("f", [x], [x]))(([1.0], [0.0]))


def _edcbf(**kw):
    model = acc.acc_model(with_position=False, bounds=True, v0=13.89)
    return EventDrivenCBF(model, lambda m: m["z"] - 1.8 * m["v"] - (m["v0"] - m["v"]) ** 2 / (2 * 0.2 * 9.81),
                          1.0, state_bounds={"v": 0.3, "z": 1.0}, disturbance_bounds={"v": 0.1}, **kw)


def test_robust_row_holds_on_the_whole_bound_set():
    f = _edcbf(compiled=False)
    rng = np.random.default_rng(3)
    for _ in range(30):
        x = np.array([rng.uniform(14, 24), rng.uniform(20, 60)])
        d = rng.uniform(-0.8, 0.8, 1)
        u, status, _ = f.solve(x, [13.89], d, [-acc.M * (x[0] - 24.0)])
        if status == 2:
            continue
        for _ in range(40):
            xs = x + rng.uniform(-1, 1, 2) * f.s
            ds = d + rng.uniform(-1, 1, 1) * f.eps
            c, a = f._row_fn(xs, [13.89], ds)
            assert float(np.asarray(a).ravel() @ u + float(c)) >= -1e-9


def test_event_driven_checks_its_configuration():
    model = acc.acc_model(with_position=False, bounds=True)
    with pytest.raises(ConfigurationError, match="relative degree 1"):
        EventDrivenCBF(acc.acc_model(with_position=True), lambda m: m["p"], 1.0, state_bounds={},
                       disturbance_bounds={})
    with pytest.raises(ConfigurationError, match="not states"):
        EventDrivenCBF(model, lambda m: m["z"] - 1.8 * m["v"], 1.0, state_bounds={"x": 1.0},
                       disturbance_bounds={})
    with pytest.raises(ConfigurationError, match="finite and >= 0"):
        EventDrivenCBF(model, lambda m: m["z"] - 1.8 * m["v"], 1.0, state_bounds={"v": -1.0},
                       disturbance_bounds={})
    with pytest.raises(ConfigurationError, match="trigger"):
        EventDrivenCBF(model, lambda m: m["z"] - 1.8 * m["v"], 1.0, state_bounds={}, disturbance_bounds={},
                       trigger="sometimes")


def _closed_loop(filt, t_end=30.0, dt=0.01):
    """The ACC closed loop of campaigns/acc_event_driven.toml without the campaign machinery."""
    from testbed.models import get_model

    plant = get_model("acc")
    p = plant.parameter_vector()
    blk = EventDrivenCBFBlock("cbf", filt)

    class _Ctx:
        step_size = dt

    blk.setup(_Ctx())
    blk.initialize(0.0)
    x = plant.initial_state()
    hmin = math.inf
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        out = blk.outputs_at(t, [x[1], x[2], 13.89, -acc.M * (x[1] - 24.0)])
        hmin = min(hmin, out[8])
        if k * dt >= t_end:
            break
        u = [out[0], 0.8 * math.sin(2 * math.pi * 0.06 * t)]
        blk.update(t, dt, [x[1], x[2], 13.89, 0.0])
        x = plant.rk4_step(x, u, p, dt, max_step=dt)
    return blk, hmin


def test_event_driven_is_safe_between_solves_and_periodic_is_not():
    ev, h_ev = _closed_loop(_edcbf(compiled=False))
    per, h_per = _closed_loop(_edcbf(compiled=False, trigger="periodic", period=0.28))
    assert h_ev > 1.0 and ev.n_events <= 108
    assert h_per < 0.0 and per.n_events == 108
    assert ev.counts["infeasible"] == 0
