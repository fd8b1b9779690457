"""ros-sim's arm: the pybullet scene stepped on the robot's clock, as a driver moves a real arm.

`SimArm` follows trajectory goals under position control (a new goal preempts the last, a cancel
or the e-stop holds the arm where it is), closes the gripper after the protocol's `pick_delay`
and opens it the step its command comes (a grasp constraint, whose reaction force is the wrist's
reading: how long it keeps hold once the pull exceeds F_min is the bridge's `release_delay`),
holds the object the handover names (the protocol's mass and size, as the in-process scene
does), and steps the person opposite (`sim_person.py`). It knows nothing of ROS topics: what
it reports goes to its `outputs` (`sim_node.SimNode` once advertised), and ROS callbacks change
it under its lock.
"""

from __future__ import annotations

import bisect
import itertools
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

from opto_cli.errors import OptoError
from opto_cli.robot.ros.arm import Arm
from opto_cli.robot.ros.sim_person import ReactingPerson
from opto_cli.robot.sim import MOTOR_POSITION_GAIN, MOTOR_VELOCITY_GAIN, bullet, scene, urdf
from opto_cli.robot.sim.planner import DOWN, ArmModel, Planner
from opto_cli.robot.sim.scene import grasp_where_it_is
from opto_cli.robot.types import Payload, PersonTiming, RobotConfig

PUBLISH_EVERY = 2  # physics steps between joint-state, force and /clock messages (120 Hz)
STATE_EVERY = 24  # steps between robot-state and gripper-state messages (10 Hz)
GRASP_DISTANCE = 0.02  # m from the gripper's tip to the object's centre for a grasp
IN_STEP_WAIT = 1.0  # s of wall time ros-sim waits for the watching bridge before running on
SHUTDOWN_POLL = 0.1  # s of wall time at most between two looks at ROS's shutdown while waiting
IDLE_RATE = 1.0  # times real time at most while nothing goes on (`SimArm.idle`): a robot's
# clock between handovers, not `rate`'s, so that an idle ros-sim is not a busy core


class Outputs(Protocol):
    """Where `SimArm` reports what happens (`sim_node.SimNode`: ROS topics)."""

    def publish_streams(self) -> None:
        """The clock, the joint states and the wrist's force (every `PUBLISH_EVERY` steps)."""

    def publish_state(self) -> None:
        """The robot's state (the e-stop)."""

    def publish_gripper(self) -> None:
        """The gripper's state."""

    def activity(self, activity: str, start: float, end: float) -> None:
        """What the person did, from `start` to `end` (sim time, s)."""


class Unadvertised:
    """`Outputs` before the node advertises anything: nothing is published."""

    def publish_streams(self) -> None:
        pass

    def publish_state(self) -> None:
        pass

    def publish_gripper(self) -> None:
        pass

    def activity(self, activity: str, start: float, end: float) -> None:
        pass


@dataclass
class _Motion:
    """One trajectory goal being followed: times from its start, positions, velocities (Python
    lists: `SimArm._drive` reads one segment a step, 10 us from lists, 25 through numpy)."""

    start: float
    times: list[float]
    positions: list[list[float]]
    velocities: list[list[float]]
    done: threading.Event = field(default_factory=threading.Event)
    outcome: str = ""  # "succeeded", "preempted", "aborted"


