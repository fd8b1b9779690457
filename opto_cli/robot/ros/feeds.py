"""What the bridge hears from the arm: the topics of the arm file, each the latest message, on
the robot's clock (the messages' stamps).

`Feeds` subscribes to the joint states, the wrist force, the gripper's state (Intera's IO), the
robot state and the person's activities, and publishes the person for ros-sim; each callback is a
named method. The force samples are kept for the pull (`ForceHistory`), the joint states of the
reach recorded for its peak speed. The two streams (up to 120 Hz of the robot's clock each, and
ros-sim runs it at 20 times real time) are read from their bytes (`joint_positions`,
`force_vector`): of each message only the stamp, the joints' names and positions or the force
are decoded, as genpy decodes them, without building the message (genpy's was most of this
node's CPU).
"""

from __future__ import annotations

import json
import math
import queue
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from opto_cli.robot.control import SafetyStop
from opto_cli.robot.ros.arm import Arm
from opto_cli.robot.ros.node import synchronous_publisher
from opto_cli.robot.ros.sim import PERSON_ACTIVITY_TOPIC, PERSON_TOPIC, WATCH_TOPIC
from opto_cli.robot.types import Payload, PersonTiming
from opto_cli.robot.wire import payload_to_wire

STREAM_QUEUE = 5000  # messages this node may fall behind on a topic before rospy drops any (a
# dropped joint or force sample is a measurement lost: better late than never)
FORCE_HISTORY = 4096  # force samples kept (about 30 s at 120 Hz): a bridge that runs behind the
# robot's clock still sees a pull that began before it started watching

Activity = tuple[str, float, float]  # the person's activity, its start and end (robot's clock)

_HEADER = struct.Struct("<3I")  # std_msgs/Header's seq, stamp.secs and stamp.nsecs
_SIZE = struct.Struct("<I")  # the length of a string or an array
_VECTOR = struct.Struct("<3d")
_WRENCH_AT = {  # bytes from the end of the header to the wrench's force, by the force's type
    "geometry_msgs/WrenchStamped": 0,
    "intera_core_msgs/EndpointState": 13 * 8,  # after the pose (7 float64) and twist (6)
}


def _stamp(buff: bytes) -> tuple[float, int]:
    """A message's header stamp in seconds (genpy's `to_sec`) and where the header ends."""
    _, secs, nsecs = _HEADER.unpack_from(buff, 0)
    (frame,) = _SIZE.unpack_from(buff, 12)
    return float(secs) + float(nsecs) / 1e9, 16 + frame


def joint_positions(buff: bytes) -> tuple[float, bytes, int, tuple[float, ...]]:
    """A sensor_msgs/JointState's bytes as (stamp, its names' bytes, how many names, the
    positions): the names are decoded (`joint_names`) only when their bytes are new."""
    stamp, at = _stamp(buff)
    (count,) = _SIZE.unpack_from(buff, at)
    at += 4
    begin = at
    for _ in range(count):
        (size,) = _SIZE.unpack_from(buff, at)
        at += 4 + size
    names = bytes(buff[begin:at])
    (length,) = _SIZE.unpack_from(buff, at)
    positions = struct.unpack_from(f"<{length}d", buff, at + 4)
    return stamp, names, count, positions


def joint_names(names: bytes, count: int) -> tuple[str, ...]:
    """The names of a JointState's names' bytes (`joint_positions`)."""
    out: list[str] = []
    at = 0
    for _ in range(count):
        (size,) = _SIZE.unpack_from(names, at)
        out.append(names[at + 4 : at + 4 + size].decode("utf-8", "replace"))
        at += 4 + size
    return tuple(out)


def force_vector(buff: bytes, kind: str) -> tuple[float, tuple[float, float, float]]:
    """The stamp and the wrench's force of a message of type `kind` (`_WRENCH_AT`)."""
    stamp, at = _stamp(buff)
    x, y, z = _VECTOR.unpack_from(buff, at + _WRENCH_AT[kind])
    return stamp, (x, y, z)


@dataclass(frozen=True)
class Sample:
    stamp: float  # s on the robot's clock
    value: Any
    received: float  # time.monotonic() when it came


class Feed:
    """The latest message of one topic (its callback's thread the only writer)."""

    def __init__(self) -> None:
        self.latest: Sample | None = None

    def put(self, stamp: float, value: Any) -> None:
        self.latest = Sample(stamp, value, time.monotonic())


