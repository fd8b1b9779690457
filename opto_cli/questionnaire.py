"""Questionnaire instruments (`protocols/questionnaires.toml`) and checked answers to them.

Pure parsing and validation: the instruments file into frozen objects, one typed answer at the
prompt, a survey export (CSV: participant, instrument, item, score) into rows. Writing them is
`storage.append_questionnaire`'s job; prompting is the command's.
"""

from __future__ import annotations

import io
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any, Literal

import opto_cli
from opto_cli.decimals import parse_whole
from opto_cli.errors import OptoError
from opto_cli.limits import (
    IMPORT_CELL_CHARS,
    QUESTIONNAIRES_BYTES,
    TOO_DEEP,
    UnreadableError,
    csv_reader,
    read_input,
)
from opto_cli.session.storage import check_participant_id, now

When = Literal["pre", "post"]
WHENS: tuple[When, ...] = ("pre", "post")
ANALYSIS_KEYS = ("trust", "safety", "perceived_fluency")
IMPORT_COLUMNS = ("participant", "instrument", "item", "score")
IMPORT_OPTIONAL = ("when",)
IMPORT_PROBLEMS_SHOWN = 20
"""The most bad rows an import's refusal lists (then how many more)."""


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
    step: int = 1
    """The answers lie on min, min + step, …, max (a raw NASA-TLX: 0–100 in steps of 5)."""

    def item(self, item_id: str) -> Item | None:
        """The item with this id (any case: `TAP_01` is `tap_01`)."""
        exact = next((i for i in self.items if i.id == item_id), None)
        if exact is not None:
            return exact
        return next((i for i in self.items if i.id.casefold() == item_id.casefold()), None)

    def question(self, number: int, item: Item) -> str:
        """The item as read to the participant: its label and the scale, never analysis notes
        such as reverse scoring."""
        return f"{number}/{len(self.items)} {item.id}: {item.label} [{self.range_text()}]"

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
        steps = f" in steps of {self.step}" if self.step != 1 else ""
        return f"{self.minimum}–{self.maximum}{steps}"

    def scale(self) -> dict[str, int]:
        """What its scores are given on, as `questionnaire_scales.json` records it."""
        return {"min": self.minimum, "max": self.maximum, "step": self.step}

    def answers_text(self) -> str:
        """The answers the scale takes, as its refusals name them."""
        steps = f" in steps of {self.step}" if self.step != 1 else ""
        return f"a whole number from {self.minimum} to {self.maximum}{steps}"

    def takes(self, score: int) -> bool:
        """Whether the score is one of the scale's answers."""
        return self.minimum <= score <= self.maximum and (score - self.minimum) % self.step == 0


@dataclass(frozen=True)
class Instruments:
    """Every instrument of the study, and which scales the analysis correlates."""

    path: Path
    instruments: Mapping[str, Instrument]
    analysis: Mapping[str, str]

    def get(self, name: str) -> Instrument | None:
        """The instrument of this name, in any case (`NARS` is `nars`)."""
        exact = self.instruments.get(name)
        if exact is not None:
            return exact
        folded = name.casefold()
        return next((i for n, i in self.instruments.items() if n.casefold() == folded), None)

    def for_when(self, when: str) -> list[Instrument]:
        return [i for i in self.instruments.values() if i.when == when]

    def scales(self) -> list[str]:
        return [s for i in self.instruments.values() for s in i.scales()]


def default_instruments_path() -> Path:
    """The checkout's `protocols/questionnaires.toml`, or the installed copy."""
    found = opto_cli.shipped_file("questionnaires.toml")
    if found is not None:
        return found
    raise OptoError(
        "the questionnaire definitions protocols/questionnaires.toml are not installed",
        hint="Pass a file with --questionnaires FILE.",
    )


