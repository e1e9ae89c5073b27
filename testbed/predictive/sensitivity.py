"""Fixed-step RK4 rollouts of a closed loop with forward sensitivities, and their reductions.

Every predictive filter of this package needs the same two things from its
design model: the predicted path of the closed loop ``x' = F(x)`` (the
nominal controller for the predictive CBF of Breeden and Panagou, the escape
controller for the prediction-based CBF of Mesbah et al.) and the derivative
of that path with respect to the current state.

Rollout.  With the classical RK4 map ``x_{k+1} = Psi(x_k)`` of step ``dt``,

    Psi(x) = x + dt/6 (k1 + 2 k2 + 2 k3 + k4),
    k1 = F(x), k2 = F(x + dt/2 k1), k3 = F(x + dt/2 k2), k4 = F(x + dt k3),

the sensitivity of the discrete path is propagated forward,

    S_{k+1} = (dPsi/dx)(x_k) S_k,      S_0 = seed(x_0)   (shape (n, q)),

by casadi's forward mode (``jtimes``) on the RK4 map, so ``S_k`` is the
*exact* derivative of the discrete path ``x_k`` along the ``q`` seed
directions (``S_k = dx_k/dx_0`` for an identity seed).  It is the discrete
counterpart of the variational equation ``Phi' = (dF/dx) Phi``,
``Phi(0) = I`` (Mesbah et al. seed, eq. 6) and converges to it as
``dt -> 0`` (RK4 applied to the augmented system is exactly what the
derivative of the RK4 map computes).  Seeding with fewer directions than
``n`` (for example the input matrix ``G(x)``) gives the products ``Phi G``
that a control-affine filter row needs at a fraction of the cost (Mesbah et
al. remark after eq. 13: "does not require the gradient in its entirety").

At every node the rollout records scalar values ``v(x_k)`` (the safety
function ``h``, an event function) and the products ``grad g(x_k) S_k`` of
chosen scalar functions ``g``.

Reductions (:func:`escape_minimum`, :func:`first_violation`) turn the
sampled values into the quantities of the two predictive CBFs, with a
parabolic refinement of the discrete minimum: through the samples
``k* - 1, k*, k* + 1`` with offset ``s = (h_{k-1} - h_{k+1}) / (2 d2)``,
``d2 = h_{k-1} - 2 h_k + h_{k+1}``, the refined minimum is the quadratic
interpolant at ``s``, whose derivative with respect to the samples is the
Lagrange weights ``(s (s - 1) / 2, 1 - s^2, s (s + 1) / 2)`` (the
derivative through ``s`` vanishes at the vertex).  The refined minimum and
its time are differentiable in the state, which a predictive CBF needs so
that its value changes continuously along the flow rather than in jumps of
one sample.

Both the rollout and the reductions exist twice: in Python (a casadi
``mapaccum`` function plus numpy, the reference) and as C
(:mod:`testbed.predictive.engine`); tests check that they agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = [
    "EscapeMinimum", "FirstViolation", "Rollout", "RolloutResult", "box_row_qp", "escape_minimum",
    "first_violation", "hermite_weights", "rk4_map",
]


def rk4_map(x: ca.SX, F: ca.SX, dt: float) -> ca.SX:
    """Symbolic RK4 step ``Psi(x)`` of ``x' = F(x)`` with step ``dt`` (SX, shape (n, 1))."""
    fun = ca.Function("rhs", [x], [F])
    k1 = fun(x)
    k2 = fun(x + 0.5 * dt * k1)
    k3 = fun(x + 0.5 * dt * k2)
    k4 = fun(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def hermite_weights(theta: float) -> tuple[float, float, float, float]:
    """Cubic Hermite basis ``(h00, h10, h01, h11)`` at ``theta`` in [0, 1]."""
    t2, t3 = theta * theta, theta * theta * theta
    return 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + theta, -2 * t3 + 3 * t2, t3 - t2


def _select_min(a, b):
    return ca.if_else(a <= b, a, b)


def _select_max(a, b):
    return ca.if_else(a >= b, a, b)


@dataclass
class RolloutResult:
    """A predicted path, sampled at ``t_i = i dt / M`` (``M`` samples per RK4 step).

    Attributes
    ----------
    t : ndarray, shape (N M + 1,)
        Prediction times relative to now [s].
    X : ndarray, shape (N M + 1, n)
        Predicted states (RK4 nodes, and cubic Hermite dense output between them).
    S : ndarray, shape (N M + 1, n, q)
        Sensitivities ``dx_i/dx_0`` along the seed directions.
    values : ndarray, shape (N M + 1, k)
        Recorded values at the samples.
    gS : ndarray, shape (N M + 1, ng, q)
        ``grad g_j(x_i) S_i`` for each recorded gradient function ``g_j``.
    """

    t: np.ndarray
    X: np.ndarray
    S: np.ndarray
    values: np.ndarray
    gS: np.ndarray


class Rollout:
    """RK4 rollout of an autonomous closed loop with forward sensitivities and dense sampling.

    Parameters
    ----------
    x : casadi.SX, shape (n, 1)
        State symbols.
    F : casadi.SX, shape (n, 1)
        Closed-loop right-hand side in ``x`` only (controller substituted,
        constants numeric).
    dt : float
        RK4 step [s].
    n_steps : int
        Horizon in steps (``T = n_steps * dt``).
    seed : casadi.SX, shape (n, q), optional
        Seed directions as a function of the initial state (for example
        ``G(x)``); default the identity (full Jacobian).
    values : casadi.SX, shape (k, 1), optional
        Scalar functions of ``x`` recorded at every sample.
    grads : casadi.SX, shape (ng, 1), optional
        Scalar functions whose gradient times ``S`` is recorded.
    subsamples : int
        Samples per RK4 step ``M``: the values are recorded at
        ``theta = j / M``, ``j = 1 .. M`` of every step on the cubic Hermite
        interpolant of ``(x_k, F(x_k), x_{k+1}, F(x_{k+1}))`` (the RK4 dense
        output, third-order accurate), whose sensitivity is the same
        combination of ``S_k``, ``A_k S_k``, ``S_{k+1}``, ``A_{k+1} S_{k+1}``
        (``A = dF/dx``).  A safety function with features shorter than the
        distance travelled in one step (a building edge) is then resolved
        without shortening the step.
    name : str
        Prefix of the casadi Function names (C identifiers).
    params : casadi.SX, shape (k, 1), optional
        Symbols that ``F``, the seed, the values and the gradients may use besides the states (a terrain
        table): constant along a prediction, inputs of every function (values :attr:`param_values`).
    param_values : array_like, shape (k,), optional
        Their values (default zeros).
    value_bound : callable, optional
        ``value_bound(lo, hi) -> casadi.SX`` (scalar, may use ``params``): a lower bound of the first
        value (``h``) over the box ``lo <= x <= hi`` (SX vectors of shape (n, 1)).  Given one, the rollout
        also provides :attr:`bstep_fn` and :attr:`hsub_fn`, with which the C engine skips the dense
        samples of ``h`` in a step whose box (the convex hull of the step's cubic Bezier control points,
        which holds the whole Hermite interpolant) cannot hold a new minimum.

    Attributes
    ----------
    start_fn : casadi.Function
        ``(x0, p) -> (S0, f0, AS0, values0, gS0)``.
    step_fn : casadi.Function
        ``(x, S, f, AS, p) -> (x_next, S_next, f_next, AS_next, X_sub (n x M), V_sub (k x M), G_sub (ng x qM))``
        with ``f = F(x)`` and ``AS = A(x) S`` carried from step to step (the
        last RK4 stage of one step is the first of the next).

    Notes
    -----
    The sensitivity recursion is the derivative of the RK4 map written out
    stage by stage, ``dk_1 = A(x) S``, ``dk_2 = A(x + dt/2 k_1)(S + dt/2 dk_1)``,
    ``dk_3 = A(x + dt/2 k_2)(S + dt/2 dk_2)``, ``dk_4 = A(x + dt k_3)(S + dt dk_3)``,
    ``S_next = S + dt/6 (dk_1 + 2 dk_2 + 2 dk_3 + dk_4)``, each ``A(.) V``
    a forward-mode directional derivative (``casadi.jtimes``).
    """

    def __init__(self, x: ca.SX, F: ca.SX, dt: float, n_steps: int, *, seed: ca.SX | None = None,
                 values: ca.SX | None = None, grads: ca.SX | None = None, subsamples: int = 1,
                 name: str = "rollout", params: ca.SX | None = None, param_values=None,
                 value_bound=None) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigurationError(f"rollout {name!r}: dt must be positive and finite, got {dt}")
        if int(n_steps) < 2:
            raise ConfigurationError(f"rollout {name!r}: n_steps must be at least 2, got {n_steps}")
        if int(subsamples) < 1:
            raise ConfigurationError(f"rollout {name!r}: subsamples must be at least 1, got {subsamples}")
        n = x.numel()
        F = ca.densify(ca.SX(F))
        if F.shape != (n, 1):
            raise ConfigurationError(f"rollout {name!r}: F must have shape ({n}, 1), got {F.shape}")
        pp = ca.SX(0, 1) if params is None else ca.vertcat(params)
        known = [x[i] for i in range(n)] + [pp[i] for i in range(pp.numel())]
        free = [str(s) for s in ca.symvar(F) if not any(ca.is_equal(s, k) for k in known)]
        if free:
            raise ConfigurationError(f"rollout {name!r}: F depends on symbols {free} that are neither states nor "
                                     "parameters (substitute the controller before building a rollout)")
        self.p = pp
        self.param_values = (np.zeros(pp.numel()) if param_values is None
                             else np.asarray(param_values, float).reshape(pp.numel()))
        self.name, self.n, self.dt, self.n_steps, self.M = name, n, float(dt), int(n_steps), int(subsamples)
        seed = ca.SX.eye(n) if seed is None else ca.densify(ca.SX(seed))
        if seed.size1() != n:
            raise ConfigurationError(f"rollout {name!r}: the seed must have {n} rows, got shape {seed.shape}")
        q = self.q = seed.size2()
        values = ca.SX(0, 1) if values is None else ca.densify(ca.vertcat(values))
        grads = ca.SX(0, 1) if grads is None else ca.densify(ca.vertcat(grads))
        self.n_values, self.n_grads = values.numel(), grads.numel()
        self.x, self.F = x, F
        V = ca.SX.sym("V", n, q)
        Ffun_p = ca.Function("F", [x, pp], [F])
        JF_p = ca.Function("JF", [x, V, pp], [ca.jtimes(F, x, V)])
        gfun_p = ca.Function("g", [x, V, pp], [ca.densify(values),
                                                ca.densify(ca.mtimes(ca.jacobian(grads, x), V)) if self.n_grads
                                                else ca.SX(0, q)])

        def Ffun(a):
            return Ffun_p(a, pp)

        def JF(a, b):
            return JF_p(a, b, pp)

        def gfun(a, b):
            return gfun_p(a, b, pp)
        S = ca.SX.sym("S", n, q)
        f = ca.SX.sym("f", n)
        AS = ca.SX.sym("AS", n, q)
        h = self.dt
        k2 = Ffun(x + 0.5 * h * f)
        d2 = JF(x + 0.5 * h * f, S + 0.5 * h * AS)
        k3 = Ffun(x + 0.5 * h * k2)
        d3 = JF(x + 0.5 * h * k2, S + 0.5 * h * d2)
        k4 = Ffun(x + h * k3)
        d4 = JF(x + h * k3, S + h * d3)
        xn = x + h / 6.0 * (f + 2.0 * k2 + 2.0 * k3 + k4)
        Sn = S + h / 6.0 * (AS + 2.0 * d2 + 2.0 * d3 + d4)
        fn = Ffun(xn)
        ASn = JF(xn, Sn)
        vfun_p = ca.Function("v", [x, pp], [ca.densify(values)])
        xs, vs, gs, vxs = [], [], [], []
        for j in range(1, self.M + 1):
            w00, w10, w01, w11 = hermite_weights(j / self.M)
            if j == self.M:
                xj, Sj = xn, Sn
            else:
                xj = w00 * x + w10 * h * f + w01 * xn + w11 * h * fn
                Sj = w00 * S + w10 * h * AS + w01 * Sn + w11 * h * ASn
            vj, gj = gfun(xj, Sj)
            xs.append(xj)
            vs.append(vj)
            gs.append(gj)
            vxs.append(vfun_p(xj, pp))
        # common subexpressions eliminated (the RK4 stages, the dense-output samples and their gradients share
        # most of their terms): the same values with fewer operations in the generated C
        self.start_fn = ca.Function(f"{name}_start", [x, pp], [seed, F, JF(x, seed), *gfun(x, seed)],
                                    ["x", "p"], ["S0", "f0", "AS0", "values0", "gS0"], {"cse": True})
        self.step_fn = ca.Function(
            f"{name}_step", [x, S, f, AS, pp],
            [ca.densify(e) for e in (xn, Sn, fn, ASn, ca.horzcat(*xs), ca.horzcat(*vs), ca.horzcat(*gs))],
            ["x", "S", "f", "AS", "p"], ["x_next", "S_next", "f_next", "AS_next", "X_sub", "V_sub", "G_sub"],
            {"cse": True})
        # the two halves of that step for the C engine's two passes (csrc/tb_pred.c): the path and its samples
        # without sensitivities, then the sensitivities alone up to the samples that the reduction
        # differentiates; the same expressions, so the same numbers in the same order
        self.xstep_fn = ca.Function(
            f"{name}_xstep", [x, f, pp], [ca.densify(e) for e in (xn, fn, ca.horzcat(*xs), ca.horzcat(*vxs))],
            ["x", "f", "p"], ["x_next", "f_next", "X_sub", "V_sub"], {"cse": True})
        self.sstep_fn = ca.Function(
            f"{name}_sstep", [x, S, f, AS, pp], [ca.densify(e) for e in (xn, Sn, fn, ASn)],
            ["x", "S", "f", "AS", "p"], ["x_next", "S_next", "f_next", "AS_next"], {"cse": True})
        self.bstep_fn = self.hsub_fn = None
        if value_bound is not None:
            if self.n_values < 1:
                raise ConfigurationError(f"rollout {name!r}: a value bound needs a recorded value")
            # the Hermite interpolant of the step is the cubic Bezier curve with these control points; it lies
            # in their convex hull, so in the componentwise box of the four
            # (selects rather than fmin / fmax, which are libm calls in the generated C)
            P1, P2 = x + (h / 3.0) * f, xn - (h / 3.0) * fn
            lo = _select_min(_select_min(x, P1), _select_min(P2, xn))
            hi = _select_max(_select_max(x, P1), _select_max(P2, xn))
            bound = ca.SX(value_bound(lo, hi))
            if bound.numel() != 1:
                raise ConfigurationError(f"rollout {name!r}: the value bound must be scalar, got {bound.shape}")
            rest = [v[1:] for v in vxs]
            self.bstep_fn = ca.Function(
                f"{name}_bstep", [x, f, pp],
                [ca.densify(e) for e in (xn, fn, ca.horzcat(*xs), ca.horzcat(*rest), bound)],
                ["x", "f", "p"], ["x_next", "f_next", "X_sub", "E_sub", "bound"], {"cse": True})
            # h at the samples the step's bound does not clear (the node included), from the sampled states
            Xs = ca.SX.sym("X", n, self.M)
            self.hsub_fn = ca.Function(f"{name}_hsub", [Xs, pp],
                                       [ca.densify(ca.horzcat(*[vfun_p(Xs[:, j], pp)[0] for j in range(self.M)]))],
                                       ["X", "p"], ["h_sub"], {"cse": True})
        self._traj = None

    @property
    def n_samples(self) -> int:
        """Number of samples ``N M + 1``."""
        return self.n_steps * self.M + 1

    @property
    def sample_dt(self) -> float:
        """Sample spacing ``dt / M`` [s]."""
        return self.dt / self.M

    def _trajectory_function(self) -> ca.Function:
        if self._traj is None:
            N, n = self.n_steps, self.n
            x0 = ca.MX.sym("x0", n)
            p = ca.MX.sym("p", self.p.numel())
            S0, f0, AS0, v0, g0 = self.start_fn(x0, p)
            acc = self.step_fn.mapaccum(f"{self.name}_acc", N, 4, {})
            _, Ss, _, _, Xsub, Vsub, Gsub = acc(x0, S0, f0, AS0, ca.repmat(p, 1, N))
            self._traj = ca.Function(f"{self.name}_traj", [x0, p], [x0, S0, v0, g0, Xsub, Ss, Vsub, Gsub])
        return self._traj

    def run(self, x0, p=None) -> RolloutResult:
        """Predict from ``x0`` (shape (n,)) over the whole horizon (Python reference path); ``p``: the
        parameters (default :attr:`param_values`)."""
        x0 = np.asarray(x0, float).reshape(self.n)
        p = self.param_values if p is None else np.asarray(p, float).reshape(self.p.numel())
        x0v, S0, v0, g0, Xs, Ss, Vs, Gs = (np.array(v, float) for v in self._trajectory_function()(x0, p))
        N, n, q, M = self.n_steps, self.n, self.q, self.M
        k, ng = self.n_values, self.n_grads
        ns = N * M + 1
        X = np.vstack([x0v.reshape(1, n), Xs.reshape(n, N * M, order="F").T])
        # S at the sub-samples is not returned by the step (only what the reductions need); rebuild it
        # from the RK4 nodes for inspection: exact at the nodes, NaN between them
        S = np.full((ns, n, q), np.nan)
        S[0] = S0.reshape(n, q, order="F")
        if q:
            S[M::M] = Ss.reshape(n, q, N, order="F").transpose(2, 0, 1)
        values = np.vstack([v0.reshape(1, k), Vs.reshape(k, N * M, order="F").T]) if k else np.zeros((ns, 0))
        if ng and q:
            g_first = g0.reshape(ng, q, order="F")[None]
            g_rest = Gs.reshape(ng, q, N * M, order="F").transpose(2, 0, 1)
            gS = np.concatenate([g_first, g_rest])
        else:
            gS = np.zeros((ns, ng, q))
        return RolloutResult(self.sample_dt * np.arange(ns), X, S, values, gS)


# -- reductions ----------------------------------------------------------------------------------------------
def _refine(h: np.ndarray, g: np.ndarray, k: int, lo: int, hi: int, one_sided: bool = False):
    """Parabolic refinement of a discrete minimum at ``k`` (neighbours must lie in ``[lo, hi]``).

    Returns ``(h*, grad h*, s, grad s)``, ``s`` in samples (``|s| <= 1/2``).
    With ``one_sided`` a minimum at the first sample ``k = lo`` is refined
    through the samples ``lo, lo + 1, lo + 2`` when the parabola's vertex lies
    strictly after ``lo`` (``0 < s < 1``): the continuous minimum is then
    interior, between the first two samples, and ``h`` is still falling at
    ``lo`` (a predictive CBF whose least-safe time is about to be the present
    would otherwise see no input authority; Breeden-Panagou assumption 5
    excludes ``eta = t``).
    """
    if one_sided and k == lo and hi >= lo + 2:
        a, b, c = float(h[k]), float(h[k + 1]), float(h[k + 2])
        d1, d2 = a - c, a - 2.0 * b + c
        if d2 > 1e-300:
            s1 = d1 / (2.0 * d2)
            if -1.0 < s1 < 0.0:
                hs = b - d1 * d1 / (8.0 * d2)
                gh = 0.5 * s1 * (s1 - 1.0) * g[k] + (1.0 - s1 * s1) * g[k + 1] + 0.5 * s1 * (s1 + 1.0) * g[k + 2]
                gs = ((d2 - d1) * g[k] + 2.0 * d1 * g[k + 1] - (d2 + d1) * g[k + 2]) / (2.0 * d2 * d2)
                return hs, gh, s1 + 1.0, gs
    if k <= lo or k >= hi:
        return float(h[k]), g[k].copy(), 0.0, np.zeros_like(g[k])
    a, b, c = float(h[k - 1]), float(h[k]), float(h[k + 1])
    d1, d2 = a - c, a - 2.0 * b + c
    if not d2 > 1e-300:
        return b, g[k].copy(), 0.0, np.zeros_like(g[k])
    s = d1 / (2.0 * d2)
    hs = b - d1 * d1 / (8.0 * d2)
    gh = 0.5 * s * (s - 1.0) * g[k - 1] + (1.0 - s * s) * g[k] + 0.5 * s * (s + 1.0) * g[k + 1]
    # ds/da = (d2 - d1) / (2 d2^2), ds/db = d1 / d2^2, ds/dc = -(d2 + d1) / (2 d2^2)
    gs = ((d2 - d1) * g[k - 1] + 2.0 * d1 * g[k] - (d2 + d1) * g[k + 1]) / (2.0 * d2 * d2)
    return hs, gh, s, gs


@dataclass
class EscapeMinimum:
    """Minimum of ``h`` along an escape path, up to the escape set (Mesbah et al., eqs. 7-8).

    Attributes
    ----------
    h_min : float
        ``min_{0 <= t <= T0} h(phi0(t, x))`` (refined); ``h_P = h_min``.
    grad : ndarray, shape (q,)
        Its derivative along the seed directions (``(dh/dx + dh_x) S0``).
    k : int
        Sample index of the discrete minimum (``0`` means the current state).
    s : float
        Refinement offset in samples.
    k_end : int
        Sample at which the escape set was reached (or the horizon end).
    reached : bool
        Whether the escape set was reached within the horizon.
    """

    h_min: float
    grad: np.ndarray
    k: int
    s: float
    k_end: int
    reached: bool


def escape_minimum(h: np.ndarray, event: np.ndarray, g: np.ndarray) -> EscapeMinimum:
    """Reduce an escape-path rollout.

    Parameters
    ----------
    h : ndarray, shape (N + 1,)
        Safety function at the nodes (``h >= 0`` safe).
    event : ndarray, shape (N + 1,)
        Escape-set indicator, ``<= 0`` inside the (approximate) escape set.
    g : ndarray, shape (N + 1, q)
        ``grad h(x_k) S_k``.

    Notes
    -----
    The path ends at the first node inside the escape set, where the escape
    controller keeps ``h' >= 0`` (Definition 1), so no later sample can be
    lower in continuous time.
    """
    N = h.size - 1
    inside = np.flatnonzero(event <= 0.0)
    reached = inside.size > 0
    k_end = int(inside[0]) if reached else N
    k = int(np.argmin(h[: k_end + 1]))
    hs, gh, s, _ = _refine(h, g, k, 0, k_end)
    return EscapeMinimum(hs, gh, k, s, k_end, bool(reached))


@dataclass
class FirstViolation:
    """Times of interest of a predicted nominal path (Breeden and Panagou, "Times of Interest").

    Attributes
    ----------
    unsafe : bool
        Whether the path leaves the safe set (``h < 0``) within the horizon.
    h_tau : float
        ``h`` at the time of interest ``tau_1`` (refined minimum): the depth
        of the first violation, or the least margin of a safe path.
    grad_h : ndarray, shape (q,)
        Its derivative along the seed directions.
    tau : float
        ``tau_1 - t`` [s].
    r : float
        ``R(tau_1) - t`` [s]: the first unsafe time (interpolated crossing),
        or ``tau_1 - t`` for a safe path.
    grad_r : ndarray, shape (q,)
        Derivative of ``r`` along the seed directions.
    k : int
        Sample of the discrete minimum.
    """

    unsafe: bool
    h_tau: float
    grad_h: np.ndarray
    tau: float
    r: float
    grad_r: np.ndarray
    k: int


def first_violation(h: np.ndarray, g: np.ndarray, dt: float) -> FirstViolation:
    """Reduce a nominal-path rollout into the predictive CBF's times of interest.

    Parameters
    ----------
    h : ndarray, shape (N + 1,)
        Safety function at the nodes (``h >= 0`` safe; the seed's ``h <= 0``
        convention is mirrored).
    g : ndarray, shape (N + 1, q)
        ``grad h(x_k) S_k``.
    dt : float
        Sample spacing [s].

    Notes
    -----
    * Unsafe path: ``R`` is the first crossing into ``h < 0``, linearly
      interpolated between the samples around it (``r = (k_c - 1 + theta) dt``,
      ``theta = h_{k-1} / (h_{k-1} - h_k)``, differentiated exactly); ``tau_1``
      is the minimiser of ``h`` over that first unsafe interval.  A path that
      is unsafe now has ``R = t`` (``r = 0``, no gradient).
    * Safe path: ``tau_1`` is the global minimiser (least-safe time) and
      ``R(tau_1) = tau_1``, so ``r = tau`` and its gradient is that of the
      refined minimiser's time (a minimum at the first sample is refined
      one-sidedly, see :func:`_refine`).
    """
    N = h.size - 1
    neg = np.flatnonzero(h < 0.0)
    zero = np.zeros_like(g[0])
    if neg.size == 0:
        k = int(np.argmin(h))
        hs, gh, s, gs = _refine(h, g, k, 0, N, one_sided=True)
        tau = (k + s) * dt
        return FirstViolation(False, hs, gh, tau, tau, gs * dt, k)
    kc = int(neg[0])
    back = np.flatnonzero(h[kc:] >= 0.0)
    ke = kc + int(back[0]) - 1 if back.size else N
    k = kc + int(np.argmin(h[kc: ke + 1]))
    hs, gh, s, _ = _refine(h, g, k, 0, N)
    if kc == 0:
        r, gr = 0.0, zero.copy()
    else:
        a, b = float(h[kc - 1]), float(h[kc])
        den = a - b
        theta = a / den
        r = (kc - 1 + theta) * dt
        gr = dt * (-b * g[kc - 1] + a * g[kc]) / (den * den)
    return FirstViolation(True, hs, gh, (k + s) * dt, r, gr, k)


# -- the filter QP: one affine row and a box ---------------------------------------------------------------
def box_row_qp(u_nom, a, b: float, lo, hi, w) -> tuple[int, np.ndarray]:
    """``min (u - u_nom)' W (u - u_nom)`` s.t. ``a . u >= b``, ``lo <= u <= hi``, ``W = diag(w)``.

    Exact: the minimiser is ``u(lam) = clip(u_nom + lam a / w, lo, hi)`` for
    the smallest ``lam >= 0`` with ``a . u(lam) >= b`` (KKT of a separable
    problem with one coupling row), and ``a . u(lam)`` is piecewise linear and
    nondecreasing in ``lam``, so ``lam`` is found by walking the sorted
    breakpoints.

    Returns
    -------
    status : int
        0 the (clipped) nominal is returned unchanged and feasible (inactive),
        1 active, 2 infeasible (``max_box a . u < b``; ``u`` is then the box
        point that maximises ``a . u`` closest to the nominal).
    u : ndarray, shape (m,)
    """
    un = np.asarray(u_nom, float)
    a = np.asarray(a, float)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    w = np.asarray(w, float)
    u0 = np.clip(un, lo, hi)
    tol = 1e-12 * (1.0 + abs(b) + float(np.abs(a) @ np.abs(u0)))
    g0 = float(a @ u0)
    if g0 >= b - tol:
        return (0 if np.array_equal(u0, un) else 1), u0
    best = np.where(a > 0, hi, np.where(a < 0, lo, u0))
    gmax = float(np.sum(np.where(a != 0, a * best, 0.0)))
    if not gmax >= b - tol:
        return 2, best
    dirn = a / w
    lams = []
    for j in range(a.size):
        if dirn[j] == 0.0:
            continue
        for bound in (lo[j], hi[j]):
            if math.isfinite(bound):
                lam = (bound - un[j]) / dirn[j]
                if lam > 0.0:
                    lams.append(lam)
    lams.sort()
    lam_prev, g_prev = 0.0, g0
    for lam in lams:
        gl = float(a @ np.clip(un + lam * dirn, lo, hi))
        if gl >= b:
            frac = (b - g_prev) / (gl - g_prev) if gl > g_prev else 1.0
            lam_s = lam_prev + frac * (lam - lam_prev)
            return 1, np.clip(un + lam_s * dirn, lo, hi)
        lam_prev, g_prev = lam, gl
    u_end = np.clip(un + (lam_prev + 1.0) * dirn, lo, hi)
    slope = float(a @ u_end) - g_prev
    lam_s = lam_prev + (b - g_prev) / slope
    return 1, np.clip(un + lam_s * dirn, lo, hi)
