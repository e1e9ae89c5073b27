"""Co-simulation blocks of the predictive filters and of their cases.

* :class:`PredictiveFilterBlock`: a :class:`~testbed.predictive.engine.PredictiveEngine`
  (PB-CBF or predictive CBF) with ports.  Inputs: one per design-model
  state, then ``<u>_nom`` per input.  Outputs (:attr:`PredictiveEngine.output_names`):
  the filtered command ``u...``, ``<u>_nom...`` (echo), ``status``
  (:class:`~testbed.metrics.status.FilterStatus` codes: 0 inactive,
  1 active, 2 infeasible), ``policy`` (0 none, 3 backup = escape command,
  4 max-margin box point), ``h`` (the safety function now), the barrier
  (``h_P`` or ``H``), ``t_crit``, ``t_end``, ``flag``, ``row_b``, ``margin``,
  ``solve_time`` [s], ``n_pred``, ``a_<u>``, ``<x>_crit``, ``<u>_ref``,
  ``drift``.  Direct feedthrough; one engine call per new set of inputs.
* :class:`AdaptiveFilterBlock`: a PACBF / RACBF filter
  (:mod:`testbed.predictive.pacbf`) with its auxiliary penalty state.
* :class:`InterventionMonitor`: first activation time and effort of a filter.
* Case blocks: :class:`UAMCruiseBlock` (nominal UAM controller),
  :class:`UAMClearanceBlock` (measured terrain clearance),
  :class:`ACCPlantBlock` (ACC with a braking limit that changes in time),
  :class:`ACCCruiseBlock`, :class:`IntersectionCarsBlock`,
  :class:`IntersectionNominalBlock`, and the F-16 GCAS blocks
  :class:`GCASTerrainBlock`, :class:`DivePilotBlock`, :class:`F16InnerLoopBlock`
  (models in :mod:`testbed.predictive.gcas`).

Infeasibility is never silent: it is the ``status`` output (2) and the
``policy`` output says what was applied; :attr:`PredictiveFilterBlock.counts`
counts statuses per simulation step.
"""

from __future__ import annotations

from collections.abc import Sequence
from operator import itemgetter

from testbed.core.block import Block, BufferedBlock, Port, PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.metrics.status import FilterStatus
from testbed.predictive.engine import PredictiveEngine, output_units

__all__ = [
    "ACCCruiseBlock", "ACCPlantBlock", "AdaptiveFilterBlock", "DivePilotBlock", "F16InnerLoopBlock", "GCASTerrainBlock",
    "IntersectionCarsBlock", "IntersectionNominalBlock", "InterventionMonitor", "PredictiveFilterBlock",
    "UAMClearanceBlock", "UAMCruiseBlock",
]


