"""Measured model error of an envelope design: protected JSBSim runs over the trim grid.

The robustness margins of :mod:`testbed.envelope.nonlinear` come from here.  At
each trimmed point of the design's grid the aircraft is flown (JSBSim, the
design's configuration) through held full-aft, held full-forward and rolling
pulls with the protection on (margins zero, limits of the aircraft), so that
the samples lie where the filter acts: near the limits, at the speeds and
altitudes of the grid, with the actuator and the FCS doing what they do.  At
every other step the states, the measured parameters, the applied command and
JSBSim's own state derivatives are written to a CSV file next to the design
(``envelope_validation_<design>.csv``):

* ``alpha' = (u w' - w u') / (u^2 + w^2)``, ``V' = (u u' + v v' + w w') / V``
  from ``velocities/[uvw]-fps`` and ``accelerations/[uvw]dot-ft_sec2``;
* ``q'`` = ``accelerations/qdot-rad_sec2``, ``theta'`` =
  ``velocities/thetadot-rad_sec``, ``h'`` = ``velocities/h-dot-fps``;
* ``phi'`` = ``velocities/phidot-rad_sec``, ``p'`` = ``accelerations/pdot-rad_sec2``.

The error of the design model, ``e = dx - f(x, p) - g(x, p) u`` (pitch and
roll models), is averaged over ``window`` seconds within each run (the
actuator's lag makes the model's pitch acceleration wrong by up to a few
rad/s^2 for a tenth of a second after each command step: a transient that a
constant margin would turn into a permanent loss of alpha, and that the
campaigns' tolerances absorb) and stored, with the states and parameters, at
``rate_out`` Hz in ``envelope_validation_<design>.csv.gz`` (columns ``run``,
``t``, ``kcas0``, ``alt0``, ``x.<state>``, ``p.<param>``, ``u``, ``u_roll``,
``e.<state>``).  :func:`error_table` summarizes it per grid point, and the
filter computes its margins from the samples with its own gains.
"""

from __future__ import annotations

import csv
import gzip
import math
from pathlib import Path

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.envelope.model import ROLL_PARAMS, ROLL_STATES, pitch_params, pitch_states

_DERIV = ("velocities/u-fps", "velocities/v-fps", "velocities/w-fps", "accelerations/udot-ft_sec2",
          "accelerations/vdot-ft_sec2", "accelerations/wdot-ft_sec2", "accelerations/qdot-rad_sec2",
          "velocities/thetadot-rad_sec", "velocities/h-dot-fps", "velocities/phidot-rad_sec",
          "accelerations/pdot-rad_sec2")

#: the manoeuvres of a validation point: (name, pitch stick, roll stick) held from t = 1 s
MANOEUVRES = (("pull", -1.0, 0.0), ("push", 1.0, 0.0), ("rolling_pull", -1.0, 0.6))


def _props(design) -> list[str]:
    names = {v[0] for v in pitch_states(design.aero).values()} | {v[0] for v in pitch_params(design.aero).values()}
    names |= {v[0] for v in ROLL_STATES.values()} | {v[0] for v in ROLL_PARAMS.values()}
    return sorted(names | set(_DERIV))


def derivatives(r, prefix: str) -> dict[str, np.ndarray]:
    """JSBSim's state derivatives from a recorded result (see the module docstring for the formulas).

    Parameters
    ----------
    r : SimulationResult
        A recorded run with the JSBSim properties of the velocities and accelerations.
    prefix : str
        The prefix of the columns (``"plane."``).

    Returns
    -------
    dict of str to numpy.ndarray
        Each of shape (n,): ``alpha`` [rad/s], ``q`` [rad/s^2], ``V`` [ft/s^2], ``theta`` [rad/s], ``h`` [ft/s],
        ``phi`` [rad/s], ``p`` [rad/s^2].
    """
    def c(p):
        return np.asarray(r[prefix + p], float)
    u, v, w = c("velocities/u-fps"), c("velocities/v-fps"), c("velocities/w-fps")
    ud, vd, wd = c("accelerations/udot-ft_sec2"), c("accelerations/vdot-ft_sec2"), c("accelerations/wdot-ft_sec2")
    V = np.sqrt(u * u + v * v + w * w)
    return {"alpha": (u * wd - w * ud) / np.maximum(u * u + w * w, 1e-9), "q": c("accelerations/qdot-rad_sec2"),
            "V": (u * ud + v * vd + w * wd) / np.maximum(V, 1e-9), "theta": c("velocities/thetadot-rad_sec"),
            "h": c("velocities/h-dot-fps"), "phi": c("velocities/phidot-rad_sec"),
            "p": c("accelerations/pdot-rad_sec2")}


