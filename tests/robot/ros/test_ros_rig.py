"""The ROS path run for real on one ros-sim and bridge (`conftest.rig`): the tests that leave
the robot as they found it (the arm may stand elsewhere: a handover first moves it home). Those
that stop or restart the robot, or start a bridge of their own, are in test_ros.py and
test_ros_stops.py; the session an e-stop pauses, and the Sawyer arm's `robot check`, are in
test_ros_coarse.py, on a rig of its own. This module's rig is on `coarse_protocol` too: brisk and stepped at 120 Hz, half the
physics and messages of the paper's 240 Hz for each second of the robot's clock and shorter
handovers, which are most of these tests' CPU; what they judge holds at either step (a cancel
preempts the goal in flight and the arm stays stopped, a v_max 0.8 reach's peak whatever the
feedback's skew)."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import xmlrpc.client
from collections.abc import Iterator
from typing import Any

import pytest

from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.ros.sim_node import FEEDBACK_SKEW_PARAM
from opto_cli.robot.types import PersonTiming
from tests.robot.ros.conftest import ROOT, START, Master, Rig, Ros, coarse_protocol, rig_on
from tests.robot.ros.test_ros import Line, request

pytestmark = pytest.mark.slow  # every test here runs ROS processes


@pytest.fixture(scope="module")
def rig(ros_master: Master, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """This module's ros-sim and bridge (`conftest.rig`) on `coarse_protocol`."""
    yield from rig_on(ros_master, tmp_path_factory.mktemp("coarse-rig"), coarse_protocol)


def test_a_protocol_cancel_preempts_the_trajectory_goal_named_by_the_key(
    shared: Rig, ros: Ros
) -> None:
    url = shared.url
    goals = ros.start([sys.executable, "-c", GOALS], "goals")
    goals.wait_for("listening")
    key = "P9/S1/cancel/1"
    line = Line(url)
    line.send({"id": 1, "type": "hello", "protocol": 2, "client": "test"})
    assert line.read()["protocol"] == 2
    # a slow reach (1 cm/s: a minute of the robot's clock), cancelled once its goal is active
    line.send(
        {
            "id": 2,
            "type": "handover",
            "key": key,
            "params": {"v_max": 0.01, "x": 0.9, "y": 0.0, "z": 0.25, "f_min": 15.0},
            "person": vars(PersonTiming()),
            "seed": 1,
        }
    )
    activities = []
    while "reach" not in activities:
        reply = line.read()
        assert reply["type"] == "progress", reply
        activities.append(reply.get("activity"))
    goals.wait_for(rf'"id": "{key}/reach", "status": 1')  # ACTIVE on the driver
    line.send({"id": 3, "type": "cancel", "key": key})
    replies: list[dict[str, Any]] = []
    while {r["type"] for r in replies} != {"cancel", "result"}:  # each once, in either order
        reply = line.read()
        if reply["type"] != "progress":
            replies.append(reply)
    assert {"id": 3, "type": "cancel", "key": key, "state": "stopping"} in replies
    result = next(r for r in replies if r["type"] == "result")
    assert result["result"]["outcome"] == "cancelled", result
    assert "reach" in result["result"].get("detail", "")
    goals.wait_for(rf'"id": "{key}/reach", "status": 2')  # PREEMPTED on the driver
    assert "pick" in activities  # progress named the activities under way

    # the arm holds where it stopped; the next handover takes it from there through a reach
    # (the simulated person may have grasped the object the arm held out: a release may fail)
    again = RemoteRobot(parse_address(url))
    with again:
        after = again.handover_request(request("P9/S1/after/1"))
    assert after.failure in (None, "no_release"), after
    assert after.peak_speed > 0.3, after


GOALS = r"""
import json
from opto_cli.robot.ros import node
rospy = node.init("opto_test_goals")
from actionlib_msgs.msg import GoalStatusArray

seen = set()

def heard(msg):  # each goal id and status once, as the trajectory action reports them
    for s in msg.status_list:
        if (s.goal_id.id, s.status) not in seen:
            seen.add((s.goal_id.id, s.status))
            print(json.dumps({"id": s.goal_id.id, "status": s.status}), flush=True)

rospy.Subscriber("/robot/limb/right/follow_joint_trajectory/status", GoalStatusArray, heard)
print("listening", flush=True)
rospy.spin()
"""


