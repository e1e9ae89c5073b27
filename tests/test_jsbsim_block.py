"""JSBSimBlock: equality with a hand-written JSBSim loop, name checks, dt, trim, files, log, ground."""

from __future__ import annotations

import os
import shutil
import tomllib
from pathlib import Path

import jsbsim
import numpy as np
import pytest

from testbed.blocks.aircraft_data import JSBSIM_ROOT, PROJECT_ROOT, Limit, available_aircraft, load_aircraft_data
from testbed.blocks.jsbsim_block import JSBSimBlock, unit_of
from testbed.blocks.jsbsim_logging import thread_router
from testbed.core import ConfigurationError, Diagram, FunctionBlock, PythonBlock, SimulationError, Simulator
from testbed.core.block import RunContext

ELEV, AIL = "fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm"
OUTS = ["aero/alpha-deg", "aero/beta-deg", "velocities/q-rad_sec", "velocities/p-rad_sec",
        "attitude/theta-rad", "attitude/phi-rad", "position/h-sl-ft", "accelerations/Nz",
        "velocities/vc-kts", "fcs/elevator-pos-rad"]
CASES = {
    "f16": {"ic/h-sl-ft": 10000.0, "ic/vc-kts": 400.0, "ic/psi-true-deg": 30.0},
    "c172x": {"ic/h-sl-ft": 5000.0, "ic/vc-kts": 100.0, "ic/psi-true-deg": 30.0},
}
H, DT, T_END = 1.0 / 60.0, 1.0 / 120.0, 4.0  # two JSBSim steps per communication step


class Player(PythonBlock):
    """Plays recorded samples: output k at t = k h (no feedthrough)."""

    def __init__(self, name, columns: dict[str, np.ndarray], h: float) -> None:
        super().__init__(name, outputs=list(columns), feedthrough=False)
        self.table = np.column_stack(list(columns.values()))
        self.h = h

    def outputs_at(self, t, u):
        return tuple(self.table[round(t / self.h)])


def doublet(n: int, h: float, t0: float, width: float, amp: float, bias: float = 0.0) -> np.ndarray:
    t = np.arange(n + 1) * h
    return bias + amp * (((t >= t0) & (t < t0 + width)).astype(float) - ((t >= t0 + width) & (t < t0 + 2 * width)))


def bare_loop(aircraft: str, ic: dict, trim: int, inputs: dict[str, np.ndarray], outs: list[str],
              n_sub: int, workdir: Path) -> np.ndarray:
    """The reference: JSBSim driven by hand, in the order the notes give."""
    thread_router().sink = []  # keep its console output out of the test log
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_output_path(str(workdir))
    assert fdm.load_model(aircraft)
    fdm.disable_output()
    fdm.set_dt(DT)
    for k, v in ic.items():
        fdm[k] = v
    fdm["propulsion/set-running"] = -1
    assert fdm.run_ic()
    fdm["simulation/do_simple_trim"] = trim
    n = len(next(iter(inputs.values()))) - 1
    rows = []
    for k in range(n + 1):
        for prop, u in inputs.items():
            fdm[prop] = u[k]
        rows.append([fdm[o] for o in outs])
        if k < n:
            for _ in range(n_sub):
                assert fdm.run()
    return np.array(rows)


def fly(block: JSBSimBlock, inputs: dict[str, np.ndarray], h: float, t_end: float, workdir: Path):
    src = Player("stick", {p.replace("/", "_"): u for p, u in inputs.items()}, h)
    d = Diagram([src, block])
    for p in inputs:
        d.connect(f"stick.{p.replace('/', '_')}", f"{block.name}.{p}")
    return Simulator(d, h, workdir=workdir).run(t_end)


