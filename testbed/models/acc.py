"""Adaptive cruise control plant: an ego car behind a lead car, with actuator limits and an unmodelled force.

The classic CBF benchmark (Ames, Grizzle & Tabuada, CDC 2014; Ames, Xu, Grizzle & Tabuada, TAC 2017), the
plant of the adaptive-cruise examples of the Xiao-Cassandras-Belta survey (seed
``safety-critical-optimal-control-survey-xiao-cassandras-belta``, Sections 3.2 and 3.4).  State
``x = (p, v, z)``: ego position [m], ego speed [m/s], gap to the lead car [m]:

.. math::

    \\dot p = v, \\qquad
    \\dot v = \\frac{\\mathrm{sat}(u) - F_r(v)}{m} + w, \\qquad
    \\dot z = v_0 - v, \\qquad F_r(v) = f_0 + f_1 v + f_2 v^2,

with ``sat(u) = min(max(u, -c_d m g), c_a m g)``: the wheel force the car can actually apply (braking limit
``c_d g``, traction limit ``c_a g``), and ``w`` [m/s^2] an acceleration the controller's model does not have
(road grade, wind, a trailer): an input, so a campaign drives it from any source.  The lead speed ``v0`` is a
parameter (constant unless the campaign changes it).  Defaults: the benchmark's ``m = 1650 kg``,
``f0 = 0.1 N``, ``f1 = 5 N s/m``, ``f2 = 0.25 N s^2/m^2``, ``v0 = 13.89 m/s``, ``c_a = c_d = 0.3``.

Outputs: ``p, v, z``, the lead speed ``v_lead`` (the parameter ``v0``) and the applied force ``u_applied``
(depends on ``u`` at the same instant).  The saturation makes ``f`` not control affine, so the model has no
``f0/g`` split; the design model of the filters is :func:`testbed.examples.acc.acc_model` (the same equations
without ``w`` and ``sat``).
"""

from __future__ import annotations

import casadi as ca

from testbed.models.base import PlantModel, Variable

__all__ = ["ACCModel"]


class ACCModel(PlantModel):
    """The ACC plant, model name ``"acc"`` (module docstring).

    States ``p`` [m], ``v`` [m/s], ``z`` [m] (start ``0, 20, 100``); inputs ``u`` [N] (wheel force command),
    ``w`` [m/s^2] (unmodelled acceleration); parameters ``m, f0, f1, f2, v0, cd, ca, g``.
    """

    def __init__(self) -> None:
        x = ca.SX.sym("x", 3)
        u = ca.SX.sym("u", 2)
        p = ca.SX.sym("p", 8)
        _, v, _ = ca.vertsplit(x)
        force, w = ca.vertsplit(u)
        m, f0, f1, f2, v0, cd, ca_, g = ca.vertsplit(p)
        applied = ca.fmin(ca.fmax(force, -cd * m * g), ca_ * m * g)
        fr = f0 + f1 * v + f2 * v * v
        f = ca.vertcat(v, (applied - fr) / m + w, v0 - v)
        h = ca.vertcat(x, v0, applied)
        states = [Variable("p", "m", 0.0, "ego position"), Variable("v", "m/s", 20.0, "ego speed"),
                  Variable("z", "m", 100.0, "gap to the lead car")]
        inputs = [Variable("u", "N", 0.0, "wheel force command (saturated by the plant)"),
                  Variable("w", "m/s2", 0.0, "unmodelled acceleration (grade, wind)")]
        params = [Variable("m", "kg", 1650.0, "vehicle mass"),
                  Variable("f0", "N", 0.1, "rolling resistance, constant"),
                  Variable("f1", "N.s/m", 5.0, "rolling resistance, linear"),
                  Variable("f2", "N.s2/m2", 0.25, "rolling resistance, quadratic"),
                  Variable("v0", "m/s", 13.89, "lead-car speed"),
                  Variable("cd", "", 0.3, "braking limit as a fraction of g"),
                  Variable("ca", "", 0.3, "traction limit as a fraction of g"),
                  Variable("g", "m/s2", 9.81, "gravity")]
        outputs = [Variable("p", "m", description="ego position"), Variable("v", "m/s", description="ego speed"),
                   Variable("z", "m", description="gap to the lead car"),
                   Variable("v_lead", "m/s", description="lead-car speed (measured; the parameter v0)"),
                   Variable("u_applied", "N", description="wheel force applied after the actuator limits")]
        super().__init__(
            "acc", states=states, inputs=inputs, parameters=params, outputs=outputs, x=x, u=u, p=p, f=f, h=h,
            description="adaptive cruise control: ego car behind a lead car, saturated force, unmodelled term",
            source="Ames et al. 2014/2017 ACC benchmark; Xiao/Cassandras/Belta survey Secs. 3.2, 3.4",
            default_max_step=1e-3, default_step=1e-2)
