"""JSBSim flight-dynamics model as a co-simulation block.

:class:`JSBSimBlock` wraps one ``jsbsim.FGFDMExec``.  Its ports are JSBSim
properties: inputs are writable properties (``fcs/elevator-cmd-norm``,
``position/terrain-elevation-asl-ft``, ``atmosphere/wind-north-fps`` ...),
outputs any readable ones (``aero/alpha-deg``, ``accelerations/Nz`` ...).  The
port name is the property path and the unit comes from its suffix
(:func:`unit_of`).

Life of one run (:meth:`JSBSimBlock.setup`)::

    FGFDMExec(None) -> set_output_path(workdir) -> load_model -> check names
    -> set_dt -> constant property writes -> ic/* -> propulsion/set-running = -1
    -> run_ic() -> simulation/do_simple_trim = mode -> resolve property nodes

and each ``do_step(t, h)`` calls ``run()`` ``n = h / dt`` times (``dt`` must
divide ``h`` exactly).  The same sequence runs once when the block is built,
in a temporary directory, so that misspelled properties and failing trims are
reported as :class:`ConfigurationError` before any diagram is simulated, and
so that every input starts at its value after the trim (an unconnected
throttle input keeps the trimmed throttle instead of being written to 0).

Aircraft come from the JSBSim wheel (``jsbsim.get_default_root_dir()``) or
from the project's ``aircraft/`` folder, whose ``aircraft/<name>/aircraft.toml``
holds default initial conditions, trim mode, control properties and flight
envelope limits (:func:`load_aircraft_data`).  A variant with its own JSBSim
XML lives in ``<root>/aircraft/<name>/<name>.xml``; ``<root>/engine`` and
``<root>/systems`` are used when they exist, the wheel's otherwise (JSBSim
also searches ``aircraft/<name>/Engines`` and ``aircraft/<name>/Systems``).

Facts this module relies on were measured on the JSBSim 1.3.3 wheel: the
construction with ``FGFDMExec(None)`` (the wheel's data, output into the
current folder unless ``set_output_path`` is given), the order load_model ->
set_dt -> ic/* -> engines running -> run_ic -> trim, that a failed trim raises
``jsbsim.TrimFailureError`` while ``simulation/trim-completed`` is never reset,
that reading an unknown property raises ``KeyError`` but writing one creates
it silently (hence the check against ``get_property_catalog()``), that the
simulated time drifts by about 1e-11 s per step (hence an integer number of
``run()`` calls per step), and that JSBSim detects no crash (hence the
ground and floor checks).
"""

from __future__ import annotations

import difflib
import math
import re
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import jsbsim

from testbed.blocks.aircraft_data import (
    JSBSIM_ROOT,
    PLAUSIBLE_RANGES,
    PROJECT_ROOT,
    TRIM_MODES,
    _ic_name,
    _norm,
    _resolve_paths,
    load_aircraft_data,
)
from testbed.blocks.jsbsim_logging import SEVERE, LogMessage, LogRouter, format_log, thread_router
from testbed.core.block import Block, Getter, Port, RunContext, Setter
from testbed.core.errors import ConfigurationError, SimulationError

#: JSBSim property suffix -> unit string of the port.
_SUFFIX_UNITS = {
    "deg": "deg", "rad": "rad", "ft": "ft", "fps": "ft/s", "ft_sec": "ft/s", "kts": "kt",
    "norm": "", "rad_sec": "rad/s", "deg_sec": "deg/s", "rad_sec2": "rad/s^2", "deg_sec2": "deg/s^2",
    "ft_sec2": "ft/s^2", "fps2": "ft/s^2", "fpm": "ft/min", "psf": "psf", "lbs_sqft": "psf",
    "lbs": "lbf", "lbsft": "lbf*ft", "sec": "s", "km": "km", "meters": "m", "mt": "m", "in": "in",
    "inches": "in", "hp": "hp", "rpm": "rpm", "psi": "psi", "inhg": "inHg", "pa": "Pa",
    "R": "degR", "degF": "degF", "sqft": "ft^2", "slug_ft2": "slug*ft^2", "slugs": "slug",
    "gal": "gal", "pps": "lbm/s", "gph": "gal/h", "mach": "", "kt": "kt",
}
_INDEX0 = re.compile(r"\[0\]")

