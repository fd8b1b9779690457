"""The robot side of a handover: an interface, and the simulated Sawyer behind it.

Import this package freely: pybullet is loaded only when a robot is opened.
"""

from __future__ import annotations

from types import TracebackType
from typing import Protocol

from opto_cli.robot.types import HandoverParams, HandoverResult, PersonTiming, RobotConfig

__all__ = ["Robot", "open_robot"]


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
    """Load the simulated Sawyer scene (headless unless `gui`; the window paces to real time).

    Raises OptoError when the configuration's fixed poses are out of reach or no display is
    available for the window.
    """
    from opto_cli.robot.sim import SimRobot

    return SimRobot(config, gui=gui)
