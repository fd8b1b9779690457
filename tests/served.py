"""A protocol's simulated session run through a robot server in this process, as the protocol
tests (groups, renamed parameters, the hold) check that a protocol runs over the wire too."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import Protocol
from opto_cli.robot.wire import PROTOCOL_VERSIONS


def run_served(
    protocol: Protocol,
    data: Path,
    *,
    versions: tuple[int, ...] = PROTOCOL_VERSIONS,
    defaults: Mapping[str, float] | None = None,
) -> tuple[int, str]:
    """`opto run --simulated --seed 3` of P01 into `data` with `protocol`, its robot a
    `RobotServer` (speaking `versions`, told the controls' `defaults`) on the simulated Sawyer
    of its `[robot]`, shut down after: the exit code and output (at 120 columns)."""
    from opto_cli.robot import open_robot
    from opto_cli.robot.server import RobotServer, serve_in_thread, simulated_workspace

    with open_robot(protocol.robot) as sim:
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
            args = ["run", "--participant", "P01", "--data", str(data), "--simulated"]
            args += ["--seed", "3", "--protocol", str(protocol.path), "--robot", server.url]
            result = CliRunner().invoke(app, args, env={"COLUMNS": "120"})
        finally:
            server.shutdown()
            server.server_close()
    return result.exit_code, result.output
