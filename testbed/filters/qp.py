"""The safety-filter QP, its normal form, and the backend interface.

At each step the filter solves ::

    minimize    (z - z*)' H (z - z*)
    subject to  G z >= b              (CBF rows, CLF rows)
                lb <= z <= ub         (input bounds)

over ``z = (u, delta)``: the inputs ``u`` (m) and one free slack ``delta`` per
CLF row; ``z* = (u_nom, 0)``; ``H = blockdiag(W, diag(p_clf))`` is symmetric
positive definite.

Normal form (what every backend sees).  With ``H = L L'`` and
``z = z* + D y``, ``D = L^{-T}``, the cost is ``|y|^2`` and each constraint
``g . z >= beta`` becomes ``(g D) . y >= beta - g . z*``; every row is then
divided by ``|g D|``::

    minimize |y|^2   subject to   c_i . y >= d_i,   |c_i| = 1.

So the problem is the projection of the origin onto a polyhedron, every row
is a unit vector and ``d_i`` is the signed distance (in the cost metric) by
which the nominal command violates row ``i``.  This is the row scaling the
ACC benchmark needs (its raw rows mix 1e-3 and 5e3); it is done once here for
all backends, the compiled C path included.  A row whose gradient vanishes
(``|g D| <= 1e-12 (1 + |g| |D|)``) is kept as a constant: satisfied when
``beta - g . z* <= tol``, otherwise the problem is infeasible.

Status codes (also the values of the filter's ``status`` output):
0 inactive (the nominal command is feasible and returned), 1 active,
2 infeasible, 3 solver_failure.
"""

from __future__ import annotations

import enum
import itertools
from dataclasses import dataclass, field

import numpy as np

from testbed.core.errors import ConfigurationError


class Status(enum.IntEnum):
    """Outcome of one filter step."""

    INACTIVE = 0
    ACTIVE = 1
    INFEASIBLE = 2
    SOLVER_FAILURE = 3


#: tolerances in normal-form units (distance in the cost metric)
PRIMAL_TOL = 1e-9
DUAL_TOL = 1e-9
PIVOT_TOL = 1e-12
ZERO_ROW_TOL = 1e-12


