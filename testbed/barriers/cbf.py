"""Zeroing CBFs and HOCBFs, exponential CBFs, reciprocal CBFs and CLFs.

Conventions: the safe set is ``C = {x : h(x) >= 0}``; the design model is
``x' = f + g u`` (:class:`~testbed.barriers.model.DesignModel`); every
constraint becomes rows ``a . u >= b`` (:mod:`testbed.barriers.base`).

Zeroing CBF and HOCBF (Xiao, Cassandras & Belta survey, eqs. 3, 6 and 8;
Autenrieb et al. slides, "HOCBF" and the missile alpha limit).  With ``r`` the
relative degree of ``h``, found automatically,

    psi_0 = h,   psi_i = L_f psi_{i-1} + alpha_i(psi_{i-1}),   i = 1 .. r-1,

(each ``psi_i`` depends on the state only, because ``L_g psi_{i-1} = 0`` for
``i < r``), and the constraint is ``psi_r >= 0``, i.e.

    L_f psi_{r-1} + L_g psi_{r-1} u + alpha_r(psi_{r-1}) >= 0,

with exact symbolic Lie derivatives, so the terms ``S(b)`` of the survey's
eq. (8) are included automatically.  ``r = 1`` is the ordinary zeroing CBF.
Forward invariance of ``C_1 ∩ ... ∩ C_r`` (``C_i = {psi_{i-1} >= 0}``) holds
when the initial state is in all of them (survey, Thm. 3.2).

Exponential CBF (Nguyen & Sreenath, cited by Maiani et al. and the survey):
``L_f^r h + L_g L_f^{r-1} h u + K eta >= 0`` with ``eta = (h, L_f h, ...,
L_f^{r-1} h)``; gains from poles ``-p_i`` of ``s^r + K_{r-1} s^{r-1} + ... + K_0``.
It equals the HOCBF with linear ``alpha_i(s) = p_i s``.

Reciprocal CBF (Ames, Grizzle & Tabuada 2014, as recalled by Maiani et al.,
eqs. 7-10): ``B = 1/h`` (or ``B = -ln(h / (1 + h))``), unbounded at the
boundary, with the condition ``B' <= alpha(1/B)`` (``gamma / B`` for a linear
``alpha``).  Defined only in the interior ``h > 0``; relative degree 1.

CLF (survey, eqs. 4-5): ``L_f V + L_g V u + c V <= delta`` with a free slack
``delta`` penalised by ``penalty * delta**2`` in the filter cost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.barriers.classk import ClassK, as_class_k
from testbed.barriers.compose import smooth_min
from testbed.barriers.lie import is_identically_zero, lie_f, lie_g, relative_degree
from testbed.barriers.model import DesignModel
from testbed.core.errors import ConfigurationError


def _resolve_h(model: DesignModel, h, kappa: float | None, what: str) -> ca.SX:
    if isinstance(h, (list, tuple)):
        if kappa is None:
            raise ConfigurationError(f"{what}: several functions h_i need a smooth-min sharpness kappa")
        return smooth_min([model.expr(hi, what) for hi in h], kappa)
    return model.expr(h, what)


def _check_degree(model: DesignModel, h: ca.SX, r: int, what: str) -> None:
    phi = h
    for k in range(r - 1):
        if not is_identically_zero(model, phi):
            raise ConfigurationError(
                f"{what}: relative degree {r} was requested but L_g L_f^{k} h is not identically zero "
                f"(the relative degree is {k + 1})"
            )
        phi = lie_f(model, phi)
    if is_identically_zero(model, phi):
        raise ConfigurationError(
            f"{what}: relative degree {r} was requested but L_g L_f^{r - 1} h is identically zero"
        )


class ZeroingCBF(Barrier):
    """Zeroing control barrier function, high order when needed (HOCBF).

    Parameters
    ----------
    h : casadi.SX, callable or sequence
        The safety function, ``h(x, p) >= 0`` on the safe set: an SX
        expression in the model symbols, or ``callable(model)``.  A sequence
        of functions is composed by :func:`~testbed.barriers.compose.smooth_min`
        with sharpness ``kappa``.
    alpha : ClassK, float or sequence
        Class-K function(s) ``alpha_1 .. alpha_r``.  One value is used for all
        levels; a number means ``Linear(gamma)``.  ``alpha_i`` (``i < r``) must
        be ``r - i`` times differentiable.
    name : str
        Barrier name.
    relative_degree : int, optional
        Checked against the model when given; found automatically otherwise.
    kappa : float, optional
        Smooth-min sharpness for a sequence ``h``.

    Notes
    -----
    Logged values: ``h`` and ``psi1 .. psi{r-1}``.  Equations in the module
    docstring (survey eqs. 6, 8).
    """

    kind = "zeroing"

    def __init__(self, h, alpha: ClassK | float | Sequence = 1.0, *, name: str = "cbf",
                 relative_degree: int | None = None, kappa: float | None = None) -> None:
        super().__init__(name)
        self.h, self.alpha, self.kappa = h, alpha, kappa
        self.forced_degree = relative_degree

    def _alphas(self, r: int) -> list[ClassK]:
        a = self.alpha
        alphas = [as_class_k(x) for x in a] if isinstance(a, (list, tuple)) else [as_class_k(a)] * r
        if len(alphas) == 1 and r > 1:
            alphas = alphas * r
        if len(alphas) != r:
            raise ConfigurationError(
                f"barrier {self.name!r}: relative degree is {r}, got {len(alphas)} class-K functions"
            )
        for i, al in enumerate(alphas[:-1], start=1):
            if al.smoothness < r - i:
                raise ConfigurationError(
                    f"barrier {self.name!r}: alpha_{i} = {al.describe()} has {al.smoothness:g} continuous "
                    f"derivatives; an HOCBF of relative degree {r} needs {r - i} (survey, eq. 6)"
                )
        return alphas

    def build(self, model: DesignModel) -> BuiltBarrier:
        what = f"barrier {self.name!r}"
        h = _resolve_h(model, self.h, self.kappa, what)
        if self.forced_degree is not None:
            r = int(self.forced_degree)
            _check_degree(model, h, r, what)
        else:
            r = relative_degree(model, h)
        alphas = self._alphas(r)
        psi = [h]
        for i in range(1, r):
            psi.append(lie_f(model, psi[-1]) + alphas[i - 1](psi[-1]))
        last = psi[-1]
        a = lie_g(model, last)
        lf = lie_f(model, last)
        b = -(lf + alphas[-1](last))
        names = ["h"] + [f"psi{i}" for i in range(1, r)]
        info = {"h": h, "psi": psi, "Lf_psi": lf, "Lg_psi": a, "alphas": alphas}
        return self._finish(model, "zeroing" if r == 1 else "hocbf", r, a, b, names, psi, info=info)


class ExponentialCBF(Barrier):
    """Exponential CBF: ``L_f^r h + L_g L_f^{r-1} h u + K . (h, ..., L_f^{r-1} h) >= 0``.

    Parameters
    ----------
    h : casadi.SX or callable
        Safety function.
    poles : sequence of float, optional
        Positive numbers ``p_i``; ``K`` are the coefficients of
        ``prod (s + p_i)`` (all roots in the left half plane).
    gains : sequence of float, optional
        ``K_0 .. K_{r-1}`` directly (the user vouches for stability); entries may be tunable
        parameter symbols of the design model.
    name, relative_degree : see :class:`ZeroingCBF`.

    Notes
    -----
    Logged values: ``h`` and ``Lf1h .. Lf{r-1}h`` (the vector ``eta``).
    """

    kind = "exponential"

    def __init__(self, h, *, poles: Sequence[float] | None = None, gains: Sequence[float] | None = None,
                 name: str = "ecbf", relative_degree: int | None = None) -> None:
        super().__init__(name)
        if (poles is None) == (gains is None):
            raise ConfigurationError(f"barrier {name!r}: give exactly one of poles or gains")
        if poles is not None and any(not (p > 0) for p in poles):
            raise ConfigurationError(f"barrier {name!r}: poles must be positive (roots at -p_i), got {poles}")
        self.h, self.poles, self.gains, self.forced_degree = h, poles, gains, relative_degree

    def build(self, model: DesignModel) -> BuiltBarrier:
        what = f"barrier {self.name!r}"
        h = model.expr(self.h, what)
        if self.forced_degree is not None:
            r = int(self.forced_degree)
            _check_degree(model, h, r, what)
        else:
            r = relative_degree(model, h)
        if self.poles is not None:
            if len(self.poles) != r:
                raise ConfigurationError(f"{what}: relative degree {r} needs {r} poles, got {len(self.poles)}")
            coeffs = np.poly(-np.asarray(self.poles, float))  # s^r + c1 s^{r-1} + ... + cr
            K = coeffs[1:][::-1]  # K_0 .. K_{r-1}
        else:
            K = [k if isinstance(k, ca.SX) else float(k) for k in self.gains]
            if len(K) != r:
                raise ConfigurationError(f"{what}: relative degree {r} needs {r} gains, got {len(K)}")
        eta = [h]
        for _ in range(r):
            eta.append(lie_f(model, eta[-1]))
        a = lie_g(model, eta[r - 1])
        b = -(eta[r] + sum((K[i] if isinstance(K[i], ca.SX) else float(K[i])) * eta[i] for i in range(r)))
        names = ["h"] + [f"Lf{i}h" for i in range(1, r)]
        return self._finish(model, "exponential", r, a, b, names, eta[:r], info={"eta": eta, "K": K})


class ReciprocalCBF(Barrier):
    """Reciprocal CBF ``B(h)`` with ``B' <= alpha(1/B)``.

    Parameters
    ----------
    h : casadi.SX or callable
        Safety function (relative degree 1 required).
    alpha : ClassK or float
        ``alpha`` of the condition; ``gamma`` means ``B' <= gamma / B``.
    form : {"inverse", "log"}
        ``B = 1/h`` or ``B = -ln(h / (1 + h))`` (Ames et al. 2014).
    name : str

    Notes
    -----
    Row: ``-L_g B u >= L_f B - alpha(1/B)``.  Valid only where ``h > 0``
    (``B`` is infinite on the boundary); a state with ``h <= 0`` yields rows
    without meaning, so the filter should start inside the safe set.  Logged
    values: ``h`` and ``B``.
    """

    kind = "reciprocal"

    def __init__(self, h, alpha: ClassK | float = 1.0, *, form: str = "inverse", name: str = "rcbf") -> None:
        super().__init__(name)
        if form not in ("inverse", "log"):
            raise ConfigurationError(f"barrier {name!r}: form must be 'inverse' or 'log', got {form!r}")
        self.h, self.alpha, self.form = h, as_class_k(alpha), form

    def build(self, model: DesignModel) -> BuiltBarrier:
        what = f"barrier {self.name!r}"
        h = model.expr(self.h, what)
        r = relative_degree(model, h)
        if r != 1:
            raise ConfigurationError(f"{what}: a reciprocal CBF needs relative degree 1, h has {r}")
        B = 1 / h if self.form == "inverse" else -ca.log(h / (1 + h))
        a = -lie_g(model, B)
        b = lie_f(model, B) - self.alpha(1 / B)
        return self._finish(model, "reciprocal", 1, a, b, ["h", "B"], [h, B], info={"B": B, "h": h})


class CLF(Barrier):
    """Control Lyapunov function row with slack: ``L_f V + L_g V u + c V <= delta``.

    Parameters
    ----------
    V : casadi.SX or callable
        Lyapunov function (relative degree 1 required).
    rate : float
        ``c > 0``, exponential decay rate of ``V`` (or a tunable parameter symbol of the design model).
    penalty : float
        Weight ``p`` of ``p * delta**2`` in the filter cost (same convention
        as the input weight ``H`` of the filter: the cost is
        ``(u - u*)' H (u - u*) + p delta**2``).
    name : str

    Notes
    -----
    Row: ``-L_g V u + delta >= L_f V + c V``.  Logged value: ``V``; the slack
    is a filter output.
    """

    kind = "clf"

    def __init__(self, V, rate: float, *, penalty: float = 1.0, name: str = "clf") -> None:
        super().__init__(name)
        if not isinstance(rate, ca.SX) and not (rate > 0 and math.isfinite(rate)):
            raise ConfigurationError(f"CLF {name!r}: rate must be positive, got {rate}")
        if not (penalty > 0 and math.isfinite(penalty)):
            raise ConfigurationError(f"CLF {name!r}: slack penalty must be positive, got {penalty}")
        self.V, self.rate, self.penalty = V, (rate if isinstance(rate, ca.SX) else float(rate)), float(penalty)

    def build(self, model: DesignModel) -> BuiltBarrier:
        what = f"CLF {self.name!r}"
        V = model.expr(self.V, what)
        r = relative_degree(model, V)
        if r != 1:
            raise ConfigurationError(f"{what}: a CLF row needs relative degree 1, V has {r}")
        a = -lie_g(model, V)
        b = lie_f(model, V) + self.rate * V
        return self._finish(model, "clf", 1, a, b, ["V"], [V], slack=True, penalty=self.penalty,
                            info={"V": V, "LfV": lie_f(model, V), "LgV": -a})


class LieChain:
    """A function ``phi(x, p)`` with its Lie derivatives, computed once and shared by several barriers.

    Envelope limits come in pairs on one quantity (``alpha_min <= alpha <= alpha_max``); with linear
    class-K functions every function of an HOCBF chain is a linear combination of ``phi``'s Lie
    derivatives ``phi_j = L_f^j phi`` (:class:`LimitCBF`), so the chain ``phi_0 .. phi_{r-1}``,
    ``L_f phi_{r-1}`` and ``L_g phi_{r-1}`` is built once per design model and both rows reuse the same
    expression nodes (half the generated code of two independent :class:`ZeroingCBF`).

    Parameters
    ----------
    phi : casadi.SX or callable
        The limited quantity, an expression in the model symbols or ``callable(model)``.
    name : str
        Used in messages.
    relative_degree : int, optional
        Checked when given; found automatically (as for :class:`ZeroingCBF`) otherwise.
    """

    def __init__(self, phi, name: str = "phi", relative_degree: int | None = None) -> None:
        self.phi, self.name, self.forced_degree = phi, name, relative_degree
        self._cache: dict[int, dict] = {}

    def build(self, model: DesignModel) -> dict:
        """``{"r", "phi": [phi_0..phi_{r-1}], "lf": L_f phi_{r-1}, "lg": L_g phi_{r-1}, "grad": [dphi_j/dx]}``."""
        key = id(model)
        if key in self._cache and self._cache[key]["model"] is model:
            return self._cache[key]
        what = f"limit {self.name!r}"
        phi = model.expr(self.phi, what)
        if self.forced_degree is not None:
            r = int(self.forced_degree)
            _check_degree(model, phi, r, what)
        else:
            r = relative_degree(model, phi)
        phis, grads = [phi], []
        for _ in range(r):
            grads.append(ca.jacobian(phis[-1], model.x))
            # a forward directional derivative along f: a fraction of the operations of the full gradient
            # times f in the generated step (measured: the F-16 envelope step with three chains of degree
            # 3 fell from 1.98 to 1.42 us of CPU per step)
            phis.append(ca.jtimes(phis[-1], model.x, model.f))
        lg = ca.densify(ca.jtimes(phis[r - 1], model.x, model.g))
        out = {"model": model, "r": r, "phi": phis[:r], "lf": phis[r], "lg": lg, "grad": grads}
        self._cache[key] = out
        return out


class LimitCBF(Barrier):
    """HOCBF of one limit ``phi <= upper`` or ``phi >= lower`` with linear class-K gains on a shared :class:`LieChain`.

    With ``s = -1`` for an upper and ``s = +1`` for a lower limit ``c`` the chain is (survey eq. 6 with
    ``alpha_i(v) = gamma_i v``; Autenrieb et al. slides, missile alpha limit)

        psi_0 = s (phi - c),     psi_k = psi_{k-1}' + gamma_k psi_{k-1} - m_k,   k = 1 .. r,

    and the row is ``psi_r >= 0``, with ``psi_{k-1}'`` the derivative along the design model.  The
    ``m_k >= 0`` are robustness margins (the constant buffer of the slides' robust form
    ``h' >= -gamma h + Delta``, applied at every level): when the model's error in ``psi_{k-1}'`` is
    at most ``m_k`` the true ``psi_{k-1}`` obeys ``psi_{k-1}' >= -gamma_k psi_{k-1}`` wherever
    ``psi_k >= 0``, so the chain's invariance argument (survey Thm. 3.2) holds for the true system.
    Each ``psi_k`` is ``sum_j a_kj phi_j + b_k`` (a linear combination of the chain plus a constant),
    so no derivative beyond the chain's is built.

    Parameters
    ----------
    chain : LieChain
        The limited quantity and its Lie derivatives.
    bound : float
        The limit ``c``, in the unit of ``phi``.
    side : {"upper", "lower"}
    gains : sequence of float
        ``gamma_1 .. gamma_r`` [1/s], positive; one value is used for every level.
    margins : sequence of float, optional
        ``m_1 .. m_r`` (default zero), in the unit of ``phi`` per ``s^k``.
    name : str
    log_chain : bool
        Log ``psi_1 .. psi_{r-1}`` besides ``h`` (more outputs, for diagnosis).
    margin_band : float, optional
        Distance from the limit (in the unit of ``phi``) within which the margins apply in full; they fade
        linearly to zero at twice that distance (evaluated at the present state, frozen over the step).
    offset : casadi.SX, optional
        An expression in the model's parameters only (measured, frozen over the step) added to the bound:
        ``c + offset``.  Its time derivative is not in the chain, so it must vary slowly against the
        gains.  Used to tighten a limit by a measured effect that may appear at once (the aileron's
        direct lift of :mod:`testbed.envelope.nonlinear`) while the chain is shared with the other side.

    Notes
    -----
    Logged values: ``h`` (= ``psi_0``), and with ``log_chain`` the ``psi_k``.
    """

    kind = "limit"

    def __init__(self, chain: LieChain, bound: float, side: str, gains, *, margins=(), name: str = "limit",
                 log_chain: bool = False, offset=None, margin_band: float | None = None) -> None:
        super().__init__(name)
        if side not in ("upper", "lower"):
            raise ConfigurationError(f"barrier {name!r}: side must be 'upper' or 'lower', got {side!r}")
        if not math.isfinite(float(bound)):
            raise ConfigurationError(f"barrier {name!r}: the bound must be finite, got {bound!r}")
        self.chain, self.bound, self.side = chain, float(bound), side
        self.gains = [float(g) for g in (gains if isinstance(gains, (list, tuple)) else [gains])]
        if any(not (g > 0 and math.isfinite(g)) for g in self.gains):
            raise ConfigurationError(f"barrier {name!r}: class-K gains must be positive, got {self.gains}")
        self.margins = [float(m) for m in margins]
        if any(not (m >= 0 and math.isfinite(m)) for m in self.margins):
            raise ConfigurationError(f"barrier {name!r}: margins must be >= 0, got {self.margins}")
        self.log_chain = bool(log_chain)
        if offset is not None and not isinstance(offset, (ca.SX, float, int)):
            raise ConfigurationError(f"barrier {name!r}: offset must be a casadi SX expression or a number")
        self.offset = offset
        if margin_band is not None and not (margin_band > 0 and math.isfinite(margin_band)):
            raise ConfigurationError(f"barrier {name!r}: margin_band must be positive, got {margin_band!r}")
        self.margin_band = margin_band

    def coefficients(self, r: int) -> list[tuple[np.ndarray, float]]:
        """``(a_k, b_k)`` of ``psi_k = a_k . (phi_0 .. phi_k) + b_k`` for ``k = 0 .. r``."""
        gains = self.gains * r if len(self.gains) == 1 else self.gains
        if len(gains) != r:
            raise ConfigurationError(f"barrier {self.name!r}: relative degree is {r}, got {len(self.gains)} gains")
        margins = self.margins + [0.0] * (r - len(self.margins)) if len(self.margins) <= r else None
        if margins is None:
            raise ConfigurationError(f"barrier {self.name!r}: relative degree is {r}, got {len(self.margins)} "
                                     "margins")
        s = -1.0 if self.side == "upper" else 1.0
        out = [(np.array([s]), -s * self.bound)]
        for k in range(1, r + 1):
            a_prev, b_prev = out[-1]
            a = np.concatenate([[0.0], a_prev]) + gains[k - 1] * np.concatenate([a_prev, [0.0]])
            out.append((a, gains[k - 1] * b_prev - margins[k - 1]))
        return out

    def build(self, model: DesignModel) -> BuiltBarrier:
        ch = self.chain.build(model)
        r = ch["r"]
        coef = self.coefficients(r)
        if self.offset is not None:
            off = ca.SX(self.offset)
            if ca.depends_on(off, model.x):
                raise ConfigurationError(f"barrier {self.name!r}: the bound offset depends on the state")
            # psi_k's constant b_k is linear in the bound: -s c times the product of the gains so far
            s = -1.0 if self.side == "upper" else 1.0
            gains = self.gains * r if len(self.gains) == 1 else self.gains
            scale = -s
            shifted = [(coef[0][0], coef[0][1] + scale * off)]
            for k in range(1, r + 1):
                scale *= gains[k - 1]
                shifted.append((coef[k][0], coef[k][1] + scale * off))
            coef = shifted
        if self.margin_band is not None and any(self.margins):
            # margins where the limit is near: full within one band of it, faded out over the next band (far
            # away, the chain's own slack exceeds any measured error; a constant margin there only makes the
            # filter act, or be infeasible, far from the limit).  The fade is evaluated at the present state
            # and frozen over the step, like the measured parameters
            psi0 = sum(float(a) * ch["phi"][j] for j, a in enumerate(coef[0][0])) + coef[0][1]
            fade = ca.fmin(1.0, ca.fmax(0.0, 2.0 - psi0 / self.margin_band))
            gains = self.gains * r if len(self.gains) == 1 else self.gains
            m = self.margins + [0.0] * (r - len(self.margins))
            # b_k = gamma_k b_{k-1} - m_k: give back (1 - fade) m_k, carried through the later gains
            extra = [0.0] * (r + 1)
            for k in range(1, r + 1):
                extra[k] = gains[k - 1] * extra[k - 1] + (1.0 - fade) * m[k - 1]
            coef = [(a, b + extra[k]) for k, (a, b) in enumerate(coef)]
        phis = ch["phi"]
        psi = [sum(float(a[j]) * phis[j] for j in range(len(a))) + b for a, b in coef[:r]]
        a_r, b_r = coef[r]
        drift = sum(float(a_r[j]) * phis[j] for j in range(r)) + float(a_r[r]) * ch["lf"] + b_r
        a_row = float(a_r[r]) * ch["lg"]
        names = ["h"] + ([f"psi{i}" for i in range(1, r)] if self.log_chain else [])
        logs = psi if self.log_chain else psi[:1]
        info = {"h": psi[0], "psi": psi, "chain": ch, "coefficients": coef}
        return self._finish(model, "hocbf" if r > 1 else "zeroing", r, a_row, -drift, names, logs, info=info)
