"""ACC with a braking limit that drops in time: PACBF and RACBF against a fixed-parameter HOCBF.

The PACBF scenario of the Xiao-Cassandras-Belta survey (Section 3.3): adaptive
cruise control behind a slower lead car, safety ``b = z - l0 >= 0``
(relative degree 2: the gap's second derivative contains the wheel force),
and a braking limit ``u >= -c_d(t) m g`` that drops from ``0.37 g`` to
``0.2 g`` between ``t = 6.9 s`` and ``t = 13.5 s``.  The drop is modelled as
a linear ramp between those times (:class:`BrakeSchedule`, configurable:
the survey gives no plot data; a window at 0.2 g is one breakpoint table
away).

Plant and numbers of the ACC benchmark (Ames et al. 2014/2017;
:mod:`testbed.filters.cases.acc`): ``m = 1650 kg``, ``Fr(v) = 0.1 + 5 v + 0.25 v^2 N``,
desired speed ``24 m/s``; here the lead speed is ``13.89 m/s``, the start
``v = 20 m/s``, ``z = 100 m``, the acceleration bound ``0.4 g``, the
minimum gap ``l0 = 10 m``.

Design model (:func:`acc_design`): state ``(v, z)``, input the wheel force
``u`` [N], parameters ``v0`` (lead speed) and ``u_min`` (the current braking
limit, negative, [N]): the filters see the limit of the present instant only
(the plant outputs it), never its future.

Nominal (:func:`nominal_force`): ``u = Fr(v) + m k (v_d - v)`` clipped to
the acceleration bound, ``k = 0.5 1/s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.barriers import DesignModel
from testbed.core.errors import ConfigurationError
from testbed.filters.cases.acc import G, M, rolling_resistance
from testbed.predictive.pacbf import PACBF, RACBF, hocbf_filter

__all__ = ["BrakeSchedule", "acc_design", "acc_hocbf", "acc_pacbf", "acc_racbf", "nominal_force"]

V_LEAD = 13.89  #: lead speed [m/s]
V_DES = 24.0  #: desired speed [m/s]
L0 = 10.0  #: minimum gap [m]
CA = 0.4  #: acceleration bound [g]


@dataclass(frozen=True)
class BrakeSchedule:
    """Braking limit ``c_d(t)`` [g] as a piecewise-linear table, held constant outside it.

    Parameters
    ----------
    times : sequence of float
        Strictly increasing breakpoints [s].
    values : sequence of float
        ``c_d`` at the breakpoints [g], positive.
    """

    times: tuple[float, ...] = (6.9, 13.5)
    values: tuple[float, ...] = (0.37, 0.2)

    def __post_init__(self) -> None:
        t, v = tuple(float(x) for x in self.times), tuple(float(x) for x in self.values)
        if len(t) != len(v) or not t:
            raise ConfigurationError(f"brake schedule: need as many values as times, got {len(t)} and {len(v)}")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ConfigurationError(f"brake schedule: times must increase strictly, got {t}")
        if any(not x > 0 for x in v):
            raise ConfigurationError(f"brake schedule: braking limits must be positive [g], got {v}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)

    def __call__(self, t: float) -> float:
        """``c_d(t)`` [g]."""
        return float(np.interp(t, self.times, self.values))

    def u_min(self, t: float) -> float:
        """The braking limit as a force, ``-c_d(t) m g`` [N] (``m = 1650 kg``).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        float
            The lower bound of the wheel force [N], negative.
        """
        return -self(t) * M * G


def acc_design(v0: float = V_LEAD) -> DesignModel:
    """The ``(v, z)`` ACC design model with parameters ``v0`` [m/s] and ``u_min`` [N] (module docstring).

    Parameters
    ----------
    v0 : float
        Default lead speed [m/s] (the parameter's value until an input port sets it).

    Returns
    -------
    DesignModel
        State ``(v [m/s], z [m])``, input the wheel force ``u`` [N] bounded above by ``0.4 m g``, parameters
        ``(v0 [m/s], u_min [N])`` (``u_min`` defaults to ``-0.37 m g``).
    """
    v, z = ca.SX.sym("v"), ca.SX.sym("z")
    v0s, umin = ca.SX.sym("v0"), ca.SX.sym("u_min")
    f = ca.vertcat(-rolling_resistance(v) / M, v0s - v)
    g = ca.vertcat(1.0 / M, 0.0)
    return DesignModel(ca.vertcat(v, z), f, g, p=ca.vertcat(v0s, umin), param_values=[v0, -0.37 * M * G],
                       input_names=["u"], input_units=["N"], state_units=["m/s", "m"], param_units=["m/s", "N"],
                       u_max=CA * M * G, sample_box=([0.0, 0.0], [30.0, 150.0]), name="acc_brake")


def _gap(m):
    return m["z"] - L0


def _brake(m):
    return m["u_min"]


_WU = 1.0 / (M * G) ** 2  # cost of a 1 g deviation = 1


def acc_pacbf(*, p1_star: float = 1.0, p2_star: float = 1.0, k_p: float = 1.0, clf_rate: float = 1.0,
              weight_nu: float = 100.0, weight_p2: float = 100.0, compiled: bool | str = "auto",
              name: str = "pacbf") -> PACBF:
    """The PACBF of the ACC gap (penalties ``p1(0) = p1_star``, ``p2 -> p2_star``).

    The defaults match the HOCBF comparison (``k1 = k2 = 1``); the adaptation
    weights (``W_nu = W_p = 100`` against ``1`` for a 1 g force deviation) make
    the filter brake first and adapt the penalties only for what the braking
    limit cannot deliver (with cheap adaptation it relaxes instead of braking
    and ends up closer than the limit allows).

    Parameters
    ----------
    p1_star, p2_star : float
        Nominal penalties [1/s] (:class:`~testbed.predictive.pacbf.PACBF`).
    k_p : float
        Gain of the CBF keeping ``p_1 >= 0`` [1/s].
    clf_rate : float
        Rate of the CLF that returns ``p_1`` to ``p1_star`` [1/s].
    weight_nu, weight_p2 : float
        Cost weights of ``nu_1^2`` and ``(p_2 - p2_star)^2`` (the force deviation costs 1 per g squared).
    compiled : {"auto", True, False}
        Build the QP's C engine.
    name : str
        Name of the filter.

    Returns
    -------
    PACBF
        On the gap ``b = z - l0`` [m], ``l0 = 10 m``, with the braking limit ``u >= u_min`` as a row.
    """
    return PACBF(acc_design(), _gap, p1_star=p1_star, p2_star=p2_star, k_p=k_p, clf_rate=clf_rate,
                 clf_penalty=1.0, weight_u=_WU, weight_nu=weight_nu, weight_p2=weight_p2, u_lower=[_brake],
                 compiled=compiled, name=name, h_unit="m")


def acc_racbf(*, k1: float = 1.0, k2: float = 1.0, r_star: float = 2.0, k_r: float = 1.0, clf_rate: float = 1.0,
              weight_nu: float = 1.0, compiled: bool | str = "auto", name: str = "racbf") -> RACBF:
    """The RACBF of the ACC gap (reservoir ``r(0) = r_star`` [m/s]).

    Parameters
    ----------
    k1, k2 : float
        Class-K gains [1/s] (:class:`~testbed.predictive.pacbf.RACBF`).
    r_star : float
        Nominal and initial relaxation reservoir [m/s].
    k_r : float
        Gain of the CBF keeping ``r >= 0`` [1/s].
    clf_rate : float
        Rate of the CLF that refills the reservoir [1/s].
    weight_nu : float
        Cost weight of ``nu^2`` (the force deviation costs 1 per g squared).
    compiled : {"auto", True, False}
        Build the QP's C engine.
    name : str
        Name of the filter.

    Returns
    -------
    RACBF
        On the gap ``b = z - l0`` [m], ``l0 = 10 m``, with the braking limit ``u >= u_min`` as a row.
    """
    return RACBF(acc_design(), _gap, k1=k1, k2=k2, r_star=r_star, k_r=k_r, clf_rate=clf_rate, clf_penalty=1.0,
                 weight_u=_WU, weight_nu=weight_nu, u_lower=[_brake], compiled=compiled, name=name, h_unit="m")


def acc_hocbf(*, k1: float = 1.0, k2: float = 1.0, compiled: bool | str = "auto", name: str = "hocbf"):
    """The fixed-parameter HOCBF of the ACC gap; on an infeasible step it brakes at the current limit.

    The backup law ``u = u_min`` is an expression of the design model's parameter, generated to C with the
    rows (the filter keeps its C engine and exports as an FMU).

    Parameters
    ----------
    k1, k2 : float
        Class-K gains of the HOCBF [1/s].
    compiled : {"auto", True, False}
        Build the QP's C engine.
    name : str
        Name of the filter.

    Returns
    -------
    SafetyFilter
        On the gap ``b = z - l0`` [m], ``l0 = 10 m``, with the braking limit ``u >= u_min`` as a row.
    """
    return hocbf_filter(acc_design(), _gap, k1=k1, k2=k2, weight_u=_WU, u_lower=[_brake], backup_expr=_brake,
                        compiled=compiled, name=name, h_unit="m")


def nominal_force(v: float, k: float = 0.5, v_des: float = V_DES) -> float:
    """Nominal cruise force ``Fr(v) + m k (v_des - v)``, clipped to ``[-0.37, 0.4] m g``.

    Parameters
    ----------
    v : float
        Speed [m/s].
    k : float
        Speed gain [1/s].
    v_des : float
        Desired speed [m/s].

    Returns
    -------
    float
        Wheel force [N].
    """
    u = rolling_resistance(v) + M * k * (v_des - v)
    return float(min(max(u, -0.37 * M * G), CA * M * G))


def simulate(filt, *, schedule: BrakeSchedule = BrakeSchedule(), t_end: float = 20.0, dt: float = 0.02,
             x0: Sequence[float] = (20.0, 100.0), v0: float = V_LEAD) -> dict[str, np.ndarray]:
    """Closed loop without the co-simulation core (for quick studies and tests): RK4 plant, saturated input.

    ``filt`` is a :class:`~testbed.predictive.pacbf.PACBF`, :class:`~testbed.predictive.pacbf.RACBF`
    or a plain :class:`~testbed.filters.SafetyFilter` (the HOCBF).  The nominal force is
    :func:`nominal_force`; the filter's force is clipped to ``[u_min(t), 0.4 m g]``; the plant is stepped by
    RK4 in ten substeps per sample.

    Parameters
    ----------
    filt : PACBF, RACBF or SafetyFilter
        The filter on the ACC design model (:func:`acc_design`).
    schedule : BrakeSchedule
        The braking limit over time.
    t_end : float
        Duration [s].
    dt : float
        Sample time of the filter [s].
    x0 : (float, float)
        Initial speed [m/s] and gap [m].
    v0 : float
        Lead speed [m/s].

    Returns
    -------
    dict of str to ndarray
        ``t, v, z, u, u_nom, u_min, h, status, aux`` (shape (n,)).
    """
    adaptive = isinstance(filt, (PACBF, RACBF))
    sf = filt.filter if adaptive else filt
    x = np.asarray(x0, float).copy()
    aux = filt.aux_init if adaptive else 0.0
    ia = sf.model.input_names.index(filt.aux_rate_input) if adaptive else 0
    n = int(round(t_end / dt))
    rec = {k: np.zeros(n + 1) for k in ("t", "v", "z", "u", "u_nom", "u_min", "h", "status", "aux")}
    for k in range(n + 1):
        t = k * dt
        umin = schedule.u_min(t)
        un = nominal_force(x[0])
        if adaptive:
            r = sf.solve([x[0], x[1], aux], [un, *filt.nominal_extra], [v0, umin])
        else:
            r = sf.solve(x, [un], [v0, umin])
        u = float(np.clip(r.u[0], umin, CA * M * G))
        for key, val in (("t", t), ("v", x[0]), ("z", x[1]), ("u", u), ("u_nom", un), ("u_min", umin),
                         ("h", x[1] - L0), ("status", int(r.status)), ("aux", aux)):
            rec[key][k] = val
        if k == n:
            break
        if adaptive:
            aux += float(r.u[ia]) * dt
        for _ in range(10):
            h = dt / 10

            def rhs(s, u=u):
                return np.array([(u - rolling_resistance(s[0])) / M, v0 - s[0]])
            k1 = rhs(x)
            k2 = rhs(x + 0.5 * h * k1)
            k3 = rhs(x + 0.5 * h * k2)
            k4 = rhs(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return rec
