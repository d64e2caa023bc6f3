"""The few shared data types that flow between stages (mapping side).

``SiteGrid`` lives in :mod:`sitemap.grid`, ``MachineProfile`` in
:mod:`planning.machine`, ``Plan`` in :mod:`planning.plan`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


@dataclass
class Sweep:
    """One LiDAR sweep in the sensor frame.

    ``points``: N x 3 float64 (metres, sensor frame). ``times``: optional N
    per-point times in seconds after ``time`` (raw, not deskewed). ``time``:
    sweep time in seconds on the survey clock. ``source``: file or bag the sweep
    came from, for error messages and reports.
    """

    time: float
    points: np.ndarray
    times: np.ndarray | None = None
    source: str = ""
    index: int = 0
    intensity: np.ndarray | None = None  # N float32 return strengths on the LAS scale 0..65535


@dataclass
class GpsFixes:
    """GPS fixes as columns (one row a fix).

    ``lat``/``lon`` degrees WGS84, ``h`` ellipsoidal height (m); ``std`` N x 3
    (east, north, up) metres, NaN where unknown; ``fix``: 0 none, 1 single,
    2 float RTK, 4 fixed RTK (NMEA-style quality codes; 5 float is mapped to 2).
    """

    time: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    h: np.ndarray
    std: np.ndarray
    fix: np.ndarray
    source: str = ""

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def valid(self) -> np.ndarray:
        """Rows with a usable position (fix > 0 and finite coordinates)."""
        return (self.fix > 0) & np.isfinite(self.lat) & np.isfinite(self.lon) & np.isfinite(self.h)


@dataclass
class Trajectory:
    """Timed SE(3) poses in one named frame (``frame``: "ECEF", "ENU", "sensor"...).

    ``poses``: N x 4 x 4 float64, sensor-to-frame transforms.
    """

    times: np.ndarray
    poses: np.ndarray
    frame: str = "ECEF"
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def positions(self) -> np.ndarray:
        return self.poses[:, :3, 3]

    def interpolate(self, t: np.ndarray) -> np.ndarray:
        """Poses at times ``t`` (linear in translation, slerp in rotation; clamped at the ends)."""
        t = np.clip(np.asarray(t, dtype=np.float64), self.times[0], self.times[-1])
        out = np.tile(np.eye(4), (t.shape[0], 1, 1))
        if len(self) == 1:
            out[:] = self.poses[0]
            return out
        rots = Rotation.from_matrix(self.poses[:, :3, :3])
        out[:, :3, :3] = Slerp(self.times, rots)(t).as_matrix()
        for k in range(3):
            out[:, k, 3] = np.interp(t, self.times, self.poses[:, k, 3])
        return out

    def quaternions_xyzw(self) -> np.ndarray:
        return Rotation.from_matrix(self.poses[:, :3, :3]).as_quat()

    @classmethod
    def from_xyz_quat(cls, times: np.ndarray, xyz: np.ndarray, q_xyzw: np.ndarray, frame: str = "ECEF") -> Trajectory:
        poses = np.tile(np.eye(4), (len(times), 1, 1))
        poses[:, :3, :3] = Rotation.from_quat(q_xyzw).as_matrix()
        poses[:, :3, 3] = xyz
        return cls(np.asarray(times, dtype=np.float64), poses, frame)
