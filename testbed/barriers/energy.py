"""Energy-based CBFs for mechanical systems (Maiani, Califano, Govoni & Pietrabissa).

For a fully actuated mechanical system ``M(q) q'' + C q' + G(q) = u`` with a
configuration constraint ``phi(q) >= 0`` (relative degree 2), the energy-based
designs add the kinetic energy ``K_e = q'^T M(q) q' / 2`` so that the input
appears after one differentiation:

* Z-CBF (their eq. 20): ``h = beta * phi(q) - K_e(q, q')``, zeroing condition
  ``h' >= -alpha(h)``.  Its superlevel set lies inside ``{phi >= 0}`` and
  tends to it as ``beta -> inf``.
* R-CBF (their eq. 25): ``B = 1/phi(q) + K_e / (1 + K_e)``, reciprocal
  condition ``B' <= alpha(phi)`` (their eqs. 8 and 10 with ``h = phi``).

Both are stability preserving: the power injected by the safety correction,
``P = q'^T (u - u_nom)`` (their eq. 14), is never positive when the row is the
only active constraint (their Properties 4 and 5).  The filter reports ``P``
as a signal (``"<name>.power"``).

For comparison, the exponential CBF of the same constraint (their eq. 28, CBF-III of Table I),
``h = phi(q) + gamma dphi/dq q'``, :class:`VelocityExponentialCBF`, reports the same signal; its power is
indefinite in sign (their eq. 29).

Assumptions: ``u`` is the generalized force conjugate to ``q`` (so that
``q'^T u`` is a power) and the model is written in the state ``(q, q')``.
"""

from __future__ import annotations

import casadi as ca

from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.barriers.classk import ClassK, as_class_k
from testbed.barriers.lie import lie_f, lie_g, relative_degree
from testbed.barriers.model import DesignModel
from testbed.core.errors import ConfigurationError


def _velocity(model: DesignModel, velocity, what: str) -> ca.SX:
    if callable(velocity) and not isinstance(velocity, ca.SX):
        velocity = velocity(model)
    if isinstance(velocity, (list, tuple)):
        velocity = ca.vertcat(*[model[v] if isinstance(v, str) else v for v in velocity])
    v = ca.SX(velocity)
    if v.numel() != model.m:
        raise ConfigurationError(f"{what}: velocity needs {model.m} entries (one per input), got {v.numel()}")
    return v


class EnergyCBF(Barrier):
    """Energy-based zeroing CBF ``h = beta * phi(q) - K_e(q, q')``.

    Parameters
    ----------
    phi : casadi.SX or callable
        Configuration constraint, ``phi(q) >= 0`` safe.
    kinetic_energy : casadi.SX or callable
        ``K_e(q, q') = q'^T M(q) q' / 2`` in J (or consistent units).
    velocity : casadi.SX, callable or sequence of state names
        Generalized velocity ``q'`` (m entries), for the injected power.
    beta : float
        Scale ``> 0`` of ``phi`` against the kinetic energy.
    alpha : ClassK or float
        Class-K function of the zeroing condition.
    name : str

    Notes
    -----
    Logged values: ``h``, ``phi``, ``Ke``; signal ``power = q'.(u - u_nom)``.
    ``L_g h = -q'^T`` vanishes at rest, where the row reads
    ``0 >= -alpha(h)``: inactive inside the set, as Maiani et al. note.
    """

    kind = "energy"

    def __init__(self, phi, kinetic_energy, velocity, *, beta: float = 1.0, alpha: ClassK | float = 1.0,
                 name: str = "ecbf") -> None:
        super().__init__(name)
        if not beta > 0:
            raise ConfigurationError(f"barrier {name!r}: beta must be positive, got {beta}")
        self.phi, self.ke, self.velocity = phi, kinetic_energy, velocity
        self.beta, self.alpha = float(beta), as_class_k(alpha)

    def build(self, model: DesignModel) -> BuiltBarrier:
        what = f"barrier {self.name!r}"
        phi = model.expr(self.phi, what + " phi")
        ke = model.expr(self.ke, what + " kinetic energy")
        vel = _velocity(model, self.velocity, what)
        h = self.beta * phi - ke
        r = relative_degree(model, h)
        if r != 1:
            raise ConfigurationError(f"{what}: beta*phi - K_e must have relative degree 1, it has {r}")
        a = lie_g(model, h)
        b = -(lie_f(model, h) + self.alpha(h))
        return self._finish(model, "energy", 1, a, b, ["h", "phi", "Ke"], [h, phi, ke], velocity=vel,
                            info={"h": h})


