"""Sessions through a ros-sim and bridge of this module's (`conftest.rig`) on `check_protocol`:
brisk and stepped at 80 Hz, a third of the physics and messages of the paper's 240 Hz for each
second of the robot's clock, which is most of these tests' CPU. The Sawyer arm's `robot check`
runs here, as test_ros.py's checks of the other arms run at 80 Hz (its release within 0.05 s of
release_delay since ros-sim's lockstep holds under load). The sessions time no release
(test_ros_controls does, at 80 Hz too); what they judge holds at either step: a session paused
by an e-stop on /robot/state and resumed once it is released (the pause at the first stop, its records, the
resumed session's end), and `opto run --simulated` of protocols/objects.toml made brisk
(`test_ros_controls.brisk_short`), each row's object recorded and measured as asked while
ros-sim holds each box's mass. The objects session leaves ros-sim holding the glass again only
at the next handover without an object: it is this module's last test."""

from __future__ import annotations

import re
import struct
import time
import xmlrpc.client
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Any

import pytest

from opto_cli.cli import app
from opto_cli.robot.ros.sim_node import STATUS_LIST_TIMEOUT
from opto_cli.vocab import EVENTS_TABLE, HANDOVERS
from tests.robot.ros.conftest import RATE, START, Master, Rig, Ros, check_protocol, rig_on
from tests.robot.ros.test_ros import (
    Subscription,
    brief_protocol,
    measured_as_asked,
    rows,
    runner,
    session_through,
    trigger,
    when_rows,
)
from tests.robot.ros.test_ros_controls import brisk_short, opto_run

pytestmark = pytest.mark.slow  # every test here runs ROS processes


@pytest.fixture(scope="module")
def rig(ros_master: Master, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """This module's ros-sim and bridge (`conftest.rig`) on `check_protocol`."""
    yield from rig_on(ros_master, tmp_path_factory.mktemp("check-rig"), check_protocol)


CLOCK_MD5 = "a9c97c1d230cfc112e270351a944ee47"  # rosgraph_msgs/Clock, as genpy sums it


def clock_stamps(ros: Ros) -> Generator[float, None, None]:
    """ros-sim's /clock subscribed from this process (`test_ros.Subscription`): each message's
    stamp (s) as it comes."""
    clock = Subscription(ros, "/clock", "rosgraph_msgs/Clock", CLOCK_MD5)
    try:
        for data in clock.messages():
            secs, nsecs = struct.unpack("<2I", data)
            yield secs + nsecs / 1e9
    finally:
        clock.close()


def test_an_idle_ros_sim_runs_its_clock_at_real_time_at_most(shared: Rig) -> None:
    """Nothing goes on before the first handover (no goal, nothing held, the person at rest):
    ros-sim's clock runs at real time at most (`sim_arm.IDLE_RATE`), not at the rig's --rate
    20 (flat out on a busy machine), so that an idle ros-sim is no busy core. The module's
    first test: the rig as it started."""
    stamps = clock_stamps(shared.ros)
    try:
        first, began = next(stamps), time.monotonic()
        while (took := time.monotonic() - began) < 2.0:
            last = next(stamps)
    finally:
        stamps.close()
    assert first < last <= first + 1.25 * took + 0.25, (first, last, took)


def test_ros_sim_lists_a_finished_goal_for_5_s_of_real_time(shared: Rig) -> None:
    """Each of ros-sim's action servers keeps a finished goal in its status list 5 s of real
    time, its `rate` times that on the ROS clock it runs: at actionlib's 5 s of /clock (a
    quarter second here) a bridge that read the statuses late took its goal for lost and logged
    "Got a result when we were already in the DONE state" over the Sawyer's check."""
    master: Any = xmlrpc.client.ServerProxy(shared.ros.uri)
    action = "/robot/limb/right/follow_joint_trajectory"  # the Sawyer's (its gripper: intera_io)
    code, status, value = master.getParam("/opto_test", f"{action}/status_list_timeout")
    assert code == 1, status
    assert value == STATUS_LIST_TIMEOUT * RATE


def test_the_sawyer_arm_passes_the_check(shared: Rig, tmp_path: Path) -> None:
    """The check on the Sawyer arm file (ros-sim's and the bridge's default) at 80 Hz, as
    test_ros.py's other arms: its protocol is the rig's (`check_protocol`). Neither the bridge
    nor ros-sim writes an error or warning line over it, nor at their start."""
    brisk = str(check_protocol(tmp_path))
    heard = {p: len(p.output().splitlines()) for p in (shared.bridge, shared.sim)}  # before
    checked = runner.invoke(app, ["robot", "check", shared.url, "--yes", "--protocol", brisk])
    assert checked.exit_code == 0, checked.output
    assert re.search(r"All \d+ checks passed", checked.output), checked.output
    for process, before in heard.items():  # a healthy run says nothing wrong
        lines = process.output().splitlines()
        up = next(i for i, line in enumerate(lines) if "Ctrl-C stops" in line)  # its start-up
        said = [line for line in lines[: up + 1] + lines[before:] if TROUBLE.search(line)]
        assert not said, "\n".join(said)


TROUBLE = re.compile(r"\[(ERROR|WARN|FATAL)\]|Warning|Traceback|rror:", re.IGNORECASE)


def test_an_estop_on_the_robot_state_topic_pauses_the_session(
    shared: Rig, ros: Ros, tmp_path: Path
) -> None:
    """A session of `brief_protocol`: what is judged is the pause at the first e-stop, the
    records of it and the resumed session's end."""
    short = brief_protocol(tmp_path)
    url = shared.url
    data = tmp_path / "data"
    session = data / "P1" / "S1"
    stopper = when_rows(session, 2, lambda: trigger(ros, "/opto_sim/estop"))
    outcome = session_through(short, data, url)
    stopper.join(START)
    assert outcome.status == "paused", outcome.message
    assert "safety stop: estop" in outcome.message and "/robot/state" in outcome.message
    stops = [r for r in rows(session, HANDOVERS) if r["failure"] == "estop"]
    assert len(stops) == 1  # the session stopped at the first
    pause = rows(session, EVENTS_TABLE)[-1]
    assert pause["event"] == "pause" and "estop" in pause["detail"]

    trigger(ros, "/opto_sim/release_estop")
    time.sleep(1.0)  # the released state reaches the bridge (5 Hz on the robot's clock)
    done = session_through(short, data, url, resume=True, clear=True)
    assert done.status == "complete", done.message


def test_objects_through_the_bridge_record_the_object_and_ros_sim_holds_its_mass(
    shared: Rig, tmp_path: Path
) -> None:
    protocol = brisk_short(
        tmp_path, "objects.toml", ["v_max"], "v_max", {"v_max": ("0.3", "0.5", "0.4")}
    )
    data = tmp_path / "data"
    code, out = opto_run(protocol, data, "P02", shared.url)  # P02: the heavy box first
    assert code == 0, out
    handovers = rows(data / "P02" / "S1", HANDOVERS)
    objects = [r["object"] for r in handovers]
    assert objects[0] == "heavy" and objects[-1] == "light", objects
    assert objects == sorted(objects), objects  # one block each, heavy first
    for r in handovers:
        measured_as_asked(r)
    said = shared.sim.output()
    heavy = said.index("the object heavy at the pick-up place: 1.2 kg, 0.07 x 0.07 x 0.16 m")
    light = said.index("the object light at the pick-up place: 0.2 kg, 0.06 x 0.06 x 0.12 m")
    assert heavy < light
