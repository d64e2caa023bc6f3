"""A survey directory (CONTRACTS.md §1): ``scans/``, optional ``timestamps.txt``, ``gps.csv``, optional ``survey.yaml``.

Scan files sort by their numeric stem (``1718000000.100.pcd``), or naturally
(``scan_2`` before ``scan_10``) when stems are not numbers. Sweep times come
from ``timestamps.txt`` (one a line, in that order) or else from the stems.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.gps_csv import read_gps_csv
from sitemap.io.survey import Survey, SurveyConfig, load_survey_config
from sitemap.io.sweeps import RawCloud, check_strictly_increasing, make_sweep
from sitemap.types import Sweep


def _readers() -> dict[str, Callable[[Path], RawCloud]]:
    from sitemap.io.kitti import read_kitti
    from sitemap.io.pcd import read_pcd
    from sitemap.io.ply import read_ply
    from sitemap.io.scan_las import read_las

    return {".pcd": read_pcd, ".ply": read_ply, ".las": read_las, ".laz": read_las, ".bin": read_kitti}


SCAN_SUFFIXES = (".pcd", ".ply", ".las", ".laz", ".bin")


def _stem_time(p: Path) -> float | None:
    try:
        t = float(p.name[: -len(p.suffix)])
    except ValueError:
        return None
    return t if np.isfinite(t) else None


def _natural_key(p: Path) -> list:
    return [(0, int(tok), "") if tok.isdigit() else (1, 0, tok) for tok in re.split(r"(\d+)", p.name) if tok]


def list_scans(scans: Path) -> list[Path]:
    """Scan files of ``scans/`` in sweep order; SitemapError on unknown file types or none."""
    files = [p for p in scans.iterdir() if p.is_file() and not p.name.startswith(".")]
    unknown = sorted(p.name for p in files if p.suffix.lower() not in SCAN_SUFFIXES)
    if unknown:
        shown = ", ".join(unknown[:5]) + (f" and {len(unknown) - 5} more" if len(unknown) > 5 else "")
        raise SitemapError(f"unknown scan file type(s): {shown} (supported: {' '.join(SCAN_SUFFIXES)})", scans)
    if not files:
        raise SitemapError(f"no scan files (supported: {' '.join(SCAN_SUFFIXES)})", scans)
    stems = [_stem_time(p) for p in files]
    if all(t is not None for t in stems):
        return [p for _, p in sorted(zip(stems, files, strict=True), key=lambda tp: (tp[0], tp[1].name))]
    return sorted(files, key=_natural_key)


def read_timestamps(path: Path, count: int) -> np.ndarray:
    """``timestamps.txt``: one time (seconds) a line, ``count`` of them."""
    values = []
    for line, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        text = text.strip()
        if not text or text.startswith("#"):
            continue
        try:
            values.append(float(text.split()[0].rstrip(",")))
        except ValueError:
            raise SitemapError(f"line {line}: {text!r} is not a time in seconds", path) from None
    if len(values) != count:
        raise SitemapError(f"{len(values)} times for {count} scan files in scans/", path)
    return np.asarray(values, dtype=np.float64)


class SurveyDir(Survey):
    """A survey directory; see the module docstring."""

    def __init__(self, path: str | Path, config: SurveyConfig | None = None) -> None:
        self.source = Path(path)
        self.skipped = []
        scans = self.source / "scans"
        if not scans.is_dir():
            raise SitemapError("not a survey directory: no scans/ folder", self.source)
        self.files = list_scans(scans)
        self.config = config if config is not None else load_survey_config(self.source / "survey.yaml")
        stamps = self.source / "timestamps.txt"
        if stamps.is_file():
            self._times = read_timestamps(stamps, len(self.files))
            check_strictly_increasing(self._times, "sweep time", stamps)
        else:
            no_time = [p.name[: -len(p.suffix)] for p in self.files if _stem_time(p) is None]
            if no_time:
                raise SitemapError(f"no timestamps.txt and file stem {no_time[0]!r} is not a time in seconds", scans)
            self._times = np.array([_stem_time(p) for p in self.files], dtype=np.float64)
            check_strictly_increasing(self._times, "sweep time", scans)
        self.gps = read_gps_csv(self.source / "gps.csv")

    def __len__(self) -> int:
        return len(self.files)

    def times(self) -> np.ndarray:
        return self._times.copy()

    def _read(self, indices: range) -> Iterator[Sweep]:
        readers = _readers()
        for i in indices:
            path = self.files[i]
            try:
                raw = readers[path.suffix.lower()](path)
            except SitemapError as exc:
                self._skip(str(path), exc.problem)
                continue
            sweep = make_sweep(raw, self._times[i], str(path), i)
            if len(sweep.points) == 0:
                self._skip(str(path), "no valid points")
                continue
            yield sweep
            del sweep, raw  # hold no sweep while reading the next one
