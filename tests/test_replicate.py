"""`opto simulate replicate` judged on spreads: the consistency of the paper's own figures, each
cohort's SD and range against the paper's, the console's formatting, and a tiny run end to end."""

from __future__ import annotations

import io
import json
import shutil
import statistics
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import load_protocol
from opto_cli.simulation import algorithm_study, cohort, consistency, replicate
from opto_cli.simulation.participant import draw
from tests.conftest import PROCESS_COHORT_ARGS, StudyOut

runner = CliRunner()


def test_the_papers_total_puts_28_to_30_people_at_its_range_ends() -> None:
    found = list(consistency.compositions(30, range(18, 22), "19.2", "1.5"))
    assert found
    for c in found:  # each really has the reported figures
        values = [v for v, k in c.items() for _ in range(k)]
        assert len(values) == 30
        assert round(statistics.fmean(values), 1) == 19.2
        assert round(statistics.stdev(values), 1) == 1.5
    ends = {c[18] + c[21] for c in found if c[18] and c[21]}
    assert min(ends) == 28 and max(ends) == 30
    need = consistency.needs("total", 30, "19.2", "1.5", (18, 19, 20), (18, 21))
    assert "28 to 30 of the 30 at exactly 18 or 21" in need.sentence
    assert not need.possible and "{18, 19, 20} cannot give it" in need.sentence


def test_the_side_and_height_cannot_come_from_the_final_code() -> None:
    protocol = load_protocol()
    needs = replicate.requirements(protocol)
    assert consistency.oa_counts(protocol.spec("y")) == (3,)
    assert not needs["comparisons_y"].possible  # always 3: no mean of 3.2
    assert not needs["comparisons_z"].possible  # 4 or 5: SD at most 0.35, not 0.9
    assert consistency.needs("y", 30, "3.2", "0.5", (2, 3, 4)).possible
    # 30 scores out of 5 cannot average 3.19
    assert "95.7 is no whole total" in needs["evaluation_score"].sentence


def test_a_cohorts_comparison_sd_under_the_protocols_reading_is_above_0() -> None:
    protocol = load_protocol()
    totals = []
    for member in cohort.members(30, 1):
        person = draw(protocol, member.seed)
        totals.append(
            sum(
                algorithm_study.tune(protocol, person, n, protocol.reading).comparisons
                for n in protocol.order
            )
        )
    assert statistics.stdev(totals) > 0
    assert 18 <= min(totals) < max(totals) <= 20


def scores(sds: list[float], lows: list[float], highs: list[float]) -> list[dict]:
    return [
        {
            f"{sp.name}:{k}": v
            for sp in replicate.SPREADS
            for k, v in zip(("sd", "min", "max"), t, strict=True)
        }
        for t in zip(sds, lows, highs, strict=True)
    ]


def test_spreads_are_scored_against_the_papers_sd_band_and_range() -> None:
    table = replicate.summarise_spreads(scores([1.5, 0.7, 1.4], [18, 18, 17], [21, 20, 21]))
    total = table["comparisons_total"]
    lo, hi = total["sd_band"]
    assert lo == pytest.approx(1.5 - 1.5 / 58**0.5) and hi == pytest.approx(1.5 + 1.5 / 58**0.5)
    assert total["sd_within"] == pytest.approx(2 / 3)  # 1.5 and 1.4 in the band, 0.7 not
    assert total["range_inside"] == pytest.approx(2 / 3)  # the third reaches 17
    assert (total["range_min"], total["range_max"]) == (17, 21)
    assert "range_inside" not in table["comparisons_z"]  # the paper gives no range for it


def test_percentages_p_values_and_unreachable_significance_read_well() -> None:
    share = replicate.BY_NAME["success_rate"]
    assert replicate.fmt_value(share, 0.99587) == "99.6%"
    assert replicate.fmt_value(share, 0.0016, sd=True) == "0.2 pp"
    assert replicate.fmt_p(0.00083) == "0.00083"
    assert replicate.fmt_p(0.0123) == "0.012"
    assert replicate.fmt_p(1e-8) == "< 0.0001"
    assert replicate.unreachable(11) == []
    sentence = replicate.unreachable_sentence(
        {"participants": 8, "unreachable": replicate.unreachable(8)}
    )
    assert sentence is not None
    assert "2/2^8 = 0.0078" in sentence and "tuned_z_vs_mid" in sentence
    assert "at least 11 participants" in sentence


