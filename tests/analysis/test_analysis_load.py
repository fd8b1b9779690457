"""Finding and checking sessions: what a researcher sees when a file or a folder is wrong."""

from __future__ import annotations

import json
import shutil
from decimal import Decimal
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from opto_cli.analysis import load, report, results, select
from opto_cli.analysis.rules import ChoiceLogError, effective_choices
from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import load_protocol
from opto_cli.session.storage import read_rows
from opto_cli.testing import synthetic
from opto_cli.vocab import TUNED

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
STUDY = FIXTURES / "study"
STUDY_PROTOCOL = FIXTURES / "protocol.toml"

runner = CliRunner()


def analyze(*args: str):
    return runner.invoke(app, ["analyze", *args, "--protocol", str(STUDY_PROTOCOL)])


def replace_line(path: Path, line: int, text: str) -> None:
    lines = path.read_text().splitlines(keepends=True)
    lines[line - 1] = text + "\n"
    path.write_text("".join(lines))


def cell(path: Path, line: int, column: str, value: str) -> None:
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    fields = lines[line - 1].split(",")
    fields[header.index(column)] = value
    replace_line(path, line, ",".join(fields))


# --- the undo helper ---------------------------------------------------------------------------


def log(*rows: tuple[str, int, str]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["parameter", "comparison", "action"])


def test_undo_cancels_the_latest_standing_choice_of_its_parameter() -> None:
    frame = log(
        ("v_max", 1, "choose"),
        ("v_max", 2, "choose"),
        ("v_max", 2, "undo"),
        ("v_max", 2, "choose"),
        ("x", 1, "choose"),
        ("x", 2, "choose"),
        ("x", 2, "undo"),
        ("x", 1, "undo"),
        ("x", 1, "choose"),
    )
    kept = effective_choices(frame)
    assert kept.index.tolist() == [0, 3, 8]
    assert kept["comparison"].tolist() == [1, 2, 1]


def test_undo_is_kept_within_its_session() -> None:
    frame = log(("v_max", 1, "choose"), ("v_max", 1, "undo")).assign(session=["S1", "S2"])
    with pytest.raises(ChoiceLogError, match="no choice left to undo") as err:
        effective_choices(frame, by=["session"])
    assert err.value.index == 1


def test_undo_of_another_comparison_is_an_error() -> None:
    with pytest.raises(
        ChoiceLogError, match="comparison 1, but its last standing choice is comparison 2"
    ):
        effective_choices(log(("y", 1, "choose"), ("y", 2, "choose"), ("y", 1, "undo")))


# --- malformed files ---------------------------------------------------------------------------


def test_a_bad_cell_names_the_file_the_row_and_what_is_wrong(make_study) -> None:
    root = make_study("P01", "P02")
    path = root / "P02" / "S1" / "handovers.csv"
    cell(path, 4, "duration", "fast")
    result = analyze(str(root))
    assert result.exit_code == 2
    assert f"{path}: row 3 (line 4): column 'duration': expected a number, got 'fast'" in (
        result.stderr
    )
    assert "Traceback" not in result.output


def test_skip_bad_goes_on_and_says_what_it_skipped(make_study) -> None:
    root = make_study("P01", "P02", "P03")
    cell(root / "P02" / "S1" / "tuned.csv", 3, "value", "0.9.1")
    result = analyze(str(root), "--skip-bad", "--format", "json")
    assert result.exit_code == 0, result.output
    said = " ".join(result.stderr.split())  # a note wraps at the terminal's width
    assert "Skipped P02/S1:" in said and "tuned.csv: row 2 (line 3)" in said
    stats = json.loads(result.stdout)
    assert stats["data"]["participants"] == 2
    assert stats["data"]["skipped"][0]["what"] == "P02/S1"


