"""The fast path's exact shortcuts (`SimRobot(shortcuts=True)`, the default): the landing
stepped once per robot, and no collision detection while nothing is near anything. Each
handover, and a whole session's tables, equal those of the same robot stepping them
(`shortcuts=False`) on the same seeds, to the last bit: outcomes, forces, timelines."""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from opto_cli.protocol import Protocol
from opto_cli.robot.sim import SimRobot, episode
from opto_cli.robot.types import Controls, HandoverResult, PersonTiming, RobotConfig

# Table I's corners and centre, with speeds and release forces across their ranges, and people
# from quick and strong to too weak to pull F_min (no_release).
TARGETS = [*itertools.product([0.8, 1.0], [-0.2, 0.2], [0.15, 0.35]), (0.9, 0.05, 0.25)]
_rng = random.Random(22)
PEOPLE = [
    PersonTiming(
        reaction_time=_rng.uniform(0.3, 0.9),
        reach_speed=_rng.uniform(0.3, 0.7),
        pull_rate=_rng.uniform(10, 30),
        max_pull=max_pull,
    )
    for max_pull in (45.0, 30.0, 24.0, 12.0)
]
CASES = [
    (
        Controls(v_max=0.1 + 0.1 * (i % 8), x=x, y=y, z=z, f_min=13.0 + 2 * (i % 6)),
        PEOPLE[i % 4],
        100 + i,
    )
    for i, (x, y, z) in enumerate(TARGETS * 2)
]


@pytest.fixture(scope="module")
def robots() -> Iterator[tuple[SimRobot, SimRobot]]:
    with SimRobot(shortcuts=True) as quick, SimRobot(shortcuts=False) as stepped:
        yield quick, stepped


@dataclass(frozen=True)
class Stepped:
    """Each case on the robot stepping everything, and what was watched on the first 9 (Table
    I's corners and centre): per step while the object is held, its contact points with the
    arm, and the steps on which the moving bodies came nearer than the clearance."""

    results: list[HandoverResult]
    held: list[int]
    near: list[int]


@pytest.fixture(scope="module")
def stepped_runs(robots: tuple[SimRobot, SimRobot]) -> Stepped:
    """The stepped robot's handovers, run once for the module: the reference the fast ones
    are compared with, watched step by step (with collision detection on) for what skipping
    it rests on. Watching only reads the scene: each handover is the same watched or not."""
    _, stepped = robots
    p, c, sc = stepped._p, stepped._c, stepped.scene
    held: list[int] = []
    near: list[int] = []
    tick = episode.Episode.tick

    def watched(self: episode.Episode) -> None:
        tick(self)
        if self.carried is None:
            return
        held.append(len(p.getContactPoints(sc.object, sc.robot, physicsClientId=c)))
        if not stepped._clear(episode.CLEARANCE):
            near.append(self.k)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(episode.Episode, "tick", watched)
        results = [stepped.handover(*case) for case in CASES[:9]]
    results += [stepped.handover(*case) for case in CASES[9:]]
    return Stepped(results, held, near)


def test_each_handover_equals_the_stepped_one(
    robots: tuple[SimRobot, SimRobot], stepped_runs: Stepped
) -> None:
    quick, _ = robots
    got = [quick.handover(*case) for case in CASES]
    want = stepped_runs.results
    assert got == want
    failures = {r.failure for r in want}
    assert None in failures and "no_release" in failures  # both ends of the pull are covered
    assert all(r.timeline for r in want)


def test_the_landing_is_where_stepping_puts_the_object(robots: tuple[SimRobot, SimRobot]) -> None:
    quick, stepped = robots
    p = stepped._p
    params, person, seed = CASES[0]
    assert stepped.handover(params, person, seed).success
    pos, orn = p.getBasePositionAndOrientation(stepped.scene.object, physicsClientId=stepped._c)
    assert (tuple(pos), tuple(orn)) == quick._landed == stepped._landed


def test_nothing_is_near_and_the_grasped_object_touches_no_link(stepped_runs: Stepped) -> None:
    """What skipping collision detection rests on, watched step by step with it on (over
    Table I's corners and centre, `stepped_runs`): no contact point between the arm and the
    object it holds, and the moving bodies further than the clearance from everything static."""
    assert len(stepped_runs.held) > 1000 and set(stepped_runs.held) == {0}
    assert stepped_runs.near == []


def test_a_handover_that_comes_near_is_stepped_again_with_collisions(
    robots: tuple[SimRobot, SimRobot], stepped_runs: Stepped, monkeypatch: pytest.MonkeyPatch
) -> None:
    quick, _ = robots
    checks: list[float] = []

    def clear_at_first(distance: float) -> bool:
        checks.append(distance)
        return len(checks) == 1  # clear before the pull, not after it

    case, want = CASES[2], stepped_runs.results[2]
    monkeypatch.setattr(quick, "_clear", clear_at_first)
    assert quick.handover(*case) == want
    # the second run never turned it off
    assert checks == [episode.CLEARANCE, episode.CLEARANCE / 2]
    monkeypatch.undo()
    assert quick.handover(*case) == want  # and collision detection is back on for the next


@pytest.mark.slow
def test_a_session_records_what_the_stepped_robot_records(
    protocol: Protocol, default_session: tuple[Path, str], tmp_path: Path
) -> None:
    """The default robot's session (`default_session`), against the same participant and seed
    on a robot stepping everything."""
    from opto_cli import session
    from opto_cli.simulation import cohort
    from tests.robot.conftest import DEFAULT_SEED
    from tests.test_cohort import recorded

    def stepped(config: RobotConfig, gui: bool = False) -> SimRobot:
        return SimRobot(config, shortcuts=False)

    folder, participant = default_session
    (member,) = cohort.members(1, DEFAULT_SEED)
    assert member.participant == participant
    session.run_simulated(protocol, tmp_path, participant, member.seed, robot_factory=stepped)
    quick = recorded(folder, participant)
    assert quick == recorded(tmp_path, participant)
    assert len(quick["handovers.csv"]) > 50
