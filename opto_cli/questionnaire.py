"""Questionnaire instruments (`protocols/questionnaires.toml`) and checked answers to them.

Pure parsing and validation: the instruments file into frozen objects, one typed answer at the
prompt, a survey export (CSV: participant, instrument, item, score) into rows. Writing them is
`storage.append_questionnaire`'s job; prompting is the command's.
"""

from __future__ import annotations

import csv
import io
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from opto_cli.errors import OptoError
from opto_cli.storage import check_participant_id, now

When = Literal["pre", "post"]
WHENS: tuple[When, ...] = ("pre", "post")
ANALYSIS_KEYS = ("trust", "safety", "perceived_fluency")
IMPORT_COLUMNS = ("participant", "instrument", "item", "score")


@dataclass(frozen=True)
class Item:
    """One item: its id, a short reminder of what it asks, its subscale and direction."""

    id: str
    label: str
    subscale: str
    reverse: bool


@dataclass(frozen=True)
class Instrument:
    """One questionnaire: when it is given, its answer scale and its items."""

    name: str
    title: str
    cite: str
    when: When
    minimum: int
    maximum: int
    agree: int
    total: bool
    items: tuple[Item, ...]

    def item(self, item_id: str) -> Item | None:
        return next((i for i in self.items if i.id == item_id), None)

    def subscales(self) -> tuple[str, ...]:
        """Subscale names in the order their first item appears."""
        return tuple(dict.fromkeys(i.subscale for i in self.items if i.subscale))

    def scales(self) -> tuple[str, ...]:
        """Every reported scale: the total (named after the instrument), then the subscales."""
        return ((self.name,) if self.total else ()) + tuple(
            f"{self.name}.{s}" for s in self.subscales()
        )

    def scale_items(self, scale: str) -> tuple[Item, ...]:
        """The items a scale (as `scales` names it) averages."""
        if scale == self.name:
            return self.items
        sub = scale.split(".", 1)[1]
        return tuple(i for i in self.items if i.subscale == sub)

    def scored(self, item: Item, score: float) -> float:
        """The score after reverse scoring."""
        return self.minimum + self.maximum - score if item.reverse else score

    def range_text(self) -> str:
        return f"{self.minimum}–{self.maximum}"


@dataclass(frozen=True)
class Instruments:
    """Every instrument of the study, and which scales the analysis correlates."""

    path: Path
    instruments: Mapping[str, Instrument]
    analysis: Mapping[str, str]

    def get(self, name: str) -> Instrument | None:
        return self.instruments.get(name)

    def for_when(self, when: str) -> list[Instrument]:
        return [i for i in self.instruments.values() if i.when == when]

    def scales(self) -> list[str]:
        return [s for i in self.instruments.values() for s in i.scales()]


def default_instruments_path() -> Path:
    """The checkout's `protocols/questionnaires.toml`, or the installed copy."""
    here = Path(__file__).resolve().parent
    for candidate in (
        here.parent / "protocols" / "questionnaires.toml",
        here / "protocols" / "questionnaires.toml",
    ):
        if candidate.is_file():
            return candidate
    raise OptoError(
        "the questionnaire definitions protocols/questionnaires.toml are not installed",
        hint="Pass a file with --questionnaires FILE.",
    )


