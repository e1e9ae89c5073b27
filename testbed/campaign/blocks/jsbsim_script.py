"""The ``jsbsim_script`` block kind: a JSBSim script (``<runscript>``) run as a campaign block.

Its IC, events (trims at any time included) and notifications come from the script, its step is the script's
``dt`` (the campaign's step must be it), and run alone it reproduces ``FGFDMExec.run()`` on the same script bit
for bit (:class:`testbed.blocks.jsbsim_script.JSBSimScriptBlock`).  ``commands`` makes command properties
ports: ``<block>.script/<p>`` (what the script commands) and ``<block>.<p>`` (what the aircraft gets), so
that a filter sits on that connection like on any other.  ``testbed run SCRIPT.xml`` runs a script as a
campaign of this one block (:func:`script_campaign`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register


@register
class JSBSimScriptConfig(BlockConfigBase):
    """A JSBSim script as a block: its aircraft, IC file, events, trims; notified properties recorded."""

    kind: Literal["jsbsim_script"] = "jsbsim_script"
    script: str = Field(description="The script: a name of the jsbsim package's scripts/ (e.g. "
                                    "'c172_elevator_doublet') or a path (relative to the campaign file).")
    outputs: list[str] = Field(default_factory=list, description="Extra properties to record (every property the "
                                                                 "script's events notify is recorded anyway).")
    commands: list[str] | Literal["all"] = Field(
        default_factory=list, description="Properties the script's events write that become ports: output "
                                          "'script/<p>' (the script's command) and input '<p>' (what the aircraft "
                                          "gets; connect the two directly, or through a filter). Default none.")
    aircraft_path: str | None = Field(None, description="Root folder with aircraft/ of a custom aircraft.")

    def _path(self, ctx: BuildContext | None) -> str:
        p = Path(self.script)
        if ctx is not None and (p.suffix or len(p.parts) > 1):
            r = ctx.resolve(self.script)
            if r.is_file():
                return str(r)
        return self.script

    def build(self, name: str, ctx: BuildContext):
        from testbed.blocks.jsbsim_script import JSBSimScriptBlock

        return JSBSimScriptBlock(name, self._path(ctx), outputs=self.outputs, commands=self.commands,
                                 aircraft_path=ctx.resolve(self.aircraft_path) if self.aircraft_path else None)


def script_campaign(path: Path) -> dict:
    """The campaign dict of one JSBSim script, run as written (``testbed run SCRIPT.xml``).

    Parameters
    ----------
    path : pathlib.Path
        The JSBSim script.

    Returns
    -------
    dict
        A campaign-file dict: one ``jsbsim_script`` block, the simulation from the script's start to its end time
        in steps of its ``dt`` [s], a few recorded outputs.
    """
    from testbed.blocks.jsbsim_script import read_script, script_frames

    root = read_script(path)
    dt, frames = script_frames(root)
    run = root.find("run")
    start = float(run.get("start", 0.0))
    import re

    stem = re.sub(r"[^A-Za-z0-9_\-]", "_", Path(path).stem)
    name = stem if stem[:1].isalpha() else f"script_{stem}"
    return {
        "campaign": {"name": name, "description": f"JSBSim script {Path(path).name} ({root.get('name', '')}), run "
                                                  f"as written until its end time ({run.get('end')} s, frames of "
                                                  f"{dt:g} s; testbed run)."},
        "simulation": {"start_time": start, "stop_time": start + frames * dt, "step_size": dt},
        "blocks": {"script": {"kind": "jsbsim_script", "script": str(Path(path).resolve()),
                              "outputs": ["position/h-sl-ft", "velocities/vc-kts", "aero/alpha-deg",
                                          "accelerations/Nz", "attitude/phi-deg", "attitude/theta-deg"]}},
    }
