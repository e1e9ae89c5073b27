"""Export of safety filters as FMUs (issue 6): validity, C only, tunable parameters, drop-in replacement."""

from __future__ import annotations

import json
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from testbed.barriers import DesignModel, Linear, ZeroingCBF
from testbed.campaign.runner import run_campaign
from testbed.campaign.spec import load_campaign
from testbed.core import ConfigurationError, SimulationResult
from testbed.export import ExportError, export_filter, export_fmu, load_filter, tunable_filter
from testbed.filters import Backup, SafetyFilter
from testbed.filters.cases import acc
from testbed.filters.cases import missile as ms

ROOT = Path(__file__).resolve().parents[1]
ACC = ROOT / "campaigns" / "acc_cbf.toml"
MISSILE = ROOT / "campaigns" / "missile_alpha_hocbf.toml"
F16 = ROOT / "campaigns" / "f16_envelope.toml"


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    return {
        "acc1": export_filter(ACC, d / "acc_case1.fmu", fmi_version=2),
        "acc2": export_filter(ACC, d / "acc_case2.fmu", fmi_version=3, run=1),
        "missile": export_filter(MISSILE, d / "missile_alpha.fmu", fmi_version=3, run=2),
        "f16": export_filter(F16, d / "f16_protection.fmu", fmi_version=2, block="protection"),
    }


def _open(ex, tmp_path, name="x"):
    from testbed.fmi import make_instance, open_fmu

    arch = open_fmu(ex.path, tmp_path / name)
    inst = make_instance(arch, "cs", name)
    inst.instantiate()
    inst.enter_initialization(0.0, None, None)
    inst.exit_initialization()
    by = {v.name: v.valueReference for v in arch.md.modelVariables}
    return inst, by


def _mixed_getter(inst, vr, names):
    """A getter of float outputs and the Integer ``status`` (in that order of names)."""
    integer = "Integer" if inst.FMI_MAJOR == 2 else "Int32"
    getters = [inst.value_getter(integer if n == "status" else "Real" if inst.FMI_MAJOR == 2 else "Float64",
                                 [vr[n]]) for n in names]
    return lambda: [g()[0] for g in getters]


# -- the FMU itself -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["acc1", "acc2", "missile", "f16"])
def test_fmu_passes_fmpy_validation(fmus, key):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus[key].path)) == []


@pytest.mark.parametrize("key", ["acc1", "missile"])
def test_binary_is_c_only(fmus, key, tmp_path):
    ldd = shutil.which("ldd")
    if ldd is None:
        pytest.skip("ldd not available")
    with zipfile.ZipFile(fmus[key].path) as zf:
        libs = [n for n in zf.namelist() if n.startswith("binaries/") and n.endswith(".so")]
        assert len(libs) == 1
        zf.extract(libs[0], tmp_path)
    out = subprocess.run([ldd, str(tmp_path / libs[0])], capture_output=True, text=True).stdout
    assert "libm" in out or "libc" in out
    assert "python" not in out.lower(), out
    nm = subprocess.run(["nm", "-D", "--defined-only", str(tmp_path / libs[0])], capture_output=True, text=True).stdout
    assert "DoStep" in nm and "tb_filter_step" not in nm  # FMI entry points only


def test_sources_rebuild_to_the_same_filter(fmus, tmp_path):
    ex = fmus["missile"]
    work = tmp_path / "unz"
    with zipfile.ZipFile(ex.path) as zf:
        zf.extractall(work)
    names = sorted(p.name for p in (work / "sources").iterdir())
    for f in ("tbx.c", "filter_model.c", "tb_core.c", "tb_model.h", "filter_config.h", "fmu_variant.c", "plant_api.h",
              "fmi3_wrapper.c", "fmi3Functions.h", "buildDescription.xml"):
        assert f in names
    lib = next((work / "binaries").rglob("*.so"))
    lib.unlink()
    srcs = sorted(str(p) for p in (work / "sources").glob("*.c"))
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", f"-I{work / 'sources'}", *srcs, "-o", str(lib), "-lm"],
                   check=True)
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for p in sorted(work.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(work).as_posix())
    from fmpy import simulate_fmu

    inp = _missile_input()
    a = simulate_fmu(str(ex.path), stop_time=1.0, output_interval=0.01, input=inp, output=["delta", "status"])
    b = simulate_fmu(str(rebuilt), stop_time=1.0, output_interval=0.01, input=inp, output=["delta", "status"])
    np.testing.assert_array_equal(a["delta"], b["delta"])


