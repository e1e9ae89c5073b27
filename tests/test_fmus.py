"""The plant FMUs built from the casadi models (testbed.fmubuild): validity, numerics, structure, state."""

from __future__ import annotations

import math
import shutil
import subprocess
import zipfile
from ctypes import c_double
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.model_description import read_build_description
from fmpy.validation import validate_fmu

from testbed.fmubuild import FMUBuildError, build_fmus, fmu_variables, main
from testbed.models import get_model

MAIN = ("missile", "uam", "point_mass", "acc", "robot3r", "kuka_lwr", "cav", "first_order_plant", "two_satellites",
        "missile_planar", "helicopter_hover", "quadcopter")
VERSIONS = (2, 3)
KINDS = ("cs", "me")
H = 0.01

#: non-default initial state, time-varying input and parameters per model
SCENARIOS = {
    "missile": dict(x0={"alpha": 0.02, "q": -0.1}, p={"V": 250.0, "altitude": 1500.0, "Lambda": 0.8},
                    u=lambda t: [0.01 + 0.03 * math.sin(2.0 * t)]),
    "missile_sp": dict(x0={"alpha": 0.01}, p={"V": 220.0}, u=lambda t: [0.02 * math.cos(3.0 * t)]),
    "uam": dict(x0={"y": 5.0, "vx": 30.0, "theta": 0.05}, p={"m": 3000.0},
                u=lambda t: [9.9 + 0.5 * math.sin(t), 0.2 * math.cos(3.0 * t)]),
    "point_mass": dict(x0={"x": 1.0, "vy": 0.5}, p={"m": 2.0, "k": 3.0, "b": 0.5},
                       u=lambda t: [0.3 * math.sin(t), -0.2]),
    "first_order_plant": dict(x0={"x": 0.2}, p={"a": -1.5, "b": 0.8}, u=lambda t: [0.8 * math.cos(2.0 * t)]),
    # two circular orbits at 7.5 km/s (radius mu / v^2 = 7086 km), the second tilted by 138 deg, thrusting
    "two_satellites": dict(x0={"x1": 7.08623e6, "vy1": 7500.0, "x2": 7.0e6, "y2": 1.0e6, "vx2": -1000.0,
                               "vy2": -5567.0, "vz2": 5014.0}, p={"mu": 3.986004418e14},
                           u=lambda t: [0.5 * math.sin(t), 0.0, -0.3, 0.0, 0.2 * math.cos(3.0 * t), 0.1]),
    "missile_planar": dict(x0={"x": -3000.0, "chi": 0.3, "beta": 0.02, "r": -0.1},
                           p={"V": 250.0, "altitude": 1500.0, "Lambda": 0.8},
                           u=lambda t: [0.01 + 0.03 * math.sin(2.0 * t)]),
    "helicopter_hover": dict(x0={"x": 5.0, "z": 10.0, "vy": 1.0}, p={"Dx": 0.12, "Dz": 0.6},
                             u=lambda t: [0.5 * math.sin(t), -0.3, 0.2, 4.0 * math.cos(0.5 * t), 2.0, -1.0]),
    "quadcopter": dict(x0={"z": 2.0, "vx": 0.5, "phi": 0.05, "q": 0.1}, p={"lam1": 0.6, "m": 1.1},
                       u=lambda t: [2.6 + 0.2 * math.sin(3.0 * t), 2.7, 2.5, 2.7 - 0.1 * math.cos(t)]),
    # the force command saturates at the 0.2 g braking limit around t = 0.9 s
    "acc": dict(x0={"v": 18.0, "z": 60.0}, p={"m": 1500.0, "v0": 15.0, "cd": 0.2},
                u=lambda t: [-4000.0 * math.sin(2.0 * t), 0.3 * math.cos(3.0 * t)]),
    "robot3r": dict(x0={"q1": 0.3, "q3": -0.5, "dq2": 0.5}, p={"g0": 9.0},
                    u=lambda t: [30.0 + math.sin(t), 10.0 + 0.5 * math.cos(2.0 * t), 2.0]),
    "cav": dict(x0={"x": 12.0, "v": 16.0}, p={}, u=lambda t: [0.5 * math.sin(t), 0.3 * math.cos(2.0 * t), -0.1]),
    "kuka_lwr": dict(x0={"q2": 0.4, "q4": -0.8, "q6": 0.3, "dq1": 0.2}, p={"g0": 9.81},
                     u=lambda t: [0.5 * math.sin(t), -5.0, 0.2, 8.0 + math.cos(3.0 * t), 0.0, 0.3, 0.05]),
}


