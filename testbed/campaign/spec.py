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
import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from testbed.core.errors import ConfigurationError

#: at most this many problems (and this many characters of each) are printed; the rest are counted
MAX_SHOWN_PROBLEMS, MAX_PROBLEM_CHARS = 50, 2000


class CampaignValidationError(ConfigurationError):
    """A campaign file has problems; ``problems`` lists one message per problem.

    The message shows the first :data:`MAX_SHOWN_PROBLEMS` problems (each cut at
    :data:`MAX_PROBLEM_CHARS` characters) and says how many more there are.

    Parameters
    ----------
    source : str
        The campaign file (or what was validated), named first in the message.
    problems : list of str
        One message per problem: key path, what is wrong, what is allowed.
    """

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        shown = [p if len(p) <= MAX_PROBLEM_CHARS else p[:MAX_PROBLEM_CHARS] + " [...]"
                 for p in problems[:MAX_SHOWN_PROBLEMS]]
        more = len(problems) - len(shown)
        tail = f"\n  ... and {more} more problem(s)" if more else ""
        super().__init__(f"{source}: {len(problems)} problem(s)\n" + "\n".join(f"  - {p}" for p in shown) + tail)


def format_validation_error(exc: ValidationError) -> list[str]:
    """One line per pydantic error: key path, what is wrong, what is allowed.

    Parameters
    ----------
    exc : pydantic.ValidationError
        The validation error.
    """
    out = []
    for e in exc.errors(include_url=False):
        loc = ".".join(str(x) for x in e["loc"] if not (isinstance(x, str) and x in _UNION_TAGS))
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key (not allowed here)"
        elif e["type"] == "missing":
            msg = "required key is missing"
        inp = e.get("input")
        # an unknown key's value says nothing, and would make the same problem of every run read differently
        got = "" if e["type"] in ("missing", "extra_forbidden") or isinstance(inp, dict) else f" (got {inp!r})"
        out.append(f"{loc or '<file>'}: {msg}{got}")
    return out


_UNION_TAGS: set[str] = set()


def _tags() -> None:
    from testbed.campaign.blocks import registered_kinds
    from testbed.campaign.criteria import registered_criteria

    _UNION_TAGS.update(registered_kinds())
    _UNION_TAGS.update(registered_criteria())
    _UNION_TAGS.update({"uniform", "normal", "choice"})


#: a campaign file nested deeper than this is refused before it is parsed (parsers recurse per level)
MAX_NESTING = 64


def _nesting_depth(text: str, toml: bool = True) -> int:
    """An upper bound of the nesting of a TOML or JSON text (linear time, no recursion, strings ignored).

    Counts bracket depth and, in TOML, the components of a dotted key (``a.b.c = 1``, ``[a.b.c]``), which
    nest tables without brackets.
    """
    depth = worst = dots = 0
    quote = None
    escape = in_value = False
    for ch in text:
        if quote:
            if escape:
                escape = False
            elif ch == "\\" and quote == '"':
                escape = True
            elif ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
            worst = max(worst, depth)
        elif ch in "]}":
            depth = max(0, depth - 1)
        elif ch == "=":
            in_value = True
        elif ch == "\n":
            in_value, dots = False, 0
        elif ch == "." and toml and not in_value:
            dots += 1
            worst = max(worst, dots + 1)
    return worst


def _data_depth(obj) -> int:
    """Nesting depth of parsed data (dotted keys nest without brackets), without recursion."""
    worst, stack = 0, [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict | list):
            worst = max(worst, d)
            if d > MAX_NESTING:
                return d
            stack.extend((v, d + 1) for v in (o.values() if isinstance(o, dict) else o))
    return worst


