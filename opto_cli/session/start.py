"""Whether and how a session starts: the refusals before anything is recorded (an unfinished
session to resume first, a tuning already complete, a robot narrower than the protocol), the
session reopened on `--resume` or created anew, and the command that continues it."""

from __future__ import annotations

import difflib
import os
import secrets
from decimal import Decimal
from pathlib import Path
from typing import Any

from opto_cli import __version__
from opto_cli.decimals import fmt
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, default_protocol_path
from opto_cli.robot import Robot
from opto_cli.robot.wire import check_ranges
from opto_cli.rows import Choice, Evaluation, Event, Tuned
from opto_cli.session import record, storage
from opto_cli.session.log import event_row, read_records
from opto_cli.session.plan import Design, design_of
from opto_cli.shell import opto_command
from opto_cli.vocab import EVENTS_TABLE


def resume_hint(
    participant_dir: Path, kind: str, protocol: Protocol | None = None, extra: str = ""
) -> str:
    """The command that continues this participant's session, as typed in this shell.

    Run through `make run` (MAKELEVEL is set), it is the make command; otherwise `opto`, or the
    path of this opto when `opto` is not on PATH.
    """
    command = "run" if kind == "full" else "evaluate"
    flags = []
    if participant_dir.parent != Path("data"):
        flags.append(f"--data {participant_dir.parent}")
    if protocol is not None and protocol.path.resolve() != default_protocol_path().resolve():
        flags.append(f"--protocol {protocol.path}")
    flags.append("--resume")
    if extra:
        flags.append(extra)
    if os.environ.get("MAKELEVEL") and kind == "full":
        args = " ".join(flags)
        quoted = args if " " not in args else f'"{args}"'
        return f"make run PARTICIPANT={participant_dir.name} ARGS={quoted}"
    return " ".join([f"{opto_command()} {command} --participant {participant_dir.name}", *flags])


def unknown_participant(data_dir: Path, participant_id: str) -> OptoError:
    """No such participant: the nearest existing ids (difflib), and nothing created."""
    known = [p.name for p in storage.iter_participants(data_dir)]
    near = difflib.get_close_matches(participant_id, known, n=3, cutoff=0.5)
    if near:
        hint = f"Did you mean {' or '.join(near)}?"
    elif known:
        hint = f"Participants in {data_dir}: {', '.join(known[:12])}."
    else:
        hint = f"{data_dir} has no participants yet: run the study first (opto run)."
    return OptoError(f"no participant {participant_id} in {data_dir}", hint=hint)


def unfinished(participant_dir: Path, kind: str) -> list[storage.SessionInfo]:
    """The participant's sessions of `kind` still running or paused, oldest first."""
    return [
        info
        for info in storage.sessions(participant_dir)
        if info.kind == kind and info.status in ("running", "paused")
    ]


def latest_tuning(
    protocol: Protocol, participant_dir: Path
) -> tuple[storage.SessionInfo, dict[str, Decimal]]:
    """The participant's latest session whose tuning finished, and its tuned values."""
    for info in reversed(storage.sessions(participant_dir)):
        if info.kind != "full" or info.status == "aborted":  # an abandoned tuning is not theirs
            continue
        tuned = {row.parameter: row.value for row in storage.read_records(info.path, Tuned)}
        if all(name in tuned for name in protocol.order):
            return info, tuned
    raise OptoError(
        f"participant {participant_dir.name} has no session with a completed tuning in "
        f"{participant_dir.parent}",
        hint=f"Run the study first: opto run --participant {participant_dir.name}",
    )


def latest_tunings(
    protocol: Protocol, participant_dir: Path
) -> tuple[storage.SessionInfo, dict[str, dict[str, Decimal]]]:
    """A protocol with objects: the participant's latest session whose tuning finished for
    every object, and each object's tuned values."""
    assert protocol.blocks is not None
    for info in reversed(storage.sessions(participant_dir)):
        if info.kind != "full" or info.status == "aborted":
            continue
        tuned: dict[str, dict[str, Decimal]] = {name: {} for name in protocol.blocks.objects}
        for row in storage.read_records(info.path, Tuned):
            if row.object in tuned:
                tuned[row.object][row.parameter] = row.value
        if all(name in values for values in tuned.values() for name in protocol.order):
            return info, tuned
    raise OptoError(
        f"participant {participant_dir.name} has no session with a completed tuning of every "
        f"object ({', '.join(protocol.blocks.objects)}) in {participant_dir.parent}",
        hint=f"Run the study first: opto run --participant {participant_dir.name}",
    )


def check_controls(protocol: Protocol, robot: Robot) -> None:
    """OptoError, before anything is recorded, when a protocol parameter sets a control the
    robot does not apply (`Robot.controls`: a protocol-2 server and the manual robot apply the
    paper's five)."""
    lacking = [
        (n, p.control) for n, p in protocol.parameters.items() if p.control not in robot.controls
    ]
    if lacking:
        said = ", ".join(
            control if name == control else f"{control} (parameter {name})"
            for name, control in lacking
        )
        raise OptoError(
            f"the robot {robot.name} has no control {said}; it applies {', '.join(robot.controls)}",
            hint="Use a robot that applies it (the simulated Sawyer, or a server speaking "
            "robot protocol 3 that lists it), or drop the parameter from the protocol file.",
        )