@dataclass
class QPStructure:
    """Everything about the QP that does not change from step to step.

    Attributes
    ----------
    m : int
        Number of inputs.
    nd : int
        Number of CLF slacks; ``nz = m + nd`` decision variables.
    row_names : list of str
        One per CBF/CLF row, CBF rows first.
    n_cbf : int
        Number of CBF rows (the first ``n_cbf`` rows; they are the ones an
        infeasibility slack may relax).
    slack_col : ndarray of int, shape (nr,)
        Column of ``delta`` for a CLF row, -1 for a CBF row.
    H : ndarray, shape (nz, nz)
        Cost matrix.
    D : ndarray, shape (nz, nz)
        ``L^{-T}`` with ``H = L L'``.
    bound_var, bound_sign, bound_val : ndarray, shape (nb,)
        Bound rows ``sign * z[var] >= sign * val``; lower bounds first.
    bound_names : list of str
        One per bound row (``"<input>.min"``, ``"<input>.max"``).
    """

    m: int
    nd: int
    row_names: list[str]
    n_cbf: int
    slack_col: np.ndarray
    H: np.ndarray
    D: np.ndarray
    bound_var: np.ndarray
    bound_sign: np.ndarray
    bound_val: np.ndarray
    bound_names: list[str]
    bound_row: np.ndarray = field(init=False)
    bound_norm: np.ndarray = field(init=False)
    d_diagonal: bool = field(init=False)

    def __post_init__(self) -> None:
        D = self.D
        self.d_diagonal = bool(np.allclose(D, np.diag(np.diag(D)), rtol=0, atol=0))
        rows = []
        norms = []
        for var, sgn in zip(self.bound_var, self.bound_sign):
            r = sgn * D[var, :]
            nr = float(np.linalg.norm(r))
            rows.append(r / nr)
            norms.append(nr)
        self.bound_row = np.array(rows).reshape(len(rows), self.nz)
        self.bound_norm = np.array(norms, float)

    @property
    def nz(self) -> int:
        """Number of decision variables, ``m + nd``."""
        return self.m + self.nd

    @property
    def nr(self) -> int:
        """Number of CBF and CLF rows."""
        return len(self.row_names)

    @property
    def nb(self) -> int:
        """Number of input-bound rows."""
        return len(self.bound_var)

    @property
    def nc(self) -> int:
        """Number of normal-form constraints, rows then bounds (``nr + nb``)."""
        return self.nr + self.nb

    @property
    def constraint_names(self) -> list[str]:
        """Names of all constraints in normal-form order (rows, then bounds); bit ``i`` of the active set."""
        return list(self.row_names) + list(self.bound_names)

    def exclusive_pairs(self) -> list[tuple[int, int]]:
        """Pairs of constraints that cannot be active together (lower and upper bound of one input)."""
        pairs = []
        for i in range(self.nb):
            for j in range(i + 1, self.nb):
                if self.bound_var[i] == self.bound_var[j] and self.bound_sign[i] != self.bound_sign[j]:
                    pairs.append((self.nr + i, self.nr + j))
        return pairs

    @classmethod
    def build(cls, m: int, row_names, n_cbf: int, slack_col, W, penalties, u_min, u_max,
              input_names) -> QPStructure:
        """The structure of a filter's QP from its sizes, weights and bounds.

        Parameters
        ----------
        m : int
            Number of inputs.
        row_names : list of str
            One per CBF/CLF row, CBF rows first.
        n_cbf : int
            Number of CBF rows.
        slack_col : sequence of int, shape (nr,)
            Column of the CLF slack of each row, -1 for a CBF row.
        W : float, sequence of m floats or array of shape (m, m)
            Input weight of the cost (scalar, diagonal or full; symmetric positive definite).
        penalties : sequence of float
            Weight ``p_j`` of each CLF slack.
        u_min, u_max : sequence of float, shape (m,)
            Input bounds, in the inputs' units (``-inf``/``inf`` for none).
        input_names : sequence of str
            Input names, for the bound rows' names.

        Returns
        -------
        QPStructure
        """
        nd = len(penalties)
        W = np.atleast_2d(np.asarray(W, float))
        if W.shape == (1, 1) and m > 1:
            W = W[0, 0] * np.eye(m)
        elif W.shape == (1, m) and m > 1:
            W = np.diag(W[0])
        if W.shape != (m, m):
            raise ConfigurationError(f"filter weight H must be a scalar, {m} diagonal values or {m}x{m}, "
                                     f"got shape {W.shape}")
        if not np.allclose(W, W.T):
            raise ConfigurationError("filter weight H must be symmetric")
        H = np.zeros((m + nd, m + nd))
        H[:m, :m] = W
        for j, pen in enumerate(penalties):
            H[m + j, m + j] = pen
        try:
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            raise ConfigurationError(f"filter cost matrix must be positive definite, got eigenvalues "
                                     f"{np.linalg.eigvalsh(H)}") from None
        D = np.linalg.inv(L).T
        bv, bs, bval, bn = [], [], [], []
        for sgn, vals, tag in ((1.0, u_min, "min"), (-1.0, u_max, "max")):
            for j in range(m):
                if np.isfinite(vals[j]):
                    bv.append(j)
                    bs.append(sgn)
                    bval.append(float(vals[j]))
                    bn.append(f"{input_names[j]}_{tag}")
        return cls(m, nd, list(row_names), n_cbf, np.asarray(slack_col, int), H, D, np.array(bv, int),
                   np.array(bs, float), np.array(bval, float), bn)

    # -- per step ------------------------------------------------------------
    def normal_form(self, G: np.ndarray, b: np.ndarray, z_star: np.ndarray):
        """Rows in normal form.

        Parameters
        ----------
        G : ndarray, shape (nr, nz)
        b : ndarray, shape (nr,)
        z_star : ndarray, shape (nz,)

        Returns
        -------
        C : ndarray, shape (nc, nz)
            Unit rows (zero for degenerate rows).
        d : ndarray, shape (nc,)
        valid : ndarray of bool, shape (nc,)
            False for rows with vanishing gradient.
        """
        GD = G @ self.D
        norms = np.linalg.norm(GD, axis=1)
        raw = b - G @ z_star
        scale = ZERO_ROW_TOL * (1.0 + np.linalg.norm(G, axis=1) * np.abs(self.D).max())
        valid_r = norms > scale
        safe = np.where(valid_r, norms, 1.0)
        C = np.vstack([np.where(valid_r[:, None], GD / safe[:, None], 0.0), self.bound_row])
        d_b = self.bound_sign * (self.bound_val - z_star[self.bound_var]) / self.bound_norm
        d = np.concatenate([np.where(valid_r, raw / safe, raw), d_b])
        valid = np.concatenate([valid_r, np.ones(self.nb, bool)])
        return C, d, valid


