"""The session's record as it grows: each row written to its file and to the records the plan
reads, together, so that what the plan derives next is what a resume would derive."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from opto_cli.rows import Choice, Evaluation, Event, Handover, Tuned
from opto_cli.session import storage
from opto_cli.session.answers import Answer
from opto_cli.session.clock import SimClock
from opto_cli.session.plan import Records
from opto_cli.session.signals import StopSignals
from opto_cli.vocab import EVENTS_TABLE, OBJECT, OBJECT_TABLES, RECORD_NAMES, SCHEMAS


def event_row(event: str, **fields: Any) -> dict[str, Any]:
    """An events.csv row: `event` at now, the given cells, every other cell empty."""
    row: dict[str, Any] = {key: "" for key in SCHEMAS[EVENTS_TABLE]}
    row.update(fields)
    row["event"] = event
    row["at"] = storage.now()
    return row


def read_records(writer: storage.SessionWriter) -> Records:
    """The rows a session's folder holds, as the plan reads them."""
    return Records(
        handovers=storage.read_records(writer.path, Handover, writer.parameters),
        choices=storage.read_records(writer.path, Choice),
        tuned=storage.read_records(writer.path, Tuned),
        evaluation=storage.read_records(writer.path, Evaluation),
        events=storage.read_records(writer.path, Event),
    )


class SessionLog:
    """The session's files (`writer`) and the plan's `records` of them, written as one; an
    answer's row also moves the simulated `clock` on by its response time."""

    def __init__(
        self,
        writer: storage.SessionWriter,
        records: Records,
        clock: SimClock,
        guard: StopSignals,
    ) -> None:
        self.writer = writer
        self.records = records
        self.clock = clock
        self.guard = guard
        self.object = ""
        self.at: tuple[str, int | None, int | None] = ("", None, None)
        """Where the session is: the parameter, comparison and trial of the step it is at (a
        note typed at its prompt is recorded there)."""
        """The object of the block the session is in (the runner sets it from each step): every
        row of `vocab.OBJECT_TABLES` records it when the protocol declares objects."""

    @property
    def meta(self) -> dict[str, Any]:
        return self.writer.meta

    @property
    def block(self) -> Records:
        """The records of the block the session is in (all of them without objects)."""
        return self.records.of_object(self.object) if self.writer.objects else self.records

    def write(self, table: str, row: Mapping[str, Any]) -> None:
        if self.writer.objects and table in OBJECT_TABLES:
            row = {**row, OBJECT: self.object}
        with self.guard.deferred():  # the file and the records the plan reads stay the same
            record = self.writer.append(table, row)
            getattr(self.records, RECORD_NAMES[table]).append(record)
        if isinstance(record, Choice | Evaluation):
            self.clock.seconds += self.clock.answer_time(record)

    def write_together(self, table: str, rows: Sequence[Mapping[str, Any]]) -> None:
        """Rows of one answer in one write (a group's choice: a row per parameter); the answer
        moves the clock on once."""
        if self.writer.objects and table in OBJECT_TABLES:
            rows = [{**row, OBJECT: self.object} for row in rows]
        with self.guard.deferred():
            records = self.writer.append_together(table, rows)
            getattr(self.records, RECORD_NAMES[table]).extend(records)
        if records and isinstance(records[0], Choice | Evaluation):
            self.clock.seconds += self.clock.answer_time(records[0])

    def event(self, event: str, **fields: Any) -> None:
        """An events.csv row (`event_row`)."""
        self.write(EVENTS_TABLE, event_row(event, **fields))

    def ignored(self, answer: Answer, why: str, **where: Any) -> None:
        """An answer that changes nothing is still on record: it used a line of a file."""
        self.event("ignored", answer=answer.text, detail=why, **where)

    def info(self) -> storage.SessionInfo:
        return storage.SessionInfo(self.writer.path, dict(self.writer.meta))
