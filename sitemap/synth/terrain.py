"""The analytic bare earth of the simulated site: slope, undulation, the old pit and the soil piles."""

from __future__ import annotations

import math

import numpy as np

from sitemap.synth.world_config import Rect, WorldConfig


def smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def rect_distance(x: np.ndarray, y: np.ndarray, r: Rect) -> np.ndarray:
    """Euclidean distance from points to an axis-aligned rectangle (0 inside)."""
    dx = np.maximum(np.maximum(r.xmin - x, x - r.xmax), 0.0)
    dy = np.maximum(np.maximum(r.ymin - y, y - r.ymax), 0.0)
    return np.hypot(dx, dy)


class Terrain:
    """The analytic bare-earth height z(x, y) the terrain mesh samples."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0x7E44]))
        lo, hi = cfg.noise_wavelength_m
        n = cfg.noise_modes
        wl = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        ang = rng.uniform(0, 2 * np.pi, n)
        self.k = np.column_stack([np.cos(ang), np.sin(ang)]) * (2 * np.pi / wl)[:, None]
        self.phase = rng.uniform(0, 2 * np.pi, n)
        amp = wl / wl.sum()  # longer waves carry more height, like natural terrain
        self.amp = amp * cfg.noise_amplitude_m * math.sqrt(2.0) / math.sqrt(np.sum(amp**2))
        nr = 12
        wlr = rng.uniform(3.0, 6.0, nr)
        angr = rng.uniform(0, 2 * np.pi, nr)
        self.kr = np.column_stack([np.cos(angr), np.sin(angr)]) * (2 * np.pi / wlr)[:, None]
        self.phr = rng.uniform(0, 2 * np.pi, nr)
        self.ampr = np.full(nr, cfg.roughness_m * math.sqrt(2.0 / nr))
        cx = 0.5 * (cfg.pit_floor.xmin + cfg.pit_floor.xmax)
        cy = 0.5 * (cfg.pit_floor.ymin + cfg.pit_floor.ymax)
        self.pit_floor_z = float(self.base(np.array([cx]), np.array([cy]))[0]) - cfg.pit_depth

    def _modes(self, x: np.ndarray, y: np.ndarray, k: np.ndarray, ph: np.ndarray, amp: np.ndarray) -> np.ndarray:
        arg = x[..., None] * k[:, 0] + y[..., None] * k[:, 1] + ph
        return np.cos(arg) @ amp

    def base(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Undisturbed terrain: slope + undulation, faded out over the flat area and the pit."""
        c = self.cfg
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        d = np.minimum(rect_distance(x, y, c.flat_area), rect_distance(x, y, self._pit_zone()))
        w = smoothstep(d / c.flat_blend_m)
        noise = self._modes(x, y, self.k, self.phase, self.amp) + self._modes(x, y, self.kr, self.phr, self.ampr)
        return c.slope[0] * x + c.slope[1] * y + w * noise

    def _pit_zone(self) -> Rect:
        m = self.cfg.pit_depth / math.tan(math.radians(self.cfg.pit_slope_deg)) + 1.0
        f = self.cfg.pit_floor
        return Rect(xmin=f.xmin - m, ymin=f.ymin - m, xmax=f.xmax + m, ymax=f.ymax + m)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bare earth: base terrain, the pit cut into it, the soil piles on top."""
        c = self.cfg
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = self.base(x, y)
        cut = self.pit_floor_z + math.tan(math.radians(c.pit_slope_deg)) * rect_distance(x, y, c.pit_floor)
        z = np.minimum(z, cut)
        for p in c.piles:
            cy, sy = math.cos(math.radians(p.yaw_deg)), math.sin(math.radians(p.yaw_deg))
            u = ((x - p.x) * cy + (y - p.y) * sy) / p.a
            v = (-(x - p.x) * sy + (y - p.y) * cy) / p.b
            r = np.minimum(np.hypot(u, v), 1.0)
            z = z + p.height * 0.5 * (1.0 + np.cos(np.pi * r))
        return z
