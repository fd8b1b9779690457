"""`opto simulate replicate` judged on spreads: the consistency of the paper's own figures, each
cohort's SD and range against the paper's, the console's formatting, and a tiny run end to end."""

from __future__ import annotations

import io
import json
import statistics
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import load_protocol
from opto_cli.simulation import algorithm_study, cohort, consistency, replicate
from opto_cli.simulation.participant import draw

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
def test_replicate_writes_spreads_and_a_figure(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    args = ["-n", "2", "-k", "1", "--seed", "3", "--workers", "1", "--out", str(out)]
    result = runner.invoke(app, ["simulate", "replicate", *args], env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    report = json.loads((out / "replication.json").read_text())
    assert report["reading"] == "study-code-float" and report["seeds"] == [3]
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
    fast = [*args[:-1], str(tmp_path / "fast"), "--pull", "extrapolated"]
    result = runner.invoke(app, ["simulate", "replicate", *fast], env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "fast" / "replication.json").read_text())["pull"] == (
        "extrapolated"
    )
    assert "; pulls extrapolated)" in (tmp_path / "fast" / "replication.md").read_text()


def test_the_console_tables_fit_80_columns_with_every_cell_whole() -> None:
    from rich.console import Console

    from opto_cli.commands.simulate.replicate import replication_tables

    cohorts = []
    for k in range(3):
        s: dict = {}
        for t in replicate.TARGETS:
            s[t.name] = (t.sign * 0.1, 10.0 ** -(k + 3)) if t.sign else (t.low + t.high) / 2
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


def test_the_console_explains_its_columns_and_shows_no_markup_at_a_small_n() -> None:
    """`[yellow]With 6 participants … [/]` was printed as it stands (opto's consoles parse no
    markup), and `sd or largest p` and `within` were never explained (issue 31.8)."""
    from rich.console import Console

    from opto_cli.commands.simulate.replicate import replication_tables

    cohorts = []
    for _ in range(2):
        s: dict = {t.name: (t.sign * 0.1, 0.5) if t.sign else t.low for t in replicate.TARGETS}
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
    console = Console(width=80, record=True, file=io.StringIO(), markup=False, emoji=False)
    console.print(replication_tables(report, 2, 6, 1))
    text = " ".join(console.export_text().split())
    assert "[yellow]" not in text and "[/]" not in text
    assert "With 6 participants a two-sided signed-rank test cannot give p below" in text
    for note in (replicate.SPREAD_OVER_COHORTS, replicate.WITHIN, replicate.SPREADS_NOTE):
        assert " ".join(note.split()) in text
