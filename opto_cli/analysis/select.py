"""Which sessions an analysis uses, and the protocol each of them was run under.

- Sessions are the folders with a `session.json` below the root, at any depth; a folder whose
  `session.json` is malformed is a problem of that session (`rules.SessionProblems`).
- Only `complete` ones count unless `include_incomplete` (the others are listed as left out).
- They must all share one protocol (by sha256), unless mixing is allowed and the protocols
  agree on every parameter's range and step.
- Pilots (`--pilot`, and every session a simulated participant answered) are left out, each
  named with why, unless `include_pilot`; a folder of pilots only (`opto simulate cohort`) is a
  simulated study: all of it is used and `SIMULATED_STUDY` is among the notes.
- Per participant, one full session (`kind` "full", a tuning) and the evaluation sessions of
  that tuning; a real session is always preferred to a pilot (a pilot never replaces a real
  session). Two tunings of one participant are refused unless `--use` says which.

The protocol: a format-2 `session.json` carries its protocol's text, checked against the
recorded sha256 (a mismatch makes the session malformed) and parsed once per sha256; no
protocol file is needed. Format-1 sessions name a file: `--protocol`, the recorded path or the
default protocol, whichever has the recorded sha256; a `--protocol` file that matches none is
used all the same, with a note.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any, cast

from opto_cli.analysis.rules import SessionProblems
from opto_cli.errors import OptoError
from opto_cli.limits import PROTOCOL_BYTES, UnreadableError, read_input
from opto_cli.protocol import Protocol, default_protocol_path, load_protocol, parse_protocol
from opto_cli.session.storage import SessionInfo, is_pilot, read_meta
from opto_cli.vocab import FORMAT_VERSION, KINDS, META, PARTICIPANT_ID, SESSION_ID, UNSEEDED, Kind

SIMULATED_STUDY = "Simulated study: every session was answered by simulated participants"
"""The note that makes the report's first line say the data are not study data."""

FIRST_FORMAT = 1
TEXT_FORMAT = 2
"""From this `session.json` format on, the protocol's text travels with the session."""


@dataclass(frozen=True)
class SessionFolder(SessionInfo):
    """A session found under the root: its folder, `session.json`, and the protocol it carries."""

    protocol: Protocol | None = None
    """Parsed from the text in `session.json` (format 2); None for a format-1 session."""

    @property
    def key(self) -> str:
        return f"{self.participant}/{self.session}"

    @property
    def number(self) -> int:
        m = SESSION_ID.fullmatch(self.session)
        return int(m.group(1)) if m else 0

    @property
    def kind(self) -> Kind:
        return cast(Kind, self.meta.get("kind", "full"))  # checked by `check_meta`

    @property
    def sha256(self) -> str:
        return str(self.meta["protocol"]["sha256"])

    @property
    def pilot(self) -> bool:
        return is_pilot(self.meta)

    @property
    def protocol_name(self) -> str:
        return str(self.meta["protocol"].get("name", "?"))

    @property
    def protocol_path(self) -> str:
        recorded = self.meta["protocol"].get("path")
        return recorded if isinstance(recorded, str) else ""


# -- finding ---------------------------------------------------------------------------------


def _meta_files(root: Path, problems: SessionProblems) -> tuple[list[tuple[Path, str]], list[str]]:
    """Every `session.json` below `root` with its folder's path relative to `root`, and the
    folders below it that are links, in one walk.

    Links are not followed (sessions are read where they are) but listed, so a participant kept
    elsewhere is never dropped without a word; a folder that cannot be listed is a problem named
    like a bad session's, never a participant left out without a word. The walk is `os.walk`'s
    (the same entries, the same errors) with what each listing entry already says: no `Path`
    and no `lstat` per folder."""

    def unreadable(exc: OSError) -> None:
        where = Path(exc.filename) if exc.filename else root
        rel = where.relative_to(root).as_posix() if where != root else "."
        problems.add(
            rel,
            f"{where}: cannot be read ({exc.strerror or exc}): no session in it can be analysed",
        )

    found: list[tuple[Path, str]] = []
    links = []
    pending = [(os.fspath(root), "")]  # (folder, its path below root: "" for root itself)
    while pending:
        folder, below = pending.pop()
        try:
            with os.scandir(folder) as listing:
                entries = list(listing)
        except OSError as exc:
            unreadable(exc)
            continue
        for entry in entries:
            try:
                is_dir = entry.is_dir()
            except OSError:
                is_dir = False
            if not is_dir:
                if entry.name == META:
                    found.append((Path(folder, META), below or "."))
                continue
            rel = f"{below}/{entry.name}" if below else entry.name
            try:
                linked = entry.is_symlink()
            except OSError:
                linked = False
            if linked:
                path = Path(folder, entry.name)
                links.append(
                    f"{rel} (a link to {path.resolve()}: not followed; analyse that folder)"
                )
            else:
                pending.append((entry.path, rel))
    found.sort(key=lambda meta: meta[0])
    return found, sorted(links)


