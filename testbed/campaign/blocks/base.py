"""Base of the block kinds a campaign file can name, and their registry.

Each kind is a pydantic model with a literal ``kind`` field and a
``build(name, ctx)`` method that returns a :class:`~testbed.core.Block`.
Kinds live in the modules of this package by family (plants, signals,
filters); a new kind is a new model decorated with :func:`register`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import Field

from testbed.campaign.strict import StrictConfig
from testbed.core.block import Block

_REGISTRY: dict[str, type[BlockConfigBase]] = {}


@dataclass
class BuildContext:
    """What a block factory gets besides its own config.

    Attributes
    ----------
    base_dir : Path
        Folder of the campaign file; relative paths resolve against it.
    seed : int
        The run's seed: one per Monte Carlo draw, derived from the campaign
        seed, and the same for every grid/zip point of that draw.
    fmu_dir : Path or None
        Folder of the project's built-in FMUs (``builtin:NAME`` paths).
    extras : dict
        What the runner passes besides (``builtin_fmus``: the built FMU of each ``builtin:NAME``).
    """

    base_dir: Path
    seed: int = 0
    fmu_dir: Path | None = None
    extras: dict = field(default_factory=dict)

    def block_seed(self, block: str) -> int:
        """A seed for one block of this run: stable, and different per block.

        Parameters
        ----------
        block : str
            Block name.

        Returns
        -------
        int
        """
        digest = hashlib.sha256(f"{self.seed}:{block}".encode()).digest()
        return int.from_bytes(digest[:8], "little")

    def resolve(self, path: str) -> Path:
        """A path of the campaign file as an absolute path (relative to :attr:`base_dir`; ``~`` expanded).

        Parameters
        ----------
        path : str
            The path as written.

        Returns
        -------
        Path
        """
        p = Path(path).expanduser()
        return p if p.is_absolute() else (self.base_dir / p)


class BlockConfigBase(StrictConfig):
    """Fields every block kind has."""

    step_size: float | None = Field(
        None, gt=0, allow_inf_nan=False,
        description="The block's own step [s]; an integer multiple or divisor of the communication step. "
                    "Default: the communication step.")
    inputs: dict[str, float] = Field(
        default_factory=dict,
        description="Values of input ports that no connection feeds, e.g. {vy = 0.0}. Every input of every block "
                    "must be connected or given a value here (or by a key of the kind that sets it, such as a "
                    "filter's 'measured' table): an input left open is an error, never a silent 0.")
    plausible: dict[str, tuple[float, float]] = Field(
        default_factory=dict,
        description="Plausible ranges of this block's output ports, port = [lo, hi], beyond which its numbers mean "
                    "nothing (added to the ranges the block declares itself): a recorded signal outside fails the "
                    "run as diverged (see [health]).")

    def build(self, name: str, ctx: BuildContext) -> Block:  # pragma: no cover - abstract
        raise NotImplementedError

    def input_values(self) -> dict[str, float]:
        """Input port -> value it holds while unconnected, as this config gives them."""
        return dict(self.inputs) if isinstance(self.inputs, dict) else {}

    def explicit_inputs(self) -> set[str]:
        """Input ports this config gives a value to (so they may stay unconnected)."""
        return set(self.input_values())

    #: signals (output port names) that carry safety-filter statistics, if any
    def filter_signals(self, name: str) -> dict[str, str] | None:
        return None


def register(cls: type[BlockConfigBase]) -> type[BlockConfigBase]:
    """Register a block-kind model under its ``kind`` (a class decorator); a kind registered twice is an error.

    Parameters
    ----------
    cls : type
        A :class:`BlockConfigBase` subclass whose ``kind`` field has a default.

    Returns
    -------
    type
        ``cls``.
    """
    kind = cls.model_fields["kind"].default
    if kind in _REGISTRY:
        raise ValueError(f"block kind {kind!r} registered twice")
    _REGISTRY[kind] = cls
    return cls


def registered_kinds() -> dict[str, type[BlockConfigBase]]:
    """Every block kind of a campaign file and its model."""
    return dict(_REGISTRY)


def numpydoc_params(obj) -> dict[str, str]:
    """Parameter descriptions from the ``Parameters`` section of a numpydoc docstring.

    Parameters
    ----------
    obj : object
        A class or function.
    """
    import inspect
    import re

    doc = inspect.getdoc(obj) or ""
    m = re.search(r"^Parameters\n-+\n(.*?)(?=^\S[^\n]*\n-+\n|\Z)", doc, re.S | re.M)
    out: dict[str, str] = {}
    if not m:
        return out
    names: list[str] = []
    text: list[str] = []
    for line in m.group(1).splitlines():
        if line and not line.startswith(" "):
            for n in names:
                out[n] = " ".join(text)
            names = [n.strip() for n in line.split(" : ")[0].split(",")]
            text = [f"({line.split(' : ', 1)[1].strip()})"] if " : " in line else []
        elif line.strip():
            text.append(line.strip())
    for n in names:
        out[n] = " ".join(text)
    return out


def _plain(tp):
    """Sequence[X] -> list[X] and Mapping[K, V] -> dict[K, V], also inside unions (TOML gives lists and tables)."""
    import collections.abc as cabc
    import types
    import typing

    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        out = _plain(args[0])
        for a in args[1:]:
            out = out | _plain(a)
        return out
    if origin in (cabc.Sequence, list, tuple) and args and origin is not tuple:
        return list[_plain(args[0])]
    if origin in (cabc.Mapping, dict) and len(args) == 2:
        return dict[args[0], _plain(args[1])]
    return tp


def config_from_init(kind: str, cls, *, exclude: tuple[str, ...] = (), summary: str | None = None,
                     factory=None, extra_fields: dict | None = None):
    """Generate and register a block-kind model from the constructor of the Block class ``cls``.

    Field names, types and defaults come from ``cls.__init__``'s signature and
    descriptions from its numpydoc docstring, so the campaign reference
    documents exactly what the class takes.  ``factory(name, cfg_dict, ctx)``
    may adapt arguments (resolve paths, derive seeds); by default the class is
    called as ``cls(name, **fields)``.

    Parameters
    ----------
    kind : str
        The kind's name in a campaign file.
    exclude : tuple of str
        Constructor parameters that are not fields.
    summary : str, optional
        Description of the ``kind`` field (default none; the model's docstring is the class docstring's first
        paragraph).
    factory : callable, optional
        ``factory(name, cfg_dict, ctx) -> Block``.
    extra_fields : dict, optional
        More fields, ``name -> (type, pydantic Field)``.

    Returns
    -------
    type
        The registered model.
    """
    import inspect
    import typing

    from pydantic import create_model

    hints = typing.get_type_hints(cls.__init__)
    docs = {**numpydoc_params(cls.__init__), **numpydoc_params(cls)}
    fields: dict = {"kind": (typing.Literal[kind], Field(kind, description=summary or ""))}
    for p in list(inspect.signature(cls.__init__).parameters.values())[2:]:
        if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL) or p.name in exclude or p.name == "step_size":
            continue
        tp = _plain(hints.get(p.name, typing.Any))
        default = ... if p.default is inspect.Parameter.empty else p.default
        fields[p.name] = (tp, Field(default, description=docs.get(p.name, "")))
    fields.update(extra_fields or {})
    # keys every kind has (BlockConfigBase) that the class does not take itself are the campaign layer's
    params = set(inspect.signature(cls.__init__).parameters) | set(extra_fields or {})
    layer = {k for k in BlockConfigBase.model_fields if k not in params and k not in fields}

    def build(self, name: str, ctx: BuildContext):
        kw = self.model_dump(exclude={"kind", *layer})
        if factory is not None:
            return factory(name, kw, ctx)
        return cls(name, **kw)

    doc = (inspect.getdoc(cls) or kind).split("\n\n")[0]
    model = create_model(f"{cls.__name__}Config", __base__=BlockConfigBase, __doc__=doc, **fields)
    model.build = build
    return register(model)
