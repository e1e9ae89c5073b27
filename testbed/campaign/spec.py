"""Loading a campaign file and expanding its sweep into validated run specs.

Every run gets
- an index (its position in the expansion, which is deterministic),
- a stable id ``rNNNN-<hash>``: the hash covers the run's resolved config,
  so ``--resume`` never mistakes a run of an edited file for a finished one,
- a seed derived from the campaign seed with ``numpy.random.SeedSequence.spawn``:
  one per Monte Carlo draw, the same for every grid/zip point, so that the
  variants of a sweep (filter on and off, say) meet the same random scenarios,
- its fully resolved config (the campaign with the sweep applied and removed),
  saved with its results so that the run can be repeated alone.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from testbed.core.errors import ConfigurationError


class CampaignValidationError(ConfigurationError):
    """A campaign file has problems; ``problems`` lists one message per problem."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: {len(problems)} problem(s)\n" + "\n".join(f"  - {p}" for p in problems))


def format_validation_error(exc: ValidationError) -> list[str]:
    """One line per pydantic error: key path, what is wrong, what is allowed."""
    out = []
    for e in exc.errors(include_url=False):
        loc = ".".join(str(x) for x in e["loc"] if not (isinstance(x, str) and x in _UNION_TAGS))
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (not allowed here)"
        elif e["type"] == "missing":
            msg = "required key is missing"
        inp = e.get("input")
        got = "" if e["type"] in ("missing",) or isinstance(inp, dict) else f" (got {inp!r})"
        out.append(f"{loc or '<file>'}: {msg}{got}")
    return out


_UNION_TAGS: set[str] = set()


def _tags() -> None:
    from testbed.campaign.blocks import registered_kinds
    from testbed.campaign.criteria import registered_criteria

    _UNION_TAGS.update(registered_kinds())
    _UNION_TAGS.update(registered_criteria())
    _UNION_TAGS.update({"uniform", "normal", "choice"})


