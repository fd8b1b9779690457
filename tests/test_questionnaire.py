"""Questionnaires: the instruments file, entering scores at the prompt, importing a survey export,
and `opto analyze` scoring them."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.questionnaire import load_instruments, parse_import, parse_score

runner = CliRunner()
INSTRUMENTS = load_instruments()


def saved(data: Path, participant: str) -> list[dict[str, str]]:
    with (data / participant / "questionnaires.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_the_paper_s_instruments_are_defined() -> None:
    names = set(INSTRUMENTS.instruments)
    assert names == {"tap", "nars", "tam", "nasa_tlx", "mdmt", "godspeed_safety", "fluency"}
    assert {i.name for i in INSTRUMENTS.for_when("pre")} == {"tap", "nars"}
    assert INSTRUMENTS.instruments["tam"].subscales() == (
        "ease_of_use",
        "usefulness",
        "attitude",
        "intention",
    )
    assert INSTRUMENTS.instruments["mdmt"].subscales() == ("reliability", "competency")
    gs = INSTRUMENTS.instruments["godspeed_safety"]
    assert (gs.minimum, gs.maximum) == (1, 5)
    for inst in INSTRUMENTS.instruments.values():
        assert inst.cite, inst.name
        if inst.name != "godspeed_safety":
            assert (inst.minimum, inst.maximum) == (1, 7)
    assert any(i.reverse for i in INSTRUMENTS.instruments["nars"].items)


def test_scores_outside_the_scale_or_not_whole_numbers_are_refused() -> None:
    tam = INSTRUMENTS.instruments["tam"]
    assert parse_score(" 7 ", tam) == 7
    for bad in ("8", "0", "abc", "4.5", "", "+5", "0_5", "٥", "５", "5" * 100):
        with pytest.raises(ValueError, match="a whole number from 1 to 7"):
            parse_score(bad, tam)
    with pytest.raises(ValueError, match="from 1 to 5"):
        parse_score("6", INSTRUMENTS.instruments["godspeed_safety"])


def test_a_bad_instruments_file_names_the_key(tmp_path: Path) -> None:
    path = tmp_path / "q.toml"
    path.write_text('[instruments.x]\nwhen = "later"\n')
    with pytest.raises(OptoError, match=r"q.toml: instruments.x.when: expected pre or post"):
        load_instruments(path)
    path.write_text(
        '[analysis]\ntrust = "nope"\n[instruments.x]\nwhen = "pre"\nmin = 1\nmax = 7\n'
        'agree = 5\nitems = [{ id = "a", label = "A" }]\n'
    )
    with pytest.raises(OptoError, match=r"analysis\.trust: expected one of the scales"):
        load_instruments(path)


def test_prompt_entry_asks_again_until_the_answer_fits(tmp_path: Path) -> None:
    data = tmp_path / "data"
    gs = INSTRUMENTS.instruments["godspeed_safety"]
    answers = ["9", "calm", "4", "", "5", "2"]  # 9 and "calm" and "" are asked again
    result = runner.invoke(
        app,
        [
            "questionnaire",
            "--participant",
            "P07",
            "--when",
            "post",
            "--instrument",
            gs.name,
            "--data",
            str(data),
        ],
        input="\n".join(answers) + "\n",
    )
    assert result.exit_code == 0, result.output
    assert result.output.count("asked again") == 2
    assert "expected a whole number from 1 to 5, got 9" in result.output
    rows = saved(data, "P07")
    assert [(r["when"], r["instrument"], r["item"], r["score"], r["source"]) for r in rows] == [
        ("post", gs.name, item.id, score, "prompt")
        for item, score in zip(gs.items, ["4", "5", "2"], strict=True)
    ]


def test_prompt_entry_of_every_pre_instrument(tmp_path: Path) -> None:
    data = tmp_path / "data"
    items = [i for inst in INSTRUMENTS.for_when("pre") for i in inst.items]
    result = runner.invoke(
        app,
        ["questionnaire", "--participant", "P01", "--when", "pre", "--data", str(data)],
        input="6\n" * len(items),
    )
    assert result.exit_code == 0, result.output
    assert len(saved(data, "P01")) == len(items) == 28


def test_prompt_entry_refuses_what_does_not_fit(tmp_path: Path) -> None:
    result = runner.invoke(app, ["questionnaire", "--participant", "P01"])
    assert result.exit_code == 2 and "give --participant and --when" in result.stderr
    result = runner.invoke(
        app, ["questionnaire", "--participant", "P01", "--when", "pre", "--instrument", "tam"]
    )
    assert result.exit_code == 2 and "tam is a post questionnaire" in result.stderr
    result = runner.invoke(app, ["questionnaire", "--participant", "../x", "--when", "pre"])
    assert result.exit_code == 2 and "not allowed" in result.stderr


def write_export(path: Path, rows: list[tuple[str, str, str, str]]) -> Path:
    with path.open("w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(["participant", "instrument", "item", "score", "submitted"])
        for row in rows:
            w.writerow([*row, "2026-01-01"])
    return path


def test_import_loads_a_survey_export(tmp_path: Path) -> None:
    data = tmp_path / "data"
    export = write_export(
        tmp_path / "survey.csv",
        [
            ("P01", "tap", "tap_01", "6"),
            ("P01", "mdmt", "mdmt_03", "7"),
            ("P02", "nars", "nars_12", "2"),
        ],
    )
    result = runner.invoke(
        app, ["questionnaire", "--import", str(export), "--data", str(data), "--create"]
    )
    assert result.exit_code == 0, result.output
    assert "Imported 3 answers for 2 participant(s): P01 (2), P02 (1)" in result.output
    assert [(r["when"], r["item"], r["source"]) for r in saved(data, "P01")] == [
        ("pre", "tap_01", "import"),
        ("post", "mdmt_03", "import"),
    ]


@pytest.mark.parametrize(
    ("row", "message"),
    [
        (("P01", "tap", "tap_01", "8"), "row 2 (line 3): score for tap tap_01: expected a whole"),
        (("P01", "tap", "tap_01", "x"), "got 'x'"),
        (("P01", "tapp", "tap_01", "3"), "row 2 (line 3): unknown instrument 'tapp'"),
        (("P01", "tap", "tap_99", "3"), "tap has no item 'tap_99'"),
        (("P 1", "tap", "tap_01", "3"), "participant id 'P 1' is not allowed"),
        (("P01", "nars", "nars_01", "3"), "P01 nars nars_01 is given again (first on row 1)"),
    ],
)
def test_import_checks_every_row_and_writes_nothing_when_one_is_bad(tmp_path, row, message):
    data = tmp_path / "data"
    export = write_export(tmp_path / "survey.csv", [("P01", "nars", "nars_01", "3"), row])
    result = runner.invoke(app, ["questionnaire", "--import", str(export), "--data", str(data)])
    assert result.exit_code == 2
    assert f"{export}: " in result.stderr and message in result.stderr
    assert not data.exists()


def test_import_needs_its_columns(tmp_path: Path) -> None:
    path = tmp_path / "survey.csv"
    path.write_text("participant,item,score\nP01,tap_01,3\n")
    with pytest.raises(OptoError, match="missing column"):
        parse_import(path.read_text(), INSTRUMENTS, str(path))


def test_analyze_scores_entered_answers_with_reverse_scoring(tmp_path: Path) -> None:
    from opto_cli.protocol import load_protocol
    from opto_cli.testing import synthetic

    data = tmp_path / "data"
    protocol = load_protocol()
    for n, pid in enumerate(("P01", "P02", "P03"), start=1):
        synthetic.write_participant(data, protocol, pid, n)
    # Godspeed safety: items 1 and 2 as answered, item 3 reverse scored (6 - answer).
    answers = {"P01": ("5", "4", "2"), "P02": ("3", "3", "3"), "P03": ("4", "5", "1")}
    for pid, scores in answers.items():
        result = runner.invoke(
            app,
            [
                "questionnaire",
                "--participant",
                pid,
                "--when",
                "post",
                "--instrument",
                "godspeed_safety",
                "--data",
                str(data),
            ],
            input="\n".join(scores) + "\n",
        )
        assert result.exit_code == 0, result.output
    # P01 corrects item 2 later: the latest row counts.
    export = write_export(tmp_path / "fix.csv", [("P01", "godspeed_safety", "gs_safety_2", "5")])
    assert (
        runner.invoke(
            app, ["questionnaire", "--import", str(export), "--data", str(data)]
        ).exit_code
        == 0
    )
    result = runner.invoke(app, ["analyze", str(data), "--format", "json"])
    assert result.exit_code == 0, result.output
    stats = json.loads(result.stdout)
    scale = next(s for s in stats["questionnaires"]["scales"] if s["scale"] == "godspeed_safety")
    p01, p02, p03 = (5 + 5 + 4) / 3, (3 + 3 + 3) / 3, (4 + 5 + 5) / 3
    assert scale["n"] == 3
    assert scale["mean"] == pytest.approx((p01 + p02 + p03) / 3)
    assert scale["agree"] == 2  # P01 and P03 at or above 4 of 5
    assert next(s for s in stats["questionnaires"]["scales"] if s["scale"] == "mdmt")["n"] == 0


def raw_tlx_instruments(tmp_path: Path) -> Path:
    """A copy of the paper's file whose NASA-TLX is the raw 0–100 one, in steps of 5."""
    text = (INSTRUMENTS.path).read_text()
    start, end = text.index("[instruments.nasa_tlx]"), text.index("[instruments.mdmt]")
    block = text[start:end].replace("min = 1\nmax = 7\nagree = 5", "min = 0\nmax = 100\nagree = 50")
    assert block != text[start:end]
    path = tmp_path / "raw_tlx.toml"
    path.write_text(text[:start] + block.replace("agree = 50", "agree = 50\nstep = 5") + text[end:])
    return path