def sim_model(arm: Arm) -> scene.RobotModel:
    """The arm ros-sim simulates: the arm file's `sim.model` (else its kinematics.urdf, else the
    Sawyer), its base where the file's frame puts it. The Sawyer's model is the in-process
    scene's (its hand `right_hand`, its gripper tip); another holds the object at `sim.tip_link`
    (else at the tool link), its joints the chain from its root to the tool link."""
    base = arm.frame.base_in_study()
    if arm.sim.urdf() == scene.MODEL_PATH:
        if arm.joints and len(arm.joints) != len(scene.ARM_JOINTS):
            raise OptoError(
                f"arm file {arm.path}: joints.names: the simulated Sawyer has "
                f"{len(scene.ARM_JOINTS)} joints, the file names {len(arm.joints)}"
            )
        return scene.RobotModel(
            scene.MODEL_PATH,
            scene.ARM_JOINTS,
            scene.HAND_LINK,
            arm.sim.tip_link or scene.TIP_LINK,
            base,
            arm.sim.tip_beyond,
        )
    try:
        _, movable = urdf.chain(arm.sim.urdf().read_text(encoding="utf-8"), arm.tool_link)
    except (OSError, UnicodeDecodeError, urdf.UrdfError) as exc:
        raise OptoError(f"arm file {arm.path}: sim.model {arm.sim.model}: {exc}") from None
    joints = arm.joints or movable
    if set(joints) != set(movable):
        raise OptoError(
            f"arm file {arm.path}: joints.names: the simulated arm's joints to "
            f"{arm.tool_link} are {', '.join(movable)}"
        )
    tip = arm.sim.tip_link or arm.tool_link
    return scene.RobotModel(arm.sim.urdf(), joints, arm.tool_link, tip, base, arm.sim.tip_beyond)


class Lockstep:
    """What the bridge said while it watches the pull and holds, which ros-sim keeps in step
    with (`runs_on`), and since when it waits for its next word: read and changed under the
    arm's lock, whose condition `heard` wakes the waiting loop."""

    def __init__(self, heard: threading.Condition) -> None:
        self.heard = heard
        self.seen: float | None = None  # the bridge's last judged force stamp (watching)
        self.opening = False  # the bridge said it opens the gripper: not yet asked
        self.asked_first = False  # asked to open while the bridge watched: its word to come
        self.hears_open = False  # opened at its word: until it has heard the gripper is
        self.retracts = False  # the watch is over and its retract's goal is on its way
        self.waited_since: float | None = None  # wall time ros-sim began to wait for it

    def word(
        self, seen: float | None, opening: bool, opened: bool, retract: bool, moving: bool
    ) -> None:
        """The bridge's word on /opto_sim/watch (`SimArm.bridge_watch`)."""
        if seen is None:
            self.retracts = retract and not moving
        if opened:
            self.hears_open = False
        else:
            self.seen = seen
            if seen is None:  # its decision: an opening already asked for is not awaited
                self.opening = opening and not self.asked_first
                self.asked_first = False
        self.heard_now()

    def open_asked(self) -> None:
        """The gripper is told to open. The bridge's word that it opens comes on another
        connection than its command, and may come second: a command while it still watches
        is that opening."""
        self.asked_first = not self.opening and self.seen is not None
        self.hears_open = self.opening or self.asked_first
        self.opening = False

    def goal_came(self) -> None:
        """A trajectory goal is followed: the retract awaited, if it was."""
        if self.retracts:
            self.retracts = False
            self.heard_now()

    def heard_now(self) -> None:
        """A word of the bridge: the wait for it starts again, and the loop waiting in
        `runs_on` looks again. (A wait's start left over from an earlier one gave up at once
        on the next: the lockstep lost at a watch's first sample, or on the step the gripper
        opened, and the release then ran on the bridge's wall-time latency.)"""
        self.waited_since = None
        self.heard.notify_all()

    def runs_on(self, now: float, sample: float, gripper_still: bool, moving: bool) -> bool:
        """Whether ros-sim steps on at `now`: not while the bridge watching the pull has yet to
        judge the latest force sample (one each `sample` s), nor once it said it opens the
        gripper until its command comes, nor once the gripper is open (`gripper_still`) until
        the bridge has heard so, nor then until the retract's goal comes, so that its
        decisions, its reading of the gripper and its retract land on the step they were made
        for, however late it runs (a lockstep, as a simulator's with its controller). A bridge
        silent for IN_STEP_WAIT s of wall time (since its last word) is given up on."""
        if self.opening or (self.hears_open and gripper_still) or (self.retracts and not moving):
            waiting = True
        elif self.seen is None:
            waiting = False
        else:
            waiting = now >= self.seen + sample
        if not waiting:
            self.waited_since = None
            return True
        wall = time.monotonic()
        if self.waited_since is None:
            self.waited_since = wall
        if wall - self.waited_since < IN_STEP_WAIT:
            return False
        self.seen, self.opening, self.waited_since = None, False, None
        self.hears_open = self.asked_first = self.retracts = False
        return True

    def quiet(self) -> bool:
        """Whether the bridge is not in step with ros-sim."""
        return self.seen is None and not (self.opening or self.hears_open or self.retracts)


