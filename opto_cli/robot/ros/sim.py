"""`opto robot ros-sim`: the simulated Sawyer and the person opposite, as a ROS 1 robot.

The same pybullet scene as the in-process robot (`robot/scene.py`: the Sawyer, the table, the
object, the seated person) behind the interfaces an arm file names, as a lab's driver offers
them: a FollowJointTrajectory action (each goal followed under position control in the physics,
preemptible: a cancel holds the arm where it is), joint states, the wrist's force reading (the
grasp's reaction force, as the in-process wrist reads it), the gripper (Intera's IO command and
state, or a GripperCommand action) and the robot's state, with an e-stop that a test or a dry
run asserts through the `/opto_sim/estop` service. Simulated time is published on /clock at
`rate` times real time (`/use_sim_time` is set), so every node agrees on the robot's clock as in
a Gazebo setup, and a session runs faster than a real one.

Here the robot is only a robot: the bridge decides every motion. The person is the in-process
one, but reacting to what they see rather than to a controller's plan: once the robot holds the
object still within their reach for their reaction time, they reach for it, grasp it and pull
toward their chest until the gripper opens; then they carry it back to the pick-up place, put it
down, return their hand and settle. If the robot moves away before letting go, they let go. Their
timing and the seed's jitter come from the bridge on `/opto_sim/person` (a real robot has no
such topic and ignores it); what they did is published on `/opto_sim/person_activity`, as a
motion-capture node would, and the bridge puts it in the handover's timeline.
"""

from __future__ import annotations

import itertools
import json
import math
import random
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opto_cli.errors import OptoError
from opto_cli.robot import bullet, motion, scene
from opto_cli.robot.person import (
    GRIP_OFFSET,
    PERSON_HOLD_FORCE,
    PERSON_REACH,
    PLACE_HEIGHT,
    hand_path,
    hold_in_place,
)
from opto_cli.robot.planner import DOWN, Planner
from opto_cli.robot.ros.arm import Arm
from opto_cli.robot.scene import grasp_where_it_is
from opto_cli.robot.sim import MOTOR_POSITION_GAIN, MOTOR_VELOCITY_GAIN
from opto_cli.robot.types import PersonTiming, RobotConfig

PERSON_TOPIC = "/opto_sim/person"  # std_msgs/String: JSON {"person": {...}, "seed": n}
PERSON_ACTIVITY_TOPIC = "/opto_sim/person_activity"  # std_msgs/String: JSON interval
ESTOP_SERVICE = "/opto_sim/estop"  # std_srvs/Trigger: assert the e-stop
RELEASE_ESTOP_SERVICE = "/opto_sim/release_estop"  # std_srvs/Trigger: release it
PUBLISH_EVERY = 2  # physics steps between joint-state, force and /clock messages (120 Hz)
STATE_EVERY = 24  # steps between robot-state and gripper-state messages (10 Hz)
GRASP_DISTANCE = 0.02  # m from the gripper's tip to the object's centre for a grasp
STREAM_QUEUE = 5000  # messages a slow listener may fall behind before any is dropped: a loaded
# machine delays the bridge, and a dropped force or joint sample would be a measurement lost
STILL = 0.02  # rad/s: every joint slower than this is the arm holding still
VectorF = NDArray[np.float64]


@dataclass
class _Motion:
    """One trajectory goal being followed: times from its start, positions, velocities."""

    start: float
    times: VectorF
    positions: VectorF
    velocities: VectorF
    done: threading.Event = field(default_factory=threading.Event)
    outcome: str = ""  # "succeeded", "preempted", "aborted"


@dataclass
class _Person:
    timing: PersonTiming
    rng: random.Random
    phase: str = "rest"  # rest, noticed, reaching, pulling, carrying, returning, settling
    since: float = 0.0
    path: VectorF | None = None
    turns: VectorF | None = None  # the held object's orientation along the carry
    step: int = 0
    force: float = 0.0
    jitter: tuple[float, float] = (0.0, 0.0)  # the pull's heading and rise, rad (the seed's)
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    grip: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reaction: float = 0.0
    holder: int = -1
    reach_start: float = 0.0
    grasp_start: float = 0.0
    restore_start: float = 0.0


