"""A protocol's simulated session as the protocol tests (groups, renamed parameters, the hold)
run it: `opto run --simulated` in this process, on its own robot or through a robot server."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import Protocol
from opto_cli.robot.wire import PROTOCOL_VERSIONS


def run_simulated(protocol: Path, data: Path, *more: str, seed: int = 3) -> tuple[int, str]:
    """`opto run --simulated --seed SEED --protocol PROTOCOL` of P01 into `data` (and `more`
    options): the exit code and output (at 120 columns)."""
    args = ["run", "--participant", "P01", "--data", str(data), "--simulated"]
    args += ["--seed", str(seed), "--protocol", str(protocol), *more]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "120"})
    return result.exit_code, result.output


def run_served(
    protocol: Protocol,
    data: Path,
    *,
    versions: tuple[int, ...] = PROTOCOL_VERSIONS,
    defaults: Mapping[str, float] | None = None,
) -> tuple[int, str]:
    """`run_simulated` of `protocol`, its robot a `RobotServer` (speaking `versions`, told the
    controls' `defaults`) on the simulated Sawyer of its `[robot]`, shut down after.

    The Sawyer's pulls are extrapolated (opto_cli.robot.sim; tests/robot/test_sim_pull.py
    judges them against the stepped): what these sessions judge is the server's part (the
    wire, the controls it sets and echoes, what it measures), not the pull's steps."""
    from opto_cli.robot import open_robot
    from opto_cli.robot.server import RobotServer, serve_in_thread, simulated_workspace

    with open_robot(protocol.robot, pull="extrapolated") as sim:
        server = RobotServer(
            sim,
            "127.0.0.1",
            0,
            name="sim",
            workspace=simulated_workspace(),
            versions=versions,
            defaults=defaults,
        )
        serve_in_thread(server)
        try:
            return run_simulated(protocol.path, data, "--robot", server.url)
        finally:
            server.shutdown()
            server.server_close()
