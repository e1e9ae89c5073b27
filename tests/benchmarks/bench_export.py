"""Benchmark of exported safety filters (``testbed bench export``).

The filters: the F-16 alpha / load-factor protection of ``campaigns/f16_envelope.toml`` (block
``protection``: four HOCBFs on the scheduled short-period model, the "alpha filter") and the missile
alpha HOCBF of ``campaigns/missile_alpha_hocbf.toml`` (run 2, gammas (3, 5)).  Each is exported as an
FMI 2 CS FMU and fed, in trajectory order, the filter inputs recorded in a closed-loop run of its
campaign (so the warm start and the active fraction are those of a simulation).

Figures (medians over every step, microseconds; each call timed alone with ``perf_counter_ns``, the
timer's own cost, ``timer_us``, included):

* ``fmu_filter_step_us``: one co-simulation step of the exported F-16 filter, loaded and instantiated by
  fmpy, through the prepared accessors of :mod:`testbed.fmi` (what :class:`~testbed.blocks.fmu_block.FMUBlock`
  pays): ``fmi2SetReal`` of the inputs, ``fmi2DoStep``, ``fmi2GetReal`` of every output, each one call of the
  step-loop extension (:mod:`testbed.native.fastcall`);
* ``fmu_filter_step_ctypes_us``: the same accessors on their ctypes path (``TESTBED_FASTCALL=0``);
* ``fmu_filter_step_raw_us``: the same three calls on the same instance through raw entry points
  (``ctypes.PyDLL``, no ``argtypes``, arguments converted once): the floor of any ctypes master;
* ``fmpy_slave_step_us``: the same three calls through fmpy's own ``FMU2Slave.setReal`` / ``doStep`` /
  ``getReal`` (ctypes arrays built on every call): what a script written against fmpy's API pays;
* ``fmu3_filter_step_us``: ``fmu_filter_step_us`` of the FMI 3.0 export of the same filter;
* ``c_filter_call_us``: one call of the same compiled step, ``tb_filter_step``, in this process without
  FMI and without Python in the loop (a C loop over the recorded inputs in a library built from the
  same generated source, each call timed with ``clock_gettime``);
* ``c_filter_ctypes_us``: the same step called from Python (write inputs, ctypes call, read outputs);
* ``python_fast_path_us``: :meth:`SafetyFilter.step` of the Python filter (its C engine through the
  step-loop extension);
* ``ctypes_noop_us``: a ctypes call of an empty C function with four arguments (machine calibration:
  an FMI step is three such calls);
* the same with the prefix ``missile_`` for the missile filter, and ``outputs_equal``: whether the
  FMU's outputs equal the in-process C step's at every recorded step (``solve_time`` excepted).

The filters with a prediction or an internal state (issue 16), each exported from its campaign block,
fed the inputs of a closed-loop run, one FMU step (set inputs, doStep, get every output) through the
prepared accessors, beside the same block on its Python path and on its in-process C engine in the
same run (``*_python_us``: the block's ``outputs_at`` / ``update`` or its engine's Python step;
``*_c_us``: its C engine from Python):

* ``mrac_socp_fmu_step_us``: the MRAC with the robust SOCP reference filter of
  ``campaigns/missile_adaptive.toml`` as one FMU (``export_filter(..., controller="ctrl")``); its
  Python path is the two blocks with clarabel; ``mrac_socp_fmu_solve_step_us`` is the median over the
  steps that solved the SOCP (``mrac_socp_solve_fraction`` of them), with the mean and 99th percentile
  of all steps;
* ``pbcbf_fmu_step_us``: the UAM prediction-based CBF of ``campaigns/uam_terrain.toml`` (escape-path
  rollout with sensitivities, 10 s horizon, 5 samples per RK4 step);
* ``pacbf_fmu_step_us``: the ACC PACBF of ``campaigns/acc_pacbf.toml`` (QP and the auxiliary state p1).

Targets: ``fmu_filter_step_us <= 3``, ``c_filter_call_us <= 1``, ``mrac_socp_fmu_step_us <= 10``,
``pbcbf_fmu_step_us <= 100``, ``pacbf_fmu_step_us <= 3``.
"""

from __future__ import annotations

import ctypes
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

