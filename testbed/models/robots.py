"""Fully actuated serial manipulators ``M(q) q'' + C(q, q') q' + G(q) = tau`` in casadi.

The two robots of Maiani, Califano, Govoni & Pietrabissa, *Comparative analysis of energy transfers and
performance in safety-critical control using control barrier functions* (seed
``energy-transfers-cbf-maiani-califano-govoni-pietrabissa``), eq. (12):

* :class:`Robot3RModel` (``"robot3r"``): the planar 3R arm of their Section IV;
* :class:`KukaLWRModel` (``"kuka_lwr"``): a 7-DoF KUKA LWR IV+ type arm of their Section V.

The seed gives neither robot's geometry nor inertial parameters (nor the obstacle positions or initial
configurations of its simulations); the numbers below are ours and are stated with each class.

Dynamics from a standard Denavit-Hartenberg chain, rigid links with mass ``m_i``, centre of mass ``r_i`` and
inertia ``I_i`` (about the centre of mass, in link frame ``i``):

* ``M(q) = sum_i m_i J_vi' J_vi + J_wi' R_i I_i R_i' J_wi`` (``J_vi``, ``J_wi``: linear and angular jacobians of link
  ``i``'s centre of mass);
* the Coriolis/centrifugal vector ``c(q, q') = C(q, q') q' = M'(q) q' - d/dq (q' M q' / 2)`` (the Christoffel
  form of the seed's Property 2, without the matrix ``C``);
* ``G(q) = dV/dq`` with ``V = sum_i m_i g0 . p_ci``.

``q'' = M^{-1} (tau - c - G)`` is computed with a symbolic LDL' factorisation of ``M`` (no explicit inverse in the
plant); the control-affine split ``f0 = [q'; -M^{-1}(c + G)]``, ``g = [0; M^{-1}]`` that the safety filters use is
built from the same factors.

Outputs: the joint positions and rates, the gravity torques ``G_i`` (what a torque-controlled robot's controller
provides for gravity compensation, eq. 16 of the seed), the end-effector position and the kinetic energy
``Ke = q' M q' / 2``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.barriers import DesignModel
from testbed.models.base import PlantModel, Variable

__all__ = ["DH", "KukaLWRModel", "Link", "Robot3RModel", "SerialChain", "ldl_solve", "robot_design_model"]


@dataclass(frozen=True)
class DH:
    """One standard Denavit-Hartenberg row: ``T = Rz(theta + q) Tz(d) Tx(a) Rx(alpha)`` (revolute joint).

    Attributes
    ----------
    a, d : float
        Link length and offset [m].
    alpha : float
        Link twist [rad].
    theta : float
        Joint offset [rad].
    """

    a: float = 0.0
    alpha: float = 0.0
    d: float = 0.0
    theta: float = 0.0


@dataclass(frozen=True)
class Link:
    """Inertial parameters of one link, in its DH frame.

    Attributes
    ----------
    mass : float
        [kg], positive.
    com : tuple of float, shape (3,)
        Centre of mass in the link frame [m].
    inertia : tuple of float, shape (6,)
        ``(Ixx, Iyy, Izz, Ixy, Ixz, Iyz)`` about the centre of mass, link-frame axes [kg m^2].
    """

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def inertia_matrix(self) -> np.ndarray:
        xx, yy, zz, xy, xz, yz = self.inertia
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], float)


def _dh(row: DH, q: ca.SX) -> ca.SX:
    th = q + row.theta
    ct, st = ca.cos(th), ca.sin(th)
    ca_, sa = math.cos(row.alpha), math.sin(row.alpha)
    # round the twist's cos/sin so that alpha = +-pi/2 gives exact zeros (no 6e-17 couplings)
    ca_, sa = round(ca_, 15), round(sa, 15)
    T = ca.SX.zeros(4, 4)
    T[0, 0], T[0, 1], T[0, 2], T[0, 3] = ct, -st * ca_, st * sa, row.a * ct
    T[1, 0], T[1, 1], T[1, 2], T[1, 3] = st, ct * ca_, -ct * sa, row.a * st
    T[2, 1], T[2, 2], T[2, 3] = sa, ca_, row.d
    T[3, 3] = 1.0
    return T


def ldl_solve(M: ca.SX, B: ca.SX) -> ca.SX:
    """``M^{-1} B`` for a symmetric positive definite SX matrix ``M`` (n, n) by an explicit LDL' factorisation.

    Written out element by element, so the expression graph stays the size of the factorisation
    (``n^3 / 6`` products) instead of casadi's generic symbolic inverse.

    Parameters
    ----------
    M : casadi.SX, shape (n, n)
    B : casadi.SX, shape (n, k)

    Returns
    -------
    casadi.SX, shape (n, k)
    """
    n = M.size1()
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k] * D[k]
            L[i][j] = s / d
    cols = []
    for c in range(B.size2()):
        y = [None] * n
        for i in range(n):  # L y = b
            s = B[i, c]
            for k in range(i):
                s = s - L[i][k] * y[k]
            y[i] = s
        z = [y[i] / D[i] for i in range(n)]
        x = [None] * n
        for i in reversed(range(n)):  # L' x = z
            s = z[i]
            for k in range(i + 1, n):
                s = s - L[k][i] * x[k]
            x[i] = s
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


class SerialChain:
    """Symbolic kinematics and dynamics of a serial chain of revolute joints.

    Parameters
    ----------
    dh : sequence of DH
        One row per joint, base to tip.
    links : sequence of Link
        Inertial parameters of the link each joint moves.
    gravity : sequence of float, shape (3,)
        Direction of gravity in the base frame (unit vector); its magnitude is the symbol ``g0``.
    q, dq : casadi.SX, shape (n, 1)
        Joint positions and rates.
    g0 : casadi.SX
        Gravity magnitude [m/s^2].

    Attributes
    ----------
    T : list of casadi.SX (4, 4)
        Base-to-frame-``i`` transforms, ``T[-1]`` the tip (end effector).
    M : casadi.SX (n, n)
        Inertia matrix.
    c : casadi.SX (n, 1)
        ``C(q, q') q'``.
    G : casadi.SX (n, 1)
        Gravity torques.
    Ke, V : casadi.SX
        Kinetic and gravitational potential energy [J].
    ee : casadi.SX (3, 1)
        End-effector position [m].
    """

    def __init__(self, dh: Sequence[DH], links: Sequence[Link], gravity: Sequence[float], q: ca.SX, dq: ca.SX,
                 g0: ca.SX, rotor_inertia: Sequence[float] | None = None) -> None:
        n = len(dh)
        if len(links) != n:
            raise ValueError(f"serial chain: {n} joints but {len(links)} links")
        self.n = n
        T = ca.SX.eye(4)
        frames = []
        for i in range(n):
            T = ca.mtimes(T, _dh(dh[i], q[i]))
            frames.append(T)
        self.T = frames
        self.ee = frames[-1][:3, 3]
        gvec = ca.DM(np.asarray(gravity, float).reshape(3, 1))
        M = ca.SX.zeros(n, n)
        V = 0
        z_prev = [ca.DM([0.0, 0.0, 1.0])] + [frames[i][:3, 2] for i in range(n - 1)]
        for i, link in enumerate(links):
            R = frames[i][:3, :3]
            pc = frames[i][:3, 3] + ca.mtimes(R, ca.DM(link.com))
            Jv = ca.jacobian(pc, q)
            Jw = ca.SX.zeros(3, n)
            for j in range(i + 1):
                Jw[:, j] = z_prev[j]
            Ib = ca.mtimes([R, ca.DM(link.inertia_matrix()), R.T])
            M = M + link.mass * ca.mtimes(Jv.T, Jv) + ca.mtimes([Jw.T, Ib, Jw])
            V = V - link.mass * g0 * ca.mtimes(gvec.T, pc)
        # symmetrise exactly (rounding in the products)
        M = 0.5 * (M + M.T)
        #: reflected rotor inertias k_r^2 I_m on the diagonal (Spong's reduced model: no gyroscopic coupling)
        self.rotor = [0.0] * n if rotor_inertia is None else [float(v) for v in rotor_inertia]
        if len(self.rotor) != n:
            raise ValueError(f"serial chain: {n} joints but {len(self.rotor)} rotor inertias")
        M = M + ca.diag(ca.DM(self.rotor))
        self.M = M
        self.Ke = 0.5 * ca.mtimes([dq.T, M, dq])
        self.V = V
        self.G = ca.jacobian(V, q).T
        self._dh, self._links, self._gvec = list(dh), list(links), gvec
        self._q, self._dq, self._g0 = q, dq, g0
        #: C(q, q') q' + G(q) by the recursive Newton-Euler algorithm (O(n) operations)
        self.bias = self.rnea(ca.SX.zeros(n, 1), gravity=True)
        self.c = self.rnea(ca.SX.zeros(n, 1), gravity=False)

    def coriolis_christoffel(self) -> ca.SX:
        """``C(q, q') q' = M'(q) q' - d/dq (q' M q' / 2)``: the same vector as :attr:`c`, by differentiation of
        ``M`` (about ten times more operations than the recursion; kept as the reference of the tests)."""
        Mdq = ca.mtimes(self.M, self._dq)
        return ca.mtimes(ca.jacobian(Mdq, self._q), self._dq) - ca.jacobian(self.Ke, self._q).T

    def rnea(self, qdd: ca.SX, *, gravity: bool = True) -> ca.SX:
        """Joint torques ``M_links(q) q'' + C(q, q') q' (+ G(q))`` by the recursive Newton-Euler algorithm.

        ``M_links`` is :attr:`M` without the rotor inertias (they enter as ``diag(rotor) q''`` and add no velocity
        terms).

        Siciliano, Sciavicco, Villani & Oriolo, *Robotics: Modelling, Planning and Control* (the seed's
        ref. [20]), Sec. 7.5, with every vector in the frame of its link: forward recursion of the angular
        velocity and acceleration and of the linear acceleration of each frame origin and centre of mass
        (gravity as an upward acceleration of the base), backward recursion of forces and moments, projected on
        each joint axis.

        Parameters
        ----------
        qdd : casadi.SX, shape (n, 1)
            Joint accelerations.
        gravity : bool
            Include ``G(q)``.
        """
        q, dq, n = self._q, self._dq, self.n
        z0 = ca.DM([0.0, 0.0, 1.0])
        w = ca.SX.zeros(3, 1)
        dw = ca.SX.zeros(3, 1)
        acc = -self._g0 * self._gvec if gravity else ca.SX.zeros(3, 1)
        Rs, rs, ws, dws, acs = [], [], [], [], []
        for i in range(n):
            A = _dh(self._dh[i], q[i])
            R, p = A[:3, :3], A[:3, 3]
            r = ca.mtimes(R.T, p)  # origin i-1 -> origin i, in frame i
            dw = ca.mtimes(R.T, dw + qdd[i] * z0 + dq[i] * ca.cross(w, z0))
            w = ca.mtimes(R.T, w + dq[i] * z0)
            acc = ca.mtimes(R.T, acc) + ca.cross(dw, r) + ca.cross(w, ca.cross(w, r))
            rc = ca.DM(self._links[i].com)
            acs.append(acc + ca.cross(dw, rc) + ca.cross(w, ca.cross(w, rc)))
            Rs.append(R)
            rs.append(r)
            ws.append(w)
            dws.append(dw)
        f = ca.SX.zeros(3, 1)
        mu = ca.SX.zeros(3, 1)
        tau = [None] * n
        for i in reversed(range(n)):
            link = self._links[i]
            rc = ca.DM(link.com)
            Rn = Rs[i + 1] if i + 1 < n else ca.DM.eye(3)
            f_next, mu_next = ca.mtimes(Rn, f), ca.mtimes(Rn, mu)
            f = f_next + link.mass * acs[i]
            Iw = ca.mtimes(ca.DM(link.inertia_matrix()), ws[i])
            mu = (-ca.cross(f, rs[i] + rc) + mu_next + ca.cross(f_next, rc)
                  + ca.mtimes(ca.DM(link.inertia_matrix()), dws[i]) + ca.cross(ws[i], Iw))
            tau[i] = ca.mtimes(mu.T, ca.mtimes(Rs[i].T, z0))
        return ca.vertcat(*tau)


def _robot_model(name: str, chain_dh: Sequence[DH], links: Sequence[Link], gravity: Sequence[float], *,
                 q0: Sequence[float], description: str, source: str, max_step: float, step: float,
                 rotor: Sequence[float] | None = None, tau_units: str = "N.m") -> tuple[dict, list, list]:
    n = len(chain_dh)
    q = ca.SX.sym("q", n)
    dq = ca.SX.sym("dq", n)
    g0 = ca.SX.sym("g0")
    tau = ca.SX.sym("tau", n)
    ch = SerialChain(chain_dh, links, gravity, q, dq, g0, rotor)
    bias = ch.bias
    qdd = ldl_solve(ch.M, tau - bias)
    Minv = ldl_solve(ch.M, ca.SX.eye(n))
    x = ca.vertcat(q, dq)
    f = ca.vertcat(dq, qdd)
    f0 = ca.vertcat(dq, -ca.mtimes(Minv, bias))
    g = ca.vertcat(ca.SX.zeros(n, n), Minv)
    states = [Variable(f"q{i + 1}", "rad", float(q0[i]), f"joint {i + 1} position") for i in range(n)]
    states += [Variable(f"dq{i + 1}", "rad/s", 0.0, f"joint {i + 1} rate") for i in range(n)]
    inputs = [Variable(f"tau{i + 1}", tau_units, 0.0, f"joint {i + 1} torque") for i in range(n)]
    params = [Variable("g0", "m/s2", 9.81, "gravity magnitude")]
    outputs = [Variable(f"q{i + 1}", "rad", description=f"joint {i + 1} position") for i in range(n)]
    outputs += [Variable(f"dq{i + 1}", "rad/s", description=f"joint {i + 1} rate") for i in range(n)]
    outputs += [Variable(f"G{i + 1}", tau_units, description=f"gravity torque of joint {i + 1}") for i in range(n)]
    outputs += [Variable(f"ee_{c}", "m", description=f"end-effector {c}") for c in "xyz"]
    outputs += [Variable("Ke", "J", description="kinetic energy q' M(q) q' / 2")]
    h = ca.vertcat(q, dq, ch.G, ch.ee, ch.Ke)
    kw = dict(states=states, inputs=inputs, parameters=params, outputs=outputs, x=x, u=tau, p=g0, f=f, h=h,
              f0=f0, g=g, description=description, source=source, default_max_step=max_step, default_step=step)
    return kw, [ch], [q, dq, g0]


class _RobotModel(PlantModel):
    """Shared parts of the two manipulators (see the module docstring)."""

    n_joints: int = 0

    def _setup(self, name: str, dh: Sequence[DH], links: Sequence[Link], gravity: Sequence[float], q0, **kw):
        args, (chain,), (q, dq, g0) = _robot_model(name, dh, links, gravity, q0=q0, **kw)
        super().__init__(name, **args)
        self.chain, self.q_sym, self.dq_sym, self.g0_sym = chain, q, dq, g0
        self.dh, self.links, self.gravity = tuple(dh), tuple(links), tuple(gravity)

    def design_model(self, g0: float = 9.81) -> DesignModel:
        """The control-affine design model ``x' = f0(x) + g(x) tau`` of the safety filters.

        State ``(q1..qn, dq1..dqn)``, inputs ``tau1..taun``; gravity is substituted (``g0``), so the model has no
        parameters.  Same expressions as the plant FMU.
        """
        sub = lambda e: ca.substitute(e, self.g0_sym, ca.SX(g0))  # noqa: E731
        n = self.n_joints
        box = (np.r_[np.full(n, -math.pi), np.full(n, -2.0)], np.r_[np.full(n, math.pi), np.full(n, 2.0)])
        return DesignModel(self.x, sub(self.f0), sub(self.g), state_names=list(self.state_names),
                           input_names=list(self.input_names), state_units=[v.unit for v in self.states],
                           input_units=[v.unit for v in self.inputs], sample_box=box, name=self.name)

    def kinetic_energy(self) -> ca.SX:
        """``Ke(q, q')`` [J] as an SX in the model's state symbols."""
        return self.chain.Ke

    def end_effector(self) -> ca.SX:
        """End-effector position (3, 1) [m] in the model's state symbols."""
        return self.chain.ee

    def gravity_torque(self, g0: float = 9.81) -> ca.SX:
        """``G(q)`` (n, 1) [N m]."""
        return ca.substitute(self.chain.G, self.g0_sym, ca.SX(g0))


class Robot3RModel(_RobotModel):
    """Planar 3R manipulator in a vertical plane, model name ``"robot3r"`` (Maiani et al., Section IV).

    Our parameters (the seed gives none): three uniform links of length 1 m and mass 1 kg (centre of mass at
    mid-link, ``I_zz = m l^2 / 12``), joint angles relative (``q1`` from the ``x`` axis), gravity ``-y``.
    States ``q1..q3`` [rad], ``dq1..dq3`` [rad/s]; inputs ``tau1..tau3`` [N m]; parameter ``g0``.
    Default initial state ``q = (0, 0, 0)`` (the arm stretched along ``+x``).
    """

    n_joints = 3
    LENGTHS = (1.0, 1.0, 1.0)
    MASSES = (1.0, 1.0, 1.0)

    def __init__(self) -> None:
        dh = [DH(a=a) for a in self.LENGTHS]
        links = [Link(m, (-a / 2, 0.0, 0.0), (0.0, m * a * a / 12, m * a * a / 12, 0.0, 0.0, 0.0))
                 for a, m in zip(self.LENGTHS, self.MASSES)]
        self._setup("robot3r", dh, links, (0.0, -1.0, 0.0), (0.0, 0.0, 0.0),
                    description="planar 3R manipulator in a vertical plane (links 1 m, 1 kg)",
                    source="Maiani/Califano/Govoni/Pietrabissa seed, Sec. IV (eq. 12); geometry and inertia ours",
                    max_step=5e-4, step=1e-3)


class KukaLWRModel(_RobotModel):
    """7-DoF KUKA LWR IV+ type manipulator, model name ``"kuka_lwr"`` (Maiani et al., Section V).

    Kinematics: the LWR IV's standard DH chain with the datasheet offsets ``d1 = 0.31 m`` (base to shoulder),
    ``d3 = 0.40 m``, ``d5 = 0.39 m``, ``d7 = 0.078 m`` (flange), ``a_i = 0`` and twists
    ``(pi/2, -pi/2, -pi/2, pi/2, pi/2, -pi/2, 0)``; gravity along ``-z`` of the base.

    Inertia (a model we built; KUKA does not publish its identified parameters): reflected rotor inertias
    (motor and gear, ``k_r^2 I_m``) of ``0.2 kg m^2`` on joints 1-4 and ``0.05 kg m^2`` on joints 5-7 on the diagonal of
    ``M`` (without them the bare wrist link, ``5e-4 kg m^2`` about its axis, under the seed's ``D = 10`` would have a
    time constant of 50 us); link masses
    ``(2.7, 2.7, 2.7, 2.7, 1.7, 1.6, 0.3) kg`` (14.4 kg of moving links, against the 16 kg of the datasheet
    including the base), each link a uniform cylinder of radius 0.06 m along the segment it spans (the
    0.40 m and 0.39 m segments for links 2-3 and 4-5 split in halves between the pairs, 0.078 m for the
    flange), centre of mass at the middle of that segment.

    States ``q1..q7``, ``dq1..dq7``; inputs ``tau1..tau7`` [N m]; parameter ``g0``.  Default initial state
    ``q = 0`` (arm upright).
    """

    n_joints = 7
    MASSES = (2.7, 2.7, 2.7, 2.7, 1.7, 1.6, 0.3)
    RADIUS = 0.06
    ROTOR = (0.2, 0.2, 0.2, 0.2, 0.05, 0.05, 0.05)

    def __init__(self) -> None:
        hp = math.pi / 2
        dh = [DH(alpha=hp, d=0.31), DH(alpha=-hp), DH(alpha=-hp, d=0.40), DH(alpha=hp), DH(alpha=hp, d=0.39),
              DH(alpha=-hp), DH(d=0.078)]
        links = self.links_of(dh)
        self._setup("kuka_lwr", dh, links, (0.0, 0.0, -1.0), (0.0,) * 7,
                    description="7-DoF KUKA LWR IV+ type manipulator (DH of the datasheet, built inertia)",
                    source="Maiani/Califano/Govoni/Pietrabissa seed, Sec. V (eq. 12); inertial model ours",
                    max_step=1e-3, step=1e-3, rotor=self.ROTOR)

    @classmethod
    def links_of(cls, dh: Sequence[DH]) -> list[Link]:
        """Link inertias of the class docstring, from the chain at ``q = 0`` (arm upright).

        Joint origins lie on the vertical axis at 0, 0.31, 0.31, 0.71, 0.71, 1.10, 1.10, 1.178 m.  A link whose
        DH segment has zero length (links 2, 4, 6: the joint pairs 2-3, 4-5, 6-7 are co-located) takes the first
        half of the next segment, which keeps its second half; link 1 takes the base segment.
        """
        # segment endpoints in base coordinates at q = 0, expressed in each link frame
        q = ca.SX.sym("q", len(dh))
        T = ca.SX.eye(4)
        frames = []
        for i, row in enumerate(dh):
            T = ca.mtimes(T, _dh(row, q[i]))
            frames.append(T)
        Tf = ca.Function("T", [q], frames)
        Ts = [np.array(t, float) for t in Tf(np.zeros(len(dh)))]
        origins = [np.zeros(3)] + [t[:3, 3] for t in Ts]
        # link i spans from the origin of frame i-1 to the origin of frame i, except that a zero-length link
        # (links 2, 4, 6) takes the first half of the next segment and the long link keeps the second half
        seg = []
        for i in range(len(dh)):
            a, b = origins[i], origins[i + 1]
            seg.append((a, b))
        spans = []
        for i in range(len(dh)):
            a, b = seg[i]
            if np.linalg.norm(b - a) < 1e-9 and i + 1 < len(dh):
                na, nb = seg[i + 1]
                spans.append((na, 0.5 * (na + nb)))
            elif i > 0 and np.linalg.norm(seg[i - 1][1] - seg[i - 1][0]) < 1e-9:
                spans.append((0.5 * (a + b), b))
            else:
                spans.append((a, b))
        links = []
        for i, (a, b) in enumerate(spans):
            m = cls.MASSES[i]
            L = float(np.linalg.norm(b - a))
            Ti = Ts[i]
            R, o = Ti[:3, :3], Ti[:3, 3]
            com = R.T @ (0.5 * (a + b) - o)
            axis = R.T @ ((b - a) / L) if L > 0 else np.array([0.0, 0.0, 1.0])
            r = cls.RADIUS
            i_ax = 0.5 * m * r * r
            i_tr = m * (3 * r * r + L * L) / 12.0
            Ic = i_tr * np.eye(3) + (i_ax - i_tr) * np.outer(axis, axis)
            links.append(Link(m, tuple(float(v) for v in com),
                              (Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2])))
        return links


def robot_design_model(name: str, g0: float = 9.81) -> DesignModel:
    """The design model of the manipulator ``name`` (``"robot3r"`` or ``"kuka_lwr"``), cached per process."""
    key = (name, float(g0))
    if key not in _DESIGN:
        from testbed.models import get_model

        model = get_model(name)
        if not isinstance(model, _RobotModel):
            from testbed.core.errors import ConfigurationError

            raise ConfigurationError(f"model {name!r} is not a manipulator; manipulators are robot3r, kuka_lwr")
        _DESIGN[key] = (model, model.design_model(g0))
    return _DESIGN[key][1]


def robot_plant(name: str) -> _RobotModel:
    """The (cached) plant model object of a manipulator, for its symbols (end effector, kinetic energy)."""
    robot_design_model(name)
    return _DESIGN[(name, 9.81)][0]


_DESIGN: dict = {}