def read_campaign_dict(path: str | Path) -> dict:
    """Parse a TOML or JSON campaign file into a dict.

    Parameters
    ----------
    path : str or Path
        The campaign file (TOML, or JSON by its suffix).

    Raises
    ------
    ConfigurationError
        The file does not exist or is a folder.
    CampaignValidationError
        It is not UTF-8 text (a binary file, a Latin-1 byte in a comment: the offset is named), it is nested
        deeper than :data:`MAX_NESTING`, it has a syntax error (file and line named), or its top level is not
        a table.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigurationError(f"campaign file {str(path)!r} is a folder, not a TOML or JSON file")
    if not path.is_file():
        raise ConfigurationError(f"campaign file {str(path)!r} does not exist")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise CampaignValidationError(str(path), [
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start} (line {line}) cannot be decoded; "
            "a campaign file is TOML or JSON in UTF-8 (re-save it as UTF-8)"]) from None
    if "\x00" in text:
        raise CampaignValidationError(str(path), ["not a text file: it holds NUL bytes (a binary file?)"])
    depth = _nesting_depth(text, toml=path.suffix != ".json")
    if depth > MAX_NESTING:
        raise CampaignValidationError(str(path), [f"nested {depth} levels deep; at most {MAX_NESTING} are "
                                                  "allowed"])
    try:
        raw = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise CampaignValidationError(str(path), [f"syntax error: {exc}"]) from None
    except RecursionError:
        raise CampaignValidationError(str(path), ["nested too deeply to parse"]) from None
    if not isinstance(raw, dict):
        raise CampaignValidationError(str(path), [f"the top level must be a table (TOML) or an object (JSON), "
                                                  f"got {type(raw).__name__}"])
    if _data_depth(raw) > MAX_NESTING:
        raise CampaignValidationError(str(path), [f"nested more than {MAX_NESTING} levels deep"])
    return raw


@dataclass
class RunSpec:
    """One run of a campaign, fully resolved.

    Parameters
    ----------
    index : int
        Position in the campaign's expansion (deterministic).
    run_id : str
        ``rNNNN-<hash>``: stable while the run's resolved config does not change.
    params : dict
        The swept values of this run, by swept path.
    seed : int
        The run's seed (one per Monte Carlo draw, the same for every grid/zip point).
    config : dict
        The campaign with the sweep applied and removed, only this run's criteria and metrics.
    base_dir : str
        The campaign file's folder: relative paths of the config are relative to it.
    spec_hash : str
        Hash of the resolved config (the end of ``run_id``).
    extras : dict
        What the runner passes to the blocks' builders (built FMUs), not part of the spec.
    """

    index: int
    run_id: str
    params: dict[str, Any]
    seed: int
    config: dict
    base_dir: str
    spec_hash: str = ""
    extras: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The spec as JSON-ready data (what a worker process or a Dask task receives; no ``extras``)."""
        return {"index": self.index, "run_id": self.run_id, "params": self.params, "seed": self.seed,
                "spec_hash": self.spec_hash, "base_dir": self.base_dir, "config": self.config}

    @classmethod
    def from_json(cls, d: dict) -> RunSpec:
        """The inverse of :meth:`to_json`.

        Parameters
        ----------
        d : dict
            Output of :meth:`to_json`.

        Returns
        -------
        RunSpec
        """
        return cls(d["index"], d["run_id"], d["params"], d["seed"], d["config"], d["base_dir"], d["spec_hash"])


#: campaigns with at most this many runs have every run validated at load time
FULL_VALIDATION = 500


