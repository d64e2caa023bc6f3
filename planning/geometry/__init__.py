"""Machine geometry shared by every planner stage: footprints and dig-zone reach.

:mod:`planning.geometry.footprint` - the chassis rectangle at a pose: the point test
(which ground a stand stands on), its polygon and vectorised polygons of many poses.
:mod:`planning.geometry.zones` - the dig zones' annular sectors: the polar point test
(optionally grown by a margin) and polygons that contain, or are contained in, the
exact sectors. :mod:`planning.workspace` builds the workspace polygons and the lane
and pose spacings on these.

Poses are ``(x, y, yaw)`` in the plan's projected CRS (metres), yaw counter-clockwise
from +x; in the machine frame x points forward and y left.
"""
