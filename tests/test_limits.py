"""Field limits (issue 21, class 2): every text that reaches a file has a stated limit, enforced
where it enters, and every reader reads what any writer wrote.

The corpus: every table (the six session tables and questionnaires.csv) × each of its text
columns × a 200,000-character field with a comma, a quote and a line break in it, written by
opto's writer (cut to its limit, with a mark) and by another writer (read back whole), read by
`storage` and, for the tables the analysis reads, by the analysis loader; then the places text
enters: a typed note, a `--robot-log` note, a robot server's error message, `--info`, a new
session's `--reason`, and a questionnaire import's cells. `test_the_corpus_size` states its size.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from opto_cli.analysis.load import READ as ANALYSIS_TABLES
from opto_cli.analysis.tables import read_table
from opto_cli.cli import app
from opto_cli.limits import ANSWER_CHARS, INFO_CHARS, TEXT_CHARS, cut
from opto_cli.robot.server import RobotServer, serve_in_thread, simulated_workspace
from opto_cli.session import storage
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import EVENTS_TABLE, QUESTIONNAIRE_FILE, QUESTIONNAIRE_SCHEMA, SCHEMAS

runner = CliRunner()

LONG = 'a, "quoted"\nline ' + "x" * 200_000
"""Longer than the csv module's default field limit (131,072), with what forces quoting."""

SAMPLE = {"int": "1", "decimal": "0.1", "float": "0.5", "bool": "true", "time": storage.now()}

TABLES = {**SCHEMAS, QUESTIONNAIRE_FILE: QUESTIONNAIRE_SCHEMA}
TEXT_COLUMNS = [
    (table, column)
    for table, columns in TABLES.items()
    for column, kind in columns.items()
    if kind.startswith("str")
]


@given(st.text(max_size=300), st.integers(min_value=1, max_value=400))
def test_a_cut_text_fits_its_limit_keeps_its_start_and_cuts_once(text: str, limit: int) -> None:
    shown = cut(text, limit)
    assert len(shown) <= limit and cut(shown, limit) == shown
    assert shown == text if len(text) <= limit else text.startswith(shown.split(" … [cut: ")[0])


def a_row(columns: dict[str, str], column: str, value: str) -> dict[str, Any]:
    row = {c: SAMPLE.get(kind.rstrip("?"), "text") for c, kind in columns.items()}
    row[column] = value
    return row


def limit_of(table: str, column: str) -> int:
    return ANSWER_CHARS if (table, column) == (EVENTS_TABLE, "answer") else TEXT_CHARS


def read_back(folder: Path, table: str) -> list[dict[str, str]]:
    if table == QUESTIONNAIRE_FILE:
        return storage.read_questionnaire(folder)
    return storage.read_rows(folder, table)


@pytest.mark.parametrize(("table", "column"), TEXT_COLUMNS, ids="/".join)
def test_opto_writes_a_long_field_cut_to_its_limit_and_reads_it_back(
    table: str, column: str, tmp_path: Path
) -> None:
    row = a_row(TABLES[table], column, LONG)
    if table == QUESTIONNAIRE_FILE:
        storage.append_questionnaire(tmp_path, [row])
    else:
        with storage.SessionWriter(tmp_path, {}) as writer:
            writer.append(table, row)
    (back,) = read_back(tmp_path, table)
    limit = limit_of(table, column)
    assert back[column] == cut(LONG, limit)
    assert len(back[column]) == limit
    kept = limit - len(back[column].rsplit(" … [cut: ", 1)[1]) - len(" … [cut: ")
    assert back[column].startswith(LONG[:kept])
    assert back[column].endswith(f" … [cut: {len(LONG) - kept:,} more characters]")


@pytest.mark.parametrize(("table", "column"), TEXT_COLUMNS, ids="/".join)
def test_every_reader_reads_a_long_field_another_writer_wrote(
    table: str, column: str, tmp_path: Path
) -> None:
    columns = TABLES[table]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(columns))
    writer.writerow(list(a_row(columns, column, LONG).values()))
    (tmp_path / table).write_text(buf.getvalue(), encoding="utf-8")
    (back,) = read_back(tmp_path, table)
    assert back[column] == LONG
    if table in ANALYSIS_TABLES:
        frame, problems = read_table([tmp_path / table], columns)
        assert problems == {}
        assert frame[column].tolist() == [LONG]


def manual_args(data: Path, log: Path) -> list[str]:
    return [
        *("run", "--participant", "P01", "--data", str(data), "--view", "none"),
        *("--robot", "manual", "--robot-log", str(log)),
    ]


def ok_log(folder: Path, first: str = "ok") -> Path:
    path = folder / "robot.log"
    path.write_text(first + "\n" + "ok\n" * 400, encoding="utf-8")
    return path


def one_message(result: Any) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert result.output.count("Error:") == 1, result.output
    return str(result.output)


def test_a_long_typed_note_is_cut_with_a_note_and_the_session_resumes(tmp_path: Path) -> None:
    data, log = tmp_path / "data", ok_log(tmp_path)
    note = "slipped, " * 20_000  # 180,000 characters, the 140 kB and more
    first = runner.invoke(app, manual_args(data, log), input=f"n\n{note}\np\n")
    assert first.exit_code == 3, first.output
    assert f"cut to {TEXT_CHARS:,}" in first.output
    resumed = runner.invoke(app, [*manual_args(data, log), "--resume"], input="p\n")
    assert resumed.exit_code == 3 and "Traceback" not in resumed.output, resumed.output
    (noted,) = [
        e for e in storage.read_rows(data / "P01" / "S1", EVENTS_TABLE) if e["event"] == "note"
    ]
    assert noted["detail"] == cut(" ".join(note.split()))
    assert runner.invoke(app, ["sessions", str(data)]).exit_code == 0


