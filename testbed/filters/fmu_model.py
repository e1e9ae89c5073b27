"""A safety filter whose design model is a Model Exchange FMU: ``cbf_filter`` with ``model = "fmu"``.

The barriers of a filter take Lie derivatives of ``x' = f(x) + g(x) u``
symbolically, and a plant FMU from another tool is a black box.  So at every
step the filter asks the FMU for the local affine model at the measured state
``x0`` (time ``t``):

.. math::

    x' \\approx f_0 + J (x - x_0) + G u, \\quad
    f_0 = F(x_0, 0), \\quad G_{:,j} = F(x_0, e_j) - f_0, \\quad
    J_{:,i} = \\frac{F(x_0 + \\epsilon_i e_i, 0) - f_0}{\\epsilon_i},

with ``F`` the FMU's state derivatives (``fmi2GetDerivatives`` /
``fmi3GetContinuousStateDerivatives``) for states ``x`` and inputs ``u``,
``epsilon_i = fd_step * max(1, |x0_i|)`` (forward differences).  ``G`` is
exact when the FMU is control affine, as a CBF-QP assumes; ``J`` is exact to
``O(epsilon)``.  The design model the filter is built on is this local model
with ``f0``, ``J``, ``G`` and ``x0`` as measured parameters (constant for the
Lie derivatives), so the filter runs on its compiled C engine and the FMU is
evaluated ``n + m + 1`` times per step.  For a barrier of relative degree 1
or 2 the local model gives the exact rows at ``x0`` (they use ``f``, ``g``
and ``df/dx`` at the point, no higher derivative), up to the finite
differences; a barrier of relative degree 3 or more would need
``d^2 f/dx^2`` and is refused.

``linearize_at`` (an operating point ``x``, ``u``) instead linearizes the FMU
once, at build time, into ``x' = A x + B u + c``: no FMU call per step, valid
near that point.  A Co-Simulation-only FMU has no derivatives to ask for and
is refused with that reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from ctypes import c_double
from pathlib import Path

import casadi as ca
import numpy as np

from testbed.core.block import BufferedBlock, Port
from testbed.core.errors import ConfigurationError


class FMUDynamics:
    """The state derivatives ``F(x, u)`` of a Model Exchange FMU, evaluated on one instance of its own.

    Parameters
    ----------
    path : path
        The ``.fmu`` file (it must have a Model Exchange interface).
    inputs : sequence of str, optional
        The FMU's inputs that are the filter's commands ``u`` (default: every Real/Float64 input).
    start_values : mapping, optional
        Parameter and start values by name (the plant's, so that the design model is the plant).
    fd_step : float
        Relative step of the finite differences.
    """

    def __init__(self, path: str | Path, *, inputs: Sequence[str] | None = None,
                 start_values: Mapping[str, float] | None = None, fd_step: float = 1e-6) -> None:
        from testbed.fmi import read_fmu

        self.path = Path(path)
        archive = read_fmu(self.path)
        md = archive.md
        if md.modelExchange is None:
            raise ConfigurationError(f"design model 'fmu': {self.path.name!r} has no Model Exchange interface; the "
                                     "filter needs the state derivatives, which a Co-Simulation FMU does not give")
        if not (fd_step > 0 and math.isfinite(fd_step)):
            raise ConfigurationError(f"design model 'fmu': fd_step must be positive, got {fd_step}")
        self.md, self.fd_step = md, float(fd_step)
        states = [d.variable.derivative for d in md.derivatives]
        if not states:
            raise ConfigurationError(f"design model 'fmu': {self.path.name!r} has no continuous states")
        self.state_vars = states
        floats = ("Real", "Float64")
        by_name = {v.name: v for v in md.modelVariables}
        if inputs is None:
            self.input_vars = [v for v in md.modelVariables if v.causality == "input" and v.type in floats]
        else:
            missing = [n for n in inputs if n not in by_name or by_name[n].causality != "input"]
            if missing:
                raise ConfigurationError(f"design model 'fmu': {missing} are not inputs of {self.path.name!r}; its "
                                         f"inputs are {[v.name for v in md.modelVariables if v.causality == 'input']}")
            self.input_vars = [by_name[n] for n in inputs]
        if not self.input_vars:
            raise ConfigurationError(f"design model 'fmu': {self.path.name!r} has no input to filter")
        self.start_values = dict(start_values or {})
        unknown = sorted(set(self.start_values) - set(by_name))
        if unknown:
            raise ConfigurationError(f"design model 'fmu': {self.path.name!r} has no variables {unknown}")
        self.n, self.m = len(states), len(self.input_vars)
        self._inst = None

    # -- names -------------------------------------------------------------------------------------------------
    @staticmethod
    def _short(name: str) -> str:
        return name.rsplit(".", 1)[-1].replace("[", "_").replace("]", "")

    @property
    def state_names(self) -> list[str]:
        """The continuous states, by the short names of the FMU's state variables."""
        return [self._short(v.name) for v in self.state_vars]

    @property
    def input_names(self) -> list[str]:
        """The inputs the filter commands, by short name."""
        return [self._short(v.name) for v in self.input_vars]

    @property
    def state_units(self) -> list[str]:
        """Unit of each state from the model description (``""`` when none is declared)."""
        return [(v.unit or getattr(v.declaredType, "unit", None) or "") for v in self.state_vars]

    @property
    def input_units(self) -> list[str]:
        """Unit of each input from the model description (``""`` when none is declared)."""
        return [(v.unit or getattr(v.declaredType, "unit", None) or "") for v in self.input_vars]

    # -- instance ----------------------------------------------------------------------------------------------
    def open(self, workdir: str | Path) -> None:
        """Instantiate the FMU (Model Exchange) in ``workdir`` and bring it to continuous-time mode.

        Parameters
        ----------
        workdir : str or Path
            The run's working directory; the FMU is extracted below it.
        """
        from testbed.fmi import make_instance, open_fmu

        archive = open_fmu(self.path, Path(workdir) / "design_fmu")
        inst = make_instance(archive, "me", "design_model")
        inst.instantiate(logging=False)
        by_name = {v.name: v for v in archive.md.modelVariables}
        for k, v in self.start_values.items():
            inst.set_start(by_name[k], v)
        inst.enter_initialization(0.0, None, None)
        inst.exit_initialization()
        inst.update_discrete_states()
        inst.enter_continuous_time_mode()
        self._inst = inst
        self._calls = inst.me_calls()
        self._set_u = inst.float_setter([v.valueReference for v in self.input_vars])
        self._x = (c_double * inst.n_states)()
        self._dx = (c_double * inst.n_states)()
        if inst.n_states != self.n:
            raise ConfigurationError(f"design model 'fmu': {self.path.name!r} reports {inst.n_states} states, its "
                                     f"model description {self.n}")

    def close(self) -> None:
        """Terminate and free the FMU instance (no-op when none is open)."""
        if self._inst is not None:
            try:
                self._inst.terminate()
            finally:
                self._inst.free()
                self._inst = None

    def __call__(self, x: Sequence[float], u: Sequence[float], t: float = 0.0) -> np.ndarray:
        """``F(x, u)`` at time ``t``, shape (n,)."""
        if self._inst is None:
            raise ConfigurationError("design model 'fmu': the FMU instance is not open (call open() at setup)")
        self._calls.set_time(t)
        self._set_u(list(u))
        self._x[:] = list(x)
        self._calls.set_x(self._x)
        self._calls.get_dx(self._dx)
        return np.array(self._dx[:], float)

    def local_model(self, x0: Sequence[float], t: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(f0, J, G)`` of the local affine model at ``x0`` (see the module docstring).

        Parameters
        ----------
        x0 : sequence of float, shape (n,)
            The state, in the FMU's state units.
        t : float
            Time [s].

        Returns
        -------
        tuple of ndarray
            ``f0`` (n,) the rate at ``u = 0``, ``J`` (n, n) its Jacobian by finite differences, ``G`` (n, m) the
            input matrix.
        """
        x0 = np.asarray(x0, float)
        zero = np.zeros(self.m)
        f0 = self(x0, zero, t)
        J = np.empty((self.n, self.n))
        for i in range(self.n):
            eps = self.fd_step * max(1.0, abs(x0[i]))
            xi = x0.copy()
            xi[i] += eps
            J[:, i] = (self(xi, zero, t) - f0) / eps
        G = np.empty((self.n, self.m))
        for j in range(self.m):
            e = zero.copy()
            e[j] = 1.0
            G[:, j] = self(x0, e, t) - f0
        self(x0, zero, t)  # leave the instance at the point
        return f0, J, G


def local_design_model(dyn: FMUDynamics, u_min=None, u_max=None):
    """The design model ``x' = f0 + J (x - x0) + G u`` with ``f0, J, G, x0`` as measured parameters.

    The parameters are named ``fmu_f0_i``, ``fmu_J_i_k``, ``fmu_G_i_j``, ``fmu_x0_i``.  Their default values are
    the local model at the FMU's start state: the relative degree of a barrier (found numerically, with the
    parameters at their defaults) then comes from the FMU's own structure, ``J`` and ``G``.

    Parameters
    ----------
    dyn : FMUDynamics
        The Model Exchange FMU's dynamics.
    u_min, u_max : sequence of float, shape (m,), optional
        Input bounds, in the FMU inputs' units (default unbounded).

    Returns
    -------
    DesignModel
    """
    import tempfile

    from testbed.barriers import DesignModel

    starts = [float(dyn.start_values.get(v.name, v.start if v.start is not None else 0.0))
              for v in dyn.state_vars]
    with tempfile.TemporaryDirectory(prefix="testbed-fmu-model-") as wd:
        dyn.open(wd)
        try:
            f00, J0, G0 = dyn.local_model(starts)
        finally:
            dyn.close()

    n, m = dyn.n, dyn.m
    x = ca.vertcat(*[ca.SX.sym(s) for s in dyn.state_names])
    f0 = ca.vertcat(*[ca.SX.sym(f"fmu_f0_{i}") for i in range(n)])
    J = ca.vertcat(*[ca.horzcat(*[ca.SX.sym(f"fmu_J_{i}_{k}") for k in range(n)]) for i in range(n)])
    G = ca.vertcat(*[ca.horzcat(*[ca.SX.sym(f"fmu_G_{i}_{j}") for j in range(m)]) for i in range(n)])
    x0 = ca.vertcat(*[ca.SX.sym(f"fmu_x0_{i}") for i in range(n)])
    p = ca.vertcat(f0, ca.vec(J.T), ca.vec(G.T), x0)
    names = [p[i].name() for i in range(p.numel())]
    values = np.concatenate([f00, J0.ravel(), G0.ravel(), starts])
    return DesignModel(x, f0 + ca.mtimes(J, x - x0), G, p=p, param_names=names, param_values=values,
                       state_names=dyn.state_names, input_names=dyn.input_names, state_units=dyn.state_units,
                       input_units=dyn.input_units, u_min=u_min, u_max=u_max, name=f"fmu:{dyn.path.name}")


def linearized_design_model(dyn: FMUDynamics, x_op: Sequence[float], u_op: Sequence[float], workdir: Path,
                            u_min=None, u_max=None):
    """``x' = A x + B u + c``: the FMU linearized once at the operating point ``(x_op, u_op)``.

    Parameters
    ----------
    dyn : FMUDynamics
        The Model Exchange FMU's dynamics.
    x_op : sequence of float, shape (n,)
        Operating state.
    u_op : sequence of float, shape (m,)
        Operating input.
    workdir : Path
        Where the FMU is instantiated for the linearization.
    u_min, u_max : sequence of float, shape (m,), optional
        Input bounds, in the FMU inputs' units (default unbounded).

    Returns
    -------
    DesignModel
    """
    from testbed.barriers import DesignModel

    dyn.open(workdir)
    try:
        f0, A, B = dyn.local_model(x_op)
        fu = dyn(x_op, u_op)
    finally:
        dyn.close()
    x_op, u_op = np.asarray(x_op, float), np.asarray(u_op, float)
    c = fu - A @ x_op - B @ u_op
    return DesignModel.linear(A, B, c=c, state_names=dyn.state_names, input_names=dyn.input_names,
                              state_units=dyn.state_units, input_units=dyn.input_units, u_min=u_min, u_max=u_max,
                              name=f"fmu:{dyn.path.name}@linearized")


class FMUModelFilterBlock(BufferedBlock):
    """A safety filter on the local affine model of an FMU, refreshed from the FMU at every step.

    Ports: the states (named as the FMU's states, without a ``state.`` prefix), any other measured parameter of
    the filter, and ``<u>_nom``; outputs as :class:`~testbed.filters.SafetyFilterBlock`.  The local-model
    parameters are not ports: the block computes them.

    Parameters
    ----------
    name : str
    filter : SafetyFilter
        Built on :func:`local_design_model` of ``dynamics``.
    dynamics : FMUDynamics
    step_size : float, optional
    """

    def __init__(self, name: str, filter, dynamics: FMUDynamics, *, step_size: float | None = None) -> None:  # noqa: A002
        f = self.filter = filter
        self.dynamics = dynamics
        model = f.model
        n, m = model.n, model.m
        pnames = f.param_port_names
        hidden = [i for i, p in enumerate(pnames) if p.startswith("fmu_")]
        self._hidden = hidden
        shown = [i for i in range(len(pnames)) if i not in hidden]
        ins = [Port(s, u, 0.0, "state") for s, u in zip(model.state_names, model.state_units)]
        ins += [Port(pnames[i], model.param_units[model.port_params[i]], float(f.param_port_values[i]), "parameter")
                for i in shown]
        ins += [Port(f"{u}_nom", un, 0.0, "nominal command") for u, un in zip(model.input_names, model.input_units)]
        outs = [Port(nm, un) for nm, un in zip(f.output_names, f.output_units)]
        super().__init__(name, ins, outs, step_size=step_size)
        # the block's buffer: its own inputs, then the filter's full input list and outputs (the C step's buffer)
        self.n_in = len(ins)
        cs = f.compiled_step
        if cs is None:
            raise ConfigurationError(f"block {name!r}: a filter on an FMU design model needs the C engine "
                                     f"({f.engine_reason})")
        self._cio = cs.new_buffer()
        self._run = cs.runner(self._cio)
        self._n, self._m, self._kp = n, m, len(pnames)
        self._shown = shown
        self._t = 0.0
        # where the local-model values go in the filter's parameter vector, by name
        pos = {p: i for i, p in enumerate(pnames)}
        self._f0_at = [n + pos[f"fmu_f0_{i}"] for i in range(n)]
        self._J_at = [n + pos[f"fmu_J_{i}_{k}"] for i in range(n) for k in range(n)]
        self._G_at = [n + pos[f"fmu_G_{i}_{j}"] for i in range(n) for j in range(m)]
        self._x0_at = [n + pos[f"fmu_x0_{i}"] for i in range(n)]
        self._io = [0.0] * (self.n_in + f.n_out)
        self._dirty = [True]
        for i, p in enumerate(self.inputs):
            self._io[i] = p.start
        self._st_idx = self.n_in + f.idx["status"]
        self.engine = "c"

    def output_dependencies(self):
        deps = self.filter.output_dependencies()
        # map the filter's input indices to this block's (the hidden local-model inputs depend on the states)
        n, kp = self._n, self._kp
        mapping = {}
        for bi in range(n):
            mapping[bi] = [bi]
        for k, pi in enumerate(self._shown):
            mapping[n + pi] = [n + k]
        for hi in self._hidden:
            mapping[n + hi] = list(range(n))
        for j in range(self._m):
            mapping[n + kp + j] = [n + len(self._shown) + j]
        return {o: tuple(sorted({b for i in ins for b in mapping[i]})) for o, ins in deps.items()}

    def setup(self, ctx) -> None:
        self.dynamics.open(ctx.workdir)
        cs = self.filter.compiled_step
        cs.copy_parameters(self._cio)

    def terminate(self) -> None:
        self.dynamics.close()

    def output_getter(self, which):
        inner = super().output_getter(which)

        def get(t: float):
            self._t = t
            return inner(t)
        return get

    def _compute(self) -> None:
        io, cio, n, m = self._io, self._cio, self._n, self._m
        x = io[:n]
        f0, J, G = self.dynamics.local_model(x, self._t)
        cio[:n] = x
        for k, i in enumerate(self._shown):
            cio[n + i] = io[n + k]
        for a, v in zip(self._f0_at, f0):
            cio[a] = v
        for a, v in zip(self._J_at, J.ravel()):
            cio[a] = v
        for a, v in zip(self._G_at, G.ravel()):
            cio[a] = v
        for a, v in zip(self._x0_at, x):
            cio[a] = v
        nf = n + self._kp
        cio[nf:nf + m] = io[self.n_in - m:self.n_in]
        self._run()
        o = self.filter.compiled_step.out_off
        io[self.n_in:] = cio[o:o + self.filter.n_out]
        self._dirty[0] = False

    def command_bounds(self):
        """The filter's input bounds ``(u_min, u_max)``, lists of m floats in the inputs' units."""
        return list(self.filter.u_min), list(self.filter.u_max)

    def describe(self) -> str:
        return f"FMUModelFilterBlock {self.name!r} ({self.filter.describe()}; model from {self.dynamics.path.name})"
