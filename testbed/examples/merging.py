"""Traffic merging of connected automated vehicles under the OCBF controller (Xiao, Cassandras & Belta, Secs. 4-5).

Source: the survey (seed ``safety-critical-optimal-control-survey-xiao-cassandras-belta``), Section 4 (the OCBF
approach: an optimal-control reference tracked by CBF-CLF QPs) and Section 5 (the merging problem, eqs. 26-33,
Fig. 3, the simulation parameters), after its reference [27].

Problem.  A main lane and a merging lane, each with a control zone (CZ) of length ``L`` from its origin to the
merging point (MP).  Vehicles (CAVs) arrive at the origins at random times, are numbered first-in-first-out by
the coordinator regardless of lane, and obey ``x' = v + w1``, ``v' = u + w2`` (eq. 33).  Each minimises
``beta (t_m - t_0) + int 1/2 u^2 dt`` (eq. 32) subject to

* rear-end safety with the vehicle ``i_p`` physically ahead in its lane, ``z = x_ip - x >= phi v + delta0``
  (eq. 28), over the whole CZ;
* safe merging with its FIFO predecessor ``i - 1`` when that one is in the other lane,
  ``z_{i,i-1}(t_m) >= phi v(t_m) + delta0`` (eq. 29) at the MP;
* ``v_min <= v <= v_max``, ``u_min <= u <= u_max`` (eq. 30).

OCBF (Sec. 4).  Step 1, at arrival: the unconstrained optimum of eq. (32) with ``x(t_0) = 0``, ``x(t_m) = L``,
free ``t_m`` and free terminal speed (Hamiltonian analysis: ``u* = a (t - t_m)`` linear, ``u*(t_m) = 0``,
``H(t_m) = 0``, hence ``a (v0 - a T^2 / 2) = -beta`` and ``v0 T - a T^3 / 3 = L`` with ``T = t_m - t_0``;
:func:`unconstrained_optimum`).  Step 2, at every ``dt``: the QP

    min (u - u_ref)^2 + p delta^2    s.t.  the CBFs of the constraints, a CLF of v - v*(t), u_min <= u <= u_max,

with ``u_ref = (x*(t) / x(t)) u*(t)`` (our reading of the survey's "u_ref depends on the optimal position, optimal
control and the actual vehicle position"; ``u*`` itself while ``x`` < 1 m), the CLF
``V = (v - v*)^2`` with rate ``c3`` (``2 (v - v*)(u - u*) + c3 V <= delta``), and the CBFs (linear class-K gains
``k``) made robust to the known noise bounds ``W1, W2`` (worst case of every noise term in ``b'``):

* rear end: ``b1 = x_ip - x - phi v - delta0``, ``v_ip - v - phi u - 2 W1 - phi W2 + k1 b1 >= 0``;
* merging: eq. (29) made continuous over the CZ as ``b2 = x_{i-1} - x - phi v x / L - delta0`` (the survey's
  ref. [27]: ``b2 >= 0`` at ``x = L`` is eq. 29), with
  ``v_{i-1} - v - phi (v^2 + x u) / L - 2 W1 - phi v W1 / L - phi x W2 / L + k2 b2 >= 0``;
* speed: ``-u - W2 + k3 (v_max - v) >= 0`` and ``u - W2 + k3 (v - v_min) >= 0``.

Comparison controllers: ``"oc"`` applies the reference ``u_ref`` clipped to the acceleration bounds (the
unconstrained optimum, no safety), ``"cbf_qp"`` is the survey's eq. (5) without a planner: the same constraints,
cost ``u^2 + p delta^2`` and a CLF towards ``v_max``.

Arrivals.  Poisson processes per lane (rate ``rate`` each), initial speeds uniform on ``[15, 20]`` m/s
(Sec. 5).  An arrival whose entry would violate a constraint at once (the same-lane gap below
``phi v + delta0 + 2 W1 / k1``, or its FIFO predecessor less than ``entry_gap`` into the zone, where the merging
row has no authority yet: its coefficient ``-phi x / L`` vanishes at ``x = 0``) is delayed, not dropped, until
it is safe: our reading; the survey does not say how it handles such entries.

Noise: uniform on ``[-W1, W1]`` and ``[-W2, W2]``, drawn per vehicle every ``dt`` and held (Sec. 5: ``W1 = 2 m/s``,
``W2 = 0.2 m/s^2``), from the run's seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.barriers import DesignModel
from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.core.block import Port, PythonBlock, RunContext
from testbed.core.errors import ConfigurationError

__all__ = ["MergingParameters", "MergingTraffic", "OCReference", "merging_filter", "unconstrained_optimum"]


@dataclass(frozen=True)
class MergingParameters:
    """The survey's Section 5 parameters (defaults) and the gains it leaves open (ours).

    Attributes
    ----------
    L : float
        Control-zone length [m] (400).
    phi : float
        Reaction time of the safe distance [s] (1.8).
    delta0 : float
        Standstill distance [m] (0).
    u_min, u_max : float
        Acceleration bounds [m/s^2] (+-3.924, 0.4 g).
    v_min, v_max : float
        Speed bounds [m/s] (0, 30).
    beta : float
        Weight of travel time against energy in eq. 32 (1).
    c3 : float
        CLF rate [1/s] (10).
    W1, W2 : float
        Noise bounds [m/s], [m/s^2] (2, 0.2).
    k1, k2, k3 : float
        Linear class-K gains of the rear-end, merging and speed CBFs [1/s] (ours: 1, 1, 1).
    p_clf : float
        Weight of the CLF slack (ours: 1).
    """

    L: float = 400.0
    phi: float = 1.8
    delta0: float = 0.0
    u_min: float = -3.924
    u_max: float = 3.924
    v_min: float = 0.0
    v_max: float = 30.0
    beta: float = 1.0
    c3: float = 10.0
    W1: float = 2.0
    W2: float = 0.2
    k1: float = 1.0
    k2: float = 1.0
    k3: float = 1.0
    p_clf: float = 1.0


@dataclass(frozen=True)
class OCReference:
    """The unconstrained optimum of one vehicle: ``u*(tau) = a (tau - T)`` for ``tau = t - t0`` in ``[0, T]``.

    Attributes
    ----------
    t0, v0 : float
        Arrival time [s] and speed [m/s].
    a : float
        Slope of the optimal control [m/s^3] (negative).
    T : float
        Optimal travel time [s].
    cost : float
        ``beta T + int_0^T u*^2 / 2`` (eq. 32).
    """

    t0: float
    v0: float
    a: float
    T: float
    cost: float

    def at(self, t: float) -> tuple[float, float, float]:
        """``(x*, v*, u*)`` at time ``t`` (held at the terminal values after ``t0 + T``)."""
        tau = min(max(t - self.t0, 0.0), self.T)
        a, T, v0 = self.a, self.T, self.v0
        u = a * (tau - T)
        v = v0 - a * T * tau + 0.5 * a * tau * tau
        x = v0 * tau - 0.5 * a * T * tau * tau + a * tau ** 3 / 6.0
        if t - self.t0 > T:
            x += v * (t - self.t0 - T)
            u = 0.0
        return x, v, u


def unconstrained_optimum(t0: float, v0: float, L: float, beta: float) -> OCReference:
    """Solve eq. (32) without constraints (module docstring): ``a = (v0 - sqrt(v0^2 + 2 beta T^2)) / T^2`` and
    ``v0 T - a T^3 / 3 = L`` for ``T`` (bisection; the left side grows with ``T``)."""
    if not (v0 > 0 and L > 0 and beta >= 0):
        raise ConfigurationError(f"unconstrained optimum needs v0 > 0, L > 0, beta >= 0, got {v0}, {L}, {beta}")

    def a_of(T):
        return (v0 - math.sqrt(v0 * v0 + 2.0 * beta * T * T)) / (T * T)

    def g(T):
        return v0 * T - a_of(T) * T ** 3 / 3.0 - L

    lo, hi = 1e-6, L / v0
    if g(hi) < 0:
        raise ConfigurationError("unconstrained optimum: no travel time found")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if g(mid) > 0:
            hi = mid
        else:
            lo = mid
    T = 0.5 * (lo + hi)
    a = a_of(T)
    return OCReference(t0, v0, a, T, beta * T + a * a * T ** 3 / 6.0)


class _Row(Barrier):
    """A row ``a(x, p) u (+ delta) >= b(x, p)`` given by expressions (with a slack for the CLF row)."""

    def __init__(self, name: str, a, b, *, slack: bool = False, penalty: float = 1.0, logs=None) -> None:
        super().__init__(name)
        self.a, self.b, self.slack, self.penalty, self.logs = a, b, slack, penalty, dict(logs or {})

    def build(self, model: DesignModel) -> BuiltBarrier:
        a = ca.SX(self.a(model)).reshape((1, model.m))
        return self._finish(model, "clf" if self.slack else "affine", 1, a, ca.SX(self.b(model)),
                            list(self.logs), [ca.SX(f(model)) for f in self.logs.values()], slack=self.slack,
                            penalty=self.penalty)


_BIG = 1e6  # right-hand side of a switched-off row: 0 u >= -1e6 always holds


def merging_filter(par: MergingParameters = MergingParameters(), *, compiled: bool | str = "auto",
                   name: str = "ocbf"):
    """The per-vehicle CBF-CLF QP of the module docstring, one :class:`~testbed.filters.SafetyFilter` for all.

    Design model: state ``(x, v)``; measured parameters ``xp, vp, onp`` (vehicle ahead in the lane, 1 when there
    is one), ``xm, vm, onm`` (FIFO predecessor in the other lane), ``vs, us`` (CLF target speed and its rate).
    Rows ``rear``, ``merge``, ``vmax``, ``vmin``; CLF row ``clf``; bounds ``[u_min, u_max]``; cost
    ``(u - u_nom)^2 + p delta^2`` (``u_nom`` = ``u_ref``).
    """
    from testbed.filters import SafetyFilter, Slack

    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    pn = ["xp", "vp", "onp", "xm", "vm", "onm", "vs", "us"]
    ps = [ca.SX.sym(n) for n in pn]
    model = DesignModel(ca.vertcat(x, v), ca.vertcat(v, 0), ca.vertcat(0, 1), p=ca.vertcat(*ps), param_names=pn,
                        param_values=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, par.v_max, 0.0], input_names=["u"],
                        input_units=["m/s2"], state_units=["m", "m/s"],
                        param_units=["m", "m/s", "", "m", "m/s", "", "m/s", "m/s2"], u_min=par.u_min,
                        u_max=par.u_max, sample_box=([0.0, 0.0], [par.L, par.v_max]), name="cav_qp")
    phi, d0, L, W1, W2 = par.phi, par.delta0, par.L, par.W1, par.W2

    def rear_b(m):
        b1 = m["xp"] - m["x"] - phi * m["v"] - d0
        rhs = -(m["vp"] - m["v"] - 2 * W1 - phi * W2 + par.k1 * b1)
        return m["onp"] * rhs - (1 - m["onp"]) * _BIG

    def merge_b(m):
        xx, vv = m["x"], m["v"]
        b2 = m["xm"] - xx - phi * vv * xx / L - d0
        rhs = -(m["vm"] - vv - phi * vv * vv / L - 2 * W1 - phi * vv * W1 / L - phi * xx * W2 / L + par.k2 * b2)
        return m["onm"] * rhs - (1 - m["onm"]) * _BIG

    rows = [
        _Row("rear", lambda m: -phi * m["onp"], rear_b,
             logs={"b": lambda m: m["onp"] * (m["xp"] - m["x"] - phi * m["v"] - d0) + (1 - m["onp"]) * _BIG}),
        _Row("merge", lambda m: -phi * m["x"] / L * m["onm"], merge_b),
        _Row("vmax", lambda m: -1.0, lambda m: W2 - par.k3 * (par.v_max - m["v"])),
        _Row("vmin", lambda m: 1.0, lambda m: W2 - par.k3 * (m["v"] - par.v_min)),
    ]
    clf = _Row("clf", lambda m: -2 * (m["v"] - m["vs"]),
               lambda m: -2 * (m["v"] - m["vs"]) * m["us"] + par.c3 * (m["v"] - m["vs"]) ** 2, slack=True,
               penalty=par.p_clf)
    return SafetyFilter(model, rows, clf=[clf], weight=1.0, backend="active_set", policy=Slack(),
                        compiled=compiled, name=name)



@dataclass
class _Vehicle:
    index: int  # FIFO order of entry
    lane: int  # 0 main, 1 merging
    t0: float
    v0: float
    ref: OCReference
    fmu: object
    set_u: object
    get_y: object
    x: float = 0.0
    v: float = 0.0
    energy: float = 0.0
    t_m: float | None = None
    J: float = math.nan


CONTROLLERS = ("ocbf", "oc", "cbf_qp")


class MergingTraffic(PythonBlock):
    """Both lanes of the merging problem with their vehicles, coordinator and controllers, as one block.

    Each vehicle is an instance of the ``cav`` FMU (:class:`testbed.models.cav.CAVModel`), created when it enters
    its lane's control zone and stepped with the block; the block draws the arrivals and the noise from its seed,
    keeps the FIFO queue, computes each vehicle's reference at entry and solves its QP at every step
    (:func:`merging_filter`; module docstring for the equations and our readings).

    Outputs (per step): ``n_arrived``, ``n_in_zone``, ``n_done`` (vehicles past the MP); over the vehicles done
    so far: ``travel_time`` [s], ``energy`` [m^2/s^3] (``int u^2 / 2``), ``cost`` (eq. 32) and
    ``cost_optimum`` (the same vehicles' unconstrained optima) means, ``cost_ratio`` (their ratio); ``rear_margin``
    [m] (the smallest ``x_ip - x - phi v - delta0`` in the zone now, ``BIG`` if no vehicle has one),
    ``min_rear_margin`` [m] (the smallest so far), ``min_merge_margin`` [m] (the smallest
    ``z_{1,0} - phi v - delta0`` at a vehicle's MP crossing with a FIFO predecessor in the other lane),
    ``v_max``, ``v_min`` [m/s] and ``u_max_abs`` [m/s^2] (over the vehicles in the zone now), ``status`` (the
    worst QP status of the step: 0 inactive, 1 active, 2 infeasible, 3 solver failure), ``policy``,
    ``infeasible`` (vehicle-steps infeasible so far), ``solve_time`` [s] (all QPs of the step).

    Parameters
    ----------
    name : str
    fmu : str
        Path of the ``cav`` FMU (Co-Simulation).
    controller : {"ocbf", "oc", "cbf_qp"}
        OCBF; the unconstrained optimum (reference clipped to the bounds, no safety); the plain CBF-QP (eq. 5).
    rate : float
        Arrival rate of each lane's Poisson process [1/s].
    n_vehicles : int
        Number of arrivals drawn (both lanes).
    speed_range : sequence of float
        Initial speeds, uniform [m/s].
    entry_gap : float
        Distance the FIFO predecessor in the other lane must have covered before a vehicle enters [m].
    noise : bool
        Apply the noise of eq. 33 (uniform, bounds ``W1``, ``W2``).
    seed : int
        Seed of the arrivals and the noise.
    parameters : dict, optional
        Overrides of :class:`MergingParameters` fields.
    compiled : {"auto", True, False}
        Engine of the QP.
    """

    def __init__(self, name: str, fmu: str, controller: str = "ocbf", rate: float = 0.25, n_vehicles: int = 60,
                 speed_range=(15.0, 20.0), entry_gap: float = 10.0, noise: bool = True, seed: int = 0,
                 parameters: dict | None = None, compiled: bool | str = "auto", *,
                 step_size: float | None = None) -> None:
        if controller not in CONTROLLERS:
            raise ConfigurationError(f"block {name!r}: controller must be one of {CONTROLLERS}, got {controller!r}")
        if not (rate > 0 and math.isfinite(rate)):
            raise ConfigurationError(f"block {name!r}: rate must be positive, got {rate}")
        if int(n_vehicles) < 1:
            raise ConfigurationError(f"block {name!r}: n_vehicles must be >= 1, got {n_vehicles}")
        lo, hi = (float(v) for v in speed_range)
        if not 0 < lo <= hi:
            raise ConfigurationError(f"block {name!r}: speed_range must be 0 < lo <= hi, got {speed_range!r}")
        try:
            self.par = MergingParameters(**(parameters or {}))
        except TypeError as exc:
            raise ConfigurationError(f"block {name!r}: bad parameters: {exc}") from None
        outs = [Port("n_arrived"), Port("n_in_zone"), Port("n_done"), Port("travel_time", "s"), Port("energy"),
                Port("cost"), Port("cost_optimum"), Port("cost_ratio"), Port("rear_margin", "m"),
                Port("min_rear_margin", "m"), Port("min_merge_margin", "m"), Port("v_max", "m/s"),
                Port("v_min", "m/s"), Port("u_max_abs", "m/s2"), Port("status"), Port("policy"),
                Port("infeasible"), Port("solve_time", "s")]
        super().__init__(name, [], outs, feedthrough=False, step_size=step_size)
        self.fmu_path, self.controller, self.rate = str(fmu), controller, float(rate)
        self.n_vehicles, self.speed_range, self.entry_gap = int(n_vehicles), (lo, hi), float(entry_gap)
        self.noise, self.seed = bool(noise), int(seed)
        self.filter = None if controller == "oc" else merging_filter(self.par, compiled=compiled, name=name)
        self._ix_status = self.filter.idx["status"] if self.filter else 0
        self._ix_policy = self.filter.idx["policy"] if self.filter else 0
        self._ctx: RunContext | None = None
        self._reset()

    # -- schedule -------------------------------------------------------------------------------------------------
    def arrivals(self) -> list[tuple[float, int, float]]:
        """The drawn arrivals ``(time, lane, speed)`` in time order (before any entry delay)."""
        rng = np.random.default_rng(self.seed)
        out = []
        t = [0.0, 0.0]
        while len(out) < self.n_vehicles:
            lane = 0 if t[0] <= t[1] else 1
            t[lane] += rng.exponential(1.0 / self.rate)
            out.append((t[lane], lane))
        out.sort()
        speeds = rng.uniform(*self.speed_range, size=len(out))
        return [(tt, lane, float(v)) for (tt, lane), v in zip(out, speeds)]

    def _reset(self) -> None:
        self.vehicles: list[_Vehicle] = []
        self._pending = [[], []]
        self._stats = {"min_rear": math.inf, "min_merge": math.inf, "infeasible": 0}
        self._out = [0.0] * len(self.outputs)
        self._rng = np.random.default_rng(self.seed + 1)

    def setup(self, ctx: RunContext) -> None:
        self._ctx = ctx

    def initialize(self, t0: float) -> None:
        for veh in self.vehicles:
            veh.fmu.terminate()
        self._reset()
        for tt, lane, v in self.arrivals():
            self._pending[lane].append((t0 + tt, v))
        if self.filter is not None:
            self.filter.reset_counts()
        self._out = self._summary([], 0, 0.0)

    # -- the coordinator --------------------------------------------------------------------------------------------
    def _last_in_lane(self, lane: int) -> _Vehicle | None:
        for veh in reversed(self.vehicles):
            if veh.lane == lane:
                return veh
        return None

    def _may_enter(self, lane: int, v0: float) -> bool:
        par = self.par
        ahead = self._last_in_lane(lane)
        if ahead is not None and ahead.x < par.phi * v0 + par.delta0 + 2.0 * par.W1 / par.k1:
            return False
        last = self.vehicles[-1] if self.vehicles else None
        return not (last is not None and last.lane != lane and last.x < self.entry_gap)

    def _enter(self, t: float, lane: int, v0: float) -> None:
        from testbed.blocks.fmu_block import FMUBlock

        k = len(self.vehicles)
        ctx = self._ctx
        blk = FMUBlock(f"{self.name}_cav{k}", self.fmu_path, start_values={"state.x": 0.0, "state.v": v0})
        wd = ctx.workdir / f"cav{k}"  # one folder per instance: each unpacks and loads its own copy of the FMU
        wd.mkdir(parents=True, exist_ok=True)
        blk.setup(RunContext(t, ctx.stop_time, ctx.step_size, wd))
        blk.initialize(t)
        veh = _Vehicle(k, lane, t, v0, unconstrained_optimum(t, v0, self.par.L, self.par.beta), blk,
                       blk.input_setter((0, 1, 2)), blk.output_getter((0, 1)), 0.0, v0)
        self.vehicles.append(veh)

    def _control(self, t: float, veh: _Vehicle, ahead: _Vehicle | None, pred: _Vehicle | None):
        par = self.par
        if self.controller == "cbf_qp":
            u_ref, vs, us = 0.0, par.v_max, 0.0
        else:
            xs, vs, us = veh.ref.at(t)
            u_ref = us * xs / veh.x if veh.x >= 1.0 else us
        if self.controller == "oc":
            return min(max(u_ref, par.u_min), par.u_max), 0, 0
        onp = 1.0 if ahead is not None else 0.0
        onm = 1.0 if pred is not None else 0.0
        out = self.filter.step([veh.x, veh.v, ahead.x if ahead else 0.0, ahead.v if ahead else 0.0, onp,
                                pred.x if pred else 0.0, pred.v if pred else 0.0, onm, vs, us, u_ref])
        return out[0], int(out[self._ix_status]), int(out[self._ix_policy])

    # -- block interface ------------------------------------------------------------------------------------------
    def outputs_at(self, t, u):
        return self._out

    def update(self, t, h, u):
        import time as _time

        par = self.par
        for lane in (0, 1):
            q = self._pending[lane]
            while q and q[0][0] <= t + 1e-9 and self._may_enter(lane, q[0][1]):
                self._enter(t, lane, q.pop(0)[1])
        status = policy = 0
        solve = 0.0
        rear_now = math.inf
        vmax, vmin, umax = -math.inf, math.inf, 0.0
        in_zone = 0
        last_in_lane: list[_Vehicle | None] = [None, None]
        prev: _Vehicle | None = None
        for veh in self.vehicles:
            ahead = last_in_lane[veh.lane]
            if veh.t_m is None:
                pred = prev if (prev is not None and prev.lane != veh.lane) else None
                t0 = _time.perf_counter()
                uu, st, pol = self._control(t, veh, ahead, pred)
                solve += _time.perf_counter() - t0
                status, policy = max(status, st), max(policy, pol)
                if st == 2:
                    self._stats["infeasible"] += 1
                if self.noise:
                    w1 = self._rng.uniform(-par.W1, par.W1)
                    w2 = self._rng.uniform(-par.W2, par.W2)
                else:
                    w1 = w2 = 0.0
                in_zone += 1
                if ahead is not None:
                    rear_now = min(rear_now, ahead.x - veh.x - par.phi * veh.v - par.delta0)
                vmax, vmin, umax = max(vmax, veh.v), min(vmin, veh.v), max(umax, abs(uu))
                veh.energy += 0.5 * uu * uu * h
            else:
                uu = w1 = w2 = 0.0
            veh.set_u([uu, w1, w2])
            last_in_lane[veh.lane] = veh
            prev = veh
        for veh in self.vehicles:
            veh.fmu.do_step(t, h)
        prev = None
        for veh in self.vehicles:
            x_old = veh.x
            veh.x, veh.v = veh.get_y(t + h)
            if veh.t_m is None and veh.x >= par.L:
                frac = (par.L - x_old) / (veh.x - x_old) if veh.x > x_old else 1.0
                veh.t_m = t + frac * h
                veh.J = par.beta * (veh.t_m - veh.t0) + veh.energy
                if prev is not None and prev.lane != veh.lane:
                    self._stats["min_merge"] = min(self._stats["min_merge"],
                                                   prev.x - veh.x - par.phi * veh.v - par.delta0)
            prev = veh
        if rear_now < self._stats["min_rear"]:
            self._stats["min_rear"] = rear_now
        self._out = self._summary([status, policy], in_zone, solve, rear_now=rear_now, vmax=vmax, vmin=vmin,
                                  umax=umax)

    def _summary(self, sp, in_zone, solve, *, rear_now=math.inf, vmax=math.nan, vmin=math.nan, umax=0.0):
        done = [v for v in self.vehicles if v.t_m is not None]
        if done:
            tt = float(np.mean([v.t_m - v.t0 for v in done]))
            en = float(np.mean([v.energy for v in done]))
            cost = float(np.mean([v.J for v in done]))
            opt = float(np.mean([v.ref.cost for v in done]))
        else:
            tt = en = cost = opt = 0.0
        big = _BIG
        st = self._stats
        return [float(len(self.vehicles)), float(in_zone), float(len(done)), tt, en, cost, opt,
                cost / opt if opt > 0 else 1.0, rear_now if math.isfinite(rear_now) else big,
                st["min_rear"] if math.isfinite(st["min_rear"]) else big,
                st["min_merge"] if math.isfinite(st["min_merge"]) else big,
                vmax if math.isfinite(vmax) else 0.0, vmin if math.isfinite(vmin) else 0.0, umax,
                float(sp[0]) if sp else 0.0, float(sp[1]) if sp else 0.0, float(st["infeasible"]), solve]

    def terminate(self) -> None:
        for veh in self.vehicles:
            try:
                veh.fmu.terminate()
            except Exception:  # noqa: BLE001 - a vehicle that fails to terminate must not hide the others
                pass

    def c_form_refusal(self) -> str:
        """Why ``testbed export-filter`` cannot export this block."""
        return ("the merging block holds the vehicles (FMU instances), the coordinator and one QP per vehicle; its "
                "per-vehicle QP is testbed.examples.merging.merging_filter, a QP filter that exports on its own")

    def describe(self) -> str:
        return f"MergingTraffic {self.name!r} ({self.controller}, {self.n_vehicles} arrivals at {self.rate}/s/lane)"
