"""Benchmark: the Breeden-Panagou timing table on the left-turn intersection (ECBF, PCBF, NMPC, same horizon).

The seed ("Cars Left Turn Intersection") reports average control computation
times in MATLAB: ECBF 0.0011 s, PCBF 0.0061 s (quadprog), NMPC 0.40 s (nlmpc +
fmincon, SQP limited to 8 iterations); ratios PCBF/ECBF 5.5, NMPC/ECBF 364,
NMPC/PCBF 66.  ``run()`` drives the left-turn case with the PCBF (C engine)
for 10 s at 50 Hz and, at every step, calls the ECBF (generated C step), the
PCBF and the NMPC (:mod:`testbed.predictive.nmpc`, IPOPT, 100 nodes over the
PCBF's 10 s horizon, warm-started from its own previous solution) on the same
state and nominal command, each call timed alone with ``perf_counter_ns``
(:class:`testbed.predictive.comparison.FilterTimingBlock` does the same inside
a campaign run).  It returns the medians and means per filter [us], the three
ratios of the means beside the seed's, and the NMPC's iteration counts.
"""

from __future__ import annotations

import time

import numpy as np

from testbed.predictive import intersection as I

SEED_S = {"ecbf": 0.0011, "pcbf": 0.0061, "nmpc": 0.40}


def run() -> dict:
    geo = I.LeftTurn()
    ecbf = I.ecbf_filter(geo=geo, compiled=True)
    pcbf = I.pcbf_filter(geo=geo, v_cmd=geo.v_cmd, compiled=True)
    nmpc = I.nmpc_filter(geo=geo, v_cmd=geo.v_cmd)
    io = ecbf.compiled_step.new_buffer()
    run_ecbf = ecbf.compiled_step.runner(io)
    drive = pcbf.make_step()
    shadow = pcbf.make_step(pcbf.new_buffer())
    x = np.array(geo.x0, float)
    dt = 0.02
    times = {"ecbf": [], "pcbf": [], "nmpc": []}
    ns = time.perf_counter_ns
    for k in range(500):
        un = I.nominal(x, geo.v_cmd)
        vals = list(x) + list(un)
        t0 = ns()
        io[0:6] = vals
        run_ecbf()
        t1 = ns()
        shadow(vals)
        t2 = ns()
        nmpc.solve(x, un)
        t3 = ns()
        if k:  # the first call of each (cold caches, the NMPC's cold start) is not counted
            times["ecbf"].append((t1 - t0) / 1e3)
            times["pcbf"].append((t2 - t1) / 1e3)
            times["nmpc"].append((t3 - t2) / 1e3)
        u = np.asarray(drive(vals)[:2], float)
        x = np.array([x[0] + dt * x[2] + 0.5 * dt * dt * u[0], x[1] + dt * x[3] + 0.5 * dt * dt * u[1],
                      x[2] + dt * u[0], x[3] + dt * u[1]])
    mean = {k: float(np.mean(v)) for k, v in times.items()}
    out = {f"{k}_us_median": float(np.median(v)) for k, v in times.items()}
    out.update({f"{k}_us_mean": mean[k] for k in mean})
    out.update({
        "pcbf_over_ecbf": mean["pcbf"] / mean["ecbf"], "nmpc_over_ecbf": mean["nmpc"] / mean["ecbf"],
        "nmpc_over_pcbf": mean["nmpc"] / mean["pcbf"],
        "seed_pcbf_over_ecbf": SEED_S["pcbf"] / SEED_S["ecbf"], "seed_nmpc_over_ecbf": SEED_S["nmpc"] / SEED_S["ecbf"],
        "seed_nmpc_over_pcbf": SEED_S["nmpc"] / SEED_S["pcbf"],
        "speedup_vs_seed_ecbf": SEED_S["ecbf"] * 1e6 / mean["ecbf"],
        "speedup_vs_seed_pcbf": SEED_S["pcbf"] * 1e6 / mean["pcbf"],
        "speedup_vs_seed_nmpc": SEED_S["nmpc"] * 1e6 / mean["nmpc"],
        "nmpc_nodes": nmpc.N, "horizon_s": nmpc.horizon, "pcbf_samples": pcbf.rollout.n_samples,
        "nmpc_iterations_median": float(np.median(nmpc.iterations[1:])),
        "nmpc_iterations_max": int(max(nmpc.iterations)), "calls": len(times["ecbf"]),
    })
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
