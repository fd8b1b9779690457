"""The simulated Sawyer handover in pybullet: the robot's controller and the person opposite.

One `SimRobot` holds one loaded scene and is reused for every handover of a session. Each
handover starts from the same saved initial state (robot above the pick-up place, object on the
table, person at rest), so its result depends only on (params, person, seed, config). Here
the scene, the plans and the fixed motions; each handover is an `episode.Episode` (its clock and
timelines) run through the phases of `phases.py`, with the person of `person.py`.

The robot (all on the sim clock, physics stepped at `config.timestep`, joints under position
control with feed-forward velocities):
  pick     descend to the object, close the gripper (`pick_delay`), lift;
  move     to the fixed start pose at `move_speed`;
  reach    a straight line to (x, y, z), hand speed capped at V_max, acceleration bounded;
  wait     hold still; zero the wrist's force reading after `settle_time`, then watch the pull;
  release  the pull exceeded F_min: the gripper keeps hold for the handover's `release_delay`
           (a control: by default the protocol's `[robot]` release_delay), then opens;
  retract  back above the pick-up place, hand speed capped at the handover's `retract_speed`
           (a control: by default the protocol's `[robot]` move_speed), still holding the
           object after a `no_release`.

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
power`): once the person has pulled for `phases.EXTRAPOLATE_AFTER` steps with nothing near
anything, the rest of the pull and the release are computed, not stepped. Held by the grasp
constraint on a still arm, the wrist reads the person's pull plus an offset that stays within
2e-4 N from then to the release (measured over Table I), and the object gives way in proportion
to the pull (within 0.02 mm by the release's end): so the release comes on the step the pull
plus that offset first exceeds F_min, with that reading, and the object is where the proportion
puts it. About nine in ten of a handover's physics steps are skipped. It is not exact: the
release can come one step from the stepped one, and the force differ in its fourth decimal;
tests/robot/test_sim_pull.py holds it to those tolerances, and `runs` in session.json says which
pull a session had.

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

from opto_cli.caches import BoundedCache
from opto_cli.errors import OptoError
from opto_cli.robot import SIMULATED_SAWYER, Robot, ranges
from opto_cli.robot.controls import NAMES
from opto_cli.robot.sim import bullet, motion, scene
from opto_cli.robot.sim.episode import Episode, Grab, Quat4, Rig, TooNearError, Trajectory, Vec
from opto_cli.robot.sim.phases import LANDING, SPEED_EVERY, handover
from opto_cli.robot.sim.planner import DOWN, Joints, Plan, Planner
from opto_cli.robot.types import (
    Controls,
    HandoverRequest,
    HandoverResult,
    Payload,
    PersonTiming,
    RobotConfig,
)

MOTOR_POSITION_GAIN = 0.3
MOTOR_VELOCITY_GAIN = 1.0
PULLS = ("stepped", "extrapolated")
TRAJECTORIES = 32  # reach and retract trajectories kept (about 0.5 MB each)


def check_config(config: RobotConfig) -> None:
    """Raise OptoError for a robot configuration the controller cannot run."""
    try:
        ranges.check_config(config)
    except ranges.LimitError as exc:
        raise OptoError(f"robot.{exc.key}: {exc.expected}") from None


def check_inputs(params: Controls, person: PersonTiming) -> None:
    """Raise OptoError for handover parameters or person timing that make no physical sense."""
    try:
        ranges.check_params(params)
    except ranges.LimitError as exc:
        raise OptoError(f"{exc.key}: {exc.expected}") from None
    try:
        ranges.check_person(person)
    except ranges.LimitError as exc:
        raise OptoError(f"person.{exc.key}: {exc.expected}") from None


class SimRobot(Robot):
    """The Sawyer and the person in one pybullet scene (a `Robot`)."""

    name = SIMULATED_SAWYER
    backend = "simulated"
    controls = NAMES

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
        # The reach and retract trajectories (the same for every payload), bounded: a
        # trajectory is ~0.5 MB, and a server is asked for handovers without end.
        self._reaches: BoundedCache[tuple[Vec, float], Trajectory] = BoundedCache(TRAJECTORIES)
        self._peaks: BoundedCache[tuple[Vec, float], float] = BoundedCache(TRAJECTORIES)
        self._retracts: BoundedCache[tuple[Joints, float], Trajectory] = BoundedCache(TRAJECTORIES)
        self._payload: Payload | None = None
        """The object at the pick-up place (None: the glass of `scene`)."""
        self._quiet = contextlib.ExitStack()
        if gui:
            if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
                raise OptoError(  # asked for by --view window, or --gui: name neither
                    "the robot's window needs a display, and none is set (DISPLAY is empty)",
                    hint="Run headless (--view none, or without --gui), or under a desktop "
                    "session or xvfb-run.",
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
        self.scene = scene.build_scene(p, c, cfg, self._payload)
        sc = self.scene
        if self._planner is None:  # the twin has no object: the same for every payload
            self._planner = Planner(p, cfg)
        planner = self._planner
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
        self._joints = list(sc.joints)
        self._still = [[0.0] for _ in sc.joints]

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
        with the arm above it: the fast path's landing (`phases.restore_fast`), stepped once here.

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

    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        """Run one handover with these parameters, this person and this seed."""
        return self.run(params, person, seed)

    def handover_request(self, request: HandoverRequest) -> HandoverResult:
        """Run `request`, with the object it names in the gripper (`hold`)."""
        if request.payload != self._payload:
            self.hold(request.payload)
        return self.run(request.params, request.person, request.seed)

    @property
    def holding(self) -> Payload | None:
        """The object at the pick-up place (None: the glass)."""
        return self._payload

    def hold(self, payload: Payload | None) -> None:
        """Put `payload` (None: the glass) at the pick-up place: the scene is built anew for it,
        and every handover from then on starts with it there."""
        if self._c < 0:
            raise OptoError("the simulated robot is closed")
        self._payload = payload
        self._setup()

    def run(
        self,
        params: Controls,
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
        target: Vec = (float(params["x"]), float(params["y"]), float(params["z"]))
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
        key = (target, float(params["v_max"]))
        reach, peak = self._reaches.lookup(key), self._peaks.lookup(key)
        if reach is None or peak is None:
            reach = self._reaches[key] = self._timed(plan, params["v_max"])
            # The planned profile's peak, sampled as the physical run samples the hand.
            st = motion.trapezoid(
                float(plan.s[-1]), params["v_max"], cfg.max_acceleration, cfg.timestep
            )
            sampled = np.concatenate([[0.0], st])[::SPEED_EVERY]
            peak = self._peaks[key] = (
                float(np.max(np.diff(sampled))) / (SPEED_EVERY * cfg.timestep)
                if sampled.size > 1
                else 0.0
            )
        back_key = (plan.end, float(params["retract_speed"]))
        retract = self._retracts.lookup(back_key)
        if retract is None:
            retract = self._retracts[back_key] = self._timed(back, params["retract_speed"])

        for shortcuts in (self.shortcuts, False):
            p.restoreState(self._state, physicsClientId=c)
            self._command(targetPositions=list(self._q_retract), targetVelocities=self._zero)
            self._wall0 = time.perf_counter()
            self._paced_steps = 0
            rng = random.Random(seed)
            run = Episode(self._rig(), params, person, rng, frames or {}, grab, shortcuts)
            try:
                return handover(run, reach, retract, peak)
            except TooNearError:  # run again from the start, detecting collisions throughout
                continue
            finally:
                for cid in run.constraints:
                    p.removeConstraint(cid, physicsClientId=c)
                if run.uncollided:
                    self._collide(True)
        raise AssertionError("a handover without shortcuts cannot come near anything")

    def _rig(self) -> Rig:
        """What of this robot a handover drives (made for each: `_clear` may be patched)."""
        return Rig(
            p=self._p,
            c=self._c,
            scene=self.scene,
            config=self.config,
            step=self._step,
            command=self._command,
            zero=self._zero,
            joints=self._joints,
            still=self._still,
            show_person=self._show_person,
            clear=self._clear,
            collide=self._collide,
            descend=self._descend,
            lift=self._lift,
            move=self._move,
            landed=self._landed,
            gui=self._gui,
            fast=self.fast,
            pull=self.pull,
        )
