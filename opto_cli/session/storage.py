"""Session folders on disk: the only module that writes session files.

`data/<participant>/<session>/` holds `session.json` and five CSV tables (see `SCHEMAS` and
`data/README.md`). Every row is written with one `write` call, flushed and fsynced before the
call returns, so a crash loses at most the row being written; `session.json` is replaced
atomically. A participant folder is locked while a run uses it, and an existing session is
never overwritten: a new run gets the next session id.

Within `regenerable()` (a simulated cohort's worker: sessions regenerated exactly from their
seed) each row is still written with one `write` before the call returns, so it is in the
kernel and a killed process loses nothing, but the fsyncs are batched: every table and
`session.json` are fsynced together when the session pauses, completes or is aborted, not
once a row. Only a machine that goes down (power, kernel) can then lose rows of a session
still running; such a session, written before the machine last booted, is redone from its
seed, not resumed (`written_before_boot`, used by `opto_cli.simulation.cohort`).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import functools
import io
import json
import os
import secrets
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from operator import itemgetter
from pathlib import Path
from typing import TYPE_CHECKING, Any

from opto_cli import rows
from opto_cli.errors import OptoError
from opto_cli.limits import ANSWER_CHARS, TEXT_CHARS, csv_reader, cut
from opto_cli.vocab import (
    ACTIVITIES,
    CHOICES,
    EVENTS_TABLE,
    FORMAT_VERSION,
    HANDOVERS,
    META,
    OBJECT,
    PARAMETERS,
    PARTICIPANT_FILE,
    PARTICIPANT_ID,
    QUESTIONNAIRE_FILE,
    QUESTIONNAIRE_SCHEMA,
    SCALES_FILE,
    SCHEMAS,
    SESSION_ID,
    STATUSES,
    TABLES,
    TUNED,
    schemas,
)

if TYPE_CHECKING:  # only a type here: listing sessions (`opto sessions`) never loads a protocol
    from opto_cli.protocol import Protocol

_ID = PARTICIPANT_ID
_SESSION = SESSION_ID


def check_participant_id(participant: str) -> str:
    """The id itself, or an OptoError: letters, digits, '-' and '_' only (it names a folder)."""
    if not participant:
        raise OptoError("the participant id is empty", hint="Give one such as --participant P07.")
    if not _ID.fullmatch(participant):
        raise OptoError(
            f"the participant id {participant!r} is not allowed: use letters, digits, '-' and "
            "'_' (at most 64, starting with a letter or digit)",
            hint="For example --participant P07.",
        )
    return participant


def participant_folder(data_dir: Path, participant: str) -> Path:
    """The participant's folder under `data_dir`, or an OptoError when writing there is wrong.

    Nothing is ever written outside the data folder: a participant folder that is a link to
    somewhere else, a dangling link, or a file in its place is refused with what to do.
    """
    check_participant_id(participant)
    if data_dir.exists() and not data_dir.is_dir():
        raise OptoError(
            f"the data folder {data_dir} is a file, not a folder",
            hint="Pass a folder with --data (it is created if missing).",
        )
    folder = data_dir / participant
    if data_dir.is_dir():
        _refuse_case_twin(data_dir, participant)
    if folder.is_symlink():
        target = folder.resolve()
        if not target.exists():
            raise OptoError(
                f"{folder} is a link to {target}, which does not exist",
                hint="Remove the link, or restore the folder it points to.",
            )
        if not target.is_relative_to(data_dir.resolve()):
            raise OptoError(
                f"{folder} is a link to {target}, outside the data folder {data_dir}: opto "
                "writes nothing outside it",
                hint="Move the participant's folder into the data folder, or pass --data.",
            )
    if folder.exists() and not folder.is_dir():
        raise OptoError(
            f"{folder} is a file where the participant's folder belongs",
            hint="Move the file away, or choose another --data folder.",
        )
    return folder


def _refuse_case_twin(data_dir: Path, participant: str) -> None:
    """An id that differs from an existing participant's only in case is refused: on a
    case-blind file system the two would share one folder, elsewhere split one person in two."""
    try:
        names = [entry.name for entry in data_dir.iterdir()]
    except OSError:
        return  # the write that follows names the problem
    for name in names:
        if name != participant and name.lower() == participant.lower():
            raise OptoError(
                f"participant {participant} differs only in case from the existing "
                f"participant {name} in {data_dir}",
                hint=f"Use {name} (ids that differ only in case would share one folder on a "
                "case-blind file system), or choose a different id.",
            )


def participant_info(participant_dir: Path) -> dict[str, str]:
    """`<participant>/participant.json`: the participant's information ({} when none)."""
    path = participant_dir / PARTICIPANT_FILE
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise OptoError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise OptoError(f"{path}: expected a JSON object")
    for key, value in data.items():  # as opto writes them: text (a list was shown as one)
        if isinstance(value, bool) or not isinstance(value, str | int):
            raise OptoError(f"{path}: {key}: expected text, got {json.dumps(value)[:60]}")
        if key == "age" and str(value).strip() and not str(value).strip().isdigit():
            raise OptoError(f"{path}: age: expected whole years, got {json.dumps(value)[:60]}")
    return {str(k): str(v) for k, v in data.items()}


