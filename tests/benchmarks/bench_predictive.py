"""Benchmark: predictive safety filter against a nonlinear MPC on the UAM terrain case.

``run()`` returns

* ``pcbf_us``: median time of one call of the UAM prediction-based CBF
  filter (:func:`testbed.predictive.uam.uam_pbcbf`, C engine: escape-path
  rollout with forward sensitivities, reduction, one-row QP), over the
  states of a closed-loop run of the case, each call timed alone with
  ``perf_counter_ns`` (writing the inputs, the ctypes call, reading the
  outputs, counting the status);
* ``nmpc_us``: median time of one solve of a casadi/IPOPT nonlinear MPC
  safety filter of the same problem over the same horizon: multiple
  shooting with the same RK4 step ``dt`` as the PB-CBF prediction,
  ``N = T / dt`` intervals, ``T`` the median escape horizon the PB-CBF
  integrated over that run; decision variables ``u_0 .. u_{N-1}`` in the same
  input box and ``x_0 .. x_N``; constraints ``h(x_k) = x2 - y_T(x1) >= 0`` at
  every node; cost ``|u_0 - u_nom|^2 + 1e-3 sum |u_{k+1} - u_k|^2``;
  warm-started from the previous solution shifted by one step, solved at a
  subsample of the same states in trajectory order;
* ``ratio``: ``nmpc_us / pcbf_us``;
* ``nmpc_us_converged``: the NMPC median over the solves IPOPT reported as
  converged (``nmpc_failures`` of them stopped at the 200-iteration limit:
  the building edges are 0.5 m tanh steps at every node);

and, for context, the in-C solve time, the Python-path time of the same
filter, the NMPC's iteration counts and the sizes.
"""

from __future__ import annotations

import time
import warnings

import casadi as ca
import numpy as np

from testbed.models import UAMModel
from testbed.predictive.uam import CruiseController, Terrain, uam_design, uam_pbcbf


def _trajectory(filt, t_end: float = 14.0, h: float = 0.01):
    cc = CruiseController()
    model = UAMModel()
    p = model.default_parameters()
    x = np.array([0.0, 5.0, 120.0 / 3.6, 0.0, cc.trim_pitch(), 0.0])
    step = filt.make_step()
    states, noms, horizons = [], [], []
    for _ in range(int(round(t_end / h))):
        un = cc(x)
        out = step(list(x) + list(un))
        states.append(x.copy())
        noms.append(un)
        horizons.append(out[filt.idx["t_end"]])
        x = model.rk4_step(x, out[0:2], p, h)
    return np.array(states), np.array(noms), np.array(horizons)


def _time_calls(step, inputs, repeat: int = 1) -> np.ndarray:
    out = []
    for _ in range(repeat):
        for vals in inputs:
            t0 = time.perf_counter_ns()
            step(vals)
            out.append(time.perf_counter_ns() - t0)
    return np.array(out, float) / 1e3


def _nmpc(dt: float, N: int):
    x, f0, G, consts, _ = uam_design()
    _, _, ubar = consts
    terrain = Terrain()
    u = ca.SX.sym("u", 2)
    rhs = ca.Function("rhs", [x, u], [f0 + ca.mtimes(G, u)])
    k1 = rhs(x, u)
    k2 = rhs(x + 0.5 * dt * k1, u)
    k3 = rhs(x + 0.5 * dt * k2, u)
    k4 = rhs(x + dt * k3, u)
    F = ca.Function("F", [x, u], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    hfun = ca.Function("h", [x], [x[1] - terrain.expr(x[0])])
    X = ca.SX.sym("X", 6, N + 1)
    U = ca.SX.sym("U", 2, N)
    P = ca.SX.sym("P", 8)  # x0, u_nom
    g, lbg, ubg = [X[:, 0] - P[:6]], [0.0] * 6, [0.0] * 6
    for k in range(N):
        g.append(X[:, k + 1] - F(X[:, k], U[:, k]))
        lbg += [0.0] * 6
        ubg += [0.0] * 6
    for k in range(1, N + 1):
        g.append(hfun(X[:, k]))
        lbg.append(0.0)
        ubg.append(ca.inf)
    J = ca.sumsqr(U[:, 0] - P[6:8]) + 1e-3 * ca.sumsqr(U[:, 1:] - U[:, :-1])
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    nlp = {"x": w, "f": J, "g": ca.vertcat(*g), "p": P}
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-6,
            "ipopt.max_iter": 200, "ipopt.warm_start_init_point": "yes"}
    solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
    lbw = [-ca.inf] * (6 * (N + 1)) + [0.0, -ubar] * N
    ubw = [ca.inf] * (6 * (N + 1)) + [2 * ubar, ubar] * N
    return solver, lbw, ubw, lbg, ubg


