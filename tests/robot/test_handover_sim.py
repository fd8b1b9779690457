"""The simulated handover as a session sees it: targets reached, speeds and forces kept,
failures reported (never raised), and the same inputs giving the same handover."""

from __future__ import annotations

import itertools
import math
import os
import random
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace

import pytest

from opto_cli.errors import OptoError
from opto_cli.robot import open_robot
from opto_cli.robot.sim import SimRobot
from opto_cli.robot.types import (
    PERSON_ACTIVITIES,
    ROBOT_ACTIVITIES,
    Controls,
    HandoverResult,
    Interval,
    PersonTiming,
)

# The paper's grid (Table I): x 0.8..1.0 step 0.025, y -0.2..0.2 step 0.075 (plus 0.2 itself,
# which the steps from -0.2 miss), z 0.15..0.35 step 0.025.
GRID_X = [round(0.8 + 0.025 * i, 3) for i in range(9)]
GRID_Y = [round(-0.2 + 0.075 * i, 3) for i in range(6)] + [0.2]
GRID_Z = [round(0.15 + 0.025 * i, 3) for i in range(9)]
GRID = list(itertools.product(GRID_X, GRID_Y, GRID_Z))
CORNERS = list(itertools.product([0.8, 1.0], [-0.2, 0.2], [0.15, 0.35]))
CENTRE = (0.9, 0.0, 0.25)  # the protocol's practice position
SAMPLE = random.Random(2024).sample(GRID, 8)
SPEEDS = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]  # Table I
FORCES = [13.0, 15.0, 17.0, 19.0, 21.0, 23.0]  # Table I


def params(target: tuple[float, float, float] = CENTRE, v_max: float = 0.4, f_min: float = 17.0):
    return Controls(v_max=v_max, x=target[0], y=target[1], z=target[2], f_min=f_min)


def intervals(result: HandoverResult, agent: str) -> list[Interval]:
    return [i for i in result.timeline if i.agent == agent]


@pytest.mark.parametrize("x", GRID_X)
def test_every_grid_point_has_a_trajectory_ending_within_1_cm(robot: SimRobot, x: float) -> None:
    """All 567 points of the grid, one x a test (63 points each, so that the suite's workers
    share them out): the straight-line IK plan the robot checks before moving."""
    for target in (t for t in GRID if t[0] == x):
        ok, reached = robot.reachable(target)
        assert ok, target
        assert math.dist(reached, target) < 0.01, target


@pytest.mark.parametrize("target", [*CORNERS, CENTRE, *SAMPLE])
def test_the_arm_reaches_grid_targets_within_1_cm(
    robot: SimRobot, quick_person: PersonTiming, target: tuple[float, float, float]
) -> None:
    """Simulated handovers to the grid's 8 corners, its centre and 8 seeded random points
    (the full grid is checked at the planning level above)."""
    result = robot.handover(params(target), quick_person, seed=0)
    assert result.success, result.failure
    assert math.dist(result.reached, target) < 0.01


@pytest.mark.parametrize("v_max", SPEEDS)
def test_peak_reach_speed_is_within_10_percent_of_v_max(
    robot: SimRobot, quick_person: PersonTiming, v_max: float
) -> None:
    """On the centre and the 8 corners: the reach is long enough to reach every speed."""
    for target in [CENTRE, *CORNERS]:
        result = robot.handover(params(target, v_max=v_max), quick_person, seed=1)
        assert result.success, (target, result.failure)
        assert result.peak_speed == pytest.approx(v_max, rel=0.10), target


@pytest.mark.parametrize("f_min", FORCES)
def test_the_robot_lets_go_at_a_pull_within_1_n_of_f_min(robot: SimRobot, f_min: float) -> None:
    person = PersonTiming()  # pulls harder by 20 N each second
    result = robot.handover(params(f_min=f_min), person, seed=2)
    assert result.success
    assert result.release_force == pytest.approx(f_min, abs=1.0)
    # What the person actually pulled when the gripper started to open, from the timeline.
    (pulling,) = [i for i in intervals(result, "person") if i.activity == "grasp_pull"]
    (release,) = [i for i in intervals(result, "robot") if i.activity == "release"]
    pulled = person.pull_rate * (release.start - pulling.start)
    assert pulled == pytest.approx(f_min, abs=1.0)


