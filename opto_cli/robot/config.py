"""What a protocol sets for every handover: the simulated person's timing (`[person]`) and the
controller's fixed poses, speeds and delays (`[robot]`).

Apart from `robot.types`, which re-exports them, so that loading a protocol, which checks these,
does not build the classes of what a handover is asked and returns.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PersonTiming:
    """How the simulated person on the other side of the handover moves.

    Drawn per handover by the caller (seeded); the robot side only executes it.
    """

    reaction_time: float = 0.6  # s from the robot stopping to the person starting to reach
    reach_speed: float = 0.5  # m/s of the person's hand toward the object
    pull_rate: float = 20.0  # N/s: how fast the pull ramps up once grasped
    max_pull: float = 40.0  # N: the pull never exceeds this (a weak person: no_release)
    carry_speed: float = 0.4  # m/s carrying the object back to the pick-up place
    rest_time: float = 0.5  # s spent settling before the next handover


@dataclass(frozen=True)
class RobotConfig:
    """Fixed poses, speeds and delays of the handover controller (protocol `[robot]`).

    Poses are positions of the `right_hand` frame (the tool flange) in metres in the robot's base
    frame; the handover target (x, y, z) is one too. The gripper points straight down at the
    pick-up place; elsewhere the arm's posture follows Rethink's neutral pose, which holds the
    gripper tilted forward and down, toward the person.
    """

    # right_hand when grasping the object at the pick-up place (the object's centre is 0.105 m
    # below; the table's top follows, 0.165 m below)
    pick: tuple[float, float, float] = (0.72, 0.42, 0.015)
    # fixed start pose of the reach; far enough from the grid that every Table I speed is
    # reached: the nearest grid point is 0.46 m away, and 0.8 m/s needs 0.32 m at 2 m/s^2
    start: tuple[float, float, float] = (0.35, 0.0, 0.45)
    retract: tuple[float, float, float] = (0.72, 0.42, 0.215)  # above the pick-up place
    move_speed: float = 0.4  # m/s for every motion but the reach (the study used 0.4)
    max_acceleration: float = 2.0  # m/s^2 bound on end-effector acceleration (every motion)
    reach_tolerance: float = 0.01  # m: a target not reached this close is no_trajectory
    release_timeout: float = 10.0  # s waiting for a pull above f_min before no_release
    pick_delay: float = 0.5  # s constant delay to close the gripper
    release_delay: float = 0.3  # s constant delay to open the gripper
    timestep: float = 1.0 / 240.0  # s per physics step
    settle_time: float = 0.05  # s at the target before the robot zeroes its pull measurement
    solver_iterations: float = 20.0  # pybullet constraint-solver iterations per step (integer)
    # recoverable failures (no_trajectory, no_release, drop) in a row that pause a session run
    # by a person (something is wrong at the robot); 0 never pauses (integer)
    pause_after_failures: float = 3.0
