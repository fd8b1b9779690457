"""Plain data that crosses the robot boundary: what a handover is asked to do and what it did.

Nothing here imports pybullet, so the session runner, storage and analysis can use these types
without loading the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from opto_cli.robot.config import PersonTiming, RobotConfig
from opto_cli.robot.controls import Controls
from opto_cli.vocab import (
    FAILURES,
    PERSON_ACTIVITIES,
    ROBOT_ACTIVITIES,
    Agent,
    Failure,
)

__all__ = [
    "FAILURES",
    "PERSON_ACTIVITIES",
    "ROBOT_ACTIVITIES",
    "Agent",
    "Controls",
    "Failure",
    "HandoverRequest",
    "HandoverResult",
    "Interval",
    "Payload",
    "PersonTiming",
    "RobotConfig",
]


@dataclass(frozen=True)
class Interval:
    """One activity of one agent on the simulation clock (seconds from the handover's start)."""

    agent: Agent
    activity: str
    start: float
    end: float


@dataclass(frozen=True)
class HandoverResult:
    """What one simulated handover did."""

    success: bool
    failure: Failure | None
    target: tuple[float, float, float]
    reached: tuple[float, float, float]
    peak_speed: float  # m/s, end-effector, during the reach
    release_force: float  # N, the pull at the moment of release (0 when never released)
    duration: float  # s, simulation clock
    timeline: tuple[Interval, ...] = field(default_factory=tuple)
    detail: str = ""  # what the robot said of a failure (a safety stop's reason), if anything


@dataclass(frozen=True)
class Payload:
    """The object in the gripper, as a simulated scene needs it (a protocol's `[objects.NAME]`):
    its mass and its box's dimensions. A real robot is handed the object by the experimenter."""

    name: str
    mass: float  # kg
    size: tuple[float, float, float]  # m: the box's x, y and z


@dataclass(frozen=True)
class HandoverRequest:
    """One handover as a backend is asked to run it: the controls, the simulated person's
    timing and seed, and the session's key for it (`participant/session/phase/.../attempt`),
    which stays the same when a lost request is sent again (so it never runs twice), and
    whether this is that second sending (`resent`: only then may a server answer from its
    record)."""

    params: Controls
    person: PersonTiming
    seed: int
    key: str = ""
    resent: bool = False
    payload: Payload | None = None
    """The object handed over, when the protocol declares objects (None: the robot's own)."""