def update_participant_info(participant_dir: Path, values: Mapping[str, str]) -> None:
    """Add or change participant information (replaced atomically; earlier keys are kept)."""
    current = participant_info(participant_dir)
    current.update(values)
    participant_dir.mkdir(parents=True, exist_ok=True)
    _write_json(participant_dir / PARTICIPANT_FILE, current)


def protocol_record(protocol: Protocol) -> dict[str, str]:
    """How `session.json` names its protocol: name, path, sha256 and the file's whole text."""
    return {
        "name": protocol.name,
        "path": str(protocol.path),
        "sha256": protocol.sha256,
        "text": protocol.text,
    }


def now() -> str:
    """Wall-clock time as ISO 8601 with the UTC offset, to the millisecond."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def fmt_float(value: float, digits: int = 4) -> str:
    """A measurement as short decimal text: `0.4`, `12.3457`, `0` (never `0.30000000000000004`)."""
    text = f"{value:.{digits}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _cell(value: Any) -> str:
    if type(value) is str:  # most cells (a subclass goes through str())
        return value
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return fmt_float(value)
    return str(value)


def as_text(row: Mapping[str, Any]) -> dict[str, str]:
    """A row as it reads back from the CSV (every value as the text written)."""
    return {key: _cell(value) for key, value in row.items()}


def _csv_line(values: Sequence[Any]) -> str:
    """One CSV line of `values`, each written as `_cell` writes it."""
    return _line([_cell(v) for v in values])


def _line(cells: list[str]) -> str:
    """One CSV line as `csv.writer` writes it; a line with nothing to quote (no comma, quote or
    line break in a cell, and not one empty cell alone) joined directly, as it writes those."""
    line = ",".join(cells)
    if (
        line.count(",") == len(cells) - 1
        and line
        and '"' not in line
        and "\n" not in line
        and "\r" not in line
    ):
        return line + "\n"
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


_REMEMBERED = frozenset(
    k + q for k in ("int", "float", "decimal", "bool") for q in ("", "?")
)  # not times (each new) or text


def _cell_ok(kind: str, text: str) -> bool:
    if kind not in _REMEMBERED or len(text) > 32:
        return rows.cell_ok(kind, text)
    return _short_cell_ok(kind, text)


@functools.lru_cache(maxsize=4096)
def _short_cell_ok(kind: str, text: str) -> bool:
    """`rows.cell_ok` of a short number or word cell, remembered: a session writes the same
    few hundred again and again (a parameter's values, true, 0.4, a row's index)."""
    return rows.cell_ok(kind, text)


def _row_cells(
    table: str, row: Mapping[str, Any], columns: Mapping[str, str] | None = None
) -> list[str]:
    """A row's cells as written, each text cell at most its stated limit (`limits`: the last
    guard, the places text enters say so first), and each checked by its column's rule
    (`rows.cell_ok`): a cell a resume or the analysis would refuse is never written."""
    cells = []
    for column, kind in (columns or rows.SCHEMA[table]).items():
        value = row[column]
        text = _cell(_limited(table, column, kind, value) if kind.startswith("str") else value)
        if not _cell_ok(kind, text):
            raise ValueError(f"{table}: {column} {text!r} is not {kind}")
        cells.append(text)
    return cells


def _row_line(table: str, row: Mapping[str, Any], columns: Mapping[str, str] | None = None) -> str:
    return _line(_row_cells(table, row, columns))


def _limited(table: str, column: str, kind: str, value: Any) -> Any:
    if not kind.startswith("str") or value is None:
        return value
    if table == QUESTIONNAIRE_FILE:
        return cut(_cell(value))
    limit = ANSWER_CHARS if (table, column) == (EVENTS_TABLE, "answer") else TEXT_CHARS
    return cut(str(value), limit)


@dataclass(frozen=True)
class SessionInfo:
    """What `session.json` says, plus where the folder is."""

    path: Path
    meta: Mapping[str, Any]

    @property
    def participant(self) -> str:
        return str(self.meta["participant"])

    @property
    def session(self) -> str:
        return str(self.meta["session"])

    @property
    def status(self) -> str:
        return str(self.meta["status"])

    @property
    def kind(self) -> str:
        return str(self.meta.get("kind", "full"))


def answer_sources(meta: Mapping[str, Any]) -> list[str]:
    """Every answer source of a session, first first (older sessions: `answers` alone)."""
    listed = meta.get("answer_sources")
    if isinstance(listed, list) and listed:
        return [str(x) for x in listed]
    return [str(meta["answers"])] if meta.get("answers") else []


def is_pilot(meta: Mapping[str, Any]) -> bool:
    """A pilot: marked so (`--pilot`), or answered by a simulated participant at any point."""
    return bool(meta.get("pilot")) or "simulated" in answer_sources(meta)


class ParticipantLock:
    """An exclusive lock on a participant folder, held while a run uses it.

    `flock` is released by the kernel when the process dies, so a killed run never holds the
    lock; the file it leaves (with its pid) is cleared by the next run, which says so in
    `stale` ("a lock left by process N, no longer running"). A clean end removes the file.
    """

    def __init__(self, folder: Path) -> None:
        self.created = not folder.exists()
        if self.created:  # its id checked against the others' under the data folder's lock
            with participants_lock(folder.parent):
                _refuse_case_twin(folder.parent, folder.name)
                folder.mkdir(exist_ok=True)
        self.folder = folder
        self.path = folder / ".lock"
        self.stale: str | None = None
        with contextlib.suppress(OSError, ValueError):
            pid = int(self.path.read_text(encoding="ascii").strip() or "0")
            if pid and pid != os.getpid() and not _alive(pid):
                self.stale = f"a lock left by process {pid} (no longer running) was cleared"
        self._held = contextlib.ExitStack()
        self._fd = -1
        try:
            self._fd = self._held.enter_context(
                flocked(
                    self.path,
                    busy=self._busy,
                    replaced=OptoError(
                        f"participant {folder.name}: its lock file keeps being replaced",
                        hint="Another program is removing .lock files in the data folder; stop "
                        "it and retry.",
                    ),
                )
            )
            os.ftruncate(self._fd, 0)
            os.write(self._fd, f"{os.getpid()}\n".encode())
        except BaseException as exc:
            self._held.close()  # what was taken let go, and the folder made for it removed
            self._fd = -1  # (a full disk at the pid left an empty participant folder)
            self._remove_created()
            if isinstance(exc, OSError) and exc.filename is None:
                raise OSError(exc.errno, exc.strerror, str(self.path)) from exc
            raise

    def _busy(self) -> None:
        raise OptoError(
            f"participant {self.folder.name} is in use by another opto run",
            hint="Finish or pause that run first (two runs on one participant are refused).",
        )

    def release(self) -> None:
        if self._fd >= 0:
            self._held.close()
            self._fd = -1
            self._remove_created()

    def _remove_created(self) -> None:
        if self.created:  # a folder this run made and left empty goes too
            with contextlib.suppress(OSError):
                self.folder.rmdir()

    def __enter__(self) -> ParticipantLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@contextlib.contextmanager
def flocked(
    path: Path, busy: Callable[[], None], replaced: OptoError, tries: int = 10
) -> Iterator[int]:
    """The descriptor of the lock file `path`, held with an exclusive `flock`; at the end the
    file is removed while still held, then let go.

    When another process holds it, `busy()` raises or returns to try again. Because an ending
    holder unlinks its file while holding it, a lock taken on a file no longer at `path`
    (another came between our open and our flock) is let go and taken again on the file there
    now; after `tries` such losses, `replaced` is raised. `flock` dies with its process, so a
    killed holder's file is simply taken over.
    """
    lost = 0
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            busy()
            continue
        try:
            same = path.stat().st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # closing lets go of the flock on the unlinked file
        lost += 1
        if lost >= tries:
            raise replaced
    try:
        yield fd
    finally:
        with contextlib.suppress(OSError):  # while held: one waiting on it checks (above)
            path.unlink()
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


_SYNC_EACH = True  # fsync each row as it is written; False only within `regenerable()`


def boot_time() -> float | None:
    """When this machine last booted (seconds since the epoch), if the system says (Linux)."""
    try:
        with Path("/proc/stat").open(encoding="ascii") as handle:
            for line in handle:
                if line.startswith("btime "):
                    return float(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


@contextlib.contextmanager
def regenerable() -> Iterator[None]:
    """Sessions written within are simulated ones, regenerated exactly from their seed: their
    fsyncs are batched (see the module's docstring). Where the boot time is unknown (not
    Linux) a session written before a crash could not be told apart, so nothing changes."""
    global _SYNC_EACH
    before = _SYNC_EACH
    _SYNC_EACH = before and boot_time() is None
    try:
        yield
    finally:
        _SYNC_EACH = before


def written_before_boot(path: Path) -> bool:
    """Whether a session folder was last written before this machine booted."""
    booted = boot_time()
    if booted is None:
        return False
    files = [f for f in path.iterdir() if f.is_file()] if path.is_dir() else []
    return bool(files) and max(f.stat().st_mtime for f in files) < booted


class SessionWriter:
    """Appends rows to one session's tables and keeps `session.json` current."""

    def __init__(
        self,
        path: Path,
        meta: dict[str, Any],
        parameters: Sequence[str] = PARAMETERS,
        objects: bool = False,
    ) -> None:
        self.path = path
        self.meta = meta
        self.parameters = tuple(parameters)
        """The protocol's parameters: handovers.csv's parameter columns."""
        self.objects = objects
        """The protocol declares objects: the tables of `vocab.OBJECT_TABLES` end in `object`."""
        self.schemas = schemas(self.parameters, objects)
        self._sync_each = _SYNC_EACH
        self._fds: dict[str, int] = {}
        try:
            for table, columns in self.schemas.items():
                file_path = path / table
                fd = os.open(file_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
                self._fds[table] = fd
                if os.fstat(fd).st_size == 0:
                    self._write(table, _csv_line(list(columns)))
        except BaseException:
            self.close()  # a full disk at a header: no table left open
            raise

    @classmethod
    def create(
        cls,
        participant_dir: Path,
        meta: Mapping[str, Any],
        parameters: Sequence[str] = PARAMETERS,
        objects: bool = False,
    ) -> SessionWriter:
        """A new session folder with the next free id (never an existing one), its
        handovers.csv with a column per protocol parameter (`parameters`)."""
        for _ in range(1000):
            session = f"S{next_session_number(participant_dir)}"
            path = participant_dir / session
            try:
                path.mkdir(parents=True)
            except FileExistsError:
                continue
            full = {
                "format": FORMAT_VERSION,
                **meta,
                "session": session,
                "id": secrets.token_hex(6),
                "status": "running",
                "started_at": now(),
                "updated_at": now(),
                "ended_at": None,
            }
            try:
                _write_json(path / META, full)
                return cls(path, full, parameters, objects)
            except BaseException as exc:
                _discard(path)  # all or nothing: a full disk left an empty S1/ behind
                if isinstance(exc, OSError) and exc.errno in FULL_DISK:
                    raise OptoError(
                        f"{exc.filename or path}: {exc.strerror}: the new session {session} "
                        "could not be created, and nothing of it is kept",
                        hint="Free some disk space; then run the same command again.",
                    ) from None
                raise
        raise OptoError(f"could not create a new session folder in {participant_dir}")

    @classmethod
    def reopen(cls, path: Path, parameters: Sequence[str] | None = None) -> SessionWriter:
        """Continue writing an existing session after repairing what a crash may have left
        (`parameters`: the protocol's; None: those handovers.csv's header names)."""
        meta = dict(read_meta(path))
        repair(path)
        if parameters is None:
            parameters = header_parameters(path)
        return cls(path, meta, parameters, header_objects(path))

    def append(self, table: str, row: Mapping[str, Any]) -> rows.Record:
        """Write one row (all of the table's columns) and make it durable before returning;
        returns its record, as a resume reads it back."""
        return self.append_together(table, [row])[0]

    def append_together(self, table: str, lines: Sequence[Mapping[str, Any]]) -> list[rows.Record]:
        """Several rows of one answer with one write (a group's choice, a row per parameter),
        each with all of the table's columns; returns their records."""
        columns = self.schemas[table]
        cells = []
        for row in lines:
            missing = [c for c in columns if c not in row]
            extra = [c for c in row if c not in columns]
            if missing or extra:
                raise ValueError(f"{table}: missing {missing}, unexpected {extra}")
            cells.append(_row_cells(table, row, columns))
        self._write(table, "".join(_line(c) for c in cells))
        return [rows.parse_row(table, c, self.parameters, self.objects) for c in cells]

    def append_many(self, table: str, rows: Sequence[Mapping[str, Any]]) -> None:
        """Several rows with one write (e.g. a handover's activity intervals)."""
        if not rows:
            return
        text = "".join(_row_line(table, row, self.schemas[table]) for row in rows)
        self._write(table, text)

    def update(self, **fields: Any) -> None:
        """Change `session.json` fields (status, phase, ...) atomically."""
        self.meta.update(fields)
        self.meta["updated_at"] = now()
        if fields.get("status") in ("complete", "aborted"):
            self.meta["ended_at"] = self.meta["updated_at"]
        stops = self.meta.get("status") in ("paused", "complete", "aborted")
        if stops and not self._sync_each:  # every row down before the status says so
            for fd in self._fds.values():
                os.fsync(fd)
        _write_json(self.path / META, self.meta, sync=self._sync_each or stops)

    def close(self) -> None:
        for fd in self._fds.values():
            os.close(fd)
        self._fds.clear()

    def _write(self, table: str, text: str) -> None:
        """Append whole lines durably; a write that fails partway is taken back.

        So a full disk or an interrupted write never leaves half a row for the next row to
        be glued to (a kill leaves at most a torn last line, which `repair` cuts).
        """
        fd = self._fds[table]
        data = text.encode("utf-8")
        size = os.fstat(fd).st_size
        try:
            written = 0
            while written < len(data):
                written += os.write(fd, data[written:])
            if self._sync_each:
                os.fsync(fd)
        except BaseException as exc:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, size)
            if isinstance(exc, OSError) and exc.filename is None:  # os.write names no file
                raise OSError(exc.errno, exc.strerror, str(self.path / table)) from exc
            raise

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


