"""The site directory: fixed file names (CONTRACTS.md §2) so Make rules and the
execution stack can depend on them, and the up-to-date check ``sitemap run`` uses."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.stages import SITE_FILES
from sitemap.errors import SitemapError
from sitemap.io.atomic import write_text_atomic


@dataclass(frozen=True)
class SiteDir:
    root: Path

    @classmethod
    def open(cls, root: str | Path, create: bool = True) -> SiteDir:
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise SitemapError("site path exists and is not a directory", root)
        if create:
            try:
                root.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise SitemapError(f"cannot create site directory ({exc.strerror})", root) from exc
        return cls(root)

    # One path attribute a file of pipelines.stages (map_laz, terrain_tif, site_tif,
    # plan_json...), set below from the registry.
    def file(self, attr: str) -> Path:
        """The path of the site file ``attr`` (a key of :data:`pipelines.stages.SITE_FILES`)."""
        return self.root / SITE_FILES[attr][0]

    def require(self, path: Path, stage: str) -> Path:
        """The input a stage needs, or a one-line error saying which stage makes it."""
        if not path.exists():
            raise SitemapError(f"missing; run `sitemap {stage}` first", path)
        return path


for _attr in SITE_FILES:
    setattr(SiteDir, _attr, property(lambda self, _a=_attr: self.file(_a), doc=f"SITE/{SITE_FILES[_attr][0]} (written by `sitemap {SITE_FILES[_attr][1]}`)"))


def up_to_date(outputs: list[Path], inputs: list[Path]) -> bool:
    """Make's rule: every output exists and is newer than every input."""
    if not all(p.exists() for p in outputs):
        return False
    oldest_out = min(p.stat().st_mtime for p in outputs)
    newest_in = max((p.stat().st_mtime for p in inputs if p.exists()), default=0.0)
    return oldest_out >= newest_in


def write_report(path: Path, report: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(report, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
