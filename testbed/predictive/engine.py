"""The per-step engine shared by the predictive filters: Python reference and one compiled C call.

A predictive filter step is: evaluate the reference command ``u_ref(x)`` and
the seed ``S0(x)``, roll the design model's closed loop out with forward
sensitivities (:class:`~testbed.predictive.sensitivity.Rollout`), reduce the
samples to one barrier value and its derivative, form ONE affine row
``a . u >= b`` and solve the box-constrained QP
(:func:`~testbed.predictive.sensitivity.box_row_qp`).  Two modes:

* ``"escape"`` (prediction-based CBF, :mod:`testbed.predictive.pbcbf`):
  ``a = grad h_P . G(x)``, ``b = a . u0(x) - alpha h_P`` (Mesbah et al.,
  eq. 13); infeasible rows fall back to the escape command ``u0`` (policy 3);
* ``"nominal"`` (predictive CBF, :mod:`testbed.predictive.pcbf`):
  ``H = h(tau_1) + m(R - t)``, ``m(lambda) = gamma lambda^p``, ``a = L_g H``,
  ``b = -alpha H - L_f H``
  (Breeden and Panagou, "Encoding the Predictive CBF"); infeasible rows
  (possible only with input bounds) return the box point that maximises
  ``a . u`` (policy 4).

Calling casadi from Python costs about 35 us per call and a rollout makes
hundreds of them, so the fast path generates the casadi functions to C
(:class:`casadi.CodeGenerator`), appends ``csrc/tb_pred.c`` (loop,
reduction, QP) with the filter's constants, compiles it with the filter
helper's cached compiler (:func:`testbed.filters.codegen.compile_source`)
and calls ``tbp_filter_step`` once per step through ctypes on a
preallocated buffer.  Without a C compiler the Python path is used
(``compiled="auto"``, with a warning and :attr:`PredictiveEngine.engine_reason`).

The C step runs the prediction in two passes with the same arithmetic as the
Python path: first the path and its samples without sensitivities (the
reduction needs the values at every sample), then the sensitivities from the
start only as far as the samples whose gradients the reduction reads (the
refined minimum and its neighbours; for the predictive CBF also the first
crossing).  Most of an escape path lies after its critical state, so the
second pass covers a fraction of it; the path of the second pass is the
first's to the last bit (the same expressions).  A PB-CBF given a lower
bound of ``h`` over a box (``h_lower``, :class:`~testbed.predictive.pbcbf.PBCBF`)
also skips, in the first pass, the dense samples of ``h`` in the steps
whose box (the hull of the step's Bezier control points) lies above the
minimum so far by more than a margin of ``1e-9 (1 + |h|)``: such samples
cannot be the minimum, and the second pass evaluates them where the
refinement reads them, so every output is the same as with all samples
evaluated (``TB_HBOUND`` 0 in the C source gives that variant; a test
compares the two bit for bit).

Output layout of a step (names in :attr:`PredictiveEngine.output_names`):
``u..., <u>_nom..., status, policy, h, <H>, t_crit, t_end, flag, row_b,
margin, solve_time, n_pred, a_<u>..., <x>_crit..., <u>_ref..., drift, delta, clip``
(``n_pred``: index of the last prediction sample evaluated; ``delta = <H> - h``,
the ``dh`` of Mesbah et al. eq. 7 for a PB-CBF; ``clip``: how far the final clip
to the hard input bounds moved the command, which only an escape command
``u0`` outside the bounds can make nonzero).
"""

from __future__ import annotations

import ctypes
import time
import warnings
from collections.abc import Sequence
from importlib import resources

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.filters.codegen import CompileError, compile_source
from testbed.metrics.status import FilterStatus
from testbed.predictive.sensitivity import Rollout, box_row_qp, escape_minimum, first_violation

#: policy codes of the predictive filters (0 and 3 as in :mod:`testbed.filters.filter`)
POLICY_NAMES = {0: "none", 3: "backup", 4: "max_margin"}

_MODES = {"escape": 1, "nominal": 2}


def _c_double(v: float) -> str:
    if np.isposinf(v):
        return "INFINITY"
    if np.isneginf(v):
        return "-INFINITY"
    return repr(float(v))


