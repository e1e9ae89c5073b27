"""The adaptive filters in C (issue 16): the interior-point SOCP solver against clarabel, the C engines of the MRAC
and the reference filters against their Python reference, and their FMUs (validity, C only, rebuild, FMU state,
the MRAC with its filter as one FMU, a third-party master)."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from testbed.adaptive.design import build_design
from testbed.adaptive.mrac import MRACBlock
from testbed.adaptive.reference_barriers import barrier_from_spec
from testbed.adaptive.reference_filters import make_reference_filter
from testbed.adaptive.socp_solver import filter_program, solve, solve_program
from testbed.core.block import RunContext

ROOT = Path(__file__).resolve().parents[1]

MISSILE = {"plant": {"class": "missile", "V": 238.0, "altitude": 0.0, "lam_range": [0.4, 1.1]},
           "tracked": ["alpha"], "method": "poles", "poles": [[-8.0, 6.0], [-8.0, -6.0]], "gamma_x": 20.0,
           "gamma_r": 20.0, "bound_margin": 0.1}
MISSILE_BARRIER = {"type": "upper_limit", "state": "alpha", "limit": 0.17453293, "relative_degree": 2,
                   "gamma1": 4.0, "decouple": "q"}
POINT_MASS = {"plant": {"class": "point_mass", "m_nominal": 1.0, "k_nominal": 0.5, "b_nominal": 0.5,
                        "m_range": [0.8, 4.0], "k_range": [0.0, 2.0], "b_range": [0.0, 1.5]},
              "tracked": ["x", "y"], "gamma_x": 2.0, "gamma_r": 2.0, "gamma_f": 2.0}
PILLAR = {"type": "pillar", "center": [0.0, 2.0], "radius": 0.4, "gamma1": 3.0, "v_max": 2.0}


# -- the SOCP solver ------------------------------------------------------------------------------------------------
def _clarabel(cost, G, h, q, nl, tol=1e-8):
    import clarabel
    import scipy.sparse as sp

    s = clarabel.DefaultSettings()
    s.verbose = False
    s.presolve_enable = False
    s.tol_feas = s.tol_gap_abs = s.tol_gap_rel = tol
    cones = [clarabel.NonnegativeConeT(nl), clarabel.SecondOrderConeT(q), clarabel.SecondOrderConeT(q)]
    return clarabel.DefaultSolver(sp.csc_matrix((cost.size, cost.size)), cost, sp.csc_matrix(G), h, cones, s).solve()


def _filter_cost(rho, a, c, beta, rs, lo=None, hi=None, rho_w=1e-3, sw=1e4):
    """The robust filter's objective at ``rho`` with the slack eliminated (exact, no solver tolerance)."""
    rho = np.asarray(rho, float)
    if lo is not None:
        rho = np.clip(rho, lo, hi)
    return (np.linalg.norm(rho - rs) + rho_w * np.linalg.norm(rho)
            + sw * max(0.0, -beta - float(a @ rho) + c * np.linalg.norm(rho)))


