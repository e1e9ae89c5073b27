"""A connected automated vehicle on its lane: a double integrator with the survey's noise terms.

Xiao, Cassandras & Belta survey (seed ``safety-critical-optimal-control-survey-xiao-cassandras-belta``),
Section 5, eqs. (26) and (33):

.. math::

    \\dot x = v + w_1, \\qquad \\dot v = u + w_2,

``x`` the distance travelled from the origin of the vehicle's lane [m], ``v`` the speed [m/s], ``u`` the
acceleration command [m/s^2], ``w_1`` [m/s] and ``w_2`` [m/s^2] the noise (model uncertainty, transmission and
computation errors) as inputs, so that a campaign or a traffic block drives them.  Outputs ``x, v``.
"""

from __future__ import annotations

import casadi as ca

from testbed.models.base import PlantModel, Variable

__all__ = ["CAVModel"]


class CAVModel(PlantModel):
    """Model name ``"cav"``: states ``x`` [m], ``v`` [m/s] (start 0, 17.5); inputs ``u`` [m/s^2], ``w1`` [m/s],
    ``w2`` [m/s^2]; no parameters.  Control affine (``g`` maps all three inputs)."""

    def __init__(self) -> None:
        x = ca.SX.sym("x", 2)
        u = ca.SX.sym("u", 3)
        f = ca.vertcat(x[1] + u[1], u[0] + u[2])
        f0 = ca.vertcat(x[1], 0)
        g = ca.SX(ca.DM([[0, 1, 0], [1, 0, 1]]))
        states = [Variable("x", "m", 0.0, "distance from the lane's origin"),
                  Variable("v", "m/s", 17.5, "speed")]
        inputs = [Variable("u", "m/s2", 0.0, "acceleration command"),
                  Variable("w1", "m/s", 0.0, "noise on the position rate"),
                  Variable("w2", "m/s2", 0.0, "noise on the acceleration")]
        outputs = [Variable("x", "m", description="distance from the lane's origin"),
                   Variable("v", "m/s", description="speed")]
        super().__init__("cav", states=states, inputs=inputs, parameters=[], outputs=outputs, x=x, u=u,
                         p=ca.SX.sym("p", 0), f=f, h=ca.SX(x), f0=f0, g=g,
                         description="connected automated vehicle: double integrator with noise inputs",
                         source="Xiao/Cassandras/Belta survey, Sec. 5, eqs. 26 and 33",
                         default_max_step=0.1, default_step=0.1)
