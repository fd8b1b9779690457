"""What `opto analyze` prints and writes: the golden report.md, stats.json, CSV and figures."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.analysis import load, report, results
from opto_cli.analysis.results import Results, Stats
from opto_cli.cli import app
from tests.conftest import figures_copied_from

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
STUDY = FIXTURES / "study"
STUDY_PROTOCOL = FIXTURES / "protocol.toml"
GOLDEN = Path(__file__).resolve().parent / "golden_report.md"
runner = CliRunner()


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


def test_report_md_of_the_fixture_is_the_golden_one(fixture_results: Results) -> None:
    text = report.markdown(report.sections(fixture_results.stats), list(report.FIGURES))
    if os.environ.get("OPTO_UPDATE_GOLDEN"):
        GOLDEN.write_text(text, encoding="utf-8")
    assert text == GOLDEN.read_text(encoding="utf-8")


def test_out_writes_every_file(
    tmp_path: Path, fixture_study_out: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every file of `analyze --out`; its figures are copied from `fixture_study_out` (the
    same analyze with `--spss`, whose figures test_analysis_figures judges), not drawn again."""
    out = tmp_path / "results"
    figures_copied_from(monkeypatch, fixture_study_out)
    result = runner.invoke(
        app, ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in out.iterdir() if p.name != ".opto-outputs.json")
    assert names == sorted(
        [
            "summary.csv",
            "trials.csv",
            "datapackage.json",
            "stats.json",
            "report.md",
            *report.FIGURES,
        ]
    )
    for name in report.FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "report.md").read_text() == GOLDEN.read_text()
    stats = json.loads((out / "stats.json").read_text())
    assert stats["data"]["participants"] == 8
    rows = list(csv.DictReader(io.StringIO((out / "summary.csv").read_text())))
    assert [r["participant"] for r in rows] == [f"P0{n}" for n in range(1, 9)]
    p03 = next(r for r in rows if r["participant"] == "P03")
    assert p03["sessions"] == "S1;S2" and p03["evaluation_trials"] == "10"
    tuned = {r["parameter"]: r["value"] for r in read_csv(STUDY / "P03" / "S1" / "tuned.csv")}
    assert [p03[f"tuned_{name}"] for name in tuned] == list(tuned.values())


def test_stats_json_holds_every_test_with_statistic_p_and_n(fixture_stats: dict[str, Any]) -> None:
    stats = fixture_stats
    tests = [t["test"] for t in stats["tuned"].values()] + [
        f["test"] for f in stats["fluency"].values()
    ]
    assert len(tests) == 9
    for t in tests:
        assert {"test", "statistic", "p", "n", "n_used", "z", "r", "p_method"} <= set(t)
    for c in stats["correlations"].values():
        assert {"test", "r", "p", "n"} <= set(c)


def test_json_format_prints_stats_json_only(tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL), "--format", "json"]
    )
    assert result.exit_code == 0
    assert json.loads(result.stdout)["format"] == 1
    assert "Left out P09/S1 (aborted" in result.stderr


def test_terminal_tables(fixture_stats: dict[str, Any]) -> None:
    result = runner.invoke(app, ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL)])
    assert result.exit_code == 0
    for title in (
        "Handover success",
        "Tuned values against the range's midpoint",
        "Evaluation: naming one's own handover",
        "Fluency before",
        "Questionnaires",
        "Correlations",
    ):
        assert title in result.stdout
    sr = fixture_stats["success_rate"]
    assert f"{sr['mean'] * 100:.2f} ± {sr['sd'] * 100:.2f}" in result.stdout


def test_at_80_columns_every_table_column_is_whole() -> None:
    """A table too wide for the terminal is split (the row labels repeated), never cut."""
    args = ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL)]
    narrow_run = runner.invoke(app, args, env={"COLUMNS": "80"})
    narrow = narrow_run.stdout
    wide = runner.invoke(app, args, env={"COLUMNS": "250"}).stdout
    tables = [line for line in narrow.splitlines() if "  " in line.strip()]  # not prose
    assert tables and max(len(line) for line in tables) <= 80
    # the prose too: the notes under each table and on stderr wrap at the terminal's width
    prose = [*narrow.splitlines(), *narrow_run.stderr.splitlines()]
    assert max(len(line) for line in prose) <= 80, max(prose, key=len)
    assert max(len(line) for line in wide.splitlines()) > 80  # the fixture's notes are long
    assert "…" not in narrow
    cells = {cell for line in wide.splitlines() if "  " in line for cell in line.split("  ")}
    cells = {c.strip() for c in cells if c.strip() and len(c.strip()) < 40}
    missing = [c for c in cells if c not in narrow]
    assert not missing, missing  # every header and cell is there, whole
    tuned = narrow[narrow.index("Tuned values against") : narrow.index("Side (y) kept")]
    assert tuned.count("Speed (v_max)") == 2  # split in two, each with the parameter column
    assert "exact (sign-flip)" in tuned and " n′ " in tuned


def test_help_ends_with_an_example() -> None:
    for command in ("analyze", "questionnaire"):
        result = runner.invoke(app, [command, "--help"])
        assert result.exit_code == 0 and "Example: opto " + command in result.stdout


