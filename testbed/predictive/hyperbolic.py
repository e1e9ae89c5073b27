"""Hyperbolic functions written with one ``exp`` each, for expressions generated to C.

A prediction evaluates the escape controller four times per RK4 step and the
terrain at five samples per step, several hundred steps per filter step; in
the generated C, libm's ``tanh`` (an ``expm1``, a division and range
branches) costs about three times an ``exp``, and ``cosh``/``sinh`` of the same
argument are separate calls.  These forms evaluate the same functions from
one exponential of a non-positive argument, so nothing overflows:

    e = exp(-2 |z|),   tanh z = s (1 - e) / (1 + e),   sech^2 z = 4 e / (1 + e)^2,
    e1 = exp(-|z|),    sech z = 2 e1 / (1 + e1^2),

with ``s = 1`` for ``z >= 0`` and ``-1`` otherwise, and ``|z|`` written as
``s z``.  ``s`` is a selector, not ``sign(z)`` (whose derivative casadi takes
as zero and whose value at ``z = 0`` is 0): the derivatives casadi forms from
these expressions are those of the functions themselves everywhere,
``tanh' = 4 e / (1 + e)^2 = 1`` at ``z = 0`` included.  A NaN argument gives
NaN.  The derivatives of ``exp`` are ``exp`` itself, so the sensitivities and
the controller's own Jacobian (the ``dx6d/dx`` of the UAM escape law) add no
transcendental call.

Accuracy (IEEE double, ``u = 2^-53``): glibc's ``exp`` is within about one
ulp; the rest is one subtraction, one addition and one division, so
``tanh_e`` is within about ``4 u`` of ``tanh`` absolutely for every ``z``
(relative to ``tanh z`` the error grows as ``z -> 0``, where ``1 - e``
cancels: these forms are for places where the absolute accuracy is what
counts, a height, a pitch reference), and ``sech_e``, ``sech2_e`` are within
a few ulps relatively.  ``tests/test_predictive_hyperbolic.py`` checks,
against libm over ``|z| <= 800``: ``tanh`` within ``5 u`` absolutely (2 u
measured), ``sech`` within ``8 u`` and ``sech^2`` within ``10 u``
relatively (4 u and 7.3 u measured, the reference's own rounding included),
the derivatives within ``12 u``-``24 u`` of their closed forms, and the UAM
PB-CBF's outputs within ``1e-9`` of the same filter on libm's functions.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["sech", "tanh", "tanh_sech2"]


def _selector(z):
    return 2.0 * (z >= 0) - 1.0


def tanh(z):
    """``tanh(z)`` from one ``exp`` (casadi expression; see the module docstring)."""
    return tanh_sech2(z)[0]


def tanh_sech2(z):
    """``(tanh z, sech(z)^2)`` from one shared ``exp(-2 |z|)`` (casadi expressions)."""
    s = _selector(z)
    e = ca.exp(-2.0 * (s * z))
    d = 1.0 + e
    return s * ((1.0 - e) / d), 4.0 * e / (d * d)


def sech(z):
    """``sech(z) = 1 / cosh(z)`` from one ``exp(-|z|)`` (casadi expression)."""
    e = ca.exp(-(_selector(z) * z))
    return 2.0 * e / (1.0 + e * e)
