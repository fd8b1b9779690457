"""The ROS path run for real: a ROS 1 master, `opto robot ros-sim` (the simulated Sawyer as a
ROS robot behind Intera's names) and `opto robot ros-bridge` in between, driven by a session."""

from __future__ import annotations

import csv
import json
import re
import signal
import socket
import struct
import threading
import time
import xmlrpc.client
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot import conformance
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.types import Controls, HandoverRequest, PersonTiming
from opto_cli.session import Outcome, run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.vocab import ACTIVITIES, CHOICES, EVENTS_TABLE, HANDOVERS
from tests.robot.ros.conftest import (
    ROOT,
    START,
    Master,
    Ros,
    brisk_person,
    check_protocol,
    need_ros,
)
from tests.robot.test_remote import short_protocol_text

pytestmark = pytest.mark.slow  # every test here runs ROS processes
runner = CliRunner()
SEED = 3


def rows(session: Path, name: str) -> list[dict[str, str]]:
    path = session / name
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def brief_protocol(folder: Path) -> Protocol:
    """conftest's `short` protocol with the speed tuned over 0.4-0.8 m/s, not 0.1-0.8: six
    handovers a session, not ten, and none of the slowest (a reach at 0.1 m/s is the longest
    handover). For the sessions that pause and resume: what they judge is the pause, the resume
    and the records, not the walk."""
    text = brisk_person(short_protocol_text())
    speed = text.index("[parameters.v_max]\n")
    block = text[speed : text.index("\n[", speed + 1)]
    brief = block.replace('min = "0.1"', 'min = "0.4"', 1)
    assert 'min = "0.4"' in brief and 'max = "0.8"' in brief and 'practice = "0.4"' in brief
    path = folder / "brief.toml"
    path.write_text(text.replace(block, brief, 1), encoding="utf-8")
    return load_protocol(path)


def session_through(
    short: Protocol, data: Path, url: str, resume: bool = False, clear: bool = False
) -> Outcome:
    who = participant.draw(short, SEED)
    return run_session(
        short,
        data,
        "P1",
        lambda skip: SimulatedAnswers(who),
        seed=SEED,
        robot_factory=lambda config, gui=False: RemoteRobot(parse_address(url)),
        resume=resume,
        robot_clear=clear,
    )


def measured_as_asked(row: dict[str, str]) -> None:
    """A successful handover's peak speed (from the joint states) and release force (from the
    wrist force) against what was asked."""
    assert row["success"] == "true", row
    v_max, peak = Decimal(row["v_max"]), Decimal(row["peak_speed"])
    assert abs(peak - v_max) <= Decimal("0.15") * v_max, row
    f_min, force = Decimal(row["f_min"]), Decimal(row["release_force"])
    assert abs(force - f_min) <= 2, row


def when_rows(session: Path, count: int, then: Any) -> threading.Thread:
    """Call `then()` once the session has recorded `count` handovers."""

    def watch() -> None:
        deadline = time.monotonic() + 10 * START
        while len(rows(session, HANDOVERS)) < count and time.monotonic() < deadline:
            time.sleep(0.05)
        then()

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def request(key: str, v_max: str = "0.4") -> HandoverRequest:
    params = Controls(v_max=float(v_max), x=0.9, y=0.0, z=0.25, f_min=15.0)
    return HandoverRequest(params, PersonTiming(), 1, key)


class Line:
    """A raw robot-protocol connection: one JSON object a line each way."""

    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("tcp://").split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=START)
        self.file = self.sock.makefile("rb")

    def send(self, message: dict[str, Any]) -> None:
        self.sock.sendall(json.dumps(message).encode() + b"\n")

    def read(self) -> dict[str, Any]:
        line = self.file.readline()
        assert line, "the server closed the connection"
        message: dict[str, Any] = json.loads(line)
        return message


TRIGGER_MD5 = "937c9679a518e3a18d831e57125ea522"  # std_srvs/Trigger, as genpy sums it


