"""Plant models defined once in casadi: design models for the filters and sources of the FMUs.

``MODELS`` maps the model name (also the FMU model identifier) to a
zero-argument factory; :func:`get_model` builds one.
"""

from __future__ import annotations

from collections.abc import Callable

from testbed.core.errors import ConfigurationError
from testbed.models.acc import ACCModel
from testbed.models.base import PlantModel, SimulationTrace, Variable, n_substeps, piecewise_linear
from testbed.models.cav import CAVModel
from testbed.models.first_order import FirstOrderPlantModel
from testbed.models.helicopter import HelicopterHoverModel
from testbed.models.missile import MissileModel
from testbed.models.missile_planar import MissilePlanarModel
from testbed.models.point_mass import PointMassModel
from testbed.models.quadcopter import QuadcopterModel
from testbed.models.robots import KukaLWRModel, Robot3RModel
from testbed.models.satellites import TwoSatellitesModel
from testbed.models.uam import UAMModel

#: models that get FMUs (name -> factory)
MODELS: dict[str, Callable[[], PlantModel]] = {
    "missile": MissileModel,
    "uam": UAMModel,
    "point_mass": PointMassModel,
    "first_order_plant": FirstOrderPlantModel,
    "two_satellites": TwoSatellitesModel,
    "missile_planar": MissilePlanarModel,
    "helicopter_hover": HelicopterHoverModel,
    "quadcopter": QuadcopterModel,
    "robot3r": Robot3RModel,
    "kuka_lwr": KukaLWRModel,
    "acc": ACCModel,
    "cav": CAVModel,
}


def get_model(name: str) -> PlantModel:
    """Build the model ``name`` (one of :data:`MODELS`, or ``"missile_sp"`` for the actuator-less missile)."""
    if name == "missile_sp":
        return MissileModel(actuator=False)
    try:
        return MODELS[name]()
    except KeyError:
        raise ConfigurationError(f"unknown model {name!r}; models are {sorted(MODELS)}") from None


__all__ = [
    "ACCModel", "CAVModel", "FirstOrderPlantModel", "HelicopterHoverModel", "KukaLWRModel", "MODELS", "MissileModel",
    "MissilePlanarModel", "PlantModel", "PointMassModel", "QuadcopterModel", "Robot3RModel", "SimulationTrace",
    "TwoSatellitesModel", "UAMModel", "Variable", "get_model", "n_substeps", "piecewise_linear",
]
