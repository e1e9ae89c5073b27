"""Units of ports, parsed and converted with pint.

A port's unit is a string (``"rad"``, ``"m/s2"``, ``"ft"``, ``"kts"``...).  When
a connection joins two ports whose units differ, :func:`conversion` gives the
affine map ``y = scale * x + offset`` from the output's unit to the input's,
or says why there is none (different dimensions, a unit pint does not know).
The diagram refuses such a connection with the factor named, unless it is
asked to convert (``Diagram.connect(..., convert=True)``; a campaign's
``[simulation] unit_conversion = "convert"``).

Spellings of the project and of JSBSim are understood besides pint's own:
an exponent written without ``**`` (``m/s2``), ``kts`` (knots), ``fps``
(ft/s), ``psf`` (lbf/ft^2).  ``g`` is a load factor in this domain, not a
gram, and is compared as a name only.  An empty unit is "not stated": it
matches anything and is never converted.
"""

from __future__ import annotations

import functools
import re

#: unit strings compared by name only (never converted)
OPAQUE = {"g"}

_ALIASES = {"kts": "knot", "kt": "knot", "fps": "foot / second", "psf": "pound_force / foot ** 2",
            "lbs": "pound"}


@functools.lru_cache(maxsize=1)
def registry():
    import pint

    return pint.UnitRegistry(autoconvert_offset_to_baseunit=True)


def _normalised(unit: str) -> str:
    u = unit.strip()
    u = _ALIASES.get(u, u)
    return re.sub(r"([A-Za-z])(\d+)", r"\1**\2", u)  # m/s2 -> m/s**2


@functools.lru_cache(maxsize=512)
def conversion(src: str, dst: str) -> tuple[float, float] | str:
    """``(scale, offset)`` with ``dst_value = scale * src_value + offset``, or the reason there is none.

    Equal strings and empty units give ``(1.0, 0.0)``.
    """
    if src == dst or not src or not dst:
        return (1.0, 0.0)
    if src in OPAQUE or dst in OPAQUE:
        return f"{src!r} and {dst!r} are different units ({'/'.join(sorted(OPAQUE))} is a load factor here)"
    import pint

    ureg = registry()
    try:
        a, b = ureg.Unit(_normalised(src)), ureg.Unit(_normalised(dst))
    except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError, AttributeError, ValueError,
            TypeError, AssertionError):
        return f"{src!r} and {dst!r} differ and at least one is not a unit pint knows"
    if a.dimensionality != b.dimensionality:
        return f"{src!r} ({a.dimensionality}) cannot become {dst!r} ({b.dimensionality})"
    zero = ureg.Quantity(0.0, a).to(b).magnitude
    one = ureg.Quantity(1.0, a).to(b).magnitude
    return (float(one - zero), float(zero))


def describe(scale: float, offset: float) -> str:
    """A unit conversion in words for messages: ``"x 57.2958"``, ``"x 1.8 + 32"``.

    Parameters
    ----------
    scale, offset : float
        The conversion ``y = scale x + offset``.

    Returns
    -------
    str
    """
    return f"x {scale:.6g}" + (f" + {offset:.6g}" if offset else "")