class PredictiveFilterBlock(BufferedBlock):
    """A predictive safety filter (:class:`~testbed.predictive.engine.PredictiveEngine`) as a block.

    Parameters
    ----------
    name : str
        Block name.
    engine : PredictiveEngine
        The filter (for example :func:`testbed.predictive.uam.uam_pbcbf`).
    state_units, input_units : sequence of str, optional
        Port units of the states and inputs (must match the connected plant
        and controller ports).
    h_unit : str
        Unit of ``h`` and of the barrier output.
    step_size : float, optional
        Block step [s].
    bypass : bool
        Pass the nominal command through (status 0, policy 0); the prediction
        and the barrier are still evaluated and output (the unfiltered twin of a run).
    """

    def __init__(self, name: str, engine: PredictiveEngine, *, state_units: Sequence[str] | None = None,
                 input_units: Sequence[str] | None = None, h_unit: str = "", step_size: float | None = None,
                 bypass: bool = False) -> None:
        e = engine
        su = list(state_units) if state_units is not None else [""] * e.n
        iu = list(input_units) if input_units is not None else [""] * e.m
        if len(su) != e.n or len(iu) != e.m:
            raise ConfigurationError(f"block {name!r}: expected {e.n} state units and {e.m} input units")
        inputs = [Port(s, u, 0.0, "state") for s, u in zip(e.state_names, su)]
        inputs += [Port(f"{s}_nom", u, 0.0, "nominal command") for s, u in zip(e.input_names, iu)]
        outputs = [Port(o, u) for o, u in zip(e.output_names, output_units(e, su, iu, h_unit))]
        self._units = (su, iu, h_unit)
        super().__init__(name, inputs, outputs, step_size=step_size)
        self.engine = e
        self.n_in, self.n_out = e.n_in, e.n_out
        self._dirty = [True]
        self._counts = [0] * len(FilterStatus)
        self._policy_counts: dict[int, int] = {}
        if e._lib is not None:
            io = e.new_buffer()
            call = e._call
            dirty = self._dirty

            def compute() -> None:
                call(io)
                dirty[0] = False
        else:
            io = [0.0] * (self.n_in + self.n_out)
            py = e.python_step
            dirty = self._dirty
            n_in, n_out = self.n_in, self.n_out

            def compute() -> None:
                io[n_in:n_in + n_out] = py(io[0:n_in])
                dirty[0] = False
        self.bypass = bool(bypass)
        if self.bypass:
            n_in, m, n = self.n_in, e.m, e.n
            st, pol = self.n_in + e.idx["status"], self.n_in + e.idx["policy"]
            filtered = compute

            def compute() -> None:
                filtered()
                io[n_in:n_in + m] = io[n:n + m]
                io[st] = 0.0
                io[pol] = 0.0
        self._io, self._compute = io, compute
        self._st = self.n_in + e.idx["status"]
        self._pol = self.n_in + e.idx["policy"]

    def initialize(self, t0: float) -> None:
        self._counts[:] = [0] * len(FilterStatus)
        self._policy_counts.clear()
        self._dirty[0] = True

    def do_step(self, t: float, h: float) -> None:
        if self._dirty[0]:
            self._compute()
        self._counts[int(self._io[self._st])] += 1
        pol = int(self._io[self._pol])
        if pol:
            self._policy_counts[pol] = self._policy_counts.get(pol, 0) + 1

    @property
    def counts(self) -> dict[str, int]:
        """Simulation steps per status (and per applied policy) since :meth:`initialize`."""
        from testbed.predictive.engine import POLICY_NAMES

        out = {s.name.lower(): self._counts[int(s)] for s in FilterStatus}
        out.update({f"policy_{POLICY_NAMES[k]}": v for k, v in self._policy_counts.items()})
        return out

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """Lower and upper bounds of the filtered command, in output order (the parked-filter health check)."""
        return list(self.engine.u_min), list(self.engine.u_max)

    def describe(self) -> str:
        tag = ", bypassed" if self.bypass else ""
        return f"PredictiveFilterBlock {self.name!r} ({self.engine.describe()}{tag})"

    def c_form_refusal(self) -> str | None:
        """Why this block has no C form (None when it has one)."""
        if self.bypass:
            return "it is bypassed (bypass = true passes the nominal command through); export the filter itself"
        why = getattr(self.engine, "c_form_refusal", None)
        return why() if why is not None else None

    def c_form(self, *, step_size: float | None = None):
        """The engine's :class:`~testbed.native.cform.CForm` with this block's port units.

        Parameters
        ----------
        step_size : float, optional
            The export's communication step [s].
        """
        from testbed.native.cform import ExportError

        why = self.c_form_refusal()
        if why:
            raise ExportError(f"predictive filter {self.name!r} cannot be exported: {why}")
        su, iu, hu = self._units
        return self.engine.c_form(state_units=su, input_units=iu, h_unit=hu)


class UAMCruiseBlock(PythonBlock):
    """The nominal UAM controller (:class:`testbed.predictive.uam.CruiseController`) as a block.

    Inputs ``x, y, vx, vy, theta, omega`` (plant outputs), outputs ``u1, u2`` [m/s2].

    Parameters
    ----------
    name : str
        Block name.
    y_ref : float
        Altitude to hold [m].
    v_ref : float
        Horizontal speed to hold [m/s].
    """

    def __init__(self, name: str, y_ref: float = 5.0, v_ref: float = 120.0 / 3.6, step_size: float | None = None
                 ) -> None:
        from testbed.predictive.uam import CruiseController

        ins = [("x", "m"), ("y", "m"), ("vx", "m/s"), ("vy", "m/s"), ("theta", "rad"), ("omega", "rad/s")]
        super().__init__(name, ins, [("u1", "m/s2"), ("u2", "m/s2")], feedthrough=True, step_size=step_size)
        self.controller = CruiseController(y_ref, v_ref)

    def outputs_at(self, t, u):
        return self.controller(u)


