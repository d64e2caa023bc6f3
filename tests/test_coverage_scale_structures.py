"""The structures that keep the global planner linear at city scale give the answers of the direct forms.

* the dug cells of a visiting order (:class:`planning.coverage.collision.DugCells`): after
  each cell, the boxes it says overlap the cells dug so far are those that overlap
  their union shrunk by ``DUG_TOL`` (shapely's union and buffer, the direct form);
* the final audit's residues of a few stands (:meth:`DugGroundAudit.residues` with
  ``only``, judged among the stands within reach) equal those of the whole sequence,
  and the stands they flag include every one a fine grid of the definition flags.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import box
from test_coverage_dig_order import on_dug_reference

from planning.coverage.collision import DUG_TOL, Blocker, DugCells
from planning.dig_order.exact import DugGroundAudit
from sitemap.machine import MachineProfile

M = MachineProfile()


def test_dug_cells_see_what_the_union_of_the_cells_dug_so_far_covers():
    # A strip of 12 cells sharing edges (as a boustrophedon decomposition's do), dug in a shuffled order.
    cells = [box(3 * i, 0, 3 * i + 3, 10 + (i % 3)) for i in range(12)]
    rng = np.random.default_rng(5)
    order = rng.permutation(12).tolist()
    x, y, w, h = rng.uniform(-2, 38, 400), rng.uniform(-2, 14, 400), rng.uniform(0.2, 2, 400), rng.uniform(0.2, 2, 400)
    boxes = shapely.box(x - w, y - h, x + w, y + h)
    dug = DugCells(cells)
    n_hit = 0
    for k, c in enumerate(order):
        view = dug.dig(c)
        truth = shapely.intersects(shapely.union_all([cells[j] for j in order[: k + 1]]).buffer(-DUG_TOL), boxes)
        assert view.hits(boxes).tolist() == truth.tolist(), k
        assert view.hits_boxes(0.0, boxes).tolist() == truth.tolist()
        assert bool(view) and bool(Blocker(None)) is False
        n_hit += int(truth.sum())
    assert 0 < n_hit < 12 * len(boxes)  # some boxes meet the dug cells, some do not


def test_residues_of_a_few_stands_are_those_of_the_whole_sequence():
    area = box(0, 0, 60, 20)
    audit = DugGroundAudit(M, area, shrink=0.1)
    rng = np.random.default_rng(17)
    poses = np.column_stack([rng.uniform(0, 60, 40), rng.uniform(0, 20, 40), rng.uniform(-math.pi, math.pi, 40)])
    whole = {r.index: r for r in audit.residues(poses)}
    grid = set(np.flatnonzero(on_dug_reference(area, poses, sample=0.2, shrink=0.1)).tolist())
    assert grid <= set(whole) and len(grid) > 3
    clear = [i for i in range(len(poses)) if i not in whole][:6]
    for i in sorted(whole) + clear:
        (got,) = audit.residues(poses, only=[i]) or [None]
        if i not in whole:
            assert got is None
            continue
        assert got.index == i and got.reachers == whole[i].reachers
        assert abs(got.geometry.area - whole[i].geometry.area) < 1e-9


def test_grid_points_built_row_by_row_are_the_whole_grids_inside_points():
    from shapely.geometry import Point

    from planning.dig_order.grid import grid_points

    area = Point(0, 0).buffer(30).difference(Point(5, 5).buffer(8))
    px, py = grid_points(area, 0.25, rows=17)  # 17 rows a block: blocks end mid-circle
    x0, y0, x1, y1 = area.bounds
    gx, gy = np.meshgrid(np.arange(x0 + 0.125, x1, 0.25), np.arange(y0 + 0.125, y1, 0.25))
    inside = shapely.contains_xy(area, gx, gy)  # the direct form: one mesh over the box
    assert np.array_equal(px, gx[inside]) and np.array_equal(py, gy[inside])
    assert abs(len(px) * 0.25**2 - area.area) < 0.01 * area.area
