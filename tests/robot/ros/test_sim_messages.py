"""ros-sim's own serialization of its joint states writes genpy's bytes, the bridge's reading of
the joint states' and the force's bytes is genpy's, ros-sim's lockstep with the bridge around the
release, and the messages opto generates have the drivers' published MD5 sums
(no master needed). The three scripts run in one fresh process (`ran`): ROS's modules and
genpy's generated messages stay out of the test process, and the process, about a CPU second to
start with them, starts once."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.robot.ros.conftest import ROOT, need_ros

SAME_BYTES = r"""
import io, random
from opto_cli.robot.ros import require_rospy
require_rospy()
import rospy
from rospy.msg import serialize_message
from sensor_msgs.msg import JointState
from opto_cli.robot.ros.sim_node import joint_state_type

def wire(msg, seq):
    buff = io.BytesIO()
    serialize_message(buff, seq, msg)
    return buff.getvalue()

rng = random.Random(1)
fixed = joint_state_type()()
cases = [
    ([f"right_j{k}" for k in range(7)], "", 7),
    (["right_j0", "hëad_pan"], "base", 2),  # another frame and a name beyond ASCII
    (["a", "b", "c"], "", 2),  # fewer values than names: genpy's own serializer
]
for names, frame, n in cases:
    for seq in (1, 2**31):
        values = [[rng.uniform(-1e3, 1e3) for _ in range(n)] for _ in range(3)]
        stamp = rospy.Time.from_sec(rng.uniform(0, 1e5))
        plain = JointState()
        for msg in (plain, fixed):
            msg.name, msg.header.frame_id, msg.header.stamp = names, frame, stamp
            msg.position, msg.velocity, msg.effort = values
        assert wire(fixed, seq) == wire(plain, seq), (names, frame, n, seq)
        back = JointState().deserialize(wire(fixed, seq)[4:])
        assert (back.name, back.header.frame_id, back.header.stamp) == (names, frame, stamp)
        assert [list(back.position), list(back.velocity), list(back.effort)] == values
print("same")
"""


def test_the_joint_states_ros_sim_writes_are_genpy_s_bytes(ran: dict[str, Ran]) -> None:
    same = ran["same_bytes"]
    assert same.ok, same.out
    assert same.out.strip() == "same"


DECODED = r"""
import io, random
from opto_cli.robot.ros import require_rospy
require_rospy()
import rospy
from opto_cli.robot.ros import messages
messages.define()
from geometry_msgs.msg import WrenchStamped
from intera_core_msgs.msg import EndpointState
from sensor_msgs.msg import JointState
from opto_cli.robot.ros.feeds import force_vector, joint_names, joint_positions

def wire(msg):
    buff = io.BytesIO()
    msg.serialize(buff)
    return buff.getvalue()

rng = random.Random(2)
cases = [
    ([f"right_j{k}" for k in range(7)], "", 7),
    (["head_pan", "right_j0", "hëad_pan"], "base", 3),  # another frame, a name beyond ASCII
    (["a", "b", "c"], "", 2),  # fewer positions than names
    ([], "", 0),
]
for names, frame, n in cases:
    for _ in range(20):
        msg = JointState(name=names, position=[rng.uniform(-1e3, 1e3) for _ in range(n)])
        msg.header.frame_id = frame
        msg.header.stamp = rospy.Time(rng.randrange(2**32), rng.randrange(10**9))
        msg.velocity = [rng.uniform(-1, 1) for _ in range(n)]
        back = JointState().deserialize(wire(msg))
        stamp, raw, count, position = joint_positions(wire(msg))
        assert stamp == back.header.stamp.to_sec(), (stamp, back.header.stamp)
        assert joint_names(raw, count) == tuple(back.name) and count == len(back.name)
        assert position == tuple(back.position), (position, back.position)
for kind, cls in [("geometry_msgs/WrenchStamped", WrenchStamped),
                  ("intera_core_msgs/EndpointState", EndpointState)]:
    for frame in ("", "right_hand"):
        for _ in range(20):
            msg = cls()
            msg.header.frame_id = frame
            msg.header.stamp = rospy.Time(rng.randrange(2**32), rng.randrange(10**9))
            for part in (msg.wrench.force, msg.wrench.torque):
                part.x, part.y, part.z = (rng.uniform(-100, 100) for _ in range(3))
            if kind.endswith("EndpointState"):
                msg.pose.position.x, msg.twist.linear.z, msg.valid = 0.5, -0.25, True
            back = cls().deserialize(wire(msg))
            f = back.wrench.force
            seen = (back.header.stamp.to_sec(), (float(f.x), float(f.y), float(f.z)))
            assert force_vector(wire(msg), kind) == seen, (kind, seen)
print("decoded")
"""


def test_the_bridge_reads_the_joint_states_and_force_as_genpy_decodes_them(
    ran: dict[str, Ran],
) -> None:
    """The stamp, names and positions of a JointState, the stamp and force of a WrenchStamped
    or an EndpointState, from their bytes (`feeds.joint_positions`, `force_vector`), are what
    genpy's messages say, to the bit."""
    decoded = ran["decoded"]
    assert decoded.ok, decoded.out
    assert decoded.out.strip() == "decoded"