@pytest.mark.parametrize(
    ("table", "line", "text", "message"),
    [
        ("activities.csv", 3, "1,robot,pick,0", "row 2 (line 3): the row has 4 fields, expected 5"),
        ("activities.csv", 3, "", "row 2 (line 3): the row is empty"),
        ("activities.csv", 1, "handover,who,activity,start,end", "line 1: the header is"),
        ("activities.csv", 2, "1,robot,dance,0,1", "robot activity 'dance' is not one of"),
        ("activities.csv", 2, "1,robot,pick,2,1", "the activity ends (1.0) before it starts"),
        ("activities.csv", 2, "999,robot,pick,0,1", "handover 999 is not in handovers.csv"),
    ],
)
def test_malformed_activities(make_study, table, line, text, message) -> None:
    root = make_study("P01")
    path = root / "P01" / "S1" / table
    replace_line(path, line, text)
    with pytest.raises(OptoError) as err:
        load.load_study(root, protocol=STUDY_PROTOCOL)
    assert str(path) in err.value.message and message in err.value.message


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("success", "yes", "column 'success': expected true or false, got 'yes'"),
        ("phase", "warmup", "phase 'warmup' is not one of"),
        ("attempt", "1.5", "column 'attempt': expected a whole number, got '1.5'"),
        ("started_at", "yesterday", "column 'started_at': expected an ISO 8601 time"),
        ("v_max", "", "column 'v_max': expected a value (a decimal number)"),
        ("failure", "drop", "success is true but failure is 'drop'"),
    ],
)
def test_malformed_handovers(make_study, column, value, message) -> None:
    root = make_study("P01")
    path = root / "P01" / "S1" / "handovers.csv"
    cell(path, 2, column, value)
    with pytest.raises(OptoError) as err:
        load.load_study(root, protocol=STUDY_PROTOCOL)
    assert f"{path}: row 1 (line 2)" in err.value.message and message in err.value.message


def test_an_undo_with_nothing_to_undo_is_malformed(make_study) -> None:
    root = make_study("P01")
    path = root / "P01" / "S1" / "choices.csv"
    first = path.read_text().splitlines()[1].split(",")
    first[2] = "undo"
    lines = path.read_text().splitlines()
    lines.insert(1, ",".join(first))
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(OptoError, match=r"row 1 \(line 2\): undo of v_max with no choice left"):
        load.load_study(root, protocol=STUDY_PROTOCOL)


def test_a_broken_session_json_names_the_file(make_study) -> None:
    root = make_study("P01", "P02")
    (root / "P01" / "S1" / "session.json").write_text("{")
    result = analyze(str(root))
    assert result.exit_code == 2 and "P01/S1/session.json: not valid JSON" in result.stderr
    result = analyze(str(root), "--skip-bad")
    assert result.exit_code == 0 and "Skipped P01/S1:" in result.stderr


# --- which sessions count ----------------------------------------------------------------------


def test_incomplete_sessions_are_left_out_unless_asked_for(make_study) -> None:
    root = make_study("P01", "P02")
    make_study("P03", seed=7, status="aborted", stop_after="tuning")
    result = analyze(str(root), "--format", "json")
    assert result.exit_code == 0
    assert "Left out P03/S1 (aborted: --include-incomplete analyses it)" in result.stderr
    assert json.loads(result.stdout)["data"]["participants"] == 2
    result = analyze(str(root), "--format", "json", "--include-incomplete")
    stats = json.loads(result.stdout)
    assert stats["data"]["participants"] == 3
    # P03 stopped after tuning: tuned, but no second practice block and no evaluation.
    assert stats["tuned"]["v_max"]["n"] == 3 and stats["evaluation"]["score"]["n"] == 2
    assert stats["fluency"]["r_idle"]["after"]["n"] == 2


def test_participants_filter(make_study) -> None:
    root = make_study("P01", "P02", "P03")
    result = analyze(str(root), "--participants", "P01,P03", "--format", "json")
    assert json.loads(result.stdout)["data"]["sessions"] == ["P01/S1", "P03/S1"]
    result = analyze(str(root), "--participants", "P01,P07")
    assert result.exit_code == 2 and "no sessions under" in result.stderr and "P07" in result.stderr


def test_sessions_of_different_protocols_are_refused_together(make_study, tmp_path) -> None:
    root = make_study("P01")
    other = tmp_path / "other.toml"
    other.write_text(STUDY_PROTOCOL.read_text() + "\n# a different file, the same parameters\n")
    synthetic.write_participant(root, load_protocol(other), "P02", 5)
    result = analyze(str(root))
    assert result.exit_code == 2
    assert "run under 2 different protocols" in result.stderr
    assert "P01/S1" in result.stderr and "P02/S1" in result.stderr
    result = runner.invoke(
        app, ["analyze", str(root), "--allow-mixed-protocols", "--format", "json"]
    )
    assert result.exit_code == 0, result.output
    assert len(json.loads(result.stdout)["protocols"]) == 2


