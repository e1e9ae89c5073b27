"""The co-simulation core on Python blocks: ordering, rates, loops, errors, recording."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed.core import (
    AlgebraicLoopError,
    ConfigurationError,
    Diagram,
    FunctionBlock,
    NonFiniteValueError,
    Port,
    PythonBlock,
    SimulationError,
    SimulationResult,
    Simulator,
    simulate,
)


class Integrator(PythonBlock):
    """x' = u, output x (no feedthrough)."""

    def __init__(self, name="plant", x0=1.0, step_size=None):
        super().__init__(name, [Port("u", "m/s")], [Port("x", "m")], feedthrough=False, step_size=step_size)
        self.x0 = x0

    def initialize(self, t0):
        self.x = self.x0

    def outputs_at(self, t, u):
        return (self.x,)

    def update(self, t, h, u):
        self.x += h * u[0]


class Counter(PythonBlock):
    """Counts its own steps; output is the count (no feedthrough)."""

    def __init__(self, name, step_size=None):
        super().__init__(name, [], ["n"], feedthrough=False, step_size=step_size)

    def initialize(self, t0):
        self.n = 0

    def outputs_at(self, t, u):
        return (float(self.n),)

    def update(self, t, h, u):
        self.n += 1


def gain(name, k, unit_in="m", unit_out="m/s"):
    return FunctionBlock(name, [Port("x", unit_in)], [Port("u", unit_out)], lambda t, u: (k * u[0],))


def feedback(k=-1.0):
    d = Diagram([Integrator(), gain("ctrl", k)])
    d.connect("plant.x", "ctrl.x")
    d.connect("ctrl.u", "plant.u")
    return d


def test_feedback_loop_matches_explicit_euler():
    r = simulate(feedback(), 1.0, 0.01)
    x = r["plant.x"]
    assert len(r.time) == 101
    np.testing.assert_allclose(x, 0.99 ** np.arange(101), rtol=0, atol=1e-14)
    np.testing.assert_allclose(r["ctrl.u"], -x, rtol=0, atol=0)


def test_gauss_seidel_has_no_delay_through_feedthrough_chain_and_jacobi_does():
    src = FunctionBlock("src", [], [Port("y", "m")], lambda t, u: (t,))
    d = Diagram([gain("b", 2.0, "m", "m"), src, gain("c", 3.0, "m", "m")])
    d.connect("src.y", "b.x")
    d.connect("b.u", "c.x")
    gs = simulate(d, 0.5, 0.1)
    np.testing.assert_allclose(gs["c.u"], 6.0 * gs.time, atol=1e-15)
    jac = Simulator(d, 0.1, method="jacobi").run(0.5)
    # two feedthrough hops: two steps of delay (first samples read start values 0)
    np.testing.assert_allclose(jac["c.u"][2:], 6.0 * jac.time[:-2], atol=1e-15)
    assert jac["c.u"][0] == 0.0


def test_algebraic_loop_is_an_error_naming_the_loop():
    d = Diagram([gain("a", 1.0, "", ""), gain("b", 1.0, "", "")])
    d.connect("a.u", "b.x")
    d.connect("b.u", "a.x")
    with pytest.raises(AlgebraicLoopError) as e:
        Simulator(d, 0.1).run(1.0)
    assert set(e.value.loop) == {"a.u", "b.x", "b.u", "a.x"}
    assert "a.u" in str(e.value) and "b.x" in str(e.value)
    # Jacobi breaks the loop with a delay: allowed
    Simulator(d, 0.1, method="jacobi").run(1.0)


def test_loop_through_state_block_is_not_algebraic():
    d = feedback()
    order = d.port_order()
    assert order.index(("out", "plant", 0)) < order.index(("in", "ctrl", 0)) < order.index(("out", "ctrl", 0))


def test_unit_mismatch_and_bad_addresses():
    d = Diagram([Integrator(), gain("ctrl", 1.0, "deg", "m/s")])
    with pytest.raises(ConfigurationError, match="unit mismatch.*'m'.*'deg'"):
        d.connect("plant.x", "ctrl.x")
    with pytest.raises(ConfigurationError, match="no output 'y'"):
        d.connect("plant.y", "ctrl.x")
    with pytest.raises(ConfigurationError, match="no block named 'nope'"):
        d.connect("nope.x", "ctrl.x")
    with pytest.raises(ConfigurationError, match="block.port"):
        d.connect("plant", "ctrl.x")
    d.connect("ctrl.u", "plant.u")
    with pytest.raises(ConfigurationError, match="already connected"):
        d.connect("ctrl.u", "plant.u")


