"""Progress callbacks of the ``register`` stage."""

from __future__ import annotations

from collections.abc import Callable

ProgressFn = Callable[[str, int, int], None]
"""``progress(task, done, total)``; tasks: "odometry", "graph", "loops", "mapping"."""


def no_progress(task: str, done: int, total: int) -> None:
    pass
