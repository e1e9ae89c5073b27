"""Safe direct adaptive control: MRAC with reference-level safety filters.

Source: Autenrieb, Fisher and Annaswamy, *Enforcing Safety under
Uncertainty: Control Barrier Functions for Adaptive Flight Control Systems*
(seed ``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``, part 2).

* :mod:`testbed.adaptive.design` - plant class with its uncertainty, reference
  model (LQR / pole placement), Lyapunov ``P``, ideal gains, projection bounds;
* :mod:`testbed.adaptive.mrac` - the MRAC block;
* :mod:`testbed.adaptive.projection` - projection operators;
* :mod:`testbed.adaptive.reference_barriers` - barriers and their HOCBF chain on the reference model;
* :mod:`testbed.adaptive.reference_filters` - the six reference-level filter forms;
* cases: :mod:`testbed.adaptive.formation` (agents kept apart by EBR), :mod:`testbed.adaptive.quadcopter`
  (the quadcopter's inner loop under MRAC).
"""

from testbed.adaptive.design import (
    MRACDesign,
    PlantClass,
    build_design,
    design_mrac,
    linear_plant_class,
    missile_plant_class,
    point_mass_plant_class,
)
from testbed.adaptive.mrac import MRACBlock, adaptive_rates, lyapunov_value
from testbed.adaptive.projection import BoxProjection, NoProjection
from testbed.adaptive.reference_barriers import AffineBarrier, PillarBarrier, barrier_from_spec
from testbed.adaptive.reference_filters import (
    FORMS,
    EBRFilter,
    EBSBFilter,
    EBSFFilter,
    ReferenceFilter,
    RobustSOCPFilter,
    StandardFilter,
    StaticBufferFilter,
    make_reference_filter,
)

__all__ = [
    "FORMS", "AffineBarrier", "BoxProjection", "EBRFilter", "EBSBFilter", "EBSFFilter", "MRACBlock", "MRACDesign",
    "NoProjection", "PillarBarrier", "PlantClass", "ReferenceFilter", "RobustSOCPFilter", "StandardFilter",
    "StaticBufferFilter", "adaptive_rates", "barrier_from_spec", "build_design", "design_mrac",
    "linear_plant_class", "lyapunov_value", "make_reference_filter", "missile_plant_class",
    "point_mass_plant_class",
]
