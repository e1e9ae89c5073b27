"""The step-loop extension: same numbers as the ctypes path, clear errors, FMI 3 step flags."""

from __future__ import annotations

import ctypes
import os

import numpy as np
import pytest

from testbed.blocks.fmu_block import FMUBlock
from testbed.core import Diagram, SimulationError, Simulator
from testbed.native import compile_shared, fastcall

# these tests compare the extension with the ctypes path: without the extension there is nothing to compare
pytestmark = pytest.mark.skipif(os.environ.get("TESTBED_FASTCALL") == "0",
                                reason="the step-loop extension is disabled by TESTBED_FASTCALL=0")

_FAKE = r"""
#include <stdbool.h>
#include <stddef.h>
static double store[4];
int set2(void* c, const unsigned* vr, size_t n, const double* v) {
    for (size_t i = 0; i < n; ++i) store[vr[i]] = v[i];
    return c == (void*)0 ? 0 : 3;  /* a non-null component plays a failing FMU */
}
int get3(void* c, const unsigned* vr, size_t n, double* v, size_t nv) {
    for (size_t i = 0; i < n && i < nv; ++i) v[i] = 2.0 * store[vr[i]];
    return c == (void*)0 ? 1 : 4;  /* 1 = Warning: not an error */
}
int step3(void* c, double t, double h, bool no_set, bool* ev, bool* term, bool* early, double* last) {
    (void)no_set; (void)ev;
    *last = t + 0.25 * h;
    if ((size_t)c == 1) *term = true;
    if ((size_t)c == 2) *early = true;
    return 0;
}
int io_twice(double* io) { io[2] = 2.0 * io[0]; io[3] = io[0] + io[1]; return 7; }
"""


@pytest.fixture(scope="module")
def fake():
    lib = ctypes.PyDLL(str(compile_shared(_FAKE, subdir="tests", filename="libfake.so", source_name="fake.c")))
    return lib, {n: ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in ("set2", "get3", "step3",
                                                                                     "io_twice")}


def test_extension_builds_where_gcc_and_python_headers_exist():
    # on this machine the fast path must be in use: a silent fallback would cost 3x per FMU step
    assert fastcall.status() == "fastcall"


def _raised():
    class Raised(Exception):
        pass

    calls = []

    def on_error(code, value):
        calls.append((code, value))
        raise Raised(code)
    return Raised, calls, on_error


def test_accessors_pass_values_and_map_statuses(fake):
    ext = fastcall.load()
    lib, fn = fake
    Raised, calls, on_error = _raised()
    setter = ext.RealSetter(2, fn["set2"], 0, [0, 2], on_error, lib)
    getter = ext.RealGetter(3, fn["get3"], 0, [2, 0, 2], on_error, lib)
    setter([1.5, np.float64(-4.0)])
    assert getter() == (-8.0, 3.0, -8.0) and getter(0.125) == (-8.0, 3.0, -8.0)  # a time argument is ignored
    assert setter.size == 2 and getter.size == 3
    with pytest.raises(ValueError, match="expected 2 values, got 3"):
        setter([1.0, 2.0, 3.0])
    with pytest.raises(TypeError):
        setter([1.0, "x"])
    with pytest.raises(Raised):
        ext.RealSetter(2, fn["set2"], 5, [0], on_error, lib)([1.0])
    with pytest.raises(Raised):
        ext.RealGetter(3, fn["get3"], 5, [0], on_error, lib)()
    assert calls == [(3, 0.0), (4, 0.0)]
    with pytest.raises(ValueError, match="sig must be 2"):
        ext.Stepper(4, fn["step3"], 0, on_error, lib)


def test_fmi3_step_flags_reach_the_error_handler(fake):
    ext = fastcall.load()
    lib, fn = fake
    Raised, calls, on_error = _raised()
    ext.Stepper(3, fn["step3"], 0, on_error, lib)(1.0, 0.5)  # neither flag: fine
    for comp, code in ((1, -1), (2, -2)):
        with pytest.raises(Raised, match=str(code)):
            ext.Stepper(3, fn["step3"], comp, on_error, lib)(1.0, 0.5)
    assert calls == [(-1, 1.125), (-2, 1.125)]


def test_io_call_writes_inputs_and_returns_outputs(fake):
    ext = fastcall.load()
    lib, fn = fake
    io = (ctypes.c_double * 4)()
    call = ext.IoCall(fn["io_twice"], ctypes.addressof(io), 4, 2, 2, 2, (lib, io))
    assert call([3.0, 4.0]) == [6.0, 7.0]
    assert call() == 7 and list(io) == [3.0, 4.0, 6.0, 7.0]
    with pytest.raises(ValueError, match="do not fit a buffer of 4"):
        ext.IoCall(fn["io_twice"], ctypes.addressof(io), 4, 2, 3, 2, io)


def _missile_runs(plant_fmus, fmi: int) -> list[np.ndarray]:
    out = []
    for kind in ("cs", "me"):
        blk = FMUBlock("p", plant_fmus[("missile", fmi, kind)], start_values={"delta_cmd": 0.03})
        out.append(Simulator(Diagram([blk]), 1e-3).run(0.2).data)
    return out


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmu_blocks_give_identical_results_on_both_paths(plant_fmus, fmi, request):
    fast = _missile_runs(plant_fmus, fmi)
    request.getfixturevalue("ctypes_path")
    assert fastcall.load() is None and "TESTBED_FASTCALL=0" in fastcall.status()
    slow = _missile_runs(plant_fmus, fmi)
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a, b)


def test_fmu_error_on_the_ctypes_path_names_the_call(plant_fmus, ctypes_path):
    blk = FMUBlock("missile", plant_fmus[("missile", 2, "cs")], start_values={"V": 0.0, "delta_cmd": 0.01})
    with pytest.raises(SimulationError, match="fmi2DoStep returned"):
        Simulator(Diagram([blk]), 1e-3).run(0.1)


def test_compiled_filter_gives_identical_signals_on_both_paths(request):
    from testbed.filters.cases.acc import run_case1

    fast = run_case1(compiled=True, t_end=6.0)
    request.getfixturevalue("ctypes_path")
    slow = run_case1(compiled=True, t_end=6.0)
    assert fast["engine"] == slow["engine"] == "c"
    for key in ("u", "B", "V", "delta", "status", "policy", "p", "v", "z"):
        np.testing.assert_array_equal(fast[key], slow[key], err_msg=key)
    assert fast["counts"] == slow["counts"] and fast["counts"]["active"] > 0


@pytest.mark.parametrize("fast", [True, False], ids=["fastcall", "ctypes"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_model_exchange_error_names_the_fmi_call_on_both_paths(plant_fmus, fmi, fast, request):
    if not fast:
        request.getfixturevalue("ctypes_path")
    blk = FMUBlock("m", plant_fmus[("missile", fmi, "me")], start_values={"V": 0.0, "delta_cmd": 0.01})
    with pytest.raises(SimulationError) as e:
        Simulator(Diagram([blk]), 1e-3).run(0.01)
    name = "fmi2GetDerivatives" if fmi == 2 else "fmi3GetContinuousStateDerivatives"
    assert f"{name} returned Error" in str(e.value) and "non-finite" in str(e.value)
