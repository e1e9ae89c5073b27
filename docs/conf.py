"""Sphinx configuration of the testbed documentation site (``sphinx-build -W docs docs/_build/html``)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import gallery_pages  # noqa: E402  (writes the gallery pages from the shipped campaigns)

from testbed import __version__  # noqa: E402

project = "testbed"
author = "the testbed developers"
release = version = __version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "**/_build"]
myst_heading_anchors = 3
autosummary_generate = True
autodoc_default_options = {"members": True, "inherited-members": False, "show-inheritance": True}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_validation_checks: set[str] = set()
suppress_warnings = ["myst.xref_missing", "myst.header"]
nitpicky = False

html_theme = "pydata_sphinx_theme"
html_title = f"testbed {__version__}"
html_theme_options = {"navigation_depth": 3, "show_toc_level": 2}

gallery_pages.write(Path(__file__).resolve().parent / "gallery", ROOT / "campaigns")
