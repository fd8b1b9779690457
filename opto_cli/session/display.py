"""What a session tells whoever watches it: an interface, and a display that shows nothing.

The session library calls these methods with plain data (no markup, no terminal); the rich
console that the experimenter sees lives with the commands (`opto_cli.commands.console`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from decimal import Decimal
from typing import Protocol as TypingProtocol

from opto_cli.decimals import fmt
from opto_cli.protocol import Parameter, Protocol
from opto_cli.robot.controls import CONTROLS
from opto_cli.robot.types import HandoverResult
from opto_cli.session.plan import AskGroup, AskOwn, AskPair, RunHandover


@dataclass(frozen=True)
class SessionStart:
    """What a session announces as it starts or resumes."""

    version: str
    participant: str
    session: str
    resumed: bool
    protocol: str
    answers: str
    seed: int
    source_session: str | None = None
    """For an evaluation-only session: the session whose tuned values it evaluates."""
    pilot: bool = False
    view: str = "none"
    """`window` (the pybullet window, paced to real time) or `none` (headless)."""
    robot: str = ""
    """The robot this run drives, by name (and address, for a robot server)."""
    backend: str = "simulated"
    """`simulated`, `tcp` or `manual` (`Robot.backend`): a window is the simulation's alone."""


@dataclass(frozen=True)
class Progress:
    """How far the session is: handovers done, and the plan's range of handovers in all."""

    done: int
    low: int
    """The fewest handovers the session can take in all (done + the fewest still to run)."""
    high: int
    """The most it can take (repeats and failures aside)."""
    elapsed: float
    """Wall-clock seconds since the session started (pauses between runs left out)."""
    left: float | None
    """Seconds still to go at this session's own pace (None before its pace is known)."""


class Display(TypingProtocol):
    """Everything a session shows, in the order it happens."""

    def start(self, start: SessionStart) -> None: ...
    def phase(self, phase: str, protocol: Protocol) -> None: ...
    def handover(self, step: RunHandover, protocol: Protocol) -> None: ...
    def handover_done(self, step: RunHandover, result: HandoverResult) -> None: ...
    def ask_pair(
        self, question: AskPair | AskGroup, protocol: Protocol, progress: Progress
    ) -> None: ...
    def ask_own(self, question: AskOwn, protocol: Protocol, progress: Progress) -> None: ...
    def choice(self, text: str) -> None: ...
    def note(self, text: str) -> None: ...
    def tuned(self, parameter: str, value: Decimal, comparisons: int, reason: str) -> None: ...
    def gate(self, title: str, text: str) -> None: ...


class QuietDisplay:
    """Shows nothing: for cohorts, workers and tests."""

    def start(self, start: SessionStart) -> None: ...
    def phase(self, phase: str, protocol: Protocol) -> None: ...
    def handover(self, step: RunHandover, protocol: Protocol) -> None: ...
    def handover_done(self, step: RunHandover, result: HandoverResult) -> None: ...
    def ask_pair(
        self, question: AskPair | AskGroup, protocol: Protocol, progress: Progress
    ) -> None: ...
    def ask_own(self, question: AskOwn, protocol: Protocol, progress: Progress) -> None: ...
    def choice(self, text: str) -> None: ...
    def note(self, text: str) -> None: ...
    def tuned(self, parameter: str, value: Decimal, comparisons: int, reason: str) -> None: ...
    def gate(self, title: str, text: str) -> None: ...


def shown(name: str, value: Decimal, protocol: Protocol) -> str:
    """A parameter's value as the experimenter reads it: with its unit, and the side as the
    participant's left or right (`-0.2 m (participant's left)`)."""
    p = protocol.parameters.get(name)
    unit = p.unit if p is not None else ""
    return f"{fmt(value)} {unit}".rstrip() + (side_words(value, p) if p is not None else "")


def shown_all(values: Mapping[str, Decimal], protocol: Protocol) -> str:
    """Several parameters' values (a group's option): `x 0.9 m, y 0 m (centre), z 0.25 m`."""
    return ", ".join(f"{name} {shown(name, value, protocol)}" for name, value in values.items())


def side_words(value: Decimal, parameter: Parameter) -> str:
    """For a parameter on a lateral control (the robot's y, `robot.controls`): ` (centre)`,
    ` (participant's right)` (y > 0) or ` (participant's left)`; "" for any other."""
    sides = CONTROLS[parameter.control].sides
    if sides is None:
        return ""
    if value == 0:
        return " (centre)"
    return " (participant's " + (sides[1] if value > 0 else sides[0]) + ")"
