"""Pitch-axis design models of JSBSim aircraft: trim, then numerical linearization.

The envelope-protection filters are designed on a short-period model ::

    x = [alpha - alpha0, q - q0]          (rad, rad/s)
    x' = A x + B (u - u0)                 u = pitch command (fcs/elevator-cmd-norm)
    nz = nz0 + (V0 / g) (q - alpha')      load factor (accelerations/Nz, +1 level)

obtained from a JSBSim trim point by JSBSim's own numerical linearization
(``jsbsim.FGLinearization``, central differences of the 12-state rigid-body
model), keeping the alpha and q rows and the pitch-command column.  The
phugoid, the actuator and the FCS dynamics are left out *on purpose*: the
mismatch between this design model and JSBSim is real, and the campaigns show
it.  The trim points and matrices are stored in
``aircraft/<name>/design_models.toml`` (``testbed design-models AIRCRAFT``
regenerates them), so a design is data that can be reviewed and versioned.
"""

from __future__ import annotations

import math
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.resources import data_root

G_FPS2 = 32.174
ROOT = data_root()

#: operating points written by ``testbed design-models``: name -> (ic, properties)
DEFAULT_POINTS = {
    "f16": {
        "cruise_350kt_10kft": ({"ic/h-sl-ft": 10000.0, "ic/vc-kts": 350.0}, {"fcs/fbw-override": 1.0}),
        "cruise_450kt_15kft": ({"ic/h-sl-ft": 15000.0, "ic/vc-kts": 450.0}, {"fcs/fbw-override": 1.0}),
    },
    "c172x": {
        "cruise_100kt_5kft": ({"ic/h-sl-ft": 5000.0, "ic/vc-kts": 100.0}, {}),
    },
}


@dataclass
class PitchDesign:
    """A short-period design model at one trim point.

    Attributes
    ----------
    aircraft, name : str
        Aircraft folder and operating-point name.
    A : ndarray, shape (2, 2)
        State matrix of ``[alpha, q]`` (rad, rad/s).
    B : ndarray, shape (2, 1)
        Input matrix per unit of the normalized pitch command.
    alpha0, q0, u0, nz0, v0_fps, theta0, qbar0_psf : float
        Trim values: alpha [rad], q [rad/s], pitch command [-], load factor
        [g], true airspeed [ft/s], pitch attitude [rad], dynamic pressure [psf].
    A_long, B_long : ndarray, shape (4, 4) and (4, 1)
        The longitudinal model of the same linearization, states
        ``[V (ft/s), alpha (rad), theta (rad), q (rad/s)]``: the speed and
        attitude rows let a barrier see the speed change of a manoeuvre.
    u_min, u_max : float
        The command range over which the elevator surface moves at this trim
        point (beyond it the surface is saturated and the command has no
        effect): measured by sweeping the command after the linearization.
    ic, properties : dict
        JSBSim initial conditions and property writes of the trim point.
    command : str
        The JSBSim property of the pitch command ``u``.
    trim : {"longitudinal", "full"}
        The JSBSim trim mode of the trim point.
    jsbsim_version : str
        The JSBSim version of the linearization (empty when unknown).
    """

    aircraft: str
    name: str
    A: np.ndarray
    B: np.ndarray
    alpha0: float
    q0: float
    u0: float
    nz0: float
    v0_fps: float
    theta0: float
    qbar0_psf: float = float("nan")
    u_min: float = -1.0
    u_max: float = 1.0
    A_long: np.ndarray | None = None
    B_long: np.ndarray | None = None
    ic: dict = field(default_factory=dict)
    properties: dict = field(default_factory=dict)
    command: str = "fcs/elevator-cmd-norm"
    trim: str = "longitudinal"
    jsbsim_version: str = ""

    @property
    def nz_row(self) -> tuple[np.ndarray, float]:
        """``(c, d)`` with ``nz - nz0 = c . x + d (u - u0)`` (from nz = nz0 + V/g (q - alpha'))."""
        k = self.v0_fps / G_FPS2
        c = k * (np.array([0.0, 1.0]) - self.A[0])
        d = -k * float(self.B[0, 0])
        return c, d

    def statespace(self):
        """The design model as a python-control ``StateSpace`` (outputs alpha, q, nz - nz0)."""
        import control

        c, d = self.nz_row
        C = np.vstack([np.eye(2), c])
        D = np.array([[0.0], [0.0], [d]])
        return control.ss(self.A, self.B, C, D, inputs=[self.command], outputs=["alpha", "q", "dnz"],
                          states=["alpha", "q"])

    def short_period_modes(self) -> dict[str, float]:
        """Natural frequency [rad/s] and damping of the short-period poles."""
        ev = np.linalg.eigvals(self.A)
        wn = float(np.sqrt(abs(np.prod(ev))))
        zeta = float(-np.sum(ev).real / (2 * wn)) if wn > 0 else float("nan")
        return {"wn_rad_s": wn, "zeta": zeta}


