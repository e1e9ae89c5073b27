"""Campaigns made from a description in another tool's format: ``testbed run SYSTEM.ssp``, ``testbed run SCRIPT.xml``.

:func:`campaign_file` turns an SSP (an ``.ssp`` archive or a folder holding ``SystemStructure.ssd``) or a
JSBSim script into a campaign file of one block (kind ``ssp`` or ``jsbsim_script``) with the simulation
settings the description carries (the SSP's default experiment and step; the script's ``dt`` and end time),
written as JSON into the build cache, and returns its path.  A campaign file (TOML, JSON) is returned as it is.
Such a campaign has no criterion, so its run is ``inconclusive`` by the verdict rules: it says what ran, not
what held; write a campaign with the block and criteria to make claims.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from testbed.core.errors import ConfigurationError


def _name(text: str, default: str) -> str:
    n = re.sub(r"[^A-Za-z0-9_\-]", "_", text or "").strip("_-")
    if not n or not n[0].isalpha():
        n = f"{default}_{n}" if n else default
    return n


def is_jsbsim_script(path: Path) -> bool:
    """Whether ``path`` is a JSBSim script (an XML file whose start holds ``<runscript``).

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    bool
    """
    if not (path.is_file() and path.suffix.lower() == ".xml"):
        return False
    head = path.read_bytes()[:4096]
    return b"<runscript" in head


def ssp_campaign(path: Path) -> dict:
    """The campaign dict of one SSP, run as written.

    Parameters
    ----------
    path : Path
        The SSP file.
    """
    from testbed.fmi.archive import read_fmu
    from testbed.ssp.reader import read_ssp
    from testbed.ssp.system import system_block

    ssp = read_ssp(path)
    h, stop, start = ssp.step_size, ssp.stop_time, ssp.start_time or 0.0
    steps, stops = [], []
    for c in ssp.components:
        de = read_fmu(c.path).md.defaultExperiment
        if de is not None and de.stepSize:
            steps.append(float(de.stepSize))
        if de is not None and de.stopTime:
            stops.append(float(de.stopTime))
    if h is None:
        if not steps:
            raise ConfigurationError(f"SSP {path.name!r} states no step size (annotation {'org.testbed.simulation'}) "
                                     "and none of its FMUs has a default step; write a campaign with a block of kind "
                                     "'ssp' and a [simulation] step_size")
        h = min(steps)
    if stop is None:
        if not stops:
            raise ConfigurationError(f"SSP {path.name!r} has no DefaultExperiment stopTime and its FMUs none; write a "
                                     "campaign with a block of kind 'ssp' and a [simulation] stop_time")
        stop = min(stops)
    block = _name(ssp.system_name, "system")
    blk = system_block(block, ssp)
    inputs = {p.name: p.start for p in blk.inputs if not p.shape}
    cfg = {"kind": "ssp", "path": str(Path(path).resolve())}
    if inputs:
        cfg["inputs"] = inputs
    return {
        "campaign": {"name": _name(ssp.name, "ssp"),
                     "description": f"SSP {Path(path).name}: system {ssp.system_name!r} of "
                                    f"{len(ssp.components)} component(s), run as written (testbed run)."},
        "simulation": {"start_time": start, "stop_time": stop, "step_size": h,
                       "method": ssp.method or "gauss-seidel"},
        "blocks": {block: cfg},
    }


def campaign_file(path: str | Path) -> Path:
    """The campaign file to load for ``path`` (see the module docstring).

    Parameters
    ----------
    path : str or Path
        A campaign file, an SSP or a JSBSim script.
    """
    from testbed.native.compiler import cache_root
    from testbed.ssp.reader import is_ssp

    p = Path(path)
    if is_ssp(p):
        raw = ssp_campaign(p)
    elif is_jsbsim_script(p):
        from testbed.campaign.blocks.jsbsim_script import script_campaign

        raw = script_campaign(p)
    else:
        return p
    text = json.dumps(raw, indent=1, sort_keys=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    out = cache_root() / "generated-campaigns" / f"{raw['campaign']['name']}_{digest}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    if not out.is_file():
        tmp = out.with_suffix(".part")
        tmp.write_text(text)
        tmp.replace(out)
    return out
