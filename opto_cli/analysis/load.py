"""Find, check and load every session under a folder into typed DataFrames (`load_study`).

The parts: `select` finds the sessions, says which count and gives their protocol (from the
text a format-2 `session.json` carries, else from a protocol file); `tables` reads each table
of every session typed against `vocab.SCHEMAS`; `rules` checks what types cannot (allowed
values, cross-column and cross-table rules, undo). A problem is reported as
`<file>: row N (line L): what is wrong`. By default the first problem stops the run; with
`skip_bad` the session it is in is left out and listed in `Study.skipped`. events.csv is not
read (nothing reported needs it).

Speed: each table of every session is parsed with one `pandas.read_csv` and converted column
by column: a thousand sessions load in a few seconds (bench/bench_analyze.py).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from opto_cli.analysis import replayed, rules, select, tables
from opto_cli.analysis.rules import Problems, SessionProblems
from opto_cli.analysis.select import SessionFolder
from opto_cli.errors import OptoError
from opto_cli.protocol import Parameter, Protocol
from opto_cli.questionnaire import Instruments, scale_problems
from opto_cli.session import storage
from opto_cli.vocab import (
    ACTIVITIES,
    CHOICES,
    EVALUATION,
    EVENTS_TABLE,
    HANDOVERS,
    OBJECT,
    QUESTIONNAIRE_FILE,
    QUESTIONNAIRE_SCHEMA,
    SCALES_FILE,
    TABLES,
    TUNED,
    schemas,
)

READ = tuple(t for t in TABLES if t != EVENTS_TABLE)
"""The tables the analysis reads (events.csv is not needed for any reported figure)."""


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
    """The path the sessions recorded (or the file that gave the ranges, for format 1)."""
    sessions: int
    source: str = "session.json"
    """Where the ranges came from: "session.json" (the text it carries) or "file"."""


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
    participant_info: pd.DataFrame = field(
        default_factory=lambda: pd.DataFrame(columns=["participant", "key", "value"])
    )
    """Each used participant's information (participant.json), one row per key."""

    objects: tuple[str, ...] = ()
    """The protocol's objects (`[blocks]`), in its order; () without objects (no `object`
    column in any table)."""
    groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """Each group tuned together (`[oa.groups.NAME]`) and its parameters: its handovers name
    the group, its choices.csv and tuned.csv rows each parameter (the group's comparisons and
    seconds on each, counted once in a total)."""

    @property
    def participants(self) -> list[str]:
        return sorted(self.sessions["participant"].unique().tolist())

    def for_object(self, name: str) -> Study:
        """This study's rows of one object's blocks, as a study without objects: every
        per-participant figure of it is that object's (activities follow their handovers)."""
        handovers = self.handovers[self.handovers[OBJECT] == name]
        keys = ["participant", "session", "handover"]
        activities = self.activities.merge(handovers.loc[:, keys], on=keys, how="inner")

        def only(frame: pd.DataFrame) -> pd.DataFrame:
            return frame[frame[OBJECT] == name].reset_index(drop=True)

        return replace(
            self,
            handovers=handovers.reset_index(drop=True),
            activities=activities,
            choice_log=only(self.choice_log),
            choices=only(self.choices),
            tuned=only(self.tuned),
            evaluation=only(self.evaluation),
            objects=(),
        )


