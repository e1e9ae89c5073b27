"""Common structure of barrier (and Lyapunov) constraints.

Every barrier, whatever its type, reduces at a given state to affine rows in
the input, ::

    a(x, p) . u  >=  b(x, p)          (one row per constraint; a has shape (m,)),

and a CLF row additionally carries its own slack ``delta`` (``a . u + delta >= b``).
:meth:`Barrier.build` turns the symbolic definition into a
:class:`BuiltBarrier` holding the rows as SX expressions and ONE casadi
Function ``(x, p) -> (A, b, logs)`` that evaluates them together with the
logged values (``h``, the HOCBF functions ``psi_i``, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from testbed.barriers.model import DesignModel
from testbed.core.errors import ConfigurationError


@dataclass
class BuiltBarrier:
    """A barrier compiled against a design model.

    Attributes
    ----------
    name : str
        Barrier name (used for port and log names).
    kind : str
        ``"zeroing"``, ``"hocbf"``, ``"exponential"``, ``"reciprocal"``,
        ``"energy"``, ``"energy_reciprocal"``, ``"feasibility"`` or ``"clf"``.
    relative_degree : int
        Relative degree of the underlying function.
    A : casadi.SX, shape (rows, m)
        Input coefficients of each row.
    b : casadi.SX, shape (rows, 1)
        Right-hand sides: the rows read ``A u (+ delta) >= b``.
    slack : bool
        Whether each row has its own free slack ``delta`` (CLF rows).
    penalty : float
        Weight of ``delta**2`` in the cost (CLF only).
    log_names : tuple of str
        Names of the logged values, for example ``("h", "psi1")``.
    logs : casadi.SX, shape (len(log_names), 1)
        The logged values as functions of ``(x, p)``.
    velocity : casadi.SX or None, shape (m, 1)
        For energy-based barriers: the generalized velocity ``q'`` whose
        product with the filter correction gives the injected power
        ``q' . (u - u_nom)`` (Maiani et al., eq. 14).
    function : casadi.Function
        ``(x, p) -> (A, b, logs)``.
    info : dict
        Intermediate symbolic quantities (Lie derivatives, ``psi`` chain),
        for inspection and tests.
    """

    name: str
    kind: str
    relative_degree: int
    A: ca.SX
    b: ca.SX
    slack: bool
    penalty: float
    log_names: tuple[str, ...]
    logs: ca.SX
    velocity: ca.SX | None
    function: ca.Function
    info: dict = field(default_factory=dict)

    @property
    def rows(self) -> int:
        """Number of QP rows the barrier contributes (1)."""
        return self.A.size1()

    def evaluate(self, x, p=()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Numerical ``(A, b, logs)`` at a state (reference path, slow: ~30 us).

        Parameters
        ----------
        x : array_like, shape (n,)
            Design-model state.
        p : array_like, shape (k,)
            The model's parameters (default none).

        Returns
        -------
        tuple of ndarray
            The row ``A`` (1, m) and right-hand side ``b`` (1,) of ``A u >= b``, and the logged values.
        """
        A, b, logs = self.function(np.asarray(x, float), np.asarray(p, float))
        return np.array(A, float), np.array(b, float).ravel(), np.array(logs, float).ravel()


class Barrier:
    """Base class: a safety (or Lyapunov) constraint defined on a design model.

    Parameters
    ----------
    name : str
        Used in port names (``"<name>.h"``) and messages; no dots.
    """

    kind = "barrier"

    def __init__(self, name: str) -> None:
        if not name or "." in name or " " in name:
            raise ConfigurationError(f"barrier name {name!r} must be non-empty without dots or spaces")
        self.name = name

    def build(self, model: DesignModel) -> BuiltBarrier:
        """Build the QP row of this barrier on a design model (symbolic, once per filter).

        Parameters
        ----------
        model : DesignModel
            The control-affine model ``x' = f(x, p) + g(x, p) u`` the barrier is written on.

        Returns
        -------
        BuiltBarrier
            The row ``A(x, p) u >= b(x, p)`` as casadi expressions, its relative degree and logged values.
        """
        raise NotImplementedError

    def _finish(self, model: DesignModel, kind: str, r: int, a: ca.SX, b: ca.SX, log_names, logs,
                *, slack: bool = False, penalty: float = 0.0, velocity=None, info=None) -> BuiltBarrier:
        A = ca.densify(ca.SX(a))
        if A.size1() != 1 and A.size2() == 1 and model.m == 1:
            A = A.T
        if A.shape != (1, model.m):
            raise ConfigurationError(f"barrier {self.name!r}: row has shape {A.shape}, expected (1, {model.m})")
        b = ca.densify(ca.SX(b))
        logs = ca.densify(ca.vertcat(*logs)) if logs else ca.SX(0, 1)
        vel = None
        if velocity is not None:
            vel = ca.densify(ca.SX(velocity))
            if vel.numel() != model.m:
                raise ConfigurationError(
                    f"barrier {self.name!r}: velocity has {vel.numel()} entries, the model has {model.m} inputs "
                    f"(the injected power q'.u_safe needs one velocity per input)"
                )
            vel = ca.reshape(vel, model.m, 1)
        fn = ca.Function(f"barrier_{self.name}", [model.x, model.p], [A, b, logs],
                         ["x", "p"], ["A", "b", "logs"])
        return BuiltBarrier(self.name, kind, r, A, b, slack, float(penalty), tuple(log_names), logs, vel, fn,
                            info or {})

    def describe(self) -> str:
        """The barrier's type and name."""
        return f"{type(self).__name__} {self.name!r}"
