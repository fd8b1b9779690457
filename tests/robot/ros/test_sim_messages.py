"""ros-sim's own serialization of its joint states writes genpy's bytes, and its lockstep with the
bridge around the release (no master needed)."""

from __future__ import annotations

import subprocess
import sys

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


def test_the_joint_states_ros_sim_writes_are_genpy_s_bytes() -> None:
    need_ros()
    done = subprocess.run(
        [sys.executable, "-c", SAME_BYTES], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.strip() == "same"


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


def test_ros_sim_waits_on_the_step_its_gripper_opens_until_the_bridge_heard_it() -> None:
    """The release's end is the step the gripper opened, however late its word reaches the
    bridge (at --rate 20 a few milliseconds of wall time are a tenth of the robot's second)."""
    need_ros()
    done = subprocess.run(
        [sys.executable, "-c", LOCKSTEP], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[True, True, False, True, False, True]"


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


def test_ros_sim_keeps_in_step_whichever_of_the_bridge_s_command_and_word_comes_first() -> None:
    """The gripper's command and the bridge's word that it opens come on two connections: a
    command first still opens on the judged step and waits for the bridge's hearing of it. A
    wait gives up on the bridge after IN_STEP_WAIT s of its silence, counted from its last
    word (not from an earlier wait's start, which gave up at once)."""
    need_ros()
    done = subprocess.run(
        [sys.executable, "-c", ORDER], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert done.returncode == 0, done.stdout + done.stderr
    last = done.stdout.strip().splitlines()[-1]
    assert last == "[False, False, True, False, True, False, False, True]"
