"""The C form of a :class:`~testbed.filters.SafetyFilter` (:mod:`testbed.native.cform`).

The filter is rebuilt with its gains and limit offsets tunable
(:func:`~testbed.filters.tunable.tunable_filter`); its C form is the
generated step of :mod:`testbed.filters.codegen` (the casadi rows and
``csrc/tb_qp.c``, the source of its in-process C engine) with the four
functions of the C-form contract around it.  Variables:

* inputs: the design model's states, its measured parameters and the nominal
  command ``<u>_nom``, named as the ports of :class:`~testbed.filters.SafetyFilterBlock`;
* tunable parameters: :attr:`SafetyFilter.tunable_names` (class-K gains, limit
  offsets, the design model's own tunable limits, cost weights and CLF
  penalties, the finite input bounds, the slack penalty);
* outputs: the block's outputs (filtered command, CLF slacks, ``status``,
  ``active_set``, ``n_active``, ``policy``, ``solve_time``, ``slack``, every
  logged barrier value ``<barrier>.h`` / ``.psi<i>``, row margins, injected
  powers) except the echo of the nominal command (its name is the input's).

Statuses (``status``): 0 inactive, 1 active, 2 infeasible, 3 solver failure;
``policy``: 0 none, 1 slack, 2 clipped nominal (the fallback), 3 the backup
law.  Output dependencies come from the casadi sparsity (filtered command and
QP signals: every input; a barrier value: the states it involves).
"""

from __future__ import annotations

import casadi as ca

from testbed.native.cform import TB_EXPORT_PREAMBLE, CForm, CVariable, ExportError, names_array

_FIXED_OUTPUTS = {
    "status": "0 inactive (u = u_nom), 1 active (the QP changed u), 2 infeasible, 3 solver failure; on 2 and 3 "
              "the command is the policy's (see policy)",
    "active_set": "bit mask of the active QP rows (bit i: row i)",
    "n_active": "number of active QP rows",
    "policy": "what was applied on infeasibility: 0 none (the QP solution), 1 slack (relaxed CBF rows), "
              "2 clipped nominal (the fallback), 3 the backup law",
    "solve_time": "wall-clock time of the step",
    "slack": "largest CBF-row violation of the applied command (0 when every row holds)",
    "clip": "how far the final clip to the hard input bounds moved the command (0 when it was inside)",
}


def output_description(tf, j: int) -> str:
    """Model-description text of output ``j`` of filter ``tf``.

    Parameters
    ----------
    tf : SafetyFilter
        The filter (with tunable parameters, as :func:`~testbed.filters.tunable.tunable_filter` builds it).
    j : int
        Output index (:attr:`~testbed.filters.SafetyFilter.output_names`).

    Returns
    -------
    str
    """
    name, m, ix = tf.output_names[j], tf.model.m, tf.idx
    if j < m:
        return f"filtered command (nominal: input {name}_nom)"
    if m <= j < 2 * m:
        return "nominal command (echo)"
    if ix["delta"] <= j < ix["status"]:
        return "CLF slack of " + name.removesuffix(".delta")
    for key, text in _FIXED_OUTPUTS.items():
        if j == ix[key]:
            return text
    if ix["logs"] <= j < ix["margins"]:
        return ("barrier value (>= 0: inside the safe set)" if name.endswith(".h") else "logged barrier quantity")
    if ix["margins"] <= j < ix["power"]:
        return f"margin a.u - b of QP row {name.removesuffix('.margin')} (>= 0: the row holds)"
    if j == ix["clip"]:
        return _FIXED_OUTPUTS["clip"]
    return "injected power of an energy barrier"


def integer_outputs(tf) -> set[int]:
    """Outputs that are codes, Integer (FMI 2.0) / Int32 (FMI 3.0) in an FMU: ``status``, ``policy`` and the
    bit mask ``active_set`` while the QP has at most 31 constraints (it fits).

    Parameters
    ----------
    tf : SafetyFilter
        The filter (with tunable parameters, as :func:`~testbed.filters.tunable.tunable_filter` builds it).

    Returns
    -------
    set of int
        Output indices.
    """
    out = {tf.idx["status"], tf.idx["policy"]}
    if len(tf.constraint_names) <= 31:
        out.add(tf.idx["active_set"])
    return out


def tunable_dependencies(tf) -> dict[int, tuple[int, ...]]:
    """Tunable parameters each output depends on: logged values by sparsity, QP outputs on all.

    Parameters
    ----------
    tf : SafetyFilter
        The filter (with tunable parameters, as :func:`~testbed.filters.tunable.tunable_filter` builds it).

    Returns
    -------
    dict of int to tuple of int
        Output index to tunable-parameter indices.
    """
    allp = tuple(range(len(tf.tunable_names)))
    deps = {j: allp for j in range(tf.n_out)}
    for j in range(tf.model.m):
        deps[tf.idx["u_nom"] + j] = ()
    logs = [bb.logs[i] for bb in tf.barriers for i in range(bb.logs.numel())]
    for i, e in enumerate(logs):
        if tf._p_tun.numel():
            sp = ca.jacobian(e, tf._p_tun).sparsity()
            deps[tf.idx["logs"] + i] = tuple(sorted(set(sp.get_col())))
        else:
            deps[tf.idx["logs"] + i] = ()
    return deps


