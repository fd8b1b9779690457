"""One simulated robot for the whole test session: opening it loads the scene (~0.25 s), and
every handover restores the same initial state, so sharing it is what a session does too."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from opto_cli.robot import open_robot
from opto_cli.robot.sim import SimRobot
from opto_cli.robot.types import PersonTiming
from tests.conftest import PROCESS_COHORT_ARGS, StudyOut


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


DEFAULT_SEED = int(PROCESS_COHORT_ARGS[PROCESS_COHORT_ARGS.index("--seed") + 1])
"""The cohort seed of `default_session`'s participant (SIM001): `process_cohort_run`'s."""


@pytest.fixture(scope="session")
def default_session(process_cohort_run: StudyOut) -> tuple[Path, str]:
    """The paper's protocol's session of SIM001 of the cohort of seed `DEFAULT_SEED` on the
    default simulated Sawyer (every pull stepped): its data folder and the participant.
    It is `process_cohort_run`'s first member, which that cohort of the default protocol and
    robot runs once per test run anyway (for test_cohort and test_processes; a worker's kept
    robot records what a new robot records, test_cohort checks), not a session run again
    here: test_sim_shortcuts compares it with the robot stepping everything, test_sim_pull
    with the extrapolated pull. Read only."""
    from opto_cli.session import storage
    from opto_cli.simulation import cohort

    (member,) = cohort.members(1, DEFAULT_SEED)
    folder = process_cohort_run.out
    sessions = storage.sessions(folder / member.participant)
    assert [s.status for s in sessions] == ["complete"], sessions
    assert [run["pull"] for run in sessions[0].meta["runs"]] == ["stepped"]
    assert sessions[0].meta["seed"] == member.seed
    return folder, member.participant
