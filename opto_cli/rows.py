"""A session table's rows as typed records, and the one rule for what a valid cell is.

The data contract (`vocab.SCHEMAS`) gives each column a kind; `CELL` holds the rule for each
kind, once: the writer checks every cell by it before a row is written
(`storage.SessionWriter`), the resume reads by it (`storage.read_records`), and the analysis
loader applies the same patterns vectorised (`analysis.tables`), so a cell one of them refuses
the others refuse too. A row read back is parsed once, here, into the table's record: ints as
int, `true`/`false` as bool, an OA value as the exact `Decimal` its text says (never a float),
a measurement as float, an empty optional cell as None (an optional text cell stays ""). A time
stays the ISO 8601 text written (checked, not converted: nothing in the core computes with it).
"""

from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import datetime
from decimal import Decimal
from functools import cache
from typing import Any, Final, NamedTuple, TypeVar

from opto_cli.vocab import (
    ACTIVITIES,
    CHOICES,
    EVALUATION,
    EVENTS_TABLE,
    HANDOVERS,
    OBJECT,
    OBJECT_TABLES,
    PARAMETERS,
    QUESTIONNAIRE_FILE,
    QUESTIONNAIRE_SCHEMA,
    SCHEMAS,
    TUNED,
    handover_schema,
    schemas,
)

NUMBER: Final = r"[+-]?(?=\.?[0-9])[0-9]*+(?:\.[0-9]*+)?+(?:[eE][+-]?[0-9]{1,4}+)?+"
"""A number written with the ASCII digits (at least one), its exponent (if any) at most 4
digits; possessive (`*+`), as nothing after a part could take what it took back. (Python's
`float()` and `Decimal()` also read "٥", "1_0", " 1" and "inf", and `Decimal()` refuses an
exponent beyond its limits: none of them is a cell opto writes)."""
TIME: Final = (
    r"[0-9]{4}-[0-9]{2}-[0-9]{2}[T ][0-9]{2}:[0-9]{2}(?::[0-9]{2}(?:\.[0-9]{1,6}+)?+)?+"
    r"(?:Z|[+-][0-9]{2}:[0-9]{2})?+"
)
"""An ISO 8601 wall-clock time as `datetime.isoformat` writes it (`storage.now`)."""

INT_DIGITS: Final = 18
"""The most digits of an int cell: any such number fits the analysis' 64-bit ints."""

CELL: Final[dict[str, str]] = {
    "int": rf"-?[0-9]{{1,{INT_DIGITS}}}",
    "decimal": NUMBER,
    "float": NUMBER,
    "bool": r"true|false",
    "time": TIME,
    "str": r"(?s:.+)",
}
"""Each column kind's cell as a pattern, matched whole (a cell of a required column is never
empty; a `KIND?` column also takes ""). Beyond its pattern a decimal or float cell must be
finite as a float, and a time a date and time that exist (`cell_ok`): the analysis computes
with floats and datetimes."""

DESCRIBE: Final[dict[str, str]] = {
    "int": "a whole number",
    "float": "a number",
    "decimal": "a decimal number",
    "bool": "true or false",
    "str": "text",
    "time": "an ISO 8601 time such as 2024-05-01T10:00:00+00:00",
}
"""What a cell of each kind must be, in words (the analysis' messages)."""

_PATTERNS = {kind: re.compile(pattern) for kind, pattern in CELL.items()}
_COLUMNS = {kind: re.compile(f"(?:{p})(?:\n(?:{p}))*") for kind, p in CELL.items()}


def _finite(text: str) -> bool:
    return math.isfinite(float(text))


def _exists(text: str) -> bool:
    try:
        datetime.fromisoformat(text)
    except ValueError:
        return False
    return True


def _all_finite(cells: Iterable[str]) -> bool:
    return all(map(math.isfinite, map(float, cells)))


def _all_exist(cells: Iterable[str]) -> bool:
    try:
        deque(map(datetime.fromisoformat, cells), maxlen=0)
    except ValueError:
        return False
    return True


_BEYOND: Final[dict[str, Callable[[str], bool]]] = {
    "decimal": _finite,
    "float": _finite,
    "time": _exists,
}
_BEYOND_ALL: Final[dict[str, Callable[[Iterable[str]], bool]]] = {
    "decimal": _all_finite,
    "float": _all_finite,
    "time": _all_exist,
}
"""`_BEYOND` over a whole column, in C loops (no Python call per cell)."""


def cell_ok(spec: str, text: str) -> bool:
    """Whether `text` is a valid cell of a column of kind `spec` ("int", "float?", …; a
    trailing "?" also takes an empty cell)."""
    kind = spec.removesuffix("?")
    if text == "" and spec.endswith("?"):
        return True
    if not _PATTERNS[kind].fullmatch(text):
        return False
    beyond = _BEYOND.get(kind)
    return beyond is None or beyond(text)


