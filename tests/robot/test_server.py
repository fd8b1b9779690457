"""The reference server speaks protocol 2 over any backend: keys never run twice, cancel and a
dropped client stop the arm, progress keeps the line alive, a safety stop is a result; a client
that speaks only 1 is served as before."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.robot.control import HandoverControl, SafetyStop, SafetyStopError
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.server import RobotServer, serve_in_thread, simulated_workspace
from opto_cli.robot.types import Controls, HandoverRequest, HandoverResult, PersonTiming
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import PARAMETERS

PARAMS = {"v_max": 0.4, "x": 0.9, "y": 0.0, "z": 0.25, "f_min": 17.0}
PRACTICE = Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17.0)


class Line:
    """A raw client: send lines, read the server's messages."""

    def __init__(self, url: str) -> None:
        address = parse_address(url)
        self.sock = socket.create_connection((address.host, address.port), timeout=10)
        self.file = self.sock.makefile("rb")

    def send(self, message: dict[str, Any] | bytes) -> None:
        data = message if isinstance(message, bytes) else json.dumps(message).encode() + b"\n"
        self.sock.sendall(data)

    def read(self) -> dict[str, Any]:
        line = self.file.readline()
        assert line, "the server closed the connection"
        message: dict[str, Any] = json.loads(line)
        return message

    def ask(self, message: dict[str, Any] | bytes) -> dict[str, Any]:
        self.send(message)
        return self.read()

    def result(self, rid: int) -> tuple[dict[str, Any], int]:
        """The reply to `rid`, and how many progress messages came before it."""
        progress = 0
        while True:
            message = self.read()
            if message.get("type") == "progress":
                assert message["id"] == rid
                progress += 1
                continue
            return message, progress

    def close(self) -> None:
        self.file.close()
        self.sock.close()


class Backend:
    """A backend that counts its runs, can be held mid-handover, and hears cancel (unless
    `hears_cancel` is False: an arm that goes on)."""

    stops_mid_handover: bool = True

    def __init__(self) -> None:
        self.robot = FakeRobot()
        self.runs: list[HandoverRequest] = []
        self.hold = threading.Event()
        self.hold.set()
        self.started = threading.Event()
        self.heard_cancel = threading.Event()
        self.stop: SafetyStop | None = None
        self.raise_: BaseException | None = None
        self.hears_cancel = True

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        self.runs.append(request)
        self.started.set()
        control.progress("move")
        while not self.hold.wait(0.01):
            if control.cancelled() and self.hears_cancel:
                self.heard_cancel.set()
                return HandoverResult(
                    False, "cancelled", (0.9, 0.0, 0.25), (0.9, 0.0, 0.2), 0.1, 0.0, 0.5
                )
        if self.raise_ is not None:
            raise self.raise_
        return self.robot.handover(request.params, request.person, request.seed)

    def safety(self) -> SafetyStop | None:
        return self.stop


@pytest.fixture
def backend() -> Backend:
    return Backend()


@pytest.fixture
def serve(backend: Backend) -> Iterator[Any]:
    started: list[RobotServer] = []

    def start(**kwargs: Any) -> RobotServer:
        kwargs.setdefault("workspace", simulated_workspace())
        srv = RobotServer(backend, name="fake arm", **kwargs)
        serve_in_thread(srv)
        started.append(srv)
        return srv

    yield start
    backend.hold.set()
    for srv in started:
        srv.shutdown()
        srv.server_close()


def hello(line: Line, version: int = 2) -> dict[str, Any]:
    return line.ask({"id": 1, "type": "hello", "protocol": version, "client": "test"})


def handover(rid: int, key: str, **params: float) -> dict[str, Any]:
    return {"id": rid, "type": "handover", "key": key, "params": PARAMS | params, "seed": 7}


