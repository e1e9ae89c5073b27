"""Formation control of several agents under adaptive control, kept apart by the error-based relaxation (EBR).

Source: Autenrieb, Fisher, Annaswamy seed
(``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``), "Example:
Formation Control with Autonomous Multi-Agents" (figures "Only CBF", "Only
Adaptive Control", "Adaptive Control + CBF (w/ EBR)"; J.A. Solano-Castellanos,
P.A. Fisher, A.M. Annaswamy, MECC 2025) and "An intuitive approach:
Error-based relaxation".  The slides give figures only; this module is the
project's reading:

* every agent is the seed's academic point mass (FMU ``point_mass``) under its
  own MRAC (:class:`~testbed.adaptive.mrac.MRACBlock`), tracking its slot of a
  formation (:class:`FormationReference`);
* every agent's reference passes through its own filter
  (:class:`FormationEBRFilter`), which keeps the agent's *reference model*
  ``d_safe`` away from every other agent's measured position, one
  relative-degree-2 barrier per neighbour ``j``,

      h_j = |p_m - q_j| - d_safe,   H_j = n . (v_m - w_j) + gamma_1 h_j,   n = (p_m - q_j) / |p_m - q_j|,

  (``p_m, v_m`` the reference model's position and velocity, ``q_j, w_j`` the
  neighbour's measured position and velocity, assumed unaccelerated: the
  filter is decentralised), with the EBR condition of the seed on each,

      H_j' >= -gamma(e_h,j) H_j,   gamma(e) = gamma_0 exp(-eps e) + gamma_min,   e_h,j = h_j(x_m) - h_j(x_p),

  where ``H_j'`` is taken along the reference model ``z_m' = A_m z_m + B_m (r -
  r_trim)`` and the neighbour's straight motion:
  ``H_j' = grad_p H . (v_m - w_j) + n . (A_m z_m + B_m (r - r_trim))_v``.  The
  reference solves ``min |r - r*|^2`` over these rows and the box ``R`` (exact
  active-set enumeration, :func:`~testbed.adaptive.reference_filters.base.project_polytope`).

The seed gives the EBR no guarantee ("an intuitive approach"); what it does
here is measured by the campaign.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from testbed.adaptive.design import MRACDesign
from testbed.adaptive.reference_filters.base import INACTIVE, project_polytope
from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.metrics.status import FilterStatus

__all__ = ["FormationEBRFilter", "FormationReference"]


class FormationReference(PythonBlock):
    """Slot references of ``n`` agents on a circle that rotates by ``turn`` at ``t_turn`` (a reconfiguration).

    Agent ``i`` sits at angle ``phi_i = phi0 + 2 pi i / n`` on a circle of
    radius ``radius`` around ``center``; from ``t_turn`` the slots move to
    ``phi_i + turn`` along straight lines (``turn = pi``: every agent to the
    opposite slot, all paths crossing at the centre) with a smooth
    ``(1 - cos)/2`` profile of duration ``duration``.  Outputs ``x1, y1, ..,
    xn, yn`` [m].

    Parameters
    ----------
    name : str
        Block name.
    n : int
        Number of agents.
    radius : float
        Circle radius [m].
    center : (float, float)
        Centre [m].
    phi0 : float
        Angle of agent 1 [rad].
    t_turn : float
        Start of the reconfiguration [s].
    duration : float
        Its duration [s].
    turn : float
        Rotation of the slots [rad].
    """

    def __init__(self, name: str, n: int = 4, radius: float = 2.0, center: tuple[float, float] = (0.0, 0.0),
                 phi0: float = 0.0, t_turn: float = 2.0, duration: float = 6.0, turn: float = math.pi, *,
                 step_size: float | None = None) -> None:
        n = int(n)
        if n < 2 or not (radius > 0 and duration > 0):
            raise ConfigurationError(f"block {name!r}: need n >= 2, radius > 0, duration > 0")
        outs = [(f"{c}{i + 1}", "m") for i in range(n) for c in ("x", "y")]
        super().__init__(name, [], outs, feedthrough=False, step_size=step_size)
        self.n, self.R, self.c = n, float(radius), (float(center[0]), float(center[1]))
        self.phi0, self.t0, self.T, self.turn = float(phi0), float(t_turn), float(duration), float(turn)

    def outputs_at(self, t, u):
        s = min(max((t - self.t0) / self.T, 0.0), 1.0)
        w = 0.5 * (1.0 - math.cos(math.pi * s))
        out = []
        for i in range(self.n):
            a = self.phi0 + 2.0 * math.pi * i / self.n
            b = a + self.turn
            x0, y0 = self.R * math.cos(a), self.R * math.sin(a)
            x1, y1 = self.R * math.cos(b), self.R * math.sin(b)
            out += [self.c[0] + x0 + w * (x1 - x0), self.c[1] + y0 + w * (y1 - y0)]
        return out


class FormationEBRFilter(PythonBlock):
    """Reference-level EBR filter of one agent against ``k`` neighbours (module docstring).

    Inputs ``r_star.x, r_star.y``, ``xm.<s>`` and ``xp.<s>`` (the agent's
    reference-model and plant states, ``s`` in ``x, y, vx, vy``), and
    ``nb<j>.x, nb<j>.y, nb<j>.vx, nb<j>.vy`` per neighbour.  Outputs ``u.x,
    u.y`` (the filtered reference), ``u_nom.x, u_nom.y``, ``status``, ``h``
    (least plant distance to a neighbour minus ``d_safe``), ``h_m`` (the same for
    the reference model), ``gamma`` (least EBR gain in use), ``solve_time``,
    ``track_err`` (``|p_p - r*|``).

    Parameters
    ----------
    name : str
        Block name.
    design : MRACDesign
        The agent's MRAC design (point-mass plant class: states x, y, vx, vy).
    neighbours : int
        Number of neighbours ``k``.
    d_safe : float
        Separation [m].
    gamma1 : float
        ``gamma_1`` of ``H = n . v_rel + gamma_1 h`` [1/s].
    gamma0, eps, gamma_min : float
        EBR gain ``gamma(e) = gamma0 exp(-eps e) + gamma_min``.
    r_bounds : sequence of (float, float), optional
        The box ``R`` per reference.
    bypass : bool
        Pass ``r*`` through (the barriers are still evaluated): adaptive control only.
    """

    def __init__(self, name: str, design: MRACDesign, *, neighbours: int, d_safe: float = 0.5, gamma1: float = 1.0,
                 gamma0: float = 2.0, eps: float = 5.0, gamma_min: float = 0.2,
                 r_bounds: Sequence[Sequence[float]] | None = None, bypass: bool = False,
                 step_size: float | None = None) -> None:
        pc = design.plant
        if tuple(pc.state_names) != ("x", "y", "vx", "vy") or design.p != 2:
            raise ConfigurationError(f"filter {name!r}: needs a planar agent with states x, y, vx, vy tracking x and "
                                     f"y, got {pc.state_names}")
        k = int(neighbours)
        if k < 1:
            raise ConfigurationError(f"filter {name!r}: neighbours must be >= 1, got {neighbours}")
        for what, v in (("d_safe", d_safe), ("gamma1", gamma1), ("gamma0", gamma0), ("gamma_min", gamma_min)):
            if not (v > 0 and math.isfinite(v)):
                raise ConfigurationError(f"filter {name!r}: {what} must be positive, got {v}")
        if not eps >= 0:
            raise ConfigurationError(f"filter {name!r}: eps must be >= 0, got {eps}")
        st = pc.state_names
        units = dict(zip(st, pc.state_units))
        ins = [Port("r_star.x", "m", float(design.r_trim[0])), Port("r_star.y", "m", float(design.r_trim[1]))]
        ins += [Port(f"xm.{s}", units[s], float(pc.x_trim[i])) for i, s in enumerate(st)]
        ins += [Port(f"xp.{s}", units[s], float(pc.x_trim[i])) for i, s in enumerate(st)]
        ins += [Port(f"nb{j + 1}.{s}", units[s], 0.0) for j in range(k) for s in st]
        outs = [Port("u.x", "m"), Port("u.y", "m"), Port("u_nom.x", "m"), Port("u_nom.y", "m"), Port("status"),
                Port("h", "m"), Port("h_m", "m"), Port("gamma", "1/s"), Port("solve_time", "s"),
                Port("track_err", "m")]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.k, self.d, self.g1 = k, float(d_safe), float(gamma1)
        self.g0, self.eps, self.gmin = float(gamma0), float(eps), float(gamma_min)
        self.bypass = bool(bypass)
        self._xbar = pc.x_trim.tolist()
        self._rbar = design.r_trim.tolist()
        self._Am = design.A_m.tolist()
        self._Bm = design.B_m.tolist()
        self._lo, self._hi = [-math.inf, -math.inf], [math.inf, math.inf]
        self._box = []
        if r_bounds is not None:
            rb = np.asarray(r_bounds, float).reshape(2, 2)
            if np.any(rb[:, 0] >= rb[:, 1]):
                raise ConfigurationError(f"filter {name!r}: r_bounds need lo < hi, got {r_bounds}")
            self._lo, self._hi = rb[:, 0].tolist(), rb[:, 1].tolist()
            self._box = [([1.0, 0.0], self._lo[0]), ([0.0, 1.0], self._lo[1]), ([-1.0, 0.0], -self._hi[0]),
                         ([0.0, -1.0], -self._hi[1])]
        self._counts = [0] * len(FilterStatus)

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """The box ``R`` (the parked-filter health check)."""
        return list(self._lo), list(self._hi)

    def _rows(self, u):
        xm, xp = u[2:6], u[6:10]
        zm = [xm[i] - self._xbar[i] for i in range(4)]
        # reference-model velocity rates without r: (A_m z_m - B_m r_trim) rows 2, 3; with r: + B_m r
        Am, Bm = self._Am, self._Bm
        acc0 = [sum(Am[i][j] * zm[j] for j in range(4)) - sum(Bm[i][c] * self._rbar[c] for c in range(2))
                for i in (2, 3)]
        rows, hm_min, hp_min, g_min = [], math.inf, math.inf, math.inf
        for j in range(self.k):
            q = u[10 + 4 * j: 14 + 4 * j]
            dx, dy = xm[0] - q[0], xm[1] - q[1]
            dist = max(math.hypot(dx, dy), 1e-9)
            nx, ny = dx / dist, dy / dist
            rvx, rvy = xm[2] - q[2], xm[3] - q[3]
            nv = nx * rvx + ny * rvy
            hm = dist - self.d
            H = nv + self.g1 * hm
            gpx = (rvx - nx * nv) / dist + self.g1 * nx
            gpy = (rvy - ny * nv) / dist + self.g1 * ny
            hp = math.hypot(xp[0] - q[0], xp[1] - q[1]) - self.d
            g = self.g0 * math.exp(min(-self.eps * (hm - hp), 50.0)) + self.gmin
            drift = gpx * rvx + gpy * rvy + nx * acc0[0] + ny * acc0[1]
            a = [nx * Bm[2][c] + ny * Bm[3][c] for c in range(2)]
            rows.append((a, -g * H - drift))
            hm_min, hp_min, g_min = min(hm_min, hm), min(hp_min, hp), min(g_min, g)
        return rows, hm_min, hp_min, g_min

    def _solve(self, u):
        t0 = time.perf_counter()
        rs = list(u[0:2])
        rows, hm, hp, g = self._rows(u)
        if self.bypass:
            r, st = rs, INACTIVE
        else:
            r, st = project_polytope(rs, rows + self._box)
        return r, st, hm, hp, g, time.perf_counter() - t0

    def outputs_at(self, t, u):
        r, st, hm, hp, g, dt = self._solve(u)
        err = math.hypot(u[6] - u[0], u[7] - u[1])
        return (r[0], r[1], u[0], u[1], st, hp, hm, g, dt, err)

    def update(self, t, h, u):
        self._counts[int(self._solve(u)[1])] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Simulation steps per status since :meth:`initialize`."""
        return {s.name.lower(): self._counts[int(s)] for s in FilterStatus}

    def initialize(self, t0: float) -> None:
        self._counts[:] = [0] * len(FilterStatus)