def column_ok(spec: str, texts: Iterable[str]) -> bool:
    """Whether every cell of a column is valid (`cell_ok`): each distinct cell once, the
    pattern matched at C speed on them all joined by newlines (no valid cell but text holds
    one, and text has no pattern to match)."""
    kind = spec.removesuffix("?")
    if kind == "str":  # any text, "" only in an optional column: no set of a long column
        return spec.endswith("?") or all(texts)
    cells = set(texts)
    if spec.endswith("?"):
        cells.discard("")
    elif "" in cells:
        return False
    if not cells:
        return True
    joined = "\n".join(cells)
    if joined.count("\n") != len(cells) - 1 or not _COLUMNS[kind].fullmatch(joined):
        return False
    beyond = _BEYOND_ALL.get(kind)
    return beyond is None or beyond(cells)


PLAIN: Final[dict[str, bytes]] = {"int": b"-0123456789", "float": b"+-.0123456789"}
"""The bytes of an int or float cell that the analysis lets pandas' C parser read straight to
int64 or float64 (`analysis.tables`), with no text kept. A cell of only these bytes that the
parser reads whole is one `CELL` takes, given at most `INT_DIGITS` digits for an int and a
finite float: with no exponent, space or letter, the parser's grammar is the pattern's
(`-?digits`; `[+-]?digits[.digits]`, a digit at least). Any other cell (an exponent, `inf`, a
space, an empty cell of a required column) leaves its table to the text path, `column_ok`'s."""


def first_bad(spec: str, texts: Sequence[str]) -> int | None:
    """The index of the first invalid cell of a column, or None."""
    if column_ok(spec, texts):
        return None
    return next(i for i, text in enumerate(texts) if not cell_ok(spec, text))


# --- the records -------------------------------------------------------------------------------


class Handover(NamedTuple):
    """A `handovers.csv` row."""

    handover: int
    phase: str
    parameter: str
    comparison: int | None
    trial: int | None
    slot: int | None
    attempt: int
    values: Mapping[str, Decimal]
    """What the handover ran at, by the protocol's parameter (its columns, in protocol order)."""
    success: bool
    failure: str
    duration: float
    sim_start: float
    peak_speed: float | None
    release_force: float | None
    reached_x: float | None
    reached_y: float | None
    reached_z: float | None
    robot_active: float
    person_active: float
    started_at: str
    object: str = ""
    """The object handed over (`vocab.OBJECT`; "" in a session without objects)."""

    def value(self, parameter: str) -> Decimal:
        """The value this handover ran `parameter` at."""
        return self.values[parameter]


_VALUES_AT: Final = Handover._fields.index("values")


class Activity(NamedTuple):
    """An `activities.csv` row: one interval of one agent's part of a handover."""

    handover: int
    agent: str
    activity: str
    start: float
    end: float


class Choice(NamedTuple):
    """A `choices.csv` row: an answer to a pair (`choose`) or one taken back (`undo`)."""

    parameter: str
    comparison: int
    action: str
    option_1: Decimal
    option_2: Decimal
    choice: int
    chosen: Decimal | None
    shown: int
    response_time: float | None
    answered_at: str
    object: str = ""


class Tuned(NamedTuple):
    """A `tuned.csv` row: a parameter's tuned value."""

    parameter: str
    value: Decimal
    comparisons: int
    stop_reason: str
    reading: str
    handovers: int
    seconds: float
    object: str = ""


class Evaluation(NamedTuple):
    """An `evaluation.csv` row: one trial's answer."""

    trial: int
    parameter: str
    offset_steps: Decimal
    tuned_value: Decimal
    moved_value: Decimal
    tuned_slot: int
    answer: int
    correct: bool
    response_time: float | None
    answered_at: str
    object: str = ""


class Event(NamedTuple):
    """An `events.csv` row."""

    event: str
    phase: str
    parameter: str
    comparison: int | None
    trial: int | None
    answer: str
    detail: str
    at: str
    object: str = ""


class Questionnaire(NamedTuple):
    """A `questionnaires.csv` row: one answered item."""

    when: str
    instrument: str
    item: str
    score: Decimal
    source: str
    entered_at: str


Record = Handover | Activity | Choice | Tuned | Evaluation | Event | Questionnaire
R = TypeVar("R", Handover, Activity, Choice, Tuned, Evaluation, Event, Questionnaire)

TABLE_OF: Final[dict[type[Record], str]] = {
    Handover: HANDOVERS,
    Activity: ACTIVITIES,
    Choice: CHOICES,
    Tuned: TUNED,
    Evaluation: EVALUATION,
    Event: EVENTS_TABLE,
    Questionnaire: QUESTIONNAIRE_FILE,
}
"""Each record type's table (its fields are the table's columns, in order, a handover's
`values` standing for the protocol's parameter columns: a test checks)."""
RECORD_OF: Final[dict[str, type[Record]]] = {table: kind for kind, table in TABLE_OF.items()}

SCHEMA: Final[dict[str, dict[str, str]]] = {**SCHEMAS, QUESTIONNAIRE_FILE: QUESTIONNAIRE_SCHEMA}
"""Every table's columns and kinds, the participant's questionnaires included."""


