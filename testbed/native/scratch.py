"""A scratch folder per testbed process, which the next testbed command removes if the process was killed.

Temporary files (an FMU unpacked to read it, the folder a JSBSim aircraft is
checked in, an export's build tree) are made with :mod:`tempfile`.  Python
removes them when the process ends normally; a process killed by a signal
leaves them behind.  So the command-line interface points :mod:`tempfile` at
``<cache>/tmp/<pid>/`` and, at start, removes the folders of processes that
no longer run.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

from testbed.native.compiler import cache_root


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(root: Path) -> list[Path]:
    """Remove the scratch folders of processes that no longer run.

    Parameters
    ----------
    root : pathlib.Path
        The folder of the per-process scratch folders (``<cache>/tmp``), each named by its process id; a missing
        folder removes nothing.

    Returns
    -------
    list of pathlib.Path
        The removed folders.
    """
    removed = []
    if not root.is_dir():
        return removed
    for d in root.iterdir():
        if d.is_dir() and d.name.isdigit() and int(d.name) != os.getpid() and not _alive(int(d.name)):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def use_process_scratch() -> Path:
    """Make ``<cache>/tmp/<pid>`` this process's temporary folder (removed at exit, or by the next command)."""
    root = cache_root() / "tmp"
    root.mkdir(parents=True, exist_ok=True)
    remove_stale(root)
    d = root / str(os.getpid())
    d.mkdir(exist_ok=True)
    tempfile.tempdir = str(d)
    atexit.register(shutil.rmtree, d, True)
    return d