def test_mixed_protocols_with_different_ranges_cannot_be_combined(make_study, tmp_path) -> None:
    root = make_study("P01")
    other = tmp_path / "other.toml"
    other.write_text(STUDY_PROTOCOL.read_text().replace('max = "23"', 'max = "25"'))
    synthetic.write_participant(root, load_protocol(other), "P02", 5)
    result = runner.invoke(app, ["analyze", str(root), "--allow-mixed-protocols"])
    assert result.exit_code == 2 and "different parameter ranges" in result.stderr


def test_a_protocol_that_cannot_be_found_asks_for_it(make_study, tmp_path) -> None:
    moved = tmp_path / "moved.toml"
    moved.write_text(STUDY_PROTOCOL.read_text() + "\n# moved\n")
    root = make_study("P01")
    synthetic.write_participant(root, load_protocol(moved), "P02", 5, session_format=1)
    moved.unlink()
    result = runner.invoke(app, ["analyze", str(root), "--participants", "P02"])
    assert result.exit_code == 2
    assert "was not found" in result.stderr and "--protocol FILE" in result.stderr


def test_two_tunings_of_one_participant_are_refused_unless_told_which(make_study) -> None:
    root = make_study("P01", "P02")
    make_study("P01", seed=9)  # a second full run: P01/S2
    with pytest.raises(OptoError, match=r"P01 has 2 tunings: S1 .*, S2") as caught:
        load.load_study(root)
    assert "--use latest" in (caught.value.hint or "")
    latest = load.load_study(root, use="latest")
    assert latest.sessions["session"].tolist() == ["S2", "S1"]  # P01/S2, P02/S1
    assert latest.left_out == ["P01/S1 (another tuning of P01: --use latest uses P01/S2)"]
    first = load.load_study(root, use=select.parse_use("first"))
    assert first.sessions["session"].tolist() == ["S1", "S1"]
    chosen = load.load_study(root, use=select.parse_use("P01/S2"))
    assert chosen.left_out == ["P01/S1 (another tuning of P01: --use P01/S2 uses P01/S2)"]
    for bad in ("P01/S7", "P01/S1,P01/S2", "newest"):
        result = runner.invoke(app, ["analyze", str(root), "--use", bad])
        assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    refused = runner.invoke(app, ["analyze", str(root)])
    assert refused.exit_code == 2 and "P01 has 2 tunings" in refused.stderr


def test_an_evaluation_session_counts_only_with_the_tuning_it_evaluated(make_study) -> None:
    root = make_study("P01")
    tuned = {r["parameter"]: Decimal(r["value"]) for r in read_rows(root / "P01" / "S1", TUNED)}
    synthetic.write_evaluation_session(root, load_protocol(STUDY_PROTOCOL), "P01", 4, tuned)
    make_study("P01", seed=9)  # P01/S3: a second tuning
    later = load.load_study(root, use="latest")
    assert later.sessions["session"].tolist() == ["S3"]
    assert "P01/S2 (evaluates P01/S1, not the tuning used: P01/S3)" in later.left_out
    earlier = load.load_study(root, use="first")
    assert earlier.sessions["session"].tolist() == ["S1", "S2"]
    res = results.analyse(earlier)
    assert res.stats.data.evaluates == {"P01/S2": "P01/S1"}
    text = report.markdown(report.sections(res.stats))
    first_lines = text.split("## Data\n\n", 1)[1].splitlines()
    assert first_lines[0].startswith("Simulated study")
    assert first_lines[2] == "Sessions used (2): P01/S1, P01/S2 (evaluates P01/S1)."
    assert first_lines[4].startswith("Left out (1): P01/S3 (another tuning of P01: --use first")


def test_the_same_session_twice_under_the_folder_is_refused(make_study) -> None:
    root = make_study("P01")
    shutil.copytree(root / "P01", root / "copy" / "P01")
    with pytest.raises(OptoError, match="session P01/S1 is in two folders"):
        load.load_study(root, protocol=STUDY_PROTOCOL)


