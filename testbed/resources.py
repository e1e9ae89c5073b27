"""Where the project's data folders are: ``aircraft/``, ``fmus/`` and ``campaigns/``.

In a checkout (and an editable install) they are the repository's own
folders.  A wheel carries copies of them under ``testbed/_share/`` (written by
``setup.py`` at build time), so an installed package finds the F-16 and C172x
design models, the FMU sources and the shipped campaigns without the
repository.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent

#: the folders a wheel copies into ``testbed/_share/``
SHARED = ("aircraft", "fmus", "campaigns")


def data_root() -> Path:
    """The folder holding ``aircraft/``, ``fmus/`` and ``campaigns/``.

    The repository root when this package runs from a checkout (the root has
    the project's ``pyproject.toml``), else the wheel's ``testbed/_share``.
    """
    repo = _PACKAGE.parent
    if (repo / "pyproject.toml").is_file() and (repo / "fmus").is_dir():
        return repo
    return _PACKAGE / "_share"


def in_checkout() -> bool:
    """Whether the package runs from the repository (writable data folders, benchmarks present)."""
    return data_root() == _PACKAGE.parent
