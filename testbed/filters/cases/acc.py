"""Adaptive cruise control (ACC): the classic CBF benchmark, as a design model and two oracle runs.

Plant (Ames, Grizzle & Tabuada 2014; Ames et al. 2017; the figures on which
independent public re-implementations of the benchmark agree), state ``x = (p, v, z)``: ego
position [m], ego speed [m/s], gap to the lead car [m]; input ``u`` the wheel
force [N]::

    p' = v,   v' = (u - Fr(v)) / m,   z' = v0 - v,   Fr(v) = f0 + f1 v + f2 v^2.

* :func:`run_case1`: CLF-CBF-QP with the braking-distance barrier
  ``B = z - Th v - (v0 - v)^2 / (2 cd g)``, CLF ``V = (v - vd)^2``, both with
  rate 5, input bounds ``[-cd m g, ca m g]``, zero-order hold at 0.02 s,
  run through the co-simulation core (plant block, nominal controller block,
  :class:`~testbed.filters.SafetyFilterBlock` inserted on the command).
* :func:`run_case2`: the explicit (closed-form) filter of ``h = z - 1.8 v``
  with ``alpha(h) = h`` and nominal ``k(x) = -m (v - vd)``, in continuous
  time (the filter is evaluated inside the ODE right-hand side).

Both return plain arrays so tests compare them with the published figures.
The blocks :class:`ACCPlant` and :class:`ACCNominal` are also the campaign
kinds ``acc_plant`` and ``acc_nominal``; ``campaigns/acc_cbf.toml`` runs both
cases with every published figure as a criterion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.barriers import CLF, DesignModel, Linear, ZeroingCBF
from testbed.core import ConfigurationError, Diagram, PythonBlock, Simulator
from testbed.filters import SafetyFilter, SafetyFilterBlock

M = 1650.0  #: vehicle mass [kg]
G = 9.81  #: gravity [m/s^2]
F0, F1, F2 = 0.1, 5.0, 0.25  #: rolling resistance coefficients [N], [N s/m], [N s^2/m^2]
V0 = 14.0  #: lead speed, case 1 [m/s]
V0_CASE2 = 13.89  #: lead speed, case 2 [m/s]
VD = 24.0  #: desired speed [m/s]
TH = 1.8  #: headway [s]
CA = CD = 0.3  #: acceleration / deceleration bound as a fraction of g


def rolling_resistance(v):
    """``Fr(v) = f0 + f1 v + f2 v^2`` [N] (works on floats, arrays and casadi SX).

    Parameters
    ----------
    v : float, ndarray or casadi.SX
        Ego speed [m/s].
    """
    return F0 + F1 * v + F2 * v * v


def acc_model(*, with_position: bool = True, bounds: bool = True, v0: float = V0) -> DesignModel:
    """The ACC design model.

    Parameters
    ----------
    with_position : bool
        State ``(p, v, z)`` (case 1) or ``(v, z)`` (case 2).
    bounds : bool
        Input bounds ``[-cd m g, ca m g]`` N (case 1) or none (case 2).
    v0 : float
        Default lead speed [m/s]; it is a model parameter (``"v0"``), so a
        filter block has a ``v0`` input port.
    """
    v, z, v0s = ca.SX.sym("v"), ca.SX.sym("z"), ca.SX.sym("v0")
    fv = ca.vertcat(-rolling_resistance(v) / M, v0s - v)
    gv = ca.vertcat(1.0 / M, 0.0)
    if with_position:
        p = ca.SX.sym("p")
        x = ca.vertcat(p, v, z)
        f = ca.vertcat(v, fv)
        g = ca.vertcat(0.0, gv)
        units = ("m", "m/s", "m")
        box = ([0.0, 0.0, 0.0], [1000.0, 30.0, 150.0])
    else:
        x = ca.vertcat(v, z)
        f, g = fv, gv
        units = ("m/s", "m")
        box = ([0.0, 0.0], [30.0, 150.0])
    kw = {"u_min": -CD * M * G, "u_max": CA * M * G} if bounds else {}
    return DesignModel(x, f, g, p=v0s, param_values=[v0], input_names=["u"], input_units=["N"],
                       state_units=units, param_units=["m/s"], sample_box=box, name="acc", **kw)


def case1_barriers():
    """``(cbf, clf)`` of case 1: braking-distance CBF and speed CLF, both with rate 5."""
    cbf = ZeroingCBF(lambda m: m["z"] - TH * m["v"] - (m["v0"] - m["v"]) ** 2 / (2 * CD * G), Linear(5.0),
                     name="B")
    clf = CLF(lambda m: (m["v"] - VD) ** 2, 5.0, penalty=2e-2, name="V")
    return cbf, clf


def case1_filter(*, backend: str = "active_set", compiled="auto", policy=None) -> SafetyFilter:
    """The case-1 CLF-CBF-QP: ``H = diag(2/m^2, 2e-2)`` over ``(u, delta)``, nominal ``u* = Fr(v)``.

    The benchmark writes the cost as ``1/2 x'Hx + f'x`` with ``f = -(2/m^2) Fr(v) e_u``, which is
    ``(u - Fr)^2 / m^2 + 1e-2 delta^2`` up to a constant; the filter's convention
    ``(u - u*)' W (u - u*) + p delta^2`` with ``W = 2/m^2``, ``p = 2e-2`` is the same cost times 2,
    hence the same minimiser.

    Parameters
    ----------
    backend : str
        QP backend (``active_set``, ``clarabel``, ...).
    compiled : bool or "auto"
        Run the filter step compiled to C (True), in Python (False) or C when a compiler is found.
    policy : InfeasibilityPolicy, optional
        Default the slack policy.
    """
    cbf, clf = case1_barriers()
    return SafetyFilter(acc_model(), [cbf], clf=[clf], weight=2.0 / M**2, backend=backend, compiled=compiled,
                        policy=policy, name="acc_qp", h_units={cbf.name: "m"})


class ACCPlant(PythonBlock):
    """The ACC plant as a block: input ``u`` [N], outputs ``p, v, z`` and the lead speed ``v0``; RK4 with substeps.

    Parameters
    ----------
    name : str
        Block name.
    x0 : sequence of float
        Initial ``(p, v, z)`` in m, m/s, m.
    v0 : float
        Lead speed [m/s] (constant; also an output, the measured lead speed a filter needs).
    substeps : int
        RK4 steps per block step (the input is held over the step).
    """

    def __init__(self, name: str = "plant", x0: Sequence[float] = (0.0, 20.0, 100.0), v0: float = V0,
                 substeps: int = 10, *, step_size: float | None = None) -> None:
        super().__init__(name, inputs=[("u", "N")],
                         outputs=[("p", "m"), ("v", "m/s"), ("z", "m"), ("v0", "m/s")],
                         feedthrough=False, step_size=step_size)
        self.x0 = np.asarray(x0, float)
        if self.x0.shape != (3,) or not np.all(np.isfinite(self.x0)):
            raise ConfigurationError(f"block {name!r}: x0 must be three finite numbers (p, v, z), got {x0!r}")
        if not (math.isfinite(v0) and v0 >= 0):
            raise ConfigurationError(f"block {name!r}: lead speed v0 must be finite and >= 0, got {v0}")
        if int(substeps) < 1:
            raise ConfigurationError(f"block {name!r}: substeps must be >= 1, got {substeps}")
        self.v0, self.substeps = float(v0), int(substeps)
        self.x = self.x0.copy()

    def initialize(self, t0: float) -> None:
        self.x = self.x0.copy()

    def _rhs(self, x, u):
        v = x[1]
        return np.array([v, (u - rolling_resistance(v)) / M, self.v0 - v])

    def outputs_at(self, t, u):
        return (float(self.x[0]), float(self.x[1]), float(self.x[2]), self.v0)

    def update(self, t, h, u):
        x, dt, uu = self.x, h / self.substeps, u[0]
        for _ in range(self.substeps):
            k1 = self._rhs(x, uu)
            k2 = self._rhs(x + 0.5 * dt * k1, uu)
            k3 = self._rhs(x + 0.5 * dt * k2, uu)
            k4 = self._rhs(x + dt * k3, uu)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x


class ACCNominal(PythonBlock):
    """The nominal (unsafe) controllers of the two ACC cases: input ``v`` [m/s], output ``u`` [N].

    Parameters
    ----------
    name : str
        Block name.
    law : {"hold", "speed"}
        ``"hold"``: ``u* = Fr(v)``, the rolling resistance (case 1: the CLF does the speed tracking);
        ``"speed"``: ``u* = -k m (v - vd)`` (case 2, ``k = 1`` 1/s).
    vd : float
        Desired speed [m/s] of the ``"speed"`` law.
    gain : float
        ``k`` of the ``"speed"`` law [1/s].
    """

    def __init__(self, name: str = "nominal", law: str = "hold", vd: float = VD, gain: float = 1.0, *,
                 step_size: float | None = None) -> None:
        super().__init__(name, inputs=[("v", "m/s")], outputs=[("u", "N")], step_size=step_size)
        if law not in ("hold", "speed"):
            raise ConfigurationError(f"block {name!r}: law must be 'hold' or 'speed', got {law!r}")
        self.law, self.vd, self.gain = law, float(vd), float(gain)
        if law == "hold":
            self.outputs_at = lambda t, u: (rolling_resistance(u[0]),)  # type: ignore[method-assign]
        else:
            k, vd_ = self.gain * M, self.vd
            self.outputs_at = lambda t, u: (-k * (u[0] - vd_),)  # type: ignore[method-assign]


def run_case1(*, backend: str = "active_set", compiled="auto", dt: float = 0.02, t_end: float = 20.0,
              x0=(0.0, 20.0, 100.0), substeps: int = 10) -> dict[str, np.ndarray]:
    """Case 1 through the co-simulation core.

    Parameters
    ----------
    backend : str
        QP backend of the filter.
    compiled : bool or "auto"
        Run the filter step compiled to C (True), in Python (False) or C when a compiler is found.
    dt : float
        Communication step [s].
    t_end : float
        Run length [s].
    x0 : tuple of float
        Initial ``(p [m], v [m/s], z [m])``.
    substeps : int
        RK4 substeps of the plant per step.

    Returns
    -------
    dict of str to ndarray
        ``t, p, v, z, u, u_nom, B, V, delta, status, policy, solve_time``
        (shape (n,) each, ``n = t_end / dt + 1``), plus ``"counts"`` (dict)
        and ``"engine"`` (str).
    """
    filt = case1_filter(backend=backend, compiled=compiled)
    blk = SafetyFilterBlock("cbf", filter=filt)
    plant = ACCPlant(x0=x0, substeps=substeps)
    nominal = ACCNominal("nominal", "hold")
    d = Diagram([nominal, blk, plant])
    d.connect("nominal.u", "plant.u")
    d.insert(blk, on="plant.u", input="u_nom", output="u")
    d.connect("plant.v", "nominal.v")
    for s in ("p", "v", "z"):
        d.connect(f"plant.{s}", f"cbf.{s}")
    rec = ["plant.p", "plant.v", "plant.z", "cbf.u", "cbf.u_nom", "cbf.B.h", "cbf.V.V", "cbf.V.delta",
           "cbf.status", "cbf.policy", "cbf.solve_time", "cbf.B.margin"]
    res = Simulator(d, dt, record=rec).run(t_end)
    out = {"t": res.time}
    for key, col in zip(("p", "v", "z", "u", "u_nom", "B", "V", "delta", "status", "policy", "solve_time",
                         "B_margin"), rec):
        out[key] = res[col]
    out["counts"] = blk.counts
    out["engine"] = filt.engine
    return out


def case2_filter(*, compiled="auto") -> SafetyFilter:
    """The case-2 explicit filter: ``h = z - 1.8 v``, ``alpha(h) = h``, no bounds, ``H = 1``.

    Parameters
    ----------
    compiled : bool or "auto"
        Run the filter step compiled to C (True), in Python (False) or C when a compiler is found.
    """
    model = acc_model(with_position=False, bounds=False, v0=V0_CASE2)
    cbf = ZeroingCBF(lambda m: m["z"] - TH * m["v"], Linear(1.0), name="h")
    return SafetyFilter(model, [cbf], weight=1.0, backend="closed_form", compiled=compiled, name="acc_explicit")


def run_case2(*, compiled="auto", t_end: float = 25.0, x0=(20.0, 100.0), rtol: float = 1e-10,
              atol: float = 1e-10) -> dict[str, np.ndarray]:
    """Case 2 in continuous time: ``x' = f(x) + g(x) u(x)`` with the closed-form filter inside the RHS.

    Parameters
    ----------
    compiled : bool or "auto"
        Run the filter step compiled to C (True), in Python (False) or C when a compiler is found.
    t_end : float
        Run length [s].
    x0 : tuple of float
        Initial ``(v [m/s], z [m])``.
    rtol, atol : float
        Tolerances of scipy's RK45.

    Returns
    -------
    dict of str to ndarray
        ``t, v, z, u, u_nom, h`` on a 0.01 s grid, and ``"engine"``.
    """
    from scipy.integrate import solve_ivp

    filt = case2_filter(compiled=compiled)
    step = filt.step
    v0 = V0_CASE2

    def control(v, z):
        k = -M * (v - VD)
        return step([v, z, v0, k])[0], k

    def rhs(t, x):
        u, _ = control(x[0], x[1])
        return [(u - rolling_resistance(x[0])) / M, v0 - x[0]]

    t_eval = np.linspace(0.0, t_end, int(round(t_end / 0.01)) + 1)
    sol = solve_ivp(rhs, (0.0, t_end), list(x0), method="RK45", t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"ACC case 2 integration failed: {sol.message}")
    v, z = sol.y
    uu = np.array([control(vi, zi) for vi, zi in zip(v, z)])
    return {"t": sol.t, "v": v, "z": z, "u": uu[:, 0], "u_nom": uu[:, 1], "h": z - TH * v,
            "engine": filt.engine}
