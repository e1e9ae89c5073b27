"""Benchmark: microseconds per safety-filter call.

``run()`` returns

* ``acc_clf_cbf_us``: median time of one call of the ACC case-1 CLF-CBF-QP
  (C engine, active-set backend) over the states of a case-1 run;
* ``alpha_hocbf_us``: the same for a relative-degree-2 angle-of-attack HOCBF
  on a linear short-period model ``(alpha, q)`` with elevator input, over the
  states of a closed-loop pitch-up manoeuvre that hits the limit;

where one call is everything a caller pays: writing the inputs into the
buffer, the ctypes call (rows + QP + policy + signals), reading all outputs
into a list and counting the status (:meth:`SafetyFilter.step`).  Each call is
timed alone with ``perf_counter_ns`` (timer overhead included, so the figures
are slightly pessimistic), in trajectory order (so the warm start sees what
it sees in a simulation).  The dict also carries the Python-path figures and
the in-C solve time for comparison.

* ``envelope_scheduled_us``: the F-16 envelope protection as the campaigns use it
  (:class:`testbed.envelope.nonlinear.EnvelopeProtection`, pitch axis, design ``fbw_off``: alpha, Nz,
  airspeed, altitude-floor and pitch-attitude limits, 9 HOCBFs of relative degree 2 and 3 and the elevator
  travel rows, with the aerodynamic tables interpolated at the measured Mach number and elevator position
  inside the generated C step), timed as the simulation calls it: the inputs already in the block's
  buffer, one call of the C step through the step-loop extension.  Over the filter inputs recorded along a
  rolling pull of the JSBSim F-16 at 550 KCAS / 15 000 ft (limiter off), which activates the load-factor
  limits.  ``envelope_scheduled_list_io_us`` adds writing the 23 inputs from a list and reading every
  output into a new list (:meth:`SafetyFilter.step`); ``envelope_active_fraction`` is the fraction of
  those steps with an active constraint.  The budget is 2 us per step (issue 13).
  ``envelope_flcs_us``: the same with the F-16's FLCS engaged (design ``flcs_on``: the FLCS's pitch law
  linearized through JSBSim and interpolated over KCAS x density x alpha, the actuator a state, every chain
  one level longer), along the same manoeuvre flown through the FLCS.

``alpha_hocbf_us`` is the F-16 alpha HOCBF of the linear envelope protection
(:class:`testbed.envelope.protection.LinearEnvelopeProtection`, limit ``alpha_max``
only, on the JSBSim-linearized, dynamic-pressure-scheduled short-period model
of ``aircraft/f16/design_models.toml``), timed over the filter inputs
recorded along a full-aft-stick pull of the JSBSim F-16 (limiter off).  The
earlier stand-in is kept as ``alpha_hocbf_standin_us``:

Short-period stand-in: the
Stevens & Lewis F-16 short-period model at 502 ft/s, sea level, states
``alpha`` [deg], ``q`` [deg/s], elevator ``de`` [deg] in [-25, 25]:
``A = [[-1.01887, 0.90506], [0.82225, -1.07741]]``, ``B = [0, -0.17555]``
(the elevator's small direct lift term -0.00215 is dropped, as the HOCBF
design of the Autenrieb slides assumes; with it the relative degree is 1).
Limit ``alpha <= 8 deg`` (full elevator would hold about 11 deg) with ``alpha_1 = 2 s``, ``alpha_2 = 4 s`` (linear
class K); nominal: a saturated proportional pitch-up to ``alpha_ref = 12 deg``.
"""

from __future__ import annotations

import time

import numpy as np

from testbed.barriers import DesignModel, Linear, ZeroingCBF
from testbed.examples import acc
from testbed.filters import SafetyFilter

SP_A = [[-1.01887, 0.90506], [0.82225, -1.07741]]
SP_B = [[0.0], [-0.17555]]
ALPHA_MAX = 8.0


