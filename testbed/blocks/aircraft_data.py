"""The project's data on an aircraft: ``aircraft/<name>/aircraft.toml``, and where an aircraft's files are.

:func:`load_aircraft_data` reads what the testbed knows about an aircraft beyond its JSBSim model: default
initial conditions and trim, control channels and their ranges, flight-envelope limits (:class:`Limit`) and
plausible ranges of its outputs.  :func:`available_aircraft` lists the names a ``jsbsim`` block accepts: the
models of the JSBSim package (:data:`JSBSIM_ROOT`) and the project's folders (:data:`PROJECT_ROOT`).  The block
itself is :class:`testbed.blocks.jsbsim_block.JSBSimBlock`.
"""

from __future__ import annotations

import difflib
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import jsbsim

from testbed.core.errors import ConfigurationError
from testbed.resources import data_root

#: Folder holding the project's ``aircraft/`` (the repository, or the wheel's copy).
PROJECT_ROOT = data_root()
#: JSBSim's own data (aircraft/, engine/, systems/, scripts/) shipped in the wheel.
JSBSIM_ROOT = Path(jsbsim.get_default_root_dir())

#: Trim names -> ``simulation/do_simple_trim`` codes.  4 ("custom") is left out:
#: it returns without doing anything.
TRIM_MODES = {"longitudinal": 0, "full": 1, "ground": 2, "pullup": 3, "turn": 5}

_INDEX0 = re.compile(r"\[0\]")


def _norm(prop: str) -> str:
    """Catalog spelling of a property: no leading ``/``, no ``[0]`` index."""
    p = _INDEX0.sub("", prop.strip())
    for prefix in ("/fdm/jsbsim/", "/"):
        if p.startswith(prefix):
            p = p[len(prefix):]
    return p


@dataclass(frozen=True)
class Limit:
    """One flight-envelope limit on a JSBSim property.

    Attributes
    ----------
    name : str
        Key in the toml (``alpha_max``).
    property : str
        The limited JSBSim property (``aero/alpha-deg``).
    bound : {"upper", "lower", "abs"}
        ``property <= value``, ``property >= value`` or ``|property| <= value``.
    value : float
        The limit, in ``unit``.
    unit : str
    source, rationale : str
        Where the number comes from and why it was chosen.
    """

    name: str
    property: str
    bound: str
    value: float
    unit: str = ""
    source: str = ""
    rationale: str = ""

    def margin(self, x: float) -> float:
        """Distance to the limit, positive inside the envelope (``h(x) >= 0`` form).

        Parameters
        ----------
        x : float
            A value of the limited property, in :attr:`unit`.

        Returns
        -------
        float
        """
        if self.bound == "upper":
            return self.value - x
        if self.bound == "lower":
            return x - self.value
        return self.value - abs(x)


@dataclass(frozen=True)
class ControlChannel:
    """A pilot command channel: which property, its range and sign convention.

    Parameters
    ----------
    name : str
        The channel (``pitch``, ``roll``, ``yaw``, ``throttle``).
    property : str
        The JSBSim command property (``fcs/elevator-cmd-norm``).
    range : tuple of float
        ``(lo, hi)`` of the command, in the property's unit.
    sign : str
        The sign convention in words (``"+ nose down"``).
    note : str
        Anything else a user should know.
    """

    name: str
    property: str
    range: tuple[float, float] = (-1.0, 1.0)
    sign: str = ""
    note: str = ""


@dataclass(frozen=True)
class AircraftData:
    """Contents of ``aircraft/<name>/aircraft.toml``.

    Attributes
    ----------
    name : str
        Folder name.
    jsbsim_model : str
        JSBSim model to load (the folder's own ``<model>.xml`` when present,
        otherwise the wheel's).
    folder : Path
        The aircraft folder.
    description : str
        What the aircraft is, from the file.
    initial_conditions : dict
        ``ic/*`` property -> value, the block's default ICs.
    trim : str or None
        Default trim mode (a key of :data:`TRIM_MODES`).
    properties : dict
        Constant property writes applied before the ICs.
    controls : dict of str -> ControlChannel
        ``pitch``, ``roll``, ``yaw``, ``throttle``.
    limits : dict of str -> Limit
        Flight envelope.
    raw : dict
        The parsed toml, for anything else.
    """

    name: str
    jsbsim_model: str
    folder: Path
    description: str = ""
    initial_conditions: dict[str, float] = field(default_factory=dict)
    trim: str | None = None
    properties: dict[str, float] = field(default_factory=dict)
    controls: dict[str, ControlChannel] = field(default_factory=dict)
    limits: dict[str, Limit] = field(default_factory=dict)
    raw: dict = field(default_factory=dict)


