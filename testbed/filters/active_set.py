"""Exact active-set enumeration for the small QPs of a safety filter.

Problem (normal form, :mod:`testbed.filters.qp`): ``min |y|^2`` subject to
unit rows ``c_i . y >= d_i``.  It is strictly convex, so a point is optimal
if and only if it satisfies the KKT conditions, and the KKT conditions with
active set ``S`` (rows linearly independent) read ::

    y = C_S' lam,   (C_S C_S') lam = d_S,   lam >= 0,   C y >= d.

The method tries active sets until one satisfies all of them: first the one
of the previous step (warm start: in a simulation the active set rarely
changes), then every subset of size 1, 2, ..., nz without an exclusive pair
(the two bounds of one input).  Since an optimum always has a linearly
independent active subset carrying its multipliers, the enumeration is exact:
it finds the optimum whenever the problem is feasible, and when no subset
passes the problem is infeasible (up to the tolerances of
:mod:`testbed.filters.qp`).  Work per subset: one Cholesky of a ``k x k``
Gram block (``k <= nz``), and ``nc`` dot products of length ``k``.

This module is the Python reference; the compiled path runs the same
algorithm in C (``csrc/tb_qp.c``).
"""

from __future__ import annotations

import math

import numpy as np

from testbed.filters.qp import DUAL_TOL, PIVOT_TOL, PRIMAL_TOL, Backend, QPStructure, Status, subsets_table


def _chol_solve(G: list[list[float]], rhs: list[float]) -> list[float] | None:
    k = len(rhs)
    L = [[0.0] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            s = G[i][j]
            for t in range(j):
                s -= L[i][t] * L[j][t]
            if i == j:
                if s <= PIVOT_TOL:
                    return None
                L[i][i] = math.sqrt(s)
            else:
                L[i][j] = s / L[j][j]
    z = [0.0] * k
    for i in range(k):
        s = rhs[i]
        for t in range(i):
            s -= L[i][t] * z[t]
        z[i] = s / L[i][i]
    x = [0.0] * k
    for i in reversed(range(k)):
        s = z[i]
        for t in range(i + 1, k):
            s -= L[t][i] * x[t]
        x[i] = s / L[i][i]
    return x


def kkt_candidate(gram: np.ndarray, d: np.ndarray, valid: np.ndarray, subset) -> np.ndarray | None:
    """Multipliers of ``subset`` if it satisfies the KKT conditions, else None.

    Parameters
    ----------
    gram : ndarray, shape (nc, nc)
        ``C C'`` of the normal form.
    d : ndarray, shape (nc,)
        Normal-form right-hand sides.
    valid : ndarray of bool, shape (nc,)
        Rows that are constraints (see :meth:`testbed.filters.qp.Backend.solve`).
    subset : iterable of int
        The candidate active set.

    Returns
    -------
    ndarray or None
        The multipliers, one per member of ``subset``, when they are non-negative and the point is primal
        feasible.
    """
    idx = list(subset)
    if not all(valid[i] for i in idx):
        return None
    G = [[float(gram[i, j]) for j in idx] for i in idx]
    lam = _chol_solve(G, [float(d[i]) for i in idx])
    if lam is None or min(lam) < -DUAL_TOL:
        return None
    cy = gram[:, idx] @ np.asarray(lam)
    if np.any((cy < d - PRIMAL_TOL) & valid):
        return None
    return np.asarray(lam)


class ActiveSetBackend(Backend):
    """Dense exact enumeration (see module docstring); compilable to C.

    Parameters
    ----------
    max_subsets : int
        Refuse structures that need more subsets than this (default 200000).
    """

    name = "active_set"
    compilable = True

    def __init__(self, max_subsets: int = 200_000) -> None:
        self.max_subsets = max_subsets
        self._tables: dict[tuple[int, int], list[tuple]] = {}
        self.last: tuple[int, ...] | None = None

    def prepare(self, struct: QPStructure) -> None:
        super().prepare(struct)
        self.table(struct.nc, struct.nz)

    def table(self, nc: int, nz: int) -> list[tuple]:
        """The candidate active sets for ``nc`` constraints in ``nz`` variables, computed once per size.

        Parameters
        ----------
        nc, nz : int
            Numbers of constraints and of decision variables.

        Returns
        -------
        list of tuple of int
            See :func:`~testbed.filters.qp.subsets_table`.
        """
        key = (nc, nz)
        if key not in self._tables:
            self._tables[key] = subsets_table(nc, nz, self.struct.exclusive_pairs(), self.max_subsets)
        return self._tables[key]

    def solve(self, C, d, valid):
        nc, nz = C.shape
        if not np.all(np.isfinite(C)) or not np.all(np.isfinite(d)):
            return Status.SOLVER_FAILURE, None, []
        gram = C @ C.T
        tried = []
        if self.last is not None and max(self.last, default=-1) < nc:
            tried.append(self.last)
        for s in tried + self.table(nc, nz):
            lam = kkt_candidate(gram, d, valid, s)
            if lam is not None:
                self.last = tuple(s)
                y = C[list(s)].T @ lam
                return Status.ACTIVE, y, list(s)
        return Status.INFEASIBLE, None, []
