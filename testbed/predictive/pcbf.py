"""Predictive control barrier functions (Breeden and Panagou).

Source: J. Breeden, D. Panagou, *Predictive Control Barrier Functions for
Online Safety Critical Control* (slides, seed ``predictive-cbf-breeden-panagou``).

Setting ("Problem Statement"): control-affine dynamics ``x' = f(x) + g(x) u``,
a nominal controller ``u_nom(x)``, and a safety function of ANY relative
degree that is not itself a CBF.  The seed writes the safe set as
``h <= 0``; this module uses the testbed convention ``h >= 0`` safe (every
sign below is mirrored accordingly).

Path function ("Defining the Future Trajectory"): ``p(tau; t, x)``, the
solution of ``dp/dtau = f(p) + g(p) u_nom(p)`` with ``p(t; t, x) = x``,
propagated over the receding horizon ``[t, t + T]`` ("Analyzing the Future
Trajectory") by RK4 with forward sensitivities
(:mod:`testbed.predictive.sensitivity`).

Times of interest: if the path leaves the safe set, ``R`` is the first
unsafe time (where ``h`` first crosses zero) and ``tau_1`` the time of the
deepest violation in that first unsafe interval; if the path is safe,
``tau_1`` is the least-safe time and ``R(tau_1) = tau_1``.

Predictive CBF ("Encoding the Predictive CBF"), in the ``h >= 0`` convention, ::

    H_1(t, x) = h(p(tau_1; t, x)) + m(R(tau_1; t, x) - t),     m(lambda) = gamma lambda^p,

safe set ``{H_1 >= 0}`` (a subset of ``{h >= 0}``: a state that is unsafe
now has ``R = t`` and ``H_1 <= h``), and the filter ::

    min |u - u_nom|^2   s.t.   L_f H_1 + L_g H_1 u >= -alpha H_1 ,

one affine row whatever the dynamics ("Results in a convex QP ... even for
nonlinear dynamics"; ``partial_t H_1 = 0`` for a time-invariant system).
The gradient is ``dh/dx(p(tau_1)) dp/dx(tau_1) + gamma dR/dx``, with
``dR/dx = -dh/dx(p(R)) dp/dx(R) / (dh/dtau at R)`` at a crossing (here the
exact derivative of the linearly interpolated crossing) and ``dR/dx`` the
derivative of the refined minimiser's time on a safe path; the seeds
``[f(x), g(x)]`` give ``(L_f H_1, L_g H_1)`` directly, without the full
Jacobian.

Choice of ``m``.  With ``p = 1`` the allowed violation shrinks at the
constant rate ``gamma`` until ``R``, so the last part of the correction
falls where the input has least effect on ``h(tau_1)`` (``L_g H_1`` vanishes
like ``R - t`` for a double integrator) and the command spikes; ``p = 2``
(``m' = 2 gamma lambda``, still ``> 0`` on the open interval ``(0, T)`` the
assumption names) makes the required rate vanish at the same pace, and is the
default.

Assumptions (slide "Main Result - Assumptions"): ``h`` and its rate along
the path bounded; ``H_1`` absolutely continuous; ``m' > 0`` on ``(0, T)``;
the sensitivity ``dh/dx(p(eta)) dp/dx(eta) g(x)`` nonzero away from the
horizon ends and the local maximisers; consistency of the gradients at
``tau_1`` and ``R(tau_1)``.  Choose ``gamma`` so that ``H_1(t0, x0) >= 0``.
Inputs are unconstrained in the seed ("input constraint satisfaction is
achieved via tuning"); optional bounds make the QP a box-constrained one
whose infeasibility is reported (status 2, the row-maximising box point).
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.predictive.engine import PredictiveEngine
from testbed.predictive.sensitivity import Rollout

__all__ = ["PCBF"]


class PCBF(PredictiveEngine):
    """Predictive CBF safety filter (Breeden and Panagou; ``h >= 0`` convention).

    Parameters
    ----------
    x : casadi.SX, shape (n, 1)
        State symbols.
    f : casadi.SX, shape (n, 1)
        Drift.
    g : casadi.SX, shape (n, m)
        Input matrix.
    h : casadi.SX
        Safety function, ``h >= 0`` safe (any relative degree).
    u_nom : casadi.SX, shape (m, 1)
        Nominal controller as a function of the state (the path function's
        controller; the filter's own nominal input port carries the command
        actually requested).
    alpha : float
        Linear class-K gain [1/s].
    gamma : float
        Gain of ``m(lambda) = gamma lambda^p`` [h units / s^p], ``> 0``.
    m_power : float
        ``p >= 1`` (default 2, see the module docstring).
    dt : float
        Prediction step [s].
    horizon : float
        ``T`` [s].
    subsamples : int
        Samples of ``h`` per step (dense output).
    u_min, u_max : array_like, shape (m,), optional
        Optional input bounds (default none).
    weight : float or array_like, shape (m,)
    state_names, input_names : sequence of str
    compiled : {"auto", True, False}
    name : str
    """

    def __init__(self, x: ca.SX, f: ca.SX, g: ca.SX, h: ca.SX, u_nom: ca.SX, *, alpha: float = 1.0,
                 gamma: float = 1.0, m_power: float = 2.0, dt: float = 0.05, horizon: float = 10.0,
                 subsamples: int = 1, u_min=None, u_max=None, weight=1.0, state_names: Sequence[str],
                 input_names: Sequence[str], compiled: bool | str = "auto", name: str = "pcbf") -> None:
        n = x.numel()
        g = ca.densify(ca.SX(g))
        if g.size1() != n:
            raise ConfigurationError(f"PCBF {name!r}: g must have {n} rows, got shape {g.shape}")
        m = g.size2()
        f = ca.densify(ca.SX(f))
        u_nom = ca.densify(ca.vertcat(u_nom))
        if u_nom.shape != (m, 1):
            raise ConfigurationError(f"PCBF {name!r}: the nominal controller must have {m} entries")
        h = ca.SX(h)
        if h.numel() != 1:
            raise ConfigurationError(f"PCBF {name!r}: h must be scalar")
        F = f + ca.mtimes(g, u_nom)
        seed = ca.horzcat(f, g)
        ro = Rollout(x, F, dt, int(round(horizon / dt)), seed=seed, values=h, grads=h, subsamples=subsamples,
                     name="tbp")
        lo = np.full(m, -np.inf) if u_min is None else u_min
        hi = np.full(m, np.inf) if u_max is None else u_max
        self.h_expr, self.f_expr, self.g_expr, self.u_nom_expr = h, f, g, u_nom
        super().__init__("nominal", ro, u_nom, state_names=state_names, input_names=input_names, weight=weight,
                         u_min=lo, u_max=hi, alpha=alpha, gamma=gamma, m_power=m_power, value_name="H",
                         compiled=compiled,
                         name=name)

    def value(self, x) -> float:
        """``H_1(x)`` (Python path).

        Parameters
        ----------
        x : array_like, shape (n,)
            Design-model state.
        """
        return self.evaluate(x)["value"]

    def gradient_fd(self, x, eps: float = 1e-6) -> np.ndarray:
        """Central finite-difference gradient of ``H_1`` (shape (n,), for checks).

        Parameters
        ----------
        x : array_like, shape (n,)
            Design-model state.
        eps : float
            Relative step of the differences.
        """
        x = np.asarray(x, float)
        out = np.zeros(x.size)
        for i in range(x.size):
            e = np.zeros(x.size)
            e[i] = eps
            out[i] = (self.value(x + e) - self.value(x - e)) / (2 * eps)
        return out
