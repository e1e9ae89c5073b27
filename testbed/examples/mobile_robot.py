"""A point robot driven towards a goal, the nominal of the survey's robot example (Xiao et al., Fig. 1).

:class:`GoToGoal`: the force ``F = m (k_p (p_goal - p) - k_d v)`` per axis [N], optionally saturated, for a
point mass ``m p'' = F`` (the built-in ``point_mass`` FMU with ``k = b = 0``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError

__all__ = ["GoToGoal"]


class GoToGoal(PythonBlock):
    """PD towards a goal point in the plane: inputs ``x, y`` [m], ``vx, vy`` [m/s]; outputs ``ux, uy`` [N].

    Parameters
    ----------
    name : str
    goal : sequence of float
        ``(x, y)`` of the goal [m].
    kp : float
        Position gain [1/s^2].
    kd : float
        Velocity gain [1/s].
    mass : float
        Mass of the robot [kg] (the force per unit acceleration).
    u_max : float, optional
        Per-axis saturation of the nominal force [N] (none by default: the safety filter applies the robot's bounds).
    """

    def __init__(self, name: str, goal: Sequence[float], kp: float = 1.0, kd: float = 1.0, mass: float = 1.0,
                 u_max: float | None = None, *, step_size: float | None = None) -> None:
        g = [float(v) for v in goal]
        if len(g) != 2 or not all(math.isfinite(v) for v in g):
            raise ConfigurationError(f"block {name!r}: goal must be two finite numbers (x, y), got {goal!r}")
        if not (mass > 0 and math.isfinite(mass)):
            raise ConfigurationError(f"block {name!r}: mass must be positive, got {mass}")
        for nm, v in (("kp", kp), ("kd", kd)):
            if not (v >= 0 and math.isfinite(v)):
                raise ConfigurationError(f"block {name!r}: {nm} must be finite and >= 0, got {v}")
        if u_max is not None and not (u_max > 0):
            raise ConfigurationError(f"block {name!r}: u_max must be positive, got {u_max}")
        super().__init__(name, [Port("x", "m"), Port("y", "m"), Port("vx", "m/s"), Port("vy", "m/s")],
                         [Port("ux", "N"), Port("uy", "N")], step_size=step_size)
        self.goal, self.u_max = g, u_max
        self.kp, self.kd = float(kp) * float(mass), float(kd) * float(mass)

    def outputs_at(self, t, u):
        kp, kd, (gx, gy) = self.kp, self.kd, self.goal
        ux = kp * (gx - u[0]) - kd * u[2]
        uy = kp * (gy - u[1]) - kd * u[3]
        lim = self.u_max
        if lim is not None:
            ux, uy = min(max(ux, -lim), lim), min(max(uy, -lim), lim)
        return (ux, uy)