@pytest.mark.parametrize("key", ["acc1", "f16", "missile"])
def test_sources_are_strict_c99(fmus, key, tmp_path):
    """What a user builds with another compiler: plain C99, no warnings but casadi's unused arguments."""
    with zipfile.ZipFile(fmus[key].path) as zf:
        zf.extractall(tmp_path)
    src = tmp_path / "sources"
    for c in sorted(src.glob("*.c")):
        proc = subprocess.run(["gcc", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-pedantic", "-Wall", "-Wextra",
                               "-Wno-unused-parameter", "-Wno-unused-const-variable", "-Werror", f"-I{src}", "-c",
                               str(c), "-o", str(tmp_path / (c.stem + ".o"))], capture_output=True, text=True)
        assert proc.returncode == 0, f"{c.name}:\n{proc.stderr}"


@pytest.mark.parametrize("key", ["acc1", "missile"], ids=["fmi2", "fmi3"])
def test_fmpy_build_platform_binary_rebuilds_the_fmu(fmus, key, tmp_path):
    """The route a Windows or macOS user takes: fmpy builds the binary from sources/ with CMake."""
    from conftest import rebuilt_by_fmpy, same_simulation

    same_simulation(fmus[key].path, rebuilt_by_fmpy(fmus[key].path, tmp_path), skip=("solve_time",))


def _missile_input():
    t = np.linspace(0.0, 1.0, 101)
    dt = np.dtype([("time", float), ("alpha", float), ("q", float), ("V", float), ("altitude", float),
                   ("delta_m", float), ("delta_nom", float)])
    a = np.zeros(t.size, dt)
    a["time"] = t
    a["alpha"] = np.radians(12.0) * t  # pitching up past the 10 deg limit
    a["q"] = np.radians(12.0)
    a["V"] = 238.0
    a["delta_nom"] = -0.3
    return a


def test_loads_in_simulate_fmu_and_filters(fmus):
    from fmpy import simulate_fmu

    res = simulate_fmu(str(fmus["missile"].path), stop_time=1.0, output_interval=0.01, input=_missile_input(),
                       output=["delta", "status", "alpha_max.h", "slack"])
    assert np.all(np.abs(res["delta"]) <= np.radians(20.0) + 1e-12)
    assert set(np.unique(res["status"])) <= {0.0, 1.0, 2.0}
    act = res["status"] == 1.0
    assert act.any() and np.all(res["delta"][act] > -0.3)  # where it acts it reduces the pitch-up command
    assert np.all(res["delta"][res["status"] == 0.0] == -0.3)  # elsewhere the nominal passes unchanged
    # fmpy records the outputs of [t, t + dt] at t + dt: h lags the input ramp by one interval
    h = np.radians(10.0) - np.radians(12.0) * res["time"][:-1]
    np.testing.assert_allclose(res["alpha_max.h"][1:], h, atol=1e-12)