_CFORM_ADAPTER = """
/* ---- the C-form contract (testbed.native.cform) around the step ---- */
TB_EXPORT void tbx_reset(double* io) { (void)io; }

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) {
    (void)io;
    (void)msg;
    (void)n;
    return 0; /* the core refuses non-finite parameters at the set */
}

TB_EXPORT int tbx_eval(double* io) {
    tbp_filter_step(io);
    return 0;
}

TB_EXPORT int tbx_advance(double* io) {
    (void)io; /* no internal state: the prediction starts from the measured state at every step */
    return 0;
}
"""

_OUTPUT_TEXT = {
    "status": "0 inactive (u = u_nom), 1 active (the row changed u), 2 infeasible (see policy)",
    "policy": "what was applied: 0 the QP solution, 3 the escape (backup) command, 4 the box point that maximises "
              "the row",
    "h": "safety function at the present state (>= 0: safe)",
    "t_crit": "prediction time of the critical (least safe) state",
    "t_end": "prediction time where the escape set was reached (PB-CBF) or the first unsafe time R - t (PCBF)",
    "flag": "PB-CBF: 1 when the escape set was reached within the horizon; PCBF: 1 when the path becomes unsafe",
    "row_b": "right-hand side b of the filter row a . u >= b",
    "margin": "a . u - b of the applied command (>= 0: the row holds)",
    "solve_time": "wall-clock time of the step",
    "n_pred": "index of the last prediction sample evaluated",
    "drift": "row term without the input (a . u0 for a PB-CBF, L_f H for a PCBF)",
    "delta": "barrier minus h (the dh of Mesbah et al. eq. 7 for a PB-CBF)",
}


def _describe_output(e, o: str) -> str:
    if o == e.value_name:
        return "the predictive barrier value (>= 0: inside its safe set)"
    if o.startswith("a_"):
        return f"row coefficient of {o[2:]}"
    if o.endswith("_crit"):
        return f"{o[:-5]} at the critical predicted state"
    if o.endswith("_ref"):
        return f"reference command {o[:-4]} (the escape command of a PB-CBF)"
    if o in e.input_names:
        return f"filtered command (nominal: input {o}_nom)"
    return o


def output_units(e, state_units, input_units, h_unit: str) -> list[str]:
    """Units of :attr:`PredictiveEngine.output_names` (the block's ports)."""
    units = dict(zip(e.input_names, input_units))
    units.update({f"{s}_nom": u for s, u in zip(e.input_names, input_units)})
    units.update({f"{s}_ref": u for s, u in zip(e.input_names, input_units)})
    units.update({f"{s}_crit": u for s, u in zip(e.state_names, state_units)})
    units.update({"h": h_unit, e.value_name: h_unit, "t_crit": "s", "t_end": "s", "solve_time": "s",
                  "delta": h_unit})
    return [units.get(o, "") for o in e.output_names]


