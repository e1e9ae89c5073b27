"""Campaign files generated for an aircraft's envelope protection (``testbed design-models --campaign``).

:func:`connections` lists the connections of a JSBSim block to an
:class:`~testbed.envelope.nonlinear.EnvelopeProtection` block (every state and
measured parameter from its JSBSim property), and :func:`protected_campaign`
writes a campaign: a held full-aft pull, a held full-forward push and a
rolling pull at the aircraft's reference condition, each with the protection
and with the protection bypassed (its unprotected twin, the ``[health]``
baseline), judged on the aircraft's limits with tolerances of 0.5 deg and
0.3 g.
"""

from __future__ import annotations

from pathlib import Path

from testbed.envelope.model import PITCH_PARAMS, PITCH_STATES, ROLL_PARAMS, ROLL_STATES, pitch_params, pitch_states


def jsbsim_outputs(axis: str = "pitch", aero=None) -> list[str]:
    """The JSBSim properties a protection block of ``axis`` reads.

    Parameters
    ----------
    axis : {"pitch", "roll"}, optional
        The protected axis.
    aero : AeroModel, optional
        The design's aerodynamic data: with an FCS engaged the pitch ports differ
        (:func:`~testbed.envelope.model.pitch_states`); default the ports of a directly commanded surface.

    Returns
    -------
    list of str
        The property names, sorted.
    """
    if axis == "roll":
        return sorted({v[0] for v in ROLL_STATES.values()} | {v[0] for v in ROLL_PARAMS.values()})
    params = pitch_params(aero) if aero is not None else PITCH_PARAMS
    states = pitch_states(aero) if aero is not None else PITCH_STATES
    return sorted({v[0] for v in states.values()} | {v[0] for v in params.values()})


def connections(plant: str, protection: str, axis: str = "pitch", command: str | None = None,
                nominal: str | None = None, aero=None) -> list[str]:
    """``"plant.<property> -> protection.<port>"`` for every input of the protection (and its command path).

    Parameters
    ----------
    plant : str
        The name of the JSBSim block.
    protection : str
        The name of the protection block.
    axis : {"pitch", "roll"}, optional
        The protected axis (the command is ``elevator`` or ``aileron``).
    command : str, optional
        The plant's property the protected command drives; default ``fcs/<elevator|aileron>-cmd-norm``.
    nominal : str, optional
        The output (``block.port``) of the pilot's command, connected to the protection's ``<u>_nom``.
    aero : AeroModel, optional
        The design's aerodynamic data, for the ports of a pitch protection with an FCS engaged.

    Returns
    -------
    list of str
        The connections, in campaign-file syntax.
    """
    states, params = (ROLL_STATES, ROLL_PARAMS) if axis == "roll" else \
        (pitch_states(aero), pitch_params(aero)) if aero is not None else (PITCH_STATES, PITCH_PARAMS)
    out = [f"{plant}.{prop} -> {protection}.{port}" for port, (prop, *_) in {**states, **params}.items()]
    u = "aileron" if axis == "roll" else "elevator"
    if nominal:
        out.append(f"{nominal} -> {protection}.{u}_nom")
    out.append(f"{protection}.{u} -> {plant}.{command or f'fcs/{u}-cmd-norm'}")
    return out


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, (int, float)):
        return repr(float(v))
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml(k)} = {_toml(x)}" for k, x in v.items()) + " }"
    return "[" + ", ".join(_toml(x) for x in v) + "]"


MANOEUVRES = (("pull", -1.0, 0.0), ("push", 1.0, 0.0), ("rolling_pull", -1.0, 0.6))
#: (criterion, kind, signal, limit name, tolerance)
CRITERIA = (("alpha_max", "max", "plane.aero/alpha-deg", "alpha_max", 0.5),
            ("alpha_min", "min", "plane.aero/alpha-deg", "alpha_min", 0.5),
            ("nz_max", "max", "plane.accelerations/Nz", "nz_max", 0.3),
            ("nz_min", "min", "plane.accelerations/Nz", "nz_min", 0.3),
            ("airspeed_max", "max", "plane.velocities/vc-kts", "airspeed_max", 0.0),
            ("airspeed_min", "min", "plane.velocities/vc-kts", "airspeed_min", 0.0),
            ("altitude_floor", "min", "plane.position/h-sl-ft", "altitude_min", 0.0))