class RunList(Sequence):
    """The runs of a campaign, expanded lazily: run ``i`` is built (config, hash, id) when asked for.

    A 10 000-run Monte Carlo campaign therefore costs no memory and no time at load: only its sweep is
    stored.  Run ``i`` is grid/zip point ``i // n_mc`` with Monte Carlo draw ``i % n_mc``; each draw has its
    own seed (``numpy.random.SeedSequence.spawn`` of the campaign seed), the same for every grid/zip point,
    so that the variants of a sweep (filter on and off, say) meet the same random scenarios.

    Parameters
    ----------
    raw : dict
        The campaign file as parsed (with its overrides applied).
    sweep : SweepSection
        Its validated sweep.
    base_dir : str
        The campaign file's folder.
    """

    def __init__(self, raw: dict, sweep, base_dir: str) -> None:
        self.sweep, self.base_dir = sweep, base_dir
        self.base = {k: v for k, v in raw.items() if k != "sweep"}
        axes: list[list[dict]] = [[{k: v} for v in vals] for k, vals in sweep.grid.items()]
        if sweep.zip:
            keys = list(sweep.zip)
            axes.append([dict(zip(keys, vals)) for vals in zip(*sweep.zip.values())])
        self.axes = axes
        self.n_points = math.prod(len(a) for a in axes) if axes else 1
        self.n_mc = sweep.monte_carlo.runs if sweep.monte_carlo else 1
        seed0 = raw.get("campaign", {}).get("seed", 0) if isinstance(raw.get("campaign"), dict) else 0
        self._seq = np.random.SeedSequence(seed0)
        self._seeds: list[int] | None = None
        self.swept = list(sweep.grid) + list(sweep.zip) + (list(sweep.monte_carlo.draws) if sweep.monte_carlo
                                                              else [])

    def __len__(self) -> int:
        return self.n_points * self.n_mc

    def seed(self, index: int) -> int:
        """The seed of run ``index`` (that of its Monte Carlo draw).

        Parameters
        ----------
        index : int
            Run index.

        Returns
        -------
        int
        """
        if self._seeds is None:
            # spawn is cheap (10 000 children in a few ms); the state words are drawn once
            self._seeds = [int(s.generate_state(1, dtype=np.uint32)[0]) for s in self._seq.spawn(self.n_mc)]
        return self._seeds[index % self.n_mc]

    def point(self, k: int) -> dict:
        """The grid/zip values of point ``k``, by swept path.

        Parameters
        ----------
        k : int
            Point index (``run index // n_mc``).

        Returns
        -------
        dict
        """
        out: dict = {}
        for axis in reversed(self.axes):
            k, j = divmod(k, len(axis))
            out = {**axis[j], **out}
        # the product's first axis varies slowest, as itertools.product orders it
        return dict(sorted(out.items(), key=lambda kv: self.swept.index(kv[0])))

    def params(self, index: int) -> dict:
        """The swept values of run ``index``: its grid/zip point and its Monte Carlo draws.

        Parameters
        ----------
        index : int
            Run index.

        Returns
        -------
        dict
        """
        params = self.point(index // self.n_mc)
        if self.sweep.monte_carlo:
            rng = np.random.default_rng(self.seed(index))
            for p, dist in self.sweep.monte_carlo.draws.items():
                params[p] = _draw(dist, rng)
        return params

    def config(self, params: dict) -> dict:
        """The self-contained config of a run: the sweep applied and removed, only its criteria and metrics.

        Parameters
        ----------
        params : dict
            The run's swept values (:meth:`params`).

        Returns
        -------
        dict
        """
        cfg = copy.deepcopy(self.base)
        for part in ("criteria", "metrics"):
            if isinstance(cfg.get(part), list):
                cfg[part] = [{k: v for k, v in c.items() if k != "when"} for c in cfg[part]
                             if not isinstance(c, dict) or not isinstance(c.get("when", {}), dict)
                             or all(params.get(k) == v for k, v in c.get("when", {}).items())]
        for p, v in params.items():
            _set_path(cfg, p, v)
        return cfg

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"run {index} of {len(self)}")
        params = self.params(index)
        seed = self.seed(index)
        cfg = self.config(params)
        h = _hash({"config": cfg, "seed": seed})
        return RunSpec(index, f"r{index:04d}-{h[:6]}", params, seed, cfg, self.base_dir, h)

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def representatives(self) -> list[int]:
        """The first run of every grid/zip point (Monte Carlo draw 0)."""
        return [k * self.n_mc for k in range(self.n_points)]

    def extremes(self) -> list[dict]:
        """Swept values at the ends of each Monte Carlo distribution (every value of a choice)."""
        out = []
        if self.sweep.monte_carlo:
            for p, d in self.sweep.monte_carlo.draws.items():
                if d.dist == "uniform":
                    out += [{p: float(d.low)}, {p: float(d.high)}]
                elif d.dist == "normal":
                    out += [{p: float(v)} for v in (d.low, d.high) if v is not None]
                else:
                    out += [{p: v} for v in d.values]
        return out

    def any_matches(self, when: dict) -> bool:
        """Whether some run has these swept values (grid/zip keys exactly; a Monte Carlo key if it can be drawn).

        Parameters
        ----------
        when : dict
            Swept path to value, as in a criterion's ``when``.

        Returns
        -------
        bool
        """
        mc = dict(self.sweep.monte_carlo.draws) if self.sweep.monte_carlo else {}
        for k in range(self.n_points):
            pt = self.point(k)
            ok = True
            for key, v in when.items():
                if key in pt:
                    ok = pt[key] == v
                elif key in mc:
                    d = mc[key]
                    ok = (v in d.values) if d.dist == "choice" else isinstance(v, (int, float))
                else:
                    ok = False
                if not ok:
                    break
            if ok:
                return True
        return False