def test_hello_negotiates_version_2_and_states_the_robot(serve: Any, tmp_path: Path) -> None:
    srv = serve(firmware="fw 3.1")
    line = Line(srv.url)
    reply = hello(line)
    assert reply["protocol"] == 2 and reply["robot"] == "fake arm"
    assert reply["firmware"] == "fw 3.1" and reply["adapter"].endswith("reference server")
    assert set(reply["capabilities"]) == {"timeline", "measured", "progress"}
    assert reply["echo"] == list(PARAMETERS)
    assert reply["workspace"]["ranges"]["v_max"][1] > 0
    assert reply["record"] == "volatile" and len(reply["instance"]) == 32
    again = serve()
    assert hello(Line(again.url))["instance"] != reply["instance"]  # fresh per server start
    durable = serve(journal=tmp_path / "journal.jsonl")
    assert hello(Line(durable.url))["record"] == "durable"
    assert hello(line, 1)["protocol"] == 1  # the same connection may say hello again
    refused = hello(line, 4)
    assert refused["error"] == "unsupported_version" and refused["supported"] == [1, 2, 3]
    line.close()


def test_a_repeated_key_is_answered_from_the_record_never_run_twice(
    serve: Any, backend: Backend
) -> None:
    srv = serve()
    line = Line(srv.url)
    hello(line)
    line.send(handover(2, "P1/S1/tuning/v_max/1//1/1"))
    first, _ = line.result(2)
    assert first["type"] == "result" and first["repeated"] is False
    assert first["key"] == "P1/S1/tuning/v_max/1//1/1" and first["applied"] == PARAMS
    line.close()
    other = Line(srv.url)  # a new connection (a resumed session): the same key
    hello(other)
    other.send(handover(2, "P1/S1/tuning/v_max/1//1/1"))
    again, _ = other.result(2)
    assert again["repeated"] is True and again["result"] == first["result"]
    assert len(backend.runs) == 1
    assert backend.runs[0].key == "P1/S1/tuning/v_max/1//1/1"
    other.send(handover(3, "P1/S1/tuning/v_max/1//1/1", v_max=0.5))
    conflict, _ = other.result(3)
    assert conflict["error"] == "key_conflict"
    assert len(backend.runs) == 1
    other.close()


def test_the_journal_keeps_the_record_across_a_restart(
    serve: Any, backend: Backend, tmp_path: Path
) -> None:
    journal = tmp_path / "journal.jsonl"
    srv = serve(journal=journal)
    line = Line(srv.url)
    hello(line)
    line.send(handover(2, "P1/S1/practice_before////1/1"))
    first, _ = line.result(2)
    line.close()
    srv.shutdown()
    srv.server_close()
    with journal.open("a") as f:  # a handover the server started, then crashed during
        f.write(json.dumps({"key": "P1/S1/practice_before////2/1", "fingerprint": "x"}) + "\n")
        f.write('{"key": "torn li')
    restarted = serve(journal=journal)
    line = Line(restarted.url)
    hello(line)
    line.send(handover(2, "P1/S1/practice_before////1/1"))
    again, _ = line.result(2)
    assert again["repeated"] is True and again["result"] == first["result"]
    assert len(backend.runs) == 1
    line.send(handover(3, "P1/S1/practice_before////2/1"))
    lost, _ = line.result(3)
    assert lost["error"] == "key_conflict"  # the crashed entry asked something else
    line.close()


def test_a_key_whose_end_was_lost_is_unknown(serve: Any, tmp_path: Path) -> None:
    from opto_cli.robot.server import fingerprint

    journal = tmp_path / "journal.jsonl"
    message = handover(2, "P1/S1/practice_before////2/1")
    journal.write_text(
        json.dumps({"key": message["key"], "fingerprint": fingerprint(message)}) + "\n"
    )
    line = Line(serve(journal=journal).url)
    hello(line)
    line.send(message)
    reply, _ = line.result(2)
    assert reply["repeated"] is True and reply["result"]["outcome"] == "unknown"
    line.close()


def test_an_unusable_journal_is_refused_with_a_message(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["robot", "serve", "--port", "0", "--journal", str(tmp_path)])
    assert result.exit_code == 2
    assert "cannot use" in result.output and "handover journal" in result.output


def held_handover(serve: Any, backend: Backend) -> tuple[RobotServer, Line]:
    """A server and a version-2 client whose handover `k/1` (id 2) is under way, held by the
    backend until `backend.hold` is set."""
    srv = serve(heartbeat=0.05)
    backend.hold.clear()
    line = Line(srv.url)
    hello(line)
    line.send(handover(2, "k/1"))
    assert backend.started.wait(10)
    return srv, line


