"""`opto run` and `opto evaluate`: the study session at the terminal."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from decimal import Decimal
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from opto_cli.commands.common import (
    RESUME,
    DataOption,
    ProtocolOption,
    as_text,
    ask,
    console,
    fail,
    styled,
    user_errors,
    whole_lines,
)
from opto_cli.commands.console import RichDisplay, minutes, say, summary_table
from opto_cli.errors import OptoError
from opto_cli.limits import TEXT_CHARS
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot import Robot
from opto_cli.rows import Evaluation, Handover, Tuned
from opto_cli.session import Outcome, run_session, storage
from opto_cli.session.answers import Answers, FileAnswers, KeyboardAnswers, SimulatedAnswers
from opto_cli.session.provenance import check_info
from opto_cli.session.safety import robot_stop, stop_text
from opto_cli.session.signals import stop_signals
from opto_cli.session.start import check_start, unfinished

if TYPE_CHECKING:
    from rich.text import Text
from opto_cli.simulation import participant

PAUSED_EXIT = 3
"""The exit status of a paused session (README, --help): not 0 (complete), not 2 (a problem)."""

ChoicesOption = Annotated[
    Path | None,
    typer.Option(
        "--choices",
        help="Read the answers from this file, one per line (1, 2, r, u, p), for scripted runs.",
    ),
]
SimulatedOption = Annotated[
    bool, typer.Option("--simulated", help="A simulated participant answers (pilots, CI).")
]
SeedOption = Annotated[
    int | None,
    typer.Option(help="Seed of the simulated participant and handovers (default: random)."),
]
ResumeOption = Annotated[
    bool, typer.Option("--resume", help="Continue the participant's unfinished session.")
]
RobotClearOption = Annotated[
    bool,
    typer.Option(
        "--robot-clear",
        help="With --resume after a safety stop: the robot is clear and safe to move (a "
        "terminal asks instead).",
    ),
]
NewOption = Annotated[
    bool,
    typer.Option(
        "--new-session",
        help="Start a new session: an unfinished one is kept, marked aborted; a participant "
        "whose tuning is complete is tuned again only with it.",
    ),
]
ReasonOption = Annotated[
    str | None,
    typer.Option(
        "--reason",
        help="With --new-session: why (recorded in session.json; the keyboard asks for it).",
    ),
]


class View(StrEnum):
    window = "window"
    none = "none"


ViewOption = Annotated[
    View | None,
    typer.Option(
        "--view",
        help="What the participant sees: window (the pybullet window, paced to real time) or "
        "none (headless). Default: window for a keyboard session with a display ($DISPLAY).",
    ),
]
InfoOption = Annotated[
    list[str] | None,
    typer.Option(
        "--info",
        help="Session information as key=value (repeatable), e.g. --info age=28; the keyboard "
        "asks the protocol's fields that are not given, a scripted or simulated run asks none.",
    ),
]
GuiOption = Annotated[bool, typer.Option("--gui", help="The same as --view window.")]
PilotOption = Annotated[
    bool,
    typer.Option(
        "--pilot",
        help="Mark the session a pilot (every --simulated one is): analysis leaves it out.",
    ),
]
RobotOption = Annotated[
    str,
    typer.Option(
        "--robot",
        help="Who runs the handovers: simulated (the built-in Sawyer), tcp://HOST:PORT (a robot "
        "server, docs/robot-protocol.md), manual (the experimenter, prompted) or manual:PATH (a "
        "second person sets the robot from the values written to PATH, e.g. their terminal's "
        "`tty`: the experimenter's screen stays blind).",
    ),
]
RobotLogOption = Annotated[
    Path | None,
    typer.Option(
        "--robot-log",
        help="With --robot manual: read the outcomes from this file, one line per handover "
        "(ok, or fail no_release|drop|estop|fault \\[note]), for scripted runs.",
    ),
]


def register(app: typer.Typer) -> None:
    app.command("run")(run)
    app.command("evaluate")(evaluate)


def run(
    participant_id: Annotated[
        str, typer.Option("--participant", help="Participant id: letters, digits, - and _.")
    ],
    data: DataOption = Path("data"),
    protocol_file: ProtocolOption = None,
    choices: ChoicesOption = None,
    simulated: SimulatedOption = False,
    seed: SeedOption = None,
    resume: ResumeOption = False,
    robot_clear: RobotClearOption = False,
    new_session: NewOption = False,
    reason: ReasonOption = None,
    gui: GuiOption = False,
    robot: RobotOption = "simulated",
    robot_log: RobotLogOption = None,
    view: ViewOption = None,
    pilot: PilotOption = False,
    info: InfoOption = None,
) -> None:
    """Run the whole study with one participant: practice, tuning, practice, evaluation.

    The experimenter types each choice at the prompt (1 or 2, 0 when the participant has no
    preference; r shows the pair again, u undoes the last choice, p pauses, ? helps). Every
    event is on disk as it happens; a paused or killed session continues with --resume.

    Exit status: 0 complete, 3 paused (at the prompt, by the robot, Ctrl-C: everything is
    saved, --resume continues), 2 a problem to fix first (a flag, a file, an address).

    Example: opto run --participant P07
    """
    _run(
        "full",
        participant_id,
        data,
        protocol_file,
        choices,
        simulated,
        seed,
        resume,
        new_session,
        _view(view, gui, choices, simulated, robot),
        robot,
        robot_log,
        pilot,
        info or [],
        reason,
        robot_clear,
    )


def evaluate(
    participant_id: Annotated[
        str | None,
        typer.Option("--participant", help="Participant id (default: asked at the prompt)."),
    ] = None,
    data: DataOption = Path("data"),
    protocol_file: ProtocolOption = None,
    choices: ChoicesOption = None,
    simulated: SimulatedOption = False,
    seed: SeedOption = None,
    resume: ResumeOption = False,
    robot_clear: RobotClearOption = False,
    new_session: NewOption = False,
    reason: ReasonOption = None,
    gui: GuiOption = False,
    robot: RobotOption = "simulated",
    robot_log: RobotLogOption = None,
    view: ViewOption = None,
    pilot: PilotOption = False,
) -> None:
    """Run the evaluation alone on the participant's tuned handover, as a session of its own.

    Uses the tuned values of their latest session whose tuning finished (a follow-up, or an
    evaluation that was interrupted). A protocol with objects evaluates once per object, in
    the participant's block order, each on that object's tuned values. Exit status as opto
    run's: 0 complete, 3 paused, 2 a problem to fix first.

    Example: opto evaluate --participant P07
    """
    if participant_id is None:
        try:
            # as typed (typer's str coercion, without importing pydantic: questionnaire._ask)
            participant_id = typer.prompt("Participant id", value_proc=str).strip()
        except (EOFError, typer.Abort):
            raise fail("no participant id given", "Pass one with --participant P07.") from None
    _run(
        "evaluation",
        participant_id,
        data,
        protocol_file,
        choices,
        simulated,
        seed,
        resume,
        new_session,
        _view(view, gui, choices, simulated, robot),
        robot,
        robot_log,
        pilot,
        None,
        reason,
        robot_clear=robot_clear,
    )


def _run(
    kind: str,
    participant_id: str,
    data: Path,
    protocol_file: Path | None,
    choices: Path | None,
    simulated: bool,
    seed: int | None,
    resume: bool,
    new_session: bool,
    gui: bool,
    robot: str = "simulated",
    robot_log: Path | None = None,
    pilot: bool = False,
    info_pairs: list[str] | None = None,
    reason: str | None = None,
    robot_clear: bool = False,
) -> None:
    with user_errors(RESUME):
        protocol = load_protocol(protocol_file)
        answers = _answers(protocol, choices, simulated, seed)
        info = check_info(protocol, _pairs(info_pairs or []))
        if reason is not None and not new_session:
            raise OptoError("--reason goes with --new-session", hint="Add --new-session.")
        # refused before anyone is asked anything (run_session checks again, under the lock)
        check_start(protocol, data, participant_id, kind, resume, new_session)
        keyboard = choices is None and not simulated and sys.stdin.isatty()
        folder = data / participant_id
        if keyboard and new_session and reason is None and storage.session_folders(folder):
            try:
                reason = ask("Why a new session? (recorded in session.json): ").strip()
            except EOFError:
                raise OptoError(
                    "no reason for the new session (end of input)", hint="Pass --reason '…'."
                ) from None
        if reason is not None and len(reason) > TEXT_CHARS:
            raise OptoError(
                f"--reason: {len(reason):,} characters; at most {TEXT_CHARS:,}",
                hint="Say it in fewer words; a longer account belongs in a note (n).",
            )
        if keyboard and not resume and not unfinished(data / participant_id, kind):
            info = _ask_info(protocol, data, participant_id, info)
        factory = _robot(robot, robot_log, gui, data / participant_id, kind, resume)
        if resume and not robot_clear and sys.stdin.isatty():
            robot_clear = _confirm_clear(data / participant_id, kind)
    # Held over the session and the message after it: once the session stops, further
    # signals cannot cut its pause short or the report of it (session.signals.StopSignals).
    with stop_signals(), user_errors(RESUME):
        outcome = run_session(
            protocol,
            data,
            participant_id,
            answers,
            display=RichDisplay(console),
            seed=seed,
            resume=resume,
            new_session=new_session,
            gui=gui,
            kind=kind,
            robot_factory=factory,
            pilot=pilot,
            info=info,
            reason=reason,
            robot_clear=robot_clear,
        )
        _report(outcome, protocol)


def _confirm_clear(participant_dir: Path, kind: str) -> bool:
    """At a terminal, after a safety stop: the experimenter confirms the robot is clear."""
    stop = robot_stop(participant_dir, kind)
    if stop is None:
        return False
    console.print(
        styled("[bold yellow]The session paused on a safety stop:[/] {}", stop_text(stop))
    )
    try:
        answer = ask("Is the robot clear and safe to move? [type yes] ")
    except EOFError:
        answer = ""
    if answer.strip().lower() != "yes":
        raise fail(
            "not confirmed: the session stays paused",
            "Resume when the robot is clear, and answer yes (a script passes --robot-clear).",
        )
    return True


def _pairs(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise OptoError(f"--info {item!r}: expected key=value", hint="E.g. --info age=28")
        out[key.strip()] = value
    return out


def _ask_info(
    protocol: Protocol, data: Path, participant_id: str, given: dict[str, str]
) -> dict[str, str]:
    """Ask the protocol's fields not given (a participant's once, ever); Enter skips one, and
    Ctrl-D (end of input) skips the rest, keeping what was typed."""
    known = storage.participant_info(storage.participant_folder(data, participant_id))
    out = dict(given)
    todo = [
        f
        for f in protocol.info
        if f.name not in out and not (f.scope == "participant" and f.name in known)
    ]
    if todo:
        console.print("Session information (Enter skips a question):")
    for field in todo:
        hint = (
            f" [{'/'.join(field.choices)}]"
            if field.choices
            else (f" [{field.minimum}–{field.maximum}]" if field.kind == "int" else "")
        )
        while True:
            try:
                text = ask(f"  {field.label}{hint}: ").strip()
            except EOFError:
                console.print()
                console.print(as_text("  End of input: the remaining questions are skipped."))
                return out
            if not text:
                break
            try:
                out[field.name] = field.check(text)
            except ValueError as exc:
                console.print(as_text(f"  {exc}; asked again."))
                continue
            break
    return out


def _view(view: View | None, gui: bool, choices: Path | None, simulated: bool, robot: str) -> bool:
    """Whether the robot's window opens: --view, --gui, or by default a keyboard session on
    the simulated robot with a display."""
    if view is not None:
        if gui and view is View.none:
            raise typer.BadParameter("--gui and --view none contradict each other")
        return view is View.window
    if gui:
        return True
    return (
        bool(os.environ.get("DISPLAY"))
        and choices is None
        and not simulated
        and robot == "simulated"
    )


def _robot(
    spec: str, robot_log: Path | None, gui: bool, participant_dir: Path, kind: str, resume: bool
) -> Callable[..., Robot] | None:
    """The robot `--robot` names (None: the built-in simulated Sawyer), opened by the session."""
    if robot_log is not None and spec != "manual" and not spec.startswith("manual:"):
        raise OptoError("--robot-log needs --robot manual", hint="Add --robot manual.")
    if spec == "simulated":
        return None
    if gui:
        raise OptoError(
            f"--view window opens the simulated robot's window, not {spec}'s",
            hint="Drop --view window (or --gui).",
        )
    if spec == "manual" or spec.startswith("manual:"):
        from opto_cli.robot.manual import ManualRobot, RobotLog

        where = spec.removeprefix("manual:") if spec != "manual" else None
        values = Path(where) if where else None
        if where is not None and not where.strip():
            raise OptoError(
                "--robot manual: needs a path after the colon",
                hint="E.g. --robot manual:/dev/pts/3 (what `tty` prints in the second terminal).",
            )
        log = None
        if robot_log is not None:
            pending = unfinished(participant_dir, kind) if resume else []
            skip = len(storage.read_records(pending[-1].path, Handover)) if pending else 0
            log = RobotLog(robot_log, skip)
        return lambda config, gui=False: ManualRobot(
            ask=ask, say=lambda text: console.print(as_text(text)), log=log, values=values
        )
    if spec.startswith("tcp:"):
        from opto_cli.robot.remote import RemoteRobot, parse_address

        address = parse_address(spec)  # a mistyped address is refused before anything runs
        return lambda config, gui=False: RemoteRobot(address, config.reach_tolerance)
    raise OptoError(
        f"--robot {spec!r} is not a robot",
        hint="Use simulated, manual or tcp://HOST:PORT (see docs/robot-protocol.md).",
    )


def _answers(
    protocol: Protocol, choices: Path | None, simulated: bool, seed: int | None
) -> Callable[[int], Answers]:
    """The answer source the flags ask for, built per run (`skip` = answers already recorded)."""
    if choices is not None and simulated:
        raise OptoError("--choices and --simulated exclude each other", hint="Choose one.")
    if simulated:
        if seed is None:
            raise OptoError(
                "--simulated needs --seed (the simulated participant is drawn from it)",
                hint="For example --simulated --seed 1",
            )
        person = participant.draw(protocol, seed)
        return lambda skip: SimulatedAnswers(person)
    if choices is not None:
        path = choices
        return lambda skip: FileAnswers(path, skip)
    return lambda skip: KeyboardAnswers(ask=ask, say=lambda text: console.print(as_text(text)))


def _summary_lines(info: storage.SessionInfo, protocol: Protocol) -> list[str]:
    """The evaluation's score, what was hidden during it, and how long the session took."""
    lines = []
    trials = storage.read_records(info.path, Evaluation)
    if trials:
        right = sum(1 for row in trials if row.correct)
        lines.append(f"Evaluation: named their own handover in {right} of {len(trials)} trials.")
        shown: dict[tuple[str, int | None], list[str]] = {}  # what a blind phase kept hidden
        for h in storage.read_records(info.path, Handover):
            if h.phase == "evaluation":
                what = f"{h.duration:.1f} s" + (f" failed: {h.failure}" if not h.success else "")
                shown.setdefault((h.object, h.trial), []).append(f"{h.slot}: {what}")
        for row in trials:
            p = protocol.parameters.get(row.parameter)
            unit = p.unit if p else ""
            held = f" ({row.object})" if row.object else ""
            lines.append(
                f"  trial {row.trial}{held}: tuned handover was {row.tuned_slot}, answer "
                f"{row.answer} ({'right' if row.correct else 'wrong'}); "
                f"{row.parameter} {row.tuned_value} vs {row.moved_value} {unit}; "
                f"handovers {', '.join(shown.get((row.object, row.trial), []))}"
            )
    seconds = float(info.meta.get("elapsed") or 0.0)
    if seconds:
        lines.append(f"Session length: {minutes(seconds)} at the console (pauses left out).")
    return lines