_finite = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def socp_instances(draw):
    """Robust-filter SOCPs: 1 or 2 references, with or without bounds, scaled over decades; the robust row may
    be attainable (feasible: sigma = 0) or not (infeasible: the slack carries it)."""
    p = draw(st.integers(1, 2))
    scale = 10.0 ** draw(st.floats(-2.0, 1.0))
    a = np.array([draw(_finite) for _ in range(p)]) * scale
    c = abs(draw(_finite)) * 10.0 ** draw(st.floats(-3.0, 0.5))
    beta = draw(_finite) * 10.0 ** draw(st.floats(-2.0, 1.0))
    rs = np.array([draw(_finite) for _ in range(p)]) * 2.0
    kw = {}
    if draw(st.booleans()):
        kw = {"lo": -np.array([draw(st.floats(0.1, 2.0)) for _ in range(p)]),
              "hi": np.array([draw(st.floats(0.1, 2.0)) for _ in range(p)])}
    return a, c, beta, rs, kw


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(socp_instances())
# found by the deterministic profile and by HYPOTHESIS_PROFILE=explore (the normal-equation solver of before: a
# solution 9453 away from the start, the robust row nearly degenerate (c = 0.99986 |a|), status 2; clarabel's 1e-8
# objective 1.16e-4 above the optimum; the cone (v, rho - rho*) at its apex, status 2)
@example(inst=(np.array([0.75]), 0.7498942093324559, -1.0, np.array([0.0]), {}))
@example(inst=(np.array([0.0, -0.75]), 0.6731703824144982, -0.14058533129758727, np.array([1.5, -0.75]), {}))
@example(inst=(np.array([7.27371682]), 0.0, 6.235434605645058, np.array([1.875]), {}))
def test_socp_solver_matches_clarabel(inst):
    """On random feasible and infeasible instances the C interior-point method converges and its solution is as good
    as clarabel's (the objective with the slack eliminated), and both agree on whether the robust row could be met."""
    a, c, beta, rs, kw = inst
    mine = solve(a, c, beta, rs, **kw)
    ref = _clarabel(*filter_program(a, c, beta, rs, **kw))
    assert mine.status in (0, 3), (mine.status, mine.iterations)  # solved / almost solved
    assert str(ref.status) in ("Solved", "AlmostSolved")
    p = a.size
    f_mine = _filter_cost(mine.x[:p], a, c, beta, rs, **kw)
    f_ref = _filter_cost(np.array(ref.x[:p]), a, c, beta, rs, **kw)
    # _filter_cost is the objective of a feasible point (v, eta, sigma optimal for rho, rho in the box), so it is
    # never below the optimum: the lower of the two is the closer.  It weighs the robust row's residual by the slack
    # weight 1e4, so clarabel at tol 1e-8 (residuals relative to the data's norms) lands up to 3e-4 above the
    # optimum (2e-4 relative; 1.747647 on the second example above, where clarabel at 1e-12 gives 1.747531044, this
    # solver 1.747530949 and a dual bound from its z 1.747530943); this solver was never worse than clarabel by more
    # than 6e-9 relative over 10^4 drawn examples.  It must not be worse than clarabel's beyond 1e-6 relative.
    assert f_mine <= f_ref + 1e-6 * (1.0 + abs(f_ref)), (f_mine, f_ref)
    cost, G, h, q, nl = filter_program(a, c, beta, rs, **kw)
    # primal feasibility to the tolerance (the slack column included)
    s = h - G @ mine.x
    assert s[:nl].min() >= -1e-7 * (1 + np.abs(h).max())
    for k in range(2):
        blk = s[nl + k * q: nl + (k + 1) * q]
        assert blk[0] >= np.linalg.norm(blk[1:]) - 1e-7 * (1 + np.abs(h).max())
    # infeasible (sigma > 0) alike; near the threshold either answer is within tolerance
    sig_m, sig_r = mine.x[p + 2], ref.x[p + 2]
    thr = 1e-6 * (1.0 + abs(beta))
    if abs(sig_r - thr) > 1e-4 * (1 + abs(beta)):
        assert (sig_m > thr) == (sig_r > thr), (sig_m, sig_r)


def test_socp_solver_reports_an_iteration_limit():
    a, c, beta, rs = np.array([1.0, 0.5]), 0.1, -2.0, np.array([0.3, -0.2])
    assert solve(a, c, beta, rs, max_iter=2).status == 1
    assert solve(a, c, beta, rs).status == 0


def _in_cone(u, nl, q, tol=1e-12):
    """``u`` in R+^nl x Q^q x Q^q (to ``tol``)."""
    return u[:nl].min() >= -tol and all(u[nl + k * q] >= np.linalg.norm(u[nl + k * q + 1:nl + (k + 1) * q]) - tol
                                        for k in range(2))


def test_socp_solver_certifies_infeasibility():
    """Primal infeasible (x <= -1 and x >= 1): status 4 with z in K, G'z = 0, h'z = -1; unbounded (min -x, x >= 0):
    status 5 with -G x in K, c'x = -1 (the homogeneous embedding's certificates)."""
    cone_rows, cone_h = [[0.0]] * 4, [1.0, 0.0, 1.0, 0.0]  # two cones of size 2, s fixed at (1, 0)
    G, h = np.array([[1.0], [-1.0], *cone_rows]), np.array([-1.0, -1.0, *cone_h])
    r = solve_program(np.array([1.0]), G, h, 2, 2)
    assert r.status == 4
    assert h @ r.z == pytest.approx(-1.0) and np.abs(G.T @ r.z).max() <= 1e-8 and _in_cone(r.z, 2, 2)
    G, h = np.array([[-1.0], [0.0], *cone_rows]), np.array([0.0, 1.0, *cone_h])
    r = solve_program(np.array([-1.0]), G, h, 2, 2)
    assert r.status == 5
    assert -r.x[0] == pytest.approx(-1.0) and _in_cone(-G @ r.x, 2, 2)


