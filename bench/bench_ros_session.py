"""Wall time of one simulated session through ROS 1 against the same session in process.

Through ROS: its own roscore on a free port, `opto robot ros-sim --rate R` (the pybullet Sawyer
as a ROS robot on simulated /clock time) and `opto robot ros-bridge`, the session driving the
bridge over the robot protocol. In process: the same protocol, participant and seed on the
simulated Sawyer. Each rate is a fresh roscore, sim and bridge.

Run: .venv/bin/python bench/bench_ros_session.py [--rates 20,200] [--protocol FILE] [--seed N]
Without ROS 1 (make ros) it says so and exits 0.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import xmlrpc.client
from pathlib import Path
from typing import Any

from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.ros import rospy_available
from opto_cli.session import run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant

OPTO = Path(sys.executable).with_name("opto")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        args,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=log.open("w", encoding="utf-8"),
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def wait_for(log: Path, pattern: str, proc: subprocess.Popen[str], timeout: float = 120) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        match = re.search(pattern, log.read_text(encoding="utf-8"))
        if match:
            return match.group(match.lastindex or 0)
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    raise RuntimeError(f"no {pattern!r} in {log}:\n{log.read_text(encoding='utf-8')}")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process and its waited-for children, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = sum(int(v) for v in fields[11:15])  # utime, stime, cutime, cstime
    return ticks / os.sysconf("SC_CLK_TCK")


def summary(outcome_path: Path, wall: float) -> tuple[int, float]:
    with (outcome_path / "handovers.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    return len(rows), sum(float(r["duration"]) for r in rows)


def in_process(protocol: Protocol, seed: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        person = participant.draw(protocol, seed)
        started = time.perf_counter()
        outcome = run_session(
            protocol, Path(tmp), "BENCH", lambda skip: SimulatedAnswers(person), seed=seed
        )
        wall = time.perf_counter() - started
        n, sim = summary(outcome.info.path, wall)
    print(
        f"in process      : {outcome.status}, {n} handovers, {wall:6.1f} s wall, "
        f"{sim:.0f} s simulated ({sim / wall:.0f}x real time)"
    )
    return wall


def through_ros(protocol: Protocol, protocol_file: Path | None, seed: int, rate: float) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        home = Path(tmp)
        port = free_port()
        uri = f"http://127.0.0.1:{port}"
        env = {
            **os.environ,
            "ROS_MASTER_URI": uri,
            "ROS_IP": "127.0.0.1",
            "ROS_HOME": str(home / "ros_home"),
            "ROS_LOG_DIR": str(home / "ros_log"),
            "PYTHONUNBUFFERED": "1",
        }
        extra = ["--protocol", str(protocol_file)] if protocol_file else []
        procs: list[subprocess.Popen[str]] = []
        try:
            procs.append(start(["roscore", "-p", str(port)], env, home / "roscore.log"))
            master: Any = xmlrpc.client.ServerProxy(uri)
            deadline = time.monotonic() + 120
            while True:
                try:
                    code, _, state = master.getSystemState("/bench")
                    if code == 1 and any(t == "/rosout" for t, _ in state[1]):
                        break
                except OSError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError("roscore did not come up")
                time.sleep(0.1)
            sim_log, bridge_log = home / "sim.log", home / "bridge.log"
            procs.append(
                start([str(OPTO), "robot", "ros-sim", "--rate", f"{rate:g}", *extra], env, sim_log)
            )
            wait_for(sim_log, r"Simulating", procs[-1])
            procs.append(
                start([str(OPTO), "robot", "ros-bridge", "--port", "0", *extra], env, bridge_log)
            )
            url = wait_for(bridge_log, r"on (tcp://127\.0\.0\.1:\d+)", procs[-1])
            person = participant.draw(protocol, seed)
            cpu0 = [cpu_seconds(p.pid) for p in procs[1:]]
            own0 = time.process_time()
            started = time.perf_counter()
            outcome = run_session(
                protocol,
                home / "data",
                "BENCH",
                lambda skip: SimulatedAnswers(person),
                seed=seed,
                robot_factory=lambda config, gui=False: RemoteRobot(parse_address(url)),
            )
            wall = time.perf_counter() - started
            own = time.process_time() - own0
            sim_cpu, bridge_cpu = (
                cpu_seconds(p.pid) - c for p, c in zip(procs[1:], cpu0, strict=True)
            )
            n, sim = summary(outcome.info.path, wall)
        finally:
            for proc in reversed(procs):
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGTERM)
                    proc.wait(30)
    print(
        f"ROS, rate {rate:>5g}x: {outcome.status}, {n} handovers, {wall:6.1f} s wall, "
        f"{sim:.0f} s simulated ({sim / wall:.0f}x real time); CPU s: ros-sim {sim_cpu:.0f}, "
        f"ros-bridge {bridge_cpu:.0f}, session {own:.0f}; per simulated s of handovers: "
        f"ros-sim {sim_cpu / sim:.3f}, ros-bridge {bridge_cpu / sim:.3f}"
    )
    return wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rates", default="20,200", help="ros-sim rates, comma-separated")
    parser.add_argument("--protocol", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if not rospy_available():
        print("skipped: ROS 1 is not installed here (make ros)")
        return 0
    protocol = load_protocol(args.protocol)
    base = in_process(protocol, args.seed)
    for rate in (float(r) for r in args.rates.split(",")):
        wall = through_ros(protocol, args.protocol, args.seed, rate)
        print(f"  {wall / base:.1f}x the in-process wall time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
