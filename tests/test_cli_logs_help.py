"""Logs a user can read when stdout is not a terminal, and --help that fits 80 columns."""

from __future__ import annotations

import io
import re

import click
import pytest
from typer.testing import CliRunner

from pipelines.cli import STAGES, app
from pipelines.common import LineProgress


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _percents(text: str) -> list[int]:
    return [int(re.search(r": (\d+) %", ln).group(1)) for ln in text.splitlines()]


def test_line_progress_prints_every_ten_percent_and_at_the_end():
    out, clock = io.StringIO(), Clock()
    with LineProgress(out, interval_s=1e9, clock=clock) as p:
        task = p.add_task("read points", total=200)
        for k in range(1, 201):
            clock.t += 1.0  # 200 s of work
            p.update(task, completed=k)
    assert _percents(out.getvalue()) == list(range(0, 101, 10))  # start, every 10 %, done; nothing between
    assert out.getvalue().splitlines()[-1].endswith("read points: 100 % (200/200)")


def test_line_progress_of_a_fast_task_prints_its_start_and_end_only():
    out, clock = io.StringIO(), Clock()
    p = LineProgress(out, clock=clock)
    task = p.add_task("cells", total=50)
    for _ in range(50):
        clock.t += 0.01
        p.advance(task)
    assert _percents(out.getvalue()) == [0, 100]


def test_line_progress_of_unknown_length_prints_every_interval():
    out, clock = io.StringIO(), Clock()
    p = LineProgress(out, interval_s=30.0, clock=clock)
    task = p.add_task("planning", total=None)
    for _ in range(20):  # 100 s of work, an update every 5 s
        clock.t += 5.0
        p.advance(task)
    stamps = [float(re.match(r"\[\s*(\d+) s\]", ln).group(1)) for ln in out.getvalue().splitlines()]
    assert stamps == [0.0, 30.0, 60.0, 90.0]
    p.update(task, total=21, completed=21)
    assert out.getvalue().splitlines()[-1].endswith("planning: 100 % (21/21)")


def test_a_stage_run_without_a_terminal_logs_plain_progress_lines(tmp_path):
    import numpy as np
    from pyproj import CRS

    from sitemap.grid import SiteGrid

    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (466000.0, 5251000.0, 466060.0, 5251040.0), 0.2)
    g["elevation"] = np.full(g.shape, 540.0, np.float32)
    g.write(tmp_path / "terrain.tif")
    from pathlib import Path

    kml = Path(__file__).parent / "data" / "kml" / "ge_pro_testsite.kml"
    r = CliRunner().invoke(app, ["layers", str(kml), "--site", str(tmp_path)])  # CliRunner's streams are no terminal
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()  # progress on stdout; stderr keeps messages and errors
    assert any(re.fullmatch(r"\[\s*\d+ s\] layers: 100 % \(3/3\)", ln) for ln in lines), r.stderr
    assert not any("━" in ln for ln in lines)  # no bar drawing in a log


def _commands() -> list[str]:
    return [""] + [s.name for s in STAGES if s.name in typer_commands()]


def typer_commands() -> set[str]:
    import typer.main

    return set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]


@pytest.mark.parametrize("command", _commands())
def test_help_reads_cleanly_at_80_columns(command):
    import typer.main

    args = [command, "--help"] if command else ["--help"]
    r = CliRunner().invoke(app, args, env={"COLUMNS": "80", "TERMINAL_WIDTH": "80"}, terminal_width=80)
    assert r.exit_code == 0, r.output
    text = r.output
    assert max(len(ln) for ln in text.splitlines()) <= 80
    assert "…" not in text  # nothing cut short
    cmd = typer.main.get_command(app)
    if command:
        cmd = cmd.commands[command]  # type: ignore[attr-defined]
    for param in cmd.params:
        if isinstance(param, click.Option):
            for name in param.opts + param.secondary_opts:
                assert re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", text), f"{command}: {name} not shown whole"
    # Description paragraphs are wrapped to the width, not broken where the source had its
    # line ends: a prose line followed by more of its paragraph fills most of the 80 columns.
    prose = [ln for ln in text.split("╭")[0].splitlines()[2:]]
    for ln, nxt in zip(prose, prose[1:]):
        if ln.strip() and nxt.strip() and not ln.startswith("   ") and not nxt.startswith("   "):
            assert len(ln.rstrip()) >= 50, f"{command}: short line in a paragraph: {ln!r}"


def test_every_stage_command_takes_site_the_same_way():
    import typer.main

    cmds = typer.main.get_command(app).commands  # type: ignore[attr-defined]
    for name in ("register", "rasterize", "layers", "plan", "run"):
        (site,) = [p for p in cmds[name].params if "--site" in p.opts]
        assert site.required, name
