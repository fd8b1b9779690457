"""What every command shares: the console and turning library errors into clean CLI errors."""

from __future__ import annotations

import errno
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from opto_cli.errors import OptoError

console = Console(highlight=False, soft_wrap=True)
err_console = Console(stderr=True, highlight=False)

DataOption = Annotated[
    Path, typer.Option("--data", help="Folder that holds the participants' sessions.")
]
QuestionnairesOption = Annotated[
    Path | None,
    typer.Option(
        "--questionnaires", help="Instrument definitions (default: protocols/questionnaires.toml)."
    ),
]
ProtocolOption = Annotated[
    Path | None,
    typer.Option("--protocol", "-p", help="Protocol file (default: protocols/handover.toml)."),
]


def fail(message: str, hint: str | None = None) -> typer.Exit:
    """Print an error the way every command does and return the exit to raise."""
    err_console.print(f"[bold red]Error:[/] {message}", markup=True, soft_wrap=True)
    if hint:
        err_console.print(hint, markup=False, soft_wrap=True)
    return typer.Exit(2)


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn an OptoError raised by the library into exit 2 with its message."""
    try:
        yield
    except OptoError as exc:
        raise fail(escape(exc.message), exc.hint) from None
    except OSError as exc:  # the file system said no: name the path and what to do
        raise fail(escape(_os_message(exc)), _os_hint(exc)) from None


def _os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


def _os_hint(exc: OSError) -> str:
    hints = {
        errno.ENOSPC: "Free some disk space; a session stopped here continues with --resume.",
        errno.EACCES: "Check the folder's permissions, or choose another folder (--data, --out).",
        errno.EROFS: "The folder is on a read-only disk: choose another (--data, --out).",
        errno.ENOTDIR: "A file stands where a folder belongs: move it, or choose another path.",
        errno.EISDIR: "A folder stands where a file belongs: choose a file name.",
    }
    return hints.get(
        exc.errno or 0, "Check that the path exists and can be written, or choose another."
    )