def test_cancel_and_a_dropped_client_stop_the_arm(serve: Any, backend: Backend) -> None:
    _, line = held_handover(serve, backend)
    line.send(handover(3, "k/2"))
    busy = line.read()
    while busy.get("type") == "progress":
        busy = line.read()
    assert busy["id"] == 3 and busy["error"] == "busy"
    line.send({"id": 4, "type": "cancel", "key": "k/1"})
    replies = {}
    while len(replies) < 2:
        message = line.read()
        if message["type"] != "progress":
            replies[message["id"]] = message
    assert replies[4] == {"id": 4, "type": "cancel", "key": "k/1", "state": "stopping"}
    assert replies[2]["result"]["outcome"] == "cancelled"
    assert line.ask({"id": 5, "type": "cancel", "key": "k/1"})["state"] == "not_running"

    backend.heard_cancel.clear()
    backend.started.clear()
    line.send(handover(6, "k/3"))
    assert backend.started.wait(10)
    line.close()  # the client went away mid-handover
    assert backend.heard_cancel.wait(10)


def test_a_stopping_server_cancels_the_handover_in_flight_and_every_later_one(
    serve: Any, backend: Backend
) -> None:
    """What Ctrl-C at `opto robot serve` or `ros-bridge` does before the server closes
    (`stop_handovers`): the handover in flight is cancelled as a client's cancel would (the
    arm stopped where it is), its reply sent before the call returns; one asked later is
    answered cancelled without the arm moving."""
    srv, line = held_handover(serve, backend)
    assert srv.stop_handovers(10.0)
    assert backend.heard_cancel.is_set()
    reply, _ = line.result(2)
    assert reply["result"]["outcome"] == "cancelled", reply
    assert len(backend.runs) == 1
    line.send(handover(3, "k/2"))
    later, _ = line.result(3)
    assert later["result"]["outcome"] == "cancelled", later
    assert len(backend.runs) == 1  # never begun: the arm did not move


def test_a_stopping_server_says_when_the_arm_is_still_busy(serve: Any, backend: Backend) -> None:
    """A handover that does not end when cancelled (a backend that cannot stop mid-handover,
    or a stuck one): `stop_handovers` gives up after its wait and says so."""
    backend.hears_cancel = False
    srv, _ = held_handover(serve, backend)
    assert not srv.stop_handovers(0.2)
    backend.hold.set()


def test_progress_comes_while_the_arm_moves_and_the_client_passes_over_it(
    serve: Any, backend: Backend
) -> None:
    srv = serve(heartbeat=0.02)
    backend.hold.clear()
    line = Line(srv.url)
    hello(line)
    line.send(handover(2, "k/1"))
    assert backend.started.wait(10)
    time.sleep(0.2)
    backend.hold.set()
    reply, progress = line.result(2)
    assert reply["type"] == "result" and progress >= 2  # the activity, then heartbeats
    line.close()

    backend.hold.clear()
    threading.Timer(0.3, backend.hold.set).start()
    remote = RemoteRobot(parse_address(srv.url))
    result = remote.handover_request(HandoverRequest(PRACTICE, PersonTiming(), 3, "k/2"))
    assert result.success and remote._conn is not None and remote._conn.progress >= 2
    remote.close()


def test_a_safety_stop_is_a_result_and_any_other_exception_a_controller_fault(
    serve: Any, backend: Backend
) -> None:
    line = Line(serve().url)
    hello(line)
    backend.stop = SafetyStop("estop", "the red button is down")
    line.send(handover(2, "k/1"))
    reply, _ = line.result(2)
    assert reply["result"]["outcome"] == "estop"
    assert reply["result"]["detail"] == "the red button is down"
    assert backend.runs == []  # the arm was never asked to move
    backend.stop = None
    backend.raise_ = SafetyStopError(SafetyStop("protective_stop", "collision"))
    line.send(handover(3, "k/2"))
    assert line.result(3)[0]["result"]["outcome"] == "protective_stop"
    backend.raise_ = RuntimeError("driver gone")
    line.send(handover(4, "k/3"))
    fault = line.result(4)[0]["result"]
    assert fault["outcome"] == "controller_fault" and "driver gone" in fault["detail"]
    line.close()
    with pytest.raises(ValueError, match="not one of"):
        SafetyStop("oops")