def reference_condition(data, trims: list[dict]) -> dict:
    """The campaign's initial condition: the highest trimmed altitude of the grid, its middle trimmed speed.

    The highest altitude leaves room below for the floor, and the dive of an unprotected push stays airborne
    longest.

    Parameters
    ----------
    data : AircraftData
        The aircraft's data (unused: the condition comes from the trim grid).
    trims : list of dict
        The trim grid's points, each with ``trimmed`` (bool), ``altitude`` [ft] and ``kcas`` [kt].

    Returns
    -------
    dict of str to float
        ``{"ic/h-sl-ft": altitude [ft], "ic/vc-kts": calibrated airspeed [kt]}``.

    Raises
    ------
    ValueError
        When no point of the grid trimmed.
    """
    ok = [t for t in trims if t.get("trimmed")]
    if not ok:
        raise ValueError("no trimmed point")
    h = max(float(t["altitude"]) for t in ok)
    speeds = sorted(float(t["kcas"]) for t in ok if float(t["altitude"]) == h)
    return {"ic/h-sl-ft": h, "ic/vc-kts": speeds[len(speeds) // 2]}


def protected_campaign(name: str, design: str, data, trims: list[dict], properties: dict, *,
                       aircraft_path: Path = Path(".."), duration: float = 30.0, aero=None,
                       expected: dict | None = None, measured: dict | None = None) -> str:
    """The text of ``campaigns/<name>_protected.toml`` (see the module docstring).

    Parameters
    ----------
    name : str
        The aircraft.
    design : str
        The name of the envelope design the protection block loads.
    data : AircraftData
        The aircraft's data; its ``limits`` (alpha [deg], Nz [g], calibrated airspeed [kt]) are the criteria's.
    trims : list of dict
        The trim grid's points (see :func:`reference_condition`).
    properties : dict
        Constant property writes of the JSBSim block.
    aircraft_path : pathlib.Path, optional
        The folder holding ``aircraft/``, as written into the campaign (relative to the campaign file).
    duration : float, optional
        The length of each run [s].
    aero : AeroModel, optional
        The design's aerodynamic data (the ports of a pitch protection with an FCS engaged).
    expected : dict, optional
        ``(manoeuvre, criterion)`` of the UNPROTECTED runs -> ``"fail"`` (or ``"diverged"`` under the key
        ``(manoeuvre, "plausible")``), from a calibration run (:func:`calibrate`).
    measured : dict, optional
        ``(manoeuvre, bypass)`` -> the worst values measured there, written into the header.

    Returns
    -------
    str
        The campaign file's text.
    """
    lim = data.limits
    ic = reference_condition(data, trims)
    h0 = float(ic["ic/h-sl-ft"])
    floor = max(1000.0, round(h0 - 4000.0, -2))
    limits = {k: round(lim[k].value, 3) for k in ("alpha_max", "alpha_min", "nz_max", "nz_min", "airspeed_max",
                                                   "airspeed_min") if k in lim}
    limits["altitude_min"] = floor
    # the protection plans for 5 % above the minimum airspeed it is judged on: near the stall the airspeed
    # limit gives way to the (harder) alpha limit, and the speed then still bleeds a few knots (measured on
    # the c172p: 58.8 against 60.4 KCAS without the buffer)
    plan = dict(limits)
    if "airspeed_min" in plan:
        plan["airspeed_min"] = round(1.05 * plan["airspeed_min"], 2)
    ap = str(aircraft_path)
    conns = [c for c in connections("plane", "protection", nominal="stick.y", aero=aero) if "protection.stick" not in c]
    conns.append("roll.y -> plane.fcs/aileron-cmd-norm")
    outputs = sorted((set(jsbsim_outputs(aero=aero)) | {"aero/alpha-deg", "accelerations/Nz", "velocities/vc-kts",
                                                        "attitude/phi-deg", "attitude/theta-deg"})
                     - {"fcs/elevator-cmd-norm"})
    L = [f"# Envelope protection of the JSBSim {name!r}: generated by `testbed design-models {name} --campaign`",
         "# (testbed/envelope/campaigns.py) from its measured design model. A held full-aft pull, a held full-forward",
         f"# push and a rolling pull of {duration:g} s at {ic['ic/vc-kts']:g} KCAS / {h0:g} ft, each protected and",
         "# unprotected (the protection bypassed: its barriers are still recorded). Limits of",
         f"# aircraft/{name}/aircraft.toml, an altitude floor of {floor:.0f} ft; tolerances 0.5 deg and 0.3 g. The",
         "# protection plans for 5 % above the minimum airspeed (it gives way to the alpha limit near the stall).",
         "# The unprotected runs' expected failures were measured by the generator's own calibration run."]
    for (man, byp), vals in sorted((measured or {}).items()):
        L.append(f"#   {'unprotected' if byp else 'protected  '} {man:12s} " +
                 ", ".join(f"{k} {v:.2f}" for k, v in vals.items()))
    L += ["connections = ["] + [f'  "{c}",' for c in conns] + ["]", "",
          "[campaign]", f'name = "{name if name[:1].isalpha() else "jsbsim_" + name}_protected"',
          f'description = """{name}: protected pull, push and rolling pull against the unprotected aircraft; limits '
          f'of aircraft/{name}/aircraft.toml, altitude floor {floor:.0f} ft, tolerances 0.5 deg and 0.3 g."""',
          "seed = 1", "", "[simulation]", f"stop_time = {duration!r}", "rate_hz = 60", "",
          "[health]", 'baseline = { "protection.bypass" = true }', "",
          "[blocks.plane]", 'kind = "jsbsim"', f'aircraft = "{name}"', f'aircraft_path = "{ap}"',
          f"ic = {_toml(ic)}", 'trim = "longitudinal"']
    if properties:
        L.append(f"properties = {_toml(properties)}")
    L += ['inputs = ["fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm"]', f"outputs = {_toml(outputs)}",
          "stop_on_ground = false", "",
          "[blocks.stick]                      # pitch command: negative = aft = nose up", 'kind = "step"',
          "time = 1.0", "amplitude = -1.0", "",
          "[blocks.roll]                       # lateral stick: a doublet, 1 s each way (0 in the pull and the push)",
          'kind = "multistep"', "start = 1.0", "widths = [1.0, 1.0]", "amplitudes = [0.0, 0.0]", "",
          "[blocks.protection]", 'kind = "envelope_protection"', f'aircraft = "{name}"', f'aircraft_path = "{ap}"',
          f'design = "{design}"', f"limits = {_toml(plan)}", "",
          "[sweep.zip]", '"stick.amplitude" = [-1.0, 1.0, -1.0, -1.0, 1.0, -1.0]',
          '"roll.amplitudes" = [[0.0, 0.0], [0.0, 0.0], [0.6, -0.6], [0.0, 0.0], [0.0, 0.0], [0.6, -0.6]]',
          '"protection.bypass" = [false, false, false, true, true, true]', "",
          "[report]", 'colour_by = "protection.bypass"', ""]
    for cname, kind, sig, key, tol in CRITERIA:
        if key not in limits:
            continue
        L += ["[[criteria]]", f'name = "{cname}"', 'when = { "protection.bypass" = false }', f'kind = "{kind}"',
              f'signal = "{sig}"', f"limit = {limits[key]!r}"] + ([f"tolerance = {tol!r}"] if tol else []) + [""]
    # the unprotected twins: each limit stated as measured (expected to fail where it failed)
    for man, stick, roll in MANOEUVRES:
        when = (f'{{ "protection.bypass" = true, "stick.amplitude" = {stick!r}, '
                f'"roll.amplitudes" = [{roll!r}, {-roll!r}] }}')
        for cname, kind, sig, key, _ in CRITERIA:
            if key not in limits:
                continue
            fails = (expected or {}).get((man, cname)) == "fail"
            L += ["[[criteria]]", f'name = "unprotected_{man}_{cname}"', f"when = {when}", f'kind = "{kind}"',
                  f'signal = "{sig}"', f"limit = {limits[key]!r}"] + (['expect = "fail"'] if fails else []) + [""]
        if (expected or {}).get((man, "plausible")) == "diverged":
            L += ["[[criteria]]", f'name = "unprotected_{man}_diverges"', f"when = {when}", 'kind = "plausible"',
                  'expect = "fail"', ""]
    for mname, sig, meas in (("alpha_range_max", "plane.aero/alpha-deg", "max"),
                             ("alpha_range_min", "plane.aero/alpha-deg", "min"),
                             ("nz_peak", "plane.accelerations/Nz", "max"),
                             ("nz_trough", "plane.accelerations/Nz", "min"),
                             ("airspeed_low", "plane.velocities/vc-kts", "min"),
                             ("airspeed_high", "plane.velocities/vc-kts", "max"),
                             ("altitude_low", "plane.position/h-sl-ft", "min")):
        L += ["[[metrics]]", f'name = "{mname}"', f'signal = "{sig}"', f'measure = "{meas}"', ""]
    for title, sig, up, lo in (("Angle of attack [deg]", "plane.aero/alpha-deg", "alpha_max", "alpha_min"),
                               ("Load factor Nz [g]", "plane.accelerations/Nz", "nz_max", "nz_min"),
                               ("Calibrated airspeed [kt]", "plane.velocities/vc-kts", "airspeed_max", "airspeed_min"),
                               ("Altitude [ft]", "plane.position/h-sl-ft", None, "altitude_min")):
        L += ["[[report.plots]]", f'title = "{title}"', f'signals = ["{sig}"]']
        if up and up in limits:
            L.append(f"upper = [{limits[up]!r}]")
        if lo and lo in limits:
            L.append(f"lower = [{limits[lo]!r}]")
        L.append("")
    L += ["[[report.plots]]", 'title = "Pitch command: pilot (nominal) and filtered"',
          'signals = ["protection.elevator_nom", "protection.elevator"]', "overlay = true", ""]
    return "\n".join(L)


def calibrate(path: Path, workdir: Path) -> tuple[dict, dict, list[str]]:
    """Run a generated campaign once and return what it measured.

    Parameters
    ----------
    path : pathlib.Path
        The campaign file (:func:`protected_campaign`).
    workdir : pathlib.Path
        The results folder of the run (no report is written).

    Returns
    -------
    tuple
        ``(expected, measured, problems)``. ``expected``: which limit criteria the UNPROTECTED runs failed (and
        whether they diverged), to be stated as expected failures; ``measured``: the worst alpha [deg], Nz [g],
        airspeed [kt] and altitude [ft] per ``(manoeuvre, bypass)``; ``problems``: protected runs that did not pass
        (reported to the user, never hidden).
    """
    import csv

    from testbed.campaign.runner import run_campaign

    run_campaign(path, workdir, workers=2, report=False)
    with open(workdir / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    expected, measured, problems = {}, {}, []
    import json

    names = {(st, ro): man for man, st, ro in MANOEUVRES}
    for r in rows:
        man = names[(float(r["stick.amplitude"]), float(json.loads(r["roll.amplitudes"])[0]))]
        byp = r["protection.bypass"] == "true"
        measured[(man, byp)] = {k: float(r[k]) for k in ("alpha_range_max", "alpha_range_min", "nz_peak",
                                                         "nz_trough", "airspeed_low", "altitude_low") if r.get(k)}
        if not byp:
            if r["status"] != "passed":
                problems.append(f"protected {man}: {r['status']} ({r['message']})")
            continue
        for cname, *_ in CRITERIA:
            if r.get(f"unprotected_{man}_{cname}.passed") == "false":
                expected[(man, cname)] = "fail"
        if r["message"].startswith("diverged"):
            expected[(man, "plausible")] = "diverged"
        if r["status"] == "error":
            problems.append(f"unprotected {man}: error ({r['message']})")
    return expected, measured, problems
