"""Adaptive CBFs for time-varying input bounds: PACBF and RACBF (relative degree 2).

Source: Xiao, Cassandras, Belta, *Safety-critical optimal control for
autonomous systems* (survey, seed
``safety-critical-optimal-control-survey-xiao-cassandras-belta``),
Section 3.3 "Adaptive CBFs" (eqs. 11-17, Definition 3.4, Theorem 3.5,
Remark 3.6), for a constraint ``b(x) >= 0`` of relative degree 2 on
``x' = f(x) + g(x) u`` with input bounds that may change in time.

Why: a high-order CBF with fixed class-K gains (survey eqs. 6, 8) demands,
near the boundary, a particular input; when the bound shrinks (less braking
available) that demand can leave the box and the QP is infeasible (end of
Section 3.1, "myopic").

PACBF (parameter-adaptive CBF, eqs. 11-16) with linear ``alpha_i``:
the penalties become time-varying ``p_1(t), p_2(t) >= 0``, ::

    psi_1 = b' + p_1 b,        psi_2 = psi_1' + p_2 psi_1 >= 0,

with auxiliary dynamics ``p_1' = nu_1`` (eq. 13 with ``F_1 = 0``, ``G_1 = 1``)
and ``p_2`` a decision variable (it is not differentiated).  Since
``psi_1' = L_f^2 b + L_g L_f b u + nu_1 b + p_1 L_f b``, the PACBF row of
eq. 16/17 is affine in the decision vector ``(u, nu_1, p_2)``::

    L_g L_f b u + b nu_1 + psi_1 p_2 >= -(L_f^2 b + p_1 L_f b).

``p_1`` is itself kept non-negative by a first-order CBF on the auxiliary
system (eq. 15: ``nu_1 + k_p p_1 >= 0``), ``p_2 >= 0`` is a bound, and a CLF
``V = (p_1 - p_1*)^2`` with slack drives ``p_1`` back to its nominal value
(the stabilisation of the penalties mentioned after Remark 3.6).  Cost:
``W_u |u - u_nom|^2 + W_nu nu_1^2 + W_p (p_2 - p_2*)^2 + rho delta^2``.
``nu_1`` has no bound (Remark 3.6), so while ``b > 0`` the PACBF row can
always be met: the QP is feasible for any input box; forward invariance of
``b >= 0`` follows from ``psi_1 >= 0`` with a finite ``p_1`` (Theorem 3.5).

RACBF (relaxation-adaptive CBF).  The survey names it as the simpler form
of the same reference but gives no equations; this module uses the
following reading, stated as an assumption: a relaxation ``r(t) >= 0`` with
``r' = nu`` is subtracted in the first function, ::

    psi_1 = b' + k_1 b - r,    psi_2 = psi_1' + k_2 psi_1 >= 0,

so ``psi_1 >= 0`` still implies ``b' + k_1 b >= r >= 0`` (safety), while the
row ``L_g L_f b u - nu >= -(L_f^2 b + k_1 L_f b + k_2 psi_1)`` can be relaxed
by drawing the reservoir down (``nu < 0``) within its own CBF
``nu + k_r r >= 0``; a CLF ``(r - r*)^2`` refills it.  Unlike the PACBF, its
relaxation is bounded by ``k_r r``, so it can still become infeasible.

Both are solved with the filter helper's :class:`~testbed.filters.SafetyFilter`
on an augmented design model (state ``(x, p_1)`` or ``(x, r)``, inputs
``(u, nu_1, p_2)`` or ``(u, nu)``); time-varying input bounds are rows whose
bound is a model parameter (an input port of the block, for example the
plant's current braking limit).  :class:`AdaptiveFilterBlock` holds and
integrates the auxiliary state.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.barriers import CLF, DesignModel, Linear, ZeroingCBF
from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.barriers.lie import is_identically_zero, lie_f, lie_g
from testbed.core.errors import ConfigurationError
from testbed.filters import Backup, SafetyFilter

__all__ = ["AffineRow", "PACBF", "RACBF", "hocbf_filter"]


class AffineRow(Barrier):
    """A constraint row ``a(x, p)^T u >= b(x, p)`` given directly (bounds with a parameter, custom rows).

    Parameters
    ----------
    a : callable
        ``a(model) -> SX (1, m)``.
    b : callable
        ``b(model) -> SX`` scalar.
    logs : dict of str to callable, optional
        Logged values, ``name -> fn(model) -> SX``.
    name : str
    """

    kind = "affine"

    def __init__(self, a, b, *, logs: dict | None = None, name: str = "row") -> None:
        super().__init__(name)
        self.a, self.b, self.logs = a, b, dict(logs or {})

    def build(self, model: DesignModel) -> BuiltBarrier:
        a = ca.densify(ca.SX(self.a(model))).reshape((1, model.m))
        b = ca.SX(self.b(model))
        names = list(self.logs)
        vals = [ca.SX(fn(model)) for fn in self.logs.values()]
        return self._finish(model, "affine", 0, a, b, names, vals)


def _check_degree2(model: DesignModel, b: ca.SX, what: str) -> None:
    if not is_identically_zero(model, b):
        raise ConfigurationError(f"{what}: b must have relative degree 2, but L_g b is not identically zero")
    if is_identically_zero(model, lie_f(model, b)):
        raise ConfigurationError(f"{what}: b must have relative degree 2, but L_g L_f b is identically zero")


def _lower_rows(n_base_inputs: int, lower: Sequence, prefix: str) -> list[Barrier]:
    rows = []
    for j, lo in enumerate(lower):
        if lo is None:
            continue

        def a_fn(model, j=j):
            a = ca.SX.zeros(1, model.m)
            a[0, j] = 1.0
            return a

        def b_fn(model, lo=lo):
            return model.expr(lo, f"{prefix} lower bound") if callable(lo) else ca.SX(float(lo))
        rows.append(AffineRow(a_fn, b_fn, name=f"{prefix}{j}_min"))
    return rows


class _AugmentedBase:
    """Shared construction of the adaptive filters (augmented model, weights, names)."""

    kind = "adaptive"

    def _augment(self, base: DesignModel, aux_name: str, extra_inputs: list[str], g_aux: list[float],
                 u_max_extra, u_min_extra, name: str) -> DesignModel:
        n, m, k = base.n, base.m, base.k
        aux = ca.SX.sym(aux_name)
        x = ca.vertcat(base.x, aux)
        f = ca.vertcat(base.f, 0.0)
        ne = len(extra_inputs)
        g = ca.SX.zeros(n + 1, m + ne)
        g[:n, :m] = base.g
        for j, val in enumerate(g_aux):
            g[n, m + j] = val
        lo, hi = list(base.u_min) + list(u_min_extra), list(base.u_max) + list(u_max_extra)
        box_lo, box_hi = base.sample_box
        return DesignModel(x, f, g, p=base.p if k else None, param_values=base.param_values if k else None,
                           state_names=list(base.state_names) + [aux_name],
                           input_names=list(base.input_names) + extra_inputs,
                           param_names=list(base.param_names) if k else None,
                           state_units=list(base.state_units) + [""], input_units=list(base.input_units) + [""] * ne,
                           param_units=list(base.param_units) if k else None, u_min=lo, u_max=hi,
                           sample_box=(list(box_lo) + [0.0], list(box_hi) + [10.0]), name=name)


class PACBF(_AugmentedBase):
    """Parameter-adaptive CBF filter of a relative-degree-2 constraint (survey Section 3.3, Def. 3.4).

    Parameters
    ----------
    model : DesignModel
        Base control-affine model (its parameters become input ports; a
        time-varying bound is one of them).
    b : callable or casadi.SX
        The constraint ``b(x, p) >= 0`` (relative degree 2, checked).
    p1_star, p2_star : float
        Nominal penalties [1/s] (the CLF target of ``p_1``, the cost target of
        ``p_2``); ``p_1(0) = p1_star``.
    k_p : float
        Gain of the CBF ``nu_1 + k_p p_1 >= 0`` keeping ``p_1 >= 0`` [1/s].
    clf_rate, clf_penalty : float
        CLF ``V = (p_1 - p1_star)^2``: rate [1/s] and slack penalty.
    weight_u : float or sequence
        ``W_u`` (diagonal, per base input).
    weight_nu, weight_p2 : float
        ``W_nu`` on ``nu_1^2``, ``W_p`` on ``(p_2 - p2_star)^2``.
    u_lower : sequence of (float, callable or None), optional
        Extra lower-bound rows per base input, ``u_j >= lower_j(x, p)``
        (``callable(model) -> SX``; for time-varying bounds).
    compiled : {"auto", True, False}
    name : str
    h_unit : str
        Unit of ``b`` (block outputs ``h`` and, per second, ``psi1``).

    Attributes
    ----------
    filter : SafetyFilter
        The QP on the augmented model ``(x, p1)``, inputs ``(u, nu1, p2)``.
    aux_name, aux_init : str, float
        The auxiliary state ``"p1"`` and its initial value.
    aux_rate_input : str
        ``"nu1"``, the input that drives it (``p1' = nu1``).
    nominal_extra : list of float
        Nominal values of the extra inputs ``(nu1, p2)``: ``(0, p2_star)``.
    """

    def __init__(self, model: DesignModel, b, *, p1_star: float = 1.0, p2_star: float = 1.0, k_p: float = 1.0,
                 clf_rate: float = 1.0, clf_penalty: float = 1.0, weight_u=1.0, weight_nu: float = 1.0,
                 weight_p2: float = 1.0, u_lower: Sequence | None = None, compiled: bool | str = "auto",
                 name: str = "pacbf", h_unit: str = "") -> None:
        what = f"PACBF {name!r}"
        bexpr = model.expr(b, what)
        _check_degree2(model, bexpr, what)
        for nm, v in (("p1_star", p1_star), ("p2_star", p2_star), ("k_p", k_p)):
            if not (v > 0 and np.isfinite(v)):
                raise ConfigurationError(f"{what}: {nm} must be positive, got {v}")
        self.base, self.name = model, name
        aug = self._augment(model, "p1", ["nu1", "p2"], [1.0, 0.0], [np.inf, np.inf], [-np.inf, 0.0],
                            f"{model.name}_pacbf")
        m = model.m
        Lfb_base = lie_f(model, bexpr)
        b_aug = ca.substitute(bexpr, model.x, aug.x[: model.n])

        def psi1(mm):
            return ca.substitute(Lfb_base, model.x, mm.x[: model.n]) + mm["p1"] * b_aug

        def row_a(mm):
            lg = lie_g(mm, psi1(mm))  # (L_g L_f b, b, 0): nu1 enters through p1' = nu1
            a = ca.SX(lg)
            a[0, m + 1] = psi1(mm)  # p2 psi1
            return a

        def row_b(mm):
            return -lie_f(mm, psi1(mm))

        rows: list[Barrier] = [AffineRow(row_a, row_b, logs={"h": lambda mm: b_aug, "psi1": psi1}, name="pacbf"),
                               ZeroingCBF(lambda mm: mm["p1"], Linear(k_p), name="p1_pos")]
        rows += _lower_rows(m, u_lower or [None] * m, "u")
        clf = CLF(lambda mm: (mm["p1"] - p1_star) ** 2, clf_rate, penalty=clf_penalty, name="p1_clf")
        wu = np.broadcast_to(np.asarray(weight_u, float), (m,))
        weight = np.concatenate([wu, [weight_nu, weight_p2]])
        self.filter = SafetyFilter(aug, rows, clf=[clf], weight=weight, compiled=compiled, name=name)
        self.aux_name, self.aux_init, self.aux_rate_input = "p1", float(p1_star), "nu1"
        self.nominal_extra = [0.0, float(p2_star)]
        self.h_log, self.extra_logs = "pacbf.h", ["pacbf.psi1"]
        self.h_unit = h_unit


class RACBF(_AugmentedBase):
    """Relaxation-adaptive CBF filter of a relative-degree-2 constraint (see the module docstring).

    Parameters
    ----------
    model : DesignModel
    b : callable or casadi.SX
        Constraint, relative degree 2.
    k1, k2 : float
        Class-K gains of ``psi_1 = b' + k1 b - r`` and ``psi_1' + k2 psi_1 >= 0`` [1/s].
    r_star : float
        Nominal (and initial) relaxation reservoir ``r`` [units of ``b'``].
    k_r : float
        Gain of the CBF ``nu + k_r r >= 0`` keeping ``r >= 0`` [1/s].
    clf_rate, clf_penalty : float
        CLF ``(r - r_star)^2``.
    weight_u : float or sequence
    weight_nu : float
    u_lower : sequence, optional
        As for :class:`PACBF`.
    compiled : {"auto", True, False}
    name : str
    h_unit : str
        Unit of ``b``.
    """

    def __init__(self, model: DesignModel, b, *, k1: float = 1.0, k2: float = 1.0, r_star: float = 1.0,
                 k_r: float = 1.0, clf_rate: float = 1.0, clf_penalty: float = 1.0, weight_u=1.0,
                 weight_nu: float = 1.0, u_lower: Sequence | None = None, compiled: bool | str = "auto",
                 name: str = "racbf", h_unit: str = "") -> None:
        what = f"RACBF {name!r}"
        bexpr = model.expr(b, what)
        _check_degree2(model, bexpr, what)
        for nm, v in (("k1", k1), ("k2", k2), ("r_star", r_star), ("k_r", k_r)):
            if not (v > 0 and np.isfinite(v)):
                raise ConfigurationError(f"{what}: {nm} must be positive, got {v}")
        self.base, self.name = model, name
        aug = self._augment(model, "r", ["nu"], [1.0], [np.inf], [-np.inf], f"{model.name}_racbf")
        m = model.m
        Lfb_base = lie_f(model, bexpr)
        b_aug = ca.substitute(bexpr, model.x, aug.x[: model.n])

        def psi1(mm):
            return ca.substitute(Lfb_base, model.x, mm.x[: model.n]) + k1 * b_aug - mm["r"]

        def row_a(mm):
            return lie_g(mm, psi1(mm))

        def row_b(mm):
            return -(lie_f(mm, psi1(mm)) + k2 * psi1(mm))

        rows: list[Barrier] = [AffineRow(row_a, row_b, logs={"h": lambda mm: b_aug, "psi1": psi1}, name="racbf"),
                               ZeroingCBF(lambda mm: mm["r"], Linear(k_r), name="r_pos")]
        rows += _lower_rows(m, u_lower or [None] * m, "u")
        clf = CLF(lambda mm: (mm["r"] - r_star) ** 2, clf_rate, penalty=clf_penalty, name="r_clf")
        wu = np.broadcast_to(np.asarray(weight_u, float), (m,))
        weight = np.concatenate([wu, [weight_nu]])
        self.filter = SafetyFilter(aug, rows, clf=[clf], weight=weight, compiled=compiled, name=name)
        self.aux_name, self.aux_init, self.aux_rate_input = "r", float(r_star), "nu"
        self.nominal_extra = [0.0]
        self.h_log, self.extra_logs = "racbf.h", ["racbf.psi1"]
        self.h_unit = h_unit


def hocbf_filter(model: DesignModel, b, *, k1: float = 1.0, k2: float = 1.0, weight_u=1.0,
                 u_lower: Sequence | None = None, backup=None, backup_expr=None, compiled: bool | str = "auto",
                 name: str = "hocbf", h_unit: str = "") -> SafetyFilter:
    """The fixed-parameter HOCBF comparison (survey eqs. 6, 8 with ``alpha_i(s) = k_i s``).

    Same time-varying bound rows as the adaptive filters.  ``backup``:
    ``controller(x, p, u_nom) -> u`` applied on infeasible steps
    (:class:`~testbed.filters.Backup`; default the slack policy); ``backup_expr``: the same as an
    expression ``fn(model) -> SX`` (generated to C, exportable).

    Parameters
    ----------
    model : DesignModel
        Control-affine design model.
    b : callable or casadi.SX
        The constraint ``b(x, p) >= 0``, relative degree 2.
    k1, k2 : float
        Class-K gains ``alpha_i(s) = k_i s`` [1/s].
    weight_u : float or sequence of float
        Diagonal QP weight per input.
    u_lower : sequence of (float, callable or None), optional
        Extra lower-bound rows per input, ``u_j >= lower_j(x, p)`` (as for :class:`PACBF`).
    backup : callable, optional
        ``controller(x, p, u_nom) -> u`` applied on infeasible steps.
    backup_expr : callable, optional
        The backup as an expression ``fn(model) -> SX`` (used when ``backup`` is None).
    compiled : {"auto", True, False}
        Build the QP's C engine.
    name : str
        Name of the filter.
    h_unit : str
        Unit of ``b`` (logged barrier value).

    Returns
    -------
    SafetyFilter
    """
    rows: list[Barrier] = [ZeroingCBF(b, [Linear(k1), Linear(k2)], name="hocbf", relative_degree=2)]
    rows += _lower_rows(model.m, u_lower or [None] * model.m, "u")
    policy = Backup(backup) if backup is not None else (Backup(expr=backup_expr) if backup_expr is not None
                                                        else None)
    return SafetyFilter(model, rows, weight=np.broadcast_to(np.asarray(weight_u, float), (model.m,)).copy(),
                        policy=policy, compiled=compiled, name=name, h_units={"hocbf": h_unit} if h_unit else None)
