"""Form ``ebr``: error-based relaxation of the class-K gain."""

from __future__ import annotations

import math

from testbed.adaptive.reference_filters.base import ReferenceFilter, positive

__all__ = ["EBRFilter"]


class EBRFilter(ReferenceFilter):
    """Error-based relaxation (seed, "An intuitive approach: Error-based relaxation")::

        grad H(x_m) . (A_m z_m + B_m (r - r_trim)) >= -gamma(e_h) H(x_m),
        gamma(e_h) = gamma_0 exp(-eps e_h) + gamma_min,   e_h = h(x_m) - h(x_p),

    so the condition tightens (smaller ``gamma``) while the plant is closer to
    the boundary than the reference model (``e_h > 0``) and relaxes while it
    is farther.  For relative degree 2 the gain of the last level is adapted;
    ``e_h`` is the error of ``h`` itself, as in the seed.

    Guarantee: none beyond the standard filter's (``H(x_m) >= 0``); the seed
    presents it as an intuitive approach.  Its outcome is measured.

    Parameters
    ----------
    gamma0, gamma_min : float
        ``gamma_0 > 0``, ``gamma_min > 0``, 1/s (the base ``gamma`` is not used).
    eps : float
        ``eps >= 0``, per unit of ``h``.
    **kw
        Passed to :class:`~testbed.adaptive.reference_filters.base.ReferenceFilter` (``gamma``, ``r_bounds``,
        ``step_size``).
    """

    form = "ebr"

    def __init__(self, name, design, barrier, *, gamma0: float, eps: float, gamma_min: float, **kw) -> None:
        super().__init__(name, design, barrier, **kw)
        owner = f"filter {name!r}"
        self.g0 = positive(owner, "gamma0", gamma0)
        self.eps = positive(owner, "eps", eps, zero_ok=True)
        self.gmin = positive(owner, "gamma_min", gamma_min)

    def gamma_of(self, hm: float, hp: float) -> float:
        """``gamma(e_h)`` with ``e_h = hm - hp`` (exponent capped at 50).

        Parameters
        ----------
        hm, hp : float
            The barrier at the reference model and at the plant.
        """
        return self.g0 * math.exp(min(-self.eps * (hm - hp), 50.0)) + self.gmin

    def rows(self, u):
        rs, xm, xp = self.split(u)
        hp, Hp = self.barrier.value(xp)
        hm, Hm, a, drift = self.barrier.terms(xm)
        g = self.gamma_of(hm, hp)
        return ((a, -g * Hm - drift),), (hm, Hm, hp, Hp), 0.0, g, ()