class ForceHistory:
    """The recent force samples, and while `watching` a queue of each new one as it comes."""

    def __init__(self) -> None:
        self.recent: deque[Sample] = deque(maxlen=FORCE_HISTORY)
        self.coming: queue.Queue[Sample] = queue.Queue()
        self.watching = False

    def put(self, sample: Sample) -> None:
        self.recent.append(sample)
        if self.watching:
            self.coming.put(sample)

    def watch(self) -> None:
        """From now on, queue each new sample (the queue emptied of an earlier watch's)."""
        while not self.coming.empty():
            self.coming.get_nowait()
        self.watching = True

    def samples(self, t_from: float, begun: float, check: Callable[[], None]) -> Iterator[Sample]:
        """The force samples stamped from `t_from` on, in order of their stamps: first those
        already heard since the handover `begun` (wall time), then each as it comes (`check()`
        between them, which raises on a stop of the robot)."""
        last = -math.inf
        heard = [x for x in list(self.recent) if x.received >= begun]
        for sample in sorted(heard, key=lambda x: x.stamp):
            if sample.stamp >= t_from and sample.stamp > last:
                last = sample.stamp
                yield sample
        while True:
            check()
            try:
                sample = self.coming.get(timeout=0.05)
            except queue.Empty:
                continue
            if sample.stamp >= t_from and sample.stamp > last:
                last = sample.stamp
                yield sample


class Feeds:
    """The arm file's topics, subscribed to (and the person's, published) on construction."""

    def __init__(self, arm: Arm, names: list[str]) -> None:
        import rospy
        from std_msgs.msg import String

        self.arm = arm
        self.names = names
        self.joints = Feed()
        self.force = Feed()
        self.grip = Feed()
        self.state = Feed()
        self.forces = ForceHistory()
        self.recording: list[Sample] | None = None  # the joint states, while recorded
        self._activities: list[Activity] = []
        self._activity_lock = threading.Lock()
        self._index: dict[bytes, list[int] | None] = {}  # by the names' bytes
        self._force_type = arm.force.type

        # TCP_NODELAY (asked of the publisher): ros-sim keeps in step with this node's reading
        # of these samples, and Nagle's algorithm held each behind the last one's delayed ACK
        self._subs = [
            rospy.Subscriber(
                arm.joint_states,
                rospy.AnyMsg,  # its bytes: `on_joints` decodes what it reads
                self.on_joints,
                queue_size=STREAM_QUEUE,
                tcp_nodelay=True,
            ),
            rospy.Subscriber(
                arm.force.topic,
                rospy.AnyMsg,
                self.on_force,
                queue_size=STREAM_QUEUE,
                tcp_nodelay=True,
            ),
        ]
        self._activity_sub = rospy.Subscriber(
            PERSON_ACTIVITY_TOPIC, String, self.on_activity, queue_size=STREAM_QUEUE
        )
        self._person_pub = rospy.Publisher(PERSON_TOPIC, String, queue_size=2, latch=True)
        self._watch_pub = synchronous_publisher(WATCH_TOPIC, String)
        if arm.gripper.interface == "intera_io":
            from intera_core_msgs.msg import IOComponentCommand, IODeviceStatus

            self._subs.append(rospy.Subscriber(arm.gripper.state, IODeviceStatus, self.on_grip))
            self.io_pub = rospy.Publisher(arm.gripper.command, IOComponentCommand, queue_size=5)
        if arm.gripper.interface == "robotiq_2f":
            from robotiq_2f_gripper_control.msg import (
                Robotiq2FGripper_robot_input,
                Robotiq2FGripper_robot_output,
            )

            self._subs.append(
                rospy.Subscriber(arm.gripper.state, Robotiq2FGripper_robot_input, self.on_robotiq)
            )
            self.robotiq_pub = rospy.Publisher(
                arm.gripper.command, Robotiq2FGripper_robot_output, queue_size=5
            )
        if arm.robot_state is not None:
            if arm.robot_state.type == "std_msgs/Bool":
                from std_msgs.msg import Bool

                self._subs.append(rospy.Subscriber(arm.robot_state.topic, Bool, self.on_state))
            else:
                from intera_core_msgs.msg import RobotAssemblyState

                self._subs.append(
                    rospy.Subscriber(arm.robot_state.topic, RobotAssemblyState, self.on_assembly)
                )

    # --- the callbacks -------------------------------------------------------------------------

    def on_joints(self, msg: Any) -> None:
        """A JointState's bytes (rospy.AnyMsg's `_buff`)."""
        stamp, names, count, position = joint_positions(msg._buff)
        if names not in self._index:
            key = joint_names(names, count)
            try:
                self._index[names] = [key.index(n) for n in self.names]
            except ValueError:
                self._index[names] = None  # another group's joints (Intera: the head)
        order = self._index[names]
        if order is None or len(position) < count:
            return
        sample = Sample(stamp, tuple(position[i] for i in order), time.monotonic())
        self.joints.latest = sample
        recording = self.recording
        if recording is not None:
            recording.append(sample)

    def on_force(self, msg: Any) -> None:
        """A WrenchStamped's or EndpointState's bytes (rospy.AnyMsg's `_buff`)."""
        stamp, vec = force_vector(msg._buff, self._force_type)
        sample = Sample(stamp, vec, time.monotonic())
        self.force.latest = sample
        self.forces.put(sample)

    def on_activity(self, msg: Any) -> None:
        try:
            data = json.loads(msg.data)
            item = (str(data["activity"]), float(data["start"]), float(data["end"]))
        except (ValueError, KeyError, TypeError):
            return
        with self._activity_lock:
            self._activities.append(item)

    def on_grip(self, msg: Any) -> None:
        signals = {}
        for s in msg.signals:
            try:
                signals[s.name] = json.loads(s.data)[0]
            except (ValueError, IndexError, TypeError):
                continue
        self.grip.put(msg.time.to_sec(), signals)

    def on_robotiq(self, msg: Any) -> None:
        """A Robotiq's registers: no stamp of their own, so the robot's time they came."""
        self.grip.put(self.now(), msg)

    def on_state(self, msg: Any) -> None:
        assert self.arm.robot_state is not None
        stop = SafetyStop("estop", f"{self.arm.robot_state.topic} is true") if msg.data else None
        self.state.put(0.0, stop)

    def on_assembly(self, msg: Any) -> None:
        assert self.arm.robot_state is not None
        self.state.put(0.0, assembly_stop(msg, self.arm.robot_state.topic))

    # --- what it says --------------------------------------------------------------------------

    def now(self) -> float:
        """The robot's clock: the latest joint state's stamp."""
        latest = self.joints.latest
        return 0.0 if latest is None else latest.stamp

    def safety(self) -> SafetyStop | None:
        """The robot-state topic's latest word: a stop, or None when the arm may move."""
        state = self.state.latest
        stop: SafetyStop | None = None if state is None else state.value
        return stop

    def publish_person(self, person: PersonTiming, seed: int, payload: Payload | None) -> None:
        """The handover's person, seed and object, for ros-sim (a real robot has no such
        topic: the experimenter hands it the object)."""
        from std_msgs.msg import String

        data = {
            "person": {k: float(v) for k, v in vars(person).items()},
            "seed": seed,
            "object": None if payload is None else payload_to_wire(payload),
        }
        self._person_pub.publish(String(data=json.dumps(data)))

    def judged(self, samples: Iterator[Sample]) -> Iterator[Sample]:
        """`samples`, each said judged on /opto_sim/watch once the next is asked for: ros-sim
        (its only listener) then never runs more than a sample ahead of this node while it
        watches the pull and holds, so the hold it times is the robot's, however late this
        node runs (a real robot has no such topic)."""
        from std_msgs.msg import String

        pub = self._watch_pub
        for sample in samples:
            yield sample
            if pub.get_num_connections() > 0:
                pub.publish(String(data=json.dumps({"seen": sample.stamp})))

    def decided(self, opening: bool, retract: bool = False) -> None:
        """The watch is over: the gripper is told to open (`opening`), or it keeps the object;
        `retract`: the retract's goal comes next (ros-sim waits for it)."""
        from std_msgs.msg import String

        if self._watch_pub.get_num_connections() > 0:
            word = {"seen": None, "opening": opening, "retract": retract}
            self._watch_pub.publish(String(data=json.dumps(word)))

    def opened(self) -> None:
        """The gripper's word that it is open has come: ros-sim, which waited for this on the
        step it opened, waits on for the retract's goal, which comes next (the release's end
        and the retract's start are then the robot's, however late the word came here)."""
        from std_msgs.msg import String

        if self._watch_pub.get_num_connections() > 0:
            word = {"seen": None, "opened": True, "retract": True}
            self._watch_pub.publish(String(data=json.dumps(word)))

    def person_heard(self) -> bool:
        """Whether anything publishes the person's activities."""
        return bool(self._activity_sub.get_num_connections() > 0)

    def clear_activities(self) -> None:
        with self._activity_lock:
            self._activities.clear()

    def activities(self, t0: float) -> list[Activity]:
        """The person's activities of the handover that began at `t0` (`this_handovers`)."""
        with self._activity_lock:
            return this_handovers(self._activities, t0)


