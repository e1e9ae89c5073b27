"""Exceptions of the co-simulation core.

Every error names the thing that is wrong (block, port, variable, file) and,
when it happens during a run, the simulation time.  A run that fails keeps
what it recorded: :class:`SimulationError` carries the partial result.
"""

from __future__ import annotations

from typing import Any


class TestbedError(Exception):
    """Base class of all testbed errors."""


class ConfigurationError(TestbedError):
    """A diagram, block or model is set up wrongly (caught before any step)."""


class AlgebraicLoopError(ConfigurationError):
    """Direct-feedthrough connections form a cycle.

    Attributes
    ----------
    loop : list of str
        The ports of the cycle, in order, as ``"block.port"``.
    """

    def __init__(self, loop: list[str]) -> None:
        self.loop = loop
        super().__init__("algebraic loop through " + " -> ".join(loop + loop[:1]))


class SimulationError(TestbedError):
    """A block failed during a run.

    Parameters
    ----------
    message : str
        What went wrong; the block and the time are prefixed to it.

    Attributes
    ----------
    block : str
        Name of the block that failed.
    time : float
        Simulation time in seconds at which it failed.
    result : SimulationResult or None
        Everything recorded up to the failure.
    """

    def __init__(self, message: str, *, block: str, time: float, result: Any = None) -> None:
        self.block = block
        self.time = time
        self.result = result
        super().__init__(f"block {block!r} at t = {time:.6g} s: {message}")


class NonFiniteValueError(SimulationError):
    """An output became NaN or infinite."""


class TerminationRequested(TestbedError):
    """A block asks to end the run early (an FMU's ``terminateSimulation``, an FMI 2.0 ``fmi2Terminated`` status).

    The simulator ends the run as ``completed_early``: every sample up to ``time`` is kept, and the
    result's message names the block, the time and ``reason``.  This is not a failure.

    Attributes
    ----------
    reason : str
        What asked for it (the FMI call and flag).
    time : float
        Simulation time [s] the block had reached when it asked.
    """

    def __init__(self, reason: str, time: float) -> None:
        self.reason = reason
        self.time = float(time)
        super().__init__(f"termination requested at t = {self.time:.6g} s ({reason})")