def _exactly(sock: socket.socket, size: int) -> bytes:
    data = b""
    while len(data) < size:
        chunk = sock.recv(size - len(data))
        assert chunk, f"the service closed the connection after {data!r}"
        data += chunk
    return data


def _sized(sock: socket.socket) -> bytes:
    (size,) = struct.unpack("<I", _exactly(sock, 4))
    return _exactly(sock, size)


def trigger(ros: Ros, service: str) -> None:
    """Call ros-sim's std_srvs/Trigger `service` as `rosservice call` does (`Ros.call`), over
    TCPROS from this process: the master names where it listens; a connection header, the empty
    request, the reply's OK byte. A `rosservice` process is a CPU second to start, and ros-sim
    steps on at `--rate` while it does."""
    master: Any = xmlrpc.client.ServerProxy(ros.uri)
    code, status, address = master.lookupService("/opto_test", service)
    assert code == 1, status
    host, port = address.removeprefix("rosrpc://").rstrip("/").split(":")
    fields = ["callerid=/opto_test", f"service={service}", f"md5sum={TRIGGER_MD5}"]
    header = b"".join(struct.pack("<I", len(f)) + f.encode() for f in fields)
    with socket.create_connection((host, int(port)), timeout=START) as sock:
        sock.sendall(struct.pack("<I", len(header)) + header)
        reply = _sized(sock)
        assert b"error=" not in reply, reply
        sock.sendall(struct.pack("<I", 0))  # the request: Trigger's has no fields
        ok = _exactly(sock, 1)
        response = _sized(sock)
    assert ok == b"\x01", response  # else the service's error message


class Subscription:
    """`topic` of ros-sim's subscribed over TCPROS from this process, as `trigger` calls a
    service: ros-sim's node names where it publishes; a connection header, then each message's
    bytes as it comes (`messages`). (A rospy node is genpy's messages in the test process, and
    a process of its own a CPU second to start.)"""

    def __init__(self, ros: Ros, topic: str, kind: str, md5: str) -> None:
        master: Any = xmlrpc.client.ServerProxy(ros.uri)
        code, status, api = master.lookupNode("/opto_test", "/opto_ros_sim")
        assert code == 1, status
        node: Any = xmlrpc.client.ServerProxy(api)
        code, status, protocol = node.requestTopic("/opto_test", topic, [["TCPROS"]])
        assert code == 1, status
        _, host, port = protocol
        fields = [
            "callerid=/opto_test",
            f"topic={topic}",
            f"md5sum={md5}",
            f"type={kind}",
            "tcp_nodelay=1",
        ]
        header = b"".join(struct.pack("<I", len(f)) + f.encode() for f in fields)
        self.sock = socket.create_connection((host, int(port)), timeout=START)
        try:
            self.sock.sendall(struct.pack("<I", len(header)) + header)
            reply = _sized(self.sock)
        except BaseException:
            self.sock.close()
            raise
        assert b"error=" not in reply, reply

    def messages(self) -> Iterator[bytes]:
        while True:
            yield _sized(self.sock)

    def close(self) -> None:
        self.sock.close()


ARM_SEQUENCE = 2
"""Handovers in a row on one connection in the `robot check` of an arm file here (then two
after a reconnect, as ever), not `conformance.SEQUENCE`'s 12: `passes_the_check`."""


