"""Infeasibility policies: what a safety filter does on a step where no command satisfies every row.

Infeasibility is never silent: the policy applied is reported in the filter's ``policy`` output (its
:attr:`~InfeasibilityPolicy.code`) and counted, and the applied command stays within the hard input bounds.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from testbed.core.errors import ConfigurationError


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
