"""The README's command table lists exactly the commands the CLI has."""

from __future__ import annotations

import re
from pathlib import Path

import typer
from typer.core import TyperGroup

from opto_cli.cli import app
from tests.conftest import ZERO_NOISE_ARGS, StudyOut

README = Path(__file__).resolve().parent.parent / "README.md"


def cli_commands() -> list[str]:
    """Every command that runs (a group's sub-commands, not the group), as `protocol show`."""
    root = typer.main.get_command(app)
    ctx = typer.Context(root)
    found: list[str] = []

    def walk(group: TyperGroup, path: list[str]) -> None:
        for name in group.list_commands(ctx):
            cmd = group.get_command(ctx, name)
            if isinstance(cmd, TyperGroup):
                walk(cmd, [*path, name])
            elif cmd is not None and not cmd.hidden:
                found.append(" ".join([*path, name]))

    assert isinstance(root, TyperGroup)
    walk(root, [])
    return found


def command_words(call: str) -> str:
    """`opto protocol trace PARAMETER (--choices …)` → `protocol trace`: the words before the
    first argument or option."""
    words = call.split()
    assert words[0] == "opto", call
    command = []
    for word in words[1:]:
        if not re.fullmatch(r"[a-z][a-z0-9-]*", word):
            break
        command.append(word)
    return " ".join(command)


def readme_commands(text: str) -> list[str]:
    """The first column of the table under `## The commands`, as command words."""
    section = text.split("\n## The commands\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|")]
    assert len(rows) > 2, "no table under ## The commands"
    _header, separator, *body = rows
    assert re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", separator), separator
    commands = []
    for row in body:
        first = re.split(r"(?<!\\)\|", row)[1]
        call = re.fullmatch(r"\s*`([^`]+)`\s*", first)
        assert call, f"the first cell is not one `opto …` call: {first!r}"
        commands.append(command_words(call.group(1).replace("\\|", "|")))
    return commands


def test_command_words() -> None:
    assert command_words("opto protocol trace PARAMETER (--choices 1,2 | --ideal V)") == (
        "protocol trace"
    )
    assert command_words("opto sessions [DIR]") == "sessions"
    assert command_words("opto run --participant P07") == "run"
    assert command_words("opto simulate cohort --participants 30") == "simulate cohort"


def test_the_command_table_lists_exactly_the_cli_commands() -> None:
    listed = readme_commands(README.read_text(encoding="utf-8"))
    assert len(listed) == len(set(listed)), f"listed twice: {listed}"
    actual = cli_commands()
    assert sorted(listed) == sorted(actual), (
        f"missing from the README: {sorted(set(actual) - set(listed))}; "
        f"not commands: {sorted(set(listed) - set(actual))}"
    )


def test_the_readings_table_is_what_its_command_prints(zero_noise_study: StudyOut) -> None:
    """The README's OA readings table, as `opto simulate algorithm` prints it: the command the
    README names under the table, run as written there (with an --out, which prints the same
    table) once for the study tests too (`zero_noise_study`, at 200 columns)."""
    text = README.read_text(encoding="utf-8")
    said = re.search(r"These figures come from `(opto simulate algorithm [^`]+)`", text)
    assert said, "the README names the table's command"
    args = said.group(1).replace("\n", " ").split()[1:]
    assert args == ZERO_NOISE_ARGS, "the shared study runs the README's command"
    output = zero_noise_study.output
    printed: dict[str, tuple[str, str]] = {}
    reading = ""
    for line in output.splitlines():
        cells = line.split()
        if len(cells) > 2 and cells[1] == "v_max":
            reading = cells[0]
        if "total" in cells:
            at = cells.index("total")
            printed[reading] = (" ".join(cells[at + 1 : at + 5]), cells[at + 5])
    table = {}
    for row in re.findall(r"^\| `([\w-]+)`[^|]*\|.*$", text, flags=re.M):
        line = next(x for x in text.splitlines() if x.startswith(f"| `{row}`"))
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) == 4 and cells[3].endswith(" steps"):
            table[row] = (cells[2], cells[3].removesuffix(" steps"))
    assert set(table) == set(printed), (table, printed)
    for name, (total, distance) in printed.items():
        mean_sd, span = total.rsplit(" ", 1)
        assert table[name] == (f"{mean_sd} ({span})", distance), name