# -- C engines against the Python reference ---------------------------------------------------------------------
_FORM_PARAMS = {"standard": {}, "buffer": {"delta": 0.3}, "ebr": {"gamma0": 2.0, "eps": 5.0, "gamma_min": 0.5},
                "ebsb": {"delta": 0.01},
                "ebsf": {"w0": 0.05}, "socp": {"L1": 0.02, "L2": 0.02, "M": 0.0,
                                                "theta_bounds": {"x": 0.01, "r": 0.01, "f": 0.01}},
                "socp_structured": {"structured": True, "L1": 0.05, "L2": 0.05, "M": 0.01}}


def _random_inputs(f, rng, which):
    u = list(f.u)
    if which == "missile":
        u[0] = rng.uniform(-0.1, 0.4)
        u[1:3] = rng.uniform(-0.2, 0.25, 2)
        u[3:5] = np.array(u[1:3]) + rng.normal(0, 0.03, 2)
        u[5] = rng.normal(0, 0.1)
        u[6] = rng.uniform(0.5, 2.0)
    else:
        u[0:2] = rng.uniform(-1.5, 2.5, 2)
        xm = np.concatenate([rng.uniform(-1, 1, 1), rng.uniform(0.5, 3.5, 1), rng.normal(0, 0.5, 2)])
        u[2:6] = xm
        u[6:10] = xm + rng.normal(0, 0.05, 4)
        u[10:12] = rng.normal(0, 0.3, 2)
    return u


@pytest.mark.parametrize("which", ["missile", "point_mass"])
@pytest.mark.parametrize("form", list(_FORM_PARAMS))
def test_reference_filter_c_engine_matches_python(form, which):
    """The closed forms repeat the Python arithmetic (equal to the last bit); the robust form agrees to the solver
    tolerance (clarabel on the Python path, the project's interior-point method in C)."""
    d = build_design(MISSILE if which == "missile" else POINT_MASS)
    bar = barrier_from_spec(d, MISSILE_BARRIER if which == "missile" else PILLAR)
    rb = [-0.0872665, 0.3490659] if which == "missile" else [[-2.0, 2.0], [-1.0, 3.0]]
    kw = _FORM_PARAMS[form]
    base = form.split("_")[0]
    py = make_reference_filter("f", base, d, bar, gamma=2.0, r_bounds=rb, **kw)
    cc = make_reference_filter("f", base, d, bar, gamma=2.0, r_bounds=rb, compiled=True, **kw)
    assert py.engine.engine == "python" and cc.engine.engine == "c"
    rng = np.random.default_rng(7)
    skip = {"solve_time", "iterations"}
    idx = [i for i, p in enumerate(py.outputs) if p.name not in skip]
    statuses = set()
    for _ in range(300):
        u = _random_inputs(py, rng, which)
        a, b = py.outputs_at(0.0, u), list(cc.outputs_at(0.0, u))
        statuses.add(a[2 * py.p])
        if base == "socp":
            assert a[2 * py.p] == b[2 * py.p]
            np.testing.assert_allclose(b[:py.p], a[:py.p], atol=2e-3)
            # the robust condition holds at the C solution as at clarabel's (to the solver tolerance)
            if a[2 * py.p] == 1.0:
                assert py.constraint_residual(u, b[:py.p]) >= -1e-6
        else:
            assert max(abs(a[i] - b[i]) for i in idx) <= 1e-13
        py.update(0.0, 0.01, u)  # the EBSB budget (the other forms have no state)
        cc.update(0.0, 0.01, u)
    assert 1.0 in statuses  # the filter acted


