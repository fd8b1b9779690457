"""The ROS path run for real on one ros-sim and bridge of this module's (`conftest.rig`, on
`check_protocol`): brisk and stepped at 80 Hz, a third of the physics and messages of the paper's
240 Hz for each second of the robot's clock, which is most of these tests' CPU. The release
within 0.05 s of release_delay holds at that step (a force sample is 0.025 s; ros-sim's lockstep
holds under load). One rig for the module's ten tests, not one for the Sawyer's check and
sessions and another for the controls (test_ros_controls.py's, once a module of its own on the
same rig: a ros-sim and a bridge started and stopped fewer).

In order: an idle ros-sim's clock (the rig as it started), its action servers' status lists, the
Sawyer arm's `robot check` (as test_ros.py's checks of the other arms, at 80 Hz); then the tests
that leave the robot as they found it (the arm may stand elsewhere: a handover first moves it
home): the bridge's seven controls, `opto run --simulated` of protocols/seven-parameters.toml made
brisk (`brisk_short`: the few parameters that show the point, narrow ranges, no practice, one
evaluation trial, the brisk person), one session; a protocol that asks more of a control than the
arm gives is refused before it starts, naming it; a cancel preempts the goal in flight and the arm
stays stopped; a v_max 0.8 reach's peak is the same whatever the feedback's skew. Then the
sessions, which time no release (the seven-parameter session does): a session paused by an e-stop
on /robot/state and resumed once it is released (the pause at the first stop, its records, the
resumed session's end), and `opto run --simulated` of protocols/objects.toml made brisk, each row's
object recorded and measured as asked while ros-sim holds each box's mass. The objects session
leaves ros-sim holding the glass again only at the next handover without an object: it is this
module's last test. Those that stop or restart the robot, or start a bridge of their own, are in
test_ros.py and test_ros_stops.py."""

from __future__ import annotations

import itertools
import json
import re
import struct
import subprocess
import sys
import threading
import time
import xmlrpc.client
from collections import defaultdict
from collections.abc import Generator, Iterator
from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest

from opto_cli.cli import app
from opto_cli.protocol import load_protocol
from opto_cli.robot.conformance import RELEASE_TOLERANCE
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.ros.sim_node import FEEDBACK_SKEW_PARAM, STATUS_LIST_TIMEOUT
from opto_cli.robot.types import PersonTiming
from opto_cli.vocab import ACTIVITIES, EVENTS_TABLE, HANDOVERS
from tests.robot.ros.conftest import (
    BRISK_PERSON,
    RATE,
    ROOT,
    START,
    Master,
    Rig,
    Ros,
    check_protocol,
    rig_on,
)
from tests.robot.ros.test_ros import (
    Line,
    Subscription,
    brief_protocol,
    measured_as_asked,
    request,
    rows,
    runner,
    session_through,
    trigger,
    when_rows,
)

pytestmark = pytest.mark.slow  # every test here runs ROS processes


