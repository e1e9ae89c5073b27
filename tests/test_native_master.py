"""Runs of C-form blocks stepped from C by the master (testbed.core.native_plan) and the C forms of the blocks
around the collision filters (testbed.rta.cforms).

1. the extension's BusProgram: copies between the bus and a buffer, calls, the failing call's tag, bad programs;
2. each C form gives its Python block's numbers to the last bit, over inputs that visit every branch;
3. a collision diagram stepped from C gives the same record as on the Python accessors and as with every block
   on its Python implementation, and names the blocks it stepped from C;
4. a failing C step stops the run with the block's name (it used to be ignored).
"""

from __future__ import annotations

import ctypes
import json
import os

import numpy as np
import pytest

from testbed.core.errors import SimulationError
from testbed.native import compile_shared, fastcall
from testbed.predictive.blocks import F16InnerLoopBlock
from testbed.rta.blocks import GuidedPilotBlock
from testbed.rta.traffic import SeparationMonitorBlock, TrafficLinkBlock, collision_blocks, ring_ics

pytestmark = pytest.mark.skipif(os.environ.get("TESTBED_FASTCALL") == "0",
                                reason="the step-loop extension is disabled by TESTBED_FASTCALL=0")

_STEP = r"""
int twice(double* io) { io[2] = 2.0 * io[0]; io[3] = io[0] + io[1]; return io[0] < 0.0; }
int accumulate(double* io) { io[4] += io[5] * io[0]; return io[5] > 1.0; }
"""


@pytest.fixture(scope="module")
def lib():
    dll = ctypes.PyDLL(str(compile_shared(_STEP, subdir="tests", filename="libbusprog.so", source_name="bp.c")))
    return dll, [ctypes.cast(getattr(dll, n), ctypes.c_void_p).value for n in ("twice", "accumulate")]


# -- 1. the bus program ------------------------------------------------------------------------------------------
def test_bus_program_copies_calls_and_reports_the_failing_tag(lib):
    dll, fns = lib
    ext = fastcall.load()
    io = (ctypes.c_double * 6)()
    bus = [3.0, 4.0, 0.0, 0.0, 7]  # an int on the bus is read as a float
    ev = ext.BusProgram(bus, fns, [ctypes.addressof(io)],
                        [0, 0, 0, 0, 0, 0, 1, 1, 2, 0, 0, 11, 1, 0, 2, 2, 1, 0, 3, 3, 0, 0, 0, 4], (dll, io))
    assert ev() == -1
    assert bus[:4] == [3.0, 4.0, 6.0, 7.0] and io[0] == 7.0  # the last SET came after the call
    step = ext.BusProgram(bus, fns, [ctypes.addressof(io)], [3, 1, 0, 5, 0, 0, 0, 22], (dll, io))
    assert step(0.5) == -1 and io[4] == 3.5 and io[5] == 0.5
    assert step(2.0) == 22  # the step's tag: accumulate returned nonzero
    bus[0] = -1.0
    assert ev() == 11  # twice returned nonzero: the program stops at that call
    assert bus[2] == 6.0
    with pytest.raises(ValueError, match="instruction 0"):
        ext.BusProgram(bus, fns, [ctypes.addressof(io)], [2, 5, 0, 0], dll)  # no function 5
    with pytest.raises(ValueError, match="not a multiple of 4"):
        ext.BusProgram(bus, fns, [ctypes.addressof(io)], [0, 0, 0], dll)
    short = ext.BusProgram([1.0], fns, [ctypes.addressof(io)], [0, 0, 0, 3], dll)
    with pytest.raises(RuntimeError, match="slot 3"):
        short()


# -- 2. C forms = Python -------------------------------------------------------------------------------------------
def _drive(make, inputs, h: float, t0: float = 0.0):
    """Outputs of the block ``make(compiled)`` on both engines over the input rows ``inputs``."""
    out = []
    for compiled in (True, False):
        blk = make(compiled)
        assert blk.engine.engine == ("c" if compiled else "python"), blk.engine.engine_reason

        class Ctx:
            step_size = h
        blk.setup(Ctx)
        blk.initialize(t0)
        rows = []
        for k, u in enumerate(inputs):
            t = t0 + k * h
            rows.append(list(blk.outputs_at(t, list(u))))
            blk.update(t, h, list(u))
        out.append(np.array(rows))
    return out


