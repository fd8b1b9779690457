"""`opto sessions` through the CLI: the listing, its colours, and text shown as it is."""

from __future__ import annotations

import shutil
from pathlib import Path

from typer.testing import CliRunner

from opto_cli.cli import app

STUDY = Path(__file__).resolve().parent / "fixtures" / "study"
runner = CliRunner()


def test_statuses_are_coloured_only_at_a_terminal_or_when_forced() -> None:
    plain = runner.invoke(app, ["sessions", str(STUDY)], env={"COLUMNS": "80"})
    assert plain.exit_code == 0, plain.output
    assert "\x1b" not in plain.output  # the test runner's output is not a terminal
    forced = runner.invoke(
        app, ["sessions", str(STUDY)], env={"COLUMNS": "80", "FORCE_COLOR": "1"}, color=True
    )
    assert "\x1b[32mcomplete" in forced.output and "\x1b[31maborted" in forced.output
    assert "\x1b[3mSessions in" in forced.output  # the title in italics
    stripped = forced.output
    for code in ("\x1b[32m", "\x1b[31m", "\x1b[3m", "\x1b[0m"):
        stripped = stripped.replace(code, "")
    assert stripped == plain.output  # colour changes no character or width
    no_colour = runner.invoke(
        app,
        ["sessions", str(STUDY)],
        env={"COLUMNS": "80", "FORCE_COLOR": "1", "NO_COLOR": "1"},
        color=True,
    )
    assert "\x1b" not in no_colour.output


def test_an_unreadable_session_is_listed_in_red_with_its_reason(tmp_path: Path) -> None:
    data = tmp_path / "data"
    shutil.copytree(STUDY, data)
    with (data / "P02" / "S1" / "handovers.csv").open("a") as handle:
        handle.write("garbage,row\n")
    result = runner.invoke(
        app, ["sessions", str(data)], env={"COLUMNS": "80", "FORCE_COLOR": "1"}, color=True
    )
    assert result.exit_code == 0
    assert "\x1b[31munreadable" in result.output
    assert "P02/S1 unreadable: " in result.output and "row 67 (line 68): 2 fields" in result.output


def test_every_line_fits_80_columns_with_every_header_whole() -> None:
    result = runner.invoke(app, ["sessions", str(STUDY)], env={"COLUMNS": "80"})
    lines = result.output.splitlines()
    assert all(len(line) <= 80 for line in lines)
    assert lines[1].split() == [
        *("participant", "session", "status", "handovers", "pairs", "min", "answers"),
        *("pilot", "updated"),
    ]
