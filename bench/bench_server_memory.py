"""The reference server's memory over 1,000 distinct handovers and 200 connections.

    .venv/bin/python bench/bench_server_memory.py [--handovers N] [--connections N]

Starts `opto robot serve` in its own process (the simulated Sawyer, headless), then asks it for
N distinct handovers (the protocol's grid of speeds and positions, one request each, over one
protocol 2 connection), then opens C connections, 16 at a time (the server's limit; each says
hello and closes). Prints
the server's resident memory (VmRSS) after start-up, every 250 handovers and after the
connections, and how long the connections took. Bound: the server stays under 200 MB (its
trajectory and plan caches are bounded: planner.PLAN_CACHE, sim.TRAJECTORIES, and the key
record keeps 4,096 keys), and the 200 connections are served in seconds (backlog 128).

Measured on 2 shared cores (other work running): 114 MB after start-up; 137, 138, 141 and
142 MB after 250, 500, 750 and 1,000 distinct handovers (190 s); 200 connections, 16 at a time,
in 0.17 s with none refused; the server at 142 MB at the end (before the bounds the caches grew
about 0.5 MB per distinct handover).
"""

from __future__ import annotations

import argparse
import itertools
import socket
import subprocess
import sys
import threading
import time
from decimal import Decimal
from pathlib import Path

from opto_cli.protocol import load_protocol, to_params
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.types import HandoverRequest

BOUND_MB = 200.0


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def grid(n: int) -> list[dict[str, Decimal]]:
    """`n` distinct handovers from the protocol's grid (speed, then position, fastest last)."""
    protocol = load_protocol(None)
    steps = {}
    for name in ("v_max", "x", "y", "z"):
        p = protocol.parameters[name]
        values, v = [], p.minimum
        while v <= p.maximum:
            values.append(v)
            v += p.step
        steps[name] = values
    f_min = protocol.parameters["f_min"].practice
    points = itertools.product(steps["x"], steps["y"], steps["z"], steps["v_max"])
    return [
        {"v_max": v, "x": x, "y": y, "z": z, "f_min": f_min}
        for x, y, z, v in itertools.islice(points, n)
    ]


def hello(url: str, errors: list[str]) -> None:
    try:
        RemoteRobot(parse_address(url)).close()
    except Exception as exc:  # counted, not fatal: the figure says how many failed
        errors.append(str(exc))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--handovers", type=int, default=1000)
    parser.add_argument("--connections", type=int, default=200)
    parser.add_argument("--at-once", type=int, default=16)
    args = parser.parse_args()
    port = free_port()
    opto = [sys.executable, "-c", "from opto_cli.cli import app; app()"]
    server = subprocess.Popen(
        [*opto, "robot", "serve", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert server.stdout is not None
        line = server.stdout.readline()
        if "Serving" not in line:
            raise SystemExit(f"the server did not start: {line}")
        url = f"tcp://127.0.0.1:{port}"
        print(f"server started: {rss_mb(server.pid):.0f} MB")
        person = load_protocol(None).person
        robot = RemoteRobot(parse_address(url))
        started = time.perf_counter()
        peak = rss_mb(server.pid)
        for n, values in enumerate(grid(args.handovers), start=1):
            request = HandoverRequest(to_params(values), person, n, f"bench/{n}")
            robot.handover_request(request)
            if n % 50 == 0:
                peak = max(peak, rss_mb(server.pid))
            if n % 250 == 0 or n == args.handovers:
                print(
                    f"{n:5d} distinct handovers: {rss_mb(server.pid):.0f} MB "
                    f"(peak {peak:.0f} MB, {time.perf_counter() - started:.0f} s)"
                )
        robot.close()
        errors: list[str] = []
        started = time.perf_counter()
        gate = threading.Semaphore(args.at_once)

        def one() -> None:
            with gate:
                hello(url, errors)

        threads = [threading.Thread(target=one) for _ in range(args.connections)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        took = time.perf_counter() - started
        final = rss_mb(server.pid)
        peak = max(peak, final)
        print(
            f"{args.connections} connections, {args.at_once} at a time: {took:.2f} s, "
            f"{len(errors)} refused; server {final:.0f} MB"
        )
        verdict = "under" if peak < BOUND_MB else "OVER"
        print(f"peak {peak:.0f} MB: {verdict} the {BOUND_MB:.0f} MB bound")
    finally:
        server.terminate()
        server.wait(10)


if __name__ == "__main__":
    main()