def test_output_dependencies_are_declared(fmus):
    from fmpy import read_model_description

    md = read_model_description(str(fmus["acc1"].path))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["u"] == ["p", "u_nom", "v", "v0", "z"]  # direct feedthrough
    assert deps["B.h"] == ["v", "v0", "z"]
    assert deps["V.V"] == ["v"]
    params = [v.name for v in md.modelVariables if v.causality == "parameter"]
    assert params == ["B.gamma", "B.h_offset", "V.rate", "weight.u", "V.penalty", "u_min", "u_max", "slack_penalty"]
    assert all(v.variability == "tunable" for v in md.modelVariables if v.causality == "parameter")
    # a user of another FMI tool reads the codes from the model description
    descr = {v.name: v.description or "" for v in md.modelVariables if v.causality == "output"}
    assert "2 infeasible" in descr["status"] and "3 solver failure" in descr["status"]
    assert "2 clipped nominal (the fallback)" in descr["policy"]
    # the codes are Integer outputs with discrete variability (FMI 3.0: Int32), the rest Real
    types = {v.name: (v.type, v.variability) for v in md.modelVariables if v.causality == "output"}
    for code in ("status", "policy", "active_set"):
        assert types[code] == ("Integer", "discrete"), code
    assert types["u"] == ("Real", "continuous") and types["B.h"] == ("Real", "continuous")
    md3 = read_model_description(str(fmus["acc2"].path))
    assert {v.name: v.type for v in md3.modelVariables}["status"] == "Int32"
    assert descr["u"].startswith("filtered command") and "barrier value" in descr["B.h"]
    assert "CLF slack of V" == descr["V.delta"] and "QP row B" in descr["B.margin"]
    assert all(descr.values())


def test_ports_match_the_python_block(fmus, tmp_path):
    from testbed.blocks.fmu_block import FMUBlock
    from testbed.filters import SafetyFilterBlock

    _, blk = load_filter(F16, "protection")
    py = SafetyFilterBlock("p", filter=blk.filter)
    fb = FMUBlock("p", fmus["f16"].path)
    assert [p.name for p in fb.inputs] == [p.name for p in py.inputs]
    assert [p.name for p in fb.outputs] == [p.name for p in py.outputs if p.name != "elevator_nom"]
    assert [p.unit for p in fb.inputs] == [p.unit for p in py.inputs]
    # the codes come through typed ports, as exact floats on the bus
    types = {p.name: p.type for p in fb.outputs}
    assert types["status"] == types["policy"] == types["active_set"] == "Int32" and types["elevator"] == "Float64"


# -- drop-in replacement in the campaigns -------------------------------------------------------------------------
def _compare_runs(tmp_path, campaign: Path, block: str, run: int, fmu: Path, stop: float | None = None):
    c = load_campaign(campaign, check_build=False)
    cfg = json.loads(json.dumps(c.runs[run].config))
    if stop is not None:
        cfg["simulation"]["stop_time"] = stop
    py = tmp_path / "py.json"
    py.write_text(json.dumps(cfg))
    cfg["blocks"][block] = {"kind": "fmu", "path": str(fmu)}  # the one-block replacement
    fm = tmp_path / "fmu.json"
    fm.write_text(json.dumps(cfg))
    a = run_campaign(py, tmp_path / "a", workers=1, report=False)
    b = run_campaign(fm, tmp_path / "b", workers=1, report=False)
    assert a.records[0]["status"] == b.records[0]["status"] != "error", b.records[0]["message"]
    ta = SimulationResult.from_csv(next((tmp_path / "a" / "runs").glob("*/timeseries.csv")))
    tb = SimulationResult.from_csv(next((tmp_path / "b" / "runs").glob("*/timeseries.csv")))
    return ta, tb


