"""The bridge's goals to the arm's driver: trajectories on the FollowJointTrajectory action, the
gripper on its action or Intera's IO, each waited for on the robot's clock while the robot's
safety, the client's cancel and the driver's joint states are watched.

Each goal's id is the handover's key and the motion's name (`node.GoalIds`), so a driver's log
names the handover it belongs to. The robot's own trouble is an exception: `SafetyStopError` (a
stop on the robot-state topic), `DriverLostError` (no joint states), a `RuntimeError` (an aborted
trajectory, a gripper that closed on nothing); a cancel is `CancelledError`.
"""

from __future__ import annotations

import json
import statistics
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from opto_cli.robot.control import HandoverControl, SafetyStop, SafetyStopError
from opto_cli.robot.ros import node, robotiq
from opto_cli.robot.ros.arm import Arm
from opto_cli.robot.ros.feeds import Feeds

DRIVER_TIMEOUT = 5.0  # s of wall time without a joint state: the driver is gone
FRESH = 0.5  # s of wall time: a joint state younger than this says the driver is there
SERVER_WAIT = 10.0  # s of wall time for the trajectory action server to connect
ABORT_EXPLAINED = 1.0  # s of wall time for the robot state to say why a goal was aborted


class CancelledError(Exception):
    """The client cancelled the handover (or its connection dropped)."""


class DriverLostError(RuntimeError):
    """The arm's driver stopped publishing joint states."""