def load_study(
    root: Path,
    *,
    participants: Sequence[str] | None = None,
    include_incomplete: bool = False,
    skip_bad: bool = False,
    protocol: Path | None = None,
    allow_mixed_protocols: bool = False,
    instruments: Instruments | None = None,
    use: str | Mapping[str, str] | None = None,
) -> Study:
    """Every usable session under `root` (any depth), checked and typed; see the module doc."""
    if not root.is_dir():
        raise OptoError(f"{root}: no such folder", hint="Give the data folder: opto analyze data/")
    problems = SessionProblems(skip_bad)
    found, links = select.find_sessions(root, problems)
    select.refuse_duplicates(found)
    included, left_out = select.include(found, root, participants, include_incomplete)
    left_out += links
    protocols = select.resolve_protocols(included, protocol, allow_mixed_protocols)
    objects = _objects(root, protocols)
    parameters = protocols.first.parameters

    frames, table_problems = _read_tables(included, parameters, protocols, bool(objects))
    for bad in table_problems.values():
        for i, message in sorted(bad.items()):
            problems.add(included[i].key, message)

    skipped = [Skipped(key, message) for key, message in sorted(problems.found.items())]
    good = [i for i, s in enumerate(included) if s.key not in problems.found]
    if not good:
        raise OptoError(
            f"every session under {root} was skipped as malformed: "
            + "; ".join(f"{s.what}: {s.problem}" for s in skipped[:3])
        )
    used, not_used, notes = select.choose_used([included[i] for i in good], use)
    left_out = sorted([*left_out, *not_used])
    used_ids = [i for i in good if included[i].key in used]
    tagged = {t: _tag(frames[t], included, used_ids) for t in READ}
    choice_log = tagged[CHOICES]
    choices = rules.effective_choices(choice_log, by=["participant", "session"])
    quest, quest_skipped = _questionnaires([included[i] for i in used_ids], instruments, skip_bad)
    info_rows = []
    used_sessions = [included[i] for i in used_ids]
    for folder, participant in sorted({(s.path.parent, s.participant) for s in used_sessions}):
        try:
            values = storage.participant_info(folder)
        except OptoError as exc:
            problems_info = f"{participant} information: {exc.message}"
            if not skip_bad:
                raise OptoError(problems_info, hint="Fix the file, or pass --skip-bad.") from None
            values = {}
        info_rows += [(participant, k, v) for k, v in values.items()]
    return Study(
        root=root,
        sessions=_sessions_table(root, [included[i] for i in used_ids]),
        handovers=tagged[HANDOVERS],
        activities=tagged[ACTIVITIES],
        choice_log=choice_log,
        choices=choices.reset_index(drop=True),
        tuned=tagged[TUNED],
        evaluation=tagged[EVALUATION],
        questionnaires=quest,
        parameters=parameters,
        order=protocols.first.order,
        objects=objects,
        groups={name: g.group for name, g in protocols.first.groups.items()},
        protocols=[_info(sha, p, protocols.sessions[sha]) for sha, p in protocols.by_sha.items()],
        instruments=instruments,
        skipped=skipped + quest_skipped,
        left_out=left_out,
        notes=[*protocols.notes, *notes],
        participant_info=pd.DataFrame(info_rows, columns=["participant", "key", "value"]),
    )


def _objects(root: Path, protocols: select.Protocols) -> tuple[str, ...]:
    """The study's objects: those of its protocol(s), which must all declare the same (a study
    mixing sessions with objects and without, or other objects, is refused, never pooled)."""

    def objects(p: Protocol) -> tuple[str, ...]:
        return p.blocks.objects if p.blocks is not None else ()

    first = protocols.first
    for other in protocols.by_sha.values():
        if objects(other) != objects(first):

            def says(p: Protocol) -> str:
                return f"objects {', '.join(objects(p))}" if objects(p) else "no objects"

            raise OptoError(
                f"{root}: the sessions ran {first.name} ({says(first)}) and {other.name} "
                f"({says(other)}): a study with objects is analysed per object, never mixed "
                "with sessions of other objects or none",
                hint="Analyse each protocol's sessions on their own (--participants, or one "
                "folder each).",
            )
    return objects(first)


def _info(sha: str, protocol: Protocol, sessions: Sequence[SessionFolder]) -> ProtocolInfo:
    carried = any(s.protocol is not None for s in sessions)
    recorded = next((s.protocol_path for s in sessions if s.protocol_path), "")
    return ProtocolInfo(
        name=protocol.name,
        sha256=sha,
        path=recorded if carried else str(protocol.path),
        sessions=len(sessions),
        source="session.json" if carried else "file",
    )


def _read_tables(
    sessions: Sequence[SessionFolder],
    parameters: Mapping[str, Parameter],
    protocols: select.Protocols,
    objects: bool,
) -> tuple[dict[str, pd.DataFrame], dict[str, Problems]]:
    """Every table of every session, typed and checked; the problems by table and file index."""
    frames: dict[str, pd.DataFrame] = {}
    problems: dict[str, Problems] = {}
    for table in READ:
        files = [s.path / table for s in sessions]
        frame, bad = tables.read_table(files, schemas(parameters, objects)[table])
        groups = {g for proto in protocols.by_sha.values() for g in proto.groups}
        rules.check_table(table, frame, files, parameters, bad, groups)
        frames[table] = frame
        problems[table] = bad
    rules.check_across(
        [s.path for s in sessions], [s.status == "complete" for s in sessions], frames, problems
    )
    expected: list[tuple[Sequence[str], int] | None] = []
    for s in sessions:
        proto = protocols.by_sha[s.sha256]
        if s.status != "complete":
            expected.append(None)
        else:
            order = proto.order if s.kind == "full" else ()
            blocks = len(proto.blocks.objects) if proto.blocks is not None else 1
            expected.append((order, blocks * len(proto.evaluation.trials)))
    rules.check_complete([s.path for s in sessions], expected, frames, problems)
    replayed.check_replay(
        [s.path for s in sessions],
        [(protocols.by_sha[s.sha256], s.meta) for s in sessions],
        frames,
        problems,
    )
    return frames, problems


