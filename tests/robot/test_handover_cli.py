"""`opto handover` and `opto render` through the real command line app."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app

runner = CliRunner()


def test_handover_json_is_one_object_with_the_results() -> None:
    result = runner.invoke(app, ["handover", "--v-max", "0.6", "--x", "0.85", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    for key in ("success", "failure", "target", "reached", "peak_speed", "release_force"):
        assert key in data
    assert data["success"] is True
    assert data["failure"] is None
    assert data["target"] == [0.85, 0.0, 0.25]  # y and z: the protocol's practice values
    assert max(abs(a - b) for a, b in zip(data["target"], data["reached"], strict=True)) < 0.01
    assert abs(data["peak_speed"] - 0.6) < 0.06
    assert abs(data["release_force"] - 17) < 1  # the practice F_min
    assert data["duration"] == max(i["end"] for i in data["timeline"])
    assert {(i["agent"], i["activity"]) for i in data["timeline"]} >= {
        ("robot", "reach"),
        ("person", "grasp_pull"),
    }
    for interval in data["timeline"]:
        assert set(interval) == {"agent", "activity", "start", "end"}


def test_handover_summary_names_the_outcome_and_shows_the_timeline() -> None:
    result = runner.invoke(app, ["handover", "--f-min", "13", "--seed", "3"])
    assert result.exit_code == 0, result.output
    assert "Handover succeeded" in result.stdout
    assert "grasp_pull" in result.stdout and "retract" in result.stdout


def test_handover_out_of_reach_reports_the_failure() -> None:
    result = runner.invoke(app, ["handover", "--x", "2.0", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert (data["success"], data["failure"], data["timeline"]) == (False, "no_trajectory", [])


def test_render_writes_a_png(tmp_path: Path) -> None:
    out = tmp_path / "handover.png"
    result = runner.invoke(app, ["render", "--out", str(out), "--v-max", "0.8"])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("v_max", ["-0.5", "0", "1e-6", "1e-300", "0.0099", "5.01", "inf", "nan"])
def test_a_bad_value_is_a_clean_error(v_max: str) -> None:
    """Below 0.01 m/s a reach's samples (its duration over the timestep) are unbounded:
    1e-6 allocated over 1 GiB, 1e-300 raised ValueError."""
    result = runner.invoke(app, ["handover", "--v-max", v_max])
    assert result.exit_code == 2
    assert "v_max: expected a number ≥ 0.01 and ≤ 5" in result.output
    assert "Traceback" not in result.output


def test_an_unwritable_picture_is_a_clean_error(tmp_path: Path) -> None:
    result = runner.invoke(app, ["render", "--out", str(tmp_path / "missing" / "h.png")])
    assert result.exit_code == 2
    assert "does not exist" in result.output
    assert "Traceback" not in result.output