def _states(rng, n: int) -> np.ndarray:
    x = np.empty((n, 9))
    x[:, 0] = 0.01 + 1e-3 * rng.standard_normal(n)
    x[:, 1] = 0.02 + 1e-3 * rng.standard_normal(n)
    x[:, 2] = 9000.0 + 800.0 * rng.standard_normal(n)
    x[:, 3] = rng.uniform(60.0, 900.0, n)  # below 100 ft/s too: the pilot's floor on V
    x[:, 4] = rng.uniform(-0.6, 0.6, n)
    x[:, 5] = rng.uniform(-4.0, 4.0, n)  # headings beyond +-pi: wrap
    x[:, 6] = rng.uniform(-1.6, 1.6, n)  # past 72 deg of bank: the cos(phi) floor
    x[:, 7] = rng.uniform(-2.0, 8.0, n)
    x[:, 8] = rng.uniform(-2.0, 2.0, n)
    return x


@pytest.mark.parametrize("kwargs", [
    {},
    {"altitude_ft": 8000.0, "t_push": 1.0, "gamma_deg": -30.0, "bank_deg": 40.0, "rate_deg": 8.0},
    {"t_push": 0.5, "gamma_deg": 10.0},
    {"aware": True, "t_push": 1.0, "gamma_deg": -20.0},
])
def test_guided_pilot_c_form_equals_python(kwargs):
    rng = np.random.default_rng(3)
    x = _states(rng, 240)
    if kwargs.get("aware"):
        status = np.zeros((240, 1))
        status[60:90] = 1.0  # the filter acts, then hands back: the pilot's hand-back branch from then on
        x = np.hstack([x, status])
    a, b = _drive(lambda c: GuidedPilotBlock("p", heading_deg=200.0, compiled=c, **kwargs), x, 1.0 / 60.0, 0.25)
    np.testing.assert_array_equal(a, b)
    assert np.ptp(a[:, 0]) > 0.5 and np.ptp(a[:, 1]) > 0.5


def test_inner_loop_c_form_equals_python():
    rng = np.random.default_rng(4)
    u = np.column_stack([rng.uniform(-3, 9, 400), rng.uniform(-2, 2, 400), rng.uniform(-3, 9, 400),
                         rng.uniform(-2, 2, 400)])
    u[100:200, 0] = 9.0  # a held large error: the elevator saturates and the integrator stops
    u[100:200, 2] = 1.0
    a, b = _drive(lambda c: F16InnerLoopBlock("l", k_ff=0.318, k_r=0.3, compiled=c), u, 1.0 / 120.0)
    np.testing.assert_array_equal(a, b)
    assert np.any(np.abs(a[:, 0]) == 1.0) and np.any(np.abs(a[:, 0]) < 1.0)


def test_separation_monitor_c_form_equals_python():
    rng = np.random.default_rng(6)
    u = np.column_stack([c for _ in range(4) for c in (0.01 + 1e-2 * rng.standard_normal(50),
                                                        0.02 + 1e-2 * rng.standard_normal(50),
                                                        9000.0 + 500.0 * rng.standard_normal(50))])
    a, b = _drive(lambda c: SeparationMonitorBlock("s", ["a", "b", "c", "d"], lat0=0.01, compiled=c), u, 0.1)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("period, latency, h", [(0.1, 0.1, 1.0 / 120.0), (0.05, 0.0, 1.0 / 60.0),
                                               (0.1, 0.25, 1.0 / 120.0), (0.02, 0.1, 0.05)])
