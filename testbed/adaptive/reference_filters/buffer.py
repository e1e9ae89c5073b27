"""Form ``buffer``: the reference-level CBF-QP with a static safety buffer."""

from __future__ import annotations

from testbed.adaptive.reference_filters.base import ReferenceFilter, positive

__all__ = ["StaticBufferFilter"]


class StaticBufferFilter(ReferenceFilter):
    """Static safety buffer (seed, Theorem 2; Autenrieb and Annaswamy, CDC 2023)::

        grad H(x_m) . (A_m z_m + B_m (r - r_trim)) >= -gamma H(x_m) + Delta,   Delta > 0 constant.

    By the comparison lemma ``H(x_m(t)) >= min(H(x_m(0)), Delta / gamma)``; for
    relative degree 2 (``H = h' + gamma_1 h``) this gives in turn
    ``h(x_m(t)) >= min(h(x_m(0)), Delta / (gamma gamma_1))`` once ``H(x_m) >= Delta / gamma``.

    Guarantee (Theorem 2 of the seed): with ``h_min = Delta / gamma`` (relative
    degree 1) or ``Delta / (gamma gamma_1)`` (relative degree 2), the plant stays
    safe, ``h(x_p) = h(x_m) - e_h >= 0``, if the reference model starts above the
    buffer (``h(x_m(0)) >= h_min``, ``H(x_m(0)) >= Delta / gamma``) and the barrier
    error stays below it, ``E = sup_t (h(x_m) - h(x_p)) <= h_min``.  ``E`` is not
    known a priori: ``Delta`` comes from a bound (or a measurement) of the
    adaptation transient, it is carried at all times, also after the adaptation
    has converged, and the condition can be checked a posteriori from the
    recorded ``h`` and ``h_m``.

    Parameters
    ----------
    delta : float
        ``Delta >= 0``, unit of ``H`` per second.
    **kw
        Passed to :class:`~testbed.adaptive.reference_filters.base.ReferenceFilter` (``gamma``, ``r_bounds``,
        ``step_size``).
    """

    form = "buffer"

    def __init__(self, name, design, barrier, *, delta: float, **kw) -> None:
        super().__init__(name, design, barrier, **kw)
        self.delta = positive(f"filter {name!r}", "delta", delta, zero_ok=True)

    def rows(self, u):
        rs, xm, xp = self.split(u)
        g = self.gamma0
        hm, Hm, a, b = self.model_row(xm, g, self.delta)
        hp, Hp = self.barrier.value(xp)
        return ((a, b),), (hm, Hm, hp, Hp), self.delta, g, ()
