"""The robust reference filter's SOCP solved by the project's C interior-point method (``csrc/tb_socp.c``).

The C engine and the exported FMU of the robust form (:mod:`testbed.adaptive.cform`) solve ::

    min  v + rho_w eta + s_w sigma
    s.t. a' rho - c eta + sigma >= -beta,  sigma >= 0,  [lo <= rho <= hi],
         |rho - rho*| <= v,  |rho| <= eta

with ``tb_socp.c``; :func:`solve` calls that same C on one instance, for tests against clarabel (the
Python path's solver) and for studies.  Compiled on first use per size into the build cache.
"""

from __future__ import annotations

import ctypes
import functools
from dataclasses import dataclass
from importlib import resources

import numpy as np

from testbed.native.compiler import compile_shared

__all__ = ["SOCPSolution", "filter_program", "solve", "solve_program"]


@functools.cache
def _library(nx: int, nl: int, q: int):
    src = "".join([
        "#include <math.h>\n",
        f"#define SOCP_NX {nx}\n#define SOCP_NL {nl}\n#define SOCP_NC 2\n#define SOCP_QMAX {q}\n",
        f"#define SOCP_NS {nl + 2 * q}\n",
        resources.files("testbed.adaptive").joinpath("csrc/tb_socp.c").read_text(),
        """
__attribute__((visibility("default"))) int tbs_solve(const double* c, const double* G, const double* h,
                                                     double tol, int max_iter, double* x, double* s, double* z,
                                                     double* info) {
    double GG[SOCP_NS][SOCP_NX];
    int qdim[2] = {SOCP_QMAX, SOCP_QMAX}, i, j;
    socp_result r;
    for (i = 0; i < SOCP_NS; ++i)
        for (j = 0; j < SOCP_NX; ++j) GG[i][j] = G[i * SOCP_NX + j];
    socp_solve(c, (const double(*)[SOCP_NX])GG, h, qdim, tol, max_iter, &r);
    memcpy(x, r.x, sizeof(r.x));
    memcpy(s, r.s, sizeof(r.s));
    memcpy(z, r.z, sizeof(r.z));
    info[0] = r.iterations;
    info[1] = r.pcost;
    info[2] = r.dcost;
    info[3] = r.pres;
    info[4] = r.dres;
    return r.status;
}
"""])
    path = compile_shared(src, subdir="socp", filename="libtbsocp.so", source_name="tbsocp.c",
                          flags=["-ffp-contract=off"], purpose="the interior-point SOCP solver")
    lib = ctypes.CDLL(str(path))
    fn = lib.tbs_solve
    fn.restype = ctypes.c_int
    return fn


@dataclass
class SOCPSolution:
    """Result of :func:`solve_program`.

    Attributes
    ----------
    status : int
        0 solved, 3 almost solved (the best iterate met 1e3 ``tol``, rounding stopped the progress), 1 iteration
        limit, 2 numerical failure, 4 primal infeasible (``z`` a certificate: ``z`` in K, ``G'z = 0``,
        ``h'z = -1``), 5 unbounded (``x`` a certificate: ``-G x`` in K, ``c'x = -1``).
    x : numpy.ndarray, shape (nx,)
        The primal variables.
    s : numpy.ndarray, shape (ns,)
        The primal slacks (``G x + s = h``, ``s`` in K).
    z : numpy.ndarray, shape (ns,)
        The dual variables.
    iterations : int
        The interior-point iterations of the returned iterate.
    pcost, dcost : float
        The primal and dual objective values.
    pres, dres : float
        The primal and dual residuals relative to ``max(1, |h|)`` and ``max(1, |c|)``.
    """

    status: int
    x: np.ndarray
    s: np.ndarray
    z: np.ndarray
    iterations: int
    pcost: float
    dcost: float
    pres: float
    dres: float


def solve_program(c, G, h, q: int, nl: int, *, tol: float = 1e-8, max_iter: int = 50) -> SOCPSolution:
    """``min c'x`` subject to ``G x + s = h, s in R+^nl x Q^q x Q^q``, solved by ``tb_socp.c``.

    A homogeneous self-dual interior-point method: no feasible start is needed, infeasibility is certified.  The C
    code is compiled on first use per size ``(nx, nl, q)`` into the build cache.

    Parameters
    ----------
    c : array_like, shape (nx,)
        The cost.
    G : array_like, shape (nl + 2 q, nx)
        The constraint matrix: ``nl`` linear rows, then two second-order cones of dimension ``q`` each.
    h : array_like, shape (nl + 2 q,)
        The constraint vector.
    q : int
        The dimension of each of the two cones (head first).
    nl : int
        The number of linear inequality rows.
    tol : float, optional
        The relative feasibility and gap tolerance.
    max_iter : int, optional
        The iteration limit.

    Returns
    -------
    SOCPSolution
        The solution and its status.

    Raises
    ------
    ValueError
        When ``G`` or ``h`` do not have the shapes above.
    """
    c = np.ascontiguousarray(c, float)
    G = np.ascontiguousarray(G, float)
    h = np.ascontiguousarray(h, float)
    nx = c.size
    ns = nl + 2 * q
    if G.shape != (ns, nx) or h.size != ns:
        raise ValueError(f"G must be ({ns}, {nx}) and h ({ns},), got {G.shape} and {h.shape}")
    fn = _library(nx, nl, q)
    x, s, z, info = np.zeros(nx), np.zeros(ns), np.zeros(ns), np.zeros(5)
    dp = ctypes.POINTER(ctypes.c_double)
    st = fn(c.ctypes.data_as(dp), G.ctypes.data_as(dp), h.ctypes.data_as(dp), ctypes.c_double(tol),
            ctypes.c_int(max_iter), x.ctypes.data_as(dp), s.ctypes.data_as(dp), z.ctypes.data_as(dp),
            info.ctypes.data_as(dp))
    return SOCPSolution(int(st), x, s, z, int(info[0]), float(info[1]), float(info[2]), float(info[3]),
                        float(info[4]))


