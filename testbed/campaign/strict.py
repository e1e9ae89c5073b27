"""The base of every campaign-file model: unknown keys are errors, and booleans and strings are not numbers.

pydantic's lax mode turns ``k = true`` into ``1.0`` and ``k = "2.0"`` into
``2.0``.  Its strict mode refuses those, but also refuses a TOML list where a
tuple is expected (``window = [0, 5]``), which is how a file writes a pair.
So the models stay lax about containers and integers (``3`` is a valid float),
and a before-validator refuses a bool or a str wherever the annotation asks
for a number and admits neither.
"""

from __future__ import annotations

import collections.abc as cabc
import types
import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, model_validator


def _members(tp) -> tuple:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return tuple(m for a in typing.get_args(tp) for m in _members(a))
    if typing.get_origin(tp) is typing.Annotated:
        return _members(typing.get_args(tp)[0])
    return (tp,)


def _admits(tp, kind: type) -> bool:
    """Whether annotation ``tp`` admits a value of type ``kind`` (bool or str) as it is."""
    for m in _members(tp):
        if m is Any or m is kind or m is object:
            return True
        if typing.get_origin(m) is typing.Literal and any(isinstance(a, kind) for a in typing.get_args(m)):
            return True
        if kind is str and isinstance(m, type) and issubclass(m, str):
            return True
    return False


def _wants_number(tp) -> bool:
    return any(m in (float, int) for m in _members(tp))


def loose_values(value, tp, path: str) -> list[str]:
    """Places in ``value`` where ``tp`` asks for a number and gets a bool or a str (one message each).

    Parameters
    ----------
    value : object
        The raw value of the campaign file (TOML / JSON types: bool, str, numbers, lists, tables).
    tp : type or typing annotation
        The annotation of the field the value goes into (unions, lists, tuples, dicts and models followed).
    path : str
        The key path of the value, used in the messages (``blocks.f16.ic.ic/h-sl-ft``).

    Returns
    -------
    list of str
        One message per bool or str found where only a number is accepted; empty when there is none.
    """
    if isinstance(value, bool):
        if _wants_number(tp) and not _admits(tp, bool):
            return [f"{path}: expected a number, got the boolean {str(value).lower()}"]
        return []
    if isinstance(value, str):
        if _wants_number(tp) and not _admits(tp, str):
            return [f"{path}: expected a number, got the string {value!r} (write numbers without quotes)"]
        return []
    out: list[str] = []
    if isinstance(value, (list, tuple)):
        for m in _members(tp):
            origin, args = typing.get_origin(m), typing.get_args(m)
            if origin in (list, tuple, cabc.Sequence):
                if origin is tuple and args and args[-1] is not Ellipsis:
                    for i, (v, a) in enumerate(zip(value, args)):
                        out += loose_values(v, a, f"{path}.{i}")
                elif args:
                    for i, v in enumerate(value):
                        out += loose_values(v, args[0], f"{path}.{i}")
                return out
    elif isinstance(value, dict):
        for m in _members(tp):
            origin, args = typing.get_origin(m), typing.get_args(m)
            if origin in (dict, cabc.Mapping) and len(args) == 2:
                for k, v in value.items():
                    out += loose_values(v, args[1], f"{path}.{k}")
                return out
    return out


class StrictConfig(BaseModel):
    """A campaign-file table: unknown keys are errors; a bool or a str is never taken for a number."""

    model_config = ConfigDict(extra="forbid", protected_namespaces=())

    @model_validator(mode="before")
    @classmethod
    def _no_loose_numbers(cls, data):
        if not isinstance(data, dict):
            return data
        problems = []
        for name, field in cls.model_fields.items():
            key = field.alias or name
            if key in data:
                problems += loose_values(data[key], field.annotation, key)
        if problems:
            raise ValueError("; ".join(problems))
        return data
