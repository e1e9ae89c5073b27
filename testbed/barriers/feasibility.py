"""Feasibility constraint of Xiao, Cassandras & Belta (survey, Sec. 3.2, eq. 10).

With input bounds, a CBF row ``L_f b + L_g b u + alpha(b) >= 0`` can conflict
with ``u_min <= u <= u_max``: near the boundary the required input may lie
beyond the bound.  The survey's remedy is an extra barrier ::

    b_F(x) = L_f b(x) + alpha(b(x)) + L_g b(x) u_F  >= 0,          (eq. 10)

where ``u_F`` is the input corner the CBF relies on (``u_min`` when the row
needs a negative input, as in braking): ``b_F >= 0`` says the bounded input
can still satisfy the CBF row.  ``b_F`` is enforced by its own (HO)CBF and
added to the QP.  For an HOCBF the survey's ``b`` is the last function of the
chain, ``psi_{r-1}``, which is what :class:`FeasibilityCBF` uses.

Assumption (as in the survey): the sign of each entry of ``L_g b`` does not
change on the region of interest, so one fixed corner ``u_F`` is the right
one; the builder checks this sign on the model's sample box and says so when
it does change.  The survey's further "sufficient conditions" (reformulating
``b_F`` so that it cannot itself conflict with the bounds) are problem
specific and not automated here.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.barriers.cbf import ZeroingCBF
from testbed.barriers.classk import ClassK
from testbed.barriers.model import DesignModel
from testbed.core.errors import ConfigurationError


class FeasibilityCBF(Barrier):
    """The survey's feasibility constraint (eq. 10) of a zeroing CBF/HOCBF, as a barrier.

    Parameters
    ----------
    base : ZeroingCBF
        The barrier whose row must stay compatible with the input bounds.
    corner : {"min", "max"} or sequence of float
        ``u_F``: ``"min"`` is the model's ``u_min``, ``"max"`` its ``u_max``,
        or explicit values (shape (m,), finite).
    alpha : ClassK, float or sequence
        Class-K function(s) of the CBF that enforces ``b_F >= 0``.
    name : str
        Default ``"<base>_feas"``.

    Notes
    -----
    Logged values: as for a :class:`ZeroingCBF` on ``b_F``.
    """

    kind = "feasibility"

    def __init__(self, base: ZeroingCBF, corner: str | Sequence[float] = "min",
                 alpha: ClassK | float | Sequence = 1.0, *, name: str | None = None) -> None:
        super().__init__(name or f"{base.name}_feas")
        if not isinstance(base, ZeroingCBF):
            raise ConfigurationError(f"feasibility constraint {self.name!r}: base must be a ZeroingCBF")
        self.base, self.corner, self.alpha = base, corner, alpha

    def feasibility_function(self, model: DesignModel) -> ca.SX:
        """``b_F(x, p)`` of eq. (10), scalar SX.

        Parameters
        ----------
        model : DesignModel
            The design model.

        Returns
        -------
        casadi.SX
        """
        built = self.base.build(model)
        if isinstance(self.corner, str):
            if self.corner not in ("min", "max"):
                raise ConfigurationError(f"{self.name!r}: corner must be 'min', 'max' or values")
            uf = model.u_min if self.corner == "min" else model.u_max
        else:
            uf = np.asarray(self.corner, float).ravel()
        if uf.size != model.m or not np.all(np.isfinite(uf)):
            raise ConfigurationError(
                f"feasibility constraint {self.name!r}: the corner u_F must have {model.m} finite values, "
                f"got {uf} (does the model have finite input bounds?)"
            )
        lgfn = ca.Function("lg", [model.x, model.p], [built.A])
        signs = np.array([np.sign(np.array(lgfn(x, model.param_values), float).ravel())
                          for x in model.sample_states(64)])
        changing = [model.input_names[j] for j in range(model.m)
                    if np.any(signs[:, j] > 0) and np.any(signs[:, j] < 0)]
        self.sign_changes = changing
        # psi_r evaluated at u_F: A u_F - b  (the row reads A u >= b)
        return ca.mtimes(built.A, ca.DM(uf)) - built.b

    def build(self, model: DesignModel) -> BuiltBarrier:
        bf = self.feasibility_function(model)
        inner = ZeroingCBF(bf, self.alpha, name=self.name)
        built = inner.build(model)
        built.kind = "feasibility"
        built.info["b_F"] = bf
        built.info["sign_changes"] = self.sign_changes
        return built
