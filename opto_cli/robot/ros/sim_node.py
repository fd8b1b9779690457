"""ros-sim's ROS face: the topics, action servers and services of the arm file, over a `SimArm`.

`SimNode.advertise` makes every interface the arm file names (and the simulation's own), each
callback a named method that changes the arm under its lock; as the arm's `outputs` it
publishes what the arm and the person report.
"""

from __future__ import annotations

import json
import math
import struct
import time
from typing import Any

from opto_cli.robot.ros import robotiq
from opto_cli.robot.ros.node import synchronous_publisher
from opto_cli.robot.ros.sim_arm import SimArm
from opto_cli.robot.types import PersonTiming
from opto_cli.robot.wire import payload_from_wire

PERSON_TOPIC = "/opto_sim/person"  # std_msgs/String: JSON {"person": {...}, "seed": n, "object":
# {"name": …, "mass": kg, "size": [x, y, z]} or null: robot protocol 3's object, None the glass}
PERSON_ACTIVITY_TOPIC = "/opto_sim/person_activity"  # std_msgs/String: JSON interval
WATCH_TOPIC = "/opto_sim/watch"  # std_msgs/String: JSON {"seen": stamp} for each force sample the
# bridge has judged while it watches the pull and holds; {"seen": null, "opening": bool} when it
# has decided; {"seen": null, "opened": true} once it has heard the gripper open; "retract": true
# in either when its retract's goal comes next (ros-sim keeps in step with it: `SimArm.in_step`)
ESTOP_SERVICE = "/opto_sim/estop"  # std_srvs/Trigger: assert the e-stop
RELEASE_ESTOP_SERVICE = "/opto_sim/release_estop"  # std_srvs/Trigger: release it
FEEDBACK_SKEW_PARAM = "/opto_sim/feedback_skew"  # s the trajectory feedback's stamps run ahead
# of the joint states' (negative: behind), read at each goal: a driver whose controller and joint
# states are stamped on two clocks, as the tests' skewed driver (0 by default)
STREAM_QUEUE = 5000  # messages a slow listener may fall behind before any is dropped: a loaded
# machine delays the bridge, and a dropped force or joint sample would be a measurement lost
_HEADER = struct.Struct("<3I")  # a std_msgs/Header's seq, stamp.secs, stamp.nsecs


def joint_state_type() -> Any:
    """sensor_msgs/JointState that writes its frame id and joint names as bytes encoded once:
    genpy encodes every name and builds a struct for it at each message, which was a third of
    a joint state's CPU at 120 Hz. The bytes on the wire are genpy's (tests/robot/ros)."""
    from sensor_msgs.msg import JointState

    class FixedNamesJointState(JointState):  # type: ignore[misc]  # genpy's classes are untyped
        # no __slots__ of its own: genpy's Message methods go by JointState's
        def __init__(self, *args: Any, **kwds: Any) -> None:
            super().__init__(*args, **kwds)
            self._fixed_key: tuple[str, tuple[str, ...]] = ("", ())
            self._fixed = b""

        def serialize(self, buff: Any) -> None:
            key = (self.header.frame_id, tuple(self.name))
            n = len(key[1])
            if not (len(self.position) == len(self.velocity) == len(self.effort) == n):
                super().serialize(buff)  # genpy's own, for the lengths it allows
                return
            if key != self._fixed_key:
                self._fixed_key = key
                text = [key[0].encode("utf-8"), *(v.encode("utf-8") for v in key[1])]
                self._fixed = struct.pack("<I", len(text[0])) + text[0]
                self._fixed += struct.pack("<I", n)
                self._fixed += b"".join(struct.pack("<I", len(v)) + v for v in text[1:])
            h = self.header
            buff.write(_HEADER.pack(h.seq, h.stamp.secs, h.stamp.nsecs))
            buff.write(self._fixed)
            buff.write(
                struct.pack(
                    f"<I{n}dI{n}dI{n}d", n, *self.position, n, *self.velocity, n, *self.effort
                )
            )

    return FixedNamesJointState


