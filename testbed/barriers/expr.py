"""Barrier and Lyapunov functions written as text, for campaign files.

A campaign file cannot hold Python code, so its barriers are strings such as
``"z - Th * v - (v0 - v)**2 / (2 * cd * g)"``.  :func:`parse_expression`
turns one into a casadi SX expression of a design model's symbols, without
``eval``: the text is parsed by :mod:`ast` and only this grammar is accepted

* numbers, ``+ - * / **`` (``^`` is refused with a hint: it is XOR in Python),
  unary ``+ -``, parentheses;
* names: the model's states and parameters (:class:`DesignModel` symbols),
  the given constants, and ``pi``;
* calls of ``sqrt exp log sin cos tan asin acos atan atan2 sinh cosh tanh
  abs fabs min max fmin fmax`` with the usual number of arguments.

Anything else (attributes, subscripts, keywords, comparisons, unknown names)
is an error that names the offending piece and lists what is allowed.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping

import casadi as ca

from testbed.core.errors import ConfigurationError

#: functions allowed in expressions: name -> (casadi callable, number of arguments)
FUNCTIONS: dict[str, tuple] = {
    "sqrt": (ca.sqrt, 1), "exp": (ca.exp, 1), "log": (ca.log, 1), "sin": (ca.sin, 1), "cos": (ca.cos, 1),
    "tan": (ca.tan, 1), "asin": (ca.asin, 1), "acos": (ca.acos, 1), "atan": (ca.atan, 1),
    "atan2": (ca.atan2, 2), "sinh": (ca.sinh, 1), "cosh": (ca.cosh, 1), "tanh": (ca.tanh, 1),
    "abs": (ca.fabs, 1), "fabs": (ca.fabs, 1), "min": (ca.fmin, 2), "max": (ca.fmax, 2), "fmin": (ca.fmin, 2),
    "fmax": (ca.fmax, 2),
}

_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a ** b}


def parse_expression(text: str, symbols: Mapping[str, ca.SX], constants: Mapping[str, float] | None = None,
                     *, what: str = "expression") -> ca.SX:
    """Parse ``text`` into a scalar casadi SX expression.

    Parameters
    ----------
    text : str
        The expression, Python syntax restricted as in the module docstring.
    symbols : mapping of str to casadi.SX
        Names of the model's symbols (states, parameters).
    constants : mapping of str to float, optional
        Named numbers (``{"Th": 1.8}``); a constant may not shadow a symbol.
    what : str
        How to call the expression in messages (``"barrier 'B': h"``).

    Raises
    ------
    ConfigurationError
        On a syntax error or anything outside the grammar, naming the piece.
    """
    constants = dict(constants or {})
    clash = sorted(set(constants) & set(symbols))
    if clash:
        raise ConfigurationError(f"{what}: constants {clash} have the names of model symbols")
    for k, v in constants.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigurationError(f"{what}: constant {k!r} must be a finite number, got {v!r}")
    if not isinstance(text, str) or not text.strip():
        raise ConfigurationError(f"{what}: expected a non-empty expression string, got {text!r}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigurationError(f"{what}: syntax error in {text!r}: {exc.msg} (column {exc.offset})") from None
    allowed = sorted(symbols) + sorted(constants) + ["pi"]

    def ev(node):
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ConfigurationError(f"{what}: {node.value!r} in {text!r} is not a number")
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id in symbols:
                return symbols[node.id]
            if node.id in constants:
                return float(constants[node.id])
            if node.id == "pi":
                return math.pi
            raise ConfigurationError(f"{what}: unknown name {node.id!r} in {text!r}; known names are {allowed}")
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.BitXor):
                raise ConfigurationError(f"{what}: '^' in {text!r} is not a power; write '**'")
            op = _BINOPS.get(type(node.op))
            if op is None:
                raise ConfigurationError(f"{what}: operator {type(node.op).__name__} is not allowed in {text!r}")
            return op(ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = ev(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                name = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                raise ConfigurationError(f"{what}: function {name!r} in {text!r} is not allowed; allowed are "
                                         f"{sorted(FUNCTIONS)}")
            fn, nargs = FUNCTIONS[node.func.id]
            if node.keywords or len(node.args) != nargs:
                raise ConfigurationError(f"{what}: {node.func.id}() takes {nargs} positional argument(s) in "
                                         f"{text!r}")
            return fn(*[ca.SX(ev(a)) for a in node.args])
        raise ConfigurationError(f"{what}: {ast.unparse(node)!r} ({type(node).__name__}) is not allowed in "
                                 f"{text!r}; use numbers, names, + - * / **, parentheses and functions")

    out = ca.SX(ev(tree))
    if out.numel() != 1:
        raise ConfigurationError(f"{what}: {text!r} is not scalar")
    return out


def model_expression(model, text: str, constants: Mapping[str, float] | None = None, *,
                     what: str = "expression") -> ca.SX:
    """:func:`parse_expression` with the states and parameters of a :class:`DesignModel`.

    Parameters
    ----------
    model : DesignModel
        Its state and parameter names are the expression's variables.
    text : str
        The expression, e.g. ``"z - 1.8 * v"``.
    constants : mapping of str to float, optional
        Further names with fixed values.
    what : str
        What the expression is, for error messages.

    Returns
    -------
    casadi.SX
    """
    symbols = {n: model[n] for n in (*model.state_names, *model.param_names)}
    return parse_expression(text, symbols, constants, what=what)