class SimArm:
    """The scene, stepped by `run` in the main thread; ROS callbacks change it under a lock."""

    def __init__(self, arm: Arm, config: RobotConfig, rate: float) -> None:
        import rospy

        self.rospy = rospy
        self.arm = arm
        self.config = config
        self.rate = rate
        self.dt = config.timestep
        if arm.joints and len(arm.joints) != len(scene.ARM_JOINTS):
            raise OptoError(
                f"arm file {arm.path}: joints.names: the simulated Sawyer has "
                f"{len(scene.ARM_JOINTS)} joints, the file names {len(arm.joints)}"
            )
        self.names = list(arm.joints or scene.ARM_JOINTS)
        p = self.p = bullet.pybullet()
        self.c = p.connect(p.DIRECT)
        self.sc = scene.build_scene(p, self.c, config)
        planner = Planner(p, config)
        try:
            q0, err = planner.pose(config.retract, DOWN)
        finally:
            planner.close()
        if err > config.reach_tolerance:
            raise OptoError(f"the simulated Sawyer cannot reach its retract pose {config.retract}")
        for j, q in zip(self.sc.joints, q0, strict=True):
            p.resetJointState(self.sc.robot, j, q, physicsClientId=self.c)
        self.hold = list(q0)
        self.lock = threading.RLock()
        self.k = 0
        self.motion: _Motion | None = None
        self.grasp = -1
        self.gripper_target = arm.gripper.open
        self.gripper_position = arm.gripper.open
        self.gripper_change_at = math.inf  # sim time the gripper gets to its target
        self.estop = False
        self.tare_free = (0.0, 0.0, 0.0)
        self.person = _Person(PersonTiming(), random.Random(0))
        self._command(self.hold, [0.0] * 7)
        self._publishers: dict[str, Any] = {}
        for _ in range(round(0.25 / self.dt)):
            p.stepSimulation(physicsClientId=self.c)

    # --- time --------------------------------------------------------------------------------

    @property
    def now(self) -> float:
        return self.k * self.dt

    def stamp(self) -> Any:
        return self.rospy.Time.from_sec(self.now)

    # --- the arm -----------------------------------------------------------------------------

    def _command(self, q: list[float], qd: list[float]) -> None:
        p = self.p
        p.setJointMotorControlArray(
            self.sc.robot,
            list(self.sc.joints),
            p.POSITION_CONTROL,
            targetPositions=q,
            targetVelocities=qd,
            forces=list(self.sc.efforts),
            positionGains=[MOTOR_POSITION_GAIN] * 7,
            velocityGains=[MOTOR_VELOCITY_GAIN] * 7,
            physicsClientId=self.c,
        )

    def joints(self) -> tuple[list[float], list[float], list[float]]:
        states = self.p.getJointStates(self.sc.robot, list(self.sc.joints), physicsClientId=self.c)
        return [s[0] for s in states], [s[1] for s in states], [s[3] for s in states]

    def follow(self, goal: Any) -> _Motion:
        """Start following a FollowJointTrajectory goal; ValueError when it is malformed."""
        traj = goal.trajectory
        names = list(traj.joint_names)
        if sorted(names) != sorted(self.names):
            raise ValueError(f"joint names {names} are not this arm's {self.names}")
        order = [names.index(n) for n in self.names]
        if not traj.points:
            raise ValueError("a trajectory without points")
        times = [p.time_from_start.to_sec() for p in traj.points]
        if any(b < a for a, b in itertools.pairwise(times)):
            raise ValueError("trajectory points out of time order")
        positions = [[p.positions[i] for i in order] for p in traj.points]
        velocities = [
            [p.velocities[i] for i in order] if len(p.velocities) == len(names) else [0.0] * 7
            for p in traj.points
        ]
        with self.lock:
            if self.estop:
                raise ValueError("the robot is e-stopped")
            current = self.joints()[0]
            if times[0] > 0.0:
                times.insert(0, 0.0)
                positions.insert(0, current)
                velocities.insert(0, [0.0] * 7)
            if self.motion is not None:
                self._finish("preempted")
            self.motion = _Motion(
                start=self.now,
                times=np.asarray(times, dtype=np.float64),
                positions=np.asarray(positions, dtype=np.float64),
                velocities=np.asarray(velocities, dtype=np.float64),
            )
            self.person_sees_motion()
            return self.motion

    def _finish(self, outcome: str) -> None:
        motion = self.motion
        if motion is None:
            return
        self.motion = None
        self.hold = self.joints()[0] if outcome != "succeeded" else list(motion.positions[-1])
        self._command(self.hold, [0.0] * 7)
        motion.outcome = outcome
        motion.done.set()

    def stop(self, outcome: str = "preempted") -> None:
        with self.lock:
            self._finish(outcome)

    def _drive(self) -> None:
        m = self.motion
        if m is None:
            return
        tau = self.now - m.start
        if tau >= m.times[-1]:
            self._finish("succeeded")
            return
        i = int(np.searchsorted(m.times, tau, side="right")) - 1
        i = max(0, min(i, len(m.times) - 2))
        span = m.times[i + 1] - m.times[i]
        u = 0.0 if span <= 0 else (tau - m.times[i]) / span
        q = (1 - u) * m.positions[i] + u * m.positions[i + 1]
        qd = (m.positions[i + 1] - m.positions[i]) / span if span > 0 else np.zeros(len(self.names))
        self._command(q.tolist(), qd.tolist())

    # --- the gripper -------------------------------------------------------------------------

    def command_gripper(self, position: float) -> None:
        g = self.arm.gripper
        with self.lock:
            closing = abs(position - g.closed) < abs(position - g.open)
            self.gripper_target = g.closed if closing else g.open
            delay = self.config.pick_delay if closing else self.config.release_delay
            self.gripper_change_at = self.now + delay

    def _gripper(self) -> None:
        if self.now < self.gripper_change_at:
            return
        self.gripper_change_at = math.inf
        p, c, sc = self.p, self.c, self.sc
        closing = self.gripper_target == self.arm.gripper.closed
        self.gripper_position = self.gripper_target
        if closing and self.grasp < 0:
            tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)
            obj_pos, obj_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
            gap = math.dist(tip[4], obj_pos)
            if gap > GRASP_DISTANCE:
                self.rospy.logwarn(
                    f"the gripper closed {gap * 1000:.0f} mm from the object: nothing grasped"
                )
            else:
                self.grasp = grasp_where_it_is(p, c, sc, tip, obj_pos, obj_orn)[0]
        elif not closing and self.grasp >= 0:
            p.removeConstraint(self.grasp, physicsClientId=c)
            self.grasp = -1
        self.publish_gripper()

    def holding(self) -> bool:
        return self.grasp >= 0

    def wrist_force(self) -> tuple[float, float, float]:
        """What the wrist reads: the load the grasp carries (nothing without an object)."""
        if self.grasp < 0:
            return (0.0, 0.0, 0.0)
        f = self.p.getConstraintState(self.grasp, physicsClientId=self.c)
        return (float(f[0]), float(f[1]), float(f[2]))

    # --- the e-stop --------------------------------------------------------------------------

    def set_estop(self, on: bool) -> None:
        with self.lock:
            self.estop = on
            if on:
                self._finish("aborted")
        self.publish_state()

    # --- the person --------------------------------------------------------------------------

    def set_person(self, timing: PersonTiming, seed: int) -> None:
        with self.lock:
            if self.person.phase != "rest":
                return  # they are busy with the last handover: the next one waits its turn
            self.person = _Person(timing, random.Random(seed))
            rng = self.person.rng
            self.person.reaction = max(0.0, timing.reaction_time + rng.uniform(-0.05, 0.05))
            self.person.grip = (rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 0.0)
            self.person.jitter = (
                math.radians(rng.uniform(-10, 10)),
                math.radians(rng.uniform(-5, 15)),
            )

    def person_sees_motion(self) -> None:
        """The arm starts moving: a person who has not grasped yet waits on; one pulling lets go."""
        person = self.person
        if person.phase == "noticed":
            person.phase = "rest"
        elif person.phase in ("reaching", "pulling"):
            self._person_gives_up()

    def _activity(self, activity: str, start: float, end: float) -> None:
        msg = self._publishers["activity"].data_class(
            data=json.dumps({"activity": activity, "start": start, "end": end})
        )
        self._publishers["activity"].publish(msg)

    def _person_gives_up(self) -> None:
        person = self.person
        now = self.now
        if person.phase == "reaching":
            self._activity("reach", person.reach_start, now)
        else:
            self._activity("reach", person.reach_start, person.grasp_start)
            self._activity("grasp_pull", person.grasp_start, now)
        person.restore_start = now
        hand = (
            tuple(person.path[min(person.step, len(person.path) - 1)])
            if person.path is not None
            else scene.HAND_REST
        )
        person.path = hand_path(hand, scene.HAND_REST, person.timing.reach_speed, self.dt)
        person.step = 0
        person.phase = "returning"

    def _person(self) -> None:
        person, p, c, sc, dt = self.person, self.p, self.c, self.sc, self.dt
        t = person.timing
        now = self.now
        if person.phase == "rest":
            obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
            if (
                self.holding()
                and self.motion is None
                and max(abs(v) for v in self.joints()[1]) < STILL
                and math.dist(obj, scene.SHOULDER) <= PERSON_REACH
            ):
                person.phase, person.since = "noticed", now
        elif person.phase == "noticed":
            if now - person.since >= person.reaction:
                obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
                to_person = np.subtract(scene.SHOULDER, obj)
                flat = math.hypot(to_person[0], to_person[1])
                heading = math.atan2(to_person[1], to_person[0]) + person.jitter[0]
                rise = person.jitter[1]
                person.direction = (
                    math.cos(heading) * math.cos(rise),
                    math.sin(heading) * math.cos(rise),
                    math.sin(rise),
                )
                person.grip = (
                    GRIP_OFFSET * to_person[0] / flat,
                    GRIP_OFFSET * to_person[1] / flat + person.grip[0],
                    person.grip[1],
                )
                grip_at = tuple(np.add(obj, person.grip))
                if math.dist(grip_at, scene.SHOULDER) > PERSON_REACH:
                    person.phase = "out_of_reach"  # they stay seated and wait
                    return
                person.path = hand_path(scene.HAND_REST, grip_at, t.reach_speed, dt)
                person.step = 0
                person.phase = "reaching"
                person.reach_start = now
        elif person.phase == "out_of_reach":
            if not self.holding() or self.motion is not None:
                person.phase = "rest"
        elif person.phase == "reaching":
            person.step += 1
            if person.path is None or person.step >= len(person.path):
                person.phase = "pulling"
                person.grasp_start = now
                person.force = 0.0
        elif person.phase == "pulling":
            if not self.holding():  # the gripper opened: take it and carry it back
                self._activity("reach", person.reach_start, person.grasp_start)
                self._activity("grasp_pull", person.grasp_start, now)
                self._person_takes_it()
                return
            person.force = min(person.force + t.pull_rate * dt, t.max_pull)
            d = person.direction
            obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
            force = (person.force * d[0], person.force * d[1], person.force * d[2])
            p.applyExternalForce(sc.object, -1, force, obj, p.WORLD_FRAME, physicsClientId=c)
        elif person.phase == "carrying":
            assert person.path is not None
            if person.step < len(person.path):
                assert person.turns is not None
                p.changeConstraint(
                    person.holder,
                    jointChildPivot=person.path[person.step].tolist(),
                    jointChildFrameOrientation=person.turns[person.step].tolist(),
                    maxForce=PERSON_HOLD_FORCE,
                    physicsClientId=c,
                )
                person.step += 1
            else:  # put down: let go, and the hand goes back to rest
                p.removeConstraint(person.holder, physicsClientId=c)
                person.holder = -1
                rest = sc.object_rest
                g = person.grip
                down = (rest[0] + g[0], rest[1] + g[1], rest[2] + 0.002 + g[2])
                person.path = hand_path(down, scene.HAND_REST, t.reach_speed, dt)
                person.step = 0
                person.phase = "returning"
        elif person.phase == "returning":
            person.step += 1
            if person.path is None or person.step >= len(person.path):
                person.phase, person.since = "settling", now
        elif person.phase == "settling" and now - person.since >= t.rest_time:
            self._activity("restore", person.restore_start, now)
            person.phase = "rest"

    def _person_takes_it(self) -> None:
        person, p, c, sc = self.person, self.p, self.c, self.sc
        held_pos, held_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
        person.holder = hold_in_place(p, c, sc.object, held_pos, held_orn)
        p.changeConstraint(person.holder, maxForce=PERSON_HOLD_FORCE, physicsClientId=c)
        rest = sc.object_rest
        above = (rest[0], rest[1], rest[2] + PLACE_HEIGHT)
        down = (rest[0], rest[1], rest[2] + 0.002)
        speed = person.timing.carry_speed
        person.path = np.vstack(
            [hand_path(held_pos, above, speed, self.dt), hand_path(above, down, speed, self.dt)]
        )
        n = len(person.path)
        # the object turns upright during the first half of the carry (as in-process)
        person.turns = motion.slerp_many(
            held_orn, (0.0, 0.0, 0.0, 1.0), np.minimum(1.0, 2.0 * np.arange(n) / n)
        )
        person.step = 0
        person.restore_start = self.now
        person.phase = "carrying"

    # --- ROS ---------------------------------------------------------------------------------

    def publish_gripper(self) -> None:
        pub = self._publishers.get("gripper")
        if pub is None:
            return
        from intera_core_msgs.msg import IODataStatus, IODeviceStatus

        status = IODeviceStatus()
        status.time = self.stamp()
        status.device.name = "right_gripper"
        status.device.status.tag = "ready"
        status.signals = [
            IODataStatus(
                name="position_response_m",
                format='{"type":"float"}',
                data=json.dumps([self.gripper_position]),
            ),
            IODataStatus(
                name="is_gripping",
                format='{"type":"bool"}',
                data=json.dumps([self.holding()]),
            ),
        ]
        for s in status.signals:
            s.status.tag = "ready"
        pub.publish(status)

    def publish_state(self) -> None:
        pub = self._publishers.get("state")
        if pub is None:
            return
        if self.arm.robot_state is not None and self.arm.robot_state.type == "std_msgs/Bool":
            pub.publish(pub.data_class(data=self.estop))
            return
        msg = pub.data_class()
        msg.homed = msg.ready = True
        msg.enabled = not self.estop
        msg.stopped = self.estop
        msg.estop_button = 1 if self.estop else 0
        msg.estop_source = 1 if self.estop else 0
        pub.publish(msg)

    def _publish(self) -> None:
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        stamp = self.stamp()
        self._publishers["clock"].publish(Clock(clock=stamp))
        q, qd, effort = self.joints()
        js = JointState()
        js.header.stamp = stamp
        js.name = self.names
        js.position, js.velocity, js.effort = q, qd, effort
        self._publishers["joints"].publish(js)
        f = self.wrist_force()
        force_pub = self._publishers["force"]
        msg = force_pub.data_class()
        msg.header.stamp = stamp
        msg.header.frame_id = "base"
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = f
        if self.arm.force.type == "intera_core_msgs/EndpointState":
            x, y, z = self.p.getLinkState(self.sc.robot, self.sc.hand, physicsClientId=self.c)[4]
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
            msg.valid = True
        force_pub.publish(msg)

    def advertise(self) -> None:
        """Every interface of the arm file, and the simulation's own."""
        import actionlib
        import rospy
        from control_msgs.msg import (
            FollowJointTrajectoryAction,
            FollowJointTrajectoryFeedback,
            FollowJointTrajectoryResult,
            GripperCommandAction,
            GripperCommandResult,
        )
        from geometry_msgs.msg import WrenchStamped
        from intera_core_msgs.msg import EndpointState, IOComponentCommand, IODeviceStatus
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger, TriggerResponse

        arm = self.arm
        pubs = self._publishers
        pubs["clock"] = rospy.Publisher("/clock", Clock, queue_size=STREAM_QUEUE)
        pubs["joints"] = rospy.Publisher(arm.joint_states, JointState, queue_size=STREAM_QUEUE)
        force_type = EndpointState if arm.force.type.startswith("intera") else WrenchStamped
        pubs["force"] = rospy.Publisher(arm.force.topic, force_type, queue_size=STREAM_QUEUE)
        pubs["activity"] = rospy.Publisher(PERSON_ACTIVITY_TOPIC, String, queue_size=STREAM_QUEUE)
        if arm.robot_state is not None:
            if arm.robot_state.type == "std_msgs/Bool":
                from std_msgs.msg import Bool

                state_type: Any = Bool
            else:
                from intera_core_msgs.msg import RobotAssemblyState

                state_type = RobotAssemblyState
            pubs["state"] = rospy.Publisher(arm.robot_state.topic, state_type, queue_size=5)

        def on_person(msg: Any) -> None:
            try:
                data = json.loads(msg.data)
                timing = PersonTiming(**{k: float(v) for k, v in data["person"].items()})
                self.set_person(timing, int(data["seed"]))
            except (ValueError, KeyError, TypeError) as exc:
                rospy.logwarn(f"ignoring a malformed person message: {exc}")

        self._subs = [rospy.Subscriber(PERSON_TOPIC, String, on_person, queue_size=5)]
        if arm.gripper.interface == "intera_io":
            pubs["gripper"] = rospy.Publisher(arm.gripper.state, IODeviceStatus, queue_size=5)

            def on_io(msg: Any) -> None:
                try:
                    args = json.loads(msg.args)
                    position = float(args["signals"]["position_m"]["data"][0])
                except (ValueError, KeyError, TypeError, IndexError):
                    return  # another signal (or garbage): Intera ignores what it cannot apply
                if msg.op == "set":
                    self.command_gripper(position)

            self._subs.append(
                rospy.Subscriber(arm.gripper.command, IOComponentCommand, on_io, queue_size=5)
            )
        else:

            def grip(goal: Any) -> None:
                self.command_gripper(goal.command.position)
                deadline = time.monotonic() + 60.0
                while self.gripper_change_at < math.inf and time.monotonic() < deadline:
                    if gripper_server.is_preempt_requested():
                        gripper_server.set_preempted()
                        return
                    time.sleep(0.002)
                gripper_server.set_succeeded(
                    GripperCommandResult(
                        position=self.gripper_position,
                        effort=0.0,
                        stalled=self.holding(),
                        reached_goal=not self.holding(),
                    )
                )

            gripper_server = actionlib.SimpleActionServer(
                arm.gripper.action, GripperCommandAction, execute_cb=grip, auto_start=False
            )
            gripper_server.start()

        def execute(goal: Any) -> None:
            try:
                motion = self.follow(goal)
            except ValueError as exc:
                server.set_aborted(
                    FollowJointTrajectoryResult(
                        error_code=FollowJointTrajectoryResult.INVALID_GOAL, error_string=str(exc)
                    ),
                    str(exc),
                )
                return
            ticks = 0
            while ticks == 0 or not motion.done.wait(0.002):
                if ticks % 10 == 0:  # feedback: the robot's clock and where in the goal it is
                    with self.lock:
                        now = self.now
                    feedback = FollowJointTrajectoryFeedback()
                    feedback.header.stamp = rospy.Time.from_sec(now)
                    feedback.joint_names = self.names
                    feedback.desired.time_from_start = rospy.Duration.from_sec(
                        max(0.0, now - motion.start)
                    )
                    server.publish_feedback(feedback)
                ticks += 1
                if server.is_preempt_requested() or rospy.is_shutdown():
                    with self.lock:
                        if self.motion is motion:
                            self._finish("preempted")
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

        server = actionlib.SimpleActionServer(
            arm.trajectory_action, FollowJointTrajectoryAction, execute_cb=execute, auto_start=False
        )
        server.start()
        self._server = server

        def estop(_: Any) -> Any:
            self.set_estop(True)
            return TriggerResponse(success=True, message="e-stop asserted")

        def release(_: Any) -> Any:
            self.set_estop(False)
            return TriggerResponse(success=True, message="e-stop released")

        self._services = [
            rospy.Service(ESTOP_SERVICE, Trigger, estop),
            rospy.Service(RELEASE_ESTOP_SERVICE, Trigger, release),
        ]

    def run(self) -> None:
        """Step the physics until ROS shuts down, at most `rate` times real time."""
        rospy = self.rospy
        wall0 = time.perf_counter()
        k0 = self.k
        try:
            self._loop(rospy, wall0, k0)
        except rospy.ROSException:
            if not rospy.is_shutdown():
                raise  # a publisher closed while ROS goes on: a fault of this node

    def _loop(self, rospy: Any, wall0: float, k0: int) -> None:
        p, c = self.p, self.c
        while not rospy.is_shutdown():
            with self.lock:
                self._drive()
                self._gripper()
                self._person()
                p.stepSimulation(physicsClientId=c)
                self.k += 1
            if self.k % PUBLISH_EVERY == 0:
                self._publish()
            if self.k % STATE_EVERY == 0:
                self.publish_state()
                self.publish_gripper()
            if self.k % PUBLISH_EVERY == 0:
                ahead = wall0 + (self.k - k0) * self.dt / self.rate - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)

    def close(self) -> None:
        if self.c >= 0:
            self.p.disconnect(physicsClientId=self.c)
            self.c = -1


def serve(arm: Arm, config: RobotConfig, rate: float, ready: Any = None) -> str:
    """Run ros-sim until Ctrl-C or ROS shuts the node down (the reason is returned);
    `ready()` is called once it serves."""
    from opto_cli.robot.ros import node

    rospy = node.init("opto_ros_sim")
    rospy.set_param("/use_sim_time", True)
    if arm.robot_description is not None:
        rospy.set_param(arm.robot_description, scene.MODEL_PATH.read_text(encoding="utf-8"))
    sim = SimArm(arm, config, rate)
    try:
        sim.advertise()
        if ready is not None:
            ready()
        sim.run()
    finally:
        sim.close()
    return node.shutdown_reason()
