"""Translational hover dynamics of an unmanned helicopter with wind (the bounding-box example).

Source: Autenrieb, Fisher, Annaswamy seed
(``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``), "Further
example: Obstacle avoidance for unmanned helicopter" (M. Spiller, E. Isbono,
P. Schitz, *Feasibility of multiple robust control barrier functions for
bounding box constraints*, ACC 2025: "a second order system under limited
control authority and input disturbances").  The slide shows a figure only;
this model is the project's reading: the translational dynamics of a hovering
helicopter whose attitude and collective loops are fast enough to be treated
as acceleration commands (tilt and collective), with the linear speed
derivatives of hover flight acting on the velocity relative to the air,

.. math::

    \\dot p = v, \\qquad \\dot v_i = -D_i (v_i - w_i) + a_i, \\qquad i \\in \\{x, y, z\\},

states ``x, y, z`` [m] (``z`` up), ``vx, vy, vz`` [m/s]; inputs the commanded
accelerations ``ax, ay, az`` [m/s^2] (``az`` net of gravity) and the wind
``wx, wy, wz`` [m/s]; parameters the damping derivatives ``Dx = Dy = -X_u``
(0.1 1/s) and ``Dz = -Z_w`` (0.5 1/s), orders of magnitude of a small unmanned
helicopter in hover.  The wind enters as the input disturbance ``d_i = D_i w_i``
of the seed's problem, bounded by ``D_i |w|_max``.  Outputs: the states.
"""

from __future__ import annotations

import casadi as ca

from testbed.models.base import PlantModel, Variable

__all__ = ["HelicopterHoverModel"]


class HelicopterHoverModel(PlantModel):
    """Hover translational dynamics with wind, model name ``"helicopter_hover"`` (module docstring)."""

    def __init__(self) -> None:
        x = ca.SX.sym("x", 6)
        u = ca.SX.sym("u", 6)
        p = ca.SX.sym("p", 3)
        D = [p[0], p[1], p[2]]
        f = ca.vertcat(x[3], x[4], x[5], *[-D[i] * (x[3 + i] - u[3 + i]) + u[i] for i in range(3)])
        g = ca.jacobian(f, u)
        f0 = ca.substitute(f, u, ca.SX.zeros(6))
        axes = ("x", "y", "z")
        states = [Variable(a, "m", 0.0, f"position {a} ({'up' if a == 'z' else 'horizontal'})") for a in axes]
        states += [Variable(f"v{a}", "m/s", 0.0, f"velocity {a}") for a in axes]
        inputs = [Variable(f"a{a}", "m/s2", 0.0, f"commanded acceleration {a}" + (" (net of gravity)" if a == "z"
                                                                                    else " (tilt)")) for a in axes]
        inputs += [Variable(f"w{a}", "m/s", 0.0, f"wind {a}") for a in axes]
        params = [Variable("Dx", "1/s", 0.1, "speed damping -X_u"), Variable("Dy", "1/s", 0.1, "speed damping -Y_v"),
                  Variable("Dz", "1/s", 0.5, "heave damping -Z_w")]
        outputs = [Variable(s.name, s.unit, description=s.description) for s in states]
        super().__init__(
            "helicopter_hover", states=states, inputs=inputs, parameters=params, outputs=outputs, x=x, u=u, p=p,
            f=f, h=ca.SX(x), f0=f0, g=g, description="unmanned helicopter, hover translational dynamics with wind",
            source="Autenrieb/Fisher/Annaswamy seed, obstacle avoidance for unmanned helicopter (Spiller et al., "
                   "ACC 2025); hover model: this project",
            default_max_step=1e-2, default_step=1e-2)
