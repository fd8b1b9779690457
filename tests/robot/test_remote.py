"""A session through the robot protocol: the same data as the built-in simulated Sawyer, a lost
robot pauses the session, and --resume finishes it with nothing lost or repeated."""

from __future__ import annotations

import csv
import json
import re
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot import SIMULATED_SAWYER, Robot, RobotConnectionError
from opto_cli.robot.control import HandoverControl
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.server import RobotServer, serve_in_thread, simulated_workspace
from opto_cli.robot.sim import SimRobot
from opto_cli.robot.types import Controls, HandoverRequest, HandoverResult, PersonTiming
from opto_cli.session import Outcome, run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import ACTIVITIES, CHOICES, EVENTS_TABLE, HANDOVERS, TUNED

ROOT = Path(__file__).resolve().parents[2]
WALL_CLOCK = ("started_at", "answered_at")
SEED = 3
runner = CliRunner()


def short_protocol_text() -> str:
    """The paper's protocol with no practice, speed alone tuned and one evaluation trial."""
    text = (ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8")
    text = text.replace("before = 5\nafter = 5", "before = 0\nafter = 0")
    text = text.replace('order = ["v_max", "x", "y", "z", "f_min"]', 'order = ["v_max"]')
    text = re.sub(
        r"trials = \[.*?\n\]",
        'trials = [\n  { parameter = "v_max", steps = "2" },\n]',
        text,
        flags=re.S,
    )
    assert 'order = ["v_max"]' in text and "before = 0" in text
    return text


@pytest.fixture
def short(tmp_path: Path) -> Protocol:
    path = tmp_path / "short.toml"
    path.write_text(short_protocol_text(), encoding="utf-8")
    return load_protocol(path)


@pytest.fixture
def server(robot: SimRobot) -> Iterator[RobotServer]:
    with RobotServer(robot, name=SIMULATED_SAWYER, workspace=simulated_workspace()) as srv:
        serve_in_thread(srv)
        yield srv
        srv.shutdown()


def robot_key(session: Path, row: dict[str, str]) -> str:
    """The key the session sent a robot server for `row`: its session segment carries the
    session's random id (session.json `id`)."""
    token = json.loads((session / "session.json").read_text())["id"]
    assert re.fullmatch(r"[0-9a-f]{12}", token), token
    key = "/".join(row[c] for c in ("phase", "parameter", "comparison", "trial", "slot", "attempt"))
    return f"{session.parent.name}/{session.name}-{token}/{key}"


def table(session: Path, name: str) -> list[dict[str, str]]:
    path = session / name
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return [{k: v for k, v in row.items() if k not in WALL_CLOCK} for row in csv.DictReader(f)]


def same_data(a: Path, b: Path) -> None:
    for name in (HANDOVERS, ACTIVITIES, CHOICES, TUNED):
        rows = table(a, name)
        assert rows == table(b, name), name
        assert rows or name == ACTIVITIES, f"{name} is empty"
    assert table(a, ACTIVITIES)


def simulated(short: Protocol, data: Path, **kwargs: Any) -> Outcome:
    """The short protocol with simulated participant P1 (seed 3), on the robot `kwargs` name."""
    who = participant.draw(short, SEED)
    return run_session(short, data, "P1", lambda skip: SimulatedAnswers(who), seed=SEED, **kwargs)


@pytest.mark.slow
def test_a_session_through_the_server_matches_the_built_in_robot(
    short: Protocol, server: RobotServer, tmp_path: Path
) -> None:
    simulated(short, tmp_path / "local")
    result = runner.invoke(
        app,
        [
            "run", "--participant", "P1", "--simulated", "--seed", str(SEED),
            "--protocol", str(short.path), "--data", str(tmp_path / "remote"),
            "--robot", server.url,
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "Session complete" in result.output
    same_data(tmp_path / "local" / "P1" / "S1", tmp_path / "remote" / "P1" / "S1")
    meta = json.loads((tmp_path / "remote" / "P1" / "S1" / "session.json").read_text())
    assert meta["robot_backend"] == "tcp"
    assert meta["robot"] == f"{SIMULATED_SAWYER} via {server.url}"
    local = json.loads((tmp_path / "local" / "P1" / "S1" / "session.json").read_text())
    assert (local["robot"], local["robot_backend"]) == (SIMULATED_SAWYER, "simulated")


class Stall(Robot):
    """A robot that runs `inner` until handover `at`, where it hangs (a server about to die)."""

    def __init__(self, inner: Robot, at: int) -> None:
        self.inner = inner
        self.at = at
        self.calls = 0
        self.stalled = threading.Event()
        self.release = threading.Event()

    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        self.calls += 1
        if self.calls == self.at:
            self.stalled.set()
            self.release.wait(30)
            raise RuntimeError("released after the test")
        return self.inner.handover(params, person, seed)

    def close(self) -> None: ...
    def __enter__(self) -> Stall:
        return self

    def __exit__(self, *exc: object) -> None: ...


@pytest.mark.slow
def test_a_server_killed_mid_handover_pauses_and_resume_finishes(
    short: Protocol, robot: SimRobot, tmp_path: Path
) -> None:
    simulated(short, tmp_path / "reference")
    stall = Stall(robot, at=4)
    dying = RobotServer(stall, name=SIMULATED_SAWYER)  # type: ignore[arg-type]
    serve_in_thread(dying)
    url = dying.url
    port = dying.server_address[1]

    def kill() -> None:
        assert stall.stalled.wait(60)
        dying.shutdown()
        dying.server_close()
        dying.drop_connections()

    killer = threading.Thread(target=kill, daemon=True)
    killer.start()
    data = tmp_path / "data"
    remote = lambda config, gui=False: RemoteRobot(parse_address(url))
    outcome = simulated(short, data, robot_factory=remote)
    killer.join(10)
    stall.release.set()
    assert outcome.status == "paused"
    assert "the robot connection was lost" in outcome.message
    assert f"--resume --robot {url}" in outcome.message
    session = data / "P1" / "S1"
    assert json.loads((session / "session.json").read_text())["status"] == "paused"
    assert len(table(session, HANDOVERS)) == 3  # the fourth was in flight: not recorded
    pause = table(session, EVENTS_TABLE)[-1]
    assert pause["event"] == "pause" and "robot connection was lost" in pause["detail"]

    with pytest.raises(OptoError, match="cannot connect to the robot server"):
        simulated(short, data, robot_factory=remote, resume=True)  # the robot is still down
    assert json.loads((session / "session.json").read_text())["status"] == "paused"

    keys: list[str] = []
    with RobotServer(Keys(robot, keys), "127.0.0.1", port, name=SIMULATED_SAWYER) as back:
        serve_in_thread(back)  # restarted without its record: the fourth key is forgotten
        resumed = simulated(short, data, robot_factory=remote, resume=True)
        back.shutdown()
    assert resumed.status == "complete"
    rows = table(session, HANDOVERS)
    reference = table(tmp_path / "reference" / "P1" / "S1", HANDOVERS)
    assert rows[:3] == reference[:3]
    lost = rows[3]  # recorded as an attempt whose end is unknown, and never sent again
    assert (lost["failure"], lost["attempt"], lost["peak_speed"]) == ("unknown", "1", "")
    old_key = robot_key(session, lost)
    assert old_key not in keys and len(keys) == len(set(keys)) == len(rows) - 4
    again = rows[4]  # the same handover under a new attempt key
    assert (again["comparison"], again["slot"], again["attempt"]) == (lost["comparison"], "1", "2")
    failed = [e for e in table(session, EVENTS_TABLE) if e["event"] == "failed"]
    assert failed[-1]["detail"].startswith("handover 4: unknown (in flight when the session")


class Keys:
    """A backend that runs `robot` and notes each key it is sent."""

    stops_mid_handover = False

    def __init__(self, robot: Robot, keys: list[str]) -> None:
        self.robot, self.keys = robot, keys

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        self.keys.append(request.key)
        return self.robot.handover(request.params, request.person, request.seed)

    def safety(self) -> None:
        return None


def test_a_durable_record_answers_the_key_in_flight_after_a_restart_never_runs_it_again(
    short: Protocol, tmp_path: Path
) -> None:
    fake = FakeRobot()
    journal = tmp_path / "journal.jsonl"
    keys: list[str] = []

    class Dies(RobotServer):
        """Runs handover 3 and records it, then dies before its reply goes out."""

        def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
            reply = super().reply_to(message, conn)
            if reply.get("type") == "result" and len(keys) == 3:
                self.drop_connections()
            return reply

    dying = Dies(Keys(fake, keys), journal=journal)
    serve_in_thread(dying)
    port = dying.server_address[1]
    address = parse_address(dying.url)
    remote = lambda config, gui=False: RemoteRobot(address)
    paused = simulated(short, tmp_path / "data", robot_factory=remote)
    dying.shutdown()
    dying.server_close()
    assert paused.status == "paused" and "connection was lost" in paused.message
    session = tmp_path / "data" / "P1" / "S1"
    assert len(table(session, HANDOVERS)) == 2
    with RobotServer(Keys(fake, keys), "127.0.0.1", port, journal=journal) as back:
        serve_in_thread(back)
        with RemoteRobot(address) as said:
            assert said.key_holder().record == "durable"
        resumed = simulated(short, tmp_path / "data", robot_factory=remote, resume=True)
        back.shutdown()
    assert resumed.status == "complete", resumed.message
    assert len(keys) == len(set(keys)) == len(table(session, HANDOVERS))  # the third ran once
    with RobotServer(FakeRobot()) as clean:  # type: ignore[arg-type]
        serve_in_thread(clean)
        simulated(
            short,
            tmp_path / "clean",
            robot_factory=lambda c, gui=False: RemoteRobot(parse_address(clean.url)),
        )
        clean.shutdown()
    assert table(session, HANDOVERS) == table(tmp_path / "clean" / "P1" / "S1", HANDOVERS)


class Hang(Robot):
    def __init__(self) -> None:
        self.release = threading.Event()

    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        self.release.wait(30)
        raise RuntimeError("released")

    def close(self) -> None: ...
    def __enter__(self) -> Hang:
        return self

    def __exit__(self, *exc: object) -> None: ...


def test_a_handover_timeout_pauses_the_session_and_never_hangs(
    short: Protocol, tmp_path: Path
) -> None:
    hang = Hang()
    with RobotServer(hang) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        address = parse_address(f"{srv.url}?handover_timeout=0.3")
        outcome = simulated(
            short, tmp_path, robot_factory=lambda config, gui=False: RemoteRobot(address)
        )
        hang.release.set()
        srv.shutdown()
    assert outcome.status == "paused"
    assert "sent no reply to the handover request within 0.3 s" in outcome.message


def test_errors_a_user_can_fix(short: Protocol, tmp_path: Path) -> None:
    for bad in ("tcp://localhost", "http://x:1", "tcp://x:1?handover_timeout=0", "tcp://x:1?x=1"):
        with pytest.raises(OptoError, match="robot address"):
            parse_address(bad)
    address = parse_address("tcp://127.0.0.1:9?connect_timeout=1.5&handover_timeout=30")
    assert (address.connect_timeout, address.handover_timeout) == (1.5, 30.0)
    with RobotServer(FakeRobot()) as srv:  # type: ignore[arg-type]
        port = srv.server_address[1]
    with pytest.raises(RobotConnectionError, match="cannot connect"):
        simulated(
            short,
            tmp_path,
            robot_factory=lambda config, gui=False: RemoteRobot(
                parse_address(f"tcp://127.0.0.1:{port}")
            ),
        )
    assert not (tmp_path / "P1").exists() or not any((tmp_path / "P1").glob("S*"))
    result = runner.invoke(app, ["run", "--participant", "P1", "--robot", "ftp://x"])
    assert result.exit_code == 2 and "is not a robot" in result.output
    result = runner.invoke(app, ["run", "--participant", "P1", "--robot-log", "x.txt"])
    assert result.exit_code == 2 and "--robot-log needs --robot manual" in result.output


def test_the_server_answers_what_it_cannot_read_with_an_error(tmp_path: Path) -> None:
    with RobotServer(FakeRobot(), name="fake") as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        remote = RemoteRobot(parse_address(srv.url))
        assert remote.robot_name == "fake" and "timeline" in remote.capabilities
        with pytest.raises(RobotConnectionError, match="bad_request"):
            remote._call({"type": "handover", "seed": 1}, 5)
        with pytest.raises(RobotConnectionError, match="unknown_type"):
            remote._call({"type": "dance"}, 5)
        result = remote.handover(
            Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming(), 5
        )
        assert result.success and result.timeline
        assert remote.workspace()["statement"] == "not stated"
        remote.close()
        srv.shutdown()


class Tampers(RobotServer):
    """Changes one field of every handover reply (a lab's first adapter, one mistake)."""

    def __init__(self, tamper: Any, **kwargs: Any) -> None:
        super().__init__(FakeRobot(), **kwargs)  # type: ignore[arg-type]
        self.tamper = tamper

    def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
        reply = super().reply_to(message, conn)
        if reply.get("type") == "result":
            self.tamper(reply)
        return reply


def _set(path: str, value: Any) -> Any:
    def tamper(reply: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node = reply
        for name in parents:
            node = node[name]
        node[last] = value

    return tamper


def test_the_client_refuses_a_reply_that_is_not_the_result_asked_naming_the_field() -> None:
    from opto_cli.robot.remote import RejectedReplyError
    from opto_cli.robot.types import HandoverRequest

    cases = {
        "type": _set("type", "workspace"),
        "id": _set("id", 99),
        "key": _set("key", "someone/else"),
        "applied.v_max": _set("applied.v_max", 0.3),
        "result.target": _set("result.target", [1.0, 0.0, 0.25]),
        "result.peak_speed": _set("result.peak_speed", 100.0),
        "result.release_force": _set("result.release_force", -5.0),
        "result.duration": _set("result.duration", 1e308),
        "result.reached": _set("result.reached", [1.0, 0.0, 0.25]),
    }
    request = HandoverRequest(
        Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming(), 5, "k/1"
    )
    for field, tamper in cases.items():
        with Tampers(tamper) as srv:
            serve_in_thread(srv)
            remote = RemoteRobot(parse_address(srv.url))
            with pytest.raises(RejectedReplyError, match="cannot accept") as caught:
                remote.handover_request(request)
            assert caught.value.field == field
            remote.close()
            srv.shutdown()


def test_a_reply_that_trickles_in_is_held_to_the_deadline_in_all() -> None:
    import contextlib
    import socket
    import time

    from opto_cli.robot.remote import DeadlineError

    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def drip() -> None:
        conn, _ = listener.accept()
        f = conn.makefile("rb")
        f.readline()
        conn.sendall(
            b'{"id":1,"type":"hello","protocol":2,"robot":"drip","capabilities":[],'
            b'"workspace":{"statement":"any"}}\n'
        )
        f.readline()
        with contextlib.suppress(OSError):
            for _ in range(100):  # a byte every 0.1 s: never a whole line
                conn.sendall(b" ")
                time.sleep(0.1)
        conn.close()

    threading.Thread(target=drip, daemon=True).start()
    remote = RemoteRobot(parse_address(f"tcp://127.0.0.1:{port}?handover_timeout=0.5"))
    started = time.monotonic()
    with pytest.raises(DeadlineError, match=r"within 0\.5 s"):
        remote.handover(Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming(), 5)
    assert time.monotonic() - started < 5  # the trickle did not extend it (0.5 s + cancel)
    listener.close()


def test_the_session_sends_each_handover_its_own_stable_key(
    short: Protocol, tmp_path: Path
) -> None:

    keys: list[str] = []
    fake = FakeRobot()

    class Keys:
        stops_mid_handover = False

        def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
            keys.append(request.key)
            return fake.handover(request.params, request.person, request.seed)

        def safety(self) -> None:
            return None

    with RobotServer(Keys()) as srv:
        serve_in_thread(srv)
        address = parse_address(srv.url)
        outcome = simulated(
            short, tmp_path, robot_factory=lambda config, gui=False: RemoteRobot(address)
        )
        first = len(keys)
        other = simulated(  # another study's P1/S1 on the same server: none of its keys again
            short, tmp_path / "other", robot_factory=lambda config, gui=False: RemoteRobot(address)
        )
        srv.shutdown()
    assert outcome.status == other.status == "complete"
    rows = table(tmp_path / "P1" / "S1", HANDOVERS)
    assert len(keys[:first]) == len(set(keys[:first])) == len(rows)
    assert keys[:first] == [robot_key(tmp_path / "P1" / "S1", row) for row in rows]
    again = table(tmp_path / "other" / "P1" / "S1", HANDOVERS)
    assert keys[first:] == [robot_key(tmp_path / "other" / "P1" / "S1", row) for row in again]
    assert not set(keys[:first]) & set(keys[first:])  # each handover ran, none answered `repeated`


def test_the_client_takes_the_controls_a_protocol_3_server_lists() -> None:
    """Version 3: the listed controls opto knows, their ranges, every one carried and echoed;
    version 2: the paper's five; an unsound list refuses the server at hello."""
    from opto_cli.robot.controls import NAMES, PAPER

    fake = FakeRobot()
    with RobotServer(fake, name="fake", controls=NAMES) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        with RemoteRobot(parse_address(srv.url)) as robot:
            assert robot.version == 3 and robot.controls == NAMES
            assert robot.control_ranges["release_delay"] == (0.0, 60.0)
            asked = Controls(release_delay=0.2, retract_speed=0.6)
            assert robot.handover(asked, PersonTiming(), 1).success
            run = robot.provenance()
            assert [c["name"] for c in run["controls"]] == list(NAMES)
            assert run["echo"] == list(NAMES)
        srv.shutdown()
    with RobotServer(fake, name="fake", versions=(1, 2)) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        with RemoteRobot(parse_address(srv.url)) as robot:
            assert robot.version == 2 and robot.controls == PAPER and not robot.control_ranges
            assert "controls" not in robot.provenance()
        srv.shutdown()

    class Twice(RobotServer):
        def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
            reply = super().reply_to(message, conn)
            if reply.get("type") == "hello" and "controls" in reply:
                reply["controls"].append(reply["controls"][0])
            return reply

    with Twice(fake, name="fake") as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        with pytest.raises(RobotConnectionError, match="v_max' is listed twice"):
            RemoteRobot(parse_address(srv.url))
        srv.shutdown()
