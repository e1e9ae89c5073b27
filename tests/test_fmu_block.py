"""The FMU block on the project's FMUs: same numbers as fmpy, ME integration, state, and bad input."""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu

from testbed.blocks.fmu_block import FMUBlock
from testbed.core import ConfigurationError, Diagram, NonFiniteValueError, SimulationError, Simulator
from testbed.fmi import FmiCallError

CASES = [("missile", 1e-3, {"delta_cmd": 0.02}), ("uam", 1e-2, {"u1": 10.5, "u2": 0.3}),
         ("point_mass", 1e-2, {"ux": 1.0, "uy": -0.5}), ("acc", 1e-2, {"u": -3000.0, "w": 0.2, "cd": 0.15}),
         ("robot3r", 1e-3, {"tau1": 25.0, "tau2": 12.0, "tau3": 1.0, "state.q2": 0.4}),
         ("kuka_lwr", 1e-3, {"tau2": -3.0, "tau4": 6.0, "state.q2": 0.5, "state.q4": -1.0}),
         ("cav", 1e-1, {"u": 0.8, "w1": 0.5, "w2": -0.1, "state.v": 17.0})]


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model, h, inputs", CASES, ids=[c[0] for c in CASES])
def test_master_matches_fmpy_simulate_fmu(plant_fmus, model, h, inputs, fmi):
    path = plant_fmus[(model, fmi, "cs")]
    t_end = 200 * h
    ref = simulate_fmu(str(path), stop_time=t_end, output_interval=h, start_values=inputs)
    blk = FMUBlock("p", path, start_values=inputs)
    res = Simulator(Diagram([blk]), h).run(t_end)
    names = [p.name for p in blk.outputs]
    assert len(res.time) == len(ref["time"])
    np.testing.assert_allclose(res.time, ref["time"], rtol=0, atol=1e-12)
    for n in names:
        np.testing.assert_allclose(res[f"p.{n}"], ref[n], rtol=1e-13, atol=1e-13, err_msg=n)


@pytest.mark.parametrize("fmi", [2, 3])
def test_model_exchange_rk4_equals_cs_internal_rk4(plant_fmus, fmi):
    # the CS FMU takes one internal RK4 step per communication step when h = rk4_max_step
    h = 1e-3
    inputs = {"delta_cmd": 0.03}
    cs = FMUBlock("p", plant_fmus[("missile", fmi, "cs")], start_values={**inputs, "rk4_max_step": h})
    me = FMUBlock("p", plant_fmus[("missile", fmi, "me")], start_values=inputs)
    assert me.kind == "me" and cs.kind == "cs"
    r_cs = Simulator(Diagram([cs]), h).run(0.5)
    r_me = Simulator(Diagram([me]), h).run(0.5)
    for n in ("alpha", "q", "delta", "nz"):
        np.testing.assert_allclose(r_me[f"p.{n}"], r_cs[f"p.{n}"], rtol=1e-12, atol=1e-14, err_msg=n)


def test_plant_outputs_declare_no_feedthrough_so_loops_close(plant_fmus):
    blk = FMUBlock("missile", plant_fmus[("missile", 2, "cs")])
    assert all(d == () for d in blk.output_dependencies().values())
    sp = FMUBlock("sp", plant_fmus[("missile_sp", 2, "cs")])
    nz = [p.name for p in sp.outputs].index("nz")
    assert sp.output_dependencies()[nz] == (0,)
    # a proportional alpha feedback around the plant is not an algebraic loop
    from testbed.core import FunctionBlock, Port

    d = Diagram([blk, FunctionBlock("k", [Port("alpha", "rad")], [Port("delta_cmd", "rad")],
                                    lambda t, u: (-0.5 * u[0] + 0.01,))])
    d.connect("missile.alpha", "k.alpha")
    d.connect("k.delta_cmd", "missile.delta_cmd")
    r = Simulator(d, 1e-3).run(0.2)
    assert np.isfinite(r["missile.alpha"]).all()


def test_fmu_state_save_and_restore_reproduces_the_continuation(plant_fmus):
    blk = FMUBlock("p", plant_fmus[("missile", 3, "cs")], start_values={"delta_cmd": 0.02})
    assert blk.supports_state
    from testbed.core.block import RunContext

    blk.setup(RunContext(0.0, 1.0, 1e-3, __import__("pathlib").Path(__import__("tempfile").mkdtemp())))
    blk.initialize(0.0)
    get = blk.output_getter(tuple(range(len(blk.outputs))))
    for k in range(100):
        blk.do_step(k * 1e-3, 1e-3)
    s = blk.get_state()
    first = []
    for k in range(100, 150):
        blk.do_step(k * 1e-3, 1e-3)
        first.append(list(get(0.0)))
    blk.set_state(s)
    again = []
    for k in range(100, 150):
        blk.do_step(k * 1e-3, 1e-3)
        again.append(list(get(0.0)))
    blk.free_state(s)
    blk.terminate()
    assert first == again