def test_activities_tile_each_agents_time(robot: SimRobot) -> None:
    person = PersonTiming()
    result = robot.handover(params(), person, seed=3)
    assert result.success
    robot_tl = intervals(result, "robot")
    person_tl = intervals(result, "person")
    assert [i.activity for i in robot_tl] == list(ROBOT_ACTIVITIES)
    assert [i.activity for i in person_tl] == list(PERSON_ACTIVITIES)
    for tl in (robot_tl, person_tl):
        assert tl[0].start == 0.0
        assert all(a.end == b.start for a, b in itertools.pairwise(tl))
        assert all(i.end > i.start for i in tl)
    assert result.duration == max(robot_tl[-1].end, person_tl[-1].end)
    by = {(i.agent, i.activity): i for i in result.timeline}
    # The person waits for the robot to stop, then reacts (jittered by at most 0.05 s).
    reaction = by["person", "reach"].start - by["robot", "reach"].end
    assert reaction == pytest.approx(person.reaction_time, abs=0.05 + 1e-9)
    # The gripper opens while they pull, and they take the object as it lets go.
    assert by["robot", "release"].start > by["person", "grasp_pull"].start
    assert by["robot", "release"].end == by["person", "grasp_pull"].end
    assert by["robot", "release"].end - by["robot", "release"].start == pytest.approx(
        robot.config.release_delay
    )


def test_same_inputs_give_the_same_handover_whatever_ran_before(robot: SimRobot) -> None:
    person = PersonTiming()
    first = robot.handover(params(), person, seed=11)
    robot.handover(params((1.0, -0.2, 0.15), v_max=0.8, f_min=23), replace(person, max_pull=5), 4)
    robot.handover(params((0.8, 0.2, 0.35), v_max=0.1), person, seed=5)
    again = robot.handover(params(), person, seed=11)
    assert again == first
    other_seed = robot.handover(params(), person, seed=12)
    assert other_seed.timeline != first.timeline  # the seed drives the person's jitter


def test_same_inputs_give_the_same_handover_in_another_process(robot: SimRobot) -> None:
    code = (
        "from opto_cli.robot import open_robot\n"
        "from opto_cli.robot.types import Controls, PersonTiming\n"
        "with open_robot() as r:\n"
        "    print(repr(r.handover(Controls(v_max=0.6, x=0.85, y=0.1, z=0.2, f_min=15), PersonTiming(), 9)))\n"
    )
    here = robot.handover(Controls(v_max=0.6, x=0.85, y=0.1, z=0.2, f_min=15), PersonTiming(), 9)
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONHASHSEED": "123"},
    )
    assert out.stdout.strip() == repr(here)


def test_a_target_out_of_reach_is_no_trajectory_not_an_error(robot: SimRobot) -> None:
    result = robot.handover(params((2.0, 0.0, 0.25)), PersonTiming(), seed=0)
    assert not result.success
    assert result.failure == "no_trajectory"
    assert result.timeline == ()
    assert math.dist(result.reached, (2.0, 0.0, 0.25)) > 0.5  # where the arm could get to
    # and the robot carries on as before
    assert robot.handover(params(), PersonTiming(), seed=0).success


def test_a_target_inside_the_table_is_no_trajectory(robot: SimRobot) -> None:
    """The arm could get there, but only through the table: no collision-free trajectory."""
    below_table = (robot.config.pick[0], robot.config.pick[1], -0.2)
    result = robot.handover(params(below_table), PersonTiming(), seed=0)
    assert result.failure == "no_trajectory"
    assert robot.reachable(below_table)[0] is False


def test_a_target_out_of_the_persons_reach_is_never_taken(robot: SimRobot) -> None:
    """Behind the robot: the arm gets there, the seated person cannot, and waits."""
    result = robot.handover(params((-0.5, 0.0, 0.3)), PersonTiming(), seed=0)
    assert result.failure == "no_release"
    assert math.dist(result.reached, (-0.5, 0.0, 0.3)) < 0.01
    assert [i.activity for i in intervals(result, "person")] == ["wait"]


