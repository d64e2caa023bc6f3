"""What an output was made from: input paths, sizes and content hashes, the config's hash and the sitemap version.

Every stage stores such a record beside its outputs (report JSON, GeoTIFF tag
``sitemap_provenance``, plan.json ``provenance``), and ``sitemap run``, the Make
rules and the failure clean-up compare it with the inputs as they are now. A
content hash, not an mtime, decides: a design swapped for another file with an
older mtime, or a link pointed at another survey, is still noticed, and a file
only touched is not.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from sitemap.errors import SitemapError

TIFF_TAG = "sitemap_provenance"
_CHUNK = 1 << 20  # streamed in 1 MiB reads: a survey or map can be far larger than memory

# The parts of a survey directory registration reads (sitemap.io.survey_dir); the
# simulator's truth/ and a design.kml kept beside them do not make the map stale.
SURVEY_PARTS = ("gps.csv", "survey.yaml", "timestamps.txt", "scans")


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _tree_files(root: Path) -> list[Path]:
    if (root / "gps.csv").exists() or (root / "scans").is_dir():
        parts = [root / p for p in SURVEY_PARTS if (root / p).exists()]
    else:  # a ROS 2 bag directory or anything else: all of it
        parts = [root]
    files: list[Path] = []
    for p in parts:
        if p.is_dir():
            files.extend(q for q in p.rglob("*") if q.is_file() and not q.name.startswith("."))
        else:
            files.append(p)
    return sorted(files, key=lambda q: q.relative_to(root).as_posix())


def digest(path: str | Path) -> dict[str, Any]:
    """``{"path", "size", "sha256"}`` of a file; of a directory a hash over its files'
    relative paths, sizes and hashes (and ``files``, their count). Links are followed."""
    path = Path(path)
    try:
        if path.is_dir():
            h = hashlib.sha256()
            size = 0
            files = _tree_files(path.resolve())
            root = path.resolve()
            for f in files:
                s = f.stat().st_size
                size += s
                h.update(f"{f.relative_to(root).as_posix()}\0{s}\0{_sha256_file(f)}\n".encode())
            return {"path": str(path), "size": size, "files": len(files), "sha256": h.hexdigest()}
        return {"path": str(path), "size": path.stat().st_size, "sha256": _sha256_file(path)}
    except FileNotFoundError:
        raise SitemapError("not found", path) from None
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror})", path) from None


def config_sha256(models: Mapping[str, BaseModel | Mapping[str, Any] | None]) -> str:
    """Hash of the effective settings (defaults, then --config, then options), canonical JSON."""
    doc = {k: (v.model_dump(mode="json") if isinstance(v, BaseModel) else v) for k, v in sorted(models.items())}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()


def record(stage: str, inputs: Mapping[str, str | Path | None], config: str | Path | None, models: Mapping[str, Any]) -> dict[str, Any]:
    """The provenance record of one stage run. ``inputs`` maps a role (design, terrain...)
    to a path; ``config`` is the --config YAML (hashed as an input too) or None."""
    import sitemap

    return {
        "stage": stage,
        "sitemap_version": sitemap.__version__,
        "inputs": {role: digest(p) for role, p in inputs.items() if p is not None},
        "config_file": digest(config) if config is not None else None,
        "config_sha256": config_sha256(models),
    }


def changes(
    recorded: Mapping[str, Any] | None,
    inputs: Mapping[str, str | Path | None],
    config: str | Path | None = None,
    config_hash: str | None = None,
    check_config: bool = True,
    partial: bool = False,
) -> list[str]:
    """Why outputs made under ``recorded`` are stale for these inputs now; [] when current.

    Inputs are compared by content (sha256), not by path or mtime. ``partial``: only
    the inputs given are compared (a recorded input not given is not a change).
    """
    import sitemap

    if not recorded:
        return ["no provenance record"]
    why: list[str] = []
    old_inputs = recorded.get("inputs") or {}
    for role, p in inputs.items():
        if p is None:
            continue
        old = old_inputs.get(role)
        if not Path(p).exists():
            why.append(f"{role} {p} is missing")
        elif old is None or old.get("sha256") != digest(p)["sha256"]:
            why.append(f"{role} changed ({p})")
    for role in old_inputs:
        if role not in inputs and not partial:
            why.append(f"{role} no longer an input")
    if check_config:
        old_cfg = (recorded.get("config_file") or {}).get("sha256")
        new_cfg = digest(config)["sha256"] if config is not None else None
        if old_cfg != new_cfg:
            why.append("config file changed")
        elif config_hash is not None and recorded.get("config_sha256") != config_hash:
            why.append("settings changed")
        if recorded.get("sitemap_version") != sitemap.__version__:
            why.append(f"made by sitemap {recorded.get('sitemap_version')}")
    return why


def from_json_file(path: Path, key: str = "provenance") -> dict[str, Any] | None:
    """The record stored under ``key`` of a JSON report or plan.json, or None."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    rec = doc.get(key) if isinstance(doc, dict) else None
    return rec if isinstance(rec, dict) else None


def stamp(dest: str | Path, inputs: Iterable[str | Path]) -> bool:
    """Write ``dest`` with the inputs' hashes only if they differ from its content.

    For Make: a rule that depends on the stamp re-runs when an input's content
    changes, not when it is only touched (GNU make re-reads the stamp's mtime after
    its recipe). True when the stamp was (re)written.
    """
    from sitemap.io.atomic import write_text_atomic

    lines = []
    for p in inputs:
        d = digest(p)
        lines.append(f"{d['sha256']}  {d['path']}")
    text = "\n".join(lines) + "\n"
    dest = Path(dest)
    try:
        if dest.read_text(encoding="utf-8") == text:
            return False
    except (OSError, UnicodeDecodeError):
        pass
    write_text_atomic(dest, text)
    return True


def remove_outputs(paths: Iterable[Path]) -> list[Path]:
    """Delete stale outputs; the files removed."""
    removed = []
    for p in paths:
        try:
            os.unlink(p)
            removed.append(p)
        except FileNotFoundError:
            pass
        except IsADirectoryError:
            pass
    return removed
