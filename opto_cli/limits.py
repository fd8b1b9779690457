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
from collections.abc import Iterable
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
