"""Session files: durable appends, crash repair, atomic metadata, decimal text."""

from __future__ import annotations

import fcntl
import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from opto_cli import rows, vocab
from opto_cli.decimals import parse
from opto_cli.errors import OptoError
from opto_cli.session import storage


def new_session(tmp_path: Path) -> storage.SessionWriter:
    return storage.SessionWriter.create(tmp_path / "P01", {"participant": "P01", "seed": 1})


def test_sessions_get_the_next_free_id(tmp_path: Path) -> None:
    a = new_session(tmp_path)
    b = new_session(tmp_path)
    assert (a.path.name, b.path.name) == ("S1", "S2")
    (tmp_path / "P01" / "S7").mkdir()
    assert new_session(tmp_path).path.name == "S8"


def test_rows_are_on_disk_when_append_returns(tmp_path: Path) -> None:
    w = new_session(tmp_path)
    w.append(
        "tuned.csv",
        {
            "parameter": "x",
            "value": "0.925",
            "comparisons": 4,
            "stop_reason": "converged",
            "reading": "inclusive",
            "handovers": 8,
            "seconds": 0.1 + 0.2,
        },
    )
    text = (w.path / "tuned.csv").read_text()  # read through another handle, writer still open
    assert text.splitlines()[1] == "x,0.925,4,converged,inclusive,8,0.3"
    with pytest.raises(ValueError, match="missing"):
        w.append("tuned.csv", {"parameter": "x"})


@pytest.mark.parametrize(
    ("value", "text"), [(0.1 + 0.2, "0.3"), (12.345678, "12.3457"), (-0.00001, "0"), (3.0, "3")]
)
def test_measurements_are_short_decimals(value: float, text: str) -> None:
    assert storage.fmt_float(value) == text


def test_repair_cuts_a_torn_line_and_orphan_activities(tmp_path: Path) -> None:
    w = new_session(tmp_path)
    w.append_many(
        "activities.csv",
        [{"handover": 1, "agent": "robot", "activity": "pick", "start": 0, "end": 1.0}],
    )
    row = {c: "" for c in vocab.SCHEMAS["handovers.csv"]}
    row.update(
        {
            c: 0.5
            for c, kind in vocab.SCHEMAS["handovers.csv"].items()
            if kind in ("decimal", "float")
        }
    )
    row.update(
        handover=1, phase="practice_before", attempt=1, success=True, started_at=storage.now()
    )
    w.append("handovers.csv", row)
    w.append_many(
        "activities.csv",
        [{"handover": 2, "agent": "robot", "activity": "pick", "start": 0, "end": 1.0}],
    )
    w.close()
    with (w.path / "choices.csv").open("a") as handle:
        handle.write("v_max,1,choose,0.1,0.8")  # the process died in the middle of this write
    dropped = storage.repair(w.path)
    assert dropped["choices.csv"] == 1 and dropped["activities.csv"] == 1
    assert storage.read_rows(w.path, "choices.csv") == []
    assert [r["handover"] for r in storage.read_rows(w.path, "activities.csv")] == ["1"]


def test_session_json_is_replaced_whole(tmp_path: Path) -> None:
    w = new_session(tmp_path)
    w.update(status="paused", phase="tuning")
    meta = json.loads((w.path / "session.json").read_text())
    assert (meta["status"], meta["phase"], meta["ended_at"]) == ("paused", "tuning", None)
    w.update(status="complete")
    assert json.loads((w.path / "session.json").read_text())["ended_at"] is not None
    assert not list(w.path.glob(".*.tmp"))


def test_bad_session_json_is_reported(tmp_path: Path) -> None:
    folder = tmp_path / "P01" / "S1"
    folder.mkdir(parents=True)
    (folder / "session.json").write_text("{not json")
    with pytest.raises(OptoError, match="not valid JSON"):
        storage.read_meta(folder)
    (folder / "session.json").write_text(
        '{"participant": "P01", "session": "S1", "status": "done"}'
    )
    with pytest.raises(OptoError, match="status 'done'"):
        storage.read_meta(folder)