@pytest.mark.parametrize("aircraft", ["f16", "c172x"])
def test_block_reproduces_bare_jsbsim_exactly(aircraft, tmp_path):
    ic = CASES[aircraft]
    n = round(T_END / H)
    blk = JSBSimBlock("plant", aircraft, inputs=[ELEV, AIL], outputs=OUTS, ic=ic, trim="full", dt=DT,
                      use_aircraft_data=False)
    ail0 = blk.trim_values[AIL]
    inputs = {ELEV: doublet(n, H, 0.5, 1.0, -0.2), AIL: doublet(n, H, 2.0, 0.5, 0.15, bias=ail0)}
    res = fly(blk, inputs, H, T_END, tmp_path / "block")
    ref = bare_loop(aircraft, ic, 1, inputs, OUTS, 2, tmp_path)
    got = np.column_stack([res[f"plant.{o}"] for o in OUTS])
    assert got.shape == ref.shape == (n + 1, len(OUTS))
    assert np.array_equal(got, ref)
    # the input really moved the aircraft (a test of nothing would pass too)
    q = res["plant.velocities/q-rad_sec"]
    assert np.ptp(q) > 0.02
    assert res.units[res.columns.index("plant.aero/alpha-deg")] == "deg"


def test_two_runs_and_two_blocks_are_identical(tmp_path):
    n = round(2.0 / H)
    inputs = {ELEV: doublet(n, H, 0.2, 0.5, -0.3)}
    blk = JSBSimBlock("plant", "f16", inputs=[ELEV], outputs=OUTS, dt=DT)
    r1 = fly(blk, inputs, H, 2.0, tmp_path / "a")
    r2 = fly(blk, inputs, H, 2.0, tmp_path / "b")  # the same block object, rerun
    blk2 = JSBSimBlock("plant", "f16", inputs=[ELEV], outputs=OUTS, dt=DT)
    r3 = fly(blk2, inputs, H, 2.0, tmp_path / "c")
    assert np.array_equal(r1.data, r2.data)
    assert np.array_equal(r1.data, r3.data)


def test_unconnected_inputs_keep_their_trimmed_value(tmp_path):
    blk = JSBSimBlock("plant", "c172x", inputs=["fcs/throttle-cmd-norm", AIL], outputs=["velocities/vc-kts"])
    assert blk.trim == "full"  # from aircraft/c172x/aircraft.toml
    assert blk.inputs[0].start == pytest.approx(blk.trim_values["fcs/throttle-cmd-norm"])
    assert 0.5 < blk.inputs[0].start < 1.0
    res = Simulator(Diagram([blk]), H, workdir=tmp_path).run(3.0)
    vc = res["plant.velocities/vc-kts"]
    assert abs(vc[-1] - 100.0) < 1.0  # trimmed flight held, not throttle 0


def test_misspelled_input_output_ic_and_constant_raise_clearly():
    with pytest.raises(ConfigurationError) as e:
        JSBSimBlock("plant", "f16", inputs=["fcs/elevator-cmd-nrom"])
    msg = str(e.value)
    assert "'plant'" in msg and "'f16'" in msg and "fcs/elevator-cmd-nrom" in msg
    assert "fcs/elevator-cmd-norm" in msg and "silently" in msg

    with pytest.raises(ConfigurationError, match=r"output property 'aero/alpha-degs'.*aero/alpha-deg"):
        JSBSimBlock("plant", "c172x", outputs=["aero/alpha-degs"])
    with pytest.raises(ConfigurationError, match=r"initial-condition property 'ic/vc-kt'.*ic/vc-kts"):
        JSBSimBlock("plant", "c172x", ic={"vc-kt": 90.0})
    with pytest.raises(ConfigurationError, match=r"constant property 'fcs/fbw-overide'.*fcs/fbw-override"):
        JSBSimBlock("plant", "f16", properties={"fcs/fbw-overide": 1})
    with pytest.raises(ConfigurationError, match=r"input property 'aero/alpha-deg' is read-only"):
        JSBSimBlock("plant", "f16", inputs=["aero/alpha-deg"])
    with pytest.raises(ConfigurationError, match=r"no JSBSim model 'f61'.*f16"):
        JSBSimBlock("plant", "f61")


def test_dt_must_divide_the_step():
    with pytest.raises(ConfigurationError, match=r"dt = 0.00833333333333 s does not divide .* h = 0.01 s"):
        JSBSimBlock("plant", "f16", outputs=OUTS[:1], step_size=0.01)
    blk = JSBSimBlock("plant", "f16", outputs=OUTS[:1])
    with pytest.raises(ConfigurationError, match=r"h/dt = 1.2"):
        Simulator(Diagram([blk]), 0.01).run(1.0)
    # a multiple runs, with n = 3 JSBSim steps per block step
    res = Simulator(Diagram([blk]), 1.0 / 40.0).run(0.5)
    assert res.status == "completed" and len(res.time) == 21