class EnergyReciprocalCBF(Barrier):
    """Energy-based reciprocal CBF ``B = 1/phi(q) + K_e / (1 + K_e)``, ``B' <= alpha(phi)``.

    Parameters
    ----------
    phi, kinetic_energy, velocity, name
        As for :class:`EnergyCBF`.
    alpha : ClassK or float
        Class-K function of the reciprocal condition, applied to ``phi``.

    Notes
    -----
    Row: ``-L_g B u >= L_f B - alpha(phi)``; valid for ``phi > 0``.
    Logged values: ``phi``, ``B``; signal ``power``.
    """

    kind = "energy_reciprocal"

    def __init__(self, phi, kinetic_energy, velocity, *, alpha: ClassK | float = 1.0,
                 name: str = "ercbf") -> None:
        super().__init__(name)
        self.phi, self.ke, self.velocity, self.alpha = phi, kinetic_energy, velocity, as_class_k(alpha)

    def build(self, model: DesignModel) -> BuiltBarrier:
        what = f"barrier {self.name!r}"
        phi = model.expr(self.phi, what + " phi")
        ke = model.expr(self.ke, what + " kinetic energy")
        vel = _velocity(model, self.velocity, what)
        B = 1 / phi + ke / (1 + ke)
        r = relative_degree(model, B)
        if r != 1:
            raise ConfigurationError(f"{what}: B = 1/phi + Ke/(1+Ke) must have relative degree 1, it has {r}")
        a = -lie_g(model, B)
        b = lie_f(model, B) - self.alpha(phi)
        return self._finish(model, "energy_reciprocal", 1, a, b, ["phi", "B"], [phi, B], velocity=vel,
                            info={"B": B})


class VelocityExponentialCBF(Barrier):
    """Exponential CBF of a configuration constraint, ``h = phi(q) + gamma dphi/dq q'`` (Maiani et al., eq. 28).

    Parameters
    ----------
    phi : casadi.SX or callable
        Configuration constraint, ``phi(q) >= 0`` safe.
    velocity : casadi.SX, callable or sequence of state names
        Generalized velocity ``q'`` (m entries), for the injected power; ``phi`` must not depend on it.
    gamma : float
        ``gamma > 0`` [s]: ``h >= 0`` means ``phi' >= -phi / gamma``.
    alpha : ClassK or float
        Class-K function of the zeroing condition ``h' >= -alpha(h)``.
    name : str

    Notes
    -----
    The row ``L_g h u >= -(L_f h + alpha(h))`` is, for a linear ``alpha``, the seed's
    ``Psi_Z = alpha phi + (1 + gamma alpha) phi' + gamma phi'' >= 0`` (eq. 30, with
    ``phi'' = dphi/dq q'' + q' d2phi/dq2 q'``): the exponential CBF with poles ``1/gamma`` and ``alpha``
    (Nguyen & Sreenath).  Unlike the energy-based barriers it can inject power (eq. 29, indefinite sign).
    Logged values: ``h``, ``phi``; signal ``power = q'.(u - u_nom)``.
    """

    kind = "exponential_mechanical"

    def __init__(self, phi, velocity, *, gamma: float = 1.0, alpha: ClassK | float = 1.0,
                 name: str = "ecbf") -> None:
        super().__init__(name)
        if not gamma > 0:
            raise ConfigurationError(f"barrier {name!r}: gamma must be positive, got {gamma}")
        self.phi, self.velocity = phi, velocity
        self.gamma, self.alpha = float(gamma), as_class_k(alpha)

    def build(self, model: DesignModel) -> BuiltBarrier:
        what = f"barrier {self.name!r}"
        phi = model.expr(self.phi, what + " phi")
        vel = _velocity(model, self.velocity, what)
        if ca.depends_on(phi, vel):
            raise ConfigurationError(f"{what}: phi must depend on the configuration only, not on the velocity")
        h = phi + self.gamma * ca.mtimes(ca.jacobian(phi, model.x), model.f)
        r = relative_degree(model, h)
        if r != 1:
            raise ConfigurationError(f"{what}: phi + gamma phi' must have relative degree 1, it has {r} (is phi a "
                                     "configuration constraint of a mechanical model?)")
        a = lie_g(model, h)
        b = -(lie_f(model, h) + self.alpha(h))
        return self._finish(model, "exponential_mechanical", 1, a, b, ["h", "phi"], [h, phi], velocity=vel,
                            info={"h": h})