def _sessions_table(root: Path, sessions: Sequence[SessionFolder]) -> pd.DataFrame:
    """One row per used session: who answered, whether a pilot, which tuning an evaluation
    session evaluated, and its length at the console over all its runs (`elapsed`, seconds)."""
    columns = [
        "participant",
        "session",
        "kind",
        "status",
        "path",
        "protocol_sha256",
        "pilot",
        "answers",
        "source_session",
        "elapsed",
    ]
    rows = []
    for s in sessions:
        elapsed = s.meta.get("elapsed")
        rows.append(
            (
                s.participant,
                s.session,
                s.kind,
                s.status,
                s.path.relative_to(root).as_posix(),
                s.sha256,
                s.pilot,
                "+".join(storage.answer_sources(s.meta)),
                str(s.meta.get("source_session") or ""),
                float(elapsed) if isinstance(elapsed, int | float) else np.nan,
            )
        )
    return pd.DataFrame(rows, columns=columns).astype({"pilot": bool, "elapsed": float})


def _tag(
    frame: pd.DataFrame, sessions: Sequence[SessionFolder], ids: Sequence[int]
) -> pd.DataFrame:
    """The rows of the used sessions, with `participant` and `session` columns first."""
    used = np.isin(frame["_file"].to_numpy(dtype=np.int64), np.asarray(ids, dtype=np.int64))
    part = frame if used.all() else frame[used]  # every row used: no copy of the table
    participant = np.array([s.participant for s in sessions], dtype=object)
    session = np.array([s.session for s in sessions], dtype=object)
    index = part["_file"].to_numpy(dtype=np.int64)
    tagged = part.drop(columns=["_file"]).rename(columns={"_row": "row"})
    tagged.insert(0, "session", pd.Series(session[index], dtype=str, index=part.index))
    tagged.insert(0, "participant", pd.Series(participant[index], dtype=str, index=part.index))
    return tagged.reset_index(drop=True)


def _questionnaires(
    sessions: Sequence[SessionFolder], instruments: Instruments | None, skip_bad: bool
) -> tuple[pd.DataFrame, list[Skipped]]:
    """The standing answer per (participant, when, instrument, item): the latest row counts."""
    columns = ["participant", "when", "instrument", "item", "score"]
    empty = pd.DataFrame({c: pd.Series([], dtype=float if c == "score" else str) for c in columns})
    if instruments is None:
        return empty, []
    folders: dict[Path, str] = {}
    files: list[Path] = []
    for s in sessions:
        folder = s.path.parent
        if folder not in folders and (file := folder / QUESTIONNAIRE_FILE).is_file():
            folders[folder] = s.participant
            files.append(file)
    frame, bad = tables.read_table(files, QUESTIONNAIRE_SCHEMA)
    rules.check_questionnaires(frame, files, instruments, bad)
    for i, folder in enumerate(folders):  # scores given on a scale the file no longer has
        if i in bad or not (folder / SCALES_FILE).exists():
            continue
        try:
            recorded = storage.read_scales(folder)
            changed = scale_problems(folder / SCALES_FILE, recorded, instruments)
        except OptoError as exc:
            changed = [exc.message]
        if changed:
            bad[i] = "; ".join(changed)
    skipped: list[Skipped] = []
    owners = list(folders.values())
    for i, message in sorted(bad.items()):
        if not skip_bad:
            raise OptoError(message, hint="Fix the file, or pass --skip-bad to leave it out.")
        skipped.append(Skipped(f"{owners[i]} questionnaires", message))
    frame = frame[~frame["_file"].isin(list(bad))]
    if frame.empty:
        return empty, skipped
    who = np.array(owners, dtype=object)
    frame = frame.assign(participant=who[frame["_file"].to_numpy(dtype=np.int64)])
    keys = ["participant", "when", "instrument", "item"]
    latest = frame.drop_duplicates(keys, keep="last").sort_values(keys, kind="stable")
    return latest.loc[:, columns].reset_index(drop=True), skipped