def test_trim_failure_names_aircraft_and_condition():
    with pytest.raises(ConfigurationError) as e:
        JSBSimBlock("plant", "c172x", ic={"vc-kts": 400.0, "h-sl-ft": 6000.0}, trim="longitudinal")
    msg = str(e.value)
    assert "'c172x'" in msg and "longitudinal trim failed" in msg
    assert "400.0 KCAS" in msg and "6000 ft MSL" in msg
    assert "Failed" in msg  # JSBSim's trim report is attached


def test_trim_mode_requirements_and_other_modes():
    with pytest.raises(ConfigurationError, match="targetNlf"):
        JSBSimBlock("plant", "f16", trim="pullup")
    with pytest.raises(ConfigurationError, match="phi-deg"):
        JSBSimBlock("plant", "f16", trim="turn")
    with pytest.raises(ConfigurationError, match="trim must be one of"):
        JSBSimBlock("plant", "f16", trim="custom")
    blk = JSBSimBlock("plant", "c172x", ic={"phi-deg": 30.0}, trim="turn", outputs=["attitude/phi-deg"])
    assert blk.trim_values["attitude/phi-deg"] == pytest.approx(30.0, abs=0.5)


def test_files_land_in_the_workdir_only(tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    watched = [JSBSIM_ROOT, JSBSIM_ROOT / "aircraft" / "c172x"]  # site-packages/jsbsim
    in_repo = (PROJECT_ROOT / "JSBout172B.csv").exists()
    before = {d: sorted(os.listdir(d)) for d in watched}
    blk = JSBSimBlock("plant", "c172x", inputs=[ELEV], outputs=OUTS[:2])
    res = Simulator(Diagram([blk]), H, workdir=tmp_path / "run").run(1.0)
    assert res.status == "completed"
    assert os.listdir(cwd) == []
    assert {d: sorted(os.listdir(d)) for d in watched} == before
    assert (PROJECT_ROOT / "JSBout172B.csv").exists() == in_repo
    assert (tmp_path / "run" / "plant" / "JSBout172B.csv").is_file()


@pytest.mark.parametrize("aircraft", ["f16", "c172x"])
def test_control_signs_are_as_documented(aircraft, tmp_path):
    """+elevator pitches down, +aileron rolls right, +rudder yaws left (aircraft.toml says so)."""
    expect = {"pitch": ("velocities/q-rad_sec", -1), "roll": ("velocities/p-rad_sec", 1),
              "yaw": ("velocities/r-rad_sec", -1)}
    data = load_aircraft_data(aircraft)
    for axis, (rate, sign) in expect.items():
        cmd = data.controls[axis].property
        blk = JSBSimBlock("plant", aircraft, inputs=[cmd], outputs=[rate])
        x0 = blk.trim_values[cmd]
        push = FunctionBlock("stick", [], ["u"], lambda t, u, x0=x0: (x0 + 0.3,))
        d = Diagram([push, blk])
        d.connect("stick.u", f"plant.{cmd}")
        res = Simulator(d, H, workdir=tmp_path / axis).run(0.5)
        assert sign * res[f"plant.{rate}"][-1] > 1e-3, (axis, res[f"plant.{rate}"][-1])


def test_log_is_captured_not_printed(capfd):
    blk = JSBSimBlock("plant", "c172x", outputs=OUTS[:1])
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    text = blk.log_text()
    assert "Cessna C-172" in text and "Trim" in text
    assert all(m.level in {"BULK", "DEBUG", "INFO", "WARN", "ERROR", "FATAL", "STDOUT"} for m in blk.log)


def test_log_printed_when_not_captured(capsys):
    blk = JSBSimBlock("plant", "f16", outputs=OUTS[:1], capture_log=False)
    assert blk.log == []
    assert "General Dynamics F-16A" in capsys.readouterr().out


def test_terrain_input_is_direct_feedthrough_to_agl(tmp_path):
    terr = "position/terrain-elevation-asl-ft"
    blk = JSBSimBlock("plant", "c172x", inputs=[ELEV, terr],
                      outputs=["position/h-agl-ft", "aero/alpha-deg", ELEV])
    assert blk.inputs[1].unit == "ft"
    assert blk.output_dependencies() == {0: (1,), 1: (), 2: (0,)}
    blk.setup(RunContext(0.0, 1.0, H, tmp_path))
    try:
        blk.initialize(0.0)
        get = blk.output_getter((0, 1, 2))
        set_ = blk.input_setter((0, 1))
        agl0 = get(0.0)[0]
        set_((0.1, 1000.0))
        agl1, _, e = get(0.0)
        assert agl1 == pytest.approx(agl0 - 1000.0, abs=1e-4)
        assert e == 0.1
    finally:
        blk.terminate()
    assert blk.fdm is None


def test_floor_and_ground_contact_stop_the_run(tmp_path):
    ic = {"h-sl-ft": 300.0, "vc-kts": 100.0}
    for kw, pattern in [({"floor_agl_ft": 50.0}, "below floor_agl_ft = 50 ft"),
                        ({"stop_on_ground": True}, r"ground contact \((gear|contact)/unit")]:
        blk = JSBSimBlock("plant", "c172x", inputs=[ELEV], outputs=["position/h-agl-ft"], ic=ic, **kw)
        push = FunctionBlock("stick", [], ["e"], lambda t, u: (0.6,))
        d = Diagram([push, blk])
        d.connect("stick.e", f"plant.{ELEV}")
        with pytest.raises(SimulationError, match=pattern) as e:
            Simulator(d, H, workdir=tmp_path).run(20.0)
        assert e.value.block == "plant" and 1.0 < e.value.time < 10.0
        assert e.value.result is not None and len(e.value.result.time) > 10
    with pytest.raises(ConfigurationError, match="touches the ground at t = 0"):
        JSBSimBlock("plant", "c172x", ic={"h-agl-ft": 3.0, "vc-kts": 0.0}, trim=None, stop_on_ground=True)


def test_jsbsim_stop_is_an_error(tmp_path):
    blk = JSBSimBlock("plant", "c172x", inputs=["simulation/terminate"], outputs=OUTS[:1])
    src = FunctionBlock("src", [], ["stop"], lambda t, u: (1.0 if t >= 0.5 else 0.0,))
    d = Diagram([src, blk])
    d.connect("src.stop", "plant.simulation/terminate")
    with pytest.raises(SimulationError, match=r"run\(\) returned False") as e:
        Simulator(d, H, workdir=tmp_path).run(2.0)
    assert e.value.time == pytest.approx(0.5)


def test_aircraft_variant_from_aircraft_path(tmp_path):
    """A project aircraft with its own XML: a copy of the wheel's f16 with an aircraft.toml."""
    root = tmp_path / "proj"
    shutil.copytree(JSBSIM_ROOT / "aircraft" / "f16", root / "aircraft" / "f16v")
    (root / "aircraft" / "f16v" / "f16.xml").rename(root / "aircraft" / "f16v" / "f16v.xml")
    (root / "aircraft" / "f16v" / "aircraft.toml").write_text(
        '[aircraft]\nname = "f16v"\njsbsim_model = "f16v"\n'
        '[initial_conditions]\n"ic/h-sl-ft" = 12000.0\n"ic/vc-kts" = 350.0\n[trim]\nmode = "longitudinal"\n'
    )
    assert "f16v" in available_aircraft(root)
    n = round(1.0 / H)
    inputs = {ELEV: doublet(n, H, 0.2, 0.3, -0.2)}
    blk = JSBSimBlock("plant", "f16v", inputs=[ELEV], outputs=OUTS, aircraft_path=root)
    assert blk.trim_values["position/h-sl-ft"] == pytest.approx(12000.0)
    ref = JSBSimBlock("plant", "f16", inputs=[ELEV], outputs=OUTS, trim="longitudinal",
                      ic={"h-sl-ft": 12000.0, "vc-kts": 350.0}, use_aircraft_data=False)
    a = fly(blk, inputs, H, 1.0, tmp_path / "a")
    b = fly(ref, inputs, H, 1.0, tmp_path / "b")
    assert np.array_equal(a.data, b.data)  # same XML, wheel engines found as fallback


def test_units_from_suffix():
    assert unit_of("aero/alpha-deg") == "deg"
    assert unit_of("velocities/vt-fps") == "ft/s"
    assert unit_of("velocities/vc-kts") == "kt"
    assert unit_of("fcs/elevator-cmd-norm") == ""
    assert unit_of("velocities/p-rad_sec") == "rad/s"
    assert unit_of("aero/qbar-psf") == "psf"
    assert unit_of("propulsion/engine[1]/thrust-lbs") == "lbf"
    assert unit_of("accelerations/Nz") == ""
    assert unit_of("position/h-sl-ft") == "ft"


@pytest.mark.parametrize("aircraft", ["f16", "c172x"])
def test_project_aircraft_data_is_consistent_with_the_model(aircraft):
    data = load_aircraft_data(aircraft)
    assert data is not None and data.jsbsim_model == aircraft
    raw = tomllib.loads((PROJECT_ROOT / "aircraft" / aircraft / "aircraft.toml").read_text())
    assert set(data.limits) == {"alpha_max", "alpha_min", "nz_max", "nz_min", "bank_max",
                                "airspeed_max", "airspeed_min"}
    assert all(lim.source and lim.rationale for lim in data.limits.values())
    assert set(data.controls) == {"pitch", "roll", "yaw", "throttle"}
    assert raw["aircraft"]["name"] == aircraft
    props = sorted({lim.property for lim in data.limits.values()})
    cmds = [c.property for c in data.controls.values()]
    # every named property exists with the right access (the block checks it at load)
    blk = JSBSimBlock("plant", aircraft, inputs=cmds, outputs=props)
    assert blk.trim == data.trim
    # the trimmed default condition lies inside the envelope
    first = Simulator(Diagram([blk]), H).run(H)
    for lim in data.limits.values():
        assert lim.margin(first[f"plant.{lim.property}"][0]) > 0, lim.name


def test_limit_margin_signs():
    up = Limit("a", "aero/alpha-deg", "upper", 10.0)
    lo = Limit("b", "aero/alpha-deg", "lower", -5.0)
    ab = Limit("c", "attitude/phi-deg", "abs", 60.0)
    assert up.margin(8.0) == 2.0 and up.margin(12.0) == -2.0
    assert lo.margin(-4.0) == 1.0 and lo.margin(-6.0) == -1.0
    assert ab.margin(-50.0) == 10.0 and ab.margin(70.0) == -10.0


def test_no_state_support():
    assert JSBSimBlock.supports_state is False


def test_two_aircraft_in_one_diagram_keep_their_own_logs(tmp_path):
    a = JSBSimBlock("jet", "f16", outputs=["position/h-sl-ft"])
    b = JSBSimBlock("cessna", "c172x", outputs=["position/h-sl-ft"])
    res = Simulator(Diagram([a, b]), H, workdir=tmp_path).run(1.0)
    assert res.status == "completed"
    assert "F-16A" in a.log_text() and "Cessna" not in a.log_text()
    assert "Cessna C-172" in b.log_text() and "F-16A" not in b.log_text()
    assert res["jet.position/h-sl-ft"][0] == pytest.approx(10000.0)
    assert res["cessna.position/h-sl-ft"][0] == pytest.approx(5000.0)


def test_run_reports_off_gives_the_same_flight_without_the_reports(tmp_path):
    import jsbsim

    # a c172x pushed into the ground: JSBSim reports the gear contacts (INFO) only at a debug level above 0
    ic = {"h-sl-ft": 300.0, "vc-kts": 100.0}
    runs = {}
    level = jsbsim.FGFDMExec(None).get_debug_level()
    for reports in (True, False):
        blk = JSBSimBlock("plant", "c172x", inputs=[ELEV], outputs=["position/h-agl-ft", "velocities/q-rad_sec"],
                          ic=ic, run_reports=reports, stop_on_ground=True)
        push = FunctionBlock("stick", [], ["e"], lambda t, u: (0.6,))
        d = Diagram([push, blk])
        d.connect("stick.e", f"plant.{ELEV}")
        with pytest.raises(SimulationError, match="ground contact") as e:
            Simulator(d, H, workdir=tmp_path / str(reports)).run(20.0)
        runs[reports] = (e.value.result.data, blk.log_text())
    np.testing.assert_array_equal(runs[True][0], runs[False][0])
    assert "GEAR_CONTACT" in runs[True][1] and "GEAR_CONTACT" not in runs[False][1]
    assert jsbsim.FGFDMExec(None).get_debug_level() == level  # restored after every step
