"""What is available: aircraft, FMUs, block kinds, filters and shipped campaigns (``testbed list``)."""

from __future__ import annotations

from pathlib import Path

from testbed.resources import data_root

ROOT = data_root()


def catalog() -> dict[str, list[str]]:
    """What is available, by heading (``testbed list``).

    Returns
    -------
    dict of str to list of str
        Per heading: project aircraft, JSBSim aircraft, built-in FMUs, block kinds, safety filters, criteria and
        shipped campaigns.
    """
    import jsbsim

    from testbed.campaign.blocks import registered_kinds
    from testbed.campaign.criteria import registered_criteria

    jsb_root = Path(jsbsim.get_default_root_dir()) / "aircraft"
    project_aircraft = sorted(p.name for p in (ROOT / "aircraft").iterdir() if p.is_dir()) \
        if (ROOT / "aircraft").is_dir() else []
    try:
        from testbed.models import MODELS

        fmus = sorted(MODELS)
    except ImportError:
        fmus = []
    kinds = registered_kinds()
    filters = [k for k, m in kinds.items() if getattr(m, "is_filter", False)]
    campaigns = sorted(p.name for p in (ROOT / "campaigns").glob("*.toml")) if (ROOT / "campaigns").is_dir() else []
    return {
        "project aircraft (aircraft/)": project_aircraft,
        "JSBSim aircraft (jsbsim package)": sorted(p.name for p in jsb_root.iterdir() if p.is_dir()),
        "built-in FMUs (path = 'builtin:NAME')": fmus,
        "block kinds": [k for k in kinds if k not in filters],
        "safety filters": filters,
        "criteria": list(registered_criteria()),
        "shipped campaigns (campaigns/)": campaigns,
    }


def catalog_text() -> str:
    """:func:`catalog` as text: each heading, then its items on one indented line (``(none)`` when empty).

    Returns
    -------
    str
        The text.
    """
    lines = []
    for title, items in catalog().items():
        lines.append(f"{title}:")
        lines.append("  " + (", ".join(items) if items else "(none)"))
    return "\n".join(lines)