def prepare_function(tf, fname: str = "tbq_prepare") -> str:
    """C of ``static int fname(double* io, char* msg, int n)``: ``tb_filter_prepare`` on the filter's buffer
    ``io`` with the message of a refused value (naming the parameter or input).

    Parameters
    ----------
    tf : SafetyFilter
        The filter (with tunable parameters, as :func:`~testbed.filters.tunable.tunable_filter` builds it).
    fname : str
        Name of the C function.

    Returns
    -------
    str
        C source.
    """
    return "".join([
        "#include <stdio.h>\n",
        names_array(f"{fname}_theta_names", tf.tunable_names),
        names_array(f"{fname}_u_names", tf.model.input_names),
        f"static const int {fname}_theta_pos[{max(1, len(tf.tunable_names))}] = "
        f"{{{', '.join(str(int(p)) for p in tf._tun_positive) or '0'}}};\n",
        f"""static int {fname}(double* io, char* msg, int n) {{
    int rc = tb_filter_prepare(io);
    if (rc > 0) {{
        snprintf(msg, (size_t)n, "tunable parameter %s = %g must be finite%s", {fname}_theta_names[rc - 1],
                 io[TB_PAR + rc - 1], {fname}_theta_pos[rc - 1] ? " and positive" : "");
    }} else if (rc == -1) {{
        snprintf(msg, (size_t)n, "the cost weights make H not positive definite");
    }} else if (rc < -1) {{
        snprintf(msg, (size_t)n, "input %s has its lower bound above its upper bound", {fname}_u_names[-rc - 2]);
    }}
    return rc;
}}
"""])


def _adapter(tf) -> str:
    return "".join([
        "\n/* ---- the C-form contract (testbed.native.cform) around the filter step ---- */\n",
        prepare_function(tf),
        """TB_EXPORT void tbx_reset(double* io) {
    io[TB_MEM] = 0.0; /* warm-start memory: the previous active sets */
    io[TB_MEM + 1] = 0.0;
}

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) { return tbq_prepare(io, msg, n); }

TB_EXPORT int tbx_eval(double* io) {
    tb_filter_step(io);
    return 0;
}

TB_EXPORT int tbx_advance(double* io) {
    (void)io; /* no internal state: the warm-start memory changes the work, not the result */
    return 0;
}
"""])


def qp_parameters(tf, base: int = 0) -> list[CVariable]:
    """The tunable parameters of filter ``tf`` as C-form variables, its buffer starting at ``base``.

    Parameters
    ----------
    tf : SafetyFilter
        The filter (with tunable parameters, as :func:`~testbed.filters.tunable.tunable_filter` builds it).
    base : int
        Offset of the filter's buffer in the C form's buffer.

    Returns
    -------
    list of CVariable
    """
    spec_par = tf.n_in + tf.n_out + 2 + base
    n_tm = tf._n_tun_model
    return [CVariable(nm, spec_par + j, un, float(val),
                      ("design-model parameter" if j < n_tm else "QP parameter")
                      + (" (> 0)" if tf._tun_positive[j] else ""), positive=bool(tf._tun_positive[j]))
            for j, (nm, un, val) in enumerate(zip(tf.tunable_names, tf.tunable_units, tf.tunable_values))]


def safety_filter_form(filt, *, tunable: bool = True) -> CForm:
    """The :class:`CForm` of ``filt`` (module docstring); ``tunable`` rebuilds it with tunable gains first.

    Parameters
    ----------
    filt : SafetyFilter
        The filter.
    tunable : bool
        Whether class-K gains, limits, weights and bounds become FMU parameters.

    Returns
    -------
    CForm
    """
    from testbed.filters.policies import Backup
    from testbed.filters.tunable import tunable_filter

    if isinstance(filt.policy, Backup) and not filt.policy.symbolic:
        raise ExportError(f"filter {filt.name!r} uses a Backup policy whose controller is a Python callable: it "
                          "cannot be exported; give the backup as a casadi expression (Backup(expr=...)), or use "
                          "Slack or ClipNominal")
    tf = tunable_filter(filt, compiled=False) if tunable else filt
    spec = tf.c_spec()
    src = TB_EXPORT_PREAMBLE + tf.c_source_text() + _adapter(tf)
    size = spec["dat_off"] + tf._n_dat
    model = tf.model
    n, k, m = model.n, len(tf.param_port_names), model.m
    starts = [0.0] * n + [float(v) for v in tf.param_port_values] + [0.0] * m
    kinds = ["state"] * n + ["measured parameter"] * k + ["nominal command"] * m
    inputs = [CVariable(nm, i, un, st, ds) for i, (nm, un, st, ds) in
              enumerate(zip(tf.input_names, tf.input_units, starts, kinds))]
    params = qp_parameters(tf)
    deps, tdeps = tf.output_dependencies(), tunable_dependencies(tf)
    skip = set(range(tf.idx["u_nom"], tf.idx["u_nom"] + m))
    integer = integer_outputs(tf)
    outputs = [CVariable(nm, tf.n_in + j, un, 0.0, output_description(tf, j), deps=tuple(deps[j]),
                         init_deps=tuple(tdeps[j]),
                         bounds=(float(tf.u_min[j]), float(tf.u_max[j])) if j < m else None,
                         type="Int32" if j in integer else "Float64")
               for j, (nm, un) in enumerate(zip(tf.output_names, tf.output_units)) if j not in skip]
    return CForm(name=filt.name, kind=f"safety filter {filt.name!r}: {tf.describe_rows()}",
                 engine=f"C: casadi-generated rows, {tf.backend.name} QP, policy {tf.policy.name}",
                 source=src, n_io=size + 1, h_offset=size, inputs=inputs, parameters=params, outputs=outputs)
