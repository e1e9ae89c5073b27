"""Barrier definitions on a control-affine design model.

Build a :class:`DesignModel` (casadi SX dynamics ``x' = f + g u``), define
barriers on it (:class:`ZeroingCBF` finds the relative degree and builds the
HOCBF chain; :class:`ExponentialCBF`, :class:`ReciprocalCBF`,
:class:`EnergyCBF`, :class:`EnergyReciprocalCBF`, :class:`VelocityExponentialCBF`, :class:`FeasibilityCBF`,
:class:`CLF`; :class:`LimitCBF` on a shared :class:`LieChain` for pairs of
limits on one quantity), and hand them to :class:`testbed.filters.SafetyFilter`.
Every barrier builds into affine rows ``a(x) . u >= b(x)`` evaluated by one
casadi Function.
"""

from testbed.barriers.base import Barrier, BuiltBarrier
from testbed.barriers.cbf import CLF, ExponentialCBF, LieChain, LimitCBF, ReciprocalCBF, ZeroingCBF
from testbed.barriers.classk import ClassK, ExtendedClassK, Linear, Power, as_class_k
from testbed.barriers.compose import smooth_min
from testbed.barriers.energy import EnergyCBF, EnergyReciprocalCBF, VelocityExponentialCBF
from testbed.barriers.feasibility import FeasibilityCBF
from testbed.barriers.lie import is_identically_zero, lie_f, lie_f_k, lie_g, relative_degree
from testbed.barriers.model import DesignModel

__all__ = [
    "CLF", "Barrier", "BuiltBarrier", "ClassK", "DesignModel", "EnergyCBF", "EnergyReciprocalCBF",
    "ExponentialCBF", "ExtendedClassK", "FeasibilityCBF", "LieChain", "LimitCBF", "Linear", "Power", "ReciprocalCBF",
    "VelocityExponentialCBF",
    "ZeroingCBF",
    "as_class_k", "is_identically_zero", "lie_f", "lie_f_k", "lie_g", "relative_degree", "smooth_min",
]
