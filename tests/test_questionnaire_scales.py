"""A questionnaire's scale changed after scores were recorded is named, not read on the new
scale (issue 31): each participant's `questionnaire_scales.json` records the scale each
instrument's scores were given on, with the first of them; an import or an entry at the prompt
on another scale is refused before anything is written, and `opto analyze` refuses the
participant's questionnaires (or leaves them out by name with --skip-bad).

The corpus: 6 cases: an import, an entry at the prompt and an analysis after the scale changed;
the record as written; a record that is not one; scores from before the record (nothing to
check, the next import records the scale).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.analysis import load
from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.questionnaire import load_instruments
from opto_cli.vocab import QUESTIONNAIRE_FILE, SCALES_FILE

runner = CliRunner()
INSTRUMENTS = load_instruments()
TLX = [item.id for item in INSTRUMENTS.instruments["nasa_tlx"].items]


def _export(path: Path, scores: list[str]) -> Path:
    with path.open("w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(["participant", "instrument", "item", "score"])
        for item, score in zip(TLX, scores, strict=True):
            w.writerow(["P01", "nasa_tlx", item, score])
    return path


def _wide_tlx(tmp_path: Path) -> Path:
    """The paper's file with NASA-TLX on 0–100 (steps of 1): its 1–7 scores fit it too."""
    text = INSTRUMENTS.path.read_text(encoding="utf-8")
    start, end = text.index("[instruments.nasa_tlx]"), text.index("[instruments.mdmt]")
    block = text[start:end].replace("min = 1\nmax = 7\nagree = 5", "min = 0\nmax = 100\nagree = 50")
    assert block != text[start:end]
    path = tmp_path / "wide.toml"
    path.write_text(text[:start] + block + text[end:], encoding="utf-8")
    return path


def _imported(tmp_path: Path, *args: str) -> Path:
    """P01's NASA-TLX scores (each 1–7) imported on the paper's 1–7 scale."""
    data = tmp_path / "data"
    export = _export(tmp_path / "tlx.csv", ["3", "2", "5", "4", "6", "1"])
    imported = runner.invoke(
        app, ["questionnaire", "--import", str(export), "--data", str(data), "--create", *args]
    )
    assert imported.exit_code == 0, imported.output
    return data


CHANGED = "nasa_tlx's scores were given on 1–7, but {} has it on 0–100 now"


def test_the_record_says_what_the_scores_were_given_on(tmp_path: Path) -> None:
    data = _imported(tmp_path)
    record = json.loads((data / "P01" / SCALES_FILE).read_text(encoding="utf-8"))
    assert record == {"scales": {"nasa_tlx": {"max": 7, "min": 1, "step": 1}}}


def test_an_import_on_a_changed_scale_is_refused_writing_nothing(tmp_path: Path) -> None:
    data = _imported(tmp_path)
    wide = _wide_tlx(tmp_path)
    before = {p.name: p.read_bytes() for p in (data / "P01").iterdir()}
    export = _export(tmp_path / "more.csv", ["30", "20", "50", "40", "60", "10"])
    args = ["questionnaire", "--import", str(export), "--data", str(data)]
    result = runner.invoke(app, [*args, "--questionnaires", str(wide)])
    assert result.exit_code == 2, result.output
    said = " ".join(result.stderr.split())
    assert f"{data / 'P01' / SCALES_FILE}: {CHANGED.format(wide)}" in said, said
    assert {p.name: p.read_bytes() for p in (data / "P01").iterdir()} == before


def test_an_entry_at_the_prompt_on_a_changed_scale_is_refused_before_asking(
    tmp_path: Path,
) -> None:
    data = _imported(tmp_path)
    wide = _wide_tlx(tmp_path)
    before = (data / "P01" / QUESTIONNAIRE_FILE).read_bytes()
    args = ["questionnaire", "--participant", "P01", "--when", "post", "--data", str(data)]
    result = runner.invoke(
        app, [*args, "--questionnaires", str(wide), "--again"], input="50\n" * 60
    )
    assert result.exit_code == 2, result.output
    assert CHANGED.format(wide) in " ".join(result.stderr.split())
    assert "NASA" not in result.stdout  # nothing asked
    assert (data / "P01" / QUESTIONNAIRE_FILE).read_bytes() == before


def test_analyze_refuses_scores_given_on_another_scale_or_names_them_skipped(
    tmp_path: Path,
) -> None:
    from opto_cli.protocol import load_protocol
    from opto_cli.testing import synthetic

    data = _imported(tmp_path)
    synthetic.write_participant(data, load_protocol(), "P01", 1)
    load.load_study(data, instruments=INSTRUMENTS)  # on the scale they were given on
    wide = load_instruments(_wide_tlx(tmp_path))
    with pytest.raises(OptoError) as refused:
        load.load_study(data, instruments=wide)
    assert CHANGED.format(wide.path) in refused.value.message
    study = load.load_study(data, instruments=wide, skip_bad=True)
    assert [s.what for s in study.skipped] == ["P01 questionnaires"]


def test_a_record_that_is_not_one_is_refused_naming_it(tmp_path: Path) -> None:
    data = _imported(tmp_path)
    (data / "P01" / SCALES_FILE).write_text('{"scales": {"nasa_tlx": {"min": 1}}}')
    export = _export(tmp_path / "again.csv", ["3", "2", "5", "4", "6", "2"])
    result = runner.invoke(app, ["questionnaire", "--import", str(export), "--data", str(data)])
    assert result.exit_code == 2, result.output
    assert f"{data / 'P01' / SCALES_FILE}: expected" in " ".join(result.stderr.split())


def test_scores_from_before_the_record_are_read_and_the_next_import_records(
    tmp_path: Path,
) -> None:
    data = _imported(tmp_path)
    (data / "P01" / SCALES_FILE).unlink()  # as opto wrote them before it kept the record
    from opto_cli.protocol import load_protocol
    from opto_cli.testing import synthetic

    synthetic.write_participant(data, load_protocol(), "P01", 1)
    load.load_study(data, instruments=load_instruments(_wide_tlx(tmp_path)))  # cannot tell
    export = _export(tmp_path / "again.csv", ["3", "2", "5", "4", "6", "2"])
    result = runner.invoke(app, ["questionnaire", "--import", str(export), "--data", str(data)])
    assert result.exit_code == 0, result.output
    assert json.loads((data / "P01" / SCALES_FILE).read_text())["scales"]["nasa_tlx"]["max"] == 7
