"""Value types of ports and the rule for connecting them.

A port declares the type of the values it carries (:attr:`Port.type`), in FMI 3.0's names:
``Float64`` (the default), ``Float32``, ``Int8``, ``UInt8``, ``Int16``, ``UInt16``, ``Int32``,
``UInt32``, ``Int64``, ``UInt64``, ``Boolean`` and ``Enumeration``.  FMI 2.0's ``Real`` and
``Integer`` are ``Float64`` and ``Int32``.

On the master's signal bus every value is a float64, which holds every value of these types
exactly up to 2**53 (FMU accessors check the rest, see :mod:`testbed.fmi.base`).  The type is a
declaration checked when ports are connected (:func:`connection_error`): a connection is allowed
when every value the output can carry is a value of the input's type, so an ``Int16`` output may
feed an ``Int32`` or a ``Float64`` input, but a ``Float64`` output into an ``Int32`` or ``Boolean``
input needs a :class:`~testbed.blocks.basic.Convert` block, which says how to round and saturate.
"""

from __future__ import annotations

from testbed.core.errors import ConfigurationError

__all__ = ["INTEGER_RANGES", "VALUE_TYPES", "connection_error", "normalize_type"]

#: the integer types and their ranges
INTEGER_RANGES: dict[str, tuple[int, int]] = {
    "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-2**15, 2**15 - 1), "UInt16": (0, 2**16 - 1),
    "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1), "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1),
}
VALUE_TYPES = ("Float64", "Float32", *INTEGER_RANGES, "Boolean", "Enumeration")
_ALIASES = {"Real": "Float64", "Integer": "Int32", "float": "Float64", "int": "Int32", "bool": "Boolean"}


def normalize_type(name: str) -> str:
    """The canonical name of a value type (FMI 2.0 names accepted); ConfigurationError when unknown.

    Parameters
    ----------
    name : str
        A value type: ``Float64``, ``Int32``, ``Boolean``, ... or an FMI 2.0 name (``Real``, ``Integer``).

    Returns
    -------
    str
        The FMI 3.0 name.
    """
    t = _ALIASES.get(name, name)
    if t not in VALUE_TYPES:
        raise ConfigurationError(f"unknown value type {name!r}; types are {list(VALUE_TYPES)}")
    return t


def _range(t: str) -> tuple[int, int] | None:
    if t == "Boolean":
        return (0, 1)
    if t == "Enumeration":  # FMI 2.0 stores them as Integer, FMI 3.0 as Int64: the narrower, to be safe
        return (-2**31, 2**31 - 1)
    return INTEGER_RANGES.get(t)


def connection_error(src: str, dst: str) -> str | None:
    """Why an output of type ``src`` cannot feed an input of type ``dst``, or None when it can.

    Allowed: equal types; any integer, Boolean or Enumeration into ``Float64``; integers of at
    most 24 bits and Booleans into ``Float32`` (exact); ``Float32`` into ``Float64``; an integer
    type into one whose range contains it; Boolean into any integer type; Enumeration into
    ``Int32`` / ``Int64``.  Not allowed without a conversion block: floats into integers or
    Booleans, integers into Booleans or Enumerations, narrowing integer conversions.

    Parameters
    ----------
    src, dst : str
        Canonical value types (:func:`normalize_type`) of the output and of the input.

    Returns
    -------
    str or None
        The reason, for an error message.
    """
    src, dst = normalize_type(src), normalize_type(dst)
    if src == dst or dst == "Float64":
        return None
    hint = "insert a conversion block (kind = \"convert\")"
    if src in ("Float64", "Float32"):
        return f"a {src} output cannot feed a {dst} input: the value would be rounded; {hint}"
    if dst == "Float32":
        r = _range(src)
        if r is not None and -2**24 <= r[0] and r[1] <= 2**24:
            return None
        return f"a {src} output cannot feed a Float32 input exactly; {hint}"
    if dst == "Boolean":
        return f"a {src} output cannot feed a Boolean input; {hint}"
    if dst == "Enumeration":
        return f"a {src} output cannot feed an Enumeration input (its items are not checked); {hint}"
    if src == "Enumeration" and dst not in ("Int32", "Int64"):
        return f"an Enumeration output can feed Int32, Int64 and Float64 inputs, not {dst}; {hint}"
    rs, rd = _range(src), _range(dst)
    if rs is None or rd is None or rs[0] < rd[0] or rs[1] > rd[1]:
        return f"a {src} output can carry values outside the range of a {dst} input; {hint}"
    return None
