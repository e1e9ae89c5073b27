"""Projection operators that keep adaptive estimates inside stated bounds.

The adaptive law of the seed (Autenrieb, Fisher and Annaswamy 2026, "Design
of MRAC") is a gradient law ``theta' = Gamma y`` with ``y = -omega e' P B``.
Without projection the estimates are bounded only through the Lyapunov
argument; with known bounds on the ideal gains, projection keeps them inside
a box and gives the known estimation-error bounds that the EBSB and robust
filters need.

Box projection (element-wise, diagonal ``Gamma``).  With bounds
``lo <= theta* <= hi`` element-wise, the continuous-time operator sets the
rate of an element to zero when the element is at a bound and the rate
points outward::

    Proj(theta, y)_ij = 0        if (theta_ij >= hi_ij and y_ij > 0) or (theta_ij <= lo_ij and y_ij < 0)
                      = y_ij     otherwise.

It preserves the Lyapunov argument: ``(theta - theta*)_ij (Proj - y)_ij <= 0``
for every element, so ``tr((theta - theta*)' Gamma^-1 (Gamma Proj - Gamma y)) <= 0``
for a positive diagonal ``Gamma`` and ``V' <= -e' Q e`` still holds.  The
discrete step used by the MRAC block is ``clip(theta + h Gamma y, lo, hi)``,
the Euclidean (and, ``Gamma`` diagonal, the ``Gamma^-1``-weighted) projection
onto the box, which is non-expansive towards any ``theta*`` in the box:
``|clip(a) - theta*|_W <= |a - theta*|_W``.
"""

from __future__ import annotations

import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["BoxProjection", "NoProjection"]


class BoxProjection:
    """Element-wise box ``lo <= theta <= hi``.

    Parameters
    ----------
    lo, hi : ndarray
        Bounds, the shape of the estimate (``lo <= hi``).
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray) -> None:
        lo = np.asarray(lo, float)
        hi = np.asarray(hi, float)
        if lo.shape != hi.shape or np.any(lo > hi):
            raise ConfigurationError(f"box projection: lo and hi must have equal shapes and lo <= hi "
                                     f"(shapes {lo.shape}, {hi.shape})")
        self.lo, self.hi = lo, hi

    def contains(self, theta: np.ndarray, tol: float = 0.0) -> bool:
        """Whether ``theta`` is inside the box, to ``tol``.

        Parameters
        ----------
        theta : ndarray
            The estimate.
        tol : float
            Tolerance, in the estimate's unit.

        Returns
        -------
        bool
        """
        return bool(np.all(theta >= self.lo - tol) and np.all(theta <= self.hi + tol))

    def operator(self, theta: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Continuous-time projected rate (rate components pushing out of the box at a bound set to 0).

        Parameters
        ----------
        theta : ndarray
            The estimate.
        rate : ndarray
            The adaptive law's rate, the shape of ``theta`` (per second).

        Returns
        -------
        ndarray
        """
        out = np.array(rate, float, copy=True)
        out[((theta >= self.hi) & (rate > 0.0)) | ((theta <= self.lo) & (rate < 0.0))] = 0.0
        return out

    def step(self, theta: np.ndarray, rate: np.ndarray, h: float) -> None:
        """In place: ``theta <- clip(theta + h rate, lo, hi)``.

        Parameters
        ----------
        theta : ndarray
            The estimate., changed in place.
        rate : ndarray
            Its rate (per second).
        h : float
            Step [s].
        """
        theta += h * rate
        np.clip(theta, self.lo, self.hi, out=theta)


class NoProjection:
    """No projection: ``theta <- theta + h rate`` (the bounds are then only a stated assumption).

    Parameters
    ----------
    lo, hi : ndarray, optional
        The stated bounds (kept, not enforced).
    """

    def __init__(self, lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> None:
        self.lo, self.hi = lo, hi

    def contains(self, theta: np.ndarray, tol: float = 0.0) -> bool:
        """Always True: nothing is enforced.

        Parameters
        ----------
        theta : ndarray
            The estimate.
        tol : float
            Unused.

        Returns
        -------
        bool
        """
        return True

    def operator(self, theta: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """The rate unchanged (a copy).

        Parameters
        ----------
        theta : ndarray
            The estimate.
        rate : ndarray
            The adaptive law's rate.

        Returns
        -------
        ndarray
        """
        return np.array(rate, float, copy=True)

    def step(self, theta: np.ndarray, rate: np.ndarray, h: float) -> None:
        """In place: ``theta <- theta + h rate``.

        Parameters
        ----------
        theta : ndarray
            The estimate., changed in place.
        rate : ndarray
            Its rate (per second).
        h : float
            Step [s].
        """
        theta += h * rate