CANCEL = r"""
import json, sys, time
from opto_cli.robot.ros import node
rospy = node.init("opto_test_cancel")
import actionlib
from control_msgs.msg import FollowJointTrajectoryAction, FollowJointTrajectoryGoal
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectoryPoint

latest = {}
rospy.Subscriber("/robot/joint_states", JointState,
                 lambda m: latest.update(q=list(m.position), t=m.header.stamp.to_sec()))
client = actionlib.SimpleActionClient("/robot/limb/right/follow_joint_trajectory",
                                      FollowJointTrajectoryAction)
node.wait_for_action(client, "trajectory", 60.0, "test")
while "q" not in latest:
    time.sleep(0.01)
q0 = latest["q"]
goal = FollowJointTrajectoryGoal()
goal.trajectory.joint_names = [f"right_j{k}" for k in range(7)]
far = list(q0); far[0] += 1.0  # the base joint, slowly: 60 s (robot's clock) for a radian
goal.trajectory.points = [JointTrajectoryPoint(positions=far, velocities=[0.0] * 7,
                                               time_from_start=rospy.Duration(60.0))]
client.send_goal(goal)
while abs(latest["q"][0] - q0[0]) < 0.02:  # moving
    time.sleep(0.01)
client.cancel_goal()
while client.get_state() not in (actionlib.GoalStatus.PREEMPTED, actionlib.GoalStatus.ABORTED):
    time.sleep(0.01)
state = actionlib.GoalStatus.to_string(client.get_state())
stopped_at, t_stop = latest["q"][0], latest["t"]
while latest["t"] < t_stop + 2.0:  # two seconds on the robot's clock
    time.sleep(0.01)
print(json.dumps({"state": state, "moved": stopped_at - q0[0], "after": latest["q"][0] - stopped_at}))
"""


def test_a_cancel_stops_the_trajectory_action(shared: Rig, ros: Ros) -> None:
    done = subprocess.run(
        [sys.executable, "-c", CANCEL],
        env=ros.env,
        capture_output=True,
        text=True,
        timeout=10 * START,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["state"] == "PREEMPTED"
    assert 0.02 <= report["moved"] < 0.9  # it had moved, and stopped well short of the goal
    assert abs(report["after"]) < 0.01  # and stays stopped


def test_a_skewed_controller_clock_changes_no_measured_peak(shared: Rig, ros: Ros) -> None:
    """A driver whose trajectory feedback is stamped 2 s ahead of its joint states, or 2 s
    behind (ros-sim's `/opto_sim/feedback_skew`): the bridge measures each motion on the joint
    states' clock, so the peak of a v_max 0.8 reach is the unskewed one's within 3% and every
    interval of the robot's timeline is where the arm moved (none negative, in order)."""
    master: Any = xmlrpc.client.ServerProxy(ros.uri)
    peaks: dict[float, float] = {}
    robot = RemoteRobot(parse_address(shared.url))
    try:
        with robot:
            for skew in (0.0, 2.0, -2.0):
                assert master.setParam("/opto_test", FEEDBACK_SKEW_PARAM, skew)[0] == 1
                result = robot.handover_request(request(f"P9/S1/skew/{skew:+g}", v_max="0.8"))
                assert result.success, (skew, result)
                mine = [i for i in result.timeline if i.agent == "robot"]
                assert [i.activity for i in mine][:3] == ["pick", "move", "reach"], result
                assert all(0 <= i.start <= i.end for i in mine), (skew, result)
                assert all(a.end <= b.start + 1e-9 for a, b in itertools.pairwise(mine)), result
                peaks[skew] = result.peak_speed
    finally:
        master.setParam("/opto_test", FEEDBACK_SKEW_PARAM, 0.0)
    assert abs(peaks[0.0] - 0.8) <= 0.15 * 0.8, peaks
    for skew in (2.0, -2.0):
        assert abs(peaks[skew] - peaks[0.0]) <= 0.03 * peaks[0.0], peaks
