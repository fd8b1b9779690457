"""ros-sim's own serialization of its joint states writes genpy's bytes (no master needed)."""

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
