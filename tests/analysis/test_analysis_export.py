"""Issue 12: small samples said plainly, CSVs in one unit, Cronbach's α, trials.csv with its
Data Package descriptor (validated with frictionless), and trials.sav read back."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pyreadstat
import pytest
from typer.testing import CliRunner

from opto_cli.analysis import inferential as inf
from opto_cli.analysis import reliability, report
from opto_cli.analysis.results import Correlation, Results
from opto_cli.cli import app
from opto_cli.questionnaire import default_instruments_path

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
STUDY = FIXTURES / "study"
STUDY_PROTOCOL = FIXTURES / "protocol.toml"
runner = CliRunner()


def rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.fixture
def out(fixture_study_out: Path) -> Path:
    """`analyze STUDY --protocol STUDY_PROTOCOL --out … --spss`, run once (tests/conftest.py)."""
    return fixture_study_out


# -- 1. small samples -------------------------------------------------------------------------


def test_one_difference_is_too_few_for_a_wilcoxon_test() -> None:
    res = inf.wilcoxon([0.5], min_used=inf.MIN_USED)
    assert res.too_few and res.statistic is None and res.p is None and res.z is None
    assert res.n_used == 1 and "too few" in (res.note or "")
    assert report.test_cells(res) == ("too few (n′ = 1)", "–", "–", "–")
    # Six non-zero differences of one sign reach the smallest exact p, 2/2^6.
    six = inf.wilcoxon([1, 2, 3, 4, 5, 6], min_used=inf.MIN_USED)
    assert six.p == pytest.approx(2 / 2**6) and six.p_method == "exact"


def test_each_p_says_how_it_was_computed(fixture_results: Results) -> None:
    parts = {s.title: s for s in report.sections(fixture_results.stats)}
    tuned = parts["Tuned values against the range's midpoint"]
    assert tuned.columns[-1] == "p by"
    by_name = {r[0]: r for r in tuned.rows}
    assert by_name["Side (y)"][6] == "too few (n′ = 2)"  # 6 of 8 at the centre
    assert by_name["Speed (v_max)"][-1] == "exact (sign-flip)"  # zeros: permutation
    fluency = parts["Fluency before (first practice block) and after tuning (second)"]
    assert {r[7] for r in fluency.rows} == {"exact"}
    assert "z always comes from the normal approximation" in fluency.lines[0]


def test_a_correlation_not_computed_says_why(fixture_results: Results) -> None:
    stats = fixture_results.stats
    assert stats.correlations is not None
    broken = {"x": Correlation("success_rate", "mdmt", inf.pearson([1, 1, 1], [1, 2, 3]))}
    changed = dataclasses.replace(stats, correlations=broken)
    section = next(s for s in report.sections(changed) if s.title.startswith("Correlations"))
    assert section.rows[0][3] == "not computed: one of the two is constant"


# -- 2. one unit per column -------------------------------------------------------------------


def test_summary_csv_has_percent_columns_named_with_their_unit(
    fixture_results: Results, out: Path
) -> None:
    text = (out / "summary.csv").read_text(encoding="utf-8")
    table = rows(text)
    header = list(table[0])
    assert "success_pct" in header and "h_idle_before_pct" in header
    assert "success_rate" not in header and "h_idle_before" not in header
    p01 = next(r for r in table if r["participant"] == "P01")
    pp = fixture_results.per_participant.set_index("participant")
    assert float(p01["h_idle_before_pct"]) == pytest.approx(
        pp.loc["P01", "h_idle_before"] * 100, abs=5e-5
    )
    for r in table:
        for column, cell in r.items():
            if "." in cell and column not in ("sessions",) and not column.startswith("q_"):
                assert len(cell.split(".")[1]) <= 4, (column, cell)


# -- 3. Cronbach's alpha ----------------------------------------------------------------------


def hand_alpha(matrix: np.ndarray) -> float:
    """α from the variance formula: k/(k−1) · (1 − Σ s²_item / s²_total)."""
    k = matrix.shape[1]
    item_var = sum(np.var(matrix[:, j], ddof=1) for j in range(k))
    total_var = np.var(matrix.sum(axis=1), ddof=1)
    return float(k / (k - 1) * (1 - item_var / total_var))


def test_alpha_of_a_worked_example() -> None:
    # 4 respondents, 3 items (worked by hand): item variances 5/3, 11/12, 11/12 (sum 3.5);
    # sums 5, 7, 10, 12, variance 29/3; α = 3/2 · (1 − 3.5 / (29/3)) = 111/116 = 0.95690.
    import pandas as pd

    m = pd.DataFrame([[1, 2, 2], [2, 3, 2], [3, 4, 3], [4, 4, 4]], columns=["a", "b", "c"])
    res = reliability.cronbach_alpha(m.astype(float))
    assert res.n == 4 and res.alpha == pytest.approx(111 / 116)


def test_alpha_of_every_fixture_scale_matches_the_variance_formula(
    fixture_stats: dict[str, Any],
) -> None:
    spec = tomllib.loads(default_instruments_path().read_text(encoding="utf-8"))["instruments"]
    answers: dict[tuple[str, str], float] = {}  # the latest row of an item counts
    for path in sorted(STUDY.glob("*/questionnaires.csv")):
        for r in csv.DictReader(path.open(encoding="utf-8")):
            answers[(path.parent.name, r["item"])] = float(r["score"])
    people = sorted({p for p, _ in answers})
    checked = 0
    for scale in fixture_stats["questionnaires"]["scales"]:
        inst = spec[scale["instrument"]]
        sub = scale["scale"].partition(".")[2]
        items = [i for i in inst["items"] if not sub or i.get("subscale") == sub]
        complete = [p for p in people if all((p, i["id"]) in answers for i in items)]
        matrix = np.array(
            [
                [
                    (inst["min"] + inst["max"] - answers[(p, i["id"])])
                    if i.get("reverse")
                    else answers[(p, i["id"])]
                    for i in items
                ]
                for p in complete
            ]
        )
        assert scale["alpha_n"] == len(complete)
        if len(items) < 2:
            assert scale["alpha"] is None and scale["alpha_note"] == "a single item"
            continue
        assert scale["alpha"] == pytest.approx(hand_alpha(matrix)), scale["scale"]
        checked += 1
    assert checked >= 15


def test_an_unreversed_item_would_lower_alpha(fixture_stats: dict[str, Any]) -> None:
    scales = {s["scale"]: s for s in fixture_stats["questionnaires"]["scales"]}
    assert scales["tap.dependence"]["alpha"] > 0.5  # all three reverse-scored items agree


# -- 4. trials.csv, datapackage.json, trials.sav -----------------------------------------------


def test_trials_csv_has_one_row_per_handover_with_its_answer(out: Path) -> None:
    trials = rows((out / "trials.csv").read_text(encoding="utf-8"))
    p01 = [t for t in trials if t["participant"] == "P01"]
    with (STUDY / "P01/S1/handovers.csv").open(encoding="utf-8") as handle:
        source = list(csv.DictReader(handle))
    assert len(p01) == len(source)
    assert [t["v_max"] for t in p01] == [s["v_max"] for s in source]
    with (STUDY / "P01/S1/choices.csv").open(encoding="utf-8") as handle:
        first = next(csv.DictReader(handle))
    pair = [
        t
        for t in p01
        if t["parameter"] == first["parameter"] and t["comparison"] == first["comparison"]
    ]
    chosen = [t for t in pair if t["chosen"] == "true"]
    assert len(chosen) == 1 and chosen[0]["slot"] == first["choice"]
    assert chosen[0][first["parameter"]] == first["chosen"]
    practice = [t for t in p01 if t["phase"] == "practice_before"]
    assert all(t["choice"] == "" and t["chosen"] == "" for t in practice)


def test_datapackage_describes_every_csv_and_is_valid(out: Path) -> None:
    descriptor = json.loads((out / "datapackage.json").read_text(encoding="utf-8"))
    written = sorted(p.name for p in out.glob("*.csv"))
    assert sorted(r["path"] for r in descriptor["resources"]) == written
    for resource in descriptor["resources"]:
        header = next(csv.reader((out / resource["path"]).open(encoding="utf-8")))
        fields = resource["schema"]["fields"]
        assert [f["name"] for f in fields] == header
        assert all(f["description"] and f["type"] for f in fields)
    trials = {f["name"]: f for f in descriptor["resources"][1]["schema"]["fields"]}
    assert trials["duration"]["unit"] == "s" and trials["v_max"]["unit"] == "m/s"
    assert trials["success"]["type"] == "boolean" and trials["started_at"]["type"] == "datetime"
    summary = {f["name"]: f for f in descriptor["resources"][0]["schema"]["fields"]}
    assert summary["h_idle_before_pct"]["unit"] == "%"
    import frictionless  # here, not at the top: every xdist worker imports the module (0.3 s)

    report_ = frictionless.Package(str(out / "datapackage.json")).validate()
    assert report_.valid, report_.flatten(["rowNumber", "fieldName", "message"])


def test_spss_file_reads_back_with_labels(out: Path) -> None:
    df, meta = pyreadstat.read_sav(str(out / "trials.sav"))
    trials = rows((out / "trials.csv").read_text(encoding="utf-8"))
    assert len(df) == len(trials)
    assert list(df.columns) == list(trials[0])
    labels = meta.variable_value_labels
    assert labels["phase"][2.0] == "tuning" and labels["success"] == {0.0: "no", 1.0: "yes"}
    assert labels["parameter"][1.0] == "Speed (v_max)"
    assert meta.column_names_to_labels["duration"].endswith("(s)")
    first = df.iloc[0]
    assert labels["phase"][first["phase"]] == trials[0]["phase"]
    assert first["duration"] == pytest.approx(float(trials[0]["duration"]))
    assert first["success"] == (1.0 if trials[0]["success"] == "true" else 0.0)


def test_spss_needs_out() -> None:
    result = runner.invoke(
        app, ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL), "--spss"]
    )
    assert result.exit_code != 0 and "--out" in result.output


# -- 5. figures -------------------------------------------------------------------------------


def test_every_figure_opens_at_its_size(out: Path) -> None:
    from matplotlib import image

    sizes = {
        "tuned_values.png": (320, 1300),
        "tuning_paths.png": (320, 1300),
        "evaluation.png": (340, 640),
        "fluency.png": (320, 1000),
        "comparisons.png": (300, 800),
    }
    assert set(sizes) == set(report.FIGURES)
    for name in report.FIGURES:
        pixels = image.imread(out / name)
        assert pixels.ndim == 3 and pixels.shape[0] > 100 and pixels.shape[1] > 300, name
        if name in sizes:
            assert pixels.shape[:2] == sizes[name], name
