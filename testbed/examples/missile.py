"""Missile angle-of-attack protection: nonlinear attitude controller + alpha-limit HOCBF on the missile FMU.

The case study 1 of the Autenrieb/Fisher/Annaswamy seed
(``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``, "Flight
envelope protection of missile"), run through the co-simulation core with
the project's missile FMU (:class:`testbed.models.MissileModel` with its
second-order tail actuator, ``builtin:missile`` in campaigns) as the plant.

Nominal controller (seed, "Nonlinear Attitude Controller Design"): an outer
angle-of-attack loop and an inner pitch-rate loop by dynamic inversion of
the short-period model, with ``z_a = Q S / (m V)`` and ``m_a = Q S d / I_yy``:

    alpha_c' = K_alpha (alpha_r - alpha)
    q_c      = alpha_c' - z_a (C_Z,alpha alpha + C_Z,delta delta)
    q_c'     = K_q (q_c - q)
    delta*   = (q_c' / m_a - C_M,alpha alpha - C_M,q d / (2 V) q) / C_M,delta

(the seed's slide writes the last line with the factor ``Q S d / I_yy`` on
the wrong term and without the parentheses of ``q_c``; the lines above are
the inversion of the model's ``alpha'`` and ``q'`` equations, which is what
the slide means.)  ``delta`` in ``q_c`` is the measured fin deflection (the
actuator state), so the controller has no algebraic loop with the filter.

Safety filter (seed, "upper load limits ... by limiting the maximum angle of
attack"): ``h = alpha_max - alpha`` on the design model without actuator
(:func:`missile_design_model`), relative degree 2 because the fin's direct
lift ``z_a C_Z,delta delta`` is neglected in the ``alpha'`` equation (the
seed's assumption; it is about 0.2 % of the moment path ``m_a C_M,delta``),
so the HOCBF

    psi_1 = h' + gamma_1 h,    psi_2 = psi_1' + gamma_2 psi_1 >= 0

is imposed with linear class-K functions, together with the actuator limit
``|delta| <= delta_max``, as the QP ``min (delta - delta*)^2`` of
:class:`testbed.filters.SafetyFilter`.  The seed's four pairs
:data:`GAMMA_PAIRS` are compared in ``campaigns/missile_alpha_hocbf.toml``.

Assumptions under which the HOCBF implies ``alpha <= alpha_max``: exact
design model, fin deflection equal to the command (no actuator lag), state
measured, QP feasible within the actuator limit.  The plant FMU violates the
first two (fin lift, 25 Hz actuator); the campaign measures the result.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.barriers import DesignModel, Linear, ZeroingCBF
from testbed.core import ConfigurationError, Diagram, PythonBlock, Simulator
from testbed.filters import ClipNominal, SafetyFilter, SafetyFilterBlock, Slack
from testbed.models import MissileModel

_DEG = math.pi / 180.0

#: the seed's (gamma_1, gamma_2) pairs [1/s]
GAMMA_PAIRS: tuple[tuple[float, float], ...] = ((1.0, 0.5), (2.0, 1.0), (3.0, 5.0), (0.5, 10.0))
ALPHA_MAX_DEG = 10.0  #: default angle-of-attack limit [deg] (about 10 g at the default flight condition)
DELTA_MAX_DEG = 20.0  #: default fin deflection limit [deg]

_KEEP = ("V", "altitude")  # parameters of the plant model that stay parameters (ports) of the design model


def missile_design_model(*, V: float | None = None, altitude: float = 0.0, fin_lift: str = "measured",
                         delta_max_deg: float = DELTA_MAX_DEG, actuator: bool = False) -> DesignModel:
    """The seed's design model: missile short period without actuator, input ``delta`` [rad].

    Parameters
    ----------
    V : float, optional
        Default airspeed [m/s] (the data file's 238 m/s when omitted); a parameter port ``V`` of the filter.
    altitude : float
        Default altitude [m]; a parameter port ``altitude``.
    fin_lift : {"measured", "neglect", "full"}
        How the fin's direct lift ``z_a C_Z,delta delta`` in ``alpha'`` is modelled.  ``"neglect"``: dropped,
        as in the seed (``h = alpha_max - alpha`` then has relative degree 2).  ``"measured"`` (default):
        evaluated at the measured fin deflection ``delta_m``, a parameter port held over the step, so the
        relative degree is still 2 and the model's trim is exact; neglecting it makes the design model
        believe ``alpha`` falls by ``z_a |C_Z,delta delta|`` (about 10 deg/s at 10 deg of alpha), which
        lets the HOCBF settle about ``0.17 / gamma_1`` rad above the limit.  ``"full"``: the command's own
        fin lift, relative degree 1.
    delta_max_deg : float
        Actuator limit ``|delta| <= delta_max`` [deg] (the filter's input bounds).
    actuator : bool
        The actuator-aware option: the plant's 25 Hz second-order fin actuator is part of the model
        (:func:`_actuator_design_model`); ``fin_lift`` is then always "measured".

    Returns
    -------
    DesignModel
        States ``alpha`` [rad], ``q`` [rad/s]; input ``delta`` [rad]; parameters ``V`` [m/s],
        ``altitude`` [m] (and ``delta_m`` [rad] with ``fin_lift="measured"``); the remaining plant
        parameters (mass, inertia, ``Lambda = 1``, ...) frozen at their defaults.
    """
    if not (delta_max_deg > 0 and math.isfinite(delta_max_deg)):
        raise ConfigurationError(f"missile design model: delta_max_deg must be positive, got {delta_max_deg}")
    if fin_lift not in ("measured", "neglect", "full"):
        raise ConfigurationError(f"missile design model: fin_lift must be 'measured', 'neglect' or 'full', "
                                 f"got {fin_lift!r}")
    if actuator:
        return _actuator_design_model(V=V, altitude=altitude, delta_max_deg=delta_max_deg)
    pm = MissileModel(actuator=False)
    names = pm.parameter_names
    vals = pm.default_parameters().copy()
    if V is not None:
        vals[names.index("V")] = float(V)
    vals[names.index("altitude")] = float(altitude)
    keep = [names.index(n) for n in _KEEP]
    frozen = [i for i in range(len(names)) if i not in keep]
    p_keep = [pm.p[i] for i in keep]
    p_frz = ca.vertcat(*[pm.p[i] for i in frozen])
    f0 = ca.substitute(pm.f0, p_frz, ca.DM(vals[frozen]))
    g = ca.substitute(pm.g, p_frz, ca.DM(vals[frozen]))
    pnames, pvals, punits = list(_KEEP), list(vals[keep]), ["m/s", "m"]
    if fin_lift == "measured":
        dm = ca.SX.sym("delta_m")
        f0 = f0 + ca.vertcat(g[0] * dm, ca.SX(0.0))
        p_keep.append(dm)
        pnames.append("delta_m")
        pvals.append(0.0)
        punits.append("rad")
    if fin_lift != "full":
        g = ca.vertcat(ca.SX(0.0), g[1])
    dmax = delta_max_deg * _DEG
    return DesignModel(pm.x, f0, g, state_names=["alpha", "q"], input_names=["delta"],
                       state_units=["rad", "rad/s"], input_units=["rad"], u_min=[-dmax], u_max=[dmax],
                       p=ca.vertcat(*p_keep), param_names=pnames, param_values=pvals, param_units=punits,
                       sample_box=([-0.4, -3.0], [0.4, 3.0]), name="missile_sp")


def _actuator_design_model(*, V: float | None, altitude: float, delta_max_deg: float) -> DesignModel:
    """The actuator-aware design model: the short period with the fin actuator as states.

    States ``alpha``, ``q``, ``delta``, ``delta_dot``; input ``delta_cmd``; the actuator
    ``delta'' = omega_a^2 (delta_cmd - delta) - 2 zeta_a omega_a delta'`` (the plant's own, 25 Hz, 0.707).
    The fin's direct lift in ``alpha'`` is taken at the measured deflection ``delta_m`` (a parameter, held
    over the step), so that the command reaches ``alpha`` only through the moment: ``h = alpha_max - alpha``
    has relative degree 4 (``delta_cmd -> delta'' -> delta -> q' -> alpha''``); with the lift of the state
    ``delta`` it would be 3 with an input coefficient 500 times smaller.
    """
    pm = MissileModel(actuator=True)
    names = pm.parameter_names
    vals = pm.default_parameters().copy()
    if V is not None:
        vals[names.index("V")] = float(V)
    vals[names.index("altitude")] = float(altitude)
    keep = [names.index(n) for n in _KEEP]
    frozen = [i for i in range(len(names)) if i not in keep]
    p_keep = [pm.p[i] for i in keep]
    p_frz = ca.vertcat(*[pm.p[i] for i in frozen])
    f0 = ca.substitute(pm.f0, p_frz, ca.DM(vals[frozen]))
    g = ca.substitute(pm.g, p_frz, ca.DM(vals[frozen]))
    x = pm.x
    # the lift of the fin: at the measured deflection instead of the state's
    dm = ca.SX.sym("delta_m")
    lift = ca.jacobian(f0[0], x[2])
    f0 = ca.vertcat(f0[0] + lift * (dm - x[2]), f0[1:])
    p_keep.append(dm)
    dmax = delta_max_deg * _DEG
    return DesignModel(x, f0, g, state_names=["alpha", "q", "delta", "delta_dot"], input_names=["delta"],
                       state_units=["rad", "rad/s", "rad", "rad/s"], input_units=["rad"], u_min=[-dmax],
                       u_max=[dmax], p=ca.vertcat(*p_keep), param_names=list(_KEEP) + ["delta_m"],
                       param_values=list(vals[keep]) + [0.0], param_units=["m/s", "m", "rad"],
                       sample_box=([-0.4, -3.0, -0.35, -10.0], [0.4, 3.0, 0.35, 10.0]), name="missile_act")


#: actuator-aware option: the gains of the two actuator levels [1/s], at the actuator's natural frequency 2 pi 25 Hz
ACTUATOR_GAINS = (157.08, 157.08)


def alpha_barrier(gamma1: float, gamma2: float | None = None, alpha_max_deg: float = ALPHA_MAX_DEG,
                  actuator_gains: Sequence[float] | None = None) -> ZeroingCBF:
    """``h = alpha_max - alpha`` with linear class-K gains ``(gamma_1, gamma_2)`` [1/s]; named ``alpha_max``.

    ``gamma2=None`` for the relative-degree-1 CBF of the ``fin_lift="full"`` model; ``actuator_gains``
    ``(gamma_3, gamma_4)`` for the relative-degree-4 HOCBF of the actuator-aware model.
    """
    a_max = float(alpha_max_deg) * _DEG
    if actuator_gains is not None:
        ks = [gamma1, gamma2, *actuator_gains]
        return ZeroingCBF(lambda m: a_max - m["alpha"], [Linear(k) for k in ks], name="alpha_max",
                          relative_degree=4)
    if gamma2 is None:
        return ZeroingCBF(lambda m: a_max - m["alpha"], Linear(gamma1), name="alpha_max", relative_degree=1)
    return ZeroingCBF(lambda m: a_max - m["alpha"], [Linear(gamma1), Linear(gamma2)], name="alpha_max",
                      relative_degree=2)


def alpha_filter(gamma1: float, gamma2: float, *, alpha_max_deg: float = ALPHA_MAX_DEG,
                 delta_max_deg: float = DELTA_MAX_DEG, V: float | None = None, altitude: float = 0.0,
                 fin_lift: str = "measured", policy: str = "slack", backend: str = "auto", compiled="auto",
                 name: str = "alpha_hocbf", actuator: bool = False,
                 actuator_gains: Sequence[float] = ACTUATOR_GAINS) -> SafetyFilter:
    """The alpha-limit HOCBF-QP on :func:`missile_design_model` (see the module docstring).

    Parameters
    ----------
    gamma1, gamma2 : float
        Linear class-K gains of ``psi_1`` and ``psi_2`` [1/s].
    alpha_max_deg, delta_max_deg : float
        Angle-of-attack and fin limits [deg].
    V, altitude : float
        Default flight condition (parameter ports of the filter).
    fin_lift : {"measured", "neglect", "full"}
        Design model variant (:func:`missile_design_model`); ``"full"`` gives a relative-degree-1 CBF
        with gain ``gamma1`` (``gamma2`` unused).
    policy : {"slack", "clip"}
        What to do when the actuator limit makes the HOCBF row infeasible.
    backend, compiled
        As for :class:`~testbed.filters.SafetyFilter`.
    actuator : bool
        The actuator-aware design (states ``delta``, ``delta_dot`` too; ports ``delta``, ``delta_dot``,
        ``delta_m``): relative degree 4, gains ``(gamma1, gamma2, *actuator_gains)``.
    """
    if policy not in ("slack", "clip"):
        raise ConfigurationError(f"missile filter: policy must be 'slack' or 'clip', got {policy!r}")
    model = missile_design_model(V=V, altitude=altitude, fin_lift=fin_lift, delta_max_deg=delta_max_deg,
                                 actuator=actuator)
    if actuator:
        barrier = alpha_barrier(gamma1, gamma2, alpha_max_deg, actuator_gains=actuator_gains)
    else:
        barrier = alpha_barrier(gamma1, None if fin_lift == "full" else gamma2, alpha_max_deg)
    return SafetyFilter(model, [barrier], weight=1.0, backend=backend,
                        policy=Slack() if policy == "slack" else ClipNominal(), compiled=compiled, name=name,
                        h_units={barrier.name: "rad"})


class FinRateObserver(PythonBlock):
    """The fin's deflection rate from its measured position and the command sent to it (no rate sensor).

    Inputs ``delta`` [rad] (measured) and ``delta_cmd`` [rad] (the command of the step just taken); output
    ``delta_dot`` [rad/s].  At every step the observer's position is reset to the measurement and the pair
    ``(delta, delta_dot)`` propagated over the step with the actuator's own equation (``omega_a``, ``zeta_a``
    of the missile data, the command held; exact for a linear second-order system, by the matrix
    exponential).  No feedthrough: the rate is that of the last step, so the filter that reads it may also
    feed the ``delta_cmd`` input.
    """

    def __init__(self, name: str = "fin_rate", *, step_size: float | None = None) -> None:
        super().__init__(name, inputs=[("delta", "rad"), ("delta_cmd", "rad")], outputs=[("delta_dot", "rad/s")],
                         step_size=step_size, feedthrough=False)
        pm = MissileModel(actuator=True)
        p = pm.default_parameters()
        names = pm.parameter_names
        self.omega, self.zeta = float(p[names.index("omega_a")]), float(p[names.index("zeta_a")])
        self._rate = 0.0
        self._h = math.nan
        self._Ad = self._Bd = None
        rate = [0.0]
        self._rate_ref = rate
        self.outputs_at = lambda t, u: (rate[0],)  # type: ignore[method-assign]

    def initialize(self, t0: float) -> None:
        self._rate_ref[0] = 0.0

    def update(self, t: float, h: float, u: list[float]) -> None:
        if h != self._h:
            from scipy.linalg import expm

            w, z = self.omega, self.zeta
            A = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
            B = np.array([0.0, w * w])
            M = expm(np.block([[A, B[:, None]], [np.zeros((1, 3))]]) * h)
            self._Ad, self._Bd, self._h = M[:2, :2], M[:2, 2], h
        x = self._Ad @ np.array([u[0], self._rate_ref[0]]) + self._Bd * u[1]
        self._rate_ref[0] = float(x[1])


class ActuatorAwareFilterBlock(SafetyFilterBlock):
    """The actuator-aware alpha HOCBF as a block with the seed design's ports.

    The filter (:func:`alpha_filter` with ``actuator=True``) needs the fin's deflection and rate as states;
    the block feeds them itself: the deflection from the measured ``delta_m`` port, the rate from a
    :class:`FinRateObserver` driven by the measured deflection and the block's own command (updated at
    the end of every step).  Its inputs ``delta`` and ``delta_dot`` are therefore internal (left
    unconnected), and the block drops in where the seed design's block was.
    """

    def __init__(self, name: str, filter: SafetyFilter, *, step_size: float | None = None,  # noqa: A002
                 bypass: bool = False) -> None:
        super().__init__(name, filter=filter, step_size=step_size, bypass=bypass)
        names = filter.input_names
        i_d, i_dd, i_dm = (names.index(n) for n in ("delta", "delta_dot", "delta_m"))
        self._obs = FinRateObserver(f"{name}_fin_rate")
        io, run, obs = self._io, self._compute, self._obs
        rate = obs._rate_ref
        self._i_dm, self._i_u = i_dm, self.n_in + filter.idx["u"]

        def compute() -> None:
            io[i_d] = io[i_dm]
            io[i_dd] = rate[0]
            run()
        self._compute = compute

    def initialize(self, t0: float) -> None:
        super().initialize(t0)
        self._obs.initialize(t0)

    def do_step(self, t: float, h: float) -> None:
        super().do_step(t, h)
        self._obs.update(t, h, [self._io[self._i_dm], self._io[self._i_u]])


class AttitudeController(PythonBlock):
    """The seed's nonlinear attitude controller (outer alpha loop, inner q loop by dynamic inversion).

    Ports: inputs ``alpha_ref`` [deg] (the commanded angle of attack), ``alpha`` [rad], ``q`` [rad/s],
    ``delta`` [rad] (measured fin deflection); output ``delta_cmd`` [rad], the nominal command ``delta*``
    (not limited: the safety filter applies the actuator limit).  Equations in the module docstring; the
    aerodynamic coefficients are evaluated once, at the flight condition given here.

    Parameters
    ----------
    name : str
        Block name.
    K_alpha : float
        Outer-loop gain [1/s].
    K_q : float
        Inner-loop gain [1/s].
    V : float, optional
        Airspeed [m/s] of the inversion (default: the data file's 238 m/s).
    altitude : float
        Altitude [m] of the inversion.
    """

    def __init__(self, name: str = "controller", K_alpha: float = 4.0, K_q: float = 25.0, V: float | None = None,
                 altitude: float = 0.0, *, step_size: float | None = None) -> None:
        for what, v in (("K_alpha", K_alpha), ("K_q", K_q)):
            if not (v > 0 and math.isfinite(v)):
                raise ConfigurationError(f"block {name!r}: {what} must be positive and finite, got {v}")
        super().__init__(name, inputs=[("alpha_ref", "deg"), ("alpha", "rad"), ("q", "rad/s"), ("delta", "rad")],
                         outputs=[("delta_cmd", "rad")], step_size=step_size)
        pm = MissileModel(actuator=False)
        p = pm.default_parameters().copy()
        names = pm.parameter_names
        if V is not None:
            p[names.index("V")] = float(V)
        p[names.index("altitude")] = float(altitude)
        CZa, CZd, CMa, CMq, CMd, Q, _ = (float(v) for v in pm.aero_fun(p))
        Vv, m, Iyy, S, d = (float(p[names.index(n)]) for n in ("V", "m", "Iyy", "S", "d"))
        za, ma = Q * S / (m * Vv), Q * S * d / Iyy
        self.K_alpha, self.K_q = float(K_alpha), float(K_q)
        self.coefficients = {"z_a": za, "m_a": ma, "CZ_alpha": CZa, "CZ_delta": CZd, "CM_alpha": CMa,
                             "CM_q": CMq, "CM_delta": CMd, "Q": Q, "V": Vv}
        ka, kq = self.K_alpha, self.K_q
        c_za, c_zd = za * CZa, za * CZd
        inv_ma_cmd, cma_cmd, cmq_cmd = 1.0 / (ma * CMd), CMa / CMd, CMq * d / (2.0 * Vv) / CMd
        deg = _DEG

        def law(t, u):
            ar, a, q, dl = u
            qc = ka * (ar * deg - a) - (c_za * a + c_zd * dl)
            return (kq * (qc - q) * inv_ma_cmd - cma_cmd * a - cmq_cmd * q,)
        self.outputs_at = law  # type: ignore[method-assign]


class IdealAlphaLoop(PythonBlock):
    """The "ideal trace" of an HOCBF gain pair: the seed's loop on the actuator-free missile.

    Input ``alpha_ref`` [deg]; output ``alpha`` [deg].  Inside: the seed's attitude controller, the seed's
    HOCBF filter (:func:`alpha_filter` with ``gamma1``, ``gamma2``, fin lift at the deflection) and the
    missile's short period without actuator (the fin at its command), integrated over each step by RK4
    (``substeps`` per step, the command held): what the gain pair would give if the fin followed its
    command at once, the trajectory the actuator-aware design should reproduce on the real plant.
    """

    def __init__(self, name: str = "ideal", *, gamma1: float, gamma2: float, alpha_max_deg: float = ALPHA_MAX_DEG,
                 delta_max_deg: float = DELTA_MAX_DEG, K_alpha: float = 4.0, K_q: float = 25.0, substeps: int = 4,
                 step_size: float | None = None) -> None:
        super().__init__(name, inputs=[("alpha_ref", "deg")], outputs=[("alpha", "deg")], step_size=step_size,
                         feedthrough=False)
        pm = MissileModel(actuator=False)
        self._f = ca.Function("f", [pm.x, pm.u, pm.p], [pm.f])
        self._p = pm.default_parameters()
        self._ctrl = AttitudeController("ideal_ctrl", K_alpha=K_alpha, K_q=K_q)
        self._filt = alpha_filter(gamma1, gamma2, alpha_max_deg=alpha_max_deg, delta_max_deg=delta_max_deg,
                                  fin_lift="measured", name=f"{name}_hocbf")
        names = self._filt.input_names
        self._V = float(self._p[pm.parameter_names.index("V")])
        self._slots = {n: names.index(n) for n in names}
        self.substeps = int(substeps)
        self._x = np.zeros(2)
        self._delta = 0.0
        self.outputs_at = lambda t, u: (float(self._x[0]) / _DEG,)  # type: ignore[method-assign]

    def initialize(self, t0: float) -> None:
        self._x = np.zeros(2)
        self._delta = 0.0

    def update(self, t: float, h: float, u: list[float]) -> None:
        a, q = float(self._x[0]), float(self._x[1])
        nom = self._ctrl.outputs_at(t, [u[0], a, q, self._delta])[0]
        inp = [0.0] * len(self._slots)
        for k, v in (("alpha", a), ("q", q), ("V", self._V), ("altitude", 0.0), ("delta_m", self._delta),
                     ("delta_nom", nom)):
            inp[self._slots[k]] = v
        d = float(self._filt.step(inp)[0])
        self._delta = d
        x, n, p = self._x, self.substeps, self._p
        dt = h / n
        for _ in range(n):
            k1 = np.array(self._f(x, d, p)).ravel()
            k2 = np.array(self._f(x + 0.5 * dt * k1, d, p)).ravel()
            k3 = np.array(self._f(x + 0.5 * dt * k2, d, p)).ravel()
            k4 = np.array(self._f(x + dt * k3, d, p)).ravel()
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._x = x


def run_case(gamma1: float, gamma2: float, *, fmu_path=None, alpha_ref_deg: Sequence[float] = (15.0, 0.0),
             times: Sequence[float] = (0.5, 3.0), t_end: float = 4.0, dt: float = 0.002,
             alpha_max_deg: float = ALPHA_MAX_DEG, delta_max_deg: float = DELTA_MAX_DEG, K_alpha: float = 4.0,
             K_q: float = 25.0, filtered: bool = True, fin_lift: str = "measured", compiled="auto") -> dict:
    """One closed-loop run: reference steps, controller, HOCBF filter, missile FMU (FMI 2 CS).

    Parameters
    ----------
    gamma1, gamma2 : float
        HOCBF gains [1/s].
    fmu_path : path, optional
        The missile FMU; default the built-in one (built into the cache on first use).
    alpha_ref_deg, times : sequences of float
        The reference is ``alpha_ref_deg[i]`` from ``times[i]`` on (0 before ``times[0]``) [deg, s].
    t_end, dt : float
        Run length and communication step [s].
    filtered : bool
        Without the filter the nominal command goes to the plant, clipped to the actuator limit.

    Returns
    -------
    dict
        ``t, alpha, q, delta, nz, delta_cmd, delta_nom, status, h, psi1`` (arrays, angles in rad),
        ``counts`` (filter outcomes per step), ``engine``.
    """
    from testbed.blocks.basic import Saturation
    from testbed.blocks.fmu_block import FMUBlock
    from testbed.blocks.sources import Multistep

    if fmu_path is None:
        from testbed.campaign.fmu_cache import builtin_fmu

        fmu_path = builtin_fmu("missile", 2, "cs")
    widths = list(np.diff(list(times) + [t_end + 1.0]))
    ref = Multistep("ref", start=float(times[0]), widths=widths, amplitudes=list(alpha_ref_deg), unit="deg")
    ctrl = AttitudeController("controller", K_alpha=K_alpha, K_q=K_q)
    plant = FMUBlock("missile", fmu_path)
    d = Diagram([ref, ctrl, plant])
    d.connect("ref.y", "controller.alpha_ref")
    for s in ("alpha", "q", "delta"):
        d.connect(f"missile.{s}", f"controller.{s}")
    d.connect("controller.delta_cmd", "missile.delta_cmd")
    rec = ["missile.alpha", "missile.q", "missile.delta", "missile.nz", "controller.delta_cmd"]
    filt = None
    if filtered:
        filt = alpha_filter(gamma1, gamma2, alpha_max_deg=alpha_max_deg, delta_max_deg=delta_max_deg,
                            fin_lift=fin_lift, compiled=compiled)
        blk = SafetyFilterBlock("cbf", filter=filt)
        d.insert(blk, on="missile.delta_cmd", input="delta_nom", output="delta")
        d.connect("missile.alpha", "cbf.alpha")
        d.connect("missile.q", "cbf.q")
        if fin_lift == "measured":
            d.connect("missile.delta", "cbf.delta_m")
        rec += ["cbf.delta", "cbf.status", "cbf.alpha_max.h", "cbf.alpha_max.psi1"]
    else:
        lim = delta_max_deg * _DEG
        d.insert(Saturation("sat", lower=-lim, upper=lim, unit="rad"), on="missile.delta_cmd", input="u", output="y")
        rec += ["sat.y"]
    res = Simulator(d, dt, record=rec).run(t_end)
    a = res["missile.alpha"]
    out = {"t": res.time, "alpha": a, "q": res["missile.q"], "delta": res["missile.delta"], "nz": res["missile.nz"],
           "delta_nom": res["controller.delta_cmd"]}
    if filtered:
        out.update(delta_cmd=res["cbf.delta"], status=res["cbf.status"], h=res["cbf.alpha_max.h"],
                   psi1=res["cbf.alpha_max.psi1"], counts=blk.counts, engine=filt.engine)
    else:
        out.update(delta_cmd=res["sat.y"], status=np.zeros_like(a), h=alpha_max_deg * _DEG - a,
                   psi1=np.full_like(a, np.nan), counts={}, engine="none")
    return out
