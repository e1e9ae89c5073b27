"""Command-line interface: a thin layer over the Python API.

Every sub-command maps to one function of the package.  Exit codes: 0 on
success, 1 when a run or check failed (``testbed run``: some run failed or was
inconclusive), 2 for bad input (a config, a file, an argument; nothing is run),
3 when ``testbed run`` had runs that ended in error.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

from testbed import __version__
from testbed.core.errors import ConfigurationError, TestbedError


def _bench_dir() -> Path:
    for root in (Path.cwd(), Path(__file__).resolve().parents[1]):
        d = root / "tests" / "benchmarks"
        if d.is_dir():
            return d
    raise ConfigurationError("the benchmarks are files of the repository (tests/benchmarks/), not of the installed "
                             "package: run `testbed bench` from a checkout of the repository (git clone, then "
                             "pip install -e .)")


def _bench_names() -> list[str]:
    try:
        return sorted(p.stem.removeprefix("bench_") for p in _bench_dir().glob("bench_*.py"))
    except ConfigurationError:
        return []


def cmd_bench(args) -> int:
    """Run ``testbed bench NAME``: run ``tests/benchmarks/bench_NAME.py`` and print its result as one JSON object.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments (``name``).

    Returns
    -------
    int
        The exit status: 0, or 2 for an unknown benchmark.

    Raises
    ------
    ConfigurationError
        When there is no ``tests/benchmarks/`` (not run from a checkout of the repository).
    """
    d = _bench_dir()
    names = _bench_names()
    if args.name not in names:
        print(f"unknown benchmark {args.name!r}; available: {', '.join(names)}", file=sys.stderr)
        return 2
    path = d / f"bench_{args.name}.py"
    spec = importlib.util.spec_from_file_location(f"bench_{args.name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    result = mod.run()
    print(json.dumps(result))
    return 0


def cmd_build_fmus(args) -> int:
    """Run ``testbed build-fmus`` with its own options (:func:`testbed.fmubuild.main`).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments (``rest``: the options of ``build-fmus``).

    Returns
    -------
    int
        The exit status of :func:`testbed.fmubuild.main`.
    """
    from testbed import fmubuild

    return fmubuild.main(args.rest)


def _campaign():
    from testbed.campaign import cli as campaign_cli

    return campaign_cli



def main(argv: list[str] | None = None) -> int:
    """The ``testbed`` command: parse the sub-command and run it.

    Parameters
    ----------
    argv : list of str, optional
        The command-line arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status (see the module docstring): 0 success, 1 a failed run or check (or another testbed
        error), 2 bad input, 3 runs that ended in error.
    """
    parser = argparse.ArgumentParser(prog="testbed", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"testbed {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    names = _bench_names()
    p = sub.add_parser("bench", help="run a benchmark from tests/benchmarks and print its JSON result last",
                       description="Run one benchmark of tests/benchmarks/ (a checkout of the repository is needed) "
                                   "and print its figures as one JSON object, last.")
    p.add_argument("name", help="the benchmark: " + (", ".join(names) if names else
                                                      "(none found: run from a checkout of the repository)"))
    p.set_defaults(fn=cmd_bench)

    p = sub.add_parser("build-fmus", add_help=False,
                       help="build the project's plant FMUs from the sources in fmus/ (--help for options)")
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(fn=cmd_build_fmus)

    sub.add_parser("cache", add_help=False, help="build cache: `testbed cache info` (where, how big, its cap) or "
                                                 "`testbed cache clear [--kind KIND]`")
    p = sub.add_parser("design-models", add_help=False,
                       help="envelope-protection design models of any JSBSim aircraft into <out>/aircraft/<name>/ "
                            "(--help for options)")
    p.add_argument("rest", nargs=argparse.REMAINDER)

    _campaign().add_commands(sub)
    importlib.import_module("testbed.export.cli").add_commands(sub)
    importlib.import_module("testbed.ssp.cli").add_commands(sub)

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] and argv[0] not in ("-h", "--help", "--version"):
        from testbed.native.scratch import use_process_scratch

        use_process_scratch()  # what a killed command leaves in its temporary folder, the next one removes
    if argv[:1] == ["build-fmus"]:  # options belong to testbed.fmubuild's own parser
        from testbed import fmubuild

        return fmubuild.main(argv[1:])
    if argv[:1] == ["cache"]:
        from testbed.native.cache import main as cache_main

        return cache_main(argv[1:])
    if argv[:1] == ["design-models"]:
        from testbed.envelope.tool import main as design_main

        return design_main(argv[1:])
    args = parser.parse_args(argv)
    try:
        return args.fn(args)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TestbedError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
