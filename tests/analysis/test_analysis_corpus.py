"""A data folder mutated table by table: every mutation that breaks an invariant of
data/README.md is refused by default (naming the file) and, with --skip-bad, leaves out exactly
that session and names it; nothing is counted without a word."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from opto_cli.analysis import load
from opto_cli.errors import OptoError
from tests.analysis.conftest import STUDY, STUDY_PROTOCOL

TARGET = "P02/S1"


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def _write(path: Path, lines: list[str], newline: bool = True) -> None:
    path.write_text("\n".join(lines) + ("\n" if newline else ""), encoding="utf-8")


def torn_last_row(path: Path) -> None:
    lines = _lines(path)
    _write(path, [*lines[:-1], lines[-1][: len(lines[-1]) // 2]], newline=False)


def no_final_newline(path: Path) -> None:
    _write(path, _lines(path), newline=False)


def duplicated_last_row(path: Path) -> None:
    lines = _lines(path)
    _write(path, [*lines, lines[-1]])


def header_only(path: Path) -> None:
    _write(path, _lines(path)[:1])


def bad_type(path: Path) -> None:
    lines = _lines(path)
    cells = lines[1].split(",")
    cells[0] = "one"
    _write(path, [lines[0], ",".join(cells), *lines[2:]])


def tuned_out_of_range(path: Path) -> None:
    lines = _lines(path)
    cells = lines[1].split(",")
    cells[1] = "9.5"  # v_max's range is 0.1–0.8
    _write(path, [lines[0], ",".join(cells), *lines[2:]])


def moved_value_out_of_range(path: Path) -> None:
    lines = _lines(path)
    cells = lines[1].split(",")
    cells[4] = "-40"
    _write(path, [lines[0], ",".join(cells), *lines[2:]])


Mutation = Callable[[Path], None]
CORPUS: list[tuple[str, Mutation]] = [
    *[
        (t, m)
        for t in ("handovers.csv", "choices.csv", "tuned.csv", "evaluation.csv", "activities.csv")
        for m in (torn_last_row, no_final_newline, bad_type)
    ],
    ("handovers.csv", duplicated_last_row),
    ("evaluation.csv", duplicated_last_row),
    ("tuned.csv", duplicated_last_row),
    ("tuned.csv", header_only),
    ("evaluation.csv", header_only),
    ("tuned.csv", tuned_out_of_range),
    ("evaluation.csv", moved_value_out_of_range),
]


@pytest.mark.parametrize(("table", "mutate"), CORPUS, ids=lambda v: getattr(v, "__name__", v))
def test_a_broken_invariant_is_refused_or_skipped_by_name(
    tmp_path: Path, table: str, mutate: Mutation
) -> None:
    root = tmp_path / "study"
    shutil.copytree(STUDY, root)
    mutate(root / TARGET / table)
    with pytest.raises(OptoError) as refused:
        load.load_study(root, protocol=STUDY_PROTOCOL)
    assert f"{TARGET}/{table}" in refused.value.message
    study = load.load_study(root, protocol=STUDY_PROTOCOL, skip_bad=True)
    assert [s.what for s in study.skipped] == [TARGET]
    assert "P02" not in study.participants


def _meta(path: Path, **changes: object) -> None:
    import json

    meta = json.loads(path.read_text(encoding="utf-8"))
    meta.update(changes)
    path.write_text(json.dumps(meta), encoding="utf-8")


META_CASES: list[tuple[str, Callable[[Path], None], str]] = [
    (
        "pilot as text",
        lambda p: _meta(p, pilot="false"),
        'pilot: expected true or false, got "false"',
    ),
    ("pilot as a number", lambda p: _meta(p, pilot=0), "pilot: expected true or false, got 0"),
    (
        "copied under another participant",
        lambda p: _meta(p, participant="P01"),
        "says participant 'P01' session 'S1', but lies in P02/S1",
    ),
    ("another session's number", lambda p: _meta(p, session="S2"), "but lies in P02/S1"),
]


@pytest.mark.parametrize(("what", "mutate", "said"), META_CASES, ids=[c[0] for c in META_CASES])
def test_session_json_is_read_by_its_types_and_its_place(
    tmp_path: Path, what: str, mutate: Callable[[Path], None], said: str
) -> None:
    """`"pilot": "false"` was read as a pilot (left out), a session copied into another
    participant's folder was counted twice: each is refused naming the file, or skipped by name."""
    root = tmp_path / "study"
    shutil.copytree(STUDY, root)
    mutate(root / TARGET / "session.json")
    with pytest.raises(OptoError) as refused:
        load.load_study(root, protocol=STUDY_PROTOCOL)
    assert f"{TARGET}/session.json" in refused.value.message and said in refused.value.message
    study = load.load_study(root, protocol=STUDY_PROTOCOL, skip_bad=True)
    assert [s.what for s in study.skipped] == [TARGET]


