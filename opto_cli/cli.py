"""The `opto` command line: thin commands that parse, call one library function and render."""

from __future__ import annotations

from typing import Annotated

import typer

from opto_cli import __version__
from opto_cli.commands import analyze, handover, protocol, questionnaire, run, simulate

app = typer.Typer(
    name="opto",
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


protocol.register(app)
run.register(app)
handover.register(app)
analyze.register(app)
questionnaire.register(app)
simulate.register(app)
