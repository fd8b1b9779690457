"""The experimenter's console (`commands.console.RichDisplay`): what its lines say."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pexpect
import pytest
from rich.console import Console

from opto_cli.commands.console import RichDisplay
from opto_cli.session.display import SessionStart
from opto_cli.session.runner import robot_words
from tests.brisk import brisk_protocol
from tests.test_session_e2e import ENV, OPTO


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


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
GLYPHS = re.compile(r"^[━╸╺─]+$")


def _words(text: str) -> list[str]:
    """The words a screen shows, in order: numbers as `#` (durations, times), the progress
    bar's and the rules' glyphs left out."""
    found = []
    for word in ANSI.sub("", text).replace("\r", "").split():
        word = re.sub(r"[━╸╺─]+", "", word)  # a rule or bar glued to a word
        if word and not GLYPHS.match(word):
            found.append(re.sub(r"\d+(\.\d+)?", "#", word))
    return found


@pytest.mark.slow
@pytest.mark.parametrize("width", [60, 80, 100])
def test_at_a_terminal_every_line_wraps_between_words(width: int, tmp_path: Path) -> None:
    """At a terminal of any width a line breaks only between words (the pause hint, the
    read-aloud texts, the choice line, the header): the words on the screen are the words of
    the same session written into a pipe, where each line stays whole. (Its handovers run at
    a coarser physics step and a faster pull, `tests.brisk`: not what is judged.)"""
    answers = tmp_path / "answers.txt"
    answers.write_text("1\n2\np\n", encoding="utf-8")
    args = ["run", "--participant", "W1", "--choices", str(answers), "--seed", "4"]
    args += ["-p", str(brisk_protocol(tmp_path))]
    env = {**ENV, "TERM": "xterm", "NO_COLOR": "1", "COLUMNS": str(width)}
    piped = subprocess.run(
        [OPTO, *args, "--data", str(tmp_path / "piped")], env=env, capture_output=True, text=True
    )
    assert piped.returncode == 3, piped.stdout + piped.stderr
    assert max(len(line) for line in piped.stdout.splitlines()) > width  # lines to wrap
    child = pexpect.spawn(
        OPTO,
        [*args, "--data", str(tmp_path / "shown")],
        env=env,
        encoding="utf-8",
        timeout=120,
        dimensions=(50, width),
    )
    child.expect(pexpect.EOF)
    screen = ANSI.sub("", child.before).replace("\r", "")
    lines = screen.splitlines()
    resume = lines.index(next(line for line in lines if line.startswith("To continue"))) + 1
    assert re.fullmatch(
        r"  \S*opto run --participant W1 --data \S+ --protocol \S+ --resume", lines[resume]
    )
    long = [line for line in lines if len(line) > width and len(line.split()) > 1]
    assert long in ([], [lines[resume]]), screen  # the command to copy stands whole
    piped_words = _words(piped.stdout.replace(str(tmp_path / "piped"), "DATA"))
    screen_words = _words(screen.replace(str(tmp_path / "shown"), "DATA"))
    paused = piped_words.index("paused")  # then the hint, laid out for the terminal:
    assert screen_words[:paused] == piped_words[:paused]
    assert sorted(w.strip("():") for w in screen_words[paused:]) == sorted(
        w.strip("():") for w in piped_words[paused:]
    )
