"""The transonic missile's airframe in the horizontal plane, with planar kinematics (cooperative-missile case).

Source: Autenrieb, Fisher, Annaswamy seed
(``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``), "Further
example: Collision avoidance for cooperative missiles" (J. Autenrieb and
M. Spiller, *Decentralized CBF-Based Safety Filters for Collision Avoidance of
Cooperative Missile Systems with Input Constraints*, ACC 2026).  The slide
shows two figures only (with and without the safety filters).  This model is
the project's missile (:class:`testbed.models.MissileModel`, the seed's case
study 1) turned into the yaw plane, which an axisymmetric airframe makes the
same short-period dynamics, plus planar point-mass kinematics:

.. math::

    \\dot\\beta &= \\frac{QS}{mV}(C_{Z,\\alpha}\\beta + C_{Z,\\delta}\\Lambda\\delta) + r, \\\\
    \\dot r &= \\frac{QSd}{I}\\Big(C_{M,\\alpha}\\beta + C_{M,q}\\frac{d}{2V} r
              + C_{M,\\delta}\\Lambda\\delta\\Big), \\\\
    \\dot\\chi &= -\\frac{QS}{mV}(C_{Z,\\alpha}\\beta + C_{Z,\\delta}\\Lambda\\delta) = a / V, \\qquad
    \\dot x = V\\cos\\chi, \\qquad \\dot y = V\\sin\\chi,

with the second-order fin actuator of the pitch model.  ``beta`` and ``r``
carry the pitch model's sign convention (``beta`` plays ``alpha``, ``r``
plays ``q``), so a positive ``beta`` turns the missile left (``chi``, the
heading from the x axis, increases) and the seed's attitude controller works
on them unchanged.  ``a`` is the lateral acceleration (output ``a_lat``, m/s^2,
positive to the left).  Speed and altitude are constant parameters; the
aerodynamic tables are those of :func:`testbed.models.missile.missile_tables`.
"""

from __future__ import annotations

import math

import casadi as ca

from testbed.models.base import PlantModel, Variable
from testbed.models.missile import missile_aero, missile_parameters, missile_tables

__all__ = ["MissilePlanarModel"]


class MissilePlanarModel(PlantModel):
    """Yaw-plane airframe with fin actuator and planar kinematics, model name ``"missile_planar"``.

    States ``x, y`` [m], ``chi`` [rad] (heading from the x axis), ``beta`` [rad],
    ``r`` [rad/s], ``delta`` [rad], ``delta_dot`` [rad/s]; input ``delta_cmd``
    [rad]; outputs the states, ``a_lat`` [m/s^2] and ``Mach``.  Parameters as
    :class:`testbed.models.MissileModel` (``V``, ``altitude``, ``Lambda``, ``m``,
    ``Iyy`` (here the yaw inertia), ``S``, ``d``, ``omega_a``, ``zeta_a``, ``g``).
    """

    def __init__(self) -> None:
        t = missile_tables()
        params = missile_parameters(t, v_text="airspeed (constant)",
                                    inertia_text="yaw moment of inertia (= pitch, axisymmetric airframe)",
                                    g_text="gravitational acceleration (not used in the planar model)")
        p = ca.SX.sym("p", len(params))
        V, alt, Lam, m, Iyy, S, dref, wa, za, _g = ca.vertsplit(p)
        mach, Q, CZa, CZd, CMa, CMq, CMd = missile_aero(t, V, alt)
        x = ca.SX.sym("x", 7)
        px, py, chi, beta, r, delta, ddelta = ca.vertsplit(x)
        u = ca.SX.sym("u", 1)
        zf = Q * S / (m * V)
        cz = CZa * beta + CZd * Lam * delta
        chi_dot = -zf * cz
        f = ca.vertcat(V * ca.cos(chi), V * ca.sin(chi), chi_dot, zf * cz + r,
                       Q * S * dref / Iyy * (CMa * beta + CMq * dref / (2.0 * V) * r + CMd * Lam * delta),
                       ddelta, wa**2 * (u[0] - delta) - 2.0 * za * wa * ddelta)
        f0 = ca.substitute(f, u, ca.SX.zeros(1))
        g = ca.vertcat(0, 0, 0, 0, 0, 0, wa**2)
        states = [Variable("x", "m", 0.0, "position east"), Variable("y", "m", 0.0, "position north"),
                  Variable("chi", "rad", 0.0, "heading from the x axis (counter-clockwise)"),
                  Variable("beta", "rad", 0.0, "incidence in the yaw plane (pitch-model sign: > 0 turns left)"),
                  Variable("r", "rad/s", 0.0, "yaw rate (pitch-model sign)"),
                  Variable("delta", "rad", 0.0, "fin deflection"),
                  Variable("delta_dot", "rad/s", 0.0, "fin deflection rate")]
        outputs = [Variable(s.name, s.unit, description=s.description) for s in states]
        # the aerodynamics are linear in the incidence (small-angle model): beyond +-90 deg they mean nothing
        outputs[3] = Variable("beta", "rad", description=states[3].description, lower=-math.pi / 2,
                              upper=math.pi / 2)
        outputs += [Variable("a_lat", "m/s2", description="lateral acceleration V chi' (> 0 to the left)"),
                    Variable("Mach", "", description="Mach number")]
        h = ca.vertcat(x, V * chi_dot, mach)
        super().__init__(
            "missile_planar", states=states, inputs=[Variable("delta_cmd", "rad", 0.0, "commanded fin deflection")],
            parameters=params, outputs=outputs, x=x, u=u, p=p, f=f, h=h, f0=f0, g=g,
            description="transonic missile, yaw-plane short period with actuator and planar kinematics",
            source="Autenrieb/Fisher/Annaswamy seed, case study 1 airframe; cooperative-missiles example (planar "
                   "kinematics, this project)",
            default_max_step=5e-4, default_step=2e-3)