def load_instruments(path: Path | None = None) -> Instruments:
    """Read and check an instruments file; errors name the file, the key and what was expected."""
    path = path if path is not None else default_instruments_path()
    try:
        data = tomllib.loads(read_input(path, QUESTIONNAIRES_BYTES).decode("utf-8-sig"))
    except UnreadableError as exc:
        raise OptoError(f"{path}: {exc.reason}") from None
    except UnicodeDecodeError:
        raise OptoError(f"{path}: is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise OptoError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise OptoError(f"{path}: {TOO_DEEP}") from None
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
        if any(n.casefold() == name.casefold() for n in out):
            raise bad(where, "another instrument has this name in another case")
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
        step = raw.get("step", 1)
        if isinstance(step, bool) or not isinstance(step, int) or step < 1:
            raise bad(f"{where}.step", f"expected a whole number of at least 1, got {step!r}")
        if (ints["max"] - ints["min"]) % step:
            raise bad(f"{where}.step", "expected max - min to be a whole number of steps")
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
            step=step,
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
    want = instrument.answers_text()
    stripped = text.strip()
    try:
        value = parse_whole(stripped)
    except ValueError:
        raise ValueError(f"expected {want} (digits 0-9), got {stripped[:40]!r}") from None
    if not instrument.takes(value):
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
    """A survey export (participant, instrument, item, score, optionally when; more columns are
    ignored; headers, instrument names and item ids in any case).

    Every row is checked; when any is bad, one OptoError lists every bad row with its line and
    what is wrong, so nothing is written from a file with a mistake in it. An item given twice
    for one participant is an error too (which one would count is not obvious).
    """
    read = read_import(text, instruments, name)
    refuse_import(read.problems, read.hint(instruments))
    if not read.answers:
        raise OptoError(f"{name}: no rows to import")
    return read.answers


IMPORT_HINT = "Correct them in the export (or pass what it asks) and import it again."


def refuse_import(problems: Sequence[str], hint: str = IMPORT_HINT) -> None:
    """One OptoError listing every problem of an import (the first `IMPORT_PROBLEMS_SHOWN`),
    or nothing when there is none: all of them in one round, nothing imported."""
    if not problems:
        return
    head = f"{len(problems)} problems, nothing imported:\n" if len(problems) > 1 else ""
    shown = list(problems[:IMPORT_PROBLEMS_SHOWN])
    if len(problems) > len(shown):  # 200,000 bad rows printed 200,000 lines
        shown.append(
            f"… and {len(problems) - len(shown):,} more problems (the first {len(shown)} shown)"
        )
    raise OptoError(head + "\n".join(shown), hint=hint)


@dataclass(frozen=True)
class ImportRows:
    """An export read: its good rows' answers, every problem found, and the instruments that
    had a score off their declared scale."""

    answers: list[Answer]
    problems: list[str]
    off_scale: tuple[str, ...]

    def hint(self, instruments: Instruments) -> str:
        """The refusal's hint: where a scale is declared, when a score was off it (an export on
        another scale, such as a raw NASA-TLX of 0–100, is refused against a 1–7 one)."""
        if not self.off_scale:
            return IMPORT_HINT
        scales = ", ".join(f"{n} {instruments.instruments[n].range_text()}" for n in self.off_scale)
        return (
            f"{IMPORT_HINT} The answer scales ({scales}) are min, max and step of "
            f"[instruments.NAME] in {instruments.path}: an export on another scale (a raw "
            "NASA-TLX is 0–100 in steps of 5) needs its own file, given with --questionnaires, "
            "for the import and for opto analyze."
        )


def read_import(text: str, instruments: Instruments, name: str = "<import>") -> ImportRows:
    """`parse_import`'s answers and every problem it found (the header's alone when the header
    itself is wrong), without raising for the rows: the caller adds its own and refuses once."""
    reader = csv_reader(io.StringIO(text))
    header = [h.strip().casefold() for h in next(reader, [])]
    for column in (*IMPORT_COLUMNS, *IMPORT_OPTIONAL):
        at = [i + 1 for i, h in enumerate(header) if h == column]
        if len(at) > 1:  # which one counts is not obvious: the first was used silently
            raise OptoError(
                f"{name}: the header names {column} {len(at)} times (columns "
                f"{', '.join(map(str, at))})",
                hint="Keep one column of each name in the export (headers are read in any case).",
            )
    missing = [c for c in IMPORT_COLUMNS if c not in header]
    if missing:
        raise OptoError(
            f"{name}: missing column(s) {', '.join(missing)}; expected a header with "
            f"{', '.join(IMPORT_COLUMNS)} (any case)"
        )
    where_col = {c: header.index(c) for c in (*IMPORT_COLUMNS, *IMPORT_OPTIONAL) if c in header}
    answers: list[Answer] = []
    problems: list[str] = []
    seen: dict[tuple[str, str, str], int] = {}
    off_scale: dict[str, None] = {}
    row_number = 0
    for cells in reader:
        if not any(c.strip() for c in cells):
            continue  # a blank line is not a row
        row_number += 1
        where = f"row {row_number} (line {reader.line_num})"
        values = {c: (cells[i].strip() if i < len(cells) else "") for c, i in where_col.items()}
        long = [c for c, v in values.items() if len(v) > IMPORT_CELL_CHARS]
        if long:
            problems.append(
                f"{name}: {where}: the {long[0]} cell has {len(values[long[0]]):,} characters; "
                f"at most {IMPORT_CELL_CHARS:,}"
            )
            continue
        problem, answer, off = _import_row(values, instruments)
        if off is not None:
            off_scale[off] = None
        if answer is not None:
            key = (answer.participant, answer.instrument, answer.item)
            if key in seen:
                problem = (
                    f"{answer.participant} {answer.instrument} {answer.item} is given again "
                    f"(first on row {seen[key]})"
                )
            else:
                seen[key] = row_number
                answers.append(answer)
        if problem is not None:
            problems.append(f"{name}: {where}: {problem}")
    return ImportRows(answers, problems, tuple(off_scale))


def _import_row(
    values: Mapping[str, str], instruments: Instruments
) -> tuple[str | None, Answer | None, str | None]:
    """One export row checked: (what is wrong, None, the instrument when its score is off the
    scale) or (None, its answer, None)."""
    try:
        participant = check_participant_id(values["participant"])
    except OptoError as exc:
        return exc.message, None, None
    instrument = instruments.get(values["instrument"])
    if instrument is None:
        return (
            (
                f"unknown instrument {values['instrument']!r}; expected one of "
                f"{', '.join(instruments.instruments)}"
            ),
            None,
            None,
        )
    item = instrument.item(values["item"])
    if item is None:
        return (
            (
                f"{instrument.name} has no item {values['item']!r} (its items: "
                f"{instrument.items[0].id} ... {instrument.items[-1].id})"
            ),
            None,
            None,
        )
    when = values.get("when", "").casefold()
    if when and when != instrument.when:
        return f"{instrument.name} is a {instrument.when} questionnaire, not {when!r}", None, None
    try:
        score = parse_score(values["score"], instrument)
    except ValueError as exc:
        return f"score for {instrument.name} {item.id}: {exc}", None, instrument.name
    return None, Answer(participant, instrument.when, instrument.name, item.id, score), None


def latest_scores(rows: Sequence[Mapping[str, str]], when: str) -> dict[tuple[str, str], str]:
    """The standing score per (instrument, item) of one `when` in a participant's
    `questionnaires.csv` rows (the latest row counts)."""
    return {(r["instrument"], r["item"]): r["score"] for r in rows if r["when"] == when}


def _same(score_text: str, score: int) -> bool:
    try:
        return Decimal(score_text) == score
    except InvalidOperation:
        return False


def standing_scores(rows: Sequence[Mapping[str, str]]) -> dict[tuple[str, str, str], str]:
    """The score that counts per (when, instrument, item): the item's last row."""
    return {(r["when"], r["instrument"], r["item"]): r["score"] for r in rows}


def already_recorded(answers: Sequence[Answer], rows: Sequence[Mapping[str, str]]) -> list[bool]:
    """Per answer (all of one participant): whether recording it would add nothing, because
    its item's standing score (the last row) is this one.

    A score that differs is recorded, and counts: a corrected export (5, then 4, then 5 again)
    ends at 5, where a rule that skipped any score imported before kept the 4."""
    standing = standing_scores(rows)
    out = []
    for a in answers:
        key = (a.when, a.instrument, a.item)
        out.append(key in standing and _same(standing[key], a.score))
    return out


def scale_text(scale: Mapping[str, int]) -> str:
    """`1–7`, `0–100 in steps of 5`: a recorded scale as the instruments file's would read."""
    steps = f" in steps of {scale['step']}" if scale["step"] != 1 else ""
    return f"{scale['min']}–{scale['max']}{steps}"


def scale_problems(
    where: Path, recorded: Mapping[str, Mapping[str, int]], instruments: Instruments
) -> list[str]:
    """Each instrument whose scores `where` records as given on another scale than the one
    `instruments` has now (a scale edited after scores were entered): those scores would be
    read on the wrong scale."""
    out = []
    for name, scale in recorded.items():
        inst = instruments.get(name)
        if inst is not None and inst.scale() != dict(scale):
            out.append(
                f"{where}: {name}'s scores were given on {scale_text(scale)}, but "
                f"{instruments.path} has it on {inst.range_text()} now"
            )
    return out
