"""`opto robot check` passes the reference server and names what broken servers get wrong."""

from __future__ import annotations

import socketserver
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.robot import SIMULATED_SAWYER, remote
from opto_cli.robot.conformance import CHECK_NAMES, MOVING
from opto_cli.robot.server import Connection, RobotServer, serve_in_thread, simulated_workspace
from opto_cli.robot.sim import SimRobot
from opto_cli.testing.broken_servers import FAULTS, FaultyServer
from opto_cli.testing.fakes import FakeRobot

runner = CliRunner()


def check(url: str, *extra: str) -> tuple[int, str]:
    result = runner.invoke(app, ["robot", "check", url, "--yes", *extra], env={"COLUMNS": "200"})
    return result.exit_code, result.output


def flat(output: str) -> str:
    """The output with the table's wrapped cells joined again."""
    return " ".join(output.split())


def failing(output: str) -> list[str]:
    return [
        line.split()[0]
        for line in output.splitlines()
        if line.split()[:1] and line.split()[0] in CHECK_NAMES and "FAIL" in line
    ]


class WrongVersion(RobotServer):
    def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
        reply = super().reply_to(message, conn)
        if reply.get("type") == "hello":
            reply["protocol"] = 99
        return reply


class MalformedResult(RobotServer):
    def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
        reply = super().reply_to(message, conn)
        if reply.get("type") == "result":
            del reply["result"]["duration"]
        return reply


class Hangs(RobotServer):
    release = threading.Event()

    def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
        if message.get("type") == "handover" and "params" in message:  # a real handover
            self.release.wait(30)  # released at teardown: never touches the shared robot then
            return {"id": message.get("id"), "type": "error", "error": "robot_error"}
        return super().reply_to(message, conn)