def test_sessions_are_found_at_any_depth(tmp_path) -> None:
    shutil.copytree(STUDY / "P01", tmp_path / "site_a" / "week1" / "P01")
    shutil.copytree(STUDY / "P02", tmp_path / "site_b" / "P02")
    study = load.load_study(tmp_path, protocol=STUDY_PROTOCOL)
    assert study.participants == ["P01", "P02"]


def test_a_missing_folder_is_a_clear_error(tmp_path) -> None:
    result = runner.invoke(app, ["analyze", str(tmp_path / "nope")])
    assert result.exit_code == 2 and "no such folder" in result.stderr
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["analyze", str(tmp_path / "empty")])
    assert result.exit_code == 2 and "no sessions to analyse" in result.stderr


def test_types_of_the_loaded_tables(fixture_study) -> None:
    h = fixture_study.handovers
    assert h["success"].dtype == bool and h["duration"].dtype == float
    assert str(h["comparison"].dtype) == "Int64" and h["comparison"].isna().any()
    assert h["v_max_text"].iloc[0] == "0.4" and h["v_max"].iloc[0] == 0.4
    assert str(h["started_at"].dtype).startswith("datetime64")
    assert len(fixture_study.choices) < len(fixture_study.choice_log)  # undo rows resolved


def test_an_explicit_protocol_file_with_another_sha256_is_used_and_said(make_study, tmp_path):
    protocol = tmp_path / "study.toml"
    protocol.write_text(STUDY_PROTOCOL.read_text() + "\n# as run\n")
    root = make_study()
    synthetic.write_participant(root, load_protocol(protocol), "P01", 3, session_format=1)
    protocol.write_text(STUDY_PROTOCOL.read_text() + "\n# a comment added after the study\n")
    result = runner.invoke(app, ["analyze", str(root)])
    assert result.exit_code == 2 and "was not found" in result.stderr
    result = runner.invoke(
        app, ["analyze", str(root), "--protocol", str(protocol), "--format", "json"]
    )
    assert result.exit_code == 0, result.output
    notes = json.loads(result.stdout)["data"]["notes"]
    assert any(f"--protocol {protocol} (a different file) gives the parameter" in n for n in notes)


# --- the protocol travels with the session (session.json format 2) ---------------------------


def edit_meta(path: Path, **protocol: str) -> None:
    """Change keys of a session.json's `protocol` record."""
    meta = json.loads(path.read_text())
    meta["protocol"].update(protocol)
    path.write_text(json.dumps(meta, indent=2))


def protocol_copy(tmp_path: Path, note: str) -> Path:
    """A copy of the study's protocol with a sha256 of its own (no other file matches it)."""
    path = tmp_path / "elsewhere" / "as_run.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(STUDY_PROTOCOL.read_text() + f"\n# {note}\n")
    return path


def test_a_format_2_study_needs_no_protocol_file(make_study, tmp_path) -> None:
    path = protocol_copy(tmp_path, "run, then deleted")
    protocol = load_protocol(path)
    root = make_study()
    for n, pid in enumerate(("P01", "P02", "P03"), start=1):
        synthetic.write_participant(root, protocol, pid, n)
    meta = json.loads((root / "P01" / "S1" / "session.json").read_text())
    assert meta["format"] == 2 and meta["protocol"]["text"] == path.read_text()
    path.unlink()
    path.parent.rmdir()
    result = runner.invoke(app, ["analyze", str(root), "--format", "json"])
    assert result.exit_code == 0, result.output
    stats = json.loads(result.stdout)
    assert stats["protocols"] == [{"name": "handover", "sha256": protocol.sha256, "sessions": 3}]
    notes = stats["data"]["notes"]
    assert stats["data"]["participants"] == 3 and notes == [
        f"{select.SIMULATED_STUDY} (not study data)."
    ]
    study = load.load_study(root)
    assert study.protocols[0].source == "session.json"
    assert study.protocols[0].path == str(path)
    assert study.parameters == protocol.parameters and study.order == protocol.order