def load_instruments(path: Path | None = None) -> Instruments:
    """Read and check an instruments file; errors name the file, the key and what was expected."""
    path = path if path is not None else default_instruments_path()
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise OptoError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise OptoError(f"{path}: cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise OptoError(f"{path}: not valid TOML: {exc}") from None
    return _parse(path, data)


def _parse(path: Path, data: Mapping[str, Any]) -> Instruments:
    def bad(key: str, expected: str) -> OptoError:
        return OptoError(f"{path}: {key}: {expected}")

    table = data.get("instruments")
    if not isinstance(table, dict) or not table:
        raise bad("instruments", "expected a table of instruments")
    out: dict[str, Instrument] = {}
    for name, raw in table.items():
        where = f"instruments.{name}"
        if not isinstance(raw, dict):
            raise bad(where, "expected a table")
        if "." in name:
            raise bad(where, "an instrument name cannot contain '.'")
        when = raw.get("when")
        if when not in WHENS:
            raise bad(f"{where}.when", f"expected pre or post, got {when!r}")
        ints = {}
        for key in ("min", "max", "agree"):
            value = raw.get(key)
            if isinstance(value, bool) or not isinstance(value, int):
                raise bad(f"{where}.{key}", f"expected a whole number, got {value!r}")
            ints[key] = value
        if not ints["min"] < ints["max"]:
            raise bad(f"{where}.min", "expected min < max")
        if not ints["min"] <= ints["agree"] <= ints["max"]:
            raise bad(f"{where}.agree", "expected a score within [min, max]")
        total = raw.get("total", True)
        if not isinstance(total, bool):
            raise bad(f"{where}.total", "expected true or false")
        items_raw = raw.get("items")
        if not isinstance(items_raw, list) or not items_raw:
            raise bad(f"{where}.items", "expected a list of items")
        items: list[Item] = []
        for n, item in enumerate(items_raw):
            at = f"{where}.items[{n}]"
            if not isinstance(item, dict):
                raise bad(at, "expected {id, label, subscale, reverse}")
            unknown = set(item) - {"id", "label", "subscale", "reverse"}
            if unknown:
                raise bad(at, f"unknown key {sorted(unknown)[0]!r}")
            item_id, label = item.get("id"), item.get("label")
            subscale, reverse = item.get("subscale", ""), item.get("reverse", False)
            if not isinstance(item_id, str) or not item_id:
                raise bad(f"{at}.id", "expected a non-empty string")
            if any(i.id == item_id for i in items):
                raise bad(f"{at}.id", f"item {item_id!r} is listed twice")
            if not isinstance(label, str) or not label:
                raise bad(f"{at}.label", "expected a non-empty string")
            if not isinstance(subscale, str) or "." in subscale:
                raise bad(f"{at}.subscale", "expected a name without '.'")
            if not isinstance(reverse, bool):
                raise bad(f"{at}.reverse", "expected true or false")
            items.append(Item(item_id, label, subscale, reverse))
        out[name] = Instrument(
            name=name,
            title=str(raw.get("title", name)),
            cite=str(raw.get("cite", "")),
            when=when,
            minimum=ints["min"],
            maximum=ints["max"],
            agree=ints["agree"],
            total=total,
            items=tuple(items),
        )
    analysis_raw = data.get("analysis", {})
    if not isinstance(analysis_raw, dict):
        raise bad("analysis", "expected a table")
    scales = {s for i in out.values() for s in i.scales()}
    analysis: dict[str, str] = {}
    for key, value in analysis_raw.items():
        if key not in ANALYSIS_KEYS:
            raise bad(f"analysis.{key}", f"unknown key; expected one of {', '.join(ANALYSIS_KEYS)}")
        if value not in scales:
            raise bad(f"analysis.{key}", f"expected one of the scales {sorted(scales)}")
        analysis[key] = value
    return Instruments(path=path, instruments=out, analysis=analysis)


def parse_score(text: str, instrument: Instrument) -> int:
    """A whole-number answer within the instrument's scale, or ValueError saying what is wanted."""
    want = f"a whole number from {instrument.minimum} to {instrument.maximum}"
    stripped = text.strip()
    try:
        value = int(stripped)
    except ValueError:
        raise ValueError(f"expected {want}, got {stripped!r}") from None
    if not instrument.minimum <= value <= instrument.maximum:
        raise ValueError(f"expected {want}, got {value}")
    return value


@dataclass(frozen=True)
class Answer:
    """One checked item score of one participant."""

    participant: str
    when: When
    instrument: str
    item: str
    score: int


def storage_rows(answers: Sequence[Answer], source: str) -> list[dict[str, Any]]:
    """Rows for `storage.append_questionnaire` (one participant's answers)."""
    stamp = now()
    return [
        {
            "when": a.when,
            "instrument": a.instrument,
            "item": a.item,
            "score": a.score,
            "source": source,
            "entered_at": stamp,
        }
        for a in answers
    ]


def parse_import(text: str, instruments: Instruments, name: str = "<import>") -> list[Answer]:
    """A survey export (participant, instrument, item, score; more columns are ignored).

    Every row is checked; the first bad one raises an OptoError naming the file, its row and
    what is wrong, so nothing is written from a file with a mistake in it. An item given twice
    for one participant is an error too (which one would count is not obvious).
    """
    reader = csv.DictReader(io.StringIO(text))
    header = reader.fieldnames or []
    missing = [c for c in IMPORT_COLUMNS if c not in header]
    if missing:
        raise OptoError(
            f"{name}: missing column(s) {', '.join(missing)}; expected a header with "
            f"{', '.join(IMPORT_COLUMNS)}"
        )
    answers: list[Answer] = []
    seen: dict[tuple[str, str, str], int] = {}
    for row_number, row in enumerate(reader, start=1):
        where = f"{name}: row {row_number} (line {reader.line_num})"
        values = {c: (row.get(c) or "").strip() for c in IMPORT_COLUMNS}
        try:
            participant = check_participant_id(values["participant"])
        except OptoError as exc:
            raise OptoError(f"{where}: {exc.message}") from None
        instrument = instruments.get(values["instrument"])
        if instrument is None:
            raise OptoError(
                f"{where}: unknown instrument {values['instrument']!r}; expected one of "
                f"{', '.join(instruments.instruments)}"
            )
        item = instrument.item(values["item"])
        if item is None:
            raise OptoError(
                f"{where}: {instrument.name} has no item {values['item']!r} (its items: "
                f"{instrument.items[0].id} ... {instrument.items[-1].id})"
            )
        try:
            score = parse_score(values["score"], instrument)
        except ValueError as exc:
            raise OptoError(f"{where}: score for {instrument.name} {item.id}: {exc}") from None
        key = (participant, instrument.name, item.id)
        if key in seen:
            raise OptoError(
                f"{where}: {participant} {instrument.name} {item.id} is given again (first on "
                f"row {seen[key]})"
            )
        seen[key] = row_number
        answers.append(Answer(participant, instrument.when, instrument.name, item.id, score))
    if not answers:
        raise OptoError(f"{name}: no rows to import")
    return answers
