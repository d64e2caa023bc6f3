"""What every command shares: the common options, console, progress and error handling."""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Optional, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from sitemap.errors import SitemapError

F = TypeVar("F", bound=Callable[..., Any])

ConfigOpt = Annotated[
    Optional[Path], typer.Option("--config", help="YAML file overriding the defaults (sections per stage).", show_default=False)
]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")]
VerboseOpt = Annotated[bool, typer.Option("--verbose", "-v", help="Print details and debug logging.")]
SiteOpt = Annotated[Path, typer.Option("--site", help="Site directory read and written by the stages (created if missing).")]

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

    def progress(self) -> Progress:
        """A rich progress bar (disabled with --quiet): ``with ui.progress() as p: t = p.add_task(...)``."""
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
