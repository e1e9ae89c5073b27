"""Cooperative missiles with decentralised CBF safety filters under input constraints (Autenrieb et al. seed).

Source: Autenrieb, Fisher, Annaswamy seed
(``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``), "Further
example: Collision avoidance for cooperative missiles" (figures "Cooperative
systems w/ safety filters" and "w/o safety filters"; J. Autenrieb and
M. Spiller, ACC 2026).  The slide gives no equations or numbers; this is the
project's reading, built from the seed's own missile (case study 1):

* each missile is the yaw-plane airframe with fin actuator and planar
  kinematics (:class:`testbed.models.MissilePlanarModel`, FMU
  ``missile_planar``) at 238 m/s, flown by the seed's dynamic-inversion
  attitude controller on the yaw-plane incidence; a lateral-acceleration
  command ``a`` becomes the incidence command ``a / K_a`` (``K_a`` the
  airframe's steady-state acceleration per radian, 580 m/s^2 at sea level);
* the nominal command is proportional navigation to the missile's own
  stationary target, ``a* = N V lambda'`` (:class:`PNGuidance`);
* each missile's filter is a HOCBF-QP on its own command only (decentralised),
  ``min |a - a*|^2`` s.t. ``psi_2(h_ij) >= 0`` for every other missile ``j``
  and ``|a| <= a_max`` (the input constraint), on the design model

      x' = V cos chi,  y' = V sin chi,  chi' = a / V  (own),   x_j' = V cos chi_j,  y_j' = V sin chi_j,  chi_j' = 0,

  that is, each filter measures the others' positions and headings and
  assumes they fly straight (it does not know their commands);
  ``h_ij = |p_i - p_j| - d_safe``.  The design model neglects the airframe's
  lag behind ``a`` (about 0.25 s); the gains leave room for it.

The filters are ``cbf_filter`` blocks with ``model = "expr"`` (the model
written in the campaign file), so each is exportable as an FMU.
"""

from __future__ import annotations

import math

from testbed.core.block import PythonBlock
from testbed.core.errors import ConfigurationError

__all__ = ["PNGuidance", "SeparationMonitor", "acceleration_gain"]


def acceleration_gain(V: float | None = None, altitude: float = 0.0) -> float:
    """``K_a`` [m/s^2 per rad]: steady lateral acceleration per radian of incidence of the planar missile."""
    import numpy as np

    from testbed.models import get_model

    m = get_model("missile_planar")
    over = {"altitude": altitude}
    if V is not None:
        over["V"] = V
    p = m.parameter_vector(over)
    A, B, C, _ = m.linearize(np.zeros(7), [0.0], p)
    idx = [3, 4, 5, 6]
    As, Bs = A[np.ix_(idx, idx)], B[idx]
    dc = C[np.ix_([3, 7], idx)] @ np.linalg.solve(-As, Bs)
    return float(dc[1, 0] / dc[0, 0])


class PNGuidance(PythonBlock):
    """Proportional navigation to a stationary target: ``a* = N V lambda'``.

    ``lambda`` is the line-of-sight angle from the missile at ``(x, y)`` to the
    target, ``lambda' = (dx dy' - dy dx') / R^2`` with ``(dx, dy) = target -
    position`` and the velocity ``V (cos chi, sin chi)``.  Within
    ``R < r_blind`` of the target, and once the target is behind the missile
    (the closing speed is negative: the engagement is over), the command is 0
    (``lambda'`` grows without bound as ``R -> 0``).

    Inputs ``x``, ``y`` [m], ``chi`` [rad]; outputs ``a_cmd`` [m/s^2] (> 0 to
    the left) and ``range`` [m].

    Parameters
    ----------
    name : str
        Block name.
    target : (float, float)
        Target position [m].
    N : float
        Navigation constant.
    V : float
        Missile speed [m/s].
    r_blind : float
        Blind range [m].
    """

    def __init__(self, name: str, target: tuple[float, float] = (0.0, 0.0), N: float = 3.0, V: float = 238.0,
                 r_blind: float = 30.0, *, step_size: float | None = None) -> None:
        if not (N > 0 and V > 0 and r_blind >= 0):
            raise ConfigurationError(f"block {name!r}: need N > 0, V > 0, r_blind >= 0, got {N}, {V}, {r_blind}")
        super().__init__(name, [("x", "m"), ("y", "m"), ("chi", "rad")], [("a_cmd", "m/s2"), ("range", "m")],
                         feedthrough=True, step_size=step_size)
        self.target = (float(target[0]), float(target[1]))
        self.N, self.V, self.r_blind = float(N), float(V), float(r_blind)

    def outputs_at(self, t, u):
        x, y, chi = u
        dx, dy = self.target[0] - x, self.target[1] - y
        R2 = dx * dx + dy * dy
        R = math.sqrt(R2)
        if R < self.r_blind:
            return (0.0, R)
        vx, vy = self.V * math.cos(chi), self.V * math.sin(chi)
        if dx * vx + dy * vy <= 0.0:
            return (0.0, R)
        lam_dot = (dx * (-vy) - dy * (-vx)) / R2
        return (self.N * self.V * lam_dot, R)


class SeparationMonitor(PythonBlock):
    """Least pairwise distance between ``n`` vehicles, now and so far.

    Inputs ``x1, y1, .., xn, yn`` [m]; outputs ``d`` (the least pairwise
    distance at this sample) and ``d_min`` (the least so far) [m].

    Parameters
    ----------
    name : str
        Block name.
    n : int
        Number of vehicles (>= 2).
    """

    def __init__(self, name: str, n: int = 2, *, step_size: float | None = None) -> None:
        n = int(n)
        if n < 2:
            raise ConfigurationError(f"block {name!r}: n must be >= 2, got {n}")
        ins = [(f"{c}{i + 1}", "m") for i in range(n) for c in ("x", "y")]
        super().__init__(name, ins, [("d", "m"), ("d_min", "m")], feedthrough=True, step_size=step_size)
        self.n = n
        self._pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        self._min = math.inf

    def initialize(self, t0: float) -> None:
        self._min = math.inf

    def _d(self, u) -> float:
        return min(math.hypot(u[2 * i] - u[2 * j], u[2 * i + 1] - u[2 * j + 1]) for i, j in self._pairs)

    def outputs_at(self, t, u):
        d = self._d(u)
        return (d, min(d, self._min))

    def update(self, t, h, u):
        self._min = min(self._min, self._d(u))