def assembly_stop(msg: Any, topic: str) -> SafetyStop | None:
    """Intera's robot state as a safety stop: an e-stop (`estop`, or `controller_fault` when
    Intera says a fault stopped it), an error (`controller_fault`), or a disabled arm
    (`protective_stop`: Intera disables the arm after a collision or a limit); None when the
    arm is enabled, not stopped and without error."""
    where = f"on {topic}"
    if msg.stopped:
        source = {1: "user", 2: "unknown", 3: "fault", 4: "engine"}.get(msg.estop_source, "none")
        button = {0: "unpressed", 1: "pressed", 2: "unknown", 3: "released"}.get(
            msg.estop_button, "unknown"
        )
        code = "controller_fault" if msg.estop_source == 3 else "estop"
        return SafetyStop(code, f"e-stop {where} (source {source}, button {button})")
    if msg.error:
        return SafetyStop("controller_fault", f"the robot reports an error {where}")
    if not msg.enabled:
        return SafetyStop(
            "protective_stop",
            f"the arm is disabled {where} (enable it: rosrun intera_interface enable_robot.py -e)",
        )
    return None


def this_handovers(activities: list[Activity], t0: float) -> list[Activity]:
    """The person's activities of the handover that began at `t0`, in the order they began:
    from their first reach on (see `RosArm._person_timeline`)."""
    began = sorted((a for a in activities if a[1] >= t0), key=lambda a: a[1])
    first = next((i for i, a in enumerate(began) if a[0] == "reach"), len(began))
    return began[first:]
