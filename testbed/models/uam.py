"""3-DoF longitudinal model of a quadrotor air taxi (urban air mobility).

Source: Mesbah, Roshanian, Ginchev, *Obstacle Avoidance for Multirotor
Urban Air Mobility via Prediction-Based Control Barrier Functions*
(seed ``pb-cbf-uam-obstacle-avoidance-mesbah-roshanian-ginchev-2026``),
Section 3.

Equations of motion in the vertical plane (eq. 14), drag ``D = m c v^2``
opposite to the velocity (eq. 15):

.. math::

    m\\ddot x = (T_1 + T_2)\\sin\\theta - \\frac{v_x}{v} D, \\quad
    m\\ddot y = (T_1 + T_2)\\cos\\theta - \\frac{v_y}{v} D - W, \\quad
    \\dot\\theta = \\omega, \\quad I_y\\dot\\omega = \\tfrac12 L (T_1 - T_2).

With ``u1 = (T1 + T2)/m``, ``u2 = (T1 - T2)/m`` (eq. 19), ``l = 2 I_y/(m L)``
and ``u_bar = g T_max / (2 W)`` (eq. 18), the state-space form (eq. 20) for
``x = [x, y, vx, vy, theta, omega]`` is

.. math::

    \\dot x = \\big[x_3,\\; x_4,\\; u_1\\sin x_5 - c x_3 v,\\;
              u_1\\cos x_5 - c x_4 v - g,\\; x_6,\\; u_2/l\\big]^T,
    \\quad v = \\sqrt{x_3^2 + x_4^2},

control-affine with ``G(x)`` of eq. 21 (``G[2, 0] = sin x5``,
``G[3, 0] = cos x5``, ``G[5, 1] = 1/l``), subject to ``0 <= u1 <= 2 u_bar``,
``-u_bar <= u2 <= u_bar`` (eq. 20).  The drag constant follows from level
flight at maximum speed (eqs. 16-17):
``c = g / v_max^2 * sqrt((T_max/W)^2 - 1)``.

The seed's text lost its minus signs; the signs above are the ones for which
the escape-controller analysis of Section 4.2 (Lemma 1: ``x5d = -theta0
tanh(x3/v0)`` gives ``x3 x3' < 0``) is consistent, i.e. positive ``theta``
tilts thrust towards ``+x`` and ``y`` points up.

Implementation detail: the speed is computed as ``sqrt(vx^2 + vy^2 + eps^2) - eps``
with ``eps = 1e-12 m/s`` (within ``eps`` of the exact speed), so that ``df/dx``
is finite at zero velocity, where the escape set of Section 4.1 lies; the
exact ``sqrt`` has a 0/0 derivative there.

Parameters (Table 1): ``g = 9.81 m/s^2``, ``m = 2915 kg``,
``Iy = 23000 kg m^2``, ``L = 11.67 m``, ``T_max/W = 1.5``,
``v_max = 170 km/h``; hence ``c = 4.919e-3 1/m``, ``l = 1.3522 m``,
``u_bar = 7.3575 m/s^2``.
"""

from __future__ import annotations

import casadi as ca

from testbed.models.base import PlantModel, Variable

__all__ = ["UAMModel", "uam_constants"]

#: speed regularisation in m/s: v = sqrt(vx^2 + vy^2 + eps^2) - eps (differs from |v| by < eps)
_EPS_V = 1e-12


def uam_constants(p):
    """Derived constants ``(c [1/m], l [m], u_bar [m/s^2])`` from ``p = [g, m, Iy, L, TW, v_max]``.

    Works on numbers and on casadi expressions.

    Parameters
    ----------
    p : sequence of float or casadi.SX
        The parameters ``[g, m, Iy, L, TW, v_max]``.
    """
    g, m, Iy, L, tw, vmax = (p[i] for i in range(6))
    c = g / vmax**2 * ca.sqrt(tw**2 - 1.0)
    ell = 2.0 * Iy / (m * L)
    ubar = 0.5 * g * tw
    return c, ell, ubar


class UAMModel(PlantModel):
    """Planar quadrotor air taxi (eq. 20 of the seed), model name ``"uam"``.

    States ``x, y, vx, vy, theta, omega`` (m, m, m/s, m/s, rad, rad/s), with
    ``y`` the altitude (up); inputs ``u1`` (total thrust per unit mass, m/s^2,
    start ``g``: hover) and ``u2`` (thrust difference per unit mass, m/s^2);
    outputs equal the states.  Input bounds ``[0, 2 u_bar]`` and
    ``[-u_bar, u_bar]`` are recorded as metadata (``Variable.lower/upper``,
    :meth:`PlantModel.input_bounds` and the expressions
    ``input_lower_expr``/``input_upper_expr``), not enforced.
    """

    def __init__(self) -> None:
        params = [
            Variable("g", "m/s2", 9.81, "gravitational acceleration"),
            Variable("m", "kg", 2915.0, "mass"),
            Variable("Iy", "kg.m2", 23000.0, "pitch moment of inertia"),
            Variable("L", "m", 11.67, "fore-aft motor distance"),
            Variable("T_max_over_W", "", 1.5, "maximum thrust to weight ratio"),
            Variable("v_max", "m/s", 170.0 / 3.6, "maximum cruise speed"),
        ]
        x = ca.SX.sym("x", 6)
        u = ca.SX.sym("u", 2)
        p = ca.SX.sym("p", len(params))
        c, ell, ubar = uam_constants(ca.vertsplit(p))
        g = p[0]
        x3, x4, x5, x6 = x[2], x[3], x[4], x[5]
        # speed, regularised so that jacobians stay finite at zero velocity (hover, escape set)
        v = ca.sqrt(x3**2 + x4**2 + _EPS_V**2) - _EPS_V
        f0 = ca.vertcat(x3, x4, -c * x3 * v, -c * x4 * v - g, x6, 0)
        G = ca.SX.zeros(6, 2)
        G[2, 0] = ca.sin(x5)
        G[3, 0] = ca.cos(x5)
        G[5, 1] = 1.0 / ell
        f = ca.vertcat(x3, x4, u[0] * ca.sin(x5) - c * x3 * v, u[0] * ca.cos(x5) - c * x4 * v - g,
                       x6, u[1] / ell)
        self.constants_fun = ca.Function("uam_constants", [p], [c, ell, ubar], ["p"], ["c", "l", "u_bar"])
        states = [
            Variable("x", "m", 0.0, "horizontal position"),
            Variable("y", "m", 0.0, "altitude (up)"),
            Variable("vx", "m/s", 0.0, "horizontal velocity"),
            Variable("vy", "m/s", 0.0, "vertical velocity (up)"),
            Variable("theta", "rad", 0.0, "pitch angle (positive tilts thrust to +x)"),
            Variable("omega", "rad/s", 0.0, "pitch rate"),
        ]
        outputs = [Variable(s.name, s.unit, description=s.description) for s in states]
        inputs = [
            Variable("u1", "m/s2", 9.81, "total thrust per unit mass (T1 + T2)/m"),
            Variable("u2", "m/s2", 0.0, "thrust difference per unit mass (T1 - T2)/m"),
        ]
        super().__init__(
            "uam", states=states, inputs=inputs, parameters=params, outputs=outputs,
            x=x, u=u, p=p, f=f, h=ca.SX(x), f0=f0, g=G,
            input_lower=[0.0, -ubar], input_upper=[2.0 * ubar, ubar],
            description="planar 3-DoF quadrotor air taxi",
            source="Mesbah/Roshanian/Ginchev seed, Section 3, eqs. 14-21, Table 1",
            default_max_step=1e-2, default_step=1e-2)