def check_workspace(protocol: Protocol, robot: Robot) -> None:
    """OptoError, before anything is recorded, when the robot lacks a control the protocol
    sets (`check_controls`) or its stated workspace lacks part of the protocol's ranges (a
    robot narrower than the study, or one that caps a parameter)."""
    check_controls(protocol, robot)
    stated = robot.workspace_reply.get("ranges")
    if not isinstance(stated, dict) and not robot.control_ranges:
        return
    ranges = {name: list(span) for name, span in robot.control_ranges.items()}
    ranges.update(stated if isinstance(stated, dict) else {})
    wanted = {p.control: (float(p.minimum), float(p.maximum)) for p in protocol.parameters.values()}
    problems = check_ranges(ranges, wanted)
    if problems:
        raise OptoError(
            f"the robot {robot.name} cannot run this protocol: " + "; ".join(problems),
            hint="Narrow the protocol file's ranges to the robot's, or use a robot "
            "that covers them (opto robot check names what it lacks).",
        )


def complete_tunings(participant_dir: Path) -> list[storage.SessionInfo]:
    """The participant's complete full sessions (each a finished tuning), oldest first."""
    return [
        info
        for info in storage.sessions(participant_dir)
        if info.kind == "full" and info.status == "complete"
    ]


def refuse_start(
    protocol: Protocol, participant_dir: Path, kind: str, new_session: bool
) -> list[storage.SessionInfo]:
    """Why a new session may not start here (an OptoError), else the unfinished sessions that
    `--new-session` marks aborted.

    An unfinished session must be resumed or replaced; a participant whose tuning is complete
    is not tuned again unless asked (`--new-session`): analysis would otherwise have two
    tunings of one person to choose between.
    """
    pid = participant_dir.name
    if not participant_dir.is_dir():
        return []
    pending = unfinished(participant_dir, kind)
    other = "evaluation" if kind == "full" else "full"
    elsewhere = unfinished(participant_dir, other)
    if elsewhere and not new_session:
        info = elsewhere[-1]
        command = "opto evaluate" if other == "evaluation" else "opto run"
        raise OptoError(
            f"participant {pid} has an unfinished {command} session {info.session} "
            f"({info.status}, phase {info.meta.get('phase', '?')})",
            hint=(
                f"Continue it: {resume_hint(participant_dir, other, protocol)}\n"
                "Or start anew with --new-session (the unfinished one is kept, marked aborted)."
            ),
        )
    pending = [*pending, *elsewhere]
    if pending and not new_session:
        info = pending[-1]
        raise OptoError(
            f"participant {pid} has an unfinished session {info.session} ({info.status}, "
            f"phase {info.meta.get('phase', '?')})",
            hint=(
                f"Continue it: {resume_hint(participant_dir, kind, protocol)}\n"
                "Or start anew with --new-session (the unfinished one is kept, marked aborted)."
            ),
        )
    done = complete_tunings(participant_dir) if kind == "full" else []
    if done and not new_session:
        names = ", ".join(
            f"{i.session} (ended {str(i.meta.get('ended_at') or i.meta.get('updated_at'))[:10]})"
            for i in done
        )
        evaluate = resume_hint(participant_dir, "evaluation", protocol).removesuffix(" --resume")
        raise OptoError(
            f"participant {pid} already has a complete tuning: {names} in {participant_dir.parent}",
            hint=(
                f"To evaluate it again: {evaluate}\n"
                "To tune this participant a second time: --new-session --reason '…' (the "
                "reason is recorded in session.json; analysis then asks which tuning to use)."
            ),
        )
    return pending


def check_start(
    protocol: Protocol,
    data_dir: Path,
    participant_id: str,
    kind: str,
    resume: bool,
    new_session: bool,
) -> None:
    """The refusals of `run_session` that need no robot, before anyone is asked anything."""
    participant_dir = storage.participant_folder(data_dir, participant_id)
    if resume and new_session:
        raise OptoError("--resume and --new-session exclude each other", hint="Choose one.")
    check_blocks(protocol, participant_dir.name)
    if kind == "evaluation" and not participant_dir.is_dir():
        raise unknown_participant(data_dir, participant_id)
    if not resume:
        refuse_start(protocol, participant_dir, kind, new_session)


