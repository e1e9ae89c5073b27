"""Two satellites in Keplerian orbits with thrust (the Breeden-Panagou "Satellites" case).

Source: J. Breeden, D. Panagou, *Predictive Control Barrier Functions for
Online Safety Critical Control* (seed ``predictive-cbf-breeden-panagou``),
"Simulation Results - Satellites" (two satellites in intersecting orbits at
7.5 km/s, 1 km keep-out radius).  The seed does not state its dynamics; this
model is the two-body problem for each satellite about a point Earth, in an
Earth-centred inertial frame, each with a thrust acceleration:

.. math::

    \\ddot r_i = -\\mu \\frac{r_i}{|r_i|^3} + a_i, \\qquad i = 1, 2,

states ``(x1, y1, z1, vx1, vy1, vz1, x2, ..., vz2)`` [m, m/s], inputs
``(ax1, ay1, az1, ax2, ay2, az2)`` [m/s^2], parameter ``mu`` [m^3/s^2]
(default 3.986004418e14, Earth); the gravity uses ``(|r|^2 + 1 m^2)^(3/2)``, finite at the
centre and a relative change of 2e-14 at orbital radii.  Outputs: the states and the distance
``d = sqrt(|r1 - r2|^2 + 1e-12 m^2)`` [m] (differentiable when
the satellites coincide).  Positions are plausible between the Earth's surface and
10 Earth radii from its centre (the distance of each satellite from the centre
is not an output; the positions are bounded by 10 Earth radii each).
"""

from __future__ import annotations

import casadi as ca

from testbed.models.base import PlantModel, Variable

__all__ = ["TwoSatellitesModel"]

_R_EARTH = 6.378137e6
#: softening of the point mass [m^2]: |r|^2 + eps^2 with eps = 1 m keeps f finite at the centre (a relative change of
#: 2e-14 at orbital radii)
_EPS2 = 1.0


class TwoSatellitesModel(PlantModel):
    """Two thrusting satellites in the two-body problem, model name ``"two_satellites"`` (module docstring)."""

    def __init__(self) -> None:
        x = ca.SX.sym("x", 12)
        u = ca.SX.sym("u", 6)
        p = ca.SX.sym("p", 1)
        mu = p[0]
        parts, g = [], ca.SX.zeros(12, 6)
        for k in (0, 6):
            r, w = x[k:k + 3], x[k + 3:k + 6]
            parts += [w, -mu * r / ca.power(ca.dot(r, r) + _EPS2, 1.5)]
        for i in range(3):
            g[3 + i, i] = 1.0
            g[9 + i, 3 + i] = 1.0
        f0 = ca.vertcat(*parts)
        lim = 10.0 * _R_EARTH
        states, inputs = [], []
        # start values: two circular 7.5 km/s orbits (radius mu / v^2) on opposite sides in the x-y plane
        r0, v0 = 3.986004418e14 / 7500.0**2, 7500.0
        start = {1: (r0, 0.0, 0.0, 0.0, v0, 0.0), 2: (-r0, 0.0, 0.0, 0.0, -v0, 0.0)}
        for sat in (1, 2):
            states += [Variable(f"{c}{sat}", "m", start[sat][i], f"position {c} of satellite {sat} (inertial)")
                       for i, c in enumerate(("x", "y", "z"))]
            states += [Variable(f"v{c}{sat}", "m/s", start[sat][3 + i], f"velocity {c} of satellite {sat} (inertial)")
                       for i, c in enumerate(("x", "y", "z"))]
            inputs += [Variable(f"a{c}{sat}", "m/s2", 0.0, f"thrust acceleration {c} of satellite {sat}")
                       for c in ("x", "y", "z")]
        outputs = [Variable(s.name, s.unit, description=s.description,
                            lower=-lim if s.unit == "m" else -1e5, upper=lim if s.unit == "m" else 1e5)
                   for s in states]
        outputs.append(Variable("d", "m", description="distance between the satellites |r1 - r2|", lower=0.0))
        rel = x[0:3] - x[6:9]
        h = ca.vertcat(x, ca.sqrt(ca.dot(rel, rel) + 1e-12))  # +1e-12 m^2: differentiable when the two coincide
        super().__init__(
            "two_satellites", states=states, inputs=inputs,
            parameters=[Variable("mu", "m3/s2", 3.986004418e14, "gravitational parameter (Earth)")],
            outputs=outputs, x=x, u=u, p=p, f=f0 + ca.mtimes(g, u), h=h, f0=f0, g=g,
            description="two satellites in the two-body problem with thrust",
            source="Breeden/Panagou seed, Simulation Results - Satellites (dynamics: two-body, this project)",
            default_max_step=1.0, default_step=1.0)
