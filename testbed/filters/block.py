"""The safety filter as a co-simulation block.

Ports (in this order):

* inputs: one per design-model state (``model.state_names``), one per
  parameter (``model.param_names``, start value = the model's default), one
  nominal command per input (``"<u>_nom"``);
* outputs: the filtered command (``model.input_names``), then the signals
  ``"<u>_nom"`` (the nominal, echoed), ``"<clf>.delta"``, ``status``
  (0 inactive, 1 active, 2 infeasible, 3 solver_failure), ``active_set``
  (bit mask over :attr:`SafetyFilter.constraint_names`), ``n_active``,
  ``policy`` (0 none, 1 slack, 2 clip, 3 backup), ``solve_time`` [s],
  ``slack`` (largest CBF row violation of the returned command),
  ``"<barrier>.h"`` / ``"<barrier>.psi<i>"`` / ... (logged values),
  ``"<row>.margin"`` (``a.u - b``), ``"<barrier>.power"`` (energy barriers),
  ``clip`` (how far the final clip to the hard input bounds moved the
  command: whatever the policy, the applied command is inside the bounds).

The block has direct feedthrough: the filtered command depends on the
inputs at the same instant, so :meth:`output_dependencies` declares it (and,
from the casadi sparsity, that a logged ``h`` depends only on the states it
involves, and the nominal echo only on the nominal).  It has no state of its
own beyond the warm-start memory of the active-set solver.

A filter step runs once per new set of inputs (a dirty flag set by the
setters), so reading several output groups at one instant costs one solve.
On the C engine the step is one C call on the block's own buffer (through the step-loop
extension, :mod:`testbed.native.fastcall`, or ctypes without it).
Outcomes are counted per simulation step in :meth:`do_step` (:attr:`counts`).
"""

from __future__ import annotations

from collections.abc import Sequence

from testbed.barriers.base import Barrier
from testbed.barriers.model import DesignModel
from testbed.core.block import BufferedBlock, Port
from testbed.core.errors import ConfigurationError
from testbed.filters.filter import SafetyFilter
from testbed.filters.policies import POLICY_NAMES, Backup
from testbed.filters.qp import Status


