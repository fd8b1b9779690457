"""A resume runs on only over files the session could have written (`session.record`): an
edited record is refused naming the file, the row and what it expected, exit 2, nothing
written (issue 31, point 3)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app

runner = CliRunner()
pytestmark = pytest.mark.usefixtures("fake_robot")  # conftest: the records, not the physics


def _paused(data: Path, tmp_path: Path) -> Path:
    """P01's S1 paused after three tuning choices (12 handovers recorded)."""
    answers = tmp_path / "choices.txt"
    answers.write_text("1\n2\n1\np\n", encoding="utf-8")
    args = ["run", "--participant", "P01", "--data", str(data), "--choices", str(answers)]
    result = runner.invoke(app, args)
    assert result.exit_code == 3, result.output
    return data / "P01" / "S1"


def _drop_handover_row(session: Path) -> None:
    path = session / "handovers.csv"
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    path.write_text("".join(lines[:3] + lines[4:]), encoding="utf-8")  # handover 3 gone


def _edit_protocol_text(session: Path) -> None:
    meta = json.loads((session / "session.json").read_text(encoding="utf-8"))
    meta["protocol"]["text"] = meta["protocol"]["text"].replace('max = "0.8"', 'max = "0.9"')
    (session / "session.json").write_text(json.dumps(meta), encoding="utf-8")


def _delete_table(session: Path) -> None:
    (session / "handovers.csv").unlink()


def _drop_choice_row(session: Path) -> None:
    path = session / "choices.csv"
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    path.write_text("".join(lines[:2] + lines[3:]), encoding="utf-8")  # the second choice gone


def _edit_option(session: Path) -> None:
    path = session / "choices.csv"
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    cells = lines[1].split(",")
    cells[4] = "0.7"  # option_2 of the first pair, shown as 0.8
    path.write_text("".join([lines[0], ",".join(cells), *lines[2:]]), encoding="utf-8")


def _cell(line: int, column: str, value: str) -> Callable[[Path], None]:
    """An edit of one handovers.csv cell (line 1 is the header)."""

    def edit(session: Path) -> None:
        path = session / "handovers.csv"
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
        cells = lines[line - 1].split(",")
        cells[lines[0].split(",").index(column)] = value
        lines[line - 1] = ",".join(cells)
        path.write_text("".join(lines), encoding="utf-8")

    return edit


EDITS: list[tuple[Callable[[Path], None], str]] = [
    (
        _drop_choice_row,
        "choices.csv: row 2 (line 3): comparison 3 of 0.45 and 0.7, but v_max's choices "
        "replay to comparison 2 of 0.1 and 0.45",
    ),
    (
        _edit_option,
        "choices.csv: row 1 (line 2): comparison 1 of 0.1 and 0.7, but v_max's choices "
        "replay to comparison 1 of 0.1 and 0.8",
    ),
    (
        _drop_handover_row,
        "handovers.csv: row 3 (line 4): column 'handover': expected 3 (the handovers are numbered in order), got '4'",
    ),
    (_edit_protocol_text, "session.json: protocol.text does not match protocol.sha256"),
    (
        _delete_table,
        "handovers.csv: missing; the session was created with it and has recorded rows since",
    ),
    (
        _cell(9, "v_max", "0.2"),
        "handovers.csv: row 8 (line 9): v_max 0.2 at v_max's comparison 2, slot 1: its "
        "choices showed 0.1 there",
    ),
    (
        _cell(9, "x", "0.95"),
        "handovers.csv: row 8 (line 9): x 0.95 in a tuning handover, but the plan runs it at 0.9",
    ),
    (
        _cell(3, "f_min", "18"),
        "handovers.csv: row 2 (line 3): f_min 18 in a practice_before handover, but the plan "
        "runs it at 17",
    ),
    (
        _cell(4, "phase", "practice_after"),
        "handovers.csv: row 3 (line 4): a practice_after handover before every parameter was tuned",
    ),
    (
        _cell(8, "phase", "practice_before"),
        "handovers.csv: row 7 (line 8): a practice_before handover after the session's "
        "tuning of v_max",
    ),
]
"""The corpus of hand edits a resume refuses (issue 31.3): 10 edits of choices.csv,
handovers.csv and session.json."""


@pytest.mark.parametrize(("edit", "said"), EDITS)
def test_a_resume_refuses_an_edited_record_and_writes_nothing(
    edit: Callable[[Path], None], said: str, tmp_path: Path
) -> None:
    assert len(EDITS) == 10
    data = tmp_path / "data"
    session = _paused(data, tmp_path)
    edit(session)
    before = {p.name: p.read_bytes() for p in session.iterdir()}
    seed = json.loads((session / "session.json").read_text(encoding="utf-8"))["seed"]
    args = ["run", "--participant", "P01", "--data", str(data), "--resume", "--simulated"]
    result = runner.invoke(app, [*args, "--seed", str(seed)])
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert said in text, text
    assert "restore them (from a backup), or start the participant anew with --new-session" in (
        text
    )
    assert {p.name: p.read_bytes() for p in session.iterdir()} == before  # nothing written


def test_an_unedited_paused_session_resumes(tmp_path: Path) -> None:
    data = tmp_path / "data"
    session = _paused(data, tmp_path)
    seed = json.loads((session / "session.json").read_text(encoding="utf-8"))["seed"]
    args = ["run", "--participant", "P01", "--data", str(data), "--resume", "--simulated"]
    result = runner.invoke(app, [*args, "--seed", str(seed)])
    assert result.exit_code == 0, result.output