_HARNESS = r"""
TB_EXPORT void tb_bench(double* io, const double* inputs, int n, int nin, double* ns) {
    int k, i;
    struct timespec a, b;
    for (k = 0; k < n; ++k) {
        for (i = 0; i < nin; ++i) io[i] = inputs[k * nin + i];
        clock_gettime(CLOCK_MONOTONIC, &a);
        tb_filter_step(io);
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns[k] = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
    }
}
"""


def _inputs(md) -> list[int]:
    return [v.valueReference for v in md.modelVariables if v.causality == "input"]


def _outputs(md, attr: str | None = None) -> list:
    """The float outputs (the exports have Integer ones too: status, active_set, policy)."""
    vs = [v for v in md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]
    return vs if attr is None else [getattr(v, attr) for v in vs]


def _median_us(fn, inputs, repeat: int = 3) -> float:
    clock = time.perf_counter_ns
    times = []
    for _ in range(repeat):
        for v in inputs:
            t0 = clock()
            fn(v)
            times.append(clock() - t0)
    return float(np.median(times)) * 1e-3


def _recorded_inputs(campaign: Path, block: str, run: int, stop: float) -> list[list[float]]:
    """The filter's inputs at every step of one closed-loop run of the campaign (Python filter)."""
    from testbed.campaign.execute import build_diagram
    from testbed.campaign.fmu_cache import builtin_fmus_for
    from testbed.campaign.spec import load_campaign
    from testbed.core import Simulator

    c = load_campaign(campaign, check_build=False)
    spec = c.runs[run]
    spec.config["simulation"]["stop_time"] = stop
    d, model = build_diagram(spec, builtin_fmus=builtin_fmus_for(c))
    blk = d.block(block)
    rec = [f"{block}.{p.name}" for p in blk.inputs]
    res = Simulator(d, model.simulation.h, record=rec).run(stop)
    return [list(map(float, row)) for row in res.data]


def _noop_us() -> float:
    from testbed.filters.codegen import compile_source

    lib = ctypes.PyDLL(str(compile_source("int tb_noop(void* a, void* b, unsigned long n, void* d) "
                                          "{ (void)a; (void)b; (void)n; (void)d; return 0; }\n")))
    fn = lib.tb_noop
    fn.argtypes, fn.restype = None, ctypes.c_int
    a, b, n, d = ctypes.c_void_p(1), (ctypes.c_uint * 4)(), ctypes.c_size_t(4), (ctypes.c_double * 4)()
    return _median_us(lambda v: fn(a, b, n, d), range(20000), repeat=1)


def _started(filt, tmp: Path, fmi_version: int, h: float, name: str):
    """Export ``filt``, unpack, instantiate and initialize it: ``(archive, instance)``."""
    from testbed.export import export_fmu
    from testbed.fmi import open_fmu

    ex = export_fmu(filt, tmp / f"{name}.fmu", fmi_version=fmi_version, step_size=h)
    arch = open_fmu(ex.path, tmp / f"unz-{name}")
    return arch, _instance(arch, name)


def _instance(arch, name: str):
    from testbed.fmi import make_instance

    inst = make_instance(arch, "cs", name)
    inst.instantiate()
    inst.enter_initialization(0.0, None, None)
    inst.exit_initialization()
    return inst


def _cosim_step(inst, in_vr, out_vr, h: float, clock: list[float]):
    """One co-simulation step through the instance's prepared accessors: set inputs, doStep, get outputs."""
    set_in, get_out, step = inst.float_setter(in_vr), inst.float_getter(out_vr), inst.stepper()

    def fmu_step(v):
        set_in(v)
        step(clock[0], h)
        clock[0] += h
        return get_out()
    return fmu_step


