"""The experimenter's console (`commands.console.RichDisplay`): what its lines say."""

from __future__ import annotations

import pytest
from rich.console import Console

from opto_cli.commands.console import RichDisplay
from opto_cli.session.display import SessionStart
from opto_cli.session.runner import robot_words


def _start(**robot: str) -> str:
    console = Console(record=True, width=120, color_system=None)
    start = SessionStart("0.1.0", "P07", "S1", False, "handover", "keyboard", 7, **robot)
    RichDisplay(console).start(start)
    return console.export_text().splitlines()[1]


@pytest.mark.parametrize(
    ("said", "line"),
    [
        (
            {"backend": "simulated", "robot": "Sawyer (simulated, pybullet)"},
            "Robot: Sawyer (simulated, pybullet), headless (--view window shows it).",
        ),
        (
            {"backend": "manual", "robot": "manual (set and reported by the experimenter)"},
            "Robot: manual (set and reported by the experimenter).",
        ),
        (
            {"backend": "tcp", "robot": "UR5e lab arm", "address": "tcp://10.0.0.2:7700"},
            "Robot: UR5e lab arm via tcp://10.0.0.2:7700.",
        ),
    ],
)
def test_the_start_names_the_robot_and_speaks_of_a_window_only_for_the_simulation(
    said: dict[str, str], line: str
) -> None:
    """A manual or remote robot was announced as "Headless: the robot runs without a window"
    and never named (issue 31.2)."""
    assert _start(robot=robot_words(said), backend=said["backend"]) == line
