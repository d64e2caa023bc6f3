"""The dig-order predicate: which stand digs which ground, and who stands on dug ground.

Which stand digs a patch of ground is the local planner's choice; the only safe
reading of a pose sequence is that a patch is dug by the **last** stand whose dig
zones reach it. So, for a sequence of base poses (execution order):

* the **dig patch** of stand ``i`` is the dig ground its dig zones reach and no later
  stand's do: ``P_i = D ∩ Z_i \\ ∪_{k>i} Z_k``;
* the **dug-before region** at stand ``i`` is what the stands before it have dug:
  ``B_i = ∪_{j<i} P_j = D ∩ (∪_{j<i} Z_j) \\ ∪_{k≥i} Z_k``;
* stand ``i`` is **on dug ground** iff its footprint ``F_i`` meets ``B_i``
  (where the dig zones start beyond the footprint, as the default machine's do, this
  is ``F_i ∩ D ∩ ∪_{j<i} Z_j \\ ∪_{k>i} Z_k ≠ ∅``, what the evaluations test).

Two evaluations of this one definition, sharing :mod:`planning.geometry` (footprint
rectangle, dig-zone sectors):

* :class:`planning.dig_order.grid.DigOrderCheck` - on a grid of points of one area,
  with optional margins so a verdict holds on finer grids; the planner's search;
* :class:`planning.dig_order.exact.DugGroundAudit` - in the plane with polygons; the
  final verdict, the closing-stand repairs and the per-pose patches of the Plan.

The global planner's corner DP also keeps stands off whole cells visited before
(:class:`planning.coverage.collision.DugCells`, the cells dug so far): a cheaper, cell-level
shortcut of the same rule that the two evaluations above then refine.

:func:`planning.dig_order.plan.dug_before` and :func:`planning.dig_order.plan.patch_of`
read the regions back from a :class:`planning.plan.Plan` alone (the navigation and
local planners' entry points). :mod:`planning.dig_order.closing` is the one rule
for which stand closes a residue, applied by both evaluations' repairs.
"""

from __future__ import annotations

from planning.dig_order.exact import DugGroundAudit, Residue
from planning.dig_order.grid import PRIOR, UNREACHED, DigOrderCheck

__all__ = ["PRIOR", "UNREACHED", "DigOrderCheck", "DugGroundAudit", "Residue"]
