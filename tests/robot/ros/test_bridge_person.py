"""The person's part of a handover on a ROS arm begins with their reach. After a cancelled
handover a person may still be putting the object back when the next begins; their `restore`
(begun after the next handover's start) is not the next handover's: a timeline holding it came
out of order (`person reach ... after restore`) and the handover was rejected."""

from __future__ import annotations

from opto_cli.robot.ros.feeds import this_handovers


def test_a_restore_left_over_from_a_cancelled_handover_is_not_this_ones() -> None:
    heard = [
        ("reach", 1.0, 2.0),  # the cancelled handover's, before this one began at 3.0
        ("grasp_pull", 2.0, 3.2),
        ("restore", 3.2, 5.0),  # they gave up as this handover's arm began to move
        ("restore", 12.0, 15.0),
        ("grasp_pull", 10.0, 12.0),
        ("reach", 8.6, 10.0),
    ]
    assert this_handovers(heard, 3.0) == [
        ("reach", 8.6, 10.0),
        ("grasp_pull", 10.0, 12.0),
        ("restore", 12.0, 15.0),
    ]


def test_without_a_reach_the_person_did_nothing_in_this_handover() -> None:
    assert this_handovers([("restore", 3.5, 6.0)], 3.0) == []
    assert this_handovers([], 3.0) == []