def run() -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        filt = uam_pbcbf(compiled=True)
    states, noms, horizons = _trajectory(filt)
    inputs = [list(s) + list(u) for s, u in zip(states, noms)]
    step = filt.make_step()
    for vals in inputs[:50]:
        step(vals)  # warm up
    pcbf = _time_calls(step, inputs)
    in_c = []
    for vals in inputs:
        in_c.append(step(vals)[filt.idx["solve_time"]] * 1e6)
    py = _time_calls(filt.python_step, inputs[::70])

    dt = filt.rollout.dt
    T = float(np.median(horizons))
    N = int(round(T / dt))
    solver, lbw, ubw, lbg, ubg = _nmpc(dt, N)
    nmpc_t, iters, fails, ok = [], [], 0, []
    w0 = None
    sub = list(range(0, len(states), 35))
    for i in sub:
        x0, un = states[i], noms[i]
        if w0 is None:
            # initial guess: hold the nominal on a straight path
            Xg = np.tile(x0.reshape(6, 1), (1, N + 1))
            Ug = np.tile(np.asarray(un).reshape(2, 1), (1, N))
            w0 = np.concatenate([Xg.ravel(order="F"), Ug.ravel(order="F")])
        t0 = time.perf_counter_ns()
        sol = solver(x0=w0, p=np.concatenate([x0, un]), lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        nmpc_t.append((time.perf_counter_ns() - t0) / 1e3)
        stats = solver.stats()
        iters.append(int(stats.get("iter_count", -1)))
        fails += 0 if stats.get("success", False) else 1
        ok.append(bool(stats.get("success", False)))
        wopt = np.array(sol["x"]).ravel()
        Xo = wopt[: 6 * (N + 1)].reshape(6, N + 1, order="F")
        Uo = wopt[6 * (N + 1):].reshape(2, N, order="F")
        Xs = np.hstack([Xo[:, 1:], Xo[:, -1:]])
        Us = np.hstack([Uo[:, 1:], Uo[:, -1:]])
        w0 = np.concatenate([Xs.ravel(order="F"), Us.ravel(order="F")])
    pcbf_us = float(np.median(pcbf))
    nmpc_us = float(np.median(nmpc_t))
    return _collision_rtf() | {
        "pcbf_us": pcbf_us,
        "nmpc_us": nmpc_us,
        "ratio": nmpc_us / pcbf_us,
        "pcbf_us_p99": float(np.percentile(pcbf, 99)),
        "pcbf_in_c_us": float(np.median(in_c)),
        "pcbf_python_us": float(np.median(py)),
        "pcbf_calls": len(pcbf),
        "pcbf_engine": filt.engine,
        "prediction_dt_s": dt,
        "prediction_samples_per_step": filt.rollout.M,
        "horizon_s": T,
        "nmpc_intervals": N,
        "nmpc_solves": len(nmpc_t),
        "nmpc_iterations_median": float(np.median(iters)),
        "nmpc_failures": fails,
        "nmpc_us_converged": float(np.median(np.array(nmpc_t)[np.array(ok)])) if any(ok) else float("nan"),
        "nmpc_us_max": float(np.max(nmpc_t)),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run()))


def _ring_campaign(n: int, stop: float, filter_fields: dict, rate_hz: int = 120) -> dict:
    """The campaign table of ``n`` F-16s converging on one point, each with its collision-avoidance filter (the
    roundabout protocol of ``campaigns/f16_collision_ring.toml``, ``filter_fields`` on top), JSBSim and the
    communication step at ``rate_hz``."""
    from testbed.rta.traffic import collision_blocks, ring_ics

    names = [f"a{i + 1}" for i in range(n)]
    blocks, conns = collision_blocks(names, filter_fields=filter_fields, protocol="roundabout")
    for a, ic in ring_ics(names, radius_ft=15000.0).items():
        blocks[a]["ic"] = ic
        blocks[a]["dt"] = 1.0 / rate_hz
        blocks[f"pilot_{a}"]["heading_deg"] = ic["ic/psi-true-deg"]
    return {"campaign": {"name": f"collision_{n}"}, "simulation": {"stop_time": stop, "rate_hz": rate_hz},
            "blocks": blocks, "connections": conns}