class Instance:
    """A minimal master for one FMU instance (FMI 2/3, CS/ME), collecting log messages."""

    def __init__(self, path: Path, unzipdir: Path, name: str = "inst"):
        self.md = read_model_description(str(path))
        self.version = int(self.md.fmiVersion[0])
        self.kind = "cs" if self.md.coSimulation is not None else "me"
        if not unzipdir.exists():
            extract(str(path), unzipdir=str(unzipdir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        ident = (self.md.coSimulation or self.md.modelExchange).modelIdentifier
        cls = {(2, "cs"): FMU2Slave, (2, "me"): FMU2Model, (3, "cs"): FMU3Slave, (3, "me"): FMU3Model}
        self.fmu = cls[(self.version, self.kind)](guid=self.md.guid, unzipDirectory=str(unzipdir),
                                                  modelIdentifier=ident, instanceName=name)
        self.messages: list[str] = []
        if self.version == 2:
            def logger(env, inst, status, category, message):
                self.messages.append(message.decode())
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(logger)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._cb = cb
            self.fmu.instantiate(callbacks=cb)
        else:
            def log3(env, status, category, message):
                self.messages.append(message.decode())
            self.fmu.instantiate(logMessage=log3)
        self.nx = sum(1 for v in self.md.modelVariables if v.name.startswith("state."))

    def set(self, values: dict[str, float]) -> None:
        if not values:
            return
        vrs = [self.vr[k] for k in values]
        vals = [float(v) for v in values.values()]
        (self.fmu.setReal if self.version == 2 else self.fmu.setFloat64)(vrs, vals)

    def get(self, names) -> np.ndarray:
        vrs = [self.vr[n] for n in names]
        return np.array((self.fmu.getReal if self.version == 2 else self.fmu.getFloat64)(vrs))

    def init(self, start: dict[str, float]) -> None:
        self.set(start)
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        if self.kind == "me":
            if self.version == 2:
                self.fmu.newDiscreteStates()
            else:
                self.fmu.updateDiscreteStates()
            self.fmu.enterContinuousTimeMode()

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(t, h)

    def derivatives(self) -> np.ndarray:
        dx = (c_double * self.nx)()
        if self.version == 2:
            self.fmu.getDerivatives(dx, self.nx)
        else:
            self.fmu.getContinuousStateDerivatives(dx, self.nx)
        return np.array(dx)

    def states(self) -> np.ndarray:
        x = (c_double * self.nx)()
        self.fmu.getContinuousStates(x, self.nx)
        return np.array(x)

    def set_states(self, x) -> None:
        self.fmu.setContinuousStates((c_double * self.nx)(*x), self.nx)

    def close(self) -> None:
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()


def _start(model, scen) -> dict[str, float]:
    start = {f"state.{k}": v for k, v in scen["x0"].items()}
    start.update(scen["p"])
    start.update(dict(zip(model.input_names, scen["u"](0.0))))
    return start


def _reference(model, scen, n_steps, max_step=None):
    return model.simulate(model.initial_state(scen["x0"]), scen["u"], model.parameter_vector(scen["p"]), H,
                          n_steps, max_step=max_step)


def _constant_input(scen):
    u0 = scen["u"](0.0)
    return dict(scen, u=lambda t: u0)


def _assert_close(actual, desired, rtol=1e-12):
    scale = np.maximum(np.abs(desired).max(axis=0), 1.0)
    err = np.abs(actual - desired) / scale
    assert err.max() <= rtol, f"max scaled error {err.max():.3g} > {rtol}"


# ---------------------------------------------------------------------------
# validity and interface
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("model", [*MAIN, "missile_sp"])
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("kind", KINDS)
def test_fmu_validates_and_declares_expected_variables(plant_fmus, model, version, kind):
    path = plant_fmus[(model, version, kind)]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    m = get_model(model)
    expected = [v.name for v in fmu_variables(m, version, kind)]
    assert [v.name for v in md.modelVariables] == expected
    assert md.fmiVersion.startswith(str(version))
    iface = md.coSimulation if kind == "cs" else md.modelExchange
    assert iface is not None and iface.modelIdentifier == model
    assert iface.canGetAndSetFMUstate and iface.canSerializeFMUstate
    # states, inputs, parameters, outputs as in the casadi model
    names = {v.name: v for v in md.modelVariables}
    for s in m.states:
        assert float(names[f"state.{s.name}"].start) == s.start
    for u in m.inputs:
        assert names[u.name].causality == "input"
    for p in m.parameters:
        assert names[p.name].causality == "parameter" and names[p.name].variability == "tunable"
    assert [v.name for v in md.modelVariables if v.causality == "output"] == list(m.output_names)
    with zipfile.ZipFile(path) as zf:
        files = set(zf.namelist())
    plat = "linux64" if version == 2 else "x86_64-linux"
    assert f"binaries/{plat}/{model}.so" in files
    assert "sources/buildDescription.xml" in files
    assert {f"sources/{s}" for s in read_build_description(str(path))[0].sourceFileSets[0].sourceFiles} <= files


def test_uam_input_bounds_are_declared(plant_fmus):
    md = read_model_description(str(plant_fmus[("uam", 3, "cs")]))
    v = {x.name: x for x in md.modelVariables}
    ubar = 0.5 * 9.81 * 1.5
    assert float(v["u1"].min) == 0.0 and float(v["u1"].max) == pytest.approx(2 * ubar)
    assert float(v["u2"].min) == pytest.approx(-ubar) and float(v["u2"].max) == pytest.approx(ubar)


@pytest.mark.parametrize("version", VERSIONS)
def test_output_dependencies_declared(plant_fmus, version):
    for model in MAIN:
        md = read_model_description(str(plant_fmus[(model, version, "cs")]))
        m = get_model(model)
        udeps, xdeps = m.output_dependencies(), m.output_state_dependencies()
        # co-simulation: an output depends on an input at the same instant only where the model has feedthrough
        # (the ACC's applied force u_applied = sat(u); no other output of these plants)
        assert md.outputs, model
        for i, o in enumerate(md.outputs):
            assert sorted(d.name for d in o.dependencies) == sorted(m.input_names[j] for j in udeps[i]), o.variable.name
        md_me = read_model_description(str(plant_fmus[(model, version, "me")]))
        for i, o in enumerate(md_me.outputs):
            expected = [f"state.{m.state_names[j]}" for j in xdeps[i]] + [m.input_names[j] for j in udeps[i]]
            assert sorted(d.name for d in o.dependencies) == sorted(expected)
    acc_md = read_model_description(str(plant_fmus[("acc", version, "cs")]))
    assert {o.variable.name: [d.name for d in o.dependencies] for o in acc_md.outputs}["u_applied"] == ["u"]
    # the missile's nz does not depend on delta_cmd directly, but der(delta_dot) does
    md = read_model_description(str(plant_fmus[("missile", version, "me")]))
    by_name = {o.variable.name: o for o in md.outputs}
    assert sorted(d.name for d in by_name["nz"].dependencies) == ["state.alpha", "state.delta"]
    ders = {d.variable.name: sorted(x.name for x in d.dependencies) for d in md.derivatives}
    assert "delta_cmd" in ders["der(state.delta_dot)"]
    assert "delta_cmd" not in ders["der(state.alpha)"]
    # feedthrough where the model has it: the actuator-less missile's nz depends on delta
    md = read_model_description(str(plant_fmus[("missile_sp", version, "cs")]))
    deps = {o.variable.name: [d.name for d in o.dependencies] for o in md.outputs}
    assert deps == {"alpha": [], "q": [], "nz": ["delta"], "Mach": []}


# ---------------------------------------------------------------------------
# numerics: FMU against the Python RK4 of the same casadi model
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("model", [*MAIN, "missile_sp"])
@pytest.mark.parametrize("version", VERSIONS)
def test_cs_matches_python_rk4(plant_fmus, tmp_path, model, version):
    m, scen = get_model(model), SCENARIOS[model]
    n = 120
    for max_step in (None, 0.003):
        ref = _reference(m, scen, n, max_step)
        inst = Instance(plant_fmus[(model, version, "cs")], tmp_path / "u")
        try:
            start = _start(m, scen)
            if max_step is not None:
                start["rk4_max_step"] = max_step
            inst.init(start)
            Y = np.empty_like(ref.y)
            for k in range(n + 1):
                t = k * H
                inst.set(dict(zip(m.input_names, scen["u"](t))))
                Y[k] = inst.get(m.output_names)
                if k < n:
                    inst.step(t, H)
            assert inst.get(["time"])[0] == pytest.approx(n * H) if version == 3 else True
        finally:
            inst.close()
        _assert_close(Y, ref.y)


@pytest.mark.parametrize("version", VERSIONS)
def test_parameter_change_during_run(plant_fmus, tmp_path, version):
    """A tunable parameter set between steps (an effectiveness fault) takes effect at once."""
    m = get_model("missile")
    u = [0.02]
    x = m.initial_state()
    inst = Instance(plant_fmus[("missile", version, "cs")], tmp_path / "u")
    try:
        inst.init({"delta_cmd": u[0]})
        Y, ref = [], []
        for k, lam in enumerate([1.0] * 40 + [0.4] * 40):
            p = m.parameter_vector(Lambda=lam)
            inst.set({"Lambda": lam})
            Y.append(inst.get(m.output_names))
            ref.append(m.output(x, u, p))
            inst.step(k * H, H)
            x = m.rk4_step(x, u, p, H)
    finally:
        inst.close()
    _assert_close(np.array(Y), np.array(ref))
    inst = Instance(plant_fmus[("missile", version, "me")], tmp_path / "u2")
    try:
        inst.init({"delta_cmd": u[0]})
        inst.set_states(x)
        d1 = inst.derivatives()
        inst.set({"V": 180.0})
        np.testing.assert_allclose(inst.derivatives(), m.xdot(x, u, m.parameter_vector(V=180.0)), rtol=1e-13)
        assert not np.allclose(d1, inst.derivatives())
    finally:
        inst.close()


@pytest.mark.parametrize("model", MAIN)
@pytest.mark.parametrize("version", VERSIONS)
def test_simulate_fmu_cs_matches_python_rk4(plant_fmus, model, version):
    m, scen = get_model(model), SCENARIOS[model]
    const = _constant_input(scen)
    res = fmpy.simulate_fmu(str(plant_fmus[(model, version, "cs")]), stop_time=1.2, output_interval=H,
                            start_values=_start(m, const), output=list(m.output_names))
    ref = _reference(m, const, 120)
    assert len(res) == 121
    np.testing.assert_allclose(res["time"], ref.t, rtol=0, atol=1e-12)
    _assert_close(np.column_stack([res[n] for n in m.output_names]), ref.y)


@pytest.mark.parametrize("model", MAIN)
@pytest.mark.parametrize("version", VERSIONS)
def test_me_derivatives_and_rk4_loop(plant_fmus, tmp_path, model, version):
    m, scen = get_model(model), SCENARIOS[model]
    p = m.parameter_vector(scen["p"])
    inst = Instance(plant_fmus[(model, version, "me")], tmp_path / "u")
    rng = np.random.default_rng(7)
    try:
        inst.init(_start(m, scen))
        np.testing.assert_array_equal(inst.states(), m.initial_state(scen["x0"]))
        # derivatives and outputs at arbitrary points equal the casadi functions
        for _ in range(5):
            x = m.initial_state(scen["x0"]) + rng.uniform(-0.1, 0.1, m.nx)
            u = np.array(scen["u"](0.3)) + rng.uniform(-0.01, 0.01, m.nu)
            inst.set_states(x)
            inst.set(dict(zip(m.input_names, u)))
            _assert_close(inst.derivatives()[None, :], m.xdot(x, u, p)[None, :], rtol=1e-14)
            _assert_close(inst.get(m.output_names)[None, :], m.output(x, u, p)[None, :], rtol=1e-14)
            dnames = [f"der(state.{s})" for s in m.state_names]
            np.testing.assert_array_equal(inst.get(dnames), inst.derivatives())
        # a master-side RK4 through the ME interface reproduces the reference run
        n = 100
        ref = _reference(m, scen, n, max_step=H)
        x = m.initial_state(scen["x0"])
        Y = np.empty_like(ref.y)
        for k in range(n + 1):
            t = k * H
            u = scen["u"](t)
            inst.set(dict(zip(m.input_names, u)))
            inst.fmu.setTime(t)
            inst.set_states(x)
            Y[k] = inst.get(m.output_names)
            if k == n:
                break

            def f(xx, tt):
                inst.fmu.setTime(tt)
                inst.set_states(xx)
                return inst.derivatives()

            k1 = f(x, t)
            k2 = f(x + 0.5 * H * k1, t + 0.5 * H)
            k3 = f(x + 0.5 * H * k2, t + 0.5 * H)
            k4 = f(x + H * k3, t + H)
            x = x + H / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    finally:
        inst.close()
    _assert_close(Y, ref.y)


@pytest.mark.parametrize("model", MAIN)
@pytest.mark.parametrize("version", VERSIONS)
def test_simulate_fmu_me_with_cvode(plant_fmus, model, version):
    m, scen = get_model(model), SCENARIOS[model]
    const = _constant_input(scen)
    res = fmpy.simulate_fmu(str(plant_fmus[(model, version, "me")]), stop_time=1.0, output_interval=H,
                            start_values=_start(m, const), output=list(m.output_names),
                            relative_tolerance=1e-10)
    ref = _reference(m, const, 100)
    _assert_close(np.column_stack([res[n] for n in m.output_names]), ref.y, rtol=1e-6)


# ---------------------------------------------------------------------------
# FMU state
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("model", MAIN)
@pytest.mark.parametrize("version", VERSIONS)
def test_cs_state_roundtrip_reproduces_continuation(plant_fmus, tmp_path, model, version):
    m, scen = get_model(model), SCENARIOS[model]
    path = plant_fmus[(model, version, "cs")]

    def run(inst, k0, n):
        out = []
        for k in range(k0, k0 + n):
            inst.set(dict(zip(m.input_names, scen["u"](k * H))))
            out.append(inst.get(m.output_names))
            inst.step(k * H, H)
        out.append(inst.get(m.output_names))
        return np.array(out)

    a = Instance(path, tmp_path / "u", "a")
    b = Instance(path, tmp_path / "u", "b")
    try:
        a.init(_start(m, scen))
        run(a, 0, 30)
        state = a.fmu.getFMUState()
        blob = a.fmu.serializeFMUState(state)
        y1 = run(a, 30, 50)
        # disturb everything that belongs to the state: parameters (the cav model has none), inputs, states
        if m.parameter_names:
            a.set({m.parameter_names[0]: 1.1 * m.parameter_vector(scen["p"])[0]})
        run(a, 80, 10)
        a.fmu.setFMUState(state)
        y2 = run(a, 30, 50)
        np.testing.assert_array_equal(y1, y2)
        # a serialized state restored into another instance continues identically
        b.init({})
        s_b = b.fmu.deserializeFMUState(blob)
        b.fmu.setFMUState(s_b)
        y3 = run(b, 30, 50)
        np.testing.assert_array_equal(y1, y3)
        b.fmu.freeFMUState(s_b)
        a.fmu.freeFMUState(state)
        # a damaged blob is rejected with a message
        with pytest.raises(FMICallException):
            b.fmu.deserializeFMUState(blob[:-8])
        assert any("serialized FMU state has" in s for s in b.messages)
        # a blob of the right size from another FMU (here: its token hash changed) is refused too
        with pytest.raises(FMICallException):
            b.fmu.deserializeFMUState(blob[:4] + bytes([blob[4] ^ 0xFF]) + blob[5:])
        assert any("not written by this FMU" in s for s in b.messages)
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_me_state_roundtrip(plant_fmus, tmp_path, version):
    m, scen = get_model("uam"), SCENARIOS["uam"]
    inst = Instance(plant_fmus[("uam", version, "me")], tmp_path / "u")
    try:
        inst.init(_start(m, scen))
        x = m.initial_state(scen["x0"]) + 0.3
        inst.fmu.setTime(1.5)
        inst.set_states(x)
        d = inst.derivatives()
        state = inst.fmu.getFMUState()
        inst.fmu.setTime(7.0)
        inst.set_states(np.zeros(m.nx))
        inst.set({"u1": 0.0})
        inst.fmu.setFMUState(state)
        np.testing.assert_array_equal(inst.states(), x)
        np.testing.assert_array_equal(inst.derivatives(), d)
        inst.fmu.freeFMUState(state)
    finally:
        inst.close()


# ---------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("version", VERSIONS)
def test_nonfinite_state_is_an_error_naming_the_variable(plant_fmus, tmp_path, version):
    m = get_model("missile")
    inst = Instance(plant_fmus[("missile", version, "cs")], tmp_path / "u")
    try:
        inst.init({"V": 0.0, "state.alpha": 0.01})  # Q S / (m V) = 0/0
        with pytest.raises(FMICallException):
            inst.step(0.0, H)
        assert any("state.alpha" in s and "non-finite" in s for s in inst.messages), inst.messages
        # after the error the instance refuses to continue
        with pytest.raises(FMICallException):
            inst.step(H, H)
    finally:
        inst.fmu.freeInstance()
    inst = Instance(plant_fmus[("missile", version, "cs")], tmp_path / "u")
    try:
        inst.init({})
        with pytest.raises(FMICallException):
            inst.set({"delta_cmd": float("nan")})
        assert any("delta_cmd" in s and "not finite" in s for s in inst.messages), inst.messages
        inst.set({"delta_cmd": 0.01})  # a rejected value leaves the instance usable
        inst.step(0.0, H)
        assert np.all(np.isfinite(inst.get(m.output_names)))
    finally:
        inst.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_missile_fmu_trims_at_negative_alpha_for_positive_delta(plant_fmus, tmp_path, version):
    m = get_model("missile")
    delta = math.radians(2.0)
    A, B, _, _ = m.linearize(np.zeros(4), [0.0])
    xs = -np.linalg.solve(A, B)[:, 0] * delta
    inst = Instance(plant_fmus[("missile", version, "cs")], tmp_path / "u")
    try:
        inst.init({"delta_cmd": delta})
        for k in range(500):
            inst.step(k * H, H)
        alpha, q, d, nz, mach = inst.get(m.output_names)
    finally:
        inst.close()
    assert alpha < 0 and nz > 0
    assert alpha == pytest.approx(xs[0], rel=0.02)
    assert q == pytest.approx(xs[1], rel=0.02)  # steady pull: constant pitch rate at constant V
    assert d == pytest.approx(delta, rel=1e-6)
    assert mach == pytest.approx(238.0 / 340.268)


# ---------------------------------------------------------------------------
# sources, build errors, command line
# ---------------------------------------------------------------------------
def test_fmu_rebuilds_from_its_sources(plant_fmus, tmp_path):
    path = plant_fmus[("point_mass", 3, "me")]
    d = tmp_path / "x"
    extract(str(path), unzipdir=str(d))
    lib = d / "binaries" / "x86_64-linux" / "point_mass.so"
    lib.unlink()
    bd = read_build_description(str(d))[0]
    srcs = [str(d / "sources" / s) for s in bd.sourceFileSets[0].sourceFiles]
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", f"-I{d / 'sources'}", *srcs, "-o", str(lib), "-lm"],
                   check=True, capture_output=True)
    rebuilt = tmp_path / "rebuilt.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", d)
    rebuilt.with_suffix(".zip").rename(rebuilt)
    kw = dict(stop_time=1.0, output_interval=H, start_values={"ux": 0.1}, output=["x", "y"])
    r0 = fmpy.simulate_fmu(str(path), **kw)
    r1 = fmpy.simulate_fmu(str(rebuilt), **kw)
    np.testing.assert_array_equal(r0["x"], r1["x"])