def _measure(filt, inputs: list[list[float]], tmp: Path, h: float) -> dict:
    from testbed.export import tunable_filter
    from testbed.filters.codegen import compile_source

    out: dict = {}
    arch, inst = _started(filt, tmp, 2, h, "bench")
    md = arch.md
    in_vr = _inputs(md)
    out_vars = _outputs(md)
    out_vr = [v.valueReference for v in out_vars]
    clock = [0.0]
    out["fmu_filter_step_us"] = _median_us(_cosim_step(inst, in_vr, out_vr, h, clock), inputs)

    from testbed.native import fastcall

    os.environ["TESTBED_FASTCALL"] = "0"
    fastcall.reset()
    try:
        ctypes_step = _cosim_step(inst, in_vr, out_vr, h, clock)
    finally:
        del os.environ["TESTBED_FASTCALL"]
        fastcall.reset()
    out["fmu_filter_step_ctypes_us"] = _median_us(ctypes_step, inputs)
    slave = inst.fmu  # fmpy's FMU2Slave of the same instance

    def fmpy_step(v):
        slave.setReal(in_vr, v)
        slave.doStep(clock[0], h)
        clock[0] += h
        return slave.getReal(out_vr)

    out["fmpy_slave_step_us"] = _median_us(fmpy_step, inputs)

    # raw entry points of the same loaded library and instance
    lib = ctypes.PyDLL(str(next((arch.unzipdir / "binaries").rglob("*.so"))))
    sr, ds, gr = lib.fmi2SetReal, lib.fmi2DoStep, lib.fmi2GetReal
    for fn in (sr, ds, gr):
        fn.argtypes, fn.restype = None, ctypes.c_int
    comp = ctypes.c_void_p(inst.c)
    ni, no = len(in_vr), len(out_vr)
    vi, bi = (ctypes.c_uint * ni)(*in_vr), (ctypes.c_double * ni)()
    vo, bo = (ctypes.c_uint * no)(*out_vr), (ctypes.c_double * no)()
    cni, cno, t_c, h_c, one = ctypes.c_size_t(ni), ctypes.c_size_t(no), ctypes.c_double(0.0), ctypes.c_double(h), \
        ctypes.c_int(1)

    def raw_step(v):
        bi[:] = v
        sr(comp, vi, cni, bi)
        ds(comp, t_c, h_c, one)
        gr(comp, vo, cno, bo)
        return bo

    out["fmu_filter_step_raw_us"] = _median_us(raw_step, inputs)

    # the same generated step in process: from C (harness) and from Python (ctypes)
    tf = tunable_filter(filt, compiled=True)
    cs = tf.compiled_step
    src = tf.c_source_text() + _HARNESS
    blib = ctypes.PyDLL(str(compile_source(src)))
    buf = cs.new_buffer()
    n = len(inputs)
    flat = (ctypes.c_double * (n * ni))(*[x for row in inputs for x in row])
    ns = (ctypes.c_double * n)()
    runs = []
    for _ in range(3):
        blib.tb_bench(buf, flat, ctypes.c_int(n), ctypes.c_int(ni), ns)
        runs.extend(ns)
    out["c_filter_call_us"] = float(np.median(runs)) * 1e-3
    io, call, o, nout = cs.io, cs.call, cs.out_off, tf.n_out

    def c_step(v):
        io[0:ni] = v
        call(io)
        return io[o:o + nout]

    out["c_filter_ctypes_us"] = _median_us(c_step, inputs)
    out["python_fast_path_us"] = _median_us(filt.step, inputs)
    out["active_fraction"] = float(np.mean([filt.step(v)[filt.idx["status"]] >= 1 for v in inputs]))

    # the FMU computes what the in-process step computes
    names = [v.name for v in out_vars]
    idx = [tf.output_names.index(nm) for nm in names]
    skip = names.index("solve_time")
    equal = True
    inst2 = _instance(arch, "check")
    s2, g2, st2 = inst2.float_setter(in_vr), inst2.float_getter(out_vr), inst2.stepper()
    fresh = cs.new_buffer()
    for k, v in enumerate(inputs):
        s2(v)
        a = list(g2())
        st2(k * h, h)
        fresh[0:ni] = v
        call(fresh)
        b = fresh[o:o + nout]
        if any(a[j] != b[idx[j]] for j in range(len(idx)) if j != skip):
            equal = False
            break
    out["outputs_equal"] = equal
    for i in (inst, inst2):
        i.terminate()
        i.free()
    out["steps"] = n
    return out


def _fmi3_step_us(filt, inputs: list[list[float]], tmp: Path, h: float) -> float:
    """``fmu_filter_step_us`` of the FMI 3.0 export (fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64)."""
    arch, inst = _started(filt, tmp, 3, h, "bench3")
    md = arch.md
    fmu_step = _cosim_step(inst, _inputs(md), _outputs(md, "valueReference"), h, [0.0])
    try:
        return _median_us(fmu_step, inputs)
    finally:
        inst.terminate()
        inst.free()


