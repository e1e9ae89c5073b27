"""Direct model-reference adaptive control (MRAC) as a block.

Source: Autenrieb, Fisher and Annaswamy, seed
``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``, "Design of
Model Reference Adaptive Controller (MRAC)" and Theorem 1.  In deviation
coordinates ``z = x - x_trim`` (see :mod:`testbed.adaptive.design`)::

    reference model      z_m' = A_m z_m + B_m (r - r_trim)
    error                e = z_p - z_m
    adaptive laws        theta_x' = -Gamma_x z_p e' P B
                         theta_r' = -Gamma_r (r - r_trim) e' P B
                         theta_f' = -Gamma_f Phi(x_p) e' P B        (only with a regressor)
    control law          u = u_trim + theta_x' z_p + theta_r' (r - r_trim) + theta_f' Phi(x_p)

With exact matching (``A_m = A_p + B Lambda theta_x*'``, ``B_m = B Lambda
theta_r*'``, ``B Lambda theta_f*' Phi`` cancelling the regressor term) and
``Lambda = lam I``, ``lam > 0``, the error system is
``e' = A_m e + B lam (theta~_x' z_p + theta~_r' (r - r_trim) + theta~_f' Phi)`` and ::

    V = e' P e + lam [tr(theta~_x' Gamma_x^-1 theta~_x) + tr(theta~_r' Gamma_r^-1 theta~_r)
                       + tr(theta~_f' Gamma_f^-1 theta~_f)]

has ``V' = -e' Q e <= 0`` (the seed writes ``V`` with factors 1/2; the
argument is the same).  Box projection (:mod:`testbed.adaptive.projection`)
keeps ``V' <= -e' Q e`` when the ideal gains lie in the box.

Discrete implementation at the block's step ``h``: the reference model is
stepped exactly for a piecewise-constant ``r`` (matrix exponential computed
once at setup), the estimates by forward Euler with the errors at the start
of the step, followed by the projection.  Per step this is a handful of
small matrix-vector products; nothing is built or factorized.

Ports (``<s>`` a state name, ``<i>`` an input name, ``<r>`` a reference name):

* inputs ``xp.<s>`` (plant state, absolute), ``r`` (one reference) or ``r.<r>``;
* outputs ``u`` / ``u.<i>`` (control, absolute), ``xm.<s>`` (reference-model
  state, absolute), ``u_fb`` / ``u_fb.<i>`` (the part of the control that
  does not depend on ``r``: ``theta_x' z_p + theta_f' Phi``),
  ``theta_r.<r>.<i>`` (estimates of the reference gains), ``e_norm``
  (``|e|``), ``ePe`` (``e' P e``), and with ``record_estimates`` also
  ``theta_x.<s>.<i>`` and ``theta_f.<j>.<i>``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from testbed.adaptive.design import MRACDesign, discretize
from testbed.adaptive.projection import BoxProjection, NoProjection
from testbed.core.block import Port, PythonBlock, RunContext
from testbed.core.errors import ConfigurationError
from testbed.native.cform import attach_c_engine

__all__ = ["MRACBlock", "adaptive_rates", "lyapunov_value"]


def _names(prefix: str, names: tuple[str, ...]) -> list[str]:
    return [prefix] if len(names) == 1 else [f"{prefix}.{n}" for n in names]


def adaptive_rates(design: MRACDesign, z_p: np.ndarray, z_m: np.ndarray, r_dev: np.ndarray,
                   phi: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unprojected rates ``(theta_x', theta_r', theta_f')`` of the adaptive laws (module docstring).

    Parameters
    ----------
    design : MRACDesign
    z_p, z_m : ndarray (n,)
        Plant and reference-model states, deviation coordinates.
    r_dev : ndarray (p,)
        ``r - r_trim``.
    phi : ndarray (k,), optional
        Regressor value.
    """
    s = (design.P @ design.plant.B).T @ (np.asarray(z_p, float) - np.asarray(z_m, float))
    rx = -design.gamma_x[:, None] * np.outer(z_p, s)
    rr = -design.gamma_r[:, None] * np.outer(r_dev, s)
    rf = -design.gamma_f[:, None] * np.outer(np.asarray(phi, float), s) if phi is not None and design.plant.k \
        else np.zeros((design.plant.k, design.m))
    return rx, rr, rf


