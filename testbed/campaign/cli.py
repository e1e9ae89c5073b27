"""Campaign sub-commands of the ``testbed`` CLI: run, validate, report, list, schema."""

from __future__ import annotations

import sys
from pathlib import Path


def cmd_validate(args) -> int:
    from testbed.campaign.foreign import campaign_file
    from testbed.campaign.spec import load_campaign, parse_overrides

    c = load_campaign(campaign_file(args.file), overrides=parse_overrides(args.set or []))
    print(f"{args.file}: valid; campaign {c.name!r}, {len(c.runs)} run(s), {len(c.model.blocks)} block(s), "
          f"{len(c.model.criteria)} criteria")
    return 0


def cmd_run(args) -> int:
    from testbed.campaign.foreign import campaign_file
    from testbed.campaign.runner import run_campaign
    from testbed.campaign.spec import load_campaign, parse_overrides

    campaign = load_campaign(campaign_file(args.file), overrides=parse_overrides(args.set or []))
    res = run_campaign(campaign, args.out, workers=args.workers, resume=args.resume, scheduler=args.scheduler,
                       progress=not args.quiet and sys.stderr.isatty(), only=args.only)
    c = res.counts
    print(f"{res.ran} run(s) executed, {res.skipped} kept from before, in {res.wall_s:.1f} s: "
          f"{c['passed']} passed, {c['passed_within_tolerance']} passed within tolerance, {c['failed']} failed, "
          f"{c['inconclusive']} inconclusive, {c['error']} error")
    print(f"results: {res.out_dir / 'summary.csv'}\nreport:  {res.out_dir / 'report.html'}")
    return exit_code(c)


#: exit codes of ``testbed run``
EXIT_PASSED, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_ERROR = 0, 1, 2, 3


def exit_code(counts: dict[str, int]) -> int:
    """0 every run passed (within tolerance included), 1 some failed or inconclusive, 3 some ended in error.

    (2 is bad input: the campaign file, an argument, an FMU that cannot be read; nothing is run.)
    """
    if counts.get("error", 0):
        return EXIT_ERROR
    if counts.get("failed", 0) or counts.get("inconclusive", 0):
        return EXIT_FAILED
    return EXIT_PASSED


def cmd_report(args) -> int:
    from testbed.campaign.report import write_report

    print(write_report(args.dir))
    if args.figures:
        from testbed.campaign.figures import write_figures

        paths = write_figures(args.dir, formats=tuple(args.format or ("png", "svg")))
        print(f"{len(paths)} figure file(s) in {args.dir / 'figures'}")
    return 0


def cmd_list(args) -> int:
    from testbed.campaign.catalog import catalog_text

    print(catalog_text())
    return 0


def cmd_schema(args) -> int:
    from testbed.campaign.docs import json_schema, markdown_reference

    if args.format == "json":
        import json

        print(json.dumps(json_schema(), indent=1))
    else:
        print(markdown_reference())
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("run", help="run a campaign file, an SSP (.ssp or a folder with SystemStructure.ssd) or a "
                                   "JSBSim script")
    p.add_argument("file", help="campaign file (TOML, JSON), SSP, or JSBSim script (.xml)")
    p.add_argument("--out", help="output folder (default results/<campaign name>/)")
    p.add_argument("--workers", type=int, help="parallel worker processes (default: CPU count)")
    p.add_argument("--scheduler", help="Dask distributed scheduler address (or DASK_SCHEDULER_ADDRESS)")
    p.add_argument("--resume", action="store_true", help="keep finished runs, run only what is missing")
    p.add_argument("--only", nargs="+", help="run ids or indices to run")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--set", action="append", metavar="PATH=VALUE",
                   help="override a key before running, e.g. simulation.stop_time=2 (repeatable)")
    p.set_defaults(fn=cmd_run)

    p = sub.add_parser("validate", help="check a campaign file, SSP or JSBSim script (nothing is run or written)")
    p.add_argument("file")
    p.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a key, as for run")
    p.set_defaults(fn=cmd_validate)

    p = sub.add_parser("report", help="rebuild report.html from a results folder")
    p.add_argument("dir", type=Path, help="a results folder written by `testbed run` (it holds campaign.json, "
                                          "summary.csv and runs/)")
    p.add_argument("--figures", action="store_true", help="also write the report's overview figures as static "
                   "files for papers (DIR/figures/, through matplotlib: the figures extra)")
    p.add_argument("--format", action="append", choices=["png", "svg", "pdf"],
                   help="format of --figures (repeatable; default png and svg)")
    p.set_defaults(fn=cmd_report)

    p = sub.add_parser("list", help="list aircraft, FMUs, block kinds, filters and shipped campaigns")
    p.set_defaults(fn=cmd_list)

    p = sub.add_parser("schema", help="print the campaign-file reference (Markdown) or its JSON Schema")
    p.add_argument("--format", choices=["markdown", "json"], default="markdown")
    p.set_defaults(fn=cmd_schema)