class DropsOnGarbage(RobotServer):
    """Closes the connection on a line it cannot read, instead of replying with an error."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.RequestHandlerClass = _Dropper


class _Dropper(socketserver.StreamRequestHandler):
    server: RobotServer

    def handle(self) -> None:
        import json

        from opto_cli.robot.remote import encode

        conn = Connection(self.request)  # the negotiated version
        for line in self.rfile:
            try:
                message = json.loads(line)
            except ValueError:
                return
            self.wfile.write(encode(self.server.reply_to(message, conn)))


@pytest.fixture
def serving(robot: SimRobot) -> Iterator[Any]:
    started: list[RobotServer] = []
    Hangs.release.clear()  # an earlier test's teardown set it: hang again

    def start(kind: type[RobotServer] = RobotServer) -> str:
        srv = kind(robot, name=SIMULATED_SAWYER, workspace=simulated_workspace())
        serve_in_thread(srv)
        started.append(srv)
        return srv.url

    yield start
    Hangs.release.set()
    for srv in started:
        srv.shutdown()
        srv.server_close()


def test_the_reference_server_passes_every_check(serving: Any) -> None:
    code, out = check(serving())
    assert code == 0, out
    assert f"All {len(CHECK_NAMES)} checks passed" in flat(out)
    assert failing(out) == []
    assert "8 of 8 reached" in flat(out)


def test_a_wrong_version_fails_the_version_check(serving: Any) -> None:
    code, out = check(serving(WrongVersion))
    assert code == 2
    assert "version" in failing(out) and "protocol 99" in flat(out)
    assert "checks failed: version" in flat(out)


def test_a_malformed_result_fails_the_result_checks(serving: Any) -> None:
    code, out = check(serving(MalformedResult))
    assert code == 2
    assert set(failing(out)) == {*MOVING, "results"}
    assert "missing duration" in flat(out)


def test_a_hanging_server_fails_with_a_timeout_not_a_hang(serving: Any) -> None:
    code, out = check(serving(Hangs), "--timeout", "0.3")
    assert code == 2
    assert {"corners", "measured", "results"} <= set(failing(out))
    assert "no reply to the handover request within 0.3 s" in flat(out)
    assert "malformed" not in failing(out)


def test_a_server_that_drops_a_malformed_request_fails() -> None:
    """On the fake robot: the malformed check is judged, not the handovers."""
    with DropsOnGarbage(FakeRobot(), name="fake") as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        code, out = check(srv.url)
        srv.shutdown()
    assert code == 2 and failing(out) == ["malformed"]


def test_nothing_listening_fails_every_check() -> None:
    with RobotServer(object()) as srv:  # type: ignore[arg-type]
        port = srv.server_address[1]
    code, out = check(f"tcp://127.0.0.1:{port}")
    assert code == 2 and set(failing(out)) == set(CHECK_NAMES)
    assert "cannot connect" in flat(out)


FAULT_CHECKS = {  # the checks that must name each fault (others may fail too)
    "estop": {"corners", "grid", "measured"},
    "fast": {"grid", "results"},
    "negative_force": {"grid", "results"},
    "no_release": {"corners", "results"},
    "out_of_order": {"corners", "results"},
    "other_target": {"corners", "results"},
    "far": {"corners", "results"},
    "person_too_long": {"corners", "results"},
    "zero": {"corners", "measured"},
    "huge_duration": {"corners", "results"},
    "capped": {"workspace", "grid"},
    "narrow": {"workspace"},
    "reset": {"sequence"},
    "early": {"corners", "results"},
    "typed_workspace": {"corners", "results"},
    "other_key": {"corners", "results"},
    "drip": {"corners", "deadline"},
    "twice": {"repeat"},
    "estop_error": {"corners", "grid", "measured"},
    "estop_stopped": {"corners", "grid", "measured", "results"},
    "protective_no_trajectory": {"corners", "grid", "measured"},
    "halted": {"corners", "grid", "measured", "results"},
    "grasp_early": {"corners", "results"},
    "instant": {"corners", "results"},
    "echoed": {"measured"},
    "capped_quiet": {"grid"},
    "cancel_ignored": {"cancel"},
    "repeats_unseen": {"corners", "results"},
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_each_fault_is_named_by_the_check(fault: str, monkeypatch: pytest.MonkeyPatch) -> None:
    assert set(FAULT_CHECKS) == set(FAULTS)
    srv = FaultyServer(fault, FakeRobot(), after=10 if fault == "reset" else 1)
    serve_in_thread(srv)
    # the dripping server's replies are waited for to the deadline (and a cancel's grace, and
    # the malformed check's connect timeout): shorter ones, that every other reply meets too;
    # it never answers a cancel (it is dripping), so each of the four cancels waits its grace
    url, timeout = (srv.url + "?connect_timeout=2", "0.5") if fault == "drip" else (srv.url, "1")
    if fault == "drip":
        monkeypatch.setattr(remote, "CANCEL_GRACE", 0.25)
    try:
        code, out = check(url, "--timeout", timeout)
    finally:
        srv.shutdown()
        srv.server_close()
    assert code == 2, out
    assert FAULT_CHECKS[fault] <= set(failing(out)), (fault, failing(out), out)


@pytest.mark.parametrize(
    "kwargs", [{"versions": (1,)}, {"strict": True}], ids=["protocol 1", "strict"]
)
def test_a_conforming_protocol_1_or_strict_server_passes(kwargs: dict[str, Any]) -> None:
    with RobotServer(FakeRobot(), name="fake", **kwargs) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        code, out = check(srv.url)
        srv.shutdown()
    assert code == 0, out
    if "versions" in kwargs:
        assert "not part of protocol 1" in flat(out)
    else:
        assert "refused before hello (strict: hello_first)" in flat(out)


def test_check_asks_before_moving_the_arm() -> None:
    with RobotServer(FakeRobot()) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        script = runner.invoke(app, ["robot", "check", srv.url], env={"COLUMNS": "200"})
        srv.shutdown()
    assert script.exit_code == 2
    said = flat(script.output)
    assert "The checks corners, grid, measured, sequence, repeat, cancel move the arm" in said
    assert "pass --yes" in said
    assert "connect" not in failing(script.output)  # nothing was checked


HOLD = Path(__file__).parent.parent / "protocols" / "hold.toml"


def test_a_protocol_3_server_applies_a_protocol_s_new_control(serving: Any) -> None:
    """hold.toml's `hold` sets release_delay: listed in hello, asked at its minimum and maximum,
    echoed as applied, and the release measured that long."""
    code, out = check(serving(), "--protocol", str(HOLD))
    assert code == 0, out
    said = flat(out)
    assert "controls v_max, x, y, z, f_min, release_delay, retract_speed" in said
    assert "release_delay 0: ok" in said and "release_delay 0.5: ok" in said


def test_a_protocol_2_server_fails_for_a_protocol_with_a_new_control() -> None:
    """On the fake robot (the simulated Sawyer's controls): the hello check is judged."""
    with RobotServer(FakeRobot(), name="sim", versions=(1, 2)) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        code, out = check(srv.url, "--protocol", str(HOLD))
        srv.shutdown()
    assert code == 2, out
    assert "hello" in failing(out)
    assert "not release_delay (parameter hold)" in flat(out)


def test_an_unsound_list_of_controls_fails_the_hello_check() -> None:
    """On the fake robot (the simulated Sawyer's controls): the hello check is judged."""

    class Unsound(RobotServer):
        def reply_to(self, message: dict[str, Any], conn: Connection | None = None) -> Any:
            reply = super().reply_to(message, conn)
            if reply.get("type") == "hello" and "controls" in reply:
                reply["controls"][0]["unit"] = "km/h"
            return reply

    with Unsound(FakeRobot(), name="sim") as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        code, out = check(srv.url)
        srv.shutdown()
    assert code == 2, out
    assert "hello" in failing(out) and "v_max is in m/s, not 'km/h'" in flat(out)


def test_a_float32_echo_of_the_applied_controls_passes() -> None:
    """A ROS adapter's float32 fields give 0.4 back as 0.4000000059604645: that is the 0.4
    asked, and the check says nothing against it (on the fake robot: the echo is judged)."""
    import struct

    class Float32(RobotServer):
        def reply_to(self, message: dict[str, Any], conn: Connection | None = None) -> Any:
            reply = super().reply_to(message, conn)
            if reply.get("type") == "result":
                reply["applied"] = {
                    k: struct.unpack("<f", struct.pack("<f", v))[0]
                    for k, v in reply["applied"].items()
                }
            return reply

    with Float32(FakeRobot(), name="sim") as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        code, out = check(srv.url)
        srv.shutdown()
    assert code == 0, out
    assert "All 14 checks passed." in flat(out)


def test_a_protocol_1_server_refusing_before_hello_with_bad_request_passes() -> None:
    """Protocol 1 had one error code: a strict version-1 server refuses a request before hello
    with bad_request, and sessions run on it."""

    class OldStrict(RobotServer):
        def reply_to(self, message: dict[str, Any], conn: Connection | None = None) -> Any:
            reply = super().reply_to(message, conn)
            if reply.get("error") == "hello_first":
                reply["error"] = "bad_request"
            return reply

    with OldStrict(FakeRobot(), name="fake", versions=(1,), strict=True) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        code, out = check(srv.url)
        srv.shutdown()
    assert code == 0, out
    assert "refused before hello (bad_request, protocol 1's only error code)" in flat(out)
