"""A Robotiq 2F gripper's registers, as ros-industrial/robotiq's ROS 1 driver takes and reports
them (`Robotiq2FGripper_robot_output`, `Robotiq2FGripper_robot_input`), from the arm file's
metres, newtons and metres per second: no ROS here, so the mapping is tested on its own.

Position 0 is the fingers open by the stroke (0.085 m on a 2F-85, 0.14 on a 2F-140), 255 closed;
speed and force span the 2F-85's ranges. `gOBJ` says how a motion ended: still moving, stopped on
something while opening or closing, or at the asked position (closing: nothing between the
fingers).
"""

from __future__ import annotations

SPEED = (0.02, 0.15)  # m/s at rSP 0 and 255
FORCE = (20.0, 235.0)  # N at rFR 0 and 255
MOVING, CONTACT_OPENING, CONTACT_CLOSING, AT_POSITION = 0, 1, 2, 3  # gOBJ


def _register(value: float) -> int:
    return max(0, min(255, round(value)))


def position(width: float, stroke: float) -> int:
    """rPR / gPO for a finger opening of `width` m."""
    return _register(255 * (1 - width / stroke))


def width(register: int, stroke: float) -> float:
    """The finger opening, m, of a position register."""
    return stroke * (1 - register / 255)


def scaled(value: float, span: tuple[float, float]) -> int:
    low, high = span
    return _register(255 * (value - low) / (high - low))


def command(target: float, speed: float, force: float, stroke: float) -> dict[str, int]:
    """The output registers that send the fingers to `target` m: activated, go to (no
    automatic release), at `speed` m/s with `force` N."""
    return {
        "rACT": 1,
        "rGTO": 1,
        "rATR": 0,
        "rPR": position(target, stroke),
        "rSP": scaled(speed, SPEED),
        "rFR": scaled(force, FORCE),
    }