def _model_errors(design):
    """``(fn_pitch, fn_roll)``: casadi Functions (x, p_ports, u) -> f + g u of the two design models."""
    import casadi as ca

    from testbed.envelope.model import pitch_model, roll_model

    out = []
    for build in (pitch_model, roll_model):
        m, _ = build(design.aero)
        u = ca.SX.sym("u", m.m)
        pp = ca.vertcat(*[m.p[i] for i in m.port_params])
        out.append((m, ca.Function("f", [m.x, pp, u], [m.resolve(m.f + ca.mtimes(m.g, u))])))
    return out


def _smooth(e: np.ndarray, w: int) -> np.ndarray:
    if w <= 1 or e.size < w:
        return e
    return np.convolve(e, np.ones(w) / w, mode="same")


def run_validation(design, *, aircraft_path, points: list[dict], limits: dict, out: Path, duration: float = 15.0,
                   rate_hz: float = 60.0, rate_out: float = 10.0, window: float = 0.25, floor_ft: float = 1500.0,
                   progress=None) -> Path:
    """Fly the validation manoeuvres at ``points`` and write the samples CSV ``out``.

    Parameters
    ----------
    design : EnvelopeDesign
        The design (written to its file already: the protection reads it from there).
    aircraft_path : str or pathlib.Path
        The folder holding ``aircraft/<aircraft>/``.
    points : list of dict
        Trim points with ``kcas`` [kt], ``altitude`` [ft].
    limits : dict
        Limit values the protection holds during the runs (``alpha_max``/``alpha_min`` [deg],
        ``nz_max``/``nz_min`` [g]; other keys are ignored and an altitude floor is added).
    out : pathlib.Path
        The samples file (gzip-compressed CSV); its folder is created.
    duration : float
        Length of each run [s].
    rate_hz : float
        Rate of the simulation [Hz].
    rate_out : float
        Rate of the stored samples [Hz].
    window : float
        Moving-average window of the errors [s].
    floor_ft : float
        Altitude floor held below each point (``altitude - 4000`` ft, at least this).
    progress : callable, optional
        ``progress(text)`` for a status line per run.

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    ConfigurationError
        When no run produced samples.
    """
    from testbed.blocks.jsbsim_block import JSBSimBlock
    from testbed.blocks.sources import Step
    from testbed.core import Diagram, Simulator
    from testbed.envelope.nonlinear import EnvelopeProtection

    pitch_limits = {k: v for k, v in limits.items() if k in ("alpha_max", "alpha_min", "nz_max", "nz_min")}
    props = _props(design)
    pitch_table = pitch_params(design.aero)
    pitch_st = pitch_states(design.aero)
    models = _model_errors(design)
    rows: list[list[float]] = []
    header = None
    run_id = 0
    for pt in points:
        floor = max(floor_ft, float(pt["altitude"]) - 4000.0)
        lim = dict(pitch_limits, altitude_min=floor)
        prot = EnvelopeProtection("prot", design.aircraft, design.name, lim, margins="none",
                                  aircraft_path=aircraft_path, design_path=design.path)
        for man, pitch, roll in MANOEUVRES:
            run_id += 1
            try:
                plane = JSBSimBlock("plane", design.aircraft, inputs=["fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm"],
                                    outputs=props, ic={"ic/h-sl-ft": float(pt["altitude"]),
                                                       "ic/vc-kts": float(pt["kcas"])},
                                    trim="longitudinal", properties=design.properties, aircraft_path=aircraft_path)
            except ConfigurationError:
                continue  # a point that does not trim is recorded as such in the design; nothing to fly
            d = Diagram([plane, prot, Step("stick", time=1.0, amplitude=pitch), Step("roll", time=1.0, amplitude=roll)])
            for port, prop in prot.jsbsim_ports.items():
                d.connect(f"plane.{prop}", f"prot.{port}")
            d.connect("stick.y", "prot.elevator_nom")
            d.connect("prot.elevator", "plane.fcs/elevator-cmd-norm")
            d.connect("roll.y", "plane.fcs/aileron-cmd-norm")
            try:
                r = Simulator(d, 1.0 / rate_hz).run(duration)
            except Exception as exc:  # noqa: BLE001 - a run that crashed yields what it recorded
                r = getattr(exc, "result", None)
                if r is None:
                    continue
            dx = derivatives(r, "plane.")
            if "de" in pitch_st:  # the surface's rate, by central differences
                dx["de"] = np.gradient(np.asarray(r[f"plane.{pitch_st['de'][0]}"], float), np.asarray(r.time))
            n = len(r.time)
            col = {prop: np.asarray(r[f"plane.{prop}"]) for prop in props if f"plane.{prop}" in r.columns}
            u = np.asarray(r["prot.elevator"])[:n]
            u_roll = np.asarray(r["roll.y"])[:n]
            # an FCS design's stick parameter is the filter's command of the step before (what the FCS's
            # measured output was computed from; testbed.envelope.nonlinear feeds it back the same way)
            prev_u = np.concatenate([[0.0], u[:-1]])
            alpha = col["aero/alpha-rad"][:n]
            w = max(1, int(round(window * rate_hz)))
            errs = {}
            for (m, fn), uu in zip(models, (u, u_roll)):
                X = np.stack([col[prop][:n] for prop, _ in (pitch_st if m.n >= 5 else ROLL_STATES).values()], 1)
                pn = [m.param_names[i] for i in m.port_params]
                table = pitch_table if m.n >= 5 else ROLL_PARAMS
                P = np.stack([col[table[k][0]][:n] if k != "stick" else prev_u for k in pn], 1)
                F = np.array(fn.map(n)(X.T, P.T, uu.reshape(1, n))).T
                for i, s in enumerate(m.state_names):
                    errs[s] = _smooth(np.asarray(dx[s])[:n] - F[:, i], w)
            k = np.arange(0, n, max(1, int(round(rate_hz / rate_out))))
            keep = k[(alpha[k] > design.aero.alpha_lo) & (alpha[k] < design.aero.alpha_hi)]  # inside the data
            cols = {"run": np.full(keep.size, run_id), "t": np.asarray(r.time)[keep],
                    "kcas0": np.full(keep.size, float(pt["kcas"])), "alt0": np.full(keep.size, float(pt["altitude"]))}
            for s, (prop, _) in {**pitch_st, **ROLL_STATES}.items():
                cols[f"x.{s}"] = col[prop][keep]
            for s, (prop, *_rest) in {**pitch_table, **ROLL_PARAMS}.items():
                cols.setdefault(f"p.{s}", (prev_u if s == "stick" else col[prop])[keep])
            cols["u"] = u[keep]
            cols["u_roll"] = u_roll[keep]
            for s, e in errs.items():
                cols[f"e.{s}"] = e[keep]
            if header is None:
                header = list(cols)
            rows += [list(vals) for vals in zip(*(cols[h] for h in header))]
            if progress:
                progress(f"  validation {pt['kcas']:.0f} KCAS / {pt['altitude']:.0f} ft {man}: {keep.size} samples")
    if not rows:
        raise ConfigurationError(f"validation of {design.aircraft}/{design.name}: no run produced samples")
    out.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(out, "wt", newline="", compresslevel=9) as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for row in rows:
            w.writerow([f"{v:.7g}" for v in row])
    return out


