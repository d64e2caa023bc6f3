"""The local excavation planner (paper §III-D, §IV-C): what to dig and where the soil goes at each base pose.

Online (the execution stack)::

    from planning.local import LocalPlanner, SiteInputs, pose_inputs

    site = SiteInputs.from_grid(SiteGrid.read("site.tif"))
    planner = LocalPlanner(site, pose_inputs(plan, site.grid, machine, site.dig), machine, seed=7)
    action = planner.next_action(live_elevation, pose_index=i)   # scoop | refine | dump | done

Offline (``sitemap excavate``): :func:`planning.local.simulate.excavate` runs the same
object over the soil simulation of :mod:`planning.soil`.
"""

from planning.local.config import LocalPlannerConfig
from planning.local.mask import SiteInputs, Workspace, build_workspace
from planning.local.plan_inputs import PoseInputs, pose_inputs
from planning.local.planner import Action, LocalPlanner
from planning.local.simulate import ExcavationResult, PoseRecord, excavate

__all__ = [
    "Action",
    "ExcavationResult",
    "LocalPlanner",
    "LocalPlannerConfig",
    "PoseInputs",
    "PoseRecord",
    "SiteInputs",
    "Workspace",
    "build_workspace",
    "excavate",
    "pose_inputs",
]