@dataclass
class Campaign:
    """A validated campaign: its file, the parsed model, and the run specs.

    Parameters
    ----------
    path : Path
        The campaign file.
    model : CampaignFile
        The validated file (:mod:`testbed.campaign.schema`).
    runs : RunList
        Its runs, expanded lazily.
    raw : dict
        The file as parsed, with its overrides applied.
    """

    path: Path
    model: Any  # CampaignFile
    runs: RunList
    raw: dict

    @property
    def name(self) -> str:
        """The campaign's name (``[campaign] name``)."""
        return self.model.campaign.name

    def build_probes(self) -> list[RunSpec]:
        """The runs whose diagrams validation builds: all of a small campaign, else the first run of every
        grid/zip point (a Monte Carlo draw changes values, not the diagram)."""
        if len(self.runs) <= FULL_VALIDATION:
            return list(self.runs)
        return [self.runs[i] for i in self.runs.representatives()]

    @property
    def swept(self) -> list[str]:
        """The swept paths: grid, zip, then Monte Carlo keys."""
        s = self.model.sweep
        keys = list(s.grid) + list(s.zip)
        if s.monte_carlo:
            keys += list(s.monte_carlo.draws)
        return keys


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


#: top-level tables of a campaign file: an override path starting with one of them is literal, any other
#: path starts with a block name (``stick.amplitude`` is ``blocks.stick.amplitude``)
TOP_LEVEL = ("campaign", "simulation", "blocks", "connections", "sweep", "criteria", "metrics", "health", "report")