def linearize_pitch(aircraft: str, name: str, ic: dict, properties: dict | None = None,
                    trim: str = "longitudinal") -> PitchDesign:
    """Trim a JSBSim aircraft at ``ic`` and linearize its pitch axis.

    Parameters
    ----------
    aircraft : str
        A JSBSim aircraft model.
    name : str
        The operating point's name.
    ic : dict
        JSBSim initial conditions (``{"ic/h-sl-ft": 10000.0, "ic/vc-kts": 350.0}``).
    properties : dict, optional
        Property writes, before the trim and again after it.
    trim : {"longitudinal", "full"}, optional
        The JSBSim trim mode.

    Returns
    -------
    PitchDesign
        The short-period design model at the trim point.

    Raises
    ------
    ConfigurationError
        When the trim fails (naming the aircraft and the condition).
    """
    import jsbsim

    from testbed.blocks.jsbsim_logging import thread_router

    modes = {"longitudinal": 0, "full": 1}
    router = thread_router()
    old_sink, router.sink = router.sink, []  # JSBSim's console output is kept, not printed
    try:
        return _linearize(jsbsim, aircraft, name, ic, properties, trim, modes)
    finally:
        router.sink = old_sink


def _linearize(jsbsim, aircraft, name, ic, properties, trim, modes) -> PitchDesign:
    with tempfile.TemporaryDirectory() as wd:
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_output_path(wd)
        if not fdm.load_model(aircraft):
            raise ConfigurationError(f"JSBSim could not load aircraft {aircraft!r}")
        fdm.set_dt(1.0 / 120.0)
        for k, v in (properties or {}).items():
            fdm[k] = v
        for k, v in ic.items():
            fdm[k] = v
        fdm["propulsion/set-running"] = -1
        fdm.run_ic()
        try:
            fdm["simulation/do_simple_trim"] = modes[trim]
        except jsbsim.TrimFailureError:
            raise ConfigurationError(f"trim failed for aircraft {aircraft!r} at {ic} ({trim})") from None
        for k, v in (properties or {}).items():
            fdm[k] = v
        lin = jsbsim.FGLinearization(fdm)
        xn, un = list(lin.x_names), list(lin.u_names)
        A12, B12 = np.array(lin.system_matrix), np.array(lin.input_matrix)
        ia, iq, ie = xn.index("Alpha"), xn.index("Q"), un.index("DeCmd")
        A = A12[np.ix_([ia, iq], [ia, iq])]
        B = B12[np.ix_([ia, iq], [ie])]
        il = [xn.index(k) for k in ("Vt", "Alpha", "Theta", "Q")]
        A_long, B_long = A12[np.ix_(il, il)], B12[np.ix_(il, [ie])]
        trimmed = {k: float(fdm[k]) for k in ("aero/alpha-rad", "velocities/q-rad_sec", "fcs/elevator-cmd-norm",
                                               "accelerations/Nz", "velocities/vt-fps", "attitude/theta-rad",
                                               "aero/qbar-psf")}
        u_min, u_max = _surface_range(fdm)
        return PitchDesign(
            aircraft=aircraft, name=name, A=A, B=B,
            alpha0=trimmed["aero/alpha-rad"], q0=trimmed["velocities/q-rad_sec"],
            u0=trimmed["fcs/elevator-cmd-norm"], nz0=trimmed["accelerations/Nz"],
            v0_fps=trimmed["velocities/vt-fps"], theta0=trimmed["attitude/theta-rad"],
            qbar0_psf=trimmed["aero/qbar-psf"], u_min=u_min, u_max=u_max, A_long=A_long, B_long=B_long, ic=dict(ic),
            properties=dict(properties or {}), trim=trim, jsbsim_version=jsbsim.__version__)


