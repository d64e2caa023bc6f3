"""The one exception type for errors a user can cause (bad files, bad options).

The CLI prints its message as a single line and exits non-zero; anything else
that escapes is a bug and may show a traceback.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path


class SitemapError(Exception):
    """A user-facing error: ``<file>: <problem>`` in one line.

    ``param`` names the library parameter the problem is about (``bounds``,
    ``scheduler``, ``crs``...); a front end words it as its own option with
    :meth:`naming`, so the library never names a CLI flag.
    """

    def __init__(self, message: str, path: str | Path | None = None, *, param: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.param = param
        self.problem = " ".join(str(message).split())  # always one line
        super().__init__(f"{self.path}: {self.problem}" if self.path is not None else self.problem)

    def naming(self, options: Mapping[str, str]) -> SitemapError:
        """This error with the word ``param`` worded as ``options[param]`` (``bounds`` -> ``--bounds``)."""
        if self.param is None or self.param not in options:
            return self
        word = re.compile(rf"(?<![\w-]){re.escape(self.param)}(?![\w-])")
        problem, n = word.subn(options[self.param].replace("\\", "\\\\"), self.problem)
        if not n:
            problem = f"{problem} ({options[self.param]})"
        return SitemapError(problem, self.path, param=options[self.param])
