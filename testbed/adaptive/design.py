"""Design of a direct model-reference adaptive controller (MRAC) and of its uncertainty description.

Source: Autenrieb, Fisher and Annaswamy, seed
``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``, part 2
("Problem: Safe Direct Adaptive Control", "Design of MRAC", Theorem 1) and
the plant class of the EBSB example.

Plant class (deviation coordinates ``z = x - x_trim``, ``v = u - u_trim``)::

    z' = A0 z + B (lam v - W(x) theta)                                  (1)

``A0`` (n x n) and ``B`` (n x m) are known; the control effectiveness
``lam`` (a scalar shared by all inputs, the diagonal ``Lambda = lam I``) and
the parameter vector ``theta`` (q,) are unknown with known bounds
``lam in [lam_lo, lam_hi]`` (``lam_lo > 0``) and ``theta in [theta_lo,
theta_hi]``.  Each uncertain term is matched (enters through ``B``) and is
either linear in the state, ``W_i(x) = M_i z`` (``M_i``: m x n), or built
from a known nonlinear regressor ``Phi(x)`` (k,), ``W_i(x) = N_i Phi(x)``
(``N_i``: m x k).  This is the seed's academic point mass
(``x' = A x + B(lam u - F(x) theta)``) and, with ``q = 0``, the seed's
``x_p' = A_p x_p + B_p Lambda u`` with unknown ``Lambda``.

Reference model and ideal gains.  ``A_m = A0 - B K``, ``B_m = B K_r`` with
``K`` from LQR or pole placement on the *nominal* plant (python-control) and
``K_r`` such that the tracked outputs ``y = C z`` have unit DC gain
(``C (-A_m)^-1 B_m = I``).  The controller
``v = theta_x' z + theta_r' (r - r_trim) + theta_f' Phi(x)`` matches (1)
exactly with (Theorem 1's matching conditions ``A_m = A_p + B Lambda
theta_x*'``, ``B_m = B Lambda theta_r*'``)::

    lam theta_x*' = -K + sum_i theta_i M_i,   lam theta_r*' = K_r,   lam theta_f*' = sum_i theta_i N_i .

``P`` solves ``A_m' P + P A_m = -Q`` (python-control ``lyap``).  The
projection bounds of the estimates are the element-wise hull of the ideal
gains over the corners of the uncertainty box (the ideal gains are monotone
in each of ``lam``, ``theta_i``, so the corners give the exact hull), widened
by a relative margin.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from testbed.core.errors import ConfigurationError

__all__ = [
    "MRACDesign", "PlantClass", "design_mrac", "ideal_gains", "jsbsim_pitch_plant_class", "lyapunov_P",
    "missile_plant_class",
    "point_mass_plant_class", "linear_plant_class", "plant_class", "reference_model", "REGRESSORS",
    "PLANT_CLASSES", "build_design",
]


# ---------------------------------------------------------------------------
# regressors Phi(x) (functions of the *absolute* state x)
# ---------------------------------------------------------------------------
def _radial_damping(x) -> tuple[float, float]:
    """``Phi = p (p . v) / max(|p|^2, eps^2)`` for ``x = [px, py, vx, vy]`` (the point mass damping, seed).

    ``eps = 1e-9 m`` as in :class:`testbed.models.PointMassModel`.
    """
    px, py, vx, vy = float(x[0]), float(x[1]), float(x[2]), float(x[3])
    r2 = px * px + py * py
    if r2 < 1e-18:
        r2 = 1e-18
    s = (px * vx + py * vy) / r2
    return (px * s, py * s)


#: known nonlinear regressors, by name: (function of x -> tuple of k floats, k, minimum state dimension)
REGRESSORS: dict[str, tuple[Callable[..., tuple[float, ...]], int, int]] = {
    "radial_damping": (_radial_damping, 2, 4),
}


def _mat(name: str, value, shape: tuple[int, int] | None = None) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a numeric matrix, got {value!r}") from None
    if a.ndim == 1 and shape is not None and shape[1] == 1:
        a = a.reshape(-1, 1)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if shape is not None and a.shape != shape:
        raise ConfigurationError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigurationError(f"{name} has non-finite entries")
    return a


# ---------------------------------------------------------------------------
# plant class
# ---------------------------------------------------------------------------
@dataclass
class PlantClass:
    """The uncertain plant class (1) of the module docstring.

    Parameters
    ----------
    A0 : ndarray, shape (n, n)
        Known part of the state matrix (deviation coordinates), 1/s.
    B : ndarray, shape (n, m)
        Known input matrix (effectiveness 1).
    state_names, input_names : sequence of str
        Names of the states and inputs (port names of the blocks).
    lam_nominal : float
        Control effectiveness the reference model is designed for.
    lam_range : (float, float)
        Known bounds ``0 < lam_lo <= lam <= lam_hi``.
    theta_nominal, theta_lo, theta_hi : ndarray, shape (q,)
        Nominal value and bounds of the uncertain parameters.
    M : ndarray, shape (q, m, n)
        ``W_i(x) = M_i z`` (linear uncertain terms; zero where the term is a regressor term).
    N : ndarray, shape (q, m, k)
        ``W_i(x) = N_i Phi(x)`` (regressor terms; ``k = 0`` without regressor).
    regressor : str or None
        Name of ``Phi`` in :data:`REGRESSORS`.
    x_trim, u_trim : ndarray
        Operating point in absolute units (``z = x - x_trim``, ``v = u - u_trim``).
    state_units, input_units : sequence of str
        Units (port units); empty strings when not checked.
    parameter_names : sequence of str
        Names of ``theta_i`` (documentation, error messages).
    """

    A0: np.ndarray
    B: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    lam_nominal: float = 1.0
    lam_range: tuple[float, float] = (1.0, 1.0)
    theta_nominal: np.ndarray = field(default_factory=lambda: np.zeros(0))
    theta_lo: np.ndarray = field(default_factory=lambda: np.zeros(0))
    theta_hi: np.ndarray = field(default_factory=lambda: np.zeros(0))
    M: np.ndarray | None = None
    N: np.ndarray | None = None
    regressor: str | None = None
    x_trim: np.ndarray | None = None
    u_trim: np.ndarray | None = None
    state_units: tuple[str, ...] | None = None
    input_units: tuple[str, ...] | None = None
    parameter_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self.A0 = _mat("A0", self.A0)
        n = self.A0.shape[0]
        if self.A0.shape != (n, n):
            raise ConfigurationError(f"A0 must be square, got shape {self.A0.shape}")
        self.B = _mat("B", self.B, None)
        if self.B.ndim == 1:
            self.B = self.B.reshape(-1, 1)
        if self.B.shape[0] != n:
            raise ConfigurationError(f"B must have {n} rows (one per state), got shape {self.B.shape}")
        m = self.B.shape[1]
        if np.linalg.matrix_rank(self.B) < m:
            raise ConfigurationError("B must have full column rank (independent inputs)")
        self.state_names, self.input_names = tuple(self.state_names), tuple(self.input_names)
        if len(self.state_names) != n or len(self.input_names) != m:
            raise ConfigurationError(f"need {n} state names and {m} input names, got {self.state_names} "
                                     f"and {self.input_names}")
        lo, hi = (float(v) for v in self.lam_range)
        if not (0.0 < lo <= hi) or not math.isfinite(hi):
            raise ConfigurationError(f"lam_range must satisfy 0 < lo <= hi, got {self.lam_range}")
        self.lam_range = (lo, hi)
        self.lam_nominal = float(self.lam_nominal)
        if self.lam_nominal <= 0.0:
            raise ConfigurationError(f"lam_nominal must be positive, got {self.lam_nominal}")
        self.theta_nominal = np.asarray(self.theta_nominal, float).reshape(-1)
        q = self.theta_nominal.size
        self.theta_lo = np.asarray(self.theta_lo, float).reshape(-1)
        self.theta_hi = np.asarray(self.theta_hi, float).reshape(-1)
        if self.theta_lo.size != q or self.theta_hi.size != q or np.any(self.theta_lo > self.theta_hi):
            raise ConfigurationError("theta_lo, theta_nominal, theta_hi must have equal sizes and lo <= hi")
        k = REGRESSORS[self.regressor][1] if self.regressor else 0
        if self.regressor is not None:
            if self.regressor not in REGRESSORS:
                raise ConfigurationError(f"unknown regressor {self.regressor!r}; known: {sorted(REGRESSORS)}")
            if n < REGRESSORS[self.regressor][2]:
                raise ConfigurationError(f"regressor {self.regressor!r} needs at least "
                                         f"{REGRESSORS[self.regressor][2]} states")
        self.M = np.zeros((q, m, n)) if self.M is None else np.asarray(self.M, float).reshape(q, m, n)
        self.N = np.zeros((q, m, k)) if self.N is None else np.asarray(self.N, float).reshape(q, m, k)
        self.x_trim = np.zeros(n) if self.x_trim is None else np.asarray(self.x_trim, float).reshape(n)
        self.u_trim = np.zeros(m) if self.u_trim is None else np.asarray(self.u_trim, float).reshape(m)
        self.state_units = tuple(self.state_units) if self.state_units else ("",) * n
        self.input_units = tuple(self.input_units) if self.input_units else ("",) * m
        if not self.parameter_names:
            self.parameter_names = tuple(f"theta{i}" for i in range(q))

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A0.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def q(self) -> int:
        """Number of uncertain parameters."""
        return self.theta_nominal.size

    @property
    def k(self) -> int:
        """Size of the regressor ``Phi(x)`` (0 without one)."""
        return self.N.shape[2]

    def phi(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """The regressor function ``Phi(x) -> ndarray (k,)``, None without one."""
        return REGRESSORS[self.regressor][0] if self.regressor else None

    def W(self, x: np.ndarray) -> np.ndarray:
        """The regressor matrix ``W(x)`` (m, q) at the absolute state ``x``.

        Parameters
        ----------
        x : ndarray, shape (n,)
            Absolute state.
        """
        z = np.asarray(x, float) - self.x_trim
        phi = np.asarray(self.phi()(x), float) if self.regressor else np.zeros(0)
        cols = [self.M[i] @ z + self.N[i] @ phi for i in range(self.q)]
        return np.column_stack(cols) if cols else np.zeros((self.m, 0))

    def A_true(self, theta: Sequence[float]) -> np.ndarray:
        """State matrix of the linear part at ``theta``: ``A0 - B sum_i theta_i M_i``.

        Parameters
        ----------
        theta : sequence of float
            Uncertain parameters, shape (q,).
        """
        th = np.asarray(theta, float).reshape(-1)
        return self.A0 - self.B @ np.einsum("i,imn->mn", th, self.M) if self.q else self.A0.copy()

    def corners(self) -> list[tuple[float, np.ndarray]]:
        """Corners ``(lam, theta)`` of the uncertainty box (2 ** (1 + q) of them, duplicates removed)."""
        lams = sorted({self.lam_range[0], self.lam_range[1]})
        axes = [sorted({lo, hi}) for lo, hi in zip(self.theta_lo, self.theta_hi)]
        return [(lam, np.array(th, float)) for lam in lams for th in itertools.product(*axes)]

    def xdot(self, x: np.ndarray, u: np.ndarray, lam: float, theta: Sequence[float]) -> np.ndarray:
        """``x'`` of (1) at absolute state ``x`` and absolute input ``u`` (for tests and reference runs).

        Parameters
        ----------
        x : ndarray, shape (n,)
            Absolute state.
        u : ndarray, shape (m,)
            Absolute input.
        lam : float
            Control effectiveness.
        theta : sequence of float
            Uncertain parameters, shape (q,).
        """
        z = np.asarray(x, float) - self.x_trim
        v = np.asarray(u, float) - self.u_trim
        return self.A0 @ z + self.B @ (lam * v - self.W(x) @ np.asarray(theta, float).reshape(-1))


def _matched(A, B, state_names, matched_ranges: dict | None):
    """``M`` (q, m, n) and bounds for matched state-feedback perturbations ``A_p = A0 - B theta'`` (one input).

    ``matched_ranges = {state: [lo, hi]}``: ``theta_i`` multiplies ``z_state``
    (units of the input per unit of that state); ``lo <= 0 <= hi``.
    """
    if not matched_ranges:
        return {}
    n, m = B.shape
    if m != 1:
        raise ConfigurationError("matched_ranges needs a single input")
    names = list(state_names)
    M, lo, hi, labels = [], [], [], []
    for s, rng in matched_ranges.items():
        if s not in names:
            raise ConfigurationError(f"matched_ranges: {s!r} is not a state of {names}")
        a, b = (float(v) for v in rng)
        if not a <= 0.0 <= b:
            raise ConfigurationError(f"matched_ranges[{s!r}] must contain 0 (the nominal), got {rng}")
        Mi = np.zeros((1, n))
        Mi[0, names.index(s)] = 1.0
        M.append(Mi)
        lo.append(a)
        hi.append(b)
        labels.append(f"d{s}")
    q = len(M)
    return {"M": np.stack(M), "theta_nominal": np.zeros(q), "theta_lo": np.array(lo), "theta_hi": np.array(hi),
            "parameter_names": tuple(labels)}


def linear_plant_class(A, B, *, state_names, input_names, lam_nominal: float = 1.0,
                       lam_range: Sequence[float] = (1.0, 1.0), x_trim=None, u_trim=None,
                       state_units=None, input_units=None, matched_ranges: dict | None = None) -> PlantClass:
    """A linear plant ``z' = A z + B (lam v - theta' z)``: uncertain effectiveness and, with
    ``matched_ranges = {state: [lo, hi]}``, matched state-feedback perturbations (changed stiffness or damping).

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix in deviation coordinates [1/s].
    B : array_like, shape (n, m)
        Input matrix.
    state_names, input_names : sequence of str
        Port names.
    lam_nominal : float
        Nominal effectiveness.
    lam_range : sequence of float
        Bounds ``(lo, hi)`` of the control effectiveness.
    x_trim, u_trim : array_like, optional
        Operating point (absolute units).
    state_units, input_units : sequence of str, optional
        Units.
    matched_ranges : dict, optional
        ``{state: [lo, hi]}``: matched state-feedback perturbations and their ranges.
    """
    A = _mat("A", A)
    B = np.asarray(B, float)
    B = B.reshape(A.shape[0], -1)
    return PlantClass(A, B, tuple(state_names), tuple(input_names), lam_nominal=lam_nominal,
                      lam_range=tuple(lam_range), x_trim=x_trim, u_trim=u_trim,
                      state_units=state_units, input_units=input_units,
                      **_matched(A, B, state_names, matched_ranges))


def point_mass_plant_class(*, m_nominal: float = 1.0, k_nominal: float = 0.0, b_nominal: float = 0.0,
                           m_range: Sequence[float] = (0.5, 4.0), k_range: Sequence[float] = (0.0, 2.0),
                           b_range: Sequence[float] = (0.0, 2.0)) -> PlantClass:
    """The seed's planar point mass on a radial spring/damper (:class:`testbed.models.PointMassModel`).

    ``x' = A x + B(lam u - F(x) theta)`` with ``lam = 1/m``, ``theta = (k/m, b/m)``,
    ``F(x) = [p, Phi(x)]`` and ``Phi = p (p . v)/|p|^2`` (regressor ``"radial_damping"``).
    The ranges of ``m`` (kg), ``k`` (N/m), ``b`` (N s/m) give the bounds of
    ``lam`` and ``theta`` (their products and quotients are monotone).

    Parameters
    ----------
    m_nominal, k_nominal, b_nominal : float
        Nominal mass [kg], stiffness [N/m] and damping [N s/m].
    m_range, k_range, b_range : sequence of float
        Their ranges ``(lo, hi)``.
    """
    A0 = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    m_lo, m_hi = (float(v) for v in m_range)
    if not 0.0 < m_lo <= m_nominal <= m_hi:
        raise ConfigurationError(f"point mass: need 0 < m_lo <= m_nominal <= m_hi, got {m_range}, {m_nominal}")
    k_lo, k_hi = (float(v) for v in k_range)
    b_lo, b_hi = (float(v) for v in b_range)
    M = np.zeros((2, 2, 4))
    M[0] = np.hstack([np.eye(2), np.zeros((2, 2))])  # spring: k/m * p
    N = np.zeros((2, 2, 2))
    N[1] = np.eye(2)  # damping: b/m * Phi
    return PlantClass(
        A0, B, ("x", "y", "vx", "vy"), ("ux", "uy"), lam_nominal=1.0 / m_nominal,
        lam_range=(1.0 / m_hi, 1.0 / m_lo),
        theta_nominal=np.array([k_nominal / m_nominal, b_nominal / m_nominal]),
        theta_lo=np.array([k_lo / m_hi, b_lo / m_hi]), theta_hi=np.array([k_hi / m_lo, b_hi / m_lo]),
        M=M, N=N, regressor="radial_damping", state_units=("m", "m", "m/s", "m/s"), input_units=("N", "N"),
        parameter_names=("k/m", "b/m"))


def missile_plant_class(*, V: float | None = None, altitude: float = 0.0, actuator: bool = False,
                        lam_range: Sequence[float] = (0.3, 1.2), matched_ranges: dict | None = None) -> PlantClass:
    """Pitch model of the missile (:class:`testbed.models.MissileModel`), linearized at zero.

    ``actuator = False``: the short-period model (``alpha, q``; input the fin
    deflection ``delta``, model ``"missile_sp"``); the FMU's fin actuator is then
    unmodelled dynamics for the controller.  ``actuator = True``: the FMU's
    model itself (``alpha, q, delta, delta_dot``; input ``delta_cmd``), exactly
    linear at constant speed, so that the FMU is in the plant class; the fin
    effectiveness ``Lambda`` acts on the commanded deflection, i.e. on ``B``.
    Speed ``V`` (m/s, default the data file's) and ``altitude`` (m) set the
    flight condition; ``lam`` is the uncertain effectiveness.

    Parameters
    ----------
    V : float, optional
        Speed [m/s].
    altitude : float
        Altitude [m].
    actuator : bool
        Include the fin actuator (see above).
    lam_range : sequence of float
        Bounds ``(lo, hi)`` of the control effectiveness.
    matched_ranges : dict, optional
        ``{state: [lo, hi]}``: matched state-feedback perturbations and their ranges.
    """
    from testbed.models import get_model

    model = get_model("missile" if actuator else "missile_sp")
    over = {"altitude": altitude, "Lambda": 1.0}
    if V is not None:
        over["V"] = V
    p = model.parameter_vector(over)
    n = 4 if actuator else 2
    A, B, _, _ = model.linearize(np.zeros(n), np.zeros(1), p)
    A, B = np.asarray(A, float), np.asarray(B, float).reshape(n, 1)
    if actuator:
        names, units, inp = ("alpha", "q", "delta", "delta_dot"), ("rad", "rad/s", "rad", "rad/s"), "delta_cmd"
    else:
        names, units, inp = ("alpha", "q"), ("rad", "rad/s"), "delta"
    return PlantClass(A, B, names, (inp,), lam_nominal=1.0, lam_range=tuple(lam_range), state_units=units,
                      input_units=("rad",), **_matched(A, B, names, matched_ranges))


def jsbsim_pitch_plant_class(*, aircraft: str, design: str, lam_range: Sequence[float] = (0.3, 1.2),
                             aircraft_path: str | None = None, matched_ranges: dict | None = None) -> PlantClass:
    """Short-period design model of a JSBSim aircraft (``aircraft/<name>/design_models.toml``).

    States ``alpha`` (rad) and ``q`` (rad/s), input the normalized pitch
    command (``elevator``), trimmed at the stored operating point
    (:func:`testbed.envelope.design.load_design`: JSBSim trim and
    ``FGLinearization``).  The phugoid, the actuator and the FCS are
    unmodelled dynamics for the adaptive controller.

    Parameters
    ----------
    aircraft : str
        The aircraft.
    design : str
        The design of ``design_models.toml`` (``pitch.<name>``).
    lam_range : sequence of float
        Bounds ``(lo, hi)`` of the control effectiveness.
    aircraft_path : str, optional
        A folder holding ``aircraft/``.
    matched_ranges : dict, optional
        ``{state: [lo, hi]}``: matched state-feedback perturbations and their ranges.
    """
    from testbed.envelope.design import load_design

    d = load_design(aircraft, design, aircraft_path)
    A, B = np.asarray(d.A, float), np.asarray(d.B, float).reshape(2, 1)
    return PlantClass(A, B, ("alpha", "q"), ("elevator",), lam_nominal=1.0, lam_range=tuple(lam_range),
                      x_trim=np.array([d.alpha0, d.q0]), u_trim=np.array([d.u0]), state_units=("rad", "rad/s"),
                      input_units=("",), **_matched(A, B, ("alpha", "q"), matched_ranges))


#: plant-class builders by name (the campaign's ``plant = {class = NAME, ...}``)
PLANT_CLASSES: dict[str, Callable[..., PlantClass]] = {
    "linear": linear_plant_class,
    "point_mass": point_mass_plant_class,
    "missile": missile_plant_class,
    "jsbsim_pitch": jsbsim_pitch_plant_class,
}


def plant_class(spec: dict) -> PlantClass:
    """Build a :class:`PlantClass` from ``{"class": NAME, **keyword arguments}``.

    Parameters
    ----------
    spec : dict
        ``class`` (a key of :data:`PLANT_CLASSES`: ``linear``, ``point_mass``, ``missile``, ``jsbsim_pitch``) and
        the keyword arguments of that builder.
    """
    spec = dict(spec)
    name = spec.pop("class", None)
    if name not in PLANT_CLASSES:
        raise ConfigurationError(f"plant class must be one of {sorted(PLANT_CLASSES)}, got {name!r}")
    try:
        return PLANT_CLASSES[name](**spec)
    except TypeError as exc:
        raise ConfigurationError(f"plant class {name!r}: {exc}") from None


# ---------------------------------------------------------------------------
# reference model, Lyapunov equation, ideal gains
# ---------------------------------------------------------------------------
def reference_model(A: np.ndarray, B: np.ndarray, C: np.ndarray, *, method: str = "lqr",
                    Q=None, R=None, poles: Sequence[complex] | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reference model ``(A_m, B_m, K, K_r)`` of the nominal plant ``(A, B)`` (python-control).

    Parameters
    ----------
    A, B : ndarray, shapes (n, n), (n, m)
        Nominal plant (effectiveness included).
    C : ndarray, shape (p, n)
        Tracked outputs ``y = C z``; ``p == m`` (one reference per input).
    method : {"lqr", "poles"}
        ``K`` from ``control.lqr(A, B, Q, R)`` or ``control.place(A, B, poles)``.
    Q, R : array-like, optional
        LQR weights (default identities).
    poles : sequence of complex, optional
        Closed-loop poles for ``method = "poles"``, 1/s.

    Returns
    -------
    A_m : ndarray (n, n)
        ``A - B K``.
    B_m : ndarray (n, p)
        ``B K_r`` with ``K_r = (C (-A_m)^-1 B)^-1`` (unit DC gain from ``r`` to ``y``).
    K : ndarray (m, n)
    K_r : ndarray (m, p)
    """
    import control

    n, m = B.shape
    if C.shape[0] != m:
        raise ConfigurationError(f"reference model: {C.shape[0]} tracked outputs for {m} inputs; they must be equal")
    if method == "lqr":
        Qm = np.eye(n) if Q is None else _mat("lqr Q", Q, (n, n))
        Rm = np.eye(m) if R is None else _mat("lqr R", R, (m, m))
        K, _, _ = control.lqr(A, B, Qm, Rm)
    elif method == "poles":
        if poles is None or len(poles) != n:
            raise ConfigurationError(f"reference model: method 'poles' needs {n} poles, got {poles!r}")
        K = control.place(A, B, list(poles))
    else:
        raise ConfigurationError(f"reference model: method must be 'lqr' or 'poles', got {method!r}")
    K = np.asarray(K, float).reshape(m, n)
    A_m = A - B @ K
    if np.max(np.linalg.eigvals(A_m).real) >= 0.0:
        raise ConfigurationError(f"reference model is not Hurwitz: eigenvalues {np.linalg.eigvals(A_m)}")
    dc = C @ np.linalg.solve(-A_m, B)
    if abs(np.linalg.det(dc)) < 1e-12:
        raise ConfigurationError("reference model: the tracked outputs have a zero DC gain (cannot track r)")
    K_r = np.linalg.inv(dc)
    return A_m, B @ K_r, K, K_r


def lyapunov_P(A_m: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``P = P' > 0`` solving ``A_m' P + P A_m = -Q`` (python-control ``lyap``).

    Parameters
    ----------
    A_m : ndarray, shape (n, n)
        The reference model (Hurwitz).
    Q : ndarray, shape (n, n)
        Symmetric positive definite.
    """
    import control

    P = np.asarray(control.lyap(A_m.T, Q), float)
    P = 0.5 * (P + P.T)
    if np.min(np.linalg.eigvalsh(P)) <= 0.0:
        raise ConfigurationError("Lyapunov solution P is not positive definite (is A_m Hurwitz, Q > 0?)")
    return P


def ideal_gains(pc: PlantClass, K: np.ndarray, K_r: np.ndarray, lam: float, theta: Sequence[float]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ideal gains ``(theta_x* (n, m), theta_r* (p, m), theta_f* (k, m))`` at ``(lam, theta)``.

    ``K`` is relative to ``A0`` (``A_m = A0 - B K``).

    Parameters
    ----------
    pc : PlantClass
        The plant class.
    K : ndarray, shape (m, n)
        State-feedback gain of the reference model.
    K_r : ndarray, shape (m, p)
        Reference gain.
    lam : float
        Control effectiveness.
    theta : sequence of float
        Uncertain parameters, shape (q,).
    """
    th = np.asarray(theta, float).reshape(-1)
    Mx = np.einsum("i,imn->mn", th, pc.M) if pc.q else np.zeros((pc.m, pc.n))
    Nf = np.einsum("i,imk->mk", th, pc.N) if pc.q else np.zeros((pc.m, pc.k))
    return ((-K + Mx) / lam).T, (K_r / lam).T, (Nf / lam).T


@dataclass
class MRACDesign:
    """Everything the MRAC block and the reference-level filters share.

    Attributes
    ----------
    plant : PlantClass
        Uncertainty description (also used by the EBSF and robust filters).
    A_m, B_m : ndarray (n, n), (n, p)
        Reference model ``z_m' = A_m z_m + B_m (r - r_trim)``.
    K, K_r : ndarray (m, n), (m, p)
        ``A_m = A0 - B K``, ``B_m = B K_r``.
    C : ndarray (p, n)
        Tracked outputs (``y = C z``; ``r`` commands ``y``).
    P, Q : ndarray (n, n)
        ``A_m' P + P A_m = -Q``.
    gamma_x, gamma_r, gamma_f : ndarray, diagonal adaptation gains
        (n,), (p,), (k,): ``Gamma = diag(gamma)``.
    theta_x0, theta_r0, theta_f0 : ndarray
        Initial estimates (ideal gains of the nominal plant).
    bounds : dict
        ``{"x": (lo, hi), "r": (lo, hi), "f": (lo, hi)}`` element-wise projection bounds.
    projection : {"box", "none"}
        The projection operator of the adaptive laws (:mod:`testbed.adaptive.projection`).
    reference_names : tuple of str
        Names of the references (the tracked states).
    r_trim : ndarray (p,)
        ``C x_trim`` (absolute reference at trim).
    """

    plant: PlantClass
    A_m: np.ndarray
    B_m: np.ndarray
    K: np.ndarray
    K_r: np.ndarray
    C: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    gamma_x: np.ndarray
    gamma_r: np.ndarray
    gamma_f: np.ndarray
    theta_x0: np.ndarray
    theta_r0: np.ndarray
    theta_f0: np.ndarray
    bounds: dict
    reference_names: tuple[str, ...]
    r_trim: np.ndarray
    projection: str = "box"

    @property
    def n(self) -> int:
        """Number of plant states."""
        return self.plant.n

    @property
    def m(self) -> int:
        """Number of plant inputs."""
        return self.plant.m

    @property
    def p(self) -> int:
        """Number of references (tracked outputs)."""
        return self.C.shape[0]

    def ideal(self, lam: float, theta: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ideal gains at ``(lam, theta)`` (see :func:`ideal_gains`).

        Parameters
        ----------
        lam : float
            Control effectiveness.
        theta : sequence of float
            Uncertain parameters, shape (q,).
        """
        return ideal_gains(self.plant, self.K, self.K_r, lam, theta)

    def error_norm_bounds(self) -> dict[str, float]:
        """2-norm bounds of the estimation errors ``|theta_hat - theta*|`` (Frobenius of the box widths)."""
        out = {}
        for key in ("x", "r", "f"):
            lo, hi = self.bounds[key]
            out[key] = float(np.linalg.norm(hi - lo)) if lo.size else 0.0
        return out


def _gains(name: str, value, size: int) -> np.ndarray:
    g = np.atleast_1d(np.asarray(value, float)).reshape(-1)
    if g.size == 1:
        g = np.full(size, float(g[0]))
    if g.size != size or np.any(g <= 0.0) or not np.all(np.isfinite(g)):
        raise ConfigurationError(f"{name} must be a positive scalar or {size} positive values, got {value!r}")
    return g


def design_mrac(pc: PlantClass, *, tracked: Sequence[str], method: str = "lqr", lqr_Q=None, lqr_R=None,
                poles: Sequence[complex] | None = None, lyap_Q=None, gamma_x=1.0, gamma_r=1.0, gamma_f=1.0,
                bound_margin: float = 0.2, projection: str = "box") -> MRACDesign:
    """Design the reference model, ``P``, initial gains and projection bounds for a plant class.

    Parameters
    ----------
    pc : PlantClass
        The uncertain plant.
    tracked : sequence of str
        State names the references command (one per input).
    method, lqr_Q, lqr_R, poles
        Reference-model design (:func:`reference_model`) on the nominal plant
        ``(A_true(theta_nominal), lam_nominal B)``.
    lyap_Q : array-like, optional
        ``Q`` of the Lyapunov equation (default identity).
    gamma_x, gamma_r, gamma_f : float or sequence
        Diagonal adaptation gains (scalar: the same for every row).
    bound_margin : float
        Relative widening of the projection box beyond the hull of the ideal gains
        (``margin * max(width, |centre|, 1e-3)`` on each side).
    projection : {"box", "none"}
        Projection of the estimates (``"none"``: bounds only reported, not enforced).
    """
    n, m = pc.n, pc.m
    missing = [s for s in tracked if s not in pc.state_names]
    if missing:
        raise ConfigurationError(f"tracked states {missing} are not states of the plant {list(pc.state_names)}")
    if len(tracked) != m:
        raise ConfigurationError(f"give {m} tracked state(s) (one per input), got {list(tracked)}")
    C = np.zeros((m, n))
    for i, s in enumerate(tracked):
        C[i, pc.state_names.index(s)] = 1.0
    A_nom = pc.A_true(pc.theta_nominal)
    A_m, B_m, K_nom, K_r_nom = reference_model(A_nom, pc.lam_nominal * pc.B, C, method=method, Q=lqr_Q,
                                               R=lqr_R, poles=poles)
    # express K relative to A0:  A_m = A_nom - lam0 B K_nom = A0 - B (sum theta_i M_i + lam0 K_nom)
    Mx = np.einsum("i,imn->mn", pc.theta_nominal, pc.M) if pc.q else np.zeros((m, n))
    K = Mx + pc.lam_nominal * K_nom
    K_r = pc.lam_nominal * K_r_nom
    Q = np.eye(n) if lyap_Q is None else _mat("lyap_Q", lyap_Q, (n, n))
    if np.min(np.linalg.eigvalsh(0.5 * (Q + Q.T))) <= 0.0:
        raise ConfigurationError("lyap_Q must be positive definite")
    P = lyapunov_P(A_m, Q)
    th_x0, th_r0, th_f0 = ideal_gains(pc, K, K_r, pc.lam_nominal, pc.theta_nominal)
    corners = [ideal_gains(pc, K, K_r, lam, th) for lam, th in pc.corners()]
    bounds = {}
    for i, key in enumerate(("x", "r", "f")):
        stack = np.stack([c[i] for c in corners] + [(th_x0, th_r0, th_f0)[i]])
        lo, hi = stack.min(axis=0), stack.max(axis=0)
        pad = bound_margin * np.maximum(np.maximum(hi - lo, np.abs(0.5 * (hi + lo))), 1e-3)
        bounds[key] = (lo - pad, hi + pad)
    if projection not in ("box", "none"):
        raise ConfigurationError(f"projection must be 'box' or 'none', got {projection!r}")
    return MRACDesign(
        plant=pc, A_m=A_m, B_m=B_m, K=K, K_r=K_r, C=C, P=P, Q=Q,
        gamma_x=_gains("gamma_x", gamma_x, n), gamma_r=_gains("gamma_r", gamma_r, m),
        gamma_f=_gains("gamma_f", gamma_f, pc.k) if pc.k else np.zeros(0),
        theta_x0=th_x0, theta_r0=th_r0, theta_f0=th_f0, bounds=bounds, reference_names=tuple(tracked),
        r_trim=C @ pc.x_trim, projection=projection)


def build_design(spec: dict) -> MRACDesign:
    """:func:`design_mrac` from a plain dict (the campaign's ``design`` table).

    Keys: ``plant`` (table for :func:`plant_class`), ``tracked``, and the
    keyword arguments of :func:`design_mrac`.

    Parameters
    ----------
    spec : dict
        The design table.
    """
    spec = dict(spec)
    try:
        pc = plant_class(spec.pop("plant"))
    except KeyError:
        raise ConfigurationError("MRAC design: 'plant' (the plant class table) is required") from None
    try:
        tracked = spec.pop("tracked")
    except KeyError:
        raise ConfigurationError("MRAC design: 'tracked' (state names the references command) is required") \
            from None
    if "poles" in spec and spec["poles"] is not None:
        spec["poles"] = [complex(*p) if isinstance(p, (list, tuple)) else complex(p) for p in spec["poles"]]
    try:
        return design_mrac(pc, tracked=tracked, **spec)
    except TypeError as exc:
        raise ConfigurationError(f"MRAC design: {exc}") from None


def discretize(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization ``(e^{A h}, int_0^h e^{A s} ds B)`` (exact for piecewise-constant input).

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix [1/s].
    B : ndarray, shape (n, p)
        Input matrix.
    h : float
        Step [s].
    """
    n, p = B.shape
    M = np.zeros((n + p, n + p))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * h)
    return E[:n, :n], E[:n, n:]