def filter_program(a, c: float, beta: float, rho_star, *, rho_w: float = 1e-3, slack_weight: float = 1e4,
                   lo=None, hi=None):
    """``(cost, G, h, q, nl)`` of the robust filter's SOCP (the layout of the C engine and of the clarabel path).

    The program of the module docstring, with the variables ``[rho (p), v, eta, sigma]``: the linear rows are
    ``a' rho - c eta + sigma >= -beta``, ``sigma >= 0`` and (with ``lo``, ``hi``) the bounds of ``rho``; the cones
    ``|rho - rho*| <= v`` and ``|rho| <= eta``.

    Parameters
    ----------
    a : array_like, shape (p,)
        The constraint's gradient in ``rho``.
    c : float
        The weight of the robustness term ``eta`` (the norm bound of ``rho``) in the constraint.
    beta : float
        The constraint's offset.
    rho_star : array_like, shape (p,)
        The nominal reference (the filter's input), in the unit of ``rho``.
    rho_w : float, optional
        The cost weight of ``eta``.
    slack_weight : float, optional
        The cost weight of the slack ``sigma``, which softens the linear constraint.
    lo, hi : array_like, shape (p,), optional
        Bounds of ``rho``, both or neither.

    Returns
    -------
    tuple
        ``(cost (p + 3,), G (nl + 2 q, p + 3), h (nl + 2 q,), q, nl)`` with ``q = p + 1`` and ``nl = 2`` (``2 + 2 p``
        with bounds), for :func:`solve_program`.
    """
    a = np.asarray(a, float).ravel()
    rs = np.asarray(rho_star, float).ravel()
    p = a.size
    nx = p + 3
    nb = 2 * p if lo is not None else 0
    nl = 2 + nb
    q = p + 1
    G = np.zeros((nl + 2 * q, nx))
    h = np.zeros(nl + 2 * q)
    G[0, :p] = -a
    G[0, p + 1] = c
    G[0, p + 2] = -1.0
    h[0] = beta
    G[1, p + 2] = -1.0
    if nb:
        G[2:2 + p, :p] = np.eye(p)
        h[2:2 + p] = np.asarray(hi, float)
        G[2 + p:2 + 2 * p, :p] = -np.eye(p)
        h[2 + p:2 + 2 * p] = -np.asarray(lo, float)
    o = nl
    G[o, p] = -1.0
    G[o + 1:o + 1 + p, :p] = -np.eye(p)
    h[o + 1:o + 1 + p] = -rs
    o += q
    G[o, p + 1] = -1.0
    G[o + 1:o + 1 + p, :p] = -np.eye(p)
    cost = np.zeros(nx)
    cost[p], cost[p + 1], cost[p + 2] = 1.0, rho_w, slack_weight
    return cost, G, h, q, nl


def solve(a, c: float, beta: float, rho_star, *, tol: float = 1e-8, max_iter: int = 50, **kw) -> SOCPSolution:
    """Solve the robust filter's SOCP (:func:`filter_program`) with the C interior-point method.

    Parameters
    ----------
    a : array_like, shape (p,)
        The constraint's gradient in ``rho``.
    c : float
        The weight of ``eta`` in the constraint.
    beta : float
        The constraint's offset.
    rho_star : array_like, shape (p,)
        The nominal reference.
    tol : float, optional
        The relative feasibility and gap tolerance.
    max_iter : int, optional
        The iteration limit.
    **kw
        ``rho_w``, ``slack_weight``, ``lo``, ``hi`` of :func:`filter_program`.

    Returns
    -------
    SOCPSolution
        The solution; ``x[:p]`` is the filtered reference.
    """
    cost, G, h, q, nl = filter_program(a, c, beta, rho_star, **kw)
    return solve_program(cost, G, h, q, nl, tol=tol, max_iter=max_iter)
