"""Aerodynamic design data of a JSBSim aircraft, measured through JSBSim itself.

The envelope-protection design model (:mod:`testbed.envelope.model`) is the
rigid-body longitudinal (and roll) dynamics with the aircraft's own
aerodynamics.  Those are not re-implemented from the XML: JSBSim evaluates
them, here, on a grid of states, and the resulting coefficients are fitted by
smooth functions of the angle of attack.

Measurement (:class:`AeroProbe`).  The aircraft is placed at a state
``(h, V, alpha, q, p)`` through ``ic/*`` and ``run_ic()``; every model of
JSBSim (FCS, aerodynamics, propulsion) is evaluated there.  The flight-control
system has its own dynamics (actuator rate limits, lag filters, the F-16's
leading-edge flap schedule), which ``run_ic()`` does not settle; so the state
is re-imposed and one frame is run, ``settle_frames`` times, until every FCS
output has settled at that state.  The aerodynamic forces and moments are
then read in body axes (``forces/fb[xz]-aero-lbs``, ``moments/[lm]-aero-lbsft``,
about the centre of gravity) and made non-dimensional::

    CX = Fx / (qbar S),   CZ = Fz / (qbar S),   Cm = M / (qbar S c),   Cl = L / (qbar S b).

Model of the coefficients (what the design model evaluates):

* pitch, per Mach node, piecewise linear in the elevator surface position
  ``d`` [rad] between the probed positions ``d_j`` and linear in the
  non-dimensional pitch rate ``qh = q c / (2 V)``::

      C(alpha, d, qh, a) = sum_j w_j(d) P_j(alpha) + Pq(alpha) qh + Pa(alpha) a,   C in {CX, CZ, Cm},

  ``w_j`` the hat functions of the nodes ``d_j`` (several models tabulate
  the elevator effect piecewise linearly, which a polynomial in ``d`` would
  smear), and ``a`` the aileron command (probed at +-0.5; zero for most models);

* roll, linear in the aileron command ``a`` (normalized, the FCS's static
  map included) and in ``ph = p b / (2 V)``, the aileron's effect piecewise
  linear in the elevator position (the F-16's differential tail deflects as
  elevator +- aileron and saturates in a full pull)::

      Cl(alpha, a, ph, d) = sum_j w_j(d) La_j(alpha) a + Lp(alpha) ph;

each ``P(alpha)`` a Chebyshev series of degree ``degree`` on the fitted
interval ``[alpha_lo, alpha_hi]`` (alpha is clamped to it) plus one
smoothed step ``(1 + tanh((alpha - alpha_j) / w)) / 2`` per jump of the data
(a flap switched on a threshold of alpha: the F-16's leading-edge flap jumps
from 0 to 15 deg at alpha 5 deg; a global polynomial would ring around it), and the Mach
dependence piecewise linear between the Mach nodes (the measured Mach number
is a frozen parameter of the design model).  Side slip is taken as zero.

The elevator's static map (command -> surface position, with the pitch trim
at zero) is measured by a command sweep; it is piecewise linear (several
models deflect the elevator further up than down) and saturates where the
command no longer moves the surface.

Everything is stored in ``design_models.toml`` (:func:`aero_to_toml`,
:func:`aero_from_toml`) so a design is data that can be reviewed.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from testbed.core.errors import ConfigurationError

G_FPS2 = 32.174
_ALPHA_PROPS = {"aero/alpha-rad": 1.0, "aero/alpha-deg": math.pi / 180.0}

#: properties read at every probe (body axes; moments about the centre of gravity)
_READ = ("aero/alphadot-rad_sec", "forces/fbx-aero-lbs", "forces/fbz-aero-lbs", "moments/m-aero-lbsft",
         "moments/l-aero-lbsft",
         "aero/qbar-psf", "velocities/vt-fps", "aero/alpha-rad", "fcs/elevator-pos-rad", "forces/fbx-prop-lbs")


# --------------------------------------------------------------------------------------------------
# JSBSim set-up shared by the identification, the trim grid and the validation runs
# --------------------------------------------------------------------------------------------------
def open_fdm(aircraft: str, aircraft_path: str | Path | None, properties: dict | None, workdir: str,
             dt: float = 1.0 / 120.0):
    """A loaded FGFDMExec of ``aircraft`` (a wheel model or a folder of ``aircraft_path``) writing into ``workdir``.

    Output is disabled; the properties of the aircraft's ``aircraft.toml`` and then ``properties`` are written.

    Parameters
    ----------
    aircraft : str
        A JSBSim wheel model or a folder of ``aircraft_path``'s ``aircraft/``.
    aircraft_path : str or pathlib.Path or None
        The folder holding ``aircraft/``; None for the testbed data root (``aircraft_data.PROJECT_ROOT``).
    properties : dict or None
        Constant property writes, after those of the aircraft's ``aircraft.toml``.
    workdir : str
        JSBSim's output folder.
    dt : float, optional
        The integration step [s].

    Returns
    -------
    tuple
        ``(fdm, model_xml_path, aircraft_data)``: the loaded ``jsbsim.FGFDMExec``, the path of the model's XML and
        the aircraft's ``aircraft.toml`` data (None for a wheel model without one).

    Raises
    ------
    ConfigurationError
        When JSBSim cannot load the model.
    """
    import jsbsim

    from testbed.blocks.aircraft_data import JSBSIM_ROOT, PROJECT_ROOT, _resolve_paths, load_aircraft_data

    root = Path(aircraft_path).expanduser().resolve() if aircraft_path is not None else PROJECT_ROOT
    data = load_aircraft_data(aircraft, root)
    model = data.jsbsim_model if data is not None else aircraft
    paths = _resolve_paths(model, root, f"aircraft {aircraft!r}")
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_output_path(workdir)
    if paths.aircraft_dir != (JSBSIM_ROOT / "aircraft").resolve():
        fdm.set_aircraft_path(str(paths.aircraft_dir))
        fdm.set_engine_path(str(paths.engine_dir))
        fdm.set_systems_path(str(paths.systems_dir))
    if not fdm.load_model(paths.model):
        raise ConfigurationError(f"JSBSim could not load aircraft {aircraft!r} ({paths.xml})")
    fdm.disable_output()
    fdm.set_dt(dt)
    props = dict(data.properties) if data is not None else {}
    props.update(properties or {})
    for k, v in props.items():
        fdm[k] = float(v)
    return fdm, paths.xml, data


def quiet():
    """Context manager: JSBSim's console output of this thread is kept, not printed."""
    from contextlib import contextmanager

    from testbed.blocks.jsbsim_logging import thread_router

    @contextmanager
    def _q():
        router = thread_router()
        old, router.sink = router.sink, []
        try:
            yield router.sink
        finally:
            router.sink = old
    return _q()


def _table_breakpoints(xml_path: Path, props: dict[str, float]) -> list[list[float]]:
    """Breakpoints (scaled to rad) of every aerodynamic table indexed by one of ``props``; one list per table."""
    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError):
        return []
    aero = root.find("aerodynamics")
    if aero is None:
        return []
    out = []
    for table in aero.iter("table"):
        ivars = table.findall("independentVar")
        for iv in ivars:
            prop = (iv.text or "").strip()
            if prop not in props:
                continue
            lookup = iv.get("lookup", "row")
            data = table.find("tableData")
            if data is None or not (data.text or "").strip():
                continue
            lines = [ln.split() for ln in data.text.strip().splitlines() if ln.split()]
            try:
                if len(ivars) == 1:
                    bp = [float(ln[0]) for ln in lines]
                elif lookup == "row":
                    bp = [float(ln[0]) for ln in lines[1:]]
                elif lookup == "column":
                    bp = [float(v) for v in lines[0]]
                else:
                    continue
            except (ValueError, IndexError):
                continue
            out.append([b * props[prop] for b in bp])
    return out


