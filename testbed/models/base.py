"""Plant models defined once, symbolically, in casadi.

A :class:`PlantModel` holds the continuous-time dynamics

.. math::

    \\dot x = f(x, u, p), \\qquad y = h(x, u, p)

as casadi ``SX`` expressions together with the names, units and start
values of every state, input, parameter and output.  The same object serves

* the safety filters, as their design model (symbolic ``f``, the
  control-affine split ``f = f0 + g u`` and jacobians),
* the FMU generator (:mod:`testbed.fmubuild`), which turns ``f`` and ``h``
  into self-contained C with :meth:`casadi.Function.generate`, and
* reference checks from Python (:meth:`PlantModel.rk4_step`,
  :meth:`PlantModel.simulate`), which use the *same* fixed-step RK4 and the
  same sub-stepping rule as the FMUs (:func:`n_substeps`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["PlantModel", "SimulationTrace", "Variable", "n_substeps", "piecewise_linear"]


@dataclass(frozen=True)
class Variable:
    """Name and metadata of one scalar state, input, parameter or output.

    Parameters
    ----------
    name : str
        Identifier, unique within the model (states are exposed in FMUs as
        ``"state.<name>"``, so a state may share its name with an output).
    unit : str
        Unit string such as ``"rad"``, ``"m/s"``; empty when dimensionless.
    start : float
        Start value: initial state, default input, default parameter value.
        Unused for outputs.
    description : str
        Free text.
    lower, upper : float
        Bounds.  For inputs these are the actuator bounds of the source
        (metadata only: the model does not saturate), evaluated at the
        default parameters; for outputs the plausible range, beyond which
        the model is outside its domain of validity (written as the FMU
        variable's ``min``/``max``; the divergence health check of a
        campaign fails a run that leaves it); ``-inf``/``inf`` when unbounded.
    """

    name: str
    unit: str = ""
    start: float = 0.0
    description: str = ""
    lower: float = -math.inf
    upper: float = math.inf


def n_substeps(h: float, max_step: float) -> int:
    """Number of equal RK4 sub-steps used over a communication step.

    ``n = max(1, ceil(h / max_step * (1 - 1e-12)))``; the C code of the
    FMUs (``fmus/common/plant_model.c``) evaluates the identical expression,
    so Python reference runs take exactly the same sub-steps.

    Parameters
    ----------
    h : float
        Communication step in s (> 0).
    max_step : float
        Largest allowed internal step in s (> 0).
    """
    n = math.ceil(h / max_step * (1.0 - 1e-12))
    return n if n >= 1 else 1


def piecewise_linear(x: ca.SX, xs: Sequence[float], ys: Sequence[float]) -> ca.SX:
    """Linear interpolation of the table ``(xs, ys)`` at ``x``, held constant outside.

    Written as ``y0 + sum_i s_i * (clip(x, x_i, x_{i+1}) - x_i)`` with the
    segment slopes ``s_i``, i.e. only ``fmin``/``fmax`` and arithmetic, so
    the expression is differentiable almost everywhere, exact at the
    breakpoints and generates plain C (no interpolant object).

    Parameters
    ----------
    x : casadi.SX
        Scalar query expression.
    xs : sequence of float, shape (n,)
        Strictly increasing breakpoints, n >= 2.
    ys : sequence of float, shape (n,)
        Table values.
    """
    xs = [float(v) for v in xs]
    ys = [float(v) for v in ys]
    if len(xs) != len(ys) or len(xs) < 2:
        raise ConfigurationError(f"piecewise_linear needs >= 2 breakpoints and as many values, "
                                 f"got {len(xs)} breakpoints and {len(ys)} values")
    if any(b <= a for a, b in zip(xs, xs[1:])):
        raise ConfigurationError(f"piecewise_linear breakpoints must increase strictly, got {xs}")
    y = ca.SX(ys[0])
    for i in range(len(xs) - 1):
        slope = (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i])
        if slope != 0.0:
            y = y + slope * (ca.fmin(ca.fmax(x, xs[i]), xs[i + 1]) - xs[i])
    return y


@dataclass
class SimulationTrace:
    """Result of :meth:`PlantModel.simulate`.

    Attributes
    ----------
    t : ndarray, shape (n + 1,)
        Communication points in s.
    x : ndarray, shape (n + 1, nx)
        States at the communication points.
    u : ndarray, shape (n + 1, nu)
        Inputs applied from each point on (the last row repeats the last input).
    y : ndarray, shape (n + 1, ny)
        Outputs ``h(x_k, u_k, p)``.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    y: np.ndarray


