"""Questionnaire entry that loses nothing: a row per item as typed, Ctrl-C and a rerun that
continues, `b` to go back, no analysis notes read aloud, names in any case, and imports that
report every bad row, refuse unknown participants and never record a row twice."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.commands import questionnaire as command
from opto_cli.errors import OptoError
from opto_cli.questionnaire import load_instruments
from opto_cli.session import storage

runner = CliRunner()
INSTRUMENTS = load_instruments()
TAP = INSTRUMENTS.instruments["tap"]
NARS = INSTRUMENTS.instruments["nars"]


def saved(data: Path, participant: str = "P07") -> list[dict[str, str]]:
    path = data / participant / "questionnaires.csv"
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def scripted(
    monkeypatch: pytest.MonkeyPatch, answers: list[str], stop_at: int | None = None
) -> list[str]:
    """Replace the prompt: answer in turn; the question number `stop_at` (1-based) raises
    KeyboardInterrupt, as Ctrl-C does. Returns the questions asked."""
    asked: list[str] = []
    feed: Iterator[str] = iter(answers)

    def ask(question: str) -> str:
        asked.append(question)
        if stop_at is not None and len(asked) == stop_at:
            raise KeyboardInterrupt
        return next(feed)

    monkeypatch.setattr(command, "_ask", ask)
    return asked


def enter(data: Path, *extra: str, when: str = "pre") -> object:
    return runner.invoke(
        app, ["questionnaire", "--participant", "P07", "--when", when, "--data", str(data), *extra]
    )


def test_each_answer_is_on_disk_as_it_is_typed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    seen_on_disk: list[int] = []
    real = storage.append_questionnaire

    def spy(folder: Path, rows: object) -> Path:
        assert isinstance(rows, list) and len(rows) == 1  # one row per write
        path = real(folder, rows)
        seen_on_disk.append(len(saved(data)))
        return path

    monkeypatch.setattr(storage, "append_questionnaire", spy)
    scripted(monkeypatch, ["4"] * 3)
    result = enter(data, "--instrument", "godspeed_safety", when="post")
    assert result.exit_code == 0, result.output
    assert seen_on_disk == [1, 2, 3]


def test_ctrl_c_at_an_item_loses_nothing_and_a_rerun_asks_only_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    # TAP has 14 items: Ctrl-C at the 4th item of NARS (question 18).
    scripted(monkeypatch, [str(1 + n % 7) for n in range(17)], stop_at=18)
    result = enter(data)
    assert result.exit_code == 130
    assert "Saved 17 answers; rerun to continue at item 4 of nars (nars_04)" in result.output
    assert "Traceback" not in result.output
    rows = saved(data)
    assert len(rows) == 17 and rows[-1]["item"] == "nars_03"

    asked = scripted(monkeypatch, ["5"] * 11)
    result = enter(data)
    assert result.exit_code == 0, result.output
    assert "tap: all 14 items already answered, skipped" in result.output
    assert "nars: 3 of 14 items already answered, skipped (nars_01, nars_02, nars_03)" in (
        result.output
    )
    assert len(asked) == 11 and "nars_04" in asked[0] and "nars_14" in asked[-1]
    rows = saved(data)
    assert [(r["instrument"], r["item"]) for r in rows] == [("tap", i.id) for i in TAP.items] + [
        ("nars", i.id) for i in NARS.items
    ]
    assert [r["score"] for r in rows[:17]] == [str(1 + n % 7) for n in range(17)]

    asked = scripted(monkeypatch, [])
    result = enter(data)
    assert result.exit_code == 0 and asked == []
    assert "Nothing left to ask P07 (pre)" in result.output


def test_ctrl_c_at_the_very_first_item(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    data = tmp_path / "data"
    scripted(monkeypatch, [], stop_at=1)
    result = enter(data)
    assert result.exit_code == 130
    assert "Saved 0 answers; rerun to continue at item 1 of tap (tap_01)" in result.output
    assert saved(data) == []


def test_end_of_input_at_the_real_prompt_stops_cleanly(tmp_path: Path) -> None:
    data = tmp_path / "data"
    result = runner.invoke(
        app,
        [
            "questionnaire",
            "--participant",
            "P07",
            "--when",
            "post",
            "--instrument",
            "GODSPEED_SAFETY",
        ]
        + ["--data", str(data)],
        input="3\n",
    )
    assert result.exit_code == 130
    assert "Saved 1 answer; rerun to continue at item 2 of godspeed_safety" in result.output
    assert [r["score"] for r in saved(data)] == ["3"]


def test_again_asks_every_item_and_the_latest_counts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    scripted(monkeypatch, ["2"] * 3)
    assert enter(data, "--instrument", "godspeed_safety", when="post").exit_code == 0
    asked = scripted(monkeypatch, ["4"] * 3)
    result = enter(data, "--instrument", "godspeed_safety", "--again", when="post")
    assert result.exit_code == 0, result.output
    assert len(asked) == 3 and "skipped" not in result.output
    assert [r["score"] for r in saved(data)] == ["2"] * 3 + ["4"] * 3


def test_b_goes_back_one_item_and_the_re_entry_is_a_new_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    asked = scripted(monkeypatch, ["b", "1", "B", "5", "2", "3"])
    result = enter(data, "--instrument", "godspeed_safety", when="post")
    assert result.exit_code == 0, result.output
    assert "this is the first item" in result.output  # b at the first item: asked again
    ids = ["gs_safety_1", "gs_safety_1", "gs_safety_2", "gs_safety_1", "gs_safety_2", "gs_safety_3"]
    assert [q.split(":")[0].split()[-1] for q in asked] == ids
    assert "(was 1)" in asked[3]
    rows = saved(data)
    assert [(r["item"], r["score"]) for r in rows] == [
        ("gs_safety_1", "1"),
        ("gs_safety_1", "5"),
        ("gs_safety_2", "2"),
        ("gs_safety_3", "3"),
    ]
    # 3 items, 4 rows: the count is of items, the change said
    assert "Saved 3 answers (1 changed after going back: each kept in the file, the last " in (
        result.output
    )


def test_b_after_a_rerun_goes_back_to_an_answered_item(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    scripted(monkeypatch, ["1"], stop_at=2)
    assert enter(data, "--instrument", "godspeed_safety", when="post").exit_code == 130
    asked = scripted(monkeypatch, ["b", "4", "2", "3"])
    assert enter(data, "--instrument", "godspeed_safety", when="post").exit_code == 0
    assert [q.split(":")[0].split()[-1] for q in asked] == [
        "gs_safety_2",
        "gs_safety_1",
        "gs_safety_2",
        "gs_safety_3",
    ]
    standing = {r["item"]: r["score"] for r in saved(data)}
    assert standing == {"gs_safety_1": "4", "gs_safety_2": "2", "gs_safety_3": "3"}


def test_items_read_aloud_carry_no_analysis_notes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    asked = scripted(monkeypatch, ["4"] * 28)
    result = enter(data)
    assert result.exit_code == 0, result.output
    assert len(asked) == 28
    reversed_ids = [i.id for i in (*TAP.items, *NARS.items) if i.reverse]
    assert reversed_ids
    for question in asked:
        assert "revers" not in question.casefold() and "subscale" not in question.casefold()
    assert "revers" not in result.output.casefold()


def test_instrument_names_match_in_any_case(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    asked = scripted(monkeypatch, ["4"] * 14)
    result = enter(data, "--instrument", "NARS")
    assert result.exit_code == 0, result.output
    assert len(asked) == 14 and {r["instrument"] for r in saved(data)} == {"nars"}
    result = enter(data, "--instrument", "Tam")
    assert result.exit_code == 2 and "tam is a post questionnaire" in result.stderr
    result = enter(data, "--instrument", "nope")
    assert result.exit_code == 2 and "unknown instrument 'nope'" in result.stderr


# -- import ---------------------------------------------------------------------------------


def export(path: Path, header: str, *rows: str) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def do_import(data: Path, path: Path, *extra: str) -> object:
    return runner.invoke(app, ["questionnaire", "--import", str(path), "--data", str(data), *extra])


def test_import_headers_and_names_in_any_case(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    path = export(
        tmp_path / "s.csv",
        "Participant,When,Instrument,Item,Score,Submitted",
        "P07,Pre,TAP,TAP_01,6,x",
        "P07,post,Godspeed_Safety,gs_safety_1,4,x",
    )
    result = do_import(data, path)
    assert result.exit_code == 0, result.output
    assert [(r["when"], r["instrument"], r["item"]) for r in saved(data)] == [
        ("pre", "tap", "tap_01"),
        ("post", "godspeed_safety", "gs_safety_1"),
    ]


def test_import_reports_every_bad_row_with_its_line(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    path = export(
        tmp_path / "s.csv",
        "participant,when,instrument,item,score",
        "P07,pre,tap,tap_01,6",
        "P07,pre,tap,tap_02,9",
        "P07,pre,tapp,tap_03,3",
        "P07,pre,tap,tap_04,4",
        "P07,post,tap,tap_05,4",
    )
    result = do_import(data, path)
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    err = result.stderr
    assert "3 problems, nothing imported" in err
    assert "row 2 (line 3): score for tap tap_02" in err
    assert "row 3 (line 4): unknown instrument 'tapp'" in err
    assert "row 5 (line 6): tap is a pre questionnaire, not 'post'" in err
    assert err.count("Error:") == 1
    assert saved(data) == []


def test_import_refuses_an_unknown_participant_unless_create(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    path = export(
        tmp_path / "s.csv",
        "participant,instrument,item,score",
        "P07,tap,tap_01,6",
        "P99,tap,tap_01,6",
    )
    result = do_import(data, path)
    assert result.exit_code == 2
    assert "no participant folder" in result.stderr and "P99" in result.stderr
    assert "--create" in result.stderr and result.stderr.count("Error:") == 1
    assert saved(data) == [] and not (data / "P99").exists()
    result = do_import(data, path, "--create")
    assert result.exit_code == 0, result.output
    assert len(saved(data, "P99")) == 1 and len(saved(data)) == 1


def test_every_problem_of_an_import_is_told_in_one_round(tmp_path: Path) -> None:
    """A bad row and a participant with no folder: both in one message (it took one import
    per problem to find them), nothing imported."""
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    path = export(
        tmp_path / "s.csv",
        "participant,instrument,item,score",
        "P07,tap,tap_01,9",
        "P99,tap,tap_01,6",
        "P98,tap,tap_02,6",
    )
    result = do_import(data, path)
    assert result.exit_code == 2
    err = " ".join(result.stderr.split())
    assert "2 problems, nothing imported" in err
    assert "row 1 (line 2): score for tap tap_01" in err
    assert "no participant folder in" in err and "for P98, P99" in err
    assert result.stderr.count("Error:") == 1 and saved(data) == []


def test_a_repeated_import_records_nothing_twice(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    rows = ["P07,tap,tap_01,6", "P07,tap,tap_02,5", "P07,nars,nars_01,2"]
    path = export(tmp_path / "s.csv", "participant,instrument,item,score", *rows)
    assert do_import(data, path).exit_code == 0
    result = do_import(data, path)
    assert result.exit_code == 0, result.output
    assert "3 rows already recorded, skipped" in result.output
    assert "Nothing new to import" in result.output
    assert len(saved(data)) == 3
    # one changed row: only it is recorded
    path = export(
        tmp_path / "s.csv", "participant,instrument,item,score", *rows[:2], "P07,nars,nars_01,3"
    )
    result = do_import(data, path)
    assert result.exit_code == 0, result.output
    assert "Imported 1 answers" in result.output and "2 rows already recorded" in result.output
    assert [r["score"] for r in saved(data)] == ["6", "5", "2", "3"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--import", "x.csv", "--again"], "--import takes the participants"),
        (["--participant", "P07", "--when", "pre", "--create"], "--create goes with --import"),
        (["--import", "missing.csv"], "no such file"),
    ],
)
def test_refusals_exit_2_with_one_message(
    tmp_path: Path, args: list[str], message: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["questionnaire", *args, "--data", str(tmp_path / "d")])
    assert result.exit_code == 2
    assert message in result.stderr and result.stderr.count("Error:") == 1
    assert "Traceback" not in result.output


def test_a_torn_last_line_is_not_a_row_and_is_cut_before_the_next(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    scripted(monkeypatch, ["4"], stop_at=2)
    assert enter(data, "--instrument", "godspeed_safety", when="post").exit_code == 130
    file = data / "P07" / "questionnaires.csv"
    with file.open("a") as handle:
        handle.write("post,godspeed_safety,gs_saf")  # a killed process mid-write
    assert len(storage.read_questionnaire(data / "P07")) == 1
    asked = scripted(monkeypatch, ["3", "2"])
    assert enter(data, "--instrument", "godspeed_safety", when="post").exit_code == 0
    assert len(asked) == 2
    assert [r["item"] for r in saved(data)] == ["gs_safety_1", "gs_safety_2", "gs_safety_3"]


def test_a_corrected_export_supersedes_and_says_so(tmp_path: Path) -> None:
    """5, then a correction to 4, then 5 again: each is recorded, and the last counts."""
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    head = "participant,instrument,item,score"
    for score, imported in (("5", True), ("4", True), ("5", True), ("5", False)):
        result = do_import(data, export(tmp_path / "s.csv", head, f"P07,tap,tap_01,{score}"))
        assert result.exit_code == 0, result.output
        shown = " ".join(result.output.split())
        assert ("Imported 1 answers" in shown) is imported, shown
    assert [r["score"] for r in saved(data)] == ["5", "4", "5"]
    assert "change a score recorded before: the new one counts" in shown or not imported
    result = do_import(data, export(tmp_path / "s.csv", head, "P07,tap,tap_01,3"))
    assert "1 of them change a score recorded before" in " ".join(result.output.split())


@pytest.mark.parametrize("column", ["participant", "instrument", "item", "score", "when"])
def test_a_header_naming_a_column_twice_is_refused(tmp_path: Path, column: str) -> None:
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    cells = {"participant": "P07", "instrument": "tap", "item": "tap_01", "score": "5"}
    cells["when"] = "pre"
    header = [*cells, column.upper()]
    row = [*cells.values(), cells[column]]
    result = do_import(data, export(tmp_path / "s.csv", ",".join(header), ",".join(row)))
    assert result.exit_code == 2
    assert f"the header names {column} 2 times (columns" in " ".join(result.stderr.split())
    assert result.stderr.count("Error:") == 1 and saved(data) == []


def test_many_bad_rows_are_one_bounded_message(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "P07").mkdir(parents=True)
    bad = [f"P07,tap,tap_01,{9 + i}" for i in range(5000)]
    result = do_import(data, export(tmp_path / "s.csv", "participant,instrument,item,score", *bad))
    assert result.exit_code == 2
    assert "5000 problems, nothing imported" in result.stderr
    assert "… and 4,980 more problems (the first 20 shown)" in " ".join(result.stderr.split())
    assert len(result.stderr.splitlines()) < 80 and saved(data) == []


def test_concurrent_imports_record_each_row_once(tmp_path: Path) -> None:
    """Three imports of one export at once (separate processes) record it once."""
    import subprocess
    import sys

    data = tmp_path / "data"
    participants = [f"P{i:02d}" for i in range(1, 13)]
    for p in participants:
        (data / p).mkdir(parents=True)
    rows = [f"{p},tap,tap_{j:02d},{1 + j % 7}" for p in participants for j in range(1, 9)]
    path = export(tmp_path / "s.csv", "participant,instrument,item,score", *rows)
    opto = Path(sys.executable).parent / "opto"
    args = [str(opto), "questionnaire", "--import", str(path), "--data", str(data)]
    procs = [
        subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(3)
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    assert sum(len(saved(data, p)) for p in participants) == len(rows)
    assert not (data / ".questionnaire-import.lock").exists()


def test_an_import_waits_for_another_then_refuses(tmp_path: Path) -> None:
    data = tmp_path / "data"
    with (
        storage.import_lock(data),
        pytest.raises(OptoError, match="another questionnaire import"),
        storage.import_lock(data, wait=0.2),
    ):
        pass
    with storage.import_lock(data, wait=0.2):  # free again
        pass