def test_the_results_are_typed_and_stats_json_is_their_dict(
    fixture_results: Results, fixture_stats: dict[str, Any]
) -> None:
    stats = fixture_results.stats
    assert isinstance(stats, Stats)
    with pytest.raises(dataclasses.FrozenInstanceError):
        stats.format = 2  # type: ignore[misc]
    assert list(fixture_stats) == [
        "format",
        "opto_version",
        "protocols",
        "parameters",
        "data",
        "handovers",
        "success_rate",
        "comparisons",
        "tuned",
        "evaluation",
        "fluency",
        "fluency_not_measured",
        "sample",
        "session_minutes",
        "questionnaires",
        "correlations",
    ]
    assert list(fixture_stats["data"]) == [
        "participants",
        "sessions",
        "evaluates",
        "pilots",
        "simulated",
        "left_out",
        "skipped",
        "notes",
    ]
    assert stats.tuned["v_max"].test.p == fixture_stats["tuned"]["v_max"]["test"]["p"]
    assert stats.success_rate.rate.mean == fixture_stats["success_rate"]["mean"]
    assert stats.evaluation.score.correct.n == fixture_stats["evaluation"]["score"]["n"]
    assert stats.questionnaires is not None
    assert [s.scale for s in stats.questionnaires.scales] == [
        s["scale"] for s in fixture_stats["questionnaires"]["scales"]
    ]


def test_without_questionnaires_their_parts_are_null(tmp_path: Path) -> None:
    root = tmp_path / "data"
    shutil.copytree(STUDY / "P01", root / "P01")
    shutil.copytree(STUDY / "P02", root / "P02")
    res = results.analyse(load.load_study(root, protocol=STUDY_PROTOCOL, instruments=None))
    assert res.stats.questionnaires is None and res.stats.correlations is None
    tree = json.loads(report.stats_json(res.stats))
    assert tree["questionnaires"] is None and tree["correlations"] is None
    titles = [s.title for s in report.sections(res.stats)]
    assert "Questionnaires" not in titles and titles[0] == "Data"


def test_no_preference_answers_are_counted_and_never_read_as_a_choice(
    tmp_path: Path, fixture_study_out: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A study whose participants may answer 0: analyze counts them per participant and
    parameter (stats.json, summary.csv, report.md), trials.csv names neither handover, and
    the tuning paths leave the chosen value empty. Of the figures, only the tuning paths
    (everyone's and one participant's) show the answers: those two are drawn here, and
    `--out` copies the five of `fixture_study_out` (`figures_copied_from`)."""
    from opto_cli.analysis import plotdata
    from opto_cli.protocol import load_protocol
    from opto_cli.testing import synthetic
    from opto_cli.vocab import PARAMETERS

    text = (Path(__file__).resolve().parents[2] / "protocols" / "handover.toml").read_text()
    protocol_path = tmp_path / "allowing.toml"
    protocol_path.write_text(
        text.replace("[participant.choice]\n", "[participant.choice]\nno_preference = true\n")
    )
    protocol = load_protocol(protocol_path)
    root = tmp_path / "data"
    for i, pid in enumerate(("P01", "P02", "P03")):
        synthetic.write_participant(root, protocol, pid, 11 + i)
    expected: dict[tuple[str, str], int] = {}
    for pid in ("P01", "P02", "P03"):
        rows = read_csv(root / pid / "S1" / "choices.csv")
        standing = load.rules.effective_choices(
            __import__("pandas").DataFrame(rows).astype({"comparison": int})
        )
        for name in PARAMETERS:
            mine = standing[(standing["parameter"] == name) & (standing["choice"] == "0")]
            expected[(pid, name)] = len(mine)
    total = sum(expected.values())
    assert total > 0, "the synthetic people answered 0 somewhere"

    out = tmp_path / "out"
    figures_copied_from(monkeypatch, fixture_study_out)
    result = runner.invoke(
        app, ["analyze", str(root), "--protocol", str(protocol_path), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    stats = json.loads((out / "stats.json").read_text())
    effort = stats["comparisons"]
    assert effort["total"]["no_preference"]["answers"] == total
    for name in PARAMETERS:
        given = sum(n for (_, p), n in expected.items() if p == name)
        assert effort["per_parameter"][name]["no_preference"]["answers"] == given
    summary = {r["participant"]: r for r in read_csv(out / "summary.csv")}
    for (pid, name), n in expected.items():
        assert summary[pid][f"no_preference_{name}"] == str(n)
    assert summary["P01"]["no_preference_total"] == str(
        sum(n for (p, _), n in expected.items() if p == "P01")
    )
    md = (out / "report.md").read_text()
    assert "no preference" in md and f"{total} answers from" in md
    trials = read_csv(out / "trials.csv")
    zero = [t for t in trials if t["phase"] == "tuning" and t["choice"] == "0"]
    assert zero and {t["chosen"] for t in zero} == {"false"}
    analysed = results.analyse(load.load_study(root, protocol=protocol_path, instruments=None))
    paths = plotdata.tuning_paths(analysed.trials, analysed.order)
    kept = paths[paths["choice"] == 0]
    assert len(kept) == total and kept["chosen"].isna().all()
    assert paths.loc[paths["choice"] != 0, "chosen"].notna().all()
    from opto_cli.analysis import figures

    everyone = figures.tuning_paths(analysed, tmp_path / "all_paths.png")
    assert everyone.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    who = str(kept["participant"].iloc[0])
    drawn = figures.tuning_paths(analysed, tmp_path / "paths.png", participant=who)
    assert drawn.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
