"""Blocks of the Breeden-Panagou comparison: the NMPC filter, and the timing of ECBF, PCBF and NMPC in one run.

* :class:`NMPCFilterBlock`: a :class:`~testbed.predictive.nmpc.NMPCFilter` as a
  filter block (inputs: the design model's states, then ``<u>_nom``; outputs
  :attr:`NMPCFilter.output_names`).  One solve per new set of inputs.
* :class:`FilterTimingBlock`: the seed's timing table ("Average control
  computation times: ECBF 0.0011 s, PCBF 0.0061 s, NMPC 0.40 s") measured in
  the run itself.  At every ``every``-th step it calls the three filters of
  the intersection case on the same state and nominal command, each on its own
  fastest path in this project (the ECBF's generated C step, the PCBF's C
  engine, the NMPC's IPOPT solve with its own warm start), timing each call
  alone with ``perf_counter_ns``; it applies none of them.  Outputs: the mean
  time per call of each [s] on the same states in the same process (its ratios
  are the seed's table).  The time outputs are wall-clock figures: their names
  end in ``solve_time_s``, so a campaign writes them to ``timings.csv``, never
  to ``timeseries.csv`` or ``summary.csv``, which stay reproducible bit for
  bit; they are reported, not judged (speed claims are benchmarks:
  ``testbed bench predictive``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from testbed.core.block import BufferedBlock, Port, PythonBlock
from testbed.core.errors import ConfigurationError
from testbed.metrics.status import FilterStatus

__all__ = ["FilterTimingBlock", "NMPCFilterBlock"]


class NMPCFilterBlock(BufferedBlock):
    """An NMPC safety filter as a block (see :mod:`testbed.predictive.nmpc`).

    Parameters
    ----------
    name : str
        Block name.
    nmpc : NMPCFilter
        The filter.
    state_units, input_units : sequence of str, optional
        Port units.
    h_unit : str
        Unit of ``h``.
    step_size : float, optional
    """

    def __init__(self, name: str, nmpc, *, state_units: Sequence[str] | None = None,
                 input_units: Sequence[str] | None = None, h_unit: str = "", step_size: float | None = None) -> None:
        e = nmpc
        su = list(state_units) if state_units is not None else [""] * e.n
        iu = list(input_units) if input_units is not None else [""] * e.m
        if len(su) != e.n or len(iu) != e.m:
            raise ConfigurationError(f"block {name!r}: expected {e.n} state units and {e.m} input units")
        inputs = [Port(s, u, 0.0, "state") for s, u in zip(e.state_names, su)]
        inputs += [Port(f"{s}_nom", u, 0.0, "nominal command") for s, u in zip(e.input_names, iu)]
        units = dict(zip(e.input_names, iu))
        units.update({f"{s}_nom": u for s, u in zip(e.input_names, iu)})
        units.update({"h": h_unit, "h_min_plan": h_unit, "solve_time": "s"})
        super().__init__(name, inputs, [Port(o, units.get(o, "")) for o in e.output_names], step_size=step_size)
        self.nmpc = e
        self.n_in, self.n_out = e.n_in, e.n_out
        io = [0.0] * (self.n_in + self.n_out)
        dirty = [True]
        n_in, n_out = self.n_in, self.n_out
        step = e.step

        def compute() -> None:
            io[n_in:n_in + n_out] = step(io[0:n_in])
            dirty[0] = False
        self._io, self._dirty, self._compute = io, dirty, compute
        self._st = n_in + e.idx["status"]
        self._counts = [0] * len(FilterStatus)

    def initialize(self, t0: float) -> None:
        self.nmpc.reset()
        self._counts[:] = [0] * len(FilterStatus)
        self._dirty[0] = True

    def do_step(self, t: float, h: float) -> None:
        if self._dirty[0]:
            self._compute()
        self._counts[int(self._io[self._st])] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Simulation steps per status since :meth:`initialize`."""
        return {s.name.lower(): self._counts[int(s)] for s in FilterStatus}

    def command_bounds(self) -> tuple[list[float], list[float]]:
        """Input bounds of the filtered command (the parked-filter health check)."""
        return list(self.nmpc.u_min), list(self.nmpc.u_max)

    def describe(self) -> str:
        return f"NMPCFilterBlock {self.name!r} ({self.nmpc.describe()})"


