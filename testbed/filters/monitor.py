"""Signal monitors: running extremes of a signal and when they occurred.

Campaign criteria are one-sided checks on recorded signals (``max <= limit``,
``min >= limit``, ...).  A published figure such as "v peaks at about
22.99 m/s near t = 5.18 s" is two-sided and has a time; with
:class:`ExtremumMonitor` it becomes two ``tracking`` criteria on the
monitor's final outputs (``|max - 22.99| <= 1 %``, ``|t_max - 5.18| <= 1 %``).
"""

from __future__ import annotations

import math

from testbed.core.block import PythonBlock


class ExtremumMonitor(PythonBlock):
    """Running maximum and minimum of the input ``u`` and the times they were reached.

    Outputs at ``t_k`` include the sample ``u(t_k)`` (direct feedthrough): ``max``, ``t_max``, ``min``,
    ``t_min``.  Ties keep the first time.  Samples before ``t_start`` are ignored (outputs are NaN-free:
    ``u`` itself and ``t`` until the first counted sample).

    Parameters
    ----------
    name : str
        Block name.
    unit : str
        Unit of ``u``, ``max`` and ``min``.
    t_start : float
        First time [s] that counts.
    """

    def __init__(self, name: str, unit: str = "", t_start: float = 0.0, *, step_size: float | None = None) -> None:
        super().__init__(name, inputs=[("u", unit)], outputs=[("max", unit), ("t_max", "s"), ("min", unit),
                                                              ("t_min", "s")], step_size=step_size)
        self.t_start = float(t_start)
        self._state = [-math.inf, 0.0, math.inf, 0.0]

    def initialize(self, t0: float) -> None:
        self._state = [-math.inf, t0, math.inf, t0]

    def outputs_at(self, t, u):
        hi, thi, lo, tlo = self._state
        x = u[0]
        if t < self.t_start:
            return (x, t, x, t) if hi == -math.inf else (hi, thi, lo, tlo)
        if x > hi:
            hi, thi = x, t
        if x < lo:
            lo, tlo = x, t
        return (hi, thi, lo, tlo)

    def update(self, t, h, u):
        if t >= self.t_start:
            self._state = list(self.outputs_at(t, u))


class MonotoneMonitor(PythonBlock):
    """How far a signal has moved against a given direction: the largest reversal so far.

    For ``direction = "decreasing"`` the output ``reversal`` at ``t_k`` is
    ``max_{j <= k} (u(t_j) - min_{i <= j} u(t_i))`` (0 while ``u`` has never risen
    above its running minimum); for ``"increasing"`` the mirror image.  A
    criterion ``max reversal <= 0`` states that the sampled signal is monotone.
    Outputs include the current sample (direct feedthrough): ``reversal`` and
    ``extreme`` (the running minimum, or maximum).  Samples before ``t_start``
    are ignored.

    Parameters
    ----------
    name : str
        Block name.
    direction : {"decreasing", "increasing"}
        The direction the signal is expected to move in.
    unit : str
        Unit of ``u``.
    t_start : float
        First time [s] that counts.
    """

    def __init__(self, name: str, direction: str = "decreasing", unit: str = "", t_start: float = 0.0, *,
                 step_size: float | None = None) -> None:
        from testbed.core.errors import ConfigurationError

        if direction not in ("decreasing", "increasing"):
            raise ConfigurationError(f"block {name!r}: direction must be 'decreasing' or 'increasing', "
                                     f"got {direction!r}")
        super().__init__(name, inputs=[("u", unit)], outputs=[("reversal", unit), ("extreme", unit)],
                         step_size=step_size)
        self.sign = 1.0 if direction == "decreasing" else -1.0
        self.t_start = float(t_start)
        self._state = [math.inf, 0.0]

    def initialize(self, t0: float) -> None:
        self._state = [math.inf, 0.0]

    def outputs_at(self, t, u):
        ext, rev = self._state
        s = self.sign
        x = s * u[0]
        if t < self.t_start:
            return (0.0, u[0]) if ext == math.inf else (rev, s * ext)
        if x < ext:
            ext = x
        d = x - ext
        if d > rev:
            rev = d
        return (rev, s * ext)

    def update(self, t, h, u):
        if t >= self.t_start:
            rev, ext = self.outputs_at(t, u)
            self._state = [self.sign * ext, rev]