class SimArm:
    """The scene, stepped by `run` in the main thread; ROS callbacks change it under a lock."""

    def __init__(self, arm: Arm, config: RobotConfig, rate: float) -> None:
        import rospy

        self.rospy = rospy
        self.arm = arm
        self.config = config
        self.rate = rate
        self.dt = config.timestep
        self.model = model = sim_model(arm)
        self.names = list(arm.joints or model.joints)
        p = self.p = bullet.pybullet()
        self.c = p.connect(p.DIRECT)
        self.sc = scene.build_scene(p, self.c, config, model=model, visuals=False)  # headless
        self._motor = {  # the arguments of every motor command but the targets (240 Hz)
            "forces": list(self.sc.efforts),
            "positionGains": [MOTOR_POSITION_GAIN] * len(self.sc.joints),
            "velocityGains": [MOTOR_VELOCITY_GAIN] * len(self.sc.joints),
            "physicsClientId": self.c,
        }
        self._joint_ids = list(self.sc.joints)
        if model == scene.SAWYER:
            planner = Planner(p, config)
        else:
            twin = ArmModel(model.urdf, model.hand, model.joints, arm.rest, model.base)
            try:
                planner = Planner(p, config, twin)
            except ValueError as exc:
                raise OptoError(f"arm file {arm.path}: sim.model: {exc}") from None
        try:
            q0, err = planner.pose(config.retract, DOWN)
        finally:
            planner.close()
        if err > config.reach_tolerance:
            raise OptoError(f"the simulated arm cannot reach its retract pose {config.retract}")
        for j, q in zip(self.sc.joints, q0, strict=True):
            p.resetJointState(self.sc.robot, j, q, physicsClientId=self.c)
        self.hold = list(q0)
        self.lock = threading.RLock()
        # the bridge's word or its gripper command, which the lockstep waits for (`in_step`)
        self.heard = threading.Condition(self.lock)
        self.k = 0
        self.motion: _Motion | None = None
        self.grasp = -1
        self.gripper_target = arm.gripper.open
        self.gripper_position = arm.gripper.open
        self.gripper_change_at = math.inf  # sim time the gripper gets to its target
        self.estop = False
        self.tare_free = (0.0, 0.0, 0.0)
        self.payload: Payload | None = None  # the object at the pick-up place (None: the glass)
        self._next_payload: Payload | None = None  # the one the next handover names
        self.lockstep = Lockstep(self.heard)
        self.outputs: Outputs = Unadvertised()
        self.person = ReactingPerson(p, self.c, self.sc, self.dt, self, self._report)
        self._command(self.hold, [0.0] * len(self.names))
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
            self._joint_ids,
            p.POSITION_CONTROL,
            targetPositions=q,
            targetVelocities=qd,
            **self._motor,
        )

    def joints(self) -> tuple[list[float], list[float], list[float]]:
        states = self.p.getJointStates(self.sc.robot, self._joint_ids, physicsClientId=self.c)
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
                velocities.insert(0, [0.0] * len(names))
            if self.motion is not None:
                self._finish("preempted")
            self.motion = _Motion(
                start=self.now,
                times=[float(t) for t in times],
                positions=[[float(x) for x in q] for q in positions],
                velocities=[[float(v) for v in qd] for qd in velocities],
            )
            self.person.sees_motion()
            self.lockstep.goal_came()
            return self.motion

    def _finish(self, outcome: str) -> None:
        motion = self.motion
        if motion is None:
            return
        self.motion = None
        self.hold = self.joints()[0] if outcome != "succeeded" else list(motion.positions[-1])
        self._command(self.hold, [0.0] * len(self.names))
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
        i = bisect.bisect_right(m.times, tau) - 1
        i = max(0, min(i, len(m.times) - 2))
        span = m.times[i + 1] - m.times[i]
        u = 0.0 if span <= 0 else (tau - m.times[i]) / span
        a, b = m.positions[i], m.positions[i + 1]
        q = [(1 - u) * x + u * y for x, y in zip(a, b, strict=True)]
        qd = [(y - x) / span for x, y in zip(a, b, strict=True)] if span > 0 else [0.0] * len(a)
        self._command(q, qd)

    # --- the gripper -------------------------------------------------------------------------

    def command_gripper(self, position: float) -> None:
        g = self.arm.gripper
        with self.lock:
            closing = abs(position - g.closed) < abs(position - g.open)
            if not closing:
                self.lockstep.open_asked()
            self.gripper_target = g.closed if closing else g.open
            # opening: at once (the bridge held the object its release_delay before asking)
            self.gripper_change_at = self.now + (self.config.pick_delay if closing else 0.0)
            self.lockstep.heard_now()

    def _gripper(self) -> None:
        if self.now < self.gripper_change_at:
            return
        p, c, sc = self.p, self.c, self.sc
        closing = self.gripper_target == self.arm.gripper.closed
        self.gripper_position = self.gripper_target
        if closing and self.grasp < 0:
            tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)
            obj_pos, obj_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
            gap = math.dist(scene.grasp_point(p, c, sc)[0], obj_pos)
            # a box taller or shorter than the glass stands with its centre that much off the
            # pick-up place's grasp point (the in-process gripper holds it there too)
            slack = abs(sc.object_rest[2] - (sc.table_top + scene.OBJECT_HEIGHT / 2))
            if gap > GRASP_DISTANCE + slack:
                self.rospy.logwarn(
                    f"the gripper closed {gap * 1000:.0f} mm from the object: nothing grasped"
                )
            else:
                self.grasp = grasp_where_it_is(p, c, sc, tip, obj_pos, obj_orn)[0]
        elif not closing and self.grasp >= 0:
            p.removeConstraint(self.grasp, physicsClientId=c)
            self.grasp = -1
        # there only now, the grasp made: a gripper goal's thread, which watches this without
        # the lock, read `holding()` in between and answered "closed on nothing" (once in a
        # check of 31 handovers, on a loaded machine)
        self.gripper_change_at = math.inf
        self.outputs.publish_gripper()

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
        self.outputs.publish_state()

    # --- the person --------------------------------------------------------------------------

    def set_person(self, timing: PersonTiming, seed: int, payload: Payload | None = None) -> None:
        """The next handover's person and seed, and the object it hands over (None: the
        glass), put at the pick-up place by the physics loop as soon as nothing holds the one
        there (never from this ROS thread: the loop reads the scene outside the lock)."""
        with self.lock:
            self.person.meet(timing, seed)
            self._next_payload = payload

    def _swap_object(self) -> None:
        """The scene built anew with the next handover's object (`scene.build_scene`, as the
        in-process robot's `hold`) once the arm, the gripper and the person are all at rest: the
        arm stays where it is, and the person is opposite the new box."""
        if (
            self._next_payload == self.payload
            or self.motion is not None
            or self.grasp >= 0
            or self.gripper_change_at < math.inf
            or not self.person.resting()
        ):
            return
        p, c = self.p, self.c
        q, qd, _ = self.joints()
        self.sc = scene.build_scene(
            p, c, self.config, self._next_payload, model=self.model, visuals=False
        )
        for j, qj, vj in zip(self.sc.joints, q, qd, strict=True):
            p.resetJointState(self.sc.robot, j, qj, vj, physicsClientId=c)
        self._motor["forces"] = list(self.sc.efforts)
        self._joint_ids = list(self.sc.joints)
        self._command(self.hold, [0.0] * len(self.names))
        self.person.sc = self.sc
        self.payload = payload = self._next_payload
        mass = p.getDynamicsInfo(self.sc.object, -1, physicsClientId=c)[0]  # as the physics has it
        if payload is None:
            self.rospy.loginfo(f"the glass at the pick-up place: {mass:g} kg")
        else:
            x, y, z = payload.size
            self.rospy.loginfo(
                f"the object {payload.name} at the pick-up place: {mass:g} kg, "
                f"{x:g} x {y:g} x {z:g} m"
            )

    def moving(self) -> bool:
        """Whether the arm is following a trajectory goal."""
        return self.motion is not None

    def bridge_watch(
        self, seen: float | None, opening: bool, opened: bool = False, retract: bool = False
    ) -> None:
        """The bridge judged the force sample stamped `seen`; or (None) it decided, to open
        the gripper (`opening`: its command is on its way) or not; or it has heard the gripper
        is open (`opened`). `retract`: its retract's goal comes next."""
        with self.lock:
            self.lockstep.word(seen, opening, opened, retract, self.motion is not None)

    def in_step(self) -> bool:
        """Whether to step on now (`Lockstep.runs_on`, under the lock)."""
        return self.lockstep.runs_on(
            self.now, PUBLISH_EVERY * self.dt, self.gripper_change_at == math.inf, self.moving()
        )

    def idle(self) -> bool:
        """Whether nothing goes on that the robot's clock would hurry: no goal followed, no
        object held, the gripper where it was sent, the person at rest, no object to swap in,
        the bridge not in step with ros-sim (under the lock)."""
        return (
            self.motion is None
            and self.grasp < 0
            and self.gripper_change_at == math.inf
            and self.person.resting()
            and self._next_payload == self.payload
            and self.lockstep.quiet()
        )

    def _report(self, activity: str, start: float, end: float) -> None:
        self.outputs.activity(activity, start, end)

    # --- the loop ----------------------------------------------------------------------------

    def run(self) -> None:
        """Step the physics until ROS shuts down, at most `rate` times real time (IDLE_RATE
        while `idle`)."""
        rospy = self.rospy
        try:
            self._loop(rospy)
        except rospy.ROSException:
            if not rospy.is_shutdown():
                raise  # a publisher closed while ROS goes on: a fault of this node

    def _loop(self, rospy: Any) -> None:
        p, c = self.p, self.c
        idle_rate = min(self.rate, IDLE_RATE)
        due = time.perf_counter()  # the wall time the steps so far are due by
        while not rospy.is_shutdown():
            with self.lock:
                if not self.in_step():
                    # asleep until the bridge's word (`heard`), or its give-up (IN_STEP_WAIT)
                    since = self.lockstep.waited_since
                    assert since is not None
                    left = since + IN_STEP_WAIT - time.monotonic()
                    waited = time.perf_counter()
                    self.heard.wait(max(0.0, min(left, SHUTDOWN_POLL)))
                    due += time.perf_counter() - waited  # the pace counts from when it runs on
                    continue
                idle = self.idle()
                self._drive()
                self._gripper()
                if self._next_payload != self.payload:
                    self._swap_object()
                self.person.step()
                p.stepSimulation(physicsClientId=c)
                self.k += 1
            if idle:  # at idle_rate from now: never hurrying to make up for a busy stretch
                due = max(due, time.perf_counter()) + self.dt / idle_rate
            else:
                due += self.dt / self.rate
            if self.k % PUBLISH_EVERY == 0:
                self.outputs.publish_streams()
            if self.k % STATE_EVERY == 0:
                self.outputs.publish_state()
                self.outputs.publish_gripper()
            if self.k % PUBLISH_EVERY == 0:
                ahead = due - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)
                else:  # behind: still let a ROS callback waiting for the lock have it
                    time.sleep(0)

    @property
    def closed(self) -> bool:
        return bool(self.c < 0)

    def close(self) -> None:
        """Disconnect the physics, the motion under way ended first (its goal's thread then
        answers it preempted, without touching the physics)."""
        with self.lock:
            if self.c >= 0:
                self._finish("preempted")
                self.p.disconnect(physicsClientId=self.c)
                self.c = -1
