"""Explicit (closed-form) safety filter for one affine row.

For a single row ``a . u >= b`` and no bounds, the minimizer of
``(u - u*)' H (u - u*)`` is (Ames et al. 2017; Maiani et al. Lemma 2, eq. 6) ::

    u = u* + max(0, b - a . u*) H^{-1} a' / (a H^{-1} a'),

which in the normal form of :mod:`testbed.filters.qp` is ``y = max(0, d) c``.
With ``H = I`` and the ACC case 2 data this is exactly the benchmark's
``u = k + max(0, -(Lf h + Lg h k + alpha(h))) Lg h' / |Lg h|^2``.

Box clipping is added only where it is provably exact:

* one decision variable (``nz = 1``): the feasible set is an interval,
  ``[max(lo, row bound), hi]`` or the mirror, and projecting ``u*`` onto it
  is the QP solution (empty interval: infeasible);
* ``H`` diagonal and the row structurally involving one input only: the
  problem separates per coordinate, the row's coordinate is the 1-D case and
  every other coordinate is the nominal clipped to its box.

Anything else (two rows, a CLF slack, a coupled row with bounds) is refused
at build time with the reason; use ``backend="active_set"``.
"""

from __future__ import annotations

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.filters.qp import PRIMAL_TOL, Backend, QPStructure, Status


class ClosedFormBackend(Backend):
    """Explicit single-row filter; compilable to C.

    Parameters
    ----------
    row_support : sequence of int, optional
        Inputs the row can structurally depend on (set by the filter from the
        casadi sparsity of the row); needed for the separable bounded case.
    """

    name = "closed_form"
    compilable = True

    def __init__(self) -> None:
        self.row_support: list[int] | None = None
        self.mode = "free"

    @staticmethod
    def eligibility(struct: QPStructure, row_support: list[int] | None) -> str | None:
        """``None`` when the closed form is exact for ``struct``, else the reason why not.

        Parameters
        ----------
        struct : QPStructure
            The filter's QP structure.
        row_support : list of int or None
            The inputs the CBF row can involve (its nonzero columns), when known.

        Returns
        -------
        str or None
        """
        if struct.nd:
            return "the closed form cannot handle a CLF slack"
        if struct.nr != 1 or struct.n_cbf != 1:
            return f"the closed form handles exactly one CBF row, the filter has {struct.nr} rows"
        if struct.nb == 0:
            return None
        if struct.nz == 1:
            return None
        if not struct.d_diagonal:
            return "with input bounds and several inputs, the closed form needs a diagonal weight H"
        if row_support is None or len(row_support) != 1:
            return ("with input bounds and several inputs, clipping is exact only when the row involves "
                    f"one input; it involves inputs {row_support}")
        return None

    def prepare(self, struct: QPStructure) -> None:
        super().prepare(struct)
        why = self.eligibility(struct, self.row_support)
        if why is not None:
            raise ConfigurationError(f"closed-form backend not applicable: {why}")
        if struct.nb == 0:
            self.mode = "free"
        elif struct.nz == 1:
            self.mode = "interval"
        else:
            self.mode = "separable"
            self.var = self.row_support[0]

    def solve(self, C, d, valid):
        if not np.all(np.isfinite(C)) or not np.all(np.isfinite(d)):
            return Status.SOLVER_FAILURE, None, []
        st = self.struct
        nz = st.nz
        row_ok = bool(valid[0])  # a vanishing row is a satisfied constant here (checked by the caller)
        if self.mode == "free":
            if not row_ok:
                return Status.ACTIVE, np.zeros(nz), []
            return Status.ACTIVE, max(0.0, d[0]) * C[0], [0]
        # per-coordinate intervals lo_j <= y_j <= hi_j from bounds (D diagonal or nz == 1)
        lo, hi = np.full(nz, -np.inf), np.full(nz, np.inf)
        lo_idx, hi_idx = [-1] * nz, [-1] * nz
        for k in range(st.nb):
            i = st.nr + k
            j = int(np.argmax(np.abs(C[i])))
            c = C[i, j]
            if c > 0:
                if d[i] / c > lo[j]:
                    lo[j], lo_idx[j] = d[i] / c, i
            else:
                if d[i] / c < hi[j]:
                    hi[j], hi_idx[j] = d[i] / c, i
        j = 0 if self.mode == "interval" else self.var
        c, dr = C[0, j], d[0]
        row_lo = row_hi = None
        if row_ok and c > 0:
            row_lo = dr / c
        elif row_ok:
            row_hi = dr / c
        lo_j, hi_j, lo_src, hi_src = lo[j], hi[j], lo_idx[j], hi_idx[j]
        if row_lo is not None and row_lo > lo_j:
            lo_j, lo_src = row_lo, 0
        if row_hi is not None and row_hi < hi_j:
            hi_j, hi_src = row_hi, 0
        if lo_j > hi_j + PRIMAL_TOL:
            return Status.INFEASIBLE, None, []
        y = np.clip(np.zeros(nz), lo, hi)
        active = [lo_idx[t] for t in range(nz) if y[t] > 0 and t != j] + \
                 [hi_idx[t] for t in range(nz) if y[t] < 0 and t != j]
        yj = min(max(0.0, lo_j), hi_j)
        y[j] = yj
        if yj > 0:
            active.append(lo_src)
        elif yj < 0:
            active.append(hi_src)
        return Status.ACTIVE, y, sorted(active)