def find_sessions(root: Path, problems: SessionProblems) -> tuple[list[SessionFolder], list[str]]:
    """Every session folder below `root` whose `session.json` is sound, sorted by path, and
    the folders below it that are links (not followed: each named with what it links to)."""
    found: list[SessionFolder] = []
    parsed: dict[str, Protocol | str] = {}  # sha256 -> the protocol of that text, or why not
    metas, links = _meta_files(root, problems)
    for meta_path, rel in metas:
        folder = meta_path.parent
        try:
            meta = read_meta(folder)
        except OptoError as exc:
            problems.add(rel, exc.message)
            continue
        message = check_meta(meta_path, meta)
        if message:
            problems.add(rel, message)
            continue
        protocol = None
        record = meta["protocol"]
        if _format(meta) >= TEXT_FORMAT:
            sha = record["sha256"]
            if sha not in parsed:
                try:
                    parsed[sha] = parse_protocol(record["text"], meta_path, sha)
                except OptoError as exc:
                    parsed[sha] = f"{meta_path}: protocol.text: {exc.message}"
            carried = parsed[sha]
            if isinstance(carried, str):
                problems.add(rel, carried)
                continue
            protocol = carried
        found.append(SessionFolder(folder, meta, protocol))
    return found, links


def _format(meta: Mapping[str, Any]) -> int:
    value = meta.get("format", FIRST_FORMAT)
    return value if isinstance(value, int) else -1


def check_meta(meta_path: Path, meta: Mapping[str, Any]) -> str | None:
    """What is wrong with a `session.json` the analysis relies on, or None."""
    version = _format(meta)
    if not FIRST_FORMAT <= version <= FORMAT_VERSION:
        return (
            f"{meta_path}: format {meta.get('format')!r} is not one this opto reads "
            f"({FIRST_FORMAT} to {FORMAT_VERSION})"
        )
    kind = meta.get("kind", "full")
    if kind not in KINDS:
        return f"{meta_path}: kind {kind!r} is not one of {', '.join(KINDS)}"
    if not PARTICIPANT_ID.fullmatch(str(meta["participant"])):
        return f"{meta_path}: participant {meta['participant']!r} is not an id such as P07"
    if not SESSION_ID.fullmatch(str(meta["session"])):
        return f"{meta_path}: session {meta['session']!r} is not an id such as S1"
    folder = meta_path.parent
    if (meta["participant"], meta["session"]) != (folder.parent.name, folder.name):
        return (  # a session copied under another participant would be counted twice
            f"{meta_path}: says participant {meta['participant']!r} session "
            f"{meta['session']!r}, but lies in {folder.parent.name}/{folder.name}"
        )
    if "pilot" in meta and not isinstance(meta["pilot"], bool):
        return f"{meta_path}: pilot: expected true or false, got {json.dumps(meta['pilot'])[:40]}"
    if UNSEEDED in meta and not (isinstance(meta[UNSEEDED], str) and meta[UNSEEDED].strip()):
        return (
            f"{meta_path}: {UNSEEDED}: expected the reason its trials are not the seed's, "
            f"got {json.dumps(meta[UNSEEDED])[:40]}"
        )
    proto = meta.get("protocol")
    if not isinstance(proto, dict) or not isinstance(proto.get("sha256"), str):
        return f"{meta_path}: missing protocol.sha256 (which protocol was this session run under?)"
    if version >= TEXT_FORMAT:
        text = proto.get("text")
        if not isinstance(text, str) or not text:
            return f"{meta_path}: missing protocol.text (format {version} carries the protocol)"
        digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
        if digest != proto["sha256"]:
            return (
                f"{meta_path}: protocol.text does not match protocol.sha256 (the text's sha256 "
                f"is {digest[:12]}…, the recorded one {proto['sha256'][:12]}…)"
            )
    return None