def test_acc_campaign_with_fmu_true_gives_the_same_commands(tmp_path):
    """One line, fmu = true, swept against the Python filter: both oracle runs, every criterion, same numbers."""
    import tomllib

    raw = tomllib.loads(ACC.read_text())
    raw["sweep"]["grid"] = {"cbf.fmu": [False, True]}
    raw["simulation"]["stop_time"] = 20.0
    raw["sweep"]["zip"]["simulation.stop_time"] = [20.0, 12.0]  # case 2 shortened: its final-value criteria may fail
    path = tmp_path / "acc_fmu.json"
    path.write_text(json.dumps(raw))
    res = run_campaign(path, tmp_path / "out", workers=2, report=False)
    recs = {(r["params"]["nominal.law"], r["params"]["cbf.fmu"]): r for r in res.records}
    assert len(recs) == 4 and all(r["status"] != "error" for r in recs.values())
    for law in ("hold", "speed"):
        py, fm = recs[(law, False)], recs[(law, True)]
        assert [c["passed"] for c in py["criteria"]] == [c["passed"] for c in fm["criteria"]]
        assert py["filters"]["cbf"]["min_h"] == fm["filters"]["cbf"]["min_h"]
        ta, tb = (SimulationResult.from_csv(tmp_path / "out" / "runs" / r["run_id"] / "timeseries.csv")
                  for r in (py, fm))
        np.testing.assert_allclose(tb["cbf.u"], ta["cbf.u"], rtol=1e-9, atol=0)
        np.testing.assert_array_equal(tb["cbf.status"], ta["cbf.status"])
        np.testing.assert_allclose(tb["cbf.B.h"], ta["cbf.B.h"], rtol=1e-9, atol=1e-12)
        # the FMU has no echo output of its nominal input: the input's signal is recorded under the same column,
        # so the deviation statistics are the Python filter's
        np.testing.assert_array_equal(tb["cbf.u_nom"], ta["cbf.u_nom"])
        for key in ("fraction_active", "activation_episodes", "infeasible_steps", "fallback_steps", "max_deviation",
                    "mean_deviation"):
            assert fm["filters"]["cbf"][key] == py["filters"]["cbf"][key], key
        assert py["filters"]["cbf"]["max_deviation"] > 0
        assert fm["filters"]["cbf"]["engine"].startswith("fmu (") and py["filters"]["cbf"]["engine"] == "c"
    assert recs[("hold", True)]["status"] == "passed"
    import pandas as pd

    summary = pd.read_csv(tmp_path / "out" / "summary.csv")
    engines = dict(zip(summary["cbf.fmu"], summary["cbf.engine"]))
    assert engines[False] == "c" and engines[True].startswith("fmu (")
    from testbed.campaign.report import write_report

    html = write_report(tmp_path / "out").read_text()
    assert html.count('<td class="l">fmu (cbf_') == 2 and html.count('<td class="l">c</td>') == 2  # engine column


def test_exported_fmu_path_replaces_the_block(fmus, tmp_path):
    ta, tb = _compare_runs(tmp_path, ACC, "cbf", 0, fmus["acc1"].path)
    np.testing.assert_allclose(tb["cbf.u"], ta["cbf.u"], rtol=1e-9, atol=0)
    np.testing.assert_array_equal(tb["cbf.status"], ta["cbf.status"])


def test_f16_envelope_campaign_with_the_fmu_gives_the_same_commands(fmus, tmp_path):
    ta, tb = _compare_runs(tmp_path, F16, "protection", 0, fmus["f16"].path, stop=4.0)
    # a plain kind = "fmu" block recognises the exported filter: its statistics reach summary.csv
    import pandas as pd

    sa, sb = (pd.read_csv(tmp_path / d / "summary.csv") for d in ("a", "b"))
    for col in ("protection.fraction_active", "protection.infeasible_steps", "protection.fallback_steps",
                "protection.min_h", "protection.max_deviation"):
        assert col in sb.columns, col
        np.testing.assert_allclose(sb[col], sa[col], rtol=1e-9, err_msg=col)
    assert sb["protection.fraction_active"].iloc[0] > 0
    np.testing.assert_allclose(tb["protection.elevator"], ta["protection.elevator"], rtol=1e-9, atol=0)
    np.testing.assert_array_equal(tb["protection.status"], ta["protection.status"])
    assert np.any(ta["protection.status"] == 1)  # the protection acted in this window
    np.testing.assert_allclose(tb["plane.aero/alpha-deg"], ta["plane.aero/alpha-deg"], rtol=1e-9)