def _build(cfg: dict, path):
    """The diagram and the communication step of the one run of the campaign table ``cfg`` (written to ``path``)."""
    import json

    from testbed.campaign.execute import build_diagram
    from testbed.campaign.spec import load_campaign

    path.write_text(json.dumps(cfg))
    d, model = build_diagram(load_campaign(path).runs[0])
    return d, model.simulation.h


def _positions_ft(res, names, every: int) -> np.ndarray:
    """North, east, up [ft] of every aircraft at every ``every``-th sample (flat earth at the origin)."""
    from testbed.rta.terrain import map_constants

    _, _, kn, ke = map_constants(0.0, 0.0)
    return np.array([[np.asarray(res[f"{a}.position/lat-geod-deg"])[::every] * kn / 0.3048,
                      np.asarray(res[f"{a}.position/long-gc-deg"])[::every] * ke / 0.3048,
                      np.asarray(res[f"{a}.position/h-sl-ft"])[::every]] for a in names])


def _collision_rtf(n: int = 8, stop: float = 30.0) -> dict:
    """Real-time factor of ``n`` JSBSim F-16s with their filters (one process, one core): the ring of
    :func:`testbed.rta.traffic.ring_ics` (all converging on the centre, 15 000 ft away, at 450 kt: the conflict
    at 17-20 s) with the roundabout protocol, ``stop`` seconds.

    A ``..._realtime_factor`` is simulated time over the wall time of the master's step loop; its
    ``..._end_to_end_realtime_factor`` counts the whole ``Simulator.run`` (the ``n`` JSBSim models loaded and
    trimmed, about 20 ms each, and the result assembled as well).

    * ``collision_<n>_realtime_factor``: as ``campaigns/f16_collision_ring.toml`` flies it (JSBSim and the diagram
      at 60 Hz, the filters predicting once per data-link delivery, ``predict_every = 6``: the clearances held for
      0.1 s, the blending and the command at every step), with the filters' in-C step time and share of the wall
      time; every block but JSBSim runs on its C form and the master steps them from C
      (:mod:`testbed.core.native_plan`);
    * ``..._python_master_...``: the same diagram with every block on its Python accessors (``Simulator(native =
      False)``, the C forms called one by one), and ``collision_<n>_native_speedup``, the ratio of the two;
    * ``..._120hz_...``: JSBSim and the diagram at 120 Hz (``predict_every = 12``), with the largest distance
      between its paths and those of the 60 Hz run (the integration-rate cost);
    * ``..._predict_every_step_...``: the filters predicting at every step, with that run's separation and
      infeasible steps;
    * ``..._bypassed_...``: every filter bypassed (JSBSim, pilots, inner loops, link and master alone);
    * ``..._jsbsim_only_...`` and ``..._jsbsim_only_120hz_...``: the ``n`` F-16s alone in the master (their sticks
      held at 0, every output recorded): the ceiling of any diagram of ``n`` JSBSim F-16s on this machine;
    * ``jsbsim_f16_step_us``: one bare JSBSim F-16 step (one instance, hot in cache, at debug level 0 as the
      collision diagrams' ``run_reports = false`` steps it), the share of the step loop's wall time at 60 Hz ``n``
      of them would take, and ``..._with_run_reports`` / ``run_reports_step_cost_ratio``: the same step at JSBSim's
      default debug level, with the project's logger registered.
    """
    import tempfile
    from pathlib import Path

    import jsbsim

    from testbed.core.simulator import Simulator

    out, paths = {}, {}
    runs = (("", {"predict_every": 6}, 60), ("_python_master", {"predict_every": 6}, 60),
            ("_120hz", {"predict_every": 12}, 120), ("_predict_every_step", {"predict_every": 1}, 60),
            ("_bypassed", {"bypass": True}, 60))
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        names = [f"a{i + 1}" for i in range(n)]
        for key, fields, hz in runs:
            d, h = _build(_ring_campaign(n, stop, fields, hz), Path(tmp) / f"collision{key}.json")
            sim = Simulator(d, step_size=h, native=key != "_python_master")
            t0 = time.perf_counter()
            res = sim.run(stop)
            wall = time.perf_counter() - t0
            p = f"collision_{n}{key}"
            out[f"{p}_realtime_factor"] = stop / sim.timings["loop_s"]
            out[f"{p}_end_to_end_realtime_factor"] = stop / wall
            out[f"{p}_min_separation_ft"] = float(np.min(res["sep.min"]))
            if key == "":
                out[f"collision_{n}_blocks_stepped_from_c"] = len(sim.native_blocks)
                solve = np.concatenate([res[f"ca_{a}.solve_time"] for a in names])
                out[f"collision_{n}_filter_step_us_median"] = float(np.median(solve) * 1e6)
                out[f"collision_{n}_filter_step_us_mean"] = float(np.mean(solve) * 1e6)
                out[f"collision_{n}_filter_share_of_loop"] = float(np.sum(solve)) / sim.timings["loop_s"]
                out[f"collision_{n}_engine"] = d.blocks[f"ca_{names[0]}"].engine.engine
                loop_60 = sim.timings["loop_s"]
            if key in ("_bypassed", "_python_master"):
                continue
            out[f"{p}_infeasible_steps"] = int(sum(np.sum(res[f"ca_{a}.status"] == 2) for a in names))
            paths[key] = _positions_ft(res, names, hz // 10)
        for key, hz in (("", 60), ("_120hz", 120)):
            alone = _ring_campaign(n, stop, {}, hz)
            alone["blocks"] = {a: alone["blocks"][a] | {"inputs": {"fcs/elevator-cmd-norm": 0.0,
                                                                   "fcs/aileron-cmd-norm": 0.0}} for a in names}
            alone["connections"] = []
            d, h = _build(alone, Path(tmp) / f"alone{key}.json")
            sim = Simulator(d, step_size=h)
            sim.run(stop)
            out[f"collision_{n}_jsbsim_only{key}_realtime_factor"] = stop / sim.timings["loop_s"]
    out[f"collision_{n}_native_speedup"] = (out[f"collision_{n}_realtime_factor"]
                                            / out[f"collision_{n}_python_master_realtime_factor"])
    a, b = paths[""], paths["_120hz"]
    m = min(a.shape[2], b.shape[2])
    out[f"collision_{n}_120hz_max_path_difference_ft"] = float(np.max(np.linalg.norm(a[:, :, :m] - b[:, :, :m],
                                                                                      axis=1)))
    from testbed.blocks.jsbsim_logging import thread_router

    thread_router().sink = []  # the project's logger, as every JSBSim block has it (its records kept, not printed)
    fdm = jsbsim.FGFDMExec(None)
    level = fdm.get_debug_level()
    fdm.load_model("f16")
    fdm.set_dt(1.0 / 60.0)
    for k, v in {"ic/h-sl-ft": 10000.0, "ic/vt-kts": 450.0}.items():
        fdm[k] = v
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    for _ in range(60):
        fdm.run()
    # one bare step at JSBSim's debug level 0 (run_reports = false) and at its default (the reports kept),
    # interleaved in blocks of 150 steps so that both see the same machine (30 s of flight in all, well above the
    # ground: the untrimmed F-16 sinks from 10 000 ft)
    times = {0: [], level: []}
    for _ in range(6):
        for lv in (0, level):
            fdm.set_debug_level(lv)
            t0 = time.perf_counter()
            for _ in range(150):
                fdm.run()
            times[lv].append((time.perf_counter() - t0) / 150 * 1e6)
    fdm.set_debug_level(level)
    out["jsbsim_f16_step_us"] = float(np.median(times[0]))
    out["jsbsim_f16_step_us_with_run_reports"] = float(np.median(times[level]))
    out["run_reports_step_cost_ratio"] = out["jsbsim_f16_step_us_with_run_reports"] / out["jsbsim_f16_step_us"]
    out[f"collision_{n}_jsbsim_share_of_loop"] = n * out["jsbsim_f16_step_us"] * 1e-6 * 60.0 * stop / loop_60
    return out
