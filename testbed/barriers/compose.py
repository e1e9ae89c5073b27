"""Smooth composition of several barrier functions.

The intersection of safe sets ``{h_1 >= 0} ∩ {h_2 >= 0} ...`` is ``{min_i h_i >= 0}``,
but ``min`` is not differentiable where two ``h_i`` tie.  Following the
log-sum-exp approximation used by Maiani et al. (eq. 37, after Molnar and
Ames), we use ::

    h(x) = -(1/kappa) * ln( sum_i exp(-kappa * h_i(x)) ),

which is smooth, satisfies ``h <= min_i h_i`` (so the composed safe set is
inside the intersection: conservative) and ``h >= min_i h_i - ln(N)/kappa``.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca

from testbed.core.errors import ConfigurationError


def smooth_min(hs: Sequence[ca.SX], kappa: float) -> ca.SX:
    """Log-sum-exp smooth minimum of scalar expressions.

    Parameters
    ----------
    hs : sequence of casadi.SX
        Scalar barrier functions, at least one.
    kappa : float
        Sharpness, ``> 0``; larger is closer to ``min`` (error at most
        ``ln(len(hs)) / kappa``).

    Returns
    -------
    casadi.SX
        Scalar.  Evaluated in the shifted form
        ``m - (1/kappa) ln sum exp(-kappa (h_i - m))`` with ``m = min h_i``,
        which is the same function (the shift cancels exactly, also in the
        derivatives) but never overflows.
    """
    if not hs:
        raise ConfigurationError("smooth_min needs at least one function")
    if not (kappa > 0):
        raise ConfigurationError(f"smooth_min sharpness kappa must be positive, got {kappa}")
    hs = [ca.SX(h) for h in hs]
    if len(hs) == 1:
        return hs[0]
    m = hs[0]
    for h in hs[1:]:
        m = ca.fmin(m, h)
    s = 0
    for h in hs:
        s = s + ca.exp(-kappa * (h - m))
    return m - ca.log(s) / kappa
