"""Bounding-box constraints by several robust CBFs at once, with their joint feasibility (Autenrieb et al. seed).

Source: Autenrieb, Fisher, Annaswamy seed, "Further example: Obstacle
avoidance for unmanned helicopter", pointing to M. Spiller, E. Isbono,
P. Schitz, *Feasibility of multiple robust control barrier functions for
bounding box constraints* (ACC 2025): bounding-box constraints of a second
order system under limited control authority and input disturbances, enforced
by several robust CBFs (RCBFs), which in general have no common feasible input,
and conditions on the RCBF parameters under which one always exists.  The
slide shows a figure only; the formulation and the conditions below are this
project's derivation for the model of :mod:`testbed.models.helicopter`.

Per axis (dropping the index): ``x' = v``, ``v' = -D v + u + d`` with
``|u| <= u_max`` and an input disturbance ``|d| <= d_max`` (the wind through
the damping, ``d = D w``).  The box ``x_lo <= x <= x_hi`` (width ``W``) gives
two relative-degree-2 barriers, ``h_hi = x_hi - x`` and ``h_lo = x - x_lo``, and
their high-order chains ``psi_hi = -v + a1 h_hi``, ``psi_lo = v + a1 h_lo``.  The
robust conditions ``psi' >= -a2 psi`` for every admissible ``d`` are the rows

    u <= U(x, v) = a2 psi_hi + (D - a1) v - d_max,      u >= L(x, v) = -a2 psi_lo + (D - a1) v + d_max,

so with the input bounds the filter's QP, ``min |u - u*|^2`` over the three
axes, is separable and its solution is ``u = clip(u*, max(L, -u_max),
min(U, u_max))`` on each axis (exact, no solver).  Joint feasibility on the
safe set ``{h >= 0, psi >= 0}`` (a polytope in ``(x, v)``, whose vertices give
the extremes of the affine ``U`` and ``L``):

1. the two rows never cross: ``U - L = a1 a2 W - 2 d_max >= 0``, the same at
   every state;
2. the rows stay within the input bounds: ``min U = -a1 W max(a1 - D, 0) - d_max
   >= -u_max`` (at ``x = x_lo``, ``v = a1 W``), and by symmetry ``max L <= u_max``.

When both hold, on every axis, the six robust CBFs have a common admissible
input at every state of the safe set for every disturbance within its bound:
the QP is feasible for all time and the box is kept.  :func:`certificate`
evaluates both margins per axis; the block outputs their least value.
Without them (gains too aggressive for the width and the control authority),
the rows can demand a deceleration beyond ``u_max`` at speed near a wall.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from testbed.core.block import PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.metrics.status import FilterStatus

__all__ = ["RobustBoxFilterBlock", "WaypointPD", "certificate"]

AXES = ("x", "y", "z")


def certificate(width: float, a1: float, a2: float, d_max: float, u_max: float, damping: float = 0.0
                ) -> tuple[float, float]:
    """The two joint-feasibility margins of one axis (module docstring): ``(a1 a2 W - 2 d_max,
    u_max - d_max - a1 W max(a1 - D, 0))``; both ``>= 0`` certify feasibility on the whole safe set."""
    return a1 * a2 * width - 2.0 * d_max, u_max - d_max - a1 * width * max(a1 - damping, 0.0)


class RobustBoxFilterBlock(PythonBlock):
    """Six robust CBFs of a 3-D bounding box in one separable QP (module docstring).

    Inputs ``x, y, z`` [m], ``vx, vy, vz`` [m/s], ``ax_nom, ay_nom, az_nom``
    [m/s^2].  Outputs ``ax, ay, az`` (the filtered command), ``ax_nom ..``
    (echo), ``status`` (:class:`~testbed.metrics.status.FilterStatus`: 0 the
    nominal passed, 1 modified, 2 infeasible on some axis), ``solve_time`` [s],
    ``<axis>_<lo|hi>.h`` (the six barriers, m), ``<axis>_<lo|hi>.psi`` (their
    first chain level, m/s), ``h_min`` (the least of the six, m), ``cert_margin`` (the least joint-feasibility margin
    of :func:`certificate` over the axes, m/s^2; constant), ``clip``.  An
    infeasible axis (``L > U`` or outside the bounds) gets the admissible input
    nearest to the interval ``[L, U]``: the stronger of the two rows' demands
    within the bounds.

    Parameters
    ----------
    name : str
        Block name.
    box : sequence of (float, float)
        ``(lo, hi)`` per axis x, y, z [m].
    a1, a2 : sequence of float
        Class-K gains per axis [1/s].
    u_max : sequence of float
        Acceleration authority per axis [m/s^2] (``|u| <= u_max``).
    d_max : sequence of float
        Disturbance bound per axis [m/s^2].
    damping : sequence of float
        ``D`` per axis [1/s] (the design model's speed damping).
    bypass : bool
        Pass the nominal command through (barriers still evaluated).
    """

    def __init__(self, name: str, box: Sequence[Sequence[float]] = ((0.0, 40.0), (-5.0, 5.0), (5.0, 15.0)),
                 a1: Sequence[float] = (0.25, 0.5, 0.5), a2: Sequence[float] = (1.0, 1.0, 1.0),
                 u_max: Sequence[float] = (2.63, 2.63, 3.0), d_max: Sequence[float] = (0.5, 0.5, 1.0),
                 damping: Sequence[float] = (0.1, 0.1, 0.5), bypass: bool = False, *,
                 step_size: float | None = None) -> None:
        vals = {"box": box, "a1": a1, "a2": a2, "u_max": u_max, "d_max": d_max, "damping": damping}
        for k, v in vals.items():
            if len(v) != 3:
                raise ConfigurationError(f"block {name!r}: {k} needs 3 entries (x, y, z), got {list(v)}")
        self.box = [(float(lo), float(hi)) for lo, hi in box]
        if any(not hi > lo for lo, hi in self.box):
            raise ConfigurationError(f"block {name!r}: every box axis needs lo < hi, got {self.box}")
        self.a1, self.a2 = [float(v) for v in a1], [float(v) for v in a2]
        self.u_max, self.d_max, self.D = [float(v) for v in u_max], [float(v) for v in d_max], [float(v) for v in
                                                                                             damping]
        if any(not v > 0 for v in self.a1 + self.a2 + self.u_max) or any(v < 0 for v in self.d_max + self.D):
            raise ConfigurationError(f"block {name!r}: gains and u_max must be positive, d_max and damping >= 0")
        self.bypass = bool(bypass)
        ins = [(a, "m") for a in AXES] + [(f"v{a}", "m/s") for a in AXES] + [(f"a{a}_nom", "m/s2") for a in AXES]
        outs = [(f"a{a}", "m/s2") for a in AXES] + [(f"a{a}_nom", "m/s2") for a in AXES]
        outs += [("status", ""), ("solve_time", "s")]
        outs += [(f"{a}_{s}.h", "m") for a in AXES for s in ("lo", "hi")]
        outs += [(f"{a}_{s}.psi", "m/s") for a in AXES for s in ("lo", "hi")]
        outs += [("h_min", "m"), ("cert_margin", "m/s2"), ("clip", "m/s2")]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.margins = [certificate(hi - lo, self.a1[i], self.a2[i], self.d_max[i], self.u_max[i], self.D[i])
                        for i, (lo, hi) in enumerate(self.box)]
        self.cert_margin = min(min(m) for m in self.margins)
        self._counts = [0] * len(FilterStatus)

    @property
    def certified(self) -> bool:
        """Whether the parameters guarantee a feasible QP on the whole safe set (both margins >= 0 on every axis)."""
        return self.cert_margin >= 0.0

    def initialize(self, t0: float) -> None:
        self._counts[:] = [0] * len(FilterStatus)

    def _solve(self, u):
        t0 = time.perf_counter()
        cmd, hs, psis = [], [], []
        status = 0
        for i in range(3):
            x, v, un = u[i], u[3 + i], u[6 + i]
            lo, hi = self.box[i]
            a1, a2, D, dm, um = self.a1[i], self.a2[i], self.D[i], self.d_max[i], self.u_max[i]
            h_lo, h_hi = x - lo, hi - x
            p_lo, p_hi = v + a1 * h_lo, -v + a1 * h_hi
            U = a2 * p_hi + (D - a1) * v - dm
            L = -a2 * p_lo + (D - a1) * v + dm
            low, high = max(L, -um), min(U, um)
            if low <= high:
                c = min(max(un, low), high)
                if c != un:
                    status = max(status, 1)
            else:
                # no admissible input meets both rows: the rows cross (L > U), or one demands more than u_max
                if L > U:
                    c = min(max(0.5 * (L + U), -um), um)
                else:
                    c = um if L > um else -um
                status = 2
            cmd.append(un if self.bypass else c)
            hs += [h_lo, h_hi]
            psis += [p_lo, p_hi]
        if self.bypass:
            status = 0
        return cmd, status, hs, psis, time.perf_counter() - t0

    def outputs_at(self, t, u):
        cmd, status, hs, psis, dt = self._solve(u)
        return (*cmd, u[6], u[7], u[8], float(status), dt, *hs, *psis, min(hs), self.cert_margin, 0.0)

    def update(self, t, h, u):
        self._counts[self._solve(u)[1]] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Simulation steps per status since :meth:`initialize`."""
        return {s.name.lower(): self._counts[int(s)] for s in FilterStatus}

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """The acceleration authority (the parked-filter health check)."""
        return [-v for v in self.u_max], list(self.u_max)


class WaypointPD(PythonBlock):
    """Nominal position controller: ``a* = kp (p_ref - p) - kd v`` per axis, limited to ``|a*| <= a_lim``.

    Inputs ``x, y, z`` [m], ``vx, vy, vz`` [m/s], ``x_ref, y_ref, z_ref`` [m];
    outputs ``ax, ay, az`` [m/s^2].

    Parameters
    ----------
    name : str
        Block name.
    kp : float
        Position gain [1/s^2].
    kd : float
        Velocity gain [1/s].
    a_lim : sequence of float
        Limit per axis [m/s^2] (the pilot's authority).
    """

    def __init__(self, name: str, kp: float = 0.4, kd: float = 1.2, a_lim: Sequence[float] = (2.63, 2.63, 3.0), *,
                 step_size: float | None = None) -> None:
        if not (kp > 0 and kd > 0) or len(a_lim) != 3:
            raise ConfigurationError(f"block {name!r}: kp, kd must be positive and a_lim have 3 entries")
        ins = [(a, "m") for a in AXES] + [(f"v{a}", "m/s") for a in AXES] + [(f"{a}_ref", "m") for a in AXES]
        super().__init__(name, ins, [(f"a{a}", "m/s2") for a in AXES], feedthrough=True, step_size=step_size)
        self.kp, self.kd, self.lim = float(kp), float(kd), [float(v) for v in a_lim]

    def outputs_at(self, t, u):
        out = []
        for i in range(3):
            a = self.kp * (u[6 + i] - u[i]) - self.kd * u[3 + i]
            out.append(min(max(a, -self.lim[i]), self.lim[i]))
        return tuple(out)
