"""What values the handover controller and the simulated person can run with (no pybullet).

The protocol loader checks `[robot]` and `[person]` here, so `opto protocol validate` is the one
gate: a value it passes runs, and a run is never refused after its session folder exists. Upper
bounds keep the simulation's step counts finite (an hour of reaction time is not a handover);
lower bounds on speeds, accelerations and the timestep do the same from below (a motion's
samples are its duration over the timestep: V_max 1e-12 m/s asked for a 1022 TiB array). At
the slowest values passed, one motion of the 3 m workspace is 300 s of simulated time, 300,000
steps of 1 ms.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import TYPE_CHECKING

from opto_cli.robot.config import PersonTiming, RobotConfig
from opto_cli.robot.controls import CONTROLS, POSE_LIMIT

if TYPE_CHECKING:
    from opto_cli.robot.controls import Controls

# field -> (lowest, lowest allowed itself?, highest)
ROBOT_LIMITS: dict[str, tuple[float, bool, float]] = {
    "move_speed": (0.01, True, 5.0),
    "max_acceleration": (0.1, True, 50.0),
    "reach_tolerance": (0.001, True, 0.5),
    "release_timeout": (0.0, False, 600.0),
    "pick_delay": (0.0, True, 60.0),
    "release_delay": (0.0, True, 60.0),
    "timestep": (0.001, True, 0.02),
    "settle_time": (0.0, True, 60.0),
    "solver_iterations": (1.0, True, 1000.0),
    "pause_after_failures": (0.0, True, 1000.0),
}
PERSON_LIMITS: dict[str, tuple[float, bool, float]] = {
    "reaction_time": (0.0, True, 60.0),
    "reach_speed": (0.01, True, 10.0),
    "pull_rate": (0.0, False, 10_000.0),
    "max_pull": (0.0, True, 1000.0),
    "carry_speed": (0.01, True, 10.0),
    "rest_time": (0.0, True, 600.0),
}


PARAMETER_LIMITS: dict[str, tuple[float, bool, float]] = {
    name: control.limits for name, control in CONTROLS.items()
}
"""A handover control's possible values (`controls.CONTROLS`): a protocol's range must lie
inside them."""


class LimitError(ValueError):
    """A value out of its limits; `key` is the field's name."""

    def __init__(self, key: str, expected: str) -> None:
        super().__init__(f"{key}: {expected}")
        self.key = key
        self.expected = expected


def check_value(key: str, value: float, limits: tuple[float, bool, float]) -> None:
    low, inclusive, high = limits
    above = value >= low if inclusive else value > low
    if not (math.isfinite(value) and above and value <= high):
        sign = "≥" if inclusive else ">"
        raise LimitError(key, f"expected a number {sign} {low:g} and ≤ {high:g}, got {value!r}")


def check_config(config: RobotConfig) -> None:
    """LimitError for a robot configuration the controller cannot run."""
    for name in ("pick", "start", "retract"):
        for v in getattr(config, name):
            check_value(name, v, (-POSE_LIMIT, True, POSE_LIMIT))
    for name, limits in ROBOT_LIMITS.items():
        check_value(name, getattr(config, name), limits)
    for name in ("solver_iterations", "pause_after_failures"):
        value = getattr(config, name)
        if value != int(value):
            raise LimitError(name, f"expected a whole number, got {value!r}")


def check_person(person: PersonTiming) -> None:
    """LimitError for person timing the simulation cannot run."""
    assert set(PERSON_LIMITS) == {f.name for f in fields(PersonTiming)}
    for name, limits in PERSON_LIMITS.items():
        check_value(name, getattr(person, name), limits)


def check_params(params: Controls) -> None:
    """LimitError for handover controls that make no physical sense."""
    for name, limits in PARAMETER_LIMITS.items():
        check_value(name, params[name], limits)


def clip_person(person: PersonTiming) -> PersonTiming:
    """The same person with every timing value inside its limits.

    A simulated person's timing is drawn around the protocol's, and slowed far from their
    ideal: clipping keeps every drawn handover inside what `check_person` passed. A value
    below an exclusive lower bound is left for `check_person` to name.
    """
    return replace(
        person,
        **{
            name: min(max(getattr(person, name), low) if inclusive else getattr(person, name), high)
            for name, (low, inclusive, high) in PERSON_LIMITS.items()
        },
    )
