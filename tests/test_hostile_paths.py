"""Paths and the file system: every refusal is one clear message (exit 2), nothing is written
outside the data folder, and a listing survives a broken session."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.session import storage

runner = CliRunner()


pytestmark = pytest.mark.usefixtures("fake_robot")  # conftest: no physics here


def run(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args), env={"COLUMNS": "250"})
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def simulated(data: Path, pid: str = "P01") -> tuple[int, str]:
    return run("run", "--participant", pid, "--simulated", "--seed", "1", "--data", str(data))


def test_data_naming_a_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "data").write_text("not a folder")
    code, out = simulated(tmp_path / "data")
    assert code == 2 and "is a file, not a folder" in out


def test_a_participant_path_that_is_a_file_or_a_dangling_link_is_refused(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    (data / "P01").write_text("x")
    code, out = simulated(data)
    assert code == 2 and "is a file where the participant's folder belongs" in out
    (data / "P02").symlink_to(tmp_path / "gone")
    code, out = simulated(data, "P02")
    assert code == 2 and "which does not exist" in out
    assert not (tmp_path / "gone").exists()


def test_a_participant_linked_outside_the_data_folder_is_not_written_through(
    tmp_path: Path,
) -> None:
    data, outside = tmp_path / "data", tmp_path / "elsewhere"
    data.mkdir()
    outside.mkdir()
    (data / "P01").symlink_to(outside)
    code, out = simulated(data)
    assert code == 2 and "outside the data folder" in out
    assert list(outside.iterdir()) == []


def test_an_os_error_is_one_message_naming_the_path(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, out = simulated(blocker / "data")  # a folder below a file: ENOTDIR
    assert code == 2
    assert str(blocker) in out and "Error:" in out


def test_an_id_with_a_trailing_newline_is_refused(tmp_path: Path) -> None:
    code, out = simulated(tmp_path / "data", "P01\n")
    assert code == 2 and "is not allowed" in out
    assert not (tmp_path / "data").exists()


def test_sessions_lists_the_others_when_one_is_broken(tmp_path: Path) -> None:
    data = tmp_path / "data"
    assert simulated(data, "P01")[0] == 0
    assert simulated(data, "P02")[0] == 0
    (data / "P01" / "S1" / "session.json").write_text("{not json")
    handovers = data / "P02" / "S1" / "choices.csv"
    lines = handovers.read_text().splitlines()
    cells = lines[1].split(",")
    cells[5] = "two"  # the choice column
    handovers.write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    code, out = run("sessions", str(data))
    assert code == 0
    assert out.count("unreadable") >= 2  # a row each (and its reason below the table)
    assert "P01/S1 unreadable" in out and "P02/S1 unreadable" in out


def test_a_failed_metadata_write_leaves_no_temporary_file(tmp_path: Path, monkeypatch) -> None:
    w = storage.SessionWriter.create(tmp_path / "P01", {"participant": "P01", "seed": 1})

    def full(*args: object, **kw: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "replace", full)
    with pytest.raises(OSError):
        w.update(status="paused")
    assert [p.name for p in w.path.iterdir() if p.name.startswith(".")] == []
    assert json.loads((w.path / "session.json").read_text())["status"] == "running"


def test_a_questionnaire_import_is_all_or_nothing(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    (data / "P02").write_text("a file, not a folder")
    export = tmp_path / "export.csv"
    export.write_text(
        "participant,when,instrument,item,score\nP01,pre,tap,tap_01,3\nP02,pre,tap,tap_01,4\n"
    )
    code, out = run("questionnaire", "--import", str(export), "--data", str(data))
    assert code == 2 and "is a file where the participant's folder belongs" in out
    assert not (data / "P01").exists()  # nothing written for the earlier participant


def test_participant_folder_checks_the_id_first(tmp_path: Path) -> None:
    with pytest.raises(OptoError, match="not allowed"):
        storage.participant_folder(tmp_path, "../x")


def test_a_closed_stdout_ends_quietly() -> None:
    import subprocess
    import sys

    opto = Path(sys.executable).parent / "opto"
    shell = f"'{opto}' protocol show | head -1"
    done = subprocess.run(["bash", "-c", shell], capture_output=True, text=True, timeout=60)
    assert done.stdout.count("\n") == 1
    assert "Traceback" not in done.stderr and "Error" not in done.stderr


FIXTURES = Path(__file__).parent / "fixtures"
OUT_WRITERS = {
    "analyze": ["analyze", str(FIXTURES / "study"), "--protocol", str(FIXTURES / "protocol.toml")],
    "simulate algorithm": ["simulate", "algorithm", "-n", "2", "--seed", "1"],
    "simulate replicate": ["simulate", "replicate", "-n", "2", "-k", "1", "--workers", "1"],
    "simulate power": ["simulate", "power", "-n", "2", "-k", "1", "--workers", "1"],
    "simulate calibrate": [
        *["simulate", "calibrate", "--joint", "--participants", "4"],
        *["--rounds", "1", "--points", "2", "--workers", "1"],  # the smallest fit: not judged
    ],
}
"""Every command with an --out folder (the class: a file where the folder or a parent must be)."""


@pytest.mark.parametrize("writer", OUT_WRITERS)
def test_an_out_where_no_folder_can_be_made_is_one_message(tmp_path: Path, writer: str) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, out = run(*OUT_WRITERS[writer], "--out", str(blocker / "out"))
    assert code == 2, out
    assert f"{blocker / 'out'}: Not a directory" in " ".join(out.split()), out
    assert "Traceback" not in out and blocker.read_text() == "x"
