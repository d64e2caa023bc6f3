"""The final dig-order stage: the exact audit of the whole stand sequence, its repairs and the gap stands.

Once every area is planned and ordered, the stands of all areas form one sequence
(:class:`planning.coverage.sequence.StandSequence`). The exact evaluation
(:class:`planning.dig_order.exact.DugGroundAudit`) judges it in the plane; a stand on
ground dug before it gets a closing stand, a move or is dropped
(:func:`audit_dug_ground`); the gap stands fill ground no dig zone reaches, and a
second audit confirms the result (:func:`finish_sequence`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from shapely.geometry.base import BaseGeometry

from planning.config import PlannerConfig
from planning.coverage.collision import Blocker
from planning.coverage.dug_ground import closing_stand
from planning.coverage.gap_stands import GapConfig, add_gap_stands
from planning.coverage.objective import weights_of
from planning.coverage.sequence import StandSequence
from planning.dig_order.exact import DugGroundAudit
from sitemap.machine import MachineProfile


@dataclass(frozen=True)
class FinalSequence:
    """The product of the final stage: the θ plans with the edited patterns, and counts."""

    plans: list  # ThetaPlan | None per area
    touched: frozenset[int]  # areas whose patterns the stage changed
    n_on_dug: int  # stands the audit still finds on dug ground
    n_gap: int  # gap stands added
    n_dropped: int  # stands dropped
    warnings: list[str] = field(default_factory=list)


def finish_sequence(machine: MachineProfile, config: PlannerConfig, dig: BaseGeometry, plans: list, order: list[int], static: Blocker) -> FinalSequence:
    """Audit and repair the sequence of ``plans`` in ``order`` over the dig ground
    ``dig``, add the gap stands, audit again; the input plans are not changed."""
    audit = DugGroundAudit(machine, dig, config.dug_check_shrink_m, config.dug_audit_tolerance_m)
    seq = StandSequence(machine, config, plans, order, static)
    n_gap = 0
    # Repair first, while there is room round the slivers; gap stands never put a stand
    # on dug ground, the second audit confirms it.
    _, _, n_drop0 = audit_dug_ground(audit, seq, config.dug_audit_max_stands)
    if config.gap_stands:
        w = weights_of(machine, config)
        budget = max(200, int(config.gap_stands_per_ha * dig.area / 1e4))
        gap = GapConfig(sample_m=config.coverage_sample_m, min_gain_m2=w.c_n / max(w.c_a, 1e-9), max_stands=budget)
        n_gap = add_gap_stands(machine, dig, audit, seq.poses, seq.ends, seq.free, seq.insert, static.parts, gap)
    warnings, n_on_dug, n_drop1 = audit_dug_ground(audit, seq, config.dug_audit_max_stands)
    if n_drop0 + n_drop1:
        warnings.append(
            f"{n_drop0 + n_drop1} base pose(s) dropped: they stood on ground other stands dig earlier, and no closing "
            "stand or move cleared it (the ground only they reached is left to gap stands)"
        )
    return FinalSequence(seq.plans(), frozenset(seq.touched), n_on_dug, n_gap, n_drop0 + n_drop1, warnings)


def audit_dug_ground(audit: DugGroundAudit, seq: StandSequence, max_stands: int) -> tuple[list[str], int, int]:
    """The final audit of the whole sequence (all areas, execution order) in the plane
    (:mod:`planning.coverage.dug_ground`): a stand on ground dug before it - a sliver
    the search's grid stepped over - gets a closing stand after the last stand over
    that ground, at a pattern end, or else moves along its lane, or else is dropped
    with the fewest stands of its lane run. Returns warnings, the number of stands
    left on dug ground and the number dropped."""
    pending = [r.index for r in audit.residues(seq.poses)]
    failed: list[int] = []
    budget = max_stands
    n_dropped = 0
    while pending:
        i = pending.pop(0)
        res = audit.residues(seq.poses, only=[i])
        while res and budget > 0:
            budget -= 1
            found = closing_stand(audit, seq.poses, res[0], seq.ends, seq.free)
            if found is not None:
                at, added = found
                for q, stand in enumerate(added):
                    seq.insert(at + q, stand)
                m = len(added)
                pending = [p + m if p >= at else p for p in pending]
                failed = [p + m if p >= at else p for p in failed]
                i = i + m if i >= at else i
            elif not seq.shift(audit, i) and not any(seq.shift(audit, j, fix=i) for j in res[0].reachers):
                # Neither a closing stand, nor moving it or an earlier stand reaching
                # under it: everything round it is dug (a lane end among other areas'
                # reach). Drop stands of its lane; the count on dug ground only falls.
                gone = seq.drop(audit, i)
                if gone is None:
                    break
                lo, cnt, exposed = gone
                n_dropped += cnt
                pending = [p - cnt if p >= lo + cnt else p for p in pending if not lo <= p < lo + cnt]
                failed = [p - cnt if p >= lo + cnt else p for p in failed if not lo <= p < lo + cnt]
                if exposed:  # stands the drop put on dug ground: repaired in turn
                    pending = sorted(set(pending) | ({r.index for r in audit.residues(seq.poses)} - set(failed)))
                res = []
                break
            res = audit.residues(seq.poses, only=[i])
        if res:
            failed.append(i)
    left = audit.residues(seq.poses)  # the whole sequence once more: the repairs were tested locally
    warnings = []
    if left:
        warnings.append(
            f"{len(left)} base pose(s) stand on ground an earlier pose digs and no later one reaches "
            f"(first: pose {left[0].index}); no closing stand was found for them"
        )
    return warnings, len(left), n_dropped


__all__ = ["FinalSequence", "audit_dug_ground", "finish_sequence"]
