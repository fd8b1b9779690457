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


def test_power_counts_cohorts_that_reach_alpha_in_the_papers_direction() -> None:
    rows = []
    for reached in (True, True, True, True, False):
        rows.append(
            {
                10: {e.name: {"reached": False, "p": 0.5} for e in power.EFFECTS},
                20: {e.name: {"reached": reached, "p": 0.01} for e in power.EFFECTS},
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
        {n: {e.name: {"reached": k < n // 8, "p": 0.01} for e in power.EFFECTS} for n in sizes}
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
