"""The gallery of the documentation site: one page per shipped campaign, written from the campaign file itself.

Each page gives the campaign's header comment (what it shows, what was measured), its description, its claims
(every criterion with its limit) and a figure of its report.  The figure is drawn at build time from the
campaign's results (``results/<campaign name>/``, or the folder named by ``TESTBED_DOCS_RESULTS``) with the
report's own static export (:func:`testbed.campaign.figures.write_figures`), when those results exist; a page
whose campaign has not been run says how to get its figure.  No figure is committed.

To build the site with every figure (runs every shipped campaign first; a few minutes on 2 cores)::

    python docs/gallery_pages.py --run
    python -m sphinx -W docs docs/_build/html

``python docs/gallery_pages.py --run quickstart state_limit_1d`` runs only the campaigns named.
"""

from __future__ import annotations

import csv
import os
import shutil
import sys
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the figure of a campaign's report shown on its gallery page: the first of these prefixes that the report has
#: (``hist0`` is the campaign's first plot, the one its author put first; ``twin`` pairs filtered and unfiltered)
FIGURE_ORDER = ("hist0", "twin0", "map", "path", "mch", "env", "hist")


def results_root() -> Path:
    """The folder holding ``<campaign name>/summary.csv`` of the runs the gallery draws (``TESTBED_DOCS_RESULTS``)."""
    return Path(os.environ.get("TESTBED_DOCS_RESULTS", ROOT / "results"))


def _header(text: str) -> str:
    lines = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[1:].strip())
    return "\n".join(lines).strip()


def _claim(c: dict) -> str:
    bits = [f"`{c.get('signal', c.get('filter', ''))}`"]
    for k in ("limit", "lower", "upper", "threshold", "tolerance", "allowed", "window", "mode", "expect"):
        if k in c:
            bits.append(f"{k} {c[k]}")
    when = c.get("when")
    cell = str(when).replace("|", "\\|") if when else ""
    return f"| {c['name']} | {c['kind']} | {', '.join(bits)} | {cell} |"


def _statuses(results: Path) -> str:
    with open(results / "summary.csv", newline="") as fh:
        counts = Counter(row.get("status", "") for row in csv.DictReader(fh))
    return ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))


def _figure(results: Path, target: Path) -> bool:
    """Draw the report's figures of ``results`` and copy the chosen one to ``target`` (PNG); False if none."""
    from testbed.campaign.figures import write_figures

    drawn = write_figures(results, formats=("png",))
    for prefix in FIGURE_ORDER:
        chosen = sorted(p for p in drawn if p.name.startswith(prefix))
        if chosen:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(chosen[0], target)
            return True
    return False


def write(out: Path, campaigns: Path, results: Path | None = None) -> list[str]:
    """Write ``out/<campaign>.md`` for every ``campaigns/*.toml`` and the gallery's ``out/index.md``.

    Returns the page names, in order.
    """
    results = results_root() if results is None else results
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for f in sorted(campaigns.glob("*.toml")):
        text = f.read_text()
        raw = tomllib.loads(text)
        name = f.stem
        names.append(name)
        campaign = raw.get("campaign", {})
        desc = campaign.get("description", "").strip()
        lines = [f"# {name}", "", f"`testbed run campaigns/{f.name}`", "", "```text", _header(text) or desc, "```",
                 ""]
        if desc:
            lines += [desc.replace("\n", " "), ""]
        run_dir = results / campaign.get("name", name)
        fig = out / "_figures" / f"{name}.png"
        if (run_dir / "summary.csv").is_file():
            if _figure(run_dir, fig):
                lines += [f"![{name}: the first figure of its report](_figures/{name}.png)", ""]
            lines += [f"Runs drawn here: {_statuses(run_dir)}.", ""]
        else:
            fig.unlink(missing_ok=True)
            lines += [f"No figure in this build: `python docs/gallery_pages.py --run {name}` runs the campaign, "
                      "and the next build draws its report's first figure here.", ""]
        crit = raw.get("criteria", [])
        if crit:
            lines += ["## Claims", "", "| criterion | kind | signal and limits | runs |", "|---|---|---|---|"]
            lines += [_claim(c) for c in crit] + [""]
        (out / f"{name}.md").write_text("\n".join(lines))
    index = ["# Gallery of the shipped campaigns", "",
             "Every campaign of `campaigns/` with the claims it checks and, when it has been run before the build,",
             "the first figure of its report. Run one with `testbed run campaigns/NAME.toml`; its report is",
             "`results/NAME/report.html`.", "", "```{toctree}", ":maxdepth: 1", "", *names, "```", ""]
    (out / "index.md").write_text("\n".join(index))
    return names


def main(argv: list[str]) -> int:
    """``--run [NAME ...]``: run the shipped campaigns (all, or those named) into :func:`results_root`."""
    if not argv or argv[0] != "--run":
        print(__doc__)
        return 2
    sys.path.insert(0, str(ROOT))
    from testbed.campaign.runner import run_campaign

    wanted = set(argv[1:])
    for f in sorted((ROOT / "campaigns").glob("*.toml")):
        if wanted and f.stem not in wanted:
            continue
        name = tomllib.loads(f.read_text()).get("campaign", {}).get("name", f.stem)
        res = run_campaign(f, results_root() / name, report=False)
        print(f"{f.stem}: {dict(res.counts)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
