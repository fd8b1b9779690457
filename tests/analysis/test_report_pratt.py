"""`opto analyze --pratt`: the signed-rank tests again with the zeros ranked (Pratt), checked
against a brute-force sign-flip enumeration and scipy on the fixture's raw tuned values."""

from __future__ import annotations

import itertools
from decimal import Decimal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from typer.testing import CliRunner

from opto_cli.analysis import report
from opto_cli.analysis.results import Results
from opto_cli.cli import app

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"


def pratt_exact_p(d: list[float]) -> float:
    """Pratt's two-sided exact p by enumeration: rank |d| with the zeros, drop the zeros'
    ranks, and count the sign flips of the rest whose W+ is as far from its mean."""
    a = np.abs(np.asarray(d, dtype=float))
    ranks = stats.rankdata(a)
    kept = [(r, x > 0) for r, x in zip(ranks, d, strict=True) if x != 0]
    w = sum(r for r, up in kept if up)
    centre = sum(r for r, _ in kept) / 2
    hits = total = 0
    for signs in itertools.product((False, True), repeat=len(kept)):
        flipped = sum(r for (r, _), up in zip(kept, signs, strict=True) if up)
        hits += abs(flipped - centre) >= abs(w - centre) - 1e-9
        total += 1
    return hits / total


def test_pratt_matches_a_brute_force_enumeration() -> None:
    d = [0.0, 0.0, 1.0, -2.0, 3.0, 4.0, 5.0, 6.0, 2.0, -1.0]
    got = stats.wilcoxon(d, zero_method="pratt", method=stats.PermutationMethod()).pvalue
    assert got == pytest.approx(pratt_exact_p(d), rel=1e-12)


def test_the_pratt_section_gives_each_tuned_values_test_from_the_raw_values(
    fixture_results: Results,
) -> None:
    section = report.pratt(fixture_results)
    rows = {r[0]: r for r in section.rows}
    used = set(fixture_results.stats.data.sessions)  # participant/session, as analysed
    files = [
        f
        for f in (FIXTURES / "study").rglob("tuned.csv")
        if f"{f.parent.parent.name}/{f.parent.name}" in used
    ]
    tuned = pd.concat(pd.read_csv(f, dtype=str) for f in files)
    for name, info in fixture_results.stats.parameters.items():
        row = rows[f"tuned {info.label} ({name})"]
        texts = tuned.loc[tuned["parameter"] == name, "value"]
        mid = fixture_results.parameters[name].midpoint
        d = [float(Decimal(t) - mid) for t in texts]
        assert row[1] == str(len(d)) and row[2] == str(sum(x == 0 for x in d))
        if np.count_nonzero(d) < 6:
            assert row[4] == "too few"
            continue
        method = stats.PermutationMethod() if len(d) <= report.PRATT_MAX_N else "approx"
        p = stats.wilcoxon(d, zero_method="pratt", correction=False, method=method).pvalue
        assert row[4] == report.pval(float(p)), name
        z = stats.wilcoxon(
            d, zero_method="pratt", correction=False, alternative="greater", method="approx"
        ).zstatistic
        assert row[6] == report.num(float(z)) and row[7] == report.num(float(z) / len(d) ** 0.5)
    assert "r = z/√n′" in section.lines[0] and "its r is z/√n" in section.lines[0]


def test_analyze_gives_pratt_only_on_request(fixture_results: Results) -> None:
    plain = report.report_sections(fixture_results)
    titles = [s.title for s in report.report_sections(fixture_results, with_pratt=True)]
    assert [s.title for s in plain] == [
        t for t in titles if t != "Zeros ranked (Pratt), on request"
    ]
    assert (
        titles.index("Zeros ranked (Pratt), on request") == titles.index("Multiple comparisons") - 1
    )
    args = ["analyze", str(FIXTURES / "study"), "--protocol", str(FIXTURES / "protocol.toml")]
    result = CliRunner().invoke(app, [*args, "--pratt"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "Zeros ranked (Pratt)" in result.output
    assert "dropped before ranking (Wilcoxon's zero method" in " ".join(result.output.split())
