"""Envelope protection on a linear short-period design model of one trim point (the first design; kept).

The design valid across the envelope is :mod:`testbed.envelope.nonlinear`;
this module is its predecessor, selected when a campaign names a ``[pitch.*]``
design of ``design_models.toml``.

The filter sits on the pitch-command connection (pilot or autopilot ->
``fcs/elevator-cmd-norm``) and solves, at every step, the CBF quadratic
program of :class:`testbed.filters.SafetyFilter`

    minimize (u - u*)^2   subject to every barrier row and  u_min <= u <= u_max

on the short-period design model of :mod:`testbed.envelope.design`
(``x = [alpha, q]`` in rad and rad/s, ``x' = A (x - x0) + B (u - u0)``).

Barriers (limits from ``aircraft/<name>/aircraft.toml``, converted to rad):

* ``alpha_max``: ``h = alpha_max - alpha``, ``alpha_min``: ``h = alpha - alpha_min``.
  With ``neglect_direct_lift`` (default) the elevator's direct lift (the
  small ``B[0]`` entry) is dropped from the design model, so ``h`` has
  relative degree 2 and the high-order CBF of the Autenrieb/Fisher/Annaswamy
  slides (missile case study: ``psi_1 = h' + gamma_1 h``,
  ``psi_2 = psi_1' + gamma_2 psi_1 >= 0``) is used.  Keeping ``B[0]`` gives
  relative degree 1 with a very small ``L_g h``: the filter then needs
  full-scale commands to move alpha directly, which the actuator bounds make
  infeasible; the pitch-rate path is the physical one.
* ``nz_max``: ``h = nz_max - nz(x)``, ``nz_min``: ``h = nz(x) - nz_min`` with
  ``nz(x) = nz0 + c_alpha (alpha - alpha0)``, the alpha part of the linearized
  ``nz = nz0 + (V0/g) (q - alpha')`` (:attr:`PitchDesign.nz_row`).  The
  pitch-rate part is left out of the barrier: its input authority is too
  small for a relative-degree-1 barrier to act in time (it runs infeasible
  in pulls), so nz is limited like alpha, by a relative-degree-2 HOCBF with
  gains ``(gamma_nz, gamma_nz)``.

With ``speed_state`` the design model also carries the speed and the pitch
attitude (:func:`longitudinal_design_model`): nz per alpha then scales with
``(V/V0)^2`` inside the Lie derivatives, so a barrier sees the speed gain of
a sustained push-over or dive coming; without it, ``qbar`` is a measured
parameter frozen over the step.

Assumptions under which the barrier conditions imply safety: the design
model is exact (it is not: JSBSim is nonlinear, has actuator and FCS
dynamics, and speed changes during a manoeuvre; the resulting violations are
what the campaigns measure, with a stated tolerance), the states alpha and q
are measured without delay, the command is held over the step, and the QP is
feasible within the stick range (else the configured policy applies and the
step is reported ``infeasible``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca

from testbed.barriers import DesignModel, ZeroingCBF
from testbed.core.errors import ConfigurationError
from testbed.envelope.design import PitchDesign, load_design
from testbed.filters.block import SafetyFilterBlock

_DEG = math.pi / 180.0


def pitch_design_model(design: PitchDesign, *, neglect_direct_lift: bool = True, schedule: bool = True,
                       u_range: tuple[float, float] = (-1.0, 1.0)) -> DesignModel:
    """The short-period design model as a control-affine :class:`DesignModel` (absolute states).

    With ``schedule`` the aerodynamic derivatives are scaled with the measured
    dynamic pressure ``qbar`` [psf] (a parameter port of the filter): with
    ``r = qbar / qbar0`` and ``s = sqrt(r)`` (the speed ratio at constant
    density), ``Z_alpha`` and ``M_q`` scale with ``s``, ``M_alpha`` and
    ``M_delta`` with ``r``.  Without it the model is frozen at the trim point.
    """
    alpha, q, qbar = ca.SX.sym("alpha"), ca.SX.sym("q"), ca.SX.sym("qbar")
    x = ca.vertcat(alpha, q)
    A = design.A
    B = design.B[:, 0].copy()
    if neglect_direct_lift:
        B[0] = 0.0
    if schedule:
        r = ca.fmax(qbar, 1e-3) / design.qbar0_psf
        s = ca.sqrt(r)
    else:
        r = s = 1.0
    da, dq = alpha - design.alpha0, q - design.q0
    f = ca.vertcat(A[0, 0] * s * da + A[0, 1] * dq - B[0] * r * design.u0,
                   A[1, 0] * r * da + A[1, 1] * s * dq - B[1] * r * design.u0)
    g = ca.vertcat(B[0] * r, B[1] * r)
    return DesignModel(x, f, g, state_names=["alpha", "q"], input_names=["elevator"],
                       state_units=["rad", "rad/s"], input_units=[""], u_min=[u_range[0]], u_max=[u_range[1]],
                       p=qbar, param_names=["qbar"], param_values=[design.qbar0_psf], param_units=["psf"],
                       sample_box=([-0.5, -2.0], [0.8, 2.0]), name=f"{design.aircraft}/{design.name}")


def longitudinal_design_model(design: PitchDesign, *, neglect_direct_lift: bool = True,
                              u_range: tuple[float, float] = (-1.0, 1.0)) -> DesignModel:
    """Short period plus speed and pitch attitude, ``x = [alpha, q, V, theta]`` (rad, rad/s, ft/s, rad).

    The rows of ``alpha`` and ``q`` are those of :func:`pitch_design_model`
    with the dynamic-pressure ratio now a function of the speed state,
    ``r = (V / V0)^2`` (constant density), plus their linearized speed terms;
    ``V'`` and ``theta' = q`` come from the same JSBSim linearization.  A
    barrier on nz then sees in its Lie derivative that nz at a given alpha
    grows as the aircraft accelerates (a push-over or a dive), which the
    frozen-``qbar`` model cannot.
    """
    if design.A_long is None:
        raise ConfigurationError(f"design {design.aircraft}/{design.name} has no longitudinal model; run "
                                 f"`testbed design-models {design.aircraft}`")
    alpha, q, V, theta = (ca.SX.sym(n) for n in ("alpha", "q", "V", "theta"))
    x = ca.vertcat(alpha, q, V, theta)
    AL, BL = design.A_long, design.B_long[:, 0]  # order V, alpha, theta, q
    v0 = design.v0_fps
    s = ca.fmax(V, 1.0) / v0
    r = s * s
    da, dq, dv, dth = alpha - design.alpha0, q - design.q0, V - v0, theta - design.theta0
    # the elevator's direct lift on alpha and drag on V are dropped with neglect_direct_lift: the barriers
    # keep relative degree 2 through the pitch rate (see the module docstring)
    b_alpha = 0.0 if neglect_direct_lift else BL[1]
    b_v = 0.0 if neglect_direct_lift else BL[0]
    f = ca.vertcat(
        AL[1, 1] * s * da + AL[1, 3] * dq + AL[1, 0] * dv - b_alpha * r * design.u0,
        AL[3, 1] * r * da + AL[3, 3] * s * dq + AL[3, 0] * dv - BL[3] * r * design.u0,
        AL[0, 0] * dv + AL[0, 1] * da + AL[0, 2] * dth + AL[0, 3] * dq - b_v * design.u0,
        q,
    )
    g = ca.vertcat(b_alpha * r, BL[3] * r, b_v, 0.0)
    return DesignModel(x, f, g, state_names=["alpha", "q", "V", "theta"], input_names=["elevator"],
                       state_units=["rad", "rad/s", "ft/s", "rad"], input_units=[""], u_min=[u_range[0]],
                       u_max=[u_range[1]], sample_box=([-0.5, -2.0, 0.5 * v0, -1.0], [0.8, 2.0, 1.5 * v0, 1.0]),
                       name=f"{design.aircraft}/{design.name}/longitudinal")


def envelope_barriers(design: PitchDesign, model: DesignModel, limits: dict[str, float], *,
                      gamma_alpha: Sequence[float] = (2.0, 2.0), gamma_nz: float = 2.0) -> list[ZeroingCBF]:
    """Barriers for the requested limits.

    Parameters
    ----------
    limits : dict
        Any of ``alpha_max``, ``alpha_min`` (deg), ``nz_max``, ``nz_min`` (g).
    gamma_alpha : (gamma_1, gamma_2)
        Linear class-K gains of the alpha HOCBF [1/s].
    gamma_nz : float
        Linear class-K gain of the load-factor CBF [1/s].
    """
    alpha = model.x[0]
    c, _ = design.nz_row
    if "V" in model.state_names:  # the speed is a state: nz per alpha grows with (V / V0)^2
        r = (ca.fmax(model.x[2], 1.0) / design.v0_fps) ** 2
    else:  # the measured dynamic pressure, frozen over the step
        r = ca.fmax(model.p[0], 1e-3) / design.qbar0_psf
    # load factor through alpha only: the pitch-rate share c[1] q of nz has an input authority far too
    # small to act on in time (a relative-degree-1 barrier that is nearly of degree 2 runs infeasible);
    # as an alpha-proportional limit it gets the same HOCBF as alpha itself
    nz = design.nz0 + c[0] * r * (alpha - design.alpha0)
    out = []
    for name, value in limits.items():
        if name == "alpha_max":
            out.append(ZeroingCBF(value * _DEG - alpha, list(gamma_alpha), name=name))
        elif name == "alpha_min":
            out.append(ZeroingCBF(alpha - value * _DEG, list(gamma_alpha), name=name))
        elif name == "nz_max":
            out.append(ZeroingCBF(value - nz, [gamma_nz, gamma_nz], name=name))
        elif name == "nz_min":
            out.append(ZeroingCBF(nz - value, [gamma_nz, gamma_nz], name=name))
        else:
            raise ConfigurationError(f"envelope protection: unknown limit {name!r}; known: alpha_max, alpha_min, "
                                     "nz_max, nz_min")
    return out


class LinearEnvelopeProtection(SafetyFilterBlock):
    """Pitch-axis envelope protection on a linear short-period design (one trim point) of a JSBSim aircraft.

    The design of the first envelope-protection campaigns, kept for comparison:
    :class:`testbed.envelope.nonlinear.EnvelopeProtection` is the design valid
    across the flight envelope.

    Ports: inputs ``alpha`` [rad], ``q`` [rad/s], ``qbar`` [psf] (connect
    ``aero/alpha-rad``, ``velocities/q-rad_sec``, ``aero/qbar-psf``),
    ``elevator_nom`` (the pilot's command);
    outputs ``elevator`` (to ``fcs/elevator-cmd-norm``) and the signals of
    :class:`~testbed.filters.block.SafetyFilterBlock` (``status``,
    ``alpha_max.h``, ``alpha_max.psi1``, ``nz_max.h``, ``solve_time``, ...).

    Parameters
    ----------
    name : str
        Block name.
    aircraft : str
        Folder of ``aircraft/`` with ``aircraft.toml`` and ``design_models.toml``.
    design : str
        Name of the pitch design model (operating point).
    limits : sequence of str or dict
        Limit names of ``aircraft.toml`` (``alpha_max``, ``nz_max`` ...), or a
        mapping name -> value (deg for alpha, g for nz) to override them.
    gamma_alpha : (float, float)
        HOCBF gains of the alpha barriers [1/s].
    gamma_nz : float
        CBF gain of the load-factor barriers [1/s].
    neglect_direct_lift : bool
        Drop the elevator's direct lift from the design model (see the module docstring).
    speed_state : bool
        Design on :func:`longitudinal_design_model` (states alpha, q, V,
        theta; inputs ``V`` [ft/s] from ``velocities/vt-fps`` and ``theta``
        [rad] from ``attitude/theta-rad`` instead of ``qbar``), so the barriers
        anticipate the speed change of a sustained push-over or dive.
    bypass : bool
        Pass the nominal command through unchanged while still computing and
        logging every barrier (the unprotected reference run).
    """

    def __init__(self, name: str, aircraft: str, design: str, limits: Sequence[str] | dict = ("alpha_max", "nz_max"),
                 *, gamma_alpha: Sequence[float] = (2.0, 2.0), gamma_nz: float = 2.0,
                 neglect_direct_lift: bool = True, speed_state: bool = False, bypass: bool = False,
                 aircraft_path: str | None = None,
                 compiled: bool | str = "auto", step_size: float | None = None) -> None:
        from testbed.blocks.jsbsim_block import load_aircraft_data

        pd = load_design(aircraft, design, aircraft_path)
        data = load_aircraft_data(aircraft, aircraft_path)
        table = dict(getattr(data, "limits", {}) or {}) if data is not None else {}
        if isinstance(limits, dict):
            values = {k: float(v) for k, v in limits.items()}
        else:
            values = {}
            for k in limits:
                if k not in table:
                    raise ConfigurationError(f"block {name!r}: aircraft {aircraft!r} has no limit {k!r} in "
                                             f"aircraft.toml; limits are {sorted(table)}")
                values[k] = float(table[k].value)
        u_range = (pd.u_min, pd.u_max)  # where the surface is not saturated at the design point
        if speed_state:
            model = longitudinal_design_model(pd, neglect_direct_lift=neglect_direct_lift, u_range=u_range)
        else:
            model = pitch_design_model(pd, neglect_direct_lift=neglect_direct_lift, u_range=u_range)
        barriers = envelope_barriers(pd, model, values, gamma_alpha=gamma_alpha, gamma_nz=gamma_nz)
        units = {b.name: "rad" for b in barriers if b.name.startswith("alpha")}
        super().__init__(name, model, barriers, compiled=compiled, step_size=step_size, bypass=bypass,
                         h_units=units)
        self.design, self.limit_values = pd, values

    def describe(self) -> str:
        return (f"LinearEnvelopeProtection {self.name!r} ({self.design.aircraft}/{self.design.name}, "
                f"{', '.join(self.limit_values)}{', bypassed' if self.bypass else ''})")
