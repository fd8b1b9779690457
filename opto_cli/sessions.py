"""An overview of the sessions in a data folder (`opto sessions`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from opto_cli import storage
from opto_cli.errors import OptoError
from opto_cli.plan import effective_choices
from opto_cli.vocab import CHOICES, HANDOVERS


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
    started: str
    updated: str


def overview(data_dir: Path) -> list[SessionRow]:
    """One row per session under `data_dir`, by participant then session number."""
    if not data_dir.is_dir():
        raise OptoError(f"{data_dir} is not a folder", hint="Pass the data folder, e.g. data/")
    rows = []
    for participant_dir in storage.iter_participants(data_dir):
        for info in storage.sessions(participant_dir):
            handovers = storage.read_rows(info.path, HANDOVERS)
            choices = storage.read_rows(info.path, CHOICES)
            parameters = {row["parameter"] for row in choices}
            rows.append(
                SessionRow(
                    participant=info.participant,
                    session=info.session,
                    kind=info.kind,
                    status=info.status,
                    phase=str(info.meta.get("phase") or "-"),
                    handovers=len(handovers),
                    failed=sum(1 for row in handovers if row["success"] != "true"),
                    comparisons=sum(len(effective_choices(choices, p)) for p in parameters),
                    started=str(info.meta.get("started_at") or ""),
                    updated=str(info.meta.get("updated_at") or ""),
                )
            )
    return rows
