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