def test_a_wrong_header_is_reported(tmp_path: Path) -> None:
    w = new_session(tmp_path)
    w.close()
    (w.path / "tuned.csv").write_text("parameter,value\n")
    with pytest.raises(OptoError, match="columns"):
        storage.read_rows(w.path, "tuned.csv")


GOOD = {"int": "3", "decimal": "0.25", "float": "1.5", "str": "any text", "bool": "true"}
GOOD["time"] = "2026-01-01T00:00:00+00:00"
BAD = {
    "int": ["2.5", "two", ""],
    "decimal": ["0.2.5", "1e", "nan", "٥", ""],
    "float": ["inf", "nan", "1.5.2", ""],
    "bool": ["True", "yes", ""],
    "time": [""],
}


@pytest.mark.parametrize("table", vocab.TABLES)
def test_every_column_refuses_a_cell_of_another_type(tmp_path: Path, table: str) -> None:
    """Each column of each table: a good row reads back; a cell its type refuses is named by
    row, column and type (an empty cell only where the type is optional, `KIND?`)."""
    columns = vocab.SCHEMAS[table]
    good = [GOOD[kind.removesuffix("?")] for kind in columns.values()]
    folder = tmp_path / "P01" / "S1"
    folder.mkdir(parents=True)
    header = ",".join(columns)
    (folder / table).write_text(f"{header}\n{','.join(good)}\n")
    assert storage.read_rows(folder, table) == [dict(zip(columns, good, strict=True))]
    for index, (name, kind) in enumerate(columns.items()):
        for bad in BAD.get(kind.removesuffix("?"), []):
            row = [*good[:index], bad, *good[index + 1 :]]
            (folder / table).write_text(f"{header}\n{','.join(good)}\n{','.join(row)}\n")
            if bad == "" and kind.endswith("?"):
                assert storage.read_rows(folder, table)[1][name] == ""
                continue
            with pytest.raises(OptoError, match=rf"row 2 \(line 3\): {name} '{bad}' is not"):
                storage.read_rows(folder, table)


CELL = st.one_of(
    st.sampled_from(["", " 1", "1.5", "-0", ".5", "1.", "1e3", "1e99999999999999999999", "+2"]),
    st.sampled_from(["true", "false", "True", "inf", "nan", "٥", "0_5", "2.5.1", "x"]),
    st.text(alphabet="0123456789.+-eE _", max_size=8),
)


@given(
    kind=st.sampled_from(sorted({k for s in vocab.SCHEMAS.values() for k in s.values()})),
    texts=st.lists(CELL, max_size=6),
)
def test_a_column_passes_whole_only_when_every_cell_passes(kind: str, texts: list[str]) -> None:
    """The quick test of a whole column never lets through a cell the cell's own test refuses
    (nor refuses a column whose every cell passes: read_rows names the first bad one)."""
    if rows.column_ok(kind, texts):
        assert all(rows.cell_ok(kind, text) for text in texts)
    else:
        assert not all(rows.cell_ok(kind, text) for text in texts)


@given(st.from_regex(rows.CELL["decimal"], fullmatch=True).map(lambda t: f" {t} "))
def test_a_plain_decimal_is_a_decimal(text: str) -> None:
    parse(text)


def test_the_first_damage_row_by_row_is_named(tmp_path: Path) -> None:
    """A bad cell above a torn row is named, as a row-by-row read finds it; a decimal with an
    exponent (the whole-column test is unsure) still reads."""
    folder = tmp_path / "P01" / "S1"
    folder.mkdir(parents=True)
    table = vocab.CHOICES
    columns = vocab.SCHEMAS[table]
    good = [GOOD[kind.removesuffix("?")] for kind in columns.values()]
    at = next(i for i, kind in enumerate(columns.values()) if kind == "decimal")
    name = list(columns)[at]
    bad = [*good[:at], "x", *good[at + 1 :]]
    exponent = [*good[:at], "25e-2", *good[at + 1 :]]
    lines = [",".join(columns), ",".join(exponent), ",".join(bad), "1,2"]
    (folder / table).write_text("\n".join(lines) + "\n")
    with pytest.raises(OptoError, match=rf"row 2 \(line 3\): {name} 'x' is not decimal"):
        storage.read_rows(folder, table)
    (folder / table).write_text("\n".join(lines[:2] + lines[3:]) + "\n")
    with pytest.raises(OptoError, match=r"row 2 \(line 3\): 2 fields"):
        storage.read_rows(folder, table)
    (folder / table).write_text("\n".join(lines[:2]) + "\n")
    assert storage.read_rows(folder, table)[0][name] == "25e-2"