@pytest.mark.parametrize("spec", [MISSILE, POINT_MASS], ids=["missile", "point_mass"])
@pytest.mark.parametrize("xm0", ["plant", "trim"])
def test_mrac_c_engine_matches_python(spec, xm0):
    d = build_design(spec)
    py = MRACBlock("c", d, xm0=xm0, record_estimates=True)
    cc = MRACBlock("c", d, xm0=xm0, record_estimates=True, compiled=True)
    assert cc.engine.engine == "c"
    for b in (py, cc):
        b.setup(RunContext(start_time=0.0, stop_time=1.0, step_size=0.01, workdir=Path(".")))
        b.initialize(0.0)
    rng = np.random.default_rng(0)
    for _ in range(400):
        u = list(rng.normal(0, 0.5, len(py.inputs)))
        np.testing.assert_allclose(list(cc.outputs_at(0.0, u)), py.outputs_at(0.0, u), rtol=1e-12, atol=1e-13)
        py.update(0.0, 0.01, u)
        cc.update(0.0, 0.01, u)
    np.testing.assert_allclose(cc.theta_x, py.theta_x, atol=1e-13)
    np.testing.assert_allclose(cc.reference_state, py.reference_state, atol=1e-13)
    assert np.abs(cc.theta_x - d.theta_x0).max() > 1e-3  # it adapted


# -- the FMUs --------------------------------------------------------------------------------------------------------
_BLOCKS = """
[blocks.ctrl]
kind = "mrac"
plant = { class = "missile", V = 238.0, altitude = 0.0, lam_range = [0.4, 1.1] }
tracked = ["alpha"]
method = "poles"
poles = [[-8.0, 6.0], [-8.0, -6.0]]
gamma_x = 20.0
gamma_r = 20.0
bound_margin = 0.1

[blocks.filter]
kind = "reference_filter"
mrac = "ctrl"
form = "socp"
gamma = 4.0
r_bounds = [-0.0872665, 0.3490659]

[blocks.filter.barrier]
type = "upper_limit"
state = "alpha"
limit = 0.17453293
relative_degree = 2
gamma1 = 4.0
decouple = "q"

[blocks.pacbf]
kind = "acc_pacbf"

[blocks.pbcbf]
kind = "uam_pbcbf"
horizon = 4.0

[blocks.racbf]
kind = "acc_racbf"

[blocks.hocbf]
kind = "acc_hocbf"

[blocks.pcbf]
kind = "intersection_pcbf"
horizon = 4.0

[blocks.gcas]
kind = "f16_gcas"
horizon = 6.0

[blocks.ebsb]
kind = "reference_filter"
mrac = "ctrl"
form = "ebsb"
gamma = 4.0
r_bounds = [-0.0872665, 0.3490659]

[blocks.ebsb.barrier]
type = "upper_limit"
state = "alpha"
limit = 0.17453293
relative_degree = 2
gamma1 = 4.0
decouple = "q"
"""

_EXPORTS = {"mrac": ("ctrl", None), "socp": ("filter", None), "mrac_socp": ("filter", "ctrl"),
            "pacbf": ("pacbf", None), "pbcbf": ("pbcbf", None), "racbf": ("racbf", None),
            "hocbf_backup": ("hocbf", None), "pcbf": ("pcbf", None), "gcas": ("gcas", None),
            "ebsb": ("ebsb", None)}


@pytest.fixture(scope="module")
def adaptive_fmus(tmp_path_factory):
    from testbed.export import export_filter

    d = tmp_path_factory.mktemp("adaptive_fmus")
    f = d / "blocks.toml"
    f.write_text(_BLOCKS)
    return {k: export_filter(f, d / f"{k}.fmu", fmi_version=2 if k != "mrac_socp" else 3, block=b, controller=c)
            for k, (b, c) in _EXPORTS.items()}