def alpha_table_range(xml_path: Path) -> tuple[float, float] | None:
    """The angle-of-attack interval [rad] on which every aerodynamic table of the model has data.

    JSBSim holds a table's end values beyond its last breakpoint (it does not
    extrapolate), so outside this interval the aerodynamics are not physical.
    Tables with fewer than four alpha breakpoints (switches, small schedules)
    are ignored.

    Parameters
    ----------
    xml_path : pathlib.Path
        The aircraft's JSBSim model file.

    Returns
    -------
    tuple of float or None
        ``(low, high)`` [rad]; None when no table is indexed by alpha (or the file cannot be read).
    """
    tables = [bp for bp in _table_breakpoints(xml_path, _ALPHA_PROPS) if len(bp) >= 4]
    if not tables:
        return None
    lo, hi = max(min(bp) for bp in tables), min(max(bp) for bp in tables)
    return (lo, hi) if lo < hi else None


def mach_breakpoints(xml_path: Path) -> list[float]:
    """Mach numbers at which the model's aerodynamic tables have breakpoints.

    Parameters
    ----------
    xml_path : pathlib.Path
        The aircraft's JSBSim model file.

    Returns
    -------
    list of float
        The Mach breakpoints, ascending, without duplicates (may be empty).
    """
    return sorted({round(b, 6) for bp in _table_breakpoints(xml_path, {"velocities/mach": 1.0}) for b in bp})


def elevator_breakpoints(xml_path: Path) -> list[float]:
    """Elevator positions at which the model's aerodynamic tables have breakpoints.

    Tables indexed by ``fcs/elevator-pos-deg`` are converted to rad.

    Parameters
    ----------
    xml_path : pathlib.Path
        The aircraft's JSBSim model file.

    Returns
    -------
    list of float
        The elevator positions [rad], ascending, without duplicates (may be empty).
    """
    props = {"fcs/elevator-pos-rad": 1.0, "fcs/elevator-pos-deg": math.pi / 180.0}
    return sorted({round(b, 9) for bp in _table_breakpoints(xml_path, props) for b in bp})