@pytest.mark.slow
def test_replicate_writes_spreads_and_a_figure(
    process_cohort_run: StudyOut, tmp_path: Path
) -> None:
    """On a cohort whose sessions are there already: the process cohort's first two of seed 1
    (stepped, the default protocol: what this replication runs), copied in, so that what it
    scores, writes and draws is judged without running the sessions again (`extrapolated_run`
    runs a replication's cohort)."""
    out = tmp_path / "rep"
    seed = PROCESS_COHORT_ARGS[PROCESS_COHORT_ARGS.index("--seed") + 1]
    for member in cohort.members(2, int(seed)):
        shutil.copytree(
            process_cohort_run.out / member.participant, out / "cohort_1" / member.participant
        )
    args = ["-n", "2", "-k", "1", "--seed", seed, "--workers", "1", "--out", str(out)]
    result = runner.invoke(app, ["simulate", "replicate", *args], env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    report = json.loads((out / "replication.json").read_text())
    assert report["reading"] == "study-code-float" and report["seeds"] == [int(seed)]
    assert set(report["spreads"]) == {sp.name for sp in replicate.SPREADS}
    assert "28 to 30" in report["spreads"]["comparisons_total"]["paper_requires"]
    assert (out / "replication.png").stat().st_size > 10_000
    md = (out / "replication.md").read_text()
    assert "Spreads within a cohort" in md and "%" in md
    for text in ("Spreads within a cohort", "cannot give p below", "require of 30 whole"):
        assert text in result.output
    assert report["pull"] == "stepped" and "pulls" not in md  # the default, as before
    other = runner.invoke(app, ["simulate", "replicate", *args, "--pull", "extrapolated"])
    assert other.exit_code == 2 and "--pull it was made with" in other.output


@pytest.mark.slow
def test_replicate_records_an_extrapolated_pull(extrapolated_run: StudyOut) -> None:
    """Apart from the run above, so that two workers share them; one person, since the pull
    recorded is the run's whatever its size (`extrapolated_run`, whose session test_sim_pull
    compares with the stepped pull's)."""
    assert json.loads((extrapolated_run.out / "replication.json").read_text())["pull"] == (
        "extrapolated"
    )
    assert "; pulls extrapolated)" in (extrapolated_run.out / "replication.md").read_text()


def cohort_scores(p: float, off: float = 0.0) -> dict:
    """One cohort's scores: every test at p in the paper's direction, every mean, share or
    rate `off` standard errors (its own SE the paper's) from the paper's, every per-person
    range its middle."""
    s: dict = {}
    for t in replicate.TARGETS:
        if t.tested:
            s[t.name] = ((t.sign or 1) * 0.1, p)
        elif t.rule == "range":
            middle = (t.low + t.high) / 2
            s.update({t.name: middle, f"{t.name}:min": middle, f"{t.name}:max": middle})
        else:
            se = t.paper_se
            s.update({t.name: t.value + off * se * 2**0.5, f"{t.name}:se": se})
    return s


def test_the_console_tables_fit_80_columns_with_every_cell_whole() -> None:
    from rich.console import Console

    from opto_cli.commands.simulate.replicate import replication_tables

    cohorts = []
    for k in range(3):
        s = cohort_scores(10.0 ** -(k + 3))
        for sp in replicate.SPREADS:
            s.update({f"{sp.name}:sd": 0.6543 + k, f"{sp.name}:min": 15.93, f"{sp.name}:max": 21.4})
        cohorts.append(s)
    report = {
        "participants": 30,
        "cohorts": 3,
        "seeds": [1, 2, 3],
        "reading": "study-code-float",
        "unreachable": [],
        "targets": replicate.summarise(cohorts),
        "spreads": replicate.summarise_spreads(cohorts),
    }
    console = Console(width=80, record=True, file=io.StringIO())
    console.print(replication_tables(report, 3, 30, 1))
    text = console.export_text()
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= 80
    for whole in ("comparisons_total", "handovers_per_session", "15.9–21.4", "largest 0.001"):
        assert whole in text
    assert "p 0.00037" in text  # the mean of 0.001, 0.0001 and 0.00001


CONSOLE_WIDTHS = [80, 100, 200]
"""The corpus of replicate's console (issue 31.8): its tables at 3 widths, the narrowest the
study day's 80 columns."""


@pytest.mark.parametrize("width", CONSOLE_WIDTHS)
def test_the_console_explains_its_columns_and_shows_no_markup_at_a_small_n(width: int) -> None:
    """`[yellow]With 6 participants … [/]` was printed as it stands (opto's consoles parse no
    markup), and `sd or largest p` and `within` were never explained (issue 31.8)."""
    from rich.console import Console

    assert len(CONSOLE_WIDTHS) == 3

    from opto_cli.commands.simulate.replicate import replication_tables

    cohorts = []
    for _ in range(2):
        s = cohort_scores(0.5)
        for sp in replicate.SPREADS:
            s.update({f"{sp.name}:sd": 0.5, f"{sp.name}:min": 16.0, f"{sp.name}:max": 20.0})
        cohorts.append(s)
    report = {
        "participants": 6,
        "cohorts": 2,
        "seeds": [1, 2],
        "reading": "study-code-float",
        "unreachable": ["tuned_v_max_vs_mid"],
        "targets": replicate.summarise(cohorts),
        "spreads": replicate.summarise_spreads(cohorts),
    }
    console = Console(width=width, record=True, file=io.StringIO(), markup=False, emoji=False)
    console.print(replication_tables(report, 2, 6, 1))
    assert max(map(len, console.export_text(clear=False).splitlines())) <= width
    text = " ".join(console.export_text().split())
    assert "[yellow]" not in text and "[/]" not in text
    assert "With 6 participants a two-sided signed-rank test cannot give p below" in text
    for note in (replicate.SPREAD_OVER_COHORTS, replicate.WITHIN, replicate.SPREADS_NOTE):
        assert " ".join(note.split()) in text


def test_a_mean_is_judged_by_the_standard_error_of_its_difference_from_the_papers() -> None:
    """Issue 32.3: the height's 4.64 and the side's 3.0 passed against the paper's SD (4.1 ± 0.9,
    3.2 ± 0.5) while 2–3 standard errors away."""
    height = replicate.BY_NAME["comparisons_z"]
    assert height.paper_se == pytest.approx(0.9 / 30**0.5)
    cohort_se = 0.48 / 30**0.5
    z = replicate.distance(height, 4.64, cohort_se)
    assert z == pytest.approx(0.54 / (0.81 / 30 + 0.2304 / 30) ** 0.5)  # 2.90, by hand
    assert not replicate.inside(height, {"comparisons_z": 4.64, "comparisons_z:se": cohort_se})
    assert replicate.inside(height, {"comparisons_z": 4.4, "comparisons_z:se": cohort_se})
    side = replicate.BY_NAME["comparisons_y"]  # every simulated person takes 3: the SE is 0
    assert replicate.distance(side, 3.0, 0.0) == pytest.approx(-0.2 / (0.5 / 30**0.5))
    assert not replicate.inside(side, {"comparisons_y": 3.0, "comparisons_y:se": 0.0})
    # a share: binomial SEs, the paper's at its n; 8 of 8 and a cohort's 7 of 8
    dominant = replicate.BY_NAME["side_dominant_share"]
    assert dominant.paper_se == 0
    se = (7 / 8 * 1 / 8 / 8) ** 0.5
    assert replicate.distance(dominant, 7 / 8, se) == pytest.approx(-0.125 / se)
    assert replicate.distance(dominant, 0.5, 0.0) is None  # both SEs 0, the figures differ
    failures = replicate.BY_NAME["failures"]  # Poisson: 8 in 1,740
    assert failures.paper_se == pytest.approx(8**0.5 / 1740)


def test_a_per_person_range_holds_every_person_and_c_act_wants_no_change() -> None:
    tuning = replicate.BY_NAME["tuning_minutes"]
    inside = {"tuning_minutes": 11.0, "tuning_minutes:min": 10.0, "tuning_minutes:max": 12.0}
    assert replicate.inside(tuning, inside)
    assert not replicate.inside(tuning, {**inside, "tuning_minutes:min": 9.81})  # one person
    c_act = replicate.BY_NAME["c_act_after_tuning"]
    assert c_act.rule == "null" and c_act.alpha == 0.1
    assert replicate.inside(c_act, {"c_act_after_tuning": (0.02, 0.24)})  # z = 1.17: p 0.24
    assert not replicate.inside(c_act, {"c_act_after_tuning": (0.02, 0.05)})
    r_idle = replicate.BY_NAME["r_idle_after_tuning"]
    assert replicate.inside(r_idle, {"r_idle_after_tuning": (-0.05, 0.001)})
    assert not replicate.inside(r_idle, {"r_idle_after_tuning": (0.05, 0.001)})  # up, not down


def test_a_pooled_shares_standard_error_is_over_people() -> None:
    import math

    # one trial each: the sample SD of the 0/1 answers over √n
    answers = [1, 0, 1, 1, 0, 1, 1, 1]
    one = replicate.ratio_se([(1, a) for a in answers])
    assert one == pytest.approx(statistics.stdev(answers) / math.sqrt(len(answers)))
    # two trials each (the speed): by hand, p = 7/10, residuals c − 2p
    pairs = [(2, 2), (2, 1), (2, 2), (2, 0), (2, 2)]
    residuals = [c - 2 * 0.7 for _, c in pairs]
    by_hand = math.sqrt(sum(r * r for r in residuals) / (5 * 4)) / 2
    assert replicate.ratio_se(pairs) == pytest.approx(by_hand)
    assert replicate.ratio_se([(2, 1)]) is None


def test_the_report_says_what_the_model_does_not_reproduce_and_why() -> None:
    cohorts = [cohort_scores(0.0001) for _ in range(2)]
    for s in cohorts:
        s["comparisons_y"], s["comparisons_y:se"] = 3.0, 0.0
        s["c_act_after_tuning"] = (0.02, 1e-6)
        s["c_act_after_tuning:z"] = 4.4
        for key, v in (("task_before", 70.0), ("task_after", 61.0), ("both", 8.3)):
            if key == "both":
                s["c_act:both_before"] = s["c_act:both_after"] = v
            else:
                s[f"c_act:{key}"] = v
    table = replicate.summarise(cohorts)
    assert table["comparisons_total"]["reproduced"] and "why" not in table["comparisons_total"]
    assert not table["comparisons_y"]["reproduced"]
    assert "-2.19 standard errors" in table["comparisons_y"]["why"]
    c_act = table["c_act_after_tuning"]
    assert not c_act["reproduced"] and c_act["z_mean"] == pytest.approx(4.4)
    assert "70.0 s to 61.0 s" in c_act["why"] and "8.30 s before" in c_act["why"]
    missed = {m["figure"] for m in replicate.not_reproduced(table, {})}
    assert missed == {"comparisons_y", "c_act_after_tuning"}
    lines = "\n".join(replicate.verdict_lines(table, {}, {}, "- "))
    assert "- comparisons_y: the cohorts' figure lies -2.19" in lines
    assert "questionnaire" in lines and "discomfort_delay" in lines


@pytest.fixture(scope="module")
def synthetic_cohort(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from opto_cli.testing.synthetic import write_study

    root = tmp_path_factory.mktemp("replicate-synthetic")
    write_study(root, load_protocol(), 14, seed=7)
    return root


def test_every_scored_p_is_the_stated_test_on_the_sessions(
    synthetic_cohort: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """C-ACT's and R-IDLE's p (and the others') recomputed with scipy from the per-person
    before and after values the analysis writes, by the method it names; the shares and the
    seconds from the raw CSVs. The analysis is the one `score` made (kept as it returns),
    not the same study loaded and analysed a second time."""
    import numpy as np
    import pandas as pd
    from scipy import stats

    from opto_cli.analysis import results as analysis
    from opto_cli.analysis.load import Study
    from opto_cli.analysis.results import Results

    made: list[Results] = []
    real = analysis.analyse

    def kept(study: Study) -> Results:
        made.append(real(study))
        return made[-1]

    monkeypatch.setattr(analysis, "analyse", kept)
    got = replicate.score(synthetic_cohort)
    (results,) = made
    flu = results.fluency
    for metric in ("c_act", "r_idle", "h_idle", "f_del"):
        d = (flu[f"{metric}_after"] - flu[f"{metric}_before"]).dropna().to_numpy()
        test = results.stats.fluency[metric].test
        method = stats.PermutationMethod() if test.p_method == "permutation" else test.p_method
        expected = stats.wilcoxon(d, zero_method="wilcox", method=method).pvalue
        effect, p = got[f"{metric}_after_tuning"]
        assert p == pytest.approx(expected, rel=1e-9), metric
        assert effect == pytest.approx(d.mean())
    rows = pd.concat(pd.read_csv(f) for f in synthetic_cohort.rglob("evaluation.csv"))
    speed = rows[rows["parameter"] == "v_max"]
    correct = speed["correct"].astype(str).str.lower() == "true"
    assert got["evaluation_v_max"] == pytest.approx(correct.mean())
    tuned = pd.concat(pd.read_csv(f) for f in synthetic_cohort.rglob("tuned.csv"))
    side = tuned[tuned["parameter"] == "y"]
    assert got["side_centre_share"] == pytest.approx(float(np.mean(side["value"] == 0)))
