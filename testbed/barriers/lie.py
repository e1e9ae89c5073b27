"""Exact Lie derivatives and relative degree, by casadi differentiation.

For a scalar ``h(x, p)`` and the model ``x' = f + g u``:

``L_f h = dh/dx f`` (scalar), ``L_g h = dh/dx g`` (row, shape (1, m)),
``L_f^k h = L_f (L_f^{k-1} h)``.

The relative degree ``r`` is the smallest ``r`` with ``L_g L_f^{r-1} h`` not
identically zero (survey Def. 2.7; Maiani et al. Def. 1).  "Identically zero"
is decided symbolically first (structural zeros and casadi simplification);
an expression that casadi cannot simplify is then evaluated on samples of the
model's ``sample_box`` and counted as zero when it is negligible against the
size of its two factors, ``|dphi/dx g| <= tol * |dphi/dx| * |g|`` at every
sample.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from testbed.barriers.model import DesignModel
from testbed.core.errors import ConfigurationError


def lie_f(model: DesignModel, h: ca.SX) -> ca.SX:
    """``L_f h``, scalar SX.

    Parameters
    ----------
    model : DesignModel
        The control-affine model ``x' = f + g u``.
    h : casadi.SX
        A scalar function of the model's symbols ``(x, p)``.

    Returns
    -------
    casadi.SX
    """
    return ca.mtimes(ca.jacobian(h, model.x), model.f)


def lie_g(model: DesignModel, h: ca.SX) -> ca.SX:
    """``L_g h``, SX of shape (1, m).

    Parameters
    ----------
    model : DesignModel
        The control-affine model ``x' = f + g u``.
    h : casadi.SX
        A scalar function of the model's symbols ``(x, p)``.

    Returns
    -------
    casadi.SX
    """
    return ca.densify(ca.mtimes(ca.jacobian(h, model.x), model.g))


def lie_f_k(model: DesignModel, h: ca.SX, k: int) -> list[ca.SX]:
    """``[h, L_f h, ..., L_f^k h]``.

    Parameters
    ----------
    model : DesignModel
        The control-affine model ``x' = f + g u``.
    h : casadi.SX
        A scalar function of the model's symbols ``(x, p)``.
    k : int
        Highest order.

    Returns
    -------
    list of casadi.SX
        ``k + 1`` expressions.
    """
    out = [h]
    for _ in range(k):
        out.append(lie_f(model, out[-1]))
    return out


def is_identically_zero(model: DesignModel, phi: ca.SX, samples: int = 64, tol: float = 1e-10) -> bool:
    """Whether ``L_g phi`` vanishes identically (see module docstring).

    Parameters
    ----------
    model : DesignModel
        The control-affine model.
    phi : casadi.SX
        Scalar function of ``(x, p)``.
    samples : int
        Number of random states of the model's sample box (parameters at
        their default values).
    tol : float
        Relative threshold.
    """
    grad = ca.jacobian(phi, model.x)
    lg = ca.simplify(ca.mtimes(grad, model.g))
    if lg.nnz() == 0 or lg.is_zero():
        return True
    fn = ca.Function("lg_check", [model.x, model.p], [ca.densify(lg), ca.densify(grad), ca.densify(model.g)])
    xs = model.sample_states(samples)
    p = model.param_values
    for x in xs:
        a, gr, g = (np.array(v, dtype=float) for v in fn(x, p))
        scale = np.linalg.norm(gr) * np.linalg.norm(g)
        if not np.all(np.isfinite(a)) or not np.isfinite(scale):
            continue
        if np.max(np.abs(a)) > tol * max(scale, 1e-300):
            return False
    return True


def relative_degree(model: DesignModel, h: ca.SX, *, max_degree: int | None = None, samples: int = 64,
                    tol: float = 1e-10) -> int:
    """Relative degree of ``h`` with respect to the model.

    Parameters
    ----------
    model : DesignModel
        The control-affine model ``x' = f + g u``.
    h : casadi.SX
        A scalar function of the model's symbols ``(x, p)``.
    max_degree : int, optional
        Highest degree tried (default the state dimension ``n``).
    samples, tol : int, float
        As in :func:`is_identically_zero`.

    Returns
    -------
    int
        ``r >= 1`` such that ``L_g L_f^k h == 0`` for ``k < r - 1`` and
        ``L_g L_f^{r-1} h`` is not identically zero.

    Raises
    ------
    ConfigurationError
        If no ``r <= max_degree`` (default: the state dimension) exists,
        that is, the input never reaches ``h``.
    """
    model._check_symbols(h, "h")
    max_degree = model.n if max_degree is None else max_degree
    phi = h
    for r in range(1, max_degree + 1):
        if not is_identically_zero(model, phi, samples, tol):
            return r
        phi = lie_f(model, phi)
    raise ConfigurationError(
        f"model {model.name!r}: L_g L_f^k h is identically zero for k < {max_degree}; the inputs "
        f"{list(model.input_names)} never reach h = {h} (no relative degree <= {max_degree})"
    )
