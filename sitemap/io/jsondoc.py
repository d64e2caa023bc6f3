"""Reading the project's versioned JSON documents (plan.json, paths.json,
excavation.json): one-line errors naming the file, the major version checked, the
JSON Schema's complaint worded with where it is."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sitemap.errors import SitemapError


def load_json_object(text: str, what: str, path: Path | None = None) -> dict[str, Any]:
    """``text`` parsed as a JSON object (``what``: the document's name, for messages)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SitemapError(f"not valid JSON: {exc.msg} at line {exc.lineno}", path) from exc
    if not isinstance(doc, dict):
        raise SitemapError(f"{what} must hold a JSON object", path)
    return doc


def read_json_object(path: str | Path, what: str) -> dict[str, Any]:
    """The JSON object in the file ``path``."""
    path = Path(path)
    if not path.exists():
        raise SitemapError("file not found", path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SitemapError(f"not valid JSON (not UTF-8 text: {exc.reason})", path) from exc
    return load_json_object(text, what, path)


def check_versioned(doc: dict[str, Any], current: str, what: str, validate: Callable[[dict[str, Any]], None], path: Path | None = None) -> None:
    """The document's ``schema_version`` has this reader's major version and the
    document follows its schema (``validate`` raises jsonschema's ValidationError)."""
    import jsonschema

    ver = str(doc.get("schema_version", ""))
    if ver.split(".")[0] != current.split(".")[0]:
        raise SitemapError(f"{what} schema version {ver or 'missing'} is not supported (this reader: {current})", path)
    try:
        validate(doc)
    except jsonschema.ValidationError as exc:
        where = "/".join(str(p) for p in exc.absolute_path) or "(top level)"
        raise SitemapError(f"does not follow the {what} schema at {where}: {exc.message}", path) from exc