def _data_in(said: Text, path: Path) -> None:
    """`said` and the session's folder; at a terminal the folder goes whole on a line of its
    own when the line cannot hold it (to be copied: never cut in two)."""
    line = said + as_text(f" {path}")
    if whole_lines(console) or line.cell_len <= console.width:
        console.print(line, soft_wrap=True)
    else:
        console.print(said)
        console.print(as_text(f"  {path}"), soft_wrap=True)


def _report(outcome: Outcome, protocol: Protocol) -> None:
    info = outcome.info
    if outcome.status == "complete":
        rows = storage.read_records(info.path, Tuned)
        for name in dict.fromkeys(row.object for row in rows if row.object):  # block order
            held = {row.parameter: row for row in rows if row.object == name}
            console.print(as_text(f"Tuned with the object {name}:"))
            console.print(summary_table({n: r.value for n, r in held.items()}, protocol, held))
        tuned = {row.parameter: row for row in rows if not row.object}
        given = info.meta.get("tuned") or {}
        if info.meta.get("objects"):  # an evaluation of each object's tuning
            for name, held in given.items():
                console.print(as_text(f"Evaluated, tuned with the object {name}:"))
                console.print(summary_table({n: Decimal(v) for n, v in held.items()}, protocol))
            given = {}
        values = outcome.values or {name: Decimal(value) for name, value in given.items()}
        if values:
            console.print(summary_table(values, protocol, tuned))
        for line in _summary_lines(info, protocol):
            say(console, as_text(line))
        _data_in(styled("[bold green]Session complete.[/] Data in"), info.path)
        return
    said, marker, command = outcome.message.partition(" To continue: ")
    if whole_lines(console) or not marker:
        console.print(styled("[bold yellow]{}[/]", outcome.message))
    else:  # at a terminal the command stands on a line of its own, whole, to be copied
        command, _, same = command.partition(" (with ")
        console.print(styled("[bold yellow]{}[/]", said))
        console.print(styled("[bold yellow]To continue{}:[/]", f" (with {same}" if same else ""))
        console.print(styled("  [bold]{}[/]", command), soft_wrap=True)
    _data_in(as_text("Data so far in"), info.path)
    if outcome.status != "paused":  # stopped, but its pause is not on record
        raise typer.Exit(1)
    raise typer.Exit(PAUSED_EXIT)
