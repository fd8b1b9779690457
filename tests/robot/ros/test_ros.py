"""The ROS path run for real: a ROS 1 master, `opto robot ros-sim` (the simulated Sawyer as a
ROS robot behind Intera's names) and `opto robot ros-bridge` in between, driven by a session."""

from __future__ import annotations

import csv
import itertools
import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.types import Controls, HandoverRequest, PersonTiming
from opto_cli.session import Outcome, run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.vocab import ACTIVITIES, CHOICES, EVENTS_TABLE, HANDOVERS
from tests.robot.ros.conftest import ROOT, START, Ros
from tests.robot.test_remote import short_protocol_text

pytestmark = pytest.mark.slow  # every test here runs ROS processes
runner = CliRunner()
SEED = 3


@pytest.fixture
def short(tmp_path: Path) -> Protocol:
    path = tmp_path / "short.toml"
    path.write_text(short_protocol_text(), encoding="utf-8")
    return load_protocol(path)


def rows(session: Path, name: str) -> list[dict[str, str]]:
    path = session / name
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def session_through(
    short: Protocol, data: Path, url: str, resume: bool = False, clear: bool = False
) -> Outcome:
    who = participant.draw(short, SEED)
    return run_session(
        short,
        data,
        "P1",
        lambda skip: SimulatedAnswers(who),
        seed=SEED,
        robot_factory=lambda config, gui=False: RemoteRobot(parse_address(url)),
        resume=resume,
        robot_clear=clear,
    )


def measured_as_asked(row: dict[str, str]) -> None:
    """A successful handover's peak speed (from the joint states) and release force (from the
    wrist force) against what was asked."""
    assert row["success"] == "true", row
    v_max, peak = Decimal(row["v_max"]), Decimal(row["peak_speed"])
    assert abs(peak - v_max) <= Decimal("0.15") * v_max, row
    f_min, force = Decimal(row["f_min"]), Decimal(row["release_force"])
    assert abs(force - f_min) <= 2, row


def when_rows(session: Path, count: int, then: Any) -> threading.Thread:
    """Call `then()` once the session has recorded `count` handovers."""

    def watch() -> None:
        deadline = time.monotonic() + 10 * START
        while len(rows(session, HANDOVERS)) < count and time.monotonic() < deadline:
            time.sleep(0.05)
        then()

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_check_passes_and_a_session_survives_the_robot_dying(
    ros: Ros, short: Protocol, tmp_path: Path
) -> None:
    sim = ros.sim()
    bridge, url = ros.bridge()

    checked = runner.invoke(app, ["robot", "check", url, "--yes"])
    assert checked.exit_code == 0, checked.output
    assert re.search(r"All \d+ checks passed", checked.output), checked.output

    # a session; ros-sim is killed (SIGKILL: no goodbye) once three handovers are recorded
    data = tmp_path / "data"
    session = data / "P1" / "S1"
    killer = when_rows(session, 3, lambda: sim.stop(signal.SIGKILL))
    paused = session_through(short, data, url)
    killer.join(START)
    assert paused.status == "paused", paused.message
    assert "safety stop: controller_fault" in paused.message, paused.message
    assert "/robot/joint_states" in paused.message  # the bridge says what it lost
    before = rows(session, HANDOVERS)
    chosen = rows(session, CHOICES)
    assert len(before) >= 4
    assert before[-1]["failure"] == "controller_fault"  # the handover the kill cut short

    ros.sim()  # the robot is back: a new scene, on a clock that starts again
    with pytest.raises(OptoError, match="confirm that the robot is clear"):
        session_through(short, data, url, resume=True)  # nobody has confirmed it
    resumed = session_through(short, data, url, resume=True, clear=True)
    assert resumed.status == "complete", resumed.message
    after = rows(session, HANDOVERS)
    assert after[: len(before)] == before  # nothing recorded is changed or lost
    assert [int(r["handover"]) for r in after] == list(range(1, len(after) + 1))  # none twice
    keys = [(r["phase"], r["comparison"], r["trial"], r["slot"], r["attempt"]) for r in after]
    assert len(set(keys)) == len(keys)
    assert rows(session, CHOICES)[: len(chosen)] == chosen  # the answers given stand
    assert [r["failure"] for r in after].count("controller_fault") == 1
    for r in after:
        if r["failure"] != "controller_fault":
            measured_as_asked(r)
    reaches = [a for a in rows(session, ACTIVITIES) if a["activity"] == "reach"]
    assert {a["agent"] for a in reaches} == {"robot", "person"}  # both sides' timelines
    events = [e["event"] for e in rows(session, EVENTS_TABLE)]
    assert "pause" in events and "resume" in events
    assert bridge.proc.poll() is None  # the bridge rode it out


