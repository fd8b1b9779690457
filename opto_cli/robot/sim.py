"""The simulated Sawyer handover in pybullet: the robot's controller and the person opposite.

One `SimRobot` holds one loaded scene and is reused for every handover of a session. Each
handover starts from the same saved initial state (robot above the pick-up place, object on the
table, person at rest), so its result depends only on (params, person, seed, config).

The robot (all on the sim clock, physics stepped at `config.timestep`, joints under position
control with feed-forward velocities):
  pick     descend to the object, close the gripper (`pick_delay`), lift;
  move     to the fixed start pose at `move_speed`;
  reach    a straight line to (x, y, z), hand speed capped at V_max, acceleration bounded;
  wait     hold still; zero the wrist's force reading after `settle_time`, then watch the pull;
  release  the pull exceeded F_min: open the gripper (`release_delay`), the object is free;
  retract  back above the pick-up place at `move_speed`.

The gripper is a fixed-finger gripper with a grasp constraint rather than prismatic fingers
holding the object by friction: a friction grasp in pybullet slips at a force set by friction
coefficients and solver settings, not by F_min, whereas the constraint holds the object rigidly,
and its reaction force (`getConstraintState`) is exactly the load a wrist force sensor reads. The
release is then the controller's decision, as on the real robot.

Stepping only what can touch (`fast`, the default headless): the motions the planner has
already checked clear of the table, the floor and the person (descend, lift, move, reach,
retract) and the carry back through free air are followed kinematically: the arm is set to the
motion's last sample (the object with it while it is grasped) and the clock advances by the
motion's steps. Time in which nothing moves (the gripper closing on an object at rest, the robot
holding still before the person grasps, a pull that has topped out below F_min) is added to the
clock, not stepped. What can touch runs at the full rate: the settling after the reach, the tare,
the pull and the release, and the object's landing on the table. The peak speed of a kinematic
reach is that of its planned profile (sampled as the physical run samples the hand). The
timeline's boundaries are the same step counts either way; `fast=False` (and the window, and
pictures) steps everything, and the tests hold the two within tolerances.

The extrapolated pull (`pull="extrapolated"`, for sweeps of many sessions: `opto simulate
power`): once the person has pulled for `EXTRAPOLATE_AFTER` steps with nothing near anything,
the rest of the pull and the release are computed, not stepped. Held by the grasp constraint
on a still arm, the wrist reads the person's pull plus an offset that stays within 2e-4 N from
then to the release (measured over Table I), and the object gives way in proportion to the
pull (within 0.02 mm by the release's end): so the release comes on the step the pull plus that
offset first exceeds F_min, with that reading, and the object is where the proportion puts it.
About nine in ten of a handover's physics steps are skipped. It is not exact: the release can
come one step from the stepped one, and the force differ in its fourth decimal;
tests/robot/test_sim_pull.py holds it to those tolerances, and `runs` in session.json says
which pull a session had.

The person: waits; `reaction_time` after the robot stops, reaches for the object at
`reach_speed`; grasps it and pulls toward their chest with a force growing at `pull_rate` up to
`max_pull` (an external force on the object) until the gripper lets go; then holds it (a
constraint on their hand), carries it back to the pick-up place at `carry_speed`, puts it down,
returns their hand to rest and settles for `rest_time`. A person whose pull tops out below
F_min, or who cannot reach the object from their chair, never gets it.

Outcomes: `no_trajectory` when the reach has no straight-line IK solution within
`reach_tolerance`, or its way there or back would touch the table, the floor or the person
(checked before anything moves: nothing happens, the timeline is empty); `no_release` when the
pull has not exceeded F_min `release_timeout` after the robot stopped (the robot retracts still
holding the object); `drop` when the object does not end up where it belongs.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import random
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opto_cli.errors import OptoError
from opto_cli.robot import SIMULATED_SAWYER, Robot, bullet, limits, motion, scene
from opto_cli.robot.planner import DOWN, BoundedCache, Joints, Plan, Planner
from opto_cli.robot.types import (
    Agent,
    Failure,
    HandoverParams,
    HandoverResult,
    Interval,
    PersonTiming,
    RobotConfig,
)

PERSON_ACCELERATION = 1.5  # m/s^2: the person's hand speeds up and slows down this hard
GRIP_OFFSET = 0.045  # m from the object's centre to the centre of the person's hand
PERSON_REACH = 0.8  # m from the shoulder a seated person reaches, leaning forward (the grid's
# farthest grasp point, at x 0.8, y -0.2, is 0.68 m away)
PLACE_HEIGHT = 0.06  # m above the pick-up place from which the person lowers the object
PERSON_HOLD_FORCE = 200.0  # N: the person's grip on the object while carrying it
TOPPED_OUT = 0.5  # s at the person's strongest pull after which nothing more will happen (fast)
LANDING = 0.25  # s the object is stepped on the table after the carry (fast)
SPEED_EVERY = 2  # steps between samples of the hand position for the speed measurement
DROP_DISTANCE = 0.03  # m: an object further than this from where it belongs was dropped
MOTOR_POSITION_GAIN = 0.3
MOTOR_VELOCITY_GAIN = 1.0

Vec = tuple[float, float, float]
Quat4 = tuple[float, float, float, float]
Grab = Callable[[str], None]
Trajectory = tuple[list[list[float]], list[list[float]]]  # per-step joint targets, velocities


def check_config(config: RobotConfig) -> None:
    """Raise OptoError for a robot configuration the controller cannot run."""
    try:
        limits.check_config(config)
    except limits.LimitError as exc:
        raise OptoError(f"robot.{exc.key}: {exc.expected}") from None


def check_inputs(params: HandoverParams, person: PersonTiming) -> None:
    """Raise OptoError for handover parameters or person timing that make no physical sense."""
    try:
        limits.check_params(params)
    except limits.LimitError as exc:
        raise OptoError(f"{exc.key}: {exc.expected}") from None
    try:
        limits.check_person(person)
    except limits.LimitError as exc:
        raise OptoError(f"person.{exc.key}: {exc.expected}") from None


def hold_in_place(p: Any, c: int, body: int, held_pos: Any, held_orn: Any) -> int:
    """Fix `body` to the world at its pose (a hand holding it still): the constraint."""
    return int(
        p.createConstraint(
            body,
            -1,
            -1,
            -1,
            p.JOINT_FIXED,
            (0, 0, 0),
            (0, 0, 0),
            held_pos,
            (0, 0, 0, 1),
            held_orn,
            physicsClientId=c,
        )
    )


def grasp_where_it_is(
    p: Any, c: int, sc: scene.Scene, tip: Any, obj_pos: Any, obj_orn: Any
) -> tuple[int, Any, Any]:
    """Fix the object to the tool as they stand (the gripper closed on it): the constraint and
    the object's pose in the tool's frame."""
    inv_pos, inv_orn = p.invertTransform(tip[4], tip[5])
    rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, obj_pos, obj_orn)
    grasp = p.createConstraint(
        sc.robot,
        sc.tip,
        sc.object,
        -1,
        p.JOINT_FIXED,
        (0, 0, 0),
        rel_pos,
        (0, 0, 0),
        rel_orn,
        (0, 0, 0, 1),
        physicsClientId=c,
    )
    return int(grasp), rel_pos, rel_orn


def _hand_path(a: Vec, b: Vec, speed: float, dt: float) -> NDArray[np.float64]:
    """Per-step positions of a point moving from `a` to `b` (trapezoid, person's acceleration)."""
    length = math.dist(a, b)
    if length <= 1e-9:
        return np.asarray([b], dtype=np.float64)
    s = motion.trapezoid(length, speed, PERSON_ACCELERATION, dt)
    pa = np.asarray(a, dtype=np.float64)
    pb = np.asarray(b, dtype=np.float64)
    out: NDArray[np.float64] = pa[None, :] + (s / length)[:, None] * (pb - pa)[None, :]
    return out


PULLS = ("stepped", "extrapolated")
EXTRAPOLATE_AFTER = 24  # steps of a pull stepped before the rest is extrapolated (0.1 s)
TRAJECTORIES = 32  # reach and retract trajectories kept (about 0.5 MB each)
CLEARANCE = 0.05  # m: nearer than this to anything, a handover is stepped with collisions
# (pybullet makes contact points from 0.02 m apart; the pull moves the object a few mm)


class SimRobot(Robot):
    """The Sawyer and the person in one pybullet scene (a `Robot`)."""

    name = SIMULATED_SAWYER
    backend = "simulated"

    def __init__(
        self,
        config: RobotConfig = RobotConfig(),
        gui: bool = False,
        fast: bool = True,
        shortcuts: bool = True,
        pull: str = "stepped",
    ) -> None:
        check_config(config)
        if pull not in PULLS:
            raise OptoError(f"unknown pull {pull!r}", hint=f"Use one of: {', '.join(PULLS)}.")
        p = bullet.pybullet()

        self.config = config
        self.fast = fast and not gui
        # The fast path's exact shortcuts (the landing computed once, no collision detection
        # while nothing is near anything): the tests compare them with `shortcuts=False`.
        self.shortcuts = shortcuts
        self.pull = pull  # "extrapolated": the pull computed once it is linear (see above)
        self._p = p
        self._gui = gui
        self._c = -1
        self._planner: Planner | None = None
        self._quiet = contextlib.ExitStack()
        if gui:
            if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
                raise OptoError(
                    "--gui needs a display, and none is set (DISPLAY is empty)",
                    hint="Run without --gui, or under a desktop session or xvfb-run.",
                )
            # The window prints OpenGL diagnostics and debug lines on descriptors 1 and 2
            # whenever it likes: while it is open they go to a log file (bullet.window_log),
            # and Python's stdout and stderr stay on the terminal.
            self._quiet.enter_context(bullet.c_output_to(bullet.window_log()))
            try:
                self._c = p.connect(p.GUI)
            except p.error as exc:
                self._quiet.close()
                raise OptoError(f"cannot open the pybullet window: {exc}") from None
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=self._c)
        else:
            self._c = p.connect(p.DIRECT)
        try:
            self._setup()
        except BaseException:
            self.close()
            raise

    def _setup(self) -> None:
        p, c, cfg = self._p, self._c, self.config
        self.scene = scene.build_scene(p, c, cfg)
        sc = self.scene
        self._planner = planner = Planner(p, cfg)
        dt = cfg.timestep
        self._step: Callable[[], Any] = (
            self._step_paced
            if self._gui
            else functools.partial(p.stepSimulation, physicsClientId=c)
        )
        self._command = functools.partial(
            p.setJointMotorControlArray,
            sc.robot,
            list(sc.joints),
            p.POSITION_CONTROL,
            forces=list(sc.efforts),
            positionGains=[MOTOR_POSITION_GAIN] * len(sc.joints),
            velocityGains=[MOTOR_VELOCITY_GAIN] * len(sc.joints),
            physicsClientId=c,
        )
        self._zero = [0.0] * len(sc.joints)

        # The fixed motions: solved once; a protocol pose out of reach is the user's to fix.
        q_retract, err = planner.pose(cfg.retract, DOWN)
        if err > cfg.reach_tolerance:
            raise OptoError(
                f"the robot cannot reach its retract pose {list(cfg.retract)} "
                f"(off by {err * 1000:.0f} mm)",
                hint="Change [robot] retract in the protocol.",
            )
        descend = planner.line(cfg.retract, cfg.pick, q_retract, DOWN)
        if not descend.ok:
            raise OptoError(
                f"the robot cannot reach the pick-up place {list(cfg.pick)} straight down "
                f"from the retract pose {list(cfg.retract)}",
                hint="Change [robot] pick or retract in the protocol.",
            )
        q_start, err = planner.pose(cfg.start)
        if err > cfg.reach_tolerance:
            raise OptoError(
                f"the robot cannot reach its start pose {list(cfg.start)} "
                f"(off by {err * 1000:.0f} mm)",
                hint="Change [robot] start in the protocol.",
            )
        self._q_retract: Joints = q_retract
        self._q_start: Joints = q_start
        self._descend = self._timed(descend, cfg.move_speed)
        self._lift = self._timed(descend.reversed(), cfg.move_speed)
        move = planner.joint_move(q_retract, q_start)
        if planner.touches(q_retract) or not move.ok:
            raise OptoError(
                f"the arm would hit the table or the person moving from the retract pose "
                f"{list(cfg.retract)} to the start pose {list(cfg.start)}",
                hint="Change [robot] retract or start in the protocol.",
            )
        self._move = self._timed(move, cfg.move_speed)
        # bounded: a trajectory is ~0.5 MB, and a server is asked for handovers without end
        self._reaches: BoundedCache[tuple[Vec, float], Trajectory] = BoundedCache(TRAJECTORIES)
        self._peaks: BoundedCache[tuple[Vec, float], float] = BoundedCache(TRAJECTORIES)
        self._retracts: BoundedCache[Joints, Trajectory] = BoundedCache(TRAJECTORIES)

        # The initial state every handover starts from.
        for j, q in zip(sc.joints, q_retract, strict=True):
            p.resetJointState(sc.robot, j, q, physicsClientId=c)
        self._command(targetPositions=list(q_retract), targetVelocities=self._zero)
        self._show_person(scene.HAND_REST)
        for _ in range(round(0.25 / dt)):
            p.stepSimulation(physicsClientId=c)
        self._state = p.saveState(physicsClientId=c)
        self._movers = [(sc.robot, link) for link in sorted(sc.moving_links)]
        self._movers.append((sc.object, -1))
        self._obstacle_boxes = [(b, p.getAABB(b, physicsClientId=c)) for b in sc.obstacles]
        self._landed = self._land()
        if self._gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=c)
            distance, yaw, pitch, target = scene.participant_camera()
            p.resetDebugVisualizerCamera(
                cameraDistance=distance,
                cameraYaw=yaw,
                cameraPitch=pitch,
                cameraTargetPosition=target,
                physicsClientId=c,
            )

    def _land(self) -> tuple[Vec, Quat4]:
        """Where the object comes to rest when let go upright just above its place, at rest,
        with the arm above it: the fast path's landing (`restore_fast`), stepped once here.

        It is the same every time (the object is put there with no velocity, and nothing it
        can touch has moved: the arm is back above the pick-up place, the person has no
        collision shape), so a fast handover takes its result from here, not stepping it
        again; tests/robot/test_sim_shortcuts.py checks that it is what stepping gives."""
        p, c, sc, dt = self._p, self._c, self.scene, self.config.timestep
        p.restoreState(self._state, physicsClientId=c)
        rest = sc.object_rest
        down = (rest[0], rest[1], rest[2] + 0.002)
        p.resetBasePositionAndOrientation(sc.object, down, (0.0, 0.0, 0.0, 1.0), physicsClientId=c)
        p.resetBaseVelocity(sc.object, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        for _ in range(round(LANDING / dt)):
            p.stepSimulation(physicsClientId=c)
        pos, orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
        p.restoreState(self._state, physicsClientId=c)
        return (pos[0], pos[1], pos[2]), (orn[0], orn[1], orn[2], orn[3])

    def _clear(self, distance: float) -> bool:
        """Whether every moving link of the arm and the object is further than `distance`
        from everything static (the floor, the table, the person). The arm cannot touch
        itself (no self-collision) and, holding the object, never touches it: the gripper and
        the grasped object make no contact point (tests/robot/test_sim_shortcuts.py)."""
        p, c = self._p, self._c
        boxes = [p.getAABB(body, link, physicsClientId=c) for body, link in self._movers]
        lo = [min(b[0][i] for b in boxes) for i in range(3)]
        hi = [max(b[1][i] for b in boxes) for i in range(3)]
        for other, (olo, ohi) in self._obstacle_boxes:
            if any(lo[i] - ohi[i] >= distance or olo[i] - hi[i] >= distance for i in range(3)):
                continue  # the bounding boxes this far apart: the shapes are at least as far
            for body, link in self._movers:
                if p.getClosestPoints(body, other, distance, link, physicsClientId=c):
                    return False
        return True

    def _collide(self, on: bool) -> None:
        """Collision detection on (pybullet's default filter for a moving body) or off for the
        moving links and the object: with nothing near, stepping without it is the same."""
        group, mask = (1, -1) if on else (0, 0)
        for body, link in self._movers:
            self._p.setCollisionFilterGroupMask(body, link, group, mask, physicsClientId=self._c)

    # --- lifecycle -------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnect from pybullet (both the scene and the IK twin). Safe to call twice."""
        if self._planner is not None:
            self._planner.close()
            self._planner = None
        if self._c >= 0:
            try:
                self._p.disconnect(physicsClientId=self._c)
            finally:
                self._c = -1
                self._quiet.close()

    # --- helpers ---------------------------------------------------------------------------

    def _timed(self, plan: Plan, speed: float) -> Trajectory:
        q, qd = motion.timed(
            plan.s, plan.q, speed, self.config.max_acceleration, self.config.timestep
        )
        return q.tolist(), qd.tolist()

    def _step_paced(self) -> None:
        """One physics step, then sleep until the sim clock catches up with the wall clock."""
        self._p.stepSimulation(physicsClientId=self._c)
        self._paced_steps += 1
        ahead = self._wall0 + self._paced_steps * self.config.timestep - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)

    def _show_person(self, hand: Vec | list[float]) -> None:
        """Draw the person's hand at `hand`, with the arm reaching to it from the shoulder."""
        p, c, sc = self._p, self._c, self.scene
        upper, fore, hand_orn = scene.arm_segments(hand)
        p.resetBasePositionAndOrientation(sc.arm_body, upper[0], upper[1], physicsClientId=c)
        p.resetBasePositionAndOrientation(sc.forearm_body, fore[0], fore[1], physicsClientId=c)
        p.resetBasePositionAndOrientation(sc.hand_body, hand, hand_orn, physicsClientId=c)

    # --- the handover ----------------------------------------------------------------------

    def reachable(self, target: Vec) -> tuple[bool, Vec]:
        """Whether the reach to `target` has a trajectory, and where the arm would get to.

        This is the check `handover` makes before anything moves: straight-line IK within
        `reach_tolerance` all the way, and the way there and back clear of the table, the
        floor and the person.
        """
        ok, reached, _, _ = self._plan((float(target[0]), float(target[1]), float(target[2])))
        return ok, reached

    def _plan(self, target: Vec) -> tuple[bool, Vec, Plan, Plan | None]:
        assert self._planner is not None
        plan = self._planner.line(self.config.start, target, self._q_start)
        if not (plan.ok and math.dist(plan.reached, target) <= self.config.reach_tolerance):
            return False, plan.reached, plan, None
        back = self._planner.joint_move(plan.end, self._q_retract)
        return back.ok, plan.reached, plan, back

    def provenance(self) -> dict[str, Any]:
        """The simulated Sawyer's `runs` entry, with how it pulls (each pull stepped, or its
        end extrapolated)."""
        return {**super().provenance(), "pull": self.pull}

    def handover(self, params: HandoverParams, person: PersonTiming, seed: int) -> HandoverResult:
        """Run one handover with these parameters, this person and this seed."""
        return self.run(params, person, seed)

    def run(
        self,
        params: HandoverParams,
        person: PersonTiming,
        seed: int,
        frames: dict[int, str] | None = None,
        grab: Grab | None = None,
    ) -> HandoverResult:
        """`handover`, calling `grab(label)` right after each step `k` in `frames` (k: label).

        The pictures of `opto render` are taken this way; grabbing never changes the physics.
        """
        if self._c < 0:
            raise OptoError("the simulated robot is closed")
        check_inputs(params, person)
        assert self._planner is not None
        cfg, p, c = self.config, self._p, self._c
        target: Vec = (float(params.x), float(params.y), float(params.z))
        ok, reached, plan, back = self._plan(target)
        if not ok or back is None:
            # Checked before anything moves: the robot stays where it is.
            return HandoverResult(
                success=False,
                failure="no_trajectory",
                target=target,
                reached=reached,
                peak_speed=0.0,
                release_force=0.0,
                duration=0.0,
                timeline=(),
            )
        key = (target, float(params.v_max))
        reach, peak = self._reaches.lookup(key), self._peaks.lookup(key)
        if reach is None or peak is None:
            reach = self._reaches[key] = self._timed(plan, params.v_max)
            # The planned profile's peak, sampled as the physical run samples the hand.
            st = motion.trapezoid(
                float(plan.s[-1]), params.v_max, cfg.max_acceleration, cfg.timestep
            )
            sampled = np.concatenate([[0.0], st])[::SPEED_EVERY]
            peak = self._peaks[key] = (
                float(np.max(np.diff(sampled))) / (SPEED_EVERY * cfg.timestep)
                if sampled.size > 1
                else 0.0
            )
        retract = self._retracts.lookup(plan.end)
        if retract is None:
            retract = self._retracts[plan.end] = self._timed(back, cfg.move_speed)

        for shortcuts in (self.shortcuts, False):
            p.restoreState(self._state, physicsClientId=c)
            self._command(targetPositions=list(self._q_retract), targetVelocities=self._zero)
            self._wall0 = time.perf_counter()
            self._paced_steps = 0
            rng = random.Random(seed)
            run = _Handover(self, params, person, rng, frames or {}, grab, shortcuts)
            try:
                return run.execute(reach, retract, peak)
            except _TooNearError:  # run again from the start, detecting collisions throughout
                continue
            finally:
                for cid in run.constraints:
                    p.removeConstraint(cid, physicsClientId=c)
                if run.uncollided:
                    self._collide(True)
        raise AssertionError("a handover without shortcuts cannot come near anything")