def short_period_model() -> DesignModel:
    """F-16-like linear short-period design model (see module docstring)."""
    return DesignModel.linear(SP_A, SP_B, state_names=["alpha", "q"], input_names=["de"], u_min=-25.0,
                              u_max=25.0, state_units=["deg", "deg/s"], input_units=["deg"],
                              sample_box=([-20.0, -60.0], [20.0, 60.0]), name="short_period")


def alpha_filter(compiled="auto", backend="active_set") -> SafetyFilter:
    cbf = ZeroingCBF(lambda m: ALPHA_MAX - m["alpha"], [Linear(2.0), Linear(4.0)], name="alpha_lim")
    return SafetyFilter(short_period_model(), [cbf], backend=backend, compiled=compiled, name="alpha_hocbf")


def nominal_pitch(x, alpha_ref: float = 12.0) -> float:
    """Proportional pitch-up: ``de = -8 (alpha_ref - alpha)`` in [-25, 25] (negative elevator pitches up)."""
    return float(np.clip(-8.0 * (alpha_ref - x[0]), -25.0, 25.0))


def alpha_states(filt: SafetyFilter, dt: float = 0.01, t_end: float = 10.0) -> list[list[float]]:
    """Closed-loop inputs ``[alpha, q, de_nom]`` of the filtered pitch-up (RK4, ZOH)."""
    A, B = np.array(SP_A), np.array(SP_B).ravel()
    x = np.zeros(2)
    out = []
    for _ in range(int(round(t_end / dt))):
        un = nominal_pitch(x)
        vals = [float(x[0]), float(x[1]), un]
        out.append(vals)
        u = filt.step(vals)[0]
        f = lambda s, u=u: A @ s + B * u
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


def f16_alpha_filter_and_inputs():
    """The F-16 envelope alpha HOCBF and its inputs ``[alpha, q, qbar, elevator_nom]`` along a JSBSim pull."""
    from testbed.blocks.jsbsim_block import JSBSimBlock
    from testbed.blocks.sources import Step
    from testbed.core import Diagram, Simulator
    from testbed.envelope.protection import LinearEnvelopeProtection

    prot = LinearEnvelopeProtection("prot", "f16", "cruise_350kt_10kft", ["alpha_max"], gamma_alpha=(4.0, 4.0))
    plane = JSBSimBlock("plane", "f16", inputs=["fcs/elevator-cmd-norm"],
                        outputs=["aero/alpha-rad", "velocities/q-rad_sec", "aero/qbar-psf"],
                        ic={"ic/h-sl-ft": 10000.0, "ic/vc-kts": 350.0}, trim="longitudinal",
                        properties={"fcs/fbw-override": 1.0})
    d = Diagram([plane, Step("stick", time=1.0, amplitude=-1.0), prot])
    for a, b in [("plane.aero/alpha-rad", "prot.alpha"), ("plane.velocities/q-rad_sec", "prot.q"),
                 ("plane.aero/qbar-psf", "prot.qbar"), ("stick.y", "prot.elevator_nom"),
                 ("prot.elevator", "plane.fcs/elevator-cmd-norm")]:
        d.connect(a, b)
    r = Simulator(d, 1.0 / 120.0).run(8.0)
    inputs = [list(v) for v in zip(r["plane.aero/alpha-rad"], r["plane.velocities/q-rad_sec"],
                                   r["plane.aero/qbar-psf"], r["stick.y"])]
    return prot.filter, inputs


#: the limits of campaigns/f16_envelope_map.toml
ENVELOPE_LIMITS = {"alpha_max": 25.0, "alpha_min": -5.0, "nz_max": 9.0, "nz_min": -3.0, "airspeed_min": 175.0,
                   "airspeed_max": 780.0, "altitude_min": 1700.0, "pitch_max": 60.0, "pitch_min": -60.0}


