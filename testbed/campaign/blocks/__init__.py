"""Block kinds of the campaign file, by family, and the ``BlockConfig`` union over all of them.

plants (JSBSim, FMU, Python class), signals (sources, faults, basic blocks), envelope (pitch envelope
protection), filters (CBF filters and their cases), adaptive (MRAC, reference filters), predictive
(PB-CBF, PCBF, PACBF/RACBF and their cases), rta (run-time assurance: Auto-GCAS, geofence, collision avoidance
and their cases), ssp (an SSP system as one block), robots (the manipulators of Maiani et al.), survey (the survey's
feasibility constraint, PACBF and event-driven CBF on any design model).
"""

from typing import Annotated, Union

from pydantic import Field

from testbed.campaign.blocks import (  # noqa: F401 - importing a family registers its kinds
    adaptive,
    envelope,
    filters,
    jsbsim_script,
    monitors,
    plants,
    predictive,
    predictive_cases,
    robots,
    rta,
    signals,
    ssp,
    survey,
    traffic,
    vehicles,
)
from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register, registered_kinds

BlockConfig = Annotated[Union[tuple(registered_kinds().values())], Field(discriminator="kind")]  # noqa: UP007

__all__ = ["BlockConfig", "BlockConfigBase", "BuildContext", "register", "registered_kinds"]