def passes_the_check(url: str, protocol: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """`opto robot check` of the bridge at `url` on `protocol` passes every check, its
    `sequence` with ARM_SEQUENCE handovers in a row on one connection. That check judges the
    bridge's robot server (opto_cli/robot/server.py, the same whatever the arm file), which
    the Sawyer's full check (test_ros_coarse) and test_conformance judge at 12; what is the arm
    file's (its interfaces, kinematics, frame and gripper; the reach at V_max, the pull, the
    release) is judged in the corners, grid, measured and cancel checks, two dozen handovers
    on one arm. Ten handovers fewer a check: a third of its robot's clock, ros-sim's physics
    and messages and the bridge's reading of them."""
    monkeypatch.setattr(conformance, "SEQUENCE", ARM_SEQUENCE)
    checked = runner.invoke(app, ["robot", "check", url, "--yes", "--protocol", protocol])
    assert checked.exit_code == 0, checked.output
    assert re.search(r"All \d+ checks passed", checked.output), checked.output
    assert re.search(rf"sequence +pass +{ARM_SEQUENCE} handovers in a row", checked.output)


def test_a_ros_control_arm_passes_the_check(
    ros: Ros, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The generic arm file's interfaces (a GripperCommand action, a WrenchStamped, a Bool
    e-stop, the URDF from /robot_description) against ros-sim serving the same names."""
    text = (ROOT / "protocols" / "arms" / "ros_control.toml").read_text(encoding="utf-8")
    text = text.replace('tool_link = "tool0"', 'tool_link = "right_hand"')
    text = text.replace("rest = []", "rest = [0.00, -1.18, 0.00, 2.18, 0.00, 0.57, 3.3161]")
    arm = tmp_path / "generic.toml"
    arm.write_text(text, encoding="utf-8")
    stepped = str(check_protocol(tmp_path))  # what the check judges holds at 80 Hz
    ros.sim("--arm", str(arm), "--protocol", stepped)
    _, url = ros.bridge("--arm", str(arm), "--protocol", stepped)
    assert not list(ros.tmp.glob("opto-ros-*.urdf"))  # its copy of the description: loaded, gone
    passes_the_check(url, stepped, monkeypatch)


def test_a_panda_passes_the_check_through_the_bridge(
    ros: Ros, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """protocols/arms/panda.toml as shipped: ros-sim simulates pybullet's Panda and puts its
    URDF (package:// meshes, finger joints) on /robot_description; the bridge plans on it, in
    the study's frame the file places 0.45 m nearer the person, and grips through
    franka_gripper's grasp (its `success`, never `stalled`) and move actions."""
    arm = str(ROOT / "protocols" / "arms" / "panda.toml")
    stepped = str(check_protocol(tmp_path))  # what the check judges holds at 80 Hz
    ros.sim("--arm", arm, "--protocol", stepped)
    _, url = ros.bridge("--arm", arm, "--protocol", stepped)
    passes_the_check(url, stepped, monkeypatch)


def test_a_ur5e_with_a_robotiq_passes_the_check_through_the_bridge(
    ros: Ros, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """protocols/arms/ur5e.toml as shipped: ros-sim simulates airo-models' UR5e (a URDF from the
    package registry) 0.25 m nearer the person, its 2F-85 driven through the Robotiq driver's
    registers (`robotiq_2f`), the URDF from /robot_description."""
    arm = str(ROOT / "protocols" / "arms" / "ur5e.toml")
    stepped = str(check_protocol(tmp_path))  # what the check judges holds at 80 Hz
    ros.sim("--arm", arm, "--protocol", stepped)
    _, url = ros.bridge("--arm", arm, "--protocol", stepped)
    passes_the_check(url, stepped, monkeypatch)


class Restarted(Master):
    """A stopped master started again as it was, on its port (its address unchanged)."""

    def __init__(self, old: Master, home: Path) -> None:
        self.port, self.uri, self.env = old.port, old.uri, old.env
        self.start(home, lean=old.rosout is not None, name="again-")


def test_a_session_survives_the_robot_dying_and_the_bridge_a_restarted_master(
    tmp_path: Path,
) -> None:
    """One session through one bridge, on a master of this test's own: ros-sim killed (SIGKILL:
    no goodbye) once three handovers are recorded, the session resumed once the robot is back
    and the experimenter has confirmed it clear; then the master and ros-sim killed under the
    running bridge mid-session (the robot's computer rebooted): the session pauses naming the
    master that went, not the driver; with both back on the same address, the bridge registers
    with the new master by itself and the resumed session completes. What is judged is each
    pause, each resume and the records, each handover measured as asked. The robot's side runs
    on `check_protocol` (80 Hz, as test_ros_coarse's sessions), the session on
    `brief_protocol`; one session, bridge and ros-sim fewer than a test for each stop."""
    need_ros()
    short = brief_protocol(tmp_path)
    stepped = ("--protocol", str(check_protocol(tmp_path)))
    (tmp_path / "master").mkdir()
    master = Master(tmp_path / "master", lean=True)  # rosmaster and rosout, as roscore's
    ros = Ros(master, tmp_path)
    again: Master | None = None
    try:
        sim = ros.sim(*stepped)
        bridge, url = ros.bridge(*stepped)
        data = tmp_path / "data"
        session = data / "P1" / "S1"

        # ros-sim is killed once three handovers are recorded
        killer = when_rows(session, 3, lambda: sim.stop(signal.SIGKILL))
        paused = session_through(short, data, url)
        killer.join(START)
        assert paused.status == "paused", paused.message
        assert "safety stop: controller_fault" in paused.message, paused.message
        assert "/robot/joint_states" in paused.message  # the bridge says what it lost
        before = rows(session, HANDOVERS)
        chosen = rows(session, CHOICES)
        assert len(before) >= 4
        assert before[-1]["failure"] == "controller_fault"  # the handover the kill cut short
        assert [r["failure"] for r in before].count("controller_fault") == 1

        sim = ros.sim(*stepped)  # the robot is back: a new scene, on a clock that starts again
        with pytest.raises(OptoError, match="confirm that the robot is clear"):
            session_through(short, data, url, resume=True)  # nobody has confirmed it

        def reboot() -> None:
            sim.stop(signal.SIGKILL)
            master.stop(signal.SIGINT)  # the master and rosout, as the computer going down

        killer = when_rows(session, len(before) + 1, reboot)  # one more after the resume
        rebooted = session_through(short, data, url, resume=True, clear=True)
        killer.join(START)
        assert rebooted.status == "paused", rebooted.message
        assert f"the ROS master at {master.uri} has not answered" in rebooted.message, (
            rebooted.message
        )
        assert "driver has stopped" not in rebooted.message
        cut = rows(session, HANDOVERS)
        assert cut[: len(before)] == before  # nothing recorded is changed or lost
        assert cut[-1]["failure"] == "controller_fault"  # the handover the reboot cut short

        again = Restarted(master, tmp_path / "master")
        ros.sim(*stepped)
        resumed = session_through(short, data, url, resume=True, clear=True)
        assert resumed.status == "complete", resumed.message
        after = rows(session, HANDOVERS)
        assert after[: len(cut)] == cut  # nothing recorded is changed or lost
        assert [int(r["handover"]) for r in after] == list(range(1, len(after) + 1))  # none twice
        keys = [(r["phase"], r["comparison"], r["trial"], r["slot"], r["attempt"]) for r in after]
        assert len(set(keys)) == len(keys)
        assert rows(session, CHOICES)[: len(chosen)] == chosen  # the answers given stand
        assert [r["failure"] for r in after].count("controller_fault") == 2  # one a stop
        for r in after:
            if r["failure"] != "controller_fault":
                measured_as_asked(r)
        reaches = [a for a in rows(session, ACTIVITIES) if a["activity"] == "reach"]
        assert {a["agent"] for a in reaches} == {"robot", "person"}  # both sides' timelines
        events = [e["event"] for e in rows(session, EVENTS_TABLE)]
        assert events.count("pause") == 2 and "resume" in events
        assert bridge.proc.poll() is None  # the bridge rode both out
    finally:
        for child in reversed(ros.children):
            child.stop()
        for m in (master, again):
            if m is not None:
                m.stop()