@pytest.mark.parametrize(
    ("info", "said"),
    [
        ({"age": "banana"}, 'age: expected whole years, got "banana"'),
        ({"gender": ["female", "male"]}, 'gender: expected text, got ["female", "male"]'),
        ({"handedness": True}, "handedness: expected text, got true"),
    ],
)
def test_participant_json_is_read_by_its_types(
    tmp_path: Path, info: dict[str, object], said: str
) -> None:
    """An age of "banana" was dropped from the sample without a word, a list of genders shown
    as a Python list: refused naming the file (or, with --skip-bad, the participant's
    information left out)."""
    import json

    root = tmp_path / "study"
    shutil.copytree(STUDY, root)
    (root / "P02" / "participant.json").write_text(json.dumps(info), encoding="utf-8")
    with pytest.raises(OptoError) as refused:
        load.load_study(root, protocol=STUDY_PROTOCOL)
    assert "P02/participant.json" in refused.value.message and said in refused.value.message


def test_the_untouched_study_loads(tmp_path: Path) -> None:
    study = load.load_study(STUDY, protocol=STUDY_PROTOCOL)
    assert "P02" in study.participants and not study.skipped


def test_a_participant_folder_that_is_a_link_is_named_not_dropped(tmp_path: Path) -> None:
    root = tmp_path / "study"
    shutil.copytree(STUDY, root)
    elsewhere = tmp_path / "elsewhere"
    (root / "P02").rename(elsewhere)
    (root / "P02").symlink_to(elsewhere)
    study = load.load_study(root, protocol=STUDY_PROTOCOL)
    assert "P02" not in study.participants
    assert any(e.startswith("P02 (a link to") and "not followed" in e for e in study.left_out)


def test_a_folder_that_cannot_be_read_is_refused_or_named_never_dropped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As `opto sessions` refuses it: a participant folder analyze cannot list (permissions,
    an I/O error) stops the analysis by default, and with --skip-bad is named as skipped."""
    import os

    root = tmp_path / "study"
    shutil.copytree(STUDY, root)
    real = os.scandir

    def scandir(path: str | os.PathLike[str]) -> object:
        if Path(path) == root / "P02":
            raise PermissionError(13, "Permission denied", str(path))
        return real(path)

    monkeypatch.setattr(os, "scandir", scandir)
    with pytest.raises(OptoError, match=r"P02: cannot be read \(Permission denied\)"):
        load.load_study(root, protocol=STUDY_PROTOCOL)
    study = load.load_study(root, protocol=STUDY_PROTOCOL, skip_bad=True)
    assert "P02" not in study.participants
    assert [(s.what, "cannot be read" in s.problem) for s in study.skipped] == [("P02", True)]


def _cell(row: int, column: int, value: str) -> Mutation:
    """A mutation setting one cell of data row `row` (a valid cell: only a replay sees it)."""

    def mutate(path: Path) -> None:
        lines = _lines(path)
        cells = lines[row].split(",")
        cells[column] = value
        _write(path, [*lines[:row], ",".join(cells), *lines[row + 1 :]])

    return mutate


REPLAY_CASES: list[tuple[str, str, Mutation, str]] = [
    (
        "a tuned value edited",
        "tuned.csv",
        _cell(1, 1, "0.5"),
        "row 1 (line 2): v_max tuned to 0.5 after 5 comparisons, but its choices replay to 0.45",
    ),
    (
        "a tuned value's comparisons edited",
        "tuned.csv",
        _cell(2, 2, "4"),
        "row 2 (line 3): x tuned to 0.975 after 4 comparisons, but its choices replay to 0.975 "
        "after 3",
    ),
    (
        "an evaluation's tuned value edited",
        "evaluation.csv",
        _cell(2, 3, "0.5"),
        "row 2 (line 3): trial 2 of v_max (tuned 0.5, correct true), but its choices give "
        "tuned 0.45",
    ),
]


@pytest.mark.parametrize(
    ("what", "table", "mutate", "said"), REPLAY_CASES, ids=[c[0] for c in REPLAY_CASES]
)
def test_answers_the_choices_do_not_replay_to_are_refused_or_skipped_by_name(
    tmp_path: Path, what: str, table: str, mutate: Mutation, said: str
) -> None:
    """The resume's replay (`session.replay`): a valid cell the choices do not give (issue
    31.3) is refused naming the file and row, or its session skipped by name."""
    root = tmp_path / "study"
    shutil.copytree(STUDY, root)
    mutate(root / TARGET / table)
    with pytest.raises(OptoError) as refused:
        load.load_study(root, protocol=STUDY_PROTOCOL)
    assert f"{TARGET}/{table}: {said}" in refused.value.message, what
    study = load.load_study(root, protocol=STUDY_PROTOCOL, skip_bad=True)
    assert [s.what for s in study.skipped] == [TARGET]
    assert said in study.skipped[0].problem
    assert "P02" not in study.participants