def _check_names(kind: str, model: str, variables: Sequence[Variable]) -> None:
    names = [v.name for v in variables]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigurationError(f"model {model!r}: duplicate {kind} names {dup}")
    for n in names:
        if not n or not (n.replace("_", "a").isalnum() and not n[0].isdigit()):
            raise ConfigurationError(f"model {model!r}: {kind} name {n!r} must be an identifier")


def _column(expr, n: int, what: str, model: str) -> ca.SX:
    e = ca.SX(expr) if not isinstance(expr, ca.SX) else expr
    if e.shape != (n, 1):
        raise ConfigurationError(f"model {model!r}: {what} has shape {e.shape}, expected ({n}, 1)")
    return e


class PlantModel:
    """A continuous-time plant ``x' = f(x, u, p)``, ``y = h(x, u, p)`` in casadi.

    Subclasses (for example :class:`testbed.models.MissileModel`) build the
    expressions and call this constructor.

    Parameters
    ----------
    name : str
        Model identifier (a C identifier; also the FMU model identifier).
    states, inputs, parameters, outputs : sequence of Variable
        Metadata, in the order of the vectors ``x``, ``u``, ``p``, ``y``.
    x, u, p : casadi.SX
        Purely symbolic column vectors of sizes nx, nu, np.
    f : casadi.SX, shape (nx, 1)
        State derivative.
    h : casadi.SX, shape (ny, 1)
        Outputs.
    f0, g : casadi.SX, optional
        Control-affine split ``f = f0(x, p) + g(x, p) u`` (shapes (nx, 1) and
        (nx, nu)); checked against ``f`` at random points.
    input_lower, input_upper : sequence of (float or casadi.SX), optional
        Input bounds, possibly functions of ``p``; ``-inf``/``inf`` entries
        mean unbounded.  Evaluated at the default parameters into
        ``inputs[i].lower``/``upper``.
    description : str
        One line shown in FMUs and listings.
    source : str
        Where the equations come from (seed, section, equation numbers).
    default_max_step : float
        Default largest internal RK4 step in s used by the co-simulation
        FMU and by :meth:`rk4_step` when none is given.
    default_step : float
        Suggested communication step in s (FMU ``DefaultExperiment``).

    Attributes
    ----------
    f_fun, h_fun : casadi.Function
        ``(x, u, p) -> xdot`` and ``(x, u, p) -> y``, named ``<name>_f`` and
        ``<name>_h`` (the names of the generated C functions).
    f0_fun, g_fun : casadi.Function or None
        ``(x, p) -> f0`` and ``(x, p) -> g`` when control-affine.
    """

    def __init__(
        self,
        name: str,
        *,
        states: Sequence[Variable],
        inputs: Sequence[Variable],
        parameters: Sequence[Variable],
        outputs: Sequence[Variable],
        x: ca.SX,
        u: ca.SX,
        p: ca.SX,
        f: ca.SX,
        h: ca.SX,
        f0: ca.SX | None = None,
        g: ca.SX | None = None,
        input_lower: Sequence | None = None,
        input_upper: Sequence | None = None,
        description: str = "",
        source: str = "",
        default_max_step: float = 1e-2,
        default_step: float = 1e-2,
    ) -> None:
        if not name.isidentifier():
            raise ConfigurationError(f"model name {name!r} must be a C identifier")
        self.name = name
        self.description = description
        self.source = source
        self.states = tuple(states)
        self.parameters = tuple(parameters)
        self.outputs = tuple(outputs)
        inputs = tuple(inputs)
        for kind, vs in (("state", self.states), ("input", inputs), ("parameter", self.parameters),
                         ("output", self.outputs)):
            _check_names(kind, name, vs)
        flat = [v.name for v in inputs] + [v.name for v in self.parameters] + [v.name for v in self.outputs]
        clash = sorted({n for n in flat if flat.count(n) > 1})
        if clash:
            raise ConfigurationError(f"model {name!r}: names {clash} are used by more than one of "
                                     "inputs, parameters and outputs")
        nx, nu, npar, ny = len(self.states), len(inputs), len(self.parameters), len(self.outputs)
        for sym, n, what in ((x, nx, "x"), (u, nu, "u"), (p, npar, "p")):
            if not isinstance(sym, ca.SX) or sym.shape != (n, 1) or (n and not sym.is_valid_input()):
                raise ConfigurationError(f"model {name!r}: {what} must be a symbolic SX column of size {n}")
        self.x, self.u, self.p = x, u, p
        self.f = _column(f, nx, "f", name)
        self.h = _column(h, ny, "h", name)
        free = set(str(s) for s in ca.symvar(ca.vertcat(self.f, self.h)))
        known = set(str(s) for s in ca.symvar(ca.vertcat(x, u, p)))
        if not free <= known:
            raise ConfigurationError(f"model {name!r}: f or h use symbols {sorted(free - known)} "
                                     "that are not states, inputs or parameters")
        self.f_fun = ca.Function(f"{name}_f", [x, u, p], [self.f], ["x", "u", "p"], ["xdot"])
        self.h_fun = ca.Function(f"{name}_h", [x, u, p], [self.h], ["x", "u", "p"], ["y"])
        self.default_max_step = float(default_max_step)
        self.default_step = float(default_step)

        # bounds: numeric metadata at the default parameters
        self._p_default = np.array([v.start for v in self.parameters], dtype=float)
        lo = list(input_lower) if input_lower is not None else [-math.inf] * nu
        hi = list(input_upper) if input_upper is not None else [math.inf] * nu
        if len(lo) != nu or len(hi) != nu:
            raise ConfigurationError(f"model {name!r}: input bounds need {nu} entries each")
        self.input_lower_expr = ca.vertcat(*[ca.SX(v) for v in lo]) if nu else ca.SX(0, 1)
        self.input_upper_expr = ca.vertcat(*[ca.SX(v) for v in hi]) if nu else ca.SX(0, 1)
        self._bounds_fun = ca.Function(f"{name}_ubounds", [p], [self.input_lower_expr, self.input_upper_expr])
        lo_d, hi_d = self.input_bounds()
        self.inputs = tuple(replace(v, lower=float(a), upper=float(b)) for v, a, b in zip(inputs, lo_d, hi_d))
        for v in self.inputs:
            if not v.lower <= v.start <= v.upper:
                raise ConfigurationError(f"model {name!r}: start {v.start} of input {v.name!r} is outside "
                                         f"its bounds [{v.lower}, {v.upper}]")

        # control-affine split
        self.f0 = self.g = None
        self.f0_fun = self.g_fun = None
        if (f0 is None) != (g is None):
            raise ConfigurationError(f"model {name!r}: give both f0 and g, or neither")
        if f0 is not None:
            self.f0 = _column(f0, nx, "f0", name)
            g = ca.SX(g) if not isinstance(g, ca.SX) else g
            if g.shape != (nx, nu):
                raise ConfigurationError(f"model {name!r}: g has shape {g.shape}, expected ({nx}, {nu})")
            if ca.depends_on(self.f0, u) or ca.depends_on(g, u):
                raise ConfigurationError(f"model {name!r}: f0 and g must not depend on the inputs")
            self.g = g
            self.f0_fun = ca.Function(f"{name}_f0", [x, p], [self.f0], ["x", "p"], ["f0"])
            self.g_fun = ca.Function(f"{name}_g", [x, p], [self.g], ["x", "p"], ["g"])
            self._check_affine()

    # -- sizes and names --------------------------------------------------
    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def npar(self) -> int:
        return len(self.parameters)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    @property
    def control_affine(self) -> bool:
        return self.f0 is not None

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.parameters)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.outputs)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.name!r}: states {list(self.state_names)}, "
                f"inputs {list(self.input_names)}, outputs {list(self.output_names)})")

    # -- vectors ----------------------------------------------------------
    def _vector(self, kind: str, variables: Sequence[Variable], overrides: Mapping[str, float] | None,
                kw: Mapping[str, float]) -> np.ndarray:
        values = np.array([v.start for v in variables], dtype=float)
        index = {v.name: i for i, v in enumerate(variables)}
        for key, val in {**(overrides or {}), **kw}.items():
            if key not in index:
                raise ConfigurationError(f"model {self.name!r} has no {kind} {key!r}; "
                                         f"{kind}s are {list(index)}")
            values[index[key]] = float(val)
        return values

    def default_parameters(self) -> np.ndarray:
        """Default parameter vector, shape (np,)."""
        return self._p_default.copy()

    def parameter_vector(self, overrides: Mapping[str, float] | None = None, **kw: float) -> np.ndarray:
        """Parameter vector with the named entries replaced, shape (np,)."""
        return self._vector("parameter", self.parameters, overrides, kw)

    def initial_state(self, overrides: Mapping[str, float] | None = None, **kw: float) -> np.ndarray:
        """State start vector with the named entries replaced, shape (nx,)."""
        return self._vector("state", self.states, overrides, kw)

    def input_vector(self, overrides: Mapping[str, float] | None = None, **kw: float) -> np.ndarray:
        """Input start vector with the named entries replaced, shape (nu,)."""
        return self._vector("input", self.inputs, overrides, kw)

    def input_bounds(self, p: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper input bounds at parameters ``p`` (default parameters if None), shapes (nu,)."""
        pv = self._p_default if p is None else np.asarray(p, dtype=float)
        lo, hi = self._bounds_fun(pv)
        return np.asarray(lo, dtype=float).ravel(), np.asarray(hi, dtype=float).ravel()

    # -- structure ----------------------------------------------------------
    @staticmethod
    def _pattern(expr: ca.SX, wrt: ca.SX) -> dict[int, tuple[int, ...]]:
        rows: dict[int, list[int]] = {i: [] for i in range(expr.shape[0])}
        if wrt.shape[0] == 0:
            return {i: () for i in rows}
        sp = ca.jacobian(expr, wrt).sparsity()
        r, c = sp.get_triplet()
        for i, j in zip(r, c):
            rows[int(i)].append(int(j))
        return {i: tuple(sorted(v)) for i, v in rows.items()}

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        """Output index -> indices of the inputs it depends on directly (feedthrough).

        Computed from the structural sparsity of ``dh/du``; the format of
        :meth:`testbed.core.Block.output_dependencies`.
        """
        return self._pattern(self.h, self.u)

    def output_state_dependencies(self) -> dict[int, tuple[int, ...]]:
        """Output index -> indices of the states it depends on (sparsity of ``dh/dx``)."""
        return self._pattern(self.h, self.x)

    def output_parameter_dependencies(self) -> dict[int, tuple[int, ...]]:
        """Output index -> indices of the parameters it depends on (sparsity of ``dh/dp``)."""
        return self._pattern(self.h, self.p)

    def derivative_dependencies(self) -> dict[int, tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]]:
        """State index -> (state, input, parameter) indices its derivative depends on."""
        dx, du, dp = self._pattern(self.f, self.x), self._pattern(self.f, self.u), self._pattern(self.f, self.p)
        return {i: (dx[i], du[i], dp[i]) for i in range(self.nx)}

    def parametric_split(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        """Hoist the subexpressions of ``f`` and ``h`` that depend on the parameters only.

        With casadi's ``extract_parametric``, ``f(x, u, p) = fe(x, u, p, e)`` and
        ``h(x, u, p) = he(x, u, p, e)`` with ``e = pre(p)`` (for the missile:
        Mach, dynamic pressure, the interpolated coefficients, ...).  The FMUs
        evaluate ``pre`` once per parameter change and ``fe`` in every RK4
        stage, so table lookups and the atmosphere are not in the step loop.

        Returns
        -------
        pre : casadi.Function
            ``<name>_pre: p -> e``, shape (ne,).
        fe, he : casadi.Function
            ``<name>_fe: (x, u, p, e) -> xdot`` and ``<name>_he: (x, u, p, e) -> y``.
        """
        if getattr(self, "_split", None) is None:
            expr, syms, pars = ca.extract_parametric(ca.vertcat(self.f, self.h), self.p)
            e = ca.vertcat(*syms) if syms else ca.SX(0, 1)
            pe = ca.vertcat(*pars) if pars else ca.SX(0, 1)
            args, names = [self.x, self.u, self.p, e], ["x", "u", "p", "e"]
            # dense outputs: the FMU core reads every entry (an output that is structurally zero, such as the
            # gravity torque of a vertical joint axis, would otherwise be left out of the generated C)
            self._split = (
                ca.Function(f"{self.name}_pre", [self.p], [ca.densify(pe)], ["p"], ["e"]),
                ca.Function(f"{self.name}_fe", args, [ca.densify(expr[: self.nx])], names, ["xdot"]),
                ca.Function(f"{self.name}_he", args, [ca.densify(expr[self.nx:])], names, ["y"]),
            )
        return self._split

    # -- numerics -----------------------------------------------------------
    def _check_affine(self) -> None:
        rng = np.random.default_rng(0)
        diff = ca.Function("d", [self.x, self.u, self.p], [self.f - (self.f0 + ca.mtimes(self.g, self.u))])
        scale = np.maximum(np.abs(self._p_default), 1.0)
        for _ in range(5):
            xv = rng.uniform(-0.5, 0.5, self.nx)
            uv = rng.uniform(-0.5, 0.5, self.nu)
            pv = self._p_default * (1.0 + 0.1 * rng.uniform(-1, 1, self.npar))
            d = np.abs(np.asarray(diff(xv, uv, pv), dtype=float)).max(initial=0.0)
            if not d <= 1e-9 * (1.0 + float(scale.max(initial=1.0))):
                raise ConfigurationError(f"model {self.name!r}: f differs from f0 + g u by {d:.3g} "
                                         f"at x={xv}, u={uv}")

    def _p(self, p: Sequence[float] | None) -> np.ndarray:
        if p is None:
            return self._p_default
        pv = np.asarray(p, dtype=float)
        if pv.shape != (self.npar,):
            raise ConfigurationError(f"model {self.name!r}: parameter vector has shape {pv.shape}, "
                                     f"expected ({self.npar},) in the order {list(self.parameter_names)}")
        return pv

    def xdot(self, x: Sequence[float], u: Sequence[float], p: Sequence[float] | None = None) -> np.ndarray:
        """State derivative ``f(x, u, p)``, shape (nx,)."""
        return np.asarray(self.f_fun(x, u, self._p(p)), dtype=float).ravel()

    def output(self, x: Sequence[float], u: Sequence[float], p: Sequence[float] | None = None) -> np.ndarray:
        """Outputs ``h(x, u, p)``, shape (ny,)."""
        return np.asarray(self.h_fun(x, u, self._p(p)), dtype=float).ravel()

    def rk4_step(self, x: Sequence[float], u: Sequence[float], p: Sequence[float] | None, h: float,
                 max_step: float | None = None) -> np.ndarray:
        """Advance the state by ``h`` with inputs held, by classical RK4.

        The step is split into :func:`n_substeps` equal sub-steps ``dt``; each
        is ``x + dt/6 (k1 + 2 k2 + 2 k3 + k4)``, evaluated in the same order as
        the FMU's C code, so an FMU and this function agree to rounding.

        Parameters
        ----------
        x : array_like, shape (nx,)
        u : array_like, shape (nu,)
        p : array_like, shape (np,), or None for the defaults
        h : float
            Step in s.
        max_step : float, optional
            Largest sub-step in s; default :attr:`default_max_step`.

        Returns
        -------
        ndarray, shape (nx,)
        """
        f = self.f_fun
        pv = self._p(p)
        uv = np.asarray(u, dtype=float)
        xv = np.array(x, dtype=float)
        n = n_substeps(h, self.default_max_step if max_step is None else max_step)
        dt = h / n
        hdt = 0.5 * dt
        sixth = dt / 6.0
        for _ in range(n):
            k1 = np.asarray(f(xv, uv, pv), dtype=float).ravel()
            k2 = np.asarray(f(xv + hdt * k1, uv, pv), dtype=float).ravel()
            k3 = np.asarray(f(xv + hdt * k2, uv, pv), dtype=float).ravel()
            k4 = np.asarray(f(xv + dt * k3, uv, pv), dtype=float).ravel()
            xv = xv + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return xv

    def simulate(self, x0: Sequence[float] | None, u: Sequence[float] | Callable[[float], Sequence[float]] | None,
                 p: Sequence[float] | None, h: float, n_steps: int, *, t0: float = 0.0,
                 max_step: float | None = None) -> SimulationTrace:
        """Reference simulation with inputs held over each step (as an FMU in co-simulation).

        Parameters
        ----------
        x0 : array_like, shape (nx,), or None for the state start values
        u : array_like, shape (nu,), or callable ``u(t) -> (nu,)``, or None for the input starts
            Input applied over ``[t_k, t_k + h)``, sampled at ``t_k``.
        p : array_like, shape (np,), or None for the defaults
        h : float
            Communication step in s.
        n_steps : int
            Number of steps.
        t0 : float
            Start time in s.
        max_step : float, optional
            Largest RK4 sub-step in s; default :attr:`default_max_step`.
        """
        pv = self._p(p)
        x = self.initial_state() if x0 is None else np.array(x0, dtype=float)
        if u is None:
            u_const = self.input_vector()
            u_of_t = lambda t: u_const
        elif callable(u):
            u_of_t = u
        else:
            u_const = np.asarray(u, dtype=float)
            u_of_t = lambda t: u_const
        t = t0 + h * np.arange(n_steps + 1)
        X = np.empty((n_steps + 1, self.nx))
        U = np.empty((n_steps + 1, self.nu))
        Y = np.empty((n_steps + 1, self.ny))
        for k in range(n_steps + 1):
            uk = np.asarray(u_of_t(float(t[k])), dtype=float).reshape(self.nu)
            X[k], U[k] = x, uk
            Y[k] = self.output(x, uk, pv)
            if k < n_steps:
                x = self.rk4_step(x, uk, pv, h, max_step)
        return SimulationTrace(t=t, x=X, u=U, y=Y)

    def rk4_function(self, h: float, n_sub: int = 1) -> ca.Function:
        """Symbolic RK4 map ``(x, u, p) -> x(t + h)`` with ``n_sub`` sub-steps (for predictive filters)."""
        xs = self.x
        dt = h / n_sub
        for _ in range(n_sub):
            k1 = ca.substitute(self.f, self.x, xs)
            k2 = ca.substitute(self.f, self.x, xs + 0.5 * dt * k1)
            k3 = ca.substitute(self.f, self.x, xs + 0.5 * dt * k2)
            k4 = ca.substitute(self.f, self.x, xs + dt * k3)
            xs = xs + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(f"{self.name}_rk4", [self.x, self.u, self.p], [xs], ["x", "u", "p"], ["x_next"])

    def linearize(self, x: Sequence[float], u: Sequence[float], p: Sequence[float] | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Jacobians ``A = df/dx, B = df/du, C = dh/dx, D = dh/du`` at ``(x, u, p)``.

        Returns
        -------
        A : ndarray, shape (nx, nx)
        B : ndarray, shape (nx, nu)
        C : ndarray, shape (ny, nx)
        D : ndarray, shape (ny, nu)
        """
        if not hasattr(self, "_jac_fun"):
            self._jac_fun = ca.Function(
                f"{self.name}_jac", [self.x, self.u, self.p],
                [ca.jacobian(self.f, self.x), ca.jacobian(self.f, self.u),
                 ca.jacobian(self.h, self.x), ca.jacobian(self.h, self.u)])
        return tuple(np.asarray(m, dtype=float).reshape(m.shape)
                     for m in self._jac_fun(x, u, self._p(p)))  # type: ignore[return-value]