def test_version_1_clients_are_served_as_before(serve: Any, backend: Backend) -> None:
    line = Line(serve().url)
    hello(line, 1)
    line.send({"id": 2, "type": "handover", "params": PARAMS, "seed": 7})
    reply = line.read()
    assert reply["type"] == "result" and "key" not in reply and "applied" not in reply
    backend.raise_ = RuntimeError("driver gone")
    line.send({"id": 3, "type": "handover", "params": PARAMS, "seed": 7})
    assert line.read()["error"] == "robot_error"
    line.close()


def test_a_version_1_server_and_the_client_fall_back(backend: Backend) -> None:
    with RobotServer(backend, versions=(1,)) as srv:
        serve_in_thread(srv)
        remote = RemoteRobot(parse_address(srv.url))
        assert remote.version == 1
        result = remote.handover_request(HandoverRequest(PRACTICE, PersonTiming(), 3, "k"))
        assert result.success
        assert remote.provenance()["protocol"] == 1
        remote.close()
        srv.shutdown()


def test_what_the_server_cannot_serve_is_answered_not_crashed(serve: Any) -> None:
    srv = serve()
    line = Line(srv.url)
    assert line.ask(b"[" * 50_000 + b"\n")["error"] == "bad_json"
    assert line.ask(b'{"id": NaN, "type": "hello", "protocol": 2}\n') == {
        "id": None,
        "type": "error",
        "error": "bad_json",
        "message": "not a line of JSON (NaN is not JSON)",
    }
    hello(line)
    far = line.ask(handover(2, "k/1", v_max=50.0))
    assert far["error"] == "bad_request" and "params.v_max" in far["message"]
    assert line.ask(handover(3, "k/1", v_max=0.0))["error"] == "bad_request"
    assert line.ask({"id": 4, "type": "handover", "params": PARAMS, "seed": 7})["error"] == (
        "bad_request"
    )  # version 2 without a key
    assert hello(line)["type"] == "hello"  # and it answers on
    line.close()


def test_a_strict_server_refuses_what_comes_before_hello(serve: Any) -> None:
    line = Line(serve(strict=True).url)
    assert line.ask({"id": 1, "type": "workspace"})["error"] == "hello_first"
    assert hello(line)["type"] == "hello"
    assert line.ask({"id": 2, "type": "workspace"})["type"] == "workspace"
    line.close()


def test_connections_past_the_limit_are_told_and_closed(serve: Any) -> None:
    srv = serve(max_connections=2)
    lines = [Line(srv.url) for _ in range(2)]
    for line in lines:
        hello(line)
    extra = Line(srv.url)
    assert extra.read()["error"] == "too_many_connections"
    assert extra.file.readline() == b""
    extra.close()
    lines[0].close()
    deadline = time.monotonic() + 10
    while srv.connections > 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    fresh = Line(srv.url)
    assert hello(fresh)["type"] == "hello"
    for line in (fresh, lines[1]):
        line.close()


def test_an_idle_connection_is_closed(serve: Any) -> None:
    srv = serve(idle_timeout=0.2)
    line = Line(srv.url)
    hello(line)
    assert line.file.readline() == b""  # closed by the server, not held forever
    line.close()


def ask(line: Line, message: dict[str, Any]) -> dict[str, Any]:
    """A handover's reply, past its progress messages."""
    line.send(message)
    return line.result(message["id"])[0]