# Outputs that are known to change as soon as the terrain elevation is written.
_TERRAIN = "position/terrain-elevation-asl-ft"


def unit_of(prop: str) -> str:
    """Unit of a JSBSim property from its name suffix.

    ``aero/alpha-deg`` -> ``"deg"``, ``velocities/vt-fps`` -> ``"ft/s"``,
    ``fcs/elevator-cmd-norm`` -> ``""``, ``velocities/p-rad_sec`` -> ``"rad/s"``.
    Properties without a known suffix (``accelerations/Nz``,
    ``velocities/mach``) get ``""`` (dimensionless or unknown: the diagram
    does not check units against an empty string).

    Parameters
    ----------
    prop : str
        A JSBSim property path.
    """
    leaf = _INDEX0.sub("", prop).rsplit("/", 1)[-1]
    leaf = re.sub(r"\[\d+\]$", "", leaf)
    if "-" not in leaf:
        return ""
    return _SUFFIX_UNITS.get(leaf.rsplit("-", 1)[1], "")


# ---------------------------------------------------------------------------
# The block
# ---------------------------------------------------------------------------
class JSBSimBlock(Block):
    """A JSBSim aircraft whose ports are JSBSim properties.

    Parameters
    ----------
    name : str
        Block name (no dots).
    aircraft : str
        JSBSim model name (any of the wheel's 60, e.g. ``"f16"``, ``"c172x"``),
        or a folder of the project's ``aircraft/`` (or of ``aircraft_path``).
    inputs : sequence of str or Port
        Writable properties driven by the diagram.  A string gets the unit of
        its suffix and, as start value, the property's value after IC and
        trim; a :class:`Port` is taken as given (its name must be a property).
    outputs : sequence of str or Port
        Readable properties.  None of them depends on an input at the same
        instant, except a property that is also an input and any output that
        a build-time probe sees change when an input is written (for example
        ``position/h-agl-ft`` after ``position/terrain-elevation-asl-ft``).
    ic : mapping, optional
        Initial conditions, ``{"ic/h-sl-ft": 10000, "vc-kts": 400}`` (the
        ``ic/`` prefix is optional).  They update the aircraft data's defaults.
    trim : {"default", "longitudinal", "full", "ground", "pullup", "turn", None}
        Trim after ``run_ic()``.  ``"default"`` takes the aircraft data's mode,
        else ``"longitudinal"``.  ``"pullup"`` needs ``ic/targetNlf``;
        ``"turn"`` needs a bank angle ``ic/phi-deg`` (or ``ic/phi-rad``).
    dt : float
        JSBSim's integration step in seconds.  It must divide the block's step
        exactly.
    step_size : float, optional
        The block's own step (``None``: the communication step).
    properties : mapping, optional
        Constant writes applied once after loading, before the ICs
        (``{"fcs/fbw-override": 1, "atmosphere/turb-type": 3}``).  They update
        the aircraft data's ``[properties]``.
    aircraft_path : path, optional
        A root directory holding ``aircraft/`` (and optionally ``engine/``,
        ``systems/``).  Default: the project root.  A model XML found there
        wins over the wheel's; engines and systems fall back to the wheel's.
    capture_log : bool
        Keep JSBSim's console output in :attr:`log` (default) instead of
        printing it.
    floor_agl_ft : float, optional
        Stop the run with :class:`SimulationError` when ``position/h-agl-ft``
        falls below this height.  JSBSim itself does not detect crashes: a
        c172x flown into flat ground bounces and keeps running.
    stop_on_ground : bool
        Stop the run with :class:`SimulationError` at the first ground contact
        of any gear or structural contact point (``gear/unit[i]/WOW``,
        ``contact/unit[i]/WOW``), checked after every JSBSim step (about
        0.1 us per contact point).  An aircraft already on the ground at
        start is a :class:`ConfigurationError`.
    use_aircraft_data : bool
        Apply the ICs, trim mode and properties of ``aircraft.toml`` (default).
    ic_file : str or path, optional
        A JSBSim initialization file loaded before ``ic`` (``fdm.load_ic``): a bare name (``"reset00"``) is
        one of the aircraft's own files, anything else a path.  It replaces the aircraft data's default
        initial conditions; ``ic`` overrides single values of it.
    jsbsim_output : bool
        Keep the output directives of the model XML active (default False:
        ``disable_output()``; the c172x still creates its empty
        ``JSBout172B.csv``, in the run directory).
    run_reports : bool
        Keep JSBSim's run-time reports (default): its take-off and landing
        reports, gear-contact changes and "crash detected" notices, INFO
        messages in :attr:`log`.  False steps the model at JSBSim's debug
        level 0 (restored after each step; the level is global to the
        process): no such report, and about 15 % less time per F-16 step,
        because JSBSim 1.3 opens an empty log record at every step otherwise
        (JSBSim 1.3.3 wheel; ``testbed bench predictive``,
        ``run_reports_step_cost_ratio`` 1.16-1.21).  Warnings and errors are
        unaffected.

    Attributes
    ----------
    log : list of LogMessage
        JSBSim messages of the last setup and run (of the build-time check
        before the first run).
    trim_values : dict
        Property -> value after IC and trim for the inputs and the usual
        trim unknowns (throttle, pitch trim, aileron, rudder, alpha, theta).
    aircraft_data : AircraftData or None
        The aircraft's project data (limits, controls), when it has some.
    fdm : jsbsim.FGFDMExec or None
        The live model between :meth:`setup` and :meth:`terminate`.

    Notes
    -----
    ``supports_state`` is False: JSBSim has no exact state snapshot.
    Restoring through ``ic/*`` (or ``reset_to_initial_conditions``) drops the
    FCS filter and integrator states, the engine state and the trim, so a
    restored run would not continue the saved one.  Rerun from ``t = 0``
    instead; runs are deterministic.
    """

    supports_state = False

    def __init__(
        self,
        name: str,
        aircraft: str,
        inputs: Sequence[str | Port] = (),
        outputs: Sequence[str | Port] = (),
        *,
        ic: Mapping[str, float] | None = None,
        trim: str | None = "default",
        dt: float = 1.0 / 120.0,
        step_size: float | None = None,
        properties: Mapping[str, float] | None = None,
        aircraft_path: str | Path | None = None,
        capture_log: bool = True,
        floor_agl_ft: float | None = None,
        stop_on_ground: bool = False,
        use_aircraft_data: bool = True,
        jsbsim_output: bool = False,
        ic_file: str | Path | None = None,
        run_reports: bool = True,
    ) -> None:
        label = f"JSBSim block {name!r} (aircraft {aircraft!r})"
        self._label = label
        if not name or "." in name:  # Block checks it too, but only after the model was built
            raise ConfigurationError(f"block name {name!r} must be non-empty and contain no '.'")
        if not (isinstance(dt, int | float) and dt > 0 and math.isfinite(dt)):
            raise ConfigurationError(f"{label}: dt must be a positive number of seconds, got {dt!r}")
        root = None
        if aircraft_path is not None:
            root = Path(aircraft_path).expanduser().resolve()
            if not root.is_dir():
                raise ConfigurationError(f"{label}: aircraft_path {str(root)!r} is not a directory")
        self.aircraft = aircraft
        self.aircraft_data = load_aircraft_data(aircraft, root if root is not None else PROJECT_ROOT)
        data = self.aircraft_data if use_aircraft_data else None
        model = self.aircraft_data.jsbsim_model if self.aircraft_data else aircraft
        self._paths = _resolve_paths(model, root if root is not None else PROJECT_ROOT, label)

        if trim == "default":
            trim = (data.trim if data is not None and "trim" in data.raw else "longitudinal")
        if trim is not None and trim not in TRIM_MODES:
            raise ConfigurationError(f"{label}: trim must be one of {sorted(TRIM_MODES)} or None, got {trim!r}")
        self.trim = trim
        self.dt = float(dt)
        # an IC file replaces the aircraft data's default ICs; ``ic`` still overrides single values
        self.ic_file = str(ic_file) if ic_file is not None else None
        self.ic = dict(data.initial_conditions) if data is not None and ic_file is None else {}
        self.ic.update({_ic_name(k): float(v) for k, v in (ic or {}).items()})
        if trim == "pullup" and "ic/targetNlf" not in self.ic:
            raise ConfigurationError(f"{label}: trim 'pullup' needs the load factor ic/targetNlf in ic")
        if trim == "turn" and not (self.ic.get("ic/phi-deg") or self.ic.get("ic/phi-rad")):
            raise ConfigurationError(f"{label}: trim 'turn' needs a nonzero bank angle ic/phi-deg in ic")
        self.properties = dict(data.properties) if data is not None else {}
        self.properties.update({_norm(k): float(v) for k, v in (properties or {}).items()})
        self.capture_log = capture_log
        self.jsbsim_output = jsbsim_output
        if floor_agl_ft is not None and not math.isfinite(floor_agl_ft):
            raise ConfigurationError(f"{label}: floor_agl_ft must be finite, got {floor_agl_ft}")
        self.floor_agl_ft = floor_agl_ft
        self.stop_on_ground = stop_on_ground
        self.run_reports = bool(run_reports)
        if step_size is not None:
            self._substeps(step_size, label)

        in_specs = [(_norm(p.name if isinstance(p, Port) else p), p) for p in inputs]
        out_specs = [(_norm(p.name if isinstance(p, Port) else p), p) for p in outputs]
        self._in_props = [p for p, _ in in_specs]
        self._out_props = [p for p, _ in out_specs]
        self.log: list[LogMessage] = []
        self.fdm = None
        self.workdir: Path | None = None
        self._sink = self.log if capture_log else None
        self._in_nodes = self._out_nodes = None
        self._router: LogRouter | None = None
        self._step_impl = None

        # Build-time check: the whole setup once, in a throw-away directory.
        with tempfile.TemporaryDirectory(prefix="testbed-jsbsim-check-") as tmp:
            fdm = self._build(Path(tmp), self.log)
            try:
                self.trim_values = self._read_trim_values(fdm)
                self._feedthrough = self._probe_feedthrough(fdm)
                if stop_on_ground:
                    self._check_airborne(fdm, 0.0)
            finally:
                del fdm
                thread_router().sink = None  # later JSBSim output of other code prints as usual

        in_ports = []
        for prop, spec in in_specs:
            if isinstance(spec, Port):
                in_ports.append(Port(prop, spec.unit, spec.start, spec.description))
            else:
                in_ports.append(Port(prop, unit_of(prop), self.trim_values[prop], "JSBSim property"))
        out_ports = [Port(prop, spec.unit, spec.start, spec.description) if isinstance(spec, Port)
                     else Port(prop, unit_of(prop), 0.0, "JSBSim property") for prop, spec in out_specs]
        super().__init__(name, in_ports, out_ports, step_size=step_size)

    # -- construction helpers ------------------------------------------------
    def _substeps(self, h: float, label: str | None = None) -> int:
        ratio = h / self.dt
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
            raise ConfigurationError(
                f"{label or self._label}: JSBSim dt = {self.dt:.12g} s does not divide the block step "
                f"h = {h:.12g} s (h/dt = {ratio:.12g}, not an integer); choose dt = h/n, for example "
                f"dt = {h / max(1, math.ceil(ratio)):.12g} s"
            )
        return n

    def _fail(self, what: str, log: list[LogMessage] | None = None) -> ConfigurationError:
        tail = ""
        if log:
            severe = format_log(log, SEVERE) or format_log(log[-8:])
            tail = f"\nJSBSim said:\n{severe}"
        return ConfigurationError(f"{self._label}: {what}{tail}")

    def _catalog(self, fdm) -> dict[str, str]:
        """Property -> access mode (``"R"``, ``"W"``, ``"RW"``)."""
        out = {}
        for entry in fdm.get_property_catalog():
            prop, _, mode = entry.rpartition(" (")
            out[prop] = mode.rstrip(")")
        return out

    def _check_names(self, props, catalog, role: str, need: str) -> None:
        for prop in props:
            mode = catalog.get(prop)
            if mode is None:
                close = difflib.get_close_matches(prop, list(catalog), n=5, cutoff=0.6)
                hint = f"; close matches: {close}" if close else "; no close match in its property catalog"
                silent = " (JSBSim would silently create it on write)" if need == "W" else ""
                raise self._fail(f"{role} property {prop!r} does not exist{silent}{hint}")
            if need not in mode:
                kind = "read-only" if need == "W" else "write-only"
                raise self._fail(f"{role} property {prop!r} is {kind} ({mode}) and cannot be used as {role}")

    def _condition(self, fdm) -> str:
        given = ", ".join(f"{k} = {v:g}" for k, v in self.ic.items()) or "JSBSim's defaults"
        try:
            now = (f"speed {fdm['ic/vc-kts']:.1f} KCAS ({fdm['ic/vt-fps']:.1f} ft/s true, "
                   f"Mach {fdm['ic/mach']:.3f}), altitude {fdm['ic/h-sl-ft']:.0f} ft MSL "
                   f"({fdm['ic/h-agl-ft']:.0f} ft AGL)")
        except KeyError:  # pragma: no cover - every model has these
            now = ""
        return f"{now}; ICs given: {given}"

    def _build(self, workdir: Path, log: list[LogMessage]):
        """Create, load, initialize and trim one FGFDMExec writing into ``workdir``."""
        router = thread_router()
        router.sink = log if self.capture_log else None
        p = self._paths
        fdm = jsbsim.FGFDMExec(None)
        try:
            # Before load_model: the model's output files are opened relative to it.
            fdm.set_output_path(str(workdir))
            if p.aircraft_dir != (JSBSIM_ROOT / "aircraft").resolve():
                fdm.set_aircraft_path(str(p.aircraft_dir))
                fdm.set_engine_path(str(p.engine_dir))
                fdm.set_systems_path(str(p.systems_dir))
            try:
                ok = fdm.load_model(p.model)
            except jsbsim.BaseError as exc:
                raise self._fail(f"loading {p.xml} failed: {exc}", log) from None
            if not ok:
                raise self._fail(f"loading {p.xml} failed", log)
            self._check_outputs_in(workdir, fdm)
            if not self.jsbsim_output:
                fdm.disable_output()
            catalog = self._catalog(fdm)
            self._check_names(self._in_props, catalog, "input", "W")
            self._check_names(list(self.properties), catalog, "constant", "W")
            self._check_names(list(self.ic), catalog, "initial-condition", "W")
            fdm.set_dt(self.dt)
            for k, v in self.properties.items():
                fdm[k] = v
            if self.ic_file is not None:
                self._load_ic_file(fdm, log)
            for k, v in self.ic.items():
                fdm[k] = v
            fdm["propulsion/set-running"] = -1
            if not fdm.run_ic():
                raise self._fail(f"run_ic() failed at {self._condition(fdm)}", log)
            if self.trim is not None:
                n_before = len(log)
                try:
                    fdm["simulation/do_simple_trim"] = TRIM_MODES[self.trim]
                except jsbsim.BaseError:  # TrimFailureError and JSBSim's other trim errors
                    report = format_log(log[n_before:]) if self.capture_log else "(log not captured)"
                    hint = "" if self.ic else " (no initial conditions were given: JSBSim's defaults apply)"
                    raise ConfigurationError(
                        f"{self._label}: {self.trim} trim failed at {self._condition(fdm)}{hint}. "
                        f"Choose another speed/altitude, another trim mode, or trim = \"none\" in the campaign file "
                        f"(trim=None in Python).\n"
                        f"JSBSim trim report:\n{report}"
                    ) from None
            self._check_names(self._out_props, self._catalog(fdm), "output", "R")
            return fdm
        except BaseException:
            del fdm
            raise

    def _load_ic_file(self, fdm, log) -> None:
        """``fdm.load_ic``: a bare name is one of the aircraft's own files (``reset00``), else a path."""
        f = self.ic_file
        own = "/" not in f and not f.endswith(".xml")
        if own:
            where = Path(fdm.get_full_aircraft_path()) / f"{f}.xml"
            if not where.is_file():
                have = sorted(p.stem for p in Path(fdm.get_full_aircraft_path()).glob("*.xml")
                              if p.stem != self._paths.model)
                raise self._fail(f"ic_file {f!r}: the aircraft has no {where.name}; its files are {have}")
        elif not Path(f).is_file():
            raise self._fail(f"ic_file {f!r} does not exist")
        try:
            ok = fdm.load_ic(f if own else str(Path(f).resolve()), own)
        except jsbsim.BaseError as exc:
            raise self._fail(f"loading ic_file {f!r} failed: {exc}", log) from None
        if not ok:
            raise self._fail(f"loading ic_file {f!r} failed", log)

    def _check_outputs_in(self, workdir: Path, fdm) -> None:
        for i in range(1000):
            fname = fdm.get_output_filename(i)
            if not fname:
                break
            path = Path(fname)
            if path.is_absolute() and not path.resolve().is_relative_to(workdir.resolve()):
                raise self._fail(f"JSBSim output file {fname!r} would be written outside the run "
                                 f"directory {str(workdir)!r}")

    def _read_trim_values(self, fdm) -> dict[str, float]:
        props = ["fcs/throttle-cmd-norm", "fcs/pitch-trim-cmd-norm", "fcs/elevator-cmd-norm",
                 "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm", "aero/alpha-deg", "attitude/theta-deg",
                 "attitude/phi-deg", "velocities/vc-kts", "position/h-sl-ft"]
        vals = {}
        for prop in props + self._in_props:
            try:
                vals[prop] = fdm[prop]
            except KeyError:
                if prop in self._in_props:  # write-only input: start at 0
                    vals[prop] = 0.0
        return vals

    def _probe_feedthrough(self, fdm) -> dict[int, tuple[int, ...]]:
        """Which outputs change, without ``run()``, when an input is written."""
        pm = fdm.get_property_manager()
        outs = [pm.get_node(p) for p in self._out_props]
        deps: dict[int, list[int]] = {j: [] for j in range(len(outs))}
        catalog = self._catalog(fdm)
        for i, prop in enumerate(self._in_props):
            if "R" not in catalog.get(prop, ""):
                continue  # write-only: reading it back means nothing, writing may trigger an action
            node = pm.get_node(prop)
            x0 = node.get_double_value()
            y0 = [o.get_double_value() for o in outs]
            node.set_double_value(x0 + 0.5 + 0.1 * abs(x0))
            y1 = [o.get_double_value() for o in outs]
            node.set_double_value(x0)
            for j, (a, b) in enumerate(zip(y0, y1)):
                same_prop = self._out_props[j] == prop
                terrain = prop == _TERRAIN and "agl" in self._out_props[j]
                if same_prop or terrain or (a != b and not (a != a and b != b)):
                    deps[j].append(i)
        return {j: tuple(v) for j, v in deps.items()}

    def _contact_nodes(self, fdm) -> list[tuple[str, object]]:
        pm = fdm.get_property_manager()
        names = [p for p in self._catalog(fdm) if re.fullmatch(r"(gear|contact)/unit(\[\d+\])?/WOW", p)]
        return [(n, pm.get_node(n)) for n in names]

    def _contact_reach_ft(self, fdm, wow_props: list[str]) -> float:
        """Height above ground [ft] of the CG above which no contact point can touch: the largest distance of a
        contact point from the CG, plus 50 ft for a CG moving with fuel and a point moved at run time (infinite
        when a contact's position cannot be read: every contact is then read at every step)."""
        try:
            cg = [fdm[f"inertia/cg-{c}-in"] for c in "xyz"]
            far = max((math.dist(cg, [fdm[f"{nm.rsplit('/', 1)[0]}/{c}-position"] for c in "xyz"])
                       for nm in wow_props), default=0.0)
        except KeyError:
            return math.inf
        return far / 12.0 + 50.0

    def _check_airborne(self, fdm, t0: float) -> None:
        touching = [n for n, node in self._contact_nodes(fdm) if node.get_double_value() != 0.0]
        if touching:
            raise self._fail(f"stop_on_ground=True but the aircraft touches the ground at t = {t0:g} s "
                             f"({', '.join(touching)}); start airborne or drop stop_on_ground")

    # -- Block interface -----------------------------------------------------
    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return dict(self._feedthrough)

    def setup(self, ctx: RunContext) -> None:
        """Build this run's FGFDMExec; its files go to ``ctx.workdir``."""
        self.terminate()
        n = self._substeps(ctx.step_size)
        self.log.clear()
        workdir = Path(ctx.workdir).resolve()
        workdir.mkdir(parents=True, exist_ok=True)
        fdm = self._build(workdir, self.log)
        self.fdm = fdm
        self.workdir = workdir
        self._router = thread_router()
        self._sink = self.log if self.capture_log else None
        pm = fdm.get_property_manager()
        self._in_nodes = [pm.get_node(p) for p in self._in_props]
        self._out_nodes = [pm.get_node(p) for p in self._out_props]
        self._step_impl = self._make_step(n)
        self.do_step = self._step_impl  # type: ignore[method-assign]  # the master calls this directly

    def initialize(self, t0: float) -> None:
        if self.fdm is None:
            raise ConfigurationError(f"{self._label}: initialize() before setup()")
        self._router.sink = self._sink
        if t0:
            self.fdm.set_sim_time(t0)
        if self.stop_on_ground:
            self._check_airborne(self.fdm, t0)

    def input_setter(self, which: tuple[int, ...]) -> Setter:
        nodes = self._require_nodes(self._in_nodes)
        setters = [nodes[i].set_double_value for i in which]
        if len(setters) == 1:
            s0 = setters[0]

            def set_one(values):
                s0(values[0])
            return set_one
        ns = {f"s{k}": s for k, s in enumerate(setters)}
        body = "; ".join(f"s{k}(v[{k}])" for k in range(len(setters))) or "pass"
        exec(f"def set_some(v):\n    {body}\n", ns)  # noqa: S102 - source built from integers only
        return ns["set_some"]

    def output_getter(self, which: tuple[int, ...]) -> Getter:
        nodes = self._require_nodes(self._out_nodes)
        getters = [nodes[j].get_double_value for j in which]
        if not getters:
            return lambda t: ()
        ns = {f"g{k}": g for k, g in enumerate(getters)}
        body = ", ".join(f"g{k}()" for k in range(len(getters)))
        return eval(f"lambda t: ({body},)", ns)  # noqa: S307 - source built from integers only

    def do_step(self, t: float, h: float) -> None:  # replaced by a prepared closure in setup()
        if self._step_impl is None:
            raise ConfigurationError(f"{self._label}: do_step() before setup()")
        self._step_impl(t, h)

    def terminate(self) -> None:
        if self.fdm is not None:
            if self._router is not None:
                self._router.sink = self._sink
            fdm, self.fdm = self.fdm, None
            self._in_nodes = self._out_nodes = None
            self._step_impl = None
            self.__dict__.pop("do_step", None)
            del fdm  # JSBSim frees it once the run's accessor closures are gone too
            if self._router is not None:
                self._router.sink = None

    def plausible_ranges(self) -> dict[str, tuple[float, float]]:
        """:data:`PLAUSIBLE_RANGES` and the aircraft data's ``[plausible]`` table, for the output ports."""
        ranges = dict(PLAUSIBLE_RANGES)
        extra = (self.aircraft_data.raw.get("plausible", {}) if self.aircraft_data is not None else {})
        for prop, rng in extra.items():
            ranges[_norm(prop)] = (float(rng[0]), float(rng[1]))
        names = {p.name for p in self.outputs}
        return {k: v for k, v in ranges.items() if k in names}

    def describe(self) -> str:
        return (f"JSBSimBlock {self.name!r} ({self.aircraft}, dt = {self.dt:g} s, trim = {self.trim}, "
                f"{len(self.inputs)} inputs, {len(self.outputs)} outputs)")

    def log_text(self, levels=None) -> str:
        """JSBSim's messages of the last run as text (``levels``: e.g. ``("WARN", "ERROR")``).

        Parameters
        ----------
        levels : sequence of str, optional
            The levels kept; default every message.

        Returns
        -------
        str
        """
        return format_log(self.log, levels)

    # -- hot path --------------------------------------------------------------
    def _require_nodes(self, nodes):
        if nodes is None:
            raise ConfigurationError(f"{self._label}: accessors requested before setup()")
        return nodes

    def _make_step(self, n: int):
        fdm = self.fdm
        run = fdm.run
        router, sink = self._router, self._sink
        rng = range(n)
        label = f"aircraft {self.aircraft!r}"  # SimulationError adds the block name and time
        agl = fdm.get_property_manager().get_node("position/h-agl-ft").get_double_value
        floor = self.floor_agl_ft
        nodes = self._contact_nodes(fdm) if self.stop_on_ground else []
        contacts = [(nm, node.get_double_value) for nm, node in nodes]
        # no contact point can touch the ground while the CG is higher above it than the farthest one is from
        # the CG (JSBSim's ground is one plane under the aircraft): the contacts are read below that height only
        reach = self._contact_reach_ft(fdm, [nm for nm, _ in nodes])
        dt = self.dt

        def stopped(t: float, k: int) -> None:
            raise SimulationError(
                f"{label}: JSBSim stopped (FGFDMExec.run() returned False) at JSBSim time "
                f"{fdm.get_sim_time():.6g} s", block=self.name, time=t + k * dt)

        def check(t: float, k: int) -> None:
            h = agl()
            if floor is not None and h < floor:
                raise SimulationError(
                    f"{label}: height above ground {h:.2f} ft fell below floor_agl_ft = {floor:g} ft "
                    f"(JSBSim does not detect crashes)", block=self.name, time=t + (k + 1) * dt)
            if h > reach:
                return
            for nm, wow in contacts:
                if wow() != 0.0:
                    raise SimulationError(
                        f"{label}: ground contact ({nm}) with stop_on_ground=True, "
                        f"h-agl = {agl():.2f} ft", block=self.name, time=t + (k + 1) * dt)

        checking = floor is not None or bool(contacts)
        if not self.run_reports:
            # JSBSim's debug level is one static of the library: set for this model's steps only
            level, quiet_run = fdm.get_debug_level(), fdm.run
            set_level = fdm.set_debug_level

            def run() -> bool:
                set_level(0)
                try:
                    return quiet_run()
                finally:
                    set_level(level)
        if n == 1 and not checking:
            def step(t: float, h: float) -> None:
                router.sink = sink
                if not run():
                    stopped(t, 0)
        elif not checking:
            def step(t: float, h: float) -> None:
                router.sink = sink
                for k in rng:
                    if not run():
                        stopped(t, k)
        else:
            def step(t: float, h: float) -> None:
                router.sink = sink
                for k in rng:
                    if not run():
                        stopped(t, k)
                    check(t, k)
        return step
