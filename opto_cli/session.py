"""The study session: practice, tuning, practice, evaluation, as one crash-safe runner.

`run_session` is the imperative shell around `opto_cli.plan`: it asks the plan what to do
next, does it (a handover on the robot, a question to whoever answers), writes the row through
`opto_cli.storage`, and asks again. Everything the plan needs is on disk after every step, so a
paused or killed session resumes where it stopped.
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
import os
import secrets
import signal
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from types import FrameType
from typing import Any

import opto_cli
from opto_cli import __version__, participant, storage
from opto_cli.answers import GATE_PROMPT, NO_PREFERENCE, Answer, Answers, SimulatedAnswers
from opto_cli.decimals import fmt, parse
from opto_cli.display import Display, Progress, QuietDisplay, SessionStart, shown
from opto_cli.errors import OptoError
from opto_cli.limits import TEXT_CHARS, cut
from opto_cli.plan import (
    AskOwn,
    AskPair,
    Design,
    Finished,
    Records,
    RunHandover,
    WriteTuned,
    effective_choices,
    next_step,
    phase_of,
    standing_rows,
    tuned_values,
)
from opto_cli.protocol import Protocol, default_protocol_path, to_params
from opto_cli.robot import (
    RejectedReplyError,
    Robot,
    RobotConnectionError,
    open_robot,
    run_handover,
)
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.robot.wire import check_ranges
from opto_cli.shell import opto_command
from opto_cli.vocab import (
    ACTIVITIES,
    CHOICES,
    EVALUATION,
    EVENTS_TABLE,
    HANDOVERS,
    PARAMETERS,
    RECORD_NAMES,
    RECOVERABLE_FAILURES,
    SAFETY_STOPS,
    SCHEMAS,
    TUNED,
)

ROBOT_NAME = "Sawyer (simulated, pybullet)"


class Interrupted(Exception):  # noqa: N818 - it is not an error
    """SIGTERM or SIGHUP: pause the session cleanly, as Ctrl-C does."""


@dataclass
class Outcome:
    """How a run ended."""

    info: storage.SessionInfo
    status: str
    resumed: bool
    values: dict[str, Decimal] = field(default_factory=dict)
    message: str = ""


def derive_seed(seed: int, key: str) -> int:
    """A 31-bit seed for one handover or question, from the session's seed and its identity."""
    return int(hashlib.sha256(f"{seed}/{key}".encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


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
        rows = storage.read_rows(info.path, TUNED)
        tuned = {row["parameter"]: parse(row["value"]) for row in rows}
        if all(name in tuned for name in protocol.order):
            return info, tuned
    raise OptoError(
        f"participant {participant_dir.name} has no session with a completed tuning in "
        f"{participant_dir.parent}",
        hint=f"Run the study first: opto run --participant {participant_dir.name}",
    )


def run_session(
    protocol: Protocol,
    data_dir: Path,
    participant_id: str,
    answers: Callable[[int], Answers],
    *,
    display: Display | None = None,
    seed: int | None = None,
    resume: bool = False,
    new_session: bool = False,
    gui: bool = False,
    kind: str = "full",
    person: participant.SimulatedParticipant | None = None,
    robot_factory: Callable[..., Robot] | None = None,
    pilot: bool = False,
    info: Mapping[str, str] | None = None,
    reason: str | None = None,
    robot_clear: bool = False,
) -> Outcome:
    """Run (or resume) one session; `answers(skip)` builds the answer source.

    A session paused by a safety stop resumes only with `robot_clear` (the experimenter has
    confirmed the robot is clear and safe to move): otherwise OptoError, before the robot opens.

    `skip` is how many answers the session already holds, so a scripted run resumed with the
    same file reads on from the first answer not yet recorded. A `pilot` session (and every
    session a simulated participant answers) is marked so in session.json: analysis leaves it
    out unless asked.
    """
    participant_dir = storage.participant_folder(data_dir, participant_id)
    if kind == "evaluation" and not participant_dir.is_dir():
        raise unknown_participant(data_dir, participant_id)
    display = display or QuietDisplay()
    first = answers(0)  # a bad answers file is refused before any session folder is made
    pilot = pilot or first.source == "simulated"
    if resume and not robot_clear:
        check_robot_clear(participant_dir, kind)
    # so is a robot that cannot run the protocol's poses (or has no window to open)
    robot: Robot = (robot_factory or open_robot)(protocol.robot, gui=gui)
    try:
        check_workspace(protocol, robot)
        with storage.ParticipantLock(participant_dir) as lock:
            if lock.stale:
                display.note(lock.stale)
            writer, design, resumed, skip = _open(
                protocol,
                participant_dir,
                kind,
                seed,
                resume,
                new_session,
                first.source,
                pilot,
                robot,
                reason,
            )
            if info:  # given with --resume too: recorded, what it replaces said and kept
                for line in _record_info(protocol, participant_dir, writer, info):
                    display.note(line)
            source = answers(skip)
            person = person or (
                source.person
                if isinstance(source, SimulatedAnswers)
                else participant.draw(protocol, design.seed)
            )
            with stop_signals() as guard:
                runner = _Runner(protocol, writer, design, source, display, person, robot)
                runner.robot_clear = robot_clear
                runner.gui = gui
                runner.guard = guard
                try:
                    guard.armed = True
                    return runner.run(resumed)
                finally:
                    guard.hold()  # whatever ended the run, the files are closed whole
                    runner.close()
    finally:
        robot.close()


def robot_stop(participant_dir: Path, kind: str) -> dict[str, Any] | None:
    """The safety stop the participant's unfinished session paused on, if it did."""
    pending = unfinished(participant_dir, kind) if participant_dir.is_dir() else []
    stop = pending[-1].meta.get("robot_stop") if pending else None
    return stop if isinstance(stop, dict) else None


def stop_text(stop: Mapping[str, Any]) -> str:
    detail = f" ({stop['detail']})" if stop.get("detail") else ""
    return f"{stop.get('code')} at handover {stop.get('handover')}{detail}"


def check_robot_clear(participant_dir: Path, kind: str) -> None:
    """OptoError when the session to resume paused on a safety stop (nothing is confirmed)."""
    stop = robot_stop(participant_dir, kind)
    if stop is not None:
        raise OptoError(
            f"the session paused on a safety stop: {stop_text(stop)}; the experimenter must "
            "confirm that the robot is clear and safe to move before it moves again",
            hint="At a terminal --resume asks; a script passes --robot-clear.",
        )


def check_workspace(protocol: Protocol, robot: Robot) -> None:
    """OptoError, before anything is recorded, when the robot's stated workspace lacks part of
    the protocol's ranges (a robot narrower than the study, or one that caps a parameter)."""
    ranges = (getattr(robot, "workspace_reply", None) or {}).get("ranges")
    if not isinstance(ranges, dict):
        return
    wanted = {name: (float(p.minimum), float(p.maximum)) for name, p in protocol.parameters.items()}
    problems = check_ranges(ranges, wanted)
    if problems:
        raise OptoError(
            f"the robot {getattr(robot, 'name', '')} cannot run this protocol: "
            + "; ".join(problems),
            hint="Narrow the protocol file's ranges to the robot's, or use a robot "
            "that covers them (opto robot check names what it lacks).",
        )


def run_simulated(
    protocol: Protocol,
    data_dir: Path,
    participant_id: str,
    seed: int,
    robot_factory: Callable[..., Robot] | None = None,
) -> storage.SessionInfo:
    """The whole protocol for one simulated participant, quietly (resumes an unfinished one).

    `robot_factory` (default: a new simulated robot) lets a cohort's worker lend the robot it
    keeps for every session it runs (`cohort.kept_robot`)."""
    person = participant.draw(protocol, seed)
    pending = unfinished(data_dir / participant_id, "full")
    outcome = run_session(
        protocol,
        data_dir,
        participant_id,
        lambda skip: SimulatedAnswers(person),
        seed=seed,
        resume=bool(pending),
        robot_factory=robot_factory,
    )
    if outcome.status != "complete":
        raise OptoError(f"simulated session {outcome.info.path} ended {outcome.status}")
    return outcome.info


def _record_info(
    protocol: Protocol,
    participant_dir: Path,
    writer: storage.SessionWriter,
    info: Mapping[str, str],
) -> list[str]:
    """Session information: per-participant fields to participant.json, the rest to the
    session's own session.json (`info`). Returns a line for each value that replaces another.

    The history is kept in session.json: `participant_info` holds what this session was
    given for the participant, `info_replaced` each earlier value it replaced (key: the old
    value, and for a participant's field the session that holds it, when one does). So a
    participant's age given at S1 and again, differently, at S2 keeps both, S2 saying which
    it replaced; participant.json holds the latest, as analysis reads it.
    """
    scope = {f.name: f.scope for f in protocol.info}
    per_participant = {k: v for k, v in info.items() if scope.get(k) == "participant"}
    per_session = {k: v for k, v in info.items() if scope.get(k) == "session"}
    known = storage.participant_info(participant_dir)
    replaced: dict[str, str] = dict(writer.meta.get("info_replaced") or {})
    lines = []
    for key, value in per_participant.items():
        if key in known and known[key] != value:
            replaced[key] = known[key]
            lines.append(
                f"{key}: {value} replaces {known[key]}, recorded for {participant_dir.name} "
                f"before; both are kept ({writer.meta['session']}'s session.json names the old one)"
            )
    session_info: dict[str, str] = dict(writer.meta.get("info") or {})
    for key, value in per_session.items():
        if key in session_info and session_info[key] != value:
            replaced[f"session.{key}"] = session_info[key]
            lines.append(
                f"{key}: {value} replaces {session_info[key]} for this session "
                "(session.json keeps the old one)"
            )
    if per_participant:
        storage.update_participant_info(participant_dir, per_participant)
        given = {**(writer.meta.get("participant_info") or {}), **per_participant}
        writer.update(participant_info=given)
    if per_session:
        writer.update(info={**session_info, **per_session})
    if replaced:
        writer.update(info_replaced=replaced)
    return lines


def check_info(protocol: Protocol, given: Mapping[str, str]) -> dict[str, str]:
    """`--info key=value` pairs checked against the protocol's fields (OptoError otherwise)."""
    fields = {f.name: f for f in protocol.info}
    out = {}
    for key, value in given.items():
        field = fields.get(key)
        if field is None:
            raise OptoError(
                f"--info {key}: the protocol asks no such information",
                hint=f"Its fields: {', '.join(fields) or 'none'}.",
            )
        try:
            out[key] = field.check(value)
        except ValueError as exc:
            raise OptoError(f"--info {exc}") from None
    return out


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
    if kind == "evaluation" and not participant_dir.is_dir():
        raise unknown_participant(data_dir, participant_id)
    if not resume:
        refuse_start(protocol, participant_dir, kind, new_session)


def _open(
    protocol: Protocol,
    participant_dir: Path,
    kind: str,
    seed: int | None,
    resume: bool,
    new_session: bool,
    source: str,
    pilot: bool,
    robot: Robot | None = None,
    reason: str | None = None,
) -> tuple[storage.SessionWriter, Design, bool, int]:
    pending = unfinished(participant_dir, kind)
    pid = participant_dir.name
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
        writer = storage.SessionWriter.reopen(info.path)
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
        design = _design(meta)
        skip = sum(
            len(storage.read_rows(info.path, table)) for table in (CHOICES, EVALUATION)
        ) + sum(1 for row in storage.read_rows(info.path, EVENTS_TABLE) if row["answer"])
        return writer, design, True, skip
    pending = refuse_start(protocol, participant_dir, kind, new_session)
    before = [i.session for i in storage.sessions(participant_dir)] if new_session else []
    for info in pending:
        old = storage.SessionWriter.reopen(info.path)
        old.append(EVENTS_TABLE, _event("abort", detail="a new session was started"))
        old.update(status="aborted")
        old.close()
    tuned: dict[str, Decimal] = {}
    source_session = None
    if kind == "evaluation":
        origin, tuned = latest_tuning(protocol, participant_dir)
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
        "robot": getattr(robot, "name", ROBOT_NAME),
        "robot_backend": getattr(robot, "backend", "simulated"),
        "phase": None,
        "tuned": {name: fmt(value) for name, value in tuned.items()},
        "source_session": source_session,
    }
    if new_session and before:  # asked for: why, beside the sessions it follows
        meta["new_session"] = {"after": before, "reason": reason or ""}
    writer = storage.SessionWriter.create(participant_dir, meta)
    return writer, _design(writer.meta), False, 0


PHASE_TITLES = {
    "practice_before": "Practice before tuning",
    "tuning": "Tuning",
    "practice_after": "Practice at the tuned values",
    "evaluation": "Evaluation",
}


def _shown(records: Records, name: str) -> bool:
    """Whether a pair of this parameter has been shown (its first comparison is in progress)."""
    return any(row["phase"] == "tuning" and row["parameter"] == name for row in records.handovers)


def _design(meta: Mapping[str, Any]) -> Design:
    return Design(
        seed=int(meta["seed"]),
        kind=str(meta.get("kind", "full")),
        tuned={name: parse(value) for name, value in (meta.get("tuned") or {}).items()},
    )


def _event(event: str, **fields: Any) -> dict[str, Any]:
    row: dict[str, Any] = {key: "" for key in SCHEMAS[EVENTS_TABLE]}
    row.update(fields)
    row["event"] = event
    row["at"] = storage.now()
    return row


class _Runner:
    def __init__(
        self,
        protocol: Protocol,
        writer: storage.SessionWriter,
        design: Design,
        answers: Answers,
        display: Display,
        person: participant.SimulatedParticipant,
        robot: Robot,
    ) -> None:
        self.protocol = protocol
        self.writer = writer
        self.design = design
        self.answers = answers
        self.display = display
        self.person = person
        self.robot = robot
        self._pause_cause = "paused at the prompt"
        self.robot_clear = False
        self._measured = True  # the robot measures speed, force and position (`runs`)
        path = writer.path
        self.records = Records(
            **{
                RECORD_NAMES[table]: storage.read_rows(path, table)
                for table in (HANDOVERS, CHOICES, TUNED, EVALUATION, EVENTS_TABLE)
            }
        )
        # A simulated participant's session clock also runs through the reset between handovers
        # and their answers (nothing moves: added, not stepped; participant.py).
        self._simulated = isinstance(answers, SimulatedAnswers)
        self._reset = person.reset_time if self._simulated else 0.0
        self.sim_clock = (
            sum(float(row["duration"]) + self._reset for row in self.records.handovers)
            + sum(
                self._answer_time(row) for row in [*self.records.choices, *self.records.evaluation]
            )
            + self._script_time()
        )
        self.gui = False
        self._started = time.monotonic()
        self._done_at_start = len(self.records.handovers)
        self._ranges: dict[str, tuple[int, int]] = {}  # Protocol.comparison_range, per parameter
        self._earlier = float(writer.meta.get("elapsed") or 0.0)
        """Wall-clock seconds of earlier runs of this session (pauses between runs left out)."""
        self._gated: tuple[str, str | None] | None = None
        self.guard = StopSignals()  # run_session installs the real one
        on_note = getattr(answers, "on_note", False)
        if on_note is None:  # the keyboard takes notes at any prompt
            answers.on_note = self._note  # type: ignore[attr-defined]

    # -- the loop -------------------------------------------------------------------------------

    def run(self, resumed: bool) -> Outcome:
        meta = self.writer.meta
        self._write(
            EVENTS_TABLE, _event("resume" if resumed else "start", detail=self.answers.source)
        )
        self._log_missing_failure()
        self.display.start(
            SessionStart(
                version=__version__,
                participant=str(meta["participant"]),
                session=str(meta["session"]),
                resumed=resumed,
                protocol=self.protocol.name,
                answers=self.answers.source,
                seed=int(meta["seed"]),
                source_session=meta.get("source_session"),
                pilot=bool(meta.get("pilot")),
                view="window" if self.gui else "none",
            )
        )
        if resumed:
            self._show_last_choice()
            self._show_pair_again()
        phase = None if resumed else meta.get("phase")
        try:
            self._record_run(resumed)
            while True:
                step = next_step(self.protocol, self.records, self.design)
                if phase_of(step) != phase:
                    phase = phase_of(step)
                    self.writer.update(phase=phase)
                    self.display.phase(phase, self.protocol)
                if isinstance(step, Finished):
                    return self._finish()
                if not self._gate(step):
                    return self._pause(self._pause_cause)
                if isinstance(step, RunHandover):
                    self._handover(step)
                elif isinstance(step, WriteTuned):
                    self._tuned(step)
                elif isinstance(step, AskPair):
                    if not self._ask_pair(step):
                        return self._pause(self._pause_cause)
                elif isinstance(step, AskOwn) and not self._ask_own(step):
                    return self._pause(self._pause_cause)
        except KeyboardInterrupt:
            return self._pause("interrupted: Ctrl-C")
        except Interrupted as exc:
            return self._pause(f"interrupted: {exc} from another process")
        except _RobotPauseError as exc:  # the handover is recorded: --resume shows the pair again
            self.display.note(str(exc))
            return self._pause(str(exc))
        except RobotConnectionError as exc:  # the handover in flight is re-run on --resume
            self.display.note("the robot connection was lost")
            return self._pause(f"the robot connection was lost: {exc}")
        except BrokenPipeError:
            self._pause_quietly("the terminal's output was closed")
            raise
        except OptoError:
            self._pause_quietly("stopped by an error")
            raise
        except BaseException:
            self._pause_quietly("stopped by an internal error")
            raise

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.writer.update(elapsed=round(self._elapsed(), 1))
        self.writer.close()

    # -- gates, notes, progress ----------------------------------------------------------------

    def _gate(self, step: Any) -> bool:
        """Before each phase and each tuned parameter: what to read aloud, and wait for Enter.

        Only the keyboard waits; a scripted or simulated run goes on (no line of a file is used).
        """
        phase = phase_of(step)
        parameter = None
        if phase == "tuning" and isinstance(step, RunHandover | AskPair):
            parameter = step.key.parameter if isinstance(step, RunHandover) else step.parameter
        where = (phase, parameter)
        if where == self._gated or phase in ("done", None):
            return True
        first_of_phase = self._gated is None or self._gated[0] != phase
        self._gated = where
        texts = []
        title = PHASE_TITLES.get(phase, phase)
        if first_of_phase:
            self.display.choice("none yet")
        seen = self.records.handovers
        if first_of_phase and self.protocol.scripts.get(phase):
            texts.append(self.protocol.scripts[phase])
            if not any(row["phase"] == phase for row in seen):
                self.sim_clock += self._read_aloud(self.protocol.scripts[phase])
        if parameter is not None:
            p = self.protocol.parameters[parameter]
            title = f"{p.label} ({parameter}, {p.describe()})"
            texts.append(self._say(parameter))
            if not any(r["phase"] == "tuning" and r["parameter"] == parameter for r in seen):
                self.sim_clock += self._read_aloud(self._say(parameter))
            self.display.choice("none yet")
            self._show_last_choice(parameter)
        if not texts:
            return True
        self.display.gate(title, " ".join(texts))
        answer = self.answers.gate(GATE_PROMPT) if hasattr(self.answers, "gate") else None
        if answer is None:
            return True
        self._write(
            EVENTS_TABLE, _event("pause", phase=phase, parameter=parameter, detail=answer.cause)
        )
        self._pause_cause = answer.cause or "paused at the prompt"
        return False

    def _say(self, parameter: str) -> str:
        return f"We are now tuning {self.protocol.parameters[parameter].say}."

    def _read_aloud(self, text: str) -> float:
        """Seconds the experimenter takes to read `text` aloud, on a simulated session's clock
        (`participant.session.speaking_rate`; 0 for anyone else)."""
        rate = self.person.speaking_rate if self._simulated else 0.0
        return 60.0 * len(text.split()) / rate if rate > 0 else 0.0

    def _script_time(self) -> float:
        """The read-aloud time of every gate the recorded handovers have passed (a gate adds
        its own only before its phase's or parameter's first handover: as resumed)."""
        seen = self.records.handovers
        phases = dict.fromkeys(row["phase"] for row in seen)
        tuned = dict.fromkeys(row["parameter"] for row in seen if row["phase"] == "tuning")
        scripts = self.protocol.scripts
        return sum(self._read_aloud(scripts.get(phase, "")) for phase in phases) + sum(
            self._read_aloud(self._say(name)) for name in tuned if name in self.protocol.parameters
        )

    def _note(self, text: str) -> None:
        """A timestamped note from the experimenter (`n` at a prompt): not an answer; at most
        `limits.TEXT_CHARS` characters are kept, and the screen says so."""
        text = " ".join(text.split())
        if len(text) > TEXT_CHARS:
            self.display.note(
                f"The note has {len(text):,} characters: it is cut to {TEXT_CHARS:,}."
            )
            text = cut(text)
        last = self.records.events[-1] if self.records.events else {}
        self._write(
            EVENTS_TABLE,
            _event(
                "note",
                phase=self.writer.meta.get("phase") or "",
                parameter=last.get("parameter", "") if last else "",
                detail=text,
            ),
        )

    def _show_pair_again(self) -> None:
        """Resumed at a pair's question: a participant back from a break feels the pair once
        more before answering (a `repeat` event with no answer, so a scripted resume still
        reads on from its next line). Only at the keyboard: a file's or a simulated
        participant's answers do not forget."""
        if self.answers.source != "keyboard":
            return
        step = next_step(self.protocol, self.records, self.design)
        where: dict[str, Any]
        if isinstance(step, AskPair):
            where = {"phase": "tuning", "parameter": step.parameter, "comparison": step.comparison}
        elif isinstance(step, AskOwn):
            where = {"phase": "evaluation", "parameter": step.trial.parameter}
            where["trial"] = step.trial.number
        else:
            return
        self._write(EVENTS_TABLE, _event("repeat", detail="shown again after the resume", **where))
        self.display.note("Resumed at the question: showing the pair again before asking.")

    def _show_last_choice(self, parameter: str | None = None) -> None:
        """After a resume (or at a parameter's start), the last standing choice, if any."""
        phase = self.writer.meta.get("phase")
        if phase == "evaluation" and self.records.evaluation:
            row = self.records.evaluation[-1]
            self.display.choice(f"handover {row['answer']} (trial {row['trial']})")
            return
        name = parameter or (
            self.records.choices[-1]["parameter"] if self.records.choices else None
        )
        if name is None:
            return
        standing = standing_rows(self.records.choices, name)
        if standing and not any(row["parameter"] == name for row in self.records.tuned):
            row = standing[-1]
            self.display.choice(
                f"{row['choice']} ({shown(name, parse(row['chosen']), self.protocol)})"
                if row["chosen"]
                else NO_PREFERENCE
            )

    def _elapsed(self) -> float:
        return self._earlier + time.monotonic() - self._started

    def _progress(self) -> Progress:
        done = len(self.records.handovers)
        low, high = self._remaining()
        elapsed = self._elapsed()
        this_run = done - self._done_at_start
        left = None
        if this_run > 0:
            pace = (time.monotonic() - self._started) / this_run
            left = pace * (low + high) / 2
        return Progress(done, done + low, done + high, elapsed, left)

    def _remaining(self) -> tuple[int, int]:
        """The fewest and the most handovers still to run after the question being asked."""
        p, records = self.protocol, self.records
        if self.design.kind == "full":
            ran = {
                phase: sum(1 for row in records.handovers if row["phase"] == phase)
                for phase in ("practice_before", "practice_after")
            }
            practice = max(p.practice_before - ran["practice_before"], 0) + max(
                p.practice_after - ran["practice_after"], 0
            )
            low = high = practice
            for name in p.order:
                if any(row["parameter"] == name for row in records.tuned):
                    continue
                if name not in self._ranges:  # walks every answer path: once a session
                    self._ranges[name] = p.comparison_range(name)
                lo, hi = self._ranges[name]
                made = len(effective_choices(records.choices, name))
                asked = made + 1 if made or _shown(records, name) else made
                low += 2 * max(lo - asked, 0)
                high += 2 * max(hi - asked, 0)
        else:
            low = high = 0
        trials = len(p.evaluation.trials)
        answered = len({row["trial"] for row in records.evaluation})
        in_flight = sum(
            1
            for row in records.handovers
            if row["phase"] == "evaluation" and row["trial"] == str(answered + 1)
        )
        left = 2 * (trials - answered) - min(in_flight, 2)
        return low + left, high + left

    # -- steps ----------------------------------------------------------------------------------

    def _handover(self, step: RunHandover) -> None:
        key = step.key.text()
        self.display.handover(step, self.protocol)
        timing = self.person.person_timing(step.values, key)
        started_at = storage.now()
        session = self.writer.path
        request = HandoverRequest(
            to_params(step.values),
            timing,
            derive_seed(self.design.seed, key),
            f"{session.parent.name}/{session.name}/{key}",  # robot protocol 2: never run twice
        )
        rejected: RejectedReplyError | None = None
        try:
            result: HandoverResult = run_handover(self.robot, request)
        except RejectedReplyError as exc:  # it may have moved: recorded, never a success
            rejected = exc
            result = _rejected(request)
        if (
            self._simulated and rejected is None
        ):  # the simulated participant's fumbles and the robot's faults
            result = self.person.outcome(result, key)
        number = len(self.records.handovers) + 1
        activities = [
            {
                "handover": number,
                "agent": i.agent,
                "activity": i.activity,
                "start": i.start,
                "end": i.end,
            }
            for i in result.timeline
        ]
        self.writer.append_many(ACTIVITIES, activities)
        active = {"robot": 0.0, "person": 0.0}
        for i in result.timeline:
            if i.activity != "wait":
                active[i.agent] += i.end - i.start
        k = step.key
        row = {
            "handover": number,
            "phase": k.phase,
            "parameter": k.parameter,
            "comparison": k.comparison,
            "trial": k.trial,
            "slot": k.slot,
            "attempt": k.attempt,
            **{name: fmt(step.values[name]) for name in PARAMETERS},
            "success": result.success,
            "failure": result.failure,
            "duration": result.duration,
            "sim_start": self.sim_clock,
            # not measured (a manual robot, a server without `measured`) or rejected: empty
            # cells, never the values set (data/README.md)
            **{
                name: value if self._measured and rejected is None else None
                for name, value in (
                    ("peak_speed", result.peak_speed),
                    ("release_force", result.release_force),
                    ("reached_x", result.reached[0]),
                    ("reached_y", result.reached[1]),
                    ("reached_z", result.reached[2]),
                )
            },
            "robot_active": active["robot"],
            "person_active": active["person"],
            "started_at": started_at,
        }
        self._write(HANDOVERS, row)
        self.sim_clock += float(storage.fmt_float(result.duration)) + self._reset  # as resumed
        self.display.handover_done(step, result)
        if not result.success:
            note = str(getattr(result, "note", "") or result.detail or "")
            if rejected is not None:
                note = rejected.message
            self._log_failure(self.records.handovers[-1], note)
            if k.phase in ("tuning", "evaluation"):
                why = "" if step.blind else f" ({result.failure})"  # blind: the summary says
                self.display.note(f"The handover failed{why}: the pair is shown again.")
            self._robot_rules(number, result, rejected)

    def _robot_rules(
        self, number: int, result: HandoverResult, rejected: RejectedReplyError | None
    ) -> None:
        """Pause after a failed handover that says the robot is not fit to go on (docs/
        robot-protocol.md): a safety stop, a rejected result, a stopped or unknown handover,
        or `pause_after_failures` recoverable failures in a row (not with a simulated
        participant: no one is at the robot)."""
        if rejected is not None:
            raise _RobotPauseError(f"the robot's result was rejected: {rejected.message}")
        if result.failure in SAFETY_STOPS:
            stop = {
                "code": result.failure,
                "detail": result.detail or str(getattr(result, "note", "") or ""),
                "handover": number,
                "at": storage.now(),
            }
            self.writer.update(robot_stop=stop)
            raise _RobotPauseError(
                f"safety stop: {stop_text(stop)}; confirm the robot is clear before --resume"
            )
        if result.failure not in RECOVERABLE_FAILURES:  # cancelled, unknown
            detail = f" ({result.detail})" if result.detail else ""
            raise _RobotPauseError(
                f"the robot reported handover {number} {result.failure}{detail}: the arm may "
                "have moved"
            )
        limit = int(self.protocol.robot.pause_after_failures)
        if self._simulated or limit <= 0:
            return
        rows = self.records.handovers[self._done_at_start :]
        in_a_row = 0
        for row in reversed(rows):
            if row["success"] == "true":
                break
            in_a_row += 1
        if in_a_row >= limit:
            raise _RobotPauseError(
                f"{in_a_row} handovers failed in a row (the last: {result.failure}): check the "
                "robot and the object"
            )

    def _record_run(self, resumed: bool) -> None:
        """session.json `runs`: this run's robot (every run, resumes included), and the
        experimenter's confirmation when the session paused on a safety stop."""
        meta = self.writer.meta
        stop = meta.get("robot_stop")
        if resumed and self.robot_clear and isinstance(stop, dict):
            self._write(
                EVENTS_TABLE,
                _event(
                    "robot_clear",
                    detail=f"the experimenter confirmed the robot is clear after {stop_text(stop)}",
                ),
            )
            self.writer.update(robot_stop=None)
        describe = getattr(self.robot, "provenance", None)
        robot = describe() if callable(describe) else simulated_provenance(self.robot)
        self._measured = bool(robot.get("measured", True))
        runs = [*(meta.get("runs") or []), {"started_at": storage.now(), **robot}]
        self.writer.update(runs=runs)
        if robot.get("backend") != "simulated":  # a lab's robot: which one ran, in events.csv
            said = [
                f"{k} {robot[k]}"
                for k in ("address", "protocol", "firmware", "adapter", "values")
                if robot.get(k)
            ]
            said.append("measured" if self._measured else "not measured")
            self._write(
                EVENTS_TABLE, _event("robot", detail=f"{robot.get('robot')}: " + ", ".join(said))
            )

    def _log_failure(self, row: Mapping[str, str], note: str = "") -> None:
        """events.csv's `failed` row for a failed handover's row (once: see `run`)."""
        repeat = row["phase"] in ("tuning", "evaluation")
        self._write(
            EVENTS_TABLE,
            _event(
                "failed",
                phase=row["phase"],
                parameter=row["parameter"],
                comparison=row["comparison"],
                trial=row["trial"],
                detail=f"handover {row['handover']}: {row['failure']}"
                + (f" ({note})" if note else "")
                + ("; the pair is shown again" if repeat else ""),
            ),
        )

    def _log_missing_failure(self) -> None:
        """A run killed between a failed handover's row and its event: write the event now."""
        rows = self.records.handovers
        if not rows or rows[-1]["success"] != "false":
            return
        prefix = f"handover {rows[-1]['handover']}: "
        if not any(
            e["event"] == "failed" and e["detail"].startswith(prefix) for e in self.records.events
        ):
            self._log_failure(rows[-1])

    def _tuned(self, step: WriteTuned) -> None:
        name, state = step.parameter, step.state
        handovers = [
            row
            for row in self.records.handovers
            if row["phase"] == "tuning" and row["parameter"] == name
        ]
        answered = [
            float(row["response_time"])
            for row in self.records.choices
            if row["parameter"] == name and row["response_time"]
        ]
        seconds = sum(float(row["duration"]) + self._reset for row in handovers) + sum(answered)
        self._write(
            TUNED,
            {
                "parameter": name,
                "value": fmt(state.result),
                "comparisons": state.comparisons,
                "stop_reason": state.stop_reason,
                "reading": state.spec.reading,
                "handovers": len(handovers),
                "seconds": seconds,
            },
        )
        self.display.tuned(name, state.result, state.comparisons, str(state.stop_reason))

    def _ask_pair(self, step: AskPair) -> bool:
        self._note_gave_up("tuning", step.parameter, step.comparison, None)
        self.display.ask_pair(step, self.protocol, self._progress())
        answer = self.answers.pair(step)
        if answer.text in ("0", "1", "2"):
            choice = int(answer.text)
            self._write(
                CHOICES,
                self._choice_row(
                    step.parameter,
                    step.comparison,
                    "choose",
                    step.option_1,
                    step.option_2,
                    choice,
                    step.shown,
                    answer,
                ),
            )
            if choice == 0:
                self.display.choice(NO_PREFERENCE)
            else:
                chosen = step.option_1 if choice == 1 else step.option_2
                self.display.choice(f"{choice} ({shown(step.parameter, chosen, self.protocol)})")
            return True
        if answer.text == "u":
            return self._undo(step, answer)
        return self._repeat_or_pause(
            answer, phase="tuning", parameter=step.parameter, comparison=step.comparison
        )

    def _undo(self, step: AskPair, answer: Answer) -> bool:
        name = step.parameter
        if not standing_rows(self.records.choices, name):
            self._ignored(answer, "nothing to undo", phase="tuning", parameter=name)
            self.display.note(
                "Nothing to undo for this parameter: the earlier parameters are settled."
            )
            return True
        target = standing_rows(self.records.choices, name)[-1]
        self._write(
            CHOICES,
            self._choice_row(
                name,
                int(target["comparison"]),
                "undo",
                parse(target["option_1"]),
                parse(target["option_2"]),
                int(target["choice"]),
                int(target["shown"]),
                answer,
            ),
        )
        self.display.note(
            f"Undid choice {target['choice']} on comparison {target['comparison']}: "
            "that pair is asked again."
        )
        self.display.choice("none for this parameter")  # unless an earlier one stands:
        self._show_last_choice(name)
        return True

    def _ask_own(self, step: AskOwn) -> bool:
        trial = step.trial
        self._note_gave_up("evaluation", trial.parameter, None, trial.number)
        self.display.ask_own(step, self.protocol, self._progress())
        answer = self.answers.own(step)
        if answer.text in ("1", "2"):
            confirm = getattr(self.answers, "confirm", None)
            verdict = confirm(answer.text, trial.number) if confirm is not None else "ok"
            if verdict == "undo":  # taken back before it counted: on record, never in the table
                self._write(
                    EVENTS_TABLE,
                    _event(
                        "undo",
                        phase="evaluation",
                        parameter=trial.parameter,
                        trial=trial.number,
                        detail=f"answer {answer.text} taken back before the next trial",
                    ),
                )
                self.display.note(f"Undid the answer to trial {trial.number}: it is asked again.")
                self.display.choice("none yet")  # unless an earlier trial's answer stands:
                self._show_last_choice()
                return True
            p = self.protocol.parameters[trial.parameter]
            offset = (trial.moved_value - trial.tuned_value) / p.step
            self._write(
                EVALUATION,
                {
                    "trial": trial.number,
                    "parameter": trial.parameter,
                    "offset_steps": fmt(offset),
                    "tuned_value": fmt(trial.tuned_value),
                    "moved_value": fmt(trial.moved_value),
                    "tuned_slot": trial.tuned_slot,
                    "answer": int(answer.text),
                    "correct": int(answer.text) == trial.tuned_slot,
                    "response_time": answer.response_time,
                    "answered_at": storage.now(),
                },
            )
            self.display.choice(f"handover {answer.text} (trial {trial.number})")
            if verdict == "pause":
                self._pause_cause = "paused after an evaluation answer"
                self._write(
                    EVENTS_TABLE,
                    _event("pause", phase="evaluation", trial=trial.number, detail="paused"),
                )
                return False
            return True
        if answer.text == "u":
            self._ignored(
                answer, "an earlier trial's answer stands", phase="evaluation", trial=trial.number
            )
            self.display.note(
                "Undo works until the next trial starts; the earlier trials' answers stand."
            )
            return True
        return self._repeat_or_pause(
            answer, phase="evaluation", parameter=trial.parameter, trial=trial.number
        )

    def _repeat_or_pause(self, answer: Answer, **where: Any) -> bool:
        """`r` logs a repeat (the plan then shows the pair again); `p` logs a pause: False.

        A pause nobody typed (Ctrl-C, end of input) is logged with its cause and no answer, so
        a resumed scripted run does not count it as a line of its file.
        """
        event = "repeat" if answer.text == "r" else "pause"
        text = answer.text if answer.typed else ""
        detail = answer.cause or ""
        self._write(EVENTS_TABLE, _event(event, answer=text, detail=detail, **where))
        self._pause_cause = answer.cause or "paused at the prompt"
        if event == "repeat":
            self.display.note("Showing the pair again.")
        return event == "repeat"

    def _ignored(self, answer: Answer, why: str, **where: Any) -> None:
        """An answer that changes nothing is still on record: it used a line of a file."""
        self._write(EVENTS_TABLE, _event("ignored", answer=answer.text, detail=why, **where))

    # -- endings --------------------------------------------------------------------------------

    def _finish(self) -> Outcome:
        self.guard.hold()
        self._write(EVENTS_TABLE, _event("complete"))
        self.writer.update(status="complete", phase="done", elapsed=round(self._elapsed(), 1))
        values = tuned_values(self.protocol, self.records, self.design)
        return Outcome(self._info(), "complete", False, values)

    def _pause(self, why: str) -> Outcome:
        problem = self._pause_quietly(why)
        robot = (
            f"--robot {getattr(self.robot, 'spec', '')}"
            if getattr(self.robot, "spec", None)
            else ""
        )
        hint = resume_hint(self.writer.path.parent, self.design.kind, self.protocol, robot)
        flags = {"file": "--choices FILE", "simulated": "--simulated --seed N"}
        if self.answers.source in flags:
            hint += f" (with the same {flags[self.answers.source]})"
        if problem:
            return Outcome(
                self._info(),
                str(self.writer.meta.get("status", "running")),
                False,
                message=f"Session stopped ({why}), but its pause could not be recorded: "
                f"{problem}. Every row written before it is on disk. To continue: {hint}",
            )
        return Outcome(
            self._info(),
            "paused",
            False,
            message=f"Session paused ({why}). Everything is saved. To continue: {hint}",
        )

    def _pause_quietly(self, why: str) -> str:
        """Record the pause (a `pause` event, status paused); what went wrong, or ''.

        Signals are held from here on (`StopSignals.hold`): a second Ctrl-C or SIGTERM cannot
        cut the pause short."""
        self.guard.hold()
        try:
            if not self.records.events or self.records.events[-1]["event"] != "pause":
                self._write(EVENTS_TABLE, _event("pause", detail=why))
            self.writer.update(status="paused", elapsed=round(self._elapsed(), 1))
        except Exception as exc:  # the original problem is what the user must see
            return str(exc) or type(exc).__name__
        return ""

    # -- helpers --------------------------------------------------------------------------------

    def _write(self, table: str, row: Mapping[str, Any]) -> None:
        with self.guard.deferred():  # the file and the records the plan reads stay the same
            self.writer.append(table, row)
            rows = getattr(self.records, RECORD_NAMES[table])
            rows.append(storage.as_text(row))
        if table in (CHOICES, EVALUATION):
            self.sim_clock += self._answer_time(rows[-1])

    def _answer_time(self, row: Mapping[str, str]) -> float:
        """A simulated participant's answer on the session clock (0 for anyone else)."""
        return float(row.get("response_time") or 0.0) if self._simulated else 0.0

    def _choice_row(
        self,
        parameter: str,
        comparison: int,
        action: str,
        option_1: Decimal,
        option_2: Decimal,
        choice: int,
        shown: int,
        answer: Answer,
    ) -> dict[str, Any]:
        return {
            "parameter": parameter,
            "comparison": comparison,
            "action": action,
            "option_1": fmt(option_1),
            "option_2": fmt(option_2),
            "choice": choice,
            "chosen": "" if choice == 0 else fmt(option_1 if choice == 1 else option_2),
            "shown": shown,
            "response_time": answer.response_time,
            "answered_at": storage.now(),
        }

    def _note_gave_up(
        self, phase: str, parameter: str, comparison: int | None, trial: int | None
    ) -> None:
        rows = self.records.handovers
        if not rows or rows[-1]["success"] != "false" or rows[-1]["phase"] != phase:
            return
        detail = f"after handover {rows[-1]['handover']}: the pair's handovers kept failing"
        if not any(e["event"] == "gave_up" and e["detail"] == detail for e in self.records.events):
            # once per pair, however often a resumed session comes back to this prompt
            self._write(
                EVENTS_TABLE,
                _event(
                    "gave_up",
                    phase=phase,
                    parameter=parameter,
                    comparison=comparison,
                    trial=trial,
                    detail=detail,
                ),
            )
        self.display.note("The handovers of this pair kept failing: asking anyway.")

    def _info(self) -> storage.SessionInfo:
        return storage.SessionInfo(self.writer.path, dict(self.writer.meta))


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP while a session runs: the first one stops it, no later one
    undoes the stop.

    Armed (while the session's loop runs), the first signal raises KeyboardInterrupt (SIGINT)
    or `Interrupted`, which pause the session; from then on, and from the moment the session
    starts to pause or finish on its own, every further signal is only counted (`later`): the
    pause row and `session.json` are written whole, and the message after them is true. A row
    being written (`deferred`) is never cut in two: a signal then waits for the row. Before it is
    armed (opening the session) a signal does what it did before the guard was installed.
    Signals are left alone outside the main thread.
    """

    def __init__(self) -> None:
        self.armed = False
        self.stopping = False
        self.later: list[str] = []
        self._previous: dict[int, Any] = {}
        self._depth = 0
        self._pending: int | None = None

    def hold(self) -> None:
        """The session is ending (pause, finish, error): later signals are only counted."""
        self.stopping = True

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """A signal that comes meanwhile takes effect once the block is done."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if not self._depth and self._pending is not None and not self.stopping:
            signum, self._pending = self._pending, None
            self._stop(signum)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.stopping:
            self.later.append(signal.Signals(signum).name)
        elif not self.armed:
            self._as_before(signum, frame)
        elif self._depth:
            self._pending = self._pending or signum
        else:
            self._stop(signum)

    def _stop(self, signum: int) -> None:
        self.stopping = True
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Interrupted(signal.Signals(signum).name)

    def _as_before(self, signum: int, frame: FrameType | None) -> None:
        previous = self._previous.get(signum, signal.SIG_DFL)
        if callable(previous):
            previous(signum, frame)
        elif previous != signal.SIG_IGN:  # the default: end the process as the signal does
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    def __enter__(self) -> StopSignals:
        for sig in STOP_SIGNALS:
            with contextlib.suppress(ValueError):  # not in the main thread: leave signals alone
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        hold = self.stopping and opto_cli.HOLD_SIGNALS_AT_EXIT
        for sig, old in self._previous.items():
            signal.signal(sig, signal.SIG_IGN if hold else old)
        self._previous.clear()


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_guards: list[StopSignals] = []


@contextmanager
def stop_signals() -> Iterator[StopSignals]:
    """The session's signal guard (`StopSignals`), installed once however deeply nested: the
    CLI holds it over the session and the message after it, `run_session` over the session."""
    if _guards:
        yield _guards[-1]
        return
    with StopSignals() as guard:
        _guards.append(guard)
        try:
            yield guard
        finally:
            _guards.remove(guard)


class _RobotPauseError(Exception):
    """The robot is not fit to go on: the session pauses (the text says why)."""


def _rejected(request: HandoverRequest) -> HandoverResult:
    """A handover whose result was refused: a failure; its measurements unknown (not kept)."""
    target = (request.params.x, request.params.y, request.params.z)
    return HandoverResult(
        success=False,
        failure="rejected",
        target=target,
        reached=target,
        peak_speed=0.0,
        release_force=0.0,
        duration=0.0,
    )


def simulated_provenance(robot: Robot) -> dict[str, Any]:
    """What `runs` records of a robot that does not describe itself (the simulated Sawyer)."""
    out: dict[str, Any] = {
        "backend": getattr(robot, "backend", "simulated"),
        "robot": getattr(robot, "name", ROBOT_NAME),
        "measured": True,
        "capabilities": ["timeline", "measured"],
    }
    pull = getattr(robot, "pull", None)
    if pull:  # the simulated Sawyer's: each pull stepped, or its end extrapolated
        out["pull"] = pull
    return out