@pytest.fixture(scope="module")
def rig(ros_master: Master, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """This module's ros-sim and bridge (`conftest.rig`) on `check_protocol`: the robot's own
    moves brisk (0.8 m/s outside the reach), stepped at 80 Hz."""
    yield from rig_on(ros_master, tmp_path_factory.mktemp("check-rig"), check_protocol)


CLOCK_MD5 = "a9c97c1d230cfc112e270351a944ee47"  # rosgraph_msgs/Clock, as genpy sums it


def clock_stamps(ros: Ros) -> Generator[float, None, None]:
    """ros-sim's /clock subscribed from this process (`test_ros.Subscription`): each message's
    stamp (s) as it comes."""
    clock = Subscription(ros, "/clock", "rosgraph_msgs/Clock", CLOCK_MD5)
    try:
        for data in clock.messages():
            secs, nsecs = struct.unpack("<2I", data)
            yield secs + nsecs / 1e9
    finally:
        clock.close()


def _narrowed(text: str, name: str, low: str, high: str, practice: str) -> str:
    head = f"[parameters.{name}]\n"
    at = text.index(head)
    end = text.index("\n[", at + len(head))
    block = re.sub(r'\nmin = "[^"]*"', f'\nmin = "{low}"', text[at:end])
    block = re.sub(r'\nmax = "[^"]*"', f'\nmax = "{high}"', block)
    block = re.sub(r'\npractice = "[^"]*"', f'\npractice = "{practice}"', block)
    return text[:at] + block + text[end:]


def brisk_short(
    folder: Path,
    shipped: str,
    order: list[str],
    trial: str,
    ranges: dict[str, tuple[str, str, str]],
) -> Path:
    """A shipped protocol tuning `order` only (no group), each over `ranges` (min, max,
    practice), without practice handovers, one evaluation trial of `trial` a step away, and
    the brisk person of `conftest.brisk_protocol`: ten handovers instead of a hundred."""
    text = (ROOT / "protocols" / shipped).read_text(encoding="utf-8")
    text = text.replace("before = 5\nafter = 5", "before = 0\nafter = 0", 1)
    text = re.sub(r'\norder = \["v_max", [^\]]*\]', "\norder = " + json.dumps(order), text, count=1)
    text = re.sub(r"\n\[oa\.groups\.position\]\n.*?\n\n", "\n\n", text, count=1, flags=re.S)
    one = f'trials = [\n  {{ parameter = "{trial}", steps = "1" }},\n]'
    text = re.sub(r"trials = \[.*?\n\]", one, text, count=1, flags=re.S)
    for name, (low, high, practice) in ranges.items():
        text = _narrowed(text, name, low, high, practice)
    text = text.replace("reaction_time = 0.6\n", BRISK_PERSON, 1)
    assert "before = 0" in text and BRISK_PERSON in text and "\n[oa.groups" not in text
    path = folder / f"brisk-{shipped}"
    path.write_text(text, encoding="utf-8")
    load_protocol(path)  # it validates
    return path


def opto_run(protocol: Path, data: Path, participant: str, url: str) -> tuple[int, str]:
    args = ["run", "--participant", participant, "--data", str(data), "--simulated"]
    args += ["--seed", "3", "--protocol", str(protocol), "--robot", url]
    done = runner.invoke(app, args, env={"COLUMNS": "120"})
    return done.exit_code, done.output


def robot_intervals(session: Path, activity: str) -> dict[int, float]:
    """Each handover's robot `activity`: how long it took (activities.csv)."""
    return {
        int(a["handover"]): float(a["end"]) - float(a["start"])
        for a in rows(session, ACTIVITIES)
        if a["agent"] == "robot" and a["activity"] == activity
    }


def test_an_idle_ros_sim_runs_its_clock_at_real_time_at_most(shared: Rig) -> None:
    """Nothing goes on before the first handover (no goal, nothing held, the person at rest):
    ros-sim's clock runs at real time at most (`sim_arm.IDLE_RATE`), not at the rig's --rate
    20 (flat out on a busy machine), so that an idle ros-sim is no busy core. The module's
    first test: the rig as it started."""
    stamps = clock_stamps(shared.ros)
    try:
        first, began = next(stamps), time.monotonic()
        while (took := time.monotonic() - began) < 2.0:
            last = next(stamps)
    finally:
        stamps.close()
    assert first < last <= first + 1.25 * took + 0.25, (first, last, took)


def test_ros_sim_lists_a_finished_goal_for_5_s_of_real_time(shared: Rig) -> None:
    """Each of ros-sim's action servers keeps a finished goal in its status list 5 s of real
    time, its `rate` times that on the ROS clock it runs: at actionlib's 5 s of /clock (a
    quarter second here) a bridge that read the statuses late took its goal for lost and logged
    "Got a result when we were already in the DONE state" over the Sawyer's check."""
    master: Any = xmlrpc.client.ServerProxy(shared.ros.uri)
    action = "/robot/limb/right/follow_joint_trajectory"  # the Sawyer's (its gripper: intera_io)
    code, status, value = master.getParam("/opto_test", f"{action}/status_list_timeout")
    assert code == 1, status
    assert value == STATUS_LIST_TIMEOUT * RATE


def test_the_sawyer_arm_passes_the_check(shared: Rig, tmp_path: Path) -> None:
    """The check on the Sawyer arm file (ros-sim's and the bridge's default) at 80 Hz, as
    test_ros.py's other arms: its protocol is the rig's (`check_protocol`). Neither the bridge
    nor ros-sim writes an error or warning line over it, nor at their start."""
    brisk = str(check_protocol(tmp_path))
    heard = {p: len(p.output().splitlines()) for p in (shared.bridge, shared.sim)}  # before
    checked = runner.invoke(app, ["robot", "check", shared.url, "--yes", "--protocol", brisk])
    assert checked.exit_code == 0, checked.output
    assert re.search(r"All \d+ checks passed", checked.output), checked.output
    for process, before in heard.items():  # a healthy run says nothing wrong
        lines = process.output().splitlines()
        up = next(i for i, line in enumerate(lines) if "Ctrl-C stops" in line)  # its start-up
        said = [line for line in lines[: up + 1] + lines[before:] if TROUBLE.search(line)]
        assert not said, "\n".join(said)


TROUBLE = re.compile(r"\[(ERROR|WARN|FATAL)\]|Warning|Traceback|rror:", re.IGNORECASE)


def test_the_hello_lists_seven_controls_and_a_wider_protocol_is_refused_naming_one(
    shared: Rig, tmp_path: Path
) -> None:
    line = Line(shared.url)
    line.send({"id": 1, "type": "hello", "protocol": 3, "client": "test"})
    hello = line.read()
    listed = {c["name"]: (c["unit"], c["range"]) for c in hello["controls"]}
    assert list(listed) == ["v_max", "x", "y", "z", "f_min", "release_delay", "retract_speed"]
    assert listed["release_delay"] == ("s", [0.0, 60.0])
    assert listed["retract_speed"] == ("m/s", [0.01, 1.0])  # the arm file's limits.tool_speed
    assert listed["v_max"] == ("m/s", [0.01, 1.0])
    assert hello["echo"] == list(listed)

    text = (ROOT / "protocols" / "seven-parameters.toml").read_text(encoding="utf-8")
    wide = tmp_path / "wide.toml"
    wide.write_text(_narrowed(text, "retract_speed", "0.1", "1.5", "0.4"), encoding="utf-8")
    code, out = opto_run(wide, tmp_path / "data", "P01", shared.url)
    assert code == 2, out
    assert "retract_speed: the robot's range [0.01, 1] lacks part of the protocol's [0.1, 1.5]" in (
        " ".join(out.split())
    ), out
    assert not (tmp_path / "data" / "P01").exists()  # refused before the session started


def test_seven_parameters_through_the_bridge_applies_and_measures_both_controls(
    shared: Rig, tmp_path: Path
) -> None:
    """release_delay: each robot `release` lasts the hold asked (timed by the bridge on the
    force samples' stamps, ended by the gripper's word); retract_speed: the retract is shorter
    at each faster speed, and its peak (the joint states) never above it, else the bridge
    would have stopped the session (controller_fault)."""
    protocol = brisk_short(
        tmp_path,
        "seven-parameters.toml",
        ["release_delay", "retract_speed"],
        "retract_speed",
        {"release_delay": ("0.2", "0.4", "0.3"), "retract_speed": ("0.3", "0.5", "0.4")},
    )
    data = tmp_path / "data"
    code, out = opto_run(protocol, data, "P01", shared.url)
    assert code == 0, out
    session = data / "P01" / "S1"
    runs = json.loads((session / "session.json").read_text(encoding="utf-8"))["runs"]
    assert [c["name"] for c in runs[-1]["controls"]][-2:] == ["release_delay", "retract_speed"]
    handovers = rows(session, HANDOVERS)
    assert len(handovers) >= 8
    released = robot_intervals(session, "release")
    retracts: dict[Decimal, list[float]] = defaultdict(list)
    for r in handovers:
        measured_as_asked(r)
        n = int(r["handover"])
        held = released[n] - float(r["release_delay"])
        assert abs(held) <= RELEASE_TOLERANCE, (r, released[n])
        retracts[Decimal(r["retract_speed"])].append(robot_intervals(session, "retract")[n])
    assert len({r["release_delay"] for r in handovers}) >= 2  # the hold was tuned
    speeds = sorted(retracts)
    assert len(speeds) >= 2, retracts
    for slow, fast in itertools.pairwise(speeds):
        assert max(retracts[fast]) < min(retracts[slow]), retracts


STATUS = "/robot/limb/right/follow_joint_trajectory/status"
STATUS_MD5 = "8b2b82f13216d0a8ea88bd3af735e619"  # actionlib_msgs/GoalStatusArray, as genpy sums it
ACTIVE, PREEMPTED = 1, 2  # actionlib_msgs/GoalStatus


def goal_statuses(data: bytes) -> list[tuple[str, int]]:
    """A GoalStatusArray's bytes as each goal's id and status."""
    (frame,) = struct.unpack_from("<I", data, 12)  # after the header's seq and stamp
    at = 16 + frame
    (count,) = struct.unpack_from("<I", data, at)
    at += 4
    out = []
    for _ in range(count):
        (size,) = struct.unpack_from("<I", data, at + 8)  # after the goal id's stamp
        at += 12
        goal = data[at : at + size].decode()
        status = data[at + size]
        (text,) = struct.unpack_from("<I", data, at + size + 1)
        at += size + 5 + text
        out.append((goal, status))
    assert at == len(data), data
    return out


class Statuses:
    """Each goal id and status the trajectory action reports, as they come (heard in a thread
    of this process, `test_ros.Subscription`, not a rospy node's process)."""

    def __init__(self, ros: Ros) -> None:
        self.seen: list[tuple[str, int]] = []
        self.error: BaseException | None = None  # what ended the hearing before the test did
        self.heard = threading.Condition()
        self.topic = Subscription(ros, STATUS, "actionlib_msgs/GoalStatusArray", STATUS_MD5)
        self.closed = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        try:
            for data in self.topic.messages():
                with self.heard:
                    self.seen += [s for s in goal_statuses(data) if s not in self.seen]
                    self.heard.notify_all()
        except BaseException as exc:  # said by `wait_for`
            with self.heard:
                self.error = None if self.closed else exc
                self.heard.notify_all()

    def wait_for(self, goal: str, status: int) -> None:
        with self.heard:
            self.heard.wait_for(lambda: (goal, status) in self.seen or self.error, START)
            assert (goal, status) in self.seen, (goal, status, self.seen, self.error)

    def close(self) -> None:
        self.closed = True
        self.topic.close()


@pytest.fixture
def goals(shared: Rig) -> Iterator[Statuses]:
    """The trajectory action's goal statuses, heard over the test."""
    statuses = Statuses(shared.ros)
    try:
        yield statuses
    finally:
        statuses.close()


def test_a_protocol_cancel_preempts_the_trajectory_goal_named_by_the_key(
    shared: Rig, goals: Statuses
) -> None:
    url = shared.url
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
    goals.wait_for(f"{key}/reach", ACTIVE)  # on the driver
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
    goals.wait_for(f"{key}/reach", PREEMPTED)  # on the driver
    assert "pick" in activities  # progress named the activities under way

    # the arm holds where it stopped; the next handover takes it from there through a reach
    # (the simulated person may have grasped the object the arm held out: a release may fail)
    again = RemoteRobot(parse_address(url))
    with again:
        after = again.handover_request(request("P9/S1/after/1"))
    assert after.failure in (None, "no_release"), after
    assert after.peak_speed > 0.3, after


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


def test_an_estop_on_the_robot_state_topic_pauses_the_session(
    shared: Rig, ros: Ros, tmp_path: Path
) -> None:
    """A session of `brief_protocol`: what is judged is the pause at the first e-stop, the
    records of it and the resumed session's end."""
    short = brief_protocol(tmp_path)
    url = shared.url
    data = tmp_path / "data"
    session = data / "P1" / "S1"
    stopper = when_rows(session, 2, lambda: trigger(ros, "/opto_sim/estop"))
    outcome = session_through(short, data, url)
    stopper.join(START)
    assert outcome.status == "paused", outcome.message
    assert "safety stop: estop" in outcome.message and "/robot/state" in outcome.message
    stops = [r for r in rows(session, HANDOVERS) if r["failure"] == "estop"]
    assert len(stops) == 1  # the session stopped at the first
    pause = rows(session, EVENTS_TABLE)[-1]
    assert pause["event"] == "pause" and "estop" in pause["detail"]

    trigger(ros, "/opto_sim/release_estop")
    time.sleep(1.0)  # the released state reaches the bridge (5 Hz on the robot's clock)
    done = session_through(short, data, url, resume=True, clear=True)
    assert done.status == "complete", done.message


def test_objects_through_the_bridge_record_the_object_and_ros_sim_holds_its_mass(
    shared: Rig, tmp_path: Path
) -> None:
    protocol = brisk_short(
        tmp_path, "objects.toml", ["v_max"], "v_max", {"v_max": ("0.3", "0.5", "0.4")}
    )
    data = tmp_path / "data"
    code, out = opto_run(protocol, data, "P02", shared.url)  # P02: the heavy box first
    assert code == 0, out
    handovers = rows(data / "P02" / "S1", HANDOVERS)
    objects = [r["object"] for r in handovers]
    assert objects[0] == "heavy" and objects[-1] == "light", objects
    assert objects == sorted(objects), objects  # one block each, heavy first
    for r in handovers:
        measured_as_asked(r)
    said = shared.sim.output()
    heavy = said.index("the object heavy at the pick-up place: 1.2 kg, 0.07 x 0.07 x 0.16 m")
    light = said.index("the object light at the pick-up place: 0.2 kg, 0.06 x 0.06 x 0.12 m")
    assert heavy < light