# -- choosing --------------------------------------------------------------------------------


include_pilot: contextvars.ContextVar[bool] = contextvars.ContextVar("include_pilot", default=False)
"""`opto analyze --include-pilot`: pilots count like real sessions (set by the command)."""


def refuse_duplicates(found: Sequence[SessionFolder]) -> None:
    """The same session (participant and id) in two folders is refused."""
    seen: dict[str, SessionFolder] = {}
    for s in found:
        if s.key in seen:
            raise OptoError(
                f"session {s.key} is in two folders: {seen[s.key].path} and {s.path}",
                hint="Keep one copy of each session under the data folder.",
            )
        seen[s.key] = s


def include(
    found: Sequence[SessionFolder],
    root: Path,
    participants: Sequence[str] | None,
    include_incomplete: bool,
) -> tuple[list[SessionFolder], list[str]]:
    """The sessions of the wanted participants that count, and the incomplete ones left out."""
    if participants:
        wanted = list(dict.fromkeys(participants))
        present = {s.participant for s in found}
        missing = [p for p in wanted if p not in present]
        if missing:
            raise OptoError(
                f"no sessions under {root} for participant(s) {', '.join(missing)}",
                hint=f"Participants found: {', '.join(sorted(present)) or 'none'}.",
            )
        found = [s for s in found if s.participant in wanted]
    left_out: list[str] = []
    included: list[SessionFolder] = []
    simulated_study = bool(found) and all(s.pilot for s in found)
    for s in found:
        if s.pilot and not (include_pilot.get() or simulated_study):
            left_out.append(f"{s.key} ({pilot_reason(s)})")
        elif s.status == "complete" or include_incomplete:
            included.append(s)
        else:
            left_out.append(f"{s.key} ({s.status}: --include-incomplete analyses it)")
    if not included:
        raise OptoError(
            f"no sessions to analyse under {root}"
            + (f" (left out: {', '.join(left_out)})" if left_out else ""),
            hint="Pass --include-incomplete to analyse unfinished sessions, --include-pilot "
            "for pilots."
            if left_out
            else "Sessions are folders with a session.json, e.g. data/P01/S1/.",
        )
    return included, left_out


def pilot_reason(s: SessionInfo) -> str:
    """Why a session is a pilot, in words."""
    if "simulated" in (s.meta.get("answer_sources") or [s.meta.get("answers")]):
        return "pilot: a simulated participant answered (--include-pilot analyses it)"
    return "pilot (--include-pilot analyses it)"


USE_HINT = (
    "Say which tuning to use: --use latest, --use first, or --use P01/S1,P04/S3 (the others "
    "are listed as left out, with why)."
)


def parse_use(text: str | None) -> str | dict[str, str] | None:
    """`--use`: `latest`, `first`, or sessions `P01/S1,P04/S3` (by participant); else an error."""
    if text is None:
        return None
    cleaned = text.strip()
    if cleaned.lower() in ("latest", "first"):
        return cleaned.lower()
    chosen: dict[str, str] = {}
    for item in (part.strip() for part in cleaned.split(",")):
        participant, sep, session = item.partition("/")
        if not (sep and PARTICIPANT_ID.fullmatch(participant) and SESSION_ID.fullmatch(session)):
            raise OptoError(
                f"--use {text!r}: {item!r} is not latest, first or a session such as P01/S1",
                hint=USE_HINT,
            )
        if chosen.get(participant, session) != session:
            raise OptoError(f"--use names two sessions of {participant}", hint=USE_HINT)
        chosen[participant] = session
    return chosen


def _describe(s: SessionFolder) -> str:
    """`S3 (ended 2026-12-16; new session: 'the gripper slipped')`."""
    parts = []
    ended = str(s.meta.get("ended_at") or s.meta.get("updated_at") or "")[:10]
    if ended:
        parts.append(f"ended {ended}")
    asked = s.meta.get("new_session")
    if isinstance(asked, dict) and asked.get("reason"):
        parts.append(f"new session: {asked['reason']!r}")
    return s.session + (f" ({'; '.join(parts)})" if parts else "")


