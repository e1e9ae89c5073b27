"""Obstacle avoidance of torque-controlled manipulators with energy-based and exponential CBFs.

Source: Maiani, Califano, Govoni & Pietrabissa, *Comparative analysis of energy transfers and performance in
safety-critical control using control barrier functions* (seed
``energy-transfers-cbf-maiani-califano-govoni-pietrabissa``), Sections II-V.

* Nominal controller: PD with gravity compensation, eq. (16), ``u_nom = -D q' - P (q - q_d) + G(q)``, whose
  closed-loop energy ``S_cl = K_e + ||q - q_d||_P^2 / 2`` (eq. 15) is a Lyapunov function:
  ``S_cl' = -q' D q' + P_h`` (eq. 17), ``P_h = q' . u_safe`` the power the safety filter injects (eq. 14).
  :class:`ManipulatorPD` outputs ``S_cl`` and its largest rise, the energy the filter had to inject.
* Obstacles: spheres (circles for the planar robot) around which the end effector must stay,
  ``phi_i(q) = ||p_EE(q) - c_i||^2 - r_i^2`` (eqs. 34, 35); several obstacles combined by the log-sum-exp
  smooth minimum with sharpness ``kappa`` (eq. 37).
* Filters (:func:`manipulator_filter`), Table I of the seed:

  - ``"I"``: energy-based zeroing CBF ``h = beta phi - K_e`` (eq. 20), :class:`~testbed.barriers.EnergyCBF`;
  - ``"II"``: energy-based reciprocal CBF ``B = 1/phi + K_e/(1 + K_e)`` (eq. 25),
    :class:`~testbed.barriers.EnergyReciprocalCBF` (condition ``B' <= alpha phi``: our reading of the
    seed's eq. 10 with ``h = phi``);
  - ``"III"``: exponential CBF ``h = phi + gamma dphi/dq q'`` (eq. 28),
    :class:`~testbed.barriers.VelocityExponentialCBF`.

  Each is the one-row QP of eq. (5)/(10) without input bounds, whose solution is the closed form of
  Lemmas 2 and 3 (the filter's ``closed_form`` backend); each reports its injected power ``P_h``.
* :class:`ObstacleClearance` measures ``phi`` and the distance to the obstacle surface from the plant's
  end-effector position, independently of the filter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca

from testbed.barriers import EnergyCBF, EnergyReciprocalCBF, Linear, VelocityExponentialCBF, smooth_min
from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError

__all__ = ["KINDS", "ManipulatorPD", "ObstacleClearance", "manipulator_filter", "obstacle_phi"]

#: filter names of the seed's Table I
KINDS = ("I", "II", "III")


def _check_obstacles(obstacles: Sequence[dict], dim: int, what: str) -> list[tuple[list[float], float]]:
    out = []
    if not obstacles:
        raise ConfigurationError(f"{what}: at least one obstacle is needed")
    for i, ob in enumerate(obstacles):
        try:
            c, r = [float(v) for v in ob["center"]], float(ob["radius"])
        except (KeyError, TypeError, ValueError):
            raise ConfigurationError(f"{what}: obstacle {i} must be {{center = [...], radius = r}}, got {ob!r}") \
                from None
        if len(c) != dim:
            raise ConfigurationError(f"{what}: obstacle {i} center needs {dim} coordinates, got {c}")
        if not (r > 0 and math.isfinite(r)) or not all(math.isfinite(v) for v in c):
            raise ConfigurationError(f"{what}: obstacle {i} needs a finite center and a positive radius")
        out.append((c, r))
    return out


def obstacle_phi(ee: ca.SX, obstacles: Sequence[dict], kappa: float | None = None) -> ca.SX:
    """``phi(q)`` of eq. (34)/(35) for the obstacles, smooth-min composed (eq. 37) when there are several.

    Parameters
    ----------
    ee : casadi.SX, shape (dim, 1)
        End-effector position (2 for the planar robot, 3 for the spatial one) [m].
    obstacles : sequence of dict
        ``{"center": [...], "radius": r}`` [m].
    kappa : float, optional
        Sharpness of the smooth minimum [1/m^2]; required with several obstacles.
    """
    obs = _check_obstacles(obstacles, ee.numel(), "obstacles")
    phis = [ca.sumsqr(ee - ca.DM(c)) - r * r for c, r in obs]
    if len(phis) == 1:
        return phis[0]
    if kappa is None:
        raise ConfigurationError("several obstacles need the smooth-min sharpness kappa (seed eq. 37)")
    return smooth_min(phis, kappa)


def manipulator_filter(robot: str, cbf: str, obstacles: Sequence[dict], *, alpha: float = 1.0, beta: float = 1.0,
                       gamma: float = 1.0, kappa: float | None = None, compiled: bool | str = "auto",
                       name: str = "cbf"):
    """The safety filter of the seed's Table I on a manipulator's design model.

    Parameters
    ----------
    robot : {"robot3r", "kuka_lwr"}
        Plant (:mod:`testbed.models.robots`); the obstacles are circles in its plane for ``robot3r``, spheres for
        ``kuka_lwr``.
    cbf : {"I", "II", "III"}
        Table I: energy-based zeroing, energy-based reciprocal, exponential.
    obstacles : sequence of dict
        ``{"center": [...], "radius": r}`` [m].
    alpha : float
        Linear class-K gain [1/s] (all three).
    beta : float
        ``beta`` of CBF-I [J/m^2].
    gamma : float
        ``gamma`` of CBF-III [s].
    kappa : float, optional
        Smooth-min sharpness for several obstacles.
    compiled : {"auto", True, False}
    name : str

    Returns
    -------
    SafetyFilter
        The barrier is called ``b``: outputs ``b.h`` (``b.phi``, ...), ``b.power`` (eq. 14).
    """
    from testbed.filters import SafetyFilter
    from testbed.models.robots import robot_design_model, robot_plant

    if cbf not in KINDS:
        raise ConfigurationError(f"filter {name!r}: cbf must be one of {KINDS} (the seed's Table I), got {cbf!r}")
    model = robot_design_model(robot)
    plant = robot_plant(robot)
    dim = 2 if robot == "robot3r" else 3
    phi = obstacle_phi(plant.end_effector()[:dim], obstacles, kappa)
    ke = plant.kinetic_energy()
    vel = [s for s in model.state_names if s.startswith("dq")]
    if cbf == "I":
        barrier = EnergyCBF(phi, ke, vel, beta=beta, alpha=Linear(alpha), name="b")
    elif cbf == "II":
        barrier = EnergyReciprocalCBF(phi, ke, vel, alpha=Linear(alpha), name="b")
    else:
        barrier = VelocityExponentialCBF(phi, vel, gamma=gamma, alpha=Linear(alpha), name="b")
    return SafetyFilter(model, [barrier], backend="closed_form", compiled=compiled, name=name)


class ManipulatorPD(PythonBlock):
    """PD control with gravity compensation, ``u = -D q' - P (q - q_d) + G(q)`` (seed eq. 16), and its energy.

    Inputs ``q1..qn`` [rad], ``dq1..dqn`` [rad/s], ``G1..Gn`` [N m] (the plant's gravity torques), ``Ke`` [J];
    outputs ``tau1..taun`` [N m], ``Vd = ||q - q_d||_P^2 / 2`` [J], ``S_cl = Ke + Vd`` [J] (eq. 15),
    ``S_rise`` [J] (the largest rise of ``S_cl`` so far above its running minimum: 0 while the loop only
    dissipates, as eq. 17 says it does without a filter) and ``e_max`` [rad] (``max_i |q_i - q_d,i|``).

    Parameters
    ----------
    name : str
    q_d : sequence of float
        Desired configuration [rad]; its length sets the number of joints.
    P, D : float or sequence of float
        Diagonal gains [N m/rad], [N m s/rad].
    """

    def __init__(self, name: str, q_d: Sequence[float], P: float | Sequence[float] = 10.0,
                 D: float | Sequence[float] = 10.0, *, step_size: float | None = None) -> None:
        qd = [float(v) for v in q_d]
        n = len(qd)
        if n < 1 or not all(math.isfinite(v) for v in qd):
            raise ConfigurationError(f"block {name!r}: q_d must be finite joint angles, got {q_d!r}")

        def gains(v, what):
            g = [float(v)] * n if isinstance(v, (int, float)) else [float(x) for x in v]
            if len(g) != n or not all(x > 0 and math.isfinite(x) for x in g):
                raise ConfigurationError(f"block {name!r}: {what} must be positive, one per joint ({n}), got {v!r}")
            return g

        self.q_d, self.P, self.D = qd, gains(P, "P"), gains(D, "D")
        ins = [Port(f"q{i + 1}", "rad") for i in range(n)] + [Port(f"dq{i + 1}", "rad/s") for i in range(n)]
        ins += [Port(f"G{i + 1}", "N.m") for i in range(n)] + [Port("Ke", "J")]
        outs = [Port(f"tau{i + 1}", "N.m") for i in range(n)]
        outs += [Port("Vd", "J"), Port("S_cl", "J"), Port("S_rise", "J"), Port("e_max", "rad")]
        super().__init__(name, ins, outs, feedthrough=True, step_size=step_size)
        self.n = n
        self._smin = math.inf
        self._rise = 0.0
        self._t_s: float | None = None
        self._s = 0.0

    def initialize(self, t0: float) -> None:
        self._smin, self._rise, self._t_s = math.inf, 0.0, None

    def outputs_at(self, t, u):
        n, qd, P, D = self.n, self.q_d, self.P, self.D
        tau = [0.0] * n
        vd = 0.0
        emax = 0.0
        for i in range(n):
            e = u[i] - qd[i]
            tau[i] = -D[i] * u[n + i] - P[i] * e + u[2 * n + i]
            vd += 0.5 * P[i] * e * e
            if abs(e) > emax:
                emax = abs(e)
        s = u[3 * n] + vd
        self._t_s, self._s = t, s
        smin = s if s < self._smin else self._smin
        rise = s - smin if s - smin > self._rise else self._rise
        tau += [vd, s, rise, emax]
        return tau

    def update(self, t, h, u):
        if self._t_s != t:
            self.outputs_at(t, u)
        s = self._s
        if s < self._smin:
            self._smin = s
        if s - self._smin > self._rise:
            self._rise = s - self._smin


class ObstacleClearance(PythonBlock):
    """Clearance of the end effector from the obstacles, measured at the plant.

    Inputs ``ee_x, ee_y[, ee_z]`` [m]; outputs ``phi`` [m^2] (``min_i ||p - c_i||^2 - r_i^2``, the exact minimum,
    not the smooth one) and ``distance`` [m] (``min_i ||p - c_i|| - r_i``: negative inside an obstacle).

    Parameters
    ----------
    name : str
    obstacles : sequence of dict
        ``{"center": [...], "radius": r}`` [m]; 2 or 3 coordinates (all the same).
    """

    def __init__(self, name: str, obstacles: Sequence[dict], *, step_size: float | None = None) -> None:
        dim = len(obstacles[0]["center"]) if obstacles and "center" in obstacles[0] else 0
        if dim not in (2, 3):
            raise ConfigurationError(f"block {name!r}: obstacle centers need 2 or 3 coordinates")
        self.obstacles = _check_obstacles(obstacles, dim, f"block {name!r}")
        ins = [Port(f"ee_{c}", "m") for c in "xyz"[:dim]]
        super().__init__(name, ins, [Port("phi", "m2"), Port("distance", "m")], feedthrough=True,
                         step_size=step_size)
        self.dim = dim

    def outputs_at(self, t, u):
        phi, dist = math.inf, math.inf
        for c, r in self.obstacles:
            d2 = sum((u[i] - c[i]) ** 2 for i in range(self.dim))
            phi = min(phi, d2 - r * r)
            dist = min(dist, math.sqrt(d2) - r)
        return (phi, dist)