def test_missing_corrupt_and_unsafe_fmus_are_refused(plant_fmus, tmp_path):
    with pytest.raises(ConfigurationError, match="does not exist"):
        FMUBlock("p", tmp_path / "nope.fmu")
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ConfigurationError, match="not a zip archive"):
        FMUBlock("p", bad)
    evil = tmp_path / "evil.fmu"
    shutil.copy(plant_fmus[("point_mass", 2, "cs")], evil)
    with zipfile.ZipFile(evil, "a") as zf:
        zf.writestr("../../escaped.txt", "x")
    with pytest.raises(ConfigurationError, match="outside the unpack folder"):
        FMUBlock("p", evil)
    assert not (tmp_path.parent / "escaped.txt").exists()
    nomd = tmp_path / "nomd.fmu"
    with zipfile.ZipFile(nomd, "w") as zf:
        zf.writestr("binaries/readme.txt", "x")
    with pytest.raises(ConfigurationError, match="no modelDescription.xml"):
        FMUBlock("p", nomd)


def test_unknown_variable_and_wrong_causality_name_the_block(plant_fmus):
    path = plant_fmus[("missile", 2, "cs")]
    with pytest.raises(ConfigurationError, match="block 'p'.*no variable 'alpah'.*'alpha'"):
        FMUBlock("p", path, outputs=["alpah"])
    with pytest.raises(ConfigurationError, match="variable 'alpha' has causality 'output'"):
        FMUBlock("p", path, inputs=["alpha"])
    with pytest.raises(ConfigurationError, match="no variable 'Vee'"):
        FMUBlock("p", path, start_values={"Vee": 100.0})


def test_fmu_error_and_nan_stop_the_run_naming_block_and_time_and_keep_data(plant_fmus):
    path = plant_fmus[("missile", 2, "cs")]
    # V = 0 makes the dynamics divide by zero: the FMU reports an error from doStep
    blk = FMUBlock("missile", path, start_values={"V": 0.0, "delta_cmd": 0.01})
    with pytest.raises(SimulationError) as e:
        Simulator(Diagram([blk]), 1e-3).run(0.1)
    assert e.value.block == "missile" and "fmi2DoStep" in str(e.value) and "non-finite" in str(e.value)
    assert e.value.result is not None and e.value.result.status == "error"
    # a NaN fed to an input: the FMU refuses it; the error names the FMU block, the variable and the time
    from testbed.core import FunctionBlock, Port

    src = FunctionBlock("src", [], [Port("y", "rad")], lambda t, u: (float("nan") if t > 0.0045 else 0.01,))
    d = Diagram([src, FMUBlock("missile", path)])
    d.connect("src.y", "missile.delta_cmd")
    with pytest.raises(SimulationError) as e2:
        Simulator(d, 1e-3).run(0.1)
    assert e2.value.block == "missile" and abs(e2.value.time - 0.005) < 1e-12
    assert "delta_cmd" in str(e2.value) and "not finite" in str(e2.value)
    assert len(e2.value.result.time) == 5  # t = 0 .. 0.004 kept
    # a NaN in a signal no FMU checks is caught by the master, naming the producing block
    d2 = Diagram([FunctionBlock("src", [], [Port("y", "rad")], lambda t, u: (float("nan") if t > 0.0045 else 0.0,))])
    with pytest.raises(NonFiniteValueError) as e3:
        Simulator(d2, 1e-3).run(0.1)
    assert e3.value.block == "src" and "'y'" in str(e3.value)


def test_step_that_does_not_divide_is_refused(plant_fmus):
    blk = FMUBlock("p", plant_fmus[("point_mass", 2, "cs")], step_size=0.015)
    with pytest.raises(ConfigurationError, match="neither an integer multiple nor an integer divisor"):
        Simulator(Diagram([blk]), 0.01)


def test_fmi_call_error_carries_the_fmu_log(plant_fmus):
    blk = FMUBlock("missile", plant_fmus[("missile", 3, "cs")], start_values={"V": 0.0})
    with pytest.raises(SimulationError) as e:
        Simulator(Diagram([blk]), 1e-3).run(0.01)
    assert isinstance(e.value.__cause__, FmiCallError) and "FMU log" in str(e.value)
