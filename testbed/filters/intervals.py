"""Interval enclosures of casadi SX functions over a box (natural interval extension).

:func:`interval_eval` runs the instruction list of an SX :class:`casadi.Function` with each work value an
interval ``[lo, hi]``: every operation returns an interval that contains the operation's result for every
point of its argument intervals, so the outputs enclose the function's range over the input box (usually
conservatively: a variable that appears twice is treated as two independent ones).  The event-driven CBF
(:mod:`testbed.filters.event_driven`) uses it to bound a CBF row over the set the state and the unknown term
may reach before the next event.

Supported operations: constants, inputs, ``+ - * /``, negation, ``sq``, ``twice``, ``sqrt``, ``exp``,
``log``, ``sin``, ``cos``, ``tanh``, ``atan``, ``fabs``, ``fmin``, ``fmax``, ``inv``, integer ``constpow``/``pow``
with a constant exponent, ``sign``, assignment.  Any other operation is refused with its casadi op code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["IntervalFunction", "interval_eval"]

_INF = math.inf
_TWO_PI = 2.0 * math.pi


def _mul(a, b):
    ps = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
    ps = [0.0 if math.isnan(p) else p for p in ps]  # 0 * inf: the product of a zero with an unbounded factor
    return (min(ps), max(ps))


def _inv(a):
    lo, hi = a
    if lo > 0 or hi < 0:
        return (1.0 / hi, 1.0 / lo)
    return (-_INF, _INF)


def _sq(a):
    lo, hi = a
    if lo >= 0:
        return (lo * lo, hi * hi)
    if hi <= 0:
        return (hi * hi, lo * lo)
    return (0.0, max(lo * lo, hi * hi))


def _pow_int(a, n: int):
    if n == 0:
        return (1.0, 1.0)
    if n < 0:
        return _inv(_pow_int(a, -n))
    if n % 2 == 1:
        return (a[0] ** n, a[1] ** n)
    lo, hi = _fabs(a)
    return (lo ** n, hi ** n)


def _sin(a):
    lo, hi = a
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi - lo >= _TWO_PI:
        return (-1.0, 1.0)
    s = (math.sin(lo), math.sin(hi))
    out_lo, out_hi = min(s), max(s)
    k = math.ceil((lo - math.pi / 2) / _TWO_PI)  # maxima at pi/2 + 2 k pi
    if math.pi / 2 + k * _TWO_PI <= hi:
        out_hi = 1.0
    k = math.ceil((lo + math.pi / 2) / _TWO_PI)  # minima at -pi/2 + 2 k pi
    if -math.pi / 2 + k * _TWO_PI <= hi:
        out_lo = -1.0
    return (out_lo, out_hi)


def _cos(a):
    return _sin((a[0] + math.pi / 2, a[1] + math.pi / 2))


def _mono(fn, a):
    return (fn(a[0]), fn(a[1]))


def _sqrt(a):
    if a[1] < 0:
        raise ConfigurationError(f"interval enclosure: sqrt of the negative interval [{a[0]}, {a[1]}]")
    return (math.sqrt(max(a[0], 0.0)), math.sqrt(a[1]))


def _log(a):
    if a[1] <= 0:
        raise ConfigurationError(f"interval enclosure: log of the non-positive interval [{a[0]}, {a[1]}]")
    return (math.log(a[0]) if a[0] > 0 else -_INF, math.log(a[1]))


def _fabs(a):
    lo, hi = a
    if lo >= 0:
        return a
    if hi <= 0:
        return (-hi, -lo)
    return (0.0, max(-lo, hi))


def _sign(a):
    return (float(np.sign(a[0])), float(np.sign(a[1])))


_UNARY = {
    ca.OP_NEG: lambda a: (-a[1], -a[0]),
    ca.OP_SQ: _sq,
    ca.OP_TWICE: lambda a: (2.0 * a[0], 2.0 * a[1]),
    ca.OP_SQRT: _sqrt,
    ca.OP_EXP: lambda a: _mono(math.exp, a),
    ca.OP_LOG: _log,
    ca.OP_SIN: _sin,
    ca.OP_COS: _cos,
    ca.OP_TANH: lambda a: _mono(math.tanh, a),
    ca.OP_ATAN: lambda a: _mono(math.atan, a),
    ca.OP_FABS: _fabs,
    ca.OP_INV: _inv,
    ca.OP_SIGN: _sign,
    ca.OP_ASSIGN: lambda a: a,
}
_BINARY = {
    ca.OP_ADD: lambda a, b: (a[0] + b[0], a[1] + b[1]),
    ca.OP_SUB: lambda a, b: (a[0] - b[1], a[1] - b[0]),
    ca.OP_MUL: _mul,
    ca.OP_DIV: lambda a, b: _mul(a, _inv(b)),
    ca.OP_FMIN: lambda a, b: (min(a[0], b[0]), min(a[1], b[1])),
    ca.OP_FMAX: lambda a, b: (max(a[0], b[0]), max(a[1], b[1])),
}


class IntervalFunction:
    """An SX function prepared for interval evaluation (the instruction list is read once).

    Parameters
    ----------
    fn : casadi.Function
        An SX function with dense column inputs and outputs.

    Raises
    ------
    ConfigurationError
        If the function uses an operation this module cannot enclose, or is not an SX function.
    """

    def __init__(self, fn: ca.Function) -> None:
        if not fn.is_a("SXFunction"):
            raise ConfigurationError(f"interval enclosure of {fn.name()!r}: needs an SX function")
        self.fn = fn
        self.n_in = [fn.nnz_in(i) for i in range(fn.n_in())]
        self.n_out = [fn.nnz_out(i) for i in range(fn.n_out())]
        prog = []
        names = {v: k for k, v in vars(ca).items() if k.startswith("OP_") and isinstance(v, int)}
        for k in range(fn.n_instructions()):
            op = fn.instruction_id(k)
            ins, outs = fn.instruction_input(k), fn.instruction_output(k)
            if op == ca.OP_CONST:
                c = float(fn.instruction_constant(k))
                prog.append((0, outs[0], (c, c)))
            elif op == ca.OP_INPUT:
                prog.append((1, outs[0], (ins[0], ins[1])))
            elif op == ca.OP_OUTPUT:
                prog.append((2, ins[0], (outs[0], outs[1])))
            elif op in (ca.OP_CONSTPOW, ca.OP_POW):
                prog.append((5, outs[0], (ins[0], ins[1])))
            elif op in _UNARY:
                prog.append((3, outs[0], (_UNARY[op], ins[0])))
            elif op in _BINARY:
                prog.append((4, outs[0], (_BINARY[op], ins[0], ins[1])))
            else:
                raise ConfigurationError(f"interval enclosure of {fn.name()!r}: operation {names.get(op, op)} "
                                         "is not supported")
        self._prog = prog
        self._nw = fn.sz_w()

    def __call__(self, *boxes: tuple[Sequence[float], Sequence[float]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Enclose the outputs over the input boxes.

        Parameters
        ----------
        *boxes : (lo, hi) per function input
            Lower and upper corners, each of the input's size (``lo <= hi``).

        Returns
        -------
        list of (ndarray, ndarray)
            ``(lo, hi)`` per output.
        """
        if len(boxes) != len(self.n_in):
            raise ConfigurationError(f"interval enclosure of {self.fn.name()!r}: expected {len(self.n_in)} boxes")
        ins = []
        for i, (lo, hi) in enumerate(boxes):
            lo, hi = np.asarray(lo, float).ravel(), np.asarray(hi, float).ravel()
            if lo.size != self.n_in[i] or hi.size != self.n_in[i] or np.any(lo > hi):
                raise ConfigurationError(f"interval enclosure of {self.fn.name()!r}: input {i} box must have "
                                         f"{self.n_in[i]} entries with lo <= hi, got {lo}, {hi}")
            ins.append((lo, hi))
        w: list = [None] * max(self._nw, 1)
        out_lo = [np.zeros(n) for n in self.n_out]
        out_hi = [np.zeros(n) for n in self.n_out]
        for kind, dst, arg in self._prog:
            if kind == 0:
                w[dst] = arg
            elif kind == 1:
                lo, hi = ins[arg[0]]
                w[dst] = (float(lo[arg[1]]), float(hi[arg[1]]))
            elif kind == 2:
                v = w[dst]
                out_lo[arg[0]][arg[1]], out_hi[arg[0]][arg[1]] = v
            elif kind == 3:
                w[dst] = arg[0](w[arg[1]])
            elif kind == 4:
                w[dst] = arg[0](w[arg[1]], w[arg[2]])
            else:
                e = w[arg[1]]
                if e[0] != e[1] or e[0] != round(e[0]):
                    raise ConfigurationError(f"interval enclosure of {self.fn.name()!r}: a power needs a constant "
                                             f"integer exponent, got [{e[0]}, {e[1]}]")
                w[dst] = _pow_int(w[arg[0]], int(e[0]))
        return list(zip(out_lo, out_hi))


def interval_eval(fn: ca.Function, *boxes) -> list[tuple[np.ndarray, np.ndarray]]:
    """One-shot :class:`IntervalFunction` evaluation (prepare once when called repeatedly)."""
    return IntervalFunction(fn)(*boxes)
