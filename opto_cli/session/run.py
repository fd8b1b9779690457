"""`run_session`: one session run (or resumed) from the refusals before it to its files
closed, the robot open throughout; and `run_simulated`, a simulated participant's whole
session."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from datetime import date, datetime
from pathlib import Path

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.robot import Robot, open_robot
from opto_cli.rows import Choice
from opto_cli.session import storage
from opto_cli.session.answers import Answers, SimulatedAnswers
from opto_cli.session.clock import SimClock
from opto_cli.session.display import Display, QuietDisplay
from opto_cli.session.endings import Endings
from opto_cli.session.gate import Gate
from opto_cli.session.handover import Handover
from opto_cli.session.log import SessionLog, read_records
from opto_cli.session.notes import Notes
from opto_cli.session.outcome import Outcome
from opto_cli.session.own import OwnQuestion
from opto_cli.session.pair import PairQuestion
from opto_cli.session.plan import Design
from opto_cli.session.progress import Pace
from opto_cli.session.provenance import measured, record_info
from opto_cli.session.runner import Runner
from opto_cli.session.safety import check_robot_clear, check_same_robot
from opto_cli.session.scripts import session_scripts
from opto_cli.session.signals import StopSignals, stop_signals
from opto_cli.session.start import check_workspace, open_session, unfinished, unknown_participant
from opto_cli.simulation import participant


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
        if resume:
            check_same_robot(participant_dir, kind, robot)
        with storage.ParticipantLock(participant_dir) as lock:
            if lock.stale:
                display.note(lock.stale)
            writer, design, resumed, skip = open_session(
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
                for line in record_info(protocol, participant_dir, writer, info):
                    display.note(line)
            source = answers(skip)
            person = person or (
                source.person
                if isinstance(source, SimulatedAnswers)
                else participant.draw(protocol, design.seed)
            )
            with stop_signals() as guard:
                runner = _runner(
                    protocol,
                    writer,
                    design,
                    source,
                    display,
                    person,
                    robot,
                    guard,
                    robot_clear=robot_clear,
                    gui=gui,
                )
                try:
                    return runner.run(resumed)
                finally:
                    guard.hold()  # whatever ended the run, the files are closed whole
                    runner.close()
    finally:
        robot.close()


def _runner(
    protocol: Protocol,
    writer: storage.SessionWriter,
    design: Design,
    answers: Answers,
    display: Display,
    person: participant.SimulatedParticipant,
    robot: Robot,
    guard: StopSignals,
    *,
    robot_clear: bool = False,
    gui: bool = False,
) -> Runner:
    """The session's runner and its step handlers, over the session's files as they are."""
    records = read_records(writer)
    scripts = session_scripts(protocol, tuning_day(writer), date.today())
    clock = SimClock(protocol, person, isinstance(answers, SimulatedAnswers), records, scripts)
    log = SessionLog(writer, records, clock, guard)
    pace = Pace(protocol, design, records, float(writer.meta.get("elapsed") or 0.0))
    said = robot.provenance()
    answers.take_notes(Notes(log, display))  # the keyboard takes notes at any prompt
    return Runner(
        protocol=protocol,
        design=design,
        log=log,
        display=display,
        answers=answers,
        pace=pace,
        gate=Gate(protocol, log, display, answers, scripts),
        handover=Handover(
            protocol, design, log, display, person, robot, measured(said), pace.done_at_start
        ),
        pair=PairQuestion(protocol, log, display, answers, pace),
        own=OwnQuestion(protocol, log, display, answers, pace),
        endings=Endings(protocol, design, log, pace, answers.source, robot.spec),
        robot=said,
        robot_clear=robot_clear,
        view="window" if gui else "none",
    )


def tuning_day(writer: storage.SessionWriter) -> date | None:
    """For an evaluation session: the local day its tuning ended, the last answer of the
    session it evaluates (None for a whole session, or a tuning with no answer row)."""
    source = writer.meta.get("source_session")
    if writer.meta.get("kind") != "evaluation" or not isinstance(source, str):
        return None
    folder = writer.path.parent / source
    answered = [row.answered_at for row in storage.read_records(folder, Choice)]
    if not answered:
        return None
    return datetime.fromisoformat(answered[-1]).astimezone().date()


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