LOCKSTEP = r"""
from opto_cli.robot.ros import require_rospy
require_rospy()
from opto_cli.robot.ros.arm import load_arm
from opto_cli.robot.ros.sim_arm import SimArm
from opto_cli.robot.types import RobotConfig

arm = load_arm()
sim = SimArm(arm, RobotConfig(), 20.0)
g = arm.gripper
sim.command_gripper(g.closed)
sim.gripper_change_at = sim.now  # closed at once: a handover's hold, the person pulling
sim._gripper()
steps = [sim.in_step()]  # nobody watching: runs on
sim.bridge_watch(sim.now, False)  # the bridge judges the pull's samples
steps.append(sim.in_step())  # the sample judged: runs on to the next
sim.bridge_watch(None, True)  # it decided to open: waits for the command
steps.append(sim.in_step())
sim.command_gripper(g.open)  # the command comes: runs on to the step it opens on
steps.append(sim.in_step())
sim._gripper()  # open on this step: waits until the bridge has heard so
steps.append(sim.in_step())
sim.bridge_watch(None, False, opened=True)  # heard: runs on
steps.append(sim.in_step())
print(steps)
"""


def test_ros_sim_waits_on_the_step_its_gripper_opens_until_the_bridge_heard_it(
    ran: dict[str, Ran],
) -> None:
    """The release's end is the step the gripper opened, however late its word reaches the
    bridge (at --rate 20 a few milliseconds of wall time are a tenth of the robot's second)."""
    lockstep = ran["lockstep"]
    assert lockstep.ok, lockstep.out
    assert lockstep.out.strip().splitlines()[-1] == "[True, True, False, True, False, True]"


RETRACT = r"""
from types import SimpleNamespace
from opto_cli.robot.ros import require_rospy
require_rospy()
from opto_cli.robot.ros.arm import load_arm
from opto_cli.robot.ros.sim_arm import SimArm
from opto_cli.robot.types import RobotConfig

arm = load_arm()
sim = SimArm(arm, RobotConfig(), 20.0)
g = arm.gripper
q = sim.joints()[0]
point = SimpleNamespace(
    positions=q, velocities=[0.0] * len(q), time_from_start=SimpleNamespace(to_sec=lambda: 0.5)
)
goal = SimpleNamespace(trajectory=SimpleNamespace(joint_names=sim.names, points=[point]))

def held() -> None:
    sim.command_gripper(g.closed)
    sim.gripper_change_at = sim.now
    sim._gripper()
    sim.bridge_watch(sim.now, False)

steps = []
held()  # released: the gripper opens, the bridge hears so, its retract's goal to come
sim.bridge_watch(None, True)
sim.command_gripper(g.open)
sim._gripper()
sim.bridge_watch(None, False, opened=True, retract=True)
steps += [sim.in_step(), sim.idle()]  # waits, and is not idle (its clock not hurried)
sim.follow(goal)
steps.append(sim.in_step())  # the goal came: runs on
sim.stop()
held()  # kept: the bridge decided not to open, its retract's goal to come
sim.bridge_watch(None, False, retract=True)
steps.append(sim.in_step())
sim.follow(goal)
steps.append(sim.in_step())
sim.stop()
held()  # the watch ended without an outcome (a cancel): no retract to wait for
sim.bridge_watch(None, False)
steps.append(sim.in_step())
print(steps)
"""


def test_ros_sim_waits_for_the_retract_s_goal_once_the_bridge_says_it_comes(
    ran: dict[str, Ran],
) -> None:
    """Once the bridge has heard the gripper open, or decided to keep the object, ros-sim runs
    on only when the retract's goal comes: the retract starts on that step, and its length is
    the retract's, not the bridge's latency (at --rate 20, 20 ms of it are 0.4 s of the
    robot's). A watch ended without a word of a retract (a cancel) is not waited on."""
    retract = ran["retract"]
    assert retract.ok, retract.out
    assert retract.out.strip().splitlines()[-1] == "[False, False, True, False, True, True]"


PUBLISHED_MD5 = {
    # what the drivers' own generated classes say (ros-controls/control_msgs 1.5,
    # RethinkRobotics/intera_common 5.3): a type whose sum differs cannot talk to them
    "control_msgs/FollowJointTrajectoryGoal": "69636787b6ecbde4d61d711979bc7ecb",
    "control_msgs/FollowJointTrajectoryActionGoal": "cff5c1d533bf2f82dd0138d57f4304bb",
    "control_msgs/FollowJointTrajectoryResult": "493383b18409bfb604b4e26c676401d2",
    "control_msgs/GripperCommandActionGoal": "aa581f648a35ed681db2ec0bf7a82bea",
    "intera_core_msgs/RobotAssemblyState": "df79ce5f75a6b23626e9fcdf1cc4d298",
    "intera_core_msgs/EndpointState": "ec04f0f9bc02b3e335181c07d68c2c98",
    "intera_core_msgs/IOComponentCommand": "ede95ba2953dc221dc82cac20f697530",
    "intera_core_msgs/IODeviceStatus": "0d0c97a2d700848e7ad46e09a77cf896",
    # ros-industrial/robotiq's generated classes (robotiq_2f_gripper_control, kinetic-devel)
    "robotiq_2f_gripper_control/Robotiq2FGripper_robot_output": "481503a99d995d0e403b7ee708c6862c",
    "robotiq_2f_gripper_control/Robotiq2FGripper_robot_input": "17d49e32c00f4f2fb4fe664060553362",
}

