"""The robot's side stopped through ROS, on one ros-sim of this module's on `check_protocol`
(`side`; its bridge started by the first test that needs it): a wrong topic in the arm file is
one message naming it (before any bridge: that bridge is a node of the same name), an e-stop on
/robot/state stops handovers until it is released, and one Ctrl-C stops the bridge and ros-sim
mid-handover (the module's last test: it ends both). What they judge is the topics, the stop and
the exit, not the pace: one ros-sim and one bridge start for the three, not three and two, and
they step at 80 Hz as the checks do (at 120 Hz once: half again the physics and messages)."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

import pytest

from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.types import PersonTiming
from tests.robot.ros.conftest import ROOT, START, Master, Process, Ros, check_protocol
from tests.robot.ros.test_ros import Line, request, trigger

pytestmark = pytest.mark.slow  # every test here runs ROS processes
T = TypeVar("T")


class Side:
    """The module's ros-sim on `check_protocol`, and its bridge once one is asked for. Both
    start with SIGINT's default handler, as a terminal's command does: a shell's background
    job ignores SIGINT, and its children inherit that (a handler is reset at exec)."""

    def __init__(self, ros: Ros) -> None:
        self.ros = ros
        self.stepped = ("--protocol", str(check_protocol(ros.home)))
        self.sim = self._interruptible(lambda: ros.sim(*self.stepped))
        self._bridge: tuple[Process, str] | None = None

    def _interruptible(self, start: Callable[[], T]) -> T:
        ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        if ignored:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            return start()
        finally:
            if ignored:
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    def bridge(self) -> tuple[Process, str]:
        """The bridge on `check_protocol` (started at the first call)."""
        if self._bridge is None:
            self._bridge = self._interruptible(lambda: self.ros.bridge(*self.stepped))
        return self._bridge


@pytest.fixture(scope="module")
def side(ros_master: Master, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Side]:
    shared = Ros(ros_master, tmp_path_factory.mktemp("stops"))
    try:
        yield Side(shared)
    finally:
        shared.close()


def test_a_wrong_topic_in_the_arm_file_is_one_message_naming_it(side: Side, tmp_path: Path) -> None:
    """ros-sim on `check_protocol` (its topics are what the bridge looks for, not its pace)."""
    ros = side.ros
    text = (ROOT / "protocols" / "arms" / "sawyer.toml").read_text(encoding="utf-8")
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(text.replace('"/robot/joint_states"', '"/robot/joint_statez"'))
    done = subprocess.run(
        [str(Path(sys.executable).with_name("opto")), "robot", "ros-bridge", "--arm", str(wrong),
         "--port", "0", "--wait", "1"],
        env=ros.env, capture_output=True, text=True, timeout=START,
    )  # fmt: skip
    out = done.stdout + done.stderr
    assert done.returncode == 2, out
    assert "Traceback" not in out
    assert out.count("Error:") == 1
    assert "joints.states = '/robot/joint_statez': no topic of that name" in out
    assert "follow_joint_trajectory" not in out.split("Error:")[1].split("\n")[0]  # only it


def test_an_estop_on_the_robot_state_topic_stops_handovers_until_released(
    side: Side,
) -> None:
    """The robot's side on `check_protocol`: what is judged is the stop and the handover that
    runs once it is released, not its timing."""
    ros = side.ros
    trigger(ros, "/opto_sim/estop")  # before the bridge: it hears the stop with the first state
    _, url = side.bridge()
    robot = RemoteRobot(parse_address(url))
    with robot:
        stopped = robot.handover_request(request("P9/S1/estop/1"))
        assert stopped.failure == "estop", stopped
        assert "/robot/state" in stopped.detail, stopped
        assert robot.handover_request(request("P9/S1/estop/2")).failure == "estop"
        trigger(ros, "/opto_sim/release_estop")
        deadline = time.monotonic() + START
        for k in itertools.count(1):  # until the released state reaches the bridge
            result = robot.handover_request(request(f"P9/S1/released/{k}"))
            if result.failure != "estop" or time.monotonic() > deadline:
                break
    assert result.success, result


def test_one_ctrl_c_stops_the_bridge_and_ros_sim_mid_handover(side: Side) -> None:
    """A terminal's Ctrl-C (SIGINT to each process group) while a slow reach is under way: the
    bridge first cancels the reach (its trajectory goal preempted, as a client's cancel does:
    the arm is not left moving with nobody serving it) and answers the handover `cancelled`;
    the bridge, then ros-sim, each print "Stopped." and exit 0 as `opto robot serve` does,
    within 2 s (asserted under 5 s on a loaded machine), without a traceback. Both on
    `check_protocol`: the pick and the move before the reach are brisk. The module's last test."""
    sim = side.sim  # both started with SIGINT's default handler (`Side`)
    bridge, url = side.bridge()
    line = Line(url)
    line.send({"id": 1, "type": "hello", "protocol": 2, "client": "test"})
    assert line.read()["protocol"] == 2
    slow = {"v_max": 0.01, "x": 0.9, "y": 0.0, "z": 0.25, "f_min": 15.0}  # a minute's reach
    line.send(
        {"id": 2, "type": "handover", "key": "P9/S1/ctrl-c/1", "params": slow,
         "person": vars(PersonTiming()), "seed": 1}
    )  # fmt: skip
    while (reply := line.read()).get("activity") != "reach":
        assert reply["type"] == "progress", reply  # the handover ended before its reach
    took: dict[str, float] = {}
    begun = time.monotonic()
    os.killpg(bridge.proc.pid, signal.SIGINT)
    while (reply := line.read()).get("type") == "progress":
        pass
    assert reply["id"] == 2 and reply["result"]["outcome"] == "cancelled", reply
    assert reply["result"]["detail"] == "cancelled during reach", reply
    for name, process in (("bridge", bridge), ("ros-sim", sim)):
        if process is sim:
            os.killpg(sim.proc.pid, signal.SIGINT)
        code = process.proc.wait(30)
        took[name] = time.monotonic() - begun
        process.wait_for(r"Stopped", 10)  # its last lines read
        out = process.output()
        assert code == 0, (name, out)
        assert "Traceback" not in out, (name, out)
        assert "Stopped." in out, (name, out)
    print(f"exit after SIGINT: {took}")
    assert max(took.values()) < 5.0, took
