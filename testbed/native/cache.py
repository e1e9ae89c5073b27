"""The build cache: its entries, a size cap with least-recently-used eviction, ``testbed cache info|clear``.

Everything the project compiles on first use lands under
:func:`~testbed.native.compiler.cache_root`: plant FMUs (``fmus/``), filter
libraries (``filters/``, ``cforms/``, ``socp/``...), exported filter FMUs
(``filter-fmus/``) and the step-loop extension (``native/``).  An *entry* is
one item directly inside such a folder (a build directory or a file).  Using
an entry marks it (:func:`touch`); adding one evicts the entries used least
recently until the cache is below its cap (``$TESTBED_CACHE_MAX_MB``, default
2048 MiB).  An entry used in the last ten minutes is never evicted: another
process of the same campaign may be loading it.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from testbed.core.errors import ConfigurationError
from testbed.native.compiler import cache_root

DEFAULT_MAX_MB = 2048
#: entries used more recently than this are kept whatever the cap says, s
KEEP_RECENT_S = 600.0


@dataclass(frozen=True)
class Entry:
    """One cache entry: ``kind`` is its folder (``fmus``, ``filters``, ...).

    Parameters
    ----------
    path : Path
        The entry (a build directory or a file).
    kind : str
        Its folder.
    bytes : int
        Its size on disk.
    last_used : float
        When it was last used (seconds since the epoch).
    """

    path: Path
    kind: str
    bytes: int
    last_used: float


def max_bytes() -> int:
    """The cache's cap in bytes (``$TESTBED_CACHE_MAX_MB`` MiB, default :data:`DEFAULT_MAX_MB`)."""
    text = os.environ.get("TESTBED_CACHE_MAX_MB")
    if text is None:
        return DEFAULT_MAX_MB * 2**20
    try:
        mb = float(text)
    except ValueError:
        raise ConfigurationError(f"TESTBED_CACHE_MAX_MB = {text!r} must be a number (MiB)") from None
    if not mb > 0:
        raise ConfigurationError(f"TESTBED_CACHE_MAX_MB = {text!r} must be positive")
    return int(mb * 2**20)


def _size(p: Path) -> int:
    if p.is_file():
        return p.stat().st_size
    total = 0
    for root, _dirs, files in os.walk(p):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_size
            except OSError:
                pass
    return total


def entries(root: Path | None = None) -> list[Entry]:
    """Every entry, least recently used first.

    Parameters
    ----------
    root : Path, optional
        The cache folder (default :func:`~testbed.native.compiler.cache_root`).
    """
    root = root or cache_root()
    out = []
    if not root.is_dir():
        return out
    for kind_dir in sorted(p for p in root.iterdir() if p.is_dir() and p.name != "tmp"):  # tmp: scratch.py
        for item in kind_dir.iterdir():
            try:
                out.append(Entry(item, kind_dir.name, _size(item), item.stat().st_mtime))
            except OSError:
                continue  # removed meanwhile by another process
    return sorted(out, key=lambda e: e.last_used)


def touch(path: Path) -> None:
    """Mark the entry holding ``path`` as used now.

    Parameters
    ----------
    path : Path
        A file or folder inside the cache.
    """
    root = cache_root().resolve()
    p = Path(path).resolve()
    try:
        rel = p.relative_to(root)
    except ValueError:
        return
    if len(rel.parts) >= 2:
        try:
            os.utime(root / rel.parts[0] / rel.parts[1])
        except OSError:
            pass


def evict(cap: int | None = None, *, now: float | None = None) -> list[Entry]:
    """Remove least-recently-used entries until the cache holds at most ``cap`` bytes; returns those removed.

    Parameters
    ----------
    cap : int, optional
        Bytes allowed (default :func:`max_bytes`).
    now : float, optional
        The present time (seconds since the epoch; default the clock).
    """
    cap = max_bytes() if cap is None else cap
    now = time.time() if now is None else now
    es = entries()
    total = sum(e.bytes for e in es)
    removed = []
    for e in es:
        if total <= cap:
            break
        if now - e.last_used < KEEP_RECENT_S:
            continue
        if e.path.is_dir():
            shutil.rmtree(e.path, ignore_errors=True)
        else:
            e.path.unlink(missing_ok=True)
        total -= e.bytes
        removed.append(e)
    return removed


def added(path: Path) -> None:
    """Call after building a new entry at ``path``: mark it and keep the cache under its cap.

    Parameters
    ----------
    path : Path
        The new entry.
    """
    touch(path)
    evict()


def clear(kind: str | None = None) -> list[Entry]:
    """Remove every entry (of one kind); returns those removed.

    Parameters
    ----------
    kind : str, optional
        Only the entries of this folder.
    """
    removed = []
    for e in entries():
        if kind is None or e.kind == kind:
            if e.path.is_dir():
                shutil.rmtree(e.path, ignore_errors=True)
            else:
                e.path.unlink(missing_ok=True)
            removed.append(e)
    return removed


def info_text() -> str:
    """What ``testbed cache info`` prints: the cache's folder, cap, total and size per kind."""
    es = entries()
    lines = [f"build cache: {cache_root()}", f"cap: {max_bytes() / 2**20:.0f} MiB (TESTBED_CACHE_MAX_MB)",
             f"total: {sum(e.bytes for e in es) / 2**20:.1f} MiB in {len(es)} entries"]
    kinds: dict[str, list[Entry]] = {}
    for e in es:
        kinds.setdefault(e.kind, []).append(e)
    for k, group in sorted(kinds.items()):
        last = max(e.last_used for e in group)
        lines.append(f"  {k:<14} {len(group):5d} entries {sum(e.bytes for e in group) / 2**20:9.1f} MiB, last used "
                     f"{time.strftime('%Y-%m-%d %H:%M', time.localtime(last))}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """``testbed cache info|clear [--kind KIND]``.

    Parameters
    ----------
    argv : list of str
        The command's arguments.

    Returns
    -------
    int
        The exit code.
    """
    import argparse

    p = argparse.ArgumentParser(prog="testbed cache", description="Inspect or empty the build cache.")
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("info", help="where the cache is, its size per kind and its cap")
    c = sub.add_parser("clear", help="remove every entry (or those of one kind)")
    c.add_argument("--kind", help="only this folder of the cache (fmus, filters, filter-fmus, native, ...)")
    args = p.parse_args(argv)
    if args.cmd == "info":
        print(info_text())
        return 0
    removed = clear(args.kind)
    print(f"removed {len(removed)} entries, {sum(e.bytes for e in removed) / 2**20:.1f} MiB, from {cache_root()}")
    return 0
