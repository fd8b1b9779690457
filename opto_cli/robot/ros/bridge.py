"""`opto robot ros-bridge`: any ROS 1 arm as a robot-protocol backend (docs/ros.md).

`RosArm` is a `Robot`: `RobotServer` serves it like the simulated Sawyer. It plans each handover
itself on the arm's kinematics (pybullet's IK on the arm file's URDF, the same planner as the
in-process robot: the reach a straight line with the tool's speed capped at V_max) and drives the
arm through the interfaces the arm file names:

  pick     FollowJointTrajectory goal down to the object; the gripper closes; (one goal:)
  move     lift, to the fixed start pose, and
  reach    the straight line to (x, y, z);
  wait     hold; tare the force reading `settle_time` after the reach, then watch the pull;
  release  the pull exceeded F_min: the gripper keeps hold for the handover's `release_delay`
           (on the force samples' stamps), then opens;
  retract  a goal back above the pick-up place, the tool's speed capped at `retract_speed`.

What it records is what it commanded and observed, on the robot's clock (the joint states'
stamps): the trajectory's start from the action's feedback (put on the joint states' clock,
`Goals.execute`), the peak tool speed from the joint states
(forward kinematics of every sample during the reach), the pull and where the arm stopped from
the force and joint messages at the tare, the release from the pull's stamp to the gripper's
word that it is open. The retract's peak speed is measured the same way as the reach's: an arm
that left the person faster than `retract_speed` allows is a safety stop (`controller_fault`).
The person's activities come from whatever publishes them on `/opto_sim/person_activity`
(ros-sim does; a motion-capture node could); without one the timeline has the robot's
activities only. The handover's object (robot protocol 3's `object`) goes to ros-sim with the
person (`/opto_sim/person`); a real arm is handed it by the experimenter.

The robot's own trouble is an exception, which the server answers as a safety stop (the session
records the handover, pauses, and resumes only when the experimenter confirms the robot is clear):
an e-stop, error or disabled arm on the robot-state topic (`SafetyStopError`; the trajectory in
flight is cancelled), a trajectory goal the driver aborts (`protective_stop`), a driver that
stopped publishing (`DriverLostError`), a gripper that closed on nothing (`controller_fault`).

Here the plan and the handover's sequence; what the bridge hears of the arm is `feeds.py`, the
goals it sends and the waits around them `goals.py`, what it measures `measure.py`.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from opto_cli.errors import OptoError
from opto_cli.robot import ClosesOnExit, cancelled_result, ranges
from opto_cli.robot.control import HandoverControl, SafetyStop, SafetyStopError
from opto_cli.robot.controls import NAMES
from opto_cli.robot.ros import node
from opto_cli.robot.ros.arm import Arm
from opto_cli.robot.ros.feeds import Feeds, Sample
from opto_cli.robot.ros.goals import SERVER_WAIT, CancelledError, DriverLostError, Goals
from opto_cli.robot.ros.measure import Vec3, peak_speed, watch
from opto_cli.robot.sim import bullet, motion
from opto_cli.robot.sim.planner import DOWN, ArmModel, Joints, Plan, Planner
from opto_cli.robot.types import (
    HandoverRequest,
    HandoverResult,
    Interval,
    RobotConfig,
)
from opto_cli.robot.wire import SPEED_TOLERANCE

__all__ = ["DriverLostError", "RosArm"]

PEAK_SETTLE = 8  # physics steps of samples after the reach still counted toward its peak
HOME_TOLERANCE = 0.01  # rad: further from the retract pose, the arm is moved there first
PERSON_WAIT = 60.0  # s of the robot's clock to wait for the person's activities after the retract
CAPPED = ("v_max", "retract_speed")  # tool speeds the arm file's limits.tool_speed caps


class RosArm(ClosesOnExit):
    """A ROS 1 arm as a `Robot` (the arm file names its interfaces)."""

    controls: tuple[str, ...] = NAMES
    """What it applies, as the simulated Sawyer: the paper's five, `release_delay` and
    `retract_speed` (robot protocol 3's `hello` lists them)."""

    def __init__(self, arm: Arm, config: RobotConfig, wait: float = 10.0) -> None:
        check = ranges.check_config
        try:
            check(config)
        except ranges.LimitError as exc:
            raise OptoError(f"robot.{exc.key}: {exc.expected}") from None
        if config.move_speed > arm.tool_speed:
            raise OptoError(
                f"robot.move_speed {config.move_speed} m/s is above the arm file's "
                f"limits.tool_speed {arm.tool_speed} m/s"
            )
        rospy = self.rospy = node.init("opto_ros_bridge", clock=False)

        self.arm = arm
        self.config = config
        self.dt = config.timestep
        self._closed = False
        node.check_interfaces(arm, rospy.get_name(), wait)
        urdf, tmp = arm.urdf, None
        if urdf is None:
            text = node.robot_description(arm, wait)
            fd, name = tempfile.mkstemp(prefix="opto-ros-", suffix=".urdf")
            with os.fdopen(fd, "w", encoding="utf-8") as out:
                out.write(text)
            urdf = tmp = Path(name)
        p = bullet.pybullet()
        try:
            model = ArmModel(urdf, arm.tool_link, arm.joints, arm.rest, arm.frame.base_in_study())
            self.planner = Planner(p, config, model)
        except ValueError as exc:
            raise OptoError(f"arm file {arm.path}: kinematics: {exc}") from None
        finally:  # loaded once: the description's copy goes now, not when a killed bridge can't
            if tmp is not None:
                tmp.unlink(missing_ok=True)
        self.names = list(arm.joints or self.planner.joint_names)
        self._plan_fixed()

        self.feeds = Feeds(arm, self.names)
        self._activity = ""
        self.master = node.MasterWatch()
        self.goals = Goals(arm, self.feeds, self.names, self.dt, self.master)
        self.goals.wait(
            lambda: self.feeds.joints.latest is not None, "the first joint state", SERVER_WAIT
        )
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

    def safety(self) -> SafetyStop | None:
        """The robot-state topic's latest word: a stop, or None when the arm may move."""
        return self.feeds.safety()

    def now(self) -> float:
        """The robot's clock: the latest joint state's stamp."""
        return self.feeds.now()

    def forward(self, q: tuple[float, ...]) -> tuple[float, float, float]:
        return self.planner.forward(q)

    # --- the handover ----------------------------------------------------------------------------

    stops_mid_handover = True  # a cancel preempts the goal in flight

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        """One handover (the reference server's `Backend`): a cancel stops the goal in flight
        and answers `cancelled`; a stop on the robot-state topic raises `SafetyStopError` (the
        goal in flight cancelled first); the arm then stays where it stopped, and the next
        handover first moves it back to the retract pose."""
        self.goals.control, self.goals.key = control, request.key
        self._activity = "the start"
        try:
            return self._handover(request)
        except CancelledError:
            return cancelled_result(request.params, f"cancelled during {self._activity}")
        finally:
            self.goals.control = None

    def _progress(self, activity: str) -> None:
        self._activity = activity
        if self.goals.control is not None:
            self.goals.control.progress(activity)

    def _handover(self, request: HandoverRequest) -> HandoverResult:
        params, person, seed = request.params, request.person, request.seed
        try:
            ranges.check_params(params)
        except ranges.LimitError as exc:
            raise ValueError(f"{exc.key}: {exc.expected}") from None
        for name in CAPPED:
            if params[name] > self.arm.tool_speed:
                raise ValueError(
                    f"{name} {params[name]} m/s is above the arm's ranges.tool_speed "
                    f"{self.arm.tool_speed} m/s"
                )
        goals, feeds = self.goals, self.feeds
        goals.ready()
        goals.check()
        cfg, planner = self.config, self.planner
        target = (float(params["x"]), float(params["y"]), float(params["z"]))
        plan = planner.line(cfg.start, target, self.q_start)
        reached_plan = plan.reached
        back = planner.joint_move(plan.end, self.q_retract) if plan.ok else None
        if not plan.ok or math.dist(reached_plan, target) > cfg.reach_tolerance or back is None:
            return HandoverResult(False, "no_trajectory", target, reached_plan, 0.0, 0.0, 0.0, ())
        reach = self._timed(plan, params["v_max"])
        retract = self._timed(back, params["retract_speed"])
        feeds.publish_person(person, seed, request.payload)
        self._home()
        feeds.clear_activities()

        # pick, move, reach
        begun = time.monotonic()  # heard since: this robot's clock (a restarted one starts again)
        self._progress("pick")
        t0, _ = goals.execute(self.descend, "the descent to the object", "pick")
        goals.gripper(close=True)
        lift_move_reach = np.vstack([self.lift, self.move, reach])
        feeds.recording = []
        try:
            self._progress("reach")
            start, reach_end = goals.execute(lift_move_reach, "the reach", "reach")
        finally:
            samples, feeds.recording = feeds.recording, None
        lift_end = start + len(self.lift) * self.dt
        move_end = lift_end + len(self.move) * self.dt
        robot = [
            Interval("robot", "pick", t0, lift_end),
            Interval("robot", "move", lift_end, move_end),
            Interval("robot", "reach", move_end, reach_end),
        ]
        settled = reach_end + PEAK_SETTLE * self.dt
        peak = peak_speed(samples or [], move_end, settled, self.forward)

        # wait for the pull: from the samples stamped since the reach ended, those already heard
        # included (this node may run behind the robot's clock), never from when it looked
        feeds.forces.watch()
        self._progress("wait")
        held: float | None = None
        judged = False  # the watch ended in an outcome: the retract's goal follows
        try:
            forces = feeds.judged(feeds.forces.samples(reach_end, begun, goals.check))
            outcome, trigger, force, reached = watch(
                forces,
                self.config,
                self.arm.force,
                params["f_min"],
                reach_end,
                self._where,
            )
            if outcome == "success":
                robot.append(Interval("robot", "wait", reach_end, trigger))
                self._progress("release")
                held = keep_hold(forces, trigger, params["release_delay"])
            judged = True
        finally:
            feeds.forces.watching = False
            feeds.decided(opening=held is not None, retract=judged and held is None)
        if outcome == "success":
            # the trigger is the force topic's stamp; the gripper's clock (joint states) may run
            # a sample behind it, and the release cannot end before the pull that started it
            assert held is not None
            opened = max(held, goals.gripper(close=False))
            feeds.opened()
            robot.append(Interval("robot", "release", trigger, opened))
            self._progress("retract")
            end = self._retract(retract, "the retract", params["retract_speed"])
            end = max(end, opened)
            robot.append(Interval("robot", "retract", opened, end))
        else:
            robot.append(Interval("robot", "wait", reach_end, trigger))
            self._progress("retract")
            end = self._retract(
                retract, "the retract (still holding the object)", params["retract_speed"]
            )
            end = max(end, trigger)
            robot.append(Interval("robot", "retract", trigger, end))
            # put the object back where the next handover picks it up (outside the timeline)
            goals.execute(self.descend, "putting the object back", "put_back")
            goals.gripper(close=False)
            goals.execute(self.lift, "the lift after putting the object back", "lift")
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

    def _retract(self, q: np.ndarray, what: str, speed: float) -> float:
        """The retract goal; its end on the robot's clock. Its peak tool speed, from the joint
        states as the reach's, above `speed` (by the wire's speed tolerance) is a safety stop:
        the arm left the person faster than the handover allows."""
        feeds = self.feeds
        feeds.recording = []
        try:
            start, end = self.goals.execute(q, what, "retract")
        finally:
            samples, feeds.recording = feeds.recording, None
        peak = peak_speed(samples or [], start, end + PEAK_SETTLE * self.dt, self.forward)
        if peak > speed + max(SPEED_TOLERANCE, 0.1 * speed):
            raise SafetyStopError(
                SafetyStop(
                    "controller_fault",
                    f"the arm retracted at {peak:.3f} m/s for retract_speed {speed:g} m/s "
                    f"(the joint states on {self.arm.joint_states})",
                )
            )
        return end

    def _home(self) -> None:
        latest = self.feeds.joints.latest
        assert latest is not None
        if max(abs(a - b) for a, b in zip(latest.value, self.q_retract, strict=True)) <= (
            HOME_TOLERANCE
        ):
            return
        plan = self.planner.joint_move(tuple(latest.value), self.q_retract)
        self._progress("move")
        self.goals.execute(
            self._timed(plan, self.config.move_speed), "the move to the retract pose", "home"
        )

    def _where(self) -> Vec3:
        """Where the tool is at the latest joint state."""
        q = self.feeds.joints.latest
        assert q is not None
        return self.forward(q.value)

    def _person_timeline(self, t0: float, released: bool, robot_end: float) -> list[Interval]:
        """The person's intervals from the activity topic: those of this handover, in order. A
        person who took the object (or reached for it) is waited for until they have put it
        back (`restore`), PERSON_WAIT s of the robot's clock at most: their messages may come
        later than the robot's, and the next handover starts with them at rest.

        This handover's part begins with the person's reach: what began after `t0` but before
        it is the end of an earlier handover's (a person still putting back an object they
        had reached for when that handover was cancelled) and is left out
        (`feeds.this_handovers`)."""
        feeds = self.feeds
        if not feeds.person_heard():
            return []

        def restored() -> bool:
            return any(a[0] == "restore" for a in feeds.activities(t0))

        if released or any(a[0] == "reach" for a in feeds.activities(t0)):
            limit, wall = robot_end + PERSON_WAIT, time.monotonic() + PERSON_WAIT
            self.goals.wait(
                lambda: restored() or (feeds.now() > limit and time.monotonic() > wall),
                "the person to put the object back",
            )
        items = feeds.activities(t0)
        reaches = [a[1] for a in items if a[0] == "reach"]
        out = [Interval("person", "wait", t0, min(reaches) if reaches else robot_end)]
        out += [Interval("person", a, s, e) for a, s, e in items]
        return out

    def workspace(self) -> dict[str, Any]:
        from opto_cli.robot.controls import PAPER
        from opto_cli.robot.ranges import PARAMETER_LIMITS

        ranges = {
            name: [low, high] for name, (low, _, high) in PARAMETER_LIMITS.items() if name in PAPER
        }
        for name in CAPPED:
            low, _, high = PARAMETER_LIMITS[name]
            ranges[name] = [low, min(high, self.arm.tool_speed)]
        return {
            "ranges": ranges,
            "statement": "positions inside these bounds may still be out of the arm's reach: "
            "such a handover fails no_trajectory (planned on the arm's URDF before anything "
            f"moves); v_max and retract_speed are capped by the arm file at "
            f"{self.arm.tool_speed:g} m/s",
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
        self.rospy.signal_shutdown("the bridge is closing")


def keep_hold(forces: Iterator[Sample], trigger: float, delay: float) -> float:
    """The robot's time the gripper may open: the first force sample stamped `delay` s after
    the pull's `trigger` (the hold measured on the stamps, never on when this node looked);
    `trigger` itself when there is no delay."""
    if delay <= 0:
        return trigger
    until = trigger + delay
    for sample in forces:
        if sample.stamp >= until:
            return sample.stamp
    raise AssertionError("the force samples never end")  # pragma: no cover
