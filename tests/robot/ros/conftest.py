"""A real ROS 1 master on its own port, and `opto robot ros-sim` / `ros-bridge` as processes.

Without ROS 1 (Debian's packages, `make ros`) these tests skip and say why; CI sets
OPTO_REQUIRE_ROS=1, which turns that skip into a failure. Each test process (each xdist worker)
starts one ROS master on a free port with its rosout node (`Master`: as roscore starts them,
without roslaunch) and every test there uses it: a master outlives its nodes on a robot too, and
starting one takes seconds.
A test's own processes are stopped when it ends and have their ROS_HOME and log folder in the
test's temporary folder; a module's tests that leave the robot as they found it share one
ros-sim and bridge (`rig`). (roscore's rosout is C++ and listens on every address; every opto
node binds the loopback address.)
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot.ros import rospy_available
from tests.robot.test_remote import short_protocol_text

ROOT = Path(__file__).resolve().parents[3]
OPTO = Path(sys.executable).with_name("opto")
RATE = 20.0  # simulated seconds per real second: fast, and slower by itself on a busy machine
START = 90.0  # s of wall time a process may take to come up on a loaded 2-core machine


BRISK_PERSON = "reaction_time = 0.2\nreach_speed = 1.0\ncarry_speed = 0.8\nrest_time = 0.1\n"


def brisk_person(text: str) -> str:
    """A protocol's text with the brisk person: they react in 0.2 s, reach at 1 m/s, carry the
    object back at 0.8 m/s and rest 0.1 s (the paper's: 0.6 s, 0.5, 0.4 and 0.5 s), pulling at
    the same rate. Nothing a ROS test judges is theirs but the pull; a session's simulated
    participant is drawn around them."""
    brisk = text.replace("reaction_time = 0.6\n", BRISK_PERSON, 1)
    assert BRISK_PERSON in brisk
    return brisk


def brisk_protocol(folder: Path) -> Path:
    """The paper's protocol with a brisker robot and person, for a `robot check` through the
    bridge: its 34 handovers are 430 s of the robot's clock at the paper's pace (each a
    12.6 s handover stepped at 240 Hz, ros-sim and the bridge busy all along), the most of a
    ROS test's time. The robot's moves outside the reach go at 0.8 m/s, not 0.4, and it
    closes the gripper on the object in 0.1 s, not 0.5; the person is `brisk_person`. What
    the check judges is as before: the reach at V_max, the pull to F_min at the same rate,
    the release delay, every interface the arm file names. (Not the acceleration: at 4 m/s^2,
    not 2, the Panda's and the UR5e's reach at 0.4 m/s peaked up to 16% above it.)"""
    text = (ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8")
    brisk = brisk_person(
        text.replace("move_speed = 0.4\n", "move_speed = 0.8\npick_delay = 0.1\n", 1)
    )
    assert "pick_delay = 0.1" in brisk
    path = folder / "brisk.toml"
    path.write_text(brisk, encoding="utf-8")
    return path


CHECK_TIMESTEP = "0.0125"  # s: 1/80, a third of the paper's 240 Hz physics step


def stepped_protocol(folder: Path, timestep: str, name: str) -> Path:
    """`brisk_protocol` with the physics stepped every `timestep` s, as folder/`name`.toml."""
    path = brisk_protocol(folder)
    text = path.read_text(encoding="utf-8")
    stepped = text.replace("pick_delay = 0.1\n", f"pick_delay = 0.1\ntimestep = {timestep}\n", 1)
    assert f"timestep = {timestep}" in stepped
    path = folder / f"{name}.toml"
    path.write_text(stepped, encoding="utf-8")
    return path


def check_protocol(folder: Path) -> Path:
    """`brisk_protocol` stepped at 80 Hz (`timestep` 1/80 s, ros-sim's streams at 40 Hz), for
    the `robot check`s of the arm files, the sessions beside the Sawyer's and test_ros_stops'
    stops (at 120 Hz once: their topics, stop and exit hold at either): a third of the paper's
    physics and messages for each second of the robot's clock (one Panda check, ros-sim idling
    at real time: 44 -> 31 CPU s). What a check judges holds at this step: the reach at
    V_max, the pull to F_min, the release within 0.05 s of release_delay (0.3 to 0.325 s for
    0.3: a force sample is 0.025 s, and the lockstep holds under load)."""
    return stepped_protocol(folder, CHECK_TIMESTEP, "check")


def need_ros() -> None:
    """Skip without ROS 1, or fail when OPTO_REQUIRE_ROS=1 (CI)."""
    if rospy_available() and shutil.which("roscore") and shutil.which("rosservice"):
        return
    reason = "ROS 1 is not installed here (rospy, actionlib, genpy, roscore): run make ros"
    if os.environ.get("OPTO_REQUIRE_ROS") == "1":
        pytest.fail(f"{reason}; OPTO_REQUIRE_ROS=1 says the ROS tests must run")
    pytest.skip(reason)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Process:
    """A child process whose output lines are collected, to wait for one of them."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.args = args
        self.log = log
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.proc = subprocess.Popen(
            args,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        with self.log.open("a", encoding="utf-8") as out:
            for line in self.proc.stdout:
                out.write(line)
                out.flush()
                self.lines.put(line)

    def wait_for(self, pattern: str, timeout: float = START) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        while True:
            for line in self.seen:
                match = re.search(pattern, line)
                if match:
                    return match
            left = deadline - time.monotonic()
            if left <= 0 or (self.proc.poll() is not None and self.lines.empty()):
                raise AssertionError(
                    f"{' '.join(self.args[1:3])}: no line matching {pattern!r} "
                    f"(exit {self.proc.poll()}); output:\n{''.join(self.seen)}"
                )
            with contextlib.suppress(queue.Empty):
                self.seen.append(self.lines.get(timeout=min(left, 0.5)))

    def output(self) -> str:
        while not self.lines.empty():
            self.seen.append(self.lines.get_nowait())
        return "".join(self.seen)

    def stop(self, sig: int = signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)  # this child's own process group
        try:
            return self.proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            return self.proc.wait(30)


ROSOUT = next(
    (
        p
        for p in (Path("/usr/lib/rosout/rosout"), *Path("/opt/ros").glob("*/lib/rosout/rosout"))
        if p.is_file()
    ),
    None,
)
"""rosout's binary, where Debian's packages (or ROS's own) put it: None if neither has it."""


class Master:
    """A running ROS master and its rosout node on a free port: `roscore`, as on a robot; or,
    `lean` (and ROSOUT found), the two as roscore starts them but without roslaunch, whose own
    start-up and the two `rosversion` processes its launch file runs (for the /rosversion and
    /rosdistro parameters, which no node here reads) were 0.9 of roscore's 1.1 CPU s."""

    rosout: Process | None = None

    def __init__(self, home: Path, lean: bool = False) -> None:
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "ROS_MASTER_URI": self.uri,
            "ROS_IP": "127.0.0.1",
            "ROS_HOME": str(home / "ros_home"),
            "ROS_LOG_DIR": str(home / "ros_log"),
            "PYTHONUNBUFFERED": "1",
        }
        self.start(home, lean)

    def start(self, home: Path, lean: bool, name: str = "") -> None:
        """The master (and rosout) started on this port, their output in home/NAME*.log."""
        self.rosout = None
        if lean and ROSOUT is not None:
            args = ["rosmaster", "--core", "-p", str(self.port), "-w", "3"]  # roscore's
            self.process = Process(args, self.env, home / f"{name}rosmaster.log")
            self._wait(lambda: self.state() is not None)
            args = [str(ROSOUT), "__name:=rosout"]
            self.rosout = Process(args, self.env, home / f"{name}rosout.log")
        else:
            args = ["roscore", "-p", str(self.port)]
            self.process = Process(args, self.env, home / f"{name}roscore.log")
        self._wait(self.online)

    def _wait(self, up: Callable[[], bool]) -> None:
        deadline = time.monotonic() + START
        while not up():
            if time.monotonic() > deadline or self.process.proc.poll() is not None:
                self.stop()
                said = "".join(p.output() for p in (self.process, self.rosout) if p)
                raise AssertionError(f"the ROS master did not come up:\n{said}")
            time.sleep(0.1)

    def state(self) -> list[Any] | None:
        """The master's system state (publishers, subscribers, services), None if it does not
        answer."""
        try:
            master: Any = xmlrpc.client.ServerProxy(self.uri)
            code, _, state = master.getSystemState("/opto_test")
        except OSError:
            return None
        return list(state) if code == 1 else None

    def online(self) -> bool:
        """The master answers and its /rosout node has registered with it."""
        state = self.state()
        return state is not None and any(topic == "/rosout" for topic, _ in state[1])

    def stop(self, sig: int = signal.SIGTERM) -> None:
        """rosout (a process of its own) and the master stopped."""
        if self.rosout is not None:
            self.rosout.stop(sig)
        self.process.stop(sig)

    def params(self) -> set[str]:
        master: Any = xmlrpc.client.ServerProxy(self.uri)
        code, _, names = master.getParamNames("/opto_test")
        assert code == 1, names
        return set(names)

    def forget(self, kept: set[str]) -> None:
        """Delete the parameters set since `kept` was read: the next test's master is as new."""
        master: Any = xmlrpc.client.ServerProxy(self.uri)
        for name in self.params() - kept:
            master.deleteParam("/opto_test", name)


class Ros:
    """The master, and what a test starts against it (stopped at the test's end)."""

    def __init__(self, master: Master, home: Path) -> None:
        self.home = home
        self.master = master
        self.port = master.port
        self.uri = master.uri
        self.tmp = home / "tmp"  # the children's temporary files: what they leave is seen
        self.tmp.mkdir(exist_ok=True)
        self.env = {
            **master.env,
            "ROS_HOME": str(home / "ros_home"),
            "ROS_LOG_DIR": str(home / "ros_log"),
            "TMPDIR": str(self.tmp),
        }
        self.children: list[Process] = []
        if not master.online():
            raise AssertionError(f"the ROS master is no longer running:\n{master.process.output()}")
        self.params = master.params()

    def start(self, args: list[str], name: str) -> Process:
        process = Process(args, self.env, self.home / f"{name}.log")
        self.children.append(process)
        return process

    def sim(self, *extra: str) -> Process:
        sim = self.start([str(OPTO), "robot", "ros-sim", "--rate", str(RATE), *extra], "ros-sim")
        sim.wait_for(r"Simulating .* real time")
        return sim

    def bridge(self, *extra: str) -> tuple[Process, str]:
        bridge = self.start([str(OPTO), "robot", "ros-bridge", "--port", "0", *extra], "bridge")
        url = bridge.wait_for(r"on (tcp://127\.0\.0\.1:\d+)").group(1)
        return bridge, url

    def call(self, service: str) -> None:
        done = subprocess.run(
            ["rosservice", "call", service],
            env=self.env,
            capture_output=True,
            text=True,
            timeout=START,
        )
        assert done.returncode == 0, done.stdout + done.stderr

    def close(self) -> None:
        for child in reversed(self.children):
            child.stop()
        self.master.forget(self.params)


@pytest.fixture(scope="session")
def ros_master(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Master]:
    """One master for every ROS test of this process (`Master`, lean)."""
    need_ros()
    master = Master(tmp_path_factory.mktemp("roscore"), lean=True)
    try:
        yield master
    finally:
        master.stop()


class Rig:
    """One ros-sim (the Sawyer's arm file) and one bridge, shared by a module's tests, on the
    paper's protocol or on `protocol` (both processes run it: `brisk_protocol`, say)."""

    def __init__(self, ros: Ros, protocol: Path | None = None) -> None:
        self.ros = ros
        given = ("--protocol", str(protocol)) if protocol else ()
        self.sim = ros.sim(*given)
        self.bridge, self.url = ros.bridge(*given)

    def check(self) -> None:
        """Both still run (a test before may have stopped one)."""
        for process in (self.sim, self.bridge):
            if process.proc.poll() is not None:
                raise AssertionError(f"{' '.join(process.args[1:3])} stopped:\n{process.output()}")


def rig_on(
    master: Master, folder: Path, protocol: Callable[[Path], Path] | None = None
) -> Iterator[Rig]:
    """A module's `rig` fixture's body: its ros-sim and bridge on `protocol(folder)` (the
    paper's protocol without one), closed when the module ends."""
    shared = Ros(master, folder)
    try:
        yield Rig(shared, protocol(folder) if protocol else None)
    finally:
        shared.close()


@pytest.fixture(scope="module")
def rig(ros_master: Master, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """The module's ros-sim and bridge: two start-ups of seconds each, once. No test of that
    module may start another ros-sim or bridge: the master stops the older of two nodes of
    one name. pytest ends a module's fixtures before a test of another module runs (each
    xdist worker has its own master), so the rig never meets another test's processes."""
    yield from rig_on(ros_master, tmp_path_factory.mktemp("rig"))


@pytest.fixture
def shared(rig: Rig) -> Iterator[Rig]:
    """The rig, checked running before and after the test."""
    rig.check()
    yield rig
    rig.check()


@pytest.fixture
def short(tmp_path: Path) -> Protocol:
    """test_remote's short protocol with the brisk person (`brisk_person`): a session through
    ros-sim is about 2 s of the robot's clock shorter a handover."""
    path = tmp_path / "short.toml"
    path.write_text(brisk_person(short_protocol_text()), encoding="utf-8")
    return load_protocol(path)


@pytest.fixture
def ros(ros_master: Master, tmp_path: Path) -> Iterator[Ros]:
    rig = Ros(ros_master, tmp_path)
    try:
        yield rig
    finally:
        rig.close()
