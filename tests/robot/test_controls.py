"""The simulated Sawyer's controls table and one handover's `Controls`."""

from __future__ import annotations

import pickle

import pytest

from opto_cli.robot import ranges
from opto_cli.robot.config import RobotConfig
from opto_cli.robot.controls import CONTROLS, NAMES, PAPER, Controls, defaults
from opto_cli.robot.manual import describe
from opto_cli.vocab import PARAMETERS


def test_the_table_is_the_one_list_of_the_controls() -> None:
    assert PAPER == PARAMETERS == ("v_max", "x", "y", "z", "f_min")
    assert (*PAPER, "release_delay", "retract_speed") == NAMES
    assert all(CONTROLS[n].since == 2 for n in PAPER)
    assert all(CONTROLS[n].since == 3 for n in NAMES if n not in PAPER)
    assert {n: c.limits for n, c in CONTROLS.items()} == ranges.PARAMETER_LIMITS
    for control in CONTROLS.values():
        assert control.unit and control.description and control.word
        ranges.check_value(control.name, control.default, control.limits)


def test_controls_are_a_frozen_hashable_mapping_with_defaults() -> None:
    c = Controls(v_max=0.6, f_min=15)
    assert list(c) == list(NAMES) and len(c) == 7
    assert dict(c) == {
        "v_max": 0.6,
        "x": 0.9,
        "y": 0.0,
        "z": 0.25,
        "f_min": 15.0,
        "release_delay": 0.3,
        "retract_speed": 0.4,
    }
    assert c == Controls({"v_max": 0.6, "f_min": 15.0}) == dict(c)
    assert hash(c) == hash(Controls(dict(c))) and len({c, Controls(dict(c))}) == 1
    assert c.replace(x=1.0)["x"] == 1.0 and c["x"] == 0.9
    assert pickle.loads(pickle.dumps(c)) == c
    with pytest.raises(AttributeError):
        c._values = ()  # type: ignore[misc]
    with pytest.raises(KeyError):
        c["hold"]
    with pytest.raises(ValueError, match="unknown control 'hold'"):
        Controls(hold=1.0)


def test_the_manual_instructions_come_from_the_table() -> None:
    assert describe(Controls()) == (
        "Set the robot: speed 0.4 m/s · distance 0.9 m · side 0 m (centre) · height 0.25 m · "
        "grip 17 N"
    )
    assert "side 0.1 m to the participant's right" in describe(Controls(y=0.1))


def test_the_new_controls_default_to_the_robot_settings_they_replace() -> None:
    robot = RobotConfig()
    assert CONTROLS["release_delay"].default == robot.release_delay
    assert CONTROLS["retract_speed"].default == robot.move_speed
    assert defaults(RobotConfig(release_delay=0.7, move_speed=0.25)) == {
        "release_delay": 0.7,
        "retract_speed": 0.25,
    }
    assert CONTROLS["release_delay"].say(0.5) == "hold 0.5 s"
