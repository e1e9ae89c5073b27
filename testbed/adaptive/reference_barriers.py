"""Barrier functions for the reference-level filters, with their high-order chain on the reference model.

Every barrier here provides, at an absolute state ``x``, the value ``h(x)``
and the *last level* ``H(x) = psi_{d-1}(x)`` of the high-order CBF chain
(Xiao and Belta; the seed's "HOCBF" slide)::

    psi_0 = h,   psi_k = dpsi_{k-1}/dt + gamma_k psi_{k-1},   k = 1 .. d-1,

with its gradient ``grad H`` (n,), so that the reference-level constraint of
every filter is the relative-degree-one condition on ``H``::

    grad H(x_m) . (A_m z_m + B_m (r - r_trim)) + gamma H(x_m) >= Delta .

``H >= 0`` (with ``psi_k(x(0)) >= 0``) implies ``h >= 0``.

Plant-exactness assumption (checked at construction).  The chain is computed
with the reference-model drift, but it must mean the same for the *plant*,
whose dynamics are unknown: the first ``d - 1`` time derivatives of ``h``
must not involve the uncertain terms, i.e. the uncertainty (which enters
through ``B``) must not reach ``psi_0 .. psi_{d-2}``.  For an affine
barrier ``h = c'x + d`` of relative degree 2 this is ``c'B = 0``, so that
``c' A_p = c' A_m`` for every matched ``A_p``; for the pillar barrier it holds
because positions integrate velocities exactly.  Then ``H(x_p)`` is the true
``psi_{d-1}`` of the plant and the filters can reason about ``H(x_p) -
H(x_m)`` with the Lipschitz constants below.

Lipschitz constants (used by the EBSB and robust filters):

* ``L1``: ``|H(x) - H(y)| <= L1 |x - y|`` (and ``|grad H| <= L1``);
* ``M``: ``|grad H(x) - grad H(y)| <= M |x - y|`` (0 for affine barriers).

For affine barriers they are exact; for the pillar barrier they hold on the
region stated in :class:`PillarBarrier`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from testbed.adaptive.design import MRACDesign
from testbed.core.errors import ConfigurationError

__all__ = ["AffineBarrier", "PillarBarrier", "ReferenceBarrier", "barrier_from_spec"]


class ReferenceBarrier:
    """Base class.

    Methods: ``evaluate(x) -> (h, H, grad_H)`` (numpy), and the per-step fast
    paths on plain sequences of floats: ``value(x) -> (h, H)`` and
    ``terms(x) -> (h, H, a, drift)`` with ``a = B_m' grad H(x)`` (list, one entry
    per reference) and ``drift = grad H(x) . (A_m (x - x_trim) - B_m r_trim)``, so
    that ``H' = drift + a . r`` along the reference model.  Attributes
    ``relative_degree``, ``L1``, ``M``, ``description``.
    """

    relative_degree: int = 1
    L1: float = math.inf
    M: float = 0.0
    description: str = ""

    def evaluate(self, x: np.ndarray) -> tuple[float, float, np.ndarray]:  # pragma: no cover - abstract
        """``(h, H, grad_H)`` at ``x``: the barrier, the last function of its chain and that function's gradient.

        Parameters
        ----------
        x : sequence of float, shape (n,)
            Reference-model state (absolute, in the plant's state units).

        Returns
        -------
        tuple
            ``h``, ``H`` (floats) and ``grad_H`` (ndarray, shape (n,)).
        """
        raise NotImplementedError

    def value(self, x: Sequence[float]) -> tuple[float, float]:
        """``(h, H)`` at ``x`` (the fast path of the per-step code).

        Parameters
        ----------
        x : sequence of float, shape (n,)
            Reference-model state (absolute, in the plant's state units).

        Returns
        -------
        tuple of float
        """
        h, H, _ = self.evaluate(np.asarray(x, float))
        return h, H

    def terms(self, x: Sequence[float]) -> tuple[float, float, list[float], float]:  # pragma: no cover
        """``(h, H, a, drift)`` at ``x``: ``H' = drift + a . r`` along the reference model.

        Parameters
        ----------
        x : sequence of float, shape (n,)
            Reference-model state (absolute, in the plant's state units).

        Returns
        -------
        tuple
            ``h``, ``H``, ``a`` (list, one entry per reference) and ``drift`` (float).
        """
        raise NotImplementedError

    def terms_full(self, x: Sequence[float]) -> tuple[float, float, list[float], float, list[float]]:
        """``terms(x)`` and the gradient ``grad H(x)`` as a list.

        Parameters
        ----------
        x : sequence of float, shape (n,)
            Reference-model state (absolute, in the plant's state units).

        Returns
        -------
        tuple
        """
        raise NotImplementedError  # pragma: no cover

    def _model_data(self, design: MRACDesign) -> None:
        pc = design.plant
        self._xbar_l = pc.x_trim.tolist()
        self._Am_l = design.A_m.tolist()
        self._BmT_l = design.B_m.T.tolist()
        self._bmr_l = (design.B_m @ design.r_trim).tolist()

    def chain(self, x: np.ndarray) -> list[float]:  # pragma: no cover - abstract
        """``[psi_0, ..., psi_{d-1}]`` at ``x`` (initial-condition checks).

        Parameters
        ----------
        x : sequence of float, shape (n,)
            Reference-model state (absolute, in the plant's state units).

        Returns
        -------
        list of float
        """
        raise NotImplementedError


class AffineBarrier(ReferenceBarrier):
    """``h(x) = c' x + d`` (absolute state), any relative degree ``d`` on the reference model.

    Parameters
    ----------
    design : MRACDesign
        Reference model and plant class (``A_m``, ``B_m``, ``B``, trim).
    c : sequence of float, shape (n,)
        Coefficients, per state unit.
    d : float
        Constant.
    relative_degree : int
        ``d`` of the chain (1, 2, ...).  ``d > 1`` needs ``c_k'B = 0`` for the
        levels ``k < d - 1`` (see the module docstring; :meth:`upper_limit`
        with ``decouple`` makes it so for ``k = 0``).
    gamma1 : float
        ``gamma_1`` of ``psi_1 = psi_0' + gamma_1 psi_0`` (relative degree 2), 1/s.
    gammas : sequence of float, optional
        ``(gamma_1, ..., gamma_{d-1})`` for any relative degree (overrides ``gamma1``), 1/s.
    description : str
        The limit in words, for reports (``"alpha <= 0.35"``).

    Notes
    -----
    With ``z = x - x_trim``: ``psi_0 = c_0'z + d_0`` (``c_0 = c``, ``d_0 = c' x_trim + d``),
    ``psi_k = (A_m' c_{k-1} + gamma_k c_{k-1})' z + gamma_k d_{k-1}``.  ``L1 = |c_H|``, ``M = 0``.
    """

    def __init__(self, design: MRACDesign, c: Sequence[float], d: float, *, relative_degree: int = 1,
                 gamma1: float = 1.0, gammas: Sequence[float] | None = None, description: str = "") -> None:
        pc = design.plant
        c = np.asarray(c, float).reshape(-1)
        if c.size != pc.n:
            raise ConfigurationError(f"affine barrier: c needs {pc.n} coefficients (one per state), got {c.size}")
        if int(relative_degree) != relative_degree or relative_degree < 1 or relative_degree > pc.n:
            raise ConfigurationError(f"affine barrier: relative_degree must be an integer in 1..{pc.n}, "
                                     f"got {relative_degree}")
        relative_degree = int(relative_degree)
        g = [float(gamma1)] if gammas is None else [float(v) for v in gammas]
        if relative_degree > 1 and len(g) < relative_degree - 1:
            raise ConfigurationError(f"affine barrier: relative degree {relative_degree} needs "
                                     f"{relative_degree - 1} gammas, got {g}")
        g = g[:relative_degree - 1]
        if any(not v > 0.0 for v in g):
            raise ConfigurationError(f"affine barrier: the gammas must be positive, got {g}")
        self.c, self.d = c, float(d)
        self.relative_degree = relative_degree
        self.gammas = g
        self.gamma1 = g[0] if g else float(gamma1)
        self._xbar = pc.x_trim.copy()
        d0 = float(c @ pc.x_trim) + self.d
        ck, dk = c.copy(), d0
        self.levels = [(ck.copy(), dk)]
        for k, gk in enumerate(g):
            cB = ck @ pc.B
            scale = max(float(np.abs(ck).max()), 1e-300) * max(float(np.abs(pc.B).max()), 1e-300)
            if float(np.abs(cB).max()) > 1e-9 * scale:
                raise ConfigurationError(
                    f"affine barrier: relative degree {relative_degree} needs c_{k}'B = 0 (got {cB}); the "
                    f"uncertain input would reach psi_{k + 1}. Decouple the barrier (upper_limit(..., "
                    "decouple=...)) or lower the relative degree")
            ck, dk = design.A_m.T @ ck + gk * ck, gk * dk
            self.levels.append((ck.copy(), dk))
        self.c_H, self.d_H = ck, dk
        if float(np.abs(self.c_H @ design.B_m).max()) <= 1e-12 * max(float(np.abs(self.c_H).max()), 1e-300) * \
                max(float(np.abs(design.B_m).max()), 1e-300):
            raise ConfigurationError("affine barrier: the reference has no authority on the last level "
                                     "(c_H' B_m = 0); the relative degree is higher than given")
        self._d0 = d0
        self.L1 = float(np.linalg.norm(self.c_H))
        self.M = 0.0
        self.description = description or f"h = {c.tolist()} . x + {self.d:g}"
        #: unit of h (that of the limited state for upper_limit / lower_limit; "" for a general affine h)
        self.unit = ""
        # fast path: h = c.x + k_h, H = c_H.x + k_H, drift = w.x + k_w, a constant
        self._c_l, self._k_h = c.tolist(), d0 - float(c @ pc.x_trim)
        self._cH_l, self._k_H = self.c_H.tolist(), self.d_H - float(self.c_H @ pc.x_trim)
        w = design.A_m.T @ self.c_H
        self._w_l = w.tolist()
        self._k_w = -float(w @ pc.x_trim) - float(self.c_H @ (design.B_m @ design.r_trim))
        self._a_l = (design.B_m.T @ self.c_H).tolist()

    @classmethod
    def upper_limit(cls, design: MRACDesign, state: str, limit: float, *, relative_degree: int = 2,
                    gamma1: float = 1.0, gammas: Sequence[float] | None = None,
                    decouple: str | None = None) -> AffineBarrier:
        """``h = limit - x_state`` (``x_state <= limit``), optionally decoupled from the input.

        With ``decouple = s2`` the coefficient of state ``s2`` is set so that
        ``h`` does not see the input through the fin's direct force: on a model
        without actuator ``c'B = 0``; on a model whose input drives an actuator
        (``B`` zero on ``state`` and ``s2``) the same is done one level down,
        with ``B`` replaced by ``A0 B`` (the actuator's output column).  For the
        missile (``state = alpha``, ``s2 = q``) this is the classical
        tail-fin correction ``alpha - (Z_delta / M_delta) q`` (a few
        thousandths of a second times ``q``), which the fin reaches only
        through the pitch rate; ``h >= 0`` then bounds this combination,
        not ``alpha`` alone.

        Parameters
        ----------
        design : MRACDesign
            Reference model and plant class.
        state : str
            The limited state.
        limit : float
            The limit, in the state's unit.
        relative_degree : int
            Relative degree of the chain.
        gamma1 : float
            ``gamma_1`` [1/s] (relative degree 2).
        gammas : sequence of float, optional
            ``(gamma_1, ..., gamma_{d-1})`` [1/s].
        decouple : str, optional
            The state ``s2`` (see above).
        """
        pc = design.plant
        names = pc.state_names
        if state not in names:
            raise ConfigurationError(f"barrier: {state!r} is not a state of {list(names)}")
        c = np.zeros(pc.n)
        c[names.index(state)] = -1.0
        desc = f"{state} <= {limit:g}"
        if decouple is not None:
            if decouple not in names or decouple == state:
                raise ConfigurationError(f"barrier: decouple must be another state of {list(names)}, "
                                         f"got {decouple!r}")
            if pc.m != 1:
                raise ConfigurationError("barrier: decouple needs a single input")
            j, i = names.index(decouple), names.index(state)
            col = pc.B[:, 0]
            while col[i] == 0.0 and col[j] == 0.0:
                nxt = pc.A0 @ col
                if np.allclose(nxt, 0.0):
                    break
                col = nxt
            bj = float(col[j])
            if bj == 0.0:
                raise ConfigurationError(f"barrier: the input does not act on {decouple!r}; cannot decouple")
            c[j] = -float(c @ col) / bj
            desc += f" with {c[j]:+.6g} {decouple} (decoupled from the input)"
        b = cls(design, c, float(limit), relative_degree=relative_degree, gamma1=gamma1, gammas=gammas,
                description=desc)
        b.unit = pc.state_units[names.index(state)]
        return b

    @classmethod
    def lower_limit(cls, design: MRACDesign, state: str, limit: float, **kw) -> AffineBarrier:
        """``h = x_state - limit`` (``x_state >= limit``).

        Parameters
        ----------
        design : MRACDesign
            Reference model and plant class.
        state : str
            The limited state.
        limit : float
            The limit, in the state's unit.
        **kw
            As for :meth:`upper_limit`.

        Returns
        -------
        AffineBarrier
        """
        b = cls.upper_limit(design, state, -limit, **kw)
        out = cls(design, -b.c, b.d, relative_degree=b.relative_degree, gamma1=b.gamma1, gammas=b.gammas or None,
                  description=f"{state} >= {limit:g}")
        out.unit = b.unit
        return out

    def evaluate(self, x: np.ndarray) -> tuple[float, float, np.ndarray]:
        z = x - self._xbar
        return float(self.c @ z) + self._d0, float(self.c_H @ z) + self.d_H, self.c_H

    def value(self, x: Sequence[float]) -> tuple[float, float]:
        h, H = self._k_h, self._k_H
        for ci, chi, xi in zip(self._c_l, self._cH_l, x):
            h += ci * xi
            H += chi * xi
        return h, H

    def terms(self, x: Sequence[float]) -> tuple[float, float, list[float], float]:
        h, H, dr = self._k_h, self._k_H, self._k_w
        for ci, chi, wi, xi in zip(self._c_l, self._cH_l, self._w_l, x):
            h += ci * xi
            H += chi * xi
            dr += wi * xi
        return h, H, self._a_l, dr

    def terms_full(self, x: Sequence[float]) -> tuple[float, float, list[float], float, list[float]]:
        h, H, a, dr = self.terms(x)
        return h, H, a, dr, self._cH_l

    def chain(self, x: np.ndarray) -> list[float]:
        z = np.asarray(x, float) - self._xbar
        return [float(ck @ z) + dk for ck, dk in self.levels]


class PillarBarrier(ReferenceBarrier):
    """Keep a planar position outside a disc: ``h = |p - p_c| - R`` (relative degree 2).

    The position ``p`` and velocity ``v`` are states (``p' = v`` exactly for
    plant and reference model, checked on ``A_m``, ``B_m`` and ``B``), so
    ``psi_1 = H = n . v + gamma_1 h`` with ``n = (p - p_c)/|p - p_c|`` is the
    same function for both (seed: "Simple Academic System", pillar avoidance,
    "employ backstepping and high-order CBFs").

    Parameters
    ----------
    design : MRACDesign
    center : (float, float)
        Pillar centre, m.
    radius : float
        Pillar radius ``R``, m.
    position, velocity : (str, str)
        State names of ``p`` and ``v``.
    gamma1 : float
        ``gamma_1``, 1/s.
    v_max : float
        Speed bound of the region on which ``L1`` and ``M`` hold, m/s.
    d_min : float, optional
        Smallest distance to the centre on that region (default ``R``), m.

    Notes
    -----
    On ``{|p - p_c| >= d_min, |v| <= v_max}`` (and along the segment between
    the plant and the reference-model states):
    ``|grad H| <= L1 = sqrt((v_max / d_min + gamma_1)^2 + 1)`` and
    ``|grad H(x) - grad H(y)| <= M |x - y|`` with
    ``M = 3 v_max / d_min^2 + (gamma_1 + 2) / d_min``.  These are assumptions
    of the EBSB and robust forms; outside the region the bounds may fail.
    """

    def __init__(self, design: MRACDesign, center: Sequence[float], radius: float, *,
                 position: Sequence[str] = ("x", "y"), velocity: Sequence[str] = ("vx", "vy"),
                 gamma1: float = 1.0, v_max: float = 2.0, d_min: float | None = None) -> None:
        pc = design.plant
        names = pc.state_names
        try:
            ip = [names.index(s) for s in position]
            iv = [names.index(s) for s in velocity]
        except ValueError:
            raise ConfigurationError(f"pillar barrier: position {list(position)} and velocity "
                                     f"{list(velocity)} must be states of {list(names)}") from None
        for k, (i, j) in enumerate(zip(ip, iv)):
            row = np.zeros(pc.n)
            row[j] = 1.0
            if not (np.allclose(design.A_m[i], row) and np.allclose(design.B_m[i], 0.0)
                    and np.allclose(pc.B[i], 0.0) and np.allclose(pc.A0[i], row)):
                raise ConfigurationError(f"pillar barrier: state {position[k]!r} must integrate "
                                         f"{velocity[k]!r} exactly (p' = v) in the plant and reference model")
        if not radius > 0 or not gamma1 > 0 or not v_max > 0:
            raise ConfigurationError("pillar barrier: radius, gamma1 and v_max must be positive")
        self.center = np.asarray(center, float).reshape(2)
        self.radius, self.gamma1 = float(radius), float(gamma1)
        self.ip, self.iv = ip, iv
        self.relative_degree = 2
        dm = float(d_min) if d_min is not None else self.radius
        self.v_max, self.d_min = float(v_max), dm
        self.L1 = math.sqrt((self.v_max / dm + self.gamma1) ** 2 + 1.0)
        self.M = 3.0 * self.v_max / dm**2 + (self.gamma1 + 2.0) / dm
        self._n = pc.n
        self.description = f"|p - ({self.center[0]:g}, {self.center[1]:g})| >= {self.radius:g}"
        self.unit = pc.state_units[ip[0]]  #: unit of h (the position's)
        self._model_data(design)
        self._cx, self._cy = float(self.center[0]), float(self.center[1])

    def evaluate(self, x: np.ndarray) -> tuple[float, float, np.ndarray]:
        i0, i1 = self.ip
        j0, j1 = self.iv
        dx, dy = x[i0] - self.center[0], x[i1] - self.center[1]
        dist = math.sqrt(dx * dx + dy * dy)
        if dist < 1e-12:
            dist = 1e-12
        nx, ny = dx / dist, dy / dist
        vx, vy = x[j0], x[j1]
        nv = nx * vx + ny * vy
        h = dist - self.radius
        g1 = self.gamma1
        H = nv + g1 * h
        g = np.zeros(self._n)
        # dH/dp = (v - n (n.v)) / dist + gamma1 n ;  dH/dv = n
        g[i0] = (vx - nx * nv) / dist + g1 * nx
        g[i1] = (vy - ny * nv) / dist + g1 * ny
        g[j0], g[j1] = nx, ny
        return h, H, g

    def _floats(self, x: Sequence[float]):
        i0, i1 = self.ip
        j0, j1 = self.iv
        dx, dy = x[i0] - self._cx, x[i1] - self._cy
        dist = math.sqrt(dx * dx + dy * dy)
        if dist < 1e-12:
            dist = 1e-12
        nx, ny = dx / dist, dy / dist
        vx, vy = x[j0], x[j1]
        nv = nx * vx + ny * vy
        h = dist - self.radius
        return h, nv + self.gamma1 * h, dist, nx, ny, vx, vy, nv

    def value(self, x: Sequence[float]) -> tuple[float, float]:
        f = self._floats(x)
        return f[0], f[1]

    def terms(self, x: Sequence[float]) -> tuple[float, float, list[float], float]:
        return self.terms_full(x)[:4]

    def terms_full(self, x: Sequence[float]) -> tuple[float, float, list[float], float, list[float]]:
        h, H, dist, nx, ny, vx, vy, nv = self._floats(x)
        g1 = self.gamma1
        n = self._n
        g = [0.0] * n
        i0, i1 = self.ip
        j0, j1 = self.iv
        g[i0] = (vx - nx * nv) / dist + g1 * nx
        g[i1] = (vy - ny * nv) / dist + g1 * ny
        g[j0], g[j1] = nx, ny
        xb = self._xbar_l
        z = [x[k] - xb[k] for k in range(n)]
        drift = 0.0
        for j in range(n):
            gj = g[j]
            if gj != 0.0:
                row = self._Am_l[j]
                s = -self._bmr_l[j]
                for k in range(n):
                    s += row[k] * z[k]
                drift += gj * s
        a = [sum(bi * gi for bi, gi in zip(brow, g)) for brow in self._BmT_l]
        return h, H, a, drift, g

    def chain(self, x: np.ndarray) -> list[float]:
        h, H, _ = self.evaluate(np.asarray(x, float))
        return [h, H]


def barrier_from_spec(design: MRACDesign, spec: dict) -> ReferenceBarrier:
    """Build a barrier from ``{"type": "upper_limit" | "lower_limit" | "affine" | "pillar", ...}``.

    Parameters
    ----------
    design : MRACDesign
        Reference model and plant class.
    spec : dict
        ``type`` and the arguments of that barrier's constructor (``state``, ``limit``; ``c``, ``d``;
        ``center``, ``radius``; gains).

    Returns
    -------
    ReferenceBarrier
    """
    spec = dict(spec)
    kind = spec.pop("type", None)
    try:
        if kind == "upper_limit":
            return AffineBarrier.upper_limit(design, spec.pop("state"), spec.pop("limit"), **spec)
        if kind == "lower_limit":
            return AffineBarrier.lower_limit(design, spec.pop("state"), spec.pop("limit"), **spec)
        if kind == "affine":
            return AffineBarrier(design, spec.pop("c"), spec.pop("d"), **spec)
        if kind == "pillar":
            return PillarBarrier(design, spec.pop("center"), spec.pop("radius"), **spec)
    except KeyError as exc:
        raise ConfigurationError(f"barrier {kind!r}: missing key {exc}") from None
    except TypeError as exc:
        raise ConfigurationError(f"barrier {kind!r}: {exc}") from None
    raise ConfigurationError(f"barrier type must be 'upper_limit', 'lower_limit', 'affine' or 'pillar', got {kind!r}")
