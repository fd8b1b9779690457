"""The exact and sign-flip p values, worked out without scipy.stats (its import is most of a
small `opto analyze`), are scipy's to the bit: the report prints them and stats.json keeps
them whole."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy import stats

from opto_cli.analysis import inferential as inf


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7, 9, 12, 13, 17, 25, 38, 49, 50])
def test_the_exact_p_is_scipys_to_the_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    for trial in range(12):
        d = rng.normal(size=n) + [0.0, 0.3, -0.6, 1.5][trial % 4]  # both tails and the middle
        res = inf.wilcoxon(d)
        assert res.p_method == "exact"
        want = stats.wilcoxon(d, zero_method="wilcox", method="exact")
        assert (res.p, res.statistic) == (float(want.pvalue), float(want.statistic)), (n, d)


def test_the_exact_p_of_every_w_is_scipys_to_the_bit() -> None:
    """Every W+ of 8 differences 1…8 (a sign per difference), both sides of the mean."""
    seen = set()
    for signs in range(2**8):
        d = np.array([(-1.0 if signs >> k & 1 else 1.0) * (k + 1) for k in range(8)])
        res = inf.wilcoxon(d)
        want = stats.wilcoxon(d, method="exact")
        assert res.p == float(want.pvalue), d
        seen.add(res.statistic)
    assert len(seen) == 19  # T = min(W+, W−) takes every value 0 … 18


@pytest.mark.parametrize("seed", range(12))
def test_the_sign_flip_p_of_ties_and_zeros_is_scipys_to_the_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 10))
    d = rng.integers(-3, 4, size=n) * [0.5, 0.1, 1.0][seed % 3]
    if not np.count_nonzero(d):
        d[0] = 1.0
    res = inf.wilcoxon(d)
    assert res.p_method == "permutation", d
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        want = stats.wilcoxon(d, zero_method="wilcox", method=stats.PermutationMethod())
    assert (res.p, res.statistic) == (float(want.pvalue), float(want.statistic)), d


def test_a_small_sample_imports_no_scipy_stats() -> None:
    code = (
        "import sys; from opto_cli.analysis import inferential as inf;"
        "print(inf.wilcoxon([1, 2, -3, 4, 5.5, 6]).p, inf.wilcoxon([1, 1, 0, -2, 3]).p,"
        " inf.pearson([1, 2, 3], [1, 3, 2]).p, 'scipy.stats' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-1] == "False"