def test_the_lock_is_exclusive_and_released(tmp_path: Path) -> None:
    lock = storage.ParticipantLock(tmp_path / "P01")
    with pytest.raises(OptoError, match="in use"):
        storage.ParticipantLock(tmp_path / "P01")
    lock.release()
    storage.ParticipantLock(tmp_path / "P01").release()


def test_a_lock_taken_on_a_file_another_run_replaced_is_not_trusted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Between this run's open and its flock, the holder ends (unlinking its `.lock`) and a
    third run locks a new `.lock`: this run's flock succeeds on the unlinked file, and it must
    notice that, and find the participant in use."""
    folder = tmp_path / "P01"
    folder.mkdir()
    real = fcntl.flock
    raced: list[bool] = []
    third: list[storage.ParticipantLock] = []

    def racing(fd: int, op: int) -> None:
        if not raced and op & fcntl.LOCK_EX:
            raced.append(True)
            (folder / ".lock").unlink()
            third.append(storage.ParticipantLock(folder))  # takes the new .lock (real flock)
        real(fd, op)

    monkeypatch.setattr(fcntl, "flock", racing)
    with pytest.raises(OptoError, match="in use by another opto run"):
        storage.ParticipantLock(folder)
    monkeypatch.setattr(fcntl, "flock", real)
    third[0].release()
    storage.ParticipantLock(folder).release()  # free again once the third run ends


@pytest.mark.parametrize("good", ["P07", "p-07_a", "7"])
def test_good_ids(good: str) -> None:
    assert storage.check_participant_id(good) == good


@pytest.mark.parametrize("bad", ["", "../x", "x/y", "a b", "-x", "é", "x" * 65])
def test_bad_ids(bad: str) -> None:
    with pytest.raises(OptoError):
        storage.check_participant_id(bad)


def test_questionnaire_rows_append(tmp_path: Path) -> None:
    row = {
        "when": "pre",
        "instrument": "TAP",
        "item": "tap1",
        "score": "5",
        "source": "prompt",
        "entered_at": storage.now(),
    }
    path = storage.append_questionnaire(tmp_path / "P01", [row])
    storage.append_questionnaire(tmp_path / "P01", [{**row, "score": "6"}])
    lines = path.read_text().splitlines()
    assert lines[0] == "when,instrument,item,score,source,entered_at"
    assert [line.split(",")[3] for line in lines[1:]] == ["5", "6"]


def test_a_write_that_fails_partway_is_taken_back(tmp_path: Path, monkeypatch) -> None:
    import errno
    import os

    w = new_session(tmp_path)
    row = {"event": "start", "phase": "", "parameter": "", "comparison": "", "trial": ""}
    row |= {"answer": "", "detail": "", "at": storage.now()}
    real_write = os.write

    def disk_full(fd: int, data: bytes) -> int:
        real_write(fd, data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(storage.os, "write", disk_full)
    with pytest.raises(OSError):
        w.append("events.csv", row)
    monkeypatch.setattr(storage.os, "write", real_write)
    w.append("events.csv", row | {"event": "pause"})
    assert [r["event"] for r in storage.read_rows(w.path, "events.csv")] == ["pause"]


def test_a_regenerable_session_fsyncs_its_rows_together_when_it_stops(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A simulated cohort's worker (`storage.regenerable`): each row is readable the moment
    `append` returns (in the kernel: a killed process loses nothing), and every table is
    fsynced before session.json says the session stopped; elsewhere each row is fsynced."""
    import os

    synced: list[int] = []
    real = os.fsync

    def fsync(fd: int) -> None:
        synced.append(fd)
        real(fd)

    monkeypatch.setattr(storage.os, "fsync", fsync)
    monkeypatch.setattr(storage, "boot_time", lambda: 1.0)
    row = {"event": "note", "detail": "x", "at": "2026-01-01T00:00:00"}
    row = {**dict.fromkeys(vocab.SCHEMAS[vocab.EVENTS_TABLE], ""), **row}
    with storage.regenerable():
        w = new_session(tmp_path)
        before = len(synced)
        for _ in range(3):
            w.append(vocab.EVENTS_TABLE, row)
            assert (w.path / vocab.EVENTS_TABLE).read_text().count("note") == _ + 1
        w.update(phase="tuning")
        assert len(synced) == before  # no fsync per row, nor for a phase
        w.update(status="complete")
        tables = set(w._fds.values())
        assert tables <= set(synced[before:])
        assert len(synced) > before + len(tables)  # and session.json's own, after the rows
    durable = new_session(tmp_path)
    count = len(synced)
    durable.append(vocab.EVENTS_TABLE, row)
    assert synced[count:] == [durable._fds[vocab.EVENTS_TABLE]]


