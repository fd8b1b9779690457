"""The robot side of a handover: an interface, and the simulated Sawyer behind it.

Import this package freely: pybullet is loaded only when a robot is opened.
"""

from __future__ import annotations

from types import TracebackType
from typing import Protocol, Self

from opto_cli.errors import OptoError
from opto_cli.robot.types import HandoverParams, HandoverResult, PersonTiming, RobotConfig

__all__ = ["ClosesOnExit", "Robot", "RobotConnectionError", "open_robot"]


class RobotConnectionError(OptoError):
    """The robot server could not be reached, went away, timed out or broke the protocol.

    The session pauses on it (nothing of the handover in flight is kept) and resumes when the
    robot is back; it lives here, not with the TCP client, so the session needs no sockets."""


class ClosesOnExit:
    """A robot's `with` block: leaving it closes the robot."""

    def close(self) -> None:
        """Release what the robot holds; safe to call twice."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Robot(Protocol):
    """A robot that performs handovers, one call each; reusable for a whole session."""

    def handover(self, params: HandoverParams, person: PersonTiming, seed: int) -> HandoverResult:
        """Run one handover. The result depends only on the arguments and the robot's config."""
        ...

    def close(self) -> None:
        """Release the simulator (or hardware). Safe to call twice."""
        ...

    def __enter__(self) -> Robot: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


def open_robot(config: RobotConfig = RobotConfig(), gui: bool = False) -> Robot:
    """Load the simulated Sawyer scene: headless pybullet (as fast as it goes) unless `gui`.

    With `gui` a pybullet window opens and every handover is paced to real time; while it is
    open, output on file descriptor 1 goes to stderr, because the window prints its OpenGL
    diagnostics there. Loading takes well under a second headless; the robot is meant to be
    reused for every handover of a session, and each handover starts from the same state.
    Raises OptoError when the configuration's fixed poses are out of reach, a value makes no
    sense, or no display is available for the window.
    """
    from opto_cli.robot.sim import SimRobot

    return SimRobot(config, gui=gui)
