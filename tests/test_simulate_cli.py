"""`opto simulate` on the command line: algorithm studies, calibration and bad flags."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from opto_cli.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parent.parent


def simulate(*args: str):
    return runner.invoke(app, ["simulate", *args])


def test_algorithm_study_at_zero_noise_matches_the_design_figures(tmp_path) -> None:
    out = tmp_path / "study"
    result = simulate(
        "--algorithm-only",
        "--participants",
        "2000",
        "--readings",
        "printed,inclusive,study-code",
        "--noise",
        "0",
        "--population",
        "uniform",
        "--workers",
        "1",
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    assert "Algorithm study: 2000 simulated participants" in result.output
    assert "No noise (perfectly consistent)" in result.output
    summary = pd.read_csv(out / "study_summary.csv")
    total = summary[summary["parameter"] == "total"].set_index("reading")
    assert total.loc["printed", "comparisons_mean"] == pytest.approx(16.4, abs=0.3)
    assert total.loc["inclusive", "comparisons_mean"] == pytest.approx(19.9, abs=0.3)
    assert total.loc["study-code", "comparisons_mean"] == 20
    runs = pd.read_csv(out / "study_runs.csv")
    assert len(runs) == 2000 * 3 * 5
    assert (out / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_algorithm_study_table_shows_every_reading_and_the_time(tmp_path) -> None:
    result = simulate("--algorithm-only", "-n", "50", "--readings", "inclusive,bayes,stochastic")
    assert result.exit_code == 0, result.output
    for text in ("inclusive", "bayes", "stochastic", "x+y+z", "(group)", "total", "min"):
        assert text in result.output
    assert "comparisons × 50 s" in result.output


def test_calibrate_prints_the_table_and_the_protocol_lines(tmp_path) -> None:
    result = simulate("--calibrate", "--participants", "200", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    for text in ("target", "simulated", "sigma", "0.75", "0.58", "0.53", "[participant.noise]"):
        assert text in result.output
    table = pd.read_csv(tmp_path / "calibration.csv")
    assert set(table["parameter"]) == {"v_max", "f_min", "x"}
    assert (table["n"] >= 200).all()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algorithm-only", "--readings", "inclusive,fast"], "unknown reading 'fast'"),
        (["--algorithm-only", "--participants", "0"], "--participants must be at least 1"),
        (["--participants", "0"], "--participants must be at least 1"),
        (["--algorithm-only", "--workers", "0"], "--workers must be at least 1"),
        (["--algorithm-only", "--noise", "-1"], "--noise must be a number ≥ 0"),
        (["--readings", "inclusive"], "only apply with --algorithm-only"),
        (["--calibrate", "--algorithm-only"], "choose one"),
        (["--out", "x"], "a cohort writes to --data"),
    ],
)
def test_bad_flags_get_a_clear_message(args, message) -> None:
    result = simulate(*args)
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert "Traceback" not in result.output


def test_a_bad_protocol_is_a_clean_error(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (ROOT / "protocols" / "handover.toml").read_text() + "\n[oa.stochastic]\nscale = 0\n"
    )
    result = simulate("--algorithm-only", "-n", "5", "--protocol", str(bad))
    assert result.exit_code == 2
    assert "oa.stochastic.scale" in result.output
    assert "Traceback" not in result.output


def test_help_ends_with_an_example() -> None:
    result = runner.invoke(app, ["simulate", "--help"])
    assert result.exit_code == 0
    assert "Example: opto simulate" in result.output
