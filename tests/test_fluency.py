"""Hoffman's fluency metrics on small timelines worked out by hand."""

from __future__ import annotations

import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from opto_cli.analysis import fluency
from opto_cli.analysis.fluency import block_fluency, handoff_gaps, intersection, metrics, union


def test_turn_taking_with_gaps() -> None:
    # Robot acts 0-2, person 3-5, robot 5.5-7; the block lasts 8 s.
    # Robot active 3.5 s, person 2 s, never both; hand-off gaps: 2-3 (robot -> person, 1 s)
    # and 5-5.5 (person -> robot, 0.5 s); 7-8 is idle time after the last activity, not a delay.
    f = metrics([(0, 2), (5.5, 7)], [(3, 5)], 8)
    assert f.r_idle == pytest.approx(4.5 / 8)
    assert f.h_idle == pytest.approx(6 / 8)
    assert f.c_act == 0
    assert f.f_del == pytest.approx(1.5 / 8)


def test_overlap_counts_as_concurrent_and_zero_delay() -> None:
    # The person starts at 3 before the robot ends at 4: 1 s concurrent, no functional delay.
    f = metrics([(0, 4)], [(3, 6)], 6)
    assert f.r_idle == pytest.approx(2 / 6)
    assert f.h_idle == pytest.approx(3 / 6)
    assert f.c_act == pytest.approx(1 / 6)
    assert f.f_del == 0


def test_an_agent_that_never_waits() -> None:
    # The robot is busy the whole 10 s (two touching activities); the person twice for 2 s.
    f = metrics([(0, 3), (3, 10)], [(2, 4), (6, 8)], 10)
    assert f.r_idle == 0
    assert f.h_idle == pytest.approx(6 / 10)
    assert f.c_act == pytest.approx(4 / 10)
    assert f.f_del == 0


def test_a_pause_between_ones_own_activities_is_not_a_functional_delay() -> None:
    # Robot 0-1 and 2-3, the person never acts: the 1-2 gap is the robot's own pause.
    f = metrics([(0, 1), (2, 3)], [], 3)
    assert f.r_idle == pytest.approx(1 / 3)
    assert f.h_idle == 1
    assert f.f_del == 0


def test_leading_and_trailing_idle_time_is_not_a_delay() -> None:
    # Nobody acts 0-1; person 1-2; robot 2.5-3; nobody 3-5.
    f = metrics([(2.5, 3)], [(1, 2)], 5)
    assert f.f_del == pytest.approx(0.5 / 5)


def test_overlapping_intervals_of_one_agent_count_once() -> None:
    # Person reach 1-3 and grasp_pull 2-4 overlap: 3 s active, not 4.
    f = metrics([], [(1, 3), (2, 4)], 5)
    assert f.h_idle == pytest.approx(2 / 5)


def test_intervals_are_clipped_to_the_task_time() -> None:
    f = metrics([(-1, 2), (3, 9)], [], 4)
    assert f.r_idle == pytest.approx(1 / 4)


def test_interval_helpers() -> None:
    assert union([(3, 4), (0, 1), (1, 2), (5, 5)]) == [(0, 2), (3, 4)]
    assert intersection([(0, 2), (3, 6)], [(1, 4)]) == [(1, 2), (3, 4)]
    assert handoff_gaps([(0, 1)], [(2, 3)]) == [(1, 2)]
    assert handoff_gaps([(0, 1), (2, 3)], []) == []


def test_task_time_must_be_positive() -> None:
    with pytest.raises(ValueError, match="positive"):
        metrics([], [], 0)


def _frames(rows: list[tuple[int, str, str, float, float]], durations: dict[int, float]):
    handovers = pd.DataFrame(
        {"block": "b", "handover": list(durations), "duration": list(durations.values())}
    )
    activities = pd.DataFrame(rows, columns=["handover", "agent", "activity", "start", "end"])
    return handovers, activities.assign(block="b")


def test_wait_intervals_are_idle_and_handovers_are_concatenated() -> None:
    # Handover 1 (4 s): robot reach 0-2, robot wait 2-4, person wait 0-4.
    # Handover 2 (4 s): person reach 0-1 (8 s block clock: 4-5), robot retract 1-3 (5-7).
    # Robot active 2 + 2 = 4 of 8; person 1 of 8; never both.
    # Hand-offs: robot ends 2, person starts 4 (2 s, across the handovers' boundary);
    # person ends 5, robot starts 5 (no gap).
    handovers, activities = _frames(
        [
            (1, "robot", "reach", 0, 2),
            (1, "robot", "wait", 2, 4),
            (1, "person", "wait", 0, 4),
            (2, "person", "reach", 0, 1),
            (2, "robot", "retract", 1, 3),
        ],
        {1: 4.0, 2: 4.0},
    )
    out = block_fluency(handovers, activities, ["block"])
    row = out.iloc[0]
    assert row["handovers"] == 2
    assert row["task_time"] == 8
    assert row["r_idle"] == pytest.approx(4 / 8)
    assert row["h_idle"] == pytest.approx(7 / 8)
    assert row["c_act"] == 0
    assert row["f_del"] == pytest.approx(2 / 8)


def test_blocks_are_kept_apart_and_ordered_by_handover() -> None:
    handovers = pd.DataFrame(
        {"who": ["A", "A", "B"], "handover": [2, 1, 1], "duration": [2.0, 1.0, 5.0]}
    )
    activities = pd.DataFrame(
        {
            "who": ["A", "A", "B"],
            "handover": [1, 2, 1],
            "agent": ["robot", "person", "robot"],
            "activity": ["pick", "reach", "move"],
            "start": [0.0, 0.5, 0.0],
            "end": [1.0, 2.0, 5.0],
        }
    )
    out = block_fluency(handovers, activities, ["who"]).set_index("who")
    # A: handover 1 (1 s) then 2 (2 s): robot 0-1, person 1.5-3 -> gap 1-1.5 robot -> person.
    assert out.loc["A", "task_time"] == 3
    assert out.loc["A", "r_idle"] == pytest.approx(2 / 3)
    assert out.loc["A", "h_idle"] == pytest.approx(1.5 / 3)
    assert out.loc["A", "f_del"] == pytest.approx(0.5 / 3)
    assert out.loc["B", "r_idle"] == 0
    assert out.loc["B", "h_idle"] == 1


intervals = st.lists(
    st.tuples(st.floats(0, 10), st.floats(0, 10)).map(lambda t: (min(t), max(t))), max_size=8
)


@given(intervals, intervals, st.floats(0.5, 12))
def test_metrics_are_shares_that_add_up(robot, person, task_time) -> None:
    f = metrics(robot, person, task_time)
    for value in (f.r_idle, f.h_idle, f.c_act, f.f_del):
        assert -1e-9 <= value <= 1 + 1e-9
    # Concurrent time is within each agent's active time; delays are within both-idle time.
    assert f.c_act <= (1 - f.r_idle) + 1e-9
    assert f.c_act <= (1 - f.h_idle) + 1e-9
    both_idle = 1 - ((1 - f.r_idle) + (1 - f.h_idle) - f.c_act)
    assert f.f_del <= both_idle + 1e-9


def test_metric_names() -> None:
    assert fluency.METRICS == ("r_idle", "h_idle", "c_act", "f_del")