def choose_used(
    sessions: Sequence[SessionFolder], use: str | Mapping[str, str] | None = None
) -> tuple[set[str], list[str], list[str]]:
    """Per participant, one tuning (full session) and the evaluation sessions of that tuning.

    Returns the used keys, the left-out sessions with why, and notes. A real session always
    wins over a pilot. A participant with more than one full session to choose from is refused
    unless `use` says which: `latest`, `first`, or a session per participant. An evaluation
    session (`opto evaluate`) counts only with the tuning it evaluated (`source_session`).
    """
    by_participant: dict[str, list[SessionFolder]] = {}
    for s in sessions:
        by_participant.setdefault(s.participant, []).append(s)
    used: set[str] = set()
    left_out: list[str] = []
    notes: list[str] = []
    if sessions and all(s.pilot for s in sessions):
        notes.append(f"{SIMULATED_STUDY} (not study data).")
    chosen = use if isinstance(use, Mapping) else {}
    unknown = [f"{p}/{s}" for p, s in chosen.items() if f"{p}/{s}" not in {x.key for x in sessions}]
    if unknown:
        raise OptoError(
            f"--use names {', '.join(unknown)}, which is not among the sessions analysed",
            hint="Full sessions of the participants: "
            + ", ".join(s.key for s in sessions if s.kind == "full")[:400],
        )
    ambiguous: list[str] = []
    for participant, ss in sorted(by_participant.items()):
        full = sorted((s for s in ss if s.kind == "full"), key=lambda s: s.number)
        real = [s for s in full if not s.pilot]
        candidates = real or full
        for s in full:
            if s not in candidates:
                left_out.append(f"{s.key} (a pilot: {participant} has a real session)")
        pick: SessionFolder | None = None
        if participant in chosen:
            pick = next((s for s in full if s.session == chosen[participant]), None)
            if pick is None:
                raise OptoError(
                    f"--use {participant}/{chosen[participant]} is not a full session (a tuning)",
                    hint=USE_HINT,
                )
        elif len(candidates) > 1:
            if use in ("latest", "first"):
                pick = candidates[-1] if use == "latest" else candidates[0]
            else:
                ambiguous.append(
                    f"{participant} has {len(candidates)} tunings: "
                    + ", ".join(_describe(s) for s in candidates)
                )
                continue
        elif candidates:
            pick = candidates[0]
        for s in candidates:
            if pick is not None and s is not pick:
                how = f"--use {use if isinstance(use, str) else pick.key}"
                left_out.append(f"{s.key} (another tuning of {participant}: {how} uses {pick.key})")
        if pick is not None:
            used.add(pick.key)
        for s in ss:
            if s.kind != "evaluation":
                continue
            source = s.meta.get("source_session")
            if pick is not None and (source == pick.session or source is None):
                used.add(s.key)
                if source is None:
                    notes.append(
                        f"{s.key} does not say which tuning it evaluated: used with {pick.key}"
                    )
            elif pick is None:
                what = f"evaluates {participant}/{source}" if source else "names no tuning"
                left_out.append(f"{s.key} ({what}: no tuning of {participant} is analysed)")
            else:
                left_out.append(
                    f"{s.key} (evaluates {participant}/{source}, not the tuning used: {pick.key})"
                )
    if ambiguous:
        raise OptoError(
            "more than one tuning for a participant, and which to use is not given: "
            + "; ".join(ambiguous),
            hint=USE_HINT,
        )
    return used, left_out, notes


# -- protocols -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Protocols:
    """The protocol of each sha256 the sessions ran under, and what was said about finding it."""

    by_sha: Mapping[str, Protocol]
    sessions: Mapping[str, Sequence[SessionFolder]]
    notes: Sequence[str]

    @property
    def first(self) -> Protocol:
        return next(iter(self.by_sha.values()))


