"""What every command shares: the consoles, the one way to style text, and turning library
errors into clean CLI errors.

The one rule of the display layer: no text from a file, an argument, a robot or the keyboard
is ever parsed as rich markup (or emoji codes). The consoles parse none (`markup=False`,
`emoji=False`), so any plain string prints as it is, in a line, a table cell, a title, a rule
or a prompt; styles come only from `styled`, whose template is written here in the code and
whose values are escaped before the template is parsed. And none reaches the terminal with
a control character in it (an escape sequence in a protocol's label, a note typed with an
arrow key, a file name, a robot's message): `visible` shows each as its code, `\x1b`, in every
plain string the consoles print (`render_str`), every `as_text`, `cells` and `styled` value, and
every table `boxes` draws.

rich is imported at the first use of a console or a styled text, not with this module: a
command that prints only plain lines (`opto protocol validate`) starts without it.
"""

from __future__ import annotations

import contextlib
import errno
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from opto_cli.errors import OptoError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.text import Text

    console: Console
    """What commands print: no markup, no emoji, soft-wrapped."""
    err_console: Console
    """Errors, on stderr."""
else:

    def __getattr__(name: str) -> object:
        """`console` and `err_console`, made at their first use (`_console`)."""
        if name in ("console", "err_console"):
            return _console(name)
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _console(name: str) -> Console:
    """The console `name` (`console` or `err_console`): both are made, and rich imported, the
    first time either is asked for; then they are this module's attributes."""
    made = globals()
    if "console" not in made:
        from rich.console import Console

        class Shown(Console):
            """A console whose plain strings are shown `visible`."""

            def render_str(self, text: str, **kwargs: Any) -> Text:
                return super().render_str(visible(text), **kwargs)

        shown = Shown(highlight=False, markup=False, emoji=False)
        shown.soft_wrap = whole_lines(shown)
        made["console"] = shown
        made["err_console"] = Shown(stderr=True, highlight=False, markup=False, emoji=False)
    chosen: Console = made[name]
    return chosen


def whole_lines(where: Console) -> bool:
    """Whether `where` keeps each line whole (rich's `soft_wrap`): into a file or a pipe, so a
    log, a test or `| grep` sees a line once; at a terminal a line wraps between words at its
    width instead of the terminal breaking it mid-word."""
    return not where.is_terminal


def visible(text: str) -> str:
    """`text` with each control character (an escape, a bell, a carriage return, ...) shown as
    its code, `\x1b`, so that nothing read from a file, a robot or the keyboard can move the
    cursor or restyle the terminal; a newline stays a line break."""
    if text.isprintable():
        return text
    return "".join(c if c == "\n" or not _is_control(c) else f"\\x{ord(c):02x}" for c in text)


def _is_control(char: str) -> bool:
    return ord(char) < 0x20 or 0x7F <= ord(char) < 0xA0


def as_text(value: object, style: str = "") -> Text:
    """`value` as a rich Text shown as it is (`visible`), in `style` if given."""
    from rich.text import Text

    return Text(visible(str(value)), style=style)


def styled(template: str, *values: object) -> Text:
    """`template`'s own markup (`"[bold]{}[/] ok"`), each `{}` filled with a value shown as it
    is: the only way anything the CLI prints gets a style.

    The template is parsed with a private-use character standing in for each value, and each
    stands-in is then replaced by its value with the style at its place: a value is never
    parsed, so no bracket or backslash in it can change what is shown."""
    from rich.text import Text

    marks = [chr(0xF0000 + i) for i in range(len(values))]
    parsed = Text.from_markup(template.format(*marks), emoji=False)
    out = Text(style=parsed.style)
    start = 0
    plain = parsed.plain
    for at, char in enumerate(plain):
        if char not in marks:
            continue
        out.append_text(parsed[start:at])
        piece = parsed[at : at + 1]
        value = Text(visible(str(values[marks.index(char)])), style=piece.style)
        for span in piece.spans:
            value.stylize(span.style, 0, len(value))
        out.append_text(value)
        start = at + 1
    out.append_text(parsed[start:])
    return out


def cells(*values: object) -> list[Text]:
    """A table row's cells, each shown as it is (a `Text` passes through with its style)."""
    from rich.text import Text

    return [v if isinstance(v, Text) else Text(visible(str(v))) for v in values]


def ask(prompt: str) -> str:
    """A line typed at the console after `prompt` (shown as it is); at a terminal with line
    editing (arrow keys, Home, End), Python's readline, which `input` then uses."""
    from rich.text import Text

    if sys.stdin.isatty():
        with contextlib.suppress(ImportError):  # a Python built without it: plain lines
            import readline  # noqa: F401

    return _console("console").input(Text(visible(prompt)))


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
    err = _console("err_console")
    err.print(styled("[bold red]Error:[/] {}", message), soft_wrap=whole_lines(err))
    if hint:  # a command it names, as it works in this shell (`.venv/bin/opto …`)
        from opto_cli.shell import as_typed

        err.print(as_typed(hint), soft_wrap=whole_lines(err))
    return typer.Exit(2)


AGAIN = "then run the same command again"
"""What follows a full disk for a command that a rerun completes (`user_errors`)."""
RESUME = "a session stopped here continues with --resume"
"""What follows a full disk for `opto run` and `opto evaluate`."""


@contextmanager
def user_errors(after_full_disk: str = AGAIN) -> Iterator[None]:
    """Turn an OptoError raised by the library into exit 2 with its message, and an OSError
    into the path and what to do; a full disk's hint ends with how this command continues."""
    try:
        yield
    except OptoError as exc:
        raise fail(exc.message, exc.hint) from None
    except OSError as exc:  # the file system said no: name the path and what to do
        raise fail(_os_message(exc), _os_hint(exc, after_full_disk)) from None


def _os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


def _os_hint(exc: OSError, after_full_disk: str) -> str:
    hints = {
        errno.ENOSPC: f"Free some disk space; {after_full_disk}.",
        errno.EACCES: "Check the folder's permissions, or choose another folder (--data, --out).",
        errno.EROFS: "The folder is on a read-only disk: choose another (--data, --out).",
        errno.ENOTDIR: "A file stands where a folder belongs: move it, or choose another path.",
        errno.EISDIR: "A folder stands where a file belongs: choose a file name.",
    }
    return hints.get(
        exc.errno or 0, "Check that the path exists and can be written, or choose another."
    )
