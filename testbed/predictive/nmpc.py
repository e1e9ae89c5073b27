"""Nonlinear MPC safety filter with the predictive CBF's horizon (the comparison of the Breeden-Panagou seed).

The seed ("Cars Left Turn Intersection") compares the ECBF and PCBF
quadratic programs with an NMPC controller of the same horizon (MATLAB
``nlmpc`` + ``fmincon``, SQP limited to 8 iterations).  The seed does not give
its cost; this module's reading is the safety-filter form of NMPC that
corresponds to the PCBF: stay as close as possible to the nominal controller
along the whole predicted path, subject to safety at every node,

    min_{u_0 .. u_{N-1}}  sum_k |u_k - u_nom(x_k)|^2
    s.t.  x_{k+1} = Phi(x_k, u_k)   (RK4 of x' = f(x) + g(x) u with u held, step dt),
          h(x_k) >= 0,  k = 1 .. N,   u_min <= u_k <= u_max,   x_0 = x(t),

with ``N = T / dt``, solved by IPOPT (casadi ``nlpsol``, multiple shooting:
decision variables ``u_k`` and ``x_1 .. x_N``), warm-started from the previous
solution shifted by one step, and the first input applied.  Safety is only
imposed at the ``N`` nodes: a violation between nodes is not seen, which is
the sampling the seed's satellite case counts (``samples_needed``).

Status per step (:class:`~testbed.metrics.status.FilterStatus`): inactive when
the applied input equals the nominal one (within 1e-6 of its scale), active
otherwise; a solve IPOPT does not report as converged is a solver failure, and
the filter then applies the previous plan's next input (the standard MPC
fallback, counted as such).  The per-step cost is one ``nlpsol`` call (the
problem and its derivatives are built once).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.metrics.status import FilterStatus

__all__ = ["NMPCFilter", "samples_needed"]


def samples_needed(horizon: float, sample_time: float) -> int:
    """Nodes an NMPC needs to cover ``horizon`` [s] at ``sample_time`` [s]: ``ceil(T / dt)``."""
    if not (horizon > 0 and sample_time > 0):
        raise ConfigurationError(f"samples_needed: horizon and sample time must be positive, got {horizon}, "
                                 f"{sample_time}")
    return int(math.ceil(horizon / sample_time - 1e-9))


class NMPCFilter:
    """NMPC safety filter (module docstring).

    Parameters
    ----------
    x : casadi.SX, shape (n, 1)
        State symbols.
    f, g : casadi.SX
        Drift (n, 1) and input matrix (n, m).
    h : casadi.SX
        Safety function, ``h >= 0`` safe.
    u_nom : casadi.SX, shape (m, 1)
        Nominal controller as a function of the state (the cost's reference along the path).
    horizon : float
        ``T`` [s].
    dt : float
        Node spacing [s] (``N = T / dt`` intervals).
    state_names, input_names : sequence of str
    u_min, u_max : array_like, shape (m,), optional
        Input bounds (default none).
    max_iter : int
        IPOPT iteration limit per solve.
    tol : float
        IPOPT tolerance.
    name : str
    """

    def __init__(self, x: ca.SX, f: ca.SX, g: ca.SX, h: ca.SX, u_nom: ca.SX, *, horizon: float, dt: float,
                 state_names: Sequence[str], input_names: Sequence[str], u_min=None, u_max=None,
                 max_iter: int = 100, tol: float = 1e-6, name: str = "nmpc") -> None:
        n = x.numel()
        g = ca.densify(ca.SX(g))
        m = g.size2()
        if not (horizon > 0 and dt > 0 and horizon >= 2 * dt):
            raise ConfigurationError(f"NMPC {name!r}: need horizon >= 2 dt > 0, got T = {horizon}, dt = {dt}")
        N = int(round(horizon / dt))
        if abs(N * dt - horizon) > 1e-9 * horizon:
            raise ConfigurationError(f"NMPC {name!r}: dt = {dt} must divide the horizon {horizon}")
        self.name, self.n, self.m, self.N, self.dt, self.horizon = name, n, m, N, float(dt), float(horizon)
        self.state_names, self.input_names = list(state_names), list(input_names)
        lo = np.full(m, -np.inf) if u_min is None else np.broadcast_to(np.asarray(u_min, float), (m,)).copy()
        hi = np.full(m, np.inf) if u_max is None else np.broadcast_to(np.asarray(u_max, float), (m,)).copy()
        self.u_min, self.u_max = lo, hi
        u = ca.SX.sym("u", m)
        rhs = ca.Function("rhs", [x, u], [ca.densify(f) + ca.mtimes(g, u)])
        k1 = rhs(x, u)
        k2 = rhs(x + 0.5 * dt * k1, u)
        k3 = rhs(x + 0.5 * dt * k2, u)
        k4 = rhs(x + dt * k3, u)
        Phi = ca.Function("Phi", [x, u], [x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])
        hfun = ca.Function("h", [x], [h])
        unom = ca.Function("unom", [x], [ca.densify(ca.vertcat(u_nom))])
        self._h, self._unom = hfun, unom
        U = ca.SX.sym("U", m, N)
        X = ca.SX.sym("X", n, N)
        x0 = ca.SX.sym("x0", n)
        cost, cons = 0, []
        prev = x0
        for k in range(N):
            d = U[:, k] - unom(prev)
            cost += ca.dot(d, d)
            cons.append(X[:, k] - Phi(prev, U[:, k]))
            prev = X[:, k]
        hs = [hfun(X[:, k]) for k in range(N)]
        w = ca.vertcat(ca.vec(U), ca.vec(X))
        gcon = ca.vertcat(*cons, *hs)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": int(max_iter),
                "ipopt.tol": float(tol), "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3}
        self._solver = ca.nlpsol(f"{name}_nlp", "ipopt", {"x": w, "p": x0, "f": cost, "g": gcon}, opts)
        self._lbg = np.concatenate([np.zeros(n * N), np.zeros(N)])
        self._ubg = np.concatenate([np.zeros(n * N), np.full(N, np.inf)])
        self._lbw = np.concatenate([np.tile(lo, N), np.full(n * N, -np.inf)])
        self._ubw = np.concatenate([np.tile(hi, N), np.full(n * N, np.inf)])
        self._Phi = Phi
        self._w = None
        self._lam_g = None
        self._lam_x = None
        self.output_names = list(self.input_names) + [f"{u}_nom" for u in self.input_names]
        self.output_names += ["status", "h", "solve_time", "iterations", "cost", "h_min_plan"]
        self.n_in, self.n_out = n + m, len(self.output_names)
        self.idx = {k: self.output_names.index(k) for k in ("status", "h", "solve_time")}
        self.iterations: list[int] = []

    def reset(self) -> None:
        """Forget the warm start."""
        self._w = self._lam_g = self._lam_x = None
        self.iterations = []

    def _initial_guess(self, x0: np.ndarray) -> np.ndarray:
        n, m, N = self.n, self.m, self.N
        if self._w is not None:
            U = self._w[: m * N].reshape(N, m)
            X = self._w[m * N:].reshape(N, n)
            U = np.vstack([U[1:], U[-1:]])
            X = np.vstack([X[1:], np.asarray(self._Phi(X[-1], U[-1]), float).reshape(1, n)])
            return np.concatenate([U.ravel(), X.ravel()])
        U, X = np.zeros((N, m)), np.zeros((N, n))
        x = x0.copy()
        for k in range(N):  # the nominal closed loop, clipped to the bounds
            U[k] = np.clip(np.asarray(self._unom(x), float).ravel(), self.u_min, self.u_max)
            x = np.asarray(self._Phi(x, U[k]), float).ravel()
            X[k] = x
        return np.concatenate([U.ravel(), X.ravel()])

    def solve(self, x, u_nom) -> tuple[np.ndarray, int, dict]:
        """Solve at state ``x`` (n,) with the nominal command ``u_nom`` (m,).

        Returns ``(u, status, info)``, ``info`` with ``iterations``, ``cost``,
        ``h_min_plan`` (the least ``h`` over the plan's nodes), ``success``.
        """
        x = np.asarray(x, float).reshape(self.n)
        un = np.asarray(u_nom, float).reshape(self.m)
        w0 = self._initial_guess(x)
        args = {"x0": w0, "p": x, "lbg": self._lbg, "ubg": self._ubg, "lbx": self._lbw, "ubx": self._ubw}
        if self._lam_g is not None:
            args["lam_g0"], args["lam_x0"] = self._lam_g, self._lam_x
        sol = self._solver(**args)
        st = self._solver.stats()
        ok = bool(st.get("success", False))
        its = int(st.get("iter_count", -1))
        self.iterations.append(its)
        m, N = self.m, self.N
        w = np.asarray(sol["x"], float).ravel()
        gv = np.asarray(sol["g"], float).ravel()
        info = {"iterations": its, "cost": float(sol["f"]), "h_min_plan": float(gv[self.n * N:].min()),
                "success": ok}
        if ok:
            self._w = w
            self._lam_g = np.asarray(sol["lam_g"], float).ravel()
            self._lam_x = np.asarray(sol["lam_x"], float).ravel()
            u = w[:m]
            scale = 1e-6 * (1.0 + float(np.max(np.abs(un))))
            status = FilterStatus.ACTIVE if float(np.max(np.abs(u - un))) > scale else FilterStatus.INACTIVE
            return np.clip(u, self.u_min, self.u_max), int(status), info
        if self._w is not None:  # the previous plan's next input
            u = self._w[m: 2 * m].copy()
            self._w = self._initial_guess(x)
            return np.clip(u, self.u_min, self.u_max), int(FilterStatus.SOLVER_FAILURE), info
        return np.clip(un, self.u_min, self.u_max), int(FilterStatus.SOLVER_FAILURE), info

    def step(self, inputs: Sequence[float]) -> list[float]:
        """One step: inputs ``x..., <u>_nom...``, outputs :attr:`output_names`."""
        t0 = time.perf_counter()
        x = np.asarray(inputs[: self.n], float)
        un = np.asarray(inputs[self.n: self.n + self.m], float)
        u, status, info = self.solve(x, un)
        dt = time.perf_counter() - t0
        return (list(u) + list(un) + [float(status), float(self._h(x)), dt, float(info["iterations"]),
                                      info["cost"], info["h_min_plan"]])

    def describe(self) -> str:
        return (f"NMPC safety filter {self.name!r}: {self.n} states, {self.m} inputs, horizon {self.N} x "
                f"{self.dt:g} s, IPOPT")