def group_by_protocol(
    sessions: Sequence[SessionFolder], allow_mixed: bool
) -> dict[str, list[SessionFolder]]:
    """The sessions by protocol sha256; more than one protocol only when mixing is allowed."""
    by_sha: dict[str, list[SessionFolder]] = {}
    for s in sessions:
        by_sha.setdefault(s.sha256, []).append(s)
    if len(by_sha) > 1 and not allow_mixed:
        groups = "; ".join(
            f"{ss[0].protocol_name} (sha256 {sha[:12]}…): "
            f"{', '.join(s.key for s in ss[:6])}{' …' if len(ss) > 6 else ''}"
            for sha, ss in by_sha.items()
        )
        raise OptoError(
            f"the sessions were run under {len(by_sha)} different protocols: {groups}",
            hint="Analyse one group at a time (--participants), or pass --allow-mixed-protocols "
            "if the protocols differ only outside the parameter table.",
        )
    return by_sha


def resolve_protocols(
    sessions: Sequence[SessionFolder], explicit: Path | None, allow_mixed: bool
) -> Protocols:
    """The protocol of every group of sessions; their parameter tables must agree."""
    by_sha = group_by_protocol(sessions, allow_mixed)
    protocols: dict[str, Protocol] = {}
    notes: list[str] = []
    from_files = 0
    for sha, group in by_sha.items():
        carried = next((s.protocol for s in group if s.protocol is not None), None)
        if carried is not None:
            protocols[sha] = carried
            continue
        from_files += 1
        protocols[sha], note = protocol_file(sha, group, explicit)
        if note:
            notes.append(note)
    if explicit is not None and not from_files:
        notes.append(
            f"--protocol {explicit} is not used: every session carries the text of the "
            "protocol it ran under"
        )
    first = next(iter(protocols.values()))
    for sha, p in protocols.items():
        if not parameters_agree(first, p):
            raise OptoError(
                f"protocols {first.sha256[:12]}… and {sha[:12]}… have different parameter "
                "ranges or steps: their tuned values cannot be analysed together",
                hint="Analyse one group at a time with --participants.",
            )
    return Protocols(protocols, by_sha, notes)


def protocol_file(
    sha: str, sessions: Sequence[SessionFolder], explicit: Path | None
) -> tuple[Protocol, str | None]:
    """The protocol file whose sha256 is `sha`: --protocol, the recorded path or the default.

    When none matches but --protocol names a file, that file is used (the user chose it) and
    a note says that its sha256 differs from the sessions'.
    """
    tried: list[str] = []
    candidates: list[Path] = []
    if explicit is not None:
        candidates.append(explicit)
    candidates.extend(Path(s.protocol_path) for s in sessions if s.protocol_path)
    with contextlib.suppress(OptoError):
        candidates.append(default_protocol_path())
    seen: set[Path] = set()
    for path in candidates:
        if path.resolve() in seen:
            continue
        seen.add(path.resolve())
        try:
            digest = hashlib.sha256(read_input(path, PROTOCOL_BYTES)).hexdigest()
        except UnreadableError as exc:
            tried.append(f"{path} ({'not found' if 'no such file' in exc.reason else exc.reason})")
            continue
        if digest != sha:
            tried.append(f"{path} (sha256 {digest[:12]}…)")
            continue
        return load_protocol(path), None
    name = sessions[0].protocol_name
    if explicit is not None and explicit.is_file():
        keys = ", ".join(s.key for s in sessions[:4]) + (" …" if len(sessions) > 4 else "")
        note = (
            f"{keys} ran under {name} sha256 {sha[:12]}…; --protocol {explicit} (a different "
            "file) gives the parameter ranges"
        )
        return load_protocol(explicit), note
    raise OptoError(
        f"the protocol these sessions were run under ({name}, sha256 {sha[:12]}…) was not "
        f"found; tried: {'; '.join(tried) or 'nothing'}",
        hint="Pass the protocol file the sessions were run with: --protocol FILE.",
    )


def parameters_agree(a: Protocol, b: Protocol) -> bool:
    """Whether two protocols tune the same parameters over the same ranges and steps."""

    def shape(p: Protocol) -> list[tuple[str, Decimal, Decimal, Decimal]]:
        return [(n, q.minimum, q.step, q.maximum) for n, q in sorted(p.parameters.items())]

    return shape(a) == shape(b)