def test_a_person_too_weak_for_f_min_ends_as_no_release(robot: SimRobot) -> None:
    result = robot.handover(params(f_min=23), PersonTiming(max_pull=20.0), seed=0)
    assert not result.success
    assert result.failure == "no_release"
    assert result.release_force == 0.0
    robot_tl = intervals(result, "robot")
    assert [i.activity for i in robot_tl] == ["pick", "move", "reach", "wait", "retract"]
    wait = robot_tl[3]
    assert wait.end - wait.start == pytest.approx(robot.config.release_timeout)
    assert [i.activity for i in intervals(result, "person")] == list(PERSON_ACTIVITIES)


def test_a_person_who_never_reaches_only_waits(robot: SimRobot) -> None:
    slow = PersonTiming(reaction_time=robot.config.release_timeout + 5)
    result = robot.handover(params(), slow, seed=0)
    assert result.failure == "no_release"
    assert [i.activity for i in intervals(result, "person")] == ["wait"]


def test_the_arm_touches_nothing_but_the_object(
    robot: SimRobot, quick_person: PersonTiming
) -> None:
    """No contact between the robot and the person, the table or the floor, checked every
    fifth step of handovers to the grid's corners at top speed."""
    sc = robot.scene
    others = {*sc.person, sc.table, sc.floor}
    touched: list[tuple[str, int]] = []

    def check(label: str) -> None:
        for contact in robot._p.getContactPoints(bodyA=sc.robot, physicsClientId=robot._c):
            if contact[2] in others:
                touched.append((label, contact[2]))

    for target in CORNERS:
        frames = {k: str(target) for k in range(1, 4000, 5)}
        result = robot.run(params(target, v_max=0.8), quick_person, 0, frames=frames, grab=check)
        assert result.success
    assert touched == []


@pytest.mark.parametrize(
    ("bad", "person"),
    [
        (Controls(v_max=0.0, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming()),
        (Controls(v_max=0.4, x=math.nan, y=0.0, z=0.25, f_min=17), PersonTiming()),
        (Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=-1), PersonTiming()),
        (Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming(reach_speed=0.0)),
    ],
)
def test_nonsense_values_are_a_clean_error(
    robot: SimRobot, bad: Controls, person: PersonTiming
) -> None:
    with pytest.raises(OptoError):
        robot.handover(bad, person, seed=0)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DISPLAY is an X11 matter")
def test_the_window_without_a_display_is_a_clean_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(OptoError, match="display"):
        open_robot(gui=True)


@pytest.fixture(scope="module")
def full_rate() -> Iterator[SimRobot]:
    with SimRobot(fast=False) as sim:
        yield sim


@pytest.mark.parametrize(
    ("target", "v_max", "f_min"),
    [((0.8, -0.2, 0.15), 0.8, 13.0), ((1.0, 0.2, 0.35), 0.1, 23.0), (CENTRE, 0.4, 17.0)],
)
def test_stepping_only_what_can_touch_keeps_the_full_rate_handover(
    robot: SimRobot,
    full_rate: SimRobot,
    target: tuple[float, float, float],
    v_max: float,
    f_min: float,
) -> None:
    """The fast run (kinematic free-space motion, stillness added to the clock) against every
    step at the full rate: peak speed within 5%, release force within 0.1 N, reached position
    within 1 mm, the same activities with boundaries within 2 steps."""
    assert robot.fast and not full_rate.fast
    p = params(target, v_max=v_max, f_min=f_min)
    fast, full = robot.handover(p, PersonTiming(), 5), full_rate.handover(p, PersonTiming(), 5)
    assert fast.success and full.success
    assert fast.peak_speed == pytest.approx(full.peak_speed, rel=0.05)
    assert fast.release_force == pytest.approx(full.release_force, abs=0.1)
    assert math.dist(fast.reached, full.reached) < 0.001
    assert [(i.agent, i.activity) for i in fast.timeline] == [
        (i.agent, i.activity) for i in full.timeline
    ]
    for a, b in zip(fast.timeline, full.timeline, strict=True):
        assert a.start == pytest.approx(b.start, abs=2.5 / 240)
        assert a.end == pytest.approx(b.end, abs=2.5 / 240)


