"""Find, check and load every session under a folder into typed DataFrames.

Each table is checked against `storage.SCHEMAS` (header, field count, types, allowed values and
the few cross-column rules the analysis relies on); a problem is reported as
`<file>: row N (line L): what is wrong`. By default the first problem stops the run; with
`skip_bad` the session it is in is left out and listed in `Study.skipped`.

Which sessions count:

- only `complete` ones, unless `include_incomplete` (the others are listed in `left_out`);
- all of them run under one protocol (by sha256), unless `allow_mixed_protocols` and the
  protocols agree on every parameter's range and step;
- per participant, the latest full session (`kind` "full") gives the practice, tuning and
  evaluation data; an earlier full session is listed in `notes` and not used. Every included
  `kind` "evaluation" session (from `opto evaluate`) adds its evaluation trials and handovers.

The parameter ranges come from the protocol file whose sha256 the sessions recorded: --protocol,
the path in session.json or the default protocol, whichever matches; a --protocol file that
matches none is used all the same, with a note. events.csv is not read (nothing reported
needs it).

Speed: each table of every session is read as text, the files concatenated and parsed with one
`pandas.read_csv(dtype=str)` and converted column by column (no per-row Python): a thousand
sessions load in a few seconds (bench/bench_analyze.py).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from opto_cli import protocol as protocol_mod
from opto_cli.errors import OptoError
from opto_cli.protocol import Parameter, Protocol
from opto_cli.questionnaire import Instruments
from opto_cli.robot.types import FAILURES, PERSON_ACTIVITIES, ROBOT_ACTIVITIES
from opto_cli.storage import (
    PHASES,
    QUESTIONNAIRE_FILE,
    QUESTIONNAIRE_SCHEMA,
    SCHEMAS,
    read_meta,
)

KINDS = ("full", "evaluation")
STOP_REASONS = ("converged", "same_choice")
ACTIONS = ("choose", "undo")
TABLES = ("handovers.csv", "activities.csv", "choices.csv", "tuned.csv", "evaluation.csv")
"""The tables the analysis reads (events.csv is not needed for any reported figure)."""
_SESSION_ID = re.compile(r"^S(\d+)$")


@dataclass(frozen=True)
class Skipped:
    """A session (or a questionnaire file) left out because something in it is malformed."""

    what: str  # "P03/S1" or "P03 questionnaires"
    problem: str


@dataclass(frozen=True)
class ProtocolInfo:
    name: str
    sha256: str
    path: str
    sessions: int


@dataclass
class Study:
    """Everything `opto analyze` computes from: typed tables plus what was left out and why.

    Every table has `participant` and `session` columns first; values of "decimal" columns are
    floats, with their exact text in `<column>_text` where exactness matters (tuned values).
    """

    root: Path
    sessions: pd.DataFrame
    handovers: pd.DataFrame
    activities: pd.DataFrame
    choice_log: pd.DataFrame
    choices: pd.DataFrame
    tuned: pd.DataFrame
    evaluation: pd.DataFrame
    questionnaires: pd.DataFrame
    parameters: Mapping[str, Parameter]
    order: tuple[str, ...]
    protocols: list[ProtocolInfo]
    instruments: Instruments | None
    skipped: list[Skipped] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def participants(self) -> list[str]:
        return sorted(self.sessions["participant"].unique().tolist())


@dataclass
class _Session:
    path: Path  # as found under the root the user gave
    meta: Mapping[str, Any]

    @property
    def key(self) -> str:
        return f"{self.meta['participant']}/{self.meta['session']}"

    @property
    def number(self) -> int:
        m = _SESSION_ID.match(str(self.meta["session"]))
        return int(m.group(1)) if m else 0


class _Problems:
    """Problems found so far, by session key; raises at once unless they are being collected."""

    def __init__(self, collect: bool) -> None:
        self.collect = collect
        self.found: dict[str, str] = {}

    def add(self, key: str, message: str) -> None:
        if not self.collect:
            raise OptoError(message, hint="Fix the file, or pass --skip-bad to leave it out.")
        self.found.setdefault(key, message)


# ---------------------------------------------------------------------------------------------
# Reading one table from many files


_TEXT_SUFFIX = "_text"


def read_table(
    files: Sequence[Path], columns: Mapping[str, str]
) -> tuple[pd.DataFrame, dict[int, str]]:
    """Typed rows of one table from many files, and the first problem of each bad file.

    Returns the rows of the good files (columns as typed, plus `_file`, the file's index in
    `files`, and `_row`, the data row number within it) and {file index: message}.
    """
    names = list(columns)
    header = ",".join(names)
    problems: dict[int, str] = {}
    plain: list[bytes] = []
    plain_ids: list[int] = []
    plain_rows: list[int] = []
    frames: list[pd.DataFrame] = []
    for i, path in enumerate(files):
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            problems[i] = f"{path}: missing"
            continue
        except OSError as exc:
            problems[i] = f"{path}: cannot be read ({exc.strerror})"
            continue
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as exc:
            problems[i] = f"{path}: not UTF-8 text (byte {exc.start})"
            continue
        if data.startswith(b"\xef\xbb\xbf"):
            data = data[3:]
        first, _, body = data.partition(b"\n")
        got = first.decode("utf-8").rstrip("\r")
        if got != header:
            problems[i] = f"{path}: line 1: the header is {got!r}, expected {header!r}"
            continue
        if body and not body.endswith(b"\n"):
            body += b"\n"
        if b'"' in body or b"\r" in body:
            frame, problem = _read_quoted(path, body, names)
            if problem:
                problems[i] = problem
            else:
                frames.append(frame.assign(_file=i))
            continue
        plain.append(body)
        plain_ids.append(i)
        plain_rows.append(body.count(b"\n"))
    if plain:
        text = b"".join(plain)
        counts = _field_counts(text)
        bad_lines = np.flatnonzero(counts != len(names))
        if len(bad_lines):
            starts = np.cumsum([0, *plain_rows])
            which = np.searchsorted(starts, bad_lines, side="right") - 1
            keep = np.ones(len(plain), dtype=bool)
            for line, w in zip(bad_lines.tolist(), which.tolist(), strict=True):
                if keep[w]:
                    keep[w] = False
                    row = line - int(starts[w]) + 1
                    n = int(counts[line])
                    what = "is empty" if n == 1 and _line_empty(text, line) else f"has {n} fields"
                    problems[plain_ids[w]] = (
                        f"{files[plain_ids[w]]}: row {row} (line {row + 1}): the row {what}, "
                        f"expected {len(names)} ({', '.join(names)})"
                    )
            plain = [b for b, k in zip(plain, keep.tolist(), strict=True) if k]
            plain_ids = [p for p, k in zip(plain_ids, keep.tolist(), strict=True) if k]
            plain_rows = [r for r, k in zip(plain_rows, keep.tolist(), strict=True) if k]
        if plain:
            frame = pd.read_csv(
                io.BytesIO(b"".join(plain)),
                header=None,
                names=names,
                dtype=str,
                keep_default_na=False,
                na_values=[],
                skip_blank_lines=False,
                index_col=False,
                encoding="utf-8",
            )
            file_ids = np.repeat(np.asarray(plain_ids, dtype=np.int64), plain_rows)
            rows = np.concatenate([np.arange(1, n + 1) for n in plain_rows])
            frames.insert(0, frame.assign(_file=file_ids, _row=rows))
    if frames:
        raw = pd.concat(frames, ignore_index=True).sort_values(["_file", "_row"], kind="stable")
        raw = raw.reset_index(drop=True)
    else:
        raw = pd.DataFrame({c: pd.Series([], dtype=str) for c in names})
        raw = raw.assign(_file=pd.Series([], dtype=np.int64), _row=pd.Series([], dtype=np.int64))
    typed, type_problems = _convert(raw, columns, files)
    for i, message in type_problems.items():
        problems.setdefault(i, message)
    typed = typed[~typed["_file"].isin(list(problems))].reset_index(drop=True)
    return typed, problems


def _line_empty(text: bytes, line: int) -> bool:
    lines = text.split(b"\n", line + 1)
    return line < len(lines) and lines[line].strip() == b""


def _field_counts(text: bytes) -> np.ndarray:
    """Fields per line of unquoted CSV text (commas + 1), vectorised."""
    arr = np.frombuffer(text, dtype=np.uint8)
    newlines = np.flatnonzero(arr == ord("\n"))
    commas = np.flatnonzero(arr == ord(","))
    return np.diff(np.searchsorted(commas, newlines), prepend=0) + 1


def _read_quoted(path: Path, body: bytes, names: list[str]) -> tuple[pd.DataFrame, str | None]:
    """The slow, exact path for a file with quoted fields (csv module)."""
    import csv

    reader = csv.reader(io.StringIO(body.decode("utf-8"), newline=""))
    rows: list[list[str]] = []
    try:
        for n, row in enumerate(reader, start=1):
            if len(row) != len(names):
                what = "is empty" if not row else f"has {len(row)} fields"
                return pd.DataFrame(), (
                    f"{path}: row {n} (line {reader.line_num + 1}): the row {what}, expected "
                    f"{len(names)} ({', '.join(names)})"
                )
            rows.append(row)
    except csv.Error as exc:
        return pd.DataFrame(), f"{path}: line {reader.line_num + 1}: {exc}"
    frame = pd.DataFrame(rows, columns=names, dtype=str)
    return frame.assign(_row=np.arange(1, len(rows) + 1)), None


def _convert(
    raw: pd.DataFrame, columns: Mapping[str, str], files: Sequence[Path]
) -> tuple[pd.DataFrame, dict[int, str]]:
    """Each column converted to its type; the first bad cell of each file as a message."""
    problems: dict[int, tuple[int, str]] = {}
    out: dict[str, Any] = {"_file": raw["_file"].to_numpy(), "_row": raw["_row"].to_numpy()}

    def flag(bad: np.ndarray, column: str, expected: str) -> None:
        if not bad.any():
            return
        hits = raw.loc[bad, ["_file", "_row", column]].drop_duplicates("_file")
        for f, row, value in hits.itertuples(index=False):
            f, row = int(f), int(row)
            if f not in problems or row < problems[f][0]:
                problems[f] = (
                    row,
                    f"{files[f]}: row {row} (line {row + 1}): column {column!r}: expected "
                    f"{expected}, got {value!r}",
                )

    for column, spec in columns.items():
        kind = spec.rstrip("?")
        optional = spec.endswith("?")
        text = raw[column].astype(str)
        empty = (text == "").to_numpy(dtype=bool)
        if not optional:
            flag(empty, column, f"a value ({_describe(kind)})")
        if kind == "str":
            out[column] = text.to_numpy()
        elif kind == "bool":
            flag(
                ~empty & ~text.isin(["true", "false"]).to_numpy(dtype=bool), column, "true or false"
            )
            out[column] = (text == "true").to_numpy(dtype=bool)
        elif kind in ("int", "float", "decimal"):
            values = _numbers(text.to_numpy(dtype=object), empty)
            finite = np.isfinite(values)
            flag(~empty & ~finite, column, _describe(kind))
            if kind == "int":
                flag(finite & (values != np.round(values)), column, _describe(kind))
                whole = np.where(finite, values, 0).astype(np.int64)
                if optional:
                    out[column] = pd.array(whole, dtype="Int64")
                    out[column][~finite] = pd.NA
                else:
                    out[column] = whole
            else:
                out[column] = values
                if kind == "decimal":
                    out[column + _TEXT_SUFFIX] = text.to_numpy()
        elif kind == "time":
            stamps = pd.to_datetime(
                text.where(~empty, None), format="ISO8601", utc=True, errors="coerce"
            )
            flag(~empty & stamps.isna().to_numpy(dtype=bool), column, _describe(kind))
            out[column] = stamps.array
        else:  # pragma: no cover - SCHEMAS only uses the kinds above
            raise ValueError(f"unknown column type {spec!r}")
    frame = pd.DataFrame(out)
    return frame, {f: message for f, (_, message) in problems.items()}


def _numbers(text: np.ndarray, empty: np.ndarray) -> np.ndarray:
    """The cells as floats, NaN where empty or not a number (one C loop unless one is bad)."""
    try:
        return np.where(empty, "nan", text).astype(np.float64)
    except ValueError:
        number = pd.to_numeric(pd.Series(text), errors="coerce")  # "" becomes NaN
        return number.to_numpy(dtype=float, na_value=np.nan)


def _describe(kind: str) -> str:
    return {
        "int": "a whole number",
        "float": "a number",
        "decimal": "a decimal number",
        "bool": "true or false",
        "str": "text",
        "time": "an ISO 8601 time such as 2024-05-01T10:00:00+00:00",
    }[kind]


# ---------------------------------------------------------------------------------------------
# Rules beyond types


def _rule(
    frame: pd.DataFrame,
    bad: pd.Series | np.ndarray,
    files: Sequence[Path],
    message: str,
    problems: dict[int, str],
) -> None:
    """Record the first row of each file where `bad` holds; `message` may use {column}s."""
    mask = np.asarray(bad, dtype=bool)
    if not mask.any():
        return
    hits = frame.loc[mask].drop_duplicates("_file")
    for _, hit in hits.iterrows():
        f = int(hit["_file"])
        if f in problems:
            continue
        row = int(hit["_row"])
        values = {str(k): v for k, v in hit.items()}
        problems[f] = f"{files[f]}: row {row} (line {row + 1}): " + message.format(**values)


def _check_rules(
    table: str,
    frame: pd.DataFrame,
    files: Sequence[Path],
    parameters: Iterable[str],
    problems: dict[int, str],
) -> None:
    params = list(parameters)
    if table == "handovers.csv":
        _rule(
            frame,
            ~frame["phase"].isin(PHASES),
            files,
            f"phase {{phase!r}} is not one of {', '.join(PHASES)}",
            problems,
        )
        failure = frame["failure"]
        _rule(
            frame,
            (failure != "") & ~failure.isin(FAILURES),
            files,
            f"failure {{failure!r}} is not one of {', '.join(FAILURES)}",
            problems,
        )
        _rule(
            frame,
            frame["success"] & (failure != ""),
            files,
            "success is true but failure is {failure!r}",
            problems,
        )
        _rule(
            frame,
            ~frame["success"] & (failure == ""),
            files,
            "success is false but no failure is given",
            problems,
        )
        _rule(
            frame,
            frame["phase"].isin(["tuning", "evaluation"]) & ~frame["parameter"].isin(params),
            files,
            "parameter {parameter!r} is not a tuned parameter",
            problems,
        )
        _rule(frame, frame["duration"] < 0, files, "duration {duration} is negative", problems)
        _rule(
            frame,
            frame.duplicated(["_file", "handover"]),
            files,
            "handover {handover} appears twice",
            problems,
        )
    elif table == "activities.csv":
        agent = frame["agent"]
        _rule(
            frame,
            ~agent.isin(["robot", "person"]),
            files,
            "agent {agent!r} is not robot or person",
            problems,
        )
        robot_bad = (agent == "robot") & ~frame["activity"].isin(ROBOT_ACTIVITIES)
        person_bad = (agent == "person") & ~frame["activity"].isin(PERSON_ACTIVITIES)
        _rule(
            frame,
            robot_bad,
            files,
            f"robot activity {{activity!r}} is not one of {', '.join(ROBOT_ACTIVITIES)}",
            problems,
        )
        _rule(
            frame,
            person_bad,
            files,
            f"person activity {{activity!r}} is not one of {', '.join(PERSON_ACTIVITIES)}",
            problems,
        )
        _rule(
            frame,
            frame["end"] < frame["start"],
            files,
            "the activity ends ({end}) before it starts ({start})",
            problems,
        )
        _rule(frame, frame["start"] < 0, files, "start {start} is negative", problems)
    elif table == "choices.csv":
        _rule(
            frame,
            ~frame["parameter"].isin(params),
            files,
            "parameter {parameter!r} is not a tuned parameter",
            problems,
        )
        _rule(
            frame,
            ~frame["action"].isin(ACTIONS),
            files,
            "action {action!r} is not choose or undo",
            problems,
        )
        _rule(
            frame, ~frame["choice"].isin([1, 2]), files, "choice {choice} is not 1 or 2", problems
        )
        picked = np.where(frame["choice"] == 1, frame["option_1"], frame["option_2"])
        _rule(
            frame,
            frame["choice"].isin([1, 2]) & (frame["chosen"] != picked),
            files,
            "chosen {chosen_text} is not option {choice}",
            problems,
        )
    elif table == "tuned.csv":
        _rule(
            frame,
            ~frame["parameter"].isin(params),
            files,
            "parameter {parameter!r} is not a tuned parameter",
            problems,
        )
        _rule(
            frame,
            frame.duplicated(["_file", "parameter"]),
            files,
            "parameter {parameter!r} is tuned twice",
            problems,
        )
        _rule(
            frame,
            ~frame["stop_reason"].isin(STOP_REASONS),
            files,
            f"stop_reason {{stop_reason!r}} is not one of {', '.join(STOP_REASONS)}",
            problems,
        )
    elif table == "evaluation.csv":
        _rule(
            frame,
            ~frame["parameter"].isin(params),
            files,
            "parameter {parameter!r} is not a tuned parameter",
            problems,
        )
        for column in ("tuned_slot", "answer"):
            _rule(
                frame,
                ~frame[column].isin([1, 2]),
                files,
                f"{column} {{{column}}} is not 1 or 2",
                problems,
            )
        _rule(
            frame,
            frame["correct"] != (frame["answer"] == frame["tuned_slot"]),
            files,
            "correct is {correct} but answer {answer} vs tuned_slot {tuned_slot} says otherwise",
            problems,
        )


# ---------------------------------------------------------------------------------------------
# Undo


class ChoiceLogError(ValueError):
    """An undo row that cancels nothing; `index` is its position in the log."""

    def __init__(self, index: int, message: str) -> None:
        super().__init__(message)
        self.index = index


def effective_choices(log: pd.DataFrame, by: Sequence[str] = ()) -> pd.DataFrame:
    """The choices that stand once every undo has cancelled its choice.

    `log` is choices.csv in file order (columns `parameter`, `comparison`, `action`, plus the
    `by` columns that tell sessions apart). An `undo` row cancels the most recent not yet undone
    `choose` row of the same parameter (and session), which must carry the same comparison
    number. Returns the remaining `choose` rows in their original order (index kept).
    Raises ChoiceLogError for an undo with nothing to cancel or a different comparison number.
    """
    keep, errors = _resolve_undo(log, by)
    if errors:
        raise ChoiceLogError(*errors[0])
    return log.loc[keep]


def _resolve_undo(log: pd.DataFrame, by: Sequence[str]) -> tuple[np.ndarray, list[tuple[int, str]]]:
    """The standing-choice mask, and (position, message) of every undo that cancels nothing."""
    keys = list(zip(*(log[c].tolist() for c in [*by, "parameter"]), strict=True))
    actions = log["action"].tolist()
    comparisons = log["comparison"].tolist()
    stacks: dict[tuple[Any, ...], list[int]] = {}
    keep = np.zeros(len(log), dtype=bool)
    errors: list[tuple[int, str]] = []
    for pos, (key, action, comparison) in enumerate(zip(keys, actions, comparisons, strict=True)):
        stack = stacks.setdefault(key, [])
        if action == "choose":
            stack.append(pos)
            keep[pos] = True
        elif action == "undo":
            if not stack:
                errors.append((pos, f"undo of {key[-1]} with no choice left to undo"))
                continue
            last = stack[-1]
            if comparisons[last] != comparison:
                errors.append(
                    (
                        pos,
                        f"undo of {key[-1]} comparison {comparison}, but its last standing "
                        f"choice is comparison {comparisons[last]}",
                    )
                )
                continue
            stack.pop()
            keep[last] = False
        else:
            errors.append((pos, f"action {action!r} is not choose or undo"))
    return keep, errors


# ---------------------------------------------------------------------------------------------
# Sessions


def _find(root: Path, problems: _Problems) -> list[_Session]:
    found: list[_Session] = []
    for meta_path in sorted(root.rglob("session.json")):
        folder = meta_path.parent
        rel = folder.relative_to(root).as_posix()
        try:
            meta = read_meta(folder)
        except OptoError as exc:
            problems.add(rel, exc.message)
            continue
        message = _check_meta(meta_path, meta)
        if message:
            problems.add(rel, message)
            continue
        found.append(_Session(folder, meta))
    return found


def _check_meta(meta_path: Path, meta: Mapping[str, Any]) -> str | None:
    kind = meta.get("kind", "full")
    if kind not in KINDS:
        return f"{meta_path}: kind {kind!r} is not one of {', '.join(KINDS)}"
    proto = meta.get("protocol")
    if not isinstance(proto, dict) or not isinstance(proto.get("sha256"), str):
        return f"{meta_path}: missing protocol.sha256 (which protocol was this session run under?)"
    if not _SESSION_ID.match(str(meta["session"])):
        return f"{meta_path}: session {meta['session']!r} is not an id such as S1"
    return None


def _resolve_protocol(
    sha: str, sessions: Sequence[_Session], explicit: Path | None
) -> tuple[Protocol, str | None]:
    """The protocol file whose sha256 is `sha`: --protocol, the recorded path or the default.

    When none matches but --protocol names a file, that file is used (the user chose it) and
    a note says that its sha256 differs from the sessions'.
    """
    tried: list[str] = []
    candidates: list[Path] = []
    if explicit is not None:
        candidates.append(explicit)
    for s in sessions:
        recorded = s.meta["protocol"].get("path")
        if isinstance(recorded, str) and recorded:
            candidates.append(Path(recorded))
    with contextlib.suppress(OptoError):
        candidates.append(protocol_mod.default_protocol_path())
    seen: set[Path] = set()
    for path in candidates:
        if path.resolve() in seen:
            continue
        seen.add(path.resolve())
        try:
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError:
            tried.append(f"{path} (not found)")
            continue
        if digest != sha:
            tried.append(f"{path} (sha256 {digest[:12]}…)")
            continue
        return protocol_mod.load_protocol(path), None
    name = sessions[0].meta["protocol"].get("name", "?")
    if explicit is not None and explicit.is_file():
        keys = ", ".join(s.key for s in sessions[:4]) + (" …" if len(sessions) > 4 else "")
        note = (
            f"{keys} ran under {name} sha256 {sha[:12]}…; --protocol {explicit} (a different "
            "file) gives the parameter ranges"
        )
        return protocol_mod.load_protocol(explicit), note
    raise OptoError(
        f"the protocol these sessions were run under ({name}, sha256 {sha[:12]}…) was not "
        f"found; tried: {'; '.join(tried) or 'nothing'}",
        hint="Pass the protocol file the sessions were run with: --protocol FILE.",
    )


def _parameters_agree(a: Protocol, b: Protocol) -> bool:
    def shape(p: Protocol) -> list[tuple[str, Decimal, Decimal, Decimal]]:
        return [(n, q.minimum, q.step, q.maximum) for n, q in sorted(p.parameters.items())]

    return shape(a) == shape(b)


def load_study(
    root: Path,
    *,
    participants: Sequence[str] | None = None,
    include_incomplete: bool = False,
    skip_bad: bool = False,
    protocol: Path | None = None,
    allow_mixed_protocols: bool = False,
    instruments: Instruments | None = None,
) -> Study:
    """Every usable session under `root` (any depth), checked and typed; see the module doc."""
    if not root.is_dir():
        raise OptoError(f"{root}: no such folder", hint="Give the data folder: opto analyze data/")
    problems = _Problems(skip_bad)
    found = _find(root, problems)
    seen: dict[str, _Session] = {}
    for s in found:
        if s.key in seen:
            raise OptoError(
                f"session {s.key} is in two folders: {seen[s.key].path} and {s.path}",
                hint="Keep one copy of each session under the data folder.",
            )
        seen[s.key] = s
    if participants:
        wanted = list(dict.fromkeys(participants))
        present = {str(s.meta["participant"]) for s in found}
        missing = [p for p in wanted if p not in present]
        if missing:
            raise OptoError(
                f"no sessions under {root} for participant(s) {', '.join(missing)}",
                hint=f"Participants found: {', '.join(sorted(present)) or 'none'}.",
            )
        found = [s for s in found if s.meta["participant"] in wanted]
    left_out: list[str] = []
    included: list[_Session] = []
    for s in found:
        if s.meta["status"] == "complete" or include_incomplete:
            included.append(s)
        else:
            left_out.append(f"{s.key} ({s.meta['status']})")
    if not included:
        raise OptoError(
            f"no sessions to analyse under {root}"
            + (f" (left out as incomplete: {', '.join(left_out)})" if left_out else ""),
            hint="Pass --include-incomplete to analyse unfinished sessions."
            if left_out
            else "Sessions are folders with a session.json, e.g. data/P01/S1/.",
        )

    by_sha: dict[str, list[_Session]] = {}
    for s in included:
        by_sha.setdefault(s.meta["protocol"]["sha256"], []).append(s)
    if len(by_sha) > 1 and not allow_mixed_protocols:
        groups = "; ".join(
            f"{ss[0].meta['protocol'].get('name', '?')} (sha256 {sha[:12]}…): "
            f"{', '.join(s.key for s in ss[:6])}{' …' if len(ss) > 6 else ''}"
            for sha, ss in by_sha.items()
        )
        raise OptoError(
            f"the sessions were run under {len(by_sha)} different protocols: {groups}",
            hint="Analyse one group at a time (--participants), or pass --allow-mixed-protocols "
            "if the protocols differ only outside the parameter table.",
        )
    resolved = {sha: _resolve_protocol(sha, ss, protocol) for sha, ss in by_sha.items()}
    protocols = {sha: p for sha, (p, _) in resolved.items()}
    protocol_notes = [note for _, note in resolved.values() if note]
    first = next(iter(protocols.values()))
    for sha, p in protocols.items():
        if not _parameters_agree(first, p):
            raise OptoError(
                f"protocols {first.sha256[:12]}… and {sha[:12]}… have different parameter "
                "ranges or steps: their tuned values cannot be analysed together",
                hint="Analyse one group at a time with --participants.",
            )
    parameters = first.parameters

    tables: dict[str, pd.DataFrame] = {}
    table_problems: dict[str, dict[int, str]] = {}
    for table in TABLES:
        files = [s.path / table for s in included]
        frame, bad = read_table(files, SCHEMAS[table])
        _check_rules(table, frame, files, parameters, bad)
        tables[table] = frame
        table_problems[table] = bad
    _cross_checks(included, tables, table_problems)
    for bad in table_problems.values():
        for i, message in sorted(bad.items()):
            problems.add(included[i].key, message)

    skipped = [Skipped(key, message) for key, message in sorted(problems.found.items())]
    bad_keys = set(problems.found)
    good = [i for i, s in enumerate(included) if s.key not in bad_keys]
    if not good:
        raise OptoError(
            f"every session under {root} was skipped as malformed: "
            + "; ".join(f"{s.what}: {s.problem}" for s in skipped[:3])
        )
    used, notes = _choose_used([included[i] for i in good])
    notes = protocol_notes + notes
    used_ids = [i for i in good if included[i].key in used]

    frames = {t: _tag(tables[t], included, used_ids) for t in TABLES}
    choice_log = frames["choices.csv"]
    choices = effective_choices(choice_log, by=["participant", "session"])
    sessions = pd.DataFrame(
        [
            {
                "participant": str(included[i].meta["participant"]),
                "session": str(included[i].meta["session"]),
                "kind": str(included[i].meta.get("kind", "full")),
                "status": str(included[i].meta["status"]),
                "path": included[i].path.relative_to(root).as_posix(),
                "protocol_sha256": str(included[i].meta["protocol"]["sha256"]),
            }
            for i in used_ids
        ],
        columns=["participant", "session", "kind", "status", "path", "protocol_sha256"],
    )
    quest, quest_skipped = _questionnaires(
        root, [included[i] for i in used_ids], instruments, skip_bad
    )
    skipped.extend(quest_skipped)
    return Study(
        root=root,
        sessions=sessions,
        handovers=frames["handovers.csv"],
        activities=frames["activities.csv"],
        choice_log=choice_log,
        choices=choices.reset_index(drop=True),
        tuned=frames["tuned.csv"],
        evaluation=frames["evaluation.csv"],
        questionnaires=quest,
        parameters=parameters,
        order=first.order,
        protocols=[
            ProtocolInfo(p.name, sha, str(p.path), len(by_sha[sha])) for sha, p in protocols.items()
        ],
        instruments=instruments,
        skipped=skipped,
        left_out=left_out,
        notes=notes,
    )


def _cross_checks(
    sessions: Sequence[_Session],
    tables: Mapping[str, pd.DataFrame],
    problems: Mapping[str, dict[int, str]],
) -> None:
    """Rules across tables of one session: activities of unknown handovers, undo without choice."""
    files = [s.path / "activities.csv" for s in sessions]
    act, hand = tables["activities.csv"], tables["handovers.csv"]
    if len(act):
        known = pd.MultiIndex.from_frame(hand[["_file", "handover"]])
        keys = pd.MultiIndex.from_frame(act[["_file", "handover"]])
        complete = np.array([s.meta["status"] == "complete" for s in sessions], dtype=bool)
        orphan = ~keys.isin(known) & complete[act["_file"].to_numpy(dtype=np.int64)]
        _rule(
            act,
            orphan,
            files,
            "handover {handover} is not in handovers.csv",
            problems["activities.csv"],
        )
    log = tables["choices.csv"]
    files = [s.path / "choices.csv" for s in sessions]
    _, errors = _resolve_undo(log, ["_file"])
    for pos, message in errors:
        f, row = int(log["_file"].iloc[pos]), int(log["_row"].iloc[pos])
        problems["choices.csv"].setdefault(f, f"{files[f]}: row {row} (line {row + 1}): {message}")


def _choose_used(sessions: Sequence[_Session]) -> tuple[set[str], list[str]]:
    """Per participant, the latest full session and every evaluation session."""
    by_participant: dict[str, list[_Session]] = {}
    for s in sessions:
        by_participant.setdefault(str(s.meta["participant"]), []).append(s)
    used: set[str] = set()
    notes: list[str] = []
    for participant, ss in sorted(by_participant.items()):
        full = sorted(
            (s for s in ss if s.meta.get("kind", "full") == "full"), key=lambda s: s.number
        )
        for s in full[:-1]:
            notes.append(f"{s.key} not used: {full[-1].key} is {participant}'s later full session")
        if full:
            used.add(full[-1].key)
        used.update(s.key for s in ss if s.meta.get("kind") == "evaluation")
    return used, notes


def _tag(frame: pd.DataFrame, sessions: Sequence[_Session], ids: Sequence[int]) -> pd.DataFrame:
    """The rows of the used sessions, with `participant` and `session` columns first."""
    part = frame[frame["_file"].isin(ids)]
    participant = np.array([str(s.meta["participant"]) for s in sessions], dtype=object)
    session = np.array([str(s.meta["session"]) for s in sessions], dtype=object)
    index = part["_file"].to_numpy(dtype=np.int64)
    tagged = part.drop(columns=["_file"]).rename(columns={"_row": "row"})
    tagged.insert(0, "session", pd.Series(session[index], dtype=str, index=part.index))
    tagged.insert(0, "participant", pd.Series(participant[index], dtype=str, index=part.index))
    return tagged.reset_index(drop=True)


def _questionnaires(
    root: Path,
    sessions: Sequence[_Session],
    instruments: Instruments | None,
    skip_bad: bool,
) -> tuple[pd.DataFrame, list[Skipped]]:
    """The standing answer per (participant, when, instrument, item): the latest row counts."""
    columns = ["participant", "when", "instrument", "item", "score"]
    empty = pd.DataFrame({c: pd.Series([], dtype=float if c == "score" else str) for c in columns})
    if instruments is None:
        return empty, []
    folders: dict[Path, str] = {}
    for s in sessions:
        folder = s.path.parent
        if (folder / QUESTIONNAIRE_FILE).is_file():
            folders.setdefault(folder, str(s.meta["participant"]))
    files = list(folders)
    frame, bad = read_table([f / QUESTIONNAIRE_FILE for f in files], QUESTIONNAIRE_SCHEMA)
    paths = [f / QUESTIONNAIRE_FILE for f in files]
    _rule(
        frame, ~frame["when"].isin(["pre", "post"]), paths, "when {when!r} is not pre or post", bad
    )
    known = dict(instruments.instruments)
    _rule(
        frame,
        ~frame["instrument"].isin(list(known)),
        paths,
        "unknown instrument {instrument!r}",
        bad,
    )
    for name, inst in known.items():
        here = frame["instrument"] == name
        _rule(
            frame,
            here & (frame["when"] != inst.when),
            paths,
            f"{name} is a {inst.when} questionnaire, but the row says {{when!r}}",
            bad,
        )
        ids = [i.id for i in inst.items]
        _rule(frame, here & ~frame["item"].isin(ids), paths, f"{name} has no item {{item!r}}", bad)
        out_of_range = (frame["score"] < inst.minimum) | (frame["score"] > inst.maximum)
        not_whole = frame["score"] != np.round(frame["score"])
        _rule(
            frame,
            here & (out_of_range | not_whole),
            paths,
            f"score {{score_text}} is not a whole number from {inst.minimum} to "
            f"{inst.maximum} ({name})",
            bad,
        )
    skipped: list[Skipped] = []
    for i, message in sorted(bad.items()):
        if not skip_bad:
            raise OptoError(message, hint="Fix the file, or pass --skip-bad to leave it out.")
        skipped.append(Skipped(f"{folders[files[i]]} questionnaires", message))
    frame = frame[~frame["_file"].isin(list(bad))]
    if frame.empty:
        return empty, skipped
    who = np.array([folders[f] for f in files], dtype=object)
    frame = frame.assign(participant=who[frame["_file"].to_numpy(dtype=np.int64)])
    latest = frame.drop_duplicates(["participant", "when", "instrument", "item"], keep="last")
    latest = latest.sort_values(["participant", "when", "instrument", "item"], kind="stable")
    return latest.loc[:, columns].reset_index(drop=True), skipped