def _bool(text: str) -> bool:
    return text == "true"


_CONVERT: Final[dict[str, Callable[[str], Any]]] = {
    "int": int,
    "decimal": Decimal,
    "float": float,
    "bool": _bool,
    "time": str,
    "str": str,
}


def _optional(convert: Callable[[str], Any]) -> Callable[[str], Any]:
    return lambda text: convert(text) if text else None


def schema(
    table: str, parameters: Sequence[str] = PARAMETERS, objects: bool = False
) -> dict[str, str]:
    """A table's columns and kinds; handovers.csv's for the protocol's `parameters`, and the
    `object` column where a protocol declares objects."""
    if objects and table in OBJECT_TABLES:
        return schemas(parameters, objects)[table]
    return handover_schema(parameters) if table == HANDOVERS else SCHEMA[table]


def _converters(
    table: str, columns: Mapping[str, str] | None = None
) -> tuple[Callable[[str], Any], ...]:
    out = []
    for spec in (columns or SCHEMA[table]).values():
        kind = spec.removesuffix("?")
        convert = _CONVERT[kind]
        optional = spec.endswith("?") and kind not in ("str", "time")
        out.append(_optional(convert) if optional else convert)
    return tuple(out)


_CONVERTERS: Final = {table: _converters(table) for table in SCHEMA}


def _with_object(table: str, objects: bool) -> tuple[Callable[[str], Any], ...]:
    """The table's cell converters, with the `object` column's where it has one."""
    extra = (str,) if objects and table in OBJECT_TABLES else ()
    return (*_CONVERTERS[table], *extra)


def _pad(table: str, objects: bool) -> tuple[str, ...]:
    """The record's `object` where its table has none (a session without objects): ""."""
    return ("",) if table in OBJECT_TABLES and not objects else ()


@cache
def _handover_maker(
    parameters: tuple[str, ...], objects: bool = False
) -> Callable[[Sequence[str]], Handover]:
    """A handovers.csv row's cells (for these parameter columns) as its record."""
    converters = _with_object(HANDOVERS, objects)
    head, tail = converters[:_VALUES_AT], converters[_VALUES_AT + len(PARAMETERS) :]
    end = _VALUES_AT + len(parameters)
    pad = _pad(HANDOVERS, objects)
    if len(parameters) != len(set(parameters)):
        raise ValueError(f"parameter columns {list(parameters)} name one twice")

    def make(cells: Sequence[str]) -> Handover:
        if len(cells) != end + len(tail):
            raise ValueError(f"{len(cells)} cells, expected {end + len(tail)}")
        return Handover._make(
            [
                *(c(t) for c, t in zip(head, cells[:_VALUES_AT], strict=True)),
                dict(zip(parameters, map(Decimal, cells[_VALUES_AT:end]), strict=True)),
                *(c(t) for c, t in zip(tail, cells[end:], strict=True)),
                *pad,
            ]
        )

    return make


def parse(
    record: type[R],
    rows: Iterable[Sequence[str]],
    parameters: Sequence[str] = PARAMETERS,
    objects: bool = False,
) -> list[R]:
    """Rows of `record`'s table, each cell already valid (`cell_ok`), as records
    (`parameters`: handovers.csv's parameter columns; `objects`: the rows end in `object`)."""
    if record is Handover:
        make_handover = _handover_maker(tuple(parameters), objects)
        return [make_handover(cells) for cells in rows]  # type: ignore[misc]
    make = record._make
    table = TABLE_OF[record]
    converters = _with_object(table, objects)
    pad = list(_pad(table, objects))
    return [make([c(t) for c, t in zip(converters, cells, strict=True)] + pad) for cells in rows]


def parse_row(
    table: str, cells: Sequence[str], parameters: Sequence[str] = PARAMETERS, objects: bool = False
) -> Record:
    """One valid row of `table` as its record (the record a resume would read back)."""
    if table == HANDOVERS:
        return _handover_maker(tuple(parameters), objects)(cells)
    converters = _with_object(table, objects)
    pad = list(_pad(table, objects))
    return RECORD_OF[table]._make([c(t) for c, t in zip(converters, cells, strict=True)] + pad)


def parameters_of(header: Sequence[str]) -> tuple[str, ...] | None:
    """The parameter columns of a handovers.csv header (the columns between the fixed ones),
    or None when the fixed columns are not where they belong."""
    fixed = list(SCHEMA[HANDOVERS])
    head, tail = fixed[:_VALUES_AT], fixed[_VALUES_AT + len(PARAMETERS) :]
    if header and header[-1] == OBJECT:  # a protocol with objects: its last column
        header = header[:-1]
    middle = header[len(head) : len(header) - len(tail)]
    if (
        list(header[: len(head)]) != head
        or list(header[len(header) - len(tail) :]) != tail
        or not middle
        or len(set(middle)) != len(middle)
        or any(name in fixed and name not in PARAMETERS for name in middle)
    ):
        return None
    return tuple(middle)