# -- tunable parameters -------------------------------------------------------------------------------------------
def test_tunable_parameters_change_the_fmu_at_run_time(fmus, tmp_path):
    inst, vr = _open(fmus["missile"], tmp_path)
    ins = ["alpha", "q", "V", "altitude", "delta_m", "delta_nom"]
    set_in = inst.float_setter([vr[n] for n in ins])
    get = _mixed_getter(inst, vr, ["delta", "status", "alpha_max.psi1"])
    step = inst.stepper()
    x = [np.radians(8.0), np.radians(10.0), 238.0, 0.0, -0.2, -0.3]
    ref = ms.alpha_filter(3.0, 5.0, compiled=False)
    set_in(x)
    d0, s0, psi0 = get()
    assert s0 == 1.0 and d0 == pytest.approx(ref.solve(x[:2], [-0.3], x[2:5]).u[0], rel=1e-12)
    step(0.0, 0.002)
    inst.float_setter([vr["alpha_max.gamma1"], vr["delta_max"]])([1.0, 0.3])
    d1, _, psi1 = get()
    ref2 = ms.alpha_filter(1.0, 5.0, compiled=False)
    assert psi1 == pytest.approx(ref2.decode(ref2.python_step(x)).logs["alpha_max.psi1"], rel=1e-12)
    assert d1 == pytest.approx(ref2.solve(x[:2], [-0.3], x[2:5]).u[0], rel=1e-12) and d1 != d0
    from testbed.fmi import FmiCallError

    with pytest.raises(FmiCallError):
        inst.float_setter([vr["alpha_max.gamma2"]])([-1.0])  # a gain must stay positive
    inst.float_setter([vr["delta_min"]])([0.5])  # above delta_max = 0.3: refused at the next evaluation
    with pytest.raises(FmiCallError, match="Error"):
        get()
    inst.terminate()
    inst.free()


def test_python_set_tunables_equals_a_rebuilt_filter():
    f = tunable_filter(acc.case1_filter(compiled="auto"), compiled="auto")
    g = acc.case1_filter(compiled=False)
    rng = np.random.default_rng(4)
    xs = [[0.0, rng.uniform(10, 25), rng.uniform(20, 100)] for _ in range(30)]
    for x in xs:
        a, b = f.solve(x, [acc.rolling_resistance(x[1])]), g.solve(x, [acc.rolling_resistance(x[1])])
        assert a.u[0] == pytest.approx(b.u[0], rel=1e-9) and a.status == b.status
    f.set_tunables({"B.gamma": 2.0, "u_max": 2000.0})
    cbf, clf = acc.case1_barriers()
    h = ZeroingCBF(cbf.h, Linear(2.0), name="B")
    g2 = SafetyFilter(acc.acc_model(), [h], clf=[clf], weight=2.0 / acc.M**2, backend="active_set",
                      compiled=False, u_max=[2000.0])
    for x in xs:
        for eng in ("c", "python"):
            a = f.solve(x, [acc.rolling_resistance(x[1])], engine=eng)
            b = g2.solve(x, [acc.rolling_resistance(x[1])])
            assert a.u[0] == pytest.approx(b.u[0], rel=1e-9, abs=1e-9) and a.status == b.status
    with pytest.raises(ConfigurationError, match="B.gamma"):
        f.set_tunables({"B.gamma": 0.0})
    with pytest.raises(ConfigurationError, match="lower bound"):
        f.set_tunables(u_min=3000.0, u_max=2500.0)
    with pytest.raises(ConfigurationError, match="unknown tunable"):
        f.set_tunables(gamma=1.0)


def test_design_model_tunables_are_parameters_not_ports():
    m = DesignModel.linear([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], state_names=["x", "v"], input_names=["a"],
                           u_min=-1.0, u_max=1.0)
    mt = m.with_parameters(["x_max"], [2.0], ["m"])
    f = SafetyFilter(mt, [ZeroingCBF(lambda mm: mm["x_max"] - mm["x"], [1.0, 2.0], name="wall")],
                     backend="active_set", compiled="auto")
    assert f.input_names == ["x", "v", "a_nom"]
    assert "x_max" in f.tunable_names
    r1 = f.solve([1.9, 0.5], [1.0]).u[0]
    f.set_tunables(x_max=5.0)
    r2 = f.solve([1.9, 0.5], [1.0]).u[0]
    assert r1 < r2 == pytest.approx(1.0)  # far from the moved wall the nominal passes


# -- refusals -----------------------------------------------------------------------------------------------------
def test_python_backup_controller_is_refused(tmp_path):
    model = acc.acc_model()
    cbf, _ = acc.case1_barriers()
    f = SafetyFilter(model, [cbf], policy=Backup(lambda x, p, u: [0.0]), compiled=False)
    with pytest.raises(ExportError, match="Backup"):
        export_fmu(f, tmp_path / "b.fmu")