def lyapunov_value(design: MRACDesign, e: np.ndarray, lam: float, tx: np.ndarray, tr: np.ndarray,
                   tf: np.ndarray | None = None) -> float:
    """``V = e'Pe + lam sum tr(theta~' Gamma^-1 theta~)`` for estimation errors ``tx, tr, tf``.

    Parameters
    ----------
    design : MRACDesign
        The design (``P`` and the adaptation gains).
    e : ndarray, shape (n,)
        Tracking error ``x - x_m``.
    lam : float
        Control effectiveness.
    tx, tr, tf : ndarray
        Estimation errors, shapes (n, m), (p, m), (k, m).
    """
    v = float(e @ design.P @ e)
    v += lam * float(np.sum(tx * tx / design.gamma_x[:, None]))
    v += lam * float(np.sum(tr * tr / design.gamma_r[:, None]))
    if tf is not None and tf.size:
        v += lam * float(np.sum(tf * tf / design.gamma_f[:, None]))
    return v


class MRACBlock(PythonBlock):
    """Direct MRAC with reference model, projection-based adaptive laws and the integrated control law.

    Parameters
    ----------
    name : str
        Block name.
    design : MRACDesign
        Reference model, ``P``, gains, initial estimates and bounds
        (:func:`testbed.adaptive.design.design_mrac`).
    xm0 : {"plant", "trim"} or sequence of float
        Initial reference-model state (absolute): the plant state at the first
        communication point (``e(0) = 0``), the trim point, or given values.
    record_estimates : bool
        Also output every estimate (``theta_x.*``, ``theta_f.*``).
    adapt : bool
        Run the adaptive laws (False freezes the initial, nominal gains: a fixed-gain baseline).
    step_size : float, optional
        The block's own step, s.
    compiled : {False, True, "auto"}
        Run on the block's C form (:mod:`testbed.adaptive.cform`, the source an exported FMU contains):
        the same scheme in the same arithmetic order, the reference model discretized in C for the step.

    Attributes
    ----------
    engine : EngineInfo
        ``engine.engine`` is ``"c"`` or ``"python"``; ``engine.engine_reason`` says why not C.
    """

    def __init__(self, name: str, design: MRACDesign, *, xm0: str | Sequence[float] = "plant",
                 record_estimates: bool = False, adapt: bool = True, step_size: float | None = None,
                 compiled: bool | str = False) -> None:
        pc = design.plant
        self.design = design
        n, m, p, k = pc.n, pc.m, design.p, pc.k
        if isinstance(xm0, str):
            if xm0 not in ("plant", "trim"):
                raise ConfigurationError(f"MRAC {name!r}: xm0 must be 'plant', 'trim' or {n} values, got {xm0!r}")
        else:
            xm0 = np.asarray(xm0, float).reshape(-1)
            if xm0.size != n or not np.all(np.isfinite(xm0)):
                raise ConfigurationError(f"MRAC {name!r}: xm0 needs {n} finite values, got {xm0.tolist()}")
        self.xm0, self.adapt = xm0, bool(adapt)
        ref_units = [pc.state_units[pc.state_names.index(s)] for s in design.reference_names]
        inputs = [Port(f"xp.{s}", u, 0.0, f"plant state {s}") for s, u in zip(pc.state_names, pc.state_units)]
        self.r_names = _names("r", design.reference_names)
        inputs += [Port(nm, u, float(design.r_trim[i]), "reference (filtered command)")
                   for i, (nm, u) in enumerate(zip(self.r_names, ref_units))]
        self.u_names = _names("u", pc.input_names)
        outputs = [Port(nm, u, description="control") for nm, u in zip(self.u_names, pc.input_units)]
        outputs += [Port(f"xm.{s}", u, description="reference-model state")
                    for s, u in zip(pc.state_names, pc.state_units)]
        outputs += [Port(nm, u, description="r-independent control part theta_x' z + theta_f' Phi")
                    for nm, u in zip(_names("u_fb", pc.input_names), pc.input_units)]
        outputs += [Port(f"theta_r.{r}.{i}") for r in design.reference_names for i in pc.input_names]
        outputs += [Port("e_norm", description="|x_p - x_m| (2-norm, mixed units)"), Port("ePe")]
        self.record_estimates = bool(record_estimates)
        if record_estimates:
            outputs += [Port(f"theta_x.{s}.{i}") for s in pc.state_names for i in pc.input_names]
            outputs += [Port(f"theta_f.{j}.{i}") for j in range(k) for i in pc.input_names]
        super().__init__(name, inputs, outputs, feedthrough=True, step_size=step_size)
        self.n, self.m, self.p, self.k = n, m, p, k
        self._phi = pc.phi()
        self._xbar, self._ubar, self._rbar = pc.x_trim.tolist(), pc.u_trim.tolist(), design.r_trim.tolist()
        self._PB = (design.P @ pc.B).tolist()  # n x m
        self._gx, self._gr = design.gamma_x.tolist(), design.gamma_r.tolist()
        self._gf = design.gamma_f.tolist()
        self._P = design.P.tolist()
        if design.projection == "box":
            self.projection = {key: BoxProjection(*design.bounds[key]) for key in ("x", "r", "f")}
        else:
            self.projection = {key: NoProjection() for key in ("x", "r", "f")}
        # flat, row-major bounds of the estimates (+-inf without projection)
        self._lo, self._hi = {}, {}
        for key, shape in (("x", (n, m)), ("r", (p, m)), ("f", (k, m))):
            if design.projection == "box":
                lo, hi = design.bounds[key]
                self._lo[key], self._hi[key] = lo.ravel().tolist(), hi.ravel().tolist()
            else:
                self._lo[key] = [-math.inf] * (shape[0] * shape[1])
                self._hi[key] = [math.inf] * (shape[0] * shape[1])
        self._th = {"x": [], "r": [], "f": []}
        self._reset_estimates()
        self.z_m = [0.0] * n
        self._pending_xm0 = False
        self._Ad = self._Bd = None
        self.engine = attach_c_engine(self, self.c_form, compiled, f"MRAC {name!r}")

    def c_form(self, *, step_size: float | None = None):
        """The :class:`~testbed.native.cform.CForm` of this controller (:func:`testbed.adaptive.cform.mrac_form`).

        Parameters
        ----------
        step_size : float, optional
            The export's communication step [s].
        """
        from testbed.adaptive.cform import mrac_form

        return mrac_form(self)

    def _c_state(self, key: str) -> list[float] | None:
        io = getattr(self, "_c_io", None)
        if io is None:
            return None
        from testbed.adaptive.cform import mrac_layout

        st = mrac_layout(self)["st"]
        n, m, p, k = self.n, self.m, self.p, self.k
        spans = {"x": (st, n * m), "r": (st + n * m, p * m), "f": (st + n * m + p * m, k * m),
                 "zm": (st + (n + p + k) * m, n)}
        o, size = spans[key]
        return list(io[o:o + size])

    def _reset_estimates(self) -> None:
        d = self.design
        self._th = {"x": d.theta_x0.ravel().tolist(), "r": d.theta_r0.ravel().tolist(),
                    "f": d.theta_f0.ravel().tolist()}

    def _estimate(self, key: str) -> list[float]:
        c = self._c_state(key)
        return self._th[key] if c is None else c

    @property
    def theta_x(self) -> np.ndarray:
        """Estimate of ``theta_x`` (n, m), a copy."""
        return np.array(self._estimate("x")).reshape(self.n, self.m)

    @property
    def theta_r(self) -> np.ndarray:
        """Estimate of ``theta_r`` (p, m), a copy."""
        return np.array(self._estimate("r")).reshape(self.p, self.m)

    @property
    def theta_f(self) -> np.ndarray:
        """Estimate of ``theta_f`` (k, m), a copy."""
        return np.array(self._estimate("f")).reshape(self.k, self.m)

    def set_estimates(self, theta_x=None, theta_r=None, theta_f=None) -> None:
        """Overwrite estimates (tests, warm starts); shapes as the properties.

        Parameters
        ----------
        theta_x, theta_r, theta_f : array_like, optional
            New estimates, shapes (n, m), (p, m), (k, m); None keeps one.
        """
        for key, val, shape in (("x", theta_x, (self.n, self.m)), ("r", theta_r, (self.p, self.m)),
                                ("f", theta_f, (self.k, self.m))):
            if val is not None:
                a = np.asarray(val, float)
                if a.shape != shape:
                    raise ConfigurationError(f"MRAC {self.name!r}: theta_{key} must have shape {shape}, got {a.shape}")
                self._th[key] = a.ravel().tolist()
                if getattr(self, "_c_io", None) is not None:
                    from testbed.adaptive.cform import mrac_layout

                    st, n, m, p = mrac_layout(self)["st"], self.n, self.m, self.p
                    o = {"x": st, "r": st + n * m, "f": st + n * m + p * m}[key]
                    self._c_io[o:o + a.size] = a.ravel().tolist()

    @property
    def reference_state(self) -> np.ndarray:
        """Reference-model state, deviation coordinates ``z_m`` (n,)."""
        c = self._c_state("zm")
        return np.array(self.z_m if c is None else c)

    # -- structure ------------------------------------------------------------
    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        n, m, p = self.n, self.m, self.p
        xs, rs = tuple(range(n)), tuple(range(n, n + p))
        deps: dict[int, tuple[int, ...]] = {}
        j = 0
        for _ in range(m):
            deps[j] = xs + rs
            j += 1
        # every other output depends on x_p only (x_m, theta_r are states, but x_m(t0) may be x_p(t0))
        while j < len(self.outputs):
            deps[j] = xs
            j += 1
        return deps

    # -- lifecycle --------------------------------------------------------------
    def setup(self, ctx: RunContext) -> None:
        Ad, Bd = discretize(self.design.A_m, self.design.B_m, ctx.step_size)
        self._Ad, self._Bd = Ad.tolist(), Bd.tolist()

    def initialize(self, t0: float) -> None:
        self._reset_estimates()
        self.z_m = [0.0] * self.n
        # the plant's outputs are not on the bus before the first communication point:
        # take x_p(t0) at the first evaluation (every output depends on x_p, so it is set then)
        self._pending_xm0 = isinstance(self.xm0, str) and self.xm0 == "plant"
        if not isinstance(self.xm0, str):
            self.z_m = [a - b for a, b in zip(self.xm0.tolist(), self._xbar)]
        reset = getattr(self, "_c_reset", None)
        if reset is not None:
            reset()

    # -- per step -------------------------------------------------------------
    def _split(self, u: list[float]):
        n, p = self.n, self.p
        z = [u[i] - self._xbar[i] for i in range(n)]
        rdev = [u[n + i] - self._rbar[i] for i in range(p)]
        phi = self._phi(u[:n]) if self._phi is not None else ()
        return z, rdev, phi

    def outputs_at(self, t: float, u: list[float]) -> list[float]:
        z, rdev, phi = self._split(u)
        n, m, p = self.n, self.m, self.p
        if self._pending_xm0:
            self.z_m = list(z)
            self._pending_xm0 = False
        tx, tr, tf = self._th["x"], self._th["r"], self._th["f"]
        v_fb = [0.0] * m
        for i in range(n):
            zi = z[i]
            row = i * m
            for j in range(m):
                v_fb[j] += tx[row + j] * zi
        for l_, ph in enumerate(phi):
            row = l_ * m
            for j in range(m):
                v_fb[j] += tf[row + j] * ph
        v = list(v_fb)
        for kk in range(p):
            rk = rdev[kk]
            row = kk * m
            for j in range(m):
                v[j] += tr[row + j] * rk
        zm = self.z_m
        e = [z[i] - zm[i] for i in range(n)]
        ePe = 0.0
        for i in range(n):
            Pi = self._P[i]
            acc = 0.0
            for j in range(n):
                acc += Pi[j] * e[j]
            ePe += e[i] * acc
        out = [self._ubar[j] + v[j] for j in range(m)]
        out += [self._xbar[i] + zm[i] for i in range(n)]
        out += v_fb
        out += tr
        out.append(math.sqrt(sum(ei * ei for ei in e)))
        out.append(ePe)
        if self.record_estimates:
            out += tx
            out += tf
        return out

    def update(self, t: float, h: float, u: list[float]) -> None:
        z, rdev, phi = self._split(u)
        n, m, p = self.n, self.m, self.p
        zm = self.z_m
        if self.adapt:
            e = [z[i] - zm[i] for i in range(n)]
            s = [0.0] * m
            for i in range(n):
                ei = e[i]
                row = self._PB[i]
                for j in range(m):
                    s[j] += row[j] * ei
            for key, w, gains in (("x", z, self._gx), ("r", rdev, self._gr), ("f", phi, self._gf)):
                th, lo, hi = self._th[key], self._lo[key], self._hi[key]
                for i, wi in enumerate(w):
                    c = h * gains[i] * wi
                    if c == 0.0:
                        continue
                    row = i * m
                    for j in range(m):
                        val = th[row + j] - c * s[j]
                        if val < lo[row + j]:
                            val = lo[row + j]
                        elif val > hi[row + j]:
                            val = hi[row + j]
                        th[row + j] = val
        Ad, Bd = self._Ad, self._Bd
        new = [0.0] * n
        for i in range(n):
            a, b = Ad[i], Bd[i]
            acc = 0.0
            for j in range(n):
                acc += a[j] * zm[j]
            for kk in range(p):
                acc += b[kk] * rdev[kk]
            new[i] = acc
        self.z_m = new

    # -- diagnostics ------------------------------------------------------------
    def estimates(self) -> dict[str, np.ndarray]:
        """Current estimates ``{"x": theta_x (n, m), "r": theta_r (p, m), "f": theta_f (k, m)}`` (copies)."""
        return {"x": self.theta_x, "r": self.theta_r, "f": self.theta_f}