def test_an_estop_on_the_robot_state_topic_pauses_the_session(
    ros: Ros, short: Protocol, tmp_path: Path
) -> None:
    ros.sim()
    _, url = ros.bridge()
    data = tmp_path / "data"
    session = data / "P1" / "S1"
    stopper = when_rows(session, 2, lambda: ros.call("/opto_sim/estop"))
    outcome = session_through(short, data, url)
    stopper.join(START)
    assert outcome.status == "paused", outcome.message
    assert "safety stop: estop" in outcome.message and "/robot/state" in outcome.message
    stops = [r for r in rows(session, HANDOVERS) if r["failure"] == "estop"]
    assert len(stops) == 1  # the session stopped at the first
    pause = rows(session, EVENTS_TABLE)[-1]
    assert pause["event"] == "pause" and "estop" in pause["detail"]

    ros.call("/opto_sim/release_estop")
    time.sleep(1.0)  # the released state reaches the bridge (10 Hz on the robot's clock)
    done = session_through(short, data, url, resume=True, clear=True)
    assert done.status == "complete", done.message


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


def request(key: str, v_max: str = "0.4") -> HandoverRequest:
    params = Controls(v_max=float(v_max), x=0.9, y=0.0, z=0.25, f_min=15.0)
    return HandoverRequest(params, PersonTiming(), 1, key)


class Line:
    """A raw robot-protocol connection: one JSON object a line each way."""

    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("tcp://").split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=START)
        self.file = self.sock.makefile("rb")

    def send(self, message: dict[str, Any]) -> None:
        self.sock.sendall(json.dumps(message).encode() + b"\n")

    def read(self) -> dict[str, Any]:
        line = self.file.readline()
        assert line, "the server closed the connection"
        message: dict[str, Any] = json.loads(line)
        return message


def test_a_protocol_cancel_preempts_the_trajectory_goal_named_by_the_key(ros: Ros) -> None:
    ros.sim()
    _, url = ros.bridge()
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


def test_an_estop_on_the_robot_state_topic_stops_handovers_until_released(ros: Ros) -> None:
    ros.sim()
    ros.call("/opto_sim/estop")  # before the bridge: it hears the stop with the first state
    _, url = ros.bridge()
    robot = RemoteRobot(parse_address(url))
    with robot:
        stopped = robot.handover_request(request("P9/S1/estop/1"))
        assert stopped.failure == "estop", stopped
        assert "/robot/state" in stopped.detail, stopped
        assert robot.handover_request(request("P9/S1/estop/2")).failure == "estop"
        ros.call("/opto_sim/release_estop")
        deadline = time.monotonic() + START
        for k in itertools.count(1):  # until the released state reaches the bridge
            result = robot.handover_request(request(f"P9/S1/released/{k}"))
            if result.failure != "estop" or time.monotonic() > deadline:
                break
    assert result.success, result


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


def test_a_cancel_stops_the_trajectory_action(ros: Ros) -> None:
    ros.sim()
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


def test_a_wrong_topic_in_the_arm_file_is_one_message_naming_it(ros: Ros, tmp_path: Path) -> None:
    ros.sim()
    text = (ROOT / "protocols" / "arms" / "sawyer.toml").read_text(encoding="utf-8")
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(text.replace('"/robot/joint_states"', '"/robot/joint_statez"'))
    done = subprocess.run(
        [str(Path(sys.executable).with_name("opto")), "robot", "ros-bridge", "--arm", str(wrong),
         "--port", "0", "--wait", "1"],
        env=ros.env, capture_output=True, text=True, timeout=START,
    )  # fmt: skip
    out = done.stdout + done.stderr
    assert done.returncode == 2, out
    assert "Traceback" not in out
    assert out.count("Error:") == 1
    assert "joints.states = '/robot/joint_statez': no topic of that name" in out
    assert "follow_joint_trajectory" not in out.split("Error:")[1].split("\n")[0]  # only it


def test_a_ros_control_arm_passes_the_check(ros: Ros, tmp_path: Path) -> None:
    """The generic arm file's interfaces (a GripperCommand action, a WrenchStamped, a Bool
    e-stop, the URDF from /robot_description) against ros-sim serving the same names."""
    text = (ROOT / "protocols" / "arms" / "ros_control.toml").read_text(encoding="utf-8")
    text = text.replace('tool_link = "tool0"', 'tool_link = "right_hand"')
    text = text.replace("rest = []", "rest = [0.00, -1.18, 0.00, 2.18, 0.00, 0.57, 3.3161]")
    arm = tmp_path / "generic.toml"
    arm.write_text(text, encoding="utf-8")
    ros.sim("--arm", str(arm))
    _, url = ros.bridge("--arm", str(arm))
    checked = runner.invoke(app, ["robot", "check", url, "--yes"])
    assert checked.exit_code == 0, checked.output
    assert re.search(r"All \d+ checks passed", checked.output), checked.output
