"""The planner benchmark's journal: each finished site appended as a JSON line, so an
interrupted long run resumes where it stopped."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def _read_journal(path: Path | None) -> dict[tuple[str, str], dict[str, dict[str, Any]]]:
    """(dataset, run label) -> site id -> result row, from a journal of finished sites.

    A site whose worker process died (``worker error``: killed for memory, say) is not
    a result of the planner: it is left out, so a resumed run plans it again."""
    out: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    if path is None or not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut off when the run was killed
        row = rec["row"]
        if str(row.get("error") or "").startswith("worker error"):
            continue
        out.setdefault((rec["dataset"], rec["run"]), {})[row["id"]] = row
    return out


def _journal_writer(path: Path | None, dataset: str, label: str):
    """A callback appending each finished site to the journal (flushed: a kill loses at most one line)."""
    if path is None:
        return None
    from planning.io.plan_json import json_safe

    path.parent.mkdir(parents=True, exist_ok=True)

    def write(row: dict[str, Any]) -> None:
        with path.open("ab+") as f:
            f.seek(0, os.SEEK_END)
            if f.tell():
                f.seek(-1, os.SEEK_END)
                cut = f.read(1) != b"\n"  # a line cut off by a kill: start a fresh one
            else:
                cut = False
            text = ("\n" if cut else "") + json.dumps(json_safe({"dataset": dataset, "run": label, "row": row}), allow_nan=False) + "\n"
            f.write(text.encode())

    return write