MD5 = """
import importlib, json
from opto_cli.robot.ros import messages
messages.define()
sums = {}
for name in NAMES:
    package, short = name.split("/")
    sums[name] = getattr(importlib.import_module(package + ".msg"), short)._md5sum
print(json.dumps(sums))
"""


def test_the_generated_messages_have_the_published_md5_sums(ran: dict[str, Ran]) -> None:
    sums = ran["md5"]
    assert sums.ok, sums.out
    assert json.loads(sums.out) == PUBLISHED_MD5


RUN_EACH = r"""
import contextlib, io, json, sys, traceback
ran = {}
for name, code in json.load(sys.stdin).items():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            exec(compile(code, name, "exec"), {"__name__": "__main__"})
            ok = True
        except BaseException:
            traceback.print_exc(file=out)
            ok = False
    ran[name] = {"ok": ok, "out": out.getvalue()}
with open(sys.argv[1], "w", encoding="utf-8") as f:
    json.dump(ran, f)
"""


@dataclass(frozen=True)
class Ran:
    """What one script printed (its traceback too, when it raised) and whether it ran through."""

    ok: bool
    out: str


@pytest.fixture(scope="module")
def ran(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Ran]:
    """Each script run in turn in one fresh process, by name (its result in a file: pybullet's
    C library writes to the same standard output)."""
    need_ros()
    result = tmp_path_factory.mktemp("sim-messages") / "ran.json"
    md5 = f"NAMES = {sorted(PUBLISHED_MD5)!r}\n{MD5}"
    # "order" last: it puts a fake wall clock in sim_arm for the rest of the process
    scripts = {"same_bytes": SAME_BYTES, "decoded": DECODED, "lockstep": LOCKSTEP, "md5": md5}
    scripts["retract"] = RETRACT
    scripts["order"] = ORDER
    done = subprocess.run(
        [sys.executable, "-c", RUN_EACH, str(result)],
        input=json.dumps(scripts),
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    ran = json.loads(Path(result).read_text(encoding="utf-8"))
    return {name: Ran(**each) for name, each in ran.items()}


ORDER = r"""
from types import SimpleNamespace
from opto_cli.robot.ros import require_rospy
require_rospy()
from opto_cli.robot.ros import sim_arm
from opto_cli.robot.ros.arm import load_arm
from opto_cli.robot.ros.sim_arm import PUBLISH_EVERY, SimArm
from opto_cli.robot.types import RobotConfig

arm = load_arm()
sim = SimArm(arm, RobotConfig(), 20.0)
clock = [0.0]  # the wall clock in_step reads
sim_arm.time = SimpleNamespace(monotonic=lambda: clock[0])
g = arm.gripper
sim.command_gripper(g.closed)
sim.gripper_change_at = sim.now  # closed at once: a handover's hold, the person pulling
sim._gripper()

def judged_one() -> None:
    sim.bridge_watch(sim.now, False)  # the bridge judged this sample
    sim.k += PUBLISH_EVERY  # the next one is out: ros-sim waits for it to be judged

steps = []
judged_one()
steps.append(sim.in_step())
sim.command_gripper(g.open)  # its command came before its word that it opens (two connections)
steps.append(sim.in_step())  # still the judged sample's step
sim.bridge_watch(None, True)  # the word: the command already came, so it runs on to open
steps.append(sim.in_step())
sim._gripper()  # open on this step: waits until the bridge has heard so
steps.append(sim.in_step())
clock[0] = 0.9
sim.bridge_watch(None, False, opened=True)
steps.append(sim.in_step())
clock[0] = 5.0  # the next handover's watch, seconds of wall time later
judged_one()
steps.append(sim.in_step())  # waits: the bridge spoke just now (not since the last wait began)
clock[0] = 5.9
steps.append(sim.in_step())
clock[0] = 6.1  # silent for IN_STEP_WAIT s: given up on
steps.append(sim.in_step())
print(steps)
"""


def test_ros_sim_keeps_in_step_whichever_of_the_bridge_s_command_and_word_comes_first(
    ran: dict[str, Ran],
) -> None:
    """The gripper's command and the bridge's word that it opens come on two connections: a
    command first still opens on the judged step and waits for the bridge's hearing of it. A
    wait gives up on the bridge after IN_STEP_WAIT s of its silence, counted from its last
    word (not from an earlier wait's start, which gave up at once)."""
    order = ran["order"]
    assert order.ok, order.out
    last = order.out.strip().splitlines()[-1]
    assert last == "[False, False, True, False, True, False, False, True]"
