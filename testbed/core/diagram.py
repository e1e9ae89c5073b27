"""Diagram: blocks and the connections between their ports.

A connection goes from one output port to one input port (an output may fan
out; an input has at most one source).  Ports are addressed as
``"block.port"``.  Units must agree: a connection from ``deg`` to ``rad`` is an
error, not a silent factor of 57.  So must value types
(:func:`testbed.core.valuetypes.connection_error`: a ``Float64`` output into an
``Int32`` input needs a :class:`~testbed.blocks.basic.Convert` block) and
shapes (a vector output feeds a vector input of the same shape).

Inserting a safety filter on a connection (:meth:`Diagram.insert`) replaces
``A.y -> B.u`` by ``A.y -> F.in`` and ``F.out -> B.u``; neither ``A`` nor ``B``
changes.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from testbed.core.block import Block
from testbed.core.errors import AlgebraicLoopError, ConfigurationError
from testbed.core.valuetypes import connection_error


@dataclass(frozen=True)
class Connection:
    """A wire from ``src_block.src_port`` (an output) to ``dst_block.dst_port`` (an input).

    Parameters
    ----------
    src_block, src_port : str
        The block and output port that drive the wire.
    dst_block, dst_port : str
        The block and input port it feeds.
    scale, offset : float
        Unit conversion: the input receives ``scale * output + offset`` (1 and 0 when the units agree).
    """

    src_block: str
    src_port: str
    dst_block: str
    dst_port: str
    scale: float = 1.0  # unit conversion: the input receives scale * output + offset
    offset: float = 0.0

    @property
    def src(self) -> str:
        """The output address, ``"block.port"``."""
        return f"{self.src_block}.{self.src_port}"

    @property
    def dst(self) -> str:
        """The input address, ``"block.port"``."""
        return f"{self.dst_block}.{self.dst_port}"

    def __str__(self) -> str:
        return f"{self.src} -> {self.dst}"


def split_address(address: str) -> tuple[str, str]:
    """Split ``"block.port"`` at the first dot (port names may contain dots or slashes).

    Parameters
    ----------
    address : str
        A port address, ``"block.port"``.

    Returns
    -------
    tuple of str
        ``(block, port)``; a :class:`ConfigurationError` when either part is missing.
    """
    block, sep, port = address.partition(".")
    if not sep or not block or not port:
        raise ConfigurationError(f"port address {address!r} must look like 'block.port'")
    return block, port


class Diagram:
    """A set of named blocks and connections between their ports.

    Parameters
    ----------
    blocks : iterable of Block
        Blocks to add now (more with :meth:`add`); names must be unique.
    """

    def __init__(self, blocks: Iterable[Block] = ()) -> None:
        self.blocks: dict[str, Block] = {}
        self.connections: list[Connection] = []
        for b in blocks:
            self.add(b)

    # -- building ----------------------------------------------------------
    def add(self, block: Block) -> Block:
        """Add a block; its name must be new to the diagram.

        Parameters
        ----------
        block : Block
            The block.

        Returns
        -------
        Block
            The same block, for chaining.
        """
        if block.name in self.blocks:
            raise ConfigurationError(f"diagram already has a block named {block.name!r}")
        self.blocks[block.name] = block
        return block

    def block(self, name: str) -> Block:
        """The block called ``name``.

        Parameters
        ----------
        name : str
            Block name.

        Returns
        -------
        Block
            The block; a :class:`ConfigurationError` listing the blocks when there is none of that name.
        """
        try:
            return self.blocks[name]
        except KeyError:
            raise ConfigurationError(
                f"no block named {name!r}; blocks are {sorted(self.blocks)}"
            ) from None

    def connect(self, src: str, dst: str, *, check_units: bool = True, convert: bool = False) -> Connection:
        """Connect output ``src`` (``"block.port"``) to input ``dst``.

        Parameters
        ----------
        src, dst : str
            Output and input addresses.
        check_units : bool
            Refuse ports whose units differ (the default), naming the factor between them.
        convert : bool
            Instead, convert between units of the same dimension (``deg`` into ``rad``, ``ft`` into ``m``):
            the input receives ``scale * output + offset`` (:mod:`testbed.core.units`).
        """
        sb, sp = split_address(src)
        db, dp = split_address(dst)
        sblk, dblk = self.block(sb), self.block(db)
        so = sblk.outputs[sblk.output_index(sp)]
        di = dblk.inputs[dblk.input_index(dp)]
        for c in self.connections:
            if c.dst_block == db and c.dst_port == dp:
                raise ConfigurationError(f"input {dst} is already connected to {c.src}")
        scale, offset = 1.0, 0.0
        if check_units and so.unit and di.unit and so.unit != di.unit:
            from testbed.core.units import conversion, describe

            conv = conversion(so.unit, di.unit)
            if isinstance(conv, str):
                raise ConfigurationError(f"unit mismatch on {src} -> {dst}: output is in {so.unit!r}, input expects "
                                         f"{di.unit!r}: {conv}")
            if not convert:
                raise ConfigurationError(
                    f"unit mismatch on {src} -> {dst}: output is in {so.unit!r}, input expects {di.unit!r} "
                    f"(the conversion is {describe(*conv)}); convert explicitly (a gain block, or "
                    f"unit_conversion = \"convert\" in [simulation]) or connect a port in {di.unit!r}")
            scale, offset = conv
        if so.shape != di.shape:
            raise ConfigurationError(
                f"shape mismatch on {src} -> {dst}: output has shape {so.shape}, input {di.shape}")
        why = connection_error(so.type, di.type)
        if why is not None:
            raise ConfigurationError(f"type mismatch on {src} -> {dst}: {why}")
        conn = Connection(sb, sp, db, dp, scale, offset)
        self.connections.append(conn)
        return conn

    def disconnect(self, dst: str) -> Connection:
        """Remove the connection that feeds input ``dst``.

        Parameters
        ----------
        dst : str
            Input address, ``"block.port"``.

        Returns
        -------
        Connection
            The removed connection; a :class:`ConfigurationError` when the input is not connected.
        """
        db, dp = split_address(dst)
        for i, c in enumerate(self.connections):
            if c.dst_block == db and c.dst_port == dp:
                return self.connections.pop(i)
        raise ConfigurationError(f"input {dst} is not connected")

    def insert(self, block: Block, on: str, *, input: str, output: str) -> None:
        """Put ``block`` on the connection that feeds input ``on``.

        Parameters
        ----------
        block : Block
            The block to insert (for example a safety filter); added if new.
        on : str
            The destination input of the existing connection, ``"plant.u"``.
        input, output : str
            The inserted block's port names that take the old source and
            feed the old destination.
        """
        if block.name in self.blocks and self.blocks[block.name] is not block:
            raise ConfigurationError(f"diagram already has a different block named {block.name!r}")
        old = self.disconnect(on)
        added = block.name not in self.blocks
        if added:
            self.add(block)
        n_before = len(self.connections)
        try:
            self.connect(old.src, f"{block.name}.{input}")
            self.connect(f"{block.name}.{output}", on)
        except ConfigurationError:
            del self.connections[n_before:]  # only the connections made here
            self.connections.append(old)
            if added:
                del self.blocks[block.name]
            raise

    # -- analysis ----------------------------------------------------------
    def source_of(self) -> dict[tuple[str, int], tuple[str, int]]:
        """Map (dst block, input index) to (src block, output index)."""
        out = {}
        for c in self.connections:
            sblk, dblk = self.blocks[c.src_block], self.blocks[c.dst_block]
            out[(c.dst_block, dblk.input_index(c.dst_port))] = (c.src_block, sblk.output_index(c.src_port))
        return out

    def conversions(self) -> dict[tuple[str, int], tuple[float, float]]:
        """Map (dst block, input index) to ``(scale, offset)`` for the connections that convert units."""
        return {(c.dst_block, self.blocks[c.dst_block].input_index(c.dst_port)): (c.scale, c.offset)
                for c in self.connections if c.scale != 1.0 or c.offset != 0.0}

    def port_order(self) -> list[tuple[str, str, int]]:
        """Order the evaluation of ports at one instant (Gauss-Seidel over feedthrough).

        Returns a list of ``(kind, block, index)`` with kind ``"in"`` (set an
        input) or ``"out"`` (read an output), such that every output is read
        after the inputs it depends on and every input is set after its source
        output is read.  Ties are broken by block insertion order, then port
        order, so the result is deterministic.

        Raises
        ------
        AlgebraicLoopError
            If the direct-feedthrough dependencies form a cycle.
        """
        names = list(self.blocks)
        rank = {n: i for i, n in enumerate(names)}
        src_of = self.source_of()
        nodes: list[tuple[str, str, int]] = []
        preds: dict[tuple[str, str, int], list[tuple[str, str, int]]] = {}
        for n in names:
            blk = self.blocks[n]
            deps = blk.output_dependencies()
            for i in range(len(blk.inputs)):
                node = ("in", n, i)
                nodes.append(node)
                s = src_of.get((n, i))
                preds[node] = [("out", s[0], s[1])] if s else []
            for j in range(len(blk.outputs)):
                node = ("out", n, j)
                nodes.append(node)
                preds[node] = [("in", n, i) for i in deps.get(j, ())]
        # Kahn's algorithm with a stable priority: block rank, then outputs of
        # state-only ports first, then port index.
        import heapq

        indeg = {v: len(preds[v]) for v in nodes}
        succs: dict[tuple[str, str, int], list[tuple[str, str, int]]] = {v: [] for v in nodes}
        for v in nodes:
            for p in preds[v]:
                succs[p].append(v)

        def key(v: tuple[str, str, int]) -> tuple[int, int, int]:
            return (rank[v[1]], 0 if v[0] == "in" else 1, v[2])

        heap = [(key(v), v) for v in nodes if indeg[v] == 0]
        heapq.heapify(heap)
        order = []
        while heap:
            _, v = heapq.heappop(heap)
            order.append(v)
            for w in succs[v]:
                indeg[w] -= 1
                if indeg[w] == 0:
                    heapq.heappush(heap, (key(w), w))
        if len(order) < len(nodes):
            raise AlgebraicLoopError(self._find_cycle({v for v in nodes if indeg[v] > 0}, preds))
        return order

    def _find_cycle(self, remaining, preds) -> list[str]:
        start = min(remaining, key=lambda v: (list(self.blocks).index(v[1]), v[0], v[2]))
        path, seen, v = [], {}, start
        while v not in seen:
            seen[v] = len(path)
            path.append(v)
            v = next(p for p in preds[v] if p in remaining)
        cycle = list(reversed(path[seen[v]:]))
        label = []
        for kind, b, i in cycle:
            blk = self.blocks[b]
            port = blk.inputs[i].name if kind == "in" else blk.outputs[i].name
            label.append(f"{b}.{port}")
        return label

    def describe(self) -> str:
        """The blocks and connections, one connection a line."""
        lines = [f"blocks: {', '.join(b.describe() for b in self.blocks.values())}"]
        lines += [f"  {c}" for c in self.connections]
        return "\n".join(lines)
