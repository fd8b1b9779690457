"""The `opto` command line: thin commands that parse, call one library function and render.

Start-up is kept short: a command's module (`opto_cli.commands.<module>`) is imported only when
that command runs, or when `opto --help` lists them all, and heavy libraries (pandas, scipy,
matplotlib, pybullet) only inside the command functions that use them.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import re
import sys
from collections.abc import Callable
from typing import Annotated, Any, ClassVar

import typer
from typer import _click  # typer's own click: the types its group methods take
from typer.core import TyperCommand, TyperGroup, TyperOption

import opto_cli
from opto_cli import __version__, quick_params, streams

COMMANDS: dict[str, str] = {
    "run": "run",
    "evaluate": "run",
    "sessions": "sessions",
    "protocol": "protocol",
    "handover": "handover",
    "render": "handover",
    "analyze": "analyze",
    "questionnaire": "questionnaire",
    "simulate": "simulate",
    "robot": "robot",
}
"""Every top-level command, in the order `--help` lists them, and the module of
`opto_cli.commands` whose `register(app)` declares it (a test keeps the two in step)."""

SUMMARIES: dict[str, str] = {
    "run": "Run the whole study with one participant: practice, tuning, practice, evaluation.",
    "evaluate": "Run the evaluation alone on the participant's tuned handover, as a session of "
    "its own.",
    "sessions": "A table of participants and sessions: status, handovers, pairs, minutes, who "
    "answered.",
    "protocol": "Check, summarise and walk a study protocol (no robot needed).",
    "handover": "Run one handover on the simulated Sawyer and show what happened.",
    "render": "Picture one handover: keyframes of the reach and the release side by side (PNG).",
    "analyze": "Compute the paper's Results section from every session under DATA.",
    "questionnaire": "Enter a participant's questionnaire scores item by item, or import a "
    "survey export.",
    "simulate": "Simulated participants: a cohort on the simulated Sawyer, the OA alone, or the "
    "noise calibration.",
    "robot": "Serve the simulated Sawyer or a ROS 1 arm over the robot protocol; check a server.",
}
"""Each command's first help paragraph, as `opto --help` lists it without importing every
command's module (a test keeps these equal to the commands' own)."""


@functools.cache
def module_commands(module: str) -> dict[str, _click.Command]:
    """The commands `opto_cli.commands.<module>` registers, by name."""
    registers = importlib.import_module(f"opto_cli.commands.{module}").register
    holder = typer.Typer()
    registers(holder)
    commands = dict(typer.main.get_group(holder).commands)
    for command in commands.values():
        _reflow(command)
    return commands


_KEEP_LINES = re.compile(r"\s|[-*•]\s|\d+[.)]\s")
"""A line that starts a list item or is indented: its paragraph keeps its line breaks."""


def reflow(text: str) -> str:
    """A docstring's paragraphs as single lines, so help wraps as the terminal does (typer
    keeps the source's line breaks); a paragraph with an indented or list line, or one marked
    `\\b`, keeps its breaks."""
    paragraphs = inspect.cleandoc(text).split("\n\n")
    out = []
    for paragraph in paragraphs:
        lines = paragraph.splitlines()
        if paragraph.startswith("\b") or any(_KEEP_LINES.match(line) for line in lines[1:]):
            out.append(paragraph)
        else:
            out.append(" ".join(line.strip() for line in lines))
    return "\n\n".join(out)


def _reflow(command: _click.Command) -> None:
    if command.help:
        command.help = reflow(command.help)
    for param in command.params:
        help_text = getattr(param, "help", None)
        if isinstance(help_text, str):
            param.help = reflow(help_text)  # type: ignore[attr-defined]
    if isinstance(command, TyperGroup):
        for sub in command.commands.values():
            _reflow(sub)


def _flag_type(self: TyperOption, ctx: _click.Context) -> str | None:
    """A flag takes no value: help shows no `<bool>` beside it (typer shows every type)."""
    if self.is_flag or self.count:
        return None
    return _option_type(self, ctx)


_option_type = TyperOption.display_type_rich
TyperOption.display_type_rich = _flag_type  # type: ignore[method-assign]
quick_params.install()  # option values coerced without importing pydantic where plainly the same


class LazyGroup(TyperGroup):
    """The root group: it imports a command's module the first time the command is asked for."""

    def list_commands(self, ctx: _click.Context) -> list[str]:
        return list(COMMANDS)

    _listing = False
    """True while the root's own --help is drawn: it needs each command's summary only."""

    def format_help(self, ctx: _click.Context, formatter: _click.HelpFormatter) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False

    def get_command(self, ctx: _click.Context, cmd_name: str) -> _click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        if self._listing and cmd_name not in self.commands:
            return TyperCommand(cmd_name, help=SUMMARIES[cmd_name])
        command = module_commands(COMMANDS[cmd_name]).get(cmd_name)
        if command is not None:
            self.commands[cmd_name] = command
        return command

    def resolve_command(
        self, ctx: _click.Context, args: list[str]
    ) -> tuple[str | None, _click.Command | None, list[str]]:
        if args and args[0] not in COMMANDS:
            # Not a command: load them all so that typer's "did you mean" sees every name.
            for name in COMMANDS:
                self.get_command(ctx, name)
        return super().resolve_command(ctx, args)


class LazyFamily(TyperGroup):
    """A command family (`opto protocol ...`) whose subcommands are built, by typer, as each is
    asked for: `opto protocol show` builds `show` alone. A subclass names each subcommand's
    function in `members`, in the order help lists them."""

    members: ClassVar[dict[str, Callable[..., Any]]] = {}

    def list_commands(self, ctx: _click.Context) -> list[str]:
        return list(self.members)

    def get_command(self, ctx: _click.Context, cmd_name: str) -> _click.Command | None:
        if cmd_name not in self.commands and cmd_name in self.members:
            holder = typer.Typer(add_completion=False)
            holder.command(cmd_name)(self.members[cmd_name])
            command = typer.main.get_command(holder)
            _reflow(command)
            self.commands[cmd_name] = command
        return self.commands.get(cmd_name)

    def resolve_command(
        self, ctx: _click.Context, args: list[str]
    ) -> tuple[str | None, _click.Command | None, list[str]]:
        if args and args[0] not in self.members:
            # Not a subcommand: build them all so that typer's "did you mean" sees every name.
            for name in self.members:
                self.get_command(ctx, name)
        return super().resolve_command(ctx, args)


app = typer.Typer(
    name="opto",
    cls=LazyGroup,
    help="Personalize robot handovers with the Optometrist's Algorithm, on a simulated Sawyer.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"opto {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Personalize robot handovers with the Optometrist's Algorithm, on a simulated Sawyer."""


def run() -> None:
    """The `opto` console script: the app, with output streams that never end in a traceback
    (`streams`: a console that cannot encode a character, a closed, full or broken stdout)."""
    opto_cli.HOLD_SIGNALS_AT_EXIT = True
    if not streams.install():
        sys.exit(2)
    try:
        try:
            app()
        finally:
            sys.stdout.flush()  # here, not at exit: a full disk behind stdout is one line
    except streams.OutputLostError as exc:
        streams.report(exc)
        sys.exit(1)