def elevator_map(fdm, frames: int = 60, n: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """Static map pitch command -> elevator surface position, measured with the pitch trim at zero.

    The aircraft must be airborne and trimmed (the sweep runs the model for
    ``n * frames`` frames; only the FCS output is used).  The pitch trim is restored afterwards.

    Parameters
    ----------
    fdm : jsbsim.FGFDMExec
        The loaded, trimmed model.
    frames : int, optional
        Frames run per command before the surface position is read.
    n : int, optional
        Number of commands, evenly spaced over [-1, 1].

    Returns
    -------
    tuple of numpy.ndarray
        ``(commands, positions)``, each of shape (n,): ``fcs/elevator-cmd-norm`` [normalized] and
        ``fcs/elevator-pos-rad`` [rad].
    """
    trim = fdm["fcs/pitch-trim-cmd-norm"]
    fdm["fcs/pitch-trim-cmd-norm"] = 0.0
    cmds = np.linspace(-1.0, 1.0, n)
    pos = []
    for u in cmds:
        fdm["fcs/elevator-cmd-norm"] = float(u)
        for _ in range(frames):
            fdm.run()
        pos.append(float(fdm["fcs/elevator-pos-rad"]))
    fdm["fcs/pitch-trim-cmd-norm"] = trim
    return cmds, np.array(pos)


# --------------------------------------------------------------------------------------------------
# Probing aerodynamic forces at a given state
# --------------------------------------------------------------------------------------------------
class AeroProbe:
    """Aerodynamic forces of a JSBSim aircraft at a prescribed state (see the module docstring).

    Parameters
    ----------
    fdm : jsbsim.FGFDMExec
        A loaded model (engines running or not: propulsion forces are not used).
    settle_frames : int
        Frames run at least at the re-imposed state.
    max_frames : int
        Frames run at most: the probe stops as soon as the aerodynamic force and moment have not
        changed by more than ``tol`` (relative) over ``settle_frames`` frames.  Slow FCS surfaces
        (an actuator with a long travel time) need the long settling; elsewhere it stops early.  The
        fuel is frozen (``propulsion/fuel_freeze``): the mass and centre of gravity stay as loaded.
    tol : float
        Relative change of the aerodynamic force and moment below which the probe has settled (relative to
        ``1 + max |value|``, the values in lbf and lbf ft).
    """

    def __init__(self, fdm, settle_frames: int = 12, max_frames: int = 480, tol: float = 1e-5) -> None:
        self.fdm = fdm
        self.settle = int(settle_frames)
        self.max_frames = int(max_frames)
        self.tol = float(tol)
        self.calls = 0
        self.frames = 0
        self.unsettled = 0
        fdm["propulsion/fuel_freeze"] = 1.0  # burning fuel moves the centre of gravity: the moments would drift
        pm = fdm.get_property_manager()
        self._nodes = [pm.get_node(k) for k in ("forces/fbz-aero-lbs", "moments/m-aero-lbsft",
                                                 "moments/l-aero-lbsft", "forces/fbx-aero-lbs")]

    def set_state(self, h: float, vt: float, alpha: float, q: float = 0.0, p: float = 0.0, phi: float = 0.0) -> None:
        """Impose a state through JSBSim's initial conditions (sideslip, flight-path angle and yaw rate zero).

        Parameters
        ----------
        h : float
            Altitude above sea level [ft].
        vt : float
            True airspeed [ft/s].
        alpha : float
            Angle of attack [rad].
        q, p : float, optional
            Pitch and roll rate [rad/s].
        phi : float, optional
            Bank angle [rad].
        """
        f = self.fdm
        f["ic/h-sl-ft"] = h
        f["ic/vt-fps"] = vt
        f["ic/alpha-rad"] = alpha
        f["ic/beta-rad"] = 0.0
        f["ic/gamma-rad"] = 0.0
        f["ic/phi-rad"] = phi
        f["ic/q-rad_sec"] = q
        f["ic/p-rad_sec"] = p
        f["ic/r-rad_sec"] = 0.0
        f.run_ic()

    def measure(self, h: float, vt: float, alpha: float, *, elevator: float = 0.0, aileron: float = 0.0,
                q: float = 0.0, p: float = 0.0, phi: float = 0.0) -> dict[str, float]:
        """Forces at the state with the pitch / roll commands held (trim commands are left as they are).

        The state is re-imposed every frame until the aerodynamic force and moment settle (see the class); a probe
        that does not settle within ``max_frames`` is counted in ``unsettled``.

        Parameters
        ----------
        h : float
            Altitude above sea level [ft].
        vt : float
            True airspeed [ft/s].
        alpha : float
            Angle of attack [rad].
        elevator, aileron : float, optional
            The normalized elevator and aileron commands (``fcs/elevator-cmd-norm``, ``fcs/aileron-cmd-norm``).
        q, p : float, optional
            Pitch and roll rate [rad/s].
        phi : float, optional
            Bank angle [rad].

        Returns
        -------
        dict of str to float
            The probed properties by JSBSim name: body-axis aerodynamic forces [lbf] and moments [lbf ft], ``qbar``
            [psf], ``vt`` [ft/s], alpha [rad], alpha rate [rad/s], elevator position [rad] and propulsive x force [lbf].
        """
        f = self.fdm
        f["fcs/elevator-cmd-norm"] = elevator
        f["fcs/aileron-cmd-norm"] = aileron
        hist: list[np.ndarray] = []
        for k in range(self.max_frames):
            self.set_state(h, vt, alpha, q, p, phi)
            y = np.array([n.get_double_value() for n in self._nodes])
            hist.append(y)
            if k >= self.settle:
                ref = hist[-1 - self.settle]
                scale = 1.0 + np.abs(y).max()
                if np.abs(y - ref).max() <= self.tol * scale:
                    break
            f.run()
        else:
            self.unsettled += 1
            self.set_state(h, vt, alpha, q, p, phi)  # read at the prescribed state, not one frame later
        self.calls += 1
        self.frames += len(hist)
        return {k: float(f[k]) for k in _READ}


# --------------------------------------------------------------------------------------------------
# The coefficient model
# --------------------------------------------------------------------------------------------------
def hat_weights(nodes: np.ndarray, x: float) -> np.ndarray:
    """Weights of piecewise-linear interpolation between ``nodes`` at ``x`` (clamped to the end nodes).

    Parameters
    ----------
    nodes : numpy.ndarray, shape (n,)
        The nodes, ascending.
    x : float
        The point [unit of the nodes].

    Returns
    -------
    numpy.ndarray, shape (n,)
        The weights (at most two non-zero, summing to 1).
    """
    nodes = np.asarray(nodes, float)
    w = np.zeros(nodes.size)
    if nodes.size == 1:
        w[0] = 1.0
        return w
    x = float(np.clip(x, nodes[0], nodes[-1]))
    i = int(np.clip(np.searchsorted(nodes, x) - 1, 0, nodes.size - 2))
    t = (x - nodes[i]) / (nodes[i + 1] - nodes[i])
    w[i], w[i + 1] = 1.0 - t, t
    return w


def cheb_fit(x: np.ndarray, y: np.ndarray, lo: float, hi: float, degree: int) -> np.ndarray:
    """Least-squares Chebyshev coefficients of ``y(x)`` on ``[lo, hi]`` (x mapped to [-1, 1]).

    Parameters
    ----------
    x, y : numpy.ndarray, shape (n,)
        The samples.
    lo, hi : float
        The interval of the series [unit of ``x``].
    degree : int
        The degree of the series.

    Returns
    -------
    numpy.ndarray, shape (degree + 1,)
        The coefficients, lowest degree first.
    """
    t = (2.0 * np.asarray(x, float) - (lo + hi)) / (hi - lo)
    return np.polynomial.chebyshev.chebfit(t, np.asarray(y, float), degree)


def cheb_eval(c: np.ndarray, x, lo: float, hi: float):
    """A Chebyshev series on ``[lo, hi]`` at ``x`` (clamped to the interval).

    Parameters
    ----------
    c : numpy.ndarray, shape (degree + 1,)
        The coefficients, lowest degree first (:func:`cheb_fit`).
    x : float or numpy.ndarray
        The points [unit of ``lo``, ``hi``].
    lo, hi : float
        The interval of the series.

    Returns
    -------
    float or numpy.ndarray
        The series' values, of the shape of ``x``.
    """
    t = (2.0 * np.clip(np.asarray(x, float), lo, hi) - (lo + hi)) / (hi - lo)
    return np.polynomial.chebyshev.chebval(t, c)


@dataclass
class AeroModel:
    """Measured aerodynamic design data of one aircraft configuration.

    Attributes
    ----------
    aircraft : str
        Aircraft name (folder of ``aircraft/`` or a JSBSim wheel model).
    properties : dict
        Constant property writes of the configuration (``fcs/fbw-override = 1``).
    S, cbar, span : float
        Wing area [ft^2], mean chord [ft], span [ft].
    weight, ixx, iyy, izz, ixz : float
        Weight [lbf] and inertia [slug ft^2] of the configuration as loaded.
    alpha_lo, alpha_hi : float
        Fitted angle-of-attack interval [rad]; alpha is clamped to it.
    alpha_table : (float, float)
        Interval on which the model's own aerodynamic tables have data [rad].
    mach : ndarray, shape (nM,)
        Mach nodes.
    h_ref : float
        Altitude of the probes [ft].
    degree : int
        Degree of the Chebyshev series in alpha.
    elevator_nodes : ndarray, shape (nD,)
        Probed elevator surface positions ``d_j`` [rad], ascending, within the surface's travel.
    pitch : dict of str -> ndarray, shape (nM, nD, degree + 1)
        For ``CX``, ``CZ``, ``Cm``: the series ``P_j`` per Mach node and elevator node.
    pitch_q : dict of str -> ndarray, shape (nM, degree + 1)
        The pitch-rate series ``Pq`` per Mach node.
    pitch_a : dict of str -> ndarray, shape (nM, degree + 1)
        The aileron command's effect on the pitch coefficients, per unit command (the F-16's flaperons
        deflect symmetrically with the aileron: 0.4 of lift coefficient per unit command), per Mach node.
    roll_a : ndarray, shape (nM, nD, degree + 1)
        The aileron series ``La`` per Mach and elevator node.
    roll : ndarray, shape (nM, 2, degree + 1)
        The series of ``La, Lp``.
    throttle : float
        Throttle of the probes (see :func:`identify_aero`).
    elevator_cmd, elevator_pos : ndarray
        The elevator's static map (command -> surface rad, pitch trim zero).
    steps : tuple of float
        Alphas [rad] where the probed coefficients jump; each adds a smoothed step (width
        ``step_width``) to the series' basis after the Chebyshev polynomials.
    step_width : float
        Width [rad] of the smoothed steps (:func:`step_function`).
    fit_rms : dict
        RMS fit residual per coefficient (over all probes).
    jsbsim_version : str
        The JSBSim version the data were measured with (empty when unknown).
    pitch_adot : dict of str -> ndarray, shape (nM, degree + 1), or None
        The alpha-rate derivatives per unit ``alpha' c / (2 V)``, from a probe banked 60 deg (the same state
        with another alpha rate); the other series hold the coefficients at zero alpha rate.
    slipstream : float
        ``kappa`` [1/ft^2] of the elevator's effectiveness in the propeller slipstream: the moment of the
        elevator scales with ``qbar + kappa T`` (momentum theory: the dynamic pressure behind a disk of area
        ``A`` is ``qbar + T / A``; the c172p's 6.25 ft propeller gives 1 / 30.7 ft^2, identified 1 / 30.4),
        identified from the elevator's effect at two throttle settings; zero for a jet.  The elevator part
        of the ``Cm`` tables (relative to the neutral node) is stored without the slipstream (divided by the
        probes' ``1 + kappa T_p / qbar``).
    probe_thrust : ndarray, shape (nM,), or None
        The thrust of the probes [lbf] per Mach node, where ``slipstream`` is not zero.
    fcs : dict or None
        With the aircraft's own flight-control laws engaged: the pitch law identified through JSBSim
        (:func:`identify_fcs`); ``None`` when the filter commands the surface (the FCS a static map).
    """

    aircraft: str
    properties: dict
    S: float
    cbar: float
    span: float
    weight: float
    ixx: float
    iyy: float
    izz: float
    ixz: float
    alpha_lo: float
    alpha_hi: float
    alpha_table: tuple[float, float]
    mach: np.ndarray
    h_ref: float
    degree: int
    elevator_nodes: np.ndarray
    pitch: dict
    pitch_q: dict
    pitch_a: dict
    roll: np.ndarray
    roll_a: np.ndarray
    elevator_cmd: np.ndarray
    elevator_pos: np.ndarray
    throttle: float = 0.0
    steps: tuple = ()
    step_width: float = 0.0175
    fit_rms: dict = field(default_factory=dict)
    jsbsim_version: str = ""
    fcs: dict | None = None
    pitch_adot: dict | None = None
    slipstream: float = 0.0
    probe_thrust: np.ndarray | None = None

    # -- numerical evaluation (for tests, validation and limit derivation) ----------------------------
    def _blend(self, mach: float) -> tuple[int, float]:
        m = self.mach
        if m.size == 1:
            return 0, 0.0
        x = float(np.clip(mach, m[0], m[-1]))
        i = int(np.clip(np.searchsorted(m, x) - 1, 0, m.size - 2))
        return i, (x - m[i]) / (m[i + 1] - m[i])

    def series(self, table: np.ndarray, mach: float) -> np.ndarray:
        """The series of ``table`` at a Mach number (linear between the Mach nodes, clamped to the end nodes).

        Parameters
        ----------
        table : numpy.ndarray, shape (nM, ..., n)
            Per Mach node the coefficients (Chebyshev, then step amplitudes).
        mach : float
            The Mach number.

        Returns
        -------
        numpy.ndarray, shape (..., n)
            The interpolated coefficients.
        """
        i, w = self._blend(mach)
        if self.mach.size == 1:
            return table[0]
        return (1.0 - w) * table[i] + w * table[i + 1]

    def evaluate(self, c: np.ndarray, alpha):
        """A series ``c`` (Chebyshev coefficients, then step amplitudes) at ``alpha`` (clamped to the fitted interval).

        Parameters
        ----------
        c : numpy.ndarray, shape (degree + 1 + len(steps),)
            The series.
        alpha : float or numpy.ndarray
            Angle of attack [rad].

        Returns
        -------
        float or numpy.ndarray
            The series' values, of the shape of ``alpha``.
        """
        K1 = self.degree + 1
        a = np.clip(np.asarray(alpha, float), self.alpha_lo, self.alpha_hi)
        out = cheb_eval(c[:K1], a, self.alpha_lo, self.alpha_hi)
        for j, cen in enumerate(self.steps):
            out = out + c[K1 + j] * step_function(a, cen, self.step_width)
        return out

    def coefficient(self, name: str, alpha, mach: float, d: float = 0.0, qh: float = 0.0, aileron: float = 0.0):
        """A pitch-axis coefficient at a flight condition.

        Parameters
        ----------
        name : {"CX", "CZ", "Cm"}
            The body-axis force coefficient or the pitching-moment coefficient.
        alpha : float or numpy.ndarray
            Angle of attack [rad].
        mach : float
            Mach number.
        d : float, optional
            Elevator surface position [rad] (interpolated between the elevator nodes).
        qh : float, optional
            Non-dimensional pitch rate ``q cbar / (2 V)``.
        aileron : float, optional
            Normalized aileron command (its direct effect on the pitch coefficients).

        Returns
        -------
        float or numpy.ndarray
            The coefficient, of the shape of ``alpha``.
        """
        w = hat_weights(self.elevator_nodes, d)
        c = w @ self.series(self.pitch[name], mach)
        return (self.evaluate(c, alpha) + self.evaluate(self.series(self.pitch_q[name], mach), alpha) * qh
                + self.evaluate(self.series(self.pitch_a[name], mach), alpha) * aileron)

    def lift(self, alpha, mach: float, d: float = 0.0):
        """Lift coefficient ``CL = -CZ cos(alpha) + CX sin(alpha)`` (stability axes, no pitch rate).

        Parameters
        ----------
        alpha : float or numpy.ndarray
            Angle of attack [rad].
        mach : float
            Mach number.
        d : float, optional
            Elevator surface position [rad].

        Returns
        -------
        float or numpy.ndarray
            ``CL``, of the shape of ``alpha``.
        """
        a = np.asarray(alpha, float)
        return -self.coefficient("CZ", a, mach, d) * np.cos(a) + self.coefficient("CX", a, mach, d) * np.sin(a)

    def surface(self, u_eff):
        """Elevator surface position for an effective command ``u + trim`` (the static map).

        Parameters
        ----------
        u_eff : float or numpy.ndarray
            The effective normalized pitch command.

        Returns
        -------
        float or numpy.ndarray
            The surface position [rad] (held at the map's ends beyond them).
        """
        return np.interp(u_eff, self.elevator_cmd, self.elevator_pos)

    @property
    def elevator_range(self) -> tuple[float, float]:
        """Effective commands (``u + trim``) between which the surface moves (beyond: saturated)."""
        pos, cmd = self.elevator_pos, self.elevator_cmd
        tol = 1e-6 * max(1e-9, float(np.ptp(pos)))
        lo = cmd[len(cmd) - 1 - int(np.argmax((pos <= pos.min() + tol)[::-1]))]
        hi = cmd[int(np.argmax(pos >= pos.max() - tol))]
        return float(lo), float(hi)


def identify_aero(aircraft: str, *, aircraft_path: str | Path | None = None, properties: dict | None = None,
                  mach: tuple[float, ...] = (0.3, 0.6, 0.9), h_ref: float = 10000.0,
                  alpha_range: tuple[float, float] | None = None, alpha_step_deg: float = 1.0,
                  degree: int = 12, elevator_nodes: int = 3, q_probe: float = 0.1, p_probe: float = 0.3,
                  settle_frames: int = 12, throttle: float | None = None, step_width: float = math.radians(1.0),
                  progress=None) -> AeroModel:
    """Measure :class:`AeroModel` of an aircraft through JSBSim (see the module docstring).

    Parameters
    ----------
    aircraft : str
        A JSBSim wheel model or a folder of ``aircraft_path``'s ``aircraft/``.
    properties : dict, optional
        Constant writes (``{"fcs/fbw-override": 1}``), after those of the aircraft's ``aircraft.toml``.
    mach : tuple of float
        Mach nodes (probed at ``h_ref``).
    aircraft_path : str or pathlib.Path, optional
        The folder holding ``aircraft/``; default the testbed data root (``aircraft_data.PROJECT_ROOT``).
    h_ref : float
        Altitude of the probes [ft].
    alpha_range : (float, float), optional
        Fitted interval [rad]; default the interval of the model's own aerodynamic tables.
    alpha_step_deg : float
        Probe spacing in alpha [deg].
    degree : int
        Chebyshev degree of every alpha series.
    elevator_nodes : int
        Least number of elevator positions probed over the surface's travel (the ends, zero and the
        model's own table breakpoints are always probed).
    q_probe, p_probe : float
        Pitch and roll rate of the rate-derivative probes [rad/s].
    settle_frames : int
        Frames run at least at each re-imposed probe state (:class:`AeroProbe`).
    step_width : float
        Width [rad] of the smoothed steps that stand for jumps of the coefficients in alpha.
    throttle : float, optional
        Throttle held through the probes; default the trim throttle at ``h_ref`` and the median Mach node.
        A propeller's slipstream acts on the tail (the c172p's elevator works in the induced dynamic
        pressure), so the coefficients hold for this power setting; at other settings the difference is
        a model error that the validation measures.
    progress : callable, optional
        ``progress(text)`` for status lines.

    Returns
    -------
    AeroModel
        The measured design data.
    """
    import jsbsim

    with tempfile.TemporaryDirectory(prefix="testbed-aero-") as wd, quiet():
        fdm, xml, _ = open_fdm(aircraft, aircraft_path, properties, wd)
        table = alpha_table_range(xml) or (math.radians(-10.0), math.radians(30.0))
        lo, hi = alpha_range if alpha_range is not None else table
        lo, hi = max(lo, table[0]), min(hi, table[1])
        if not hi > lo:
            raise ConfigurationError(f"aircraft {aircraft!r}: empty alpha interval [{lo}, {hi}] rad "
                                     f"(its tables cover {table})")
        # a trimmed, running aircraft for the static maps and the inertia as loaded (fuel frozen)
        fdm["propulsion/fuel_freeze"] = 1.0
        fdm["ic/h-sl-ft"] = h_ref
        fdm["ic/mach"] = float(np.median(mach))
        fdm["propulsion/set-running"] = -1
        fdm.run_ic()
        try:
            fdm["simulation/do_simple_trim"] = 0
        except jsbsim.TrimFailureError:
            pass  # the static maps need no trim; an untrimmed model is swept for one second only
        if throttle is None:
            throttle = float(fdm["fcs/throttle-cmd-norm"])
        fdm["fcs/throttle-cmd-norm"] = throttle  # held through the probes: its power effects are in the data
        cmds, pos = elevator_map(fdm)
        S, cbar, span = fdm["metrics/Sw-sqft"], fdm["metrics/cbarw-ft"], fdm["metrics/bw-ft"]
        inertia = {k: float(fdm[f"inertia/{k}-slugs_ft2"]) for k in ("ixx", "iyy", "izz", "ixz")}
        weight = float(fdm["inertia/weight-lbs"])
        fdm["fcs/pitch-trim-cmd-norm"] = 0.0
        fdm["fcs/roll-trim-cmd-norm"] = 0.0
        fdm["fcs/yaw-trim-cmd-norm"] = 0.0
        fdm["fcs/rudder-cmd-norm"] = 0.0
        probe = AeroProbe(fdm, settle_frames)
        step = math.radians(alpha_step_deg)
        alphas = np.arange(lo, hi + 0.5 * step, step)
        alphas[-1] = min(alphas[-1], hi)
        dmin, dmax = float(pos.min()), float(pos.max())
        dnodes = _elevator_nodes(dmin, dmax, elevator_breakpoints(xml), elevator_nodes)
        ucmd = np.interp(dnodes, pos, cmds)  # the commands that give those positions (trim zero)
        a_sound = _sound_speed(h_ref)
        nM, nD, K = len(mach), len(dnodes), degree
        sq = dict.fromkeys(("CX", "CZ", "Cm", "Cl"), 0.0)
        counts = dict.fromkeys(sq, 0)
        i0 = int(np.argmin(np.abs(dnodes)))  # the node nearest the neutral surface: base of the rate probes
        data = []
        for M in mach:
            vt = M * a_sound
            grid = np.zeros((alphas.size, nD, 8))  # per alpha and elevator node: (alpha, d, qh, CX, CZ, Cm, th, ah)
            qrow = np.zeros((alphas.size, 8))
            brow = np.zeros((alphas.size, 8))  # the neutral node banked 60 deg: another alpha rate, same q
            lrows = []  # (alpha, a, ph, Cl)
            arows = []  # (a, alpha, d, qh, CX, CZ, Cm, th) at the neutral elevator node
            for ia, a in enumerate(alphas):
                order = range(nD) if ia % 2 == 0 else range(nD - 1, -1, -1)  # small FCS moves between probes
                for j in order:
                    grid[ia, j] = _coeffs(probe.measure(h_ref, vt, a, elevator=float(ucmd[j])), S, cbar, 0.0)
                qrow[ia] = _coeffs(probe.measure(h_ref, vt, a, elevator=float(ucmd[i0]), q=q_probe), S, cbar,
                                   q_probe)
                brow[ia] = _coeffs(probe.measure(h_ref, vt, a, elevator=float(ucmd[i0]), phi=math.radians(60.0)),
                                   S, cbar, 0.0)
                # roll: the aileron's effect at every elevator node (a differential tail saturates in a pull)
                for j in order:
                    for ua in (-0.5, 0.5):
                        m_ = probe.measure(h_ref, vt, a, elevator=float(ucmd[j]), aileron=ua)
                        lrows.append(_roll_coeffs(m_, S, span, ua, 0.0) + [j])
                        if j == i0:  # the aileron's effect on the pitch coefficients (the F-16's flaperons)
                            arows.append([ua] + _coeffs(m_, S, cbar, 0.0))
                lrows.append(_roll_coeffs(probe.measure(h_ref, vt, a, p=p_probe), S, span, 0.0, p_probe) + [-1])
            if progress:
                progress(f"  Mach {M:.2f}: {probe.calls} probes so far ({probe.unsettled} did not settle)")
            data.append((grid, qrow, np.array(lrows), np.array(arows), brow))
        # jumps in alpha (a flap switched on a threshold of alpha): smoothed steps in the basis, no ringing
        steps = _find_steps(alphas, [d[0][:, i0, 4] for d in data] + [d[0][:, i0, 5] for d in data])
        NB = K + 1 + len(steps)

        def B(al):
            return _basis(al, lo, hi, K, steps, step_width)
        pitch = {c: np.zeros((nM, nD, NB)) for c in ("CX", "CZ", "Cm")}
        pitch_q = {c: np.zeros((nM, NB)) for c in ("CX", "CZ", "Cm")}
        pitch_a = {c: np.zeros((nM, NB)) for c in ("CX", "CZ", "Cm")}
        roll = np.zeros((nM, 2, NB))
        roll_a = np.zeros((nM, nD, NB))
        pitch_adot = {c: np.zeros((nM, NB)) for c in ("CX", "CZ", "Cm")}
        for im, (grid, qrow, L, A_, brow) in enumerate(data):
            # the alpha-rate derivatives: the banked probe changes alpha' (gravity) at the same alpha, q, V; the
            # other probes' coefficients are then corrected to zero alpha rate (their own alpha' is that of a
            # state out of equilibrium: the c172p probed at 34 kt falls at 0.44 rad/s, Cmadot adds -0.14 to Cm)
            dah = brow[:, 7] - grid[:, i0, 7]
            ok = np.abs(dah) > 1e-5
            for jn, name in enumerate(("CX", "CZ", "Cm")):
                if ok.sum() > NB:
                    dc = (brow[ok, 3 + jn] - grid[ok, i0, 3 + jn]) / dah[ok]
                    pitch_adot[name][im], _ = _lstsq(B(brow[ok, 0]), dc)
                adot = pitch_adot[name][im]
                for j in range(nD):
                    grid[:, j, 3 + jn] -= (B(grid[:, j, 0]) @ adot) * grid[:, j, 7]
                qrow[:, 3 + jn] -= (B(qrow[:, 0]) @ adot) * qrow[:, 7]
                if len(A_):
                    A_[:, 4 + jn] -= (B(A_[:, 1]) @ adot) * A_[:, 8]
            for jn, name in enumerate(("CX", "CZ", "Cm")):
                for j in range(nD):
                    coef, res = _lstsq(B(grid[:, j, 0]), grid[:, j, 3 + jn])
                    pitch[name][im, j] = coef
                    sq[name] += float(np.sum(res ** 2))
                    counts[name] += alphas.size
                # rate derivative: difference to the same state without pitch rate, per unit qh
                dq = (qrow[:, 3 + jn] - grid[:, i0, 3 + jn]) / qrow[:, 2]
                pitch_q[name][im], _ = _lstsq(B(qrow[:, 0]), dq)
                base = B(A_[:, 1]) @ pitch[name][im, i0]
                pitch_a[name][im], _ = _lstsq(B(A_[:, 1]) * A_[:, 0:1], A_[:, 4 + jn] - base)
            rate = L[:, 4] < 0
            for j in range(nD):
                sel = (L[:, 4] == j) | rate
                Bl = B(L[sel, 0])
                coef, res = _lstsq(np.hstack([Bl * L[sel, 1:2], Bl * L[sel, 2:3]]), L[sel, 3])
                roll_a[im, j] = coef[:NB]
                if j == i0:
                    roll[im, 1] = coef[NB:]
                sq["Cl"] += float(np.sum(res ** 2))
                counts["Cl"] += int(sel.sum())
            roll[im, 0] = roll_a[im, i0]
        # the slipstream: the elevator's effect at the probes' throttle and at full throttle (middle Mach, 2 deg)
        im = len(mach) // 2
        vt = float(mach[im]) * a_sound
        eff = []
        for thr in (throttle, 1.0):
            fdm["fcs/throttle-cmd-norm"] = thr
            lo_, hi_ = (probe.measure(h_ref, vt, math.radians(2.0), elevator=float(ucmd[j])) for j in (0, nD - 1))
            qS = lo_["aero/qbar-psf"] * S * cbar
            slope = (hi_["moments/m-aero-lbsft"] - lo_["moments/m-aero-lbsft"]) / qS / (dnodes[-1] - dnodes[0])
            eff.append((slope, 0.5 * (lo_["forces/fbx-prop-lbs"] + hi_["forces/fbx-prop-lbs"]), lo_["aero/qbar-psf"]))
        fdm["fcs/throttle-cmd-norm"] = throttle
        (s1, t1, qb), (s2, t2, _) = eff
        ratio = s2 / s1 if abs(s1) > 1e-12 else 1.0
        den = t2 - ratio * t1
        kappa = qb * (ratio - 1.0) / den if abs(den) > 1.0 and abs(ratio - 1.0) > 0.01 else 0.0
        probe_thrust = np.zeros(len(mach))
        for k, d in enumerate(data):  # the probes' thrust per Mach node [lbf] (th = T / (qbar S) at each probe)
            qb_k = 0.5 * _rho(h_ref) * (float(mach[k]) * a_sound) ** 2
            probe_thrust[k] = float(np.median(d[0][:, i0, 6])) * qb_k * S
        if kappa:
            # the tables hold the elevator's effect at the probes' slipstream: divide it out (per Mach node),
            # the design model multiplies the measured one back in (1 + kappa T / qbar)
            for k in range(len(mach)):
                qb_k = 0.5 * _rho(h_ref) * (float(mach[k]) * a_sound) ** 2
                fac = 1.0 + kappa * probe_thrust[k] / qb_k
                base = pitch["Cm"][k, i0].copy()
                for j in range(nD):
                    pitch["Cm"][k, j] = base + (pitch["Cm"][k, j] - base) / fac
        if progress:
            progress(f"  slipstream: elevator effect x{ratio:.3f} from {t1:.0f} to {t2:.0f} lbf thrust: "
                     f"kappa {kappa:.4g} 1/ft^2")
        fdm["fcs/aileron-cmd-norm"] = 0.0
        fdm["fcs/elevator-cmd-norm"] = 0.0
        del fdm
    return AeroModel(
        aircraft=aircraft, properties=dict(properties or {}), S=float(S), cbar=float(cbar), span=float(span),
        weight=weight, alpha_lo=float(lo), alpha_hi=float(hi), alpha_table=(float(table[0]), float(table[1])),
        mach=np.array(mach, float), h_ref=float(h_ref), degree=K, elevator_nodes=dnodes, pitch=pitch,
        pitch_q=pitch_q, pitch_a=pitch_a, pitch_adot=pitch_adot, roll=roll, roll_a=roll_a, throttle=throttle,
        elevator_cmd=cmds,
        elevator_pos=pos, steps=tuple(steps), step_width=float(step_width),
        fit_rms={k: math.sqrt(v / max(counts[k], 1)) for k, v in sq.items()},
        jsbsim_version=jsbsim.__version__, slipstream=float(kappa), probe_thrust=probe_thrust, **inertia)


def _elevator_nodes(dmin: float, dmax: float, breakpoints: list[float], n: int) -> np.ndarray:
    """Probe positions: the travel's ends, the model's own table breakpoints inside it and zero, then the
    largest gaps halved until there are ``n`` (the piecewise-linear interpolation is exact at the table's
    kinks; a model whose elevator terms are linear needs no more than the ends and zero)."""
    span = dmax - dmin
    nodes = sorted({dmin, dmax} | {b for b in breakpoints + [0.0] if dmin + 1e-3 * span < b < dmax - 1e-3 * span})
    while len(nodes) < n:
        gaps = np.diff(nodes)
        k = int(np.argmax(gaps))
        nodes.insert(k + 1, 0.5 * (nodes[k] + nodes[k + 1]))
    return np.array(nodes, float)


def _rho(h_ft: float) -> float:
    """ISA density [slug/ft^3] at ``h_ft`` (troposphere)."""
    return 0.0023768922 * (1.0 - 6.8755856e-6 * h_ft) ** 4.2558797


def _sound_speed(h_ft: float) -> float:
    """ISA speed of sound [ft/s] (troposphere, isothermal stratosphere)."""
    T = 518.67 - 0.00356616 * min(h_ft, 36089.24)
    return math.sqrt(1.4 * 1716.49 * T)


def _coeffs(m: dict, S: float, cbar: float, q: float) -> list[float]:
    """``(alpha, d, qh, CX, CZ, Cm, th, ah)`` of one probe (``ah = alpha' c / (2 V)``, JSBSim's own alpha rate
    at the probed state: the fall or climb of a state out of equilibrium)."""
    qS = m["aero/qbar-psf"] * S
    v = m["velocities/vt-fps"]
    return [m["aero/alpha-rad"], m["fcs/elevator-pos-rad"], q * cbar / (2.0 * v),
            m["forces/fbx-aero-lbs"] / qS, m["forces/fbz-aero-lbs"] / qS, m["moments/m-aero-lbsft"] / (qS * cbar),
            m["forces/fbx-prop-lbs"] / qS, m["aero/alphadot-rad_sec"] * cbar / (2.0 * v)]


def _roll_coeffs(m: dict, S: float, span: float, aileron: float, p: float) -> list[float]:
    """``(alpha, a, ph, Cl)`` of one probe."""
    qS = m["aero/qbar-psf"] * S
    v = m["velocities/vt-fps"]
    return [m["aero/alpha-rad"], aileron, p * span / (2.0 * v), m["moments/l-aero-lbsft"] / (qS * span)]


def _cheb_matrix(alpha: np.ndarray, lo: float, hi: float, K: int) -> np.ndarray:
    t = (2.0 * np.clip(alpha, lo, hi) - (lo + hi)) / (hi - lo)
    return np.polynomial.chebyshev.chebvander(t, K)


def step_function(alpha, center: float, width: float):
    """Smoothed unit step ``(1 + tanh((alpha - center) / width)) / 2`` (numpy or casadi).

    Parameters
    ----------
    alpha : float, numpy.ndarray, casadi.SX or casadi.MX
        Angle of attack [rad].
    center : float
        The step's centre [rad].
    width : float
        The step's width [rad].

    Returns
    -------
    float, numpy.ndarray or casadi expression
        The step, in [0, 1], of the type and shape of ``alpha``.
    """
    import casadi as ca

    if isinstance(alpha, (ca.SX, ca.MX)):
        return 0.5 * (1.0 + ca.tanh((alpha - center) / width))
    return 0.5 * (1.0 + np.tanh((np.asarray(alpha, float) - center) / width))


def _basis(alpha, lo: float, hi: float, K: int, steps, width: float) -> np.ndarray:
    """Chebyshev polynomials in alpha, then one smoothed step per jump."""
    T = _cheb_matrix(np.asarray(alpha, float), lo, hi, K)
    if not steps:
        return T
    return np.hstack([T] + [step_function(alpha, c, width)[:, None] for c in steps])


def _find_steps(alphas: np.ndarray, series: list[np.ndarray], ratio: float = 8.0) -> list[float]:
    """Alphas where a probed coefficient jumps (a difference ``ratio`` times the typical one and twice its
    neighbours'): a flap switched on a threshold of alpha, as the F-16's leading-edge flap."""
    out: list[float] = []
    for y in series:
        dy = np.abs(np.diff(y))
        if dy.size < 5:
            continue
        typical = float(np.median(dy)) + 1e-12
        for i in range(1, dy.size - 1):
            if dy[i] > ratio * typical and dy[i] > 2.0 * max(dy[i - 1], dy[i + 1]):
                c = 0.5 * (alphas[i] + alphas[i + 1])
                if all(abs(c - o) > 1.5 * abs(alphas[1] - alphas[0]) for o in out):
                    out.append(float(c))
    return sorted(out)


def _roll_basis(alpha, a, ph, lo, hi, K) -> np.ndarray:
    T = _cheb_matrix(alpha, lo, hi, K)
    return np.hstack([T * a[:, None], T * ph[:, None]])


def _lstsq(B: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    coef, *_ = np.linalg.lstsq(B, y, rcond=None)
    return coef, y - B @ coef


# --------------------------------------------------------------------------------------------------
# TOML form (a table of design_models.toml)
# --------------------------------------------------------------------------------------------------
_SCALARS = ("S", "cbar", "span", "weight", "ixx", "iyy", "izz", "ixz", "alpha_lo", "alpha_hi", "h_ref", "throttle")


def aero_to_dict(a: AeroModel) -> dict:
    """Plain data of :class:`AeroModel` (lists of floats), the content of an ``[envelope.<name>.aero]`` table.

    Parameters
    ----------
    a : AeroModel
        The design data.

    Returns
    -------
    dict
        The TOML-ready table (arrays as nested lists; the units those of :class:`AeroModel`).
    """
    d = {k: float(getattr(a, k)) for k in _SCALARS}
    d.update(degree=int(a.degree), steps=[float(v) for v in a.steps], step_width=float(a.step_width),
             alpha_table=[float(v) for v in a.alpha_table], mach=a.mach.tolist(),
             elevator_nodes=a.elevator_nodes.tolist(), elevator_cmd=a.elevator_cmd.tolist(),
             elevator_pos=a.elevator_pos.tolist(), fit_rms=dict(a.fit_rms), jsbsim_version=a.jsbsim_version)
    for n in ("CX", "CZ", "Cm"):
        d[n] = a.pitch[n].tolist()
        d[f"{n}_q"] = a.pitch_q[n].tolist()
        d[f"{n}_a"] = a.pitch_a[n].tolist()
    d["Cl_a"] = a.roll_a.tolist()
    d["Cl_p"] = a.roll[:, 1, :].tolist()
    if a.fcs:
        d["fcs"] = dict(a.fcs)
    if a.pitch_adot is not None:
        for n in ("CX", "CZ", "Cm"):
            d[f"{n}_adot"] = a.pitch_adot[n].tolist()
    if a.slipstream:
        d["slipstream"] = float(a.slipstream)
        d["probe_thrust"] = [float(v) for v in a.probe_thrust]
    return d


def _roll_pair(d: dict, dnodes: np.ndarray) -> np.ndarray:
    la = np.array(d["Cl_a"], float)  # (nM, nD, K+1)
    i0 = int(np.argmin(np.abs(dnodes)))
    return np.stack([la[:, i0, :], np.array(d["Cl_p"], float)], axis=1)


def aero_from_dict(aircraft: str, properties: dict, d: dict) -> AeroModel:
    """Inverse of :func:`aero_to_dict`.

    Parameters
    ----------
    aircraft : str
        The aircraft name.
    properties : dict
        The configuration's constant property writes.
    d : dict
        The ``[envelope.<name>.aero]`` table.

    Returns
    -------
    AeroModel
        The design data.

    Raises
    ------
    ConfigurationError
        When the table lacks an entry or has a malformed one.
    """
    try:
        return AeroModel(
            aircraft=aircraft, properties=dict(properties), alpha_table=tuple(d["alpha_table"]),
            mach=np.array(d["mach"], float), degree=int(d["degree"]),
            elevator_nodes=np.array(d["elevator_nodes"], float),
            pitch={n: np.array(d[n], float) for n in ("CX", "CZ", "Cm")},
            pitch_q={n: np.array(d[f"{n}_q"], float) for n in ("CX", "CZ", "Cm")},
            pitch_a={n: np.array(d.get(f"{n}_a", np.zeros_like(np.array(d[f"{n}_q"]))), float)
                     for n in ("CX", "CZ", "Cm")},
            roll=_roll_pair(d, np.array(d["elevator_nodes"], float)),
            roll_a=np.array(d["Cl_a"], float),
            elevator_cmd=np.array(d["elevator_cmd"], float), elevator_pos=np.array(d["elevator_pos"], float),
            fit_rms=dict(d.get("fit_rms", {})), jsbsim_version=d.get("jsbsim_version", ""),
            steps=tuple(d.get("steps", ())), step_width=float(d.get("step_width", 0.0175)),
            fcs=dict(d["fcs"]) if d.get("fcs") else None, slipstream=float(d.get("slipstream", 0.0)),
            pitch_adot={n: np.array(d[f"{n}_adot"], float) for n in ("CX", "CZ", "Cm")} if "Cm_adot" in d else None,
            probe_thrust=np.array(d["probe_thrust"], float) if "probe_thrust" in d else None,
            **{k: float(d[k]) for k in _SCALARS})
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigurationError(f"aircraft {aircraft!r}: aerodynamic design data incomplete or malformed ({exc})") \
            from None


# --------------------------------------------------------------------------------------------------
# The flight-control laws, with the aircraft's own FCS engaged
# --------------------------------------------------------------------------------------------------
def identify_fcs(aircraft: str, *, aircraft_path: str | Path | None = None, properties: dict | None = None,
                 command: str, kcas: list[float], altitudes: list[float], alphas_deg: list[float] | None = None,
                 stick: str = "fcs/elevator-cmd-norm", surface: str = "fcs/elevator-pos-rad",
                 aileron: str | None = None,
                 eps: tuple[float, float, float] = (0.02, 0.005, 0.01), progress=None) -> dict:
    """Linearize the pitch control law of an aircraft's own FCS through JSBSim, over a flight-condition grid.

    With the flight-control laws engaged the pilot's stick is not a surface command: the FCS turns it, the
    measured angle of attack, pitch rate and load factor into the command ``v`` of the surface actuator
    (``command``, e.g. the F-16's ``fcs/pitch-scheduler``).  At every calibrated airspeed of ``kcas``,
    altitude of ``altitudes`` and angle of attack of ``alphas_deg`` the aircraft is placed at that state
    (pitch rate zero, the pitch trim at zero; :class:`AeroProbe`), and ``v`` is read one frame after a
    symmetric perturbation of the stick, of alpha and of the pitch rate: the gains ::

        K_u = dv/d(stick),   K_alpha = dv/dalpha (the load factor's change included),   K_q = dv/dq,

    a linearization of the FCS's static part at that state.  The FCS's own dynamic states (the F-16's
    proportional-integral g-load loop) are left out: over one frame the integrator moves by ``k_i e dt``,
    a few 1e-4 against the perturbations' 1e-2.  Lag filters in an FCS's feedback paths would be seen
    with their one-frame response only (none in the F-16's pitch law: pure gains, an alpha-scheduled
    stick gain, a PI loop).

    A stick sweep at the grid's middle condition (the state re-imposed every frame, 0.5 s per stick
    position) gives the static map ``v -> surface position`` (``map_cmd``, ``map_pos``) and the stick
    range over which ``v`` responds (``stick_range``, for ``stick + pitch trim``); a full-aft stick step from
    neutral the actuator's time constant ``actuator_tau`` (the time to 63 % of the surface's change: the
    F-16's elevator is a rate limit of 8.7 rad/s, measured, which a first-order lag of 40 ms matches for a
    full-stick step; small steps it follows within a frame).

    ``aileron`` names the normalized aileron position when the FCS's roll law (not the lateral stick) moves
    the aileron: the design model then reads the aileron's direct lift from it (F-16:
    ``fcs/left-aileron-pos-norm``, which equals the stick with the FCS bypassed).

    Parameters
    ----------
    aircraft : str
        A JSBSim wheel model or a folder of ``aircraft_path``'s ``aircraft/``.
    aircraft_path : str or pathlib.Path, optional
        The folder holding ``aircraft/``; default the testbed data root (``aircraft_data.PROJECT_ROOT``).
    properties : dict, optional
        Constant property writes, after those of the aircraft's ``aircraft.toml``.
    command : str
        The property of the FCS's surface-actuator command ``v`` (``fcs/pitch-scheduler``).
    kcas : list of float
        Calibrated airspeeds of the grid [kt].
    altitudes : list of float
        Altitudes of the grid [ft].
    alphas_deg : list of float, optional
        Angles of attack of the grid [deg]; default -10 to 30 in steps of 5.
    stick : str, optional
        The pilot's pitch stick property (normalized, -1 to 1).
    surface : str, optional
        The elevator surface position property [rad].
    aileron : str, optional
        The normalized aileron position the FCS's roll law moves (see above).
    eps : tuple of float, optional
        The half-widths of the symmetric perturbations of the stick [normalized], of alpha [rad] and of the
        pitch rate [rad/s].
    progress : callable, optional
        ``progress(text)`` for status lines.

    Returns
    -------
    dict
        ``command``, ``stick``, ``kcas`` (nk,), ``rho`` (na,) [slug/ft^3] of the altitudes (ascending),
        ``alpha`` (nalpha,) [rad], ``K_u``, ``K_alpha``, ``K_q`` (nk, na, nalpha) (plain lists), ``map_cmd``,
        ``map_pos``, ``stick_range``.
    """
    alphas = np.radians(np.asarray(alphas_deg if alphas_deg is not None else
                                   [-10, -5, 0, 5, 10, 15, 20, 25, 30], float))
    kc = sorted(float(k) for k in kcas)
    hs = sorted(float(h) for h in altitudes)
    eu, ea, eq = eps
    with tempfile.TemporaryDirectory() as wd, quiet():
        fdm, _, _ = open_fdm(aircraft, aircraft_path, properties, wd)
        for k in (command, stick, surface):
            try:
                fdm[k]
            except KeyError:
                raise ConfigurationError(f"aircraft {aircraft!r}: no property {k!r} (the FCS command to "
                                         "linearize)") from None
        fdm["propulsion/set-running"] = -1
        probe = AeroProbe(fdm)
        fdm["fcs/pitch-trim-cmd-norm"] = 0.0

        def v_at(h, vt, a, q=0.0, u=0.0):
            fdm[stick] = u
            probe.set_state(h, vt, a, q)
            fdm.run()
            return float(fdm[command])

        K = np.zeros((3, len(kc), len(hs), alphas.size))
        rho = np.zeros(len(hs))
        for j, h in enumerate(hs):
            for i, vc in enumerate(kc):
                fdm["ic/h-sl-ft"] = h
                fdm["ic/vc-kts"] = vc
                fdm["ic/alpha-rad"] = 0.0
                fdm.run_ic()
                vt = float(fdm["velocities/vt-fps"])
                rho[j] = float(fdm["atmosphere/rho-slugs_ft3"])
                for m, a in enumerate(alphas):
                    K[0, i, j, m] = (v_at(h, vt, a, u=eu) - v_at(h, vt, a, u=-eu)) / (2 * eu)
                    K[1, i, j, m] = (v_at(h, vt, a + ea) - v_at(h, vt, a - ea)) / (2 * ea)
                    K[2, i, j, m] = (v_at(h, vt, a, q=eq) - v_at(h, vt, a, q=-eq)) / (2 * eq)
                if progress:
                    progress(f"  FCS {vc:.0f} KCAS / {h:.0f} ft: K_u {K[0, i, j].min():.3f}..{K[0, i, j].max():.3f}, "
                             f"K_alpha {K[1, i, j].min():.3f}..{K[1, i, j].max():.3f}, K_q {K[2, i, j].mean():.3f}")
        # the static map and the stick range at the middle condition, alpha 2 deg
        h, vc = hs[len(hs) // 2], kc[len(kc) // 2]
        fdm["ic/h-sl-ft"], fdm["ic/vc-kts"] = h, vc
        fdm.run_ic()
        vt = float(fdm["velocities/vt-fps"])
        sticks = np.linspace(-1.0, 1.0, 41)
        vs, ds = [], []
        frames = max(1, int(round(0.5 / fdm.get_delta_t())))
        for u in sticks:
            for _ in range(frames):
                v_at(h, vt, math.radians(2.0), u=float(u))
            vs.append(float(fdm[command]))
            ds.append(float(fdm[surface]))
        # the actuator: the surface's response to a full-aft stick step from neutral (state re-imposed)
        for _ in range(frames):
            v_at(h, vt, math.radians(2.0), u=0.0)
        d0 = float(fdm[surface])
        resp = []
        for _ in range(frames):
            v_at(h, vt, math.radians(2.0), u=-1.0)
            resp.append(float(fdm[surface]))
        dt = fdm.get_delta_t()
    resp = np.array(resp) - d0
    final = resp[-1]
    k63 = int(np.argmax(np.abs(resp) >= 0.632 * abs(final))) if abs(final) > 1e-9 else 0
    tau = max(dt, (k63 + 1) * dt)
    vs, ds = np.array(vs), np.array(ds)
    order = np.argsort(vs)
    mc, mp = _monotone(vs[order], ds[order])
    slope = np.gradient(vs, sticks)
    live = np.flatnonzero(np.abs(slope) > 0.2 * np.abs(slope).max())
    rng = [float(sticks[live[0]]), float(sticks[live[-1]])] if live.size else [-1.0, 1.0]
    if np.any(rho[1:] > rho[:-1]):
        pass  # densities fall with altitude; the table is indexed by ascending density below
    order_r = np.argsort(rho)
    return {"command": command, "stick": stick, "kcas": kc, "rho": rho[order_r].tolist(),
            "altitude": [hs[i] for i in order_r], "alpha": alphas.tolist(),
            "K_u": K[0][:, order_r, :].tolist(), "K_alpha": K[1][:, order_r, :].tolist(),
            "K_q": K[2][:, order_r, :].tolist(), "map_cmd": mc.tolist(), "map_pos": mp.tolist(),
            "stick_range": rng, "surface": surface, "actuator_tau": float(tau),
            **({"aileron": aileron} if aileron else {})}


def _monotone(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strictly increasing ``x`` (duplicates averaged) and the matching ``y``, for a static map."""
    ux = np.unique(np.round(x, 9))
    uy = np.array([y[np.abs(x - v) < 1e-9 + 1e-9 * abs(v)].mean() if np.any(np.abs(x - v) < 1e-9 + 1e-9 * abs(v))
                   else np.interp(v, x, y) for v in ux])
    return ux, uy