def f16_envelope_filter_and_inputs(design: str = "fbw_off"):
    """The F-16 envelope protection (design ``fbw_off``, or ``flcs_on`` with the FLCS engaged) and its input
    vectors along a JSBSim rolling pull."""
    from testbed.blocks.jsbsim_block import JSBSimBlock
    from testbed.blocks.sources import Multistep, Step
    from testbed.core import Diagram, Simulator
    from testbed.envelope.campaigns import jsbsim_outputs
    from testbed.envelope.nonlinear import EnvelopeProtection

    prot = EnvelopeProtection("prot", "f16", design, ENVELOPE_LIMITS)
    outs = [o for o in jsbsim_outputs(aero=prot.envelope_design.aero) if o != "fcs/elevator-cmd-norm"]
    plane = JSBSimBlock("plane", "f16", inputs=["fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm"],
                        outputs=outs, ic={"ic/h-sl-ft": 15000.0, "ic/vc-kts": 550.0}, trim="longitudinal",
                        properties={"fcs/fbw-override": 1.0 if design == "fbw_off" else 0.0})
    roll = Multistep("roll", start=1.0, widths=[1.0, 1.0], amplitudes=[0.6, -0.6])
    d = Diagram([plane, Step("stick", time=1.0, amplitude=-1.0), roll, prot])
    for port, prop in prot.jsbsim_ports.items():
        d.connect(f"plane.{prop}", f"prot.{port}")
    d.connect("stick.y", "prot.elevator_nom")
    d.connect("prot.elevator", "plane.fcs/elevator-cmd-norm")
    d.connect("roll.y", "plane.fcs/aileron-cmd-norm")
    r = Simulator(d, 1.0 / 60.0).run(6.0)
    u = np.asarray(r["prot.elevator"])
    cols = [r[f"plane.{prot.jsbsim_ports[n]}"] if n in prot.jsbsim_ports else
            (np.concatenate([[0.0], u[:-1]]) if n == "stick" else r["stick.y"]) for n in prot.filter.input_names]
    return prot.filter, [list(v) for v in zip(*cols)]


def time_runner(filt: SafetyFilter, inputs, repeat: int = 3) -> float:
    """Median microseconds of one C step with its inputs already in the buffer (the simulation's call)."""
    cs = filt.compiled_step
    io = cs.new_buffer()
    run = cs.runner(io)
    n_in = len(inputs[0])
    clock = time.perf_counter_ns
    times = []
    for _ in range(repeat):
        for vals in inputs:
            io[0:n_in] = vals
            t0 = clock()
            run()
            times.append(clock() - t0)
    return float(np.median(np.array(times) * 1e-3))


def acc_states() -> list[list[float]]:
    """Filter inputs ``[p, v, z, v0, u_nom]`` along an ACC case-1 run."""
    r = acc.run_case1()
    return [[p, v, z, acc.V0, un] for p, v, z, un in zip(r["p"], r["v"], r["z"], r["u_nom"])]


def time_calls(step, inputs, repeat: int = 3) -> tuple[float, float]:
    """Median and 90th percentile of single-call times in microseconds."""
    times = []
    clock = time.perf_counter_ns
    for _ in range(repeat):
        for vals in inputs:
            t0 = clock()
            step(vals)
            times.append(clock() - t0)
    arr = np.array(times) * 1e-3
    return float(np.median(arr)), float(np.percentile(arr, 90))


