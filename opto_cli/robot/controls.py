"""The simulated Sawyer's handover controls, declared once: name, unit, limits, default, meaning.

A protocol's `[parameters.NAME]` sets one of these (`control = "…"`, by default its own name);
a control no parameter sets runs at its default. The backends (the simulation, the wire, the
manual robot, the ROS bridge) read a handover's controls by these names (`Controls`). Nothing
here imports pybullet.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Final

from opto_cli.robot.config import RobotConfig

POSE_LIMIT: Final = 3.0
"""m from the robot's base: further is no pose of this arm."""
_P: Final = POSE_LIMIT
_SIDES: Final = ("left", "right")
_ROBOT: Final = RobotConfig()


@dataclass(frozen=True)
class Control:
    """One control of a handover the robot applies."""

    name: str
    unit: str
    low: float
    inclusive: bool
    """Whether `low` itself is allowed."""
    high: float
    default: float
    """What the robot runs when no protocol parameter sets the control."""
    description: str
    word: str
    """What the experimenter sets, in one word (the manual robot's instructions)."""
    sides: tuple[str, str] | None = None
    """A lateral control's sides from the participant's view (below zero, above zero)."""
    since: int = 2
    """The robot protocol version that first carries it (1 and 2 carry the paper's five)."""
    setting: str = ""
    """The protocol `[robot]` setting (a `RobotConfig` field) that is its default, if any:
    a protocol that binds no parameter to it runs it at that setting, as before it was one."""

    def say(self, value: float) -> str:
        """The value to set, in words (`describe` of the manual robot)."""
        if self.sides is None:
            return f"{self.word} {value:g} {self.unit}"
        if value == 0:
            return f"{self.word} 0 {self.unit} (centre)"
        side = self.sides[1] if value > 0 else self.sides[0]
        return f"{self.word} {abs(value):g} {self.unit} to the participant's {side}"

    @property
    def limits(self) -> tuple[float, bool, float]:
        """(lowest, lowest allowed itself?, highest), as `ranges.check_value` takes them."""
        return (self.low, self.inclusive, self.high)


CONTROLS: Final[Mapping[str, Control]] = {
    c.name: c
    for c in (
        Control("v_max", "m/s", 0.01, True, 5.0, 0.4, "cap on the reach's speed", "speed"),
        Control("x", "m", -_P, True, _P, 0.9, "handover position, forward", "distance"),
        # y > 0 is the robot's left: the participant's right
        Control("y", "m", -_P, True, _P, 0.0, "handover position, sideways", "side", _SIDES),
        Control("z", "m", -_P, True, _P, 0.25, "handover position, up", "height"),
        Control("f_min", "N", 0.0, True, 1000.0, 17.0, "pull that releases the object", "grip"),
        Control(
            "release_delay",
            "s",
            0.0,
            True,
            60.0,
            _ROBOT.release_delay,
            "how long the gripper keeps hold once the pull exceeds F_min",
            "hold",
            since=3,
            setting="release_delay",
        ),
        Control(
            "retract_speed",
            "m/s",
            0.01,
            True,
            5.0,
            _ROBOT.move_speed,
            "speed leaving the handover pose after the release",
            "retract",
            since=3,
            setting="move_speed",
        ),
    )
}
"""The simulated Sawyer's controls in wire order (robot protocol 3 can carry them all)."""

NAMES: Final = tuple(CONTROLS)
PAPER: Final = tuple(name for name, c in CONTROLS.items() if c.since <= 2)
"""The paper's five: what robot protocols 1 and 2 carry, what a robot that names no controls
is taken to apply, and handovers.csv's parameter columns where no protocol is at hand."""
_INDEX: Final = {name: i for i, name in enumerate(NAMES)}


def defaults(config: RobotConfig) -> dict[str, float]:
    """The controls whose default is a protocol `[robot]` setting, at `config`'s values."""
    return {c.name: float(getattr(config, c.setting)) for c in CONTROLS.values() if c.setting}


class Controls(Mapping[str, float]):
    """The controls of one handover by control name: frozen, hashable, every control present
    (one not given runs at its default), in `CONTROLS` order."""

    __slots__ = ("_values",)
    _values: tuple[float, ...]

    def __init__(self, values: Mapping[str, float] | None = None, /, **named: float) -> None:
        given = {**(values or {}), **named}
        unknown = [name for name in given if name not in CONTROLS]
        if unknown:
            raise ValueError(f"unknown control {unknown[0]!r}; expected one of: {', '.join(NAMES)}")
        object.__setattr__(
            self,
            "_values",
            tuple(float(given.get(name, c.default)) for name, c in CONTROLS.items()),
        )

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("Controls are read-only")

    def __getitem__(self, name: str) -> float:
        return self._values[_INDEX[name]]

    def __iter__(self) -> Iterator[str]:
        return iter(NAMES)

    def __len__(self) -> int:
        return len(NAMES)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Controls):
            return self._values == other._values
        return super().__eq__(other)

    def __hash__(self) -> int:
        return hash(self._values)

    def __repr__(self) -> str:
        inside = ", ".join(f"{n}={v!r}" for n, v in zip(NAMES, self._values, strict=True))
        return f"Controls({inside})"

    def __reduce__(self) -> tuple[type[Controls], tuple[dict[str, float]]]:
        return (Controls, (dict(self),))

    def replace(self, **changes: float) -> Controls:
        """The same controls with `changes` applied."""
        return Controls({**self, **changes})