def test_version_3_lists_the_controls_and_carries_them_by_name(
    serve: Any, backend: Backend
) -> None:
    from opto_cli.robot.controls import CONTROLS, NAMES

    srv = serve(controls=NAMES, defaults={"release_delay": 0.5})
    line = Line(srv.url)
    reply = hello(line, 3)
    assert reply["protocol"] == 3 and reply["echo"] == list(NAMES)
    listed = {c["name"]: c for c in reply["controls"]}
    assert list(listed) == list(NAMES)
    assert listed["release_delay"] == {"name": "release_delay", "unit": "s", "range": [0.0, 60.0]}
    assert listed["v_max"]["range"] == simulated_workspace()["ranges"]["v_max"]
    assert all(listed[n]["unit"] == CONTROLS[n].unit for n in NAMES)
    seven = PARAMS | {"release_delay": 0.2, "retract_speed": 0.6}
    line.send({**handover(2, "k3"), "params": seven})
    answer, _ = line.result(2)
    assert answer["type"] == "result" and answer["applied"] == seven
    assert backend.runs[-1].params == Controls(seven)
    missing = ask(line, {**handover(3, "k4"), "params": PARAMS})
    assert missing["error"] == "bad_request" and "release_delay" in missing["message"]
    extra = ask(line, {**handover(4, "k5"), "params": seven | {"grip_width": 1.0}})
    assert extra["error"] == "bad_request" and "grip_width" in extra["message"]
    outside = ask(line, {**handover(5, "k6"), "params": seven | {"release_delay": 61.0}})
    assert outside["error"] == "bad_request" and "release_delay" in outside["message"]
    # version 2 on the same server: the paper's five, the rest at the server's defaults
    assert hello(line, 2)["echo"] == list(PARAMETERS) and "controls" not in hello(line, 2)
    two = ask(line, handover(6, "k7"))
    assert two["applied"] == PARAMS
    assert backend.runs[-1].params == Controls(PARAMS | {"release_delay": 0.5})
    line.close()


def test_a_backend_that_names_no_controls_is_served_with_the_paper_five(serve: Any) -> None:
    reply = hello(Line(serve().url), 3)
    assert [c["name"] for c in reply["controls"]] == list(PARAMETERS)
    with pytest.raises(ValueError, match="grip_width"):
        RobotServer(Backend(), controls=(*PARAMETERS, "grip_width"))


@pytest.mark.parametrize(("version", "said"), [(3, "finishing"), (2, "stopping")])
def test_an_arm_that_cannot_stop_mid_handover_says_it_finishes(
    serve: Any, backend: Backend, version: int, said: str
) -> None:
    """A cancel to an arm that goes on is answered `finishing` (version 3): the client is never
    told the arm stops when it does not. Version 2 has only `stopping`."""
    backend.stops_mid_handover = False
    srv = serve()
    backend.hold.clear()
    line = Line(srv.url)
    hello(line, version)
    line.send(handover(2, "k/1"))
    assert backend.started.wait(10)
    line.send({"id": 3, "type": "cancel", "key": "k/1"})
    answer = line.read()
    while answer.get("type") == "progress":
        answer = line.read()
    assert answer == {"id": 3, "type": "cancel", "key": "k/1", "state": said}
    backend.hold.set()
    result = line.read()
    assert result["id"] == 2 and result["type"] == "result"  # its own result follows


def _serving(*, hup_ignored: bool) -> tuple[subprocess.Popen[str], str]:
    """`opto robot serve --port 0` as a process, started as a shell would start it (under
    `nohup` when `hup_ignored`), and the address it printed."""

    def as_a_shell_starts_it() -> None:  # an xdist worker ignores SIGINT: a child inherits that
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)
        if hup_ignored:
            signal.signal(signal.SIGHUP, signal.SIG_IGN)

    opto = str(Path(sys.executable).parent / "opto")
    proc = subprocess.Popen(
        [opto, "robot", "serve", "--port", "0", "--no-journal"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=as_a_shell_starts_it,
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()
    found = re.search(r"on (tcp://\S+) ", first)
    assert found, first + proc.communicate(timeout=30)[0]
    return proc, found.group(1)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_the_server_as_ctrl_c_does(sig: signal.Signals) -> None:
    """`kill`, a closed terminal or a service manager stop `opto robot serve` (and `ros-bridge`,
    the same code) as Ctrl-C does: "Stopped.", exit 0, no traceback (the handover in flight
    cancelled first: `stop_handovers`)."""
    proc, _ = _serving(hup_ignored=False)
    proc.send_signal(sig)
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "Stopped." in out and "Traceback" not in out, out


@pytest.mark.slow
def test_a_server_under_nohup_rides_out_sighup() -> None:
    """Started with SIGHUP ignored (`nohup opto robot serve &`), the server keeps it ignored:
    after a SIGHUP it still answers; SIGTERM then stops it cleanly."""
    proc, url = _serving(hup_ignored=True)
    try:
        proc.send_signal(signal.SIGHUP)
        line = Line(url)
        assert hello(line)["type"] == "hello"
        line.close()
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGTERM)
        out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert "Stopped." in out and "Traceback" not in out, out
