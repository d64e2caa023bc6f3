"""The second pass of ``register``: every used sweep deskewed with the final trajectory into
the running voxel map, then statistical outlier removal."""

from __future__ import annotations

import numpy as np

from sitemap.io.survey import Survey
from sitemap.registration import se3
from sitemap.registration.config import RegisterConfig
from sitemap.registration.mapping import VoxelMap, remove_outliers
from sitemap.registration.odometry import Odometry, RangeKeeper
from sitemap.registration.odometry_pass import OdometryRun
from sitemap.registration.progress import ProgressFn, no_progress
from sitemap.registration.sweepcache import SweepCache
from sitemap.types import Sweep


def map_pass(
    survey: Survey,
    odo: Odometry,
    run: OdometryRun,
    enu_poses: np.ndarray,
    cfg: RegisterConfig,
    progress: ProgressFn = no_progress,
    cache: SweepCache | None = None,
    time_offset_s: float | None = None,
) -> VoxelMap:
    """Second pass: deskew each sweep with the final trajectory, into the running voxel map.

    ``enu_poses``: the pose of every used sweep at its ``Sweep.time``. Sweeps come from
    ``cache`` when given (the first pass stored them), else are read again. Returns the
    voxel map (ENU). ``time_offset_s``: the GPS time offset for the points' GPS-clock times
    (the estimated one; default ``survey.yaml``'s).
    """
    row_of = {int(idx): r for r, idx in enumerate(run.indices)}
    # Intensity and GPS time of every return ride along (their voxel means go into map.laz).
    vm = VoxelMap(cfg.mapping.voxel_m, cfg.mapping.chunk_points, attributes=2)
    keeper = RangeKeeper(odo.kiss.config)
    offset = survey.config.time_offset_s if time_offset_s is None else float(time_offset_s)
    n = len(survey)
    m = len(run.times)
    sweeps = cache.sweeps() if cache is not None else survey.sweeps(step=cfg.mapping.sweep_step)
    for sweep in sweeps:
        r = row_of.get(int(sweep.index))
        if r is not None:
            a, b = (r, r + 1) if r + 1 < m else (r - 1, r)
            motion = se3.inv(enu_poses[a]) @ enu_poses[b]
            pts, kept = keeper.deskew(sweep, motion, float(run.sweep_times[b] - run.sweep_times[a]), cfg.odometry.deskew)
            vm.add(se3.apply(enu_poses[r], pts), _point_values(sweep, kept, offset))
        progress("mapping", sweep.index + 1, n)
    progress("mapping", n, n)
    vm.flush()
    return vm


def _point_values(sweep: Sweep, kept: np.ndarray, time_offset_s: float) -> np.ndarray:
    """N x 2 (intensity, GPS-clock time) of the sweep's kept points; NaN intensity when it has none."""
    n = int(kept.sum())
    inten = sweep.intensity[kept] if sweep.intensity is not None and sweep.intensity.shape[0] == kept.shape[0] else np.full(n, np.nan)
    timed = sweep.times is not None and sweep.times.shape[0] == kept.shape[0]
    t = sweep.time + (sweep.times[kept] if timed else np.zeros(n))
    return np.column_stack([inten, t - time_offset_s])


def filtered_map(vm: VoxelMap, cfg: RegisterConfig) -> tuple[np.ndarray, np.ndarray]:
    """The voxel map's centroids without statistical outliers (N x 3 ENU) and the mask
    of the voxels kept (for their per-voxel means)."""
    m = cfg.mapping
    cells = vm.cells(m.outlier_grid_m) if m.outlier_grid_m is not None else None
    cent = vm.centroids()
    keep = remove_outliers(cent, m.outlier_neighbors, m.outlier_std_ratio, weights=vm.counts, cells=cells)
    del cells
    # cent is the N x 3 view of 3 x N rows: gather whole rows (a strided row gather is slow)
    return cent.T[:, keep].T, keep
