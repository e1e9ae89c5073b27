"""Build one block of a campaign file or of a small block file, outside a run (``testbed export-filter``).

A *campaign file* is used as written (its blocks without the sweep), or as one
of its runs (``run=INDEX`` or a run id: the sweep applied).  A *block file*
holds only block tables, e.g.::

    [blocks.cbf]
    kind = "missile_alpha_hocbf"
    gamma1 = 3.0
    gamma2 = 5.0

The block is the one named by ``block``, or the file's only safety-filter
block.  Blocks before it in the file are built first (in file order), so that
a block that refers to an earlier one (a reference filter to its MRAC block)
finds it; an earlier block that cannot be built outside a run (a built-in
plant FMU) is skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from testbed.campaign.blocks.base import BuildContext
from testbed.core.errors import ConfigurationError, TestbedError


@dataclass
class ResolvedBlock:
    """A block built from a file.

    Attributes
    ----------
    name : str
    block : Block
        The built block.
    config : BlockConfigBase
        Its validated table.
    step_size : float
        The campaign's communication step (0.01 s for a block file without ``[simulation]``).
    blocks : dict
        Every block built on the way, by name (the ones before it and itself).
    configs : dict
        Every block table of the file, by name.
    """

    name: str
    block: object
    config: object
    step_size: float
    blocks: dict
    configs: dict


def _blocks_of(path: Path, run: str | int | None) -> dict:
    from pydantic import TypeAdapter, ValidationError

    from testbed.campaign.blocks import BlockConfig
    from testbed.campaign.spec import format_validation_error, load_campaign, read_campaign_dict

    raw = read_campaign_dict(path)
    if "campaign" in raw:
        from testbed.campaign.schema import CampaignFile

        if run is None:
            base = {k: v for k, v in raw.items() if k != "sweep"}
            try:
                return CampaignFile.model_validate(base).blocks
            except ValidationError as exc:
                raise ConfigurationError(f"{path}: " + "; ".join(format_validation_error(exc))) from None
        c = load_campaign(path, check_build=False)
        spec = next((s for s in c.runs if str(s.index) == str(run) or s.run_id == str(run)), None)
        if spec is None:
            raise ConfigurationError(f"{path}: no run {run!r}; runs are "
                                     f"{[f'{s.index} ({s.run_id})' for s in c.runs]}")
        return CampaignFile.model_validate(spec.config).blocks
    if run is not None:
        raise ConfigurationError(f"{path} is a filter file (no [campaign]): it has no runs to choose from")
    extra = sorted(set(raw) - {"blocks", "connections"})
    if "blocks" not in raw or extra:
        raise ConfigurationError(f"{path}: a filter file holds [blocks.NAME] tables only"
                                 + (f" (unexpected: {extra})" if extra else " (none found)"))
    try:
        return TypeAdapter(dict[str, BlockConfig]).validate_python(raw["blocks"])
    except ValidationError as exc:
        raise ConfigurationError(f"{path}: " + "; ".join(format_validation_error(exc))) from None


def _step_size(path: Path, run: str | int | None) -> float:
    from testbed.campaign.spec import load_campaign, read_campaign_dict

    sim = read_campaign_dict(path).get("simulation", {})
    if run is not None and "campaign" in read_campaign_dict(path):
        c = load_campaign(path, check_build=False)
        spec = next(s for s in c.runs if str(s.index) == str(run) or s.run_id == str(run))
        sim = spec.config.get("simulation", {})
    if sim.get("step_size"):
        return float(sim["step_size"])
    if sim.get("rate_hz"):
        return 1.0 / float(sim["rate_hz"])
    return 0.01


def block_from_file(path: str | Path, block: str | None = None, run: str | int | None = None) -> ResolvedBlock:
    """Build the block ``block`` (default: the file's only safety filter) of a campaign or block file.

    The blocks before it in the file are built first (those that cannot be built outside a run are skipped).

    Parameters
    ----------
    path : str or pathlib.Path
        A campaign file, or a filter file holding ``[blocks.NAME]`` tables only.
    block : str, optional
        The block's name; default the file's only safety-filter block.
    run : str or int, optional
        A campaign's run, by index or run id, whose swept values the blocks take; default the campaign's
        blocks without its sweep.

    Returns
    -------
    ResolvedBlock
        The built block, its config, the campaign's step size [s] and the blocks built on the way.

    Raises
    ------
    ConfigurationError
        When the file is invalid, or names no (or several) filter blocks and ``block`` is not given.
    """
    path = Path(path)
    configs = _blocks_of(path, run)
    if block is None:
        filters = [n for n, b in configs.items() if getattr(type(b), "is_filter", False)]
        if len(filters) != 1:
            raise ConfigurationError(f"{path}: {'several' if filters else 'no'} safety-filter blocks "
                                     f"({filters or sorted(configs)}); name one with --block")
        block = filters[0]
    if block not in configs:
        raise ConfigurationError(f"{path}: no block {block!r}; blocks are {sorted(configs)}")
    ctx = BuildContext(path.parent.resolve(), seed=0, extras={"builtin_fmus": {}})
    built: dict = {}
    for name, cfg in configs.items():
        if name == block:
            break
        try:
            built[name] = cfg.build(name, ctx)
        except TestbedError:
            continue  # not buildable outside a run (a built-in FMU); the target says so if it needs it
    cfg = configs[block]
    built[block] = cfg.build(block, ctx)
    return ResolvedBlock(block, built[block], cfg, _step_size(path, run), built, dict(configs))
