"""ros-sim's person: the in-process person (`robot/person.py`), reacting to what they see.

Once the robot holds the object still within their reach for their reaction time, they reach
for it, grasp it and pull toward their chest until the gripper opens; then they carry it back to
the pick-up place, put it down, return their hand and settle. If the robot moves away before
letting go, they let go. `SimArm` steps them once a physics step, under its lock, and what they
did is reported as intervals (published on `/opto_sim/person_activity`).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from opto_cli.robot.sim import scene
from opto_cli.robot.sim.person import (
    PERSON_HOLD_FORCE,
    PERSON_REACH,
    approach,
    carry,
    hand_path,
    hold_in_place,
)
from opto_cli.robot.types import PersonTiming

STILL = 0.02  # rad/s: every joint slower than this is the arm holding still
VectorF = NDArray[np.float64]
Report = Callable[[str, float, float], None]  # an activity, its start and end (sim time, s)


class SeenArm(Protocol):
    """What the person sees of the arm opposite (`SimArm`)."""

    @property
    def now(self) -> float: ...

    def holding(self) -> bool: ...

    def moving(self) -> bool: ...

    def joints(self) -> tuple[list[float], list[float], list[float]]: ...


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


class ReactingPerson:
    """The person in ros-sim's scene: `meet` for each handover, `step` once a physics step."""

    def __init__(
        self, p: Any, c: int, sc: scene.Scene, dt: float, arm: SeenArm, report: Report
    ) -> None:
        self.p, self.c, self.sc, self.dt = p, c, sc, dt
        self.arm = arm
        self.report = report
        self.state = _Person(PersonTiming(), random.Random(0))

    def meet(self, timing: PersonTiming, seed: int) -> None:
        """The next handover's person (their timing, the seed's jitter), unless one is busy."""
        if self.state.phase != "rest":
            return  # they are busy with the last handover: the next one waits its turn
        self.state = person = _Person(timing, random.Random(seed))
        rng = person.rng
        person.reaction = max(0.0, timing.reaction_time + rng.uniform(-0.05, 0.05))
        person.grip = (rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 0.0)
        person.jitter = (
            math.radians(rng.uniform(-10, 10)),
            math.radians(rng.uniform(-5, 15)),
        )

    def resting(self) -> bool:
        """Whether they are at rest, their hand off the object (its box may be swapped)."""
        return self.state.phase == "rest"

    def sees_motion(self) -> None:
        """The arm starts moving: a person who has not grasped yet waits on; one pulling lets go."""
        person = self.state
        if person.phase == "noticed":
            person.phase = "rest"
        elif person.phase in ("reaching", "pulling"):
            self._gives_up()

    def _gives_up(self) -> None:
        person = self.state
        now = self.arm.now
        if person.phase == "reaching":
            self.report("reach", person.reach_start, now)
        else:
            self.report("reach", person.reach_start, person.grasp_start)
            self.report("grasp_pull", person.grasp_start, now)
        person.restore_start = now
        hand = (
            tuple(person.path[min(person.step, len(person.path) - 1)])
            if person.path is not None
            else scene.HAND_REST
        )
        person.path = hand_path(hand, scene.HAND_REST, person.timing.reach_speed, self.dt)
        person.step = 0
        person.phase = "returning"

    def step(self) -> None:
        """One physics step of the person: what they do next, given what they see."""
        person, p, c, sc, dt, arm = self.state, self.p, self.c, self.sc, self.dt, self.arm
        t = person.timing
        now = arm.now
        if person.phase == "rest":
            obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
            if (
                arm.holding()
                and not arm.moving()
                and max(abs(v) for v in arm.joints()[1]) < STILL
                and math.dist(obj, scene.SHOULDER) <= PERSON_REACH
            ):
                person.phase, person.since = "noticed", now
        elif person.phase == "noticed":
            if now - person.since >= person.reaction:
                obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
                person.direction, person.grip = approach(
                    obj, scene.SHOULDER, (person.grip[0], person.grip[1]), person.jitter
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
            if not arm.holding() or arm.moving():
                person.phase = "rest"
        elif person.phase == "reaching":
            person.step += 1
            if person.path is None or person.step >= len(person.path):
                person.phase = "pulling"
                person.grasp_start = now
                person.force = 0.0
        elif person.phase == "pulling":
            if not arm.holding():  # the gripper opened: take it and carry it back
                self.report("reach", person.reach_start, person.grasp_start)
                self.report("grasp_pull", person.grasp_start, now)
                self._takes_it()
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
            self.report("restore", person.restore_start, now)
            person.phase = "rest"

    def _takes_it(self) -> None:
        """The gripper opened: they hold the object and carry it back (turning it upright)."""
        person, p, c, sc = self.state, self.p, self.c, self.sc
        held_pos, held_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
        person.holder = hold_in_place(p, c, sc.object, held_pos, held_orn)
        p.changeConstraint(person.holder, maxForce=PERSON_HOLD_FORCE, physicsClientId=c)
        person.path, person.turns = carry(
            held_pos, held_orn, sc.object_rest, person.timing.carry_speed, self.dt
        )
        person.step = 0
        person.restore_start = self.arm.now
        person.phase = "carrying"
