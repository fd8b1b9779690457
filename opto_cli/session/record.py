"""A session's record is the contract its resume honours (issue 31): a resume runs on only
over files the session could have written itself, and otherwise says which file, which row
and what it expected, exit 2, with nothing written.

Checked here, before anything is reopened for writing: the protocol text session.json carries
against its sha256, and every table the session was created with still there (a deleted
handovers.csv had its rows lost and their numbers reused), and the handovers numbered 1, 2, …
in order, with none missing (a row deleted by hand). Each cell is checked by its column's rule
as the rows are read after the crash repair (`storage.read_records`), and then the answers
against the plan: the choices replay to the pairs they name, the tuned values and the
evaluation's trials (`replay`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.session import replay
from opto_cli.session.plan import Design, Records
from opto_cli.vocab import HANDOVERS, META, TABLES

EDITED = (
    "The session's files were changed after opto wrote them: restore them (from a backup), or "
    "start the participant anew with --new-session (this session is kept, marked aborted)."
)


def check_files(path: Path, meta: Mapping[str, Any]) -> None:
    """OptoError when session.json's protocol text is not the one its sha256 names, or a
    table of the session is gone."""
    proto = meta.get("protocol")
    proto = proto if isinstance(proto, dict) else {}
    text = proto.get("text")
    if isinstance(text, str):  # format 2 on: the protocol travels with the session
        digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
        if digest != proto.get("sha256"):
            raise OptoError(
                f"{path / META}: protocol.text does not match protocol.sha256 (the "
                f"text's sha256 is {digest[:12]}…, the recorded one "
                f"{str(proto.get('sha256'))[:12]}…)",
                hint=EDITED,
            )
    missing = [t for t in TABLES if not (path / t).is_file()]
    if missing and any(_has_rows(path / t) for t in TABLES if t not in missing):
        # (a session killed while its folder was made has no row yet: its tables are made now)
        raise OptoError(
            f"{path / missing[0]}: missing; the session was created with it and has recorded "
            "rows since, so its rows are lost and a resume would number the next ones anew",
            hint=EDITED,
        )


def _has_rows(table: Path) -> bool:
    """Whether a table holds a line beyond its header."""
    with table.open("rb") as handle:
        handle.readline()
        return bool(handle.readline())


def check_handovers(path: Path) -> None:
    """OptoError when handovers.csv's whole rows are not numbered 1, 2, … in order (a torn
    last row, a crash's, is left to the repair that follows)."""
    lines = (path / HANDOVERS).read_bytes().split(b"\n")
    for row, line in enumerate(lines[1:-1], start=1):
        number = line.split(b",", 1)[0].decode("utf-8", "replace")
        if number != str(row):
            raise OptoError(
                f"{path / HANDOVERS}: row {row} (line {row + 1}): column 'handover': expected "
                f"{row} (the handovers are numbered in order), got {number!r}",
                hint=EDITED,
            )


def check_replay(path: Path, protocol: Protocol, records: Records, design: Design) -> None:
    """OptoError naming the first answer row the session could not have written: a choice
    whose comparison or pair is not where the standing choices replay to (a row deleted, an
    option edited), a tuned value they do not end at, an evaluation trial the tuned values and
    the seed do not give (`replay`)."""
    found = replay.check(protocol, records, design)
    if found is not None:
        raise OptoError(found.at(path), hint=EDITED)
