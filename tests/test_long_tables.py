"""Tables that grow with a run's size stay readable (issue 31, point 8): `simulate cohort -n
10000` shows its first and last rows and its failures, counts the rows between by status and
says where the full list is (`opto sessions DATA`), and the other commands' tables do not grow
with `-n`.

The corpus: 7 cases: a cohort of 10,000 (complete, failures among them), of `WHOLE_TABLE` and
one more (the boundary), one all skipped (a rerun), one all failed (its first failures told as they come, not 10,000); `simulate algorithm` at
two sizes, one table; `opto sessions`, the full list by design, every row.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.commands.simulate import cohort as cohort_command
from opto_cli.protocol import load_protocol
from opto_cli.simulation import cohort
from opto_cli.simulation.cohort import MemberResult
from opto_cli.testing.synthetic import write_participant

runner = CliRunner()
FAILED = {500, 7000}


def _results(n: int, status: str = "complete") -> list[MemberResult]:
    return [
        MemberResult(
            f"SIM{i:05d}" if n > 999 else f"SIM{i:03d}",
            100 + i,
            "failed" if i in FAILED else status,  # type: ignore[arg-type]
            1.5,
            "" if i in FAILED else "S1",
            f"boom {i}" if i in FAILED else "",
        )
        for i in range(1, n + 1)
    ]


def _run(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, results: list[MemberResult]) -> list[str]:
    """`opto simulate cohort -n N` of these results (the sessions not run: only the screen)."""

    def simulate(*_: Any, on_start: Any = None, on_result: Any = None, **__: Any) -> Any:
        on_start()
        for r in results:
            on_result(r)
        return results

    monkeypatch.setattr(cohort, "simulate", simulate)
    data = tmp_path / "sim-data"
    args = ["simulate", "cohort", "-n", str(len(results)), "--data", str(data), "-w", "1"]
    result = runner.invoke(app, args, env={"COLUMNS": "80"})
    assert result.exit_code == (1 if any(r.status == "failed" for r in results) else 0)
    assert "Traceback" not in result.output
    return result.output.splitlines()


def _rows(lines: list[str]) -> list[str]:
    return [line for line in lines if line.startswith("│")]


def test_a_cohort_of_10000_shows_its_first_and_last_rows_its_failures_and_counts(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    lines = _run(monkeypatch, tmp_path, _results(10_000))
    rows = _rows(lines)
    named = [r.split()[1] for r in rows]
    first, last = cohort_command.FIRST, cohort_command.LAST
    assert named[:first] == [f"SIM{i:05d}" for i in range(1, first + 1)]
    assert named[-last:] == [f"SIM{i:05d}" for i in range(10_001 - last, 10_001)]
    assert "SIM00500" in named and "SIM07000" in named  # every failure (of at most 10) shown
    assert len(rows) == first + last + 2 + 3  # 2 failures, 3 gaps
    shown = " ".join(lines)
    for gap in ("489 more: 489 complete", "6,499 more: 6,499 complete", "2,995 more"):
        assert gap in shown
    assert "Every participant: opto sessions" in shown and "sim-data" in shown
    assert "9998 run, 0 already complete, 2 failed" in shown
    assert len(lines) < 60  # a screen, not 10,000 rows


@pytest.mark.parametrize("more", [0, 1])
def test_a_cohort_of_the_whole_table_is_listed_whole_and_one_more_is_not(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, more: int
) -> None:
    n = cohort_command.WHOLE_TABLE + more
    lines = _run(monkeypatch, tmp_path, _results(n))
    rows = _rows(lines)
    if more:
        assert len(rows) == cohort_command.FIRST + cohort_command.LAST + 1
        assert any(f"{n - 15} more: {n - 15} complete" in r for r in rows)
        assert "Every participant: opto sessions" in " ".join(lines)
    else:
        assert [r.split()[1] for r in rows] == [f"SIM{i:03d}" for i in range(1, n + 1)]
        assert "Every participant" not in " ".join(lines)


def test_a_rerun_of_10000_all_done_before_counts_them_skipped(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    FAILED.clear()
    try:
        lines = _run(monkeypatch, tmp_path, _results(10_000, "skipped"))
    finally:
        FAILED.update({500, 7000})
    assert any("9,985 more: 9,985 skipped" in r for r in _rows(lines))
    assert "0 run, 10000 already complete, 0 failed" in " ".join(lines)


def test_a_cohort_that_all_failed_shows_its_first_failures_not_10000(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    results = [
        MemberResult(f"SIM{i:05d}", i, "failed", 0.1, "", "no robot") for i in range(1, 10_001)
    ]
    lines = _run(monkeypatch, tmp_path, results)
    rows = _rows(lines)
    assert len(rows) == cohort_command.FIRST + cohort_command.LAST + 1
    assert any("9,985 more: 9,985 failed" in r for r in rows)
    told = [line for line in lines if " failed: no robot" in line]
    assert told == [f"SIM{i:05d} failed: no robot" for i in range(1, cohort_command.FAILURES + 1)]
    assert "More failed: the table counts them." in lines
    assert len(lines) < 60


def test_the_algorithm_studys_table_does_not_grow_with_its_participants(tmp_path: Path) -> None:
    sizes = []
    for n in (3, 300):
        args = ["simulate", "algorithm", "-n", str(n), "--readings", "inclusive", "-w", "1"]
        result = runner.invoke(app, args, env={"COLUMNS": "80"})
        assert result.exit_code == 0, result.output
        sizes.append(len(result.output.splitlines()))
    assert sizes[0] == sizes[1]


def test_opto_sessions_is_the_full_list(tmp_path: Path) -> None:
    """Where the cohort table sends the reader: every session, one row each. The sessions end
    after their practice (what `sessions` lists is each one's row, not how far it got: whole
    synthetic sessions were most of the test's time)."""
    data = tmp_path / "data"
    protocol = load_protocol()
    for n in range(1, cohort_command.WHOLE_TABLE + 2):
        write_participant(
            data, protocol, f"P{n:02d}", n, status="aborted", stop_after="practice_before"
        )
    result = runner.invoke(app, ["sessions", str(data)], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    listed = [line.split()[0] for line in result.output.splitlines() if line.startswith("P")]
    assert listed == [f"P{i:02d}" for i in range(1, cohort_command.WHOLE_TABLE + 2)]
