"""An overview of the sessions in a data folder (`opto sessions`)."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from opto_cli.errors import OptoError
from opto_cli.rows import Choice, Evaluation, Handover
from opto_cli.session import storage
from opto_cli.session.undo import resolve_undo


@dataclass(frozen=True)
class SessionRow:
    participant: str
    session: str
    kind: str
    status: str
    phase: str
    handovers: int
    failed: int
    comparisons: int
    """The tuning choices that stand."""
    started: str
    updated: str
    answers: str = "-"
    """Who answered: keyboard, file, simulated (several, `+`-joined, when it changed on resume)."""
    pilot: bool = False
    seconds: float = 0.0
    """At the console, over all the session's runs (session.json `elapsed`; pauses left out)."""
    problem: str = ""
    """Why the session could not be read (status `unreadable`); the others are still listed."""
    trials: int = 0
    """The evaluation trials answered."""

    @property
    def pairs(self) -> int:
        """The pairs answered: its tuning comparisons, or an evaluation session's trials (it
        has no tuning)."""
        return self.trials if self.kind == "evaluation" else self.comparisons


def overview(data_dir: Path) -> list[SessionRow]:
    """One row per session under `data_dir`, by participant then session number.

    A session whose files cannot be read is listed as `unreadable` with the reason, never
    allowed to hide the rest of the listing.
    """
    if not data_dir.is_dir():
        raise OptoError(f"{data_dir} is not a folder", hint="Pass the data folder, e.g. data/")
    rows = []
    for participant_dir in storage.iter_participants(data_dir):
        for path in storage.session_folders(participant_dir):
            try:
                rows.append(_row(path))
            except (OptoError, ValueError, KeyError, OSError, csv.Error) as exc:
                problem = exc.message if isinstance(exc, OptoError) else f"{path}: {exc}"
                rows.append(
                    SessionRow(
                        participant=participant_dir.name,
                        session=path.name,
                        kind="?",
                        status="unreadable",
                        phase="-",
                        handovers=0,
                        failed=0,
                        comparisons=0,
                        started="",
                        updated="",
                        problem=problem,
                    )
                )
    return rows


def _row(path: Path) -> SessionRow:
    info = storage.SessionInfo(path, storage.read_meta(path))
    handovers = storage.read_records(info.path, Handover)
    groups = info.meta.get("groups") or {}
    again = {m for members in groups.values() for m in members[:-1]}  # a group's answer: once
    choices = [row for row in storage.read_records(info.path, Choice) if row.parameter not in again]
    return SessionRow(
        participant=info.participant,
        session=info.session,
        kind=info.kind,
        status=info.status,
        phase=str(info.meta.get("phase") or "-"),
        handovers=len(handovers),
        failed=sum(1 for row in handovers if not row.success),
        comparisons=len(  # the choices that stand (the undo rule, as the plan applies it)
            resolve_undo(
                [row.parameter for row in choices],
                [row.action for row in choices],
                [row.comparison for row in choices],
            ).positions
        ),
        started=str(info.meta.get("started_at") or ""),
        updated=str(info.meta.get("updated_at") or ""),
        answers="+".join(storage.answer_sources(info.meta)) or "-",
        pilot=storage.is_pilot(info.meta),
        seconds=_seconds(info.meta.get("elapsed")),
        trials=len(storage.read_records(info.path, Evaluation)),
    )


def _seconds(value: object) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else 0.0
