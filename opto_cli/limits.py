"""The stated limits on what opto takes in, declared once, and the helpers that enforce them.

Text: every free text that reaches a session file (a typed note, a `--robot-log` note, a robot
server's error message, a typed answer, a session-information value) has a limit in characters,
enforced where it enters: a file's line is refused with its line number, what the experimenter
typed or a robot said is cut with a note saying how much was cut. `storage` cuts any text cell
beyond `TEXT_CHARS` as a last guard, so no writer can write what a reader cannot read, and its
readers read fields of any length a file holds (the csv module's own 131,072-character limit is
lifted), so every reader reads what any writer, of any version, wrote.
"""

from __future__ import annotations

import _csv
import csv
import os
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import Final

TEXT_CHARS: Final = 4000
"""The most characters of a free-text cell (a note, an event's detail, a robot's message)."""

INFO_CHARS: Final = 1000
"""The most characters of one session-information value (`--info K=V` or typed)."""

ANSWER_CHARS: Final = 200
"""The most characters of a typed answer recorded in events.csv (`answer`)."""

IMPORT_CELL_CHARS: Final = 1000
"""The most characters of a cell `questionnaire --import` reads (participant, item, score...)."""

READ_FIELD_CHARS: Final = 2**31 - 1
"""What the csv readers accept in one field: any length a file can hold (C `long` on every
platform), so a field an older opto or another tool wrote never makes a session unreadable."""


def cut(text: str, limit: int = TEXT_CHARS) -> str:
    """`text` if it is at most `limit` characters, else its start and a mark saying how many
    characters were cut (`… [cut: 136,001 more characters]`), `limit` characters in all (so
    cutting twice changes nothing)."""
    if len(text) <= limit:
        return text
    kept = limit
    while kept > 0:  # the mark's own length depends on the count it states
        mark = f" … [cut: {len(text) - kept:,} more characters]"
        if kept + len(mark) <= limit:
            return text[:kept] + mark
        kept = limit - len(mark)
    return text[:limit]  # a limit too small for the mark


def csv_reader(lines: Iterable[str]) -> _csv.Reader:
    """`csv.reader(lines)` that reads a field of any length (see `READ_FIELD_CHARS`)."""
    if csv.field_size_limit() < READ_FIELD_CHARS:
        csv.field_size_limit(READ_FIELD_CHARS)
    return csv.reader(lines)


PROTOCOL_BYTES: Final = 1 << 20
"""A protocol file (its whole text travels with every session): at most 1 MiB."""
QUESTIONNAIRES_BYTES: Final = 1 << 20
"""A `--questionnaires` instruments file: at most 1 MiB."""
SCRIPT_BYTES: Final = 16 << 20
"""A `--choices` or `--robot-log` file (one short line per answer or handover): at most 16 MiB."""
IMPORT_BYTES: Final = 256 << 20
"""A `questionnaire --import` survey export: at most 256 MiB."""
ARM_BYTES: Final = 1 << 20
"""An arm file (`ros-bridge --arm`, `ros-sim --arm`: names and a few numbers): at most 1 MiB."""
JOURNAL_BYTES: Final = 1 << 30
"""A `robot serve --journal` file (one line per handover key): at most 1 GiB."""

MAX_COHORT: Final = 10_000
"""`simulate cohort` and `replicate`: at most this many participants (a session folder each)."""
MAX_COHORTS: Final = 1_000
"""`simulate replicate --cohorts`: at most this many cohorts."""
MAX_SIMULATED: Final = 1_000_000
"""`simulate algorithm` and `calibrate`: at most this many simulated participants."""
MAX_WORKERS: Final = 1024
"""`--workers`: at most this many processes."""
MAX_ROUNDS: Final = 50
"""`simulate calibrate --joint --rounds`: at most this many search rounds."""
MAX_POINTS: Final = 101
"""`simulate calibrate --joint --points`: at most this many candidates per part and round."""


TOO_DEEP: Final = "is nested too deep to read (arrays or tables inside each other hundreds deep)"
"""What a TOML file nested beyond Python's recursion limit is told."""


class UnreadableError(Exception):
    """A file argument that is not a regular file of a bounded size; `reason` says why, as a
    phrase after the file's name (`is a FIFO (named pipe), not a regular file`)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def read_input(path: Path, limit: int) -> bytes:
    """The bytes of the regular file `path`, at most `limit` of them, or UnreadableError.

    One helper for every file argument: opened without blocking (a FIFO with no writer never
    hangs), checked to be a regular file (not a folder, a FIFO, a socket or a device such as
    /dev/zero) of at most `limit` bytes, and read no further than that even if it grows.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise UnreadableError("cannot be read (no such file)") from None
    except IsADirectoryError:
        raise UnreadableError("is a folder, not a file") from None
    except OSError as exc:
        raise UnreadableError(f"cannot be read ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        kind = _special(info.st_mode)
        if kind:
            raise UnreadableError(f"is {kind}, not a regular file")
        if info.st_size > limit:
            raise UnreadableError(f"is {size_text(info.st_size)}; at most {size_text(limit)}")
        chunks: list[bytes] = []
        total = 0
        while total <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:
            raise UnreadableError(f"grew beyond {size_text(limit)} while it was read")
        return b"".join(chunks)
    except OSError as exc:
        raise UnreadableError(f"cannot be read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def _special(mode: int) -> str:
    if stat.S_ISREG(mode):
        return ""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "a special file"


def size_text(n: int) -> str:
    """`512 bytes`, `1 MiB`, `1.5 GiB`: a file size as people read it."""
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n} bytes"
