"""A session opened in a throwaway folder, a screen that keeps what it was told, and answers
from a list: what each step handler's test drives it with."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path

import pytest

from opto_cli.protocol import Protocol
from opto_cli.session.answers import Answer, Answers
from opto_cli.session.clock import SimClock
from opto_cli.session.display import QuietDisplay
from opto_cli.session.handover import Handover
from opto_cli.session.log import SessionLog, read_records
from opto_cli.session.plan import AskOwn, AskPair, Design, RunHandover, Step, next_step
from opto_cli.session.progress import Pace
from opto_cli.session.signals import StopSignals
from opto_cli.session.start import open_session
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot


@dataclass
class Screen(QuietDisplay):
    """A display that keeps the choices, notes and gates it was shown."""

    choices: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    gates: list[tuple[str, str]] = field(default_factory=list)

    def choice(self, text: str) -> None:
        self.choices.append(text)

    def note(self, text: str) -> None:
        self.notes.append(text)

    def gate(self, title: str, text: str) -> None:
        self.gates.append((title, text))


class Listed(Answers):
    """Answers taken in order from a list; `gates` and `verdicts` likewise (a keyboard's)."""

    source = "file"

    def __init__(
        self,
        answers: list[str] = [],  # noqa: B006 - never changed
        gates: list[Answer | None] | None = None,
        verdicts: list[str] | None = None,
    ) -> None:
        self.answers: Iterator[str] = iter(answers)
        self.gates = iter(gates or [])
        self.verdicts = iter(verdicts or [])

    def pair(self, question: AskPair) -> Answer:
        return Answer(next(self.answers), 1.5)

    def own(self, question: AskOwn) -> Answer:
        return Answer(next(self.answers), 1.5)

    def gate(self, prompt: str = "") -> Answer | None:
        return next(self.gates, None)

    def confirm(self, answer: str, trial: int) -> str:
        return next(self.verdicts, "ok")


@dataclass
class Opened:
    """A new session and what its handlers share."""

    protocol: Protocol
    design: Design
    log: SessionLog
    pace: Pace
    screen: Screen
    robot: FakeRobot

    def step(self) -> Step:
        return next_step(self.protocol, self.log.records, self.design)

    def handover(self, measured: bool = True) -> Handover:
        person = participant.draw(self.protocol, self.design.seed)
        return Handover(
            self.protocol, self.design, self.log, self.screen, person, self.robot, measured, 0
        )

    def until(self, kind: type) -> Step:
        """Run the plan's handovers until its next step is a `kind`."""
        handover = self.handover()
        step = self.step()
        while not isinstance(step, kind):
            assert isinstance(step, RunHandover), step
            handover(step)
            step = self.step()
        return step


def open_new(
    protocol: Protocol, data_dir: Path, robot: FakeRobot | None = None, simulated: bool = False
) -> Opened:
    robot = robot or FakeRobot()
    writer, design, _, _ = open_session(
        protocol, data_dir / "P01", "full", 1, False, False, "file", False, robot
    )
    records = read_records(writer)
    person = participant.draw(protocol, design.seed)
    clock = SimClock(protocol, person, simulated, records)
    log = SessionLog(writer, records, clock, StopSignals())
    pace = Pace(protocol, design, records, 0.0)
    return Opened(protocol, design, log, pace, Screen(), robot)


@pytest.fixture
def opened(protocol: Protocol, data_dir: Path) -> Iterator[Opened]:
    session = open_new(protocol, data_dir)
    yield session
    session.log.writer.close()


ONE = Decimal(1)
