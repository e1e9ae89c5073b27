"""The safety filter: barriers + QP backend + infeasibility policy, compiled or in Python.

Problem solved at every step (CBF-QP, or CLF-CBF-QP with CLFs; Ames et al.
2014/2017 as summarised by the Xiao-Cassandras-Belta survey, eq. 5, and by
the Autenrieb et al. slides "safety filter often chosen to be a quadratic
program"):

    minimize    (u - u*)' H (u - u*) + sum_j p_j delta_j^2
    subject to  a_i(x) . u >= b_i(x)                 every CBF row
                a_j(x) . u + delta_j >= b_j(x)      every CLF row (a = -L_g V)
                u_min <= u <= u_max

``u*`` is the nominal command.  Assumptions: the design model is control
affine; the state is measured; between two calls the command is held (the
filter is pointwise in time, the usual sampled-data CBF practice).

Statuses per step (:class:`~testbed.filters.qp.Status`): inactive (the
nominal is feasible and returned unchanged), active, infeasible,
solver_failure.  Infeasibility is never silent: the configured policy is
applied, reported in the ``policy`` output (1 slack, 2 clipped nominal,
3 backup controller) and counted in :attr:`SafetyFilter.counts`.

Two engines compute a step with identical results:

* ``"c"``: the whole step (rows, QP, policy, signals) generated to C and
  called once per step (:mod:`testbed.filters.codegen`, through the step-loop
  extension of :mod:`testbed.native.fastcall`, or ctypes without it), a few
  microseconds;
* ``"python"``: casadi Function + numpy backend, the reference (and the
  fallback when no C compiler is available; the reason is then in
  :attr:`SafetyFilter.engine_reason` and a warning is issued).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.barriers.model import DesignModel
from testbed.core.errors import ConfigurationError
from testbed.filters.active_set import ActiveSetBackend
from testbed.filters.clarabel_backend import ClarabelBackend
from testbed.filters.closed_form import ClosedFormBackend
from testbed.filters.codegen import CompiledStep, CompileError, compile_source, generate_source
from testbed.filters.priority import PriorityBackend
from testbed.filters.qp import PRIMAL_TOL, Backend, QPStructure, Status, augment_for_slack, subsets_table

_MAX_ENUM_CONSTRAINTS = 52  # active sets are bit masks carried in doubles


def _scaled_solve(backend: Backend, C, d, valid):
    """Solve with ``d`` divided by its largest violation (the solution scales linearly with ``d``).

    This makes the tolerances of every backend relative to the size of the
    correction: the normal-form distances are in the units of the cost
    metric, which can be 1e-3 or 1e4 depending on how ``H`` and the inputs
    are scaled.  Only violated rows (``d > 0``) set the scale: ``|y| >= max d``
    at the solution, while a satisfied row far away (a nearly vanishing
    gradient gives ``d ~ -1e10``) says nothing about it.
    """
    dv = d[valid & (d > 0)]
    s = float(dv.max()) if dv.size else 1.0
    if not (s > 0 and np.isfinite(s)):
        s = 1.0
    status, y, active = backend.solve(C, d / s, valid)
    return status, (None if y is None else y * s), active


# -- infeasibility policies -------------------------------------------------------
class InfeasibilityPolicy:
    """What the filter does when the QP is infeasible or the solver fails."""

    code = 0
    name = "none"


class Slack(InfeasibilityPolicy):
    """Relax the CBF rows with slacks and re-solve (the soft QP always has a solution).

    Parameters
    ----------
    penalty : float
        ``rho``: the soft problem minimises ``|y|^2 + rho * sum sigma_i^2``,
        ``sigma_i`` the violation of CBF row ``i`` in the cost metric (the
        normal-form distance of :mod:`testbed.filters.qp`; for ``H = I`` it is
        the row violation divided by ``|a_i|``).  Input bounds and CLF rows
        stay hard.  Default ``1e4``.

    Notes
    -----
    On a solver failure (non-finite data) the clipped nominal is used instead.
    """

    code = 1
    name = "slack"

    def __init__(self, penalty: float = 1e4) -> None:
        if not (penalty > 0 and math.isfinite(penalty)):
            raise ConfigurationError(f"slack penalty must be positive and finite, got {penalty}")
        self.penalty = float(penalty)


class ClipNominal(InfeasibilityPolicy):
    """Return the nominal command clipped to the input bounds, flagged in the ``policy`` output."""

    code = 2
    name = "clip"


class Backup(InfeasibilityPolicy):
    """Apply a backup law on infeasible steps.

    Parameters
    ----------
    controller : callable, optional
        ``controller(x, p, u_nom) -> u`` with ``x`` (n,), ``p`` (k,: the measured parameters),
        ``u_nom`` (m,) as numpy arrays; returns ``m`` values, used as they are
        (not clipped).  Called from Python, only on infeasible steps; a filter with it
        cannot be exported.
    expr : callable, optional
        Instead of ``controller``: ``expr(model) -> casadi SX (m,)``, the backup law as an expression of the
        design model's states and parameters (for example ``lambda m: m["u_min"]``: brake at the present
        limit).  It is generated to C with the rows, so the filter keeps its C engine and can be exported.
    """

    code = 3
    name = "backup"

    def __init__(self, controller: Callable | None = None, *, expr: Callable | None = None) -> None:
        if (controller is None) == (expr is None):
            raise ConfigurationError("Backup policy needs a callable controller(x, p, u_nom) -> u, or expr(model) "
                                     "-> casadi expression (one of them)")
        if controller is not None and not callable(controller):
            raise ConfigurationError("Backup policy needs a callable controller(x, p, u_nom) -> u")
        if expr is not None and not callable(expr):
            raise ConfigurationError("Backup policy: expr must be a callable expr(model) -> casadi SX")
        self.controller, self.expr = controller, expr

    @property
    def symbolic(self) -> bool:
        """Whether the backup law is a casadi expression (generated to C)."""
        return self.expr is not None


POLICY_NAMES = {0: "none", 1: "slack", 2: "clip", 3: "backup"}


def _log_unit(log: str, h_units: dict[str, str]) -> str:
    """Unit of a logged barrier value ``<barrier>.h`` / ``.psi<i>`` / ``.Lf<i>h`` from the unit of ``h``."""
    import re

    barrier, _, what = log.rpartition(".")
    unit = h_units.get(barrier, "")
    if not unit:
        return ""
    if what == "h":
        return unit
    m = re.fullmatch(r"(?:psi|Lf)(\d+)h?", what)
    if m:
        k = int(m.group(1))
        if "/" in unit:
            return ""  # a compound unit: not extended (left unitless rather than wrong)
        return f"{unit}/s" if k == 1 else f"{unit}/s{k}"
    return ""


@dataclass
class FilterResult:
    """One filter step, decoded.

    Attributes
    ----------
    u, u_nom : ndarray, shape (m,)
        Filtered and nominal command.
    delta : ndarray, shape (n_clf,)
        CLF slacks.
    status : Status
    active : tuple of str
        Names of the active constraints (rows and bounds).
    active_mask : int
        Bit ``i`` set when constraint ``i`` of :attr:`SafetyFilter.constraint_names` is active.
    policy : str
        ``"none"``, ``"slack"``, ``"clip"`` or ``"backup"``.
    solve_time : float
        Seconds spent in the step.
    slack : float
        Largest CBF row violation ``max(0, b - a.u)`` of the returned command (row units).
    logs, margins, power : dict of str to float
        Logged values (``"<barrier>.h"``, ...), row margins ``a.u - b``
        (``>= 0`` when satisfied), injected powers of energy barriers.
    """

    u: np.ndarray
    u_nom: np.ndarray
    delta: np.ndarray
    status: Status
    active: tuple[str, ...]
    active_mask: int
    policy: str
    solve_time: float
    slack: float
    logs: dict
    margins: dict
    power: dict


class SafetyFilter:
    """A CBF / HOCBF / CLF-CBF quadratic-program safety filter.

    Parameters
    ----------
    model : DesignModel
        Control-affine design model.
    barriers : Barrier or sequence of Barrier
        Safety constraints (any :mod:`testbed.barriers` type, CLFs allowed too).
    clf : CLF or sequence of CLF, optional
        Control Lyapunov rows with slack (CLF-CBF-QP).
    weight : float, sequence or ndarray
        ``H``: scalar, ``m`` diagonal values, or an ``m x m`` SPD matrix.
    backend : {"auto", "closed_form", "active_set", "clarabel", "priority"} or Backend
        ``"auto"``: the tiered projection of :mod:`testbed.filters.priority` when a barrier has a
        nonzero ``priority`` (one input, no CLF), else the closed form when it is exact, else the
        active-set enumeration when small enough, else clarabel.
    policy : InfeasibilityPolicy, optional
        Default :class:`Slack` with penalty ``1e4``.
    compiled : {"auto", True, False}
        ``True``: build the C engine or raise; ``"auto"``: build it when the
        backend is compilable and a compiler works, otherwise fall back to
        Python with a warning; ``False``: Python only.
    u_min, u_max : array_like, optional
        Override the model's input bounds.
    name : str
    h_units : dict of str to str, optional
        Unit of each barrier's ``h`` by barrier name (outputs ``<barrier>.h`` carry it, ``<barrier>.psi<i>`` and
        ``<barrier>.Lf<i>h`` carry it per second to the ``i``: ``"m"``, ``"m/s"``, ``"m/s2"``).

    Attributes
    ----------
    engine : str
        ``"c"`` or ``"python"``.
    engine_reason : str
        Why the Python engine is used ("" for the C engine).
    input_names, output_names, output_units : list of str
        Layout of :meth:`step` (inputs: states, measured parameters, ``<u>_nom``).
    tunable_names, tunable_units : list of str
        Parameters changeable between steps with :meth:`set_tunables` (and, in an exported FMU, with
        ``fmiSetReal``): the design model's tunable parameters (:meth:`DesignModel.with_parameters`),
        ``weight.<u>`` (diagonal of ``H`` when it is diagonal), ``<clf>.penalty``, the finite input
        bounds ``<u>_min`` / ``<u>_max`` and ``slack_penalty`` (Slack policy).  The generated C step
        reads them at run time, so changing them recompiles nothing.
    tunable_values : ndarray
        Their current values.
    definition : dict
        The barrier objects, weight, backend, policy and bounds the filter was built from.
    constraint_names : list of str
        Bit order of the active-set mask.
    counts : dict
        Steps per status name and per applied policy, for :meth:`solve` and
        :meth:`step` calls (the block counts simulation steps itself).
    """

    def __init__(
        self,
        model: DesignModel,
        barriers: Barrier | Sequence[Barrier],
        *,
        clf: Barrier | Sequence[Barrier] | None = None,
        weight=1.0,
        backend: str | Backend = "auto",
        policy: InfeasibilityPolicy | None = None,
        compiled: bool | str = "auto",
        u_min=None,
        u_max=None,
        name: str = "filter",
        h_units: dict[str, str] | None = None,
    ) -> None:
        self.model, self.name = model, name
        self.h_units = dict(h_units or {})
        barriers = [barriers] if isinstance(barriers, Barrier) else list(barriers)
        clfs = [] if clf is None else ([clf] if isinstance(clf, Barrier) else list(clf))
        built = [b.build(model) for b in barriers]
        cbfs = [b for b in built if not b.slack]
        clfs_built = [b for b in built if b.slack] + [c.build(model) for c in clfs]
        for c in clfs_built:
            if not c.slack:
                raise ConfigurationError(f"filter {name!r}: {c.name!r} was given as a CLF but is a {c.kind}")
        names = [b.name for b in cbfs + clfs_built]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"filter {name!r}: barrier names must be unique, got {names}")
        if not cbfs and not clfs_built:
            raise ConfigurationError(f"filter {name!r}: no barriers given")
        self.barriers: list[BuiltBarrier] = cbfs + clfs_built
        self.policy = policy if policy is not None else Slack()
        if not isinstance(self.policy, InfeasibilityPolicy):
            raise ConfigurationError(f"filter {name!r}: policy must be Slack, ClipNominal or Backup")
        m = model.m
        nd = len(clfs_built)
        nz = m + nd
        u_lo = np.array(model.u_min if u_min is None else np.broadcast_to(np.asarray(u_min, float), (m,)), float)
        u_hi = np.array(model.u_max if u_max is None else np.broadcast_to(np.asarray(u_max, float), (m,)), float)
        if np.any(u_lo > u_hi):
            raise ConfigurationError(f"filter {name!r}: u_min {u_lo} exceeds u_max {u_hi}")
        self.u_min, self.u_max = u_lo, u_hi
        #: what the filter was built from (the exporter rebuilds it with tunable gains from this)
        self.definition = {"barriers": barriers, "clf": clfs, "weight": weight, "backend": backend,
                           "policy": self.policy, "u_min": u_min, "u_max": u_max, "h_units": self.h_units}

        # -- rows: G z >= b with z = (u, delta)
        row_names, g_rows, b_rows, slack_col = [], [], [], []
        for bb in cbfs + clfs_built:
            for r in range(bb.rows):
                row_names.append(bb.name if bb.rows == 1 else f"{bb.name}[{r}]")
                e = ca.SX.zeros(1, nd)
                if bb.slack:
                    e[0, clfs_built.index(bb)] = 1.0
                g_rows.append(ca.horzcat(bb.A[r, :], e))
                b_rows.append(bb.b[r])
                slack_col.append(m + clfs_built.index(bb) if bb.slack else -1)
        self.n_cbf = sum(b.rows for b in cbfs)
        # priorities of the CBF rows (a barrier's ``priority`` attribute, 0 = hard; see filters.priority)
        prio = {b.name: int(getattr(b, "priority", 0) or 0) for b in barriers}
        self.row_tiers = [prio.get(bb.name, 0) for bb in cbfs for _ in range(bb.rows)]
        G = ca.vertcat(*g_rows)
        bvec = ca.vertcat(*b_rows)
        log_names, logs = [], []
        for bb in self.barriers:
            for ln, k in zip(bb.log_names, range(bb.logs.numel())):
                log_names.append(f"{bb.name}.{ln}")
                logs.append(bb.logs[k])
        pow_names, vels = [], []
        for bb in self.barriers:
            if bb.velocity is not None:
                pow_names.append(f"{bb.name}.power")
                vels.append(bb.velocity.T)
        self.log_names, self.pow_names = log_names, pow_names
        raw = ca.vertcat(ca.vec(G.T), bvec, *(logs or [ca.SX(0, 1)]), *[ca.vec(v.T) for v in vels])
        ports, tun = model.port_params, model.tunable_params
        self._p_port = ca.vertcat(*[model.p[i] for i in ports]) if ports else ca.SX(0, 1)
        self._p_tun = ca.vertcat(*[model.p[i] for i in tun]) if tun else ca.SX(0, 1)
        # one common-subexpression pass over every row and logged value: barriers on one quantity (alpha_max
        # and alpha_min, say) share their Lie derivatives, which the separate builds computed twice
        self.rows_function = ca.Function("tbf_rows", [model.x, self._p_port, self._p_tun],
                                         [ca.cse(ca.densify(model.resolve(raw)))],
                                         ["x", "p", "theta"], ["raw"])
        self._G_expr, self._b_expr = G, bvec
        self.backup_function = None
        if isinstance(self.policy, Backup) and self.policy.symbolic:
            ub = ca.densify(ca.vertcat(ca.SX(self.policy.expr(model))))
            if ub.numel() != m:
                raise ConfigurationError(f"filter {name!r}: the backup expression has {ub.numel()} entries, the model "
                                         f"{m} inputs")
            self.backup_function = ca.Function("tbf_backup", [model.x, self._p_port, self._p_tun],
                                               [ca.reshape(ub, m, 1)], ["x", "p", "theta"], ["u"])
        self.struct = QPStructure.build(m, row_names, self.n_cbf, slack_col, weight,
                                        [c.penalty for c in clfs_built], u_lo, u_hi, model.input_names)
        st = self.struct
        self.constraint_names = st.constraint_names
        self._nr, self._nz, self._nlog, self._npow = st.nr, nz, len(logs), len(vels)
        self._row_names, self._slack_col = row_names, slack_col
        self._setup_tunables(clfs_built)

        # -- backend
        support = None
        if st.nr == 1:
            support = [j for j in range(m) if not ca.simplify(G[0, j]).is_zero()]
        self.backend = self._make_backend(backend, support)
        self.backend.prepare(st)
        self._aug_backend = None
        if isinstance(self.policy, Slack) and self.n_cbf and not isinstance(self.backend, PriorityBackend):
            self._aug_backend = self.backend if isinstance(self.backend, ClarabelBackend) else ActiveSetBackend()
            self._aug_backend.prepare(st)

        # -- I/O layout
        self.param_port_names = [model.param_names[i] for i in ports]
        self.param_port_values = np.array([model.param_values[i] for i in ports], float)
        self.input_names = list(model.state_names) + self.param_port_names + [f"{u}_nom" for u in model.input_names]
        self.input_units = list(model.state_units) + [model.param_units[i] for i in ports] + list(model.input_units)
        outs = [(u, un) for u, un in zip(model.input_names, model.input_units)]
        outs += [(f"{u}_nom", un) for u, un in zip(model.input_names, model.input_units)]
        outs += [(f"{c.name}.delta", "") for c in clfs_built]
        outs += [("status", ""), ("active_set", ""), ("n_active", ""), ("policy", ""), ("solve_time", "s"),
                 ("slack", "")]
        outs += [(n, _log_unit(n, self.h_units)) for n in log_names]
        outs += [(f"{r}.margin", "") for r in row_names]
        outs += [(n, "") for n in pow_names]
        outs += [("clip", "")]
        self.has_tiers = isinstance(self.backend, PriorityBackend)
        if self.has_tiers:
            outs += [("relaxed", "")]  # bit mask of the tiers given up (filters.priority)
        self.output_names = [o[0] for o in outs]
        self.output_units = [o[1] for o in outs]
        self.n_in, self.n_out = len(self.input_names), len(self.output_names)
        o = 2 * m + nd
        self.idx = {"u": 0, "u_nom": m, "delta": 2 * m, "status": o, "active_set": o + 1, "n_active": o + 2,
                    "policy": o + 3, "solve_time": o + 4, "slack": o + 5, "logs": o + 6,
                    "margins": o + 6 + self._nlog, "power": o + 6 + self._nlog + st.nr,
                    "clip": o + 6 + self._nlog + st.nr + self._npow}
        if self.has_tiers:
            self.idx["relaxed"] = self.idx["clip"] + 1
        self._cnt = [0, 0, 0, 0]
        self._pcnt = [0, 0, 0, 0]

        # -- engine
        self.engine, self.engine_reason, self.compiled_step = "python", "", None
        if compiled not in (True, False, "auto"):
            raise ConfigurationError(f"filter {name!r}: compiled must be True, False or 'auto', got {compiled!r}")
        if compiled:
            if not self.backend.compilable:
                reason = f"the {self.backend.name} backend runs in Python only"
                if compiled is True:
                    raise ConfigurationError(f"filter {name!r}: compiled=True but {reason}")
                self.engine_reason = reason
            else:
                try:
                    self.compiled_step = self._compile()
                    self.engine = "c"
                except CompileError as exc:
                    if compiled is True:
                        raise
                    self.engine_reason = f"C engine unavailable: {exc}"
                    warnings.warn(f"filter {name!r} runs on the Python path: {exc}", RuntimeWarning,
                                  stacklevel=2)
        else:
            self.engine_reason = "compiled=False"
        self._step = self._make_step()

    # -- construction helpers -------------------------------------------------------
    def _make_backend(self, backend, support) -> Backend:
        st = self.struct
        if isinstance(backend, Backend):
            b = backend
        elif backend == "closed_form":
            b = ClosedFormBackend()
        elif backend == "active_set":
            b = ActiveSetBackend()
        elif backend == "clarabel":
            b = ClarabelBackend()
        elif backend == "priority":
            b = PriorityBackend()
        elif backend == "auto":
            if any(self.row_tiers) and PriorityBackend.eligibility(st) is None:
                b = PriorityBackend()
            elif ClosedFormBackend.eligibility(st, support) is None:
                b = ClosedFormBackend()
            elif st.nc <= _MAX_ENUM_CONSTRAINTS and st.nz <= 8 and math.comb(st.nc, min(st.nz, st.nc)) < 20_000:
                b = ActiveSetBackend()
            else:
                b = ClarabelBackend()
        else:
            raise ConfigurationError(
                f"filter {self.name!r}: backend must be 'auto', 'closed_form', 'active_set', 'clarabel', 'priority' "
                f"or a Backend, got {backend!r}"
            )
        if isinstance(b, ClosedFormBackend):
            b.row_support = support
        if isinstance(b, PriorityBackend):
            b.row_tier = list(self.row_tiers)
        if isinstance(b, ActiveSetBackend) and st.nc > _MAX_ENUM_CONSTRAINTS:
            raise ConfigurationError(f"filter {self.name!r}: {st.nc} constraints exceed the active-set "
                                     f"limit of {_MAX_ENUM_CONSTRAINTS}; use backend='clarabel'")
        return b

    def _compile(self) -> CompiledStep:
        src = self.c_source_text()
        self.c_source = src
        path = compile_source(src)
        cs = CompiledStep(path, self.n_in, self.n_out, 2, len(self.tunable_names), self._n_dat)
        self._write_theta(cs)
        return cs

    def c_spec(self) -> dict:
        """Sizes, constants and layout of the generated C step (:func:`testbed.filters.codegen.generate_source`)."""
        st = self.struct
        model = self.model
        cf = isinstance(self.backend, ClosedFormBackend)
        pb = isinstance(self.backend, PriorityBackend)
        cf_mode = {"free": 0, "interval": 1, "separable": 2}[self.backend.mode] if cf else 0
        excl = st.exclusive_pairs()
        slack_policy = isinstance(self.policy, Slack) and self.n_cbf > 0
        mem = self.n_in + self.n_out
        return {
            "nx": model.n, "np": len(self.param_port_names), "nu": model.m, "nd": st.nd, "nr": st.nr,
            "ncbf": self.n_cbf, "nb": st.nb, "nlog": self._nlog, "npow": self._npow,
            "backend": 0 if cf else (2 if pb else 1), "tiers": self.row_tiers if pb else [],
            "cf_mode": cf_mode, "cf_var": getattr(self.backend, "var", 0) if cf else 0,
            "policy": 1 if slack_policy else (3 if isinstance(self.policy, Backup) else 2),
            "nthm": self._n_tun_model, "ntw": len(self._tw_idx), "tw_idx": self._tw_idx, "H0": self._H0,
            "pos": self._tun_positive, "theta0": list(self.tunable_values), "has_rho": self._has_rho,
            "bound_sign": st.bound_sign, "bound_var": st.bound_var, "slack_col": [max(c, 0) for c in st.slack_col],
            "sub": [] if cf or pb else subsets_table(st.nc, st.nz, excl),
            "sub_aug": subsets_table(st.nc, st.nz + self.n_cbf, excl) if slack_policy and not pb else [],
            "out_off": self.n_in, "mem_off": mem, "par_off": mem + 2, "dat_off": mem + 2 + len(self.tunable_names),
        }

    def c_source_text(self) -> str:
        """The complete C source of this filter's step (casadi rows + ``csrc/tb_qp.c``)."""
        return generate_source(self.rows_function, self.c_spec(), backup=self.backup_function)

    def c_form(self, *, step_size: float | None = None, tunable: bool = True):
        """The :class:`~testbed.native.cform.CForm` of this filter (:mod:`testbed.filters.cform`)."""
        from testbed.filters.cform import safety_filter_form

        return safety_filter_form(self, tunable=tunable)

    def describe_rows(self) -> str:
        """Barriers, backend and policy in one line (no engine)."""
        kinds = ", ".join(f"{b.name} ({b.kind}, r={b.relative_degree})" for b in self.barriers)
        return f"{kinds}; backend {self.backend.name}, policy {self.policy.name}"

    # -- tunable parameters -----------------------------------------------------------
    def _setup_tunables(self, clfs_built) -> None:
        model, st = self.model, self.struct
        m = model.m
        tun = model.tunable_params
        names = [model.param_names[i] for i in tun]
        values = [float(model.param_values[i]) for i in tun]
        units = [model.param_units[i] for i in tun]
        positive = [model.param_names[i] in model.positive for i in tun]
        self._n_tun_model = len(tun)
        H = st.H
        diag_w = bool(np.allclose(H[:m, :m], np.diag(np.diag(H[:m, :m])), rtol=0, atol=0))
        self._tw_idx = ([j for j in range(m)] if diag_w else []) + [m + i for i in range(st.nd)]
        for j in self._tw_idx:
            if j < m:
                names.append(f"weight.{model.input_names[j]}")
                units.append("")
            else:
                names.append(f"{clfs_built[j - m].name}.penalty")
                units.append("")
            values.append(float(H[j, j]))
            positive.append(True)
        names += list(st.bound_names)
        values += [float(v) for v in st.bound_val]
        units += [model.input_units[j] for j in st.bound_var]
        positive += [False] * st.nb
        self._has_rho = isinstance(self.policy, Slack) and self.n_cbf > 0
        if self._has_rho:
            names.append("slack_penalty")
            values.append(self.policy.penalty)
            units.append("")
            positive.append(True)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ConfigurationError(f"filter {self.name!r}: tunable parameter names {dup} are not unique")
        self.tunable_names, self.tunable_units = names, units
        self.tunable_values = np.array(values, float)
        self._tun_positive = positive
        self._H0 = H.copy()
        self._theta_model = self.tunable_values[: self._n_tun_model].copy()
        self._penalties = [float(H[m + i, m + i]) for i in range(st.nd)]
        self._W = H[:m, :m].copy()
        self._n_dat = st.nz * st.nz + st.nb * st.nz + st.nb + 2 * m + 2

    def _write_theta(self, cs: CompiledStep) -> None:
        cs.io[cs.par_off:cs.par_off + len(self.tunable_names)] = list(self.tunable_values)
        rc = cs.prepare()
        if rc != 0:
            raise ConfigurationError(f"filter {self.name!r}: {self.prepare_message(rc)}")

    def prepare_message(self, rc: int) -> str:
        """Text for a nonzero return code of the C function ``tb_filter_prepare``."""
        if rc > 0:
            k = rc - 1
            return (f"tunable parameter {self.tunable_names[k]!r} = {self.tunable_values[k]!r} must be finite"
                    + (" and positive" if self._tun_positive[k] else ""))
        if rc == -1:
            return "the cost matrix H is not positive definite"
        j = -rc - 2
        return f"input {self.model.input_names[j]!r} has its lower bound above its upper bound"

    def set_tunables(self, values: dict | None = None, **kw: float) -> None:
        """Change tunable parameters (class-K gains, limits, weights, input bounds, slack penalty).

        Parameters
        ----------
        values, **kw : float
            By name of :attr:`tunable_names`.  Blocks built from this filter pick the values up at
            their next :meth:`~testbed.filters.SafetyFilterBlock.initialize`.

        Raises
        ------
        ConfigurationError
            On an unknown name, a non-finite value, a non-positive gain or weight, or crossed bounds
            (the filter is left unchanged).
        """
        new = dict(values or {}, **kw)
        idx = {n: i for i, n in enumerate(self.tunable_names)}
        unknown = sorted(set(new) - set(idx))
        if unknown:
            raise ConfigurationError(f"filter {self.name!r}: unknown tunable parameters {unknown}; tunable are "
                                     f"{self.tunable_names}")
        vals = self.tunable_values.copy()
        for n, v in new.items():
            vals[idx[n]] = float(v)
        for k, v in enumerate(vals):
            if not np.isfinite(v) or (self._tun_positive[k] and not v > 0):
                raise ConfigurationError(f"filter {self.name!r}: tunable parameter {self.tunable_names[k]!r} = {v!r}"
                                         f" must be finite" + (" and positive" if self._tun_positive[k] else ""))
        m, st = self.model.m, self.struct
        o = self._n_tun_model
        H = self._H0.copy()
        for k, j in enumerate(self._tw_idx):
            H[j, j] = vals[o + k]
        o += len(self._tw_idx)
        u_lo, u_hi = self.u_min.copy(), self.u_max.copy()
        for k in range(st.nb):
            (u_lo if st.bound_sign[k] > 0 else u_hi)[st.bound_var[k]] = vals[o + k]
        if np.any(u_lo > u_hi):
            j = int(np.flatnonzero(u_lo > u_hi)[0])
            raise ConfigurationError(f"filter {self.name!r}: input {self.model.input_names[j]!r} would have its "
                                     f"lower bound {u_lo[j]} above its upper bound {u_hi[j]}")
        new_struct = QPStructure.build(m, self._row_names, self.n_cbf, self._slack_col, H[:m, :m],
                                       [H[m + i, m + i] for i in range(st.nd)], u_lo, u_hi, self.model.input_names)
        self.tunable_values = vals
        self._theta_model = vals[: self._n_tun_model].copy()
        self.u_min, self.u_max = u_lo, u_hi
        self.struct = new_struct
        self.backend.prepare(new_struct)
        if self._aug_backend is not None:
            self._aug_backend.prepare(new_struct)
        if self._has_rho:
            self.policy.penalty = float(vals[-1])
        if self.compiled_step is not None:
            self._write_theta(self.compiled_step)

    def tunables(self) -> dict[str, float]:
        """Current values of the tunable parameters by name."""
        return dict(zip(self.tunable_names, (float(v) for v in self.tunable_values)))

    # -- Python engine ----------------------------------------------------------------
    def _raw(self, x, p):
        raw = np.array(self.rows_function(x, p, self._theta_model), float).ravel()
        nr, nz = self._nr, self._nz
        G = raw[: nr * nz].reshape(nr, nz)
        b = raw[nr * nz: nr * nz + nr]
        o = nr * nz + nr
        logs = raw[o: o + self._nlog]
        vel = raw[o + self._nlog:].reshape(self._npow, self.model.m)
        return G, b, logs, vel

    def _signals(self, G, b, logs, vel, u_nom, z, status, policy, active, clip=0.0) -> list[float]:
        m = self.model.m
        margins = G @ z - b
        slack = max(0.0, float(-margins[: self.n_cbf].min())) if self.n_cbf else 0.0
        mask = 0
        for i in active:
            mask |= 1 << int(i)
        power = vel @ (z[:m] - u_nom) if self._npow else np.zeros(0)
        return (list(z[:m]) + list(u_nom) + list(z[m:]) +
                [float(status), float(mask), float(len(active)), float(policy), 0.0, slack] +
                list(logs) + list(margins) + list(power) + [clip] + ([0.0] if self.has_tiers else []))

    def _clip(self, z: np.ndarray) -> float:
        """Clip the command part of ``z`` to the hard input bounds in place; the largest move."""
        m = self.model.m
        c = np.clip(z[:m], self.u_min, self.u_max)
        moved = float(np.max(np.abs(c - z[:m]))) if m else 0.0
        z[:m] = c
        return moved

    def _z_clip(self, G, b, u_nom) -> np.ndarray:
        m, st = self.model.m, self.struct
        z = np.zeros(st.nz)
        z[:m] = np.clip(u_nom, self.u_min, self.u_max)
        for r in range(self.n_cbf, st.nr):
            s = b[r] - G[r, :m] @ z[:m]
            if np.isfinite(s):
                z[st.slack_col[r]] = s
        return z

    def python_step(self, inputs: Sequence[float]) -> list[float]:
        """One step on the Python path; ``inputs`` and the result follow :attr:`input_names` / :attr:`output_names`."""
        t0 = time.perf_counter()
        model, st = self.model, self.struct
        n, k, m = model.n, len(self.param_port_names), model.m
        vals = np.asarray(inputs, float)
        x, p, u_nom = vals[:n], vals[n:n + k], vals[n + k:n + k + m]
        G, b, logs, vel = self._raw(x, p)
        z_star = np.concatenate([u_nom, np.zeros(st.nd)])
        C, d, valid = st.normal_form(G, b, z_star)
        active: list[int] = []
        policy = 0
        y = None
        if not (np.all(np.isfinite(C)) and np.all(np.isfinite(d))):
            status = Status.SOLVER_FAILURE
        elif np.any(~valid & (d > PRIMAL_TOL)):
            status = Status.INFEASIBLE
        elif not np.any(valid & (d > PRIMAL_TOL)):
            status = Status.INACTIVE
        else:
            status, y, active = _scaled_solve(self.backend, C, d, valid)
        if status == Status.INACTIVE:
            z = z_star
        elif status == Status.ACTIVE:
            z = z_star + st.D @ y
        else:
            z = None
            if status == Status.INFEASIBLE and self.has_tiers and isinstance(self.policy, Slack) and y is not None:
                z = z_star + st.D @ y  # the hard tier relaxed by the tiered projection itself
                policy = 1
            elif status == Status.INFEASIBLE and self._aug_backend is not None:
                Ca, da, va = augment_for_slack(C, d, valid, self.n_cbf, self.policy.penalty)
                s2, ya, act2 = _scaled_solve(self._aug_backend, Ca, da, va)
                if s2 == Status.ACTIVE:
                    z = z_star + st.D @ ya[: st.nz]
                    policy, active = 1, act2
            if z is None:
                active = []
                policy = 3 if isinstance(self.policy, Backup) else 2
                z = self._z_clip(G, b, u_nom)
                if policy == 3:
                    if self.backup_function is not None:
                        z[:m] = np.array(self.backup_function(x, p, self._theta_model), float).reshape(m)
                    else:
                        z[:m] = np.asarray(self.policy.controller(x, p, u_nom), float).reshape(m)
                    z = self._backup_slacks(G, b, z)
        moved = self._clip(z)
        if policy == 3:
            z = self._backup_slacks(G, b, z)  # the CLF rows of the command actually applied
        out = self._signals(G, b, logs, vel, u_nom, z, int(status), policy, active, moved)
        if self.has_tiers:
            out[-1] = float(self.backend.relaxed) if status in (Status.ACTIVE, Status.INFEASIBLE) else 0.0
        out[self.idx["solve_time"]] = time.perf_counter() - t0
        return out

    def signals_for(self, inputs: Sequence[float], u: Sequence[float], *, status: int = 0,
                    policy: int = 0) -> list[float]:
        """Step outputs for a command ``u`` (m,) chosen by someone else (a bypass, a backup), Python path.

        The margins, slack and CLF slacks are those of ``u``; the active set is empty; ``status`` and
        ``policy`` are reported as given.
        """
        model, st = self.model, self.struct
        n, k, m = model.n, len(self.param_port_names), model.m
        vals = np.asarray(inputs, float)
        x, p, u_nom = vals[:n], vals[n:n + k], vals[n + k:n + k + m]
        G, b, logs, vel = self._raw(x, p)
        z = np.zeros(st.nz)
        z[:m] = np.asarray(u, float).reshape(m)
        z = self._backup_slacks(G, b, z)
        return self._signals(G, b, logs, vel, u_nom, z, int(status), int(policy), [])

    def _backup_slacks(self, G, b, z):
        st, m = self.struct, self.model.m
        for r in range(self.n_cbf, st.nr):
            s = b[r] - G[r, :m] @ z[:m]
            if np.isfinite(s):
                z[st.slack_col[r]] = s
        return z

    # -- public per-step API ------------------------------------------------------------
    def step(self, inputs: Sequence[float]) -> list[float]:
        """One step on the active engine; inputs/outputs as :attr:`input_names` / :attr:`output_names`.

        Counts the outcome in :attr:`counts`.  On the C engine a backup
        controller (policy 3) is called here, in Python.  (Replaced at
        construction by a closure with everything prebound.)
        """
        return self._step(inputs)

    def _make_step(self):
        st_i, pol_i, n_out = self.idx["status"], self.idx["policy"], self.n_out
        cnt, pcnt = self._cnt, self._pcnt
        if self.compiled_step is None:
            python_step = self.python_step

            def step_py(inputs):
                out = python_step(inputs)
                cnt[int(out[st_i])] += 1
                pol = int(out[pol_i])
                if pol:
                    pcnt[pol] += 1
                return out
            return step_py
        cs = self.compiled_step
        io, o, run = cs.io, cs.out_off, cs.stepper()
        backup = self._apply_backup_c
        if self.backup_function is not None:
            def step_c_symbolic(inputs):  # the backup law runs inside the C step
                out = run(inputs)
                pol = out[pol_i]
                if pol:
                    pcnt[int(pol)] += 1
                cnt[int(out[st_i])] += 1
                return out
            return step_c_symbolic

        def step_c(inputs):
            out = run(inputs)
            pol = out[pol_i]
            if pol:
                if pol == 3.0:
                    backup(io)
                    out = io[o:o + n_out]
                pcnt[int(pol)] += 1
            cnt[int(out[st_i])] += 1
            return out
        return step_c

    def _apply_backup_c(self, io) -> None:
        n, k, m = self.model.n, len(self.param_port_names), self.model.m
        vals = np.array(io[0:self.n_in])
        u = np.asarray(self.policy.controller(vals[:n], vals[n:n + k], vals[n + k:n + k + m]), float).reshape(m)
        o = self.compiled_step.out_off
        io[o:o + m] = list(u)
        self.compiled_step._lib.tb_filter_resignal(io)

    def _count(self, out) -> None:
        self._cnt[int(out[self.idx["status"]])] += 1
        pol = int(out[self.idx["policy"]])
        if pol:
            self._pcnt[pol] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Calls of :meth:`step` / :meth:`solve` per status and per applied policy."""
        out = {Status(i).name.lower(): c for i, c in enumerate(self._cnt)}
        out.update({f"policy_{POLICY_NAMES[i]}": self._pcnt[i] for i in (1, 2, 3)})
        return out

    def inputs(self, x, u_nom, p=None) -> list[float]:
        """Pack ``x`` (n,), ``u_nom`` (m,), ``p`` (k,; default the model's values) into a step input list."""
        model = self.model
        x = np.atleast_1d(np.asarray(x, float)).ravel()
        u_nom = np.atleast_1d(np.asarray(u_nom, float)).ravel()
        k = len(self.param_port_names)
        p = self.param_port_values if p is None else np.atleast_1d(np.asarray(p, float)).ravel()
        if x.size != model.n or u_nom.size != model.m or p.size != k:
            raise ConfigurationError(
                f"filter {self.name!r}: expected x ({model.n}), u_nom ({model.m}), measured parameters "
                f"{self.param_port_names} ({k}); got {x.size}, {u_nom.size}, {p.size}"
            )
        return list(x) + list(p) + list(u_nom)

    def solve(self, x, u_nom, p=None, *, engine: str | None = None) -> FilterResult:
        """Filter one command and decode the result (convenient, not the fast path).

        Parameters
        ----------
        x : array_like, shape (n,)
        u_nom : array_like, shape (m,)
        p : array_like, shape (k,), optional
        engine : {"c", "python"}, optional
            Force an engine (default: the active one).
        """
        vals = self.inputs(x, u_nom, p)
        if engine == "python" or (engine is None and self.compiled_step is None):
            out = self.python_step(vals)
            self._count(out)
        elif engine in ("c", None):
            if self.compiled_step is None:
                raise ConfigurationError(f"filter {self.name!r} has no C engine ({self.engine_reason})")
            out = self.step(vals)
        else:
            raise ConfigurationError(f"engine must be 'c' or 'python', got {engine!r}")
        return self.decode(out)

    def decode(self, out: Sequence[float]) -> FilterResult:
        """Turn a step output list into a :class:`FilterResult`."""
        m, ix = self.model.m, self.idx
        mask = int(out[ix["active_set"]])
        names = self.constraint_names
        lg = ix["logs"]
        mg = ix["margins"]
        pw = ix["power"]
        return FilterResult(
            u=np.array(out[0:m]), u_nom=np.array(out[m:2 * m]), delta=np.array(out[2 * m:ix["status"]]),
            status=Status(int(out[ix["status"]])),
            active=tuple(names[i] for i in range(len(names)) if mask >> i & 1), active_mask=mask,
            policy=POLICY_NAMES[int(out[ix["policy"]])], solve_time=float(out[ix["solve_time"]]),
            slack=float(out[ix["slack"]]),
            logs={n: float(out[lg + i]) for i, n in enumerate(self.log_names)},
            margins={n: float(out[mg + i]) for i, n in enumerate(self.struct.row_names)},
            power={n: float(out[pw + i]) for i, n in enumerate(self.pow_names)},
        )

    # -- structure for blocks ---------------------------------------------------------
    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        """Which inputs each output depends on at the same instant (structural, from casadi sparsity)."""
        model = self.model
        n, k, m = model.n, len(self.param_port_names), model.m
        everything = tuple(range(self.n_in))
        xp = ca.vertcat(model.x, self._p_port)
        deps = {j: everything for j in range(self.n_out)}
        for j in range(m):
            deps[self.idx["u_nom"] + j] = (n + k + j,)
        logs = [model.resolve(bb.logs[i]) for bb in self.barriers for i in range(bb.logs.numel())]
        for i, e in enumerate(logs):
            sp = ca.jacobian(e, xp).sparsity()
            deps[self.idx["logs"] + i] = tuple(sorted(set(sp.get_col())))
        return deps

    def reset_counts(self) -> None:
        self._cnt[:] = [0, 0, 0, 0]
        self._pcnt[:] = [0, 0, 0, 0]

    def describe(self) -> str:
        kinds = ", ".join(f"{b.name} ({b.kind}, r={b.relative_degree})" for b in self.barriers)
        return (f"SafetyFilter {self.name!r} on {self.model.name!r}: {kinds}; backend {self.backend.name}, "
                f"policy {self.policy.name}, engine {self.engine}")