def test_build_errors_name_model_and_show_compiler_output(tmp_path):
    with pytest.raises(FMUBuildError, match="'no-such-cc' not found"):
        build_fmus(tmp_path, models=["point_mass"], cc="no-such-cc")
    with pytest.raises(FMUBuildError, match="unknown model 'plane'"):
        build_fmus(tmp_path, models=["plane"])
    with pytest.raises(FMUBuildError, match="FMI version must be 2 or 3"):
        build_fmus(tmp_path, fmi_versions=[1])
    src = tmp_path / "src"
    shutil.copytree(Path(__file__).resolve().parents[1] / "fmus" / "common", src / "common")
    core = src / "common" / "plant_model.c"
    core.write_text(core.read_text() + "\nthis is not C;\n")
    with pytest.raises(FMUBuildError) as info:
        build_fmus(tmp_path / "out", models=["point_mass"], fmi_versions=[2], kinds=["cs"], sources=src)
    msg = str(info.value)
    assert "'point_mass'" in msg and "plant_model.c" in msg and "error" in msg


def test_cli_main(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--fmi", "3", "--kind", "cs", "--model", "point_mass"]) == 0
    assert (tmp_path / "point_mass_fmi3_cs.fmu").is_file()
    assert not (tmp_path / "point_mass_fmi2_cs.fmu").exists()
    assert "built 1 FMUs" in capsys.readouterr().out
    assert main(["--out", str(tmp_path), "--model", "plane"]) == 1
    assert "unknown model 'plane'" in capsys.readouterr().err


@pytest.mark.parametrize("version, kind", [(2, "me"), (3, "cs")])
def test_fmpy_build_platform_binary_rebuilds_the_plant_fmu(plant_fmus, version, kind, tmp_path):
    """What a Windows or macOS user does with sources/: fmpy's CMake build gives the same FMU."""
    from conftest import rebuilt_by_fmpy, same_simulation

    path = plant_fmus[("missile", version, kind)]
    same_simulation(path, rebuilt_by_fmpy(path, tmp_path))