def _recorded(campaign: Path, blocks_ports: list[str], run: int, stop: float, sets: dict | None = None):
    """The listed ports (``block.port``) at every step of one closed-loop run of the campaign."""
    from testbed.campaign.execute import build_diagram
    from testbed.campaign.fmu_cache import builtin_fmus_for
    from testbed.campaign.spec import load_campaign
    from testbed.core import Simulator

    c = load_campaign(campaign, check_build=False)
    spec = c.runs[run]
    spec.config["simulation"]["stop_time"] = stop
    for path, value in (sets or {}).items():
        blk, key = path.split(".", 1)
        spec.config["blocks"][blk][key] = value
    d, model = build_diagram(spec, builtin_fmus=builtin_fmus_for(c))
    res = Simulator(d, model.simulation.h, record=blocks_ports).run(stop)
    return [list(map(float, row)) for row in res.data], model.simulation.h


def _fmu_step_us(obj, inputs, tmp: Path, h: float, name: str) -> float:
    """One FMU step (set inputs, doStep, get every output) of the export of ``obj``, median over the inputs."""
    arch, inst = _started(obj, tmp, 2, h, name)
    md = arch.md
    step = _cosim_step(inst, _inputs(md), _outputs(md, "valueReference"), h, [0.0])
    try:
        return _median_us(step, inputs, repeat=1)
    finally:
        inst.terminate()
        inst.free()


def _block_step(blk, h: float):
    """A Python block driven as a master would: set every input, read every output, step."""
    from testbed.core.block import RunContext

    blk.setup(RunContext(start_time=0.0, stop_time=1e9, step_size=h, workdir=Path(".")))
    blk.initialize(0.0)
    n_out = len(blk.outputs)
    set_in = blk.input_setter(tuple(range(len(blk.inputs))))
    get = blk.output_getter(tuple(range(n_out)))
    t = [0.0]

    def step(v):
        set_in(v)
        y = get(t[0])
        blk.do_step(t[0], h)
        t[0] += h
        return y
    return step