def test_insert_filter_on_connection_changes_only_that_connection():
    d = feedback(-2.0)
    sat = FunctionBlock("sat", [Port("u_nom", "m/s")], [Port("u", "m/s")],
                        lambda t, u: (max(-0.5, min(0.5, u[0])),))
    d.insert(sat, on="plant.u", input="u_nom", output="u")
    assert {str(c) for c in d.connections} == {"plant.x -> ctrl.x", "ctrl.u -> sat.u_nom", "sat.u -> plant.u"}
    r = simulate(d, 0.5, 0.1)
    assert r["sat.u"][0] == -0.5
    assert r["ctrl.u"][0] == -2.0


def test_multirate_blocks():
    slow, fast = Counter("slow", step_size=0.3), Counter("fast", step_size=0.025)
    r = simulate(Diagram([slow, fast, Counter("base")]), 0.9, 0.1)
    np.testing.assert_array_equal(r["base.n"], np.arange(10))
    # slow steps at k = 0, 3, 6 and holds its output in between
    np.testing.assert_array_equal(r["slow.n"], [0, 0, 0, 1, 1, 1, 2, 2, 2, 3])
    np.testing.assert_array_equal(r["fast.n"], 4 * np.arange(10))


def test_step_that_is_not_a_multiple_is_an_error():
    with pytest.raises(ConfigurationError, match="neither an integer multiple nor an integer divisor"):
        Simulator(Diagram([Counter("c", step_size=0.15)]), 0.1)
    with pytest.raises(ConfigurationError, match="not a positive integer multiple"):
        Simulator(Diagram([Counter("c")]), 0.1).run(1.05)


class Exploding(Integrator):
    def update(self, t, h, u):
        super().update(t, h, u)
        if t >= 0.45:
            raise RuntimeError("boom")


def test_error_names_block_and_time_and_keeps_recorded_data():
    d = Diagram([Exploding(), gain("ctrl", -1.0)])
    d.connect("plant.x", "ctrl.x")
    d.connect("ctrl.u", "plant.u")
    with pytest.raises(SimulationError) as e:
        simulate(d, 1.0, 0.1)
    err = e.value
    assert err.block == "plant" and math.isclose(err.time, 0.5)
    assert "boom" in str(err) and "'plant'" in str(err)
    assert isinstance(err.result, SimulationResult) and err.result.status == "error"
    assert len(err.result.time) == 6  # t = 0 .. 0.5 recorded before the failing step 0.5 -> 0.6
    np.testing.assert_allclose(err.result["plant.x"], 0.9 ** np.arange(6))


def test_nan_output_is_caught_with_block_port_and_time():
    src = FunctionBlock("src", [], [Port("y")], lambda t, u: (math.nan if t > 0.25 else 1.0,))
    with pytest.raises(NonFiniteValueError) as e:
        simulate(Diagram([src]), 1.0, 0.1)
    assert e.value.block == "src" and math.isclose(e.value.time, 0.3)
    assert "'y'" in str(e.value)
    assert len(e.value.result.time) == 3


def test_recording_selection_csv_roundtrip_and_determinism(tmp_path):
    d = feedback()
    r1 = Simulator(d, 0.01, record=["plant.x", "plant.u"]).run(0.2)
    # an input's column keeps the address asked for and holds the signal that feeds it
    assert r1.columns == ["plant.x", "plant.u"] and r1.units == ["m", "m/s"]
    both = Simulator(feedback(), 0.01, record=["ctrl.u", "plant.u"]).run(0.2)
    np.testing.assert_array_equal(both["plant.u"], both["ctrl.u"])
    p = r1.to_csv(tmp_path / "ts.csv")
    assert p.read_text().splitlines()[0] == "time [s],plant.x [m],plant.u [m/s]"
    back = SimulationResult.from_csv(p)
    np.testing.assert_array_equal(back.data, r1.data)
    np.testing.assert_array_equal(back.time, r1.time)
    r2 = Simulator(feedback(), 0.01, record=["plant.x", "plant.u"]).run(0.2)
    np.testing.assert_array_equal(r1.data, r2.data)
    df = r1.to_dataframe()
    assert list(df.columns) == ["time", "plant.x", "plant.u"] and df.attrs["units"]["plant.x"] == "m"


def test_unconnected_input_uses_port_start():
    class Plant(Integrator):
        def __init__(self):
            PythonBlock.__init__(self, "plant", [Port("u", "m/s", start=2.0)], [Port("x", "m")], feedthrough=False)
            self.x0 = 0.0

    r = simulate(Diagram([Plant()]), 1.0, 0.25)
    np.testing.assert_allclose(r["plant.x"], 2.0 * r.time)
