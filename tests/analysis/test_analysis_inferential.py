"""The tests' figures against hand computation and against scipy called directly."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from opto_cli.analysis import inferential as inf
from opto_cli.analysis.results import Results


def test_zero_differences_are_dropped_and_z_is_worked_by_hand() -> None:
    d = [1, -2, 3, 4, 0]
    res = inf.wilcoxon(d)
    # Zero dropped: n' = 4, |d| ranks 1..4; W+ = 1 + 3 + 4 = 8, W- = 2, T = min = 2.
    assert (res.n, res.n_used, res.statistic) == (5, 4, 2)
    # z = (W+ - n'(n'+1)/4) / sqrt(n'(n'+1)(2n'+1)/24) = (8 - 5) / sqrt(7.5)
    assert res.z == pytest.approx(3 / math.sqrt(7.5))
    assert res.r == pytest.approx(res.z / 2)
    # A zero with n <= 13: exact sign-flip permutation p, as scipy's default method gives.
    assert res.p_method == "permutation"
    assert res.p == pytest.approx(stats.wilcoxon(d).pvalue)
    # By hand: of the 16 sign patterns of ranks 1-4, W+ >= 8 for {1,3,4}, {2,3,4}, {1,2,3,4};
    # two-sided p = 2 * 3/16.
    assert res.p == pytest.approx(0.375)


def test_tied_ranks_get_the_average_and_the_variance_is_tie_corrected() -> None:
    d = [1, 1, -2, 3]
    res = inf.wilcoxon(d)
    # |d| ranks: 1.5, 1.5, 3, 4; W+ = 1.5 + 1.5 + 4 = 7; W- = 3.
    assert res.statistic == 3
    # var = (n(n+1)(2n+1) - sum(t^3 - t)/2) / 24 = (180 - 3) / 24
    assert res.z == pytest.approx((7 - 5) / math.sqrt(177 / 24))
    assert res.p_method == "permutation"
    assert res.p == pytest.approx(stats.wilcoxon(d).pvalue)


def test_exact_p_without_ties_or_zeros() -> None:
    d = [0.5, -1.5, 2.5, 3.5, 4.5, -5.5, 6.5]
    res = inf.wilcoxon(d)
    assert res.p_method == "exact"
    assert res.p == pytest.approx(stats.wilcoxon(d, method="exact").pvalue)
    # W- = 2 + 6 = 8: P(W+ >= 20) for n = 7 by enumeration of all 128 sign patterns.
    w_plus = [
        sum(r for r, bit in zip(range(1, 8), format(k, "07b"), strict=True) if bit == "1")
        for k in range(128)
    ]
    assert res.statistic == 8
    p = 2 * sum(w <= 8 for w in w_plus) / 128
    assert res.p == pytest.approx(p)


def test_large_samples_with_ties_use_the_normal_approximation() -> None:
    rng = np.random.default_rng(3)
    d = np.round(rng.normal(0.3, 1, 60), 1)
    res = inf.wilcoxon(d)
    assert res.p_method == "approx"
    expected = stats.wilcoxon(d)
    assert res.statistic == pytest.approx(expected.statistic)
    assert res.p == pytest.approx(expected.pvalue)


def test_all_zero_differences_have_no_test() -> None:
    res = inf.wilcoxon([0, 0, 0])
    assert res.p is None and res.statistic is None and res.n == 3 and res.n_used == 0
    assert res.note == "no non-zero difference"


def test_one_sample_and_paired_forms() -> None:
    values = [0.6, 0.7, 0.45, 0.8, 0.5]
    res = inf.one_sample(values, 0.45)
    assert res.n_used == 4
    assert res.p == pytest.approx(stats.wilcoxon(np.array(values) - 0.45).pvalue)
    before, after = [1.0, 2.0, np.nan, 4.0], [1.5, 1.0, 3.0, 6.0]
    res = inf.paired(before, after)
    assert res.n == 3  # the pair with a missing side is dropped
    assert res.p == pytest.approx(stats.wilcoxon([0.5, -1.0, 2.0]).pvalue)


def test_pearson_matches_scipy_and_refuses_what_it_cannot_compute() -> None:
    x, y = [1, 2, 3, 4, 5], [2, 1, 4, 3, 5]
    res = inf.pearson(x, y)
    expected = stats.pearsonr(x, y)
    assert (res.n, res.r, res.p) == (
        5,
        pytest.approx(expected.statistic),
        pytest.approx(expected.pvalue),
    )
    assert res.r == pytest.approx(0.8)  # by hand: cov 2 / (var 2.5 * var 2.5) ** 0.5
    assert inf.pearson([1, 1, 1], [1, 2, 3]).note == "one of the two is constant"
    assert inf.pearson([1, 2], [1, 2]).note == "fewer than 3 pairs"
    assert inf.pearson([1, 2, np.nan, 4], [1, 3, 2, 5]).n == 3


@pytest.mark.parametrize("seed", range(40))
def test_the_normal_approximation_and_pearson_are_scipys_bit_for_bit(seed: int) -> None:
    """Worked out without scipy.stats (its import is slow), they are scipy's numbers exactly:
    the report prints them and stats.json keeps them whole."""
    rng = np.random.default_rng(seed)
    n = int(rng.choice([14, 30, 50, 51, 200, 1000]))
    d = [
        rng.normal(size=n),
        rng.integers(-3, 4, size=n).astype(float),
        np.round(rng.normal(size=n) * 4) / 4,
        rng.integers(-20, 21, size=n) * 0.1,
    ][seed % 4]
    res = inf.wilcoxon(d)
    two_sided = stats.wilcoxon(d, method="approx" if res.p_method == "approx" else "exact")
    greater = stats.wilcoxon(d, correction=False, alternative="greater", method="approx")
    assert res.statistic == float(two_sided.statistic)
    assert res.z == float(greater.zstatistic)
    if res.p_method == "approx":
        assert res.p == float(two_sided.pvalue)
    y = d * 0.3 + rng.integers(0, 5, size=n) if seed % 2 else rng.normal(size=n)
    expected = stats.pearsonr(d, y)
    got = inf.pearson(d, y)
    assert (got.r, got.p) == (float(expected.statistic), float(expected.pvalue))


def test_holm_adjusts_by_rank_keeps_the_order_and_caps_at_one() -> None:
    """By hand: sorted 0.005, 0.01, 0.03, 0.04 of m = 4 give 4·0.005 = 0.02, 3·0.01 = 0.03,
    2·0.03 = 0.06, and 1·0.04 raised to the 0.06 before it; 0.5 of three is capped at 1."""
    from opto_cli.analysis.inferential import holm

    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.5, 0.5]) == [1.0, 1.0, 1.0]
    assert holm([]) == []


def test_the_report_states_its_tests_are_unadjusted_and_gives_holm_beside_them(
    fixture_results: Results,
) -> None:
    """issue 32: the multiple-comparison statement in the report."""
    from opto_cli.analysis import report
    from opto_cli.analysis.inferential import holm

    stats = fixture_results.stats
    (section,) = [s for s in report.sections(stats) if s.title == "Multiple comparisons"]
    ps = [t.test.p for t in stats.tuned.values() if t.test.p is not None]
    ps += [f.test.p for f in stats.fluency.values() if f.test.p is not None]
    ps += [c.test.p for c in (stats.correlations or {}).values() if c.test.p is not None]
    assert len(section.rows) == len(ps) == 13
    assert [row[2] for row in section.rows] == [report.pval(q) for q in holm(ps)]
    below = sum(p < 0.05 for p in ps)
    assert f"unadjusted, as the paper reports them: {len(ps)} tests" in section.lines[0]
    assert f"of the {below} results below 0.05 stay below it" in section.lines[0]


@pytest.mark.parametrize(
    "d",
    [
        [1, 1, -2, 3, 0, 0],
        [0.5, -0.5, 0.5, -0.5, 1, 0, 0, -1],
        [2, 2, 2, -2, -2, 0, 1, 1, -1],
        [1, 1, 1, 1, 1, 1, -1, 0, 0, 0],
        [3, -1.5, 1.5, 0, 1.5, -3, 3, 0.5, -0.5, 0, 4],
        [0.3, -0.3, 0.6, 0.6, 0, 0.3, -0.9, 0.9, 1.2, -0.3, 0.6, 0],
    ],
)
def test_the_sign_flip_p_is_scipys_per_flip_p_to_the_bit(d: list[float]) -> None:
    """Ties and zeros (the permutation p's case): W+ worked out for every flip at once gives
    the p scipy gives calling its statistic once per flip, not merely close to it."""
    import warnings

    x = np.asarray(d, dtype=float)
    assert inf.p_method(x) == "permutation"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        want = stats.wilcoxon(x, zero_method="wilcox", method=stats.PermutationMethod())
    got = inf.wilcoxon(x)
    assert got.p == float(want.pvalue) and got.statistic == float(want.statistic)
    assert inf.sign_flip_p(x) == float(want.pvalue)
