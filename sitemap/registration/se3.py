"""SE(3) helpers on 4x4 matrices, through GTSAM's Pose3 exponential map."""

from __future__ import annotations

import gtsam
import numpy as np


def log(T: np.ndarray) -> np.ndarray:
    """Twist (rx, ry, rz, tx, ty, tz) of a 4x4 pose (GTSAM's ordering)."""
    return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(np.asarray(T, dtype=np.float64))))


def exp(xi: np.ndarray) -> np.ndarray:
    return gtsam.Pose3.Expmap(np.asarray(xi, dtype=np.float64)).matrix()


def scale(T: np.ndarray, f: float) -> np.ndarray:
    """The motion ``T`` scaled by ``f`` along its geodesic: exp(f log T)."""
    if f == 1.0:
        return np.asarray(T, dtype=np.float64)
    return exp(f * log(T))


def inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def angle_deg(T: np.ndarray) -> float:
    """Rotation angle of a pose in degrees."""
    c = (np.trace(T[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def interpolate(T0: np.ndarray, T1: np.ndarray, f: float) -> np.ndarray:
    """Pose a fraction ``f`` of the way from T0 to T1 (geodesic in the body frame)."""
    return T0 @ scale(inv(T0) @ T1, f)


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``T`` applied to N x 3 ``points`` (float64 out)."""
    # 3 x 3 @ 3 x N: the N x 3 @ 3 x 3 product is 3-10x slower in numpy
    out = T[:3, :3] @ points.T
    out += T[:3, 3, None]
    return np.ascontiguousarray(out.T)
