"""Write a stamp file holding the sha256 of INPUT files or directories, only when it changes.

For Make rules: a target that depends on the stamp is rebuilt when an input's
content changes (an edited or swapped design, a survey link pointed elsewhere),
not when it is only touched. A missing input is a one-line error (exit 2).

Example: sitemap stamp out/a/.design.sha256 sites/a/design.kml
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipelines.common import QuietOpt, Ui, VerboseOpt, user_errors

NO_ARGS_IS_HELP = True


@user_errors("stamp")
def command(
    stamp: Annotated[Path, typer.Argument(help="Stamp file to write.", show_default=False)],
    inputs: Annotated[list[Path], typer.Argument(help="Files or directories whose content it records.", show_default=False)],
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    from sitemap.provenance import stamp as write_stamp

    ui = Ui(quiet, verbose)
    if write_stamp(stamp, inputs):
        ui.debug(f"{stamp}: inputs changed")
