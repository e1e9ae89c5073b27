"""``testbed design-models AIRCRAFT``: envelope-protection design models for any JSBSim aircraft.

For an aircraft of the jsbsim package (``f16``, ``c172p``, ``737``, ...) or of a
user folder (``--aircraft-path DIR`` holding ``aircraft/<name>/``), this

1. trims the aircraft over a grid of calibrated airspeed x altitude (``--grid``);
2. measures its aerodynamics through JSBSim over alpha, Mach and elevator
   (:mod:`testbed.envelope.aero`);
3. writes ``<out>/aircraft/<name>/design_models.toml`` (``[envelope.<design>]``;
   the older ``[pitch.*]`` designs of an existing file are kept);
4. writes ``<out>/aircraft/<name>/aircraft.toml`` when there is none: the
   limits derived from the aircraft's own data (the stall angle of attack from
   its lift curve, the structural load factors given with ``--nz-max`` /
   ``--nz-min``, the never-exceed speed given with ``--vne`` or else a
   placeholder) and a list of the values to review;
5. flies the validation manoeuvres (:mod:`testbed.envelope.validation`) and
   stores the measured model errors from which the filter's robustness margins
   are computed; prints the error per grid point;
6. with ``--campaign``, writes ``<out>/campaigns/<name>_protected.toml``: a
   protected pull, push and rolling pull at the aircraft's reference condition.

``<out>`` defaults to the current folder, never the installed package.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import sysconfig
import tempfile
from pathlib import Path

import numpy as np

from testbed.core.errors import ConfigurationError

DEFAULT_KCAS = (250.0, 400.0, 550.0)
DEFAULT_ALT = (5000.0, 15000.0, 30000.0)


def _float_list(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _parse_grid(items: list[str] | None) -> dict[str, list[float]]:
    grid = {"kcas": list(DEFAULT_KCAS), "altitude": list(DEFAULT_ALT)}
    for item in items or []:
        key, sep, vals = item.partition("=")
        key = {"alt": "altitude", "h": "altitude", "vc": "kcas", "speed": "kcas"}.get(key.strip(), key.strip())
        if not sep or key not in grid:
            raise ConfigurationError(f"--grid {item!r}: expected kcas=V1,V2,... or altitude=H1,H2,...")
        grid[key] = _float_list(vals)
        if not grid[key]:
            raise ConfigurationError(f"--grid {item!r}: no values")
    return grid


def _refuse_site_packages(out: Path) -> None:
    import testbed

    pkg = Path(testbed.__file__).resolve().parent
    paths = sysconfig.get_paths()
    for forbidden in {Path(paths["purelib"]).resolve(), Path(paths["platlib"]).resolve(), pkg}:
        if out == forbidden or forbidden in out.parents:
            raise ConfigurationError(f"--out {out}: refusing to write into an installed package ({forbidden}); give "
                                     "a folder of your own (the default is the current folder)")


def trim_grid(aircraft: str, aircraft_path, properties: dict, grid: dict, progress=print) -> list[dict]:
    """Longitudinal trims over ``grid``, one fresh JSBSim instance per point.

    Parameters
    ----------
    aircraft : str
        A JSBSim model or a folder of ``aircraft_path``'s ``aircraft/``.
    aircraft_path : str or pathlib.Path or None
        The folder holding ``aircraft/``; None for the testbed data root.
    properties : dict
        Constant property writes of the configuration.
    grid : dict
        ``{"kcas": [...], "altitude": [...]}``: calibrated airspeeds [kt] and altitudes [ft].
    progress : callable or None, optional
        ``progress(text)`` for a status line per point; None for none.

    Returns
    -------
    list of dict
        One dict per point: ``kcas`` [kt], ``altitude`` [ft], ``mach``, ``trimmed``, and for a trimmed point
        ``alpha_deg`` [deg], ``throttle`` and ``pitch_trim`` [normalized], ``elevator_rad`` [rad], ``weight`` [lbf]
        and ``qbar_psf`` [psf].
    """
    import jsbsim

    from testbed.envelope.aero import open_fdm, quiet

    out = []
    with tempfile.TemporaryDirectory(prefix="testbed-trim-") as wd, quiet():
        for h in grid["altitude"]:
            for v in grid["kcas"]:
                fdm, _, _ = open_fdm(aircraft, aircraft_path, properties, wd)
                fdm["ic/h-sl-ft"] = h
                fdm["ic/vc-kts"] = v
                fdm["propulsion/set-running"] = -1
                fdm.run_ic()
                row = {"kcas": float(v), "altitude": float(h), "mach": float(fdm["ic/mach"])}
                try:
                    fdm["simulation/do_simple_trim"] = 0
                    row.update(trimmed=True, alpha_deg=float(fdm["aero/alpha-deg"]),
                               throttle=float(fdm["fcs/throttle-cmd-norm"]),
                               pitch_trim=float(fdm["fcs/pitch-trim-cmd-norm"]),
                               elevator_rad=float(fdm["fcs/elevator-pos-rad"]),
                               weight=float(fdm["inertia/weight-lbs"]), qbar_psf=float(fdm["aero/qbar-psf"]))
                except jsbsim.TrimFailureError:
                    row.update(trimmed=False)
                del fdm
                out.append(row)
                if progress:
                    progress(f"  trim {v:.0f} KCAS / {h:.0f} ft: " + (
                        f"alpha {row['alpha_deg']:.2f} deg, Mach {row['mach']:.2f}, throttle {row['throttle']:.2f}"
                        if row["trimmed"] else "no trim"))
    return out


def mach_nodes(trims: list[dict], step: float, breakpoints=()) -> tuple[float, ...]:
    """Mach nodes covering the trimmed points with margin.

    The ends (0.05 below the slowest trimmed point, at least 0.05, and 0.08 above the fastest), the model's own
    table breakpoints inside (the interpolation is then exact at the tables' kinks), and fill-in nodes at most
    ``step`` apart.

    Parameters
    ----------
    trims : list of dict
        The trim grid's points (:func:`trim_grid`); all points count when none trimmed.
    step : float
        The largest spacing of the nodes [Mach].
    breakpoints : sequence of float, optional
        The Mach breakpoints of the model's tables.

    Returns
    -------
    tuple of float
        The nodes, ascending, rounded to 4 decimals.
    """
    ms = [t["mach"] for t in trims if t.get("trimmed")] or [t["mach"] for t in trims]
    lo, hi = max(0.05, min(ms) - 0.05), max(ms) + 0.08
    nodes = sorted({lo, hi} | {float(b) for b in breakpoints if lo + 0.01 < b < hi - 0.01})
    out = [nodes[0]]
    for b in nodes[1:]:
        n = max(1, int(math.ceil((b - out[-1]) / step - 1e-9)))
        out += [out[-1] + (b - out[-1]) * k / n for k in range(1, n + 1)]
    return tuple(float(m) for m in np.round(out, 4))


def main(argv: list[str] | None = None) -> int:
    """``testbed design-models AIRCRAFT [options]``: parse the command line and run (see the module docstring).

    Parameters
    ----------
    argv : list of str, optional
        The command-line arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status: 0, or 2 on bad input.
    """
    p = argparse.ArgumentParser(prog="testbed design-models", description=__doc__.splitlines()[0])
    p.add_argument("aircraft", help="a JSBSim model of the jsbsim package or a folder of --aircraft-path/aircraft/")
    p.add_argument("--out", default=".", help="folder receiving aircraft/<name>/ (and campaigns/); default: here")
    p.add_argument("--aircraft-path", default=None, help="folder holding aircraft/<name>/ of a user aircraft")
    p.add_argument("--design", default="default", help="name of the design ([envelope.<design>]); default 'default'")
    p.add_argument("--property", "-p", action="append", default=[], metavar="PROP=VALUE",
                   help="constant property of the configuration, e.g. fcs/fbw-override=1")
    p.add_argument("--grid", action="append", metavar="kcas=V,..|altitude=H,..",
                   help=f"trim grid (default kcas={','.join(f'{v:g}' for v in DEFAULT_KCAS)}, "
                        f"altitude={','.join(f'{v:g}' for v in DEFAULT_ALT)})")
    p.add_argument("--alpha-range", type=_float_list, default=None, metavar="LO,HI",
                   help="fitted alpha interval [deg] (default: the limits -5 / +8 deg, within the model's tables)")
    p.add_argument("--nz-max", type=float, default=None, help="structural positive load factor [g] (limits file)")
    p.add_argument("--nz-min", type=float, default=None, help="structural negative load factor [g] (limits file)")
    p.add_argument("--vne", type=float, default=None, help="never-exceed speed [KCAS] (limits file)")
    p.add_argument("--mach-step", type=float, default=0.08, help="largest spacing of the Mach nodes")
    p.add_argument("--degree", type=int, default=10, help="Chebyshev degree in alpha")
    p.add_argument("--alpha-step", type=float, default=1.0, help="probe spacing in alpha [deg]")
    p.add_argument("--aero-from", default=None, metavar="DESIGN",
                   help="take the measured aerodynamics of an existing design of the same file (e.g. the one "
                        "measured with the FCS bypassed) instead of measuring them again")
    p.add_argument("--fcs-command", default=None, metavar="PROP",
                   help="the aircraft's own flight-control laws stay engaged and the filter sits on the stick: "
                        "linearize the FCS's surface command PROP (F-16: fcs/pitch-scheduler) over the grid")
    p.add_argument("--fcs-aileron", default=None, metavar="PROP",
                   help="with --fcs-command: the normalized aileron position that the FCS's roll law sets "
                        "(F-16: fcs/left-aileron-pos-norm), read instead of the lateral stick")
    p.add_argument("--no-validation", action="store_true", help="skip the validation runs (no measured margins)")
    p.add_argument("--campaign", action="store_true", help="also write campaigns/<name>_protected.toml")
    p.add_argument("--campaign-only", action="store_true",
                   help="only (re)write campaigns/<name>_protected.toml from the design already in --out")
    p.add_argument("--linear", action="store_true",
                   help="regenerate the older linear [pitch.*] designs instead (f16, c172x)")
    args = p.parse_args(argv)
    if args.linear:
        from testbed.envelope.design import main as linear_main

        return linear_main([args.aircraft])
    try:
        return run(args)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _write_campaign(name: str, args, out: Path, data, ed) -> Path:
    """Write campaigns/<name>_protected.toml, run it once to measure the unprotected aircraft, write it again."""
    import tempfile

    from testbed.envelope.campaigns import calibrate, protected_campaign

    cpath = out / "campaigns" / f"{name}_protected.toml"
    cpath.parent.mkdir(parents=True, exist_ok=True)
    kw = dict(aircraft_path=Path(".."), aero=ed.aero)
    cpath.write_text(protected_campaign(name, args.design, data, ed.trims, ed.properties, **kw))
    print(f"{name}: calibration run of {cpath.name} (what the unprotected aircraft does is measured, then stated)")
    with tempfile.TemporaryDirectory(prefix="testbed-calib-") as wd:
        expected, measured, problems = calibrate(cpath, Path(wd))
    cpath.write_text(protected_campaign(name, args.design, data, ed.trims, ed.properties, expected=expected,
                                        measured=measured, **kw))
    print(f"wrote {cpath}")
    for p_ in problems:
        print(f"  NOT PASSED: {p_}")
    return cpath


def _props(items: list[str]) -> dict[str, float]:
    out = {}
    for it in items:
        k, sep, v = it.partition("=")
        if not sep:
            raise ConfigurationError(f"--property {it!r}: expected PROP=VALUE")
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise ConfigurationError(f"--property {it!r}: the value must be a number") from None
    return out


def run(args) -> int:
    """Trim, measure, write the design (and limits, validation, campaign) for the parsed arguments of :func:`main`.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit status (0).

    Raises
    ------
    ConfigurationError
        On bad input (an output folder inside an installed package, a grid that does not trim, ...).
    """
    from testbed.blocks.aircraft_data import PROJECT_ROOT, load_aircraft_data
    from testbed.envelope import limits as lim
    from testbed.envelope.aero import identify_aero
    from testbed.envelope.design import EnvelopeDesign, design_file, write_envelope_design

    out = Path(args.out).expanduser().resolve()
    _refuse_site_packages(out)
    name = args.aircraft
    grid = _parse_grid(args.grid)
    # where the aircraft's own folder is (user folder, the output folder, the project), if anywhere
    src = None
    for root in ([Path(args.aircraft_path).expanduser().resolve()] if args.aircraft_path else []) + [out, PROJECT_ROOT]:
        if (root / "aircraft" / name).is_dir():
            src = root
            break
    data = load_aircraft_data(name, src) if src is not None else None
    props = dict(data.properties) if data is not None else {}
    props.update(_props(args.property))
    ac_out = out / "aircraft" / name
    ac_out.mkdir(parents=True, exist_ok=True)
    if src is not None and src != out:
        # the aircraft's own files (a variant's XML, its aircraft.toml) travel with the design
        for f in (src / "aircraft" / name).iterdir():
            if f.is_file() and not (ac_out / f.name).exists() and f.name != "design_models.toml":
                shutil.copy2(f, ac_out / f.name)
    root = out if (ac_out / f"{name}.xml").is_file() or (ac_out / "aircraft.toml").is_file() else src
    if args.campaign_only:
        from testbed.envelope.design import load_envelope_design

        ed = load_envelope_design(name, args.design, out)
        _write_campaign(name, args, out, load_aircraft_data(name, out), ed)
        return 0
    print(f"{name}: trimming over {len(grid['kcas'])} x {len(grid['altitude'])} points")
    trims = trim_grid(name, root, props, grid)
    if not any(t.get("trimmed") for t in trims):
        raise ConfigurationError(f"aircraft {name!r}: no point of the grid trims; choose another --grid")
    from testbed.envelope.aero import mach_breakpoints

    xml = lim.model_xml(name, root)
    nodes = mach_nodes(trims, args.mach_step, mach_breakpoints(xml) if xml is not None else ())
    existing = load_aircraft_data(name, out) if (ac_out / "aircraft.toml").is_file() else None
    known = dict(existing.limits) if existing is not None else {}
    if args.alpha_range:
        a_lo, a_hi = (math.radians(v) for v in args.alpha_range)
    else:
        a_lo = math.radians((known["alpha_min"].value if "alpha_min" in known else -10.0) - 5.0)
        a_hi = math.radians((known["alpha_max"].value if "alpha_max" in known else 40.0) + 8.0)
    h_ref = float(np.median([t["altitude"] for t in trims if t.get("trimmed")]))
    if args.aero_from:
        from testbed.envelope.design import load_envelope_design

        base = load_envelope_design(name, args.aero_from, out)
        aero = base.aero
        print(f"{name}: aerodynamics of design {args.aero_from!r} ({base.path})")
    else:
        print(f"{name}: measuring the aerodynamics at Mach {', '.join(f'{m:g}' for m in nodes)} (h {h_ref:.0f} ft)")
        aero = identify_aero(name, aircraft_path=root, properties=props, mach=nodes, h_ref=h_ref,
                             alpha_range=(a_lo, a_hi), alpha_step_deg=args.alpha_step, degree=args.degree,
                             progress=print)
    if args.fcs_command:
        from dataclasses import replace

        from testbed.envelope.aero import identify_fcs

        print(f"{name}: linearizing the FCS's {args.fcs_command} over the grid")
        fcs = identify_fcs(name, aircraft_path=root, properties=props, command=args.fcs_command,
                           kcas=grid["kcas"], altitudes=grid["altitude"], aileron=args.fcs_aileron, progress=print)
        aero = replace(aero, fcs=fcs, properties=dict(props))
    stall = lim.stall_point(aero)
    print(f"{name}: lift curve CLmax {stall['cl_max']:.2f} at alpha {stall['alpha_deg']:.1f} deg "
          f"(Mach {stall['mach']:.2f}); fit RMS " + ", ".join(f"{k} {v:.4f}" for k, v in aero.fit_rms.items()))
    review: list[str] = []
    if existing is None:
        text, review = lim.derived_aircraft_toml(name, aero, trims, props, nz_max=args.nz_max, nz_min=args.nz_min,
                                                 vne=args.vne, xml=xml)
        (ac_out / "aircraft.toml").write_text(text)
        print(f"wrote {ac_out / 'aircraft.toml'} (limits derived from the aircraft's data)")
        existing = load_aircraft_data(name, out)
    notes = {"cl_max": round(stall["cl_max"], 4), "alpha_stall_deg": round(stall["alpha_deg"], 2),
             "grid_kcas": grid["kcas"], "grid_altitude": grid["altitude"]}
    ed = EnvelopeDesign(aircraft=name, name=args.design, properties=props, aero=aero, trims=trims, notes=notes)
    path = design_file(name, out)
    ed.path = write_envelope_design(path, ed)
    print(f"wrote {path}")
    if not args.no_validation:
        from testbed.envelope.validation import error_table, run_validation

        limits = {k: v.value for k, v in existing.limits.items()}
        vpath = ac_out / f"envelope_validation_{args.design}.csv.gz"
        pts = [t for t in trims if t.get("trimmed")]
        print(f"{name}: validation manoeuvres at {len(pts)} points")
        run_validation(ed, aircraft_path=out, points=pts, limits=limits, out=vpath, progress=print)
        ed.validation = vpath
        write_envelope_design(path, ed)
        print("model error per grid point, averaged over 0.25 s (RMS / 99th percentile): alpha' [rad/s], "
              "q' [rad/s^2], V' [ft/s^2]")
        for row in error_table(vpath):
            print(f"  {row['kcas']:5.0f} KCAS {row['altitude']:6.0f} ft ({row['samples']:4d} samples): "
                  f"alpha' {row['alpha_rms']:.3f}/{row['alpha_p99']:.3f}  q' {row['q_rms']:.3f}/{row['q_p99']:.3f}  "
                  f"V' {row['V_rms']:.2f}/{row['V_p99']:.2f}")
        print(f"wrote {vpath}")
    if args.campaign:
        _write_campaign(name, args, out, existing, ed)
    if review:
        print("review these values of aircraft.toml before relying on them:")
        for r in review:
            print(f"  - {r}")
    return 0
