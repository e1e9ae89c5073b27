"""The gallery of the documentation site: one page per shipped campaign, from the campaign file itself.

Each page gives the campaign's header comment (what it shows, what was measured), its description, its claims
(every criterion with its limit) and, when ``docs/gallery/_figures/<campaign>.png`` exists (written by
``testbed report RESULTS --figures`` after a run), a figure of its report.
"""

from __future__ import annotations

import tomllib
from pathlib import Path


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
    return f"| {c['name']} | {c['kind']} | {', '.join(bits)} | {when or ''} |"


def write(out: Path, campaigns: Path) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for f in sorted(campaigns.glob("*.toml")):
        text = f.read_text()
        raw = tomllib.loads(text)
        name = f.stem
        names.append(name)
        desc = raw.get("campaign", {}).get("description", "").strip()
        lines = [f"# {name}", "", f"`testbed run campaigns/{f.name}`", "", "```text", _header(text) or desc, "```",
                 ""]
        if desc:
            lines += [desc.replace("\n", " "), ""]
        fig = out / "_figures" / f"{name}.png"
        if fig.is_file():
            lines += [f"![{name}](_figures/{name}.png)", ""]
        crit = raw.get("criteria", [])
        if crit:
            lines += ["## Claims", "", "| criterion | kind | signal and limits | runs |", "|---|---|---|---|"]
            lines += [_claim(c) for c in crit] + [""]
        (out / f"{name}.md").write_text("\n".join(lines))
    index = ["# Gallery of the shipped campaigns", "",
             "Every campaign of `campaigns/` with the claim it checks. Run one with `testbed run campaigns/NAME.toml`;",
             "its report is `results/NAME/report.html`.", "", "```{toctree}", ":maxdepth: 1", "", *names, "```", ""]
    (out / "index.md").write_text("\n".join(index))
    return names
