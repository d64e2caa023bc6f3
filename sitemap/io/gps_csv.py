"""``gps.csv``: GPS fixes of a survey directory.

Header row with ``time,lat,lon,alt`` and optionally ``std_east,std_north,std_up``
(metres) and ``fix`` (0 none, 1 single, 2 float RTK, 4 fixed RTK; 5, the NMEA
code for float RTK, is read as 2). ``alt`` is the WGS84 ellipsoidal height.
Rows with fix 0 may leave the position empty or NaN (an outage). Empty std
cells stay NaN and zero stays zero: registration floors them. Without a ``fix``
column a row with a position counts as 1 (single: quality unknown), else 0.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from sitemap.errors import SitemapError
from sitemap.types import GpsFixes

REQUIRED = ("time", "lat", "lon", "alt")
OPTIONAL_STD = ("std_east", "std_north", "std_up")
FIX_CODES = {0: 0, 1: 1, 2: 2, 4: 4, 5: 2}


def _number(cell: str, path: Path, line: int, column: str, allow_empty: bool) -> float:
    cell = cell.strip()
    if cell == "":
        if allow_empty:
            return math.nan
        raise SitemapError(f"line {line}: empty {column}", path)
    try:
        return float(cell)
    except ValueError:
        raise SitemapError(f"line {line}: {column} {cell!r} is not a number", path) from None


def read_gps_csv(path: str | Path) -> GpsFixes:
    """Parse ``gps.csv``; SitemapError naming the file and line on any problem."""
    path = Path(path)
    if not path.is_file():
        raise SitemapError("GPS file not found", path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise SitemapError("not a text CSV file", path) from None
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror})", path) from exc
    if not text.strip():
        raise SitemapError("empty GPS file (expected a header time,lat,lon,alt and one row a fix)", path)

    rows = csv.reader(io.StringIO(text))
    header = [h.strip().lower() for h in next(rows)]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise SitemapError(f"missing column(s) {', '.join(missing)} (header: {','.join(header)}; need time,lat,lon,alt)", path)
    col = {name: header.index(name) for name in (*REQUIRED, *OPTIONAL_STD, "fix") if name in header}

    time, lat, lon, h, std, fix = [], [], [], [], [], []
    for line, row in enumerate(rows, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise SitemapError(f"line {line}: {len(row)} values for {len(header)} columns", path)
        t = _number(row[col["time"]], path, line, "time", allow_empty=False)
        if "fix" in col:
            f = _number(row[col["fix"]], path, line, "fix", allow_empty=False)
            if f not in FIX_CODES:
                raise SitemapError(f"line {line}: unknown fix code {row[col['fix']].strip()!r} (use 0, 1, 2, 4 or 5)", path)
            f = FIX_CODES[int(f)]
        else:
            f = None
        pos = [_number(row[col[c]], path, line, c, allow_empty=True) for c in ("lat", "lon", "alt")]
        if f is None:
            f = 1 if all(math.isfinite(v) for v in pos) else 0
        if f > 0 and not all(math.isfinite(v) for v in pos):
            raise SitemapError(f"line {line}: fix {f} without a position (empty positions need fix 0)", path)
        if math.isfinite(pos[0]) and abs(pos[0]) > 90 or math.isfinite(pos[1]) and abs(pos[1]) > 180:
            raise SitemapError(f"line {line}: lat/lon {pos[0]}, {pos[1]} out of range (degrees WGS84)", path)
        s = [_number(row[col[c]], path, line, c, allow_empty=True) if c in col else math.nan for c in OPTIONAL_STD]
        if any(v < 0 for v in s):
            raise SitemapError(f"line {line}: negative std", path)
        time.append(t)
        lat.append(pos[0])
        lon.append(pos[1])
        h.append(pos[2])
        std.append(s)
        fix.append(f)

    if not time:
        raise SitemapError("no GPS fixes (header only)", path)
    t = np.asarray(time, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise SitemapError(f"line {int(np.flatnonzero(~np.isfinite(t))[0]) + 2}: time is not finite", path)
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        kind = "duplicate" if d[i] == 0 else "non-monotonic"
        raise SitemapError(f"{kind} GPS times: {t[i + 1]:.6f} after {t[i]:.6f} (fix {i + 2})", path)
    return GpsFixes(
        time=t,
        lat=np.asarray(lat, dtype=np.float64),
        lon=np.asarray(lon, dtype=np.float64),
        h=np.asarray(h, dtype=np.float64),
        std=np.asarray(std, dtype=np.float64).reshape(-1, 3),
        fix=np.asarray(fix, dtype=np.int32),
        source=str(path),
    )


def write_gps_csv(path: str | Path, gps: GpsFixes) -> None:
    """Write fixes as ``gps.csv`` (atomically), full float64 precision."""
    from sitemap.io.atomic import write_text_atomic

    out = io.StringIO()
    out.write("time,lat,lon,alt,std_east,std_north,std_up,fix\n")

    def fmt(v: float) -> str:
        return "" if not math.isfinite(v) else repr(float(v))

    for i in range(len(gps)):
        vals = [gps.time[i], gps.lat[i], gps.lon[i], gps.h[i], *gps.std[i]]
        out.write(",".join(fmt(v) for v in vals) + f",{int(gps.fix[i])}\n")
    write_text_atomic(path, out.getvalue())
