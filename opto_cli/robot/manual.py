"""The manual backend (`opto run --robot manual`): the experimenter runs each handover by hand.

Before each handover the console shows the five values to set (with units; the side as the
participant's left or right), waits for Enter when the handover is done and asks how it went:
success, or `no_release`, `drop`, `estop`, `fault` with a note (the last two are safety stops:
the session pauses). Nothing is measured and no timeline is invented: the result carries no
activity intervals, the robot says `measured: false` (the session leaves speed, force and
position empty: the values set are the parameters), and its duration is the wall-clock time
the experimenter took (0 in a scripted run).

Scripted runs read the outcomes from a `--robot-log FILE`, one line per handover, in order:
`ok`, or `fail NAME [note]` (NAME one of no_release, drop, estop, fault); blank lines and `#`
comments are skipped. A resumed run skips the handovers its session already holds.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from opto_cli.errors import OptoError
from opto_cli.limits import SCRIPT_BYTES, TEXT_CHARS, UnreadableError, cut, read_input
from opto_cli.robot import PauseAtRobotError, Robot
from opto_cli.robot.controls import CONTROLS, PAPER
from opto_cli.robot.types import (
    Controls,
    Failure,
    HandoverRequest,
    HandoverResult,
    PersonTiming,
)

MANUAL_FAILURES: tuple[Failure, ...] = ("no_release", "drop", "estop", "fault")
"""What the experimenter can report (an unreachable target is not a manual outcome); `estop`
and `fault` (the robot itself failed) are safety stops: the session pauses at once."""
ENTER_PROMPT = "  Press Enter when the handover is done (p: pause) "
OUTCOME_PROMPT = "  Outcome? [Enter = success, or no_release, drop, estop, fault] "
NOTE_PROMPT = "  Note (what happened; Enter for none): "
LOG_SYNTAX = "one line per handover: ok, or fail NAME [note] (NAME: no_release, drop, estop, fault)"


@dataclass(frozen=True)
class Outcome:
    failure: Failure | None
    note: str = ""


INSTRUCTED = PAPER
"""The controls the experimenter is told to set (`ManualRobot.controls`): the paper's five."""


def describe(params: Controls) -> str:
    """The values to set, in words, one per control the manual robot instructs."""
    return "Set the robot: " + " · ".join(CONTROLS[name].say(params[name]) for name in INSTRUCTED)


def parse_outcome(text: str) -> Outcome | None:
    """`ok` / `success` / `fail NAME [note]` / a bare NAME; None when it is none of these."""
    words = text.strip().split(maxsplit=2)
    if not words or words[0].lower() in ("ok", "success"):
        return Outcome(None) if len(words) <= 1 else None
    if words[0].lower() == "fail":
        words = words[1:]
        if not words:
            return None
        note = words[1] if len(words) > 1 else ""
    else:
        note = " ".join(words[1:])
    name = words[0].lower()
    for failure in MANUAL_FAILURES:
        if name == failure:
            return Outcome(failure, note.strip())
    return None


