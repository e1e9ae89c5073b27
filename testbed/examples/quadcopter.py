"""Quadcopter under MRAC with reference-level safety filters: the inner loop and the case's helpers.

Source: Autenrieb, Fisher, Annaswamy seed, "Example: Quadcopter Collision
Avoidance" (adaptive control with the standard QP-CBF against adaptive control
with the robust SOCP reference filter) and the damaged-quadcopter example of
"How does adaptive control work?".  The slides show figures only; the
architecture is this project's reading, the seed's "safe adaptive controller
with open-loop reference model" on the horizontal motion:

* plant: :class:`testbed.models.QuadcopterModel` (FMU ``quadcopter``, 6-DoF,
  four rotor thrusts);
* inner loop (:class:`QuadInnerLoop`): altitude PID, attitude PID (roll,
  pitch, yaw held at 0) and the "+" mixer; it turns commanded horizontal
  accelerations into tilt and rotor thrusts, with integral action that takes
  up a damaged rotor's lost moment;
* outer loop: the project's MRAC (``kind = "mrac"``) on the horizontal plane,
  plant class ``x'' = lam a_cmd`` per axis (a double integrator with unknown
  effectiveness ``lam``; the inner loop, drag and a damaged rotor are outside
  the class), and the reference filter (``kind = "reference_filter"``) between
  the waypoint command and the MRAC, with a pillar barrier around an obstacle.
"""

from __future__ import annotations

import math

from testbed.core.block import PythonBlock
from testbed.core.errors import ConfigurationError

__all__ = ["QuadInnerLoop"]

_G = 9.80665


class QuadInnerLoop(PythonBlock):
    """Altitude and attitude PID with the "+" mixer: commanded accelerations to rotor thrusts.

    Inputs ``ax_cmd``, ``ay_cmd`` [m/s^2] (world horizontal accelerations),
    ``z_ref`` [m], and the vehicle's ``z, vz, phi, theta, psi, p, q, r``.
    Outputs ``T1 .. T4`` [N] (clipped to ``[0, T_max]``), ``phi_cmd``,
    ``theta_cmd`` [rad].

    Tilt commands (small angles, yaw ``psi``): ``theta_c = (ax cos psi + ay sin
    psi) / g``, ``phi_c = (ax sin psi - ay cos psi) / g``, limited to
    ``tilt_max``; collective ``T = m (g + kpz (z_ref - z) - kdz vz + kiz int) /
    (cos phi cos theta)``; moments ``tau = I (kp e - kd omega + ki int e)`` per
    axis; the mixer inverts ``T = sum T_i``, ``tau_x = l (T2 - T4)``,
    ``tau_y = l (T3 - T1)``, ``tau_z = km (T1 - T2 + T3 - T4)``.  Integrators are
    clamped (anti-windup) and advanced at the block's step.

    Parameters
    ----------
    name : str
        Block name.
    m, Ixx, Iyy, Izz, arm, km : float
        The vehicle's data (as :class:`testbed.models.QuadcopterModel`; ``arm`` is its ``l``).
    omega_att : float
        Attitude loop bandwidth [rad/s]: ``kp = omega^2``, ``kd = 1.6 omega``, ``ki = 0.15 omega^3``.
    T_max : float
        Largest thrust of one rotor [N].
    tilt_max_deg : float
        Tilt command limit [deg].
    """

    def __init__(self, name: str, m: float = 1.0, Ixx: float = 0.01, Iyy: float = 0.01, Izz: float = 0.018,
                 arm: float = 0.2, km: float = 0.02, omega_att: float = 12.0, T_max: float = 8.0,
                 tilt_max_deg: float = 25.0, *, step_size: float | None = None) -> None:
        for what, v in (("m", m), ("Ixx", Ixx), ("Iyy", Iyy), ("Izz", Izz), ("arm", arm), ("km", km),
                        ("omega_att", omega_att), ("T_max", T_max), ("tilt_max_deg", tilt_max_deg)):
            if not (v > 0 and math.isfinite(v)):
                raise ConfigurationError(f"block {name!r}: {what} must be positive, got {v}")
        ins = [("ax_cmd", "m/s2"), ("ay_cmd", "m/s2"), ("z_ref", "m"), ("z", "m"), ("vz", "m/s"), ("phi", "rad"),
               ("theta", "rad"), ("psi", "rad"), ("p", "rad/s"), ("q", "rad/s"), ("r", "rad/s")]
        outs = [(f"T{i + 1}", "N") for i in range(4)] + [("phi_cmd", "rad"), ("theta_cmd", "rad")]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.m, self.I, self.arm, self.km = float(m), (float(Ixx), float(Iyy), float(Izz)), float(arm), float(km)
        w = float(omega_att)
        self.kp, self.kd, self.ki = w * w, 1.6 * w, 0.15 * w ** 3
        self.kpz, self.kdz, self.kiz = 4.0, 3.2, 1.5
        self.T_max, self.tilt = float(T_max), math.radians(tilt_max_deg)
        self._int = [0.0, 0.0, 0.0, 0.0]  # roll, pitch, yaw, altitude

    def initialize(self, t0: float) -> None:
        self._int = [0.0, 0.0, 0.0, 0.0]

    def _errors(self, u):
        ax, ay, zr, z, vz, phi, th, psi = u[:8]
        c, s = math.cos(psi), math.sin(psi)
        lim = self.tilt
        th_c = min(max((ax * c + ay * s) / _G, -lim), lim)
        ph_c = min(max((ax * s - ay * c) / _G, -lim), lim)
        return (ph_c - phi, th_c - th, -psi, zr - z), (ph_c, th_c)

    def outputs_at(self, t, u):
        (e_ph, e_th, e_ps, e_z), (ph_c, th_c) = self._errors(u)
        vz, phi, th = u[4], u[5], u[6]
        p, q, r = u[8], u[9], u[10]
        ip, it, iy, iz = self._int
        Ix, Iy, Iz = self.I
        T = self.m * (_G + self.kpz * e_z - self.kdz * vz + self.kiz * iz) / max(math.cos(phi) * math.cos(th), 0.5)
        tx = Ix * (self.kp * e_ph - self.kd * p + self.ki * ip)
        ty = Iy * (self.kp * e_th - self.kd * q + self.ki * it)
        tz = Iz * (0.3 * self.kp * e_ps - 0.6 * self.kd * r + 0.1 * self.ki * iy)
        a, b, c = T / 4.0, 1.0 / (2.0 * self.arm), 1.0 / (4.0 * self.km)
        Ts = (a - ty * b + tz * c, a + tx * b - tz * c, a + ty * b + tz * c, a - tx * b - tz * c)
        hi = self.T_max
        return (*(min(max(v, 0.0), hi) for v in Ts), ph_c, th_c)

    def update(self, t, h, u):
        (e_ph, e_th, e_ps, e_z), _ = self._errors(u)
        clamp = (0.5, 0.5, 1.0, 2.0)
        for i, e in enumerate((e_ph, e_th, e_ps, e_z)):
            self._int[i] = min(max(self._int[i] + h * e, -clamp[i]), clamp[i])
