"""Rigid-body quadcopter with four rotor thrusts and per-rotor effectiveness (the quadcopter examples).

Source: Autenrieb, Fisher, Annaswamy seed
(``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``), "Example:
Quadcopter Collision Avoidance" (adaptive control with the standard QP-CBF and
with the robust SOCP reference filter) and the damaged-quadcopter example of
"How does adaptive control work?".  The slides give no vehicle data; this is a
standard 6-DoF model with the project's numbers (a 1 kg, 0.2 m-arm vehicle):

.. math::

    m \\dot v &= R(\\phi, \\theta, \\psi) \\, [0, 0, \\textstyle\\sum_i \\lambda_i T_i]^T - [0, 0, m g]^T - c_d v, \\\\
    \\dot\\eta &= W(\\phi, \\theta) \\, \\omega, \\qquad
    I \\dot\\omega = M - \\omega \\times I \\omega, \\\\
    M &= \\big(l (\\lambda_2 T_2 - \\lambda_4 T_4),\\; l (\\lambda_3 T_3 - \\lambda_1 T_1),\\;
          k_m (\\lambda_1 T_1 - \\lambda_2 T_2 + \\lambda_3 T_3 - \\lambda_4 T_4)\\big),

in the "+" configuration (rotor 1 on the body ``+x`` arm, 2 on ``+y``, 3 on
``-x``, 4 on ``-y``; 1 and 3 spin the other way from 2 and 4), world frame
``x, y, z`` with ``z`` up, ZYX Euler angles ``eta = (phi, theta, psi)``,
``R = R_z(psi) R_y(theta) R_x(phi)`` and ``W`` the Euler-rate matrix.  ``T_i``
[N] are the commanded rotor thrusts, ``lambda_i`` the rotor effectiveness
(parameters ``lam1 .. lam4``, 1 when healthy; a damaged rotor is an
effectiveness below 1, also applied on the command connection by an
``effectiveness_loss`` block).  Parameters: ``m`` = 1 kg, ``Ixx = Iyy`` =
0.01 kg m^2, ``Izz`` = 0.018 kg m^2, ``l`` = 0.2 m, ``km`` = 0.02 m (yaw moment
per newton of thrust), ``cd`` = 0.1 kg/s (linear drag), ``g``.  The Euler
angles are plausible within +-80 deg of roll and pitch (the kinematics are
singular at 90 deg of pitch).
"""

from __future__ import annotations

import math

import casadi as ca

from testbed.models.base import PlantModel, Variable

__all__ = ["QuadcopterModel"]


class QuadcopterModel(PlantModel):
    """6-DoF quadcopter with per-rotor effectiveness, model name ``"quadcopter"`` (module docstring).

    States ``x, y, z`` [m], ``vx, vy, vz`` [m/s], ``phi, theta, psi`` [rad],
    ``p, q, r`` [rad/s]; inputs ``T1 .. T4`` [N]; outputs the states.
    """

    def __init__(self) -> None:
        names = ["m", "Ixx", "Iyy", "Izz", "l", "km", "cd", "g", "lam1", "lam2", "lam3", "lam4"]
        starts = [1.0, 0.01, 0.01, 0.018, 0.2, 0.02, 0.1, 9.80665, 1.0, 1.0, 1.0, 1.0]
        units = ["kg", "kg.m2", "kg.m2", "kg.m2", "m", "m", "kg/s", "m/s2", "", "", "", ""]
        descr = ["mass", "roll inertia", "pitch inertia", "yaw inertia", "arm length", "yaw moment per thrust",
                 "linear drag", "gravitational acceleration", "rotor 1 effectiveness (+x arm)",
                 "rotor 2 effectiveness (+y arm)", "rotor 3 effectiveness (-x arm)", "rotor 4 effectiveness (-y arm)"]
        params = [Variable(n, u, s, d) for n, u, s, d in zip(names, units, starts, descr)]
        p = ca.SX.sym("p", len(params))
        m, Ixx, Iyy, Izz, arm, km, cd, g0, l1, l2, l3, l4 = ca.vertsplit(p)
        x = ca.SX.sym("x", 12)
        u = ca.SX.sym("u", 4)
        vel = x[3:6]
        phi, th, psi = x[6], x[7], x[8]
        om = x[9:12]
        T = [l1 * u[0], l2 * u[1], l3 * u[2], l4 * u[3]]
        thrust = T[0] + T[1] + T[2] + T[3]
        cph, sph, cth, sth, cps, sps = ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th), ca.cos(psi), ca.sin(psi)
        # third column of R = Rz(psi) Ry(theta) Rx(phi): the body z axis in the world frame
        zb = ca.vertcat(cps * sth * cph + sps * sph, sps * sth * cph - cps * sph, cth * cph)
        acc = zb * thrust / m - ca.vertcat(0, 0, g0) - cd * vel / m
        W = ca.vertcat(ca.horzcat(1, sph * sth / cth, cph * sth / cth), ca.horzcat(0, cph, -sph),
                       ca.horzcat(0, sph / cth, cph / cth))
        inertia = ca.diag(ca.vertcat(Ixx, Iyy, Izz))
        M = ca.vertcat(arm * (T[1] - T[3]), arm * (T[2] - T[0]), km * (T[0] - T[1] + T[2] - T[3]))
        om_dot = ca.solve(inertia, M - ca.cross(om, ca.mtimes(inertia, om)))
        f = ca.vertcat(vel, acc, ca.mtimes(W, om), om_dot)
        f0 = ca.substitute(f, u, ca.SX.zeros(4))
        gm = ca.jacobian(f, u)
        states = [Variable(n, un, 0.0, d) for n, un, d in (
            ("x", "m", "position north/east x (world)"), ("y", "m", "position y (world)"), ("z", "m", "altitude"),
            ("vx", "m/s", "velocity x"), ("vy", "m/s", "velocity y"), ("vz", "m/s", "velocity z"),
            ("phi", "rad", "roll"), ("theta", "rad", "pitch"), ("psi", "rad", "yaw"),
            ("p", "rad/s", "roll rate"), ("q", "rad/s", "pitch rate"), ("r", "rad/s", "yaw rate"))]
        lim = math.radians(80.0)
        outputs = [Variable(s.name, s.unit, description=s.description,
                            lower=-lim if s.name in ("phi", "theta") else -math.inf,
                            upper=lim if s.name in ("phi", "theta") else math.inf) for s in states]
        inputs = [Variable(f"T{i + 1}", "N", 0.0, f"commanded thrust of rotor {i + 1}") for i in range(4)]
        super().__init__(
            "quadcopter", states=states, inputs=inputs, parameters=params, outputs=outputs, x=x, u=u, p=p, f=f,
            h=ca.SX(x), f0=f0, g=gm, description="6-DoF quadcopter, + configuration, per-rotor effectiveness",
            source="Autenrieb/Fisher/Annaswamy seed, quadcopter examples (vehicle data: this project)",
            default_max_step=2e-3, default_step=1e-2)
