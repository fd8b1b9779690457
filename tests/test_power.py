"""`opto simulate power`: sizes parsed, Wilson intervals, an effect reached only at α in the
paper's direction, nested cohorts analysed as if loaded alone, and a tiny run end to end."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from opto_cli.analysis.load import load_study
from opto_cli.analysis.plotdata import wilson as analysis_wilson
from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.limits import MAX_COHORT, MAX_COHORTS
from opto_cli.protocol import load_protocol
from opto_cli.simulation import power
from opto_cli.testing.synthetic import write_study

from .conftest import POWER_ARGS, PowerRun

runner = CliRunner()


def test_sizes_are_whole_numbers_each_once_in_order() -> None:
    assert power.parse_sizes("30, 10,20,10") == [10, 20, 30]
    for bad in ("ten", "10,1", "", "10;20", "-5", f"10,{MAX_COHORT + 1}"):
        with pytest.raises(OptoError) as caught:
            power.parse_sizes(bad)
        assert "--participants" in caught.value.message


@given(st.integers(1, 200), st.data())
def test_wilson_matches_the_analysis_and_holds_the_share(n: int, data: st.DataObject) -> None:
    k = data.draw(st.integers(0, n))
    low, high = power.wilson(k, n)
    assert (low, high) == pytest.approx(analysis_wilson(k, n))
    assert 0 <= low <= k / n <= high <= 1


def outcome(p: float | None, effect: float | None) -> dict:
    return {"p": p, "effect": effect}


def outcome_row(reached: bool, p: float, reached_holm: bool, p_holm: float) -> dict:
    return {"reached": reached, "p": p, "reached_holm": reached_holm, "p_holm": p_holm}


def test_power_counts_cohorts_that_reach_alpha_in_the_papers_direction() -> None:
    rows = []
    for reached in (True, True, True, True, False):
        rows.append(
            {
                10: {e.name: outcome_row(False, 0.5, False, 1.0) for e in power.EFFECTS},
                20: {e.name: outcome_row(reached, 0.01, False, 0.07) for e in power.EFFECTS},
            }
        )
    table = power.summarise(rows, [10, 20])
    speed = table["tuned_v_max_vs_mid"]
    assert speed["sizes"]["20"]["power"] == pytest.approx(0.8)
    assert speed["sizes"]["20"]["reached"] == 4 and speed["sizes"]["20"]["cohorts"] == 5
    assert speed["sizes"]["10"]["power"] == 0
    assert speed["n_for_80"] == 20
    assert power.cell(speed["sizes"]["20"]) == "80% (38%–96%)"
    assert power.needs_text({"n_for_80": None}, [10, 20]) == "> 20"


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("power-synthetic")
    write_study(root, load_protocol(), 12, seed=4)
    return root


def test_a_nested_cohort_gives_the_figures_of_loading_only_its_people(synthetic: Path) -> None:
    study = load_study(synthetic)
    first = study.participants[:8]
    alone = power.outcomes(load_study(synthetic, participants=first), 0.05)
    assert power.outcomes(power.subset(study, first), 0.05) == alone
    assert alone != power.outcomes(study, 0.05)  # the other 4 people do change the figures
    assert set(alone) == {e.name for e in power.EFFECTS}


def test_an_effect_is_reached_only_below_alpha_and_in_the_papers_direction(
    synthetic: Path,
) -> None:
    got = power.outcomes(load_study(synthetic), 1.0 - 1e-12)  # any p counts: direction decides
    for e in power.EFFECTS:
        effect = got[e.name]["effect"]
        p = got[e.name]["p"]
        if p is not None and p < 1.0 - 1e-12 and effect:
            assert got[e.name]["reached"] == (effect * e.sign > 0), e.name
    nothing = power.outcomes(load_study(synthetic), 1e-300)
    assert not any(v["reached"] for v in nothing.values())


def test_bad_options_are_refused_with_exit_2(tmp_path: Path) -> None:
    for args in (
        ["-n", "10,ten"],
        ["--alpha", "0"],
        ["--alpha", "1"],
        ["-k", "0"],
        ["-k", str(MAX_COHORTS + 1)],
    ):
        result = runner.invoke(app, ["simulate", "power", *args, "--out", str(tmp_path / "p")])
        assert result.exit_code == 2, (args, result.output)
        assert "Traceback" not in result.output
    assert not (tmp_path / "p").exists()


@pytest.mark.slow
def test_power_writes_json_markdown_and_a_figure(power_run: PowerRun, tmp_path: Path) -> None:
    out = tmp_path / "power"
    shutil.copytree(power_run.out, out)  # the run (exit 0) as if made here: reruns write into it
    args = [*POWER_ARGS[2:], "--out", str(out)]
    report = json.loads((out / "power.json").read_text())
    assert report["sizes"] == [2, 3] and report["seeds"] == [5, 6] and report["nested"]
    assert set(report["effects"]) == {e.name for e in power.EFFECTS}
    row = report["effects"]["f_del_after_tuning"]["sizes"]["2"]
    assert row["cohorts"] == 2 and len(row["p"]) == 2
    # 2 people give no signed-rank test (fewer than 6 non-zero differences): never reached
    assert all(e["sizes"]["2"]["reached"] == 0 for e in report["effects"].values())
    # each cohort folder holds the largest size, analysable on its own
    assert sorted(p.name for p in (out / "cohort_1").iterdir() if p.is_dir()) == [
        "SIM001",
        "SIM002",
        "SIM003",
    ]
    assert "N = 3" in (out / "power.md").read_text()
    assert (out / "power.png").stat().st_size > 10_000
    assert "N for 80%" in power_run.output
    assert (
        "r_idle_after_tuning" in report["effects"]
        and not report["effects"]["evaluation_above_chance"]["paper"]
    )
    together = report["joint"]
    assert "evaluation_above_chance" not in together["effects"]
    assert together["sizes"]["3"]["cohorts"] == 2 and together["sizes"]["3"]["reached"] == 0
    for e in report["effects"].values():  # Holm's p is never below the unadjusted one
        for n in ("2", "3"):
            row = e["sizes"][n]
            for p, q in zip(row["p"], row["p_holm"], strict=True):
                assert (p is None) == (q is None) and (p is None or q >= p)
    for text in ("Holm-adjusted", "all the paper's tests", "not a test the paper reports"):
        assert text in " ".join(power_run.output.split())
    assert "## Holm" in (out / "power.md").read_text()
    again = runner.invoke(app, ["simulate", "power", *args], env={"COLUMNS": "100"})
    assert again.exit_code == 0, again.output
    assert json.loads((out / "power.json").read_text()) == report  # a rerun resumes: the same
    other = runner.invoke(app, ["simulate", "power", *args[:-2], "--seed", "9", "--out", str(out)])
    assert other.exit_code == 2 and "another run" in other.output
    assert report["pull"] == "extrapolated"  # the default; each session says so too
    stepped = runner.invoke(app, ["simulate", "power", *args, "--pull", "stepped"])
    assert stepped.exit_code == 2 and "--pull it was made with" in stepped.output


def test_the_console_table_fits_80_columns_with_every_cell_whole() -> None:
    import io

    from rich.console import Console

    from opto_cli.commands.simulate.power import power_table

    sizes = [10, 20, 30, 40]
    rows = [
        {
            n: {e.name: outcome_row(k < n // 8, 0.01, k < n // 16, 0.05) for e in power.EFFECTS}
            for n in sizes
        }
        for k in range(5)
    ]
    report = {
        "sizes": sizes,
        "cohorts": 5,
        "seeds": [1, 2, 3, 4, 5],
        "alpha": 0.05,
        "reading": "study-code-float",
        "effects": power.summarise(rows, sizes),
    }
    console = Console(width=80, record=True, file=io.StringIO())
    console.print(power_table(report))
    text = console.export_text()
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= 80
    for e in power.EFFECTS:
        assert e.label in text
    assert "57–100%" in text and "N for 80%" in text


def test_mirrored_evaluation_scores_are_exact_ties_for_the_signed_rank_test() -> None:
    """4 of 5 and 1 of 5 are as far from chance: one rank, as the test's tie rule says (the
    share less 0.5 in floats gave 0.30000000000000004 and 0.3 and broke the tie)."""
    import numpy as np
    import pandas as pd
    from scipy import stats

    correct = pd.Series([4, 1, 5, 4, 3, 4, 2, 5, 4, 1, 4, 5])
    trials = pd.Series([5] * 12)
    shares = power.above_chance(correct, trials)
    assert shares[0] == -shares[1] == 0.3
    # the whole-number scores, 2·correct − trials, are the same test on a scale free of rounding
    whole = (2 * correct - trials).to_numpy()
    expected = stats.wilcoxon(whole, zero_method="wilcox", method="approx").pvalue
    got = stats.wilcoxon(shares.to_numpy(), zero_method="wilcox", method="approx").pvalue
    assert got == pytest.approx(expected, rel=1e-12)
    floats = (correct / trials).astype(float).to_numpy() - 0.5
    assert len(np.unique(np.abs(floats))) > len(np.unique(np.abs(whole)))
    # people who took different numbers of trials: each share is its own exact fraction
    mixed = power.above_chance(pd.Series([3, 6, 2]), pd.Series([4, 8, 4]))
    assert list(mixed) == [0.25, 0.25, 0.0]


def test_effects_with_the_same_curve_are_drawn_once_under_all_their_names() -> None:
    """Seven effects drawn one by one hid the four at power 1 under the last (issue 31.8)."""
    from opto_cli.simulation.figures.power import curves

    def effect(label: str, powers: list[float]) -> dict[str, object]:
        sizes = {
            str(n): {"power": p, "low": p / 2, "high": 1.0}
            for n, p in zip((10, 20), powers, strict=True)
        }
        return {"label": label, "sizes": sizes}

    report = {
        "sizes": [10, 20],
        "effects": {
            "a": effect("speed", [1.0, 1.0]),
            "b": effect("distance", [0.4, 0.9]),
            "c": effect("height", [1.0, 1.0]),
            "d": effect("grip", [1.0, 1.0]),
        },
    }
    drawn = curves(report)
    assert [label for label, _ in drawn] == ["speed, height, grip", "distance"]
    assert [r["power"] for r in drawn[1][1]] == [0.4, 0.9]


def test_wilson_matches_scipys() -> None:
    from scipy import stats

    for k, n in ((0, 10), (3, 10), (10, 10), (11, 14), (7, 40)):
        ci = stats.binomtest(k, n).proportion_ci(method="wilson")
        assert power.wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_n_for_80_is_interpolated_between_sizes_with_its_monte_carlo_interval() -> None:
    sizes = [10, 20, 30, 40]
    assert power.crossing(sizes, [0.3, 0.7, 0.9, 1.0], 0.8) == pytest.approx(25.0)  # by hand
    assert power.crossing(sizes, [0.85, 0.9, 1.0, 1.0], 0.8) == 10.0  # already at the first
    assert power.crossing(sizes, [0.1, 0.2, 0.5, 0.79], 0.8) is None  # 79% is not 80%
    # 11 of 14 is 79%: not reached at its size, but the curve crosses before the next
    k = 14
    rows = [power._share([i < hits for i in range(k)]) for hits in (3, 8, 11, 14)]
    got = power.needed(rows, sizes)
    assert got["n"] == pytest.approx(30 + (0.8 - 11 / 14) * 10 / (1 - 11 / 14))
    low = power.crossing(sizes, [r["high"] for r in rows], 0.8)
    high = power.crossing(sizes, [r["low"] for r in rows], 0.8)
    assert (got["low"], got["high"]) == (low, high)
    assert low == pytest.approx(
        20 + (0.8 - rows[1]["high"]) * 10 / (rows[2]["high"] - rows[1]["high"])
    )
    assert high is None  # 14 of 14's lower bound is 78%: more than 40 may be needed
    assert power.needed_text({"n_needed": got}, sizes) == "31 (21 to > 40)"
    assert power.needed_text({"n_needed": power.needed(rows[:1] * 4, sizes)}, sizes) == "> 40"
    close = [power._share([i < hits for i in range(20)]) for hits in (4, 12, 19, 20)]
    need = power.needed(close, sizes)
    assert need["n"] == pytest.approx(20 + 0.2 * 10 / 0.35)  # 60% at 20, 95% at 30
    high_20, high_30 = power.wilson(12, 20)[1], power.wilson(19, 20)[1]
    assert need["low"] == pytest.approx(20 + (0.8 - high_20) * 10 / (high_30 - high_20))
    low_30, low_40 = power.wilson(19, 20)[0], power.wilson(20, 20)[0]
    assert need["high"] == pytest.approx(30 + (0.8 - low_30) * 10 / (low_40 - low_30))
    assert power.needed_text({"n_needed": need}, sizes) == "26 (21–35)"


def brute_holm(ps: list[float]) -> list[float]:
    """Holm's adjusted p, from its definition: the largest (m − j + 1)·p_(j), at most 1, over
    the p values no larger than this one."""
    m = len(ps)
    ranked = sorted(ps)
    return [max(min(1.0, (m - j) * ranked[j]) for j in range(m) if ranked[j] <= p) for p in ps]


def test_each_cohorts_tests_are_holm_adjusted_and_r_idle_is_among_them(synthetic: Path) -> None:
    """R-IDLE's p is the paired signed-rank test's, recomputed with scipy from the per-person
    before and after values; Holm's adjusted p from its definition, over every test."""
    from scipy import stats

    from opto_cli.analysis.results import analyse

    study = load_study(synthetic)
    got = power.outcomes(study, 0.05)
    results = analyse(study)
    flu = results.fluency
    d = (flu["r_idle_after"] - flu["r_idle_before"]).dropna().to_numpy()
    test = results.stats.fluency["r_idle"].test
    method = stats.PermutationMethod() if test.p_method == "permutation" else test.p_method
    expected = stats.wilcoxon(d, zero_method="wilcox", method=method).pvalue
    assert got["r_idle_after_tuning"]["p"] == pytest.approx(expected, rel=1e-9)
    names = [e.name for e in power.EFFECTS]
    ps = [1.0 if got[n]["p"] is None else got[n]["p"] for n in names]
    for name, adjusted in zip(names, brute_holm(ps), strict=True):
        if got[name]["p"] is not None:
            assert got[name]["p_holm"] == pytest.approx(adjusted, rel=1e-12), name
            assert got[name]["p_holm"] >= got[name]["p"]
        assert got[name]["reached_holm"] <= got[name]["reached"]  # Holm never adds one


def test_joint_power_needs_every_paper_test_in_the_same_cohort() -> None:
    paper = [e for e in power.EFFECTS if e.paper]
    assert [e.name for e in power.EFFECTS if not e.paper] == ["evaluation_above_chance"]
    assert "r_idle_after_tuning" in {e.name for e in paper}
    cohorts = []
    for k in range(4):  # cohort k misses the k-th paper test (k = 3: none missed but holm)
        row = {}
        for i, e in enumerate(power.EFFECTS):
            hit = e.paper is False or i != k
            row[e.name] = outcome_row(hit if k < 3 else True, 0.01, k == 3, 0.01)
        cohorts.append({10: row})
    together = power.joint(cohorts, [10])
    assert together["sizes"]["10"]["reached"] == 1  # only the last cohort has every one
    assert together["sizes"]["10"]["reached_holm"] == 1
    assert together["effects"] == [e.name for e in paper]
    notes = "\n".join(power.notes({"effects": power.summarise(cohorts, [10]), "joint": together}))
    assert "not a test the paper reports" in notes
    assert "discomfort_rest" in notes and "[participant.ideal]" in notes