FULL_DISK = (errno.ENOSPC, errno.EDQUOT)
"""A full disk, or the user's quota."""


def _discard(path: Path) -> None:
    """A session folder being created, with the files its creation wrote (nothing else is in
    it: the folder was made a moment before, under the participant's lock)."""
    for child in path.iterdir():
        with contextlib.suppress(OSError):
            child.unlink()
    with contextlib.suppress(OSError):
        path.rmdir()


def next_session_number(participant_dir: Path) -> int:
    numbers = [0]
    if participant_dir.is_dir():
        for child in participant_dir.iterdir():
            m = _SESSION.fullmatch(child.name)
            if m and child.is_dir():
                numbers.append(int(m.group(1)))
    return max(numbers) + 1


def read_meta(path: Path) -> Mapping[str, Any]:
    """`session.json` of a session folder, or an OptoError saying what is wrong with it."""
    meta_path = path / META
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise OptoError(f"{meta_path}: missing (not a session folder?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise OptoError(f"{meta_path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise OptoError(f"{meta_path}: expected a JSON object")
    for key in ("participant", "session", "status"):
        if key not in meta:
            raise OptoError(f"{meta_path}: missing key {key!r}")
    if meta["status"] not in STATUSES:
        raise OptoError(f"{meta_path}: status {meta['status']!r} is not one of {STATUSES}")
    return meta


def session_folders(participant_dir: Path) -> list[Path]:
    """A participant's session folders (`S1`, `S2`, … holding a session.json), oldest first."""
    found = []
    if participant_dir.is_dir():
        for child in participant_dir.iterdir():
            m = _SESSION.fullmatch(child.name)
            if m and (child / META).is_file():
                found.append((int(m.group(1)), child))
    return [path for _, path in sorted(found)]


def sessions(participant_dir: Path) -> list[SessionInfo]:
    """A participant's sessions, oldest first (an OptoError names a bad session.json)."""
    return [SessionInfo(path, read_meta(path)) for path in session_folders(participant_dir)]


def find_sessions(root: Path) -> list[SessionInfo]:
    """Every session folder below `root` (any depth), sorted by path."""
    return [
        SessionInfo(meta_path.parent, read_meta(meta_path.parent))
        for meta_path in sorted(root.rglob(META))
    ]


def header_parameters(path: Path) -> tuple[str, ...]:
    """The parameter columns a session's handovers.csv header names (the paper's when the file
    is missing or empty); an OptoError when its fixed columns are not where they belong."""
    file_path = path / HANDOVERS
    if not file_path.is_file():
        return PARAMETERS
    with file_path.open(encoding="utf-8", newline="") as handle:
        header = next(csv_reader(handle), None)
    if header is None:
        return PARAMETERS
    found = rows.parameters_of(header)
    if found is None:
        expected = list(SCHEMAS[HANDOVERS])
        raise OptoError(f"{file_path}: columns {header} are not the expected {expected}")
    return found


def header_objects(path: Path) -> bool:
    """Whether a session's tables carry the `object` column: its handovers.csv's header ends
    in it (a protocol that declares objects; False when the file is missing or empty)."""
    file_path = path / HANDOVERS
    if not file_path.is_file():
        return False
    with file_path.open(encoding="utf-8", newline="") as handle:
        header = next(csv_reader(handle), None)
    return header is not None and bool(header) and header[-1] == OBJECT


def read_rows(
    path: Path, table: str, parameters: Sequence[str] | None = None
) -> list[dict[str, str]]:
    """A table's rows as the text written, each cell checked by its column's rule
    (`rows.cell_ok`); [] when the file is missing. The core reads `read_records` instead.
    handovers.csv's parameter columns are `parameters` (None: those its header names)."""
    if table == HANDOVERS and parameters is None:
        parameters = header_parameters(path)
    columns = rows.schema(table, parameters or PARAMETERS, header_objects(path))
    found = _read_csv(path / table, table, columns=columns)
    return [dict(zip(columns, cells, strict=True)) for cells in found]


def read_records(
    path: Path, record: type[rows.R], parameters: Sequence[str] | None = None
) -> list[rows.R]:
    """A table's rows parsed once into its typed records (`rows`); [] when the file is missing.

    A row the session could not have written (a wrong field count, a cell that is not of its
    column's kind, bytes that are not UTF-8) is an OptoError naming the file, row and column, so
    a damaged session is reported, never resumed into a traceback or a wrong result.
    handovers.csv's parameter columns are `parameters` (None: those its header names).
    """
    table = rows.TABLE_OF[record]
    if table == HANDOVERS and parameters is None:
        parameters = header_parameters(path)
    names = parameters or PARAMETERS
    objects = header_objects(path)
    found = _read_csv(path / table, table, columns=rows.schema(table, names, objects))
    return rows.parse(record, found, names, objects)


_DAMAGED = (
    "The file was changed outside opto: restore it from a backup, or start anew with "
    "--new-session (the damaged session is kept, marked aborted)."
)
_CHANGED = "The file was changed outside opto; restore it from a backup."


def _read_csv(
    file_path: Path,
    table: str,
    *,
    torn_tail: bool = False,
    hint: str = _DAMAGED,
    columns: Mapping[str, str] | None = None,
) -> list[list[str]]:
    """The one reader of opto's CSV files: the rows of `table`'s file (its header checked), each
    cell checked by its column's rule (`rows`); [] when the file is missing. With `torn_tail`
    a last line without its newline (a process killed mid-write) is not a row."""
    if not (file_path.is_file() if torn_tail else file_path.exists()):
        return []
    columns = columns or rows.SCHEMA[table]
    expected = list(columns)
    try:
        text = file_path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise OptoError(f"{file_path}: not UTF-8 text", hint=_CHANGED) from None
    if torn_tail and text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv_reader(io.StringIO(text, newline=""))
    header = next(reader, None)
    if header is not None and header != expected:
        raise OptoError(f"{file_path}: columns {header} are not the expected {expected}")
    found: list[list[str]] = []
    try:
        for cells in reader:
            if len(cells) != len(expected):
                what = f"{len(cells)} fields, expected {len(expected)}"
                raise _bad_row(file_path, len(found) + 1, what, hint)
            found.append(cells)
    except Exception:  # a bad cell above the damage is named first, as row by row
        _check_cells(file_path, columns, found, hint)
        raise
    _check_cells(file_path, columns, found, hint)
    return found


def _check_cells(
    file_path: Path, columns: Mapping[str, str], found: Sequence[Sequence[str]], hint: str
) -> None:
    """Raise the first cell (row by row, column by column) that its column's rule refuses:
    each column is checked whole at C speed (`rows.column_ok`), cell by cell only when bad."""
    bad: list[tuple[int, int]] = []
    for index, kind in enumerate(columns.values()):
        at = rows.first_bad(kind, list(map(itemgetter(index), found)))
        if at is not None:
            bad.append((at, index))
    if bad:
        number, index = min(bad)
        name, kind = list(columns.items())[index]
        text = found[number][index]
        raise _bad_row(file_path, number + 1, f"{name} {text!r} is not {kind}", hint)


def _bad_row(file_path: Path, number: int, what: str, hint: str = _DAMAGED) -> OptoError:
    return OptoError(f"{file_path}: row {number} (line {number + 1}): {what}", hint=hint)


def repair(path: Path) -> dict[str, int]:
    """Make a crashed session consistent before it is continued; returns rows dropped per table.

    A torn last line (the process died mid-write) is cut, and activity rows of a handover whose
    handovers.csv row was never written are dropped: that handover is run again on resume.
    """
    dropped: dict[str, int] = {}
    for table in TABLES:
        dropped[table] = _cut_torn_tail(path / table)
    groups = read_meta(path).get("groups") or {}
    if isinstance(groups, dict) and groups:
        for table in (CHOICES, TUNED):
            dropped[table] += _cut_part_of_answer(path / table, groups)
    handovers = {row["handover"] for row in read_rows(path, HANDOVERS)}
    activities = path / ACTIVITIES
    if activities.exists():
        with activities.open(encoding="utf-8", newline="") as handle:
            lines = handle.readlines()
        keep = [lines[0]] if lines else []
        for line in lines[1:]:
            if line.split(",", 1)[0] in handovers:
                keep.append(line)
        if len(keep) != len(lines):
            dropped[ACTIVITIES] += len(lines) - len(keep)
            _atomic_write(activities, "".join(keep))
    return dropped


def _cut_part_of_answer(file_path: Path, groups: Mapping[str, Any]) -> int:
    """Rows of a group's answer whose write the process died in (the rest torn off and cut):
    a file ends in a group's last parameter when its answers are whole, so trailing rows of
    the group's first parameters, in order, are dropped; the plan then asks for it again."""
    if not file_path.exists():
        return 0
    lines = file_path.read_text(encoding="utf-8").splitlines(keepends=True)
    names = [line.split(",", 1)[0] for line in lines[1:]]
    for members in groups.values():
        if not isinstance(members, list) or not names:
            continue
        for k in range(1, len(members)):
            if names[-k:] == members[:k]:
                _atomic_write(file_path, "".join(lines[: len(lines) - k]))
                return k
    return 0


def _cut_torn_tail(file_path: Path) -> int:
    if not file_path.exists():
        return 0
    data = file_path.read_bytes()
    if not data or data.endswith(b"\n"):
        return 0
    cut = data.rfind(b"\n") + 1
    with file_path.open("r+b") as handle:
        handle.truncate(cut)
        handle.flush()
        os.fsync(handle.fileno())
    return 1


def _write_json(file_path: Path, data: Mapping[str, Any], sync: bool = True) -> None:
    _atomic_write(file_path, json.dumps(data, indent=2, sort_keys=False) + "\n", sync)


def _atomic_write(file_path: Path, text: str, sync: bool = True) -> None:
    tmp = file_path.with_name(f".{file_path.name}.tmp")
    try:
        with tmp.open("w", encoding="utf-8", newline="") as handle:
            handle.write(text)
            handle.flush()
            if sync:
                os.fsync(handle.fileno())
        tmp.replace(file_path)
    except BaseException as exc:
        with contextlib.suppress(OSError):  # a full disk leaves the old file, and no litter
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename is None:  # a write names no file
            raise OSError(exc.errno, exc.strerror, str(file_path)) from exc
        raise
    if not sync:
        return
    with contextlib.suppress(OSError):
        dir_fd = os.open(file_path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def iter_participants(root: Path) -> Iterator[Path]:
    """Participant folders directly under a data folder."""
    if root.is_dir():
        for child in sorted(root.iterdir()):
            if child.is_dir() and _ID.fullmatch(child.name):
                yield child


def read_questionnaire(participant_dir: Path) -> list[dict[str, str]]:
    """A participant's `questionnaires.csv` rows as the text written, oldest first; [] when
    there is none.

    A torn last line (the process died mid-write) is not a row; any other row that does not fit
    the columns (their count, a cell's kind) is an OptoError naming the file and its row.
    """
    columns = list(QUESTIONNAIRE_SCHEMA)
    found = _read_csv(
        participant_dir / QUESTIONNAIRE_FILE, QUESTIONNAIRE_FILE, torn_tail=True, hint=_CHANGED
    )
    return [dict(zip(columns, cells, strict=True)) for cells in found]


IMPORT_LOCK = ".questionnaire-import.lock"
IMPORT_WAIT = 60.0
"""s an import waits for another into the same data folder before it is refused."""


PARTICIPANTS_LOCK = ".participants.lock"
COHORT_LOCK = ".cohort.lock"


@contextlib.contextmanager
def participants_lock(data_dir: Path, wait: float = IMPORT_WAIT) -> Iterator[None]:
    """One participant folder created at a time in `data_dir`, its id checked against the
    others under the lock (`p01` and `P01` started together both got folders)."""
    busy = f"another run has been creating a participant in {data_dir} for over {wait:.0f} s"
    with _waited_lock(data_dir / PARTICIPANTS_LOCK, wait, busy, "Let it finish, then start again."):
        yield


@contextlib.contextmanager
def _waited_lock(path: Path, wait: float, busy: str, hint: str) -> Iterator[None]:
    """`flocked` on `path` (its folder made), another holder waited for up to `wait` s, then
    refused with `busy` and `hint`."""
    import time

    path.parent.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + wait

    def waiting() -> None:
        if time.monotonic() > deadline:
            raise OptoError(busy, hint=hint) from None
        time.sleep(0.02)

    with flocked(path, waiting, _replaced(path)):
        yield


@contextlib.contextmanager
def cohort_lock(data_dir: Path) -> Iterator[None]:
    """One simulated cohort run at a time into `data_dir`: a second is refused at once, naming
    the first's process (two of different seeds left one folder mixed)."""
    data_dir.mkdir(parents=True, exist_ok=True)
    path = data_dir / COHORT_LOCK

    def busy() -> None:
        try:
            pid = path.read_text(encoding="ascii").strip()
        except OSError:
            pid = ""
        who = f" (process {pid})" if pid.isdigit() else ""
        raise OptoError(
            f"another simulated cohort is being written into {data_dir}{who}",
            hint="Wait for it to finish (or stop it), then run again; or choose another --data.",
        )

    with flocked(path, busy, _replaced(path)) as fd:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield


def _replaced(path: Path) -> OptoError:
    return OptoError(
        f"{path}: the lock file keeps being replaced",
        hint="Another program is removing lock files in the data folder; stop it and retry.",
    )


@contextlib.contextmanager
def import_lock(data_dir: Path, wait: float = IMPORT_WAIT) -> Iterator[None]:
    """One questionnaire import at a time into `data_dir`: each checks what is recorded and
    appends what is new under this lock (three concurrent imports doubled 364 rows). Another
    import is waited for (up to `wait` s), then refused. The lock file goes at a clean end;
    one left by a killed import is taken over (flock dies with its process)."""
    busy = f"another questionnaire import into {data_dir} has run for over {wait:.0f} s"
    hint = "Let it finish, then import again (what it recorded is skipped)."
    with _waited_lock(data_dir / IMPORT_LOCK, wait, busy, hint):
        yield


def append_questionnaires(
    batch: Mapping[Path, Sequence[Mapping[str, Any]]],
    scales: Mapping[Path, Mapping[str, Scale]] | None = None,
) -> None:
    """Several participants' answers appended all or nothing (`questionnaire --import`), each
    participant's `scales` recorded first (`record_scales`): when one cannot be written (a
    full disk after the fourth of eight participants kept those four), every file is cut back
    to what it held, every scale record put back and every folder made for it removed, and the
    error names the file."""
    done: list[tuple[Path, bool, int | None]] = []  # folder, made here, the file's size before
    records: list[tuple[Path, str | None]] = []  # a scale record and what it held before
    try:
        for folder, rows_of in batch.items():
            made = not folder.exists()
            file_path = folder / QUESTIONNAIRE_FILE
            _cut_torn_tail(file_path)
            done.append((folder, made, file_path.stat().st_size if file_path.exists() else None))
            record = folder / SCALES_FILE
            records.append((record, record.read_text("utf-8") if record.exists() else None))
            record_scales(folder, (scales or {}).get(folder, {}))
            append_questionnaire(folder, rows_of)
    except BaseException as exc:
        for record, held in reversed(records):
            with contextlib.suppress(OSError):
                if held is None:
                    record.unlink(missing_ok=True)
                elif record.read_text("utf-8") != held:
                    _atomic_write(record, held)
        for folder, made, size in reversed(done):
            file_path = folder / QUESTIONNAIRE_FILE
            with contextlib.suppress(OSError):
                if size is None:
                    file_path.unlink()
                else:
                    os.truncate(file_path, size)
            if made:
                with contextlib.suppress(OSError):
                    folder.rmdir()
        if isinstance(exc, OSError) and exc.errno in FULL_DISK:
            where = exc.filename or folder / QUESTIONNAIRE_FILE
            raise OptoError(
                f"{where}: {exc.strerror}: nothing was imported",
                hint="Free some disk space; then run the same command again.",
            ) from None
        raise


Scale = Mapping[str, int]
"""An instrument's answer scale as recorded: `min`, `max`, `step`."""


def read_scales(participant_dir: Path) -> dict[str, dict[str, int]]:
    """The scales a participant's questionnaire scores were given on, by instrument (`{}`
    without the file: scores recorded before opto kept it). OptoError naming the file when it
    is not such a record."""
    path = participant_dir / SCALES_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else "not JSON"
        raise OptoError(f"{path}: cannot be read ({why})", hint=_CHANGED) from None
    scales = _scales_of(text)
    if scales is None:
        raise OptoError(f"{path}: cannot be read (not JSON)", hint=_CHANGED)
    if isinstance(scales, str):
        raise OptoError(f"{path}: {scales}", hint=_CHANGED)
    return {k: dict(v) for k, v in scales.items()}


@functools.lru_cache(maxsize=64)
def _scales_of(text: str) -> Mapping[str, Mapping[str, int]] | str | None:
    """`read_scales` of a file's text, each text judged once (a study's participants share a
    few): the scales, what is wrong with them, or None when the text is not JSON. Read-only:
    the caller copies."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        return None
    scales = data.get("scales") if isinstance(data, dict) else None
    if not isinstance(scales, dict) or not all(
        isinstance(v, dict)
        and set(v) == {"min", "max", "step"}
        and all(type(n) is int for n in v.values())
        for v in scales.values()
    ):
        return 'expected {"scales": {instrument: {"min", "max", "step"}}} of whole numbers'
    return {str(k): dict(v) for k, v in scales.items()}


def record_scales(participant_dir: Path, scales: Mapping[str, Scale]) -> None:
    """Add these instruments' scales to the participant's record (written whole, durably),
    before their scores are appended; one already recorded is left as it is (the caller has
    refused a scale that differs: `questionnaire.scale_problems`)."""
    recorded = read_scales(participant_dir)
    new = {name: dict(scale) for name, scale in scales.items() if name not in recorded}
    if not new:
        return
    participant_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"scales": {**recorded, **new}}, indent=2, sort_keys=True) + "\n"
    _atomic_write(participant_dir / SCALES_FILE, text)


def append_questionnaire(participant_dir: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Append questionnaire answers to a participant's `questionnaires.csv` (durably).

    One `write`, flushed and fsynced, per call (the prompt calls it once per item). A torn last
    line left by a killed process is cut first, so a new row never joins it.
    """
    participant_dir.mkdir(parents=True, exist_ok=True)
    file_path = participant_dir / QUESTIONNAIRE_FILE
    columns = list(QUESTIONNAIRE_SCHEMA)
    _cut_torn_tail(file_path)
    text = "" if file_path.exists() and file_path.stat().st_size else _csv_line(columns)
    for row in rows:
        missing = [c for c in columns if c not in row]
        if missing:
            raise ValueError(f"{QUESTIONNAIRE_FILE}: missing {missing}")
        text += _row_line(QUESTIONNAIRE_FILE, row)
    try:
        with file_path.open("a", encoding="utf-8", newline="") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
    except OSError as exc:
        if exc.filename is None:  # a write names no file
            raise OSError(exc.errno, exc.strerror, str(file_path)) from exc
        raise
    return file_path