@pytest.mark.parametrize("text, msg", [
    ('[blocks.p]\nkind = "envelope_protection"\naircraft = "f16"\ndesign = "cruise_350kt_10kft"\nbypass = true\n',
     "bypass"),
    ('[blocks.s]\nkind = "step"\ntime = 1.0\namplitude = 1.0\n', "no safety-filter blocks"),
])
def test_unexportable_blocks_are_refused(tmp_path, text, msg):
    p = tmp_path / "f.toml"
    p.write_text(text)
    with pytest.raises(ConfigurationError, match=msg):
        load_filter(p)


def test_clarabel_filter_exports_with_the_active_set_enumeration(tmp_path):
    f = acc.case1_filter(backend="clarabel")
    tf = tunable_filter(f, compiled="auto")
    assert tf.backend.name == "active_set" and tf.engine == "c"
    x = [0.0, 22.0, 40.0]
    assert tf.solve(x, [200.0]).u[0] == pytest.approx(f.solve(x, [200.0]).u[0], rel=1e-6)


def test_cli_command(tmp_path, capsys):
    import argparse

    from testbed.export.cli import add_commands

    parser = argparse.ArgumentParser()
    add_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["export-filter", str(MISSILE), "--fmi", "2", "-o", str(tmp_path / "m.fmu")])
    assert args.fn(args) == 0
    out = capsys.readouterr().out
    assert "alpha_max.gamma1=1" in out and (tmp_path / "m.fmu").is_file()


def test_fmu_state_round_trip(fmus, tmp_path):
    inst, vr = _open(fmus["f16"], tmp_path)
    set_in = inst.float_setter([vr[n] for n in ("alpha", "q", "V", "theta", "elevator_nom")])
    get = _mixed_getter(inst, vr, ["elevator", "status", "alpha_max.psi1"])
    step = inst.stepper()
    set_in([0.40, 0.2, 600.0, 0.1, -1.0])
    before = list(get())
    step(0.0, 0.01)
    state = inst.get_state()
    set_in([0.0, 0.0, 650.0, 0.0, 0.0])
    assert list(get()) != before
    inst.set_state(state)
    assert list(get()) == before  # inputs, tunables and warm start restored
    inst.free_state(state)
    inst.terminate()
    inst.free()


# -- a time-varying limit is an input -----------------------------------------------------------------------------
_WALL = {
    "connections": ["push.y -> cbf.a_nom", "cbf.a -> plant.ux", "plant.x -> cbf.x", "plant.vx -> cbf.v",
                    "limit.y -> cbf.x_max"],
    "campaign": {"name": "moving_wall"},
    "simulation": {"stop_time": 10.0, "step_size": 0.01},
    "blocks": {
        "plant": {"kind": "fmu", "path": "builtin:point_mass",
                  "start_values": {"k": 0.0, "b": 0.0, "state.x": 0.0, "uy": 0.0}},
        "push": {"kind": "constant", "value": 1.0, "unit": "N"},
        # the wall closes in at 0.2 m/s from 3 m to 2 m between t = 1 s and t = 6 s
        "limit": {"kind": "ramp", "start": 1.0, "slope": -0.2, "offset": 3.0, "end": 6.0, "unit": "m"},
        "cbf": {"kind": "cbf_filter", "model": "linear",
                "model_options": {"A": [[0, 1], [0, 0]], "B": [[0], [1]], "state_names": ["x", "v"],
                                  "input_names": ["a"], "u_min": [-2.0], "u_max": [2.0],
                                  "state_units": ["m", "m/s"], "input_units": ["N"]},
                "measured": {"x_max": 3.0},
                "barriers": [{"name": "wall", "h": "x_max - x", "alpha": [2.0, 3.0]}]},
    },
    "criteria": [{"name": "behind_wall", "kind": "min", "signal": "cbf.wall.h", "limit": -0.2}],
    "sweep": {"grid": {"cbf.fmu": [False, True]}},
}