def _key_path(key: str) -> list[str]:
    """Components of a dotted key, TOML quoting allowed (``sweep.grid."stick.amplitude"``).

    A key that is not valid TOML (a JSBSim property with a slash: ``f16.ic.ic/h-sl-ft``) splits into
    ``block``, ``field`` and the rest as one key, as sweep paths do.
    """
    try:
        d = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        head, _, rest = key.partition(".")
        fld, _, sub = rest.partition(".")
        return [p for p in (head, fld, sub) if p]
    parts = []
    while isinstance(d, dict):
        (k, d), = d.items()
        parts.append(k)
    return parts


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["simulation.stop_time=2", "stick.amplitude=-0.5"]`` -> ``{key: value}``; values are TOML values.

    A key is a dotted path into the campaign file, TOML quoting allowed: ``simulation.stop_time``,
    ``sweep.grid."stick.amplitude"``, ``criteria.0.limit``, ``health.max_parked_fraction``; a path that
    starts with a block name is a key of that block (``stick.amplitude``, ``f16.ic.ic/h-sl-ft``).  A
    bare word is a string.

    Parameters
    ----------
    items : list of str
        ``KEY=VALUE`` texts, as given to ``--set``.

    Returns
    -------
    dict
    """
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or not _key_path(key) or (len(_key_path(key)) < 2 and key not in TOP_LEVEL):
            raise CampaignValidationError("--set", [f"{item!r} must look like 'PATH=VALUE' with a dotted PATH such as "
                                                    "'simulation.stop_time' or 'stick.amplitude'"])
        try:
            out[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text.strip()  # a bare word is a string
    return out


def _swept_paths(raw: dict) -> list[str]:
    sw = raw.get("sweep", {}) if isinstance(raw.get("sweep"), dict) else {}
    out = []
    for part in ("grid", "zip"):
        if isinstance(sw.get(part), dict):
            out += list(sw[part])
    mc = sw.get("monte_carlo")
    if isinstance(mc, dict) and isinstance(mc.get("draws"), dict):
        out += list(mc["draws"])
    return out


def apply_overrides(raw: dict, overrides: dict[str, Any]) -> list[str]:
    """Apply ``--set`` overrides to a parsed campaign file in place; one message per refused override.

    Parameters
    ----------
    raw : dict
        The parsed campaign file, changed in place.
    overrides : dict
        Output of :func:`parse_overrides`.

    Returns
    -------
    list of str
        Problems (an override of a swept key is refused).
    """
    problems = []
    swept = _swept_paths(raw)
    for key, value in overrides.items():
        parts = _key_path(key)
        if parts[0] not in TOP_LEVEL:
            parts = ["blocks"] + parts
        if parts[0] == "blocks" and len(parts) >= 3:
            as_sweep = ".".join(parts[1:])
            if as_sweep in swept or (len(parts) > 3 and ".".join(parts[1:3]) in swept):
                problems.append(f"--set {key}: {as_sweep!r} is swept; override the sweep itself, e.g. --set "
                                f"'sweep.grid.\"{as_sweep}\"=[...]' (an override must never be silently replaced "
                                "by the sweep)")
                continue
        if parts[0] == "simulation" and len(parts) == 2 and f"simulation.{parts[1]}" in swept:
            problems.append(f"--set {key}: 'simulation.{parts[1]}' is swept; override the sweep itself")
            continue
        target: Any = raw
        try:
            for i, p in enumerate(parts[:-1]):
                if isinstance(target, list):
                    target = target[int(p)]
                    continue
                nxt = target.get(p)
                if nxt is None:
                    nxt = target[p] = {}
                if not isinstance(nxt, (dict, list)):
                    raise TypeError(f"{'.'.join(parts[:i + 1])} is a value, not a table")
                target = nxt
            last = parts[-1]
            if isinstance(target, list):
                target[int(last)] = value
            else:
                target[last] = value
        except (ValueError, IndexError, TypeError) as exc:
            problems.append(f"--set {key}: cannot set {'.'.join(parts)}: {exc}")
    return problems


def _label(params: dict) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in params.items())


def _group(messages: list[tuple[int, dict, str]], n_runs: int) -> list[str]:
    """One message per distinct problem: ``(run index, params, text)`` triples grouped by text.

    A problem of every run is a problem of the file and is reported once without a run prefix; a
    problem of some runs names them and the swept values they share.
    """
    by_text: dict[str, list[tuple[int, dict]]] = {}
    for i, params, text in messages:
        by_text.setdefault(text, []).append((i, params))
    out = []
    for text, runs in by_text.items():
        if n_runs == 1:
            out.append(text)
        elif len(runs) == n_runs:
            out.append(f"{text} (every run)")
        elif len(runs) == 1:
            i, params = runs[0]
            label = _label(params)
            out.append(f"run {i}{f' ({label})' if label else ''}: {text}")
        else:
            idx = [i for i, _ in runs]
            first = runs[0][1]
            common = {k: v for k, v in first.items() if all(k in p and p[k] == v for _, p in runs)}
            shown = ", ".join(str(i) for i in idx[:8]) + (f", ... ({len(idx)} runs)" if len(idx) > 8 else "")
            label = _label(common)
            out.append(f"runs {shown}{f' ({label})' if label else ''}: {text}")
    return out


def load_campaign(path: str | Path, *, check_build: bool = True, overrides: dict[str, Any] | None = None) -> Campaign:
    """Read, validate and expand a campaign file.

    ``overrides`` (dotted path -> value, see :func:`parse_overrides`, e.g.
    ``{"simulation.stop_time": 2.0}``) are applied to the file before
    anything else: a short variant of a campaign without editing it
    (``testbed run FILE --set simulation.stop_time=2``).  Overriding a swept
    key is refused (override the sweep instead).

    With ``check_build`` every run's diagram is also built (blocks
    constructed, ports connected, evaluation order found) without being
    stepped, so that a misspelled JSBSim property, a wrong port, an input
    left unconnected, a unit mismatch, an algebraic loop, a criterion, metric
    or plot naming a signal that is not recorded, or a block step that does
    not divide the run is reported before anything runs.

    Parameters
    ----------
    path : str or Path
        The campaign file (TOML or JSON).
    check_build : bool
        Also build every run's diagram (all runs of a campaign of at most :data:`FULL_VALIDATION` runs, else
        one run per grid/zip point).
    overrides : dict, optional
        Dotted path to value (see above).

    Returns
    -------
    Campaign

    Raises
    ------
    CampaignValidationError
        With one message per problem (key path, what is wrong, what is
        allowed), for the file itself and for any run the sweep produces; a
        problem that every run shares is reported once.
    """
    from testbed.campaign.schema import CampaignFile, SweepSection

    path = Path(path)
    raw = read_campaign_dict(path)
    problems = apply_overrides(raw, overrides or {})
    if not _UNION_TAGS:
        _tags()
    ctx = {"base_dir": str(path.parent.resolve())}
    base_problems: list[str] = []
    try:
        CampaignFile.model_validate(raw, context=ctx)
    except ValidationError as exc:
        base_problems = format_validation_error(exc)
    try:
        sweep = SweepSection.model_validate(raw.get("sweep", {}))
    except ValidationError:
        raise CampaignValidationError(str(path), problems + base_problems) from None
    if any(p.startswith("sweep") or p.startswith("<file>") or p.startswith("campaign")
           for p in base_problems) or problems:
        raise CampaignValidationError(str(path), problems + base_problems)

    runs = RunList(raw, sweep, str(path.parent.resolve()))
    n_runs = len(runs)
    # every run is validated when there are few; beyond, the first run of every grid/zip point and every
    # value a Monte Carlo distribution can reach at its ends (a run beyond them that still fails validation
    # when it is built ends as an error, never as a skipped run)
    if n_runs <= FULL_VALIDATION:
        probe = [(i, None) for i in range(n_runs)]
    else:
        probe = [(i, None) for i in runs.representatives()]
        probe += [(0, extreme) for extreme in runs.extremes()]
    run_problems, model = [], None
    for index, override in probe:
        params = runs.params(index)
        if override:
            params.update(override)
        try:
            cfg = runs.config(params)
            CampaignFile.model_validate(cfg, context=ctx)
        except ValidationError as exc:
            run_problems += [(index, params, m) for m in format_validation_error(exc)]
            continue
        except ConfigurationError as exc:
            run_problems.append((index, params, str(exc)))
            continue
        if model is None:
            # the campaign's own model: the file with the first valid run's sweep values, every criterion kept
            full = copy.deepcopy(raw)
            for p, v in params.items():
                _set_path(full, p, v)
            model = CampaignFile.model_validate(full, context=ctx)
    problems += _group(run_problems, n_runs if n_runs <= FULL_VALIDATION else len(probe))
    if model is not None:
        swept = runs.swept
        for part in ("criteria", "metrics"):
            for i, c in enumerate(getattr(model, part)):
                unknown = [k for k in c.when if k not in swept]
                if unknown:
                    problems.append(f"{part}.{i} ({c.name!r}): 'when' names {unknown}, not swept parameters; "
                                    f"swept are {swept}")
                elif c.when and not run_problems and not runs.any_matches(c.when):
                    problems.append(f"{part}.{i} ({c.name!r}): 'when' = {c.when} matches no run of the sweep, so "
                                    "it would never be checked")
        unknown = [k for k in model.health.baseline if k not in swept]
        if unknown:
            problems.append(f"health.baseline names {unknown}, not swept parameters; swept are {swept}")
    if problems:
        raise CampaignValidationError(str(path), problems)
    campaign = Campaign(path, model, runs, raw)
    if check_build:
        problems = dry_build(campaign)
        if problems:
            raise CampaignValidationError(str(path), problems)
    return campaign


def dry_build(campaign: Campaign) -> list[str]:
    """Build (but do not step) each run's diagram; return one message per distinct problem.

    Besides building, checks what a run would find only at its end: the
    run length against every block's step, and that every signal a
    criterion, metric or plot names is recorded.

    Parameters
    ----------
    campaign : Campaign
        The loaded campaign.
    """
    from testbed.campaign.execute import build_diagram, recorded_ports
    from testbed.campaign.fmu_cache import builtin_fmus_for
    from testbed.core.simulator import Simulator

    try:
        builtin = builtin_fmus_for(campaign)
    except ConfigurationError as exc:
        return [str(exc)]
    seen: dict[str, list[str]] = {}
    messages: list[tuple[int, dict, str]] = []
    recorded_anywhere: set[str] = set()
    for spec in campaign.build_probes():
        key = _hash(spec.config)
        if key not in seen:
            found: list[str] = []
            try:
                d, m = build_diagram(spec, builtin_fmus=builtin)
                sim = m.simulation
                s = Simulator(d, sim.h, method=sim.method, record=recorded_ports(d, m))  # rates, recorded ports
                s.n_steps(sim.stop_time, sim.start_time)
                if sim.method == "gauss-seidel":
                    d.port_order()
                cols = set(s.record_labels)
                recorded_anywhere |= cols
                for part in ("criteria", "metrics"):
                    for c in getattr(m, part):
                        for col in c.columns():
                            if col not in cols:
                                found.append(f"{part[:-1] if part == 'metrics' else 'criterion'} {c.name!r} names "
                                             f"{col!r}, which is not a recorded signal{_close(col, cols)}")
            except ConfigurationError as exc:
                found.append(str(exc))
            seen[key] = found
        messages += [(spec.index, spec.params, f) for f in seen[key]]
    problems = _group(messages, len(campaign.build_probes()))
    if not messages:
        for i, pc in enumerate(campaign.model.report.plots):
            for sig in pc.signals:
                if sig not in recorded_anywhere:
                    problems.append(f"report.plots.{i} ({pc.title!r}): {sig!r} is not a recorded signal"
                                    f"{_close(sig, recorded_anywhere)}")
    return problems


def _close(name: str, columns) -> str:
    import difflib

    near = difflib.get_close_matches(name, sorted(columns), n=3, cutoff=0.6)
    return f"; did you mean {', '.join(map(repr, near))}?" if near else ""
