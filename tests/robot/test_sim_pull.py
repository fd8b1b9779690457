"""The extrapolated pull (`SimRobot(pull="extrapolated")`, `opto simulate power`'s default):
the pull stepped for its first 0.1 s and the rest computed. It is held to stated tolerances of
the stepped robot on the same seeds, not to the bit:

- the same outcome, target, reached position and peak speed (those come before the pull);
- the same activities in the same order, each boundary within one physics step (1/240 s): the
  release can come a step early or late where the pull crosses F_min within the wrist reading's
  drift (2e-4 N) of a step's boundary;
- the release force within 1e-3 N when the release is on the same step (within one step's
  pull, when it is not);
- a whole session's choices, tuned values and evaluation equal (the simulated participant
  answers from the values shown, never from the physics).
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterator
from pathlib import Path

import pytest

from opto_cli.errors import OptoError
from opto_cli.robot.sim import SimRobot, episode
from opto_cli.robot.types import Controls, HandoverResult, PersonTiming, RobotConfig
from tests.conftest import StudyOut

STEP = RobotConfig().timestep
TARGETS = [*itertools.product([0.8, 1.0], [-0.2, 0.2], [0.15, 0.35]), (0.9, 0.05, 0.25)]
_rng = random.Random(23)
CASES = [
    (
        Controls(
            v_max=_rng.choice([0.1, 0.3, 0.5, 0.8]),
            x=_rng.uniform(0.8, 1.0),
            y=_rng.uniform(-0.2, 0.2),
            z=_rng.uniform(0.15, 0.35),
            f_min=_rng.uniform(13, 23),
        ),
        PersonTiming(
            reaction_time=_rng.uniform(0.3, 0.9),
            reach_speed=_rng.uniform(0.3, 0.7),
            pull_rate=_rng.uniform(8, 30),
            max_pull=_rng.choice([45.0, 30.0, 24.0, 12.0]),
        ),
        i,
    )
    for i in range(60)
] + [
    (
        Controls(v_max=0.1 + 0.1 * (i % 8), x=x, y=y, z=z, f_min=13.0 + 2 * (i % 6)),
        PersonTiming(),
        500 + i,
    )
    for i, (x, y, z) in enumerate(TARGETS)
]


@pytest.fixture(scope="module")
def robots(robot: SimRobot) -> Iterator[tuple[SimRobot, SimRobot]]:
    """An extrapolating robot, and the test session's stepped one (`robot`, open already for
    the other robot tests: a handover depends only on its inputs, whatever ran before)."""
    assert robot.pull == "stepped" and robot.fast
    with SimRobot(pull="extrapolated") as quick:
        yield quick, robot


Runs = tuple[list[tuple[HandoverResult, HandoverResult, float]], list[tuple[int, int]]]


@pytest.fixture(scope="module")
def runs(robots: tuple[SimRobot, SimRobot]) -> Runs:
    """Each case on both robots, once for the module: the results (with the case's pull in a
    step) and the physics steps each robot stepped for it."""
    quick, stepped = robots
    counts = {"steps": 0}
    tick = episode.Episode.tick

    def counted(self: episode.Episode) -> None:
        counts["steps"] += 1
        tick(self)

    def run(
        robot: SimRobot, case: tuple[Controls, PersonTiming, int]
    ) -> tuple[HandoverResult, int]:
        counts["steps"] = 0
        result = robot.handover(*case)
        return result, counts["steps"]

    results, steps = [], []
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(episode.Episode, "tick", counted)
        for case in CASES:
            (got, got_steps), (want, want_steps) = run(quick, case), run(stepped, case)
            results.append((got, want, case[1].pull_rate * STEP))
            steps.append((got_steps, want_steps))
    return results, steps


@pytest.fixture(scope="module")
def results(runs: Runs) -> list[tuple[HandoverResult, HandoverResult, float]]:
    return runs[0]


def _starts(result: HandoverResult, activity: str) -> float:
    (interval,) = [i for i in result.timeline if i.agent == "robot" and i.activity == activity]
    return interval.start


def test_each_handover_is_the_stepped_one_within_the_tolerances(
    results: list[tuple[HandoverResult, HandoverResult, float]],
) -> None:
    """Over the 69 cases: 60 drawn (46 released, 14 no_release) and Table I's corners and
    centre. Twice as many drawn (as before) released 101, each on the same step as stepped:
    more cases repeat what these show, at twice the cost."""
    same_step = 0
    released = 0
    for got, want, pull_step in results:
        assert (got.success, got.failure, got.target) == (want.success, want.failure, want.target)
        assert (got.reached, got.peak_speed) == (want.reached, want.peak_speed)
        assert [(i.agent, i.activity) for i in got.timeline] == [
            (i.agent, i.activity) for i in want.timeline
        ]
        for a, b in zip(got.timeline, want.timeline, strict=True):
            assert abs(a.start - b.start) <= STEP * 1.001 and abs(a.end - b.end) <= STEP * 1.001
        if want.success:
            released += 1
            if _starts(got, "release") == _starts(want, "release"):
                same_step += 1
                assert got.release_force == pytest.approx(want.release_force, abs=1e-3)
            else:
                assert abs(got.release_force - want.release_force) <= pull_step + 1e-3
    failures = {want.failure for _, want, _ in results}
    assert None in failures and "no_release" in failures  # both ends of the pull are covered
    assert released > 40 and same_step >= 0.95 * released  # measured: 55 of 55


def test_most_of_the_physics_is_skipped(runs: Runs) -> None:
    """Over the first 30 cases (counted as `runs` ran them)."""
    counted = runs[1][:30]
    assert len(counted) == 30
    quick, stepped = sum(q for q, _ in counted), sum(s for _, s in counted)
    assert 0 < quick < stepped / 5


def test_a_handover_that_comes_near_is_stepped_to_the_bit(
    robots: tuple[SimRobot, SimRobot], runs: Runs, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Nothing is extrapolated while anything is near (collision detection on): the model holds
    only for an arm and object that touch nothing. (The stepped robot's results are those
    `runs` made: the same inputs give the same handover whatever ran before.)"""
    quick, _ = robots
    monkeypatch.setattr(quick, "_clear", lambda distance: False)
    for case, (_, want, _) in zip(CASES[:10], runs[0][:10], strict=True):
        assert quick.handover(*case) == want


