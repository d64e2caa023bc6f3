"""CRS helpers: ECEF (EPSG:4978) <-> WGS84 3-D (EPSG:4979) <-> local ENU <-> UTM.

Every projection goes through pyproj. The only thing computed here by hand is the
rigid rotation between ECEF and a local East-North-Up tangent frame about an
origin whose ECEF position and geodetic latitude/longitude come from pyproj; a
rotation plus a translation is exact, so no accuracy is lost.

Absolute coordinates are always float64: at ECEF magnitudes (6.4e6 m) a float32
has 0.5 m spacing.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pyproj import CRS, Transformer

ECEF = CRS.from_epsg(4978)
WGS84_3D = CRS.from_epsg(4979)
WGS84_2D = CRS.from_epsg(4326)


@lru_cache(maxsize=32)
def transformer(src: str, dst: str) -> Transformer:
    """Cached always-xy transformer between two CRSs given as user strings (EPSG:xxxx or WKT)."""
    return Transformer.from_crs(CRS.from_user_input(src), CRS.from_user_input(dst), always_xy=True)


def lla_to_ecef(lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Geodetic latitude/longitude (deg) and ellipsoidal height (m) -> ECEF (N x 3, float64)."""
    x, y, z = transformer("EPSG:4979", "EPSG:4978").transform(
        np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64), np.asarray(h, dtype=np.float64)
    )
    return np.column_stack([np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(z)])


def ecef_to_lla(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF (N x 3) -> (lat deg, lon deg, ellipsoidal height m)."""
    xyz = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
    lon, lat, h = transformer("EPSG:4978", "EPSG:4979").transform(xyz[:, 0], xyz[:, 1], xyz[:, 2])
    return np.asarray(lat), np.asarray(lon), np.asarray(h)


def utm_crs_for(lat: float, lon: float) -> CRS:
    """The WGS84 UTM zone CRS containing a point (pyproj's own zone database)."""
    from pyproj.aoi import AreaOfInterest
    from pyproj.database import query_utm_crs_info

    infos = query_utm_crs_info(
        datum_name="WGS 84",
        area_of_interest=AreaOfInterest(west_lon_degree=lon, south_lat_degree=lat, east_lon_degree=lon, north_lat_degree=lat),
    )
    if not infos:  # poles: no UTM zone
        raise ValueError(f"no UTM zone for lat={lat}, lon={lon}")
    # Prefer the plain "WGS 84 / UTM zone NNX" (EPSG 326xx/327xx).
    infos = sorted(infos, key=lambda i: (not i.code.startswith(("326", "327")), i.code))
    return CRS.from_epsg(int(infos[0].code))


def enu_rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation R with columns = East, North, Up unit vectors in ECEF, so ecef = origin + R @ enu."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    east = np.array([-so, co, 0.0])
    north = np.array([-sl * co, -sl * so, cl])
    up = np.array([cl * co, cl * so, sl])
    return np.column_stack([east, north, up])


@dataclass(frozen=True)
class LocalFrame:
    """A local East-North-Up tangent frame anchored at a geodetic origin.

    ``origin_ecef`` is computed by pyproj from (lat, lon, h); ``R`` rotates ENU
    vectors into ECEF. Used by registration (optimise in ENU) and the simulator.
    """

    lat: float
    lon: float
    h: float
    origin_ecef: np.ndarray
    R: np.ndarray

    @classmethod
    def at(cls, lat: float, lon: float, h: float) -> LocalFrame:
        origin = lla_to_ecef(np.array([lat]), np.array([lon]), np.array([h]))[0]
        return cls(float(lat), float(lon), float(h), origin, enu_rotation(lat, lon))

    @classmethod
    def at_ecef(cls, xyz: np.ndarray) -> LocalFrame:
        lat, lon, h = ecef_to_lla(np.asarray(xyz, dtype=np.float64).reshape(1, 3))
        return cls.at(float(lat[0]), float(lon[0]), float(h[0]))

    # Both as 3 x 3 @ 3 x N: numpy's N x 3 @ 3 x 3 product takes a slow path for large N
    # (1.2 s against 0.04 s for a 2.4 M-point map).
    def enu_to_ecef(self, enu: np.ndarray) -> np.ndarray:
        enu = np.asarray(enu, dtype=np.float64)
        out = self.R @ enu.reshape(-1, 3).T
        out += self.origin_ecef[:, None]
        return np.ascontiguousarray(out.T).reshape(enu.shape)

    def ecef_to_enu(self, ecef: np.ndarray) -> np.ndarray:
        ecef = np.asarray(ecef, dtype=np.float64)
        d = ecef.reshape(-1, 3).T - self.origin_ecef[:, None]
        return np.ascontiguousarray((self.R.T @ d).T).reshape(ecef.shape)

    def lla_to_enu(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
        return self.ecef_to_enu(lla_to_ecef(lat, lon, h))

    def enu_to_lla(self, enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return ecef_to_lla(self.enu_to_ecef(np.atleast_2d(enu)))

    def pose_enu_to_ecef(self, T_enu: np.ndarray) -> np.ndarray:
        """4x4 pose(s) in ENU -> 4x4 pose(s) in ECEF (rigid change of frame)."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.origin_ecef
        return T @ T_enu

    def pose_ecef_to_enu(self, T_ecef: np.ndarray) -> np.ndarray:
        Tinv = np.eye(4)
        Tinv[:3, :3] = self.R.T
        Tinv[:3, 3] = -self.R.T @ self.origin_ecef
        return Tinv @ T_ecef
