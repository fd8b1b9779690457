"""The simulated person opposite the robot: how their hand moves, where they hold the object,
which way they pull, and how they carry it back.

Both simulations share it: the in-process robot (`phases.py`, where the person follows the
controller's plan) and ros-sim (`ros/sim_person.py`, where they react to what they see). The
person acts on the object only through a force (their pull) and a constraint (their hand holding
it): they have no collision shape.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opto_cli.robot.sim import motion

PERSON_ACCELERATION = 1.5  # m/s^2: the person's hand speeds up and slows down this hard
GRIP_OFFSET = 0.045  # m from the object's centre to the centre of the person's hand
PERSON_REACH = 0.8  # m from the shoulder a seated person reaches, leaning forward (the grid's
# farthest grasp point, at x 0.8, y -0.2, is 0.68 m away)
PLACE_HEIGHT = 0.06  # m above the pick-up place from which the person lowers the object
PERSON_HOLD_FORCE = 200.0  # N: the person's grip on the object while carrying it

Vec = tuple[float, float, float]


def hand_path(a: Vec, b: Vec, speed: float, dt: float) -> NDArray[np.float64]:
    """Per-step positions of a point moving from `a` to `b` (trapezoid, person's acceleration)."""
    length = math.dist(a, b)
    if length <= 1e-9:
        return np.asarray([b], dtype=np.float64)
    s = motion.trapezoid(length, speed, PERSON_ACCELERATION, dt)
    pa = np.asarray(a, dtype=np.float64)
    pb = np.asarray(b, dtype=np.float64)
    out: NDArray[np.float64] = pa[None, :] + (s / length)[:, None] * (pb - pa)[None, :]
    return out


def approach(
    obj: Any, shoulder: Vec, grip_jitter: tuple[float, float], pull_jitter: tuple[float, float]
) -> tuple[Vec, Vec]:
    """(the pull's direction, the hand relative to the object): they hold the side of the object
    facing them and pull toward their chest, with the seed's jitter in where and which way."""
    to_person = np.subtract(shoulder, obj)
    flat = math.hypot(to_person[0], to_person[1])
    heading = math.atan2(to_person[1], to_person[0]) + pull_jitter[0]
    rise = pull_jitter[1]
    direction = (
        math.cos(heading) * math.cos(rise),
        math.sin(heading) * math.cos(rise),
        math.sin(rise),
    )
    grip = (
        GRIP_OFFSET * to_person[0] / flat,
        GRIP_OFFSET * to_person[1] / flat + grip_jitter[0],
        grip_jitter[1],
    )
    return direction, grip


def carry(
    held_pos: Any, held_orn: Any, rest: Vec, speed: float, dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The object's per-step positions and orientations as they carry it from where they took
    it to just above its place and lower it there; it turns upright in the first half."""
    above = (rest[0], rest[1], rest[2] + PLACE_HEIGHT)
    down = (rest[0], rest[1], rest[2] + 0.002)
    path = np.vstack([hand_path(held_pos, above, speed, dt), hand_path(above, down, speed, dt)])
    n = len(path)
    upright = motion.slerp_many(
        held_orn, (0.0, 0.0, 0.0, 1.0), np.minimum(1.0, 2.0 * np.arange(n) / n)
    )
    return path, upright


def carry_steps(held_pos: Any, rest: Vec, speed: float, dt: float) -> int:
    """How many steps `carry` takes, without computing its orientations."""
    above = (rest[0], rest[1], rest[2] + PLACE_HEIGHT)
    down = (rest[0], rest[1], rest[2] + 0.002)
    return len(hand_path(held_pos, above, speed, dt)) + len(hand_path(above, down, speed, dt))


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