def run() -> dict:
    """Measure; see the module docstring for what the numbers mean."""
    res: dict = {}
    acc_in = acc_states()
    f_c = acc.case1_filter(backend="active_set", compiled="auto")
    res["engine"] = f_c.engine
    res["acc_clf_cbf_us"], res["acc_clf_cbf_p90_us"] = time_calls(f_c.step, acc_in)
    res["acc_in_c_solve_us"] = float(np.median([f_c.step(v)[f_c.idx["solve_time"]] for v in acc_in]) * 1e6)
    f_py = acc.case1_filter(backend="active_set", compiled=False)
    res["acc_python_active_set_us"], _ = time_calls(f_py.step, acc_in[::10], repeat=1)
    f_cl = acc.case1_filter(backend="clarabel", compiled=False)
    res["acc_python_clarabel_us"], _ = time_calls(f_cl.step, acc_in[::20], repeat=1)

    env, env_in = f16_envelope_filter_and_inputs()
    if env.compiled_step is not None:
        res["envelope_scheduled_us"] = time_runner(env, env_in)
    res["envelope_scheduled_list_io_us"], _ = time_calls(env.step, env_in)
    res["envelope_active_fraction"] = float(np.mean([env.step(v)[env.idx["status"]] >= 1 for v in env_in]))
    res["envelope_rows"] = int(len(env.barriers))
    flcs, flcs_in = f16_envelope_filter_and_inputs("flcs_on")
    if flcs.compiled_step is not None:
        res["envelope_flcs_us"] = time_runner(flcs, flcs_in)

    f16, f16_in = f16_alpha_filter_and_inputs()
    res["alpha_hocbf_us"], res["alpha_hocbf_p90_us"] = time_calls(f16.step, f16_in)
    res["alpha_hocbf_active_fraction"] = float(np.mean([f16.step(v)[f16.idx["status"]] >= 1 for v in f16_in]))

    a_c = alpha_filter()
    a_in = alpha_states(alpha_filter())
    res["alpha_hocbf_standin_us"], _ = time_calls(a_c.step, a_in)
    res["alpha_in_c_solve_us"] = float(np.median([a_c.step(v)[a_c.idx["solve_time"]] for v in a_in]) * 1e6)
    res["alpha_active_fraction"] = float(np.mean([a_c.step(v)[a_c.idx["status"]] >= 1 for v in a_in]))
    a_cf = alpha_filter(backend="closed_form")
    res["alpha_hocbf_closed_form_us"], _ = time_calls(a_cf.step, a_in)
    a_py = alpha_filter(compiled=False)
    res["alpha_python_us"], _ = time_calls(a_py.step, a_in[::10], repeat=1)
    res.update(fmu_design_model_figures())
    return res


def fmu_design_model_figures() -> dict:
    """``fmu_design_model_us``: one step of an HOCBF (x <= 2 m) whose design model is the point-mass ME FMU,
    refreshed from the FMU at the measured state (n + m + 1 = 7 derivative evaluations, then the C step), beside
    ``fmu_design_model_c_step_us``, the C step alone, over states of a run that rides the limit."""
    import tempfile

    from testbed.barriers import Linear, ZeroingCBF
    from testbed.barriers.expr import model_expression
    from testbed.campaign.fmu_cache import builtin_fmu
    from testbed.core.block import RunContext
    from testbed.filters import SafetyFilter
    from testbed.filters.fmu_model import FMUDynamics, FMUModelFilterBlock, local_design_model

    path = builtin_fmu("point_mass", 2, "me")
    sv = {"m": 1.5, "k": 1.0, "b": 0.6}
    model = local_design_model(FMUDynamics(path, start_values=sv))
    h = model_expression(model, "2.0 - x", {}, what="wall")
    f = SafetyFilter(model, [ZeroingCBF(h, [Linear(2.0), Linear(2.0)], name="wall")], compiled=True, name="wall")
    blk = FMUModelFilterBlock("f", f, FMUDynamics(path, start_values=sv))
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(1.5, 2.0, 400), rng.uniform(-0.5, 0.5, 400),
                              rng.uniform(0.0, 1.0, 400), rng.uniform(-0.2, 0.2, 400)])
    with tempfile.TemporaryDirectory() as wd:
        blk.setup(RunContext(0.0, 1.0, 0.01, wd))
        setter = blk.input_setter(tuple(range(len(blk.inputs))))
        getter = blk.output_getter((0,))
        samples = []
        for _ in range(3):
            for x in states:
                setter(list(x) + [3.0, 0.0])
                t0 = time.perf_counter_ns()
                getter(0.0)
                samples.append(time.perf_counter_ns() - t0)
        run = blk._run
        c_samples = []
        for _ in range(1200):
            t0 = time.perf_counter_ns()
            run()
            c_samples.append(time.perf_counter_ns() - t0)
        blk.terminate()
    return {"fmu_design_model_us": float(np.median(samples)) / 1e3,
            "fmu_design_model_c_step_us": float(np.median(c_samples)) / 1e3}


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k:32s} {v:.3f}" if isinstance(v, float) else f"{k:32s} {v}")