def open_session(
    protocol: Protocol,
    participant_dir: Path,
    kind: str,
    seed: int | None,
    resume: bool,
    new_session: bool,
    source: str,
    pilot: bool,
    robot: Robot,
    reason: str | None = None,
) -> tuple[storage.SessionWriter, Design, bool, int]:
    """The session to run: the unfinished one reopened (`resume`, refused when it was run
    under another protocol or seed), or a new one (refused as `refuse_start` says; the
    unfinished sessions `--new-session` replaces marked aborted). Returns its writer, its
    design, whether it was resumed, and how many answers it already holds."""
    pending = unfinished(participant_dir, kind)
    pid = participant_dir.name
    check_blocks(protocol, pid)
    if resume and new_session:
        raise OptoError("--resume and --new-session exclude each other", hint="Choose one.")
    if resume:
        if not pending:
            what = "session" if kind == "full" else "evaluation"
            raise OptoError(
                f"participant {pid} has no unfinished {what} to resume in {participant_dir.parent}",
                hint=f"Start one: {resume_hint(participant_dir, kind).removesuffix(' --resume')}",
            )
        info = pending[-1]
        meta = info.meta
        if meta.get("protocol", {}).get("sha256") != protocol.sha256:
            raise OptoError(
                f"session {info.path} was run under a different protocol "
                f"({meta.get('protocol', {}).get('path')}, sha256 "
                f"{str(meta.get('protocol', {}).get('sha256'))[:12]}); this one is "
                f"{protocol.path} (sha256 {protocol.sha256[:12]})",
                hint="Resume it with the same protocol file (--protocol FILE).",
            )
        if seed is not None and seed != meta.get("seed"):
            raise OptoError(
                f"session {info.path} was run with --seed {meta.get('seed')}, not {seed}",
                hint="Resume with the same seed, or leave --seed out.",
            )
        record.check_files(info.path, meta)  # before anything is reopened for writing
        record.check_handovers(info.path)
        writer = storage.SessionWriter.reopen(info.path, tuple(protocol.parameters))
        try:
            record.check_replay(info.path, protocol, read_records(writer), design_of(meta))
        except OptoError:
            writer.close()
            raise
        sources = list(
            meta.get("answer_sources") or ([meta["answers"]] if meta.get("answers") else [])
        )
        changes: dict[str, Any] = {}
        if source not in sources:
            changes["answer_sources"] = [*sources, source]
        if meta.get("answers") is None:
            changes["answers"] = source
        if pilot and not meta.get("pilot"):
            changes["pilot"] = True
        if changes:
            writer.update(**changes)
        design = design_of(meta)
        skip = (
            len(storage.read_records(info.path, Choice))
            + len(storage.read_records(info.path, Evaluation))
            + sum(1 for row in storage.read_records(info.path, Event) if row.answer)
        )
        return writer, design, True, skip
    pending = refuse_start(protocol, participant_dir, kind, new_session)
    before = [i.session for i in storage.sessions(participant_dir)] if new_session else []
    for info in pending:
        old = storage.SessionWriter.reopen(info.path)
        old.append(EVENTS_TABLE, event_row("abort", detail="a new session was started"))
        old.update(status="aborted")
        old.close()
    tuned: dict[str, Any] = {}
    source_session = None
    if kind == "evaluation" and protocol.blocks is not None:  # each object's tuned values
        origin, by_object = latest_tunings(protocol, participant_dir)
        tuned = {o: {n: fmt(v) for n, v in values.items()} for o, values in by_object.items()}
        source_session = origin.session
    elif kind == "evaluation":
        origin, values = latest_tuning(protocol, participant_dir)
        tuned = {name: fmt(value) for name, value in values.items()}
        source_session = origin.session
    seed = seed if seed is not None else secrets.randbelow(2**31)
    meta = {
        "participant": pid,
        "kind": kind,
        "protocol": storage.protocol_record(protocol),
        "reading": protocol.reading,
        "opto_version": __version__,
        "seed": seed,
        "answers": source,
        "answer_sources": [source],
        "pilot": pilot,
        "robot": robot.name,
        "robot_backend": robot.backend,
        "phase": None,
        "tuned": tuned,
        "source_session": source_session,
    }
    if new_session and before:  # asked for: why, beside the sessions it follows
        meta["new_session"] = {"after": before, "reason": reason or ""}
    if protocol.blocks is not None:  # this participant's order, kept for every resume
        meta["objects"] = list(block_order(protocol, pid))
    if protocol.groups:  # what `opto sessions` counts once per answer, without the protocol
        meta["groups"] = {name: list(g.group) for name, g in protocol.groups.items()}
    writer = storage.SessionWriter.create(
        participant_dir, meta, tuple(protocol.parameters), protocol.blocks is not None
    )
    return writer, design_of(writer.meta), False, 0


def check_blocks(protocol: Protocol, participant: str) -> None:
    """A protocol with objects runs for a participant it can order (`[blocks] order`)."""
    if protocol.blocks is None:
        return
    block_order(protocol, participant)


def block_order(protocol: Protocol, participant: str) -> tuple[str, ...]:
    """The objects of the protocol's blocks in this participant's order (`[blocks] order`)."""
    assert protocol.blocks is not None
    try:
        return protocol.blocks.for_participant(participant)
    except ValueError as exc:
        raise OptoError(
            f"{exc} ({protocol.path}: blocks.order = {protocol.blocks.order!r})",
            hint='Give the participant an id such as P07, or set blocks.order = "fixed".',
        ) from None