def test_a_measured_limit_is_an_fmu_input_and_tracks_the_python_filter(tmp_path):
    from fmpy import read_model_description

    path = tmp_path / "wall.json"
    path.write_text(json.dumps(_WALL))
    ex = export_filter(path, tmp_path / "wall.fmu", fmi_version=3)
    md = read_model_description(str(ex.path))
    by = {v.name: v for v in md.modelVariables}
    assert by["x_max"].causality == "input" and float(by["x_max"].start) == 3.0
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert "x_max" in deps["a"] and deps["wall.h"] == ["x", "x_max"]

    res = run_campaign(path, tmp_path / "out", workers=1, report=False)
    recs = {r["params"]["cbf.fmu"]: r for r in res.records}
    assert all(r["status"] == "passed" for r in recs.values()), [r["message"] for r in recs.values()]
    py, fm = (SimulationResult.from_csv(tmp_path / "out" / "runs" / recs[k]["run_id"] / "timeseries.csv")
              for k in (False, True))
    np.testing.assert_allclose(fm["cbf.a"], py["cbf.a"], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(fm["cbf.status"], py["cbf.status"])
    # the filter treats x_max as constant over a step (x_max' = 0 in the Lie derivatives), so behind a wall
    # closing at c it lags like the HOCBF chain h'' + (g1 + g2) h' + g1 g2 h = 0 driven by c: h -> -c (1/g1 + 1/g2)
    stats = recs[True]["filters"]["cbf"]
    assert stats["min_h"] == pytest.approx(-0.2 * (1 / 2.0 + 1 / 3.0), rel=0.03)
    assert stats == {**recs[False]["filters"]["cbf"], "engine": stats["engine"], "solve_time_p50":
                     stats["solve_time_p50"], "solve_time_p99": stats["solve_time_p99"]}
    assert stats["fraction_active"] > 0.5 and py["plant.x"][-1] == pytest.approx(2.0, abs=1e-3)


def test_envelope_protection_fmu_true_is_the_one_line_swap(tmp_path):
    import tomllib

    raw = tomllib.loads(F16.read_text())
    raw["simulation"]["stop_time"] = 3.0
    # the file's first scenario (protected F-16, full-aft stick), with the Python filter and with its FMU
    raw["sweep"]["zip"] = {k: v[:1] for k, v in raw["sweep"]["zip"].items()}
    raw["sweep"]["grid"] = {"stick.amplitude": [-1.0], "protection.fmu": [False, True]}
    point = {**{k: v[0] for k, v in raw["sweep"]["zip"].items()}, "stick.amplitude": -1.0}
    raw["criteria"] = [c for c in raw["criteria"] if all(point.get(k) == v for k, v in c.get("when", {}).items())]
    path = tmp_path / "f16_fmu.json"
    path.write_text(json.dumps(raw))
    res = run_campaign(path, tmp_path / "out", workers=1, report=False)
    recs = {r["params"]["protection.fmu"]: r for r in res.records}
    assert all(r["status"] != "error" for r in recs.values()), [r["message"] for r in recs.values()]
    assert [c["passed"] for c in recs[True]["criteria"]] == [c["passed"] for c in recs[False]["criteria"]]
    py, fm = (SimulationResult.from_csv(tmp_path / "out" / "runs" / recs[k]["run_id"] / "timeseries.csv")
              for k in (False, True))
    np.testing.assert_allclose(fm["protection.elevator"], py["protection.elevator"], rtol=1e-9, atol=0)
    np.testing.assert_array_equal(fm["protection.status"], py["protection.status"])
    st_py, st_fm = recs[False]["filters"]["protection"], recs[True]["filters"]["protection"]
    assert st_fm["engine"].startswith("fmu (") and st_py["engine"] == "c"
    assert st_fm["fraction_active"] == st_py["fraction_active"] > 0
    assert st_fm["max_deviation"] == pytest.approx(st_py["max_deviation"], rel=1e-9)


def test_barrier_outputs_carry_their_units(fmus):
    """h in the unit of the constraint, psi_i in that unit per second to the i (the Python block's ports alike)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmus["missile"].path))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["alpha_max.h"] == "rad" and units["alpha_max.psi1"] == "rad/s"
    md = read_model_description(str(fmus["acc1"].path))
    assert {v.name: v.unit for v in md.modelVariables}["B.h"] == "m"
