"""One simulated robot for the whole test session: opening it loads the scene (~0.25 s), and
every handover restores the same initial state, so sharing it is what a session does too."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from opto_cli.protocol import load_protocol
from opto_cli.robot import open_robot
from opto_cli.robot.sim import SimRobot
from opto_cli.robot.types import PersonTiming
from tests.conftest import PROTOCOL, once_per_run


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


@pytest.fixture(scope="session")
def default_session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The paper's protocol's session of the one-person cohort of seed 7 (SIM001) on the
    default simulated Sawyer: its data folder and the participant. Made once per test run
    (`once_per_run`): test_sim_shortcuts compares it with the robot stepping everything,
    test_sim_pull with the extrapolated pull. Read only."""

    def make(folder: Path) -> str:
        from opto_cli.simulation import cohort

        (member,) = cohort.members(1, 7)
        done = cohort.run_member(load_protocol(PROTOCOL), folder, member)
        assert done.status == "complete", done
        return member.participant

    folder, participant = once_per_run(tmp_path_factory, "default_session", make)
    return folder, participant