def read_samples(path: Path) -> dict[str, np.ndarray]:
    """The columns of a validation samples file (``.csv`` or ``.csv.gz``).

    Parameters
    ----------
    path : pathlib.Path
        The samples file (:func:`run_validation`).

    Returns
    -------
    dict of str to numpy.ndarray
        Column -> values, each of shape (n,) (the units those of the module docstring).

    Raises
    ------
    ConfigurationError
        When the file has no samples.
    """
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ConfigurationError(f"validation samples {path} are empty")
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def error_table(samples_path: Path, states=("alpha", "q", "V")) -> list[dict]:
    """Per grid point: RMS and 99th percentile of the (averaged) model error of each state derivative.

    Parameters
    ----------
    samples_path : pathlib.Path
        The samples file (:func:`run_validation`).
    states : sequence of str, optional
        The states whose errors are summarized (columns ``e.<state>``).

    Returns
    -------
    list of dict
        Per grid point ``kcas`` [kt], ``altitude`` [ft], ``samples``, and ``<state>_rms``, ``<state>_p99`` in the
        unit of the state's derivative (alpha' [rad/s], q' [rad/s^2], V' [ft/s^2]).
    """
    cols = read_samples(samples_path)
    out = []
    for key in sorted({(a, b) for a, b in zip(cols["kcas0"], cols["alt0"])}):
        sel = (cols["kcas0"] == key[0]) & (cols["alt0"] == key[1])
        row = {"kcas": key[0], "altitude": key[1], "samples": int(sel.sum())}
        for s in states:
            e = cols[f"e.{s}"][sel]
            row[f"{s}_rms"] = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
            row[f"{s}_p99"] = float(np.quantile(np.abs(e), 0.99)) if e.size else math.nan
        out.append(row)
    return out