def test_a_format_1_session_is_analysed_with_the_text_of_a_format_2_one(make_study, tmp_path):
    path = protocol_copy(tmp_path, "both formats")
    protocol = load_protocol(path)
    root = make_study()
    synthetic.write_participant(root, protocol, "P01", 1, session_format=1)
    synthetic.write_participant(root, protocol, "P02", 2)
    path.unlink()
    study = load.load_study(root)
    assert study.participants == ["P01", "P02"]
    assert [(p.sha256, p.sessions, p.source) for p in study.protocols] == [
        (protocol.sha256, 2, "session.json")
    ]


def test_the_format_1_fixture_still_loads_from_its_protocol_file(fixture_study) -> None:
    meta = json.loads((STUDY / "P01" / "S1" / "session.json").read_text())
    assert meta["format"] == 1 and "text" not in meta["protocol"]
    (info,) = fixture_study.protocols
    assert info.source == "file" and info.path == str(STUDY_PROTOCOL)
    assert info.sessions == 9  # P09's aborted session is read, then left out


def test_a_protocol_text_that_does_not_match_its_sha256_is_refused(make_study) -> None:
    root = make_study("P01", "P02")
    meta_path = root / "P02" / "S1" / "session.json"
    text = json.loads(meta_path.read_text())["protocol"]["text"]
    edit_meta(meta_path, text=text.replace('max = "23"', 'max = "25"'))
    result = runner.invoke(app, ["analyze", str(root)])
    assert result.exit_code == 2
    assert f"{meta_path}: protocol.text does not match protocol.sha256" in result.stderr
    result = runner.invoke(app, ["analyze", str(root), "--skip-bad", "--format", "json"])
    assert result.exit_code == 0, result.output
    assert "Skipped P02/S1:" in result.stderr and str(meta_path) in result.stderr
    assert json.loads(result.stdout)["data"]["sessions"] == ["P01/S1"]


def test_a_carried_text_that_is_not_a_protocol_names_the_session(make_study) -> None:
    import hashlib

    root = make_study("P01", "P02")
    meta_path = root / "P01" / "S1" / "session.json"
    text = 'name = "handover"\n[parameters\n'
    edit_meta(meta_path, text=text, sha256=hashlib.sha256(text.encode()).hexdigest())
    with pytest.raises(OptoError) as err:
        load.load_study(root)
    assert err.value.message.startswith(f"{meta_path}: protocol.text: ")
    assert "is not valid TOML" in err.value.message
    study = load.load_study(root, skip_bad=True)
    assert study.participants == ["P02"] and study.skipped[0].what == "P01/S1"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"format": 3}, "format 3 is not one this opto reads (1 to 2)"),
        (
            {"protocol": {"name": "handover", "sha256": "ab" * 32}},
            "missing protocol.text (format 2 carries the protocol)",
        ),
        ({"participant": "P 01"}, "participant 'P 01' is not an id such as P07"),
        ({"session": "S01"}, "session 'S01' is not an id such as S1"),
    ],
)
def test_a_session_json_the_analysis_cannot_use_is_malformed(make_study, change, message):
    root = make_study("P01")
    meta_path = root / "P01" / "S1" / "session.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, **change}))
    with pytest.raises(OptoError) as err:
        load.load_study(root)
    assert err.value.message == f"{meta_path}: {message}"


def test_protocol_is_said_to_be_unused_when_every_session_carries_its_text(make_study) -> None:
    root = make_study("P01")
    study = load.load_study(root, protocol=STUDY_PROTOCOL)
    assert [n for n in study.notes if not n.startswith(select.SIMULATED_STUDY)] == [
        f"--protocol {STUDY_PROTOCOL} is not used: every session carries the text of the "
        "protocol it ran under"
    ]


def test_an_undo_naming_another_comparison_is_malformed(make_study) -> None:
    root = make_study("P01")
    path = root / "P01" / "S1" / "choices.csv"
    lines = path.read_text().splitlines()
    undo = lines[2].split(",")  # v_max comparison 2 (no undo in this session before it)
    assert undo[:3] == ["v_max", "2", "choose"]
    undo[1:3] = ["1", "undo"]
    lines.insert(3, ",".join(undo))
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(OptoError) as err:
        load.load_study(root)
    assert (
        f"{path}: row 3 (line 4): undo of v_max comparison 1, but its last standing choice is "
        "comparison 2"
    ) in err.value.message
