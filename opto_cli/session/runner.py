"""The session's loop: ask the plan for the next step, pass its gate, hand it to the step's
handler, and ask again, until the plan says the session is finished or something pauses it.

Each handler (`handover`, `pair`, `own`, `tuned`, the `gate` before them) does one step's work
through the session's `log`; what ends a run, and how, is `endings`.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from opto_cli import __version__
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.robot import PauseAtRobotError, RobotConnectionError
from opto_cli.session.answers import Answers
from opto_cli.session.choice import show_last_choice, show_pair_again
from opto_cli.session.display import Display, SessionStart
from opto_cli.session.endings import Endings
from opto_cli.session.failures import log_missing_failure
from opto_cli.session.gate import Gate
from opto_cli.session.handover import Handover
from opto_cli.session.log import SessionLog
from opto_cli.session.outcome import Outcome
from opto_cli.session.own import OwnQuestion
from opto_cli.session.pair import PairQuestion
from opto_cli.session.plan import (
    AskOwn,
    AskPair,
    Design,
    Finished,
    RunHandover,
    Step,
    WriteTuned,
    next_step,
    phase_of,
)
from opto_cli.session.progress import Pace
from opto_cli.session.provenance import record_run
from opto_cli.session.safety import RobotPauseError
from opto_cli.session.signals import Interrupted
from opto_cli.session.tuned import write_tuned
from opto_cli.streams import OutputLostError


@dataclass
class Runner:
    """One run of a session, built with its step handlers."""

    protocol: Protocol
    design: Design
    log: SessionLog
    display: Display
    answers: Answers
    pace: Pace
    gate: Gate
    handover: Handover
    pair: PairQuestion
    own: OwnQuestion
    endings: Endings
    robot: Mapping[str, Any]
    """What session.json `runs` records of the robot (`Robot.provenance`)."""
    robot_clear: bool
    """The experimenter confirmed the robot is clear (after a safety stop)."""
    view: str
    """The robot's view for the start line: `window` (pybullet's) or `none`."""

    def run(self, resumed: bool) -> Outcome:
        """Start (or resume) the session and run it until it finishes or pauses."""
        self.log.event("resume" if resumed else "start", detail=self.answers.source)
        log_missing_failure(self.log)
        phase = None if resumed else self.log.meta.get("phase")
        endings = self.endings
        try:
            self.log.guard.arm()  # a signal from now pauses the session, with its row
            self._show_start(resumed)
            if resumed:
                self.log.object = next_step(self.protocol, self.log.records, self.design).object
                show_last_choice(self.protocol, self.log, self.display)
                show_pair_again(
                    self.protocol, self.design, self.log, self.display, self.answers.source
                )
            record_run(self.log, self.robot, resumed, self.robot_clear)
            if resumed:
                step = next_step(self.protocol, self.log.records, self.design)
                if isinstance(step, RunHandover):
                    self.handover.settle_lost(step)
            while True:
                step = next_step(self.protocol, self.log.records, self.design)
                self.log.object = step.object
                self.log.at = where(step)
                if phase_of(step) != phase:
                    phase = phase_of(step)
                    self.log.writer.update(phase=phase)
                    self.display.phase(phase, self.protocol)
                if isinstance(step, Finished):
                    return endings.finish()
                paused = self.gate(step)
                if paused is None:
                    paused = self._do(step)
                if paused is not None:
                    return endings.pause(paused)
        except KeyboardInterrupt:
            return endings.pause("interrupted: Ctrl-C")
        except Interrupted as exc:
            return endings.pause(f"interrupted: {exc} from another process")
        except RobotPauseError as exc:  # the handover is recorded: --resume shows the pair again
            self.display.note(str(exc))
            return endings.pause(str(exc))
        except PauseAtRobotError as exc:  # nothing of the handover recorded: run again
            self.display.note(str(exc))
            return endings.pause(str(exc))
        except RobotConnectionError as exc:  # the handover in flight is re-run on --resume
            self.display.note("the robot connection was lost")
            return endings.pause(f"the robot connection was lost: {exc}")
        except (BrokenPipeError, OutputLostError):
            endings.pause_quietly("the terminal's output was closed")
            raise
        except OptoError:
            endings.pause_quietly("stopped by an error")
            raise
        except BaseException:
            endings.pause_quietly("stopped by an internal error")
            raise

    def _do(self, step: RunHandover | WriteTuned | AskPair | AskOwn) -> str | None:
        """The step's handler: None to go on, or the cause of a pause."""
        if isinstance(step, WriteTuned):
            write_tuned(self.log, self.display, step)
            return None
        began = time.monotonic()
        paused = None
        if isinstance(step, RunHandover):
            self.handover(step)
        elif isinstance(step, AskPair):
            paused = self.pair(step)
        else:
            paused = self.own(step)
        if paused is None:
            self.pace.took(isinstance(step, RunHandover), time.monotonic() - began)
        return paused

    def _show_start(self, resumed: bool) -> None:
        meta = self.log.meta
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
                view=self.view,
                robot=robot_words(self.robot),
                backend=str(self.robot.get("backend", "simulated")),
            )
        )

    def close(self) -> None:
        """Keep this run's time in session.json and close the session's files."""
        with contextlib.suppress(Exception):
            self.log.writer.update(elapsed=round(self.pace.elapsed(), 1))
        self.log.writer.close()


def where(step: Step) -> tuple[str, int | None, int | None]:
    """The parameter, comparison and trial a step is at (a pair, a trial, a handover of one)."""
    if isinstance(step, AskPair):
        return step.parameter, step.comparison, None
    if isinstance(step, AskOwn):
        return step.trial.parameter, None, step.trial.number
    if isinstance(step, RunHandover):  # (a practice handover's number is not a trial)
        trial = step.key.trial if step.key.phase == "evaluation" else None
        return step.key.parameter, step.key.comparison, trial
    if isinstance(step, WriteTuned):
        return step.parameter, None, None
    return "", None, None


def robot_words(said: Mapping[str, Any]) -> str:
    """The robot as the start line names it: its name, and a server's address."""
    name = str(said.get("robot") or "?")
    address = said.get("address")
    return f"{name} via {address}" if address and str(address) not in name else name