RAW_TLX = {
    "tlx_mental": "85",
    "tlx_physical": "20",
    "tlx_temporal": "55",
    "tlx_performance": "90",
    "tlx_effort": "60",
    "tlx_frustration": "15",
}


def test_a_raw_nasa_tlx_export_is_refused_on_7_points_saying_where_the_scale_is(tmp_path):
    data = tmp_path / "data"
    export = write_export(
        tmp_path / "tlx.csv", [("P01", "nasa_tlx", item, s) for item, s in RAW_TLX.items()]
    )
    result = runner.invoke(
        app, ["questionnaire", "--import", str(export), "--data", str(data), "--create"]
    )
    assert result.exit_code == 2
    assert "6 problems, nothing imported" in result.stderr
    assert (
        f"{export}: row 1 (line 2): score for nasa_tlx tlx_mental: expected a whole number "
        "from 1 to 7, got 85"
    ) in result.stderr
    hint = " ".join(result.stderr.split())
    assert "The answer scales (nasa_tlx 1–7) are min, max and step" in hint
    assert "raw NASA-TLX is 0–100 in steps of 5" in hint and "--questionnaires" in hint
    assert not data.exists()


def test_a_raw_nasa_tlx_declared_0_to_100_is_imported_and_scored_on_it(tmp_path):
    from opto_cli.protocol import load_protocol
    from opto_cli.testing import synthetic

    scales = raw_tlx_instruments(tmp_path)
    tlx = load_instruments(scales).instruments["nasa_tlx"]
    assert (tlx.minimum, tlx.maximum, tlx.step) == (0, 100, 5)
    assert tlx.range_text() == "0–100 in steps of 5"
    assert parse_score("95", tlx) == 95
    with pytest.raises(ValueError, match="from 0 to 100 in steps of 5, got 101"):
        parse_score("101", tlx)
    with pytest.raises(ValueError, match="in steps of 5, got 42"):
        parse_score("42", tlx)
    data = tmp_path / "data"
    synthetic.write_participant(data, load_protocol(), "P01", 1)
    bad = write_export(
        tmp_path / "bad.csv",
        [("P01", "nasa_tlx", "tlx_mental", "85"), ("P01", "nasa_tlx", "tlx_effort", "105")],
    )
    args = ["--questionnaires", str(scales)]
    result = runner.invoke(app, ["questionnaire", "--import", str(bad), "--data", str(data), *args])
    assert result.exit_code == 2
    assert (
        f"{bad}: row 2 (line 3): score for nasa_tlx tlx_effort: expected a whole number from 0 "
        "to 100 in steps of 5, got 105"
    ) in result.stderr
    assert not (data / "P01" / "questionnaires.csv").exists()
    export = write_export(
        tmp_path / "tlx.csv", [("P01", "nasa_tlx", item, s) for item, s in RAW_TLX.items()]
    )
    args = ["--questionnaires", str(scales)]
    result = runner.invoke(
        app, ["questionnaire", "--import", str(export), "--data", str(data), *args]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["analyze", str(data), "--format", "json", *args])
    assert result.exit_code == 0, result.output
    stats = json.loads(result.stdout)["questionnaires"]["scales"]
    total = next(s for s in stats if s["scale"] == "nasa_tlx")
    # performance is reverse scored on 0–100: 100 - 90
    assert total["mean"] == pytest.approx((85 + 20 + 55 + (100 - 90) + 60 + 15) / 6)
    assert total["range"] == [0, 100] and total["agree"] == 0
    assert next(s for s in stats if s["scale"] == "nasa_tlx.performance")["mean"] == 10
    # the same rows against the paper's 7 points: refused naming the file, not scored as 1–7
    result = runner.invoke(app, ["analyze", str(data), "--format", "json"])
    assert result.exit_code == 2
    assert "questionnaires.csv" in result.stderr
    assert "score 85 is not a whole number from 1 to 7 (nasa_tlx)" in result.stderr
    # a recorded score off the declared step is refused by analyze too
    with (data / "P01" / "questionnaires.csv").open("a") as handle:
        handle.write("post,nasa_tlx,tlx_mental,42,prompt,2026-01-01T00:00:00.000+00:00\n")
    result = runner.invoke(app, ["analyze", str(data), "--format", "json", *args])
    assert result.exit_code == 2
    assert "score 42 is not a whole number from 0 to 100 in steps of 5 (nasa_tlx)" in result.stderr


@pytest.mark.parametrize(
    ("step", "message"),
    [
        ("0", "step: expected a whole number of at least 1, got 0"),
        ("true", "step: expected a whole number of at least 1, got True"),
        ("2.5", "step: expected a whole number of at least 1, got 2.5"),
        ("7", "step: expected max - min to be a whole number of steps"),
    ],
)
def test_a_step_that_does_not_fit_the_scale_is_refused(tmp_path, step, message):
    path = tmp_path / "q.toml"
    path.write_text(
        f'[instruments.x]\nwhen = "pre"\nmin = 0\nmax = 100\nagree = 50\nstep = {step}\n'
        'items = [{ id = "a", label = "A" }]\n'
    )
    with pytest.raises(OptoError, match=f"instruments.x.{message}"):
        load_instruments(path)
