"""The command line as a whole: version, and --help on every command."""

from __future__ import annotations

import inspect
from typing import Any

import typer
from typer.core import TyperGroup
from typer.testing import CliRunner

from opto_cli import __version__
from opto_cli.cli import COMMANDS, app, module_commands, reflow

runner = CliRunner()


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"opto {__version__}"


def command_paths() -> list[list[str]]:
    """Every command and group below the root, as the words after `opto` (the root is [])."""
    root = typer.main.get_command(app)
    ctx = typer.Context(root)
    paths: list[list[str]] = []

    def walk(cmd: Any, path: list[str]) -> None:
        paths.append(path)
        if isinstance(cmd, TyperGroup):
            for name in cmd.list_commands(ctx):
                walk(cmd.get_command(ctx, name), [*path, name])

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
        "handover",
        "render",
        "analyze",
        "questionnaire",
        "simulate cohort",
        "simulate algorithm",
        "simulate calibrate",
    ):
        assert expected in names
    root = typer.main.get_command(app)
    ctx = typer.Context(root)
    for path in paths:
        result = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "200"})
        assert result.exit_code == 0, path
        assert "Usage" in result.output
        cmd: Any = root
        for part in path:
            cmd = cmd.get_command(ctx, part)
        if isinstance(cmd, TyperGroup):
            continue
        docstring = inspect.cleandoc(cmd.help or "")
        last = docstring.split("\n\n")[-1]
        assert last.startswith(f"Example: opto {' '.join(path)}"), f"{path}: {last!r}"
        assert "Example: opto" in result.output, f"{' '.join(path)} --help shows no example"


def test_the_command_table_matches_what_each_module_registers() -> None:
    for module in set(COMMANDS.values()):
        registered = set(module_commands(module))
        assert registered == {name for name, m in COMMANDS.items() if m == module}, module


def test_a_mistyped_command_gets_a_suggestion() -> None:
    result = runner.invoke(app, ["simulat"])
    assert result.exit_code == 2
    assert "Did you mean 'simulate'?" in result.output


def test_defaults_in_help_survive_rich_markup() -> None:
    result = runner.invoke(app, ["run", "--help"], env={"COLUMNS": "200"})
    assert "(default: protocols/handover.toml)" in result.output


def test_help_wraps_as_the_terminal_does_and_flags_show_as_flags() -> None:
    for path in command_paths():
        result = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "200"})
        assert "<bool>" not in result.output, path  # a flag takes no value
    wide = runner.invoke(app, ["run", "--help"], env={"COLUMNS": "200"}).output
    assert (
        "The experimenter types each choice at the prompt (1 or 2, 0 when the participant has "
        "no preference; r shows the pair again, u undoes the last choice, p pauses, ? helps)."
    ) in wide  # one paragraph, not the source's lines
    assert "--simulated   " in wide and "--seed  " in wide and "<int>" in wide
    narrow = runner.invoke(app, ["run", "--help"], env={"COLUMNS": "60"}).output
    assert "The experimenter types each choice at the prompt (1 or" in narrow
    assert max(len(line) for line in narrow.splitlines()) <= 60
    simulate = runner.invoke(app, ["simulate", "--help"], env={"COLUMNS": "80"}).output
    for name in ("cohort", "algorithm", "calibrate", "replicate"):
        assert f"│ {name} " in simulate, name


def test_reflow_keeps_lists_and_marked_paragraphs() -> None:
    assert reflow("One\n    two.\n\n    Three\n    four") == "One two.\n\nThree four"
    listed = "Steps:\n- one\n- two"
    assert reflow(f"Head.\n\n{listed}") == f"Head.\n\n{listed}"
    assert reflow("\bkeep\nthese") == "\bkeep\nthese"


def test_the_root_help_lists_each_command_by_its_own_summary() -> None:
    from opto_cli.cli import SUMMARIES

    assert list(SUMMARIES) == list(COMMANDS)
    for name, module in COMMANDS.items():
        own = (module_commands(module)[name].help or "").split("\n\n")[0]
        assert SUMMARIES[name] == own, name


def test_the_root_help_imports_no_command_module() -> None:
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from opto_cli.cli import app\n"
        "try:\n    app(['--help'], prog_name='opto')\nexcept SystemExit:\n    pass\n"
        "print([m for m in sys.modules if m.startswith('opto_cli.commands.')])"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.splitlines()[-1] == "[]", done.stdout[-300:]
    assert "│ sessions " in done.stdout and "│ simulate " in done.stdout


def _full_disk(*_: Any, **__: Any) -> None:
    import errno

    raise OSError(errno.ENOSPC, "No space left on device", "/data/P01/S1/handovers.csv")


def test_a_full_disk_names_the_file_and_how_each_command_continues(
    tmp_path: Any, monkeypatch: Any
) -> None:
    """`run` continues with --resume; `analyze` and the others by running again (never a
    `--resume` they do not have); a cohort keeps its complete sessions."""
    from opto_cli.analysis import load
    from opto_cli.session import storage
    from opto_cli.simulation import cohort

    runner = CliRunner()
    monkeypatch.setattr(storage.SessionWriter, "create", _full_disk)
    monkeypatch.setattr(cohort, "simulate", _full_disk)
    monkeypatch.setattr(load, "load_study", _full_disk)
    (tmp_path / "study").mkdir()
    cases = {
        "run": [
            "run",
            "--participant",
            "P01",
            "--data",
            str(tmp_path),
            "--simulated",
            "--seed",
            "1",
        ],
        "cohort": [
            "simulate",
            "cohort",
            "--participants",
            "2",
            "--seed",
            "1",
            "--data",
            str(tmp_path / "c"),
        ],
        "analyze": ["analyze", str(tmp_path / "study")],
    }
    said = {}
    for name, args in cases.items():
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (name, result.output)
        assert "/data/P01/S1/handovers.csv: No space left on device" in result.output
        said[name] = result.output
    assert "Free some disk space; a session stopped here continues with --resume." in said["run"]
    assert "it goes on from the sessions already complete" in said["cohort"]
    assert "--resume" not in said["cohort"]
    assert "Free some disk space; then run the same command again." in said["analyze"]


def _words(text: str) -> list[str]:
    """`text`'s words as --help shows them: rich's escape of a bracket is not shown."""
    return text.replace("\\[", "[").split()


def test_every_word_of_each_help_text_is_shown() -> None:
    """A bracketed word in a docstring or an option's help (`[frame]`, `[sim]`) is rich markup
    to Typer's help, and vanished from it unless escaped: every word of each command's
    docstring and of each option's help must be in its --help (words, since rich re-wraps)."""
    root = typer.main.get_command(app)
    ctx = typer.Context(root)
    checked = 0
    for path in command_paths():
        cmd: Any = root
        for part in path:
            cmd = cmd.get_command(ctx, part)
        shown = " ".join(
            runner.invoke(app, [*path, "--help"], env={"COLUMNS": "500"}).output.split()
        )
        shown = shown.replace("│", " ")
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        for text in texts:
            for word in _words(inspect.cleandoc(text)):
                assert word in shown, f"opto {' '.join(path)} --help: {word!r} not shown"
                checked += 1
    assert checked > 3000  # every command's words, not none