class UAMClearanceBlock(PythonBlock):
    """Terrain clearance ``h = y - y_T(x)`` of the UAM case, measured from the plant outputs.

    Inputs ``x, y`` [m]; outputs ``h`` [m] and ``terrain`` (``y_T(x)``) [m].  A
    filter-independent signal for pass/fail criteria.

    Parameters
    ----------
    name : str
        Block name.
    """

    def __init__(self, name: str, step_size: float | None = None) -> None:
        from testbed.predictive.uam import Terrain

        super().__init__(name, [("x", "m"), ("y", "m")], [("h", "m"), ("terrain", "m")], feedthrough=True,
                         step_size=step_size)
        terrain = Terrain()
        self._yt = lambda x: float(terrain(x))

    def outputs_at(self, t, u):
        yt = self._yt(u[0])
        return (u[1] - yt, yt)


class AdaptiveFilterBlock(Block):
    """A PACBF or RACBF filter (:mod:`testbed.predictive.pacbf`) with its auxiliary state, as a block.

    Inputs: the base model's states, its parameters (for example ``v0`` and
    the current braking limit ``u_min``) and ``<u>_nom`` per base input.
    Outputs: the base command ``u...``, ``<u>_nom...``, ``status``
    (:class:`~testbed.metrics.status.FilterStatus` codes), ``policy``,
    ``solve_time`` [s], ``h`` (the constraint ``b``), ``psi1``, the auxiliary
    state (``p1`` or ``r``), its rate (``nu1`` or ``nu``), ``p2`` (PACBF),
    ``clf_delta`` (slack of the penalty CLF) and ``clip`` (how far the final
    clip to the hard input bounds moved the command).  The auxiliary state is
    integrated in :meth:`do_step` with the rate held over the step (exact for
    ``p' = nu``).

    Parameters
    ----------
    name : str
        Block name.
    adaptive : PACBF or RACBF
        The filter.
    step_size : float, optional
    """

    def __init__(self, name: str, adaptive, *, step_size: float | None = None) -> None:
        f = adaptive.filter
        base = adaptive.base
        self.adaptive, self.filter = adaptive, f
        n, k, m = base.n, base.k, base.m
        inputs = [Port(s, u, 0.0, "state") for s, u in zip(base.state_names, base.state_units)]
        inputs += [Port(p, u, float(v), "parameter") for p, u, v in zip(base.param_names, base.param_units,
                                                                         base.param_values)]
        inputs += [Port(f"{s}_nom", u, 0.0, "nominal command") for s, u in zip(base.input_names, base.input_units)]
        aux, rate = adaptive.aux_name, adaptive.aux_rate_input
        extra = [nm for nm in f.model.input_names[m:] if nm != rate]
        outs = [Port(s, u) for s, u in zip(base.input_names, base.input_units)]
        outs += [Port(f"{s}_nom", u) for s, u in zip(base.input_names, base.input_units)]
        hu = getattr(adaptive, "h_unit", "")
        outs += [Port("status"), Port("policy"), Port("solve_time", "s"), Port("h", hu),
                 Port("psi1", f"{hu}/s" if hu else ""), Port(aux), Port(rate)] + [Port(e) for e in extra] + \
                [Port("clf_delta"), Port("clip")]
        super().__init__(name, inputs, outs, step_size=step_size)
        self.n_base, self.k_base, self.m_base = n, k, m
        ix = f.idx
        names = f.model.input_names
        lg = f.log_names
        self._pick = itemgetter(*range(m), ix["status"], ix["policy"], ix["solve_time"], ix["logs"] + lg.index(
            adaptive.h_log), ix["logs"] + lg.index(adaptive.extra_logs[0]), names.index(rate),
            *[names.index(e) for e in extra], ix["delta"], ix["clip"])
        self._rate_index = names.index(rate)
        self._extra_nom = list(adaptive.nominal_extra)
        self._u = [0.0] * (n + k + m)
        self._aux = [adaptive.aux_init]
        self._dirty = [True]
        self._out: list[float] = [0.0] * len(outs)
        self._counts = [0] * len(FilterStatus)
        self._step = f.step

    def initialize(self, t0: float) -> None:
        self._aux[0] = self.adaptive.aux_init
        self._counts[:] = [0] * len(FilterStatus)
        self._dirty[0] = True

    def _compute(self) -> None:
        n, k, m = self.n_base, self.k_base, self.m_base
        u = self._u
        vals = u[:n] + [self._aux[0]] + u[n:n + k] + u[n + k:] + self._extra_nom
        res = self._step(vals)
        picked = self._pick(res)
        self._res_rate = res[self._rate_index]
        # layout: u..., u_nom..., status, policy, solve_time, h, psi1, aux, rate, extra..., clf_delta, clip
        self._out = (list(picked[:m]) + u[n + k:] + list(picked[m:m + 5]) + [self._aux[0]]
                     + list(picked[m + 5:]))
        self._dirty[0] = False

    def input_setter(self, which: tuple[int, ...]):
        u, dirty = self._u, self._dirty

        def set_some(values) -> None:
            for i, v in zip(which, values):
                u[i] = v
            dirty[0] = True
        return set_some

    def output_getter(self, which: tuple[int, ...]):
        pick = itemgetter(*which)
        single = len(which) == 1

        def get(t: float):
            if self._dirty[0]:
                self._compute()
            v = pick(self._out)
            return (v,) if single else v
        return get

    def do_step(self, t: float, h: float) -> None:
        if self._dirty[0]:
            self._compute()
        self._counts[int(self._out[2 * self.m_base])] += 1
        self._aux[0] += self._res_rate * h
        self._dirty[0] = True

    @property
    def counts(self) -> dict[str, int]:
        """Simulation steps per status since :meth:`initialize`."""
        return {s.name.lower(): self._counts[int(s)] for s in FilterStatus}

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """Lower and upper bounds of the filtered command, in output order (the parked-filter health check)."""
        m = self.m_base
        return list(self.filter.u_min[:m]), list(self.filter.u_max[:m])

    def c_form(self, *, step_size: float | None = None):
        """The :class:`~testbed.native.cform.CForm` of this block: the QP step (rebuilt with tunable gains) and
        the auxiliary state, integrated in ``tbx_advance`` as in :meth:`do_step` (``aux += rate h``).

        Parameters
        ----------
        step_size : float, optional
            The export's communication step [s].
        """
        from testbed.filters.cform import output_description, prepare_function, qp_parameters
        from testbed.filters.tunable import tunable_filter
        from testbed.native.cform import TB_EXPORT_PREAMBLE, CForm, CVariable, c_double

        ad = self.adaptive
        tf = tunable_filter(self.filter, compiled=False)
        n, k, m = self.n_base, self.k_base, self.m_base
        ni, no = len(self.inputs), len(self.outputs)
        A = ni + no
        B = A + 2
        size = tf.c_spec()["dat_off"] + tf._n_dat
        ix, names, lg = tf.idx, tf.model.input_names, tf.log_names
        rate = ad.aux_rate_input
        extra = [nm for nm in names[m:] if nm != rate]
        src = [f"double* f = io + {B};\n", "int j;\n"]
        body = [f"for (j = 0; j < {n}; ++j) f[j] = io[j];\n", f"f[{n}] = io[{A}];\n",
                f"for (j = 0; j < {k}; ++j) f[{n + 1} + j] = io[{n} + j];\n",
                f"for (j = 0; j < {m}; ++j) f[{n + 1 + k} + j] = io[{n + k} + j];\n"]
        body += [f"f[{n + 1 + k + m + j}] = {c_double(v)};\n" for j, v in enumerate(ad.nominal_extra)]
        body.append("tb_filter_step(f);\n")
        o = tf.n_in  # outputs of the filter in its buffer
        outer = []  # (outer output index, C expression)
        for j in range(m):
            outer.append((j, f"f[{o + j}]"))
        for j in range(m):
            outer.append((m + j, f"io[{n + k + j}]"))
        rest = [f"f[{o + ix['status']}]", f"f[{o + ix['policy']}]", f"f[{o + ix['solve_time']}]",
                f"f[{o + ix['logs'] + lg.index(ad.h_log)}]", f"f[{o + ix['logs'] + lg.index(ad.extra_logs[0])}]",
                f"io[{A}]", f"f[{o + names.index(rate)}]", *[f"f[{o + names.index(e)}]" for e in extra],
                f"f[{o + ix['delta']}]", f"f[{o + ix['clip']}]"]
        for j, e in enumerate(rest):
            outer.append((2 * m + j, e))
        body += [f"io[{ni + j}] = {e};\n" for j, e in outer]
        rate_at = o + names.index(rate)
        c = "".join([
            TB_EXPORT_PREAMBLE, tf.c_source_text(), "\n/* ---- the C-form contract around the QP and the "
            f"auxiliary state {ad.aux_name} ---- */\n", prepare_function(tf),
            f"""TB_EXPORT void tbx_reset(double* io) {{
    io[{A}] = {c_double(ad.aux_init)}; /* {ad.aux_name}(0) */
    io[{B} + TB_MEM] = 0.0;
    io[{B} + TB_MEM + 1] = 0.0;
}}

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) {{ return tbq_prepare(io + {B}, msg, n); }}

TB_EXPORT int tbx_eval(double* io) {{
    """, "    ".join(src + body), f"""    return 0;
}}

/* {ad.aux_name}' = {rate}, the rate of the last evaluation held over the step (exact for a constant rate) */
TB_EXPORT int tbx_advance(double* io) {{
    io[{A}] += io[{B + rate_at}] * io[{A + 1}];
    return 0;
}}
"""])
        inputs = [CVariable(p.name, i, p.unit, p.start, p.description) for i, p in enumerate(self.inputs)]
        params = qp_parameters(tf, base=B)
        deps_x = tuple(range(n + k))
        outputs = []
        for j, p in enumerate(self.outputs):
            if m <= j < 2 * m:
                continue
            name = p.name
            deps = deps_x if name in ("h", "psi1") else (() if name == ad.aux_name else None)
            if j < m:
                descr = output_description(tf, j)
            else:
                descr = {"status": _STATUS_TEXT, "policy": "0 the QP solution, 1 slack, 2 clipped nominal",
                         "h": "the constraint b (>= 0: safe)", "psi1": "first HOCBF level psi_1 (>= 0)",
                         ad.aux_name: f"auxiliary state {ad.aux_name} (integrated in the step)",
                         rate: f"rate {ad.aux_name}' chosen by the QP", "clf_delta": "slack of the penalty CLF",
                         "clip": "how far the final clip to the hard input bounds moved the command",
                         "solve_time": "wall-clock time of the step"}.get(name, f"decision variable {name}")
            bounds = (float(self.filter.u_min[j]), float(self.filter.u_max[j])) if j < m else None
            outputs.append(CVariable(name, ni + j, p.unit, 0.0, descr, deps=deps, bounds=bounds,
                                     type="Int32" if name in ("status", "policy") else "Float64"))
        return CForm(name=self.name, kind=f"{type(ad).__name__} {self.name!r} (adaptive CBF with auxiliary state "
                                          f"{ad.aux_name}): {tf.describe_rows()}",
                     engine=f"C: casadi-generated rows, {tf.backend.name} QP, {ad.aux_name} integrated in doStep",
                     source=c, n_io=B + size, h_offset=A + 1, inputs=inputs, parameters=params, outputs=outputs,
                     stateful=True)