def test_a_robot_log_note_beyond_the_limit_is_refused_with_its_line(tmp_path: Path) -> None:
    log = ok_log(tmp_path, "fail drop " + "y" * (TEXT_CHARS + 1))
    output = one_message(runner.invoke(app, manual_args(tmp_path / "data", log)))
    assert "line 1" in output and f"at most {TEXT_CHARS:,}" in output
    assert len(output) < 1000


class TalksTooMuch(RobotServer):
    """A version-1 robot server whose every handover is an error with a 900 kB message (the
    protocol allows lines of 1 MiB)."""

    def reply_to(self, message: dict[str, Any], conn: object = None) -> dict[str, Any]:
        if message.get("type") != "handover":
            return super().reply_to(message, conn)  # type: ignore[arg-type]
        text = "the gripper, " + "z" * 900_000
        return {"id": message.get("id"), "type": "error", "error": "robot_error", "message": text}


def test_a_robot_servers_long_error_message_leaves_a_session_that_resumes(tmp_path: Path) -> None:
    server = TalksTooMuch(
        FakeRobot(), "127.0.0.1", 0, name="x", workspace=simulated_workspace(), versions=(1,)
    )
    serve_in_thread(server)
    try:
        data = tmp_path / "data"
        args = ["run", "--participant", "P01", "--data", str(data), "--simulated", "--seed", "1"]
        args += ["--robot", server.url]
        first = runner.invoke(app, args)
        assert "Traceback" not in first.output, first.output
        assert len(first.output) < 3 * TEXT_CHARS, len(first.output)
        (paused,) = [
            e for e in storage.read_rows(data / "P01" / "S1", EVENTS_TABLE) if e["event"] == "pause"
        ]
        assert len(paused["detail"]) <= TEXT_CHARS and "[cut:" in paused["detail"]
        # a robot_error is a safety stop: the resume waits for the experimenter's word
        refused = runner.invoke(app, [*args, "--resume"])
        assert refused.exit_code == 2 and "Traceback" not in refused.output, refused.output
        assert len(refused.output) < 3 * TEXT_CHARS, len(refused.output)
        again = runner.invoke(app, [*args, "--resume", "--robot-clear"])
        assert "Traceback" not in again.output and again.exit_code == first.exit_code, again.output
        assert runner.invoke(app, ["sessions", str(data)]).exit_code == 0
    finally:
        server.shutdown()
        server.server_close()


def test_an_info_value_beyond_the_limit_is_refused(tmp_path: Path) -> None:
    args = manual_args(tmp_path / "data", ok_log(tmp_path))
    output = one_message(runner.invoke(app, [*args, "--info", "notes=" + "n" * (INFO_CHARS + 1)]))
    assert f"at most {INFO_CHARS:,}" in output and len(output) < 1000
    assert not (tmp_path / "data" / "P01").exists() or not any(
        (tmp_path / "data" / "P01").glob("S*")
    )


def test_a_new_sessions_reason_beyond_the_limit_is_refused(tmp_path: Path) -> None:
    data, log = tmp_path / "data", ok_log(tmp_path)
    first = runner.invoke(app, [*manual_args(data, log), "--simulated", "--seed", "1"])
    assert first.exit_code == 0, first.output
    again = [*manual_args(data, log), "--simulated", "--seed", "1", "--new-session"]
    output = one_message(runner.invoke(app, [*again, "--reason", "r" * (TEXT_CHARS + 1)]))
    assert f"at most {TEXT_CHARS:,}" in output and len(output) < 1000
    assert [p.name for p in sorted((data / "P01").glob("S*"))] == ["S1"]


def export(tmp_path: Path, extra: str, score: str = "4") -> Path:
    rows = ["participant,instrument,item,score,comment"]
    rows += [f"P01,tap,tap_{i:02d},{score},{extra}" for i in range(1, 15)]
    path = tmp_path / "export.csv"
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_an_import_with_a_200_kb_column_is_read(tmp_path: Path) -> None:
    data = tmp_path / "data"
    result = runner.invoke(
        app,
        [
            "questionnaire",
            "--import",
            str(export(tmp_path, "c" * 200_000)),
            "--data",
            str(data),
            "--create",
        ],
    )
    assert result.exit_code == 0, result.output
    assert len(storage.read_questionnaire(data / "P01")) == 14


def test_an_import_cell_beyond_the_limit_is_refused_in_one_short_message(tmp_path: Path) -> None:
    path = export(tmp_path, "", score="4" * 200_000)
    args = ["questionnaire", "--import", str(path), "--data", str(tmp_path / "data"), "--create"]
    output = one_message(runner.invoke(app, args))
    assert "the score cell has 200,000 characters" in output and len(output) < 5000


def test_the_corpus_size() -> None:
    """The size the issue's note states: 7 tables, their 20 text columns, two writers (40
    cases), and 7 places where text enters."""
    assert len(TABLES) == 7
    assert len(TEXT_COLUMNS) == 20
