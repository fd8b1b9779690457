"""`--robot manual`: the experimenter sets each handover and says how it went; scripted runs read
the outcomes from `--robot-log`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.robot.manual import ManualRobot, RobotLog, describe, parse_outcome
from opto_cli.robot.types import Controls, HandoverResult, PersonTiming
from tests.robot.test_remote import short_protocol_text

runner = CliRunner()


def rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_outcomes_and_the_values_to_set() -> None:
    assert parse_outcome("ok") == parse_outcome("") == parse_outcome("success")
    assert parse_outcome("ok") is not None and parse_outcome("ok").failure is None  # type: ignore[union-attr]
    fault = parse_outcome("fail fault gripper stalled")
    assert fault is not None and (fault.failure, fault.note) == ("fault", "gripper stalled")
    stop = parse_outcome("estop")
    assert stop is not None and stop.failure == "estop"
    assert parse_outcome("drop") is not None
    for bad in ("fail", "fail no_trajectory", "yes", "ok maybe"):
        assert parse_outcome(bad) is None, bad
    text = describe(Controls(v_max=0.45, x=0.9, y=0.075, z=0.25, f_min=17))
    assert "speed 0.45 m/s" in text and "side 0.075 m to the participant's right" in text
    assert "grip 17 N" in text and "height 0.25 m" in text
    assert "participant's left" in describe(Controls(v_max=0.45, x=0.9, y=-0.2, z=0.25, f_min=17))
    assert "centre" in describe(Controls(v_max=0.45, x=0.9, y=0, z=0.25, f_min=17))


def test_at_the_keyboard_it_waits_for_enter_and_asks_again_until_it_understands() -> None:
    typed = iter(["", "maybe", "fault", "the arm stopped"])
    said: list[str] = []
    robot = ManualRobot(ask=lambda prompt: next(typed), say=said.append)
    result = robot.handover(Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming(), 1)
    assert isinstance(result, HandoverResult)
    assert (result.success, result.failure, result.detail) == (False, "fault", "the arm stopped")
    assert result.timeline == () and result.release_force == 0.0
    assert any("'maybe' is not an outcome" in line for line in said)
    ok = ManualRobot(ask=lambda prompt: "", say=said.append).handover(
        Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming(), 1
    )
    assert ok.success and ok.reached == (0.9, 0.0, 0.25)

    def eof(prompt: str) -> str:
        raise EOFError

    with pytest.raises(OptoError, match="end of input"):
        ManualRobot(ask=eof, say=said.append).handover(
            Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17), PersonTiming(), 1
        )


def test_a_robot_log_is_checked_line_by_line(tmp_path: Path) -> None:
    log = tmp_path / "log.txt"
    log.write_text("ok  # first\n\nfail drop\nfail sideways\n", encoding="utf-8")
    with pytest.raises(OptoError, match="line 4: 'fail sideways' is not an outcome"):
        RobotLog(log)
    log.write_text("ok\n", encoding="utf-8")
    with pytest.raises(OptoError, match="already holds 2 handovers"):
        RobotLog(log, skip=2)
    script = RobotLog(log)
    script.take()
    with pytest.raises(OptoError, match="ran out after 1 outcomes"):
        script.take()


def test_a_scripted_manual_session_runs_to_the_end_and_resumes(tmp_path: Path) -> None:
    protocol = tmp_path / "short.toml"
    protocol.write_text(short_protocol_text(), encoding="utf-8")
    data = tmp_path / "data"
    choices = tmp_path / "choices.txt"
    choices.write_text("1\n" * 20, encoding="utf-8")
    log = tmp_path / "log.txt"
    log.write_text("ok\nfail drop gripper slipped\nok\n", encoding="utf-8")
    args = ["run", "--participant", "M1", "--seed", "1", "--data", str(data)]
    args += ["--protocol", str(protocol), "--choices", str(choices), "--robot", "manual"]
    args += ["--robot-log", str(log)]
    first = runner.invoke(app, args, env={"COLUMNS": "120"})
    assert first.exit_code == 2, first.output
    assert "ran out after 3 outcomes" in first.output
    assert "Set the robot: speed 0.1 m/s" in first.output
    session = data / "M1" / "S1"
    assert len(rows(session / "handovers.csv")) == 3

    log.write_text("ok\nfail drop gripper slipped\nok\n" + "ok\n" * 30, encoding="utf-8")
    again = runner.invoke(app, [*args, "--resume"], env={"COLUMNS": "120"})
    assert again.exit_code == 0, again.output
    assert "Session complete" in again.output
    meta = json.loads((session / "session.json").read_text())
    assert meta["status"] == "complete"
    assert meta["robot_backend"] == "manual" and meta["robot"].startswith("manual")
    handovers = rows(session / "handovers.csv")
    assert [h["handover"] for h in handovers] == [str(n) for n in range(1, len(handovers) + 1)]
    assert [h["failure"] for h in handovers].count("drop") == 1
    assert handovers[1]["failure"] == "drop" and handovers[1]["success"] == "false"
    assert handovers[2]["attempt"] == "2"  # the failed pair was shown again
    assert rows(session / "activities.csv") == []  # no timeline is invented
    failed = [e for e in rows(session / "events.csv") if e["event"] == "failed"]
    assert len(failed) == 1 and "drop (gripper slipped)" in failed[0]["detail"]
    for h in handovers:  # set, not measured: the values set are the parameters
        assert [h[c] for c in MEASURED] == [""] * len(MEASURED)
    assert meta["runs"][0]["measured"] is False and meta["runs"][0]["backend"] == "manual"


MEASURED = ("peak_speed", "release_force", "reached_x", "reached_y", "reached_z")


def test_a_fault_the_experimenter_reports_pauses_until_the_robot_is_clear(tmp_path: Path) -> None:
    protocol = tmp_path / "short.toml"
    protocol.write_text(short_protocol_text(), encoding="utf-8")
    data = tmp_path / "data"
    choices = tmp_path / "choices.txt"
    choices.write_text("1\n" * 20, encoding="utf-8")
    log = tmp_path / "log.txt"
    log.write_text("ok\nfail estop arm hit the table\n" + "ok\n" * 30, encoding="utf-8")
    args = ["run", "--participant", "M1", "--seed", "1", "--data", str(data)]
    args += ["--protocol", str(protocol), "--choices", str(choices), "--robot", "manual"]
    args += ["--robot-log", str(log)]
    first = runner.invoke(app, args, env={"COLUMNS": "200"})
    assert first.exit_code == 3, first.output
    assert "safety stop: estop at handover 2 (arm hit the table)" in first.output
    session = data / "M1" / "S1"
    assert [h["failure"] for h in rows(session / "handovers.csv")] == ["", "estop"]
    refused = runner.invoke(app, [*args, "--resume"], env={"COLUMNS": "200"})
    assert refused.exit_code == 2 and "--robot-clear" in refused.output
    again = runner.invoke(app, [*args, "--resume", "--robot-clear"], env={"COLUMNS": "200"})
    assert again.exit_code == 0, again.output
    assert rows(session / "tuned.csv")[0]["parameter"] == "v_max"


def test_the_values_can_go_to_a_second_person_and_the_console_stays_blind(
    tmp_path: Path,
) -> None:
    protocol = tmp_path / "short.toml"
    protocol.write_text(short_protocol_text(), encoding="utf-8")
    choices = tmp_path / "choices.txt"
    choices.write_text("1\n" * 20, encoding="utf-8")
    log = tmp_path / "log.txt"
    log.write_text("ok\n" * 40, encoding="utf-8")
    base = ["run", "--participant", "M1", "--seed", "1", "--protocol", str(protocol)]
    base += ["--choices", str(choices), "--robot-log", str(log)]

    shown = runner.invoke(
        app, [*base, "--data", str(tmp_path / "a"), "--robot", "manual"], env={"COLUMNS": "200"}
    )
    assert shown.exit_code == 0, shown.output
    said = " ".join(shown.output.split())
    assert said.count("A manual evaluation is not blind") == 1
    assert said.index("Evaluation") < said.index("A manual evaluation is not blind")

    values = tmp_path / "second-terminal.txt"
    blind = runner.invoke(
        app,
        [*base, "--data", str(tmp_path / "b"), "--robot", f"manual:{values}"],
        env={"COLUMNS": "200"},
    )
    assert blind.exit_code == 0, blind.output
    assert "Set the robot" not in blind.output and "not blind" not in blind.output
    assert "the values are on" in blind.output
    written = values.read_text(encoding="utf-8")
    handovers = rows(tmp_path / "b" / "M1" / "S1" / "handovers.csv")
    assert written.count("Set the robot: speed") == len(handovers)
    meta = json.loads((tmp_path / "b" / "M1" / "S1" / "session.json").read_text())
    assert meta["runs"][0]["values"] == str(values)

    bad = runner.invoke(app, [*base, "--data", str(tmp_path / "c"), "--robot", "manual:"])
    assert bad.exit_code == 2 and "needs a path" in bad.output
    folder = runner.invoke(
        app, [*base, "--data", str(tmp_path / "c"), "--robot", f"manual:{tmp_path}"]
    )
    assert folder.exit_code == 2 and "cannot be written" in folder.output


def test_p_at_the_manual_prompt_pauses_and_the_handover_runs_again(tmp_path: Path) -> None:
    """`p` at "Press Enter when the handover is done" pauses the session with nothing of that
    handover recorded; the resume asks for it again. The screen never says the robot moves
    on its own: the line before the values to set is "Handover", not "Robot moving"."""
    protocol = tmp_path / "short.toml"
    protocol.write_text(short_protocol_text(), encoding="utf-8")
    data = tmp_path / "data"
    args = ["run", "--participant", "M2", "--seed", "1", "--data", str(data)]
    args += ["--protocol", str(protocol), "--robot", "manual"]
    first = runner.invoke(app, args, input="\np\n", env={"COLUMNS": "120"})  # Enter at the gate
    assert first.exit_code == 3, first.output
    said = " ".join(first.output.split())
    assert "Press Enter when the handover is done (p: pause)" in said
    assert "paused at the manual robot's prompt (this handover runs again on --resume)" in said
    assert "Robot moving" not in said and "Handover · " in said
    session = data / "M2" / "S1"
    assert rows(session / "handovers.csv") == []
    pause = [e for e in rows(session / "events.csv") if e["event"] == "pause"]
    assert pause and "manual robot's prompt" in pause[-1]["detail"]
    typed = "\n" + "\n\n" * 2 + "p\n"  # the gate, two handovers done and successful, a pause
    again = runner.invoke(app, [*args, "--resume"], input=typed, env={"COLUMNS": "120"})
    assert again.exit_code == 3, again.output
    handovers = rows(session / "handovers.csv")
    assert [(h["handover"], h["slot"], h["v_max"]) for h in handovers] == [
        ("1", "1", "0.1"),
        ("2", "2", "0.8"),
    ]  # the paused one asked again, then the pair's second
