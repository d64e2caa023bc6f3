"""Navigation between base poses: RRT* over Reeds–Shepp curves (OMPL) on a per-leg occupancy map."""

from planning.navigation.config import NavigationConfig
from planning.navigation.legs import Leg, plan_legs
from planning.navigation.live import plan_leg_on_grid
from planning.navigation.occupancy import NavigationMap, map_from_geometry, map_from_site_grid
from planning.navigation.planner import LegResult, plan_leg

__all__ = [
    "Leg",
    "LegResult",
    "NavigationConfig",
    "NavigationMap",
    "map_from_geometry",
    "map_from_site_grid",
    "plan_leg",
    "plan_leg_on_grid",
    "plan_legs",
]