#: Ranges beyond which the numbers of any JSBSim aircraft are not physical: a run that leaves them has
#: diverged or crashed (JSBSim itself detects neither).  An aircraft's ``[plausible]`` table in
#: ``aircraft/<name>/aircraft.toml`` (property = [lo, hi]) adds to or narrows these.
PLAUSIBLE_RANGES: dict[str, tuple[float, float]] = {
    "accelerations/Nz": (-30.0, 30.0),
    "accelerations/n-pilot-z-norm": (-30.0, 30.0),
    "velocities/vc-kts": (0.0, 3000.0),
    "velocities/vt-fps": (0.0, 10000.0),
    "velocities/mach": (0.0, 8.0),
    "velocities/p-rad_sec": (-20.0, 20.0),
    "velocities/q-rad_sec": (-20.0, 20.0),
    "velocities/r-rad_sec": (-20.0, 20.0),
    "aero/qbar-psf": (0.0, 30000.0),
    "position/h-sl-ft": (-2000.0, 300000.0),
    "position/h-agl-ft": (-100.0, 300000.0),
}


def load_aircraft_data(name: str, aircraft_path: str | Path | None = None) -> AircraftData | None:
    """Read ``<root>/aircraft/<name>/aircraft.toml``; ``None`` when there is none.

    Parameters
    ----------
    name : str
        Aircraft folder name (``"f16"``).
    aircraft_path : path, optional
        Root holding ``aircraft/``; the project root by default.
    """
    root = Path(aircraft_path) if aircraft_path is not None else PROJECT_ROOT
    path = root / "aircraft" / name / "aircraft.toml"
    if not path.is_file():
        return None
    try:
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"aircraft data {path}: {exc}") from None
    try:
        head = raw.get("aircraft", {})
        trim = raw.get("trim", {}).get("mode")
        if trim is not None and trim not in TRIM_MODES and trim != "none":
            raise ValueError(f"trim mode {trim!r} is not one of {sorted(TRIM_MODES)}")
        controls = {
            k: ControlChannel(k, v["property"], tuple(v.get("range", (-1.0, 1.0))), v.get("sign", ""),
                              v.get("note", ""))
            for k, v in raw.get("controls", {}).items()
        }
        limits = {}
        for k, v in raw.get("limits", {}).items():
            if v.get("bound") not in ("upper", "lower", "abs"):
                raise ValueError(f"limit {k!r}: bound must be 'upper', 'lower' or 'abs', got {v.get('bound')!r}")
            limits[k] = Limit(k, v["property"], v["bound"], float(v["value"]), v.get("unit", ""),
                              v.get("source", ""), v.get("rationale", ""))
        return AircraftData(
            name=head.get("name", name),
            jsbsim_model=head.get("jsbsim_model", name),
            folder=path.parent,
            description=head.get("description", ""),
            initial_conditions={_ic_name(k): float(v) for k, v in raw.get("initial_conditions", {}).items()},
            trim=None if trim == "none" else trim,
            properties={_norm(k): float(v) for k, v in raw.get("properties", {}).items()},
            controls=controls,
            limits=limits,
            raw=raw,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigurationError(f"aircraft data {path}: {exc}") from None


def available_aircraft(aircraft_path: str | Path | None = None) -> list[str]:
    """Names usable as ``aircraft``: the wheel's models plus the project's folders.

    Parameters
    ----------
    aircraft_path : str or Path, optional
        A folder holding ``aircraft/``; default the project's.
    """
    names = {p.name for p in (JSBSIM_ROOT / "aircraft").iterdir() if (p / f"{p.name}.xml").is_file()}
    root = Path(aircraft_path) if aircraft_path is not None else PROJECT_ROOT
    if (root / "aircraft").is_dir():
        names |= {p.name for p in (root / "aircraft").iterdir()
                  if (p / f"{p.name}.xml").is_file() or (p / "aircraft.toml").is_file()}
    return sorted(names)


def _ic_name(key: str) -> str:
    k = _norm(key)
    return k if k.startswith("ic/") else f"ic/{k}"


@dataclass(frozen=True)
class _ModelPaths:
    model: str
    aircraft_dir: Path  # the directory that holds <model>/<model>.xml
    engine_dir: Path
    systems_dir: Path

    @property
    def xml(self) -> Path:
        return self.aircraft_dir / self.model / f"{self.model}.xml"


def _resolve_paths(model: str, root: Path | None, label: str) -> _ModelPaths:
    search = ([root] if root is not None else []) + [JSBSIM_ROOT]
    for base in search:
        if (base / "aircraft" / model / f"{model}.xml").is_file():
            eng = base / "engine" if (base / "engine").is_dir() else JSBSIM_ROOT / "engine"
            sysd = base / "systems" if (base / "systems").is_dir() else JSBSIM_ROOT / "systems"
            return _ModelPaths(model, (base / "aircraft").resolve(), eng.resolve(), sysd.resolve())
    known = available_aircraft(root)
    close = difflib.get_close_matches(model, known, n=5, cutoff=0.5)
    where = " or ".join(str(b / "aircraft" / model / f"{model}.xml") for b in search)
    raise ConfigurationError(
        f"{label}: no JSBSim model {model!r} (looked for {where}); "
        + (f"close matches: {close}" if close else f"available: {known}")
    )
