"""The project's built-in FMUs for campaigns (``path = "builtin:NAME"``), built once per source version.

They are built by :func:`testbed.fmubuild.build_fmus` into a cache folder
(``$TESTBED_CACHE``, default ``~/.cache/testbed``) under a stamp that hashes
the FMU sources, so an edited model is rebuilt and an unchanged one is not.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from testbed.core.errors import ConfigurationError
from testbed.native.compiler import cache_root
from testbed.resources import data_root

_ROOT = data_root()


def source_stamp() -> str:
    h = hashlib.sha256()
    pkg = Path(__file__).resolve().parents[1]
    files = sorted((pkg / "models").rglob("*")) + [pkg / "fmubuild.py", pkg / "hybridbuild.py"]
    if (_ROOT / "fmus").is_dir():
        files += sorted((_ROOT / "fmus").rglob("*"))
    for p in files:
        if p.is_file() and "__pycache__" not in p.parts and "build" not in p.relative_to(p.parents[1]).parts[:1]:
            h.update(str(p.name).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:12]


def builtin_keys(campaign) -> set[tuple[str, int, str]]:
    from testbed.campaign.blocks.plants import FMUConfig

    keys = set()
    configs = [s.config for s in campaign.build_probes()]
    for extreme in campaign.runs.extremes():  # a draw of an FMU's path, version or interface: each value it takes
        if any(k.partition(".")[2] in ("path", "fmi", "interface") for k in extreme):
            configs.append(campaign.runs.config({**campaign.runs.params(0), **extreme}))
    from testbed.campaign.blocks import registered_kinds

    kinds = registered_kinds()
    for cfg in configs:
        for b in cfg.get("blocks", {}).values():
            if b.get("kind") == "fmu":
                k = FMUConfig.model_validate(b).builtin()
                if k:
                    keys.add(k)
            else:  # a kind that runs built-in FMUs itself (vehicles of a traffic block) names them
                needs = getattr(kinds.get(b.get("kind")), "builtin_fmus_needed", None)
                if needs is not None:
                    keys.update(needs())
    return keys


def builtin_fmu(model: str, fmi: int = 2, kind: str = "cs") -> Path:
    """Path of one of the project's FMUs, built into the cache on first use (what ``builtin:NAME`` names).

    Parameters
    ----------
    model : str
        ``"missile"``, ``"uam"``, ``"point_mass"``, ... (``testbed list`` shows them).
    fmi : {2, 3}
        FMI version.
    kind : {"cs", "me"}
        Co-Simulation or Model Exchange.
    """
    import tempfile

    from testbed import fmubuild
    from testbed.hybridbuild import HYBRID_MODELS
    from testbed.models import MODELS

    if model not in MODELS and model not in HYBRID_MODELS:
        raise ConfigurationError(f"no built-in FMU named {model!r}; available: {sorted([*MODELS, *HYBRID_MODELS])}")
    from testbed.native import cache

    out = cache_root() / "fmus" / source_stamp()
    target = out / f"{model}_fmi{fmi}_{kind}.fmu"
    if target.is_file():
        cache.touch(target)
        return target
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        built = fmubuild.build_fmus(tmp, models=[model], fmi_versions=(fmi,), kinds=(kind,))
        os.replace(built[(model, fmi, kind)], target)  # atomic: a killed build leaves no torn FMU
    cache.added(target)
    return target


def builtin_fmus_for(campaign) -> dict:
    return {k: str(builtin_fmu(*k)) for k in sorted(builtin_keys(campaign))}
