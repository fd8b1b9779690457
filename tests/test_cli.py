"""The command line as a whole: version, and --help on every command."""

from __future__ import annotations

from typing import Any

import typer
from typer.testing import CliRunner

from opto_cli import __version__
from opto_cli.cli import app

runner = CliRunner()


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"opto {__version__}"


def command_paths() -> list[list[str]]:
    root: Any = typer.main.get_command(app)
    paths: list[list[str]] = []

    def walk(cmd: Any, path: list[str]) -> None:
        paths.append(path)
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])

    walk(root, [])
    return paths


def test_every_command_has_help_with_an_example() -> None:
    paths = command_paths()
    names = {" ".join(p) for p in paths}
    for expected in (
        "run",
        "evaluate",
        "sessions",
        "protocol validate",
        "protocol show",
        "protocol trace",
    ):
        assert expected in names
    root: Any = typer.main.get_command(app)
    for path in paths:
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, path
        assert "Usage" in result.output
        cmd = root
        for part in path:
            cmd = cmd.commands[part]
        if not hasattr(cmd, "commands"):
            assert "Example: opto" in (cmd.help or ""), f"{' '.join(path)} has no example"


def test_defaults_in_help_survive_rich_markup() -> None:
    result = runner.invoke(app, ["run", "--help"], env={"COLUMNS": "200"})
    assert "(default: protocols/handover.toml)" in result.output
