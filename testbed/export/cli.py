"""``testbed export-filter``: write a block of a campaign (or block) file with a C form as an FMU."""

from __future__ import annotations

from pathlib import Path


def cmd_export_filter(args) -> int:
    """Run ``testbed export-filter``: export the block and print what the FMU holds.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments (``file``, ``output``, ``fmi``, ``block``, ``run``, ``controller``).

    Returns
    -------
    int
        The exit status (0).
    """
    from testbed.export.source import export_filter

    ex = export_filter(args.file, args.output, fmi_version=args.fmi, block=args.block, run=args.run,
                       controller=args.controller)
    f = ex.form
    print(f"{ex.path}: FMI {ex.fmi_version}.0 Co-Simulation, model identifier {ex.model_identifier!r}, "
          f"{f.kind}")
    print(f"  engine: {f.engine}")
    print(f"  inputs ({len(ex.inputs)}): {', '.join(ex.inputs)}")
    print(f"  tunable parameters ({len(ex.parameters)}): "
          + ", ".join(f"{v.name}={v.start:g}" for v in f.parameters))
    print(f"  outputs ({len(ex.outputs)}): {', '.join(ex.outputs)}")
    # a relative path in a campaign file resolves against the campaign file's folder: print one that works anywhere
    print(f"  replaces the Python block in a campaign with: kind = \"fmu\", path = \"{Path(ex.path).resolve()}\"")
    return 0


def add_commands(sub) -> None:
    """Register ``export-filter`` on the ``testbed`` sub-command parser.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The sub-command parsers of ``testbed``.
    """
    p = sub.add_parser("export-filter", help="export a safety filter (or MRAC) block of a campaign or block file "
                                             "as an FMU (C only: FMI 2.0 or 3.0 Co-Simulation with sources)")
    p.add_argument("file", help="campaign file, or a block file with [blocks.NAME] tables only")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    p.add_argument("-o", "--output", required=True, help="the FMU to write, NAME.fmu (NAME: model identifier)")
    p.add_argument("--block", help="block to export (default: the file's only safety filter)")
    p.add_argument("--run", help="a run of the campaign's sweep (index or run id); default: the file as written")
    p.add_argument("--controller", help="export the filter together with this controller block (the MRAC of a "
                                        "reference filter) as one FMU")
    p.set_defaults(fn=cmd_export_filter)