def subsets_table(nc: int, nmax: int, exclusive: list[tuple[int, int]], limit: int = 200_000) -> list[tuple]:
    """All subsets of ``range(nc)`` of size 1..nmax without an exclusive pair, smallest first.

    Parameters
    ----------
    nc : int
        Number of constraints.
    nmax : int
        Largest subset size (the number of decision variables).
    exclusive : list of tuple of int
        Pairs of constraints that cannot be active together (the two bounds of one input).
    limit : int
        Most subsets enumerated.

    Returns
    -------
    list of tuple of int

    Raises
    ------
    ConfigurationError
        When there are more than ``limit`` subsets (enumeration would be too
        slow; use the clarabel backend).
    """
    excl = {frozenset(p) for p in exclusive}
    out = []
    for k in range(1, min(nc, nmax) + 1):
        for s in itertools.combinations(range(nc), k):
            if excl and any(frozenset(p) in excl for p in itertools.combinations(s, 2)):
                continue
            out.append(s)
            if len(out) > limit:
                raise ConfigurationError(
                    f"active-set enumeration over {nc} constraints and {nmax} variables needs more than "
                    f"{limit} subsets; use backend='clarabel'"
                )
    return out


def augment_for_slack(C: np.ndarray, d: np.ndarray, valid: np.ndarray, n_cbf: int, rho: float):
    """Normal form of the soft problem used by the slack policy.

    Adds one variable ``w_i`` per CBF row, ``c_i . y + w_i / sqrt(rho) >= d_i``,
    with cost ``|y|^2 + |w|^2``: in the original variables the cost gains
    ``rho * sigma_i**2`` where ``sigma_i = w_i / sqrt(rho)`` is the violation
    of row ``i`` measured in the cost metric (the normal-form distance ``d``).
    CLF rows and input bounds stay hard (the bounds are always satisfiable;
    CLF rows have their own slack).

    Parameters
    ----------
    C, d, valid : ndarray
        The normal form, shapes ``(nc, nz)``, ``(nc,)``, ``(nc,)`` (see :meth:`Backend.solve`).
    n_cbf : int
        Number of CBF rows (the first rows of ``C``).
    rho : float
        Penalty of the slacks.

    Returns
    -------
    tuple of ndarray
        ``(C_a, d_a, valid_a)`` of shapes ``(nc, nz + n_cbf)``, ``(nc,)``, ``(nc,)``.
    """
    nc, nz = C.shape
    Ca = np.zeros((nc, nz + n_cbf))
    Ca[:, :nz] = C
    da = d.copy()
    va = valid.copy()
    s = 1.0 / np.sqrt(rho)
    for i in range(n_cbf):
        Ca[i, nz + i] = s
        nrm = np.linalg.norm(Ca[i])
        Ca[i] /= nrm
        da[i] /= nrm
        va[i] = True
    return Ca, da, va


class Backend:
    """Interface of a QP backend working on the normal form.

    Subclasses implement :meth:`solve`.  ``prepare`` is called once with the
    structure (precompute tables, check applicability).
    """

    name = "backend"
    #: whether the backend can be compiled to C with the barrier functions
    compilable = False

    def prepare(self, struct: QPStructure) -> None:
        """Take the QP's structure once, before the first solve (precompute tables, check applicability).

        Parameters
        ----------
        struct : QPStructure
            The filter's QP structure.
        """
        self.struct = struct

    def solve(self, C: np.ndarray, d: np.ndarray, valid: np.ndarray) -> tuple[Status, np.ndarray | None, list]:
        """Solve ``min |y|^2 s.t. C y >= d`` (rows with ``valid`` False are constants, already feasible).

        Parameters
        ----------
        C : ndarray, shape (nc, nz)
            Normal-form constraint rows, unit vectors (rows then bounds, :attr:`QPStructure.constraint_names`).
        d : ndarray, shape (nc,)
            Signed distances by which the nominal command violates each row.
        valid : ndarray of bool, shape (nc,)
            False for a row whose gradient vanished (a constant, already feasible).

        Returns
        -------
        status : Status
            ``ACTIVE`` when solved (the caller has already handled the
            inactive case), ``INFEASIBLE`` or ``SOLVER_FAILURE``.
        y : ndarray or None
        active : list of int
            Indices of the constraints active at the solution.
        """
        raise NotImplementedError