class SafetyFilterBlock(BufferedBlock):
    """A :class:`SafetyFilter` with ports.

    Parameters
    ----------
    name : str
        Block name.
    design_model : DesignModel
        The model the barriers are written on.
    barriers : Barrier or sequence of Barrier
    filter : SafetyFilter, optional
        An already built filter (then ``design_model`` and ``barriers`` must
        be omitted).
    step_size : float, optional
        Block step (default: the communication step).
    bypass : bool
        Pass the nominal command through unchanged (the unprotected reference run of a comparison):
        the filter still evaluates every barrier (``h``, ``psi`` outputs), the margins and ``slack``
        are those of the nominal command, and ``status``, ``active_set``, ``n_active`` and ``policy``
        are 0.
    **filter_options
        Passed to :class:`SafetyFilter` (``clf``, ``weight``, ``backend``,
        ``policy``, ``compiled``, ``u_min``, ``u_max``).

    Examples
    --------
    >>> blk = SafetyFilterBlock("cbf", model, [ZeroingCBF(h, 5.0)], backend="active_set")  # doctest: +SKIP
    >>> diagram.insert(blk, on="plant.u", input="u_nom", output="u")                        # doctest: +SKIP
    """

    def __init__(
        self,
        name: str,
        design_model: DesignModel | None = None,
        barriers: Barrier | Sequence[Barrier] | None = None,
        *,
        filter: SafetyFilter | None = None,  # noqa: A002 - the natural name
        step_size: float | None = None,
        bypass: bool = False,
        **filter_options,
    ) -> None:
        if filter is None:
            if design_model is None or barriers is None:
                raise ConfigurationError(f"block {name!r}: give design_model and barriers, or filter=")
            filter = SafetyFilter(design_model, barriers, name=name, **filter_options)
        elif design_model is not None or barriers is not None or filter_options:
            raise ConfigurationError(f"block {name!r}: with filter=, do not pass a model, barriers or options")
        self.filter = f = filter
        model = f.model
        kp = len(f.param_port_names)
        starts = [0.0] * model.n + [float(v) for v in f.param_port_values] + [0.0] * model.m
        descr = ["state"] * model.n + ["parameter"] * kp + ["nominal command"] * model.m
        inputs = [Port(nm, un, st, ds) for nm, un, st, ds in zip(f.input_names, f.input_units, starts, descr)]
        outputs = [Port(nm, un) for nm, un in zip(f.output_names, f.output_units)]
        super().__init__(name, inputs, outputs, step_size=step_size)
        self.n_in, self.n_out = f.n_in, f.n_out
        self._dirty = [True]
        self._counts = [0, 0, 0, 0]
        self._policy_counts = [0, 0, 0, 0]
        self._backup = f.policy if isinstance(f.policy, Backup) and not f.policy.symbolic else None
        self.bypass = bool(bypass)
        self._make_engine()

    # -- engine ------------------------------------------------------------------
    def _make_engine(self) -> None:
        f = self.filter
        n_in, n_out = self.n_in, self.n_out
        dirty = self._dirty
        st_idx = n_in + f.idx["status"]
        pol_idx = n_in + f.idx["policy"]
        if f.compiled_step is not None:
            io = f.compiled_step.new_buffer()
            run = f.compiled_step.runner(io)
            if self._backup is None:
                def compute() -> None:
                    run()
                    dirty[0] = False
            else:
                backup = f._apply_backup_c

                def compute() -> None:
                    run()
                    if io[pol_idx] == 3.0:
                        backup(io)
                    dirty[0] = False
        else:
            io = [0.0] * (n_in + n_out)
            step = f.python_step

            def compute() -> None:
                io[n_in:n_in + n_out] = step(io[0:n_in])
                dirty[0] = False
        if self.bypass:
            compute = self._bypassed(io, f)
        self._io, self._compute = io, compute
        self._st_idx, self._pol_idx = st_idx, pol_idx
        for i, p in enumerate(self.inputs):
            io[i] = p.start

    def _bypassed(self, io, f: SafetyFilter):
        n_in, n_out, m = self.n_in, self.n_out, f.model.m
        dirty = self._dirty
        u0, nom0 = n_in + f.idx["u"], f.model.n + len(f.param_port_names)
        st = n_in + f.idx["status"]
        if f.compiled_step is not None:
            lib = f.compiled_step._lib
            resignal = lib.tb_filter_resignal

            def compute() -> None:
                io[u0:u0 + m] = io[nom0:nom0 + m]
                io[st] = 0.0
                io[st + 3] = 0.0  # policy
                resignal(io)
                dirty[0] = False
            return compute
        signals = f.signals_for

        def compute_py() -> None:
            io[n_in:n_in + n_out] = signals(io[0:n_in], io[nom0:nom0 + m])
            dirty[0] = False
        return compute_py

    # -- structure ---------------------------------------------------------------
    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return self.filter.output_dependencies()

    # -- lifecycle ---------------------------------------------------------------
    def initialize(self, t0: float) -> None:
        self.reset_counts()
        io = self._io
        cs = self.filter.compiled_step
        if cs is not None:
            for i in range(cs.mem_off, cs.par_off):
                io[i] = 0.0  # warm-start memory
            cs.copy_parameters(io)  # tunable parameters as the filter has them now
        self._dirty[0] = True

    def do_step(self, t: float, h: float) -> None:
        if self._dirty[0]:
            self._compute()
        io = self._io
        self._counts[int(io[self._st_idx])] += 1
        pol = int(io[self._pol_idx])
        if pol:
            self._policy_counts[pol] += 1

    # -- C form ----------------------------------------------------------------------
    def c_form_refusal(self) -> str | None:
        """Why this block has no C form (None when it has one)."""
        if self.bypass:
            return "it is bypassed (bypass = true passes the nominal command through); export the filter itself"
        pol = self.filter.policy
        if isinstance(pol, Backup) and not pol.symbolic:
            return ("its Backup policy calls a Python controller, which cannot be exported (give the backup law as "
                    "an expression, Backup(expr=...))")
        return None

    def c_form(self, *, step_size: float | None = None):
        """The filter's :class:`~testbed.native.cform.CForm` (:mod:`testbed.filters.cform`).

        Parameters
        ----------
        step_size : float, optional
            The export's communication step [s] (the filter is stateless: it only sets the FMU's default).

        Returns
        -------
        CForm
        """
        from testbed.native.cform import ExportError

        why = self.c_form_refusal()
        if why:
            raise ExportError(f"block {self.name!r}: {why}")
        return self.filter.c_form()

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """Lower and upper bounds of the filtered command, in output order (the parked-filter health check)."""
        return list(self.filter.u_min), list(self.filter.u_max)

    # -- reporting ---------------------------------------------------------------
    @property
    def counts(self) -> dict[str, int]:
        """Simulation steps per status and per applied policy since :meth:`initialize`."""
        out = {Status(i).name.lower(): c for i, c in enumerate(self._counts)}
        out.update({f"policy_{POLICY_NAMES[i]}": self._policy_counts[i] for i in (1, 2, 3)})
        return out

    def reset_counts(self) -> None:
        """Zero the per-run status and policy counts."""
        self._counts[:] = [0, 0, 0, 0]
        self._policy_counts[:] = [0, 0, 0, 0]

    def describe(self) -> str:
        tag = ", bypassed" if self.bypass else ""
        return f"SafetyFilterBlock {self.name!r} ({self.filter.describe()}{tag})"
