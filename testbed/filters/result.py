"""The decoded outcome of one safety-filter step (:meth:`testbed.filters.SafetyFilter.solve`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.filters.qp import Status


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