def trajectory_points(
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


def gripper_actions(arm: Arm) -> dict[str, Any]:
    """The gripper's action namespaces and their action types (none for Intera's IO)."""
    if arm.gripper.interface == "gripper_action":
        from control_msgs.msg import GripperCommandAction

        return {arm.gripper.action: GripperCommandAction}
    if arm.gripper.interface == "franka_gripper":
        from franka_gripper.msg import GraspAction, MoveAction

        ns = arm.gripper.action
        return {f"{ns}/grasp": GraspAction, f"{ns}/move": MoveAction}
    return {}


def gripped(interface: str, result: Any) -> bool:
    """Whether a closing goal's result says the gripper holds something: a GripperCommand that
    stalled (a ros_control gripper stops on the object), franka_gripper's grasp whose `success`
    says the width is within its epsilon (it never reports `stalled`). No result (a server
    that gives none) is taken as holding, as before."""
    if result is None:
        return True
    if interface == "franka_gripper":
        return bool(result.success)
    return bool(result.stalled)


class Goals:
    """The arm's action clients (connected on construction) and the waits around each goal."""

    def __init__(
        self,
        arm: Arm,
        feeds: Feeds,
        names: list[str],
        dt: float,
        master: node.MasterWatch | None = None,
    ) -> None:
        from control_msgs.msg import FollowJointTrajectoryAction

        self.arm, self.feeds, self.names, self.dt = arm, feeds, names, dt
        self.master = master
        self.control: HandoverControl | None = None  # the handover's, while one runs
        self.key = ""  # the handover's key, while one runs
        self._sent = 0
        self._used: set[str] = set()
        # rospy's time, not kept from /clock (`node.init`), is the joint states' at each goal
        clock = feeds.now if node.simulated_time() else None
        self.client = node.simple_client(arm.trajectory_action, FollowJointTrajectoryAction)
        self._goal_ids = node.GoalIds(self.client, clock)
        self._wait_for_server(self.client, arm.trajectory_action)
        self._grippers: dict[str, tuple[Any, node.GoalIds]] = {}  # namespace -> client, ids
        for ns, kind in gripper_actions(arm).items():
            client = node.simple_client(ns, kind)
            self._grippers[ns] = (client, node.GoalIds(client, clock))
            self._wait_for_server(client, ns)

    def _wait_for_server(self, client: Any, name: str) -> None:
        node.wait_for_action(client, name, SERVER_WAIT, f"arm file {self.arm.path}")

    # --- waiting -------------------------------------------------------------------------------

    def check(self) -> None:
        """Raise if the handover is cancelled, the robot stopped or its driver gone."""
        stop = self.feeds.safety()
        if stop is not None:
            raise SafetyStopError(stop)
        if self.control is not None and self.control.cancelled():
            raise CancelledError
        latest = self.feeds.joints.latest
        if latest is None or time.monotonic() - latest.received > DRIVER_TIMEOUT:
            raise DriverLostError(
                f"no joint states on {self.arm.joint_states} for {DRIVER_TIMEOUT:g} s: "
                + self._stopped()
            )

    def _stopped(self) -> str:
        """What stopped, as this node sees it: the master, else the arm's driver."""
        gone = None if self.master is None else self.master.gone()
        if gone is None:
            return "the arm's driver has stopped"
        return (
            f"{gone} (restart roscore and the arm's driver: the bridge registers with the new "
            "master by itself)"
        )

    def wait(self, done: Callable[[], bool], what: str, wall: float | None = None) -> None:
        """Until `done()`, checking the robot's safety and its driver; `wall` s at most."""
        deadline = None if wall is None else time.monotonic() + wall
        while not done():
            if deadline is not None and time.monotonic() > deadline:
                raise RuntimeError(f"timed out waiting for {what}")
            if self.feeds.joints.latest is not None:
                self.check()
            time.sleep(0.002)

    def ready(self) -> None:
        """Before a handover: fresh joint states and the action servers connected. After the
        driver restarts, ROS takes a moment to connect this node to it again; a driver that
        does not come back within DRIVER_TIMEOUT s is lost."""
        deadline = time.monotonic() + DRIVER_TIMEOUT
        clients = [(self.client, self.arm.trajectory_action)]
        clients += [(client, ns) for ns, (client, _) in self._grippers.items()]
        while True:
            latest = self.feeds.joints.latest
            fresh = latest is not None and time.monotonic() - latest.received < FRESH
            waiting = [name for client, name in clients if not node.action_connected(client)]
            state_known = self.arm.robot_state is None or self.feeds.state.latest is not None
            if fresh and not waiting and state_known:
                return
            if time.monotonic() > deadline:
                self.check()  # stale joint states: DriverLostError
                if waiting:
                    raise DriverLostError(
                        f"the action {waiting[0]} does not answer: {self._stopped()}"
                    )
                assert self.arm.robot_state is not None
                raise DriverLostError(  # not knowing whether the arm is stopped, it stays still
                    f"no robot state on {self.arm.robot_state.topic} for {DRIVER_TIMEOUT:g} s"
                )
            time.sleep(0.02)

    def wait_robot_time(self, t: float, what: str) -> None:
        self.wait(lambda: self.feeds.now() >= t, what)

    # --- motions -------------------------------------------------------------------------------

    def execute(self, q: np.ndarray, what: str, name: str) -> tuple[float, float]:
        """Follow the per-step trajectory `q` as goal `name` of this handover (its goal id is
        the handover's key and `name`); (start, end) on the robot's clock, the joint states'.

        The start is the first feedback's stamp less its time from the goal's start, less how
        far the feedback's clock runs ahead of the joint states' (the median over the goal's
        feedback of its stamp less the latest joint state's when it came): a driver may stamp
        the two on different clocks, and the peak's window and the timeline are the joint
        states'."""
        import actionlib
        import rospy
        from control_msgs.msg import FollowJointTrajectoryGoal
        from trajectory_msgs.msg import JointTrajectoryPoint

        self.check()
        goal = FollowJointTrajectoryGoal()
        goal.trajectory.joint_names = self.names
        for t, qi, vi in trajectory_points(q, self.dt, self.arm.points_per_second):
            goal.trajectory.points.append(
                JointTrajectoryPoint(
                    positions=qi, velocities=vi, time_from_start=rospy.Duration.from_sec(t)
                )
            )
        duration = len(q) * self.dt
        done = threading.Event()
        starts: list[float] = []  # the goal's start on the feedback's clock
        offsets: list[float] = []  # how far the feedback's clock runs ahead of the joint states'

        def on_feedback(feedback: Any) -> None:
            stamp = feedback.header.stamp.to_sec()
            offsets.append(stamp - self.feeds.now())
            if not starts:
                starts.append(stamp - feedback.desired.time_from_start.to_sec())

        self._goal_ids.next = self._goal_id(name)
        self.client.send_goal(goal, done_cb=lambda *_: done.set(), feedback_cb=on_feedback)
        try:
            self.wait(
                lambda: done.is_set() or self._accepted(self.client),
                f"{self.arm.trajectory_action} to accept the goal of {what}",
                SERVER_WAIT,
            )
            self.wait(done.is_set, what)
        except BaseException:
            self.client.cancel_goal()
            raise
        state = self.client.get_state()
        if state != actionlib.GoalStatus.SUCCEEDED:
            self._explain_abort()
            result = self.client.get_result()  # a FollowJointTrajectoryResult, or None
            said = "" if result is None else result.error_string
            detail = said or self.client.get_goal_status_text()
            why = (
                f"the trajectory action {self.arm.trajectory_action} did not finish {what} "
                f"(status {actionlib.GoalStatus.to_string(state)}: {detail})"
            )
            if state == actionlib.GoalStatus.ABORTED:  # the driver stopped the arm itself
                raise SafetyStopError(SafetyStop("protective_stop", why))
            raise RuntimeError(why)
        if starts:
            start = starts[0] - statistics.median(list(offsets))
        else:
            start = self.feeds.now() - duration
        end = start + duration
        self.wait_robot_time(end, f"the end of {what}")
        return start, end

    def _goal_id(self, name: str) -> str:
        """The handover's key and the motion's name; never the same twice in this process (an
        action server ignores a goal whose id it has seen: a version-1 handover has no key)."""
        self._sent += 1
        goal_id = f"{self.key}/{name}" if self.key else f"opto-bridge/{self._sent}/{name}"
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
            self.check()
            time.sleep(0.02)

    # --- the gripper ---------------------------------------------------------------------------

    def _robotiq(self, close: bool, target: float, what: str) -> float:
        """A Robotiq 2F through its driver's registers: there when a state heard since the
        command echoes its position (gPR) and is no longer moving; a close that reached its
        position without stopping on anything (gOBJ 3) closed on nothing."""
        from robotiq_2f_gripper_control.msg import Robotiq2FGripper_robot_output

        g = self.arm.gripper
        registers = robotiq.command(target, g.speed, g.max_effort, g.stroke)
        sent = time.monotonic()
        self.feeds.robotiq_pub.publish(Robotiq2FGripper_robot_output(**registers))

        def there() -> bool:
            s = self.feeds.grip.latest
            return (
                s is not None
                and s.received > sent
                and s.value.gPR == registers["rPR"]
                and s.value.gOBJ != robotiq.MOVING
            )

        deadline, wall = self.feeds.now() + g.timeout, sent + g.timeout
        now = self.feeds.now
        self.wait(lambda: there() or (now() > deadline and time.monotonic() > wall), what)
        if not there():
            raise RuntimeError(f"timed out waiting for {what} ({g.timeout:g} s)")
        s = self.feeds.grip.latest
        assert s is not None
        if close and s.value.gOBJ != robotiq.CONTACT_CLOSING:
            raise RuntimeError("the gripper closed on nothing at the pick-up place")
        return s.stamp

    def _gripper_goal(self, close: bool) -> tuple[Any, str]:
        """The goal that closes or opens the gripper, and the action it goes to: a
        GripperCommand; or franka_gripper's grasp (closing: it succeeds only if it holds
        something `closed` ± `epsilon` wide) or move (opening)."""
        g = self.arm.gripper
        if g.interface == "gripper_action":
            from control_msgs.msg import GripperCommandGoal

            goal = GripperCommandGoal()
            goal.command.position = g.closed if close else g.open
            goal.command.max_effort = g.max_effort
            return goal, g.action
        from franka_gripper.msg import GraspEpsilon, GraspGoal, MoveGoal

        if close:
            epsilon = GraspEpsilon(inner=g.epsilon, outer=g.epsilon)
            grasp = GraspGoal(width=g.closed, epsilon=epsilon, speed=g.speed, force=g.max_effort)
            return grasp, f"{g.action}/grasp"
        return MoveGoal(width=g.open, speed=g.speed), f"{g.action}/move"

    def gripper(self, close: bool) -> float:
        """Open or close the gripper; the robot's time when it got there."""
        g = self.arm.gripper
        target = g.closed if close else g.open
        asked = self.feeds.now()
        what = "the gripper to close" if close else "the gripper to open"
        if g.interface == "robotiq_2f":
            return self._robotiq(close, target, what)
        if g.interface != "intera_io":
            goal, ns = self._gripper_goal(close)
            client, ids = self._grippers[ns]
            done = threading.Event()
            ids.next = self._goal_id("close" if close else "open")
            client.send_goal(goal, done_cb=lambda *_: done.set())
            self.wait(
                lambda: done.is_set() or self._accepted(client),
                f"{ns} to accept the goal of {what}",
                SERVER_WAIT,
            )
            self.wait(done.is_set, what)
            if close and not gripped(g.interface, client.get_result()):
                raise RuntimeError("the gripper closed on nothing at the pick-up place")
            return self.feeds.now()
        import rospy
        from intera_core_msgs.msg import IOComponentCommand

        args = {"signals": {"position_m": {"data": [target], "format": {"type": "float"}}}}
        self.feeds.io_pub.publish(
            IOComponentCommand(time=rospy.Time.from_sec(asked), op="set", args=json.dumps(args))
        )
        middle = (g.open + g.closed) / 2

        def there() -> bool:
            s = self.feeds.grip.latest
            if s is None or s.stamp < asked:
                return False
            position = s.value.get("position_response_m")
            if not isinstance(position, int | float):
                return False
            return bool(position < middle) == close

        # late on both clocks: under a sim faster than real time the robot's clock alone
        # would count this node's own message latency against the gripper
        deadline, wall = asked + g.timeout, time.monotonic() + g.timeout
        now = self.feeds.now
        self.wait(lambda: there() or (now() > deadline and time.monotonic() > wall), what)
        if not there():
            raise RuntimeError(f"timed out waiting for {what} ({g.timeout:g} s)")
        s = self.feeds.grip.latest
        assert s is not None
        if close and not s.value.get("is_gripping", True):
            raise RuntimeError("the gripper closed on nothing at the pick-up place")
        return s.stamp