def read_campaign_dict(path: str | Path) -> dict:
    """Parse a TOML or JSON campaign file into a dict (syntax errors name the file and line)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"campaign file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        if path.suffix == ".json":
            return json.loads(text)
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise CampaignValidationError(str(path), [f"syntax error: {exc}"]) from None


@dataclass
class RunSpec:
    """One run of a campaign, fully resolved."""

    index: int
    run_id: str
    params: dict[str, Any]
    seed: int
    config: dict
    base_dir: str
    spec_hash: str = ""
    extras: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"index": self.index, "run_id": self.run_id, "params": self.params, "seed": self.seed,
                "spec_hash": self.spec_hash, "base_dir": self.base_dir, "config": self.config}

    @classmethod
    def from_json(cls, d: dict) -> RunSpec:
        return cls(d["index"], d["run_id"], d["params"], d["seed"], d["config"], d["base_dir"], d["spec_hash"])


@dataclass
class Campaign:
    """A validated campaign: its file, the parsed model, and the run specs."""

    path: Path
    model: Any  # CampaignFile
    runs: list[RunSpec]
    raw: dict

    @property
    def name(self) -> str:
        return self.model.campaign.name

    @property
    def swept(self) -> list[str]:
        s = self.model.sweep
        keys = list(s.grid) + list(s.zip)
        if s.monte_carlo:
            keys += list(s.monte_carlo.draws)
        return keys


PATH_RE_SET = __import__("re").compile(r"^[A-Za-z][A-Za-z0-9_\-]*\.[^.]+(\..+)?$")


def _set_path(cfg: dict, path: str, value: Any) -> None:
    head, _, rest = path.partition(".")
    if head == "simulation":
        target = cfg.setdefault("simulation", {})
    else:
        target = cfg.setdefault("blocks", {}).setdefault(head, {})
    fld, _, key = rest.partition(".")
    if key:
        sub = target.setdefault(fld, {})
        if not isinstance(sub, dict):
            raise ConfigurationError(f"sweep path {path!r}: {head}.{fld} is not a table")
        sub[key] = value
    else:
        target[fld] = value


def _draw(dist, rng: np.random.Generator):
    if dist.dist == "uniform":
        return float(rng.uniform(dist.low, dist.high))
    if dist.dist == "normal":
        v = float(rng.normal(dist.mean, dist.std))
        if dist.low is not None:
            v = max(v, dist.low)
        if dist.high is not None:
            v = min(v, dist.high)
        return v
    return dist.values[int(rng.integers(len(dist.values)))]


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:10]


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["simulation.stop_time=2", "stick.amplitude=-0.5"]`` -> dict; values are TOML values."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not PATH_RE_SET.match(key.strip()):
            raise CampaignValidationError("--set", [f"{item!r} must look like 'block.field=VALUE'"])
        try:
            out[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = text.strip()  # a bare word is a string
    return out


def load_campaign(path: str | Path, *, check_build: bool = True, overrides: dict[str, Any] | None = None) -> Campaign:
    """Read, validate and expand a campaign file.

    ``overrides`` (path -> value, as for sweeps, e.g. ``{"simulation.stop_time":
    2.0}``) are applied to the file before anything else: a short variant of a
    campaign without editing it (``testbed run FILE --set simulation.stop_time=2``).

    With ``check_build`` every run's diagram is also built (blocks
    constructed, ports connected, evaluation order found) without being
    stepped, so that a misspelled JSBSim property, a wrong port, a unit
    mismatch or an algebraic loop is reported before anything runs.

    Raises
    ------
    CampaignValidationError
        With one message per problem (key path, what is wrong, what is
        allowed), for the file itself and for any run the sweep produces.
    """
    from testbed.campaign.schema import CampaignFile

    path = Path(path)
    raw = read_campaign_dict(path)
    for p, v in (overrides or {}).items():
        if p.startswith("campaign."):
            raw.setdefault("campaign", {})[p.partition(".")[2]] = v
        else:
            _set_path(raw, p, v)
    if not _UNION_TAGS:
        _tags()
    try:
        model = CampaignFile.model_validate(raw, context={"base_dir": str(path.parent.resolve())})
    except ValidationError as exc:
        raise CampaignValidationError(str(path), format_validation_error(exc)) from None

    sweep = model.sweep
    axes: list[list[dict]] = [[{k: v} for v in vals] for k, vals in sweep.grid.items()]
    if sweep.zip:
        keys = list(sweep.zip)
        axes.append([dict(zip(keys, vals)) for vals in zip(*sweep.zip.values())])
    points = [dict(kv for d in combo for kv in d.items()) for combo in itertools.product(*axes)] or [{}]
    n_mc = sweep.monte_carlo.runs if sweep.monte_carlo else 1
    n_runs = len(points) * n_mc
    # one seed per Monte Carlo draw, shared by every grid/zip point: variants
    # (filter on/off, gains) are compared on the same random scenarios
    seeds = [int(s.generate_state(1, dtype=np.uint32)[0])
             for s in np.random.SeedSequence(model.campaign.seed).spawn(n_mc)]

    base = {k: v for k, v in raw.items() if k != "sweep"}
    runs, problems = [], []
    for index in range(n_runs):
        params = dict(points[index // n_mc])
        seed = seeds[index % n_mc]
        if sweep.monte_carlo:
            rng = np.random.default_rng(seed)
            for p, dist in sweep.monte_carlo.draws.items():
                params[p] = _draw(dist, rng)
        cfg = copy.deepcopy(base)
        # the run's own spec is self-contained: only the criteria that apply to it, without their selector
        cfg["criteria"] = [{k: v for k, v in c.items() if k != "when"} for c in cfg.get("criteria", [])
                           if all(params.get(k) == v for k, v in c.get("when", {}).items())]
        try:
            for p, v in params.items():
                _set_path(cfg, p, v)
            CampaignFile.model_validate(cfg, context={"base_dir": str(path.parent.resolve())})
        except ValidationError as exc:
            label = ", ".join(f"{k}={v!r}" for k, v in params.items())
            problems += [f"run {index} ({label}): {m}" for m in format_validation_error(exc)]
            continue
        except ConfigurationError as exc:
            problems.append(f"run {index}: {exc}")
            continue
        h = _hash({"config": cfg, "seed": seed})
        runs.append(RunSpec(index, f"r{index:04d}-{h[:6]}", params, seed, cfg, str(path.parent.resolve()), h))
    swept = list(sweep.grid) + list(sweep.zip) + (list(sweep.monte_carlo.draws) if sweep.monte_carlo else [])
    for i, c in enumerate(model.criteria):
        unknown = [k for k in c.when if k not in swept]
        if unknown:
            problems.append(f"criteria.{i} ({c.name!r}): 'when' names {unknown}, not swept parameters; "
                            f"swept are {swept}")
        elif c.when and not any(c.applies(r.params) for r in runs):
            problems.append(f"criteria.{i} ({c.name!r}): 'when' = {c.when} matches no run of the sweep, so it would "
                            "never be checked")
    if problems:
        raise CampaignValidationError(str(path), problems)
    campaign = Campaign(path, model, runs, raw)
    if check_build:
        problems = dry_build(campaign)
        if problems:
            raise CampaignValidationError(str(path), problems)
    return campaign


def dry_build(campaign: Campaign) -> list[str]:
    """Build (but do not step) each run's diagram; return one message per failing run."""
    from testbed.campaign.execute import build_diagram, recorded_ports
    from testbed.campaign.fmu_cache import builtin_fmus_for

    problems = []
    try:
        builtin = builtin_fmus_for(campaign)
    except ConfigurationError as exc:
        return [str(exc)]
    seen: dict[str, str | None] = {}
    for spec in campaign.runs:
        key = _hash(spec.config)
        if key not in seen:
            try:
                from testbed.core.simulator import Simulator

                d, m = build_diagram(spec, builtin_fmus=builtin)
                sim = m.simulation
                Simulator(d, sim.h, method=sim.method, record=recorded_ports(d, m))  # rates, steps, recorded ports
                if sim.method == "gauss-seidel":
                    d.port_order()
                seen[key] = None
            except ConfigurationError as exc:
                seen[key] = str(exc)
        if seen[key]:
            label = ", ".join(f"{k}={v!r}" for k, v in spec.params.items())
            problems.append(f"run {spec.index}{f' ({label})' if label else ''}: {seen[key]}")
    return problems
