"""One simulated handover in progress: its clock, both agents' timelines and its constraints.

`SimRobot.run` makes a `Rig` (what of its loaded scene a handover drives) and an `Episode` for
each handover; the phases (`phases.py`) move the robot and the person on the episode's clock.
The clock counts physics steps (the sim time is `k * dt`): `tick` steps the physics, `jump`
follows a motion kinematically and advances the clock by its steps (see `sim.py` on what the
fast path steps).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from opto_cli.robot.sim import scene
from opto_cli.robot.types import (
    Agent,
    Controls,
    Failure,
    HandoverResult,
    Interval,
    PersonTiming,
    RobotConfig,
)

CLEARANCE = 0.05  # m: nearer than this to anything, a handover is stepped with collisions
# (pybullet makes contact points from 0.02 m apart; the pull moves the object a few mm)

Vec = tuple[float, float, float]
Quat4 = tuple[float, float, float, float]
Grab = Callable[[str], None]
Trajectory = tuple[list[list[float]], list[list[float]]]  # per-step joint targets, velocities


@dataclass(frozen=True)
class Rig:
    """What of a loaded `SimRobot` one handover drives: the physics client and scene, the
    motor command, the fixed motions, and the clearance checks (`SimRobot._clear`)."""

    p: Any
    c: int
    scene: scene.Scene
    config: RobotConfig
    step: Callable[[], Any]  # one physics step (paced to real time in the window)
    command: Callable[..., Any]  # the arm's position control: targetPositions, targetVelocities
    zero: list[float]  # a velocity of zero for every joint
    joints: list[int]  # the arm's joint indices
    still: list[list[float]]  # a velocity of zero for every joint, one list a joint (multi-DoF)
    show_person: Callable[[Vec | list[float]], None]
    clear: Callable[[float], bool]
    collide: Callable[[bool], None]
    descend: Trajectory
    lift: Trajectory
    move: Trajectory
    landed: tuple[Vec, Quat4]  # where the object lands let go above its place (`SimRobot._land`)
    gui: bool
    fast: bool
    pull: str


class TooNearError(Exception):
    """A handover stepped without collision detection came within `CLEARANCE / 2` of
    something it could touch: it is run again with collision detection throughout."""


class Episode:
    """One handover in progress: the sim clock (in steps), both agents' timelines, and the
    constraints it created (removed by the caller, whatever happens)."""

    def __init__(
        self,
        rig: Rig,
        params: Controls,
        person: PersonTiming,
        rng: random.Random,
        frames: dict[int, str],
        grab: Grab | None,
        shortcuts: bool = False,
    ) -> None:
        self.rig = rig
        self.p = rig.p
        self.c = rig.c
        self.sc = rig.scene
        self.dt = rig.config.timestep
        self.params = params
        self.person = person
        self.frames = frames if grab is not None else {}
        self.grab = grab
        # The person and their hand are drawn only when someone looks (window or pictures):
        # they have no collision shapes, so drawing them never changes the physics.
        self.draw = rig.gui or bool(self.frames)
        # Kinematic free-space motion and skipped stillness, unless someone looks.
        self.fast = rig.fast and not self.draw
        self.shortcuts = self.fast and shortcuts
        self.uncollided = False  # collision detection is off (see `phases.reach`)
        self.extrapolate = self.shortcuts and rig.pull == "extrapolated"
        self.carried: tuple[Any, Any] | None = None  # the grasped object, relative to the tip
        self.k = 0  # physics steps since the handover began: the sim clock is k * dt
        self.timeline: dict[str, list[Interval]] = {"robot": [], "person": []}
        self.constraints: list[int] = []
        # The seed's small jitter, drawn in a fixed order.
        self.reaction = max(0.0, person.reaction_time + rng.uniform(-0.05, 0.05))
        self.grip_jitter = (rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01))
        self.pull_jitter = (math.radians(rng.uniform(-10, 10)), math.radians(rng.uniform(-5, 15)))
        self.grip = (0.0, 0.0, 0.0)  # the person's hand relative to the object, set on reaching

    def mark(self, agent: Agent, activity: str, k0: int, k1: int) -> None:
        self.timeline[agent].append(Interval(agent, activity, k0 * self.dt, k1 * self.dt))

    def tick(self) -> None:
        """One physics step (paced to real time in the window)."""
        self.rig.step()
        self.k += 1
        if self.frames and self.k in self.frames:
            assert self.grab is not None
            self.grab(self.frames[self.k])

    def follow(self, trajectory: Trajectory) -> None:
        command, tick = self.rig.command, self.tick
        for q, qd in zip(*trajectory, strict=True):
            command(targetPositions=q, targetVelocities=qd)
            tick()

    def hold(self, q: list[float], steps: int) -> None:
        self.rig.command(targetPositions=q, targetVelocities=self.rig.zero)
        for _ in range(steps):
            self.tick()

    def jump(self, trajectory: Trajectory) -> None:
        """Follow a motion kinematically: the arm at its last sample, at rest (the grasped
        object with it), the clock advanced by its steps. Only for motions that touch nothing."""
        p, c, sc = self.p, self.c, self.sc
        q = trajectory[0][-1]
        p.resetJointStatesMultiDof(  # one call for every joint, as the planner's twin sets them
            sc.robot, self.rig.joints, [[v] for v in q], self.rig.still, physicsClientId=c
        )
        self.rig.command(targetPositions=q, targetVelocities=self.rig.zero)
        if self.carried is not None:
            tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)
            pos, orn = p.multiplyTransforms(tip[4], tip[5], *self.carried)
            p.resetBasePositionAndOrientation(sc.object, pos, orn, physicsClientId=c)
            p.resetBaseVelocity(sc.object, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        self.k += len(trajectory[0])

    def still_clear(self) -> None:
        """After stepping without collision detection: still nothing near (or `TooNearError`)."""
        if self.uncollided and not self.rig.clear(CLEARANCE / 2):
            raise TooNearError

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
        target = (self.params["x"], self.params["y"], self.params["z"])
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