class PredictiveEngine:
    """Rollout + reduction + one-row QP, on the Python path or compiled to C.

    Parameters
    ----------
    mode : {"escape", "nominal"}
        See the module docstring.
    rollout : Rollout
        Built with name ``"tbp"``; values ``(h[, event])``, grads ``(h,)``.
        The reductions run on its samples (spacing ``dt / M``).
        Its seed must be ``G(x)`` (escape mode, ``q = m``) or ``[f(x), g(x)]``
        (nominal mode, ``q = 1 + m``).
    u_ref : casadi.SX, shape (m, 1)
        Reference command as a function of the state (escape mode: ``u0(x)``;
        nominal mode: anything, only reported).
    state_names, input_names : sequence of str
    weight : array_like, shape (m,)
        Diagonal of the QP weight ``W``.
    u_min, u_max : array_like, shape (m,)
        Box bounds (``-inf``/``inf`` for none).
    alpha : float
        Linear class-K gain of the row [1/s].
    gamma : float
        Gain of ``m(lambda) = gamma lambda^p`` (nominal mode) [h units / s^p].
    m_power : float
        ``p >= 1`` (nominal mode).
    value_name : str
        Name of the barrier output (``"h_P"`` or ``"H"``).
    compiled : {"auto", True, False}
    name : str
    param_names, param_units : sequence of str, optional
        Names and units of the rollout's parameters (:attr:`Rollout.p`, a terrain table): tunable
        parameters of the filter (:meth:`set_parameters`) and of its exported FMU.

    Attributes
    ----------
    param_values : ndarray
        The present values of the parameters.
    """

    def __init__(self, mode: str, rollout: Rollout, u_ref: ca.SX, *, state_names: Sequence[str],
                 input_names: Sequence[str], weight, u_min, u_max, alpha: float, gamma: float = 0.0,
                 m_power: float = 1.0, value_name: str = "H", compiled: bool | str = "auto",
                 name: str = "predictive", param_names=None, param_units=None) -> None:
        if mode not in _MODES:
            raise ConfigurationError(f"predictive engine {name!r}: mode must be 'escape' or 'nominal', got {mode!r}")
        self.mode, self.name, self.rollout = mode, name, rollout
        n, m = rollout.n, len(input_names)
        q_expected = m if mode == "escape" else 1 + m
        if rollout.q != q_expected:
            raise ConfigurationError(f"predictive engine {name!r}: the {mode} mode needs {q_expected} seed "
                                     f"directions, the rollout has {rollout.q}")
        if rollout.n_grads != 1 or rollout.n_values < (2 if mode == "escape" else 1):
            raise ConfigurationError(f"predictive engine {name!r}: the rollout must record h (and the escape "
                                     "event) as values and grad h . S")
        if not (alpha > 0 and np.isfinite(alpha)):
            raise ConfigurationError(f"predictive engine {name!r}: alpha must be positive, got {alpha}")
        if mode == "nominal" and not (gamma > 0 and np.isfinite(gamma)):
            raise ConfigurationError(f"predictive engine {name!r}: gamma (gain of m) must be positive, "
                                     f"got {gamma} (Breeden-Panagou assumption 4: m' > 0)")
        if not (m_power >= 1.0 and np.isfinite(m_power)):
            raise ConfigurationError(f"predictive engine {name!r}: m_power must be >= 1, got {m_power}")
        self.n, self.m = n, m
        self.state_names, self.input_names = list(state_names), list(input_names)
        self.w = np.broadcast_to(np.asarray(weight, float), (m,)).copy()
        if np.any(~(self.w > 0)):
            raise ConfigurationError(f"predictive engine {name!r}: weights must be positive, got {self.w}")
        self.u_min = np.broadcast_to(np.asarray(u_min, float), (m,)).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, float), (m,)).copy()
        if np.any(self.u_min > self.u_max):
            raise ConfigurationError(f"predictive engine {name!r}: u_min {self.u_min} exceeds u_max {self.u_max}")
        self.alpha, self.gamma, self.m_power = float(alpha), float(gamma), float(m_power)
        u_ref = ca.densify(ca.SX(u_ref))
        if u_ref.shape != (m, 1):
            raise ConfigurationError(f"predictive engine {name!r}: u_ref must have shape ({m}, 1), got {u_ref.shape}")
        self.pre_fn = ca.Function("tbp_pre", [rollout.x, rollout.p], [u_ref], ["x", "p"], ["u_ref"])
        k = rollout.p.numel()
        self.param_names = list(param_names) if param_names is not None else [f"p{i}" for i in range(k)]
        self.param_units = list(param_units) if param_units is not None else [""] * k
        if len(self.param_names) != k or len(self.param_units) != k:
            raise ConfigurationError(f"predictive engine {name!r}: {k} parameters, got names {self.param_names} "
                                     f"and units {self.param_units}")
        self.param_values = rollout.param_values.copy()
        self.n_par = k
        self.value_name = value_name
        outs = list(self.input_names) + [f"{u}_nom" for u in self.input_names]
        outs += ["status", "policy", "h", value_name, "t_crit", "t_end", "flag", "row_b", "margin", "solve_time",
                 "n_pred"]
        outs += [f"a_{u}" for u in self.input_names] + [f"{s}_crit" for s in self.state_names]
        outs += [f"{u}_ref" for u in self.input_names] + ["drift", "delta", "clip"]
        self.output_names = outs
        self.input_port_names = list(self.state_names) + [f"{u}_nom" for u in self.input_names]
        self.n_in, self.n_out = n + m, len(outs)
        self.idx = {k: outs.index(k) for k in ("status", "policy", "h", value_name, "solve_time", "margin",
                                                "t_crit", "t_end", "flag")}
        self.counts = {s.name.lower(): 0 for s in FilterStatus}
        self.engine, self.engine_reason, self.c_source, self.library = "python", "", "", None
        self._lib = None
        if compiled not in (True, False, "auto"):
            raise ConfigurationError(f"predictive engine {name!r}: compiled must be True, False or 'auto'")
        if compiled:
            try:
                self._compile()
                self.engine = "c"
            except CompileError as exc:
                if compiled is True:
                    raise
                self.engine_reason = f"C engine unavailable: {exc}"
                warnings.warn(f"predictive filter {name!r} runs on the Python path: {exc}", RuntimeWarning,
                              stacklevel=3)
        else:
            self.engine_reason = "compiled=False"

    # -- C ---------------------------------------------------------------------------------------------
    def c_source_text(self) -> str:
        """The complete C source of a step: the casadi functions generated to C, ``csrc/tb_pred.c``
        with the filter's constants, and the C-form functions (:mod:`testbed.native.cform`)."""
        from testbed.native.cform import TB_EXPORT_PREAMBLE

        ro = self.rollout
        fns = [self.pre_fn, ro.start_fn, ro.step_fn, ro.xstep_fn, ro.sstep_fn]
        names = ["tbp_pre", "tbp_start", "tbp_step", "tbp_xstep", "tbp_sstep"]
        bounded = self.mode == "escape" and ro.bstep_fn is not None
        if bounded:
            fns += [ro.bstep_fn, ro.hsub_fn]
            names += ["tbp_bstep", "tbp_hsub"]
        for f, expected in zip(fns, names):
            if f.name() != expected:
                raise ConfigurationError(f"predictive engine {self.name!r}: function {f.name()!r} must be named "
                                         f"{expected!r} (build the rollout with name='tbp')")
        cg = ca.CodeGenerator("tbp.c", {"with_header": False, "verbose": False, "casadi_real": "double",
                                        "casadi_int": "long long int"})
        for f in fns:
            cg.add(f)
        defs = {
            "NX": self.n, "NU": self.m, "NQ": ro.q, "NV": ro.n_values, "N": ro.n_steps, "M": ro.M,
            "MODE": _MODES[self.mode], "OUT": self.n_in, "PAR": self.n_in + self.n_out, "NPAR": self.n_par,
            "HBOUND": int(bounded),
            "SZ_ARG": max(f.sz_arg() for f in fns), "SZ_RES": max(f.sz_res() for f in fns),
            "SZ_IW": max(f.sz_iw() for f in fns), "SZ_W": max(f.sz_w() for f in fns),
        }
        lines = ["/* generated by testbed.predictive.engine; do not edit */\n", TB_EXPORT_PREAMBLE]
        lines += [f"#define TB_{k} {int(v)}\n" for k, v in defs.items()]
        lines += [f"#define TB_DT {ro.dt!r}\n", f"#define TB_ALPHA {self.alpha!r}\n",
                  f"#define TB_GAMMA {self.gamma!r}\n", f"#define TB_MPOW {self.m_power!r}\n"]
        lines.append(cg.dump())
        lines.append("\n")
        for nm, vals in (("tb_w", self.w), ("tb_lo", self.u_min), ("tb_hi", self.u_max)):
            lines.append(f"static const double {nm}[{self.m}] = {{{', '.join(_c_double(v) for v in vals)}}};\n")
        lines.append(resources.files("testbed.predictive").joinpath("csrc/tb_pred.c").read_text())
        lines.append(_CFORM_ADAPTER)
        return "".join(lines)

    def _compile(self) -> None:
        self.c_source = self.c_source_text()
        self.library = compile_source(self.c_source)
        lib = ctypes.PyDLL(str(self.library))
        fn = lib.tbp_filter_step
        fn.restype = ctypes.c_int
        fn.argtypes = None
        self._lib, self._call = lib, fn

    def c_form(self, *, state_units=None, input_units=None, h_unit: str = "", step_size: float | None = None):
        """The :class:`~testbed.native.cform.CForm` of this filter (inputs ``x..., <u>_nom...``; outputs
        :attr:`output_names` without the nominal echo); units as the block's ports."""
        from testbed.native.cform import CForm, CVariable

        n, m = self.n, self.m
        su = list(state_units) if state_units is not None else [""] * n
        iu = list(input_units) if input_units is not None else [""] * m
        units = output_units(self, su, iu, h_unit)
        inputs = [CVariable(s, i, u, 0.0, "state") for i, (s, u) in enumerate(zip(self.state_names, su))]
        inputs += [CVariable(f"{s}_nom", n + j, u, 0.0, "nominal command")
                   for j, (s, u) in enumerate(zip(self.input_names, iu))]
        states_only = tuple(range(n))
        dep_all = {o for o in self.input_names} | {"status", "policy", "margin", "solve_time"}
        outputs = []
        for j, (o, u) in enumerate(zip(self.output_names, units)):
            if j in range(m, 2 * m):
                continue  # the echo of the nominal command has the input's name
            deps = None if o in dep_all else states_only
            bounds = (float(self.u_min[j]), float(self.u_max[j])) if j < m else None
            outputs.append(CVariable(o, self.n_in + j, u, 0.0, _OUTPUT_TEXT.get(o, _describe_output(self, o)),
                                     deps=deps, init_deps=(), bounds=bounds,
                                     type="Int32" if o in ("status", "policy") else "Float64"))
        what = ("prediction-based CBF (escape-path rollout)" if self.mode == "escape"
                else "predictive CBF (nominal-path rollout)")
        ro = self.rollout
        o = self.n_in + self.n_out
        params = [CVariable(nm, o + i, un, float(v), "parameter of the prediction (constant along it)")
                  for i, (nm, un, v) in enumerate(zip(self.param_names, self.param_units, self.param_values))]
        for v in outputs:
            v.init_deps = tuple(range(self.n_par)) if v.deps is None or v.deps == states_only else ()
        return CForm(name=self.name, kind=f"{what} {self.name!r}: {n} states, {m} inputs, horizon "
                                          f"{ro.n_steps} x {ro.dt:g} s, {ro.M} samples per step",
                     engine="C: casadi-generated RK4 rollout with forward sensitivities, "
                            f"{'escape minimum' if self.mode == 'escape' else 'times of interest'}, one-row box QP",
                     source=self.c_source_text(), n_io=o + self.n_par + 1, h_offset=o + self.n_par,
                     inputs=inputs, parameters=params, outputs=outputs)

    def new_buffer(self):
        """A fresh ctypes buffer ``[inputs | outputs | parameters]`` for the C engine (parameters written)."""
        buf = (ctypes.c_double * (self.n_in + self.n_out + max(self.n_par, 1)))()
        o = self.n_in + self.n_out
        buf[o:o + self.n_par] = list(self.param_values)
        return buf

    def set_parameters(self, values: dict | None = None, **kw: float) -> None:
        """Change the rollout's parameters (a terrain table) by name; buffers made after this see them."""
        new = dict(values or {}, **kw)
        unknown = sorted(set(new) - set(self.param_names))
        if unknown:
            raise ConfigurationError(f"predictive filter {self.name!r}: unknown parameters {unknown}; known: "
                                     f"{self.param_names}")
        for n_, v in new.items():
            if not np.isfinite(v):
                raise ConfigurationError(f"predictive filter {self.name!r}: parameter {n_!r} = {v!r} must be finite")
            self.param_values[self.param_names.index(n_)] = float(v)

    # -- Python ----------------------------------------------------------------------------------------
    def evaluate(self, x) -> dict:
        """Prediction and reduction at ``x`` on the Python path (no QP): barrier value, row and path.

        Returns
        -------
        dict
            ``value`` (``h_P`` or ``H``), ``a`` (m,), ``drift``, ``b`` (row
            ``a . u >= b``), ``u_ref`` (m,), ``h`` (current), ``t_crit``,
            ``t_end``, ``flag``, ``k``, ``k_end``, ``x_crit`` (n,), ``path``
            (:class:`~testbed.predictive.sensitivity.RolloutResult`).
        """
        x = np.asarray(x, float).reshape(self.n)
        path = self.rollout.run(x, self.param_values)
        u_ref = np.array(self.pre_fn(x, self.param_values), float).ravel()
        h = path.values[:, 0]
        g = path.gS[:, 0, :]
        dt = self.rollout.sample_dt
        if self.mode == "escape":
            r = escape_minimum(h, path.values[:, 1], g)
            a = r.grad.copy()
            drift = float(a @ u_ref)
            value = r.h_min
            b = drift - self.alpha * value
            out = {"t_crit": (r.k + r.s) * dt, "t_end": r.k_end * dt, "flag": float(r.reached), "k": r.k,
                   "k_end": r.k_end}
        else:
            r = first_violation(h, g, dt)
            p = self.m_power
            mdot = self.gamma if p == 1.0 else self.gamma * p * r.r ** (p - 1.0)
            grad = r.grad_h + mdot * r.grad_r
            drift, a = float(grad[0]), grad[1:].copy()
            value = r.h_tau + self.gamma * r.r ** p
            b = -self.alpha * value - drift
            k_end = self.rollout.n_samples - 1
            if r.unsafe:
                back = np.flatnonzero(h[r.k:] >= 0.0)
                if back.size:
                    k_end = r.k + int(back[0])
            out = {"t_crit": r.tau, "t_end": r.r, "flag": float(r.unsafe), "k": r.k, "k_end": k_end}
        out.update(value=float(value), a=a, drift=drift, b=float(b), u_ref=u_ref, h=float(h[0]),
                   x_crit=path.X[out["k"]].copy(), path=path)
        return out

    def python_step(self, inputs: Sequence[float]) -> list[float]:
        """One step on the Python path; inputs ``x..., <u>_nom...``, outputs :attr:`output_names`."""
        t0 = time.perf_counter()
        vals = np.asarray(inputs, float)
        x, un = vals[: self.n], vals[self.n: self.n + self.m]
        ev = self.evaluate(x)
        a, b = ev["a"], ev["b"]
        status, u = box_row_qp(un, a, b, self.u_min, self.u_max, self.w)
        policy = 0
        if status == 2:
            if self.mode == "escape":
                u, policy = ev["u_ref"].copy(), 3
            else:
                policy = 4
        clipped = np.clip(u, self.u_min, self.u_max)  # hard bounds are hard: u0 need not respect them
        moved = float(np.max(np.abs(clipped - u))) if self.m else 0.0
        u = clipped
        margin = float(a @ u) - b
        out = list(u) + list(un) + [float(status), float(policy), ev["h"], ev["value"], ev["t_crit"],
                                    ev["t_end"], ev["flag"], b, margin, 0.0, float(ev["k_end"])]
        out += list(a) + list(ev["x_crit"]) + list(ev["u_ref"]) + [ev["drift"], ev["value"] - ev["h"], moved]
        out[self.idx["solve_time"]] = time.perf_counter() - t0
        return out

    # -- public --------------------------------------------------------------------------------------------
    def make_step(self, buffer=None):
        """A closure ``step(inputs) -> outputs`` on the active engine (counts statuses).

        On the C engine the closure writes into ``buffer`` (default: a new
        one) and returns a slice of it; on the Python path it returns a list.
        """
        counts = self.counts
        keys = [s.name.lower() for s in FilterStatus]
        st = self.idx["status"]
        n_in, n_out = self.n_in, self.n_out
        if self._lib is None:
            py = self.python_step

            def step_py(inputs):
                out = py(inputs)
                counts[keys[int(out[st])]] += 1
                return out
            return step_py
        io = buffer if buffer is not None else self.new_buffer()
        call = self._call

        def step_c(inputs):
            io[0:n_in] = inputs
            status = call(io)
            counts[keys[status]] += 1
            return io[n_in:n_in + n_out]
        return step_c

    def step(self, inputs: Sequence[float], engine: str | None = None) -> list[float]:
        """One step (convenience; counts the status).  ``engine`` forces ``"c"`` or ``"python"``."""
        if engine == "python" or (engine is None and self._lib is None):
            out = self.python_step(inputs)
            self.counts[FilterStatus(int(out[self.idx["status"]])).name.lower()] += 1
            return out
        if self._lib is None:
            raise ConfigurationError(f"predictive filter {self.name!r} has no C engine ({self.engine_reason})")
        if not hasattr(self, "_default_step"):
            self._default_step = self.make_step()
        return list(self._default_step(inputs))

    def describe(self) -> str:
        return (f"{self.mode} predictive filter {self.name!r}: {self.n} states, {self.m} inputs, horizon "
                f"{self.rollout.n_steps} x {self.rollout.dt:g} s, engine {self.engine}")
