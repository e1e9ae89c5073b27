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
autodoc_default_options = {"members": True, "inherited-members": False, "show-inheritance": True,
                           "ignore-module-all": True}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_validation_checks: set[str] = set()
nitpicky = False

html_theme = "pydata_sphinx_theme"
html_title = f"testbed {__version__}"
html_theme_options = {"navigation_depth": 3, "show_toc_level": 2}

gallery_pages.write(Path(__file__).resolve().parent / "gallery", ROOT / "campaigns")


def _cache_numpydoc_template() -> None:
    """numpydoc 1.x compiles its docstring template anew for every object (a fifth of the build): compile it
    once per builder.  Left alone when numpydoc's internals are not the ones this was written for."""
    import numpydoc.numpydoc as npd
    from numpydoc import docscrape_sphinx as ds

    needed = ("get_doc_object_orig", "SphinxClassDoc", "SphinxFunctionDoc", "SphinxObjDoc", "BuiltinTemplateLoader",
              "SandboxedEnvironment")
    if getattr(npd, "get_doc_object", None) is not ds.get_doc_object or not all(hasattr(ds, n) for n in needed):
        return
    templates: dict[int, object] = {}

    def get_doc_object(obj, what=None, doc=None, config=None, builder=None):
        config = {} if config is None else config
        if id(builder) not in templates:
            dirs = [str(Path(ds.__file__).parent / "templates")]
            if builder is not None:
                loader = ds.BuiltinTemplateLoader()
                loader.init(builder, dirs=dirs)
            else:
                loader = ds.FileSystemLoader(dirs)
            templates[id(builder)] = ds.SandboxedEnvironment(loader=loader).get_template("numpydoc_docstring.rst")
        config["template"] = templates[id(builder)]
        return ds.get_doc_object_orig(obj, what=what, doc=doc, config=config, class_doc=ds.SphinxClassDoc,
                                      func_doc=ds.SphinxFunctionDoc, obj_doc=ds.SphinxObjDoc)

    npd.get_doc_object = get_doc_object


def setup(app) -> None:
    """Run after the extensions' own setup (numpydoc's sets its ``get_doc_object`` there)."""
    _cache_numpydoc_template()
