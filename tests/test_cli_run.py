"""`opto run`, `opto evaluate` and `opto sessions` through the CLI, with the stand-in robot
(the real simulated Sawyer drives the same commands in test_session_e2e.py)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app

runner = CliRunner()


pytestmark = pytest.mark.usefixtures("fake_robot")  # conftest: no physics here


def opto(*args: str, input: str | None = None):
    return runner.invoke(app, list(args), input=input, env={"COLUMNS": "120"})


@pytest.mark.slow
def test_run_simulated_then_sessions_and_evaluate(data_dir: Path) -> None:
    result = opto(
        "run", "--participant", "CI01", "--simulated", "--seed", "1", "--data", str(data_dir)
    )
    assert result.exit_code == 0, result.output
    assert "Session complete" in result.output
    assert "Tuned handover" in result.output
    assert "Which did the participant prefer?" not in result.output  # nobody was prompted
    listing = opto("sessions", str(data_dir))
    assert listing.exit_code == 0
    assert "CI01" in listing.output and "complete" in listing.output
    again = opto(
        "evaluate", "--participant", "CI01", "--simulated", "--seed", "2", "--data", str(data_dir)
    )
    assert again.exit_code == 0, again.output
    meta = json.loads((data_dir / "CI01" / "S2" / "session.json").read_text())
    assert meta["kind"] == "evaluation"
    lines = opto("sessions", str(data_dir)).output.splitlines()
    evaluation = next(line.split() for line in lines if "S2 eval" in line)
    assert evaluation[3:6] == ["complete", "10", "5"], evaluation  # its trials, not "pairs 0"


def test_run_at_the_keyboard(data_dir: Path) -> None:
    typed = "\n".join(["", "", "yes", "2", "u", "1", "p"]) + "\n"  # Enter at two gates
    result = opto(
        "run", "--participant", "P07", "--data", str(data_dir), "--seed", "4", input=typed
    )
    assert result.exit_code == 3, result.output  # paused at the prompt (p)
    out = result.output
    assert "Which did the participant prefer? [1/2, 0: no preference]" in out
    assert "'yes' is not an answer" in out
    assert "Undid choice 2 on comparison 1" in out
    assert "Session paused" in out
    assert f"To continue: opto run --participant P07 --data {data_dir} --resume" in out
    assert "Read aloud" in out and "We are now tuning how fast" in out
    assert "handover 1 of 2" in out
    resumed = opto(
        "run", "--participant", "P07", "--data", str(data_dir), "--resume", input="\n\np\n"
    )
    assert resumed.exit_code == 3 and "resumed" in resumed.output  # paused again (p)


def test_no_preference_at_the_keyboard(data_dir: Path) -> None:
    typed = "\n".join(["", "", "?", "0", "p"]) + "\n"
    result = opto(
        "run", "--participant", "P07", "--data", str(data_dir), "--seed", "4", input=typed
    )
    assert result.exit_code == 3, result.output
    out = " ".join(result.output.split())
    assert "1 = 0.1 m/s, 2 = 0.8 m/s, 0 = no preference" in out
    assert "0 no preference: the two felt the same" in out  # the help line
    assert "(last choice: 0 (no preference))" in out
    choices = (data_dir / "P07" / "S1" / "choices.csv").read_text().splitlines()
    assert choices[1].startswith("v_max,1,choose,0.1,0.8,0,,")


def test_run_refuses_bad_input_cleanly(data_dir: Path, tmp_path: Path) -> None:
    cases = [
        (["run", "--participant", "../x", "--simulated", "--seed", "1"], "participant id '../x'"),
        (["run", "--participant", "", "--simulated", "--seed", "1"], "participant id is empty"),
        (["run", "--participant", "P1", "--simulated"], "--simulated needs --seed"),
        (
            ["run", "--participant", "P1", "--simulated", "--seed", "1", "--choices", "x.txt"],
            "exclude each other",
        ),
        (["run", "--participant", "P1", "--choices", str(tmp_path / "none.txt")], "cannot be read"),
        (["run", "--participant", "P1", "--resume"], "no unfinished session"),
        (["run", "--participant", "P1", "--protocol", str(tmp_path / "x.toml")], "no such file"),
        (["evaluate", "--participant", "P1"], "no participant P1"),
    ]
    for args, words in cases:
        result = opto(*args, "--data", str(data_dir))
        assert result.exit_code == 2, (args, result.output)
        assert words in result.output, (args, result.output)
        assert "Traceback" not in result.output


@pytest.mark.slow
def test_evaluate_asks_for_the_participant(data_dir: Path) -> None:
    assert (
        opto(
            "run", "--participant", "P2", "--simulated", "--seed", "1", "--data", str(data_dir)
        ).exit_code
        == 0
    )
    result = opto("evaluate", "--simulated", "--seed", "1", "--data", str(data_dir), input="P2\n")
    assert result.exit_code == 0, result.output
    assert "Participant id" in result.output


def test_sessions_of_an_empty_or_missing_folder(tmp_path: Path) -> None:
    assert "No sessions" in opto("sessions", str(tmp_path)).output
    missing = opto("sessions", str(tmp_path / "nope"))
    assert missing.exit_code == 2 and "is not a folder" in missing.output


def test_the_sessions_table_fits_80_columns_with_whole_headers(tmp_path: Path) -> None:
    data = tmp_path / "study"
    shutil.copytree(Path(__file__).parent / "fixtures" / "study", data)
    listing = runner.invoke(app, ["sessions", str(data)], env={"COLUMNS": "80"})
    assert listing.exit_code == 0, listing.output
    lines = listing.output.splitlines()
    header = lines[1].split()
    assert header == [
        "participant", "session", "status", "handovers", "pairs", "min", "answers", "pilot",
        "updated",
    ]  # fmt: skip
    assert max(len(line.rstrip()) for line in lines[1:]) <= 80, listing.output  # title: path
    assert "60 (1" in listing.output and "failed)" in listing.output  # P01: one failed handover
    assert "S2 eval" in listing.output


@pytest.mark.slow
def test_a_second_tuning_needs_new_session_and_says_why(data_dir: Path) -> None:
    args = ("run", "--participant", "P01", "--simulated", "--seed", "1", "--data", str(data_dir))
    assert opto(*args).exit_code == 0
    again = opto(*args)
    assert again.exit_code == 2 and "Traceback" not in again.output
    assert "P01 already has a complete tuning: S1" in again.output
    assert "--new-session" in again.output
    assert not (data_dir / "P01" / "S2").exists()
    reason = opto(*args, "--reason", "x")
    assert reason.exit_code == 2 and "--reason goes with --new-session" in reason.output
    second = opto(*args, "--new-session", "--reason", "the gripper slipped in S1")
    assert second.exit_code == 0, second.output
    meta = json.loads((data_dir / "P01" / "S2" / "session.json").read_text())
    assert meta["new_session"] == {"after": ["S1"], "reason": "the gripper slipped in S1"}
    twin = opto(
        "run", "--participant", "p01", "--simulated", "--seed", "1", "--data", str(data_dir)
    )
    assert twin.exit_code == 2 and "differs only in case from the existing participant P01" in (
        twin.output
    )
    assert sorted(p.name for p in data_dir.iterdir()) == ["P01"]


@pytest.mark.slow
def test_session_length_counts_every_run(data_dir: Path) -> None:
    paused = opto(
        "run", "--participant", "P07", "--data", str(data_dir), "--seed", "4", input="\n\n2\np\n"
    )
    assert paused.exit_code == 3 and "Session paused" in paused.output, paused.output
    meta_path = data_dir / "P07" / "S1" / "session.json"
    meta = json.loads(meta_path.read_text())
    assert meta["status"] == "paused" and meta["elapsed"] < 60
    meta["elapsed"] = 480.0  # as if the first run had taken 8 min at the console
    meta_path.write_text(json.dumps(meta))
    listing = opto("sessions", str(data_dir))
    row = listing.output.splitlines()[3].split()
    assert row[row.index("keyboard") - 1] == "8", listing.output  # the min column
    resumed = opto(
        "run", "--participant", "P07", "--data", str(data_dir), "--simulated", "--seed", "4",
        "--resume",
    )  # fmt: skip
    assert resumed.exit_code == 0 and "Session complete" in resumed.output, resumed.output
    total = json.loads(meta_path.read_text())["elapsed"]
    assert total >= 480.0  # both runs (8 min, or 9 on a slow machine)
    shown = f"{round(total / 60)} min"
    assert f"Session length: {shown} at the console (pauses left out)." in resumed.output, (
        resumed.output
    )


def test_a_resume_at_the_question_shows_the_pair_again(data_dir: Path) -> None:
    args = ("run", "--participant", "P07", "--data", str(data_dir), "--seed", "4")
    paused = opto(*args, input="\n\n2\np\n")  # comparison 1 answered, paused at comparison 2
    assert paused.exit_code == 3 and "Session paused" in paused.output, paused.output
    resumed = opto(*args[:-2], "--resume", input="\n\np\n")
    assert resumed.exit_code == 3, resumed.output  # paused again (p)
    out = resumed.output
    again = out.index("showing the pair again before asking")
    asked = out.index("Which did the participant prefer?")
    assert again < out.index("handover 1 of 2", again) < out.index("handover 2 of 2") < asked
    events = (data_dir / "P07" / "S1" / "events.csv").read_text()
    assert "repeat" in events and "shown again after the resume" in events
    rows = (data_dir / "P07" / "S1" / "handovers.csv").read_text().splitlines()
    header = rows[0].split(",")
    at = {name: header.index(name) for name in ("phase", "comparison", "attempt")}
    second = [r.split(",") for r in rows[1:] if r.split(",")[at["comparison"]] == "2"]
    assert sorted(r[at["attempt"]] for r in second) == ["1", "1", "2", "2"]  # shown twice


def test_a_note_at_a_comparison_is_saved_with_its_pair(data_dir: Path) -> None:
    """A note typed at the pair's prompt is where it was typed: the parameter and the
    comparison (it was saved with the last event's parameter and no comparison)."""
    typed = "\n".join(["", "", "1", "n", "the second felt rushed", "p"]) + "\n"
    result = opto(
        "run", "--participant", "P08", "--data", str(data_dir), "--seed", "4", input=typed
    )
    assert result.exit_code == 3, result.output
    with (data_dir / "P08" / "S1" / "events.csv").open(encoding="utf-8") as handle:
        notes = [row for row in csv.DictReader(handle) if row["event"] == "note"]
    assert [(n["phase"], n["parameter"], n["comparison"], n["detail"]) for n in notes] == [
        ("tuning", "v_max", "2", "the second felt rushed")
    ]
