"""Event-driven CBF for dynamics with an unknown bounded term (Xiao, Cassandras & Belta survey, Sec. 3.4).

Source: the survey (seed ``safety-critical-optimal-control-survey-xiao-cassandras-belta``), Section 3.4
"Safety guarantees for systems with unknown dynamics: an event-driven approach" (steps 1-4, events 1-3,
Fig. 2), after its reference [44].  The survey gives the structure, not the equations; this module is our
reading of it, for a constraint ``b(x) >= 0`` of relative degree 1.

Real system and design model.  The real dynamics are ``x' = f(x) + g(x) u + d(t)`` with ``d`` unknown; the
design model (the survey's "adaptive affine dynamics", eq. 18) is ``f + g u`` and the unknown term is the
model residual.  The filter estimates it at every sample from the measured state,

    d_hat_k = (x_k - x_{k-1}) / dt - f(x_{k-1}) - g(x_{k-1}) u_{k-1},

only for the states the unknown term may act on (``disturbed``); in the survey's terms ``d`` is the derivative
of the error state between the real system and eq. 18 (events 1-2 bound the error state and its
derivative).

Events and the QP.  At an event ``t_k`` (the first sample, and every time the survey's events fire) the
filter fixes the bound sets

    X_k = {x : |x_i - x_i(t_k)| <= s_i},          D_k = {d : |d_j - d_hat_j(t_k)| <= eps_j},

encloses, by interval arithmetic (:mod:`testbed.filters.intervals`), the CBF row over them,

    c(x, d) = L_f b(x) + dB/dx(x) d + alpha b(x)  in [c_lo, c_hi],   L_g b(x) in [a_lo, a_hi]  (per input),

and solves

    minimize (u - u_nom)' H (u - u_nom)   s.t.  a . u + c_lo >= 0  for every vertex a of [a_lo, a_hi],
                                                u_min <= u <= u_max

(``min_a a.u`` over a box is attained at a vertex, so these rows say the row holds for every ``x`` in
``X_k``, every ``d`` in ``D_k`` and every admissible ``L_g b``).  The command is held until the next event.
Between events the state stays in ``X_k`` and the unknown term in ``D_k`` (otherwise an event fires), so
``b' >= -alpha b`` holds at every instant, not only at the samples: ``b >= 0`` is forward invariant
(Nagumo), which is the survey's claim that safety holds between events.

Events, checked at every sample with a one-step look-ahead (the survey's "about to exit"):

* event 3 (state): ``|x_i - x_i(t_k)| + |x_i'| dt >= s_i`` for some bounded state;
* event 2 (unknown term): ``|d_hat_j - d_hat_j(t_k)| + |d_hat_j - d_hat_j(prev)| >= eps_j``;
* (event 1, the error state itself, is implied here: the error of eq. 18 restarted at ``x(t_k)`` stays within
  ``X_k`` while the state does).

``trigger = "periodic"`` gives the time-driven comparison: the same design model and estimate ``d_hat``, the
QP solved every ``period`` seconds with point sets (``s = eps = 0``: the plain sampled-data CBF-QP with the
current estimate), held in between.

Assumptions: the state is measured; ``b`` has relative degree 1 (``L_g b`` not identically zero); the unknown
term changes continuously (a jump larger than ``eps`` within one sample is seen one sample late); the inputs
of the design model's parameters (measured quantities) are taken as constant between events.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

import casadi as ca
import numpy as np

from testbed.barriers import DesignModel
from testbed.barriers.lie import lie_f, lie_g, relative_degree
from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.filters.filter import SafetyFilter, Slack
from testbed.filters.intervals import IntervalFunction

__all__ = ["EventDrivenCBF", "EventDrivenCBFBlock"]


class EventDrivenCBF:
    """The event-driven (or periodic) robust CBF-QP of the module docstring.

    Parameters
    ----------
    model : DesignModel
        Control-affine design model (the adaptive affine dynamics).
    h : casadi.SX or callable
        Safety function ``b(x, p) >= 0`` of relative degree 1.
    alpha : float
        Linear class-K gain [1/s].
    state_bounds : mapping of str to float
        Half-widths ``s_i`` of the state bound set, by state name (states not named get ``s = 0`` and never
        trigger; give every state the row depends on).
    disturbance_bounds : mapping of str to float
        Half-widths ``eps_j`` of the unknown-term bound set, by the name of the state whose derivative it acts
        on (the ``disturbed`` states).
    weight : float or sequence
        ``H`` of the QP (diagonal).
    u_min, u_max : array_like, optional
        Input bounds (default: the model's).
    trigger : {"event", "periodic"}
    period : float
        Solve period [s] of ``trigger = "periodic"``.
    robust : bool
        Enclose the row over the bound sets (default for events); ``False`` evaluates it at the sample only.
    compiled : {"auto", True, False}
        Engine of the inner QP (:class:`~testbed.filters.SafetyFilter`).
    name : str
    """

    def __init__(self, model: DesignModel, h, alpha: float, *, state_bounds: Mapping[str, float],
                 disturbance_bounds: Mapping[str, float], weight=1.0, u_min=None, u_max=None,
                 trigger: str = "event", period: float = 0.1, robust: bool | None = None,
                 compiled: bool | str = "auto", name: str = "edcbf") -> None:
        what = f"event-driven CBF {name!r}"
        if trigger not in ("event", "periodic"):
            raise ConfigurationError(f"{what}: trigger must be 'event' or 'periodic', got {trigger!r}")
        if not (alpha > 0 and math.isfinite(alpha)):
            raise ConfigurationError(f"{what}: alpha must be positive, got {alpha}")
        if trigger == "periodic" and not (period > 0 and math.isfinite(period)):
            raise ConfigurationError(f"{what}: period must be positive, got {period}")
        for kind, bounds in (("state", state_bounds), ("disturbance", disturbance_bounds)):
            unknown = sorted(set(bounds) - set(model.state_names))
            if unknown:
                raise ConfigurationError(f"{what}: {kind} bounds name {unknown}, which are not states "
                                         f"{list(model.state_names)}")
            bad = {k: v for k, v in bounds.items() if not (v >= 0 and math.isfinite(v))}
            if bad:
                raise ConfigurationError(f"{what}: {kind} bounds must be finite and >= 0, got {bad}")
        self.model, self.name, self.trigger, self.period = model, name, trigger, float(period)
        self.robust = (trigger == "event") if robust is None else bool(robust)
        self.alpha = float(alpha)
        n, m, k = model.n, model.m, len(model.port_params)
        b = model.expr(h, what)
        r = relative_degree(model, b)
        if r != 1:
            raise ConfigurationError(f"{what}: b must have relative degree 1, it has {r}")
        self.disturbed = [model.state_names.index(s) for s in disturbance_bounds]
        nd = len(self.disturbed)
        d = ca.SX.sym("d", nd)
        grad = ca.jacobian(b, model.x)
        c = lie_f(model, b) + self.alpha * b + (ca.mtimes(grad[:, self.disturbed], d) if nd else 0)
        a = lie_g(model, b)
        pp = ca.vertcat(*[model.p[i] for i in model.port_params]) if k else ca.SX(0, 1)
        other = [model.p[i] for i in model.tunable_params]
        if other:
            raise ConfigurationError(f"{what}: the design model has tunable parameters; give a model with "
                                     "measured parameters only")
        self._row_fn = ca.Function("ed_row", [model.x, pp, d], [ca.densify(c), ca.densify(a.T)])
        self._row_iv = IntervalFunction(self._row_fn)
        uu = ca.SX.sym("u", m)
        rate = model.f + ca.mtimes(model.g, uu)
        # one call per sample: design-model rate, barrier, and the row margin b' + alpha b with the estimate
        self._eval = ca.Function("ed_eval", [model.x, pp, d, uu],
                                 [ca.densify(rate), b, ca.densify(c + ca.mtimes(a, uu))])
        self.s = np.array([float(state_bounds.get(nm, 0.0)) for nm in model.state_names])
        self.eps = np.array([float(disturbance_bounds[model.state_names[i]]) for i in self.disturbed])
        if not self.robust:
            self.s[:] = 0.0
            self.eps[:] = 0.0

        # inner QP: the vertex rows a_v . u >= -c_lo, with (a_lo, a_hi, c_lo) measured parameters
        names = [f"a_lo{j}" for j in range(m)] + [f"a_hi{j}" for j in range(m)] + ["c_lo"]
        inner = model.with_parameters(names, [0.0] * (2 * m) + [0.0], tunable=False)
        from testbed.predictive.pacbf import AffineRow

        rows = []
        for v in range(2 ** m):
            def a_fn(mm, v=v):
                return ca.horzcat(*[mm[f"a_hi{j}"] if (v >> j) & 1 else mm[f"a_lo{j}"] for j in range(m)])

            rows.append(AffineRow(a_fn, lambda mm: -mm["c_lo"], name=f"vertex{v}"))
        wt = np.broadcast_to(np.asarray(weight, float), (m,)).copy()
        self.qp = SafetyFilter(inner, rows, weight=wt, u_min=u_min, u_max=u_max, policy=Slack(),
                               compiled=compiled, backend="auto", name=f"{name}_qp")
        self.n_state, self.n_par, self.n_in = n, k, m
        self._qp_nx = n
        self._ix_status = self.qp.idx["status"]
        self._ix_policy = self.qp.idx["policy"]

    # -- pieces --------------------------------------------------------------------------------------
    def row_bounds(self, x: np.ndarray, p: np.ndarray, d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(a_lo, a_hi, c_lo)`` of the row over ``X = x +- s``, ``D = d_hat +- eps``."""
        (c_lo, _), (a_lo, a_hi) = self._row_iv((x - self.s, x + self.s), (p, p),
                                               (d_hat - self.eps, d_hat + self.eps))
        return a_lo, a_hi, float(c_lo[0])

    def evaluate(self, x, p, d_hat, u) -> tuple[np.ndarray, float, float]:
        """``(f(x) + g(x) u + d_hat on the disturbed states, b(x), b' + alpha b)`` at one state."""
        rate, b, margin = self._eval(x, p, d_hat, u)
        rate = np.asarray(rate, float).ravel()
        rate[self.disturbed] += d_hat
        return rate, float(b), float(margin)

    def solve(self, x, p, d_hat, u_nom) -> tuple[np.ndarray, int, int]:
        """One event: ``(u, status, policy)`` of the QP on the bound sets around ``(x, d_hat)``."""
        a_lo, a_hi, c_lo = self.row_bounds(x, p, d_hat)
        out = self.qp.step(list(x) + list(p) + list(a_lo) + list(a_hi) + [c_lo] + list(u_nom))
        return np.array(out[:self.n_in], float), int(out[self._ix_status]), int(out[self._ix_policy])


class EventDrivenCBFBlock(PythonBlock):
    """:class:`EventDrivenCBF` as a block: it holds the command between events.

    Ports: inputs the design-model states, its measured parameters and ``<u>_nom``; outputs the command,
    ``<u>_nom`` (echo), ``status`` (of the last solve: 0 inactive, 1 active, 2 infeasible; held between events),
    ``policy``, ``event`` (1 at a sample that solved the QP), ``n_events``, ``events_per_s`` (the mean solve rate
so far, ``n_events`` over the time elapsed including the current sample's step), ``solve_time`` [s] (0 between
events),
    ``b.h`` (the barrier at the sample), ``b.margin`` (``b' + alpha b`` with the estimate ``d_hat`` and the held
    command: ``>= 0`` while the guarantee holds), ``d_hat_<state>`` (the estimated unknown term).

    Parameters
    ----------
    name : str
    filt : EventDrivenCBF
    step_size : float, optional
    """

    def __init__(self, name: str, filt: EventDrivenCBF, *, step_size: float | None = None) -> None:
        model = filt.model
        pnames = [model.param_names[i] for i in model.port_params]
        punits = [model.param_units[i] for i in model.port_params]
        pvals = [float(model.param_values[i]) for i in model.port_params]
        ins = [Port(s, u) for s, u in zip(model.state_names, model.state_units)]
        ins += [Port(p, u, v) for p, u, v in zip(pnames, punits, pvals)]
        ins += [Port(f"{u}_nom", un) for u, un in zip(model.input_names, model.input_units)]
        outs = [Port(u, un) for u, un in zip(model.input_names, model.input_units)]
        outs += [Port(f"{u}_nom", un) for u, un in zip(model.input_names, model.input_units)]
        outs += [Port("status"), Port("policy"), Port("event"), Port("n_events"), Port("events_per_s", "1/s"),
                 Port("solve_time", "s"), Port("b.h"), Port("b.margin")]
        outs += [Port(f"d_hat_{model.state_names[i]}", f"{model.state_units[i]}/s") for i in filt.disturbed]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.filt = filt
        self._n, self._k, self._m = model.n, len(pnames), model.m
        self._h_step = 0.0
        self.reset()

    def reset(self) -> None:
        nd = len(self.filt.disturbed)
        self._x_prev = self._rate_prev = None
        self._u = np.zeros(self._m)
        self._d = np.zeros(nd)
        self._d_prev = np.zeros(nd)
        self._x_k = None
        self._d_k = np.zeros(nd)
        self._t_k = -math.inf
        self._status = self._policy = 0
        self.n_events = 0
        self._t_out = None
        self._t0: float | None = None
        self._out: list[float] = []

    def setup(self, ctx) -> None:
        self._h_step = float(ctx.step_size)

    def initialize(self, t0: float) -> None:
        self.reset()
        self.filt.qp.reset_counts()

    def _needs_event(self, t: float, x: np.ndarray, rate: np.ndarray) -> bool:
        f = self.filt
        if self._x_k is None:
            return True
        if f.trigger == "periodic":
            return t >= self._t_k + f.period - 1e-9 * max(1.0, f.period)
        bounded = f.s > 0
        if np.any(np.abs(x - self._x_k)[bounded] + np.abs(rate)[bounded] * self._h_step >= f.s[bounded]):
            return True  # event 3: the state is about to leave its bound set
        if f.eps.size and np.any(np.abs(self._d - self._d_k) + np.abs(self._d - self._d_prev) >= f.eps):
            return True  # event 2: the unknown term is about to leave its bound set
        return False

    def outputs_at(self, t, u):
        if self._t_out == t:
            return self._out
        if self._t0 is None:
            self._t0 = t
        f = self.filt
        n, k, m = self._n, self._k, self._m
        x = np.asarray(u[:n], float)
        p = np.asarray(u[n:n + k], float)
        u_nom = np.asarray(u[n + k:n + k + m], float)
        if self._x_prev is not None and self._h_step > 0:
            self._d_prev = self._d
            self._d = ((x - self._x_prev) / self._h_step - self._rate_prev)[f.disturbed]
        rate, b, margin = f.evaluate(x, p, self._d, self._u)
        event = self._needs_event(t, x, rate)
        solve_time = 0.0
        if event:
            t0 = time.perf_counter()
            self._u, self._status, self._policy = f.solve(x, p, self._d, u_nom)
            solve_time = time.perf_counter() - t0
            self._x_k, self._d_k, self._t_k = x.copy(), self._d.copy(), t
            self.n_events += 1
            rate, b, margin = f.evaluate(x, p, self._d, self._u)
        # the rate the design model predicts over the coming step, without the estimate (for the next residual)
        self._next = (x, rate - self._embed(self._d))
        self._out = (list(self._u) + list(u_nom) +
                     [float(self._status), float(self._policy), 1.0 if event else 0.0, float(self.n_events),
                      self.n_events / (t - self._t0 + self._h_step) if self._h_step > 0 else math.nan,
                      solve_time, b, margin] + list(self._d))
        self._t_out = t
        return self._out

    def _embed(self, d: np.ndarray) -> np.ndarray:
        full = np.zeros(self._n)
        full[self.filt.disturbed] = d
        return full

    def update(self, t, h, u):
        if self._t_out != t:
            self.outputs_at(t, u)
        self._x_prev, self._rate_prev = self._next
        self._t_out = None

    def c_form_refusal(self) -> str:
        """Why ``testbed export-filter`` cannot export this block (:mod:`testbed.export.source`)."""
        return ("the event-driven CBF encloses its row over the bound sets by interval arithmetic, in Python, at "
                "every event (only its inner QP is generated C)")

    @property
    def counts(self) -> dict[str, int]:
        """Events per outcome of the inner QP."""
        return self.filt.qp.counts

    def describe(self) -> str:
        f = self.filt
        how = f"every {f.period} s" if f.trigger == "periodic" else "at events"
        return f"EventDrivenCBFBlock {self.name!r} (QP solved {how}, robust={f.robust})"
