"""A first flight-envelope (limits) file derived from an aircraft's own data.

``testbed design-models`` writes ``aircraft/<name>/aircraft.toml`` for an
aircraft that has none.  Every limit states its source; the ones that are not
measured on the model are marked "REVIEW" and listed on the console:

* ``alpha_max``: 2 deg below the stall, the angle of attack of the largest
  lift coefficient of the measured lift curve (lowest Mach node, elevator
  neutral) within the model's aerodynamic tables; when the curve does not
  peak inside the tables, 2 deg below their end (REVIEW);
* ``alpha_min``: 2 deg above the lowest tabulated angle of attack, at most
  -2 deg (JSBSim holds table ends flat, so beyond them nothing is physical);
* ``nz_max`` / ``nz_min``: the structural load factors given by the user
  (``--nz-max`` / ``--nz-min``); without them 2.5 / -1.0 g, the transport
  category values of 14 CFR 25.337 (REVIEW);
* ``airspeed_max``: the never-exceed speed given with ``--vne``, or one found
  in the model file (a ``vne`` element or property); without either, 1.1 x
  the fastest trimmed speed of the grid (REVIEW: a placeholder, not a limit);
* ``airspeed_min``: 1.3 x the 1-g stall speed ``sqrt(2 W / (rho0 S CLmax))``
  (equivalent airspeed, read as calibrated: the usual 30 % margin; REVIEW);
* ``bank_max``: 60 deg (normal-category steep turns; REVIEW).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

RHO0 = 0.0023768922
KT_FPS = 1.6878098571011957


def stall_point(aero) -> dict:
    """The largest lift coefficient of the measured lift curve (lowest Mach node, elevator neutral).

    The curve is sampled at 400 angles of attack over the part of the fitted interval the model's tables cover.

    Parameters
    ----------
    aero : AeroModel
        The measured aerodynamics.

    Returns
    -------
    dict
        ``alpha_deg`` [deg] and ``cl_max`` of the largest lift coefficient, ``mach`` of the curve, and ``peaked``:
        False when the largest value is at an end of the interval (no stall inside the tables).
    """
    m = float(aero.mach.min())
    lo, hi = aero.alpha_table
    lo, hi = max(lo, aero.alpha_lo), min(hi, aero.alpha_hi)
    a = np.linspace(lo, hi, 400)
    cl = np.asarray(aero.lift(a, m), float)
    k = int(np.argmax(cl))
    return {"alpha_deg": math.degrees(float(a[k])), "cl_max": float(cl[k]), "mach": m, "peaked": 0 < k < len(a) - 1}


def model_xml(name: str, root) -> Path | None:
    """The JSBSim model file of an aircraft.

    Parameters
    ----------
    name : str
        The aircraft (a folder with an ``aircraft.toml`` naming its JSBSim model, or a JSBSim model).
    root : str or pathlib.Path or None
        The folder holding ``aircraft/``; None for the testbed data root (the model then taken by its name).

    Returns
    -------
    pathlib.Path or None
        The model's XML file; None when it cannot be found.
    """
    from testbed.blocks.aircraft_data import PROJECT_ROOT, _resolve_paths, load_aircraft_data

    data = load_aircraft_data(name, root) if root is not None else None
    model = data.jsbsim_model if data is not None else name
    try:
        return _resolve_paths(model, Path(root) if root is not None else PROJECT_ROOT, name).xml
    except Exception:  # noqa: BLE001 - no model file: nothing to read
        return None


def vne_in_model(xml: Path | None) -> float | None:
    """A never-exceed speed stated in the model file, if any (a ``vne`` element or attribute).

    Parameters
    ----------
    xml : pathlib.Path or None
        The JSBSim model file.

    Returns
    -------
    float or None
        The speed [kt] as written; None when the file is missing, unreadable or states none.
    """
    if xml is None or not Path(xml).is_file():
        return None
    try:
        root = ET.parse(xml).getroot()
    except ET.ParseError:
        return None
    for el in root.iter():
        tag = el.tag.lower()
        if tag in ("vne", "vne-kts", "vne_kts") and (el.text or "").strip():
            try:
                return float(el.text)
            except ValueError:
                continue
        for k, v in el.attrib.items():
            if re.fullmatch(r"vne(-kts|_kts)?", k.lower()):
                try:
                    return float(v)
                except ValueError:
                    continue
    return None


def derived_aircraft_toml(name: str, aero, trims: list[dict], properties: dict, *, nz_max=None, nz_min=None,
                          vne=None, xml: Path | None = None) -> tuple[str, list[str]]:
    """The text of a first ``aircraft.toml`` and the list of values to review (see the module docstring).

    Parameters
    ----------
    name : str
        The aircraft.
    aero : AeroModel
        The measured aerodynamics (stall, tables' alpha range, weight [lbf], wing area [ft^2]).
    trims : list of dict
        The trim grid's points, each with ``trimmed``, ``altitude`` [ft] and ``kcas`` [kt]; the first trimmed
        point is the file's initial condition.
    properties : dict
        Constant property writes of the configuration.
    nz_max, nz_min : float, optional
        The structural load factor limits [g]; default 2.5 and -1.0 g (REVIEW).
    vne : float, optional
        The never-exceed speed [kt, calibrated]; default the model file's, else 1.1 x the fastest trimmed speed
        (REVIEW).
    xml : pathlib.Path, optional
        The JSBSim model file, searched for a never-exceed speed.

    Returns
    -------
    tuple
        ``(text, review)``: the file's text and one line per value that is not measured.
    """
    import jsbsim

    st = stall_point(aero)
    review: list[str] = []
    lo_t, hi_t = (math.degrees(v) for v in aero.alpha_table)
    if st["peaked"]:
        a_max = st["alpha_deg"] - 2.0
        a_src = (f"Measured lift curve of the model (JSBSim {jsbsim.__version__}, Mach {st['mach']:.2f}, elevator "
                 f"neutral): CLmax {st['cl_max']:.2f} at alpha {st['alpha_deg']:.1f} deg, the stall")
        a_why = "2 deg below the model's stall angle."
    else:
        a_max = min(hi_t, math.degrees(aero.alpha_hi)) - 2.0
        a_src = (f"REVIEW: the measured lift curve does not peak inside the model's tables (CL {st['cl_max']:.2f} at "
                 f"{st['alpha_deg']:.1f} deg); 2 deg below the end of the fitted range")
        a_why = "No stall in the data: the limit keeps the state inside the tabulated aerodynamics."
        review.append(f"alpha_max = {a_max:.1f} deg: the lift curve has no peak inside the tables")
    a_min = min(-2.0, lo_t + 2.0)
    if nz_max is None:
        nz_max_v, nz_src = 2.5, "REVIEW: not given (--nz-max); 2.5 g, the transport-category value of 14 CFR 25.337"
        review.append("nz_max = 2.5 g: give the structural limit with --nz-max")
    else:
        nz_max_v, nz_src = float(nz_max), "Given by the user (--nz-max)"
    if nz_min is None:
        nz_min_v, nzn_src = -1.0, "REVIEW: not given (--nz-min); -1.0 g, the transport-category value of 14 CFR 25.337"
        review.append("nz_min = -1.0 g: give the structural limit with --nz-min")
    else:
        nz_min_v, nzn_src = float(nz_min), "Given by the user (--nz-min)"
    found = vne_in_model(xml)
    if vne is not None:
        v_max, v_src = float(vne), "Given by the user (--vne)"
    elif found is not None:
        v_max, v_src = found, f"The model file's own never-exceed speed ({Path(xml).name})"
    else:
        fastest = max((t["kcas"] for t in trims if t.get("trimmed")), default=300.0)
        v_max = 1.1 * fastest
        v_src = (f"REVIEW: no never-exceed speed in the model or given (--vne); placeholder 1.1 x the fastest "
                 f"trimmed speed of the grid ({fastest:.0f} KCAS)")
        review.append(f"airspeed_max = {v_max:.0f} KCAS is a placeholder: give V_NE with --vne")
    W = aero.weight
    vs = math.sqrt(2.0 * W / (RHO0 * aero.S * max(st["cl_max"], 0.1))) / KT_FPS
    v_min = 1.3 * vs
    review.append(f"airspeed_min = {v_min:.0f} KCAS = 1.3 x the computed 1-g stall speed {vs:.0f} KEAS")
    review.append("bank_max = 60 deg (normal-category steep turns)")
    limits = [
        ("alpha_max", "aero/alpha-deg", "upper", a_max, "deg", a_src, a_why),
        ("alpha_min", "aero/alpha-deg", "lower", a_min, "deg",
         f"The model's aerodynamic tables start at alpha {lo_t:.1f} deg",
         "2 deg inside the tabulated data (JSBSim holds table ends flat)."),
        ("nz_max", "accelerations/Nz", "upper", nz_max_v, "g", nz_src, "Positive structural limit; Nz reads +1 level."),
        ("nz_min", "accelerations/Nz", "lower", nz_min_v, "g", nzn_src, "Negative structural limit."),
        ("airspeed_max", "velocities/vc-kts", "upper", v_max, "kt", v_src, "Calibrated airspeed."),
        ("airspeed_min", "velocities/vc-kts", "lower", v_min, "kt",
         f"REVIEW: 1.3 x the 1-g stall speed {vs:.0f} KEAS from CLmax {st['cl_max']:.2f}, weight {W:.0f} lbf, wing "
         f"area {aero.S:.0f} ft^2 (measured on the model)", "The usual 30 % margin over the stall."),
        ("bank_max", "attitude/phi-deg", "abs", 60.0, "deg", "REVIEW: normal-category steep turns (60 deg)",
         "A placeholder for a category the user confirms."),
    ]
    ref = next((t for t in trims if t.get("trimmed")), trims[0])
    lines = [f"# First flight envelope of {name!r}, derived by `testbed design-models` (testbed/envelope/limits.py)",
             "# from the aircraft's own data. Values marked REVIEW in their source are not measured: check them.",
             "schema = 1", "", "[aircraft]", f'name = "{name}"', f'jsbsim_model = "{name}"',
             f'description = "JSBSim model {name}, {aero.weight:.0f} lbf as loaded"', "",
             "[initial_conditions]", f'"ic/h-sl-ft" = {float(ref["altitude"])!r}',
             f'"ic/vc-kts" = {float(ref["kcas"])!r}', "", "[trim]", 'mode = "longitudinal"', ""]
    if properties:
        lines += ["[properties]"] + [f'"{k}" = {float(v)!r}' for k, v in properties.items()] + [""]
    lines += ["[controls.pitch]", 'property = "fcs/elevator-cmd-norm"', "range = [-1.0, 1.0]",
              'sign = "negative = stick aft = nose up"', "", "[controls.roll]", 'property = "fcs/aileron-cmd-norm"',
              "range = [-1.0, 1.0]", 'sign = "positive = roll right"', ""]
    for key, prop, bound, value, unit, source, why in limits:
        lines += [f"[limits.{key}]", f'property = "{prop}"', f'bound = "{bound}"', f"value = {round(value, 2)!r}",
                  f'unit = "{unit}"', f'source = "{_esc(source)}"', f'rationale = "{_esc(why)}"', ""]
    return "\n".join(lines), review


def _esc(s: str) -> str:
    return s.replace("\\", "\\\\").replace('"', '\\"')
