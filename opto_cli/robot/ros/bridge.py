"""`opto robot ros-bridge`: any ROS 1 arm as a robot-protocol backend (docs/ros.md).

`RosArm` is a `Robot`: `RobotServer` serves it like the simulated Sawyer. It plans each handover
itself on the arm's kinematics (pybullet's IK on the arm file's URDF, the same planner as the
in-process robot: the reach a straight line with the tool's speed capped at V_max) and drives the
arm through the interfaces the arm file names:

  pick     FollowJointTrajectory goal down to the object; the gripper closes; (one goal:)
  move     lift, to the fixed start pose, and
  reach    the straight line to (x, y, z);
  wait     hold; tare the force reading `settle_time` after the reach, then watch the pull;
  release  the pull exceeded F_min: the gripper opens;
  retract  a goal back above the pick-up place.

What it records is what it commanded and observed, on the robot's clock (the driver's stamps):
the trajectory's start from the action's feedback, the peak tool speed from the joint states
(forward kinematics of every sample during the reach), the pull and where the arm stopped from
the force and joint messages at the tare. The person's activities come from whatever publishes
them on `/opto_sim/person_activity` (ros-sim does; a motion-capture node could); without one
the timeline has the robot's activities only.

The robot's own trouble is an exception, which the server answers `robot_error` and the session
pauses on (nothing of the handover in flight is recorded; `--resume` runs it again): an e-stop,
error or disabled arm on the robot-state topic (`SafetyStopError`; the trajectory in flight is
cancelled), a driver that stopped publishing (`DriverLostError`), an aborted trajectory, a
gripper that closed on nothing.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import queue
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opto_cli.errors import OptoError
from opto_cli.robot import ClosesOnExit, bullet, cancelled_result, limits, motion
from opto_cli.robot.control import HandoverControl, SafetyStop, SafetyStopError
from opto_cli.robot.planner import DOWN, ArmModel, Joints, Plan, Planner
from opto_cli.robot.ros import node
from opto_cli.robot.ros.arm import Arm
from opto_cli.robot.ros.sim import PERSON_ACTIVITY_TOPIC, PERSON_TOPIC
from opto_cli.robot.types import (
    HandoverRequest,
    HandoverResult,
    Interval,
    RobotConfig,
)

DRIVER_TIMEOUT = 5.0  # s of wall time without a joint state: the driver is gone
FRESH = 0.5  # s of wall time: a joint state younger than this says the driver is there
SERVER_WAIT = 10.0  # s of wall time for the trajectory action server to connect
PEAK_SETTLE = 8  # physics steps of samples after the reach still counted toward its peak
HOME_TOLERANCE = 0.01  # rad: further from the retract pose, the arm is moved there first
STREAM_QUEUE = 5000  # messages this node may fall behind on a topic before rospy drops any (a
# dropped joint or force sample is a measurement lost: better late than never)
PERSON_WAIT = 60.0  # s of the robot's clock to wait for the person's activities after the retract
FORCE_HISTORY = 4096  # force samples kept (about 30 s at 120 Hz): a bridge that runs behind the
# robot's clock still sees a pull that began before it started watching
ABORT_EXPLAINED = 1.0  # s of wall time for the robot state to say why a goal was aborted


class _CancelledError(Exception):
    """The client cancelled the handover (or its connection dropped)."""


class DriverLostError(RuntimeError):
    """The arm's driver stopped publishing joint states."""


@dataclass(frozen=True)
class _Sample:
    stamp: float  # s on the robot's clock
    value: Any
    received: float  # time.monotonic() when it came