def _extrapolate(
    k: int,
    k_timeout: int,
    force: float,
    offset: float,
    pull_step: float,
    max_pull: float,
    f_min: float,
) -> tuple[int, float, float]:
    """The rest of a pull, not stepped: the step on which the pull (grown as the stepped loop
    grows it) plus the wrist reading's `offset` first exceeds F_min, the pull and that reading
    then; or the timeout, if it does not in time or has topped out below F_min."""
    while k < k_timeout:
        if force >= max_pull and force + offset <= f_min:  # topped out: it never will
            return k_timeout, force, force + offset
        force = min(force + pull_step, max_pull)
        k += 1
        if force + offset > f_min:
            break
    return k, force, force + offset


class _TooNearError(Exception):
    """A handover stepped without collision detection came within `CLEARANCE / 2` of
    something it could touch: it is run again with collision detection throughout."""


class _Handover:
    """One handover in progress: the sim clock (in steps), both agents' timelines, and the
    constraints it created (removed by the caller, whatever happens)."""

    def __init__(
        self,
        robot: SimRobot,
        params: HandoverParams,
        person: PersonTiming,
        rng: random.Random,
        frames: dict[int, str],
        grab: Grab | None,
        shortcuts: bool = False,
    ) -> None:
        self.r = robot
        self.p = robot._p
        self.c = robot._c
        self.sc = robot.scene
        self.dt = robot.config.timestep
        self.params = params
        self.person = person
        self.frames = frames if grab is not None else {}
        self.grab = grab
        # The person and their hand are drawn only when someone looks (window or pictures):
        # they have no collision shapes, so drawing them never changes the physics.
        self.draw = robot._gui or bool(self.frames)
        # Kinematic free-space motion and skipped stillness, unless someone looks.
        self.fast = robot.fast and not self.draw
        self.shortcuts = self.fast and shortcuts
        self.uncollided = False  # collision detection is off (see `reach`)
        self.extrapolate = self.shortcuts and robot.pull == "extrapolated"
        self.carried: tuple[Any, Any] | None = None  # the grasped object, relative to the tip
        self.k = 0  # physics steps since the handover began: the sim clock is k * dt
        self.timeline: dict[str, list[Interval]] = {"robot": [], "person": []}
        self.constraints: list[int] = []
        # The seed's small jitter, drawn in a fixed order.
        self.reaction = max(0.0, person.reaction_time + rng.uniform(-0.05, 0.05))
        self.grip_jitter = (rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01))
        self.pull_jitter = (math.radians(rng.uniform(-10, 10)), math.radians(rng.uniform(-5, 15)))
        self.grip = (0.0, 0.0, 0.0)  # the person's hand relative to the object, set on reaching

    # --- clock ---------------------------------------------------------------------------

    def mark(self, agent: Agent, activity: str, k0: int, k1: int) -> None:
        self.timeline[agent].append(Interval(agent, activity, k0 * self.dt, k1 * self.dt))

    def tick(self) -> None:
        """One physics step (paced to real time in the window)."""
        self.r._step()
        self.k += 1
        if self.frames and self.k in self.frames:
            assert self.grab is not None
            self.grab(self.frames[self.k])

    def follow(self, trajectory: Trajectory) -> None:
        command, tick = self.r._command, self.tick
        for q, qd in zip(*trajectory, strict=True):
            command(targetPositions=q, targetVelocities=qd)
            tick()

    def hold(self, q: list[float], steps: int) -> None:
        self.r._command(targetPositions=q, targetVelocities=self.r._zero)
        for _ in range(steps):
            self.tick()

    def jump(self, trajectory: Trajectory) -> None:
        """Follow a motion kinematically: the arm at its last sample, at rest (the grasped
        object with it), the clock advanced by its steps. Only for motions that touch nothing."""
        p, c, sc = self.p, self.c, self.sc
        q = trajectory[0][-1]
        for j, qj in zip(sc.joints, q, strict=True):
            p.resetJointState(sc.robot, j, qj, 0.0, physicsClientId=c)
        self.r._command(targetPositions=q, targetVelocities=self.r._zero)
        if self.carried is not None:
            tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)
            pos, orn = p.multiplyTransforms(tip[4], tip[5], *self.carried)
            p.resetBasePositionAndOrientation(sc.object, pos, orn, physicsClientId=c)
            p.resetBaseVelocity(sc.object, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        self.k += len(trajectory[0])

    def still_clear(self) -> None:
        """After stepping without collision detection: still nothing near (or `_TooNearError`)."""
        if self.uncollided and not self.r._clear(CLEARANCE / 2):
            raise _TooNearError

    def object_position(self) -> Vec:
        x, y, z = self.p.getBasePositionAndOrientation(self.sc.object, physicsClientId=self.c)[0]
        return (x, y, z)

    def hand(self) -> Vec:
        """The robot's hand position after the last step (no forward-kinematics pass)."""
        x, y, z = self.p.getLinkState(self.sc.robot, self.sc.hand, physicsClientId=self.c)[4]
        return (x, y, z)

    def result(
        self, failure: Failure | None, reached: Vec, peak: float, force: float
    ) -> HandoverResult:
        target = (self.params.x, self.params.y, self.params.z)
        return HandoverResult(
            success=failure is None,
            failure=failure,
            target=target,
            reached=reached,
            peak_speed=peak,
            release_force=force,
            duration=max(i.end for tl in self.timeline.values() for i in tl),
            timeline=tuple(self.timeline["robot"] + self.timeline["person"]),
        )

    # --- the phases ----------------------------------------------------------------------

    def execute(
        self, reach: Trajectory, retract: Trajectory, planned_peak: float
    ) -> HandoverResult:
        grasp = self.pick()
        k0 = self.k
        if self.fast:
            self.jump(self.r._move)
        else:
            self.follow(self.r._move)
        self.mark("robot", "move", k0, self.k)
        peak = self.reach(reach, planned_peak)
        return self.wait(grasp, reach[0][-1], peak, retract)

    def pick(self) -> int:
        """Down to the object, close the gripper, lift: returns the grasp constraint."""
        p, c, sc, r = self.p, self.c, self.sc, self.r
        if self.fast:  # free space, then the gripper closes on an object at rest
            self.jump(r._descend)
            self.k += round(r.config.pick_delay / self.dt)
        else:
            self.follow(r._descend)
            self.hold(r._descend[0][-1], round(r.config.pick_delay / self.dt))
        tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)
        obj_pos, obj_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
        grasp, rel_pos, rel_orn = grasp_where_it_is(p, c, sc, tip, obj_pos, obj_orn)
        self.constraints.append(grasp)
        if self.fast:
            self.carried = (rel_pos, rel_orn)
            self.jump(r._lift)
        else:
            self.follow(r._lift)
        self.mark("robot", "pick", 0, self.k)
        return grasp

    def reach(self, trajectory: Trajectory, planned_peak: float) -> float:
        """The reach, sampling the hand's position every few steps; returns the peak speed."""
        command, tick, hand = self.r._command, self.tick, self.hand
        k0 = self.k
        every = SPEED_EVERY
        if self.fast:  # kinematic, then the settling steps at the full rate
            self.jump(trajectory)
            self.mark("robot", "reach", k0, self.k)
            if self.shortcuts and self.r._clear(CLEARANCE):
                # What is stepped from here (the settling, the tare, the pull, the release)
                # moves the arm and the object by millimetres: nothing can touch, so collision
                # detection (a third of a step's time) finds nothing; off until the handover
                # ends (`SimRobot.run`), checked again before the release (`wait`).
                self.r._collide(False)
                self.uncollided = True
            for _ in range(4 * every):
                tick()
            return planned_peak
        peak2 = 0.0
        last = hand()
        # Sample through the reach and a few steps after it, while the arm settles.
        extra = [self.r._zero] * (4 * every)
        targets = trajectory[0] + [trajectory[0][-1]] * len(extra)
        for i, (q, qd) in enumerate(zip(targets, trajectory[1] + extra, strict=True)):
            command(targetPositions=q, targetVelocities=qd)
            tick()
            if i == len(trajectory[0]) - 1:
                self.mark("robot", "reach", k0, self.k)
            if i % every == every - 1:
                now = hand()
                d2 = (now[0] - last[0]) ** 2 + (now[1] - last[1]) ** 2 + (now[2] - last[2]) ** 2
                peak2 = max(peak2, d2)
                last = now
        return math.sqrt(peak2) / (every * self.dt)

    def wait(
        self, grasp: int, hold_q: list[float], peak: float, retract: Trajectory
    ) -> HandoverResult:
        """Hold still at the target, zero the force reading, and release on a pull above
        F_min; the person reacts, reaches, grasps and pulls meanwhile."""
        p, c, sc, cfg, dt = self.p, self.c, self.sc, self.r.config, self.dt
        person = self.person
        k_stop = round(self.timeline["robot"][-1].end / dt)  # the reach's end
        self.r._command(targetPositions=hold_q, targetVelocities=self.r._zero)

        # The person's plan: react, reach to the side of the object facing them, then pull
        # toward their chest (with the seed's jitter in where they hold and which way).
        obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
        to_person = np.subtract(scene.SHOULDER, obj)
        flat = math.hypot(to_person[0], to_person[1])
        heading = math.atan2(to_person[1], to_person[0]) + self.pull_jitter[0]
        rise = self.pull_jitter[1]
        direction = (
            math.cos(heading) * math.cos(rise),
            math.sin(heading) * math.cos(rise),
            math.sin(rise),
        )
        self.grip = (
            GRIP_OFFSET * to_person[0] / flat,
            GRIP_OFFSET * to_person[1] / flat + self.grip_jitter[0],
            self.grip_jitter[1],
        )
        grip_at = (obj[0] + self.grip[0], obj[1] + self.grip[1], obj[2] + self.grip[2])
        hand_in = _hand_path(scene.HAND_REST, grip_at, person.reach_speed, dt)
        k_timeout = k_stop + round(cfg.release_timeout / dt)
        k_react = k_stop + round(self.reaction / dt)
        if math.dist(grip_at, scene.SHOULDER) > PERSON_REACH:
            k_react = k_timeout + 1  # out of their reach: they stay seated and wait
        k_grasp = k_react + len(hand_in)
        k_tare = min(k_stop + round(cfg.settle_time / dt), k_grasp)

        pull_step, max_pull, f_min = person.pull_rate * dt, person.max_pull, self.params.f_min
        read = functools.partial(p.getConstraintState, grasp, physicsClientId=c)
        push, frame_kind = p.applyExternalForce, p.WORLD_FRAME
        tick, show, draw = self.tick, self.r._show_person, self.draw
        tare = read()
        reached = self.hand()
        force = 0.0  # the person's pull, N
        measured = 0.0  # the robot's reading of it, N
        fast = self.fast
        k_topped = -1  # when the pull reached max_pull
        still = round(TOPPED_OUT / dt)
        extrapolate = self.extrapolate and self.uncollided
        first: tuple[Vec, float] | None = None  # the object and the pull halfway there
        computed: tuple[Vec, float, Vec, float] | None = None  # set: the rest is extrapolated
        while self.k < k_timeout:
            k = self.k
            if fast and k_tare < k < k_grasp:  # holding still until they grasp
                self.k = min(k_grasp, k_timeout)
                continue
            if fast and k_topped >= 0 and k - k_topped >= still:  # a pull that stays too weak
                self.k = k_timeout
                continue
            if k_topped < 0 and force >= max_pull:
                k_topped = k
            if k >= k_grasp:
                force = min(force + pull_step, max_pull)
                f = (force * direction[0], force * direction[1], force * direction[2])
                push(sc.object, -1, f, obj, frame_kind, physicsClientId=c)
            elif draw and k >= k_react:
                show(tuple(hand_in[k - k_react]))
            tick()
            if self.k == k_tare:
                tare = read()
                xyz = p.getLinkState(
                    sc.robot, sc.hand, computeForwardKinematics=1, physicsClientId=c
                )[4]
                reached = (xyz[0], xyz[1], xyz[2])
            elif self.k > k_tare:
                f = read()
                measured = math.sqrt(
                    (f[0] - tare[0]) ** 2 + (f[1] - tare[1]) ** 2 + (f[2] - tare[2]) ** 2
                )
                if measured > f_min:
                    break
            if extrapolate and self.k > k_grasp:
                if first is None and self.k - k_grasp >= EXTRAPOLATE_AFTER // 2:
                    first = (self.object_position(), force)
                elif first and self.k > k_tare and self.k - k_grasp >= EXTRAPOLATE_AFTER:
                    last = (self.object_position(), force)
                    self.k, force, measured = _extrapolate(
                        self.k, k_timeout, force, measured - force, pull_step, max_pull, f_min
                    )
                    if measured > f_min:
                        computed = (*first, *last)
                        break
        else:
            self.still_clear()
            return self.no_release(k_stop, k_react, k_grasp, hand_in, reached, peak, retract)

        # release: the gripper opens while the person keeps pulling
        k_trigger = self.k
        self.mark("robot", "wait", k_stop, k_trigger)
        k_open = k_trigger + round(cfg.release_delay / dt)
        while computed is None and self.k < k_open:
            force = min(force + pull_step, max_pull)
            f = (force * direction[0], force * direction[1], force * direction[2])
            push(sc.object, -1, f, obj, frame_kind, physicsClientId=c)
            tick()
        self.still_clear()
        p.removeConstraint(grasp, physicsClientId=c)
        self.constraints.remove(grasp)
        if computed is not None:  # the release, extrapolated: the pull grows on, the object
            # gives way in proportion to it (as it did over the last half of what was stepped)
            (x1, y1, z1), f1, (x2, y2, z2), f2 = computed
            while self.k < k_open:
                force = min(force + pull_step, max_pull)
                self.k += 1
            share = (force - f2) / (f2 - f1) if f2 > f1 else 0.0
            held = (x2 + (x2 - x1) * share, y2 + (y2 - y1) * share, z2 + (z2 - z1) * share)
            orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[1]
            p.resetBasePositionAndOrientation(sc.object, held, orn, physicsClientId=c)
        self.mark("robot", "release", k_trigger, self.k)
        self.mark("person", "wait", 0, k_react)
        self.mark("person", "reach", k_react, k_grasp)
        self.mark("person", "grasp_pull", k_grasp, self.k)
        failure = self.restore(retract)
        return self.result(failure, reached, peak, measured)

    def restore(self, retract: Trajectory) -> Failure | None:
        """The robot retracts while the person carries the object back, puts it down, returns
        their hand to rest and settles. Returns "drop" if the object did not end up there."""
        p, c, sc, dt, person = self.p, self.c, self.sc, self.dt, self.person
        self.carried = None
        if self.fast:
            return self.restore_fast(retract)
        held_pos, held_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
        holder = hold_in_place(p, c, sc.object, held_pos, held_orn)
        self.constraints.append(holder)
        p.changeConstraint(holder, maxForce=PERSON_HOLD_FORCE, physicsClientId=c)
        rest = sc.object_rest
        above = (rest[0], rest[1], rest[2] + PLACE_HEIGHT)
        down = (rest[0], rest[1], rest[2] + 0.002)
        carry = np.vstack(
            [
                _hand_path(held_pos, above, person.carry_speed, dt),
                _hand_path(above, down, person.carry_speed, dt),
            ]
        )
        n = len(carry)
        # The object turns upright during the first half of the carry.
        upright = motion.slerp_many(
            held_orn, (0.0, 0.0, 0.0, 1.0), np.minimum(1.0, 2.0 * np.arange(n) / n)
        )
        g = self.grip
        hand_back = _hand_path(
            (down[0] + g[0], down[1] + g[1], down[2] + g[2]),
            scene.HAND_REST,
            person.reach_speed,
            dt,
        )
        pivots, turns = carry.tolist(), upright.tolist()
        k0 = self.k
        k_placed = k0 + n
        k_home = k_placed + len(hand_back)
        k_person_end = k_home + round(person.rest_time / dt)
        k_robot_end = k0 + len(retract[0])
        command, tick, show, draw = self.r._command, self.tick, self.r._show_person, self.draw
        change = p.changeConstraint
        targets, velocities = retract
        while self.k < max(k_robot_end, k_person_end):
            i = self.k - k0
            if i < len(targets):
                command(targetPositions=targets[i], targetVelocities=velocities[i])
            elif i == len(targets):
                command(targetPositions=targets[-1], targetVelocities=self.r._zero)
            if i < n:
                pos = pivots[i]
                change(
                    holder,
                    jointChildPivot=pos,
                    jointChildFrameOrientation=turns[i],
                    maxForce=PERSON_HOLD_FORCE,
                    physicsClientId=c,
                )
                if draw:
                    show((pos[0] + g[0], pos[1] + g[1], pos[2] + g[2]))
            elif i == n:  # put down: let go
                p.removeConstraint(holder, physicsClientId=c)
                self.constraints.remove(holder)
            elif draw and self.k < k_home:
                show(tuple(hand_back[self.k - k_placed]))
            tick()
        self.mark("robot", "retract", k0, k_robot_end)
        self.mark("person", "restore", k0, k_person_end)
        obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
        return "drop" if math.dist(obj, rest) > DROP_DISTANCE else None

    def restore_fast(self, retract: Trajectory) -> Failure | None:
        """`restore` where nothing can touch followed kinematically: the arm at the end of its
        retract, the object carried through the air to just above its place, upright, let go
        there and stepped at the full rate while it lands; the rest is added to the clock."""
        p, c, sc, dt, person = self.p, self.c, self.sc, self.dt, self.person
        held_pos = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
        rest = sc.object_rest
        above = (rest[0], rest[1], rest[2] + PLACE_HEIGHT)
        down = (rest[0], rest[1], rest[2] + 0.002)
        n = len(_hand_path(held_pos, above, person.carry_speed, dt)) + len(
            _hand_path(above, down, person.carry_speed, dt)
        )
        g = self.grip
        hand_back = _hand_path(
            (down[0] + g[0], down[1] + g[1], down[2] + g[2]),
            scene.HAND_REST,
            person.reach_speed,
            dt,
        )
        k0 = self.k
        k_person_end = k0 + n + len(hand_back) + round(person.rest_time / dt)
        k_robot_end = k0 + len(retract[0])
        self.jump(retract)
        self.k = k0
        if self.shortcuts:  # the landing is always the same: stepped once (`SimRobot._land`)
            landed, upright = self.r._landed
            p.resetBasePositionAndOrientation(sc.object, landed, upright, physicsClientId=c)
        else:
            p.resetBasePositionAndOrientation(
                sc.object, down, (0.0, 0.0, 0.0, 1.0), physicsClientId=c
            )
            p.resetBaseVelocity(sc.object, (0, 0, 0), (0, 0, 0), physicsClientId=c)
            for _ in range(round(LANDING / dt)):
                self.tick()
        self.k = max(k_robot_end, k_person_end)
        self.mark("robot", "retract", k0, k_robot_end)
        self.mark("person", "restore", k0, k_person_end)
        obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
        return "drop" if math.dist(obj, rest) > DROP_DISTANCE else None

    def no_release(
        self,
        k_stop: int,
        k_react: int,
        k_grasp: int,
        hand_in: NDArray[np.float64],
        reached: Vec,
        peak: float,
        retract: Trajectory,
    ) -> HandoverResult:
        """The pull never exceeded F_min in time: the person lets go of it where they are and
        returns their hand to rest; the robot retracts, still holding the object."""
        p, c, sc, dt = self.p, self.c, self.sc, self.dt
        k = self.k
        self.mark("robot", "wait", k_stop, k)
        self.mark("person", "wait", 0, min(k, k_react))
        hand_at: Vec = scene.HAND_REST
        if k > k_react:
            self.mark("person", "reach", k_react, min(k, k_grasp))
            if k > k_grasp:
                self.mark("person", "grasp_pull", k_grasp, k)
            x, y, z = hand_in[min(k - k_react, len(hand_in) - 1)]
            hand_at = (float(x), float(y), float(z))
        hand_back = _hand_path(hand_at, scene.HAND_REST, self.person.reach_speed, dt)
        k_person_end = k + len(hand_back) + round(self.person.rest_time / dt)
        k_robot_end = k + len(retract[0])
        command, tick, show, draw = self.r._command, self.tick, self.r._show_person, self.draw
        targets, velocities = retract
        if self.fast:  # the retract, still holding the object, touches nothing
            self.jump(retract)
            self.k = max(k_robot_end, k_person_end)
        while self.k < max(k_robot_end, k_person_end):
            i = self.k - k
            if i < len(targets):
                command(targetPositions=targets[i], targetVelocities=velocities[i])
            if draw and i < len(hand_back):
                show(tuple(hand_back[i]))
            tick()
        self.mark("robot", "retract", k, k_robot_end)
        if k > k_react:
            self.mark("person", "restore", k, k_person_end)
        else:  # they never started: their wait runs on to the end
            self.timeline["person"][-1] = Interval("person", "wait", 0.0, k_person_end * dt)
        tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)[4]
        obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
        lost = math.dist(tip, obj) > DROP_DISTANCE
        return self.result("drop" if lost else "no_release", reached, peak, 0.0)