_STATUS_TEXT = "0 inactive, 1 active, 2 infeasible, 3 solver failure (FilterStatus codes)"


class ACCPlantBlock(PythonBlock):
    """ACC plant ``(p, v, z)`` whose braking limit changes in time, saturating the wheel force it gets.

    Dynamics of :mod:`testbed.filters.cases.acc` (RK4 with ``substeps`` per step,
    input held); the applied force is ``clip(u, -c_d(t) m g, c_a m g)`` with
    ``c_d(t)`` from a :class:`~testbed.predictive.acc.BrakeSchedule`.

    Inputs ``u`` [N].  Outputs ``p`` [m], ``v`` [m/s], ``z`` [m], ``v0``
    [m/s] (lead speed), ``u_min`` [N] (the current braking limit, negative),
    ``u_applied`` [N] (the saturated force, feedthrough from ``u``).

    Parameters
    ----------
    name : str
        Block name.
    x0 : sequence of float
        Initial ``(p, v, z)`` [m, m/s, m].
    v0 : float
        Lead speed [m/s].
    brake_times : sequence of float
        Breakpoints of the braking-limit table [s].
    brake_values : sequence of float
        Braking limit at the breakpoints [g].
    accel_limit : float
        Acceleration limit ``c_a`` [g].
    substeps : int
        RK4 steps per block step.
    """

    def __init__(self, name: str, x0: Sequence[float] = (0.0, 20.0, 100.0), v0: float = 13.89,
                 brake_times: Sequence[float] = (6.9, 13.5), brake_values: Sequence[float] = (0.37, 0.2),
                 accel_limit: float = 0.4, substeps: int = 10, step_size: float | None = None) -> None:
        from testbed.predictive.acc import BrakeSchedule

        outs = [("p", "m"), ("v", "m/s"), ("z", "m"), ("v0", "m/s"), ("u_min", "N"), ("u_applied", "N")]
        super().__init__(name, [("u", "N")], outs, feedthrough=False, step_size=step_size)
        if len(x0) != 3:
            raise ConfigurationError(f"block {name!r}: x0 must be (p, v, z), got {list(x0)}")
        self.x0 = [float(v) for v in x0]
        self.v0, self.substeps = float(v0), int(substeps)
        self.schedule = BrakeSchedule(tuple(brake_times), tuple(brake_values))
        from testbed.filters.cases.acc import G, M

        self._mg, self._m = M * G, M
        self.u_max = float(accel_limit) * M * G
        self.x = list(self.x0)

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return {0: (), 1: (), 2: (), 3: (), 4: (), 5: (0,)}

    def initialize(self, t0: float) -> None:
        self.x = list(self.x0)

    def _applied(self, t: float, u: float) -> float:
        lo = self.schedule.u_min(t)
        return min(max(u, lo), self.u_max)

    def outputs_at(self, t, u):
        x = self.x
        return (x[0], x[1], x[2], self.v0, self.schedule.u_min(t), self._applied(t, u[0]))

    def update(self, t, h, u):
        from testbed.filters.cases.acc import rolling_resistance

        ua = self._applied(t, u[0])
        m, v0 = self._m, self.v0
        dt = h / self.substeps

        def rhs(s):
            return (s[1], (ua - rolling_resistance(s[1])) / m, v0 - s[1])
        x = self.x
        for _ in range(self.substeps):
            k1 = rhs(x)
            k2 = rhs([a + 0.5 * dt * b for a, b in zip(x, k1)])
            k3 = rhs([a + 0.5 * dt * b for a, b in zip(x, k2)])
            k4 = rhs([a + dt * b for a, b in zip(x, k3)])
            x = [a + dt / 6.0 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        self.x = x


class ACCCruiseBlock(PythonBlock):
    """Nominal ACC cruise force ``Fr(v) + m k (v_d - v)``, clipped (:func:`testbed.predictive.acc.nominal_force`).

    Input ``v`` [m/s], output ``u`` [N].

    Parameters
    ----------
    name : str
        Block name.
    k : float
        Speed gain [1/s].
    v_des : float
        Desired speed [m/s].
    """

    def __init__(self, name: str, k: float = 0.5, v_des: float = 24.0, step_size: float | None = None) -> None:
        super().__init__(name, [("v", "m/s")], [("u", "N")], feedthrough=True, step_size=step_size)
        self.k, self.v_des = float(k), float(v_des)

    def outputs_at(self, t, u):
        from testbed.predictive.acc import nominal_force

        return (nominal_force(u[0], self.k, self.v_des),)


class InterventionMonitor(PythonBlock):
    """When and how much a filter intervenes: first activation time and running effort measures.

    Inputs ``status``, ``u1 .. um`` (filtered) and ``u1_nom .. um_nom``
    (nominal).  Outputs (including the current sample, direct feedthrough):
    ``t_first`` [s], the time of the first step with ``status != 0`` (while
    the filter has not intervened yet, the current time, so the signal is
    nondecreasing and its last value is the answer); ``dev_max``, the running
    maximum of ``|u - u_nom|``; ``effort``, the running integral
    ``int |u - u_nom|^2 dt`` (rectangle rule, the command held over each step).

    Parameters
    ----------
    name : str
        Block name.
    m : int
        Number of command components.
    unit : str
        Unit of the commands.
    """

    def __init__(self, name: str, m: int = 2, unit: str = "", step_size: float | None = None) -> None:
        m = int(m)
        if m < 1:
            raise ConfigurationError(f"block {name!r}: m must be >= 1, got {m}")
        ins = [("status", "")] + [(f"u{i + 1}", unit) for i in range(m)] + [(f"u{i + 1}_nom", unit)
                                                                             for i in range(m)]
        super().__init__(name, ins, [("t_first", "s"), ("dev_max", unit), ("effort", "")], feedthrough=True,
                         step_size=step_size)
        self.m = m
        self._state = [None, 0.0, 0.0]

    def initialize(self, t0: float) -> None:
        self._state = [None, 0.0, 0.0]

    def _dev(self, u) -> float:
        m = self.m
        return sum((u[1 + i] - u[1 + m + i]) ** 2 for i in range(m)) ** 0.5

    def outputs_at(self, t, u):
        t_first, dmax, eff = self._state
        if t_first is None and u[0] != 0.0:
            t_first = t
        d = self._dev(u)
        return (t if t_first is None else t_first, max(dmax, d), eff)

    def update(self, t, h, u):
        t_first, dmax, eff = self._state
        if t_first is None and u[0] != 0.0:
            t_first = t
        d = self._dev(u)
        self._state = [t_first, max(dmax, d), eff + d * d * h]


class IntersectionCarsBlock(PythonBlock):
    """Two cars on their paths (double integrators in the path coordinates), the Breeden-Panagou intersection.

    Inputs ``a1, a2`` [m/s2]; outputs ``z1, z2`` [m], ``v1, v2`` [m/s], ``d``
    (distance between the cars, ``|l1(z1) - l2(z2)|``) and ``h = d - rho`` [m].
    Exact discretisation with the input held over each step.

    Parameters
    ----------
    name : str
        Block name.
    x0 : sequence of float, optional
        Initial ``(z1, z2, v1, v2)`` (default the geometry's).
    rho : float
        Safety distance [m].
    geometry : {"straight", "left_turn"}
        The paths (:mod:`testbed.predictive.intersection`).
    """

    def __init__(self, name: str, x0: Sequence[float] | None = None, rho: float = 5.0, geometry: str = "straight",
                 step_size: float | None = None) -> None:
        from testbed.predictive.intersection import geometry as make_geometry
        from testbed.predictive.intersection import separation

        outs = [("z1", "m"), ("z2", "m"), ("v1", "m/s"), ("v2", "m/s"), ("d", "m"), ("h", "m")]
        super().__init__(name, [("a1", "m/s2"), ("a2", "m/s2")], outs, feedthrough=False, step_size=step_size)
        geo = make_geometry(geometry)
        x0 = geo.x0 if x0 is None else x0
        if len(x0) != 4:
            raise ConfigurationError(f"block {name!r}: x0 must be (z1, z2, v1, v2), got {list(x0)}")
        self.x0, self.rho = [float(v) for v in x0], float(rho)
        self.geometry = geo
        self._sep = lambda z1, z2: separation(geo, z1, z2)
        self.x = list(self.x0)

    def initialize(self, t0: float) -> None:
        self.x = list(self.x0)

    def outputs_at(self, t, u):
        z1, z2, v1, v2 = self.x
        d = self._sep(z1, z2)
        return (z1, z2, v1, v2, d, d - self.rho)

    def update(self, t, h, u):
        z1, z2, v1, v2 = self.x
        a1, a2 = u
        self.x = [z1 + h * v1 + 0.5 * h * h * a1, z2 + h * v2 + 0.5 * h * h * a2, v1 + h * a1, v2 + h * a2]


class IntersectionNominalBlock(PythonBlock):
    """Nominal speed hold of both cars, ``a_i = -k (v_i - v_cmd_i)``: inputs ``v1, v2``, outputs ``a1, a2``.

    Parameters
    ----------
    name : str
        Block name.
    v_cmd : sequence of float
        Commanded speeds [m/s].
    k : float
        Gain [1/s].
    """

    def __init__(self, name: str, v_cmd: Sequence[float] = (10.0, 10.0), k: float = 1.0,
                 step_size: float | None = None) -> None:
        super().__init__(name, [("v1", "m/s"), ("v2", "m/s")], [("a1", "m/s2"), ("a2", "m/s2")], feedthrough=True,
                         step_size=step_size)
        self.v_cmd, self.k = [float(v) for v in v_cmd], float(k)

    def outputs_at(self, t, u):
        return (-self.k * (u[0] - self.v_cmd[0]), -self.k * (u[1] - self.v_cmd[1]))


# -- F-16 ground-collision avoidance (testbed.predictive.gcas) ------------------------------------------------
_GCAS_STATES = (("s", "m"), ("h", "ft"), ("V", "ft/s"), ("gamma", "rad"), ("phi", "rad"), ("n", ""))


class GCASTerrainBlock(PythonBlock):
    """Terrain profile of the GCAS case: elevation for JSBSim and the measured clearance.

    Inputs ``s`` [m] (JSBSim ``position/distance-from-start-mag-mt``) and
    ``h`` [ft] (``position/h-sl-ft``).  Outputs ``elevation`` [ft] (to
    ``position/terrain-elevation-asl-ft``) and ``clearance = h - T(s)`` [ft].

    Parameters
    ----------
    name : str
        Block name.
    base, s0, slope_deg, height, w : float
        :class:`~testbed.predictive.gcas.TerrainRamp` parameters [ft, m, deg, ft, m].
    """

    def __init__(self, name: str, base: float = 0.0, s0: float = 3000.0, slope_deg: float = 8.0,
                 height: float = 4000.0, w: float = 100.0, step_size: float | None = None) -> None:
        from testbed.predictive.gcas import TerrainRamp

        super().__init__(name, [("s", "m"), ("h", "ft")], [("elevation", "ft"), ("clearance", "ft")],
                         feedthrough=True, step_size=step_size)
        self.terrain = TerrainRamp(base, s0, slope_deg, height, w)

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return {0: (0,), 1: (0, 1)}

    def outputs_at(self, t, u):
        e = float(self.terrain(u[0]))
        return (e, u[1] - e)


class DivePilotBlock(PythonBlock):
    """Nominal F-16 command of the GCAS case: a banked dive (:func:`testbed.predictive.gcas.dive_pilot`).

    Inputs ``s, h, V, gamma, phi, n`` (m, ft, ft/s, rad, rad, -); outputs
    ``n_cmd`` (load factor) and ``p_cmd`` [rad/s].

    Parameters
    ----------
    name : str
        Block name.
    gamma_dive_deg : float
        Dive angle [deg] (negative).
    phi_dive_deg : float
        Bank angle held in the dive [deg].
    t_push : float
        Time the push-over starts [s].
    rate_deg : float
        Rate of the flight-path reference [deg/s].
    """

    def __init__(self, name: str, gamma_dive_deg: float = -30.0, phi_dive_deg: float = 30.0, t_push: float = 1.0,
                 rate_deg: float = 10.0, step_size: float | None = None) -> None:
        import math

        super().__init__(name, list(_GCAS_STATES), [("n_cmd", ""), ("p_cmd", "rad/s")], feedthrough=True,
                         step_size=step_size)
        self.gamma, self.phi = math.radians(gamma_dive_deg), math.radians(phi_dive_deg)
        self.t_push, self.rate = float(t_push), math.radians(rate_deg)

    def outputs_at(self, t, u):
        from testbed.predictive.gcas import dive_pilot

        return dive_pilot(t, u, gamma_dive=self.gamma, phi_dive=self.phi, t_push=self.t_push, rate=self.rate)


class F16InnerLoopBlock(PythonBlock):
    """Load-factor and roll-rate inner loops of the JSBSim F-16 (:class:`testbed.predictive.gcas.InnerLoop`).

    Inputs ``n_cmd``, ``p_cmd`` [rad/s], ``nz`` (``accelerations/Nz``),
    ``p`` [rad/s] (``velocities/p-rad_sec``); outputs ``elevator`` and
    ``aileron`` (normalised stick commands).

    Parameters
    ----------
    name : str
        Block name.
    k_p, k_i : float
        PI gains of the load-factor loop.
    k_r : float
        Roll-rate gain [s/rad].
    k_ff : float
        Roll-rate feedforward [s/rad] (:class:`~testbed.predictive.gcas.InnerLoop`).
    compiled : {"auto", True, False}
        Run the C form (:func:`testbed.rta.cforms.inner_loop_form`, the same numbers) when a compiler is found.
    """

    native_in_master = True

    def __init__(self, name: str, k_p: float = 0.08, k_i: float = 0.25, k_r: float = 1.0, k_ff: float = 0.0,
                 compiled: bool | str = "auto", step_size: float | None = None) -> None:
        from testbed.native.cform import attach_c_engine
        from testbed.predictive.gcas import InnerLoop
        from testbed.rta.cforms import inner_loop_form

        super().__init__(name, [("n_cmd", ""), ("p_cmd", "rad/s"), ("nz", ""), ("p", "rad/s")],
                         [("elevator", ""), ("aileron", "")], feedthrough=True, step_size=step_size)
        self.loop = InnerLoop(k_p, k_i, k_r, k_ff)
        self.engine = attach_c_engine(self, lambda: inner_loop_form(self), compiled, f"inner loop {name!r}")

    def initialize(self, t0: float) -> None:
        self.loop.reset()
        if self.engine.engine == "c":
            self._c_reset()

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return {0: (0, 2), 1: (1, 3)}

    def outputs_at(self, t, u):
        return self.loop.commands(u[0], u[1], u[2], u[3])

    def update(self, t, h, u):
        self.loop.advance(u[0], u[2], h)
