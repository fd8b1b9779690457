"""A scripted `--robot manual` session runs to the end and `opto analyze` reports it, with its
fluency marked not measured (no timeline is invented)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.testing.fakes import FakeRobot

runner = CliRunner()


@pytest.mark.slow
def test_a_manual_session_is_analysed_with_fluency_not_measured(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    choices = tmp_path / "choices.txt"
    choices.write_text("1\n" * 80, encoding="utf-8")
    log = tmp_path / "log.txt"
    log.write_text("ok\n" * 200, encoding="utf-8")
    manual = ["run", "--participant", "M01", "--seed", "1", "--data", str(data)]
    manual += ["--choices", str(choices), "--robot", "manual", "--robot-log", str(log)]
    done = runner.invoke(app, manual)
    assert done.exit_code == 0, done.output
    monkeypatch.setattr("opto_cli.session.run.open_robot", FakeRobot())
    timed = ["run", "--participant", "T01", "--seed", "2", "--data", str(data)]
    assert runner.invoke(app, [*timed, "--choices", str(choices)]).exit_code == 0

    out = tmp_path / "out"
    result = runner.invoke(app, ["analyze", str(data), "--out", str(out)])
    assert result.exit_code == 0, result.output
    stats = json.loads((out / "stats.json").read_text())
    assert stats["fluency_not_measured"] == ["M01/S1"]
    assert stats["fluency"]["r_idle"]["before"]["n"] == 1  # T01 only, M01 not as zeros
    assert (
        "Not measured (no activity timeline: a manual robot): M01/S1"
        in (out / "report.md").read_text()
    )
    assert "fluency not measured for 1 session(s)" in " ".join(result.output.split())
