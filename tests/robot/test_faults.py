"""A session against robot servers that each break the protocol one way: it pauses (or refuses
to start), and never records the fault as a success. An e-stop pauses it until the experimenter
confirms the robot is clear; a reply lost after the arm moved never runs that handover twice."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot import remote, stopped_result
from opto_cli.robot.control import HandoverControl, SafetyStop
from opto_cli.robot.remote import RemoteRobot, parse_address
from opto_cli.robot.server import RobotServer, serve_in_thread
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.session import Outcome, run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.testing.broken_servers import SESSION_FAULTS, STOPS, FaultyServer, Practice
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import ACTIVITIES, CHOICES, EVALUATION, EVENTS_TABLE, HANDOVERS, TUNED
from tests.robot.test_remote import short_protocol_text, table

SEED = 3
NEVER = Practice(v_max=-1.0, f_min=-1.0)  # the faults that spare the practice value spare none
runner = CliRunner()


@pytest.fixture
def short(tmp_path: Path) -> Protocol:
    path = tmp_path / "short.toml"
    path.write_text(short_protocol_text(), encoding="utf-8")
    return load_protocol(path)


def session(
    short: Protocol, data: Path, url: str | None, *, resume: bool = False, **kwargs: Any
) -> Outcome:
    who = participant.draw(short, SEED)
    factory = None
    if url is not None:
        address = parse_address(url)
        factory = lambda config, gui=False: RemoteRobot(address, config.reach_tolerance)
    return run_session(
        short,
        data,
        "P1",
        lambda skip: SimulatedAnswers(who),
        seed=SEED,
        resume=resume,
        robot_factory=factory,
        **kwargs,
    )


@pytest.fixture
def faulty() -> Iterator[Any]:
    started: list[RobotServer] = []

    def start(fault: str, **kwargs: Any) -> FaultyServer:
        kwargs.setdefault("practice", NEVER)
        srv = FaultyServer(fault, FakeRobot(), **kwargs)
        serve_in_thread(srv)
        started.append(srv)
        return srv

    yield start
    for srv in started:
        srv.shutdown()
        srv.server_close()


@pytest.mark.parametrize("version", [2, 1])
@pytest.mark.parametrize("fault", SESSION_FAULTS)
def test_a_fault_pauses_the_session_and_is_never_a_success(
    fault: str,
    version: int,
    short: Protocol,
    faulty: Any,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    if fault in ("capped", "other_key", "repeats_unseen") and version == 1:
        pytest.skip("a protocol 2 fault")
    if fault == "drip":  # dripping, it never answers the cancel: its grace is only waited out
        monkeypatch.setattr(remote, "CANCEL_GRACE", 0.25)
    srv = faulty(fault, versions=(version,), after=2)
    url = f"{srv.url}?handover_timeout=1"
    try:
        outcome = session(short, tmp_path, url)
    except OptoError as exc:  # refused before anything ran: the robot cannot run the study
        assert fault in ("narrow", "capped"), exc
        assert "lacks part of the protocol's" in str(exc)
        assert not list(tmp_path.glob("P1/S*"))
        return
    assert outcome.status == "paused", (fault, outcome.message)
    rows = table(tmp_path / "P1" / "S1", HANDOVERS)
    good = 2 if fault in (*STOPS, "reset") else 0  # handovers before the fault shows
    assert [r["success"] for r in rows[:good]] == ["true"] * good
    assert all(r["success"] == "false" for r in rows[good:]), fault
    assert len(rows) <= good + 1  # paused at once
    pause = table(tmp_path / "P1" / "S1", EVENTS_TABLE)[-1]
    assert pause["event"] == "pause"
    if fault == "estop":
        assert rows[-1]["failure"] == ("estop" if version == 2 else "fault")
        assert pause["detail"].startswith("safety stop:")
    elif fault in STOPS:
        assert rows[-1]["failure"] == STOP_ROWS[fault][version - 1], rows[-1]
        assert pause["detail"].startswith(f"safety stop: {STOP_CODES[fault][version - 1]} "), pause
    elif fault in ("reset", "drip"):
        assert len(rows) == good  # nothing of the handover in flight
        assert pause["detail"].startswith("the robot connection was lost:")
    else:
        assert rows[-1]["failure"] == "rejected"
        assert rows[-1]["peak_speed"] == "" and rows[-1]["reached_x"] == ""
        assert pause["detail"].startswith("the robot's result was rejected:")


def test_a_robot_that_echoes_what_it_says_it_measures_pauses_the_session(
    short: Protocol, faulty: Any, tmp_path: Path
) -> None:
    """A server that says `measured` and reports exactly the V_max and F_min asked: the third
    success in a row is refused (rejected, never a success) and the session pauses naming it;
    the two successes before it stand recorded without measurements (an echo is none)."""
    srv = faulty("echoed")
    outcome = session(short, tmp_path, srv.url)
    assert outcome.status == "paused", outcome.message
    rows = table(tmp_path / "P1" / "S1", HANDOVERS)
    assert [r["success"] for r in rows] == ["true", "true", "false"]
    assert rows[-1]["failure"] == "rejected"
    measured = ("peak_speed", "release_force", "reached_x", "reached_y", "reached_z")
    assert [[r[c] for c in measured] for r in rows] == [[""] * 5] * 3, rows
    pause = table(tmp_path / "P1" / "S1", EVENTS_TABLE)[-1]
    assert pause["event"] == "pause" and "echoed, not measured" in pause["detail"], pause


STOP_ROWS = {  # each stop's handovers.csv failure, protocol 1 and 2
    "estop": ("fault", "estop"),
    "estop_error": ("fault", "controller_fault"),
    "estop_stopped": ("rejected", "rejected"),  # a result that cannot be true: not kept
    "protective_no_trajectory": ("protective_stop", "protective_stop"),
    "halted": ("rejected", "rejected"),
}
STOP_CODES = {  # each stop's session.json robot_stop code, protocol 1 and 2
    **{fault: rows for fault, rows in STOP_ROWS.items() if "rejected" not in rows},
    "estop_stopped": ("fault", "estop"),
    "halted": ("controller_fault", "controller_fault"),
}


@pytest.mark.parametrize("version", [2, 1])
@pytest.mark.parametrize("fault", STOPS)
def test_every_shape_of_safety_stop_waits_for_the_experimenter(
    fault: str, version: int, short: Protocol, faulty: Any, tmp_path: Path
) -> None:
    srv = faulty(fault, versions=(version,), after=2)
    paused = session(short, tmp_path, srv.url)
    assert paused.status == "paused", paused.message
    folder = tmp_path / "P1" / "S1"
    meta = json.loads((folder / "session.json").read_text())
    assert meta["robot_stop"]["code"] == STOP_CODES[fault][version - 1]
    assert meta["robot_stop"]["handover"] == 3
    with RobotServer(FakeRobot(), versions=(version,)) as good:  # type: ignore[arg-type]
        serve_in_thread(good)
        with pytest.raises(OptoError, match="confirm that the robot is clear"):
            session(short, tmp_path, good.url, resume=True)
        refused = run_cli(short, tmp_path, good.url, "--resume")
        assert refused.exit_code == 2 and "--robot-clear" in refused.output, refused.output
        resumed = session(short, tmp_path, good.url, resume=True, robot_clear=True)
        good.shutdown()
    assert resumed.status == "complete", resumed.message
    rows = table(folder, HANDOVERS)
    assert [r["failure"] for r in rows[:3]] == ["", "", STOP_ROWS[fault][version - 1]]
    assert all(r["success"] == "true" for r in rows[3:])
    events = [e["event"] for e in table(folder, EVENTS_TABLE)]
    assert events.index("pause") < events.index("resume") < events.index("robot_clear")
    assert json.loads((folder / "session.json").read_text()).get("robot_stop") is None


class Arm:
    """The fake arm: before handover `stop_at` its e-stop is pressed (`code` estop), or, for
    the reference run, its planner finds no path (no_trajectory): nothing moves either way."""

    stops_mid_handover = False

    def __init__(self, stop_at: int = 0, code: str = "estop") -> None:
        self.robot = FakeRobot()
        self.stop_at = stop_at
        self.code = code
        self.count = 0

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        if self.count == self.stop_at and self.code == "no_trajectory":
            return replace(
                stopped_result(request.params, SafetyStop("estop")), failure="no_trajectory"
            )
        return self.robot.handover(request.params, request.person, request.seed)

    def safety(self) -> SafetyStop | None:
        self.count += 1
        if self.count == self.stop_at and self.code == "estop":
            return SafetyStop("estop", "the e-stop button is pressed")
        return None


def run_cli(short: Protocol, data: Path, url: str, *extra: str) -> Any:
    return runner.invoke(
        app,
        [
            "run", "--participant", "P1", "--simulated", "--seed", str(SEED),
            "--protocol", str(short.path), "--data", str(data), "--robot", url, *extra,
        ],
    )  # fmt: skip


def test_an_estop_mid_tuning_pauses_and_a_confirmed_resume_matches_an_uninterrupted_run(
    short: Protocol, tmp_path: Path
) -> None:
    reference = tmp_path / "reference"  # the same handover fails, recoverably: no pause
    with RobotServer(Arm(stop_at=4, code="no_trajectory")) as srv:
        serve_in_thread(srv)
        assert session(short, reference, srv.url).status == "complete"
        srv.shutdown()

    data = tmp_path / "data"
    with RobotServer(Arm(stop_at=4), name="arm A", firmware="1.0") as srv:
        serve_in_thread(srv)
        result = run_cli(short, data, srv.url)
        srv.shutdown()
    assert result.exit_code == 3, result.output  # paused
    assert "safety stop: estop at handover 4 (the e-stop button is pressed)" in " ".join(
        result.output.split()
    )
    folder = data / "P1" / "S1"
    meta = json.loads((folder / "session.json").read_text())
    assert meta["status"] == "paused"
    assert meta["robot_stop"]["code"] == "estop" and meta["robot_stop"]["handover"] == 4
    rows = table(folder, HANDOVERS)
    assert [r["failure"] for r in rows] == ["", "", "", "estop"]

    with RobotServer(Arm(), name="arm B", firmware="2.0") as srv:
        serve_in_thread(srv)
        with pytest.raises(OptoError, match="confirm that the robot is clear"):
            session(short, data, srv.url, resume=True)
        refused = run_cli(short, data, srv.url, "--resume")  # a script, not confirmed
        assert refused.exit_code == 2 and "--robot-clear" in refused.output
        result = run_cli(short, data, srv.url, "--resume", "--robot-clear")
        srv.shutdown()
    assert result.exit_code == 0, result.output
    meta = json.loads((folder / "session.json").read_text())
    assert meta["status"] == "complete" and meta.get("robot_stop") is None
    for name in (CHOICES, TUNED, EVALUATION, ACTIVITIES):
        assert table(folder, name) == table(reference / "P1" / "S1", name), name
    ours, theirs = table(folder, HANDOVERS), table(reference / "P1" / "S1", HANDOVERS)
    assert (ours[3]["failure"], theirs[3]["failure"]) == ("estop", "no_trajectory")
    ours[3]["failure"] = theirs[3]["failure"]
    assert ours == theirs  # but for the failure's cause, the same handovers
    events = table(folder, EVENTS_TABLE)
    names = [e["event"] for e in events]
    assert names.index("pause") < names.index("resume") < names.index("robot_clear")
    robots = [e["detail"] for e in events if e["event"] == "robot"]
    assert len(robots) == 2 and robots[0].startswith("arm A: address tcp://")
    assert "firmware 1.0" in robots[0] and "firmware 2.0" in robots[1]
    pause = events[names.index("pause")]
    assert pause["detail"].startswith("safety stop: estop at handover 4")
    runs = meta["runs"]
    assert [(r["robot"], r["firmware"]) for r in runs] == [("arm A", "1.0"), ("arm B", "2.0")]
    assert all(r["protocol"] == 3 and r["measured"] and r["backend"] == "tcp" for r in runs)


def test_a_reply_lost_after_the_arm_moved_is_not_run_again_on_resume(
    short: Protocol, tmp_path: Path
) -> None:
    with RobotServer(FakeRobot()) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        clean = session(short, tmp_path / "clean", srv.url)
        srv.shutdown()
    fake = FakeRobot()
    ran: list[str] = []

    class Counts:
        stops_mid_handover = False

        def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
            ran.append(request.key)
            return fake.handover(request.params, request.person, request.seed)

        def safety(self) -> None:
            return None

    class LosesAReply(RobotServer):
        """Runs handover 3, then drops the connection instead of replying (once)."""

        lost = False

        def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
            reply = super().reply_to(message, conn)
            if reply.get("type") == "result" and len(ran) == 3 and not self.lost:
                self.lost = True
                self.drop_connections()
            return reply

    data = tmp_path / "data"
    with LosesAReply(Counts()) as srv:
        serve_in_thread(srv)
        paused = session(short, data, srv.url)
        assert paused.status == "paused" and "connection was lost" in paused.message
        assert len(table(data / "P1" / "S1", HANDOVERS)) == 2
        resumed = session(short, data, srv.url, resume=True)
        srv.shutdown()
    assert resumed.status == "complete"
    assert len(ran) == len(set(ran))  # no key ran twice: the lost one was answered from the record
    folder = data / "P1" / "S1"
    assert len(ran) == len(table(folder, HANDOVERS))
    for name in (HANDOVERS, CHOICES, TUNED, EVALUATION):
        assert table(folder, name) == table(tmp_path / "clean" / "P1" / "S1", name), name
    assert clean.status == "complete"


def test_failures_in_a_row_pause_a_session_a_person_runs(short: Protocol, tmp_path: Path) -> None:
    fails = FakeRobot(fail=lambda params, seed: True)
    answers = tmp_path / "answers.txt"
    answers.write_text("1\n" * 40)
    result = runner.invoke(
        app,
        [
            "run", "--participant", "P1", "--choices", str(answers),
            "--protocol", str(short.path), "--data", str(tmp_path),
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output  # the simulated robot never fails thrice
    with RobotServer(fails) as srv:  # type: ignore[arg-type]
        serve_in_thread(srv)
        result = runner.invoke(
            app,
            [
                "run", "--participant", "P2", "--choices", str(answers),
                "--protocol", str(short.path), "--data", str(tmp_path), "--robot", srv.url,
            ],
        )  # fmt: skip
        srv.shutdown()
    assert result.exit_code == 3, result.output
    assert "3 handovers failed in a row" in " ".join(result.output.split())
    rows = table(tmp_path / "P2" / "S1", HANDOVERS)
    assert [r["failure"] for r in rows] == ["no_release"] * 3


def test_a_protocol_1_server_runs_the_same_session_as_a_protocol_2_one(
    short: Protocol, tmp_path: Path
) -> None:
    outcomes = {}
    for version in (1, 2):
        with RobotServer(FakeRobot(), versions=(version,)) as srv:  # type: ignore[arg-type]
            serve_in_thread(srv)
            outcomes[version] = session(short, tmp_path / str(version), srv.url)
            srv.shutdown()
    assert outcomes[1].status == outcomes[2].status == "complete"
    for name in (HANDOVERS, ACTIVITIES, CHOICES, TUNED, EVALUATION):
        assert table(tmp_path / "1" / "P1" / "S1", name) == table(
            tmp_path / "2" / "P1" / "S1", name
        ), name
    runs = json.loads((tmp_path / "1" / "P1" / "S1" / "session.json").read_text())["runs"]
    assert runs[0]["protocol"] == 1
