"""The figures fit for a paper (issue 12, point 5): what each draws (`plotdata`, checked as
DataFrames), the Wilson interval against a hand computation, `--participant`, and each PNG
at its pixel size."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pandas as pd
import pytest
from matplotlib import image
from typer.testing import CliRunner

from opto_cli.analysis import figures, plotdata
from opto_cli.analysis.results import MovedParameter, Results
from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import Parameter, load_protocol
from tests.conftest import figures_copied_from

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
STUDY = FIXTURES / "study"
STUDY_PROTOCOL = FIXTURES / "protocol.toml"
runner = CliRunner()


def pixels(path: Path) -> tuple[int, int]:
    array = image.imread(path)
    assert array.ndim == 3
    return int(array.shape[0]), int(array.shape[1])


# -- tuned values -----------------------------------------------------------------------------


def test_tuned_values_have_one_bar_per_grid_value_and_one_per_off_grid_value() -> None:
    p = load_protocol().parameters["v_max"]  # 0.1 … 0.8 step 0.1, midpoint 0.45 (off-grid)
    tuned = pd.DataFrame(
        {"participant": ["A", "B", "C", "D"], "parameter": "v_max"}
        | {"value_text": ["0.45", "0.45", "0.1", "0.8"]}
    )
    counts = plotdata.tuned_counts(tuned, p)
    grid = [str(v) for v in p.grid()]
    assert counts.loc[counts["on_grid"], "value_text"].tolist() == grid
    assert len(grid) == 8
    assert counts.loc[~counts["on_grid"], "value_text"].tolist() == ["0.45"]
    assert counts["value"].is_monotonic_increasing
    by = dict(zip(counts["value_text"], counts["participants"], strict=True))
    assert by["0.45"] == 2 and by["0.1"] == 1 and by["0.8"] == 1 and by["0.3"] == 0
    assert counts["participants"].sum() == 4


def test_side_has_every_grid_value_with_max_off_the_step() -> None:
    p = load_protocol().parameters["y"]  # -0.2 … 0.2 step 0.075: max is off the step grid
    tuned = pd.DataFrame({"participant": ["A"], "parameter": ["y"], "value_text": ["0"]})
    counts = plotdata.tuned_counts(tuned, p)
    on = counts.loc[counts["on_grid"], "value"].tolist()
    assert on == [float(v) for v in p.grid()] and on[0] == -0.2 and on[-1] == 0.2
    assert counts.loc[~counts["on_grid"], "value_text"].tolist() == ["0"]


# -- tuning paths -----------------------------------------------------------------------------


def test_tuning_paths_are_the_effective_choices(fixture_results: Results) -> None:
    paths = plotdata.tuning_paths(fixture_results.trials, fixture_results.order)
    assert len(paths) == int(fixture_results.comparisons["comparisons"].sum())
    first = paths[(paths["participant"] == "P01") & (paths["parameter"] == "v_max")]
    assert first["comparison"].tolist() == list(range(1, len(first) + 1))
    row = first.iloc[0]  # comparison 1 shows min against max
    assert {row["option_1"], row["option_2"]} == {0.1, 0.8}
    chosen = paths.apply(lambda r: r["option_1"] if r["choice"] == 1 else r["option_2"], axis=1)
    assert (paths["chosen"] == chosen).all()
    # Each walk ends on its tuned value: the last value chosen.
    tuned = fixture_results.tuned.set_index(["participant", "parameter"])["value"]
    last = paths.groupby(["participant", "parameter"])["chosen"].last()
    assert len(last) == len(tuned)
    assert (last.sub(tuned.reindex(last.index)).abs() < 1e-9).all()


def test_one_participants_paths(fixture_results: Results, tmp_path: Path) -> None:
    path = figures.tuning_paths(fixture_results, tmp_path / "p.png", participant="P01")
    assert pixels(path) == (320, 1300)
    with pytest.raises(OptoError, match="P99"):
        figures.tuning_paths(fixture_results, tmp_path / "q.png", participant="P99")


def test_participant_option_draws_that_participants_paths(
    tmp_path: Path, fixture_study_out: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    base = ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL), "--out", str(out)]
    figures_copied_from(monkeypatch, fixture_study_out)  # the five; P03's is drawn
    result = runner.invoke(app, [*base, "--participant", "P03"])
    assert result.exit_code == 0, result.output
    assert pixels(out / "tuning_paths_P03.png") == (320, 1300)
    assert "tuning_paths_P03.png" in result.output


def test_unknown_participant_is_a_clean_error_naming_the_known_ids(tmp_path: Path) -> None:
    base = ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL)]
    result = runner.invoke(app, [*base, "--out", str(tmp_path / "o"), "--participant", "P77"])
    assert result.exit_code != 0
    assert "P77" in result.output and "P01, P02" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "o").exists()
    result = runner.invoke(app, [*base, "--participant", "P01"])
    assert result.exit_code != 0 and "--out" in result.output


# -- evaluation -------------------------------------------------------------------------------


def test_wilson_interval_of_44_of_60_by_hand() -> None:
    # p = 44/60, z = 1.959964: centre (p + z²/120) / (1 + z²/60) = 0.719293,
    # half z·√(p(1 − p)/60 + z²/14400) / (1 + z²/60) = 0.109380.
    low, high = plotdata.wilson(44, 60)
    assert low == pytest.approx(0.609913, abs=1e-6)
    assert high == pytest.approx(0.828674, abs=1e-6)
    assert plotdata.wilson(0, 10)[0] == 0.0
    assert plotdata.wilson(10, 10)[1] == pytest.approx(1.0)
    assert all(v != v for v in plotdata.wilson(0, 0))  # NaN without trials
    # three people who all missed: the interval starts at 0 exactly (rounding left 5.6e-17,
    # above the share, and the figure's error bar went negative)
    assert plotdata.clustered_wilson([(1, 0), (1, 0), (1, 0)])[0] == 0.0
    assert plotdata.clustered_wilson([(1, 1), (1, 1), (1, 1)])[1] == 1.0


def test_the_evaluation_interval_counts_people_not_trials() -> None:
    # 4 people x 10 trials, shares 1.0, 1.0, 0.2, 0.4: p = 26/40 = 0.65.
    # Residuals c - p·n: 3.5, 3.5, -4.5, -2.5; their squares sum to 51; robust variance
    # 4/3 · 51 / 1600 = 0.0425; binomial 0.65 · 0.35 / 40 = 0.0056875; deff = 7.4725;
    # n_eff = 40 / 7.4725 = 5.3529, and the Wilson interval at n_eff.
    people = [(10, 10), (10, 10), (10, 2), (10, 4)]
    low, high = plotdata.clustered_wilson(people)
    z, n, p = 1.959964, 40 / (4 / 3 * 51 / 1600 / (0.65 * 0.35 / 40)), 0.65
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * (p * (1 - p) / n + z**2 / (4 * n**2)) ** 0.5 / (1 + z**2 / n)
    assert (low, high) == (pytest.approx(centre - half), pytest.approx(centre + half))
    plain = plotdata.wilson(26, 40)
    assert low < plain[0] and high > plain[1]  # wider than trials taken as independent
    # everyone alike: deff below 1 is floored, so never narrower than the plain interval
    alike = plotdata.clustered_wilson([(10, 6), (10, 7), (10, 6), (10, 7)])
    assert alike[0] <= plotdata.wilson(26, 40)[0] + 1e-12
    # all named: each person counts once
    assert plotdata.clustered_wilson([(5, 5), (5, 5)]) == pytest.approx(plotdata.wilson(2, 2))
    assert all(v != v for v in plotdata.clustered_wilson([(10, 8)]))  # one person: none


def test_evaluation_shares_per_moved_parameter() -> None:
    moved = {"v_max": MovedParameter(60, 30, 44, 44 / 60), "x": MovedParameter(30, 30, 12, 0.4)}
    shares = plotdata.evaluation_shares(moved)
    assert shares["parameter"].tolist() == ["v_max", "x"]
    assert shares["trials"].tolist() == [60, 30] and shares["correct"].tolist() == [44, 12]
    assert shares.loc[0, "low"] == pytest.approx(0.609913, abs=1e-6)
    assert (shares["low"] < shares["share"]).all() and (shares["share"] < shares["high"]).all()


# -- every figure -----------------------------------------------------------------------------


def test_each_figure_at_its_size(fixture_study_out: Path) -> None:
    """The fixture study's figures as `opto analyze --out` drew them (`draw_all`, run once per
    test run: `fixture_study_out`)."""
    sizes = {p.name: pixels(p) for p in sorted(fixture_study_out.glob("*.png"))}
    assert sizes == {
        "tuned_values.png": (320, 1300),
        "tuning_paths.png": (320, 1300),
        "evaluation.png": (340, 640),
        "fluency.png": (320, 1000),
        "comparisons.png": (300, 800),
    }


def test_figures_draw_a_study_without_evaluation_or_fluency(
    fixture_results: Results, tmp_path: Path
) -> None:
    """The evaluation and fluency figures of a study with neither. The other three figures
    draw only what this study shares with the fixture study's, which `fixture_study_out`
    draws: they are not drawn again."""
    import dataclasses

    from opto_cli.analysis.results import Evaluation

    empty_eval = dataclasses.replace(fixture_results.stats.evaluation, per_parameter={})
    assert isinstance(empty_eval, Evaluation)
    stats = dataclasses.replace(fixture_results.stats, evaluation=empty_eval)
    bare = dataclasses.replace(
        fixture_results, stats=stats, fluency=fixture_results.fluency.iloc[:0]
    )
    for draw, name in (
        (figures.evaluation_shares, "evaluation"),
        (figures.fluency_pairs, "fluency"),
    ):
        assert pixels(draw(bare, tmp_path / f"{name}.png"))[0] > 100


def test_the_style_is_applied_and_does_not_leak() -> None:
    import matplotlib

    before = matplotlib.rcParams["axes.spines.top"]
    p = Parameter("v", "V", "v", "m/s", Decimal("0"), Decimal("1"), Decimal("2"), Decimal("1"))
    assert plotdata.tuned_counts(pd.DataFrame(columns=["parameter", "value_text"]), p)[
        "participants"
    ].tolist() == [0, 0, 0]
    assert figures.STYLE["axes.spines.top"] is False
    assert matplotlib.rcParams["axes.spines.top"] == before
