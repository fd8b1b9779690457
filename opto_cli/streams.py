"""Standard output and error that never show the user a traceback.

A console that cannot encode a character (`PYTHONIOENCODING=ascii`, a Latin-1 terminal, a POSIX
locale without UTF-8) gets a plain one in its place: box lines as ASCII lines, typographic marks
as their ASCII twins, anything else "?". A closed, full or broken output stream (`>&-`,
`> /dev/full`, `| head`) becomes `OutputLostError`, which is not an OSError, so nothing takes it for
the data disk being full; the console script turns it into one line on stderr, and a session it
stopped is paused, to be resumed.
"""

from __future__ import annotations

import codecs
import io
import os
import sys
import unicodedata
from typing import TextIO

ERRORS = "opto-plain"
"""The codec error handler that writes a plain character for one the stream cannot encode."""

_PLAIN = {
    "·": ".",
    "•": "*",
    "–": "-",
    "—": "-",
    "−": "-",
    "‐": "-",
    "…": "...",
    "×": "x",
    "±": "+/-",
    "≥": ">=",
    "≤": "<=",
    "≠": "!=",
    "≈": "~",
    "→": "->",
    "←": "<-",
    "↑": "^",
    "↓": "v",
    "‘": "'",
    "’": "'",
    "“": '"',
    "”": '"',
    "«": '"',
    "»": '"',
    "✓": "ok",
    "✗": "x",
    "µ": "u",
    "°": "deg",
    "█": "#",
    "▌": "#",
    "▐": "#",
    "░": ".",
    "▒": ":",
    "▓": "#",
    "⁄": "/",
    "÷": "/",
    "′": "'",
    "″": '"',
    "⌈": "[",
    "⌉": "]",
    "⌊": "[",
    "⌋": "]",
    "√": "sqrt",
    "∩": "&",
    "∪": "|",
    "Σ": "Sum",
    "Δ": "Delta",
    "Φ": "Phi",
    "α": "alpha",
    "β": "beta",
    "μ": "u",
    "π": "pi",
    "σ": "sigma",
    "χ": "chi",
}


def plain(char: str) -> str:
    """An ASCII stand-in for one character."""
    if char in _PLAIN:
        return _PLAIN[char]
    if char.isascii():
        return char
    if "\u2500" <= char <= "\u257f":  # box drawing: a line, or a corner or joint
        name = unicodedata.name(char, "")
        if " AND " not in name and name.endswith("HORIZONTAL"):
            return "=" if "DOUBLE" in name else "-"
        if " AND " not in name and name.endswith("VERTICAL"):
            return "|"
        return "+"
    if "\u2580" <= char <= "\u259f":  # block elements (bars)
        return "#"
    if unicodedata.decimal(char, None) is not None:  # a digit of another script
        return str(unicodedata.decimal(char))
    folded = unicodedata.normalize("NFKD", char)
    if folded != char:  # é -> e, ½ -> 1/2, ﬁ -> fi: its parts, marks dropped
        return "".join(plain(c) for c in folded if not unicodedata.combining(c))
    return "?"


def _replace(exc: UnicodeError) -> tuple[str, int]:
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    return "".join(plain(c) for c in exc.object[exc.start : exc.end]), exc.end


codecs.register_error(ERRORS, _replace)


class OutputLostError(Exception):
    """An output stream can no longer be written (closed, full, or its reader gone)."""

    def __init__(self, stream: str, cause: BaseException) -> None:
        reason = cause.strerror if isinstance(cause, OSError) and cause.strerror else str(cause)
        super().__init__(f"{stream}: {reason}")
        self.stream = stream
        self.cause = cause


class GuardedStream:
    """A text stream whose failures are `OutputLostError`, and silence once one was reported
    (what print, rich and typer use of a stream: write, flush, isatty, fileno, encoding)."""

    def __init__(self, inner: TextIO, name: str) -> None:
        self.inner = inner
        self.name = name
        self.lost = False

    @property
    def encoding(self) -> str:
        return self.inner.encoding

    @property
    def errors(self) -> str | None:
        return self.inner.errors

    def writable(self) -> bool:
        return True

    def readable(self) -> bool:
        return False

    def isatty(self) -> bool:
        try:
            return self.inner.isatty()
        except (OSError, ValueError):
            return False

    def fileno(self) -> int:
        return self.inner.fileno()

    def write(self, text: str) -> int:
        if self.lost:
            return len(text)
        try:
            return self.inner.write(text)
        except (OSError, ValueError) as exc:  # ValueError: the stream was closed
            raise OutputLostError(self.name, exc) from exc

    def flush(self) -> None:
        if self.lost:
            return
        try:
            self.inner.flush()
        except (OSError, ValueError) as exc:
            raise OutputLostError(self.name, exc) from exc

    def silence(self) -> None:
        """Write nothing more, and let the interpreter's last flush go to /dev/null."""
        self.lost = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self.inner.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass


def install() -> bool:
    """Guard sys.stdout and sys.stderr; False (after saying so, where it can) when one of them
    is closed before anything ran, so that nothing starts that could not be seen."""
    out, err = sys.stdout, sys.stderr
    if out is None or err is None:
        if err is not None:
            err.write("opto: standard output is closed: nothing was run (open it, or > FILE)\n")
        return False
    for stream in (out, err):
        if isinstance(stream, io.TextIOWrapper):
            stream.reconfigure(errors=ERRORS)
    sys.stdout = GuardedStream(out, "standard output")
    sys.stderr = GuardedStream(err, "standard error")
    return True


def report(exc: OutputLostError) -> None:
    """One line on stderr (unless stderr is the stream lost, or the reader of a pipe left);
    the lost stream silenced."""
    for stream in (sys.stdout, sys.stderr):
        if isinstance(stream, GuardedStream) and stream.name == exc.stream:
            stream.silence()
    if exc.stream != "standard error" and not isinstance(exc.cause, BrokenPipeError):
        # (a reader gone, as `opto sessions | head`, is no news: silent, as other tools are)
        try:
            sys.stderr.write(f"opto: {exc}: output stopped\n")
            sys.stderr.flush()
        except OutputLostError:
            pass
