"""Run-time assurance filters as flown on real aircraft: ground-collision avoidance, geofencing, separation.

* :mod:`~testbed.rta.terrain`: digital elevation grids (ridge, box canyon, sloping valley, rolling hills);
* :mod:`~testbed.rta.fence`: convex keep-in / keep-out zones with altitude bands, composed by smooth extrema;
* :mod:`~testbed.rta.model`: the point-mass design model with bank-to-turn, the command shaper, the backup
  (escape) manoeuvres;
* :mod:`~testbed.rta.engine`: the filter step (predicted escapes, the best one kept, blending, hand-back), in
  Python and in generated C;
* :mod:`~testbed.rta.blocks`: co-simulation blocks (the filter, the terrain, pilots, the traffic link).
"""

from testbed.rta.engine import RTAConfig, RTAFilter
from testbed.rta.fence import Fence, Zone
from testbed.rta.model import AircraftModel, Backup, Shaper
from testbed.rta.terrain import ElevationGrid, make_terrain

__all__ = ["AircraftModel", "Backup", "ElevationGrid", "Fence", "RTAConfig", "RTAFilter", "Shaper", "Zone",
           "make_terrain"]
