"""A full disk at every write of a session's creation and of a questionnaire import: all or
nothing, and the error names the file (issue 31.5: an empty S1/ was left, an import kept the
participants written before the disk filled, and the messages named no file).

The corpus: the 15 writes and fsyncs that create a session (the participant's lock, session.json,
the six tables' headers), each made to fail in turn (14 cases: the folder's own fsync is allowed
to fail, and creation goes on), and the 9 fsyncs of an import into three participants (each
one's scale record, the folder it is renamed in, its rows; 9 cases: a folder's own fsync is
allowed to fail, and the import goes on).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.session import storage

CREATION_CALLS = 15
IMPORT_CALLS = 9


class Disk:
    """os.write and os.fsync, counted by the file they reach; the call numbered `fail_at`
    raises ENOSPC as the kernel does (naming no file)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, fail_at: int | None = None) -> None:
        self.fail_at = fail_at
        self.calls: list[str] = []
        real_write, real_fsync = os.write, os.fsync
        monkeypatch.setattr(storage.os, "write", self._counted(real_write))
        monkeypatch.setattr(storage.os, "fsync", self._counted(real_fsync))

    def _counted(self, real: Callable[..., Any]) -> Callable[..., Any]:
        def call(fd: int, *args: Any) -> Any:
            self.calls.append(str(Path(f"/proc/self/fd/{fd}").readlink()))
            if len(self.calls) - 1 == self.fail_at:
                raise OSError(errno.ENOSPC, "No space left on device")
            return real(fd, *args)

        return call


def create(data: Path) -> None:
    """What `opto run` does to start a participant's first session."""
    with storage.ParticipantLock(data / "P01"):
        storage.SessionWriter.create(data / "P01", {"participant": "P01"}).close()


def test_a_full_disk_at_any_write_of_a_session_s_creation_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    counted = Disk(monkeypatch)
    create(tmp_path / "counted")
    assert len(counted.calls) == CREATION_CALLS, counted.calls
    failed = 0
    for n, target in enumerate(counted.calls):
        data = tmp_path / f"data{n}"
        data.mkdir()
        monkeypatch.undo()
        Disk(monkeypatch, fail_at=n)
        if target.endswith("/P01/S1"):  # the folder's own fsync: best effort, creation goes on
            create(data)
            assert (data / "P01" / "S1" / "events.csv").is_file()
            continue
        with pytest.raises((OptoError, OSError)) as raised:
            create(data)
        failed += 1
        said = str(raised.value)
        name = Path(target.replace(".session.json.tmp", "session.json")).name
        assert str(data) in said and name in said and "No space left on device" in said, said
        assert list(data.iterdir()) == [], (n, target)  # no S1/, no P01/
    assert failed == CREATION_CALLS - 1


def test_a_full_disk_at_a_session_s_creation_says_nothing_is_kept_and_to_run_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    Disk(monkeypatch, fail_at=1)  # session.json
    result = CliRunner().invoke(
        app,
        [
            "run",
            "--participant",
            "P01",
            "--simulated",
            "--seed",
            "1",
            "--data",
            str(tmp_path / "d"),
        ],
    )
    assert result.exit_code == 2
    said = " ".join(result.stderr.split())
    assert f"{tmp_path / 'd' / 'P01' / 'S1' / 'session.json'}: No space left on device" in said
    assert "the new session S1 could not be created, and nothing of it is kept" in said
    assert "Free some disk space; then run the same command again." in said
    assert "--resume" not in said
    assert not (tmp_path / "d" / "P01").exists()


EXPORT = "participant,instrument,item,score\n" + "".join(
    f"{p},tap,tap_0{i},{i}\n" for p in ("P01", "P02", "P03") for i in (1, 2)
)


@pytest.mark.parametrize("fail_at", range(IMPORT_CALLS))
def test_a_full_disk_during_an_import_imports_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fail_at: int
) -> None:
    data = tmp_path / "data"
    before = (
        "when,instrument,item,score,source,entered_at\n"
        "pre,tap,tap_05,4,prompt,2026-01-01T00:00:00.000+00:00\n"
    )
    (data / "P02").mkdir(parents=True)
    (data / "P02" / "questionnaires.csv").write_text(before)
    export = tmp_path / "survey.csv"
    export.write_text(EXPORT)
    disk = Disk(monkeypatch, fail_at=fail_at)
    result = CliRunner().invoke(
        app, ["questionnaire", "--import", str(export), "--data", str(data), "--create"]
    )
    failing = Path(disk.calls[fail_at])
    if failing.is_dir():  # the folder's own fsync: best effort, the import goes on
        assert result.exit_code == 0, result.output
        return
    assert result.exit_code == 2
    assert len(disk.calls) == fail_at + 1
    if failing.name.endswith(".tmp"):  # a record written whole: the error names the record
        failing = failing.with_name(failing.name[1:].removesuffix(".tmp"))
    said = " ".join(result.stderr.split())
    assert f"{failing}: No space left on device: nothing was imported" in said
    assert "Free some disk space; then run the same command again." in said
    assert sorted(p.name for p in data.iterdir()) == ["P02"]
    assert (data / "P02" / "questionnaires.csv").read_text() == before
    monkeypatch.undo()
    result = CliRunner().invoke(
        app, ["questionnaire", "--import", str(export), "--data", str(data), "--create"]
    )
    assert result.exit_code == 0, result.output
    assert "Imported 6 answers for 3 participant(s)" in result.output


def test_an_import_writes_one_fsync_per_participant(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    export = tmp_path / "survey.csv"
    export.write_text(EXPORT)
    disk = Disk(monkeypatch)
    result = CliRunner().invoke(
        app, ["questionnaire", "--import", str(export), "--data", str(tmp_path), "--create"]
    )
    assert result.exit_code == 0, result.output
    assert len(disk.calls) == IMPORT_CALLS
