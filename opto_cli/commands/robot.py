"""`opto robot serve`, `check`, `ros-bridge` and `ros-sim`: the robot protocol's reference server,
its test, and a ROS 1 arm behind it (docs/ros.md)."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Annotated

import typer
from rich import box
from rich.table import Table

from opto_cli.commands.common import (
    ProtocolOption,
    as_text,
    ask,
    console,
    fail,
    styled,
    user_errors,
)
from opto_cli.protocol import load_protocol
from opto_cli.session.signals import catch_stop_signals

if TYPE_CHECKING:
    from opto_cli.robot.server import RobotServer

DEFAULT_PORT = 5757


def register(app: typer.Typer) -> None:
    group = typer.Typer(
        name="robot",
        help="Serve the simulated Sawyer or a ROS 1 arm over the robot protocol; check a server.",
        no_args_is_help=True,
    )
    group.command("serve")(serve)
    group.command("check")(check)
    group.command("ros-bridge")(ros_bridge)
    group.command("ros-sim")(ros_sim)
    app.add_typer(group)


ArmOption = Annotated[
    Path | None,
    typer.Option(
        "--arm",
        help="Arm file (default: protocols/arms/sawyer.toml, Intera's names; panda.toml and "
        "ur5e.toml ship beside it).",
    ),
]
JournalOption = Annotated[
    Path | None,
    typer.Option(
        help="File recording each handover key and its result (appended), so that a handover "
        "asked again after a restart is answered from it, never run twice "
        "(default: $XDG_STATE_HOME/opto/robot-journal-PORT.jsonl; none for --port 0)."
    ),
]
NoJournalOption = Annotated[
    bool,
    typer.Option(
        "--no-journal",
        help="Keep the record of keys in memory only: hello says it is volatile, and a "
        "session resumed after a restart never sends the keys it sent before.",
    ),
]


def serve(
    host: Annotated[
        str, typer.Option(help="Address to listen on (loopback by default: this machine only).")
    ] = "127.0.0.1",
    port: Annotated[
        int, typer.Option(min=0, max=65535, help="TCP port (0: any free port, printed).")
    ] = DEFAULT_PORT,
    protocol_file: ProtocolOption = None,
    journal: JournalOption = None,
    no_journal: NoJournalOption = False,
) -> None:
    """Serve the simulated Sawyer over the robot protocol (docs/robot-protocol.md) until Ctrl-C
    (or SIGTERM, SIGHUP), a handover under way answered `cancelled` first.

    The robot runs with the protocol file's \\[robot] poses and delays; a session elsewhere
    drives it with opto run --robot tcp://HOST:PORT. It speaks protocol 3, listing the
    simulated Sawyer's controls (and 2 or 1, the paper's five, to a client that speaks only
    those).

    Example: opto robot serve --port 5757
    """
    from opto_cli.robot import SIMULATED_SAWYER, open_robot
    from opto_cli.robot.controls import defaults
    from opto_cli.robot.server import RobotServer, simulated_workspace

    with user_errors():
        protocol = load_protocol(protocol_file)
        robot = open_robot(protocol.robot)
    try:
        with user_errors():  # an unusable journal
            try:
                server = RobotServer(
                    robot,
                    host,
                    port,
                    name=SIMULATED_SAWYER,
                    workspace=simulated_workspace(),
                    journal=_journal(journal, no_journal, port),
                    defaults=defaults(protocol.robot),
                )
            except OSError as exc:
                raise fail(f"cannot listen on {host}:{port} ({exc.strerror or exc})") from None
        with server:
            _serve(
                server,
                f"Serving {SIMULATED_SAWYER} on {server.url} (robot protocol 3, 2 and 1, protocol "
                f"{protocol.name}). Ctrl-C stops.",
                None if _local(host) else "run handovers",
            )
    finally:
        robot.close()


def _local(host: str) -> bool:
    return host in ("127.0.0.1", "localhost", "::1")


def _serve(server: RobotServer, serving: str, beyond: str | None) -> bool:
    """Say `serving` (and, for a server reachable `beyond` this machine, that anyone who can
    reach it can do that), then serve until Ctrl-C, SIGTERM or SIGHUP (True: "Stopped." said
    once the handover in flight is cancelled, so the arm is not left moving with nobody serving
    it) or until something shuts the server down (False). The signals are caught before the
    first line is out: a script that stops the server as soon as it has read it stops it
    cleanly. One the process started with ignored (`nohup`'s SIGHUP, a background job's
    SIGINT) stays ignored (`catch_stop_signals`); one more while it stops is only that."""
    stopping = False

    def stop(signum: int, frame: FrameType | None) -> None:
        nonlocal stopping
        if not stopping:
            stopping = True
            raise KeyboardInterrupt

    previous = catch_stop_signals(stop)
    try:
        try:
            console.print(serving)
            if beyond is not None:
                console.print(
                    styled(
                        "[yellow]Listening beyond this machine: anyone who can reach the "
                        f"address can {beyond}.[/]"
                    )
                )
            sys.stdout.flush()
            server.serve_forever()
        except KeyboardInterrupt:
            _stopped(server)
            return True
        return False
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _stopped(server: RobotServer) -> None:
    """After a stop signal: the handover in flight cancelled (the arm stopped) before the
    server closes, and "Stopped." said."""
    from opto_cli.robot.server import STOP_WAIT

    if server.stop_handovers(STOP_WAIT):
        console.print("Stopped.")
    else:
        console.print(
            styled(
                "[yellow]Stopped, with a handover still running after "
                f"{STOP_WAIT:g} s: check that the arm is still.[/]"
            )
        )


def _journal(journal: Path | None, no_journal: bool, port: int) -> Path | None:
    """The handover journal a server keeps: the one given, none, or the default."""
    from opto_cli.robot.server import default_journal

    if journal is not None and no_journal:
        raise fail("--journal and --no-journal cannot be given together")
    if no_journal:
        return None
    return journal if journal is not None else default_journal(port)


def check(
    address: Annotated[
        str, typer.Argument(help="The robot server: tcp://HOST:PORT[?connect_timeout=S]")
    ],
    protocol_file: ProtocolOption = None,
    timeout: Annotated[
        float | None,
        typer.Option(help="Seconds to wait for each handover's reply (default: the address's)."),
    ] = None,
    yes: Annotated[
        bool,
        typer.Option(
            "--yes", help="The arm is clear: run the checks that move it without asking (scripts)."
        ),
    ] = False,
) -> None:
    """Check a robot server against the robot protocol: a table of named checks.

    Exit 0 when every check passes, 2 otherwise. The handovers asked for use the protocol's
    ranges (the corners of the x, y, z grid, each parameter's minimum and maximum) and its
    practice values. Several checks move the arm: at a terminal check asks first; a script
    passes --yes.

    Example: opto robot check tcp://127.0.0.1:5757
    """
    from dataclasses import replace

    from opto_cli.robot.conformance import MOVING, moving_handovers, run_checks
    from opto_cli.robot.remote import parse_address

    with user_errors():
        protocol = load_protocol(protocol_file)
        parsed = parse_address(address)
        if timeout is not None:
            if not timeout > 0:
                raise fail("--timeout must be a number of seconds > 0")
            parsed = replace(parsed, handover_timeout=timeout)
    moves = (
        f"The checks {', '.join(MOVING)} move the arm: up to {moving_handovers()} handovers, "
        "to the corners of the protocol's workspace and at its speed and grip extremes."
    )
    if not yes:
        if not sys.stdin.isatty():
            raise fail(moves, "Clear the arm's workspace and pass --yes to run them.")
        console.print(as_text(moves))
        try:
            answer = ask("Is the arm clear to move? [type yes] ")
        except EOFError:
            answer = ""
        if answer.strip().lower() != "yes":
            raise fail("not confirmed: nothing was checked", "Pass --yes in a script.")
    with user_errors():
        checks = run_checks(parsed, protocol)
    table = Table(
        title=f"Robot protocol checks: {parsed.url}",
        title_justify="left",
        box=box.SIMPLE_HEAD,
        show_edge=False,
        pad_edge=False,
    )
    table.add_column("check")
    table.add_column("result")
    table.add_column("detail")
    for c in checks:
        table.add_row(
            c.name, styled("[green]pass[/]" if c.passed else "[bold red]FAIL[/]"), c.detail
        )
    console.print(table)
    failing = [c.name for c in checks if not c.passed]
    if failing:
        raise fail(f"{len(failing)} of {len(checks)} checks failed: {', '.join(failing)}")
    console.print(styled("[bold green]All {} checks passed.[/]", len(checks)))


def ros_bridge(
    arm_file: ArmOption = None,
    host: Annotated[
        str, typer.Option(help="Address to listen on (loopback by default: this machine only).")
    ] = "127.0.0.1",
    port: Annotated[
        int, typer.Option(min=0, max=65535, help="TCP port (0: any free port, printed).")
    ] = DEFAULT_PORT,
    protocol_file: ProtocolOption = None,
    wait: Annotated[
        float,
        typer.Option(min=0, help="Seconds to wait for the arm's topics and actions to appear."),
    ] = 10.0,
    journal: JournalOption = None,
    no_journal: NoJournalOption = False,
) -> None:
    """Serve a ROS 1 arm over the robot protocol: plans each handover, drives the arm's driver.

    The arm file names the driver's trajectory action, joint states, force, gripper and robot
    state; every one must exist on the ROS master (ROS_MASTER_URI) at start-up. Its \\[frame]
    places the study's positions in the robot's base frame (a smaller arm mounted nearer the
    person runs the paper's protocol unchanged). A session drives the arm with opto run
    --robot tcp://HOST:PORT (docs/ros.md). Ctrl-C (or SIGTERM, SIGHUP) cancels the goal in
    flight, so the arm stops where it is, then stops the bridge.

    Example: opto robot ros-bridge --arm protocols/arms/sawyer.toml --port 5757
    """
    from opto_cli import __version__
    from opto_cli.robot.controls import defaults
    from opto_cli.robot.ros.arm import load_arm
    from opto_cli.robot.ros.bridge import RosArm
    from opto_cli.robot.server import RobotServer

    with user_errors():
        arm = load_arm(arm_file)
        protocol = load_protocol(protocol_file)
        robot = RosArm(arm, protocol.robot, wait=wait)
    try:
        with user_errors():  # an unusable journal
            try:
                server = RobotServer(
                    robot,
                    host,
                    port,
                    name=robot.name,
                    workspace=robot.workspace(),
                    adapter=f"opto {__version__} ros-bridge",
                    journal=_journal(journal, no_journal, port),
                    controls=robot.controls,
                    defaults=defaults(protocol.robot),
                )
            except OSError as exc:
                raise fail(f"cannot listen on {host}:{port} ({exc.strerror or exc})") from None
        # ROS may end this node (the master went away, another bridge took the name): stop too
        robot.on_shutdown(lambda: threading.Thread(target=server.shutdown, daemon=True).start())
        with server:
            if not _serve(
                server,
                f"Serving {robot.name} on {server.url} (robot protocol 3, 2 and 1, arm file "
                f"{arm.path}). Ctrl-C stops.",
                None if _local(host) else "move the arm",
            ):
                console.print(f"Stopped: ROS shut the node down ({robot.shutdown_reason()}).")
    finally:
        robot.close()


def ros_sim(
    arm_file: ArmOption = None,
    rate: Annotated[
        float,
        typer.Option(help="Simulated seconds per second of real time (/clock runs this fast)."),
    ] = 10.0,
    protocol_file: ProtocolOption = None,
) -> None:
    """Run a simulated arm (the Sawyer, or the arm file's) as a ROS 1 robot, until Ctrl-C.

    The pybullet Sawyer (or the arm file's \\[sim] model: pybullet's Panda, airo-models' UR5e,
    where its \\[frame] puts it) and the simulated person, with the trajectory action, joint
    states, wrist force, gripper and robot state the arm file names, on simulated time (/clock).
    The service /opto_sim/estop asserts an e-stop, /opto_sim/release_estop releases it.

    Example: opto robot ros-sim --arm protocols/arms/sawyer.toml --rate 10
    """
    from opto_cli.robot.ros import sim
    from opto_cli.robot.ros.arm import load_arm

    with user_errors():
        arm = load_arm(arm_file)
        protocol = load_protocol(protocol_file)
        if not (rate > 0 and rate < 1000):
            raise fail("--rate must be a number > 0 and < 1000")

        def ready() -> None:
            console.print(
                f"Simulating {arm.name} at {rate:g}x real time (arm file {arm.path}). Ctrl-C stops."
            )
            sys.stdout.flush()

        try:
            reason = sim.serve(arm, protocol.robot, rate, ready)
        except KeyboardInterrupt:
            console.print("Stopped.")
        else:
            console.print(f"Stopped: ROS shut the node down ({reason}).")
