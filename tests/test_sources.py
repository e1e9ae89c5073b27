"""Command sources: exact values at key times and at switching edges, chirp frequency, CSV playback."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.signal import chirp as scipy_chirp

from testbed.blocks.csv_source import CsvSource
from testbed.blocks.sources import (
    TIME_TOL,
    Chirp,
    Constant,
    Doublet,
    Multistep,
    Ramp,
    Step,
    SumSource,
    ThreeTwoOneOne,
)
from testbed.core import ConfigurationError, Diagram, FunctionBlock, Simulator

# -- step ---------------------------------------------------------------


def test_step_values_and_edge():
    s = Step("s", time=1.0, amplitude=2.5, offset=-1.0, unit="deg")
    assert s.value(0.0) == -1.0
    assert s.value(1.0 - 1e-6) == -1.0
    assert s.value(1.0) == 1.5  # on exactly at t = time
    assert s.value(1.0 - 0.1 * TIME_TOL) == 1.5  # within the grid tolerance
    assert s.value(1.0 - 10 * TIME_TOL) == -1.0
    assert s.value(100.0) == 1.5
    assert s.outputs[0].unit == "deg"
    assert s.output_dependencies() == {0: ()}


def test_step_on_grid_switches_at_the_intended_point():
    # t = k h computed in floating point: the switch must land at k = round(t_step / h)
    for h, t_step in [(0.01, 0.29), (0.1, 0.3), (0.02, 1.14), (1 / 60, 0.5), (0.001, 0.123)]:
        s = Step("s", time=t_step, amplitude=1.0)
        k_switch = round(t_step / h)
        ks = [k for k in range(2 * k_switch + 2) if s.value(0.0 + k * h) == 1.0]
        assert ks[0] == k_switch, (h, t_step)


def test_step_rejects_nan():
    with pytest.raises(ConfigurationError, match="time must be finite"):
        Step("s", time=math.nan, amplitude=1.0)


# -- pulses ---------------------------------------------------------------


def test_doublet_values():
    d = Doublet("d", start=2.0, width=0.5, amplitude=3.0, offset=1.0)
    assert d.value(1.999) == 1.0
    assert d.value(2.0) == 4.0
    assert d.value(2.499) == 4.0
    assert d.value(2.5) == -2.0
    assert d.value(2.999) == -2.0
    assert d.value(3.0) == 1.0
    assert d.end == 3.0


def test_3211_widths_and_signs():
    dt, a, t0 = 0.4, 2.0, 1.0
    m = ThreeTwoOneOne("m", start=t0, dt=dt, amplitude=a)
    assert m.widths == pytest.approx((3 * dt, 2 * dt, dt, dt))
    assert m.amplitudes == (a, -a, a, -a)
    t = np.round(np.arange(0.0, 5.0, 0.001), 9)
    y = m.sample(t)
    # measure the pulses from the sampled signal: runs of constant non-zero value
    change = np.flatnonzero(np.diff(y) != 0.0) + 1
    edges = t[change]
    assert edges == pytest.approx([t0, t0 + 3 * dt, t0 + 5 * dt, t0 + 6 * dt, t0 + 7 * dt], abs=1e-12)
    levels = [y[i] for i in change]
    assert levels == [a, -a, a, -a, 0.0]
    assert m.value(t0 + 7 * dt) == 0.0
    assert m.value(t0 + 7 * dt - 1e-6) == -a
    assert m.end == pytest.approx(t0 + 7 * dt)


def test_multistep_validates():
    with pytest.raises(ConfigurationError, match="2 widths but 3 amplitudes"):
        Multistep("m", 0.0, [1.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ConfigurationError, match=r"widths\[1\] must be positive"):
        Multistep("m", 0.0, [1.0, 0.0], [1.0, 2.0])


# -- ramp -------------------------------------------------------------------


def test_ramp_unbounded_and_held():
    r = Ramp("r", start=1.0, slope=2.0, offset=0.5, unit="deg")
    assert r.value(0.0) == 0.5
    assert r.value(1.0) == 0.5
    assert r.value(3.0) == 4.5
    held = Ramp("r", start=1.0, slope=-2.0, offset=0.0, final_value=-3.0)
    assert held.hold_time == 2.5
    assert held.value(2.0) == -2.0
    assert held.value(2.5) == -3.0
    assert held.value(10.0) == -3.0
    ended = Ramp("r", start=1.0, slope=2.0, end=2.0, final_value=100.0)
    assert ended.value(5.0) == 2.0
    both = Ramp("r", start=0.0, slope=1.0, end=10.0, final_value=3.0)
    assert both.value(5.0) == 3.0


def test_ramp_rejects_unreachable_final_value():
    with pytest.raises(ConfigurationError, match="never reaches final_value"):
        Ramp("r", start=0.0, slope=1.0, offset=2.0, final_value=1.0)


# -- chirp ----------------------------------------------------------------


@pytest.mark.parametrize("method", ["linear", "logarithmic"])
def test_chirp_matches_scipy_and_is_zero_outside(method):
    c = Chirp("c", f0=0.2, f1=5.0, duration=20.0, amplitude=1.5, start=2.0, method=method, offset=0.3)
    t = np.linspace(2.0, 21.999, 4001)
    ref = 0.3 + 1.5 * scipy_chirp(t - 2.0, f0=0.2, t1=20.0, f1=5.0, method=method, phi=-90.0)
    np.testing.assert_allclose(c.sample(t), ref, atol=1e-9)
    assert c.value(1.999) == 0.3
    assert c.value(22.0) == 0.3
    assert c.value(2.0) == 0.3  # phase 0 at the start: no jump


@pytest.mark.parametrize("method", ["linear", "logarithmic"])
def test_chirp_instantaneous_frequency(method):
    f0, f1, T = 0.5, 8.0, 10.0
    c = Chirp("c", f0=f0, f1=f1, duration=T, amplitude=1.0, method=method)
    # frequency law at the ends and the middle
    assert c.frequency(0.0) == pytest.approx(f0)
    assert c.frequency(T) == pytest.approx(f1)
    mid = (f0 + f1) / 2 if method == "linear" else math.sqrt(f0 * f1)
    assert c.frequency(T / 2) == pytest.approx(mid)
    # the phase derivative is the frequency
    for tau in (0.3, 2.0, 5.0, 9.7):
        dphi = (c.phase(tau + 1e-6) - c.phase(tau - 1e-6)) / 2e-6
        assert dphi / (2 * math.pi) == pytest.approx(c.frequency(tau), rel=1e-6)
    # and the sampled signal shows it: between consecutive upward zero crossings of y the
    # frequency law integrates to exactly one cycle
    t = np.linspace(0.0, T, 200_001)[:-1]
    y = c.sample(t)
    up = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    tc = t[up] - y[up] * (t[up + 1] - t[up]) / (y[up + 1] - y[up])
    assert len(tc) > 20
    cycles = [quad(c.frequency, a, b)[0] for a, b in zip(tc[:-1], tc[1:])]
    np.testing.assert_allclose(cycles, 1.0, atol=1e-4)


def test_chirp_validates():
    with pytest.raises(ConfigurationError, match="method must be"):
        Chirp("c", 1.0, 2.0, 1.0, 1.0, method="quadratic")
    with pytest.raises(ConfigurationError, match="f0 must be positive"):
        Chirp("c", 0.0, 2.0, 1.0, 1.0)


# -- sums -------------------------------------------------------------------


def test_sum_of_sources():
    a = Step("a", time=1.0, amplitude=2.0, unit="deg")
    b = Doublet("b", start=2.0, width=1.0, amplitude=0.5, unit="deg")
    c = Constant("c", 0.25, unit="deg")
    s = SumSource("s", [a, b, c])
    assert s.unit == "deg"
    assert s.value(0.0) == 0.25
    assert s.value(1.0) == 2.25
    assert s.value(2.0) == 2.75
    assert s.value(3.0) == 1.75
    w = SumSource("w", [a, b], weights=[2.0, -1.0])
    assert w.value(2.5) == 3.5
    with pytest.raises(ConfigurationError, match="different units"):
        SumSource("x", [a, Step("r", 0.0, 1.0, unit="rad")])


# -- CSV playback -------------------------------------------------------------


def _write(tmp_path, text, name="cmd.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_linear_and_zoh(tmp_path):
    p = _write(tmp_path, "time [s],elevator [deg],throttle\n0,0,0.5\n1,2,0.6\n3,-2,0.8\n")
    lin = CsvSource("c", p, "elevator")
    assert lin.unit == "deg"
    assert [lin.value(t) for t in (-1.0, 0.0, 0.5, 1.0, 2.0, 2.5, 3.0, 10.0)] == \
        [0.0, 0.0, 1.0, 2.0, 0.0, -1.0, -2.0, -2.0]
    zoh = CsvSource("z", p, "elevator", interpolation="zoh")
    assert [zoh.value(t) for t in (-1.0, 0.0, 0.999, 1.0, 2.999, 3.0, 10.0)] == \
        [0.0, 0.0, 0.0, 2.0, 2.0, -2.0, -2.0]
    both = CsvSource("b", p, unit={"throttle": ""})
    assert [o.name for o in both.outputs] == ["elevator", "throttle"]
    assert [o.unit for o in both.outputs] == ["deg", ""]
    assert both.outputs_at(2.0, []) == pytest.approx([0.0, 0.7])
    assert both.column_value("throttle", 0.5) == pytest.approx(0.55)
    shifted = CsvSource("s", p, "elevator", time_offset=10.0)
    assert shifted.value(10.5) == 1.0


@pytest.mark.parametrize("interpolation", ["linear", "zoh"])
def test_csv_repeated_time_is_a_jump(tmp_path, interpolation):
    # the FMI convention: the value after the jump holds from that time on (refused before as not increasing)
    p = _write(tmp_path, "time,a,b\n0,0,10\n1,1,11\n1,5,15\n2,6,16\n3,6,16\n3,0,0\n3,-1,-1\n")
    src = CsvSource("c", p, "a", interpolation=interpolation)
    vec = CsvSource("v", p, interpolation=interpolation)
    before = 0.5 if interpolation == "linear" else 0.0
    ts = (-1.0, 0.5, 1.0 - 1e-6, 1.0 - 1e-10, 1.0, 1.5, 2.999, 3.0 - 1e-10, 3.0, 4.0)
    want = [0.0, before, (1.0 - 1e-6) if interpolation == "linear" else 0.0, 5.0, 5.0,
            5.5 if interpolation == "linear" else 5.0, 6.0, -1.0, -1.0, -1.0]
    assert [src.value(t) for t in ts] == pytest.approx(want, abs=1e-12)
    assert [vec.outputs_at(t, [])[0] for t in ts] == pytest.approx(want, abs=1e-12)
    assert vec.outputs_at(1.0, [])[1] == 15.0 and vec.outputs_at(0.999999, [])[1] < 11.0 + 1e-5
    # a jump at the first sample: its left limit holds before it
    first = _write(tmp_path, "time,a\n1,0\n1,2\n2,4\n", "first.csv")
    f = CsvSource("f", first, "a", interpolation=interpolation)
    assert [f.value(t) for t in (0.0, 1.0, 1.5)] == [0.0, 2.0, 3.0 if interpolation == "linear" else 2.0]
    # in a run: the sample at t = 1 s is the value after the jump
    from testbed.core import Diagram, Simulator

    r = Simulator(Diagram([CsvSource("c", p, "a", interpolation=interpolation)]), 0.1).run(3.0)
    assert r["c.y"][10] == 5.0 and r["c.y"][9] == pytest.approx(0.9 if interpolation == "linear" else 0.0)
    assert r["c.y"][-1] == -1.0


def test_csv_errors_name_file_and_column(tmp_path):
    p = _write(tmp_path, "time,a\n0,1\n1,2\n")
    with pytest.raises(ConfigurationError, match=r"cmd\.csv.*no column 'b'.*\['time', 'a'\]"):
        CsvSource("c", p, "b")
    with pytest.raises(ConfigurationError, match=r"cmd\.csv.*no time column 't'"):
        CsvSource("c", p, "a", time_column="t")
    with pytest.raises(ConfigurationError, match=r"missing\.csv does not exist"):
        CsvSource("c", tmp_path / "missing.csv", "a")
    back = _write(tmp_path, "time,a\n0,1\n2,2\n1,3\n", "back.csv")
    with pytest.raises(ConfigurationError, match=r"back\.csv.*decreases at data rows 2 and 3"):
        CsvSource("c", back, "a")
    text = _write(tmp_path, "time,a\n0,1\n1,x\n", "text.csv")
    with pytest.raises(ConfigurationError, match=r"text\.csv: column 'a', data row 2: 'x' is not a number"):
        CsvSource("c", text, "a")
    with pytest.raises(ConfigurationError, match="is in 'deg' but unit 'rad'"):
        CsvSource("c", _write(tmp_path, "time,a [deg]\n0,1\n", "u.csv"), "a", unit="rad")
    with pytest.raises(ConfigurationError, match="no data rows"):
        CsvSource("c", _write(tmp_path, "time,a\n", "empty.csv"), "a")


def test_csv_reads_a_simulation_result(tmp_path):
    from testbed.core import SimulationResult

    res = SimulationResult(np.array([0.0, 0.5, 1.0]), np.array([[1.0], [2.0], [4.0]]), ["ctrl.u"], ["deg"])
    p = res.to_csv(tmp_path / "run.csv")
    c = CsvSource("c", p, "ctrl.u")
    assert c.unit == "deg"
    assert c.value(0.75) == 3.0


# -- as blocks ------------------------------------------------------------------


def test_sources_in_a_diagram(tmp_path):
    step = Step("step", time=0.3, amplitude=1.0, unit="deg")
    p = _write(tmp_path, "time,a\n0,0\n1,10\n")
    csv_src = CsvSource("csv", p, "a", unit="deg")
    add = FunctionBlock("add", [("a", "deg"), ("b", "deg")], [("y", "deg")], lambda t, u: (u[0] + u[1],))
    d = Diagram([step, csv_src, add])
    d.connect("step.y", "add.a")
    d.connect("csv.y", "add.b")
    res = Simulator(d, 0.1).run(1.0)
    np.testing.assert_allclose(res["step.y"], [0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(res["add.y"], res["step.y"] + 10 * res.time, atol=1e-12)