@pytest.mark.parametrize("key", list(_EXPORTS))
def test_adaptive_and_predictive_fmus_are_valid_c_only_and_rebuild(adaptive_fmus, key, tmp_path):
    from conftest import rebuilt_by_fmpy, same_simulation
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    ex = adaptive_fmus[key]
    assert validate_fmu(str(ex.path)) == []
    md = read_model_description(str(ex.path))
    assert "engine: C" in md.description and "python" not in md.description.lower()
    ldd = shutil.which("ldd")
    with zipfile.ZipFile(ex.path) as zf:
        lib = next(n for n in zf.namelist() if n.startswith("binaries/") and n.endswith(".so"))
        zf.extract(lib, tmp_path)
        assert "sources/buildDescription.xml" in zf.namelist() and "sources/tbx.c" in zf.namelist()
    if ldd is not None:
        out = subprocess.run([ldd, str(tmp_path / lib)], capture_output=True, text=True).stdout
        assert "python" not in out.lower(), out
    nm = subprocess.run(["nm", "-D", "--defined-only", str(tmp_path / lib)], capture_output=True, text=True).stdout
    assert "DoStep" in nm and "tbx_" not in nm  # FMI entry points only
    same_simulation(ex.path, rebuilt_by_fmpy(ex.path, tmp_path), skip=("solve_time", "filter.solve_time"))


def _instance(path: Path, name: str):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(path))
    unz = extract(str(path))
    if md.fmiVersion.startswith("2"):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=name)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        get, put = fmu.getReal, fmu.setReal
        ser, deser = fmu.serializeFMUstate, fmu.deSerializeFMUstate
        getst, setst = fmu.getFMUstate, fmu.setFMUstate
    else:
        fmu = FMU3Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=name)
        fmu.instantiate()
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        get, put = fmu.getFloat64, fmu.setFloat64
        ser, deser = fmu.serializeFMUState, fmu.deserializeFMUState
        getst, setst = fmu.getFMUState, fmu.setFMUState
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and "solve_time" not in v.name
            and v.type in ("Real", "Float64")]  # the codes (status, policy) are Integer / Int32
    return fmu, vr, ins, outs, get, put, ser, deser, getst, setst