FEEDBACK_PERIOD = 0.02  # s of wall time between a trajectory goal's feedback messages; a cancel
# or a new goal stops the motion at once (`SimNode.preempted`), not at the next of these


STATUS_LIST_TIMEOUT = 5.0
"""s of real time an action server lists a finished goal in its status (actionlib's default)."""


def action_server(name: str, action: Any, execute: Any, rate: float) -> Any:
    """An actionlib SimpleActionServer on `name` (not started), keeping a finished goal in its
    status list for STATUS_LIST_TIMEOUT s of real time. actionlib counts that time on the ROS
    clock, which ros-sim runs `rate` times real time: at 5 s of /clock (a quarter second at rate
    20) a client that read the statuses late saw its goal gone from the list before it saw it
    finish, took it for lost and logged "Got a result when we were already in the DONE state"
    when the result came."""
    import actionlib
    import rospy

    rospy.set_param(f"{rospy.remap_name(name)}/status_list_timeout", STATUS_LIST_TIMEOUT * rate)
    return actionlib.SimpleActionServer(name, action, execute_cb=execute, auto_start=False)


class SimNode:
    """The ROS interfaces of one `SimArm` (`Outputs` for it once advertised)."""

    def __init__(self, sim: SimArm) -> None:
        import rospy

        self.rospy = rospy
        self.sim = sim
        self._publishers: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._services: list[Any] = []
        self._server: Any = None
        self._gripper_server: Any = None
        self._move_server: Any = None  # franka_gripper's move (its grasp: _gripper_server)
        self._robotiq_asked = 0  # a Robotiq's last asked position register (gPR echoes it)
        self._motion: Any = None  # the trajectory goal's motion while one is followed
        # the clock, joint state and force messages and the stamp the three share, made once
        # and refilled at each sample (a synchronous publisher has serialized a message when
        # publish returns)
        self._streams: tuple[Any, Any, Any, Any] | None = None

    # --- what the arm reports ----------------------------------------------------------------

    def publish_gripper(self) -> None:
        pub = self._publishers.get("gripper")
        if pub is None:
            return
        if self.sim.arm.gripper.interface == "robotiq_2f":
            self._publish_robotiq(pub)
            return
        from intera_core_msgs.msg import IODataStatus, IODeviceStatus

        sim = self.sim
        status = IODeviceStatus()
        status.time = sim.stamp()
        status.device.name = "right_gripper"
        status.device.status.tag = "ready"
        status.signals = [
            IODataStatus(
                name="position_response_m",
                format='{"type":"float"}',
                data=json.dumps([sim.gripper_position]),
            ),
            IODataStatus(
                name="is_gripping",
                format='{"type":"bool"}',
                data=json.dumps([sim.holding()]),
            ),
        ]
        for s in status.signals:
            s.status.tag = "ready"
        pub.publish(status)

    def _publish_robotiq(self, pub: Any) -> None:
        """The registers a Robotiq 2F's driver reports: activated, the position asked and
        where the fingers are, and how the motion ended (held, or at the position)."""
        sim, g = self.sim, self.sim.arm.gripper
        with sim.lock:  # the echo and the motion's state of one moment (`on_robotiq`)
            if sim.gripper_change_at < math.inf:
                obj = robotiq.MOVING
            elif sim.gripper_target == g.closed and sim.holding():
                obj = robotiq.CONTACT_CLOSING
            else:
                obj = robotiq.AT_POSITION
            asked = self._robotiq_asked
            at = robotiq.position(sim.gripper_position, g.stroke)
        pub.publish(
            pub.data_class(gACT=1, gGTO=1, gSTA=3, gOBJ=obj, gFLT=0, gPR=asked, gPO=at, gCU=0)
        )

    def publish_state(self) -> None:
        pub = self._publishers.get("state")
        if pub is None:
            return
        sim = self.sim
        if sim.arm.robot_state is not None and sim.arm.robot_state.type == "std_msgs/Bool":
            pub.publish(pub.data_class(data=sim.estop))
            return
        msg = pub.data_class()
        msg.homed = msg.ready = True
        msg.enabled = not sim.estop
        msg.stopped = sim.estop
        msg.estop_button = 1 if sim.estop else 0
        msg.estop_source = 1 if sim.estop else 0
        pub.publish(msg)

    def publish_streams(self) -> None:
        sim, streams = self.sim, self._streams
        if streams is None:
            return
        clock, js, force, stamp = streams
        # rospy.Time.from_sec's arithmetic on the one stamp (a new Time a sample was a seventh
        # of this method's CPU)
        now = sim.now
        stamp.secs = secs = int(now)
        stamp.nsecs = int((now - secs) * 1000000000)
        self._publishers["clock"].publish(clock)
        js.position, js.velocity, js.effort = sim.joints()
        self._publishers["joints"].publish(js)
        force.wrench.force.x, force.wrench.force.y, force.wrench.force.z = sim.wrist_force()
        if sim.arm.force.type == "intera_core_msgs/EndpointState":
            x, y, z = sim.p.getLinkState(sim.sc.robot, sim.sc.hand, physicsClientId=sim.c)[4]
            force.pose.position.x, force.pose.position.y, force.pose.position.z = x, y, z
        self._publishers["force"].publish(force)

    def activity(self, activity: str, start: float, end: float) -> None:
        msg = self._publishers["activity"].data_class(
            data=json.dumps({"activity": activity, "start": start, "end": end})
        )
        self._publishers["activity"].publish(msg)

    # --- the interfaces ----------------------------------------------------------------------

    def advertise(self) -> None:
        """Every interface of the arm file, and the simulation's own."""
        import rospy
        from control_msgs.msg import FollowJointTrajectoryAction, GripperCommandAction
        from geometry_msgs.msg import WrenchStamped
        from intera_core_msgs.msg import EndpointState, IOComponentCommand, IODeviceStatus
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        self.sim.outputs = self  # what it publishes skips what is not advertised yet
        arm = self.sim.arm
        pubs = self._publishers
        pubs["clock"] = synchronous_publisher("/clock", Clock)
        pubs["joints"] = synchronous_publisher(arm.joint_states, JointState)
        force_type = EndpointState if arm.force.type.startswith("intera") else WrenchStamped
        pubs["force"] = synchronous_publisher(arm.force.topic, force_type)
        js = joint_state_type()()
        js.name = self.sim.names
        force = force_type()
        force.header.frame_id = "base"
        if force_type is EndpointState:
            force.valid = True
        stamp = rospy.Time()
        clock = Clock(clock=stamp)
        js.header.stamp = force.header.stamp = stamp
        self._streams = (clock, js, force, stamp)
        pubs["activity"] = rospy.Publisher(PERSON_ACTIVITY_TOPIC, String, queue_size=STREAM_QUEUE)
        if arm.robot_state is not None:
            if arm.robot_state.type == "std_msgs/Bool":
                from std_msgs.msg import Bool

                state_type: Any = Bool
            else:
                from intera_core_msgs.msg import RobotAssemblyState

                state_type = RobotAssemblyState
            pubs["state"] = synchronous_publisher(arm.robot_state.topic, state_type)

        self._subs = [
            rospy.Subscriber(PERSON_TOPIC, String, self.on_person, queue_size=5),
            rospy.Subscriber(  # TCP_NODELAY: the lockstep waits for each (`Feeds` says why)
                WATCH_TOPIC, String, self.on_watch, queue_size=STREAM_QUEUE, tcp_nodelay=True
            ),
        ]
        if arm.gripper.interface == "intera_io":
            pubs["gripper"] = synchronous_publisher(arm.gripper.state, IODeviceStatus)
            self._subs.append(
                rospy.Subscriber(arm.gripper.command, IOComponentCommand, self.on_io, queue_size=5)
            )
        elif arm.gripper.interface == "robotiq_2f":
            from robotiq_2f_gripper_control.msg import (
                Robotiq2FGripper_robot_input,
                Robotiq2FGripper_robot_output,
            )

            pubs["gripper"] = synchronous_publisher(arm.gripper.state, Robotiq2FGripper_robot_input)
            self._subs.append(
                rospy.Subscriber(
                    arm.gripper.command,
                    Robotiq2FGripper_robot_output,
                    self.on_robotiq,
                    queue_size=5,
                )
            )
        elif arm.gripper.interface == "gripper_action":
            self._gripper_server = action_server(
                arm.gripper.action, GripperCommandAction, self.grip, self.sim.rate
            )
            self._gripper_server.start()
        else:
            from franka_gripper.msg import GraspAction, MoveAction

            ns = arm.gripper.action
            self._gripper_server = action_server(
                f"{ns}/grasp", GraspAction, self.grasp, self.sim.rate
            )
            self._move_server = action_server(f"{ns}/move", MoveAction, self.move, self.sim.rate)
            self._gripper_server.start()
            self._move_server.start()

        self._server = action_server(
            arm.trajectory_action, FollowJointTrajectoryAction, self.execute, self.sim.rate
        )
        self._server.register_preempt_callback(self.preempted)
        self._server.start()
        self._services = [
            rospy.Service(ESTOP_SERVICE, Trigger, self.estop),
            rospy.Service(RELEASE_ESTOP_SERVICE, Trigger, self.release_estop),
        ]

    # --- the callbacks -----------------------------------------------------------------------

    def on_person(self, msg: Any) -> None:
        """/opto_sim/person: the next handover's person and seed, and its object."""
        try:
            data = json.loads(msg.data)
            timing = PersonTiming(**{k: float(v) for k, v in data["person"].items()})
            payload = payload_from_wire(data.get("object"))
            self.sim.set_person(timing, int(data["seed"]), payload)
        except (ValueError, KeyError, TypeError) as exc:  # ProtocolViolationError is one
            self.rospy.logwarn(f"ignoring a malformed person message: {exc}")

    def on_watch(self, msg: Any) -> None:
        """/opto_sim/watch: how far the bridge has judged the force samples, or its decision."""
        try:
            data = json.loads(msg.data)
            seen = data["seen"]
            self.sim.bridge_watch(
                None if seen is None else float(seen),
                bool(data.get("opening")),
                bool(data.get("opened")),
                bool(data.get("retract")),
            )
        except (ValueError, KeyError, TypeError) as exc:
            self.rospy.logwarn(f"ignoring a malformed watch message: {exc}")

    def on_io(self, msg: Any) -> None:
        """Intera's gripper IO command: a position to go to."""
        try:
            args = json.loads(msg.args)
            position = float(args["signals"]["position_m"]["data"][0])
        except (ValueError, KeyError, TypeError, IndexError):
            return  # another signal (or garbage): Intera ignores what it cannot apply
        if msg.op == "set":
            self.sim.command_gripper(position)

    def _gripper_moves(self, server: Any, position: float) -> bool:
        """Send the gripper to `position` and wait until it is there (False: preempted, or
        the simulation closed)."""
        sim = self.sim
        sim.command_gripper(position)
        deadline = time.monotonic() + 60.0
        while sim.gripper_change_at < math.inf and time.monotonic() < deadline:
            if server.is_preempt_requested() or sim.closed:
                server.set_preempted()
                return False
            time.sleep(0.002)
        return True

    def on_robotiq(self, msg: Any) -> None:
        """A Robotiq's output registers: go to the asked position (when activated)."""
        if msg.rACT != 1 or msg.rGTO != 1:
            return
        with self.sim.lock:  # never the new echo with the last motion's end (a real driver's
            # registers change together): the bridge would take the gripper as there already
            self.sim.command_gripper(robotiq.width(int(msg.rPR), self.sim.arm.gripper.stroke))
            self._robotiq_asked = int(msg.rPR)

    def grasp(self, goal: Any) -> None:
        """franka_gripper's grasp: `success` when the fingers stop on something `width` ±
        epsilon wide (here: the object is held), as franka_gripper reports it; never stalled."""
        from franka_gripper.msg import GraspResult

        server = self._gripper_server
        if not self._gripper_moves(server, goal.width):
            return
        held = self.sim.holding()
        error = "" if held else "the fingers closed outside the grasp's epsilon"
        server.set_succeeded(GraspResult(success=held, error=error))

    def move(self, goal: Any) -> None:
        """franka_gripper's move: the fingers to `width`."""
        from franka_gripper.msg import MoveResult

        server = self._move_server
        if self._gripper_moves(server, goal.width):
            server.set_succeeded(MoveResult(success=True, error=""))

    def grip(self, goal: Any) -> None:
        """A GripperCommand goal: done when the gripper gets there (or preempted)."""
        from control_msgs.msg import GripperCommandResult

        sim, server = self.sim, self._gripper_server
        if not self._gripper_moves(server, goal.command.position):
            return
        server.set_succeeded(
            GripperCommandResult(
                position=sim.gripper_position,
                effort=0.0,
                stalled=sim.holding(),
                reached_goal=not sim.holding(),
            )
        )

    def execute(self, goal: Any) -> None:
        """A FollowJointTrajectory goal: followed, with feedback, until it ends or is cancelled."""
        from control_msgs.msg import FollowJointTrajectoryFeedback, FollowJointTrajectoryResult

        rospy, sim, server = self.rospy, self.sim, self._server
        try:
            motion = sim.follow(goal)
        except ValueError as exc:
            server.set_aborted(
                FollowJointTrajectoryResult(
                    error_code=FollowJointTrajectoryResult.INVALID_GOAL, error_string=str(exc)
                ),
                str(exc),
            )
            return
        self._motion = motion
        skew = float(rospy.get_param_cached(FEEDBACK_SKEW_PARAM, 0.0))
        try:
            while True:  # feedback: the robot's clock (`skew` off) and where in the goal it is
                with sim.lock:
                    now = sim.now
                feedback = FollowJointTrajectoryFeedback()
                feedback.header.stamp = rospy.Time.from_sec(max(0.0, now + skew))  # ROS's
                # time is never negative
                feedback.joint_names = sim.names
                feedback.desired.time_from_start = rospy.Duration.from_sec(
                    max(0.0, now - motion.start)
                )
                server.publish_feedback(feedback)
                if server.is_preempt_requested() or rospy.is_shutdown():
                    self._hold(motion)
                if motion.done.wait(FEEDBACK_PERIOD):
                    break
        finally:
            self._motion = None
        if motion.outcome == "succeeded":
            server.set_succeeded(FollowJointTrajectoryResult(error_code=0))
        elif motion.outcome == "preempted":
            server.set_preempted(FollowJointTrajectoryResult(error_code=0), "cancelled")
        else:
            server.set_aborted(
                FollowJointTrajectoryResult(
                    error_code=FollowJointTrajectoryResult.PATH_TOLERANCE_VIOLATED,
                    error_string="the robot stopped: e-stop",
                ),
                "e-stop",
            )

    def preempted(self) -> None:
        """actionlib's word that the goal under way is cancelled or replaced: the arm holds
        where it is at once. (Called under actionlib's locks; the arm's lock is never held
        while taking theirs.)"""
        motion = self._motion
        if motion is not None:
            self._hold(motion)

    def _hold(self, motion: Any) -> None:
        with self.sim.lock:
            if self.sim.motion is motion:
                self.sim.stop()

    def close(self, wait: float = 1.0) -> None:
        """Stop the action servers, their goals answered first (`wait` s of wall time at most),
        before ROS shuts down: rospy closes every topic before it counts itself shut down, and
        actionlib's status timer, publishing in between, raised "publish() to a closed topic"
        (a traceback at each Ctrl-C)."""
        servers = [s for s in (self._server, self._gripper_server, self._move_server) if s]
        deadline = time.monotonic() + wait
        while any(s.is_active() for s in servers) and time.monotonic() < deadline:
            time.sleep(0.01)
        for server in servers:
            server.action_server.stop()

    def estop(self, _: Any) -> Any:
        from std_srvs.srv import TriggerResponse

        self.sim.set_estop(True)
        return TriggerResponse(success=True, message="e-stop asserted")

    def release_estop(self, _: Any) -> Any:
        from std_srvs.srv import TriggerResponse

        self.sim.set_estop(False)
        return TriggerResponse(success=True, message="e-stop released")
