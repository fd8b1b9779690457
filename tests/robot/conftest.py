"""One simulated robot for the whole test session: opening it loads the scene (~0.25 s), and
every handover restores the same initial state, so sharing it is what a session does too."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from opto_cli.robot import open_robot
from opto_cli.robot.sim import SimRobot
from opto_cli.robot.types import PersonTiming


@pytest.fixture(scope="session")
def robot() -> Iterator[SimRobot]:
    sim = open_robot()
    assert isinstance(sim, SimRobot)
    with sim:
        yield sim


@pytest.fixture(scope="session")
def quick_person() -> PersonTiming:
    """A brisk person: the robot's side of the handover is the same, the run is shorter."""
    return PersonTiming(
        reaction_time=0.1, reach_speed=1.0, pull_rate=60.0, carry_speed=1.0, rest_time=0.0
    )
