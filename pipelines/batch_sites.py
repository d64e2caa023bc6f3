"""The site list of `sitemap plan-batch`: a YAML or CSV file, one site a row, paths resolved."""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

from sitemap.errors import SitemapError

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass
class SiteEntry:
    """One row of SITES, paths resolved."""

    name: str
    survey: Path | None = None
    design: Path | None = None
    site: Path | None = None
    config: Path | None = None

    @property
    def mode(self) -> str:
        if self.survey is not None:
            return "run"
        if self.site is not None and (self.site / "site.tif").exists() and self.design is None:
            return "plan"
        return "layers"


def read_sites(path: Path) -> list[SiteEntry]:
    """The sites of a YAML or CSV list; a one-line error naming the file and the entry otherwise."""
    if not path.is_file():
        raise SitemapError("site list not found", path)
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".csv":
        rows = [{k.strip(): (v or "").strip() for k, v in r.items() if k} for r in csv.DictReader(io.StringIO(text))]
    elif path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise SitemapError(f"not valid YAML ({str(exc).splitlines()[0]})", path) from None
        rows = doc.get("sites") if isinstance(doc, dict) else doc
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise SitemapError("expected a list of sites (name, survey, design, site, config)", path)
    else:
        raise SitemapError("site list must be .yaml, .yml or .csv", path)
    if not rows:
        raise SitemapError("lists no sites", path)
    base = path.parent
    out: list[SiteEntry] = []
    seen: set[str] = set()
    for i, r in enumerate(rows, start=1):
        unknown = set(r) - {"name", "survey", "design", "site", "config"}
        if unknown:
            raise SitemapError(f"site {i}: unknown key(s) {', '.join(sorted(unknown))}", path)
        paths = {k: (base / str(r[k])) if r.get(k) not in (None, "") else None for k in ("survey", "design", "site", "config")}
        name = str(r.get("name") or (paths["site"].name if paths["site"] else "")).strip()
        if not _NAME.match(name):
            raise SitemapError(f"site {i}: name '{name}' must be letters, digits, '.', '_' or '-'", path)
        if name in seen:
            raise SitemapError(f"site {i}: name '{name}' given twice", path)
        seen.add(name)
        e = SiteEntry(name, **paths)
        for k, p in paths.items():
            if p is not None and not p.exists():
                raise SitemapError(f"site '{name}': {k} {p} not found", path)
        if e.survey is not None and e.design is None:
            raise SitemapError(f"site '{name}': a survey needs a design", path)
        if e.survey is None:
            if e.site is None:
                raise SitemapError(f"site '{name}': give survey and design, or site", path)
            if e.mode == "layers" and not ((e.site / "terrain.tif").exists() and e.design is not None):
                raise SitemapError(f"site '{name}': {e.site} has no site.tif (nor terrain.tif with a design)", path)
        out.append(e)
    return out
