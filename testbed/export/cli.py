"""``testbed export-filter``: write a safety filter of a campaign (or filter) file as an FMU."""

from __future__ import annotations

from pathlib import Path


def cmd_export_filter(args) -> int:
    from testbed.export.source import export_filter

    ex = export_filter(args.file, args.output, fmi_version=args.fmi, block=args.block, run=args.run)
    f = ex.filter
    print(f"{ex.path}: FMI {ex.fmi_version}.0 Co-Simulation, model identifier {ex.model_identifier!r}, "
          f"filter {f.name!r} ({ex.backend} backend, policy {f.policy.name})")
    print(f"  inputs ({len(ex.inputs)}): {', '.join(ex.inputs)}")
    print(f"  tunable parameters ({len(ex.parameters)}): "
          + ", ".join(f"{n}={v:g}" for n, v in zip(f.tunable_names, f.tunable_values)))
    print(f"  outputs ({len(ex.outputs)}): {', '.join(ex.outputs)}")
    # a relative path in a campaign file resolves against the campaign file's folder: print one that works anywhere
    print(f"  replaces the Python block in a campaign with: kind = \"fmu\", path = \"{Path(ex.path).resolve()}\"")
    return 0


def add_commands(sub) -> None:
    """Register ``export-filter`` on the ``testbed`` sub-command parser."""
    p = sub.add_parser("export-filter", help="export the safety filter of a campaign or filter file as an FMU "
                                             "(C only: FMI 2.0 or 3.0 Co-Simulation with sources)")
    p.add_argument("file", help="campaign file, or a filter file with [blocks.NAME] tables only")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    p.add_argument("-o", "--output", required=True, help="the FMU to write, NAME.fmu (NAME: model identifier)")
    p.add_argument("--block", help="filter block to export (default: the file's only safety filter)")
    p.add_argument("--run", help="a run of the campaign's sweep (index or run id); default: the file as written")
    p.set_defaults(fn=cmd_export_filter)
