"""Every public class and function of the package has a numpydoc docstring (the check python-control runs).

Public: a class or function whose name and module path have no leading underscore, defined in the module that
holds it (re-exports are checked where they are defined), and the public methods and properties a public class
defines itself.  A docstring passes when

* it has a summary line and parses as numpydoc without a warning;
* every parameter of the signature (of ``__init__`` for a class, documented in the class docstring as numpydoc
  asks; ``self``/``cls`` aside) is listed under Parameters (or Attributes, for a dataclass), and no listed
  parameter is missing from the signature.

A method that overrides a method of a base class inherits its docstring when it has none (``inspect.getdoc``)
and, when it has one, the parameters the base method documents: an override documents what differs.  In the
same way a class's constructor parameters may be documented by a base class of the package (``name``, ``inputs``
and ``outputs`` of every block by :class:`~testbed.core.block.Block`).  The
fields of a campaign-file model (a pydantic model of :mod:`testbed.campaign.schema` and the kinds' configs) are
documented by their ``Field(description=...)``, which the campaign-file reference prints: such a class needs its
docstring only.

The names that do not pass yet are in ``tests/docstring_allowlist.txt``; that list only shrinks: a name on it that
passes (or no longer exists) fails the test until it is struck off.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import warnings
from functools import cache
from pathlib import Path

import pytest

import testbed

ALLOWLIST = Path(__file__).with_name("docstring_allowlist.txt")


def _modules():
    for info in pkgutil.walk_packages(testbed.__path__, "testbed."):
        if info.name.endswith("__main__") or any(p.startswith("_") for p in info.name.split(".")):
            continue
        yield importlib.import_module(info.name)


def _is_pydantic(cls) -> bool:
    return any(c.__module__.startswith("pydantic") for c in cls.__mro__[1:])


def _params(fn) -> list[str]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    out = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls"):
            continue
        out.append({p.VAR_POSITIONAL: f"*{p.name}", p.VAR_KEYWORD: f"**{p.name}"}.get(p.kind, p.name))
    return out


def _documented(doc) -> set[str]:
    names = set()
    for section in ("Parameters", "Other Parameters", "Attributes"):
        for item in doc[section]:
            for n in item.name.split(","):
                n = n.strip()
                if n:
                    names.add(n)
                    names.add(n.lstrip("*"))
    return names


def _base_documented(owner, name: str) -> set[str]:
    from numpydoc.docscrape import NumpyDocString

    names: set[str] = set()
    for base in (owner.__mro__[1:] if owner is not None else ()):
        meth = vars(base).get(name)
        doc = getattr(meth, "__doc__", None)
        if doc:
            try:
                names |= _documented(NumpyDocString(inspect.cleandoc(doc)))
            except Exception:
                pass
    return names


def problems(obj, kind: str, owner=None) -> list[str]:
    """What keeps ``obj``'s docstring from being a numpydoc docstring (empty when it is one).

    Parameters
    ----------
    obj : class, function or property
        The definition checked.
    kind : {"class", "function", "property"}
        What ``obj`` is (a method is a function).
    owner : type, optional
        The class that defines ``obj`` when it is a method: the parameters documented by the methods it
        overrides count as documented.

    Returns
    -------
    list of str
        One message per problem.
    """
    from numpydoc.docscrape import NumpyDocString

    text = inspect.getdoc(obj)
    if not text or not text.strip():
        return ["no docstring"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            doc = NumpyDocString(text)
        except Exception as e:  # numpydoc raises ParseError on malformed sections
            return [f"not numpydoc: {e}"]
    out = [f"numpydoc: {w.message}" for w in caught]
    if not doc["Summary"]:
        out.append("no summary line")
    if kind == "property":
        return out
    if kind == "class":
        if _is_pydantic(obj):
            return out
        init = obj.__init__ if "__init__" in vars(obj) or dataclasses.is_dataclass(obj) else None
        sig_params = _params(init) if init is not None else []
        names = _documented(doc)
        if "__init__" in vars(obj) and obj.__init__.__doc__:
            names |= _documented(NumpyDocString(inspect.cleandoc(obj.__init__.__doc__)))
        for base in obj.__mro__[1:]:
            if base.__module__.startswith("testbed") and base.__doc__:
                names |= _documented(NumpyDocString(inspect.cleandoc(base.__doc__)))
    else:
        sig_params = _params(obj)
        names = _documented(doc)
        if owner is not None:
            names |= _base_documented(owner, obj.__name__)
    missing = [p for p in sig_params if p not in names and p.lstrip("*") not in names]
    if missing:
        out.append(f"parameters not documented: {', '.join(missing)}")
    if sig_params:
        stale = [n for n in {i.name for s in ("Parameters",) for i in doc[s]}
                 if all(part.strip().lstrip("*") not in {p.lstrip("*") for p in sig_params}
                        for part in n.split(","))]
        if stale:
            out.append(f"documented but not parameters: {', '.join(sorted(stale))}")
    return out


@cache
def public_definitions() -> dict[str, tuple[object, str, type | None]]:
    """``qualified name -> (object, kind, owner class)`` for every public class, function, method and property."""
    found: dict[str, tuple[object, str, type | None]] = {}
    for mod in _modules():
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj):
                found[f"{mod.__name__}.{name}"] = (obj, "function", None)
            elif inspect.isclass(obj):
                found[f"{mod.__name__}.{name}"] = (obj, "class", None)
                if _is_pydantic(obj) or issubclass(obj, BaseException):
                    continue
                for mname, m in vars(obj).items():
                    if mname.startswith("_"):
                        continue
                    if isinstance(m, property):
                        found[f"{mod.__name__}.{name}.{mname}"] = (m, "property", obj)
                    elif isinstance(m, (staticmethod, classmethod)):
                        found[f"{mod.__name__}.{name}.{mname}"] = (getattr(obj, mname), "function", obj)
                    elif inspect.isfunction(m):
                        found[f"{mod.__name__}.{name}.{mname}"] = (getattr(obj, mname), "function", obj)
    return found


def _allowlist() -> set[str]:
    if not ALLOWLIST.is_file():
        return set()
    return {ln.split("#")[0].strip() for ln in ALLOWLIST.read_text().splitlines()} - {""}


@cache
def failures() -> dict[str, list[str]]:
    out = {}
    for name, (obj, kind, owner) in public_definitions().items():
        p = problems(obj, kind, owner)
        if p:
            out[name] = p
    return out


def test_there_are_public_definitions_to_check():
    defs = public_definitions()
    assert len(defs) > 500
    assert "testbed.filters.filter.SafetyFilter" in defs and "testbed.core.diagram.Diagram" in defs


def test_every_public_definition_has_a_numpydoc_docstring():
    allowed = _allowlist()
    bad = {n: p for n, p in failures().items() if n not in allowed}
    lines = [f"{n}: {'; '.join(p)}" for n, p in sorted(bad.items())]
    assert not bad, f"{len(bad)} public definition(s) without a numpydoc docstring:\n" + "\n".join(lines)


def test_the_allowlist_only_shrinks():
    allowed = _allowlist()
    done = sorted(allowed - set(failures()))
    assert not done, ("these names pass now (or no longer exist): strike them off tests/docstring_allowlist.txt:\n"
                      + "\n".join(done))


@pytest.mark.parametrize("text, kind, expect", [
    ("", "function", "no docstring"),
    ("Add.\n\nParameters\n----------\na : float\n", "function", "parameters not documented: b"),
    ("Add.\n\nParameters\n----------\na, b : float\nc : float\n", "function", "documented but not parameters: c"),
])
def test_the_check_catches_what_it_should(text, kind, expect):
    def add(a, b):
        return a + b

    add.__doc__ = text
    assert any(expect in p for p in problems(add, kind))


def test_the_check_passes_a_numpydoc_docstring():
    def add(a, b=1.0, *rest):
        """Add two numbers.

        Parameters
        ----------
        a, b : float
            The numbers [any unit, the same for both].
        *rest : float
            More numbers.
        """

    assert problems(add, "function") == []