class _Feed:
    """The latest message of one topic, and a condition to wait for the next."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.latest: _Sample | None = None

    def put(self, stamp: float, value: Any) -> None:
        with self.cond:
            self.latest = _Sample(stamp, value, time.monotonic())
            self.cond.notify_all()


def _trajectory_points(
    q: np.ndarray, dt: float, per_second: float
) -> list[tuple[float, list[float], list[float]]]:
    """(time from start, positions, velocities) every 1/per_second s of a per-step trajectory
    (`q[i]` is where the arm is after step i + 1), ending exactly at its last step, at rest."""
    every = max(1, round(1.0 / (per_second * dt)))
    index = list(range(every - 1, len(q), every))
    if not index or index[-1] != len(q) - 1:
        index.append(len(q) - 1)
    velocity = np.gradient(q, dt, axis=0) if len(q) > 1 else np.zeros_like(q)
    velocity[-1] = 0.0
    return [((i + 1) * dt, q[i].tolist(), velocity[i].tolist()) for i in index]


class RosArm(ClosesOnExit):
    """A ROS 1 arm as a `Robot` (the arm file names its interfaces)."""

    def __init__(self, arm: Arm, config: RobotConfig, wait: float = 10.0) -> None:
        check = limits.check_config
        try:
            check(config)
        except limits.LimitError as exc:
            raise OptoError(f"robot.{exc.key}: {exc.expected}") from None
        if config.move_speed > arm.tool_speed:
            raise OptoError(
                f"robot.move_speed {config.move_speed} m/s is above the arm file's "
                f"limits.tool_speed {arm.tool_speed} m/s"
            )
        rospy = self.rospy = node.init("opto_ros_bridge")
        import actionlib
        from control_msgs.msg import FollowJointTrajectoryAction

        self.arm = arm
        self.config = config
        self.dt = config.timestep
        self._closed = False
        self._tmp: Path | None = None
        node.check_interfaces(arm, rospy.get_name(), wait)
        urdf = arm.urdf
        if urdf is None:
            text = node.robot_description(arm, wait)
            fd, name = tempfile.mkstemp(prefix="opto-ros-", suffix=".urdf")
            with os.fdopen(fd, "w", encoding="utf-8") as out:
                out.write(text)
            urdf = self._tmp = Path(name)
        p = bullet.pybullet()
        try:
            self.planner = Planner(p, config, ArmModel(urdf, arm.tool_link, arm.joints, arm.rest))
        except ValueError as exc:
            raise OptoError(f"arm file {arm.path}: kinematics: {exc}") from None
        self.names = list(arm.joints or self.planner.joint_names)
        self._plan_fixed()

        self.joints = _Feed()
        self.force = _Feed()
        self.grip = _Feed()
        self.state = _Feed()
        self._forces: queue.Queue[_Sample] = queue.Queue()
        self._recent_forces: deque[_Sample] = deque(maxlen=FORCE_HISTORY)
        self._watching_force = False
        self._recording: list[_Sample] | None = None
        self._activities: list[tuple[str, float, float]] = []
        self._activity_lock = threading.Lock()
        self._feedback_start: float | None = None
        self._control: HandoverControl | None = None
        self._key = ""
        self._sent = 0
        self._used: set[str] = set()
        self._activity = ""
        self._subscribe()
        self.client = actionlib.SimpleActionClient(
            arm.trajectory_action, FollowJointTrajectoryAction
        )
        self._goal_ids = node.GoalIds(self.client)
        self._wait_for_server(self.client, arm.trajectory_action)
        if arm.gripper.interface == "gripper_action":
            from control_msgs.msg import GripperCommandAction

            self.gripper_client = actionlib.SimpleActionClient(
                arm.gripper.action, GripperCommandAction
            )
            self._gripper_ids = node.GoalIds(self.gripper_client)
            self._wait_for_server(self.gripper_client, arm.gripper.action)
        self._wait(lambda: self.joints.latest is not None, "the first joint state", SERVER_WAIT)
        self.name = f"{arm.name} via ROS ({node.master_uri()})"

    # --- set-up --------------------------------------------------------------------------------

    def _plan_fixed(self) -> None:
        cfg, planner = self.config, self.planner
        q_retract, err = planner.pose(cfg.retract, DOWN)
        if err > cfg.reach_tolerance:
            raise OptoError(f"the arm cannot reach its retract pose {list(cfg.retract)}")
        descend = planner.line(cfg.retract, cfg.pick, q_retract, DOWN)
        if not descend.ok:
            raise OptoError(f"the arm cannot reach the pick-up place {list(cfg.pick)}")
        q_start, err = planner.pose(cfg.start)
        if err > cfg.reach_tolerance:
            raise OptoError(f"the arm cannot reach its start pose {list(cfg.start)}")
        self.q_retract: Joints = q_retract
        self.q_start: Joints = q_start
        self.descend = self._timed(descend, cfg.move_speed)
        self.lift = self._timed(descend.reversed(), cfg.move_speed)
        self.move = self._timed(planner.joint_move(q_retract, q_start), cfg.move_speed)

    def _timed(self, plan: Plan, speed: float) -> np.ndarray:
        q, _ = motion.timed(plan.s, plan.q, speed, self.config.max_acceleration, self.dt)
        return q

    def _subscribe(self) -> None:
        import rospy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        arm = self.arm
        index: dict[tuple[str, ...], list[int] | None] = {}

        def on_joints(msg: Any) -> None:
            key = tuple(msg.name)
            if key not in index:
                try:
                    index[key] = [key.index(n) for n in self.names]
                except ValueError:
                    index[key] = None  # another group's joints (Intera: the head)
            order = index[key]
            if order is None or len(msg.position) < len(key):
                return
            sample_q = tuple(float(msg.position[i]) for i in order)
            stamp = msg.header.stamp.to_sec()
            self.joints.put(stamp, sample_q)
            recording = self._recording
            if recording is not None:
                recording.append(_Sample(stamp, sample_q, time.monotonic()))

        def on_force(msg: Any) -> None:
            f = msg.wrench.force
            vec = (float(f.x), float(f.y), float(f.z))
            stamp = msg.header.stamp.to_sec()
            self.force.put(stamp, vec)
            sample = _Sample(stamp, vec, time.monotonic())
            self._recent_forces.append(sample)
            if self._watching_force:
                self._forces.put(sample)

        def on_activity(msg: Any) -> None:
            try:
                data = json.loads(msg.data)
                item = (str(data["activity"]), float(data["start"]), float(data["end"]))
            except (ValueError, KeyError, TypeError):
                return
            with self._activity_lock:
                self._activities.append(item)

        force_type: Any
        if arm.force.type == "intera_core_msgs/EndpointState":
            from intera_core_msgs.msg import EndpointState

            force_type = EndpointState
        else:
            from geometry_msgs.msg import WrenchStamped

            force_type = WrenchStamped
        self._subs = [
            rospy.Subscriber(arm.joint_states, JointState, on_joints, queue_size=STREAM_QUEUE),
            rospy.Subscriber(arm.force.topic, force_type, on_force, queue_size=STREAM_QUEUE),
        ]
        self._activity_sub = rospy.Subscriber(
            PERSON_ACTIVITY_TOPIC, String, on_activity, queue_size=STREAM_QUEUE
        )
        self._person_pub = rospy.Publisher(PERSON_TOPIC, String, queue_size=2, latch=True)
        if arm.gripper.interface == "intera_io":
            from intera_core_msgs.msg import IOComponentCommand, IODeviceStatus

            def on_grip(msg: Any) -> None:
                signals = {}
                for s in msg.signals:
                    try:
                        signals[s.name] = json.loads(s.data)[0]
                    except (ValueError, IndexError, TypeError):
                        continue
                self.grip.put(msg.time.to_sec(), signals)

            self._subs.append(rospy.Subscriber(arm.gripper.state, IODeviceStatus, on_grip))
            self._io_pub = rospy.Publisher(arm.gripper.command, IOComponentCommand, queue_size=5)
        if arm.robot_state is not None:
            topic = arm.robot_state.topic
            if arm.robot_state.type == "std_msgs/Bool":
                from std_msgs.msg import Bool

                def on_state(msg: Any) -> None:
                    stop = SafetyStop("estop", f"{topic} is true") if msg.data else None
                    self.state.put(0.0, stop)

                self._subs.append(rospy.Subscriber(arm.robot_state.topic, Bool, on_state))
            else:
                from intera_core_msgs.msg import RobotAssemblyState

                def on_assembly(msg: Any) -> None:
                    self.state.put(0.0, assembly_stop(msg, topic))

                self._subs.append(
                    rospy.Subscriber(arm.robot_state.topic, RobotAssemblyState, on_assembly)
                )

    def _wait_for_server(self, client: Any, name: str) -> None:
        node.wait_for_action(client, name, SERVER_WAIT, f"arm file {self.arm.path}")

    # --- waiting -------------------------------------------------------------------------------

    def safety(self) -> SafetyStop | None:
        """The robot-state topic's latest word: a stop, or None when the arm may move."""
        state = self.state.latest
        stop: SafetyStop | None = None if state is None else state.value
        return stop

    def _check(self) -> None:
        """Raise if the handover is cancelled, the robot stopped or its driver gone."""
        stop = self.safety()
        if stop is not None:
            raise SafetyStopError(stop)
        if self._control is not None and self._control.cancelled():
            raise _CancelledError
        latest = self.joints.latest
        if latest is None or time.monotonic() - latest.received > DRIVER_TIMEOUT:
            raise DriverLostError(
                f"no joint states on {self.arm.joint_states} for {DRIVER_TIMEOUT:g} s: "
                "the arm's driver has stopped"
            )

    def _wait(self, done: Callable[[], bool], what: str, wall: float | None = None) -> None:
        """Until `done()`, checking the robot's safety and its driver; `wall` s at most."""
        deadline = None if wall is None else time.monotonic() + wall
        while not done():
            if deadline is not None and time.monotonic() > deadline:
                raise RuntimeError(f"timed out waiting for {what}")
            if self.joints.latest is not None:
                self._check()
            time.sleep(0.002)

    def _ready(self) -> None:
        """Before a handover: fresh joint states and the action servers connected. After the
        driver restarts, ROS takes a moment to connect this node to it again; a driver that
        does not come back within DRIVER_TIMEOUT s is lost."""
        deadline = time.monotonic() + DRIVER_TIMEOUT
        clients = [(self.client, self.arm.trajectory_action)]
        if self.arm.gripper.interface == "gripper_action":
            clients.append((self.gripper_client, self.arm.gripper.action))
        while True:
            latest = self.joints.latest
            fresh = latest is not None and time.monotonic() - latest.received < FRESH
            waiting = [name for client, name in clients if not node.action_connected(client)]
            state_known = self.arm.robot_state is None or self.state.latest is not None
            if fresh and not waiting and state_known:
                return
            if time.monotonic() > deadline:
                self._check()  # stale joint states: DriverLostError
                if waiting:
                    raise DriverLostError(
                        f"the action {waiting[0]} does not answer: the arm's driver has stopped"
                    )
                assert self.arm.robot_state is not None
                raise DriverLostError(  # not knowing whether the arm is stopped, it stays still
                    f"no robot state on {self.arm.robot_state.topic} for {DRIVER_TIMEOUT:g} s"
                )
            time.sleep(0.02)

    def now(self) -> float:
        """The robot's clock: the latest joint state's stamp."""
        latest = self.joints.latest
        return 0.0 if latest is None else latest.stamp

    def _wait_robot_time(self, t: float, what: str) -> None:
        self._wait(lambda: self.now() >= t, what)

    # --- motions -------------------------------------------------------------------------------

    def execute(self, q: np.ndarray, what: str, name: str) -> tuple[float, float]:
        """Follow the per-step trajectory `q` as goal `name` of this handover (its goal id is
        the handover's key and `name`); (start, end) on the robot's clock."""
        import actionlib
        import rospy
        from control_msgs.msg import FollowJointTrajectoryGoal
        from trajectory_msgs.msg import JointTrajectoryPoint

        self._check()
        goal = FollowJointTrajectoryGoal()
        goal.trajectory.joint_names = self.names
        for t, qi, vi in _trajectory_points(q, self.dt, self.arm.points_per_second):
            goal.trajectory.points.append(
                JointTrajectoryPoint(
                    positions=qi, velocities=vi, time_from_start=rospy.Duration.from_sec(t)
                )
            )
        duration = len(q) * self.dt
        done = threading.Event()
        starts: list[float] = []

        def on_feedback(feedback: Any) -> None:
            if not starts:
                starts.append(
                    feedback.header.stamp.to_sec() - feedback.desired.time_from_start.to_sec()
                )

        self._goal_ids.next = self._goal_id(name)
        self.client.send_goal(goal, done_cb=lambda *_: done.set(), feedback_cb=on_feedback)
        try:
            self._wait(
                lambda: done.is_set() or self._accepted(self.client),
                f"{self.arm.trajectory_action} to accept the goal of {what}",
                SERVER_WAIT,
            )
            self._wait(done.is_set, what)
        except BaseException:
            self.client.cancel_goal()
            raise
        state = self.client.get_state()
        if state != actionlib.GoalStatus.SUCCEEDED:
            self._explain_abort()
            result = self.client.get_result()
            detail = getattr(result, "error_string", "") or self.client.get_goal_status_text()
            raise RuntimeError(
                f"the trajectory action {self.arm.trajectory_action} did not finish {what} "
                f"(status {actionlib.GoalStatus.to_string(state)}: {detail})"
            )
        start = starts[0] if starts else self.now() - duration
        end = start + duration
        self._wait_robot_time(end, f"the end of {what}")
        return start, end

    def _goal_id(self, name: str) -> str:
        """The handover's key and the motion's name; never the same twice in this process (an
        action server ignores a goal whose id it has seen: a version-1 handover has no key)."""
        self._sent += 1
        goal_id = f"{self._key}/{name}" if self._key else f"opto-bridge/{self._sent}/{name}"
        if goal_id in self._used:
            goal_id = f"{goal_id}/{self._sent}"
        self._used.add(goal_id)
        return goal_id

    @staticmethod
    def _accepted(client: Any) -> bool:
        import actionlib

        return bool(client.get_state() != actionlib.GoalStatus.PENDING)

    def _explain_abort(self) -> None:
        """A goal that did not succeed: give the robot state a moment to say it was a stop (its
        message may come after the action's result), or the client a cancel; else return."""
        deadline = time.monotonic() + ABORT_EXPLAINED
        while time.monotonic() < deadline:
            self._check()
            time.sleep(0.02)

    def gripper(self, close: bool) -> float:
        """Open or close the gripper; the robot's time when it got there."""
        g = self.arm.gripper
        target = g.closed if close else g.open
        asked = self.now()
        what = "the gripper to close" if close else "the gripper to open"
        if g.interface == "gripper_action":
            from control_msgs.msg import GripperCommandGoal

            done = threading.Event()
            goal = GripperCommandGoal()
            goal.command.position = target
            goal.command.max_effort = g.max_effort
            self._gripper_ids.next = self._goal_id("close" if close else "open")
            self.gripper_client.send_goal(goal, done_cb=lambda *_: done.set())
            accepted = self._accepted
            self._wait(
                lambda: done.is_set() or accepted(self.gripper_client),
                f"{g.action} to accept the goal of {what}",
                SERVER_WAIT,
            )
            self._wait(done.is_set, what)
            result = self.gripper_client.get_result()
            if close and result is not None and not result.stalled:
                raise RuntimeError("the gripper closed on nothing at the pick-up place")
            return self.now()
        import rospy
        from intera_core_msgs.msg import IOComponentCommand

        args = {"signals": {"position_m": {"data": [target], "format": {"type": "float"}}}}
        self._io_pub.publish(
            IOComponentCommand(time=rospy.Time.from_sec(asked), op="set", args=json.dumps(args))
        )
        middle = (g.open + g.closed) / 2

        def there() -> bool:
            s = self.grip.latest
            if s is None or s.stamp < asked:
                return False
            position = s.value.get("position_response_m")
            if not isinstance(position, int | float):
                return False
            return bool(position < middle) == close

        # late on both clocks: under a sim faster than real time the robot's clock alone
        # would count this node's own message latency against the gripper
        deadline, wall = asked + g.timeout, time.monotonic() + g.timeout
        self._wait(lambda: there() or (self.now() > deadline and time.monotonic() > wall), what)
        if not there():
            raise RuntimeError(f"timed out waiting for {what} ({g.timeout:g} s)")
        s = self.grip.latest
        assert s is not None
        if close and not s.value.get("is_gripping", True):
            raise RuntimeError("the gripper closed on nothing at the pick-up place")
        return s.stamp

    def forward(self, q: tuple[float, ...]) -> tuple[float, float, float]:
        return self.planner.forward(q)

    # --- the handover ----------------------------------------------------------------------------

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        """One handover (the reference server's `Backend`): a cancel stops the goal in flight
        and answers `cancelled`; a stop on the robot-state topic raises `SafetyStopError` (the
        goal in flight cancelled first); the arm then stays where it stopped, and the next
        handover first moves it back to the retract pose."""
        self._control, self._key = control, request.key
        self._activity = "the start"
        try:
            return self._handover(request)
        except _CancelledError:
            return cancelled_result(request.params, f"cancelled during {self._activity}")
        finally:
            self._control = None

    def _progress(self, activity: str) -> None:
        self._activity = activity
        if self._control is not None:
            self._control.progress(activity)

    def _handover(self, request: HandoverRequest) -> HandoverResult:
        from std_msgs.msg import String

        params, person, seed = request.params, request.person, request.seed
        try:
            limits.check_params(params)
        except limits.LimitError as exc:
            raise ValueError(f"{exc.key}: {exc.expected}") from None
        if params.v_max > self.arm.tool_speed:
            raise ValueError(
                f"v_max {params.v_max} m/s is above the arm's limits.tool_speed "
                f"{self.arm.tool_speed} m/s"
            )
        self._ready()
        self._check()
        cfg, planner = self.config, self.planner
        target = (float(params.x), float(params.y), float(params.z))
        plan = planner.line(cfg.start, target, self.q_start)
        reached_plan = plan.reached
        back = planner.joint_move(plan.end, self.q_retract) if plan.ok else None
        if not plan.ok or math.dist(reached_plan, target) > cfg.reach_tolerance or back is None:
            return HandoverResult(False, "no_trajectory", target, reached_plan, 0.0, 0.0, 0.0, ())
        reach = self._timed(plan, params.v_max)
        retract = self._timed(back, cfg.move_speed)
        self._person_pub.publish(
            String(
                data=json.dumps(
                    {"person": {k: float(v) for k, v in vars(person).items()}, "seed": seed}
                )
            )
        )
        self._home()
        with self._activity_lock:
            self._activities.clear()

        # pick, move, reach
        begun = time.monotonic()  # heard since: this robot's clock (a restarted one starts again)
        self._progress("pick")
        t0, _ = self.execute(self.descend, "the descent to the object", "pick")
        self.gripper(close=True)
        lift_move_reach = np.vstack([self.lift, self.move, reach])
        self._recording = []
        try:
            self._progress("reach")
            start, reach_end = self.execute(lift_move_reach, "the reach", "reach")
        finally:
            samples, self._recording = self._recording, None
        lift_end = start + len(self.lift) * self.dt
        move_end = lift_end + len(self.move) * self.dt
        robot = [
            Interval("robot", "pick", t0, lift_end),
            Interval("robot", "move", lift_end, move_end),
            Interval("robot", "reach", move_end, reach_end),
        ]
        peak = self._peak(samples or [], move_end, reach_end + PEAK_SETTLE * self.dt)

        # wait for the pull: from the samples stamped since the reach ended, those already heard
        # included (this node may run behind the robot's clock), never from when it looked
        while not self._forces.empty():
            self._forces.get_nowait()
        self._watching_force = True
        self._progress("wait")
        try:
            outcome, trigger, force, reached = self._watch(params.f_min, reach_end, begun)
        finally:
            self._watching_force = False
        if outcome == "success":
            robot.append(Interval("robot", "wait", reach_end, trigger))
            self._progress("release")
            # the trigger is the force topic's stamp; the gripper's clock (joint states) may run
            # a sample behind it, and the release cannot end before the pull that started it
            opened = max(trigger, self.gripper(close=False))
            robot.append(Interval("robot", "release", trigger, opened))
            self._progress("retract")
            _, end = self.execute(retract, "the retract", "retract")
            end = max(end, opened)
            robot.append(Interval("robot", "retract", opened, end))
        else:
            robot.append(Interval("robot", "wait", reach_end, trigger))
            self._progress("retract")
            _, end = self.execute(retract, "the retract (still holding the object)", "retract")
            end = max(end, trigger)
            robot.append(Interval("robot", "retract", trigger, end))
            # put the object back where the next handover picks it up (outside the timeline)
            self.execute(self.descend, "putting the object back", "put_back")
            self.gripper(close=False)
            self.execute(self.lift, "the lift after putting the object back", "lift")
        person_intervals = self._person_timeline(t0, outcome == "success", end)
        timeline = tuple(
            Interval(i.agent, i.activity, max(0.0, i.start - t0), max(0.0, i.end - t0))
            for i in robot + person_intervals
        )
        duration = max(i.end for i in timeline)
        return HandoverResult(
            success=outcome == "success",
            failure=None if outcome == "success" else "no_release",
            target=target,
            reached=reached,
            peak_speed=peak,
            release_force=force,
            duration=duration,
            timeline=timeline,
        )

    def _home(self) -> None:
        latest = self.joints.latest
        assert latest is not None
        if max(abs(a - b) for a, b in zip(latest.value, self.q_retract, strict=True)) <= (
            HOME_TOLERANCE
        ):
            return
        plan = self.planner.joint_move(tuple(latest.value), self.q_retract)
        self._progress("move")
        self.execute(
            self._timed(plan, self.config.move_speed), "the move to the retract pose", "home"
        )

    def _peak(self, samples: list[_Sample], t_from: float, t_to: float) -> float:
        points = [(s.stamp, self.forward(s.value)) for s in samples if t_from <= s.stamp <= t_to]
        peak = 0.0
        for (ta, pa), (tb, pb) in itertools.pairwise(points):
            if tb > ta:
                peak = max(peak, math.dist(pa, pb) / (tb - ta))
        return peak

    def _pull(self, f: tuple[float, float, float], tare: tuple[float, float, float]) -> float:
        axis = self.arm.force.axis
        if axis == "norm":
            return math.dist(f, tare)
        k = "xyz".index(axis)
        return self.arm.force.sign * (f[k] - tare[k])

    def _watch(
        self, f_min: float, reach_end: float, begun: float
    ) -> tuple[str, float, float, tuple[float, float, float]]:
        """(outcome, when, release force, reached): tare, then the first pull above f_min."""
        cfg = self.config
        t_tare = reach_end + cfg.settle_time
        t_timeout = reach_end + cfg.release_timeout
        tare: tuple[float, float, float] | None = None
        reached = (math.nan, math.nan, math.nan)
        for sample in self._force_samples(reach_end, begun):
            if tare is None:
                if sample.stamp >= t_tare:
                    tare = sample.value
                    q = self.joints.latest
                    assert q is not None
                    reached = self.forward(q.value)
                continue
            pull = self._pull(sample.value, tare)
            if pull > f_min:
                return "success", sample.stamp, pull, reached
            if sample.stamp >= t_timeout:
                return "no_release", sample.stamp, 0.0, reached
        raise AssertionError("the force samples never end")  # pragma: no cover

    def _force_samples(self, t_from: float, begun: float) -> Iterator[_Sample]:
        """The force samples stamped from `t_from` on, in order of their stamps: first those
        already heard since the handover `begun` (wall time), then each as it comes (a stop on
        the robot raised between them)."""
        last = -math.inf
        heard = [x for x in list(self._recent_forces) if x.received >= begun]
        for sample in sorted(heard, key=lambda x: x.stamp):
            if sample.stamp >= t_from and sample.stamp > last:
                last = sample.stamp
                yield sample
        while True:
            self._check()
            try:
                sample = self._forces.get(timeout=0.05)
            except queue.Empty:
                continue
            if sample.stamp >= t_from and sample.stamp > last:
                last = sample.stamp
                yield sample

    def _person_timeline(self, t0: float, released: bool, robot_end: float) -> list[Interval]:
        """The person's intervals from the activity topic: those of this handover, in order. A
        person who took the object (or reached for it) is waited for until they have put it
        back (`restore`), PERSON_WAIT s of the robot's clock at most: their messages may come
        later than the robot's, and the next handover starts with them at rest.

        This handover's part begins with the person's reach: what began after `t0` but before
        it is the end of an earlier handover's (a person still putting back an object they
        had reached for when that handover was cancelled) and is left out (`_this_handovers`)."""
        if self._activity_sub.get_num_connections() == 0:
            return []

        def seen() -> list[tuple[str, float, float]]:
            with self._activity_lock:
                return _this_handovers(self._activities, t0)

        def restored() -> bool:
            return any(a[0] == "restore" for a in seen())

        if released or any(a[0] == "reach" for a in seen()):
            limit, wall = robot_end + PERSON_WAIT, time.monotonic() + PERSON_WAIT
            self._wait(
                lambda: restored() or (self.now() > limit and time.monotonic() > wall),
                "the person to put the object back",
            )
        items = seen()
        reaches = [a[1] for a in items if a[0] == "reach"]
        out = [Interval("person", "wait", t0, min(reaches) if reaches else robot_end)]
        out += [Interval("person", a, s, e) for a, s, e in items]
        return out

    def workspace(self) -> dict[str, Any]:
        from opto_cli.robot.limits import PARAMETER_LIMITS

        ranges = {name: [low, high] for name, (low, _, high) in PARAMETER_LIMITS.items()}
        ranges["v_max"] = [ranges["v_max"][0], min(ranges["v_max"][1], self.arm.tool_speed)]
        return {
            "ranges": ranges,
            "statement": "positions inside these bounds may still be out of the arm's reach: "
            "such a handover fails no_trajectory (planned on the arm's URDF before anything "
            f"moves); v_max is capped by the arm file at {self.arm.tool_speed:g} m/s",
        }

    def on_shutdown(self, hook: Callable[[], None]) -> None:
        """Call `hook` when ROS ends this node."""
        self.rospy.on_shutdown(hook)

    def shutdown_reason(self) -> str:
        return node.shutdown_reason()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.planner.close()
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
        self.rospy.signal_shutdown("the bridge is closing")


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


def _this_handovers(
    activities: list[tuple[str, float, float]], t0: float
) -> list[tuple[str, float, float]]:
    """The person's activities of the handover that began at `t0`, in the order they began:
    from their first reach on (see `RosArm._person_timeline`)."""
    began = sorted((a for a in activities if a[1] >= t0), key=lambda a: a[1])
    first = next((i for i, a in enumerate(began) if a[0] == "reach"), len(began))
    return began[first:]
