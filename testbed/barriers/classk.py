"""Class-K functions for barrier conditions.

A barrier condition reads ``psi' >= -alpha(psi)``.  ``alpha`` must be zero at
zero and strictly increasing; an *extended* class-K function is defined on the
whole real line, so the condition also makes the safe set attractive from
outside (Xiao, Cassandras & Belta survey, Def. 2.1 and the remark after
Def. 3.1; Maiani et al., footnote to eq. 4).

Every function here acts on casadi SX expressions and on floats, and
declares its smoothness at zero: an HOCBF of relative degree ``r`` needs
``alpha_i`` differentiable ``r - i`` times (survey, eq. 6), which the
barrier builder checks.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError


class ClassK:
    """Base class: a scalar extended class-K function ``alpha(s)``.

    Attributes
    ----------
    smoothness : float
        Number of continuous derivatives everywhere (``math.inf`` for
        analytic functions).
    """

    smoothness: float = math.inf

    def __call__(self, s):
        raise NotImplementedError

    def describe(self) -> str:
        """The function in words, with its gains, for messages and reports."""
        return type(self).__name__


def _gain(what: str, gamma):
    """A positive finite float, or a scalar casadi symbol (a tunable parameter of the design model)."""
    if isinstance(gamma, ca.SX):
        if gamma.numel() != 1 or not gamma.is_symbolic():
            raise ConfigurationError(f"{what}: a symbolic gain must be one parameter symbol, got {gamma}")
        return gamma
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.floating, np.integer)) \
            or not (gamma > 0 and math.isfinite(gamma)):
        raise ConfigurationError(f"{what} must be positive and finite, got {gamma!r}")
    return float(gamma)


class Linear(ClassK):
    """``alpha(s) = gamma * s`` with ``gamma > 0`` (the usual exponential rate).

    ``gamma`` may also be a tunable parameter symbol of the design model (``model["b.gamma1"]``,
    see :meth:`DesignModel.with_parameters`); its value must then stay positive.

    Parameters
    ----------
    gamma : float or casadi.SX
        Gain ``> 0``, in 1/s for a barrier of the state's unit per second.
    """

    def __init__(self, gamma) -> None:
        self.gamma = _gain("Linear class-K gain", gamma)

    def __call__(self, s):
        return self.gamma * s

    def describe(self) -> str:
        g = self.gamma
        return f"Linear(gamma={g:g})" if isinstance(g, float) else f"Linear(gamma={g})"


class Power(ClassK):
    """``alpha(s) = gamma * sign(s) * |s|**p`` (odd extension, sign preserving).

    Parameters
    ----------
    gamma : float
        Gain, ``> 0``.
    p : float
        Exponent, ``> 0``.  ``p < 1`` gives finite-time convergence to the
        boundary but is not differentiable at zero; an odd integer ``p`` is
        analytic.

    Notes
    -----
    Smoothness at zero: analytic for odd integer ``p``; for even integer
    ``p`` ``p - 1`` continuous derivatives; otherwise ``ceil(p) - 1``.
    """

    def __init__(self, gamma, p: float) -> None:
        gamma = _gain("Power class-K gain", gamma)
        if not (p > 0 and math.isfinite(p)):
            raise ConfigurationError(f"Power class-K exponent must be positive and finite, got {p}")
        self.gamma, self.p = gamma, float(p)
        if self.p.is_integer():
            self.smoothness = math.inf if int(self.p) % 2 == 1 else self.p - 1
        else:
            self.smoothness = math.ceil(self.p) - 1

    def __call__(self, s):
        if isinstance(s, (ca.SX, ca.MX, ca.DM)):
            if self.p.is_integer() and int(self.p) % 2 == 1:
                return self.gamma * s ** int(self.p)
            return self.gamma * ca.sign(s) * ca.fabs(s) ** self.p
        return self.gamma * np.sign(s) * np.abs(s) ** self.p

    def describe(self) -> str:
        g = self.gamma
        return f"Power(gamma={g:g}, p={self.p:g})" if isinstance(g, float) else f"Power(gamma={g}, p={self.p:g})"


class ExtendedClassK(ClassK):
    """A user-given extended class-K function, checked on a grid.

    Parameters
    ----------
    fn : callable
        ``fn(s)`` on SX and floats, for example ``lambda s: 2 * ca.atan(s)``
        (casadi functions accept floats too).
    name : str
        How :meth:`describe` names the function.
    smoothness : float
        Continuous derivatives the user vouches for (default analytic).
    check_range : float
        The grid ``[-check_range, check_range]`` on which ``fn(0) = 0`` and
        strict monotonicity are checked.

    Raises
    ------
    ConfigurationError
        If ``fn(0) != 0`` or ``fn`` is not strictly increasing on the grid.
    """

    def __init__(self, fn: Callable, *, smoothness: float = math.inf, check_range: float = 100.0,
                 name: str = "custom") -> None:
        self.fn, self.smoothness, self.name = fn, float(smoothness), name
        s = ca.SX.sym("s")
        try:
            f = ca.Function("alpha", [s], [fn(s)])
        except Exception as exc:  # noqa: BLE001 - report what the user gave
            raise ConfigurationError(f"class-K function {name!r} does not accept casadi SX: {exc}") from exc
        grid = np.concatenate([-np.logspace(-6, 0, 50)[::-1], [0.0], np.logspace(-6, 0, 50)]) * check_range
        vals = np.array([float(f(g)) for g in grid])
        if abs(float(f(0.0))) > 1e-12:
            raise ConfigurationError(f"class-K function {name!r}: alpha(0) = {float(f(0.0))}, expected 0")
        if not np.all(np.diff(vals) > 0):
            bad = grid[1:][np.diff(vals) <= 0][0]
            raise ConfigurationError(f"class-K function {name!r} is not strictly increasing near s = {bad:g}")

    def __call__(self, s):
        return self.fn(s)

    def describe(self) -> str:
        return f"ExtendedClassK({self.name})"


def as_class_k(a) -> ClassK:
    """Accept a :class:`ClassK` or a positive number (meaning :class:`Linear`).

    Parameters
    ----------
    a : ClassK or float
        The function, or the gain of a linear one.

    Returns
    -------
    ClassK
    """
    if isinstance(a, ClassK):
        return a
    if isinstance(a, (int, float)) and not isinstance(a, bool):
        return Linear(float(a))
    raise ConfigurationError(f"expected a class-K function or a positive gain, got {a!r}")
