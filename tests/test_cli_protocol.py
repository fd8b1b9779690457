"""`opto protocol validate | show | trace` through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from opto_cli.cli import app

PROTOCOL = Path(__file__).resolve().parent.parent / "protocols" / "handover.toml"

runner = CliRunner()


def test_validate_ok() -> None:
    result = runner.invoke(app, ["protocol", "validate", str(PROTOCOL)])
    assert result.exit_code == 0
    assert result.output.startswith("OK ")
    assert "v_max, x, y, z, f_min" in result.output


def test_validate_bad_file_exits_2_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(PROTOCOL.read_text().replace('min = "13"', 'min = "30"'))
    result = runner.invoke(app, ["protocol", "validate", str(bad)])
    assert result.exit_code == 2
    assert "parameters.f_min.min" in result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_show_lists_parameters_and_phase_counts(tmp_path: Path) -> None:
    result = runner.invoke(app, ["protocol", "show", str(PROTOCOL)], env={"COLUMNS": "120"})
    assert result.exit_code == 0
    for word in ("Speed", "Distance", "Side", "Height", "Grip", "0.025", "practice", "evaluation"):
        assert word in result.output
    # study-code-float: 18-20 comparisons (4, 4-5, 3, 4-5, 3), 2 handovers each
    assert "18–20 comparisons" in result.output and "56–60 handovers in all" in result.output
    inclusive = PROTOCOL.read_text().replace(
        'reading = "study-code-float"', 'reading = "inclusive"'
    )
    (tmp_path / "inclusive.toml").write_text(inclusive)
    result = runner.invoke(
        app, ["protocol", "show", str(tmp_path / "inclusive.toml")], env={"COLUMNS": "120"}
    )
    assert "15–25 comparisons" in result.output and "50–70 handovers in all" in result.output


def trace_json(*args: str) -> dict:
    result = runner.invoke(app, ["protocol", "trace", *args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_trace_json_by_ideal() -> None:
    out = trace_json("v_max", "--ideal", "0.2", "--reading", "printed")
    assert out == {
        "parameter": "v_max",
        "reading": "printed",
        "pairs": [["0.1", "0.8", 1], ["0.1", "0.45", 1]],
        "result": "0.1",
        "stop_reason": "converged",
    }


def test_trace_json_by_choices_uses_the_protocols_reading() -> None:
    out = trace_json("f_min", "--choices", "1, 1,1")
    assert out["reading"] == "study-code-float"
    assert out["pairs"] == [["13", "23", 1], ["13", "18", 1], ["13", "16", 1]]
    assert (out["result"], out["stop_reason"]) == ("13", "converged")
    out = trace_json("f_min", "--choices", "1, 1,1,1", "--reading", "inclusive")
    assert out["pairs"] == [["13", "23", 1], ["13", "18", 1], ["13", "15", 1], ["13", "17", 1]]
    assert (out["result"], out["stop_reason"]) == ("13", "same_choice")


def test_trace_takes_no_preference() -> None:
    out = trace_json("f_min", "--choices", "1,1,0,1,1,1,1", "--reading", "inclusive")
    # the 0 keeps 13 and moves the bound as a 1 would (1,1,1,1 stops on its 4th: same_choice),
    # but the run of 13's wins starts again: four more 1s end it
    assert out["pairs"] == [
        ["13", "23", 1],
        ["13", "18", 1],
        ["13", "15", 0],
        ["13", "17", 1],
        ["13", "19", 1],
        ["13", "21", 1],
        ["13", "23", 1],
    ]
    assert (out["result"], out["stop_reason"]) == ("13", "same_choice")
    table = runner.invoke(app, ["protocol", "trace", "f_min", "--choices", "0,0,0"])
    assert table.exit_code == 0, table.output
    assert "no preference" in table.output
    assert "tuned f_min = 13 N after 3 comparisons (converged)" in table.output


def test_trace_table() -> None:
    result = runner.invoke(app, ["protocol", "trace", "x", "--ideal", "0.9"])
    assert result.exit_code == 0
    assert "tuned x = 0.9 m after 5 comparisons (converged)" in result.output


def test_trace_too_few_and_too_many_choices() -> None:
    few = runner.invoke(app, ["protocol", "trace", "v_max", "--choices", "1,2"])
    assert few.exit_code == 2
    assert "too few choices" in few.output and "at least 2 more" in few.output
    many = runner.invoke(app, ["protocol", "trace", "v_max", "--choices", "1,1,2,1,1"])
    assert many.exit_code == 2
    assert "too many choices" in many.output and "after 4" in many.output


def test_trace_bad_input() -> None:
    cases = [
        (["speed", "--ideal", "1"], "unknown parameter 'speed'"),
        (["v_max", "--ideal", "fast"], "--ideal"),
        (["v_max", "--choices", "1,3"], "item 2 is '3'; each choice is 1, 2 or 0"),
        (["v_max"], "exactly one of --choices and --ideal"),
        (["v_max", "--ideal", "0.2", "--choices", "1"], "exactly one"),
        (["v_max", "--ideal", "0.2", "--reading", "loose"], "unknown reading"),
    ]
    for args, words in cases:
        result = runner.invoke(app, ["protocol", "trace", *args])
        assert result.exit_code == 2, args
        assert words in result.output, (args, result.output)
        assert "Traceback" not in result.output