def _stateful(tmp: Path) -> dict:
    from testbed.adaptive.mrac import MRACBlock
    from testbed.adaptive.reference_filters import make_reference_filter
    from testbed.export import export_filter
    from testbed.export.source import _resolve

    out: dict = {}
    # MRAC + robust SOCP filter (missile): inputs r_star, xp.alpha, xp.q of a closed-loop run with form socp
    mis = ROOT / "campaigns" / "missile_adaptive.toml"
    inputs, h = _recorded(mis, ["filter.r_star", "ctrl.xp.alpha", "ctrl.xp.q"], 0, 6.0, {"filter.form": "socp"})
    blocks = tmp / "mrac.json"
    import tomllib

    raw = tomllib.loads(mis.read_text())
    raw["blocks"]["filter"]["form"] = "socp"
    blocks.write_text(json.dumps({"blocks": {k: raw["blocks"][k] for k in ("ctrl", "filter")}}))
    ex = export_filter(blocks, tmp / "mrac_socp.fmu", block="filter", controller="ctrl", step_size=h)
    out["mrac_socp_fmu_step_us"] = _fmu_step_us(ex.form, inputs, tmp, h, "mrac_socp")
    # the median is over every step; the SOCP is solved on some of them only: their own figures
    arch, inst = _started(ex.form, tmp, 2, h, "mrac_socp_split")
    md = arch.md
    names = _outputs(md, "name")
    fstep = _cosim_step(inst, _inputs(md), _outputs(md, "valueReference"), h, [0.0])
    it = names.index("filter.iterations")
    clock = time.perf_counter_ns
    times, solved = [], []
    for v in inputs:
        t0 = clock()
        y = fstep(v)
        times.append(clock() - t0)
        solved.append(y[it] > 0)
    times = np.array(times) * 1e-3
    solved = np.array(solved)
    inst.terminate()
    inst.free()
    out["mrac_socp_fmu_step_mean_us"] = float(times.mean())
    out["mrac_socp_fmu_step_p99_us"] = float(np.percentile(times, 99))
    out["mrac_socp_fmu_solve_step_us"] = float(np.median(times[solved])) if solved.any() else None
    out["mrac_socp_solve_fraction"] = float(solved.mean())
    _, pair, _ = _resolve(blocks, "filter", None, "ctrl")
    ctrl, filt = pair.ctrl, pair.blk

    def two_blocks(engine: str):
        c = MRACBlock("ctrl", ctrl.design, compiled=engine == "c")
        f = make_reference_filter("filter", "socp", filt.design, filt.barrier, gamma=filt.gamma0,
                                  r_bounds=filt.r_bounds.tolist(), compiled=engine == "c")
        from testbed.core.block import RunContext

        for b in (c, f):
            b.setup(RunContext(start_time=0.0, stop_time=1e9, step_size=h, workdir=Path(".")))
            b.initialize(0.0)
        n, m, p = c.n, c.m, c.p
        r_prev = [float(ctrl.design.r_trim[0])] * p

        def step(v):
            rs, xp = v[:p], v[p:p + n]
            co = c.outputs_at(0.0, xp + r_prev)
            fin = rs + list(co[m:m + n]) + xp + list(co[m + n:m + n + m]) + list(co[2 * m + n:2 * m + n + p * m])
            fo = f.outputs_at(0.0, fin)
            cin = xp + list(fo[:p])
            c.outputs_at(0.0, cin)
            f.update(0.0, h, fin)
            c.update(0.0, h, cin)
        return step

    out["mrac_socp_python_us"] = _median_us(two_blocks("python"), inputs, repeat=1)
    out["mrac_socp_c_us"] = _median_us(two_blocks("c"), inputs, repeat=1)
    # UAM PB-CBF
    uam = ROOT / "campaigns" / "uam_terrain.toml"
    ports = [f"filt.{s}" for s in ("x", "y", "vx", "vy", "theta", "omega", "u1_nom", "u2_nom")]
    inputs, h = _recorded(uam, ports, 0, 6.0)
    blk = _resolve(uam, "filt", 0)[1]
    out["pbcbf_fmu_step_us"] = _fmu_step_us(blk, inputs, tmp, h, "pbcbf")
    out["pbcbf_python_us"] = _median_us(blk.engine.python_step, inputs[::20], repeat=1)
    out["pbcbf_c_us"] = _median_us(_block_step(blk, h), inputs, repeat=1)
    # ACC PACBF
    acc = ROOT / "campaigns" / "acc_pacbf.toml"
    inputs, h = _recorded(acc, ["filt.v", "filt.z", "filt.v0", "filt.u_min", "filt.u_nom"], 0, 20.0)
    blk = _resolve(acc, "filt", 0)[1]
    out["pacbf_fmu_step_us"] = _fmu_step_us(blk, inputs, tmp, h, "pacbf")
    out["pacbf_c_us"] = _median_us(_block_step(blk, h), inputs, repeat=1)
    from testbed.predictive.acc import acc_pacbf
    from testbed.predictive.blocks import AdaptiveFilterBlock

    py = AdaptiveFilterBlock("filt", acc_pacbf(compiled=False, name="filt"))
    out["pacbf_python_us"] = _median_us(_block_step(py, h), inputs, repeat=1)
    return out


def run() -> dict:
    from testbed.export import load_filter

    res: dict = {"timer_us": _median_us(lambda v: None, range(20000), repeat=1), "ctypes_noop_us": _noop_us()}
    with tempfile.TemporaryDirectory(prefix="bench-export-") as tmpd:
        tmp = Path(tmpd)
        f16 = ROOT / "campaigns" / "f16_envelope.toml"
        filt = load_filter(f16, "protection")[1].filter
        inputs = _recorded_inputs(f16, "protection", 0, 6.0)
        (tmp / "f16").mkdir()
        res.update(_measure(filt, inputs, tmp / "f16", 1.0 / 120.0))
        res["fmu3_filter_step_us"] = _fmi3_step_us(filt, inputs, tmp / "f16", 1.0 / 120.0)
        mis = ROOT / "campaigns" / "missile_alpha_hocbf.toml"
        mfilt = load_filter(mis, "cbf", run=2)[1].filter
        m_inputs = _recorded_inputs(mis, "cbf", 2, 3.0)
        (tmp / "missile").mkdir()
        res.update({f"missile_{k}": v for k, v in _measure(mfilt, m_inputs, tmp / "missile", 0.002).items()})
        (tmp / "stateful").mkdir()
        res.update(_stateful(tmp / "stateful"))
    from testbed.native import fastcall

    res["step_loop_calls"] = fastcall.status()
    res["targets"] = {"fmu_filter_step_us": 3.0, "c_filter_call_us": 1.0, "mrac_socp_fmu_step_us": 10.0,
                      "pbcbf_fmu_step_us": 100.0, "pacbf_fmu_step_us": 3.0}
    res["meets"] = {k: res[k] <= v for k, v in res["targets"].items()}
    return res


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
