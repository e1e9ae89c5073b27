"""Prediction-based control barrier functions (PB-CBF) for control-affine systems.

Source: Mesbah, Roshanian, Ginchev, *Obstacle Avoidance for Multirotor Urban
Air Mobility via Prediction-Based Control Barrier Functions* (seed
``pb-cbf-uam-obstacle-avoidance-mesbah-roshanian-ginchev-2026``), Section 2.

Setting.  Control-affine dynamics ``x' = f(x) + G(x) u`` (eq. 12), input box
``u in U_c``, a safe set ``C = {h(x) >= 0}`` whose superlevel function ``h``
may have any relative degree (even ``L_G h = 0`` everywhere, as for terrain
clearance, eq. 27).

Ingredients (designed per problem, Section 2.2):

* an *escape set* ``S`` (Definition 1): a closed set with ``S ∩ C`` non
  empty on which a controller ``u0(x) in U_c`` keeps the state (forward
  invariance) and ``h0' = dh/dx f0 >= 0``;
* an *escape controller* ``u0`` that reaches ``S`` in finite time ``T0(x)``
  from every ``x in C \\ S`` (Assumption 1); its closed loop
  ``f0(x) = f(x) + G(x) u0(x)`` generates the escape paths ``phi0(tau, x)``.

PB-CBF (Definition 2, eq. 7):

    h_P(x) = h(x) + dh(x),    dh(x) = min_{t in [0, T0(x)]} int_0^t h0'(phi0(tau, x)) dtau .

Since ``h0'`` is the time derivative of ``h`` along the escape path, the
integral is ``h(phi0(t, x)) - h(x)`` and ``h_P(x) = min_{t <= T0} h(phi0(t, x))``:
the clearance at the *critical state* ``phi0(T00, x)`` (eq. 9 defines ``T00``
as the first minimiser).  The gradient of eq. 8 is the integral of
``d/dtau [dh/dx(phi0) Phi0]``, i.e.

    dh/dx + dh_x = dh/dx(phi0(T00, x)) Phi0(T00, x),

with ``Phi0`` the sensitivity Jacobian of eq. 6 (the envelope theorem: the
dependence of ``T00`` on ``x`` drops out at an interior minimum, and at
``T0`` because ``h0' = 0`` there).

Condition (Theorem 1, eq. 11): ``(dh/dx + dh_x) f(x, u) + alpha(h_P) >= 0``.
``h_P`` is constant along the escape flow until the critical state is passed
(``(dh/dx + dh_x) f0 = 0``), so for control-affine dynamics it reduces to
eq. 13,

    (dh/dx + dh_x) G(x) (u - u0(x)) + alpha(h_P(x)) >= 0,

which needs only the products ``(dh/dx + dh_x) G`` (the entries ``H_j`` of
the gradient in the directions of the input columns, eq. 38: ``H3, H4, H6``
for the UAM).  The paper computes them by perturbation; here they come
from forward sensitivities seeded with ``G(x)`` (exact derivatives of the
discrete prediction, :mod:`testbed.predictive.sensitivity`), and
:meth:`PBCBF.gradient` gives the full ``dh/dx + dh_x`` (identity seed) for
checks.  The escape command itself always satisfies eq. 13 inside
``C_P = {h_P >= 0}`` (the left side reduces to ``alpha(h_P)``), so the QP

    min (u - u_nom)' W (u - u_nom)   s.t.  eq. 13,  u in U_c

is feasible on ``C_P``; outside it the filter returns ``u0`` and reports the
step as infeasible (policy 3, backup).

Discretisation (assumptions of this implementation): the escape path is
integrated by fixed-step RK4 of step ``dt`` until the first node where the
escape event function is ``<= 0`` (approximate escape set, eq. 29) or the
horizon ``T_max`` ends (then ``flag = 0`` is reported: Assumption 1 was not
verified within the horizon); the minimum over the nodes is refined by a
parabola (so ``h_P`` and the critical time vary continuously); ``alpha`` is
linear, ``alpha(z) = alpha_c z`` (Section 4.2).  The C engine evaluates
the same samples and the same reduction; with ``h_lower`` it does not
evaluate the dense samples of the steps that provably stay above the
minimum so far (:mod:`testbed.predictive.engine`), which changes no output.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.predictive.engine import PredictiveEngine
from testbed.predictive.sensitivity import Rollout, escape_minimum

__all__ = ["PBCBF"]


class PBCBF(PredictiveEngine):
    """Prediction-based CBF safety filter (Mesbah et al., Definition 2, Theorem 1, eq. 13).

    Parameters
    ----------
    x : casadi.SX, shape (n, 1)
        State symbols.
    f : casadi.SX, shape (n, 1)
        Drift of the control-affine design model (numeric constants only).
    G : casadi.SX, shape (n, m)
        Input matrix.
    h : casadi.SX
        Superlevel function of the safe set, ``h >= 0`` safe.
    escape : casadi.SX, shape (m, 1)
        Escape controller ``u0(x)`` (already saturated into the input box).
    escape_event : casadi.SX
        Scalar, ``<= 0`` exactly on the (approximate) escape set.
    u_min, u_max : array_like, shape (m,)
        Input box ``U_c``.
    alpha : float
        ``alpha_c`` of ``alpha(z) = alpha_c z`` [1/s].
    dt : float
        Prediction step [s].
    horizon : float
        Largest prediction time ``T_max`` [s] (the escape time ``T0`` is
        found inside it).
    subsamples : int
        Samples of ``h`` per RK4 step (dense output, see
        :class:`~testbed.predictive.sensitivity.Rollout`).
    weight : float or array_like, shape (m,)
        Diagonal QP weight.
    state_names, input_names : sequence of str
    compiled : {"auto", True, False}
    name : str
    params : sequence of (str, casadi.SX, float, str), optional
        Parameters ``(name, symbol, value, unit)`` that ``f``, ``G``, ``h``, the escape controller and its
        event may use (a terrain table): tunable parameters of the filter and of its FMU.
    h_lower : callable, optional
        ``h_lower(lo, hi) -> casadi.SX``: a lower bound of ``h`` over the box ``lo <= x <= hi`` (SX, shape
        (n, 1); may use ``params``), valid for every parameter value (return NaN where it is not).  The C
        engine then skips the dense samples of ``h`` in the prediction steps whose box cannot hold a value
        below the minimum so far (:class:`~testbed.predictive.sensitivity.Rollout`, ``value_bound``); the
        minimum, its refinement and every output are the same as without it.

    Notes
    -----
    The escape controller must be a casadi expression of the state (and of ``params``): the rollout,
    its sensitivities and the controller are generated to C together.  A Python callable is refused.
    """

    def __init__(self, x: ca.SX, f: ca.SX, G: ca.SX, h: ca.SX, escape: ca.SX, escape_event: ca.SX, *,
                 u_min, u_max, alpha: float = 1.0, dt: float = 0.02, horizon: float = 10.0, subsamples: int = 1,
                 weight=1.0,
                 state_names: Sequence[str], input_names: Sequence[str], compiled: bool | str = "auto",
                 name: str = "pbcbf", params=None, h_lower=None) -> None:
        if callable(escape) and not isinstance(escape, (ca.SX, ca.MX, ca.DM)):
            raise ConfigurationError(
                f"PB-CBF {name!r}: the escape controller is a Python callable; it must be a casadi expression of "
                "the state (the escape path, its sensitivities and the controller are generated to C together, "
                "so that the filter runs in C and exports as an FMU)")
        n = x.numel()
        G = ca.densify(ca.SX(G))
        if G.size1() != n:
            raise ConfigurationError(f"PB-CBF {name!r}: G must have {n} rows, got shape {G.shape}")
        m = G.size2()
        escape = ca.densify(ca.vertcat(escape))
        if escape.shape != (m, 1):
            raise ConfigurationError(f"PB-CBF {name!r}: the escape controller must have {m} entries, "
                                     f"got shape {escape.shape}")
        lo = np.broadcast_to(np.asarray(u_min, float), (m,))
        hi = np.broadcast_to(np.asarray(u_max, float), (m,))
        f0 = ca.densify(ca.SX(f)) + ca.mtimes(G, escape)
        n_steps = int(round(horizon / dt))
        h = ca.SX(h)
        event = ca.SX(escape_event)
        if h.numel() != 1 or event.numel() != 1:
            raise ConfigurationError(f"PB-CBF {name!r}: h and the escape event must be scalar")
        self.h_expr, self.f_expr, self.G_expr, self.escape_expr = h, ca.densify(ca.SX(f)), G, escape
        self.event_expr = event
        params = list(params or [])
        psym = ca.vertcat(*[p[1] for p in params]) if params else None
        ro = Rollout(x, f0, dt, n_steps, seed=G, values=ca.vertcat(h, event), grads=h, subsamples=subsamples,
                     name="tbp", params=psym, param_values=[p[2] for p in params] if params else None,
                     value_bound=h_lower)
        super().__init__("escape", ro, escape, state_names=state_names, input_names=input_names, weight=weight,
                         u_min=lo, u_max=hi, alpha=alpha, value_name="h_P", compiled=compiled, name=name,
                         param_names=[p[0] for p in params], param_units=[p[3] for p in params])
        self._full = None

    def gradient(self, x) -> tuple[float, np.ndarray]:
        """``(h_P(x), dh/dx + dh_x)`` with the full sensitivity Jacobian (eq. 8; identity seed, slow).

        Returns
        -------
        h_P : float
        grad : ndarray, shape (n,)
        """
        if self._full is None:
            ro = self.rollout
            self._full = Rollout(ro.x, ro.F, ro.dt, ro.n_steps, values=ca.vertcat(self.h_expr, self.event_expr),
                                 grads=self.h_expr, subsamples=ro.M, name="pbcbf_full", params=ro.p,
                                 param_values=ro.param_values)
        path = self._full.run(np.asarray(x, float), self.param_values)
        r = escape_minimum(path.values[:, 0], path.values[:, 1], path.gS[:, 0, :])
        return r.h_min, r.grad

    def value(self, x) -> float:
        """``h_P(x)`` (Python path)."""
        return self.evaluate(x)["value"]