def test_an_unknown_pull_is_refused() -> None:
    with pytest.raises(OptoError, match="unknown pull 'guessed'"):
        SimRobot(pull="guessed")


@pytest.mark.slow
def test_a_session_answers_as_on_the_stepped_robot(
    default_session: tuple[Path, str], extrapolated_run: StudyOut
) -> None:
    """The same choices, tuned values and evaluation; each handover's and activity's numbers
    within a step (a handover's start on the session's clock within the steps its earlier
    handovers drifted), the release force within a step's pull. The stepped pull's session is
    the default robot's (`default_session`), the extrapolated one the same cohort member's
    in `extrapolated_run` (the one-person replication test_replicate judges)."""
    from opto_cli.session import storage
    from opto_cli.simulation import cohort
    from tests.robot.conftest import DEFAULT_SEED
    from tests.test_cohort import recorded

    (member,) = cohort.members(1, DEFAULT_SEED)
    folder, participant = default_session
    assert member.participant == participant
    extrapolated = extrapolated_run.out / "cohort_1"
    assert [s.status for s in storage.sessions(extrapolated / participant)] == ["complete"]
    quick = recorded(extrapolated, member.participant)
    stepped = recorded(folder, participant)
    for table in ("choices.csv", "tuned.csv", "evaluation.csv"):
        assert quick[table] == stepped[table], table
    assert len(quick["handovers.csv"]) == len(stepped["handovers.csv"]) > 50
    drift = 0.0  # how far apart the two sessions' clocks have come
    header = stepped["handovers.csv"][0]
    for a, b in zip(quick["handovers.csv"][1:], stepped["handovers.csv"][1:], strict=True):
        row = dict(zip(header, zip(a, b, strict=True), strict=True))
        for name, (x, y) in row.items():
            if x == y:
                continue
            gap = abs(float(x) - float(y))  # words (phase, failure) never differ
            limit = {"release_force": 0.2, "sim_start": drift}.get(name, STEP)
            assert gap <= limit + 1e-6, (name, x, y)
        drift += abs(float(row["duration"][0]) - float(row["duration"][1]))
    header = stepped["activities.csv"][0]
    assert len(quick["activities.csv"]) == len(stepped["activities.csv"])
    for a, b in zip(quick["activities.csv"][1:], stepped["activities.csv"][1:], strict=True):
        for name, x, y in zip(header, a, b, strict=True):
            assert x == y or abs(float(x) - float(y)) <= STEP + 1e-6, (name, x, y)
    (info,) = storage.sessions(extrapolated / member.participant)
    assert [run["pull"] for run in info.meta["runs"]] == ["extrapolated"]
    assert info.meta["seed"] == member.seed