def _surface_range(fdm, frames: int = 24) -> tuple[float, float]:
    """Command range in which the elevator surface still moves (after trim; the FCS is static plus a lag)."""
    cmds = np.linspace(-1.0, 1.0, 81)
    pos = []
    for u in cmds:
        fdm["fcs/elevator-cmd-norm"] = float(u)
        for _ in range(frames):
            fdm.run()
        pos.append(float(fdm["fcs/elevator-pos-rad"]))
    pos = np.array(pos)
    tol = 1e-4 * max(1e-9, float(np.ptp(pos)))
    hi = cmds[int(np.argmax(pos >= pos.max() - tol))]
    lo = cmds[len(cmds) - 1 - int(np.argmax((pos <= pos.min() + tol)[::-1]))]
    return float(lo), float(hi)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_value(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def write_designs(aircraft: str, designs: list[PitchDesign], path: Path | None = None) -> Path:
    """Write the pitch design models of an aircraft as ``[pitch.<name>]`` tables (the file is replaced).

    Parameters
    ----------
    aircraft : str
        The aircraft.
    designs : list of PitchDesign
        The designs (each needs ``A_long`` and ``B_long``).
    path : pathlib.Path, optional
        The file; default ``aircraft/<aircraft>/design_models.toml`` of the testbed data root.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    path = path or ROOT / "aircraft" / aircraft / "design_models.toml"
    lines = [f"# Pitch-axis design models of {aircraft!r}: JSBSim trim + FGLinearization, alpha/q rows,",
             "# pitch-command column. Generated by `testbed design-models`; see testbed/envelope/design.py.",
             "# x = [alpha - alpha0 (rad), q - q0 (rad/s)], x' = A x + B (u - u0).", "schema = 1", ""]
    for d in designs:
        lines += [f"[pitch.{d.name}]", f"ic = {_toml_value(d.ic)}", f"properties = {_toml_value(d.properties)}",
                  f"trim = {_toml_value(d.trim)}", f"command = {_toml_value(d.command)}",
                  f"A = {_toml_value([list(r) for r in d.A])}", f"B = {_toml_value([list(r) for r in d.B])}",
                  "# longitudinal model, states [V (ft/s), alpha (rad), theta (rad), q (rad/s)]",
                  f"A_long = {_toml_value([list(r) for r in d.A_long])}",
                  f"B_long = {_toml_value([list(r) for r in d.B_long])}"]
        for k in ("alpha0", "q0", "u0", "nz0", "v0_fps", "theta0", "qbar0_psf", "u_min", "u_max"):
            lines.append(f"{k} = {getattr(d, k)!r}")
        modes = d.short_period_modes()
        lines += [f"# short period: wn = {modes['wn_rad_s']:.3f} rad/s, zeta = {modes['zeta']:.3f}",
                  f"jsbsim_version = {_toml_value(d.jsbsim_version)}", ""]
    path.write_text("\n".join(lines))
    return path


def load_design(aircraft: str, name: str, aircraft_path: str | Path | None = None) -> PitchDesign:
    """Read one pitch design of ``aircraft/<aircraft>/design_models.toml``.

    Parameters
    ----------
    aircraft : str
        The aircraft.
    name : str
        The operating point (``[pitch.<name>]``).
    aircraft_path : str or pathlib.Path, optional
        The folder holding ``aircraft/``; default the testbed data root.

    Returns
    -------
    PitchDesign
        The design.

    Raises
    ------
    ConfigurationError
        When the file or the design is missing.
    """
    root = Path(aircraft_path) if aircraft_path else ROOT
    path = root / "aircraft" / aircraft / "design_models.toml"
    if not path.is_file():
        raise ConfigurationError(f"aircraft {aircraft!r} has no design models ({path} is missing; "
                                 f"run `testbed design-models {aircraft}`)")
    data = tomllib.loads(path.read_text()).get("pitch", {})
    if name not in data:
        raise ConfigurationError(f"aircraft {aircraft!r} has no pitch design {name!r}; available: {sorted(data)}")
    d = data[name]
    return PitchDesign(aircraft=aircraft, name=name, A=np.array(d["A"], dtype=float),
                       B=np.array(d["B"], dtype=float), alpha0=d["alpha0"], q0=d["q0"], u0=d["u0"],
                       nz0=d["nz0"], v0_fps=d["v0_fps"], theta0=d["theta0"], qbar0_psf=d["qbar0_psf"],
                       u_min=d["u_min"], u_max=d["u_max"],
                       A_long=np.array(d["A_long"], dtype=float) if "A_long" in d else None,
                       B_long=np.array(d["B_long"], dtype=float) if "B_long" in d else None,
                       ic=d["ic"],
                       properties=d["properties"], command=d["command"], trim=d["trim"],
                       jsbsim_version=d.get("jsbsim_version", ""))


def main(argv: list[str] | None = None) -> int:
    """``testbed design-models AIRCRAFT...``: (re)generate the stored pitch design models.

    Parameters
    ----------
    argv : list of str, optional
        The command-line arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status (0).
    """
    import argparse

    p = argparse.ArgumentParser(prog="testbed design-models", description=main.__doc__.splitlines()[0])
    p.add_argument("aircraft", nargs="+", choices=sorted(DEFAULT_POINTS))
    args = p.parse_args(argv)
    for ac in args.aircraft:
        designs = [linearize_pitch(ac, n, ic, props) for n, (ic, props) in DEFAULT_POINTS[ac].items()]
        path = write_designs(ac, designs)
        for d in designs:
            m = d.short_period_modes()
            print(f"{ac}/{d.name}: alpha0 = {math.degrees(d.alpha0):.2f} deg, short period wn = "
                  f"{m['wn_rad_s']:.2f} rad/s zeta = {m['zeta']:.2f}")
        print(f"wrote {path}")
    return 0


# --------------------------------------------------------------------------------------------------
# Designs valid across the envelope: measured aerodynamics ([envelope.<name>] of design_models.toml)
# --------------------------------------------------------------------------------------------------
@dataclass
class EnvelopeDesign:
    """A nonlinear envelope-protection design of one aircraft configuration.

    Attributes
    ----------
    aircraft, name : str
        Aircraft and design (configuration) name.
    properties : dict
        Constant property writes of the configuration (``fcs/fbw-override = 1``).
    aero : AeroModel
        The measured aerodynamics (:mod:`testbed.envelope.aero`).
    trims : list of dict
        The trim grid: per point ``kcas``, ``altitude``, and the trimmed ``mach``, ``alpha_deg``,
        ``throttle``, ``pitch_trim``, ``weight`` (a point that did not trim has ``trimmed = false``).
    validation : Path or None
        CSV of measured model errors (:mod:`testbed.envelope.validation`) from which the filter's
        robustness margins are computed.
    path : Path
        The design file.
    notes : dict
        Free-form notes stored with the design (``notes`` of ``[envelope.<name>]``).
    """

    aircraft: str
    name: str
    properties: dict
    aero: object
    trims: list = field(default_factory=list)
    validation: Path | None = None
    path: Path | None = None
    notes: dict = field(default_factory=dict)


def design_file(aircraft: str, aircraft_path: str | Path | None = None, design_path: str | Path | None = None) -> Path:
    """Where the design models of ``aircraft`` are.

    ``design_path`` (a file, or a folder holding ``design_models.toml`` or ``aircraft/<aircraft>/design_models.toml``),
    else ``<aircraft_path or the testbed data root>/aircraft/<aircraft>/design_models.toml``.

    Parameters
    ----------
    aircraft : str
        The aircraft.
    aircraft_path : str or pathlib.Path, optional
        The folder holding ``aircraft/``.
    design_path : str or pathlib.Path, optional
        The design file, or a folder holding it.

    Returns
    -------
    pathlib.Path
        The design file's path (it may not exist).
    """
    if design_path is not None:
        p = Path(design_path).expanduser()
        if p.is_dir():
            for cand in (p / "design_models.toml", p / "aircraft" / aircraft / "design_models.toml"):
                if cand.is_file():
                    return cand
            return p / "design_models.toml"
        return p
    root = Path(aircraft_path).expanduser() if aircraft_path else ROOT
    return root / "aircraft" / aircraft / "design_models.toml"


def _read_designs(path: Path, aircraft: str) -> dict:
    if not path.is_file():
        raise ConfigurationError(f"aircraft {aircraft!r} has no design models ({path} is missing; run "
                                 f"`testbed design-models {aircraft}`)")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"design models {path}: {exc}") from None


def design_names(aircraft: str, aircraft_path=None, design_path=None) -> dict[str, list[str]]:
    """The designs of the aircraft's design file.

    Parameters
    ----------
    aircraft : str
        The aircraft.
    aircraft_path, design_path : str or pathlib.Path, optional
        Where the design file is (see :func:`design_file`).

    Returns
    -------
    dict of str to list of str
        ``{"envelope": [...], "pitch": [...]}``, the names sorted.

    Raises
    ------
    ConfigurationError
        When the file is missing or not valid TOML.
    """
    data = _read_designs(design_file(aircraft, aircraft_path, design_path), aircraft)
    return {k: sorted(data.get(k, {})) for k in ("envelope", "pitch")}


def load_envelope_design(aircraft: str, name: str, aircraft_path=None, design_path=None) -> EnvelopeDesign:
    """Read ``[envelope.<name>]`` of the aircraft's design file.

    Parameters
    ----------
    aircraft : str
        The aircraft.
    name : str
        The design.
    aircraft_path, design_path : str or pathlib.Path, optional
        Where the design file is (see :func:`design_file`).

    Returns
    -------
    EnvelopeDesign
        The design; its ``validation`` is resolved against the design file's folder.

    Raises
    ------
    ConfigurationError
        When the file, the design or part of its data is missing.
    """
    from testbed.envelope.aero import aero_from_dict

    path = design_file(aircraft, aircraft_path, design_path)
    data = _read_designs(path, aircraft).get("envelope", {})
    if name not in data:
        raise ConfigurationError(f"aircraft {aircraft!r} has no envelope design {name!r} in {path}; available: "
                                 f"{sorted(data)}")
    d = data[name]
    props = dict(d.get("properties", {}))
    aero = aero_from_dict(aircraft, props, d.get("aero", {}))
    val = d.get("validation")
    vpath = (path.parent / val) if val else None
    return EnvelopeDesign(aircraft=aircraft, name=name, properties=props, aero=aero, trims=list(d.get("trim", [])),
                          validation=vpath, path=path, notes=dict(d.get("notes", {})))


def write_envelope_design(path: Path, design: EnvelopeDesign, header: str = "") -> Path:
    """Write (or replace) ``[envelope.<name>]`` in the design file at ``path``; other designs are kept.

    Parameters
    ----------
    path : pathlib.Path
        The design file (created with its folder if missing).
    design : EnvelopeDesign
        The design.
    header : str, optional
        The file's comment header; a default one names the generator.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from testbed.envelope.aero import aero_to_dict

    old = tomllib.loads(path.read_text()) if path.is_file() else {}
    env = dict(old.get("envelope", {}))
    env[design.name] = {"properties": dict(design.properties), "aero": aero_to_dict(design.aero),
                        "trim": list(design.trims), "notes": dict(design.notes),
                        **({"validation": design.validation.name} if design.validation else {})}
    lines = [header or f"# Design models of {design.aircraft!r}, written by `testbed design-models`; see "
                       "testbed/envelope/design.py.", "schema = 2", ""]
    for nm, d in env.items():
        lines += _env_lines(nm, d)
    for nm, d in old.get("pitch", {}).items():
        lines += _pitch_lines(nm, d)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _env_lines(name: str, d: dict) -> list[str]:
    out = [f"[envelope.{name}]",
           "# measured aerodynamics (testbed/envelope/aero.py): Chebyshev series in alpha per Mach and elevator node",
           f"properties = {_toml_value(d['properties'])}"]
    if "validation" in d:
        out.append(f"validation = {_toml_value(d['validation'])}")
    out.append(f"notes = {_toml_value(d.get('notes', {}))}")
    for t in d.get("trim", []):
        out += [f"[[envelope.{name}.trim]]"] + [f"{k} = {_toml_value(v)}" for k, v in t.items()]
    out.append(f"[envelope.{name}.aero]")
    for k, v in d["aero"].items():
        out.append(f"{k} = {_toml_value(v)}")
    return out + [""]


def _pitch_lines(name: str, d: dict) -> list[str]:
    out = [f"[pitch.{name}]"]
    for k, v in d.items():
        out.append(f"{k} = {_toml_value(v)}")
    return out + [""]
