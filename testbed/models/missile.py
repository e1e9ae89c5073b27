"""Pitch-plane short-period model of a transonic tail-controlled missile.

Source: Autenrieb, Fisher, Annaswamy, *CBF and adaptive flight control*
(seed ``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``),
"Case study 1: Flight envelope protection of missile", *Considered
dynamics*:

.. math::

    \\dot\\alpha &= \\frac{QS}{mV}\\big(C_{Z,\\alpha}(M)\\,\\alpha
                  + C_{Z,\\delta}(M)\\,\\Lambda\\delta\\big) + q \\\\
    \\dot q &= \\frac{QSd}{I_{yy}}\\Big(C_{M,\\alpha}(M)\\,\\alpha
              + C_{M,q}(M)\\,\\frac{d}{2V}\\,q + C_{M,\\delta}(M)\\,\\Lambda\\delta\\Big) \\\\
    n_z &= \\frac{QS}{mg}\\big(C_{Z,\\alpha}(M)\\,\\alpha + C_{Z,\\delta}(M)\\,\\Lambda\\delta\\big)

The elevator effectiveness :math:`\\Lambda` (default 1) is not in the seed's
equations; it is the input-uncertainty factor of the seed's adaptive-control
part (``u`` enters the plant as ``B Lambda u``) and is used to inject
control-effectiveness faults.  ``n_z`` follows the seed's definition: the
body-z aerodynamic force over weight, so it is *negative* for positive
``alpha`` (``C_Z < 0``) - a pull-up reads as ``n_z < 0``.

Tail actuator (second order, data from ``actuator`` in the data file):

.. math::

    \\ddot\\delta = \\omega_a^2(\\delta_{cmd} - \\delta) - 2\\zeta_a\\omega_a\\dot\\delta .

Speed ``V`` and altitude are constant parameters (short-period assumption);
``Q = rho(h) V^2 / 2`` with the ISA troposphere density
``rho = 1.225 (1 - 0.0065 h / 288.15)^4.2559`` kg/m^3 (not in the data file),
and ``M = V / a(h)`` with ``a(h)`` interpolated linearly in the data file's
``speed_of_sound`` table (held constant outside 0-4000 m).

Aerodynamic coefficients, from ``testbed/models/data/transonic_missile_aero.json``
(figures of the public MissileSimulation data, Cranfield course data):

* ``C_Z,alpha(M_i)``: least-squares slope through the origin of the 2-D table
  ``CZ_0(M_i, alpha)`` over the alpha breakpoints ``0 <= alpha <= alpha_fit_max_deg``
  (default all of 0, 4, 8, 12, 16 deg): ``sum_j a_j CZ_0(M_i, a_j) / sum_j a_j^2``,
  ``a_j`` in rad.  (The first-segment slope 0-4 deg differs by 2-6 %.)
* ``C_M,alpha(M_i)``: the same fit of ``CM_0(M_i, alpha)``.  The moment
  reference point equals the centre of gravity (``xref = xcg = 0.809 m``),
  so no transfer term is needed.
* ``C_Z,delta = CZ_DEL_P_per_rad``, ``C_M,delta = CM_DEL_P_per_rad``,
  ``C_M,q = CM_Q_per_rad`` (1-D tables by Mach, used as they are).

Between the Mach breakpoints 0.2-0.7 each coefficient is interpolated
linearly (:func:`testbed.models.base.piecewise_linear`), and held at the end
values outside (at the default ``V = 238 m/s`` at sea level ``M = 0.6994``).
Airframe: ``S = pi d^2 / 4``, ``I_yy = m (L^2/12 + (d/2)^2/4)`` (the data
file's formulas), ``d`` = diameter is the reference length.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.models.base import PlantModel, Variable, piecewise_linear

DATA_FILE = Path(__file__).with_name("data") / "transonic_missile_aero.json"

__all__ = ["DATA_FILE", "MissileModel", "missile_aero", "missile_parameters", "missile_tables"]


def missile_tables(alpha_fit_max_deg: float = 16.0, data_path: str | Path | None = None) -> dict:
    """Derived coefficient tables of the short-period model.

    Parameters
    ----------
    alpha_fit_max_deg : float
        Largest alpha breakpoint (deg) used in the slope fits of ``CZ_0`` and ``CM_0``.
    data_path : path, optional
        Data file; default :data:`DATA_FILE`.

    Returns
    -------
    dict
        ``mach`` (6,), ``CZ_alpha``, ``CZ_delta``, ``CM_alpha``, ``CM_q``,
        ``CM_delta`` (6,) in 1/rad, ``alt_m``, ``a_m_s`` (speed of sound
        table) and ``airframe`` (mass_kg, diameter_m, length_m, S_m2,
        Iyy_kgm2), ``actuator`` (omega_rad_s, zeta), ``V0`` (m/s).
    """
    path = Path(data_path) if data_path is not None else DATA_FILE
    try:
        d = json.loads(path.read_text())
        mach = np.asarray(d["breakpoints"]["mach"], dtype=float)
        alpha = np.deg2rad(np.asarray(d["breakpoints"]["total_alpha_deg"], dtype=float))
        cz0 = np.asarray(d["tables_2d_mach_by_alpha"]["CZ_0"], dtype=float)
        cm0 = np.asarray(d["tables_2d_mach_by_alpha"]["CM_0"], dtype=float)
        t1 = d["tables_1d_by_mach"]
        af = d["airframe"]
        act = d["actuator"]
        sos = d["speed_of_sound"]
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigurationError(f"missile data file {path}: {exc!r}") from None
    if cz0.shape != (mach.size, alpha.size) or cm0.shape != cz0.shape:
        raise ConfigurationError(f"missile data file {path}: CZ_0/CM_0 must be {mach.size} x {alpha.size}")
    sel = alpha <= math.radians(alpha_fit_max_deg) + 1e-12
    a = alpha[sel]
    if np.count_nonzero(a) == 0:
        raise ConfigurationError(f"alpha_fit_max_deg={alpha_fit_max_deg} leaves no nonzero alpha breakpoint")
    denom = float(a @ a)
    m_kg, dia, length = float(af["mass_kg"]), float(af["diameter_m"]), float(af["length_m"])
    if abs(float(af["xcg_m"]) - float(af["xref_m"])) > 1e-12:
        raise ConfigurationError(f"missile data file {path}: xref != xcg needs a moment transfer term")
    # the data file gives the actuator frequency as the expression '25*2*pi'
    omega = act["natural_frequency_rad_s"]
    if isinstance(omega, str):
        if omega.replace(" ", "") != "25*2*pi":
            raise ConfigurationError(f"missile data file {path}: unexpected actuator frequency {omega!r}")
        omega = 25.0 * 2.0 * math.pi
    return {
        "mach": mach,
        "CZ_alpha": cz0[:, sel] @ a / denom,
        "CM_alpha": cm0[:, sel] @ a / denom,
        "CZ_delta": np.asarray(t1["CZ_DEL_P_per_rad"], dtype=float),
        "CM_delta": np.asarray(t1["CM_DEL_P_per_rad"], dtype=float),
        "CM_q": np.asarray(t1["CM_Q_per_rad"], dtype=float),
        "alt_m": np.asarray(sos["altitude_m"], dtype=float),
        "a_m_s": np.asarray(sos["a_m_s"], dtype=float),
        "airframe": {
            "mass_kg": m_kg, "diameter_m": dia, "length_m": length,
            "S_m2": math.pi / 4.0 * dia**2,
            "Iyy_kgm2": m_kg * (length**2 / 12.0 + (dia / 2.0) ** 2 / 4.0),
        },
        "actuator": {"omega_rad_s": float(omega), "zeta": float(act["damping_ratio"])},
        "V0": float(d["initial_velocity_m_s"]),
    }


def isa_density(h):
    """ISA troposphere density in kg/m^3 at geometric altitude ``h`` in m (0-11 km).

    Parameters
    ----------
    h : float or casadi.SX
        Geometric altitude [m].
    """
    return 1.225 * (1.0 - 0.0065 * h / 288.15) ** 4.2559


def missile_parameters(t: dict, *, v_text: str, inertia_text: str, g_text: str) -> list[Variable]:
    """The missile's parameters ``V, altitude, Lambda, m, Iyy, S, d, omega_a, zeta_a, g`` with their defaults.

    Parameters
    ----------
    t : dict
        The coefficient tables (:func:`missile_tables`): airframe and actuator data.
    v_text, inertia_text, g_text : str
        Descriptions of ``V``, ``Iyy`` and ``g`` (they differ between the pitch and the yaw-plane model).

    Returns
    -------
    list of Variable
        In the order the models split their parameter vector.
    """
    af, act = t["airframe"], t["actuator"]
    return [
        Variable("V", "m/s", t["V0"], v_text),
        Variable("altitude", "m", 0.0, "altitude, sets density (ISA) and speed of sound (table)"),
        Variable("Lambda", "", 1.0, "control effectiveness factor on delta (fault injection)"),
        Variable("m", "kg", af["mass_kg"], "mass"),
        Variable("Iyy", "kg.m2", af["Iyy_kgm2"], inertia_text),
        Variable("S", "m2", af["S_m2"], "reference area"),
        Variable("d", "m", af["diameter_m"], "reference length (diameter)"),
        Variable("omega_a", "rad/s", act["omega_rad_s"], "actuator natural frequency"),
        Variable("zeta_a", "", act["zeta"], "actuator damping ratio"),
        Variable("g", "m/s2", 9.80665, g_text),
    ]


def missile_aero(t: dict, V, alt):
    """Mach, dynamic pressure and the Mach-scheduled coefficients at airspeed ``V`` [m/s] and altitude ``alt`` [m].

    Parameters
    ----------
    t : dict
        The coefficient tables (:func:`missile_tables`).
    V, alt : casadi.SX
        Airspeed [m/s] and altitude [m].

    Returns
    -------
    tuple of casadi.SX
        ``(Mach, Q [Pa], CZ_alpha, CZ_delta, CM_alpha, CM_q, CM_delta)`` (coefficients per rad).
    """
    mach = V / piecewise_linear(alt, t["alt_m"], t["a_m_s"])
    Q = 0.5 * isa_density(alt) * V**2
    mt = t["mach"]
    return (mach, Q, *(piecewise_linear(mach, mt, t[k]) for k in
                       ("CZ_alpha", "CZ_delta", "CM_alpha", "CM_q", "CM_delta")))


class MissileModel(PlantModel):
    """Short-period pitch dynamics of the transonic missile (with tail actuator by default).

    Parameters
    ----------
    actuator : bool
        With the second-order actuator (default): states ``alpha, q, delta,
        delta_dot``, input ``delta_cmd``, outputs ``alpha, q, delta, nz, Mach``,
        model name ``"missile"``.  Without: states ``alpha, q``, input
        ``delta`` (the fin deflection itself, as in the seed's design model),
        outputs ``alpha, q, nz, Mach`` (``nz`` then has direct feedthrough
        from ``delta``), model name ``"missile_sp"``.
    alpha_fit_max_deg : float
        Range of the ``C_Z,alpha``/``C_M,alpha`` slope fits (see module docstring).
    data_path : path, optional
        Aerodynamic data file.

    Notes
    -----
    Parameters (defaults from the data file): ``V`` (238 m/s), ``altitude``
    (0 m), ``Lambda`` (1), ``m`` (30 kg), ``Iyy`` (6.587 kg m^2), ``S``
    (0.01767 m^2), ``d`` (0.15 m), ``omega_a`` (157.08 rad/s), ``zeta_a``
    (0.707), ``g`` (9.80665 m/s^2).  Units: angles in rad.

    Attributes
    ----------
    tables : dict
        The derived coefficient tables (:func:`missile_tables`).
    aero_fun : casadi.Function
        ``p -> (CZ_alpha, CZ_delta, CM_alpha, CM_q, CM_delta, Q [Pa], Mach)``
        at the flight condition of ``p``, for controller design.
    """

    def __init__(self, *, actuator: bool = True, alpha_fit_max_deg: float = 16.0,
                 data_path: str | Path | None = None) -> None:
        t = missile_tables(alpha_fit_max_deg, data_path)
        self.tables = t
        params = missile_parameters(t, v_text="airspeed (constant in the short-period model)",
                                    inertia_text="pitch moment of inertia",
                                    g_text="gravitational acceleration (for nz)")
        p = ca.SX.sym("p", len(params))
        V, alt, Lam, m, Iyy, S, dref, wa, za, g0 = ca.vertsplit(p)
        mach, Q, CZa, CZd, CMa, CMq, CMd = missile_aero(t, V, alt)
        self.aero_fun = ca.Function("missile_aero", [p], [CZa, CZd, CMa, CMq, CMd, Q, mach], ["p"],
                                    ["CZ_alpha", "CZ_delta", "CM_alpha", "CM_q", "CM_delta", "Q", "Mach"])

        za_ = Q * S / (m * V)  # 1/s per unit C_Z
        ma_ = Q * S * dref / Iyy  # 1/s^2 per unit C_M
        if actuator:
            x = ca.SX.sym("x", 4)
            alpha, q, delta, ddelta = ca.vertsplit(x)
            u = ca.SX.sym("u", 1)
        else:
            x = ca.SX.sym("x", 2)
            alpha, q = ca.vertsplit(x)
            u = ca.SX.sym("u", 1)
            delta = u[0]
        cz = CZa * alpha + CZd * Lam * delta
        alpha_dot = za_ * cz + q
        q_dot = ma_ * (CMa * alpha + CMq * dref / (2.0 * V) * q + CMd * Lam * delta)
        nz = Q * S / (m * g0) * cz

        states = [Variable("alpha", "rad", 0.0, "angle of attack"),
                  Variable("q", "rad/s", 0.0, "pitch rate")]
        # the aerodynamics are linear in alpha (small-angle model): beyond +-90 deg they are meaningless
        outputs = [Variable("alpha", "rad", description="angle of attack", lower=-math.pi / 2, upper=math.pi / 2),
                   Variable("q", "rad/s", description="pitch rate")]
        if actuator:
            states += [Variable("delta", "rad", 0.0, "fin deflection"),
                       Variable("delta_dot", "rad/s", 0.0, "fin deflection rate")]
            dd_dot = wa**2 * (u[0] - delta) - 2.0 * za * wa * ddelta
            f = ca.vertcat(alpha_dot, q_dot, ddelta, dd_dot)
            # control-affine split: only the actuator sees delta_cmd
            f0 = ca.substitute(f, u, ca.SX.zeros(1))
            gmat = ca.vertcat(0, 0, 0, wa**2)
            inputs = [Variable("delta_cmd", "rad", 0.0, "commanded fin deflection")]
            outputs += [Variable("delta", "rad", description="fin deflection")]
            h = ca.vertcat(alpha, q, delta, nz, mach)
            name, max_step = "missile", 1e-3
        else:
            f = ca.vertcat(alpha_dot, q_dot)
            f0 = ca.substitute(f, u, ca.SX.zeros(1))
            gmat = ca.jacobian(f, u)
            inputs = [Variable("delta", "rad", 0.0, "fin deflection")]
            h = ca.vertcat(alpha, q, nz, mach)
            name, max_step = "missile_sp", 2e-3
        outputs += [Variable("nz", "", description="body-z aerodynamic force / weight (seed sign: < 0 "
                                                   "for alpha > 0)"),
                    Variable("Mach", "", description="Mach number")]
        super().__init__(
            name, states=states, inputs=inputs, parameters=params, outputs=outputs,
            x=x, u=u, p=p, f=f, h=h, f0=f0, g=gmat,
            description="transonic tail-controlled missile, pitch-plane short period"
                        + (" with 2nd-order actuator" if actuator else ""),
            source="Autenrieb/Fisher/Annaswamy seed, Case study 1 (Considered dynamics); "
                   "data: transonic_missile_aero.json",
            default_max_step=max_step, default_step=1e-2)