class RobotLog:
    """Scripted manual outcomes: `ok` or `fail NAME [note]` per handover, `skip` passed over."""

    def __init__(self, path: Path, skip: int = 0) -> None:
        try:
            text = read_input(path, SCRIPT_BYTES).decode("utf-8-sig")
        except UnreadableError as exc:
            raise OptoError(
                f"--robot-log {path}: {exc.reason}",
                hint=f"Check the path; the file holds {LOG_SYNTAX}.",
            ) from None
        except UnicodeDecodeError:
            raise OptoError(
                f"--robot-log {path}: not UTF-8 text", hint="Save the file as UTF-8 (plain text)."
            ) from None
        self.path = path
        self._outcomes: list[tuple[str, Outcome]] = []
        for number, raw in enumerate(text.splitlines(), start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            outcome = parse_outcome(line)
            if outcome is None:
                raise OptoError(
                    f"--robot-log {path}, line {number}: {raw.strip()!r} is not an outcome",
                    hint=f"The file holds {LOG_SYNTAX}.",
                )
            if len(outcome.note) > TEXT_CHARS:
                raise OptoError(
                    f"--robot-log {path}, line {number}: the note has {len(outcome.note):,} "
                    f"characters; a note is at most {TEXT_CHARS:,}",
                    hint="Shorten the note on that line.",
                )
            self._outcomes.append((line, outcome))
        if skip > len(self._outcomes):
            raise OptoError(
                f"--robot-log {path}: the session already holds {skip} handovers but the file "
                f"has only {len(self._outcomes)} outcomes",
                hint="Pass the file this session was run with, or add the missing outcomes.",
            )
        self._next = skip

    def take(self) -> tuple[str, Outcome]:
        if self._next >= len(self._outcomes):
            raise OptoError(
                f"--robot-log {self.path} ran out after {len(self._outcomes)} outcomes; the "
                "session needs the next handover's",
                hint="The session is paused: add outcomes to the file and run again with --resume.",
            )
        entry = self._outcomes[self._next]
        self._next += 1
        return entry


BLIND_WARNING = (
    "  A manual evaluation is not blind: whoever sets the robot sees the values, and they are "
    "shown here. For a blind evaluation a second person sets the robot from another terminal "
    "or file: --robot manual:PATH (PATH: what `tty` prints in the second terminal, or a file "
    "they follow with tail -f)."
)


class ManualRobot(Robot):
    """A `Robot` with the experimenter as the robot's controller.

    With `values` (a second terminal's device, or a file a second person follows) the values
    to set go there, not to the experimenter's console, so the evaluation can be blind to the
    experimenter; without it the console warns once, at the evaluation, that it is not."""

    backend = "manual"
    name = "manual (set and reported by the experimenter)"
    controls = INSTRUCTED

    def __init__(
        self,
        ask: Callable[[str], str] = input,
        say: Callable[[str], None] = print,
        log: RobotLog | None = None,
        values: Path | None = None,
    ) -> None:
        self._ask = ask
        self._say = say
        self._log = log
        self.count = 0
        self.values = values
        self.spec = f"manual:{values}" if values is not None else "manual"
        self._warned = False
        self._out: TextIO | None = None
        if values is not None:
            try:
                self._out = values.open("a", encoding="utf-8")
            except OSError as exc:
                raise OptoError(
                    f"--robot manual:{values}: cannot be written ({exc.strerror or exc})",
                    hint="Give the second terminal's device (`tty` prints it there) or a file "
                    "the second person follows (tail -f).",
                ) from None

    def provenance(self) -> dict[str, Any]:
        """What session.json `runs` records: nothing is measured, the values are set by hand
        (`values`: where they were shown, when not on the experimenter's console)."""
        out: dict[str, Any] = {
            "backend": self.backend,
            "robot": self.name,
            "measured": False,
            "capabilities": [],
        }
        if self.values is not None:
            out["values"] = str(self.values)
        return out

    def handover_request(self, request: HandoverRequest) -> HandoverResult:
        parts = request.key.split("/")
        phase = parts[2] if len(parts) > 2 else ""
        if phase == "evaluation" and self._out is None and not self._warned:
            self._warned = True
            self._say("")
            self._say(BLIND_WARNING)
        return self.handover(request.params, request.person, request.seed)

    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        self.count += 1
        self._say("")
        if self._out is not None:
            self._out.write(f"\nHandover {self.count}: {describe(params)}\n")
            self._out.flush()
            self._say(f"  Handover {self.count}: the values are on {self.values}")
        else:
            self._say(f"  {describe(params)}")
        started = time.monotonic()
        if self._log is not None:
            line, outcome = self._log.take()
            self._say(f"  Outcome from {self._log.path.name}: {line}")
            duration = 0.0
        else:
            if self._read(ENTER_PROMPT).strip().lower() == "p":
                raise PauseAtRobotError(
                    "paused at the manual robot's prompt (this handover runs again on --resume)"
                )
            duration = round(time.monotonic() - started, 1)
            outcome = self._ask_outcome()
        success = outcome.failure is None
        target = (params["x"], params["y"], params["z"])
        return HandoverResult(
            success=success,
            failure=outcome.failure,
            target=target,
            reached=target,
            peak_speed=params["v_max"],
            release_force=params["f_min"] if success else 0.0,
            duration=duration,
            timeline=(),
            detail=outcome.note,
        )

    def _ask_outcome(self) -> Outcome:
        while True:
            text = self._read(OUTCOME_PROMPT)
            outcome = parse_outcome(text)
            if outcome is None:
                shown = text.encode("unicode_escape").decode("ascii")[:30]
                self._say(
                    f"  '{shown}' is not an outcome: press Enter for success, or type "
                    "no_release, drop, estop or fault."
                )
                continue
            if outcome.failure is not None and not outcome.note:
                outcome = Outcome(outcome.failure, self._read(NOTE_PROMPT).strip())
            if len(outcome.note) > TEXT_CHARS:
                self._say(
                    f"  The note has {len(outcome.note):,} characters: it is cut to {TEXT_CHARS:,}."
                )
                outcome = Outcome(outcome.failure, cut(outcome.note))
            return outcome

    def close(self) -> None:
        if self._out is not None:
            with contextlib.suppress(OSError):
                self._out.close()
            self._out = None

    def _read(self, prompt: str) -> str:
        try:
            return self._ask(prompt)
        except EOFError:
            raise OptoError(
                "end of input at the manual robot's prompt",
                hint="Script a run with --robot-log FILE, or run it at a terminal; "
                "continue with --resume.",
            ) from None