def test_without_a_boot_time_nothing_is_batched(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(storage, "boot_time", lambda: None)
    with storage.regenerable():
        assert storage._SYNC_EACH
    monkeypatch.setattr(storage, "boot_time", lambda: 1.0)
    with storage.regenerable():
        assert not storage._SYNC_EACH
    assert storage._SYNC_EACH


def test_a_session_last_written_before_the_boot_is_told_apart(tmp_path: Path) -> None:
    import os

    assert storage.boot_time() is not None  # Linux: /proc/stat's btime
    w = new_session(tmp_path)
    assert not storage.written_before_boot(w.path)
    old = storage.boot_time() - 3600  # type: ignore[operator]
    for f in w.path.iterdir():
        os.utime(f, (old, old))
    assert storage.written_before_boot(w.path)


CASE_TWINS = [("p01", "P01"), ("ab-7", "AB-7"), ("Lab_x", "lAB_X")]
"""The corpus of case twins started together (issue 31.7): 3 pairs of ids, each 3 times."""


@pytest.mark.parametrize("twins", CASE_TWINS, ids=["-".join(t) for t in CASE_TWINS])
def test_ids_that_differ_only_in_case_started_together_get_one_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, twins: tuple[str, str]
) -> None:
    """`p01` and `P01` started at once: the id is checked against the others and its folder
    made under the data folder's lock, so exactly one of them gets a folder."""
    import threading
    import time

    assert len(CASE_TWINS) == 3

    real = storage._refuse_case_twin

    def slow_check(data_dir: Path, participant: str) -> None:
        real(data_dir, participant)
        time.sleep(0.1)  # the other run's check would pass here without the lock

    monkeypatch.setattr(storage, "_refuse_case_twin", slow_check)
    for trial in range(3):
        data = tmp_path / f"data{trial}"
        data.mkdir()
        outcomes: list[str] = []
        start = threading.Barrier(2)

        def create(pid: str, data: Path = data, outcomes: list[str] = outcomes) -> None:
            start.wait()
            try:
                with storage.ParticipantLock(data / pid):
                    time.sleep(0.2)  # the other run's attempt comes while this one holds it
                    folders = sorted(p.name for p in data.iterdir() if p.is_dir())
                    outcomes.append(f"created, folders {folders}")
            except OptoError as exc:
                outcomes.append(exc.message)

        threads = [threading.Thread(target=create, args=(pid,)) for pid in twins]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        created = [o for o in outcomes if o.startswith("created")]
        assert created in [[f"created, folders [{pid!r}]"] for pid in twins], outcomes
        assert any("differs only in case" in o for o in outcomes), outcomes