@pytest.mark.parametrize("key", ["mrac", "mrac_socp", "pacbf", "racbf", "ebsb"])
def test_adaptive_states_are_fmu_states_and_serialize(adaptive_fmus, key):
    """The estimates, the reference model and the auxiliary states live in the FMU state: restored by set and by
    deserialization (into another instance), the run continues exactly as the original."""
    path = adaptive_fmus[key].path
    a, vr, ins, outs, get, put, ser, deser, getst, setst = _instance(path, "a")

    def inputs(k):
        return [0.05 * np.sin(0.3 * k + i) + (20.0 if key in ("pacbf", "racbf") and i == 0 else 0.0)
                for i in range(len(ins))]

    def run(step, put, get, k0, n):
        rows = []
        for k in range(k0, k0 + n):
            put(ins, inputs(k))
            rows.append(list(get(outs)))
            step(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
        return np.array(rows)

    run(a.doStep, put, get, 0, 50)
    state = getst()
    blob = ser(state)
    first = run(a.doStep, put, get, 50, 50)
    setst(state)
    again = run(a.doStep, put, get, 50, 50)
    np.testing.assert_array_equal(again, first)
    b, _, _, _, get_b, put_b, _, deser_b, _, setst_b = _instance(path, "b")
    setst_b(deser_b(blob))
    np.testing.assert_array_equal(run(b.doStep, put_b, get_b, 50, 50), first)
    assert np.ptp(first, axis=0).max() > 0  # something moved
    for f in (a, b):
        f.terminate()
        f.freeInstance()


def test_mrac_with_its_filter_runs_in_libcosim_as_in_the_testbed(tmp_path, plant_fmus):
    """A third-party C++ master (libcosim, through libcosimpy) runs the MRAC + robust SOCP filter FMU in a loop with
    the missile FMU and gets the testbed's trajectory (its fixed-step algorithm is the testbed's Jacobi method)."""
    libcosim = pytest.importorskip("libcosimpy", reason="libcosimpy is in the test extras")  # noqa: F841
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from testbed.blocks.fmu_block import FMUBlock
    from testbed.core import Diagram, Simulator
    from testbed.export import export_filter

    (tmp_path / "b.toml").write_text(_BLOCKS)
    ex = export_filter(tmp_path / "b.toml", tmp_path / "mrac_socp.fmu", fmi_version=2, block="filter",
                       controller="ctrl")
    plant = plant_fmus[("missile", 2, "cs")]
    h, n = 0.001, 1500
    r_star = 0.2443461  # 14 deg against the 10 deg limit
    log_output_level(CosimLogLevel.ERROR)
    ce = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    ip = ce.add_local_slave(CosimLocalSlave(fmu_path=str(plant), instance_name="missile"))
    ic = ce.add_local_slave(CosimLocalSlave(fmu_path=str(ex.path), instance_name="ctrl"))
    vp = {v.name.decode(): v.reference for v in ce.slave_variables(ip)}
    vc = {v.name.decode(): v.reference for v in ce.slave_variables(ic)}
    ce.real_initial_value(ic, vc["r_star"], r_star)
    ce.real_initial_value(ip, vp["V"], 238.0)
    ce.real_initial_value(ip, vp["altitude"], 0.0)
    ce.connect_real_variables(ip, vp["alpha"], ic, vc["xp.alpha"])
    ce.connect_real_variables(ip, vp["q"], ic, vc["xp.q"])
    ce.connect_real_variables(ic, vc["u"], ip, vp["delta_cmd"])
    obs = CosimObserver.create_time_series()
    ce.add_observer(obs)
    watched = {"ctrl.u": (ic, vc["u"]), "ctrl.filter.h": (ic, vc["filter.h"]), "missile.alpha": (ip, vp["alpha"])}
    for i, v in watched.values():
        obs.start_time_series(i, v, CosimVariableType.REAL)
    obs.start_time_series(ic, vc["filter.status"], CosimVariableType.INTEGER)  # a code: an Integer variable
    assert ce.step(n)

    d = Diagram()
    d.add(FMUBlock("missile", plant, start_values={"V": 238.0, "altitude": 0.0}))
    d.add(FMUBlock("ctrl", ex.path, start_values={"r_star": r_star}))
    for a, b in (("missile.alpha", "ctrl.xp.alpha"), ("missile.q", "ctrl.xp.q"), ("ctrl.u", "missile.delta_cmd")):
        d.connect(a, b)
    res = Simulator(d, h, method="jacobi", record=[*watched, "ctrl.filter.status"]).run(n * h, 0.0)
    for col, (i, v) in watched.items():
        t_ns, _, vals = obs.time_series_real_samples(i, v, 1, n)
        np.testing.assert_allclose(np.asarray(t_ns) * 1e-9, res.time[1:n + 1], atol=1e-12)
        np.testing.assert_allclose(vals, np.asarray(res[col])[1:n + 1], rtol=1e-9, atol=1e-12, err_msg=col)
    _, _, status = obs.time_series_integer_samples(ic, vc["filter.status"], 1, n)
    np.testing.assert_array_equal(status, np.asarray(res["ctrl.filter.status"])[1:n + 1])
    assert max(status) >= 1  # the filter acted on the way to the limit


def test_pbcbf_terrain_is_an_fmu_parameter_table(adaptive_fmus):
    """The UAM terrain (Table 2) comes as tunable parameters: moving the building in the FMU moves the predicted
    clearance as it does in the Python filter."""
    from testbed.predictive.uam import uam_pbcbf

    ex = adaptive_fmus["pbcbf"]
    assert [p for p in ex.parameters if p.startswith("terrain.")] == [
        f"terrain.{k}" for k in ("a_h", "b_h", "c_h", "d_h", "a_b", "b_b", "c_b", "d_b")]
    fmu, vr, ins, outs, get, put, *_ = _instance(ex.path, "t")
    eng = uam_pbcbf(horizon=4.0, compiled=False)
    x = [200.0, 8.0, 33.3, 0.0, 0.0, 0.0]
    put(ins, x + [10.0, 0.0])
    before = get([vr["h_P"]])[0]
    put([vr["terrain.d_b"]], [240.0])
    after = get([vr["h_P"]])[0]
    eng.set_parameters({"terrain.d_b": 240.0})
    assert after == pytest.approx(eng.evaluate(x)["value"], rel=1e-9, abs=1e-9)
    assert after < before - 1.0  # the building moved towards the aircraft
    fmu.terminate()
    fmu.freeInstance()


def test_export_depends_on_the_c_form_interface_only():
    """The layering: importing the exporter loads no campaign, filter, adaptive or predictive module (a new kind
    becomes exportable by implementing c_form, not by editing the exporter)."""
    code = ("import sys, testbed.export, testbed.export.fmu, testbed.export.source; "
            "print([m for m in sys.modules if m.startswith(('testbed.campaign', 'testbed.filters', "
            "'testbed.adaptive', 'testbed.predictive', 'testbed.barriers'))])")
    out = subprocess.run([__import__("sys").executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         check=True).stdout.strip()
    assert out == "[]", out


def test_a_python_escape_controller_is_refused():
    import casadi as ca

    from testbed.core import ConfigurationError
    from testbed.predictive import PBCBF

    x = ca.SX.sym("x", 2)
    with pytest.raises(ConfigurationError, match="Python callable.*casadi expression"):
        PBCBF(x, ca.vertcat(x[1], 0.0), ca.vertcat(0.0, 1.0), x[0], lambda s: [-1.0], -x[1], u_min=[-1.0],
              u_max=[1.0], state_names=["p", "v"], input_names=["a"], compiled=False)


@pytest.mark.parametrize("key", list(_EXPORTS))
def test_every_exported_fmu_runs_in_libcosim_as_in_the_testbed(adaptive_fmus, key, tmp_path):
    """Each exported FMU alone in libcosim, its inputs held at given values, gives the testbed's outputs
    (libcosim is an FMI 2.0 master: an FMI 3.0 export is run as its FMI 2.0 twin of the same C form)."""
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the test extras")
    from fmpy import read_model_description
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from testbed.blocks.fmu_block import FMUBlock
    from testbed.core import Diagram, Simulator
    from testbed.export import export_fmu

    ex = adaptive_fmus[key]
    path = ex.path if ex.fmi_version == 2 else export_fmu(ex.form, tmp_path / f"{key}.fmu", fmi_version=2).path
    md = read_model_description(str(path))
    ins = [v for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output" and "solve_time" not in v.name]
    ints = {v.name for v in md.modelVariables if v.type in ("Integer", "Int32")}
    values = {v.name: float(v.start or 0.0) + 0.01 * (i + 1) for i, v in enumerate(ins)}
    h, n = 0.01, 40
    log_output_level(CosimLogLevel.ERROR)
    ce = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    i0 = ce.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name="f"))
    vr = {v.name.decode(): v.reference for v in ce.slave_variables(i0)}
    for name, value in values.items():
        ce.real_initial_value(i0, vr[name], value)
    obs = CosimObserver.create_time_series()
    ce.add_observer(obs)
    for o in outs:
        obs.start_time_series(i0, vr[o], CosimVariableType.INTEGER if o in ints else CosimVariableType.REAL)
    assert ce.step(n)
    d = Diagram()
    d.add(FMUBlock("f", path, start_values=values))
    res = Simulator(d, h, record=[f"f.{o}" for o in outs]).run(n * h, 0.0)
    moved = False
    for o in outs:
        samples = obs.time_series_integer_samples if o in ints else obs.time_series_real_samples
        _, _, vals = samples(i0, vr[o], 1, n)
        ours = np.asarray(res[f"f.{o}"])[1:n + 1]
        np.testing.assert_allclose(vals, ours, rtol=1e-12, atol=1e-12, err_msg=o)
        moved |= bool(np.ptp(ours) > 0) or bool(np.any(ours != 0))
    assert moved


@pytest.mark.parametrize("key", list(_EXPORTS))
def test_exported_sources_are_strict_c99(adaptive_fmus, key, tmp_path):
    """What a user builds with another compiler: plain C99, no warnings but casadi's unused arguments."""
    with zipfile.ZipFile(adaptive_fmus[key].path) as zf:
        zf.extractall(tmp_path)
    src = tmp_path / "sources"
    for c in sorted(src.glob("*.c")):
        proc = subprocess.run(["gcc", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-pedantic", "-Wall", "-Wextra",
                               "-Wno-unused-parameter", "-Wno-unused-const-variable", "-Werror", f"-I{src}", "-c",
                               str(c), "-o", str(tmp_path / (c.stem + ".o"))], capture_output=True, text=True)
        assert proc.returncode == 0, f"{c.name}:\n{proc.stderr[-3000:]}"
