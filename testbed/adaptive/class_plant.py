"""A plant of the adaptive plant class as a Python block (tests and quick studies without an FMU).

Simulates ``z' = A0 z + B (lam v - W(x) theta)`` (:class:`~testbed.adaptive.design.PlantClass`)
with classical RK4 at the block's step (inputs held), with the true ``lam``
and ``theta`` switching once at ``t_fault`` (a fault: loss of control
effectiveness, changed stiffness or damping).  Inputs are the plant's input
names, outputs its state names; no direct feedthrough.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from testbed.adaptive.design import PlantClass
from testbed.blocks.sources import TIME_TOL
from testbed.core.block import Port, PythonBlock
from testbed.core.errors import ConfigurationError

__all__ = ["ClassPlantBlock"]


class ClassPlantBlock(PythonBlock):
    """The plant class with true parameters, optionally changing at ``t_fault``.

    Parameters
    ----------
    name : str
        Block name.
    plant : PlantClass
        Structure (``A0``, ``B``, regressor, trim).
    lam, theta : float, sequence of float
        True effectiveness and parameters before the fault.
    x0 : sequence of float, optional
        Initial absolute state (default the trim point).
    t_fault : float, optional
        Time of the parameter change, s.
    lam_fault, theta_fault : optional
        Values from ``t_fault`` on (default: unchanged).
    step_size : float, optional
        RK4 step, s.
    """

    def __init__(self, name: str, plant: PlantClass, *, lam: float, theta: Sequence[float] = (),
                 x0: Sequence[float] | None = None, t_fault: float | None = None, lam_fault: float | None = None,
                 theta_fault: Sequence[float] | None = None, step_size: float | None = None) -> None:
        inputs = [Port(nm, u, float(plant.u_trim[i])) for i, (nm, u) in
                  enumerate(zip(plant.input_names, plant.input_units))]
        outputs = [Port(nm, u) for nm, u in zip(plant.state_names, plant.state_units)]
        super().__init__(name, inputs, outputs, feedthrough=False, step_size=step_size)
        self.plant = plant
        th = np.asarray(theta, float).reshape(-1)
        if th.size != plant.q:
            raise ConfigurationError(f"plant {name!r}: theta needs {plant.q} values, got {th.size}")
        self.before = (float(lam), th)
        self.after = (float(lam if lam_fault is None else lam_fault),
                      th if theta_fault is None else np.asarray(theta_fault, float).reshape(-1))
        self.t_fault = None if t_fault is None else float(t_fault)
        self.x0 = plant.x_trim.copy() if x0 is None else np.asarray(x0, float).reshape(plant.n)
        self.x = self.x0.copy()

    def initialize(self, t0: float) -> None:
        self.x = self.x0.copy()

    def parameters_at(self, t: float) -> tuple[float, np.ndarray]:
        """``(lam, theta)`` of the plant at time ``t`` [s]: the values after the fault from ``t_fault`` on.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        tuple
            ``lam`` (float) and ``theta`` (ndarray, shape (q,)).
        """
        if self.t_fault is not None and t >= self.t_fault - TIME_TOL:
            return self.after
        return self.before

    def outputs_at(self, t: float, u: list[float]) -> list[float]:
        return self.x.tolist()

    def update(self, t: float, h: float, u: list[float]) -> None:
        lam, th = self.parameters_at(t)
        f = self.plant.xdot
        x, v = self.x, np.asarray(u, float)
        k1 = f(x, v, lam, th)
        k2 = f(x + 0.5 * h * k1, v, lam, th)
        k3 = f(x + 0.5 * h * k2, v, lam, th)
        k4 = f(x + h * k3, v, lam, th)
        self.x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
