"""Design models: the control-affine dynamics a safety filter is designed on.

A design model is ``x' = f(x, p) + g(x, p) u`` with state ``x`` (shape ``(n,)``),
input ``u`` (shape ``(m,)``) and optional constant parameters ``p`` (shape
``(k,)``, for example a lead-vehicle speed or a dynamic pressure), written as
casadi ``SX`` expressions.  Barriers take Lie derivatives along ``f`` and ``g``
symbolically (:mod:`testbed.barriers.lie`), so everything downstream is exact.

The parameters are treated as constants by the Lie derivatives (``p' = 0``);
in a filter block they become input ports, so a measured quantity that the
design treats as frozen over one step (the lead speed of the ACC example) can
still be fed at every step.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError

Expr = ca.SX


def _as_column(sym, what: str) -> ca.SX:
    if isinstance(sym, (list, tuple)):
        sym = ca.vertcat(*sym) if sym else ca.SX(0, 1)
    if not isinstance(sym, ca.SX):
        raise ConfigurationError(f"{what} must be a casadi SX symbol vector, got {type(sym).__name__}")
    if sym.size2() != 1 and sym.size1() == 1:
        sym = sym.T
    if sym.size2() != 1:
        raise ConfigurationError(f"{what} must be a column vector, got shape {sym.shape}")
    if sym.numel() and not sym.is_valid_input():
        raise ConfigurationError(f"{what} must consist of purely symbolic entries (casadi SX.sym)")
    return sym


def _names(given: Sequence[str] | None, sym: ca.SX, default_prefix: str, what: str,
           dots_ok: frozenset = frozenset()) -> tuple[str, ...]:
    n = sym.numel()
    if given is None:
        names = [sym[i].name() for i in range(n)]
    else:
        names = list(given)
    if len(names) != n:
        raise ConfigurationError(f"{what}: expected {n} names, got {len(names)}: {names}")
    if len(set(names)) != n:
        raise ConfigurationError(f"{what}: names must be unique, got {names}")
    for nm in names:
        if not nm or ("." in nm and nm not in dots_ok):
            raise ConfigurationError(f"{what}: name {nm!r} must be non-empty and contain no '.'")
    return tuple(names)


def _units(given: Sequence[str] | None, n: int, what: str) -> tuple[str, ...]:
    if given is None:
        return ("",) * n
    units = tuple(given)
    if len(units) != n:
        raise ConfigurationError(f"{what}: expected {n} units, got {len(units)}")
    return units


def _n_positional(fn) -> int:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return 1
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return sum(1 for q in sig.parameters.values() if q.kind in kinds)


def _vector(val, n: int, default: float, what: str) -> np.ndarray:
    if val is None:
        return np.full(n, default)
    arr = np.atleast_1d(np.asarray(val, dtype=float)).ravel()
    if arr.size == 1 and n != 1:
        arr = np.full(n, float(arr[0]))
    if arr.size != n:
        raise ConfigurationError(f"{what}: expected {n} values, got {arr.size}")
    return arr


class DesignModel:
    """Control-affine design model ``x' = f(x, p) + g(x, p) u``.

    Parameters
    ----------
    x : casadi.SX, shape (n, 1)
        State symbols (``SX.sym``), or a list of scalar symbols.
    f : casadi.SX (n, 1), casadi.Function or callable
        Drift.  An expression in ``x`` (and ``p``), a ``Function(x[, p])`` or
        a Python callable ``f(x)`` / ``f(x, p)`` returning an SX expression.
    g : casadi.SX (n, m), casadi.Function or callable
        Input matrix, same conventions.  ``m`` is its number of columns.
    state_names, input_names, param_names : sequence of str, optional
        Default: the symbol names (``input_names``: ``"u"`` when ``m = 1``,
        else ``"u0", "u1", ...``).
    u_min, u_max : array_like, shape (m,), optional
        Input bounds (``-inf`` / ``+inf`` for none).
    p : casadi.SX, shape (k, 1), optional
        Parameter symbols, constant for the Lie derivatives.
    param_values : array_like, shape (k,), optional
        Default parameter values (used when a parameter port is unconnected).
    state_units, input_units, param_units : sequence of str, optional
        Units, used for port declarations.
    tunable : sequence of str, optional
        Names of parameters that are *tunable* instead of measured: a filter
        block does not make them input ports; they keep their value (the
        default, or one set with :meth:`SafetyFilter.set_tunables`, or
        ``fmiSetReal`` on an exported FMU) until changed.  Class-K gains
        and limits are typical.  Their names may contain dots
        (``"alpha_max.gamma1"``).
    sample_box : (array_like, array_like), optional
        Lower and upper corners of the state box (shape (n,)) in which
        generic properties (a Lie derivative that is identically zero) are
        checked numerically.  Default ``[-10, 10]`` in every state.
    derived : mapping of str to casadi.SX, optional
        Parameters that are functions of the other parameters (a table
        interpolated at measured parameters, for example): name -> expression
        in the non-derived parameters.  They are neither ports nor tunable;
        the Lie derivatives treat them as constants (they depend on
        parameters only, whose derivative is zero), and a filter substitutes
        their expressions after differentiating (:meth:`resolve`), so that no
        derivative of the expression (an interpolant call, say) is ever built.
    name : str
        Model name, used in messages.

    Notes
    -----
    Use :meth:`from_dynamics` when you have ``x' = F(x, u, p)`` and want the
    affine split ``f = F(x, 0, p)``, ``g = dF/du`` checked automatically.
    """

    def __init__(
        self,
        x,
        f,
        g,
        *,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        u_min=None,
        u_max=None,
        p=None,
        param_names: Sequence[str] | None = None,
        param_values=None,
        state_units: Sequence[str] | None = None,
        input_units: Sequence[str] | None = None,
        param_units: Sequence[str] | None = None,
        tunable: Sequence[str] = (),
        sample_box=None,
        derived=None,
        name: str = "model",
    ) -> None:
        self.name = name
        self.x = _as_column(x, f"model {name!r}: state x")
        self.p = _as_column(p if p is not None else ca.SX(0, 1), f"model {name!r}: parameters p")
        n, k = self.x.numel(), self.p.numel()
        if n == 0:
            raise ConfigurationError(f"model {name!r}: the state is empty")
        self.f = self._expr(f, "f", (n, 1))
        self.g = self._expr(g, "g", None)
        if self.g.size1() != n:
            if self.g.size2() == n and self.g.size1() == 1 and n > 1:
                self.g = self.g.T
            else:
                raise ConfigurationError(
                    f"model {name!r}: g must have {n} rows (one per state), got shape {self.g.shape}"
                )
        self.f = ca.densify(self.f)
        m = self.g.size2()
        self.state_names = _names(state_names, self.x, "x", f"model {name!r} states")
        if input_names is None:
            input_names = ["u"] if m == 1 else [f"u{i}" for i in range(m)]
        self.input_names = _names(input_names, ca.SX.sym("u", m), "u", f"model {name!r} inputs")
        self.param_names = _names(param_names, self.p, "p", f"model {name!r} parameters", frozenset(tunable))
        unknown = sorted(set(tunable) - set(self.param_names))
        if unknown:
            raise ConfigurationError(f"model {name!r}: tunable names {unknown} are not parameters "
                                     f"{list(self.param_names)}")
        self.tunable = tuple(n for n in self.param_names if n in set(tunable))
        #: tunable parameters that must stay positive (class-K gains, rates)
        self.positive: frozenset[str] = frozenset()
        clash = set(self.state_names) & set(self.param_names)
        if clash:
            raise ConfigurationError(f"model {name!r}: names used both as state and parameter: {sorted(clash)}")
        self.state_units = _units(state_units, n, f"model {name!r} state units")
        self.input_units = _units(input_units, m, f"model {name!r} input units")
        self.param_units = _units(param_units, k, f"model {name!r} parameter units")
        self.u_min = _vector(u_min, m, -np.inf, f"model {name!r} u_min")
        self.u_max = _vector(u_max, m, np.inf, f"model {name!r} u_max")
        if np.any(self.u_min > self.u_max):
            raise ConfigurationError(f"model {name!r}: u_min {self.u_min} exceeds u_max {self.u_max}")
        self.param_values = _vector(param_values, k, 0.0, f"model {name!r} param_values")
        self.derived: tuple[str, ...] = ()
        self._derived_sym = ca.SX(0, 1)
        self._derived_expr = ca.SX(0, 1)
        if derived:
            self._set_derived(dict(derived))
        self._kwargs = dict(state_names=self.state_names, input_names=self.input_names, u_min=self.u_min,
                            u_max=self.u_max, state_units=self.state_units, input_units=self.input_units,
                            sample_box=sample_box, derived=dict(zip(self.derived, ca.vertsplit(self._derived_expr)))
                            if self.derived else None, name=name)
        if sample_box is None:
            lo, hi = np.full(n, -10.0), np.full(n, 10.0)
        else:
            lo, hi = (_vector(b, n, 0.0, f"model {name!r} sample_box") for b in sample_box)
            if np.any(lo > hi):
                raise ConfigurationError(f"model {name!r}: sample_box lower corner exceeds upper corner")
        self.sample_box = (lo, hi)
        self._check_symbols(self.f, "f")
        self._check_symbols(self.g, "g")

    def _set_derived(self, derived: dict) -> None:
        unknown = sorted(set(derived) - set(self.param_names))
        if unknown:
            raise ConfigurationError(f"model {self.name!r}: derived parameters {unknown} are not parameters "
                                     f"{list(self.param_names)}")
        bad = sorted(set(derived) & set(self.tunable))
        if bad:
            raise ConfigurationError(f"model {self.name!r}: parameters {bad} cannot be both tunable and derived")
        names = [n for n in self.param_names if n in derived]
        sym = ca.vertcat(*[self.p[self.param_names.index(n)] for n in names])
        expr = ca.vertcat(*[ca.SX(derived[n]) for n in names])
        free_ok = ca.vertcat(*[self.p[i] for i, n in enumerate(self.param_names) if n not in derived])
        for s_ in ca.symvar(expr):
            if not any(ca.is_equal(s_, free_ok[i]) for i in range(free_ok.numel())):
                raise ConfigurationError(f"model {self.name!r}: a derived parameter depends on {str(s_)!r}, which "
                                         "is not one of the model's other parameters")
        self.derived, self._derived_sym, self._derived_expr = tuple(names), sym, expr
        # their default values follow from the others'
        fn = ca.Function("derived_defaults", [self.p], [expr])
        vals = np.array(fn(self.param_values), float).ravel()
        for n, v in zip(names, vals):
            self.param_values[self.param_names.index(n)] = v

    def resolve(self, e: ca.SX) -> ca.SX:
        """``e`` with every derived parameter replaced by its expression (identity without derived ones)."""
        if not self.derived:
            return e
        return ca.substitute(e, self._derived_sym, self._derived_expr)

    # -- construction helpers ---------------------------------------------
    @classmethod
    def from_dynamics(cls, x, u, xdot, **kwargs) -> DesignModel:
        """Build a model from ``x' = F(x, u, p)`` and check that it is affine in ``u``.

        Parameters
        ----------
        x, u : casadi.SX
            State (n) and input (m) symbols.
        xdot : casadi.SX, shape (n, 1)
            Right-hand side.
        **kwargs
            As for the constructor (``p``, names, bounds, ...).

        Raises
        ------
        ConfigurationError
            If ``dF/du`` depends on ``u`` (the dynamics are not control affine).
        """
        u = _as_column(u, "input u")
        xdot = ca.densify(ca.SX(xdot))
        g = ca.jacobian(xdot, u)
        if ca.depends_on(g, u):
            raise ConfigurationError(
                "dynamics are not control-affine: dF/du depends on u; a CBF-QP needs x' = f(x) + g(x) u"
            )
        f = ca.substitute(xdot, u, ca.DM.zeros(u.numel()))
        if "input_names" not in kwargs:
            kwargs["input_names"] = [u[i].name() for i in range(u.numel())]
        return cls(x, f, g, **kwargs)

    @classmethod
    def linear(cls, A, B, *, state_names: Sequence[str], input_names: Sequence[str], c=None,
               **kwargs) -> DesignModel:
        """Linear model ``x' = A x + B u + c`` (a linearisation about a trim point).

        Parameters
        ----------
        A : array_like, shape (n, n)
        B : array_like, shape (n, m)
        state_names, input_names : sequence of str
            Also the symbol names.
        c : array_like, shape (n,), optional
            Constant drift term (zero at a trim point).
        **kwargs
            As for the constructor (bounds, units, ``sample_box``, ...).
        """
        A = np.atleast_2d(np.asarray(A, float))
        B = np.asarray(B, float).reshape(A.shape[0], -1)
        x = ca.vertcat(*[ca.SX.sym(nm) for nm in state_names])
        if x.numel() != A.shape[0] or A.shape[0] != A.shape[1]:
            raise ConfigurationError(f"linear model: A must be square with {len(state_names)} rows, got {A.shape}")
        f = ca.mtimes(ca.DM(A), x)
        if c is not None:
            f = f + ca.DM(np.asarray(c, float).reshape(-1, 1))
        return cls(x, f, ca.SX(ca.DM(B)), state_names=state_names, input_names=input_names, **kwargs)

    def _expr(self, e, what: str, shape) -> ca.SX:
        if isinstance(e, ca.Function):
            args = [self.x] + ([self.p] if e.n_in() > 1 else [])
            e = e(*args)
        elif callable(e) and not isinstance(e, (ca.SX, ca.DM, ca.MX)):
            e = e(self.x, self.p) if _n_positional(e) >= 2 else e(self.x)
        if isinstance(e, (list, tuple)):
            e = ca.vertcat(*e)
        if isinstance(e, ca.MX):
            raise ConfigurationError(f"model {self.name!r}: {what} must be an SX expression, got MX")
        e = ca.SX(e)
        if shape is not None and e.shape != shape:
            if e.shape == (shape[1], shape[0]):
                e = e.T
            else:
                raise ConfigurationError(f"model {self.name!r}: {what} must have shape {shape}, got {e.shape}")
        return e

    def _check_symbols(self, e: ca.SX, what: str) -> None:
        allowed = ca.vertcat(self.x, self.p)
        free = [s for s in ca.symvar(e) if not any(ca.is_equal(s, allowed[i]) for i in range(allowed.numel()))]
        if free:
            raise ConfigurationError(
                f"model {self.name!r}: {what} depends on symbols {[str(s) for s in free]} that are neither "
                f"states {list(self.state_names)} nor parameters {list(self.param_names)}"
            )

    def with_parameters(self, names: Sequence[str], values, units: Sequence[str] | None = None, *,
                        tunable: bool = True, positive: Sequence[str] = ()) -> DesignModel:
        """A copy with extra parameters appended (same states, dynamics, bounds); tunable by default.

        Parameters
        ----------
        names : sequence of str
            New parameter names (dots allowed for tunable ones).
        values : array_like, shape (len(names),)
            Their default values.
        units : sequence of str, optional
        tunable : bool
            Whether the new parameters are tunable (see the class docstring) or measured (ports).
        positive : sequence of str
            New tunable parameters that must stay positive (gains); checked when they are set.

        Returns
        -------
        DesignModel
            ``model["<name>"]`` gives each new symbol.  The existing symbols are shared, so an
            expression written on this model is valid on the copy.
        """
        names = list(names)
        vals = _vector(values, len(names), 0.0, f"model {self.name!r} new parameter values")
        syms = [ca.SX.sym(nm.replace(".", "_")) for nm in names]
        units = list(units) if units is not None else [""] * len(names)
        p = ca.vertcat(self.p, *syms) if syms else self.p
        out = DesignModel(self.x, self.f, self.g, p=p, param_names=list(self.param_names) + names,
                          param_values=list(self.param_values) + list(vals),
                          param_units=list(self.param_units) + units,
                          tunable=list(self.tunable) + (names if tunable else []), **self._kwargs)
        bad = sorted(set(positive) - set(names))
        if bad:
            raise ConfigurationError(f"model {self.name!r}: positive names {bad} are not among the new parameters")
        for nm in positive:
            if not vals[names.index(nm)] > 0:
                raise ConfigurationError(f"model {self.name!r}: parameter {nm!r} must be positive, got "
                                         f"{vals[names.index(nm)]}")
        out.positive = self.positive | frozenset(positive)
        return out

    # -- access ------------------------------------------------------------
    @property
    def port_params(self) -> tuple[int, ...]:
        """Indices of the measured (neither tunable nor derived) parameters: the filter's parameter ports."""
        t = set(self.tunable) | set(self.derived)
        return tuple(i for i, n in enumerate(self.param_names) if n not in t)

    @property
    def tunable_params(self) -> tuple[int, ...]:
        """Indices of the tunable parameters."""
        t = set(self.tunable)
        return tuple(i for i, n in enumerate(self.param_names) if n in t)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.x.numel()

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.g.size2()

    @property
    def k(self) -> int:
        """Number of parameters."""
        return self.p.numel()

    def __getitem__(self, name: str) -> ca.SX:
        """The state or parameter symbol called ``name``."""
        if name in self.state_names:
            return self.x[self.state_names.index(name)]
        if name in self.param_names:
            return self.p[self.param_names.index(name)]
        raise ConfigurationError(
            f"model {self.name!r} has no state or parameter {name!r}; states are {list(self.state_names)}, "
            f"parameters {list(self.param_names)}"
        )

    def expr(self, e: ca.SX | Callable | float, what: str = "expression") -> ca.SX:
        """Turn a user expression into a scalar SX in ``(x, p)``.

        ``e`` is an SX expression in the model's symbols, a number, or a
        callable taking the model, ``lambda m: m["z"] - 1.8 * m["v"]``.
        """
        if callable(e) and not isinstance(e, (ca.SX, ca.DM, ca.MX)):
            e = e(self)
        e = ca.SX(e)
        if e.numel() != 1:
            raise ConfigurationError(f"{what} must be scalar, got shape {e.shape}")
        self._check_symbols(e, what)
        return e

    def function(self, e: ca.SX, name: str = "fn") -> ca.Function:
        """A casadi Function ``(x, p) -> e``."""
        return ca.Function(name, [self.x, self.p], [ca.densify(e)])

    def sample_states(self, count: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """Uniform samples in :attr:`sample_box`, shape ``(count, n)``."""
        rng = rng if rng is not None else np.random.default_rng(12345)
        lo, hi = self.sample_box
        return lo + (hi - lo) * rng.random((count, self.n))

    def describe(self) -> str:
        return (f"DesignModel {self.name!r}: states {list(self.state_names)}, inputs {list(self.input_names)}, "
                f"parameters {list(self.param_names)}")