def test_a_weak_pull_ends_the_same_fast_or_at_the_full_rate(
    robot: SimRobot, full_rate: SimRobot
) -> None:
    weak = PersonTiming(max_pull=10.0, pull_rate=40.0)
    fast, full = robot.handover(params(), weak, 2), full_rate.handover(params(), weak, 2)
    assert fast.failure == full.failure == "no_release"
    assert fast.timeline == full.timeline


def test_bounded_caches_change_no_result(robot: SimRobot, quick_person: PersonTiming) -> None:
    """A long-running server keeps a bounded number of plans and trajectories; one dropped and
    made again gives the very same handover."""
    a = Controls(v_max=0.5, x=0.9, y=0.1, z=0.25, f_min=15.0)
    b = Controls(v_max=0.3, x=0.85, y=-0.1, z=0.3, f_min=19.0)
    first = robot.handover(a, quick_person, 7)
    assert robot._planner is not None
    caches = (robot._reaches, robot._peaks, robot._retracts, robot._planner._plans)
    sizes = [c.size for c in caches]
    try:
        for c in caches:
            c.size = 1
        robot.handover(b, quick_person, 7)  # evicts a's entries
        assert all(len(c) <= 1 for c in caches)
        again = robot.handover(a, quick_person, 7)
    finally:
        for c, size in zip(caches, sizes, strict=True):
            c.size = size
    assert again == first


def test_the_release_delay_and_retract_speed_are_applied_and_recorded(robot: SimRobot) -> None:
    """`release_delay` is the `release` interval's length; `retract_speed` times the `retract`
    (faster: shorter); the defaults are the robot's `release_delay` and `move_speed`."""
    person = PersonTiming()
    base = robot.handover(params(), person, seed=3)
    assert (
        robot.handover(
            params().replace(
                release_delay=robot.config.release_delay, retract_speed=robot.config.move_speed
            ),
            person,
            seed=3,
        )
        == base
    )
    held = robot.handover(params().replace(release_delay=0.5), person, seed=3)
    fast = robot.handover(params().replace(retract_speed=0.8), person, seed=3)
    assert held.success and fast.success

    def span(result: HandoverResult, activity: str) -> float:
        (i,) = [i for i in intervals(result, "robot") if i.activity == activity]
        return i.end - i.start

    dt = robot.config.timestep
    assert span(held, "release") == pytest.approx(0.5, abs=dt / 2)
    assert span(base, "release") == pytest.approx(robot.config.release_delay, abs=dt / 2)
    assert span(fast, "release") == span(base, "release")
    assert span(fast, "retract") < 0.75 * span(base, "retract")
    assert span(fast, "reach") == span(base, "reach")


def test_a_closed_robots_twin_plans_for_the_next_as_a_new_one(quick_person: PersonTiming) -> None:
    """The IK twin of a closed robot is kept for the next robot of the same scene (not loaded
    again); it plans what a newly loaded twin plans, whatever the last one left it at."""
    from opto_cli.robot.sim import planner
    from opto_cli.robot.types import RobotConfig

    config = RobotConfig(pick=(0.62, 0.01, 0.1))  # a scene of this test's own (its caches too)
    request = (params((0.95, 0.15, 0.3), v_max=0.7), quick_person, 5)
    with SimRobot(config) as first:
        assert first._planner is not None
        client = first._planner._c
        fresh = first._planner.solve((0.9, -0.1, 0.2), None, planner.NEUTRAL)
        made = first.handover(*request)
    with SimRobot(config) as second:
        assert second._planner is not None and second._planner._c == client  # kept, reused
        assert second.handover(*request) == made
        kept = second._planner.solve((0.9, -0.1, 0.2), None, planner.NEUTRAL)
    assert kept == fresh
    with SimRobot(RobotConfig(pick=(0.62, -0.01, 0.1))) as other:  # another scene: its own
        assert other._planner is not None and other._planner._c != client
