"""What every command shares: the common options, console, progress and error handling."""

from __future__ import annotations

import functools
import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Optional, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from sitemap.errors import SitemapError

F = TypeVar("F", bound=Callable[..., Any])

ConfigOpt = Annotated[Optional[Path], typer.Option("--config", help="YAML file overriding the defaults (sections per stage).", show_default=False)]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")]
VerboseOpt = Annotated[bool, typer.Option("--verbose", "-v", help="Print details and debug logging.")]
# One rule for every stage command: --site DIR is required (no default directory to guess).
SiteOpt = Annotated[Path, typer.Option("--site", metavar="DIR", help="Site directory the stages read and write (created if missing).", show_default=False)]

console = Console(stderr=True, highlight=False)


class Ui:
    """Messages and progress for one command run; silent with --quiet."""

    def __init__(self, quiet: bool = False, verbose: bool = False) -> None:
        self.quiet = quiet
        self.verbose = verbose
        logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
        # --verbose shows the project's own debug messages, not every library's.
        for name in ("sitemap", "planning", "pipelines"):
            logging.getLogger(name).setLevel(logging.DEBUG if verbose else logging.INFO)

    def info(self, msg: str) -> None:
        if not self.quiet:
            console.print(msg)

    def debug(self, msg: str) -> None:
        if self.verbose:
            console.print(f"[dim]{msg}[/dim]")

    def progress(self) -> Progress | LineProgress:
        """Progress of a long stage: ``with ui.progress() as p: t = p.add_task(...)``. A rich bar
        on a terminal; on anything else (Make, CI, cron, a pipe) periodic plain lines on
        stdout, since a bar redrawn in place leaves nothing readable in a log (stderr keeps
        messages and the one-line error); nothing with --quiet."""
        if not self.quiet and not console.is_terminal:
            return LineProgress(sys.stdout)
        return Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            disable=self.quiet,
            transient=False,
        )


class LineProgress:
    """The part of rich's ``Progress`` API the commands use, printed as plain lines: one
    when a task starts, each time it passes a further ``step_percent`` (10 %) but at most
    one such line every ``min_gap_s`` (2 s: a fast stage logs its start and end, not ten
    steps), at least every ``interval_s`` while it runs (30 s; also for tasks of unknown
    length), and when it completes. Lines are ``[  12 s] read points: 40 % (44000/110000)``."""

    def __init__(
        self, stream: Any, interval_s: float = 30.0, step_percent: float = 10.0, min_gap_s: float = 2.0, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.stream = stream
        self.interval_s = interval_s
        self.step = step_percent
        self.min_gap_s = min_gap_s
        self.clock = clock
        self.t0 = clock()
        self._tasks: dict[int, dict[str, Any]] = {}

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @property
    def task_ids(self) -> list[int]:
        return list(self._tasks)

    def add_task(self, description: str, total: float | None = None, completed: float = 0, **_: Any) -> int:
        tid = max(self._tasks, default=-1) + 1
        self._tasks[tid] = {"description": description, "total": total, "completed": completed, "last_t": None, "last_step": -1, "done": False}
        self._maybe_print(tid)
        return tid

    def remove_task(self, task_id: int) -> None:
        self._tasks.pop(task_id, None)

    def advance(self, task_id: int, advance: float = 1) -> None:
        self.update(task_id, advance=advance)

    def update(
        self,
        task_id: int,
        *,
        total: float | None = None,
        completed: float | None = None,
        advance: float | None = None,
        description: str | None = None,
        **_: Any,
    ) -> None:
        t = self._tasks.get(task_id)
        if t is None:
            return
        if total is not None:
            t["total"] = total
        if completed is not None:
            t["completed"] = completed
        if advance is not None:
            t["completed"] += advance
        if description is not None:
            t["description"] = description
        self._maybe_print(task_id)

    def _maybe_print(self, task_id: int) -> None:
        t = self._tasks[task_id]
        if t["done"]:
            return
        now = self.clock()
        total, done = t["total"], t["completed"]
        finished = bool(total) and done >= total
        step = int(100.0 * done / total // self.step) if total else -1
        since = None if t["last_t"] is None else now - t["last_t"]
        due = since is None or since >= self.interval_s
        stepped = step > t["last_step"] and since is not None and since >= self.min_gap_s
        if not (finished or due or stepped):
            return
        t["last_t"], t["last_step"], t["done"] = now, step, finished
        amount = f"{100.0 * done / total:.0f} % ({done:g}/{total:g})" if total else (f"{done:g} done" if done else "started")
        self.stream.write(f"[{now - self.t0:5.0f} s] {t['description']}: {amount}\n")
        self.stream.flush()


def user_errors(command: str, on_error: Callable[[dict[str, Any]], None] | None = None) -> Callable[[F], F]:
    """Turn a SitemapError into a one-line message on stderr and exit status 2.

    ``on_error(kwargs)`` runs after any failure of the command (a stage removes the
    outputs its failure leaves stale, pipelines.provenance).
    """

    def wrap(fn: F) -> F:
        @functools.wraps(fn)
        def inner(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except SitemapError as exc:
                _after_failure(on_error, kwargs)
                sys.stderr.write(f"sitemap {command}: error: {exc}\n")
                raise typer.Exit(2) from None
            except KeyboardInterrupt:
                _after_failure(on_error, kwargs)
                sys.stderr.write(f"sitemap {command}: interrupted\n")
                raise typer.Exit(130) from None
            except (typer.Exit, typer.Abort):
                raise  # an exit the command chose, not a failure of its stage
            except Exception:
                _after_failure(on_error, kwargs)
                raise

        return inner  # type: ignore[return-value]

    return wrap


def _after_failure(on_error: Callable[[dict[str, Any]], None] | None, kwargs: dict[str, Any]) -> None:
    if on_error is None:
        return
    try:
        on_error(kwargs)
    except Exception as exc:  # noqa: BLE001 - the clean-up must not hide the stage's own error
        logging.getLogger("pipelines").warning(f"clean-up after the failure did not finish: {exc}")