def test_traffic_link_c_form_equals_python(period, latency, h):
    rng = np.random.default_rng(7)
    names = ["a", "b", "c"]
    n = 200
    cols = []
    for _ in names:
        cols += list(_states(rng, n).T)
        status = (rng.uniform(size=n) < 0.3).astype(float)
        cols += [status, rng.integers(0, 3, n).astype(float)]
    u = np.column_stack(cols)
    a, b = _drive(lambda c: TrafficLinkBlock("link", names, period, latency, compiled=c), u, h, 0.5)
    np.testing.assert_array_equal(a, b)
    ntf = 11
    intents = a[:, [i * (ntf + 1) + ntf - 1 for i in range(3)]]
    assert set(np.unique(intents)) - {-1.0, 0.0, 1.0, 2.0} == set() and np.any(intents >= 0)


# -- 3. a collision diagram stepped from C ----------------------------------------------------------------------
def _ring_table(n: int, stop: float, python_blocks: bool = False) -> dict:
    names = [f"a{i + 1}" for i in range(n)]
    blocks, conns = collision_blocks(names, protocol="roundabout", filter_fields={"predict_every": 12})
    for a, ic in ring_ics(names, radius_ft=9000.0).items():
        blocks[a]["ic"] = ic
        blocks[f"pilot_{a}"]["heading_deg"] = ic["ic/psi-true-deg"]
    if python_blocks:
        for b in blocks.values():
            if b["kind"] in ("guided_pilot", "f16_inner_loop", "traffic_link", "separation_monitor"):
                b["compiled"] = False
    return {"campaign": {"name": "ring"}, "simulation": {"stop_time": stop, "rate_hz": 120}, "blocks": blocks,
            "connections": conns}


def _run(table: dict, tmp_path, native: bool = True):
    from testbed.campaign.execute import build_diagram
    from testbed.campaign.spec import load_campaign
    from testbed.core.simulator import Simulator

    path = tmp_path / f"ring{len(list(tmp_path.iterdir()))}.json"
    path.write_text(json.dumps(table))
    d, model = build_diagram(load_campaign(path).runs[0])
    sim = Simulator(d, step_size=model.simulation.h, native=native)
    return sim, sim.run(table["simulation"]["stop_time"])


def test_collision_diagram_stepped_from_c_gives_the_same_record(tmp_path):
    table = _ring_table(3, 4.0)
    sim, fast = _run(table, tmp_path)
    names = ["a1", "a2", "a3"]
    expected = sorted([f"{k}_{a}" for a in names for k in ("ca", "pilot", "loops")] + ["link", "sep"])
    assert sim.native_blocks == expected
    slow_sim, slow = _run(table, tmp_path, native=False)
    assert slow_sim.native_blocks == []
    _, python = _run(_ring_table(3, 4.0, python_blocks=True), tmp_path)
    assert fast.columns == slow.columns == python.columns
    for c in fast.columns:
        if not c.endswith("solve_time"):  # a measured time
            np.testing.assert_array_equal(np.asarray(fast[c]), np.asarray(slow[c]), err_msg=c)
            np.testing.assert_array_equal(np.asarray(fast[c]), np.asarray(python[c]), err_msg=c)
    assert np.ptp(np.asarray(fast["pilot_a1.p_cmd"])) > 0 and np.min(fast["sep.min"]) > 0


def test_native_master_can_be_turned_off(tmp_path, monkeypatch):
    monkeypatch.setenv("TESTBED_NATIVE_MASTER", "0")
    sim, _ = _run(_ring_table(2, 0.5), tmp_path)
    assert sim.native_blocks == []


# -- 4. a failing C step -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("native", [True, False])
def test_failing_c_step_names_the_block(native):
    from testbed.core import Diagram, Simulator
    from testbed.rta import Backup, RTAConfig
    from testbed.rta.blocks import RTAFilterBlock

    # the filter's shaper is integrated over its configured step: stepped at another one, its C step refuses
    cfg = RTAConfig((Backup("right", 60.0, 3.0, hold_altitude=True),), n_traffic=1, radius_ft=500.0,
                    step=1.0 / 120.0)
    blk = RTAFilterBlock("rta", cfg, compiled=True)
    with pytest.raises(SimulationError, match="'rta'") as exc:
        Simulator(Diagram([blk]), 1.0 / 60.0, native=native).run(0.1)
    assert "tbx_advance" in str(exc.value) and exc.value.time == 0.0
