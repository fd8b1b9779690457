"""The bridge's seven controls through ROS, on one ros-sim and bridge (`conftest.rig`, its robot
brisk): `opto run --simulated` of protocols/seven-parameters.toml made brisk (`brisk_short`: the
few parameters that show the point, narrow ranges, no practice, one evaluation trial, the brisk
person), one session; and a protocol that asks more of a control than the arm gives is refused
before it starts, naming it. The rig is on `check_protocol`, stepped at 80 Hz as the arms'
`robot check`s that time each release: the release within 0.05 s of release_delay holds at that
step (a force sample is 0.025 s; ros-sim's lockstep holds under load), and the session's ten
handovers cost a third of the paper's 240 Hz physics and messages. protocols/objects.toml's
session is in test_ros_coarse.py."""

from __future__ import annotations

import itertools
import json
import re
from collections import defaultdict
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import pytest

from opto_cli.cli import app
from opto_cli.protocol import load_protocol
from opto_cli.robot.conformance import RELEASE_TOLERANCE
from opto_cli.vocab import ACTIVITIES, HANDOVERS
from tests.robot.ros.conftest import ROOT, Master, Rig, check_protocol, rig_on
from tests.robot.ros.test_ros import Line, measured_as_asked, rows, runner

pytestmark = pytest.mark.slow  # every test here runs ROS processes


