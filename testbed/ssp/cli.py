"""``testbed export-ssp``: write the diagram of a campaign run as an SSP."""

from __future__ import annotations


def cmd_export_ssp(args) -> int:
    """Run ``testbed export-ssp``: export the campaign run's diagram and print what the SSP holds.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments (``file``, ``output``, ``run``).

    Returns
    -------
    int
        The exit status (0).
    """
    from testbed.ssp.writer import export_ssp

    ex = export_ssp(args.file, args.output, run=args.run)
    print(f"{ex.path}: SSP 1.0, {len(ex.components)} component(s), {len(ex.connections)} connection(s), "
          f"step {ex.step_size:g} s, stop {ex.stop_time:g} s")
    for name, what in ex.components.items():
        print(f"  {name}: {what}")
    for k, v in ex.constants.items():
        print(f"  {k} = {v:g} (a constant source, as a parameter)")
    return 0


def add_commands(sub) -> None:
    """Register ``export-ssp`` on the ``testbed`` sub-command parser.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The sub-command parsers of ``testbed``.
    """
    p = sub.add_parser("export-ssp", help="write the diagram of a campaign run as an SSP 1.0 system (FMUs, filters "
                                          "as their exported FMUs, sources as FMUs or parameters)")
    p.add_argument("file", help="campaign file")
    p.add_argument("-o", "--output", required=True, help="NAME.ssp (a zip archive) or a folder (unpacked)")
    p.add_argument("--run", help="a run of the campaign's sweep (index or run id); default the first run")
    p.set_defaults(fn=cmd_export_ssp)
