"""Common part of the reference-level filters: ports, the model-level row, closed-form minimizers.

See :mod:`testbed.adaptive.reference_filters` for the forms and the port list.
The per-step code works on plain Python floats (the dimensions are 1 to 4):
nothing is built, no numpy array is created for the closed-form forms.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from testbed.adaptive.design import MRACDesign
from testbed.adaptive.reference_barriers import ReferenceBarrier
from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.metrics.status import FilterStatus
from testbed.native.cform import EngineInfo, attach_c_engine

__all__ = [
    "ReferenceFilter", "project_box_halfspace", "project_halfspace", "project_interval", "project_polytope",
    "project_two_halfspaces",
]

INACTIVE = float(FilterStatus.INACTIVE)
ACTIVE = float(FilterStatus.ACTIVE)
INFEASIBLE = float(FilterStatus.INFEASIBLE)
SOLVER_FAILURE = float(FilterStatus.SOLVER_FAILURE)
FALLBACK = float(FilterStatus.FALLBACK)
TINY = 1e-14
FEAS_TOL = 1e-9

Row = tuple[Sequence[float], float]  # a . r >= b


def names(prefix: str, items: Sequence[str]) -> list[str]:
    """``[prefix]`` for one item, else ``prefix.<item>`` for each.

    Parameters
    ----------
    prefix : str
        Port name stem.
    items : sequence of str
        The items (references, inputs).

    Returns
    -------
    list of str
    """
    return [prefix] if len(items) == 1 else [f"{prefix}.{n}" for n in items]


def positive(owner: str, what: str, v: float, *, zero_ok: bool = False) -> float:
    """``v`` as a float, checked finite and positive (or zero with ``zero_ok``).

    Parameters
    ----------
    owner, what : str
        Who and what, for the error message.
    v : float
        The value.
    zero_ok : bool
        Whether 0 is allowed.

    Returns
    -------
    float
    """
    v = float(v)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not zero_ok):
        raise ConfigurationError(f"{owner}: {what} must be {'>= 0' if zero_ok else '> 0'}, got {v}")
    return v


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    s = 0.0
    for x, y in zip(a, b):
        s += x * y
    return s


# ---------------------------------------------------------------------------
# closed-form minimizers of |r - r*|^2 over rows a . r >= b (and bounds)
# ---------------------------------------------------------------------------
def project_interval(rs: float, rows: Sequence[tuple[float, float]], lo: float = -math.inf,
                     hi: float = math.inf) -> tuple[float, float]:
    """Scalar ``r``: minimize ``(r - r*)^2`` s.t. ``a_i r >= b_i`` and ``lo <= r <= hi``.

    Returns ``(r, status)``.  Without a common point (``INFEASIBLE``) the
    bounds are kept (``r`` stays in the set ``R``) and ``r`` is the point of
    ``[lo, hi]`` closest to the rows' interval (to their midpoint when the
    rows contradict each other; ``r*`` clipped when a row has no authority).

    Parameters
    ----------
    rs : float
        The command ``r*``.
    rows : sequence of (float, float)
        Rows ``(a_i, b_i)`` of ``a_i r >= b_i``.
    lo, hi : float
        The bounds of ``r``.
    """
    low, high = lo, hi
    row_low, row_high = -math.inf, math.inf
    for a, b in rows:
        if a > TINY:
            q = b / a
            if q > row_low:
                row_low = q
        elif a < -TINY:
            q = b / a
            if q < row_high:
                row_high = q
        elif b > FEAS_TOL * (1.0 + abs(b)):  # 0 r >= b > 0: no authority
            return min(max(rs, lo), hi), INFEASIBLE
    low, high = max(low, row_low), min(high, row_high)
    if low > high + FEAS_TOL * (1.0 + abs(low)):
        target = min(max(rs, row_low), row_high) if row_low <= row_high else 0.5 * (row_low + row_high)
        return min(max(target, lo), hi), INFEASIBLE
    r = min(max(rs, low), high)
    return r, (INACTIVE if r == rs else ACTIVE)


def project_halfspace(rs: Sequence[float], a: Sequence[float], b: float) -> tuple[list[float], float]:
    """Minimize ``|r - r*|^2`` subject to ``a^T r >= b``: ``r = r* + max(0, b - a^T r*) a / |a|^2``.

    Parameters
    ----------
    rs : sequence of float
        The command ``r*``, shape (p,).
    a : sequence of float
        Row, shape (p,).
    b : float
        Right-hand side.
    """
    s = b - _dot(a, rs)
    if s <= 0.0:
        return list(rs), INACTIVE
    aa = _dot(a, a)
    if aa <= TINY:
        return list(rs), INFEASIBLE
    k = s / aa
    return [x + k * ai for x, ai in zip(rs, a)], ACTIVE


def project_box_halfspace(rs: Sequence[float], a: Sequence[float], b: float, lo: Sequence[float],
                          hi: Sequence[float]) -> tuple[list[float], float]:
    """Minimize ``|r - r*|^2`` subject to ``a^T r >= b`` and ``lo <= r <= hi`` (exact).

    The KKT conditions give ``r(mu) = clip(r* + mu a, lo, hi)`` with the
    smallest ``mu >= 0`` for which the row holds; ``a . r(mu)`` is
    non-decreasing and piecewise linear in ``mu``, so ``mu`` follows from its
    breakpoints.  Infeasible (``a . r(inf) < b``): ``r(inf)``, ``INFEASIBLE``.

    Parameters
    ----------
    rs : sequence of float
        The command ``r*``, shape (p,).
    a : sequence of float
        Row, shape (p,).
    b : float
        Right-hand side.
    lo, hi : sequence of float
        Bounds of ``r``, shape (p,) each.
    """
    p = len(rs)
    r0 = [min(max(rs[i], lo[i]), hi[i]) for i in range(p)]
    clipped = any(r0[i] != rs[i] for i in range(p))
    if _dot(a, r0) >= b:
        return r0, (ACTIVE if clipped else INACTIVE)
    # breakpoints where a component enters or leaves its box along r* + mu a
    bps = []
    for i in range(p):
        ai = a[i]
        if ai > TINY or ai < -TINY:
            for edge in (lo[i], hi[i]):
                m = (edge - rs[i]) / ai
                if m > 0.0 and math.isfinite(m):
                    bps.append(m)
    bps.sort()

    def at(mu: float) -> list[float]:
        return [min(max(rs[i] + mu * a[i], lo[i]), hi[i]) for i in range(p)]

    m0, f0 = 0.0, _dot(a, r0)
    for m1 in bps:
        f1 = _dot(a, at(m1))
        if f1 >= b:
            mu = m0 + (b - f0) * (m1 - m0) / (f1 - f0) if f1 > f0 else m1
            return at(mu), ACTIVE
        m0, f0 = m1, f1
    # past the last breakpoint every component that moves is at a bound: a . r(mu) is constant
    return (at(bps[-1]) if bps else r0), INFEASIBLE


def project_two_halfspaces(rs: Sequence[float], a1: Sequence[float], b1: float, a2: Sequence[float], b2: float
                           ) -> tuple[list[float], float]:
    """Minimize ``|r - r*|^2`` subject to ``a1^T r >= b1`` and ``a2^T r >= b2`` (the KKT cases in closed form).

    Parameters
    ----------
    rs : sequence of float
        The command ``r*``, shape (p,).
    a1, a2 : sequence of float
        Rows, shape (p,) each.
    b1, b2 : float
        Right-hand sides.
    """
    s1 = b1 - _dot(a1, rs)
    s2 = b2 - _dot(a2, rs)
    if s1 <= 0.0 and s2 <= 0.0:
        return list(rs), INACTIVE
    tol1 = FEAS_TOL * (1.0 + abs(b1))
    tol2 = FEAS_TOL * (1.0 + abs(b2))
    g11, g22, g12 = _dot(a1, a1), _dot(a2, a2), _dot(a1, a2)
    if s1 > 0.0 and g11 > TINY:
        k = s1 / g11
        r = [x + k * y for x, y in zip(rs, a1)]
        if b2 - _dot(a2, r) <= tol2:
            return r, ACTIVE
    if s2 > 0.0 and g22 > TINY:
        k = s2 / g22
        r = [x + k * y for x, y in zip(rs, a2)]
        if b1 - _dot(a1, r) <= tol1:
            return r, ACTIVE
    det = g11 * g22 - g12 * g12
    if det > 1e-12 * max(g11 * g22, TINY):
        l1 = (g22 * s1 - g12 * s2) / det
        l2 = (g11 * s2 - g12 * s1) / det
        if l1 >= -1e-12 and l2 >= -1e-12:
            return [x + l1 * y + l2 * w for x, y, w in zip(rs, a1, a2)], ACTIVE
    # no point satisfies both rows: satisfy the more violated one
    if s1 >= s2 and g11 > TINY:
        k = s1 / g11
        return [x + k * y for x, y in zip(rs, a1)], INFEASIBLE
    if g22 > TINY:
        k = s2 / g22
        return [x + k * y for x, y in zip(rs, a2)], INFEASIBLE
    return list(rs), INFEASIBLE


def _solve_small(G: list[list[float]], rhs: list[float]) -> list[float] | None:
    """Solve the k x k system ``G x = rhs`` (k <= 3, Gaussian elimination); None when singular."""
    k = len(rhs)
    M = [list(G[i]) + [rhs[i]] for i in range(k)]
    for c in range(k):
        piv = max(range(c, k), key=lambda i: abs(M[i][c]))
        if abs(M[piv][c]) <= 1e-12 * max(1.0, max(abs(M[i][i]) for i in range(k))):
            return None
        M[c], M[piv] = M[piv], M[c]
        for i in range(c + 1, k):
            f = M[i][c] / M[c][c]
            for j in range(c, k + 1):
                M[i][j] -= f * M[c][j]
    x = [0.0] * k
    for i in reversed(range(k)):
        x[i] = (M[i][k] - sum(M[i][j] * x[j] for j in range(i + 1, k))) / M[i][i]
    return x


def project_polytope(rs: Sequence[float], rows: Sequence[Row]) -> tuple[list[float], float]:
    """Minimize ``|r - r*|^2`` subject to ``a_i^T r >= b_i`` by enumerating active sets of size <= dim (exact).

    The problem is strictly convex, so the first active set whose KKT point is
    feasible with non-negative multipliers is the optimum.  Meant for the few
    rows of a reference filter with bounds (dimension 2 or 3, at most a dozen rows).
    No such set: the rows are infeasible; ``r*`` projected on the most violated row.

    Parameters
    ----------
    rs : sequence of float
        The command ``r*``, shape (p,).
    rows : sequence of (a, b)
        Rows ``a . r >= b``, ``a`` of shape (p,).
    """
    from itertools import combinations

    p = len(rs)
    viol = [b - _dot(a, rs) for a, b in rows]
    if all(v <= 0.0 for v in viol):
        return list(rs), INACTIVE
    tol = [FEAS_TOL * (1.0 + abs(b)) for _, b in rows]
    for k in range(1, min(p, len(rows)) + 1):
        for S in combinations(range(len(rows)), k):
            if all(viol[i] <= 0.0 for i in S):
                continue  # an active set holds at least one row violated by r*
            G = [[_dot(rows[i][0], rows[j][0]) for j in S] for i in S]
            lam = _solve_small(G, [viol[i] for i in S])
            if lam is None or min(lam) < -1e-12:
                continue
            r = list(rs)
            for li, i in zip(lam, S):
                a = rows[i][0]
                for c in range(p):
                    r[c] += li * a[c]
            if all(b - _dot(a, r) <= t for (a, b), t in zip(rows, tol)):
                return r, ACTIVE
    j = max(range(len(rows)), key=lambda i: viol[i])
    r, _ = project_halfspace(rs, rows[j][0], rows[j][1])
    return r, INFEASIBLE


def mrac_inputs(design: MRACDesign) -> list[Port]:
    """Ports for the MRAC's current control parts: ``u_fb`` / ``u_fb.<i>`` and ``theta_r.<r>.<i>``.

    Parameters
    ----------
    design : MRACDesign
        The adaptive controller's design.

    Returns
    -------
    list of Port
    """
    pc = design.plant
    ports = [Port(nm, u, 0.0, "MRAC r-independent control part") for nm, u in
             zip(names("u_fb", pc.input_names), pc.input_units)]
    ports += [Port(f"theta_r.{r}.{i}", "", float(design.theta_r0[a, b]), "MRAC reference-gain estimate")
              for a, r in enumerate(design.reference_names) for b, i in enumerate(pc.input_names)]
    return ports


# ---------------------------------------------------------------------------
# base block
# ---------------------------------------------------------------------------
class ReferenceFilter(PythonBlock):
    """Base of the reference-level filters.

    Parameters
    ----------
    name : str
        Block name.
    design : MRACDesign
        The adaptive controller's design (reference model, plant class, ``P``).
    barrier : ReferenceBarrier
        The barrier and its chain (:mod:`testbed.adaptive.reference_barriers`).
    gamma : float
        Class-K gain of the last level, ``alpha(H) = gamma H``, 1/s.
    r_bounds : sequence, optional
        The set ``R`` of admissible references: ``(lo, hi)`` for one reference,
        ``[(lo, hi), ...]`` (one pair per reference) otherwise, in the references' units.
    step_size : float, optional
        The block's own step, s.

    Notes
    -----
    Subclasses with one or two affine rows implement :meth:`rows`; the others
    override :meth:`solve`.  :meth:`constraint_residual` evaluates a form's
    constraint at given inputs and reference (``>= 0`` when it holds).
    """

    form = ""
    extra_outputs: tuple[str, ...] = ()

    def __init__(self, name: str, design: MRACDesign, barrier: ReferenceBarrier, *, gamma: float = 1.0,
                 r_bounds: Sequence | None = None, step_size: float | None = None) -> None:
        pc = design.plant
        self.design, self.barrier = design, barrier
        self.n, self.p, self.m = pc.n, design.p, pc.m
        self.gamma0 = positive(f"filter {name!r}", "gamma", gamma)
        refs = design.reference_names
        ref_units = [pc.state_units[pc.state_names.index(s)] for s in refs]
        inputs = [Port(nm, u, float(design.r_trim[i]), "command r*")
                  for i, (nm, u) in enumerate(zip(names("r_star", refs), ref_units))]
        inputs += [Port(f"xm.{s}", u, float(pc.x_trim[i]), "reference-model state")
                   for i, (s, u) in enumerate(zip(pc.state_names, pc.state_units))]
        inputs += [Port(f"xp.{s}", u, float(pc.x_trim[i]), "plant state")
                   for i, (s, u) in enumerate(zip(pc.state_names, pc.state_units))]
        inputs += mrac_inputs(design)  # every form has them, so that one wiring serves a sweep over forms
        outputs = [Port(nm, u, description="filtered reference r") for nm, u in zip(names("u", refs), ref_units)]
        outputs += [Port(nm, u, description="command r*") for nm, u in zip(names("u_nom", refs), ref_units)]
        hu = getattr(barrier, "unit", "")
        d = int(getattr(barrier, "relative_degree", 1))

        def per_s(k: int) -> str:
            return hu if not hu or k == 0 else (f"{hu}/s" if k == 1 else f"{hu}/s{k}")
        outputs += [Port("status", description="FilterStatus code"), Port("h", per_s(0), description="h(x_p)"),
                    Port("h_m", per_s(0), description="h(x_m)"),
                    Port("H_p", per_s(d - 1), description="psi_{d-1}(x_p)"),
                    Port("H_m", per_s(d - 1), description="psi_{d-1}(x_m)"),
                    Port("buffer", per_s(d), description="Delta"),
                    Port("gamma", unit="1/s"), Port("solve_time", unit="s"),
                    Port("track_err", description="|C x_p - r*|")]
        outputs += [Port(nm) for nm in self.extra_outputs]
        super().__init__(name, inputs, outputs, feedthrough=True, step_size=step_size)
        self.r_bounds = None
        if r_bounds is not None:
            rb = np.asarray(r_bounds, float).reshape(-1, 2) if self.p > 1 or np.ndim(r_bounds) == 2 else \
                np.asarray(r_bounds, float).reshape(1, 2)
            if rb.shape != (self.p, 2) or np.any(rb[:, 0] >= rb[:, 1]):
                raise ConfigurationError(f"filter {name!r}: r_bounds must be {self.p} pair(s) (lo, hi) with lo < hi, "
                                         f"got {r_bounds!r}")
            self.r_bounds = rb
            self._lo, self._hi = rb[:, 0].tolist(), rb[:, 1].tolist()
            eye = np.eye(self.p)
            self._box_rows = [(eye[i].tolist(), self._lo[i]) for i in range(self.p)] + \
                             [((-eye[i]).tolist(), -self._hi[i]) for i in range(self.p)]
        else:
            self._lo, self._hi = [-math.inf] * self.p, [math.inf] * self.p
        self._idx_tracked = [int(np.flatnonzero(design.C[i])[0]) for i in range(self.p)]
        self._perf = time.perf_counter
        #: the engine that runs :meth:`outputs_at` (:meth:`use_c_engine`); Python until asked
        self.engine = EngineInfo("python", "compiled=False")

    # -- engine ----------------------------------------------------------------
    def c_form(self, *, step_size: float | None = None):
        """The :class:`~testbed.native.cform.CForm` of this filter alone (:mod:`testbed.adaptive.cform`).

        Parameters
        ----------
        step_size : float, optional
            The export's communication step [s].

        Returns
        -------
        CForm
        """
        from testbed.adaptive.cform import reference_form

        return reference_form(self)

    def c_form_with(self, controller):
        """The C form of ``controller`` (the :class:`~testbed.adaptive.mrac.MRACBlock` this filter feeds) and this
        filter as one block (:func:`testbed.adaptive.cform.adaptive_form`).

        Parameters
        ----------
        controller : MRACBlock
            The adaptive controller.

        Returns
        -------
        CForm
        """
        from testbed.adaptive.cform import adaptive_form

        return adaptive_form(controller, self)

    def use_c_engine(self, compiled: bool | str = "auto") -> EngineInfo:
        """Run :meth:`outputs_at` / :meth:`update` on the filter's C form (``compiled``: True, False, "auto").

        The C repeats this class's arithmetic (the robust form solves its SOCP with the project's
        interior-point solver instead of clarabel); :attr:`engine` says which engine runs and why.

        Parameters
        ----------
        compiled : bool or "auto"
            True requires the C engine, False keeps Python, "auto" uses C when a compiler is available.

        Returns
        -------
        EngineInfo
        """
        self.engine = attach_c_engine(self, self.c_form, compiled, f"reference filter {self.name!r}")
        return self.engine

    def initialize(self, t0: float) -> None:
        reset = getattr(self, "_c_reset", None)
        if reset is not None:
            reset()

    def describe(self) -> str:
        return f"{type(self).__name__} {self.name!r} ({self.form}; {self.barrier.description})"

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """The box ``R`` of admissible references (the parked-filter health check), in output order."""
        return list(self._lo), list(self._hi)

    # -- pieces ----------------------------------------------------------------
    def split(self, u: Sequence[float]):
        """``(r*, x_m, x_p)`` slices of the input list.

        Parameters
        ----------
        u : sequence of float
            The block's inputs: ``r*`` (p), ``x_m`` (n), ``x_p`` (n), then the form's extra inputs.

        Returns
        -------
        tuple of sequence of float
        """
        p, n = self.p, self.n
        return u[:p], u[p:p + n], u[p + n:p + 2 * n]

    def model_row(self, xm: Sequence[float], gamma: float, delta: float) -> tuple[float, float, Sequence[float], float]:
        """``(h_m, H_m, a, b)``: condition (C) at ``x_m`` as the row ``a . r >= b``.

        Parameters
        ----------
        xm : sequence of float, shape (n,)
            Reference-model state.
        gamma : float
            Class-K gain of the last level [1/s].
        delta : float
            The form's tightening of the row (buffer), in the row's unit.

        Returns
        -------
        tuple
            ``h_m``, ``H_m`` (floats), ``a`` (p,) and ``b`` (float).
        """
        hm, Hm, a, drift = self.barrier.terms(xm)
        return hm, Hm, a, delta - gamma * Hm - drift

    def project(self, rs: Sequence[float], rows: Sequence[Row]) -> tuple[list[float], float]:
        """Closed-form minimizer of ``|r - r*|^2`` over one or two rows and the bounds ``R``.

        Parameters
        ----------
        rs : sequence of float, shape (p,)
            The command ``r*``.
        rows : sequence of (a, b)
            Rows ``a . r >= b``, ``a`` of shape (p,).

        Returns
        -------
        tuple
            ``r`` (list of p floats) and the status code.
        """
        if self.p == 1:
            r, st = project_interval(rs[0], [(a[0], b) for a, b in rows], self._lo[0], self._hi[0])
            return [r], st
        if len(rows) == 1:
            a, b = rows[0]
            if self.r_bounds is not None:
                return project_box_halfspace(rs, a, b, self._lo, self._hi)
            return project_halfspace(rs, a, b)
        if self.r_bounds is not None:
            return project_polytope(rs, list(rows) + self._box_rows)
        (a1, b1), (a2, b2) = rows
        return project_two_halfspaces(rs, a1, b1, a2, b2)

    # -- per step ----------------------------------------------------------------
    def rows(self, u: Sequence[float]):  # pragma: no cover - abstract
        """``(rows, (h_m, H_m, h_p, H_p), buffer, gamma, extra)`` of the form at inputs ``u`` (no state change).

        Parameters
        ----------
        u : sequence of float
            The block's inputs: ``r*`` (p), ``x_m`` (n), ``x_p`` (n), then the form's extra inputs.

        Returns
        -------
        tuple
        """
        raise NotImplementedError

    def solve(self, t: float, u: Sequence[float]):
        """``(r, status, buffer, gamma, (h_m, H_m, h_p, H_p), extra)``.

        Parameters
        ----------
        t : float
            Time [s].
        u : sequence of float
            The block's inputs: ``r*`` (p), ``x_m`` (n), ``x_p`` (n), then the form's extra inputs.

        Returns
        -------
        tuple
        """
        rows, hs, buffer, gamma, extra = self.rows(u)
        r, st = self.project(u[:self.p], rows)
        return r, st, buffer, gamma, hs, extra

    def outputs_at(self, t: float, u: list[float]) -> list[float]:
        t0 = self._perf()
        r, st, buffer, gamma, (hm, Hm, hp, Hp), extra = self.solve(t, u)
        dt = self._perf() - t0
        p, n = self.p, self.n
        k0 = p + n
        err = 0.0
        for i, j in enumerate(self._idx_tracked):
            d = u[k0 + j] - u[i]
            err += d * d
        out = list(r)
        out += u[:p]
        out += [st, hp, hm, Hp, Hm, buffer, gamma, dt, math.sqrt(err)]
        out += extra
        return out

    def constraint_residual(self, u: Sequence[float], r: Sequence[float]) -> float:
        """Smallest residual ``a . r - b`` of this form's rows at inputs ``u`` (``>= 0``: the constraint holds).

        Parameters
        ----------
        u : sequence of float
            The block's inputs: ``r*`` (p), ``x_m`` (n), ``x_p`` (n), then the form's extra inputs.
        r : sequence of float, shape (p,)
            A reference.

        Returns
        -------
        float
        """
        rows = self.rows(list(u))[0]
        return min(_dot(a, r) - b for a, b in rows)