class FilterTimingBlock(PythonBlock):
    """Time ECBF, PCBF and NMPC on the same inputs at every ``every``-th step (module docstring).

    Inputs: the states and ``<u>_nom`` (the layout of the filters).  Outputs:
    ``ecbf_solve_time_s``, ``pcbf_solve_time_s``, ``nmpc_solve_time_s`` (mean
    time per call so far [s], wall clock), ``calls`` (calls per filter so far)
    and ``nmpc_failures`` (NMPC solves IPOPT did not report as converged).  The
    first call of each filter (cold caches, the NMPC's cold start) is not counted.

    Parameters
    ----------
    name : str
        Block name.
    ecbf : SafetyFilter
        Compiled ECBF filter (its C step is timed).
    pcbf : PredictiveEngine
        PCBF on the C engine.
    nmpc : NMPCFilter
    state_names, input_names : sequence of str
    state_units, input_units : sequence of str
    every : int
        Time the filters at every ``every``-th step.
    step_size : float, optional
    """

    def __init__(self, name: str, ecbf, pcbf, nmpc, *, state_names: Sequence[str], input_names: Sequence[str],
                 state_units: Sequence[str], input_units: Sequence[str], every: int = 1,
                 step_size: float | None = None) -> None:
        if int(every) < 1:
            raise ConfigurationError(f"block {name!r}: every must be >= 1, got {every}")
        if ecbf.compiled_step is None or pcbf._lib is None:
            raise ConfigurationError(f"block {name!r}: the timing needs the C engines of the ECBF and the PCBF "
                                     f"({ecbf.describe()}; {pcbf.describe()})")
        ins = [(s, u) for s, u in zip(state_names, state_units)]
        ins += [(f"{s}_nom", u) for s, u in zip(input_names, input_units)]
        outs = [("ecbf_solve_time_s", "s"), ("pcbf_solve_time_s", "s"), ("nmpc_solve_time_s", "s"), ("calls", ""),
                ("nmpc_failures", "")]
        super().__init__(name, ins, outs, feedthrough=False, step_size=step_size)
        self.every = int(every)
        self.ecbf, self.pcbf, self.nmpc = ecbf, pcbf, nmpc
        self.n = len(state_names)
        self._ecbf_io = ecbf.compiled_step.new_buffer()
        self._ecbf_run = ecbf.compiled_step.runner(self._ecbf_io)
        self._n_ecbf_in = ecbf.model.n + len(ecbf.param_port_names) + ecbf.model.m
        if self._n_ecbf_in != len(ins):
            raise ConfigurationError(f"block {name!r}: the ECBF takes {self._n_ecbf_in} inputs, the block has "
                                     f"{len(ins)}")
        self._pcbf_step = pcbf.make_step()
        self._reset()

    def _reset(self) -> None:
        self._k = 0
        self._sum = [0.0, 0.0, 0.0]
        self._calls = 0
        self._failures = 0
        self._warm = False
        self.nmpc.reset()

    def initialize(self, t0: float) -> None:
        self._reset()

    def _means(self) -> list[float]:
        c = self._calls
        return [s / c for s in self._sum] if c else [0.0, 0.0, 0.0]

    def outputs_at(self, t, u):
        return (*self._means(), float(self._calls), float(self._failures))

    def update(self, t, h, u):
        k = self._k
        self._k = k + 1
        if k % self.every:
            return
        vals = list(u)
        io, run = self._ecbf_io, self._ecbf_run
        ns = time.perf_counter_ns
        t0 = ns()
        io[0:len(vals)] = vals
        run()
        t1 = ns()
        self._pcbf_step(vals)
        t2 = ns()
        _, status, _ = self.nmpc.solve(vals[: self.n], vals[self.n:])
        t3 = ns()
        if not self._warm:  # the first call of each warms caches and the NMPC's start: not counted
            self._warm = True
            return
        self._sum[0] += 1e-9 * (t1 - t0)
        self._sum[1] += 1e-9 * (t2 - t1)
        self._sum[2] += 1e-9 * (t3 - t2)
        self._calls += 1
        if status == int(FilterStatus.SOLVER_FAILURE):
            self._failures += 1