@pytest.fixture(scope="module")
def rig(ros_master: Master, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """This module's ros-sim and bridge (`conftest.rig`) on `check_protocol`: the robot's own
    moves brisk (0.8 m/s outside the reach), stepped at 80 Hz. What these tests judge is the
    reach, the hold and the retract."""
    yield from rig_on(ros_master, tmp_path_factory.mktemp("check-rig"), check_protocol)


BRISK_PERSON = "reaction_time = 0.2\nreach_speed = 1.0\ncarry_speed = 0.8\nrest_time = 0.1\n"


def _narrowed(text: str, name: str, low: str, high: str, practice: str) -> str:
    head = f"[parameters.{name}]\n"
    at = text.index(head)
    end = text.index("\n[", at + len(head))
    block = re.sub(r'\nmin = "[^"]*"', f'\nmin = "{low}"', text[at:end])
    block = re.sub(r'\nmax = "[^"]*"', f'\nmax = "{high}"', block)
    block = re.sub(r'\npractice = "[^"]*"', f'\npractice = "{practice}"', block)
    return text[:at] + block + text[end:]


def brisk_short(
    folder: Path,
    shipped: str,
    order: list[str],
    trial: str,
    ranges: dict[str, tuple[str, str, str]],
) -> Path:
    """A shipped protocol tuning `order` only (no group), each over `ranges` (min, max,
    practice), without practice handovers, one evaluation trial of `trial` a step away, and
    the brisk person of `conftest.brisk_protocol`: ten handovers instead of a hundred."""
    text = (ROOT / "protocols" / shipped).read_text(encoding="utf-8")
    text = text.replace("before = 5\nafter = 5", "before = 0\nafter = 0", 1)
    text = re.sub(r'\norder = \["v_max", [^\]]*\]', "\norder = " + json.dumps(order), text, count=1)
    text = re.sub(r"\n\[oa\.groups\.position\]\n.*?\n\n", "\n\n", text, count=1, flags=re.S)
    one = f'trials = [\n  {{ parameter = "{trial}", steps = "1" }},\n]'
    text = re.sub(r"trials = \[.*?\n\]", one, text, count=1, flags=re.S)
    for name, (low, high, practice) in ranges.items():
        text = _narrowed(text, name, low, high, practice)
    text = text.replace("reaction_time = 0.6\n", BRISK_PERSON, 1)
    assert "before = 0" in text and BRISK_PERSON in text and "\n[oa.groups" not in text
    path = folder / f"brisk-{shipped}"
    path.write_text(text, encoding="utf-8")
    load_protocol(path)  # it validates
    return path


def opto_run(protocol: Path, data: Path, participant: str, url: str) -> tuple[int, str]:
    args = ["run", "--participant", participant, "--data", str(data), "--simulated"]
    args += ["--seed", "3", "--protocol", str(protocol), "--robot", url]
    done = runner.invoke(app, args, env={"COLUMNS": "120"})
    return done.exit_code, done.output


def robot_intervals(session: Path, activity: str) -> dict[int, float]:
    """Each handover's robot `activity`: how long it took (activities.csv)."""
    return {
        int(a["handover"]): float(a["end"]) - float(a["start"])
        for a in rows(session, ACTIVITIES)
        if a["agent"] == "robot" and a["activity"] == activity
    }


def test_the_hello_lists_seven_controls_and_a_wider_protocol_is_refused_naming_one(
    shared: Rig, tmp_path: Path
) -> None:
    line = Line(shared.url)
    line.send({"id": 1, "type": "hello", "protocol": 3, "client": "test"})
    hello = line.read()
    listed = {c["name"]: (c["unit"], c["range"]) for c in hello["controls"]}
    assert list(listed) == ["v_max", "x", "y", "z", "f_min", "release_delay", "retract_speed"]
    assert listed["release_delay"] == ("s", [0.0, 60.0])
    assert listed["retract_speed"] == ("m/s", [0.01, 1.0])  # the arm file's limits.tool_speed
    assert listed["v_max"] == ("m/s", [0.01, 1.0])
    assert hello["echo"] == list(listed)

    text = (ROOT / "protocols" / "seven-parameters.toml").read_text(encoding="utf-8")
    wide = tmp_path / "wide.toml"
    wide.write_text(_narrowed(text, "retract_speed", "0.1", "1.5", "0.4"), encoding="utf-8")
    code, out = opto_run(wide, tmp_path / "data", "P01", shared.url)
    assert code == 2, out
    assert "retract_speed: the robot's range [0.01, 1] lacks part of the protocol's [0.1, 1.5]" in (
        " ".join(out.split())
    ), out
    assert not (tmp_path / "data" / "P01").exists()  # refused before the session started


def test_seven_parameters_through_the_bridge_applies_and_measures_both_controls(
    shared: Rig, tmp_path: Path
) -> None:
    """release_delay: each robot `release` lasts the hold asked (timed by the bridge on the
    force samples' stamps, ended by the gripper's word); retract_speed: the retract is shorter
    at each faster speed, and its peak (the joint states) never above it, else the bridge
    would have stopped the session (controller_fault)."""
    protocol = brisk_short(
        tmp_path,
        "seven-parameters.toml",
        ["release_delay", "retract_speed"],
        "retract_speed",
        {"release_delay": ("0.2", "0.4", "0.3"), "retract_speed": ("0.3", "0.5", "0.4")},
    )
    data = tmp_path / "data"
    code, out = opto_run(protocol, data, "P01", shared.url)
    assert code == 0, out
    session = data / "P01" / "S1"
    runs = json.loads((session / "session.json").read_text(encoding="utf-8"))["runs"]
    assert [c["name"] for c in runs[-1]["controls"]][-2:] == ["release_delay", "retract_speed"]
    handovers = rows(session, HANDOVERS)
    assert len(handovers) >= 8
    released = robot_intervals(session, "release")
    retracts: dict[Decimal, list[float]] = defaultdict(list)
    for r in handovers:
        measured_as_asked(r)
        n = int(r["handover"])
        held = released[n] - float(r["release_delay"])
        assert abs(held) <= RELEASE_TOLERANCE, (r, released[n])
        retracts[Decimal(r["retract_speed"])].append(robot_intervals(session, "retract")[n])
    assert len({r["release_delay"] for r in handovers}) >= 2  # the hold was tuned
    speeds = sorted(retracts)
    assert len(speeds) >= 2, retracts
    for slow, fast in itertools.pairwise(speeds):
        assert max(retracts[fast]) < min(retracts[slow]), retracts
